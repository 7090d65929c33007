"""RAFT's sequence loss over the GRU updates (RAFT eq. 7, docs/design.md §6 Flow: γ = 0.8)."""

from __future__ import annotations

import torch
from torch import Tensor


def sequence_loss(preds: list[Tensor], flow_gt: Tensor, valid: Tensor, gamma: float = 0.8) -> Tensor:
    """L = Σ_i γ^(N−i) · mean over valid pixels of ‖f_gt − f_i‖₁, for the N predictions f_1 … f_N.

    preds: N tensors (B, 2, H, W); flow_gt: (B, 2, H, W); valid: (B, H, W) with 1 where the flow is defined.
    """
    n = len(preds)
    weights = gamma ** torch.arange(n - 1, -1, -1, dtype=flow_gt.dtype, device=flow_gt.device)
    valid = valid.to(flow_gt.dtype)
    # choice: L1 summed over (dx, dy) and averaged over valid pixels only (RAFT averages over all pixels)
    l1 = (torch.stack(preds).float() - flow_gt).abs().sum(dim=2)  # (N, B, H, W)
    per_update = (l1 * valid).sum(dim=(1, 2, 3)) / valid.sum().clamp(min=1.0)
    return (weights * per_update).sum()


def mean_epe(flow: Tensor, flow_gt: Tensor, valid: Tensor) -> Tensor:
    """Mean end-point error ‖f − f_gt‖₂ over valid pixels (a logging metric)."""
    epe = (flow.float() - flow_gt).norm(dim=1)
    valid = valid.to(epe.dtype)
    return (epe * valid).sum() / valid.sum().clamp(min=1.0)
