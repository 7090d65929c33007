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
    ("mvu", {"frame_counts": [4, 0]}, "params.yaml: bad value for 'mvu.frame_counts.1': Input should be greater "
                                      "than or equal to 1 (got 0)"),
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


def _mvu_in_process(tmp_path: Path, params: dict) -> str:
    """Stage mvu through the `langvideo` app in this process on a params file: its one error line (exit 2), and
    nothing written under tmp_path/out."""
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["mvu", "--params", str(tmp_path / "params.yaml"), "--world",
                                      str(tmp_path / "no-world"), "--locvlm", str(tmp_path / "no-locvlm"), "--out",
                                      str(out / "data"), "--model", str(out / "models"), "--ckpt", str(out / "ckpt"),
                                      "--reports", str(out / "reports")])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and result.output.count("error:") == 1, result.output
    assert not out.exists()
    return lines[-1]


@pytest.mark.parametrize(("edit", "match"), [
    ({"llovi_frames": [0]}, "bad value for 'mvu.llovi_frames.0': Input should be greater than or equal to 1 (got 0)"),
    ({"multi_frame": [1, -2]}, "bad value for 'mvu.multi_frame.1': Input should be greater than or equal to 1 "
                               "(got -2)"),
    ({"ablation_qtypes": ["motion", "colour"]}, "bad value for 'mvu.ablation_qtypes.1': Input should be 'motion', "
                                                "'static', 'spatial' or 'presence' (got 'colour')"),
])
def test_mvu_frame_counts_and_qtypes_are_one_line_naming_key_file_and_range(tmp_path: Path, edit: dict,
                                                                             match: str) -> None:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["mvu"].update(edit)
    assert _mvu_in_process(tmp_path, params) == f"error: {tmp_path / 'params.yaml'}: {match}"


def test_the_allowed_ablation_qtypes_are_the_ones_the_world_writes(tmp_path: Path) -> None:
    from typing import get_args

    from pipeline.data.world import run_world
    from pipeline.data.world_params import WorldConfig
    from pipeline.io import read_table
    from pipeline.mvu.params import MVUConfig, WorldQType

    run_world(WorldConfig(num_videos=6, num_frames=4, val_fraction=0.2, test_fraction=0.2), 0, tmp_path / "world",
              tmp_path / "reports")
    written = {r["qtype"] for r in read_table(tmp_path / "world" / "qa.parquet", "qa").to_pylist()}
    assert {"motion", "static", "presence"} <= written <= set(get_args(WorldQType)), written
    assert MVUConfig(ablation_qtypes=list(get_args(WorldQType))).ablation_qtypes == list(get_args(WorldQType))


def _mp4(path: Path) -> Path:
    import cv2
    import numpy as np

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 8, (32, 32))
    for t in range(4):
        writer.write(np.full((32, 32, 3), 50 * t, np.uint8))
    writer.release()
    return path


ASK = ["--question", "What is the red circle doing?", "--option", "grow", "--option", "stay"]


def test_ask_on_a_missing_or_unreadable_video_answers_in_seconds_before_any_model_loads(tmp_path: Path) -> None:
    import time

    (tmp_path / "broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 not a video at all")
    for name, match in (("missing.mp4", "missing.mp4: no such video file"), ("broken.mp4", "broken.mp4: corrupt or "
                                                                                             "unsupported video")):
        start = time.perf_counter()
        # the model folder does not exist either: had a model loaded first, the error would name it
        _one_line_exit_2(["ask", str(tmp_path / name), *ASK, "--model", str(tmp_path / "no-model")], match)
        assert time.perf_counter() - start < 20, name  # issue 46: seconds, not a model load


def test_ask_checks_the_video_before_it_builds_the_answerer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    import pipeline.mvu.ask

    class NoModels:
        def __init__(self, *args: object, **kwargs: object) -> None:
            raise AssertionError("a model loaded before the video was checked")

    monkeypatch.setattr(pipeline.mvu.ask, "VideoAnswerer", NoModels)
    (tmp_path / "broken.mp4").write_bytes(b"not a video")
    for video in (tmp_path / "missing.mp4", tmp_path / "broken.mp4", tmp_path):
        result = CliRunner().invoke(app, ["ask", str(video), *ASK])
        assert result.exit_code == 2 and result.output.count("error:") == 1, result.output
        assert result.output.strip().splitlines()[-1].startswith(f"error: {video}"), result.output


def _folder(path: Path, config: object | None, raw: str | None = None) -> Path:
    """A checkpoint folder holding only config.json (the JSON of `config`, or `raw` text as written)."""
    path.mkdir(parents=True)
    if config is not None or raw is not None:
        (path / "config.json").write_text(raw if raw is not None else json.dumps(config))
    return path


LLAMA = {"model_type": "llama", "architectures": ["LlamaForCausalLM"]}
LLAVA = {"model_type": "llava", "architectures": ["LlavaForConditionalGeneration"]}


def test_a_non_llava_or_corrupt_folder_is_one_line_before_any_weights_load(tmp_path: Path) -> None:
    from pipeline.locvlm.modeling_locvlm import LocVLM
    from pipeline.mvu.vlm import check_text_llm

    cases = [
        (LocVLM.from_llava, _folder(tmp_path / "a", None), "no LLaVA checkpoint (config.json)"),
        (LocVLM.from_llava, _folder(tmp_path / "b", None, "{oops"), "config.json: malformed JSON"),
        (LocVLM.from_llava, _folder(tmp_path / "c", LLAMA), "not a LLaVA checkpoint (config.json: model_type 'llama'"),
        (LocVLM.from_llava, _folder(tmp_path / "d", {**LLAVA, "architectures": ["LlavaLlamaForCausalLM"]}),
         "architectures ['LlavaLlamaForCausalLM']"),  # the original repository's layout, not transformers'
        (LocVLM.from_llava, _folder(tmp_path / "e", LLAVA), "not a readable LLaVA checkpoint"),  # no weights
        (check_text_llm, _folder(tmp_path / "f", None), "no text LLM (config.json)"),
        (check_text_llm, _folder(tmp_path / "g", None, "[1, 2"), "config.json: malformed JSON"),
        (check_text_llm, _folder(tmp_path / "h", LLAVA), "not a text LLM (config.json: model_type 'llava'"),
        (check_text_llm, _folder(tmp_path / "i", ["llama"]), "expected a JSON object"),
    ]
    for load, folder, match in cases:
        with pytest.raises(ArtifactError) as err:
            load(folder)
        assert "\n" not in str(err.value) and match in str(err.value) and str(folder) in str(err.value), err.value
    assert check_text_llm(_folder(tmp_path / "llm", LLAMA)) == tmp_path / "llm"  # the check alone passes a Llama


@pytest.mark.parametrize(("key", "config", "match"), [
    ("pretrained", LLAMA, "not a LLaVA checkpoint (config.json: model_type 'llama'"),
    ("pretrained", None, "no LLaVA checkpoint (config.json)"),
    ("text_llm", LLAVA, "not a text LLM (config.json: model_type 'llava'"),
    ("text_llm", "{oops", "config.json: malformed JSON"),
])
def test_the_mvu_stage_refuses_a_wrong_llava_or_llm_folder_first(tmp_path: Path, key: str, config: object,
                                                                  match: str) -> None:
    raw = config if isinstance(config, str) else None
    folder = _folder(tmp_path / "ckpt", None if raw else config, raw)
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["mvu"][key] = str(folder)
    line = _mvu_in_process(tmp_path, params)
    assert line.startswith(f"error: {folder}") and match in line, line


def test_ask_refuses_a_non_llava_model_folder_in_one_line(tmp_path: Path) -> None:
    folder = _folder(tmp_path / "tower", {"model_type": "itp_tower"})  # a config.json, but not LLaVA's
    result = CliRunner().invoke(app, ["ask", str(_mp4(tmp_path / "v.mp4")), *ASK, "--model", str(folder)])
    assert result.exit_code == 2 and result.output.count("error:") == 1, result.output
    assert f"{folder}: not a LLaVA checkpoint" in result.output.strip().splitlines()[-1], result.output


def test_mvu_benchmark_refuses_an_empty_nextqa_question_in_one_line(tmp_path: Path) -> None:
    from test_mvu_adapters import NEXT_MAP, NEXT_ROWS, _next_csv

    root = tmp_path / "NExT-QA"
    root.mkdir()
    (root / "val.csv").write_text(_next_csv([*NEXT_ROWS, ("5333075105", " ", 0, 1, "CW")]))
    (root / "map_vid_vidorID.json").write_text(json.dumps(NEXT_MAP))
    for rel in NEXT_MAP.values():
        (root / "NExTVideo" / rel).parent.mkdir(parents=True, exist_ok=True)
        _mp4(root / "NExTVideo" / f"{rel}.mp4")
    out = tmp_path / "out" / "bench.json"
    result = CliRunner().invoke(app, ["mvu-benchmark", "nextqa", str(root), "--out", str(out)])
    assert result.exit_code == 2 and result.output.count("error:") == 1, result.output
    assert "val.csv:5 (question '5333075105_1'): the question is empty" in result.output, result.output
    assert not out.parent.exists()
