"""`langvideo classify`: a tiny LSS student saved in stage lss's format classifies a short video file, its
probabilities those of the stage's own functions; every bad input refused in one line before a model loads."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml
from lss_tiny import TOWER
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.evaluate import video_features
from pipeline.lss.modeling_lss import TextClassifier, VideoEncoder, tower_logit_scale
from pipeline.lss.params import LSSParams
from pipeline.lss.stage import save_video_encoder
from pipeline.text import load_encoder
from pipeline.use.files import read_frames

LABELS = ["a red circle moving to the left", "a blue square growing", "a green triangle", "a person running"]
PROMPT = "a clip of {label}."


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A tiny student (MiniLM's 384-d space, trained-looking temporal parts), a 7-frame 64×48 video and params."""
    tmp = tmp_path_factory.mktemp("classify")
    torch.manual_seed(0)
    encoder = VideoEncoder(ImageTower({**TOWER, "embed_dim": 384}), 4)
    with torch.no_grad():  # away from the zero initialisation, so the time embedding and temporal attention count
        encoder.time_embedding.normal_(0, 0.5)
        for t in encoder.temporal:
            t.attn.out_proj.weight.normal_(0, 0.2)
        encoder.tower.logit_scale.fill_(math.log(30.0))
    save_video_encoder(tmp / "lss", encoder)
    video = tmp / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 8, (64, 48))
    rng = np.random.default_rng(0)
    for t in range(7):
        frame = np.full((48, 64, 3), 30 * t, np.uint8)
        frame[8:24, 4 + 6 * t:20 + 6 * t] = rng.integers(0, 256, 3)  # a patch moving right
        writer.write(frame)
    writer.release()
    params = tmp / "params.yaml"
    params.write_text(yaml.safe_dump({"concepts": {"prompt": PROMPT},
                                      "lss": {"views": {"frames": 4, "size": 32}, "eval": {"frames": 3}}}))
    return {"tmp": tmp, "encoder": encoder.eval(), "video": video, "params": params, "model": tmp / "lss"}


def _run(*args: str | Path) -> object:
    return CliRunner().invoke(app, ["classify", *map(str, args)])


def _expected(setup: dict, scale: float | None = None) -> dict[str, float]:
    """The stage's own path: the whole video's frames through video_features, the stage's label classes, its
    TextClassifier at the tower's logit scale, softmax."""
    cfg = LSSParams.model_validate(yaml.safe_load(setup["params"].read_text())).lss
    features = video_features(setup["encoder"], read_frames(setup["video"])[None], cfg.eval)
    classes = torch.from_numpy(load_encoder("minilm").encode([PROMPT.format(label=lab) for lab in LABELS]))
    scale = tower_logit_scale(setup["encoder"].tower) if scale is None else scale
    probs = torch.softmax(TextClassifier(classes, scale)(features)[0].double(), 0)
    return dict(zip(LABELS, probs.tolist(), strict=True))


def _printed(output: str) -> list[tuple[str, float]]:
    rows = [line.split(None, 1) for line in output.splitlines() if line.startswith("  ")]
    return [(name, float(p)) for p, name in rows]


def test_classify_prints_every_label_by_probability_as_the_stage_computes_it(setup):
    out = setup["tmp"] / "result.json"
    result = _run(setup["video"], *[a for lab in LABELS for a in ("--label", lab)], "--model", setup["model"],
                  "--params", setup["params"], "--device", "cpu", "--out", out)
    assert result.exit_code == 0, result.output
    printed = _printed(result.stdout)
    assert sorted(name for name, _ in printed) == sorted(LABELS)
    probs = [p for _, p in printed]
    assert probs == sorted(probs, reverse=True) and abs(sum(probs) - 1) < len(probs) * 5e-7 + 1e-9
    written = json.loads(out.read_text())
    exact = {row["label"]: row["probability"] for row in written["labels"]}
    assert [row["label"] for row in written["labels"]] == [name for name, _ in printed]
    assert abs(sum(exact.values()) - 1) < 1e-6
    assert written["logit_scale"] == pytest.approx(30.0, rel=1e-6)
    expected = _expected(setup)
    assert max(expected.values()) - min(expected.values()) > 1e-3  # the labels are told apart at all
    for name, p in exact.items():
        assert p == pytest.approx(expected[name], abs=1e-6)
    # the same command may replace its own output
    again = _run(setup["video"], *[a for lab in LABELS for a in ("--label", lab)], "--model", setup["model"],
                 "--params", setup["params"], "--device", "cpu", "--out", out)
    assert again.exit_code == 0, again.output


def test_classify_reads_a_labels_file_and_a_numeric_logit_scale(setup, tmp_path):
    labels = tmp_path / "labels.txt"
    labels.write_text("\n".join(["", *(f"  {lab} " for lab in LABELS), "", ""]) + "\n")
    params = tmp_path / "params.yaml"
    data = yaml.safe_load(setup["params"].read_text())
    data["lss"]["objective"] = {"logit_scale": 2.5}
    params.write_text(yaml.safe_dump(data))
    out = tmp_path / "r.json"
    result = _run(setup["video"], "--labels", labels, "--model", setup["model"], "--params", params, "--out", out)
    assert result.exit_code == 0, result.output
    written = json.loads(out.read_text())
    assert written["logit_scale"] == 2.5
    expected = _expected(setup, scale=2.5)
    assert {r["label"]: pytest.approx(expected[r["label"]], abs=1e-6) for r in written["labels"]} == \
        {r["label"]: r["probability"] for r in written["labels"]}


def _refused(setup: dict, tmp_path: Path, args: list, expect: str) -> None:
    """One `error:` line naming the problem, exit 2, nothing written (not even --out)."""
    before = sorted(tmp_path.rglob("*"))
    out = tmp_path / "r.json"
    result = _run(*args, "--params", setup["params"], "--out", out)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0], result.output
    assert result.stdout == "" and not out.exists() and sorted(tmp_path.rglob("*")) == before


TWO = ["--label", "a dog", "--label", "a cat"]


def test_classify_refuses_a_missing_video(setup, tmp_path):
    _refused(setup, tmp_path, [tmp_path / "none.mp4", *TWO, "--model", setup["model"]], "video file not found")


def test_classify_refuses_an_unreadable_video(setup, tmp_path):
    (tmp_path / "bad.mp4").write_text("not a video")
    _refused(setup, tmp_path, [tmp_path / "bad.mp4", *TWO, "--model", setup["model"]], "cannot read as a video")


def test_classify_refuses_fewer_than_two_labels(setup, tmp_path):
    _refused(setup, tmp_path, [setup["video"], "--label", "a dog", "--label", "  ", "--model", setup["model"]],
             "1 class name(s)")
    (tmp_path / "one.txt").write_text("\n\na dog\n   \n")
    _refused(setup, tmp_path, [setup["video"], "--labels", tmp_path / "one.txt", "--model", setup["model"]],
             "needs two or more")
    _refused(setup, tmp_path, [setup["video"], "--model", setup["model"]], "0 class name(s)")


def test_classify_refuses_a_duplicate_label(setup, tmp_path):
    _refused(setup, tmp_path, [setup["video"], *TWO, "--label", "A  dog", "--model", setup["model"]],
             "repeats 'a dog'")


def test_classify_refuses_label_and_labels_together(setup, tmp_path):
    (tmp_path / "l.txt").write_text("a dog\na cat\n")
    _refused(setup, tmp_path, [setup["video"], *TWO, "--labels", tmp_path / "l.txt", "--model", setup["model"]],
             "not both")


def test_classify_refuses_an_unreadable_labels_file(setup, tmp_path):
    _refused(setup, tmp_path, [setup["video"], "--labels", tmp_path / "none.txt", "--model", setup["model"]],
             "cannot read the labels file")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\xfa a dog\n")
    _refused(setup, tmp_path, [setup["video"], "--labels", tmp_path / "bin.txt", "--model", setup["model"]],
             "cannot read the labels file")


def test_classify_refuses_a_model_folder_that_is_no_lss_video_encoder(setup, tmp_path):
    ImageTower({**TOWER, "embed_dim": 384}).save_pretrained(tmp_path / "itp")
    _refused(setup, tmp_path, [setup["video"], *TWO, "--model", tmp_path / "itp"], "an image tower folder")
    (tmp_path / "empty").mkdir()
    _refused(setup, tmp_path, [setup["video"], *TWO, "--model", tmp_path / "empty"], "no config.json")
    _refused(setup, tmp_path, [setup["video"], *TWO, "--model", tmp_path / "none"], "no such model folder")
