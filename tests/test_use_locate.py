"""`langvideo locate`: LocVLM's LocPred box for a named object in a user's image or video, and RevLoc's description
of a box, with tiny models saved as stage locvlm saves its arms; every bad input one line, exit 2, nothing written."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.locvlm.codecs import decode_box, encode_box, encode_point
from pipeline.locvlm.locate import (
    describe_question,
    draw,
    load_settings,
    locate_question,
    model_pixels,
    read_location,
)
from pipeline.locvlm.templates import LOCPRED_TARGET, NEGPRED_TARGET

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"  # the fixture's settings: IVB, a bin per pixel of the 64-px world frame, boxes
W, H = 80, 60  # the image (not the world's 64 × 64: the command stretches it to the model's view)
VW, VH, VT = 64, 48, 6  # the video
ANSWER = "It is located at [8, 16, 40, 48]"  # IVB on 64 bins: (10, 15, 50, 45) px of the 80 × 60 image
BOX_PX = (10.0, 15.0, 50.0, 45.0)
RED = np.array([255, 40, 40])  # pipeline.locvlm.locate.COLOUR


def _run(*args: str):
    return CliRunner().invoke(app, ["locate", *map(str, args)])


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A PNG, an MP4, an untrained tiny LocVLM and one fitted to answer LocPred / RevLoc about "red circle"."""
    from locvlm_tiny import tiny_model

    root = tmp_path_factory.mktemp("locate")
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    cv2.imwrite(str(root / "frame.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    writer = cv2.VideoWriter(str(root / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 8, (VW, VH))
    for t in range(VT):
        writer.write(np.full((VH, VW, 3), 30 * t, np.uint8))
    writer.release()
    tiny_model().save_pretrained(root / "untrained")
    # a few steps teach the tiny LM the two answers, on the inputs the command gives it (an image, a pooled video)
    s = load_settings(PARAMS)
    model = tiny_model()
    question = locate_question("red circle", s)
    describe, _ = describe_question(BOX_PX, W, H, s)
    image_px = model_pixels(image[None], s).expand(2, -1, -1, -1)
    video_px = model_pixels(rng.integers(0, 256, (VT, VH, VW, 3), dtype=np.uint8), s)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    model.train()
    for _ in range(60):
        loss = model.loss(image_px, [question, describe], [ANSWER, "There is a red circle."]) + \
            model.loss(video_px, [question], [ANSWER])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval().save_pretrained(root / "trained")
    return {"root": root, "image": root / "frame.png", "video": root / "clip.mp4", "untrained": root / "untrained",
            "trained": root / "trained"}


def _located(stdout: str) -> tuple[str, tuple[float, ...]]:
    """The printed codec text and pixels of a `box:` line."""
    m = re.search(r"^box: (\[[^\]]*\]) \(ivb, 64 bins\) = x1, y1, x2, y2 \(([^)]*)\) px", stdout, re.M)
    assert m, stdout
    return m.group(1), tuple(float(v) for v in m.group(2).split(","))


def _box_pixels(png: np.ndarray, box: tuple[float, ...]) -> None:
    """The box's outline is drawn in red on the frame, at its pixel edges."""
    x1, y1, x2, y2 = (round(v) for v in box)
    assert (png[y1, x1:x2] == RED).all() and (png[y2 - 1, x1:x2] == RED).all()
    assert (png[y1:y2, x1] == RED).all() and (png[y1:y2, x2 - 1] == RED).all()


def _png(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def test_an_image_gets_its_box_in_codec_text_and_pixels_drawn_on_a_png_it_may_replace(files) -> None:
    out = files["root"] / "image_box.png"
    r = _run(files["image"], "--object", "red circle", "--model", files["trained"], "--params", PARAMS, "--out", out,
             "--device", "cpu")
    assert r.exit_code == 0, r.output
    assert "question: Where is the object described red circle located in image in terms of (x1,y1,x2,y2) bbox?" \
        in r.stdout
    assert f"answer: {ANSWER}" in r.stdout
    text, box = _located(r.stdout)
    assert text == "[8, 16, 40, 48]" and box == BOX_PX
    assert box == pytest.approx(decode_box(text, W, H, "ivb", 64))  # the pixels are the codec's reading of the text
    assert 0 <= box[0] < box[2] <= W and 0 <= box[1] < box[3] <= H
    png = _png(out)
    assert png.shape == (H, W, 3)
    _box_pixels(png, box)
    first = out.stat().st_mtime_ns
    again = _run(files["image"], "--object", "red circle", "--model", files["trained"], "--params", PARAMS,
                 "--out", out, "--device", "cpu")  # its own PNG: replaced
    assert again.exit_code == 0 and again.stdout == r.stdout and out.stat().st_mtime_ns >= first
    assert np.array_equal(_png(out), png)


def test_a_video_is_pooled_over_its_uniform_frames_and_drawn_on_its_middle_frame(files) -> None:
    out = files["root"] / "video_box.png"
    r = _run(files["video"], "--object", "red circle", "--model", files["trained"], "--params", PARAMS, "--out", out)
    assert r.exit_code == 0, r.output
    assert f"video: {VT} frames of {VW} × {VH}; frames 0, 2, 3, 5 pooled (locvlm.video.frames 4); drawn on frame 3" \
        in r.stdout
    text, box = _located(r.stdout)
    assert text == "[8, 16, 40, 48]" and box == pytest.approx(decode_box(text, VW, VH, "ivb", 64))
    assert box == (8.0, 12.0, 40.0, 36.0)
    png = _png(out)
    assert png.shape == (VH, VW, 3)
    _box_pixels(png, box)
    inside = png[box_slice(box)]
    assert abs(int(np.median(inside)) - 90) <= 6  # frame 3 of the clip (grey 30 · 3), MP4's loss aside


def box_slice(box: tuple[float, ...]) -> tuple[slice, slice]:
    x1, y1, x2, y2 = (round(v) for v in box)
    return slice(y1 + 2, y2 - 2), slice(x1 + 2, x2 - 2)


def test_describe_asks_revloc_about_a_box_in_pixels(files) -> None:
    out = files["root"] / "described.png"
    r = _run(files["image"], "--describe", "10,15,50,45", "--model", files["trained"], "--params", PARAMS,
             "--out", out)
    assert r.exit_code == 0, r.output
    assert "box: (10.0, 15.0, 50.0, 45.0) px on the 80 × 60 frame = [8, 16, 40, 48] (ivb, 64 bins, box)" in r.stdout
    assert "question: Describe the object located at [8, 16, 40, 48]?" in r.stdout
    assert "answer: There is a red circle." in r.stdout
    _box_pixels(_png(out), BOX_PX)


def test_an_answer_the_codec_cannot_parse_is_printed_raw_with_no_box(files) -> None:
    out = files["root"] / "untrained.png"
    r = _run(files["image"], "--object", "blue star", "--model", files["untrained"], "--params", PARAMS, "--out", out)
    assert r.exit_code == 0, r.output
    answer = re.search(r"^answer: (.*)$", r.stdout, re.M).group(1)
    with pytest.raises(ValueError):
        decode_box(answer, W, H, "ivb", 64)  # the untrained model's answer is no box
    assert "no box: the answer does not parse (IVB box: expected one bracketed list" in r.stdout
    assert "wrote" in r.stdout and "(no box drawn)" in r.stdout
    assert np.array_equal(_png(out), _png(files["image"]))  # the frame alone: no box


def test_a_llava_tier_folder_runs_through_the_same_command(files) -> None:
    from locvlm_tiny import ANSWERS, QUESTIONS, write_tiny_llava

    from pipeline.locvlm.modeling_locvlm import LocVLM
    from pipeline.locvlm.tokenizer import train_tokenizer

    root = files["root"]
    write_tiny_llava(root / "hf", train_tokenizer([f"{q} {a}" for q, a in zip(QUESTIONS, ANSWERS, strict=True)] * 5,
                                                  300))
    LocVLM.from_llava(root / "hf").save_pretrained(root / "llava_tier")  # as stage locvlm saves a paper-tier arm
    r = _run(files["video"], "--object", "red circle", "--model", root / "llava_tier", "--params", PARAMS)
    assert r.exit_code == 0, r.output
    assert "question: Where is the object described red circle" in r.stdout and "answer: " in r.stdout
    assert "no box: the answer does not parse" in r.stdout or _located(r.stdout)


def test_a_known_codec_answer_decodes_to_its_pixels_and_is_drawn() -> None:
    s = load_settings(PARAMS)
    box = (12.0, 6.0, 52.0, 33.0)
    found = read_location(LOCPRED_TARGET.format(loc=encode_box(box, W, H, s.codec, s.bins)), W, H, s)
    assert found.text == encode_box(box, W, H, "ivb", 64) and found.error is None
    assert found.coords == pytest.approx(box, abs=0.5 * W / 64)  # half an IVB bin
    frame = np.zeros((H, W, 3), np.uint8)
    drawn = draw(frame, found.coords)
    assert drawn.shape == frame.shape and not frame.any()  # a copy
    _box_pixels(drawn, found.coords)
    point = s.__class__(**{**s.__dict__, "form": "point"})
    found = read_location(LOCPRED_TARGET.format(loc=encode_point((40, 30), W, H, "ivb", 64)), W, H, point)
    assert found.coords == pytest.approx((40, 30)) and (draw(frame, found.coords)[30, 40] == RED).all()
    absent = read_location(NEGPRED_TARGET, W, H, s)
    assert absent.coords is None and "expected one bracketed list" in absent.error


def _bad(args: list, match: str, written: Path | None = None) -> None:
    r = _run(*args)
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert match in lines[0], lines[0]
    assert r.stdout == ""
    if written is not None:
        assert not written.exists()


def test_bad_inputs_are_one_line_exit_2_and_write_nothing(files, tmp_path: Path) -> None:
    out, model = tmp_path / "out.png", files["trained"]
    ok = ["--model", model, "--params", PARAMS, "--out", out]
    (tmp_path / "bad.png").write_bytes(b"not a png")
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    _bad([tmp_path / "none.png", "--object", "red circle", *ok], "image file not found", out)
    _bad([tmp_path / "bad.png", "--object", "red circle", *ok], "cannot read as an image", out)
    _bad([tmp_path / "none.mp4", "--object", "red circle", *ok], "video file not found", out)
    _bad([tmp_path / "bad.mp4", "--object", "red circle", *ok], "cannot open as a video", out)
    _bad([files["image"], "--object", "  ", *ok], "the object name is empty", out)
    _bad([files["image"], *ok], "the object name is empty", out)
    _bad([files["image"], "--object", "red circle", "--describe", "1,2,3,4", *ok], "not both", out)
    _bad([files["image"], "--object", "red circle", "--wording", "5", *ok], "LocPred has 5 question templates", out)
    _bad([files["image"], "--describe", "1,2,3,4", "--wording", "3", *ok], "RevLoc has 3 question templates", out)
    _bad([files["image"], "--describe", "10,20,forty", *ok], "not a box; give x1,y1,x2,y2 in pixels", out)
    _bad([files["image"], "--describe", "10,20,40", *ok], "not a box", out)
    _bad([files["image"], "--describe", "10,20,90,50", *ok], "inside the 80 × 60 frame", out)
    _bad([files["image"], "--describe", "40,20,10,50", *ok], "x1 < x2", out)
    (tmp_path / "empty").mkdir()
    _bad([files["image"], "--object", "red circle", "--model", tmp_path / "empty", "--params", PARAMS,
          "--out", out], "not a LocVLM model folder (no locvlm.json)", out)
    _bad([files["image"], "--object", "red circle", "--model", tmp_path / "nothing", "--params", PARAMS,
          "--out", out], "no such model folder", out)
    _bad([files["image"], "--object", "red circle", "--model", model, "--params", tmp_path / "none.yaml",
          "--out", out], "none.yaml", out)
    out.write_bytes(b"someone's file")
    _bad([files["image"], "--object", "red circle", *ok], "exists and was not written by `langvideo locate`")
    assert out.read_bytes() == b"someone's file"
    _bad([files["image"], "--object", "red circle", "--model", model, "--params", PARAMS, "--out", tmp_path],
         "is a folder")
