"""Region-description METEOR (§4.3.6, Table 4.9): nltk's meteor_score with WordNet 3.0 synonyms read from the
database files of Debian's `wordnet-base` (/usr/share/wordnet), or exact and stem matching only when those files are
absent — the report says which."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

WORDNET = Path("/usr/share/wordnet")
POS = ("noun", "verb", "adj", "adv")


@dataclass(frozen=True)
class _Lemma:
    word: str

    def name(self) -> str:
        return self.word


@dataclass(frozen=True)
class _Synset:
    words: tuple[str, ...]

    def lemmas(self) -> list[_Lemma]:
        return [_Lemma(w) for w in self.words]


class WordNetSynonyms:
    """The one WordNet call METEOR makes, synsets(word) -> synsets whose lemmas() have name(), from index.<pos>
    (a lemma's synset offsets) and data.<pos> (each synset's words) of a WordNet 3.0 dict folder."""

    def __init__(self, root: str | Path = WORDNET) -> None:
        self.root = Path(root)
        self.index: dict[str, list[tuple[str, int]]] = {}
        for pos in POS:
            for line in (self.root / f"index.{pos}").read_text(errors="replace").splitlines():
                if line.startswith(" "):
                    continue  # the licence header
                parts = line.split()
                n_synsets, n_pointers = int(parts[2]), int(parts[3])
                offsets = parts[6 + n_pointers:6 + n_pointers + n_synsets]
                self.index.setdefault(parts[0], []).extend((pos, int(o)) for o in offsets)

    @cache  # noqa: B019  (one reader a run; the cache holds a few hundred words)
    def _synset(self, pos: str, offset: int) -> _Synset:
        with open(self.root / f"data.{pos}", "rb") as f:
            f.seek(offset)
            parts = f.readline().decode(errors="replace").split()
        count = int(parts[3], 16)
        return _Synset(tuple(parts[4 + 2 * i] for i in range(count)))

    def synsets(self, word: str) -> list[_Synset]:
        return [self._synset(pos, off) for pos, off in self.index.get(word.lower(), [])]


def load_synonyms(root: str | Path = WORDNET) -> WordNetSynonyms | None:
    """WordNet when its database files are there, else None (METEOR then matches exact words and stems only)."""
    return WordNetSynonyms(root) if (Path(root) / "index.noun").is_file() else None


class _NoSynonyms:
    def synsets(self, word: str) -> list[_Synset]:
        return []


def meteor(references: Sequence[str], hypotheses: Sequence[str], wordnet: WordNetSynonyms | None) -> float:
    """Mean METEOR of each hypothesis against its reference (whitespace tokens, lower-cased)."""
    from nltk.translate.meteor_score import meteor_score

    net = wordnet if wordnet is not None else _NoSynonyms()
    scores = [meteor_score([r.lower().replace(".", " ").split()], h.lower().replace(".", " ").split(), wordnet=net)
              for r, h in zip(references, hypotheses, strict=True)]
    return sum(scores) / len(scores) if scores else 0.0
