"""System 2's forecast for one image and instruction (`langvideo forecast`, §6.2.2): the image made the square
camera frame the closed loop gives System 2 (demos.resolution), one call of the loop's own policies.system2_call,
and the forecast resized back to the image with its vectors rescaled per axis."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.errors import ArtifactError, one_line
from pipeline.langtomo.modeling_system2 import CONFIG, System2
from pipeline.langtomo.policies import system2_call


def system2_folder(model_dir: Path) -> Path:
    """The System 2 folder of `model_dir`: stage langtomo's models folder (its system2/) or a System 2 folder
    itself; a one-line error for a folder of another kind (checked before anything loads)."""
    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise ArtifactError(f"{model_dir}: no such folder; give stage langtomo's models folder (`make repro` writes "
                            "models/langtomo) or a System 2 folder")
    for folder in (model_dir / "system2", model_dir):
        if (folder / CONFIG).is_file() and (folder / "unet").is_dir():
            return folder
    raise ArtifactError(f"{model_dir}: no System 2 model in it (neither system2/{CONFIG} and system2/unet/ nor "
                        f"{CONFIG} and unet/); give stage langtomo's folder (models/langtomo) or run `dvc repro "
                        "langtomo`")


def text_dim(folder: Path) -> int:
    """The instruction-embedding size a System 2 folder was trained with (read before anything loads)."""
    path = Path(folder) / CONFIG
    try:
        return int(json.loads(path.read_text())["text_dim"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArtifactError(f"{path}: not a System 2 config ({one_line(exc)}); run `dvc repro langtomo`") from None


def resize_flow(flow: np.ndarray, height: int, width: int) -> np.ndarray:
    """(h, w, 2) px -> (height, width, 2) float32 px: bilinear, each component scaled with its own axis."""
    h, w = flow.shape[:2]
    flow = np.asarray(flow, np.float32)
    if (h, w) == (height, width):
        return flow
    out = cv2.resize(flow, (width, height), interpolation=cv2.INTER_LINEAR)
    return (out * np.array([width / w, height / h], np.float32)).astype(np.float32)


def as_frame(image: np.ndarray, side: int) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 as a side × side camera frame (area-resized; the frame itself when it is one)."""
    if image.shape[:2] == (side, side):
        return np.ascontiguousarray(image)
    return cv2.resize(image, (side, side), interpolation=cv2.INTER_AREA)


def forecast_image(model: System2, image: np.ndarray, text: np.ndarray, frame_side: int, seed: int,
                   prev: np.ndarray | None = None, steps: int | None = None) -> np.ndarray:
    """The forecast motion (H, W, 2) float32 px at the image's size from an RGB image (H, W, 3) uint8 and the
    instruction embedding (D,): prev None is a first call (the previous motion per the model's first_prev), else
    the last forecast (H, W, 2) px, which the call reverses into the previous motion; one generator of `seed`."""
    h, w = image.shape[:2]
    last = None if prev is None else [resize_flow(prev, frame_side, frame_side)]
    text_t = torch.from_numpy(np.asarray(text, np.float32))[None]
    flow = system2_call(model, [as_frame(image, frame_side)], last, text_t, [torch.Generator().manual_seed(seed)],
                        steps=steps)[0]
    return resize_flow(flow, h, w)
