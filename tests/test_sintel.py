"""MPI-Sintel adapter: .flo round trip and rejections, and a tiny Sintel-style tree read as benchmark pairs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.errors import ArtifactError
from pipeline.flow.sintel import FLO_MAGIC, read_flo, read_sintel, sintel_scenes, write_flo

H, W = 8, 10


def test_flo_round_trip(tmp_path: Path) -> None:
    flow = np.random.default_rng(0).normal(0, 20, (5, 7, 2)).astype(np.float32)
    path = tmp_path / "a.flo"
    write_flo(path, flow)
    assert path.stat().st_size == 12 + 5 * 7 * 8
    assert np.fromfile(path, "<f4", 1)[0] == np.float32(FLO_MAGIC)
    assert path.read_bytes()[:4] == b"PIEH"
    assert np.fromfile(path, "<i4", 2, offset=4).tolist() == [7, 5]  # width, height
    assert np.array_equal(np.fromfile(path, "<f4", offset=12).reshape(5, 7, 2), flow)
    back = read_flo(path)
    assert back.dtype == np.float32 and back.shape == (5, 7, 2)
    assert back.tobytes() == flow.tobytes()
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


def test_flo_rejections(tmp_path: Path) -> None:
    good = tmp_path / "good.flo"
    write_flo(good, np.zeros((3, 4, 2), np.float32))
    data = good.read_bytes()

    bad = tmp_path / "bad_magic.flo"
    bad.write_bytes(np.array([1.5], "<f4").tobytes() + data[4:])
    with pytest.raises(ArtifactError, match="magic") as err:
        read_flo(bad)
    assert str(bad) in str(err.value) and "1.5" in str(err.value) and "not a .flo file" in str(err.value)

    short = tmp_path / "short.flo"
    short.write_bytes(data[:-4])
    with pytest.raises(ArtifactError, match=f"{len(data) - 4} bytes, expected {len(data)}") as err:
        read_flo(short)
    assert str(short) in str(err.value) and "truncated" in str(err.value)

    long = tmp_path / "long.flo"
    long.write_bytes(data + b"\0" * 8)
    with pytest.raises(ArtifactError, match="trailing"):
        read_flo(long)

    with pytest.raises(ArtifactError, match="not found"):
        read_flo(tmp_path / "missing.flo")

    zero = tmp_path / "zero.flo"
    zero.write_bytes(data[:4] + np.array([0, 3], "<i4").tobytes())
    with pytest.raises(ArtifactError, match="width 0") as err:
        read_flo(zero)
    assert str(zero) in str(err.value) and "\n" not in str(err.value)  # one line


def _tree(root: Path) -> dict[str, np.ndarray]:
    """2 scenes × 3 frames of H×W random PNGs, 2 .flo files each, one occlusion mask, one unknown value."""
    rng = np.random.default_rng(1)
    arrays = {}
    for scene in ("alley_1", "bamboo_2"):
        for i in (1, 2, 3):
            rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            arrays[f"{scene}/{i}"] = rgb
            path = root / "training" / "clean" / scene / f"frame_{i:04d}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        for i in (1, 2):
            flow = rng.normal(0, 3, (H, W, 2)).astype(np.float32)
            if scene == "bamboo_2" and i == 2:
                flow[1, 2, 0] = 1e10  # unknown flow
            arrays[f"{scene}/flow{i}"] = flow
            write_flo(root / "training" / "flow" / scene / f"frame_{i:04d}.flo", flow)
    occ = np.zeros((H, W), np.uint8)
    occ[0, :3] = 255
    arrays["occ"] = occ
    path = root / "training" / "occlusions" / "alley_1" / "frame_0002.png"
    path.parent.mkdir(parents=True)
    cv2.imwrite(str(path), occ)
    return arrays


def test_read_sintel(tmp_path: Path) -> None:
    arrays = _tree(tmp_path)
    assert sintel_scenes(tmp_path) == ["alley_1", "bamboo_2"]
    pairs = read_sintel(tmp_path)
    assert len(pairs) == 4 and pairs.frames1.shape == (4, H, W, 3)
    order = [("alley_1", 1), ("alley_1", 2), ("bamboo_2", 1), ("bamboo_2", 2)]
    for j, (scene, i) in enumerate(order):
        assert np.array_equal(pairs.frames1[j], arrays[f"{scene}/{i}"])  # RGB, not BGR
        assert np.array_equal(pairs.frames2[j], arrays[f"{scene}/{i + 1}"])
    expected_valid = np.ones((4, H, W), bool)
    expected_valid[1, 0, :3] = False  # occluded
    expected_valid[3, 1, 2] = False  # unknown flow
    assert np.array_equal(pairs.valid, expected_valid)
    for j, (scene, i) in enumerate(order):
        gt = arrays[f"{scene}/flow{i}"]
        assert np.array_equal(pairs.flow[j][pairs.valid[j]], gt[pairs.valid[j]])
    assert np.array_equal(pairs.flow[1], arrays["alley_1/flow2"])  # occluded pixels keep their true flow
    assert np.isfinite(pairs.flow).all() and pairs.flow[3, 1, 2, 0] == 0  # unknown flow zeroed

    two = read_sintel(tmp_path, max_pairs=2)
    assert np.array_equal(two.frames1, pairs.frames1[[0, 3]]) and np.array_equal(two.valid, pairs.valid[[0, 3]])
    (tmp_path / "training" / "flow" / "alley_1" / "frame_0002.flo").write_bytes(b"junk")  # pair 1: not read
    assert np.array_equal(read_sintel(tmp_path, max_pairs=2).flow, pairs.flow[[0, 3]])


def test_read_sintel_errors(tmp_path: Path) -> None:
    _tree(tmp_path)
    with pytest.raises(ArtifactError, match="pass folder not found") as err:
        read_sintel(tmp_path, pass_name="final")
    assert str(tmp_path / "training" / "final") in str(err.value) and "['clean']" in str(err.value)
    with pytest.raises(ArtifactError, match="test split has no ground-truth flow"):
        read_sintel(tmp_path, split="test")
    with pytest.raises(ArtifactError, match="MPI-Sintel folder not found"):
        read_sintel(tmp_path / "nowhere")

    (tmp_path / "training" / "clean" / "bamboo_2" / "frame_0003.png").unlink()
    with pytest.raises(ArtifactError, match="needs frame .*frame_0003.png, which is missing"):
        read_sintel(tmp_path)
    with pytest.raises(ArtifactError, match="which is missing"):  # every pair's files are checked, read or not
        read_sintel(tmp_path, max_pairs=1)

    big = np.zeros((H + 2, W, 3), np.uint8)
    for i in (1, 2, 3):
        cv2.imwrite(str(tmp_path / "training" / "clean" / "bamboo_2" / f"frame_{i:04d}.png"), big)
    for i in (1, 2):
        write_flo(tmp_path / "training" / "flow" / "bamboo_2" / f"frame_{i:04d}.flo", np.zeros((H + 2, W, 2)))
    with pytest.raises(ArtifactError, match="scene bamboo_2 is 10×10, scene alley_1 is 10×8.*one size"):
        read_sintel(tmp_path)

    cv2.imwrite(str(tmp_path / "training" / "occlusions" / "alley_1" / "frame_0002.png"), np.zeros((3, 3), np.uint8))
    with pytest.raises(ArtifactError, match="mask is 3×3, the flow is 10×8"):
        read_sintel(tmp_path)
