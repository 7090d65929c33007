"""FlyingChairs-style pairs (pipeline/flow/chairs.py): photometric consistency of the exact flow, analytic
motion, motion ranges, occlusion, split seeds and determinism, and frame sizes other than 64."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pipeline.flow.chairs import SPLIT_ID, Layer, Scene, _draw_scene, _render, chairs_pair, chairs_pairs, train_rng
from pipeline.flow.pairs import FlowPairs
from pipeline.flow.params import ChairsConfig

CFG = ChairsConfig()
TRANSLATION_ONLY = ChairsConfig(layers=(1, 1), max_rotation=0, max_scale=0, background_motion=0)


def warp_back(frame2: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """frame2 sampled bilinearly at p + flow(p), on frame 1's pixels: float32 (H, W, 3)."""
    h, w = flow.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return cv2.remap(frame2.astype(np.float32), xs + flow[..., 0], ys + flow[..., 1], cv2.INTER_LINEAR)


def photometric_error(frame1: np.ndarray, frame2: np.ndarray, flow: np.ndarray, valid: np.ndarray
                      ) -> tuple[float, float]:
    """Mean |frame2(p + flow) − frame1(p)| and the same with zero flow, over valid pixels, grey levels."""
    f1 = frame1.astype(np.float32)
    return (float(np.abs(warp_back(frame2, flow) - f1)[valid].mean()),
            float(np.abs(frame2.astype(np.float32) - f1)[valid].mean()))


def layer_shift(layer: Layer) -> np.ndarray:
    """The drawn translation of a layer: where its motion takes the layer centre (the canvas centre in frame 1)."""
    k = layer.texture.shape[0]
    centre = layer.place @ np.array([(k - 1) / 2, (k - 1) / 2, 1.0])
    return layer.motion @ np.append(centre, 1.0) - centre


def motion_bound(cfg: ChairsConfig, size: int, radius: float, frac: float = 1.0) -> float:
    """Largest |M(p) − p| within `radius` of the motion centre: translation plus rotation and scale."""
    s, a = 1 + frac * cfg.max_scale, math.radians(frac * cfg.max_rotation)
    return math.hypot(1, 1) * frac * cfg.max_translation * size / 64 + radius * abs(s * complex(math.cos(a),
                                                                                              math.sin(a)) - 1)


def test_pair_format_and_determinism() -> None:
    f1, f2, flow, valid = chairs_pair(train_rng(5), 64, CFG)
    assert (f1.shape, f1.dtype, f2.shape, f2.dtype) == ((64, 64, 3), np.uint8, (64, 64, 3), np.uint8)
    assert (flow.shape, flow.dtype, valid.shape, valid.dtype) == ((64, 64, 2), np.float32, (64, 64), bool)
    again = chairs_pair(train_rng(5), 64, CFG)
    assert all(a.tobytes() == b.tobytes() for a, b in zip((f1, f2, flow, valid), again, strict=True))
    rng = np.random.default_rng(123)
    state = rng.bit_generator.state
    first = chairs_pair(rng, 64, CFG)
    rng.bit_generator.state = state  # the same generator state, not just the same seed
    assert all(a.tobytes() == b.tobytes() for a, b in zip(first, chairs_pair(rng, 64, CFG), strict=True))
    # contrast: the frames use most of 0..255
    assert np.percentile(f1, 1) < 60 and np.percentile(f1, 99) > 195


def test_layer_counts() -> None:
    alone = ChairsConfig(layers=(0, 0), background_motion=1.0)  # the background alone, at full motion
    _, _, flow, valid = chairs_pair(train_rng(0), 64, alone)
    assert np.abs(flow).max() > 0 and valid.mean() > 0.6
    assert len(_draw_scene(train_rng(0), 64, ChairsConfig(layers=(4, 4))).layers) == 5
    with pytest.raises(ValueError, match="layers"):
        chairs_pair(train_rng(0), 64, ChairsConfig(layers=(3, 1)))


def test_photometric_consistency() -> None:
    """frame2(p + flow) matches frame1(p) on valid pixels to about a grey level: measured over training seeds
    0..999, the mean is 0.50 and the worst pair 2.25, against 19 with zero flow."""
    errors, zeros = zip(*(photometric_error(*chairs_pair(train_rng(i), 64, CFG)) for i in range(20)), strict=True)
    assert max(errors) < 3.0
    assert np.mean(errors) < 1.5
    assert np.mean(errors) < 0.1 * np.mean(zeros)


def test_translation_only_flow_is_the_drawn_shift() -> None:
    """One layer, no rotation or scale, a static background: the flow is exactly the drawn translation on the
    layer and exactly zero elsewhere."""
    checked = 0
    for seed in range(5):
        scene = _draw_scene(train_rng(seed), 64, TRANSLATION_ONLY)
        assert len(scene.layers) == 2
        background, layer = scene.layers
        np.testing.assert_array_equal(background.motion, np.eye(2, 3))
        np.testing.assert_array_equal(layer.motion[:, :2], np.eye(2))
        shift = layer_shift(layer).astype(np.float32)
        np.testing.assert_array_equal(shift, layer.motion[:, 2].astype(np.float32))
        f1, f2, flow, valid = _render(scene, 64)
        on_layer = (flow == shift).all(-1)
        assert on_layer.sum() > 50
        assert (flow[~on_layer] == 0).all()  # exactly zero: the background does not move
        # the static background looks the same in both frames where it stays visible
        still = valid & ~on_layer
        assert np.abs(f2.astype(int) - f1)[still].mean() < 0.05
        if (valid & on_layer).sum() > 20:  # seed 0's layer moves out of the frame
            assert photometric_error(f1, f2, flow, valid & on_layer)[0] < 2.0
            checked += 1
    assert checked >= 3


def test_motion_ranges() -> None:
    """200 training pairs: flow within the translation + rotation/scale bound, drawn translations filling their
    range, and at least half of every pair valid."""
    size, radius = 64, CFG.layer_size[1] * 64 / 2 + 1.5  # a layer owns pixels up to ~1 px past its shape
    bound = motion_bound(CFG, size, radius)
    assert motion_bound(CFG, size, size / math.sqrt(2), CFG.background_motion) < bound  # background: smaller
    shifts, fractions = [], []
    for i in range(200):
        scene = _draw_scene(train_rng(i), size, CFG)
        _, _, flow, valid = _render(scene, size)
        assert np.linalg.norm(flow, axis=-1).max() <= bound
        shifts += [layer_shift(layer) for layer in scene.layers[1:]]
        fractions.append(valid.mean())
        assert CFG.layers[0] <= len(scene.layers) - 1 <= CFG.layers[1]
    shifts = np.abs(np.array(shifts))
    assert shifts.max() <= CFG.max_translation + 1e-9
    assert (shifts.max(axis=0) >= 0.7 * CFG.max_translation).all()  # both axes reach 70 % of the range
    assert 0.5 <= min(fractions) and max(fractions) <= 1.0
    assert 0.6 < np.mean(fractions) < 0.95


def test_occluded_pixels_are_invalid() -> None:
    """A hand-built scene: a 12 px square moving 8 px right over a static background. Background pixels that
    the square covers in frame 2 are invalid; the square itself and the far background are valid."""
    rng = np.random.default_rng(0)
    size, k = 64, 16
    texture = cv2.resize(rng.uniform(0, 255, (8, 8, 3)).astype(np.float32), (96, 96),
                         interpolation=cv2.INTER_CUBIC)
    background = Layer(texture, None, np.array([[1.0, 0, -16], [0, 1.0, -16]]), np.eye(2, 3))
    mask = np.zeros((k, k), np.float32)
    mask[2:14, 2:14] = 1  # frame 1: x, y in 22..33
    square = Layer(np.full((k, k, 3), 200, np.float32), mask, np.array([[1.0, 0, 20], [0, 1.0, 20]]),
                   np.array([[1.0, 0, 8], [0, 1.0, 0]]))
    f1, f2, flow, valid = _render(Scene([background, square]), size)
    np.testing.assert_array_equal(flow[22:34, 22:34], np.broadcast_to(np.float32([8, 0]), (12, 12, 2)))
    assert (flow[:, :22] == 0).all() and (flow[:, 34:] == 0).all()
    assert not valid[22:34, 34:42].any()  # covered by the square in frame 2 (it spans x 30..41 there)
    assert valid[23:33, 23:33].all()  # the square's inside, moved within the frame
    assert valid[:18].all() and valid[:, 46:].all()  # background away from the square
    # the same square near the right border: the part whose destination leaves the frame is invalid
    near_edge = Layer(square.texture, mask, np.array([[1.0, 0, 48], [0, 1.0, 20]]), square.motion)  # x 50..61
    _, _, flow, valid = _render(Scene([background, near_edge]), size)
    assert (flow[22:34, 50:62] == np.float32([8, 0])).all()
    assert valid[23:33, 51:56].all() and not valid[22:34, 56:62].any()  # x + 8 > 63 from x = 56 on


def test_splits() -> None:
    val, test = chairs_pairs("val", 4, 64, CFG), chairs_pairs("test", 4, 64, CFG)
    assert isinstance(val, FlowPairs) and len(val) == len(test) == 4
    train = FlowPairs.stack([chairs_pair(train_rng(i), 64, CFG) for i in range(4)])
    for a, b in ((val, test), (val, train), (test, train)):
        assert not any(np.array_equal(x, y) for x in a.frames1 for y in b.frames1)
    again = chairs_pairs("val", 4, 64, CFG)
    for name in ("frames1", "frames2", "flow", "valid"):
        assert getattr(val, name).tobytes() == getattr(again, name).tobytes()
    first = chairs_pair(np.random.default_rng([SPLIT_ID["test"], 2]), 64, CFG)  # pair i: seed [split id, i]
    assert first[0].tobytes() == test.frames1[2].tobytes()
    for bad in ("train", "bogus"):
        with pytest.raises(ValueError, match="val, test"):
            chairs_pairs(bad, 2, 64, CFG)


def test_size_128_scales_motion() -> None:
    """At 128² translations double (max_translation is px at 64²), and the flow stays photometrically exact."""
    size, shifts = 128, []
    bound = motion_bound(CFG, size, CFG.layer_size[1] * size / 2 + 1.5)
    for i in range(40):
        scene = _draw_scene(train_rng(i), size, CFG)
        pair = _render(scene, size)
        assert pair[0].shape == (128, 128, 3) and pair[2].shape == (128, 128, 2)
        assert np.linalg.norm(pair[2], axis=-1).max() <= bound
        assert 0.5 <= pair[3].mean() <= 1.0
        if i < 5:
            error, zero = photometric_error(*pair)
            assert error < 3.0 and error < 0.1 * zero
        shifts += [layer_shift(layer) for layer in scene.layers[1:]]
    top = np.abs(np.array(shifts)).max(axis=0)
    assert (top <= 2 * CFG.max_translation + 1e-9).all() and (top >= 0.7 * 2 * CFG.max_translation).all()
