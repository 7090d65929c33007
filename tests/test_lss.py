"""LSS (thesis §3.2): each loss against a hand computation on the 3-concept toy space of Fig. 3.2 (run, swim,
walk), gradients, the EMA teacher, the step-0 identity of the video encoder, views, and a 2-process torchrun."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lss_tiny import TOWER, tiny_cfg, tiny_model
from safetensors.torch import load_file

from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.evaluate import crops, linear_probe, retrieval_recall, zero_shot_accuracy, zero_shot_correct
from pipeline.lss.losses import (
    UniformPrior,
    concept_alignment_loss,
    concept_distillation_loss,
    concept_scores,
    mean_sharpened_distribution,
    normalized_entropy,
    significance_weight,
)
from pipeline.lss.modeling_lss import MAX_LOGIT_SCALE, LSSModel, TextClassifier, VideoEncoder, tower_logit_scale
from pipeline.lss.params import EvalConfig, ViewsConfig
from pipeline.lss.stage import ROWS, lss_loss_fn
from pipeline.lss.views import interval_indices, view_batch_fn

ROOT = Path(__file__).resolve().parents[1]
# Fig. 3.2's toy space: concepts run, swim, walk; one video's teacher and student cosine scores
TEACHER = [0.3, 0.1, -0.2]
STUDENT = [0.2, 0.25, 0.0]


def _softmax(xs: list[float], temp: float) -> list[float]:
    e = [math.exp(x / temp) for x in xs]
    return [v / sum(e) for v in e]


def test_concept_scores_are_cosine_similarities_to_the_basis():
    basis = torch.eye(3)  # run, swim, walk as orthonormal concept vectors
    f = torch.tensor([[3.0, 4.0, 0.0]])
    assert torch.allclose(concept_scores(f, basis), torch.tensor([[0.6, 0.8, 0.0]]))


def test_significance_weight_is_the_peak_of_the_sharpened_teacher():
    p = _softmax(TEACHER, 0.1)  # exp(3), exp(1), exp(-2) normalised: 0.8756, 0.1185, 0.0059
    assert abs(p[0] - 0.875600) < 1e-5
    w = significance_weight(torch.tensor([TEACHER]), lambda_teacher=0.1)
    assert w.shape == (1,) and abs(float(w[0]) - p[0]) < 1e-6


def test_concept_distillation_loss_matches_eq_3_6_by_hand():
    p, q = _softmax(TEACHER, 0.1), _softmax(STUDENT, 1.0)
    ce = -sum(pi * math.log(qi) for pi, qi in zip(p, q, strict=True))  # = 1.04957
    t, s = torch.tensor([TEACHER]), torch.tensor([STUDENT])
    assert abs(float(concept_distillation_loss(t, s, weighted=False)) - ce) < 1e-5
    assert abs(float(concept_distillation_loss(t, s)) - max(p) * ce) < 1e-5  # w_s · CE = 0.91900
    assert abs(max(p) * ce - 0.919002) < 1e-5
    # batch mean over two videos
    t2, s2 = torch.tensor([TEACHER, STUDENT]), torch.tensor([STUDENT, TEACHER])
    p2, q2 = _softmax(STUDENT, 0.1), _softmax(TEACHER, 1.0)
    ce2 = -sum(pi * math.log(qi) for pi, qi in zip(p2, q2, strict=True))
    assert abs(float(concept_distillation_loss(t2, s2)) - (max(p) * ce + max(p2) * ce2) / 2) < 1e-5


def test_concept_alignment_crosses_the_two_spaces():
    tc, sc, td, sd = (torch.tensor([x]) for x in (TEACHER, STUDENT, [0.0, 0.2, 0.1], [0.1, -0.1, 0.3]))
    want = float(concept_distillation_loss(tc, sd) + concept_distillation_loss(td, sc))
    assert abs(float(concept_alignment_loss(tc, sc, td, sd)) - want) < 1e-6
    assert float(concept_alignment_loss(tc, sc, td, sd)) != pytest.approx(
        float(concept_distillation_loss(tc, sc) + concept_distillation_loss(td, sd)))


def test_uniform_prior_follows_eqs_3_8_and_3_9_and_keeps_a_detached_history():
    prior = UniformPrior(3, tau=0.5)
    assert torch.allclose(prior.history, torch.full((3,), 1 / 3))
    batch = torch.tensor([STUDENT, TEACHER], requires_grad=True)
    q1, q2 = _softmax(STUDENT, 1.0), _softmax(TEACHER, 1.0)
    mean = [(a + b) / 2 for a, b in zip(q1, q2, strict=True)]
    ma = [0.5 * m + 0.5 / 3 for m in mean]
    loss = prior(batch, lambda_student=1.0)
    assert abs(float(loss.detach()) - (-sum(math.log(v) for v in ma) / 3)) < 1e-6
    assert torch.allclose(prior.history, torch.tensor(ma), atol=1e-6) and not prior.history.requires_grad
    loss.backward()
    assert batch.grad is not None and prior.history.grad is None
    # the second call averages with the stored history, not with the uniform start
    ma2 = [0.5 * a + 0.5 * b for a, b in zip(q1, ma, strict=True)]
    assert abs(float(prior(torch.tensor([STUDENT]))) - (-sum(math.log(v) for v in ma2) / 3)) < 1e-6
    # a uniform moving average is the minimum: L_UP = log n
    assert abs(float(UniformPrior(3)(torch.zeros(4, 3))) - math.log(3)) < 1e-6


def test_eqs_3_4_to_3_9_at_logit_scale_100_by_hand():
    # §3.2.3 (Text4Vis's classifier): the scores are s · cos; at s = 100 the λ2 = 1 student is no longer near uniform
    s = 100.0
    t, st = torch.tensor([TEACHER]) * s, torch.tensor([STUDENT]) * s
    # teacher softmax(100 · T / 0.1) = softmax(300, 100, −200): 1 − e^−200 ≈ 1; student softmax(20, 25, 0)
    q = [math.exp(20 - 25) / (math.exp(-5) + 1 + math.exp(-25)), 1 / (math.exp(-5) + 1 + math.exp(-25)),
         math.exp(-25) / (math.exp(-5) + 1 + math.exp(-25))]
    assert float(significance_weight(t)) == pytest.approx(1.0, abs=1e-12)
    # eq 3.6: −w_s Σ p log q = −log q[run] = 5 + log(1 + e^−5 + e^−25) = 5.006715
    assert float(concept_distillation_loss(t, st)) == pytest.approx(-math.log(q[0]), abs=1e-5)
    assert -math.log(q[0]) == pytest.approx(5.006715, abs=1e-6)
    # eqs 3.8–3.9 on one batch from the uniform history: f_MA = 0.5 q + 0.5 / 3
    ma = [0.5 * v + 0.5 / 3 for v in q]
    assert float(UniformPrior(3)(st)) == pytest.approx(-sum(math.log(v) for v in ma) / 3, abs=1e-5)
    # at scale 1 the same student is near uniform and L_UP sits at log 3: the prior had nothing to push on
    assert float(UniformPrior(3)(st / s)) == pytest.approx(math.log(3), abs=2e-3)
    assert float(UniformPrior(3)(st)) > math.log(3) + 0.2  # 1.3247: a gradient to push with


def test_the_logit_scale_is_applied_once_and_every_distribution_sees_the_same_scaled_scores():
    model = tiny_model()
    scaled = LSSModel(model.student, model.category.basis, model.description.basis, logit_scale=100.0)
    f = torch.randn(5, TOWER["embed_dim"])
    cos = concept_scores(f, model.category.basis)
    assert torch.allclose(scaled.category(f), 100 * cos, atol=1e-5)  # once: not s² or s · s
    assert torch.allclose(model.category(f), cos)  # the default is 1 (raw cosines)
    clip = torch.rand(2, 2, 3, 32, 32)
    with torch.no_grad():
        out = scaled(clip, clip)
    # CD, w_s, UP and CA all read the forward's scores: the scaled teacher and student
    assert torch.allclose(out["teacher_c"], scaled.category(scaled.teacher(clip)), atol=1e-5)
    assert torch.allclose(out["student_d"], scaled.description(scaled.student(clip)), atol=1e-5)
    # the collapse entropy's distribution: softmax(s · cos / λ1) averaged over the batch
    want = torch.softmax(100 * cos / 0.1, dim=-1).mean(0)
    assert torch.allclose(mean_sharpened_distribution(scaled.category(f), 0.1), want, atol=1e-6)
    # zero-shot goes through the same TextClassifier and scale: its argmax of s · cos
    labels = (100 * cos).argmax(1)
    assert zero_shot_accuracy(f, model.category.basis, labels, logit_scale=100.0) == 1.0
    assert torch.equal(TextClassifier(model.category.basis, 100.0)(f).argmax(1), labels)


def test_the_tower_scale_is_its_learned_temperature_clamped_as_in_training():
    tower = ImageTower(TOWER)
    assert tower_logit_scale(tower) == pytest.approx(1 / 0.07, rel=1e-5)  # CLIP's initial exp(log(1 / 0.07))
    with torch.no_grad():
        tower.logit_scale.fill_(math.log(500.0))
    assert tower_logit_scale(tower) == MAX_LOGIT_SCALE == 100.0


def test_normalized_entropy():
    assert normalized_entropy(torch.full((5,), 0.2)) == pytest.approx(1.0)
    assert normalized_entropy(torch.tensor([1.0, 0.0, 0.0])) == pytest.approx(0.0, abs=1e-9)


def test_video_feature_at_step_0_is_the_mean_of_the_image_features():
    torch.manual_seed(0)
    tower = ImageTower(TOWER).eval()
    encoder = VideoEncoder(tower, num_frames=3).eval()
    clip = torch.rand(2, 3, 3, 32, 32)
    with torch.no_grad():
        per_frame = tower(clip.flatten(0, 1)).reshape(2, 3, -1).mean(1)
        assert torch.allclose(encoder(clip), per_frame, atol=1e-6)
    # the temporal parts exist and are trainable, and once they move the frames interact
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in encoder.temporal.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))
        moved = encoder(clip)
    assert not torch.allclose(moved, per_frame, atol=1e-4)


def test_no_gradient_reaches_the_text_classifier_or_the_history_and_the_teacher_follows_by_momentum():
    cfg = tiny_cfg()
    model = tiny_model()
    batch = view_batch_fn(np.random.default_rng(0).integers(0, 256, (3, 5, 32, 32, 3), dtype=np.uint8),
                          cfg.views, 2)(0, torch.Generator().manual_seed(0))
    out = lss_loss_fn(ROWS["lss"], cfg, 3)(model, batch)
    assert set(out) == {"loss", "cd_c", "up_c", "cd_d", "up_d", "ca"}
    out["loss"].backward()
    for name, t in [("category", model.category.basis), ("description", model.description.basis),
                    ("history", model.prior_category.history)]:
        assert not t.requires_grad and t.grad is None, name
    assert all(p.grad is None for p in model.teacher.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.student.parameters())
    assert not any(n.startswith(("category", "description", "prior")) for n, _ in model.named_parameters())
    # EMA: θ_t ← m θ_t + (1 − m) θ_s
    with torch.no_grad():
        for p in model.student.parameters():
            p.add_(1.0)
    before = [p.clone() for p in model.teacher.parameters()]
    model.momentum_update(0.9)
    for b, t, s in zip(before, model.teacher.parameters(), model.student.parameters(), strict=True):
        assert torch.allclose(t, 0.9 * b + 0.1 * s)


def test_row_switches_pick_the_terms_of_eq_3_11():
    cfg = tiny_cfg()
    model = tiny_model()
    batch = view_batch_fn(np.zeros((2, 4, 32, 32, 3), np.uint8), cfg.views, 2)(0, torch.Generator())
    assert set(lss_loss_fn(ROWS["cd_c"], cfg, 3)(model, batch)) == {"loss", "cd_c", "up_c"}
    assert set(lss_loss_fn(ROWS["no_udp"], cfg, 3)(model, batch)) == {"loss", "cd_c", "cd_d", "ca"}
    assert set(lss_loss_fn(ROWS["cd_c_d"], cfg, 3)(model, batch)) == {"loss", "cd_c", "up_c", "cd_d", "up_d"}


def test_views_are_two_random_intervals_with_uniform_frames():
    g = torch.Generator().manual_seed(0)
    for _ in range(50):
        idx = interval_indices(g, 16, 4, 0.5)
        assert len(idx) == 4 and idx.min() >= 0 and idx.max() <= 15 and idx[-1] - idx[0] >= 7
        assert np.all(np.diff(idx) >= 0) and np.ptp(np.diff(idx)) <= 1  # equal gaps up to rounding
    cfg = ViewsConfig(frames=3, size=24)
    batch = view_batch_fn(np.random.default_rng(0).integers(0, 256, (2, 8, 32, 32, 3), dtype=np.uint8), cfg, 5)
    b1, b2 = batch(3, torch.Generator().manual_seed(1)), batch(3, torch.Generator().manual_seed(1))
    assert b1["view1"].shape == (5, 3, 3, 24, 24) and torch.equal(b1["view1"], b2["view1"])  # a function of g
    assert not torch.equal(b1["view1"], b1["view2"])


def test_three_crops_linear_probe_and_retrieval():
    clip = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).reshape(1, 2, 3, 8, 8)
    left, mid, right = crops(clip, 3, 0.75)
    assert left.shape[-2:] == (6, 6) and torch.equal(left, clip[..., 1:7, 0:6])
    assert torch.equal(mid, clip[..., 1:7, 1:7]) and torch.equal(right, clip[..., 1:7, 2:8])
    x = torch.randn(40, 5, generator=torch.Generator().manual_seed(0))
    y = (x[:, 0] > 0).long()
    assert linear_probe(x, y, x, y, 2, EvalConfig(probe_steps=200, probe_lr=0.05), seed=0) > 0.9
    videos = torch.eye(4)
    assert retrieval_recall(torch.eye(4), videos, (1,))["r1"] == 1.0
    assert retrieval_recall(torch.eye(4).roll(1, 0), videos, (1, 5))["r1"] == 0.0


def test_zero_shot_correctness_per_video_and_its_accuracy():
    classes = torch.eye(3)
    features = torch.tensor([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0.9, 0.1, 0]])
    labels = torch.tensor([0, 1, 0, 1])
    assert zero_shot_correct(features, classes, labels).tolist() == [True, True, False, False]
    assert zero_shot_accuracy(features, classes, labels) == 0.5


def test_torchrun_two_processes_run_lss_steps_and_end_identical(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           str(ROOT / "tests" / "lss_tiny.py"), "--out", str(tmp_path)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    w0, w1 = (load_file(tmp_path / f"rank{r}.safetensors") for r in (0, 1))
    start = tiny_model().state_dict()
    for k in w0:
        assert torch.allclose(w0[k], w1[k], atol=1e-6), k
    moved = [k for k in w0 if k.startswith("teacher.") and not torch.allclose(w0[k], start[k])]
    assert moved, "the momentum teacher never moved"
    assert not torch.allclose(w0["prior_category.history"], torch.full((3,), 1 / 3))
