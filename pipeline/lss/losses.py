"""The LSS objectives (thesis §3.2.3–§3.2.5, eqs 3.3–3.11) and the DINO loss of the SVT§ baseline."""

from __future__ import annotations

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn


def concept_scores(features: Tensor, basis: Tensor) -> Tensor:
    """Eq 3.3: f̃ = b · f/‖f‖ — cosine similarities (B, n) to the unit-norm basis rows (n, d) (the printed
    squared norm read as L2 normalisation, as in eq 3.1)."""
    return F.normalize(features, dim=-1) @ basis.T


def significance_weight(teacher_scores: Tensor, lambda_teacher: float = 0.1) -> Tensor:
    """Eq 3.5: w_s = max_k f̂1[k], the peak of the sharpened teacher distribution (B,); no gradient."""
    return F.softmax(teacher_scores.detach().float() / lambda_teacher, dim=-1).max(dim=-1).values


def concept_distillation_loss(teacher_scores: Tensor, student_scores: Tensor, lambda_teacher: float = 0.1,
                              lambda_student: float = 1.0, weighted: bool = True) -> Tensor:
    """Eq 3.6, batch mean: −w_s Σ_j f̂1[j] log f̂2[j], with f̂ the softmax of eq 3.4 at temperature λ1 (teacher,
    no gradient) and λ2 (student); weighted=False drops w_s (Table 3.6, right)."""
    target = F.softmax(teacher_scores.detach().float() / lambda_teacher, dim=-1)
    log_student = F.log_softmax(student_scores.float() / lambda_student, dim=-1)
    cross_entropy = -(target * log_student).sum(dim=-1)
    if weighted:
        cross_entropy = target.max(dim=-1).values * cross_entropy
    return cross_entropy.mean()


def concept_alignment_loss(teacher_category: Tensor, student_category: Tensor, teacher_description: Tensor,
                           student_description: Tensor, lambda_teacher: float = 0.1, lambda_student: float = 1.0,
                           weighted: bool = True) -> Tensor:
    """Eq 3.10: L_CA = L_CD(f̃1^C, f̃2^D) + L_CD(f̃1^D, f̃2^C), across the two spaces' one-to-one bases."""
    kw = {"lambda_teacher": lambda_teacher, "lambda_student": lambda_student, "weighted": weighted}
    return (concept_distillation_loss(teacher_category, student_description, **kw)
            + concept_distillation_loss(teacher_description, student_category, **kw))


class UniformPrior(nn.Module):
    """Eqs 3.8–3.9: f̂_MA = τ·mean_batch(f̂2) + (1−τ)·f̂_MA and L_UP = −(1/n) Σ_j log f̂_MA[j]. The history
    (a buffer, starting uniform) is detached, so gradient flows only through this batch's τ·mean(f̂2)."""

    def __init__(self, n: int, tau: float = 0.5) -> None:
        super().__init__()
        self.n, self.tau = n, tau
        self.register_buffer("history", torch.full((n,), 1.0 / n))

    def forward(self, student_scores: Tensor, lambda_student: float = 1.0) -> Tensor:
        mean = F.softmax(student_scores.float() / lambda_student, dim=-1).mean(dim=0)
        moving = self.tau * mean + (1.0 - self.tau) * self.history
        global_mean = mean.detach()
        if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
            # under torchrun the history averages every rank's batch, so all ranks keep one history
            dist.all_reduce(global_mean)
            global_mean /= dist.get_world_size()
        self.history.copy_(self.tau * global_mean + (1.0 - self.tau) * self.history)
        return -torch.log(moving).mean()


def dino_loss(teacher_logits: Tensor, student_logits: Tensor, center: Tensor, teacher_temp: float = 0.04,
              student_temp: float = 0.1) -> Tensor:
    """SVT's (DINO's) cross-entropy between the centred, sharpened teacher and the student, batch mean."""
    target = F.softmax((teacher_logits.detach().float() - center) / teacher_temp, dim=-1)
    return -(target * F.log_softmax(student_logits.float() / student_temp, dim=-1)).sum(dim=-1).mean()


def mean_sharpened_distribution(scores: Tensor, lambda_teacher: float = 0.1) -> Tensor:
    """The collapse measure's distribution: the batch mean of eq 3.4's sharpened (λ1) softmax of the scores (n,)."""
    return F.softmax(scores.detach().float() / lambda_teacher, dim=-1).mean(dim=0)


def normalized_entropy(distribution: Tensor) -> float:
    """Entropy of a distribution over n concepts divided by log n: 1 is uniform, 0 a single concept."""
    p = distribution.double().clamp_min(1e-12)
    return float(-(p * p.log()).sum() / torch.log(torch.tensor(float(len(p)), dtype=torch.float64)))
