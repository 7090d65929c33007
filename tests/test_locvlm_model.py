"""LocVLM's V-LLM: the digit-splitting tokenizer, the fixture model (itp tower → adapter → Llama) with its answer
labels, likelihoods, video pooling, seeded generation and folder round trip, and the paper preset built from a
tiny random LLaVA folder."""

from __future__ import annotations

import pytest
import torch

from pipeline.errors import ArtifactError
from pipeline.itp.modeling_itp import ImageTower
from pipeline.likelihood import likelihood_select_vlm
from pipeline.locvlm.modeling_locvlm import IGNORE, LLAVA_SYSTEM, USER, LocVLM
from pipeline.locvlm.templates import LOC_QUESTIONS, LOCPRED_TARGET, REPR
from pipeline.locvlm.tokenizer import train_tokenizer

CORPUS = [LOC_QUESTIONS[0].format(category=c, repr=REPR["box"]) + " " + LOCPRED_TARGET.format(loc=f"[{i}, 52, 13, 63]")
          for i, c in enumerate(["red circle", "blue star", "green heart"] * 5)] + ["There is a red circle."]
LM = {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
      "num_key_value_heads": 2, "max_position_embeddings": 256}


@pytest.fixture(scope="module")
def tokenizer():
    return train_tokenizer(CORPUS, 300)


def tiny_model(tokenizer, adapter: str = "linear", grid_positions: bool = False, image_position: str = "before"
               ) -> LocVLM:
    torch.manual_seed(0)
    tower = ImageTower({"kind": "vit", "image_size": 32, "patch_size": 8, "width": 16, "layers": 1, "heads": 2,
                        "mlp_ratio": 2.0, "embed_dim": 24, "text": "minilm"})
    return LocVLM.build(tower, tokenizer, adapter, LM, grid_positions=grid_positions, image_position=image_position)


def test_the_tokenizer_splits_every_digit(tokenizer):
    tokens = tokenizer.tokenize("[4, 52, 13, 63]")
    assert [t for t in tokens if any(ch.isdigit() for ch in t)] == ["4", "5", "2", "1", "3", "6", "3"]
    assert tokenizer("a")["input_ids"][0] == tokenizer.bos_token_id


def test_only_the_answer_and_eos_are_labelled(tokenizer):
    model = tiny_model(tokenizer)
    visual = model.visual_tokens(torch.rand(2, 3, 32, 32))
    assert visual.shape == (2, 16, 32)  # (32 / 8)² patch tokens at the LM's width
    seq = model.sequences(visual, ["Where is it?", "Where?"], ["It is located at [1, 2, 3, 4]", "No"])
    for i, answer in enumerate(["It is located at [1, 2, 3, 4]", "No"]):
        labelled = seq["labels"][i][seq["labels"][i] != IGNORE].tolist()
        assert labelled[-1] == tokenizer.eos_token_id
        assert tokenizer.decode(labelled[:-1]).strip() == answer
    assert seq["inputs_embeds"].shape[:2] == seq["attention_mask"].shape == seq["labels"].shape
    assert model.loss(torch.rand(2, 3, 32, 32), ["Where is it?", "Where?"], ["[1, 2, 3, 4]", "No"]).item() > 0


def test_likelihoods_video_pooling_seeded_generation_and_a_folder_round_trip(tokenizer, tmp_path):
    model = tiny_model(tokenizer, "mlp").eval()
    image = torch.rand(1, 3, 32, 32)
    _, nll = likelihood_select_vlm(model, image, "What is it?", ["a red circle", "a blue star", "a green heart"])
    assert len(nll) == 3 and all(torch.isfinite(torch.tensor(nll)))
    assert model.visual_tokens(torch.rand(2, 4, 3, 32, 32)).shape == (2, 16 + 4, 32)  # N spatial + n_f temporal
    a = model.generate(image, ["Where is the red circle?"], max_new_tokens=6, temperature=0.2, seed=3)
    assert a == model.generate(image, ["Where is the red circle?"], max_new_tokens=6, temperature=0.2, seed=3)
    model.save_pretrained(tmp_path / "m")
    again = LocVLM.from_pretrained(tmp_path / "m")
    assert likelihood_select_vlm(again, image, "What is it?", ["a red circle", "a blue star", "a green heart"])[1] \
        == pytest.approx(nll, abs=1e-5)
    assert again.generate(image, ["Where is the red circle?"], max_new_tokens=6, temperature=0.2, seed=3) == a
    with pytest.raises(ArtifactError, match="no LocVLM model"):
        LocVLM.from_pretrained(tmp_path / "nothing")


def test_grid_positions_add_one_embedding_per_cell_and_survive_a_round_trip(tokenizer, tmp_path):
    model = tiny_model(tokenizer, grid_positions=True).eval()
    plain, grid = model.adapter[0], model.adapter[1]
    assert grid.embed.shape == (16, 32)  # (32 / 8)² cells at the LM's width
    frames = torch.rand(2, 3, 32, 32)
    expected = plain(model.vision(frames)) + grid.embed  # cell i's embedding on patch token i (raster order)
    assert torch.allclose(model.visual_tokens(frames), expected)
    video = torch.rand(1, 4, 3, 32, 32)
    per_frame = model.vision(video.flatten(0, 1)).unflatten(0, (1, 4))
    tokens = model.visual_tokens(video)
    assert torch.allclose(tokens[:, :16], plain(per_frame.mean(1)) + grid.embed)  # space-pooled: the cells
    assert torch.allclose(tokens[:, 16:], plain(per_frame.mean(2)))  # time-pooled: no cell, no embedding
    model.save_pretrained(tmp_path / "m")
    again = LocVLM.from_pretrained(tmp_path / "m")
    assert torch.equal(again.adapter[1].embed, grid.embed)
    assert torch.allclose(again.visual_tokens(frames), model.visual_tokens(frames), atol=1e-6)


def test_image_after_the_question_sits_between_it_and_the_assistant_turn(tokenizer, tmp_path):
    model = tiny_model(tokenizer, image_position="after").eval()
    visual = model.visual_tokens(torch.rand(2, 3, 32, 32))
    questions, answers = ["Where is it?", "Where is the red circle?"], ["It is located at [1, 2, 3, 4]", "No"]
    seq = model.sequences(visual, questions, answers)
    embed = model.lm.get_input_embeddings().weight
    for i, (q, a) in enumerate(zip(questions, answers, strict=True)):
        ids = tokenizer(f"{USER} {q}", add_special_tokens=False)["input_ids"]
        c = len(ids)
        assert torch.allclose(seq["inputs_embeds"][i, 1:1 + c], embed[ids])  # BOS, then `USER: <question>`
        assert torch.allclose(seq["inputs_embeds"][i, 1 + c:1 + c + 16], visual[i])  # then the 16 visual tokens
        after = tokenizer(" ASSISTANT:", add_special_tokens=False)["input_ids"]
        assert torch.allclose(seq["inputs_embeds"][i, 1 + c + 16:1 + c + 16 + len(after)], embed[after])
        labelled = seq["labels"][i][seq["labels"][i] != IGNORE].tolist()
        assert tokenizer.decode(labelled[:-1]).strip() == a and labelled[-1] == tokenizer.eos_token_id
        assert (seq["labels"][i, :1 + c + 16] == IGNORE).all()
    image = torch.rand(1, 3, 32, 32)
    said = model.generate(image, ["Where is the red circle?"], max_new_tokens=6)
    model.save_pretrained(tmp_path / "m")
    again = LocVLM.from_pretrained(tmp_path / "m")
    assert again.config["image_position"] == "after"
    assert again.generate(image, ["Where is the red circle?"], max_new_tokens=6) == said
    with pytest.raises(ArtifactError, match="use before or after"):
        tiny_model(tokenizer, image_position="middle")


def test_the_paper_preset_builds_from_a_tiny_random_llava_folder(tmp_path):
    from locvlm_tiny import write_tiny_llava

    write_tiny_llava(tmp_path / "llava", train_tokenizer(CORPUS, 300))  # its own: LLaVA adds the <image> token
    model = LocVLM.from_llava(tmp_path / "llava")
    assert model.visual_tokens(torch.rand(1, 3, 48, 48)).shape == (1, 16, 32)  # CLS dropped, projected
    assert model.loss(torch.rand(1, 3, 32, 32), ["Where?"], ["[1, 2, 3, 4]"]).item() > 0
    assert len(model.generate(torch.rand(1, 3, 32, 32), ["Where?"], max_new_tokens=3)) == 1
    model.save_pretrained(tmp_path / "saved")
    assert LocVLM.from_pretrained(tmp_path / "saved").config["kind"] == "llava"
    with pytest.raises(ArtifactError, match="no LLaVA checkpoint"):
        LocVLM.from_llava(tmp_path / "missing")


def test_torchrun_two_processes_run_locvlm_steps_and_end_identical(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from locvlm_tiny import tiny_model
    from safetensors.torch import load_file

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           str(root / "tests" / "locvlm_tiny.py"), "--out", str(tmp_path)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    w0, w1 = (load_file(tmp_path / f"rank{r}.safetensors") for r in (0, 1))
    start = tiny_model().state_dict()
    assert all(torch.allclose(w0[k], w1[k], atol=1e-6) for k in w0)
    assert not torch.allclose(w0["adapter.weight"], start["adapter.weight"])  # it trained


def test_a_llava_folder_is_prompted_in_llavas_conversation_and_the_fixture_in_its_own(tokenizer, tmp_path):
    from locvlm_tiny import write_tiny_llava

    write_tiny_llava(tmp_path / "llava", train_tokenizer(CORPUS, 300))
    model = LocVLM.from_llava(tmp_path / "llava")
    question, answer = "Where is the red circle?", "[1, 2, 3, 4]"
    ids, mask, cut = model.encode(question, answer)
    tok = model.tokenizer
    # LLaVA-1.5's `<system> USER: <image>\n<question> ASSISTANT:`, the visual tokens where <image> stands
    assert tok.decode(ids[:cut]) == f"{LLAVA_SYSTEM} USER:"
    assert tok.decode(ids[cut:]) == f"\n{question} ASSISTANT: {answer}"
    assert tok.decode([t for t, m in zip(ids, mask, strict=True) if m]) == f" {answer}"
    visual = model.visual_tokens(torch.rand(1, 3, 32, 32))
    seq = model.sequences(visual, [question], [answer])
    embed = model.lm.get_input_embeddings().weight
    assert torch.allclose(seq["inputs_embeds"][0, 1:1 + cut], embed[ids[:cut]])
    assert torch.allclose(seq["inputs_embeds"][0, 1 + cut:1 + cut + visual.shape[1]], visual[0])
    assert model.caption_prompt is None  # a pretrained checkpoint is asked the thesis's object-listing prompt
    fixture = tiny_model(tokenizer)
    ids, _, cut = fixture.encode(question)
    assert cut == 0 and tokenizer.decode(ids) == f"{USER} {question} ASSISTANT:"  # its image first, no system
    assert fixture.caption_prompt == "Describe the image briefly."
