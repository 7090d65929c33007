"""The paper-scale paths of stage mvu on the device the `device` param names: every answering model (the LocVLM or
LLaVA folder, its fine-tunes, the text LLM of Just-LLM) is placed there and stays there, and the V-LLM moves its
inputs to itself. PyTorch's meta device stands in for a GPU: a module placed on it keeps its shapes, and a tensor
left on the CPU beside it fails."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from pipeline.mvu.vlm import load_vlm


def _on(module: torch.nn.Module, device: str) -> bool:
    return all(p.device.type == device for p in module.parameters())


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    from locvlm_tiny import tiny_model, write_tiny_llava

    from pipeline.locvlm.tokenizer import train_tokenizer

    root = tmp_path_factory.mktemp("device")
    tiny_model().save_pretrained(root / "locvlm")
    write_tiny_llava(root / "llava", train_tokenizer(["Where is the red circle? It is located at [1, 2]"] * 5, 300))
    return root


@pytest.mark.parametrize("folder", ["locvlm", "llava"])
def test_the_answering_vlm_loads_onto_the_device_and_takes_its_inputs_there(folders, folder):
    vlm = load_vlm(folders / folder, 512, "meta")
    assert _on(vlm, "meta") and vlm.device.type == "meta"
    assert vlm.trained_positions == {"locvlm": 128, "llava": 512}[folder]  # the limit before widening
    visual = vlm.visual_tokens(torch.rand(1, 3, 32, 32))  # CPU pixels: moved to the model
    assert visual.device.type == "meta"
    seq = vlm.sequences(visual, ["Where?"], ["[1, 2]"])
    assert all(t.device.type == "meta" for t in seq.values())


def test_the_fine_tune_leaves_the_model_on_its_device(folders, monkeypatch):
    from pipeline.mvu import finetune

    vlm = load_vlm(folders / "locvlm", 512, "meta")
    seen = {}

    def fake_fit(model, batch, loss, cfg, **kwargs):
        seen["device"] = kwargs["device"]
        return SimpleNamespace(model=model, losses=[1.0] * 5)

    monkeypatch.setattr(finetune, "fit", fake_fit)
    monkeypatch.setattr(finetune, "batch_fn", lambda *args: None)
    cfg = finetune.MVUConfig()
    tuned, losses = finetune.fine_tune(vlm, cfg, [], None, {}, seed=0, ckpt_dir=folders / "ckpt",
                                       live_dir=folders / "live", desc="t", device="meta",
                                       timer=SimpleNamespace(add=lambda *a: None))
    assert seen["device"] == "meta" and _on(tuned, "meta") and not tuned.training


def test_the_text_llm_of_just_llm_loads_onto_the_device(tmp_path):
    from transformers import LlamaConfig, LlamaForCausalLM

    from pipeline.locvlm.tokenizer import train_tokenizer
    from pipeline.mvu.scoring import load_text_llm

    tok = train_tokenizer(["The correct response is Response 1: mat"] * 5, 300)
    LlamaForCausalLM(LlamaConfig(vocab_size=len(tok), hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                                 num_attention_heads=2, num_key_value_heads=2)).save_pretrained(tmp_path / "llm")
    tok.save_pretrained(tmp_path / "llm")
    model, _ = load_text_llm(tmp_path / "llm", "meta")
    assert _on(model, "meta") and all(p.dtype == torch.float32 for p in model.parameters())
    model, _ = load_text_llm(tmp_path / "llm", "cpu")
    assert _on(model, "cpu")
