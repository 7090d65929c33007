"""The RAFT-style estimator: torchvision's RAFT with fewer correlation levels for 64 px frames (docs/design.md §6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.models.optical_flow import raft_large, raft_small
from torchvision.models.optical_flow.raft import CorrBlock, MaskPredictor

from pipeline.errors import ArtifactError, one_line
from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.io import load_safetensors, save_safetensors, write_json
from pipeline.train.device import autocast

CONFIG_NAME, WEIGHTS_NAME = "config.json", "model.safetensors"
HIDDEN = {"small": 96, "large": 128}  # GRU hidden sizes of raft_small / raft_large
# torchvision's own builders as RAFTConfig fields: raft_large has 4 levels, radius 4 and convex upsampling,
# raft_small 4 levels, radius 3 and bilinear upsampling
TORCHVISION = {"large": {"preset": "large", "corr_levels": 4, "corr_radius": 4, "convex_upsample": True},
               "small": {"preset": "small", "corr_levels": 4, "corr_radius": 3, "convex_upsample": False}}


def build_raft(config: RAFTConfig) -> nn.Module:
    """torchvision's builder with our correlation block (and optional convex upsampling) swapped in."""
    corr = CorrBlock(num_levels=config.corr_levels, radius=config.corr_radius)
    builder = raft_small if config.preset == "small" else raft_large
    # raft_large always has a mask predictor; raft_small only when convex_upsample asks for one
    mask = MaskPredictor(in_channels=HIDDEN["small"], hidden_size=128) if config.convex_upsample else None
    extra = {"mask_predictor": mask} if config.preset == "small" and mask is not None else {}
    return builder(weights=None, progress=False, corr_block=corr, **extra)


def _load_checked(path: Path) -> tuple[str, dict[str, Tensor]]:
    """The torchvision RAFT state dict saved at `path` and which model it fits ("large" or "small"); anything
    else is a one-line ArtifactError."""
    fix = "point flow.pretrained at a torchvision raft_large / raft_small state_dict (.pth) or set it to null"
    if not path.is_file():
        raise ArtifactError(f"{path}: pretrained RAFT weights not found; {fix}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # not a zip/pickle, or objects weights_only refuses: either way no state dict
        raise ArtifactError(f"{path}: not a torch.save file of tensors ({one_line(exc)}); {fix}") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, Tensor) for k, v in state.items()):
        raise ArtifactError(f"{path}: holds a {type(state).__name__}, not a state_dict of tensors; {fix}")
    misfits = {}
    for preset, builder in (("large", raft_large), ("small", raft_small)):
        with torch.device("meta"):  # shapes only: no memory, no initialisation
            expected = {k: v.shape for k, v in builder(weights=None, progress=False).state_dict().items()}
        missing = [k for k in expected if k not in state]
        unexpected = [k for k in state if k not in expected]
        resized = [f"{k} {tuple(state[k].shape)} vs {tuple(v)}" for k, v in expected.items()
                   if k in state and state[k].shape != v]
        if not (missing or unexpected or resized):
            return preset, state
        misfits[preset] = (len(missing) + len(unexpected) + len(resized),
                           f"missing {missing[:2]}, unexpected {unexpected[:2]}, shapes {resized[:1]}")
    closest = min(misfits, key=lambda p: misfits[p][0])
    raise ArtifactError(f"{path}: keys fit neither torchvision raft_large nor raft_small (closest raft_{closest}: "
                        f"{misfits[closest][1]}); {fix}")


class RAFTFlow(nn.Module):
    """uint8-range RGB pairs in, forward flow (dx, dy) in pixels out; one prediction per GRU update."""

    def __init__(self, config: RAFTConfig) -> None:
        super().__init__()
        self.config = config
        self.raft = build_raft(config)
        # choice: the flow head's last conv starts at zero, so the untrained model predicts no motion
        # (the commonest flow of static-camera scenes) instead of large random flows
        nn.init.zeros_(self.raft.update_block.flow_head.conv2.weight)
        nn.init.zeros_(self.raft.update_block.flow_head.conv2.bias)

    def forward(self, image1: Tensor, image2: Tensor, num_updates: int | None = None) -> list[Tensor]:
        """image1, image2: (B, 3, H, W) in [0, 255], H, W multiples of 8 -> one (B, 2, H, W) per update."""
        x1, x2 = image1.float() / 127.5 - 1.0, image2.float() / 127.5 - 1.0  # inputs scaled to [-1, 1] (§6)
        u = self.config.upscale
        if u == 1:
            return self.raft(x1, x2, num_flow_updates=num_updates or self.config.num_updates)
        # RAFT works on a 1/8 grid: enlarging small frames gives it a finer grid (and larger motions in
        # grid cells); the u×u block of enlarged pixels over each frame pixel averages to its flow, / u
        x1, x2 = (F.interpolate(x, scale_factor=u, mode="bilinear", align_corners=False) for x in (x1, x2))
        preds = self.raft(x1, x2, num_flow_updates=num_updates or self.config.num_updates)
        return [F.avg_pool2d(p, u) / u for p in preds]

    @torch.no_grad()
    def predict(self, frames1: np.ndarray, frames2: np.ndarray, batch_size: int = 16,
                bf16: bool = False) -> np.ndarray:
        """(B, H, W, 3) uint8 pairs -> (B, H, W, 2) float32 flow of the last update, any H and W; runs on the
        model's device (move it there first, e.g. make_estimator(..., device=))."""
        self.eval()
        device = next(self.parameters()).device
        b, h, w, _ = frames1.shape
        # replicate-pad up to a multiple of 8 and at least the pyramid's minimum side, then crop back
        m = self.config.multiple
        ph = max(-(-h // m) * m, self.config.min_size) - h
        pw = max(-(-w // m) * m, self.config.min_size) - w
        out = np.empty((b, h, w, 2), np.float32)
        for s in range(0, b, batch_size):
            pair = [torch.from_numpy(np.ascontiguousarray(f[s:s + batch_size])).to(device).permute(0, 3, 1, 2)
                    .float() for f in (frames1, frames2)]
            pair = [F.pad(x, (0, pw, 0, ph), mode="replicate") if ph or pw else x for x in pair]
            with autocast(device, bf16):
                flow = self(*pair)[-1]
            out[s:s + batch_size] = flow.float()[:, :, :h, :w].permute(0, 2, 3, 1).cpu().numpy()
        return out

    def save_pretrained(self, model_dir: str | Path) -> None:
        model_dir = Path(model_dir)
        write_json(model_dir / CONFIG_NAME, self.config.to_dict())
        save_safetensors(model_dir / WEIGHTS_NAME, self.state_dict(), metadata={"format": "pt"})

    @classmethod
    def from_pretrained(cls, model_dir: str | Path) -> RAFTFlow:
        model_dir = Path(model_dir)
        model = cls(RAFTConfig.from_json(model_dir / CONFIG_NAME))
        state = load_safetensors(model_dir / WEIGHTS_NAME)
        expected = model.state_dict()
        missing = [k for k in expected if k not in state]
        unexpected = [k for k in state if k not in expected]
        resized = [f"{k} {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in expected.items()
                   if k in state and state[k].shape != v.shape]
        if missing or unexpected or resized:  # checked here: load_state_dict would raise a multi-line traceback
            raise ArtifactError(f"{model_dir / WEIGHTS_NAME}: weights do not fit {CONFIG_NAME} "
                                f"(missing {missing[:3]}, unexpected {unexpected[:3]}, shapes {resized[:2]}); "
                                "the two files come from different models: retrain the flow model")
        model.load_state_dict(state)
        return model.eval()

    @classmethod
    def from_torchvision(cls, path: str | Path, num_updates: int = 12) -> RAFTFlow:
        """torchvision's raft_large or raft_small (told apart by the keys and shapes) from a local state_dict
        file, e.g. the downloaded Raft_Large_Weights.C_T_SKHT_V2 .pth; never downloads. The thesis's flow
        targets come from pretrained RAFT (§6.5.2). The config reproduces torchvision's builder exactly, so
        forward / predict run torchvision's network unchanged: frames scaled to [-1, 1] as its weights expect,
        `num_updates` GRU iterations, flow in pixels."""
        path = Path(path)
        preset, state = _load_checked(path)
        model = cls(RAFTConfig(num_updates=num_updates, **TORCHVISION[preset]))
        # predict replicate-pads H, W to a multiple of 8 and ≥ min_size (128: 4 levels) and crops back: no fake edges
        model.raft.load_state_dict(state)
        return model.eval()
