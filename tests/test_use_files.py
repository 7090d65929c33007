"""The inference commands' shared files: an image or a video read as RGB frames, one error line for a missing or
unreadable one, and an output file that replaces only what the same command wrote."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.errors import ArtifactError
from pipeline.use.files import check_output, output_file, read_frames, read_image


def test_an_image_and_a_video_read_as_rgb_frames(tmp_path: Path) -> None:
    rgb = np.zeros((12, 16, 3), np.uint8)
    rgb[..., 0] = 200  # red
    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert np.array_equal(read_image(tmp_path / "a.png"), rgb)
    assert read_frames(tmp_path / "a.png").shape == (1, 12, 16, 3)
    writer = cv2.VideoWriter(str(tmp_path / "v.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 8, (16, 16))
    for t in range(5):
        writer.write(np.full((16, 16, 3), 40 * t, np.uint8))
    writer.release()
    frames = read_frames(tmp_path / "v.mp4")
    assert frames.shape == (5, 16, 16, 3) and frames[4].mean() > frames[0].mean()


def test_a_missing_or_unreadable_input_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match="image file not found"):
        read_image(tmp_path / "none.png")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ArtifactError, match="cannot read as an image") as err:
        read_frames(tmp_path / "bad.png")
    assert "\n" not in str(err.value)
    with pytest.raises(ArtifactError, match="video file not found"):
        read_frames(tmp_path / "none.mp4")


def test_an_output_replaces_only_what_the_same_command_wrote(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "box.png"
    with output_file(out, "locate") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == out.parent
        tmp.write_bytes(b"one")
    assert out.read_bytes() == b"one" and sorted(p.name for p in out.parent.iterdir()) == [".box.png.langvideo",
                                                                                          "box.png"]
    with output_file(out, "locate") as tmp:  # its own file: replaced
        tmp.write_bytes(b"two")
    assert out.read_bytes() == b"two"
    with pytest.raises(ArtifactError, match="not written by `langvideo forecast`"):
        check_output(out, "forecast")
    mine = tmp_path / "mine.png"
    mine.write_bytes(b"a user's file")
    with pytest.raises(ArtifactError, match="left untouched"):
        with output_file(mine, "locate") as tmp:
            tmp.write_bytes(b"x")
    assert mine.read_bytes() == b"a user's file"
    with pytest.raises(ArtifactError, match="is a folder"):
        check_output(tmp_path, "locate")


def test_a_failed_write_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "f.npy"
    with pytest.raises(RuntimeError):
        with output_file(out, "forecast") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("the model failed")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ArtifactError, match="wrote nothing"):
        with output_file(out, "forecast"):
            pass
    assert list(tmp_path.iterdir()) == []
