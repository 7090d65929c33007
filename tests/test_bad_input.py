"""Bad input found in review: each gives one error line, exit 2 and writes nothing (the CLI's contract)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.errors import ArtifactError

ROOT = Path(__file__).resolve().parents[1]


def _one_line_exit_2(args: list[str], match: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=ROOT, capture_output=True, text=True)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), proc.stderr[-2000:]
    assert match in lines[0], lines[0]


@pytest.mark.parametrize(("stage", "edit", "match"), [
    ("locvlm", {"codec": "diga", "bins": 100}, "bins = 100: DIGA's anchors are 14 bins a side"),
    ("locvlm", {"objectives": []}, "locvlm.objectives"),
    ("lss", {"eval": {"frames": 9}}, "eval.frames = 9 exceeds views.frames = 4"),
    ("lss", {"rows": ["transductive", "svt"]}, "transductive continues training the lss row's model"),
    ("lss", {"objective": {"logit_scale": 0}}, "logit_scale = 0.0: give tower or a number above 0"),
    ("lss", {"seed_rows": ["svt", "lss"]}, "seed_rows: ['svt'] cannot be retrained per seed"),
])
def test_inconsistent_params_are_one_line_before_any_work(tmp_path: Path, stage: str, edit: dict,
                                                            match: str) -> None:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    for key, value in edit.items():
        params[stage][key] = {**params[stage][key], **value} if isinstance(value, dict) else value
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out = tmp_path / "out"
    _one_line_exit_2([stage, "--params", str(tmp_path / "params.yaml"), "--model", str(out / "model"), "--reports",
                      str(out / "reports")], match)
    assert not out.exists()


def _corrupt(path: Path) -> None:
    path.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not a header")


def test_a_corrupt_safetensors_file_is_one_artifact_error_in_every_from_pretrained(tmp_path: Path) -> None:
    from locvlm_tiny import tiny_model

    from pipeline.itp.modeling_itp import ImageTower
    from pipeline.langtomo.modeling_policy import ActionRegressor
    from pipeline.langtomo.modeling_system2 import System2
    from pipeline.langtomo.params import System2Config
    from pipeline.langtomo.stage import system2_config
    from pipeline.locvlm.modeling_locvlm import LocVLM

    torch.manual_seed(0)
    folders = {}
    locvlm = tiny_model()
    locvlm.vision.tower.save_pretrained(folders.setdefault("itp", tmp_path / "itp"))
    ActionRegressor({"in_chans": 3, "image_size": 32, "text_dim": 0, "patch_size": 8, "width": 24, "layers": 1,
                     "heads": 2}).save_pretrained(folders.setdefault("policy", tmp_path / "policy"))
    unet = {"resolution": 16, "block_out_channels": [16, 32], "layers_per_block": 1, "attention_head_dim": 8,
            "attention_levels": 2, "norm_num_groups": 8}
    System2(system2_config(System2Config(unet=unet), "epsilon", 16)).save_pretrained(
        folders.setdefault("system2", tmp_path / "system2"))
    locvlm.save_pretrained(folders.setdefault("locvlm", tmp_path / "locvlm"))
    loaders = {"itp": (ImageTower, ["model.safetensors"]), "policy": (ActionRegressor, ["model.safetensors"]),
               "system2": (System2, sorted(str(p.relative_to(folders["system2"]))
                                           for p in folders["system2"].rglob("*.safetensors"))),
               "locvlm": (LocVLM, sorted(str(p.relative_to(folders["locvlm"]))
                                         for p in folders["locvlm"].rglob("*.safetensors")))}
    for name, (cls, files) in loaders.items():
        assert files, name
        for rel in files:
            target = folders[name] / rel
            good = target.read_bytes()
            _corrupt(target)
            with pytest.raises(ArtifactError) as err:
                cls.from_pretrained(folders[name])
            message = str(err.value)
            assert "\n" not in message and "dvc repro" in message, (name, rel, message)
            assert str(target.parent) in message, (name, rel, message)
            target.write_bytes(good)
        cls.from_pretrained(folders[name])  # restored: loads again


def test_the_cli_prints_a_corrupt_model_as_one_line(tmp_path: Path) -> None:
    from pipeline.flow.configuration_flow import RAFTConfig
    from pipeline.flow.modeling_flow import RAFTFlow

    RAFTFlow(RAFTConfig(num_updates=1)).save_pretrained(tmp_path / "m")
    (tmp_path / "m" / "ranking.json").write_text(json.dumps({"auto": "raft"}))
    _corrupt(tmp_path / "m" / "model.safetensors")
    import cv2
    import numpy as np

    writer = cv2.VideoWriter(str(tmp_path / "v.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    for t in range(3):
        writer.write(np.full((64, 64, 3), 40 * t, np.uint8))
    writer.release()
    result = CliRunner().invoke(app, ["flow", str(tmp_path / "v.avi"), "--out", str(tmp_path / "out"), "--model",
                                      str(tmp_path / "m"), "--estimator", "raft"])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and lines[-1].startswith("error: ") and "not a readable safetensors" in lines[-1]
    assert not (tmp_path / "out").exists()
