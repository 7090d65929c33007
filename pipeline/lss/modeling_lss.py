"""The LSS video encoder (thesis §3.2.1): the image tower with factorized space-time attention whose temporal parts
start at zero, frozen text classifiers, and the teacher–student pair of the self-distillation."""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.losses import UniformPrior, concept_scores


class TemporalAttention(nn.Module):
    """Attention over time at every token position (the "time" half of divided space-time attention). Its output
    projection starts at zero, so at step 0 it adds nothing and every frame is encoded as the image tower does."""

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        nn.init.zeros_(self.attn.out_proj.weight)
        nn.init.zeros_(self.attn.out_proj.bias)

    def forward(self, x: Tensor, frames: int) -> Tensor:
        bt, n, d = x.shape
        y = x.reshape(bt // frames, frames, n, d).transpose(1, 2).reshape(-1, frames, d)  # (B·N, T, D)
        h = self.norm(y)
        y = y + self.attn(h, h, h, need_weights=False)[0]
        return y.reshape(bt // frames, n, frames, d).transpose(1, 2).reshape(bt, n, d)


class VideoEncoder(nn.Module):
    """clip (B, T, 3, H, W) in [0, 1] -> f (B, d): in every block, temporal attention, then the tower's own
    (spatial) block; each frame keeps its own class token, and f is the mean of the per-frame pooled features —
    so with the zero-initialised temporal parts (and time embedding) f equals the mean of the image features."""

    def __init__(self, tower: ImageTower, num_frames: int) -> None:
        super().__init__()
        self.tower = tower
        tower.logit_scale.requires_grad_(False)  # the image–text temperature plays no part in self-distillation
        visual = tower.visual
        width = visual.conv1.out_channels
        blocks = visual.transformer.resblocks
        heads = blocks[0].attn.num_heads
        self.temporal = nn.ModuleList(TemporalAttention(width, heads) for _ in blocks)
        self.time_embedding = nn.Parameter(torch.zeros(num_frames, 1, width))

    def forward(self, clip: Tensor) -> Tensor:
        b, t = clip.shape[:2]
        visual = self.tower.visual
        x = visual._embeds(self.tower.prepare(clip.flatten(0, 1)))
        x = x + self.time_embedding[:t].repeat(b, 1, 1)
        for temporal, block in zip(self.temporal, visual.transformer.resblocks, strict=True):
            x = block(temporal(x, t))
        pooled, _ = visual._pool(x)
        if visual.proj is not None:
            pooled = pooled @ visual.proj
        return pooled.reshape(b, t, -1).mean(dim=1)


MAX_LOGIT_SCALE = 100.0  # CLIP's clamp, which the itp stage's training applies too


def tower_logit_scale(tower: ImageTower) -> float:
    """The image tower's learned image–text logit scale exp(t), clamped at 100 as in its training."""
    return min(float(tower.logit_scale.detach().exp()), MAX_LOGIT_SCALE)


class TextClassifier(nn.Module):
    """§3.2.3: a linear layer with no bias whose rows are the unit-norm concept vectors, frozen (no gradient),
    times the logit scale s (Text4Vis's classifier, [274]): scores s · cos(f, b_k)."""

    def __init__(self, basis: Tensor, scale: float = 1.0) -> None:
        super().__init__()
        self.register_buffer("basis", F.normalize(basis.float(), dim=-1))
        self.register_buffer("scale", torch.tensor(float(scale)))

    @property
    def n(self) -> int:
        return self.basis.shape[0]

    def forward(self, features: Tensor) -> Tensor:
        return self.scale * concept_scores(features, self.basis)


class LSSModel(nn.Module):
    """Student (trained) and EMA teacher video encoders, the category and description text classifiers and one
    uniform prior per space. forward(view1, view2) -> teacher scores of view 1 and student scores of view 2, both
    already multiplied by the logit scale, so every distribution made from them (eqs 3.4–3.10, the collapse
    entropy) sees the same scaled scores."""

    def __init__(self, encoder: VideoEncoder, category: Tensor, description: Tensor, tau: float = 0.5,
                 logit_scale: float = 1.0) -> None:
        super().__init__()
        self.student = encoder
        self.teacher = copy.deepcopy(encoder).requires_grad_(False)
        self.category = TextClassifier(category, logit_scale)
        self.description = TextClassifier(description, logit_scale)
        self.prior_category = UniformPrior(self.category.n, tau)
        self.prior_description = UniformPrior(self.description.n, tau)

    def forward(self, view1: Tensor, view2: Tensor) -> dict[str, Tensor]:
        with torch.no_grad():
            f1 = self.teacher(view1)
        f2 = self.student(view2)
        return {"teacher_c": self.category(f1), "teacher_d": self.description(f1),
                "student_c": self.category(f2), "student_d": self.description(f2)}

    @torch.no_grad()
    def momentum_update(self, momentum: float) -> None:
        """θ_teacher ← m·θ_teacher + (1 − m)·θ_student after every optimiser step (§3.3)."""
        for t, s in zip(self.teacher.parameters(), self.student.parameters(), strict=True):
            t.mul_(momentum).add_(s.detach(), alpha=1.0 - momentum)


class DINOHead(nn.Module):
    """SVT's projection head: a 3-layer MLP, an L2-normalised bottleneck and weight-normalised prototypes."""

    def __init__(self, dim: int, hidden: int = 256, bottleneck: int = 64, prototypes: int = 256) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(),
                                 nn.Linear(hidden, bottleneck))
        self.prototypes = nn.utils.parametrizations.weight_norm(nn.Linear(bottleneck, prototypes, bias=False))

    def forward(self, x: Tensor) -> Tensor:
        return self.prototypes(F.normalize(self.mlp(x), dim=-1))


class SVTModel(nn.Module):
    """The SVT§ baseline (Table 3.4): SVT's self-distillation with a DINO head on the same video encoder and
    initialisation, no concept space; its centre is a running mean of the teacher's outputs."""

    def __init__(self, encoder: VideoEncoder, dim: int, center_momentum: float = 0.9) -> None:
        super().__init__()
        self.student = nn.ModuleDict({"encoder": encoder, "head": DINOHead(dim)})
        self.teacher = copy.deepcopy(self.student).requires_grad_(False)
        self.center_momentum = center_momentum
        self.register_buffer("center", torch.zeros(1, self.student["head"].prototypes.out_features))

    def forward(self, view1: Tensor, view2: Tensor) -> dict[str, Tensor]:
        with torch.no_grad():
            t = self.teacher["head"](self.teacher["encoder"](view1))
        s = self.student["head"](self.student["encoder"](view2))
        return {"teacher": t, "student": s}

    @torch.no_grad()
    def update_center(self, teacher_logits: Tensor) -> None:
        m = self.center_momentum
        self.center.mul_(m).add_(teacher_logits.float().mean(0, keepdim=True), alpha=1 - m)

    @torch.no_grad()
    def momentum_update(self, momentum: float) -> None:
        for t, s in zip(self.teacher.parameters(), self.student.parameters(), strict=True):
            t.mul_(momentum).add_(s.detach(), alpha=1.0 - momentum)
