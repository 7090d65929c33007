"""`langvideo forecast` and `langvideo rollout` end to end on tiny System 2 / System 1 / BC-Scratch models saved
in stage langtomo's folder layout: the flow at the image's size as PNG + NPY (the closed loop's own call), one
headless MetaWorld episode per policy as an MP4 of every frame, and each bad input as one line, exit 2, nothing
written and no model loaded."""

from __future__ import annotations

from pathlib import Path

import cv2
import diffusers  # noqa: F401  (before mujoco and cv2 load their libraries, docs/design.md §3)
import numpy as np
import pytest
import torch
import yaml
from test_langtomo import tiny_system2
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.data import metaworld as mw
from pipeline.langtomo.modeling_policy import ActionRegressor
from pipeline.langtomo.videos import draw_flow

TINY_VIT = {"image_size": 32, "patch_size": 8, "width": 24, "layers": 1, "heads": 2, "actions": 1}
SIZE = (40, 48)  # a non-square image: the flow comes back at its size


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """models/langtomo as stage langtomo lays it out (system2/, system1/, bc_scratch/), a params file with 32²
    frames, 3-step episodes and System 2 every 2 steps, a small PNG, and the first frame of door-open-v3 / corner /
    seed 1000 as the videos draw it without arrows."""
    tmp = tmp_path_factory.mktemp("use_langtomo")
    models = tmp / "models" / "langtomo"
    tiny_system2().save_pretrained(models / "system2")  # text_dim 384: the MiniLM encoder's
    torch.manual_seed(0)
    ActionRegressor({**TINY_VIT, "in_chans": 8, "text_dim": 0}).save_pretrained(models / "system1")
    ActionRegressor({**TINY_VIT, "in_chans": 3, "text_dim": 384}).save_pretrained(models / "bc_scratch")
    params = tmp / "params.yaml"
    params.write_text(yaml.safe_dump({"demos": {"resolution": 32}, "eval_metaworld": {"max_steps": 3},
                                      "langtomo": {"sys1_steps": 2}}))
    image = tmp / "frame.png"
    cv2.imwrite(str(image), np.random.default_rng(0).integers(0, 256, (*SIZE, 3), np.uint8))
    menv = mw.make_env("door-open-v3", "corner", 1000, 32)
    menv.reset()
    start = draw_flow(mw.render_rgb(menv), None)  # BGR, enlarged as the videos are
    mw.close_renderer()
    return {"models": models, "params": params, "image": image, "start": start}


def _run(args: list[str]):
    return CliRunner().invoke(app, args)


def _forecast(tiny: dict[str, Path], *extra: str) -> list[str]:
    return ["forecast", str(tiny["image"]), "--instruction", "open the door", "--model", str(tiny["models"]),
            "--params", str(tiny["params"]), "--device", "cpu", *extra]


def _rollout(tiny: dict[str, Path], *extra: str) -> list[str]:
    return ["rollout", "--task", "door-open-v3", "--camera", "corner", "--model", str(tiny["models"]),
            "--params", str(tiny["params"]), "--device", "cpu", *extra]


def test_forecast_writes_the_flow_at_the_image_size_as_png_and_npy(tiny, tmp_path):
    out = tmp_path / "out" / "flow.png"
    result = _run(_forecast(tiny, "--out", str(out)))
    assert result.exit_code == 0, result.output
    assert "forecast of" in result.stdout and "previous motion: noise (a first call)" in result.stdout
    flow = np.load(out.with_suffix(".npy"))
    assert flow.shape == (*SIZE, 2) and flow.dtype == np.float32 and np.isfinite(flow).all()
    assert cv2.imread(str(out)).shape == (*SIZE, 3)
    again = _run(_forecast(tiny, "--out", str(out)))  # the same seed, and its own files it may replace
    assert again.exit_code == 0, again.output
    assert np.array_equal(np.load(out.with_suffix(".npy")), flow)
    chained = tmp_path / "out" / "next.png"
    result = _run(_forecast(tiny, "--prev", str(out.with_suffix(".npy")), "--steps", "2", "--out", str(chained)))
    assert result.exit_code == 0, result.output
    assert "the last forecast" in result.stdout and "2 DDIM steps" in result.stdout
    assert np.load(chained.with_suffix(".npy")).shape == (*SIZE, 2)


def test_forecast_of_a_camera_frame_is_the_closed_loop_s_own_system2_call(tiny, tmp_path):
    from pipeline.langtomo.modeling_system2 import System2
    from pipeline.langtomo.policies import system2_call
    from pipeline.text import load_encoder

    frame = np.random.default_rng(1).integers(0, 256, (32, 32, 3), np.uint8)  # demos.resolution²: no resize
    cv2.imwrite(str(tmp_path / "f.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    args = _forecast(tiny, "--seed", "3", "--out", str(tmp_path / "f_flow.png"))
    args[1] = str(tmp_path / "f.png")
    assert _run(args).exit_code == 0
    text = torch.from_numpy(load_encoder("minilm").encode(["open the door"]))
    want = system2_call(System2.from_pretrained(tiny["models"] / "system2"), [frame], None, text,
                        [torch.Generator().manual_seed(3)])[0]
    assert np.array_equal(np.load(tmp_path / "f_flow.npy"), want)


@pytest.mark.parametrize("policy", ["ltm_s", "ltm_h", "bc_scratch"])
def test_rollout_runs_one_episode_and_writes_every_frame(tiny, tmp_path, policy):
    out = tmp_path / f"{policy}.mp4"
    result = _run(_rollout(tiny, "--policy", policy, "--seed", "1000", "--out", str(out)))
    assert result.exit_code == 0, result.output
    assert "success: false" in result.stdout.splitlines() and "steps: 3 (max 3)" in result.stdout
    cap = cv2.VideoCapture(str(out))
    frames = []
    while (frame := cap.read())[0]:
        frames.append(frame[1])
    cap.release()
    assert len(frames) == 3 + 1 and frames[0].shape == (128, 128, 3)  # steps + 1, 32² drawn 4×
    # the stage's start of (task, camera, seed) without arrows: BC-Scratch's first frame up to the codec, the
    # forecasting policies' with the forecast's arrows drawn on it
    off = np.abs(frames[0].astype(int) - tiny["start"].astype(int)).mean()
    assert off > 6 if policy.startswith("ltm") else off < 4


def _bad(args: list[str], match: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """One `error:` line naming `match`, exit 2, and no model (the encoder included) loaded before it."""
    import pipeline.text
    from pipeline.langtomo.modeling_system2 import System2

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a model loaded before the input was checked")

    monkeypatch.setattr(pipeline.text, "load_encoder", refuse)
    monkeypatch.setattr(System2, "from_pretrained", refuse)
    monkeypatch.setattr(ActionRegressor, "from_pretrained", refuse)
    result = _run(args)
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), result.output
    assert match in lines[0], lines[0]


def _foreign(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"mine")
    return path


@pytest.mark.parametrize(("case", "match"), [
    ("missing image", "image file not found"),
    ("unreadable image", "cannot read as an image"),
    ("empty instruction", "--instruction is empty"),
    ("blank instruction", "--instruction is empty"),
    ("prev of another size", "not the (40, 48, 2) flow"),
    ("prev not an array", "--prev is not a readable .npy"),
    ("no system2", "no System 2 model"),
    ("no model folder", "no such folder"),
    ("out not png", "give a .png path"),
    ("foreign png", "was not written by `langvideo forecast`"),
    ("foreign npy", "was not written by `langvideo forecast`"),
])
def test_forecast_bad_input_is_one_line_before_any_model(tiny, tmp_path, monkeypatch, case, match):
    out = tmp_path / "out"
    args = _forecast(tiny, "--out", str(out / "flow.png"))
    if case == "missing image":
        args[1] = str(tmp_path / "nope.png")
    elif case == "unreadable image":
        args[1] = str(_foreign(tmp_path / "broken.png"))
    elif case.endswith("instruction"):
        args[3] = "" if case.startswith("empty") else "   "
    elif case == "prev of another size":
        np.save(tmp_path / "prev.npy", np.zeros((32, 32, 2), np.float32))
        args += ["--prev", str(tmp_path / "prev.npy")]
    elif case == "prev not an array":
        args += ["--prev", str(_foreign(tmp_path / "prev.npy"))]
    elif case == "no system2":  # a langtomo folder without its System 2
        (tmp_path / "langtomo" / "system1").mkdir(parents=True)
        args[args.index("--model") + 1] = str(tmp_path / "langtomo")
    elif case == "no model folder":
        args[args.index("--model") + 1] = str(tmp_path / "nothing")
    elif case == "out not png":
        args[-1] = str(out / "flow.jpg")
    else:
        _foreign(out / ("flow.png" if case == "foreign png" else "flow.npy"))
    _bad(args, match, monkeypatch)
    if case.startswith("foreign"):
        assert [p.read_bytes() for p in out.iterdir()] == [b"mine"]  # left untouched, nothing beside it
    else:
        assert not out.exists()


@pytest.mark.parametrize(("case", "match"), [
    ("unknown task", "--task: unknown MetaWorld task 'door-opne-v3'; allowed: assembly-v3,"),
    ("unknown camera", "--camera: unknown MetaWorld camera 'corner9'; allowed: topview, corner,"),
    ("unknown policy", "--policy: unknown policy 'ltm_x'; allowed: ltm_s, ltm_h, bc_scratch"),
    ("empty instruction", "--instruction is empty"),
    ("no system1", "no system1/ (config.json and model.safetensors), which --policy ltm_s needs"),
    ("a system2 folder", "is one model's folder"),
    ("no model folder", "no such folder"),
    ("frames of another size", "fitted on 32² frames, the params' demos.resolution is 64"),
    ("too many steps", "--max-steps 501: give 1 to 500"),
    ("out not mp4", "give a .mp4 path"),
    ("foreign mp4", "was not written by `langvideo rollout`"),
])
def test_rollout_bad_input_is_one_line_before_any_model(tiny, tmp_path, monkeypatch, case, match):
    out = tmp_path / "out"
    args = _rollout(tiny, "--policy", "ltm_s", "--out", str(out / "episode.mp4"))
    if case == "unknown task":
        args[2] = "door-opne-v3"
    elif case == "unknown camera":
        args[4] = "corner9"
    elif case == "unknown policy":
        args[args.index("--policy") + 1] = "ltm_x"
    elif case == "empty instruction":
        args += ["--instruction", ""]
    elif case == "no system1":  # System 2 alone: ltm_s needs its System 1 beside it
        (tmp_path / "langtomo" / "system2").mkdir(parents=True)
        for name in ("system2.json", "unet"):
            (tmp_path / "langtomo" / "system2" / name).symlink_to(tiny["models"] / "system2" / name)
        args[args.index("--model") + 1] = str(tmp_path / "langtomo")
    elif case == "a system2 folder":
        args[args.index("--model") + 1] = str(tiny["models"] / "system2")
    elif case == "no model folder":
        args[args.index("--model") + 1] = str(tmp_path / "nothing")
    elif case == "frames of another size":
        (tmp_path / "params.yaml").write_text(yaml.safe_dump({"demos": {"resolution": 64}}))
        args[args.index("--params") + 1] = str(tmp_path / "params.yaml")
    elif case == "too many steps":
        args += ["--max-steps", "501"]
    elif case == "out not mp4":
        args[-1] = str(out / "episode.avi")
    else:
        _foreign(out / "episode.mp4")
    _bad(args, match, monkeypatch)
    if case.startswith("foreign"):
        assert [p.read_bytes() for p in out.iterdir()] == [b"mine"]
    else:
        assert not out.exists()
