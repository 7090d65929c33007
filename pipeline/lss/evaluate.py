"""LSS evaluation (§3.3, §3.5.2): video features over uniformly spaced frames and 3 spatial crops, zero-shot
classification with a text classifier, linear probing of the frozen encoder, text-to-video retrieval."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pipeline.data.videos import to_float
from pipeline.lss.modeling_lss import TextClassifier
from pipeline.lss.params import EvalConfig
from pipeline.train.optim import warmup_cosine


def crops(clip: torch.Tensor, count: int, fraction: float) -> list[torch.Tensor]:
    """1 centre crop, or 3 crops along the longer side (left, centre, right; square frames: along the width)."""
    h, w = clip.shape[-2:]
    side = round(min(h, w) * (fraction if count == 3 else 1.0))
    top = (h - side) // 2
    lefts = [(w - side) // 2] if count == 1 else [0, (w - side) // 2, w - side]
    return [clip[..., top:top + side, left:left + side] for left in lefts]


@torch.no_grad()
def video_features(encoder: nn.Module, frames: np.ndarray, cfg: EvalConfig, centre_frame: bool = False,
                   batch: int = 16) -> torch.Tensor:
    """Unit-norm features (N, d) of videos (N, F, H, W, 3): cfg.frames uniformly spaced frames (or the centre
    frame alone), the encoder's outputs averaged over cfg.crops crops before normalisation (§3.3)."""
    encoder.eval()
    device = next(encoder.parameters()).device
    n_frames = frames.shape[1]
    idx = [n_frames // 2] if centre_frame else np.round(np.linspace(0, n_frames - 1, cfg.frames)).astype(int)
    out = []
    for start in range(0, len(frames), batch):
        clip = to_float(frames[start:start + batch][:, idx]).to(device)
        views = crops(clip, cfg.crops, cfg.crop_fraction)
        out.append(F.normalize(torch.stack([encoder(v).float() for v in views]).mean(0), dim=-1).cpu())
    return torch.cat(out)


def zero_shot_correct(features: torch.Tensor, class_embeddings: torch.Tensor, labels: torch.Tensor,
                      logit_scale: float = 1.0) -> torch.Tensor:
    """Per video, whether the text classifier of the class embeddings (CLIP-style zero-shot, §3.3) is right: argmax
    of the scaled cosine scores, the same TextClassifier (and scale) that training's distributions come from."""
    return TextClassifier(class_embeddings, logit_scale)(features).argmax(1) == labels


def zero_shot_accuracy(features: torch.Tensor, class_embeddings: torch.Tensor, labels: torch.Tensor,
                       logit_scale: float = 1.0) -> float:
    """Top-1 of zero_shot_correct: the share of videos it gets right."""
    return float(zero_shot_correct(features, class_embeddings, labels, logit_scale).float().mean())


def linear_probe(train_x: torch.Tensor, train_y: torch.Tensor, test_x: torch.Tensor, test_y: torch.Tensor,
                 num_classes: int, cfg: EvalConfig, seed: int) -> float:
    """A linear layer on frozen features, full-batch AdamW with cosine decay (§3.3); held-out top-1."""
    # features standardised by the training set's mean and std (a non-affine BatchNorm before the layer, as in
    # MAE's probe): unit-norm tower features differ in small directions that plain SGD on raw inputs barely moves
    mean, std = train_x.mean(0), train_x.std(0).clamp_min(1e-6)
    train_x, test_x = (train_x - mean) / std, (test_x - mean) / std
    g = torch.Generator().manual_seed(seed)
    probe = nn.Linear(train_x.shape[1], num_classes)
    with torch.no_grad():
        probe.weight.copy_(torch.randn(probe.weight.shape, generator=g) * 0.01)
        probe.bias.zero_()
    opt = torch.optim.AdamW(probe.parameters(), lr=cfg.probe_lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: warmup_cosine(s, 0, cfg.probe_steps))
    with torch.enable_grad():
        for _ in range(cfg.probe_steps):
            loss = F.cross_entropy(probe(train_x), train_y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    with torch.no_grad():
        return float((probe(test_x).argmax(1) == test_y).float().mean())


def retrieval_recall(text: torch.Tensor, videos: torch.Tensor, ks: tuple[int, ...] = (1, 5, 10)) -> dict[str, float]:
    """Text-to-video R@k: caption i's own video i ranked among all videos by cosine similarity."""
    sims = F.normalize(text, dim=-1) @ videos.T
    rank = (sims > sims.diag()[:, None]).sum(1)  # videos scored above the true one
    return {f"r{k}": float((rank < k).float().mean()) for k in ks}
