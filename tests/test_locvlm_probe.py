"""What LocVLM's LM could read: the ridge probe on a synthetic case where position is linearly readable (and one
where it is not), the tower layer fed to the adapter, and the bins that follow the frame side."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.boxes.detect import box_iou
from pipeline.errors import ArtifactError
from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.modeling_locvlm import TowerTokens
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.probe import as_box, best_constant_box, box_probe, ridge_fit


def test_as_box_clips_and_orders_corners():
    assert as_box(np.array([0.8, -0.2, 0.3, 1.4])) == [0.3, 0.0, 0.8, 1.0]


def test_best_constant_box_beats_the_mean_box_by_hand():
    # two unit squares at x 0-1 and 2-3 (y 0-1): the mean box [1, 0, 2, 1] touches neither (IoU 0); the best constant
    # box is either square (mean IoU (1 + 0) / 2 = 0.5) or one spanning both ([0, 0, 3, 1]: 1/3 each); no box on
    # the corners' grid does better than 0.5
    boxes = np.array([[0.0, 0.0, 1.0, 1.0], [2.0, 0.0, 3.0, 1.0]])
    box = best_constant_box(boxes)
    assert box_iou(boxes.mean(0).tolist(), boxes[0].tolist()) == 0.0
    assert np.mean([box_iou(box, b.tolist()) for b in boxes]) == pytest.approx(0.5)
    assert best_constant_box(np.array([[1.0, 2.0, 3.0, 4.0]] * 3)) == [1.0, 2.0, 3.0, 4.0]  # one box: itself


def test_ridge_fit_by_hand():
    # y = 2 x + 1 on three points: a vanishing ridge recovers the line; a strong one shrinks the slope to 0
    x, y = np.array([[0.0], [1.0], [2.0]]), np.array([[1.0], [3.0], [5.0]])
    w, b = ridge_fit(x, y, 1e-9)
    assert w[0, 0] == pytest.approx(2.0) and b[0] == pytest.approx(1.0)
    # centred x (−1, 0, 1), Gram diag mean 2/3, α = lam · 2/3: w = Σx·y / (Σx² + α) = 4 / (2 + 2/3) for lam 1
    w, b = ridge_fit(x, y, 1.0)
    assert w[0, 0] == pytest.approx(4 / (2 + 2 / 3)) and b[0] == pytest.approx(3 - w[0, 0])


def _synthetic(rng: np.random.Generator, n: int, readable: bool) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Objects of two categories, boxes of side 0.2 anywhere in the frame; features: an 8 × 8 grid with the box's
    cell lit (position linearly readable, as patch tokens in raster order carry it) plus noise, or noise alone."""
    corner = rng.uniform(0, 0.8, (n, 2))
    boxes = np.concatenate([corner, corner + 0.2], 1)
    cells = np.zeros((n, 64))
    centre = ((corner + 0.1) * 8).astype(int)
    if readable:
        cells[np.arange(n), centre[:, 1] * 8 + centre[:, 0]] = 1.0
    x = np.concatenate([cells, np.outer(corner[:, 0], np.ones(4)), np.outer(corner[:, 1], np.ones(4))], 1) \
        if readable else cells
    return x + 0.01 * rng.standard_normal(x.shape), [["cat", "dog"][i % 2] for i in range(n)], boxes


@pytest.mark.parametrize("readable", [True, False])
def test_the_probe_reads_position_where_it_is_linearly_there_and_not_otherwise(readable):
    rng = np.random.default_rng(0)
    data = {split: _synthetic(rng, n, readable) for split, n in (("train", 400), ("val", 100), ("test", 100))}
    out = box_probe({s: d[0] for s, d in data.items()}, {s: d[1] for s, d in data.items()},
                    {s: d[2] for s, d in data.items()})
    assert out["items"] == {"train": 400, "val": 100, "test": 100} and out["lambda"] in out["val_iou_by_lambda"]
    assert len(out["test_iou_over_mean_box"]) == 100
    if readable:
        assert out["test_iou"] > 0.8 > 4 * out["mean_box_test_iou"]
    else:  # noise: no better than the mean training box
        assert out["test_iou"] < out["mean_box_test_iou"] + 0.05


def _tower(layers: int = 3) -> ImageTower:
    torch.manual_seed(0)
    return ImageTower({"kind": "vit", "image_size": 32, "patch_size": 8, "width": 16, "layers": layers, "heads": 2,
                       "mlp_ratio": 2.0, "embed_dim": 24, "text": "minilm"})


def test_the_adapter_reads_the_chosen_block_as_llava_counts_them():
    tower, images = _tower(), torch.rand(2, 3, 32, 32)
    visual = tower.visual
    with torch.no_grad():  # by hand: patch embedding, CLS and positions, ln_pre, then the blocks one by one
        x = visual.conv1(tower.prepare(images)).flatten(2).transpose(1, 2)
        x = torch.cat([visual.class_embedding.expand(2, 1, -1), x], 1) + visual.positional_embedding
        x = visual.ln_pre(x)
        after = []
        for block in visual.transformer.resblocks:
            x = block(x)
            after.append(x[:, 1:])
        final = visual.ln_post(x)[:, 1:]
        for layer, want in ((-2, after[1]), (-1, after[2]), (0, after[0]), (None, final)):
            got = TowerTokens(tower, layer)(images)
            assert got.shape == (2, 16, 16) and torch.allclose(got, want, atol=1e-5), layer
    with pytest.raises(ArtifactError, match="vision_layer = -4: the tower has 3 blocks"):
        TowerTokens(tower, -4)


def test_bins_follow_the_frame_side_unless_set():
    assert LocVLMConfig().bins_for(64) == 64 and LocVLMConfig().vision_layer == -2
    assert LocVLMConfig(codec="diga").bins_for(64) == 70  # whole 14-bin anchors
    assert LocVLMConfig(bins=224).bins_for(64) == 224
    with pytest.raises(ValueError, match="multiple of 14"):
        LocVLMConfig(codec="diga", bins=100)
