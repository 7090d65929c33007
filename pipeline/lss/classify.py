"""LSS zero-shot classification (§3.2.3, §3.3): the text classifier the stage builds from class names (the label
prompt around each name, the tower's text encoder, the stage's logit scale), and the saved student video encoder
(stage.save_video_encoder's folder) checked and read back, for `langvideo classify`."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open

from pipeline.errors import ArtifactError, one_line
from pipeline.io import load_safetensors
from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.evaluate import video_features
from pipeline.lss.modeling_lss import TextClassifier, VideoEncoder, tower_logit_scale
from pipeline.lss.params import EvalConfig, ObjectiveConfig

CONFIG, WEIGHTS = "config.json", "model.safetensors"
HINT = "give the folder stage lss writes (models/lss: dvc repro lss), or a paper-tier one"


def label_classes(text: Any, prompt: str, labels: Sequence[str]) -> torch.Tensor:
    """(K, d) class embeddings: each label in the label prompt (concepts.prompt), encoded by the text encoder."""
    return torch.from_numpy(text.encode([prompt.format(label=lab) for lab in labels]))


def classifier_scale(objective: ObjectiveConfig, tower: ImageTower) -> float:
    """§3.2.3: the text classifier's scale (Text4Vis's, [274]): the tower's own, or a number (1: raw cosines)."""
    return tower_logit_scale(tower) if objective.logit_scale == "tower" else float(objective.logit_scale)


def read_encoder_config(folder: Path) -> dict[str, Any]:
    """config.json of a saved LSS video encoder ({"tower": the image tower's config, "frames": T}), checked with its
    weights file's header (the student's time embedding) without loading any weights."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ArtifactError(f"{folder}: no such model folder; {HINT}")
    path = folder / CONFIG
    if not path.is_file():
        raise ArtifactError(f"{folder}: no {CONFIG}, so not an LSS video encoder folder; {HINT}")
    try:
        config = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{path}: unreadable ({one_line(exc)}); {HINT}") from None
    if isinstance(config, dict) and "embed_dim" in config and "text" in config:
        raise ArtifactError(f"{folder}: an image tower folder (stage itp), not an LSS video encoder; {HINT}")
    tower, frames = (config.get("tower"), config.get("frames")) if isinstance(config, dict) else (None, None)
    if not isinstance(tower, dict) or not {"embed_dim", "text"} <= tower.keys() or \
            not isinstance(frames, int) or isinstance(frames, bool) or frames < 1:
        raise ArtifactError(f"{path}: not an LSS video encoder's config (it names the tower and the frames); {HINT}")
    weights = folder / WEIGHTS
    try:
        with safe_open(str(weights), "pt") as f:
            keys = set(f.keys())
    except (SafetensorError, OSError) as exc:
        raise ArtifactError(f"{weights}: missing or unreadable ({one_line(exc)}); {HINT}") from None
    if "time_embedding" not in keys:
        raise ArtifactError(f"{weights}: no time_embedding, so not an LSS video encoder's weights; {HINT}")
    return config


def load_video_encoder(folder: Path) -> VideoEncoder:
    """The student save_video_encoder wrote, in eval mode on the CPU."""
    folder = Path(folder)
    config = read_encoder_config(folder)
    tower_cfg = config["tower"]
    if tower_cfg.get("kind") == "open_clip":  # the architecture by name, the weights from the folder (as itp's)
        import open_clip

        tower = ImageTower(tower_cfg, visual=open_clip.create_model(tower_cfg["open_clip_model"]).visual)
    else:
        tower = ImageTower(tower_cfg)
    encoder = VideoEncoder(tower, config["frames"])
    try:
        encoder.load_state_dict(load_safetensors(folder / WEIGHTS, HINT))
    except RuntimeError as exc:
        raise ArtifactError(f"{folder / WEIGHTS}: does not match its {CONFIG} ({one_line(exc)}); {HINT}") from None
    return encoder.eval()


def label_probabilities(encoder: VideoEncoder, clip: np.ndarray, classes: torch.Tensor, scale: float,
                        cfg: EvalConfig) -> torch.Tensor:
    """(K,) float64 softmax of the text classifier's scores of one video (F, H, W, 3): video_features' frames ×
    crops protocol (§3.3), the classifier zero-shot scoring argmaxes."""
    scores = TextClassifier(classes, scale)(video_features(encoder, clip[None], cfg))[0]
    return torch.softmax(scores.double(), dim=0)
