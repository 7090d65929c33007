"""What every inference command shares: a user's image or video read as RGB frames (one error line when it is
missing or unreadable) and an output file written atomically that replaces only a file the same command wrote
(a hidden `.<name>.langvideo` note beside it names the command)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import ArtifactError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: image file not found; check the path")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ArtifactError(f"{path}: cannot read as an image (corrupt or unsupported format); give a PNG or JPEG")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_frames(path: Path, max_side: int = 0) -> np.ndarray:
    """(T, H, W, 3) uint8 RGB: an image file (by its suffix) as one frame, else every frame of a video file."""
    from pipeline.flow.video import read_video

    path = Path(path)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return read_image(path)[None]
    return read_video(path, max_side)[0]


def _note(path: Path) -> Path:
    return path.with_name(f".{path.name}.langvideo")


def check_output(path: Path, command: str) -> None:
    """Refuse, in one line, an output path holding a file this command did not write (call it before any model
    loads); a missing path, or one the same command wrote before, is fine."""
    path = Path(path)
    if path.is_dir():
        raise ArtifactError(f"{path}: is a folder; `langvideo {command} --out` writes a file, so give a file path")
    if path.exists() or path.is_symlink():
        note = _note(path)
        if not note.is_file() or note.read_text().strip() != command:
            raise ArtifactError(f"{path}: exists and was not written by `langvideo {command}`; it is left untouched: "
                                "give a new path, or delete the file yourself")


@contextmanager
def output_file(path: Path, command: str) -> Iterator[Path]:
    """Yield a temporary path (same suffix: writers such as OpenCV and numpy pick the format by it) that replaces
    `path` when the block ends without error, with the note that lets the same command replace it again."""
    path = Path(path)
    check_output(path, command)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        if not tmp.is_file():
            raise ArtifactError(f"{path}: `langvideo {command}` wrote nothing; this is a bug, please report it")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _note(path).write_text(command + "\n")
