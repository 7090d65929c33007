"""The fixture LLM's tokenizer: a byte-level BPE trained with `tokenizers` on the fixture corpus that splits every
digit into its own token, as LLaMA's does (so "52" is "5" "2" and coordinates cost one token a digit, §4.2.1)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from pipeline.errors import ArtifactError

PAD, BOS, EOS, UNK = "<pad>", "<s>", "</s>", "<unk>"
SPECIAL = (PAD, BOS, EOS, UNK)


def train_tokenizer(texts: Iterable[str], vocab_size: int):  # -> transformers.PreTrainedTokenizerFast
    """A BPE of at most vocab_size tokens over `texts`: digits split one by one, bytes as the fallback alphabet, BOS
    prepended to every encoded text."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE(unk_token=UNK))
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.Digits(individual_digits=True),
                                                 pre_tokenizers.ByteLevel(add_prefix_space=False)])
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=list(SPECIAL), show_progress=False,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tok.train_from_iterator(texts, trainer)
    tok.post_processor = processors.TemplateProcessing(single=f"{BOS} $A", special_tokens=[(BOS, tok.token_to_id(BOS))])
    return PreTrainedTokenizerFast(tokenizer_object=tok, pad_token=PAD, bos_token=BOS, eos_token=EOS, unk_token=UNK)


def load_tokenizer(folder: str | Path):  # -> transformers.PreTrainedTokenizerBase
    from transformers import AutoTokenizer

    folder = Path(folder)
    if not (folder / "tokenizer.json").is_file() and not (folder / "tokenizer.model").is_file():
        raise ArtifactError(f"{folder}: no tokenizer (tokenizer.json); run `dvc repro locvlm`")
    return AutoTokenizer.from_pretrained(folder)
