"""Middlebury/MPI-Sintel `.flo` files and an MPI-Sintel folder read as held-out benchmark pairs.

A `.flo` file is little-endian: float32 magic 202021.25 (the bytes "PIEH"), int32 width, int32 height, then
height*width*2 float32 values, row-major, (u, v) interleaved. Values with |v| >= 1e9 mark unknown flow.

An MPI-Sintel folder (`root`, the one holding `training/` and `test/`) is laid out as
    {split}/{pass}/{scene}/frame_0001.png ...      frames, pass "clean" or "final"
    {split}/flow/{scene}/frame_0001.flo ...        flow from frame i to frame i+1
    {split}/occlusions/{scene}/frame_0001.png      optional, 8-bit, 255 = occluded
    {split}/invalid/{scene}/frame_0001.png         optional, 255 = invalid
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import ArtifactError, ConfigError
from pipeline.flow.pairs import FlowPairs
from pipeline.io import atomic_path

FLO_MAGIC = 202021.25  # the float32 tag "PIEH" of every .flo file
UNKNOWN_FLOW = 1e9  # |value| >= this marks a pixel whose flow is unknown (Sintel/Middlebury convention)
MAX_SIDE = 100_000  # larger widths or heights are taken for a corrupt header
_NOT_PASSES = {"flow", "occlusions", "invalid"}  # the other folders of a split
_HEADER = 12  # bytes: magic, width, height
_FRAME = re.compile(r"^(.*?)(\d+)$")  # "frame_0001" -> ("frame_", "0001")

Pair = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def read_flo(path: str | Path) -> np.ndarray:
    """A `.flo` file as (H, W, 2) float32 (u, v) in pixels.

    Unknown-flow markers (|value| >= 1e9) are kept as they are; read_sintel turns those pixels invalid.
    """
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: .flo file not found; check the path")
    data = path.read_bytes()
    if len(data) < _HEADER:
        raise ArtifactError(f"{path}: {len(data)} bytes, shorter than the {_HEADER}-byte .flo header "
                            "(truncated or not a .flo file); re-download or re-write it")
    magic = float(np.frombuffer(data, "<f4", 1)[0])
    if magic != FLO_MAGIC:
        raise ArtifactError(f"{path}: magic number {magic!r}, expected {FLO_MAGIC} ('PIEH'); not a .flo file "
                            "(or written big-endian); pass a Middlebury/Sintel .flo file")
    width, height = (int(v) for v in np.frombuffer(data, "<i4", 2, offset=4))
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
        raise ArtifactError(f"{path}: header says width {width}, height {height}; each must be 1..{MAX_SIDE} "
                            "(corrupt header); re-download or re-write the file")
    expected = _HEADER + width * height * 8
    if len(data) != expected:
        what = "truncated" if len(data) < expected else "trailing bytes after the flow"
        raise ArtifactError(f"{path}: {len(data)} bytes, expected {expected} for {width}×{height} flow ({what}); "
                            "re-download or re-write the file")
    return np.frombuffer(data, "<f4", offset=_HEADER).reshape(height, width, 2).astype(np.float32)


def write_flo(path: str | Path, flow: np.ndarray) -> None:
    """Write (H, W, 2) flow as a little-endian `.flo` file, atomically (no partial file on error)."""
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[2] != 2 or not (0 < flow.shape[0] <= MAX_SIDE and 0 < flow.shape[1] <= MAX_SIDE):
        raise ArtifactError(f"{path}: flow of shape {flow.shape} cannot be written as .flo; "
                            f"pass (H, W, 2) with H and W in 1..{MAX_SIDE}")
    height, width = flow.shape[:2]
    header = np.array([FLO_MAGIC], "<f4").tobytes() + np.array([width, height], "<i4").tobytes()
    with atomic_path(path) as tmp:
        tmp.write_bytes(header + np.ascontiguousarray(flow, "<f4").tobytes())


def _split_dir(root: Path, split: str) -> Path:
    if not root.is_dir():
        raise ArtifactError(f"{root}: MPI-Sintel folder not found; pass the folder that holds training/ and test/")
    folder = root / split
    if not folder.is_dir():
        raise ArtifactError(f"{folder}: split folder not found; expected {root}/{{training,test}}/ "
                            f"(found {_subdirs(root) or 'nothing'})")
    return folder


def _subdirs(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_dir())


def sintel_scenes(root: str | Path, pass_name: str = "clean", split: str = "training") -> list[str]:
    """The scene names of one split and pass, sorted (the sub-folders of {root}/{split}/{pass_name})."""
    root = Path(root)
    folder = _split_dir(root, split) / pass_name
    if not folder.is_dir():
        passes = [name for name in _subdirs(folder.parent) if name not in _NOT_PASSES]
        raise ArtifactError(f"{folder}: pass folder not found; expected {root}/{split}/{{clean,final}}/SCENE/"
                            f"frame_0001.png ... (found passes {passes or 'none'})")
    return _subdirs(folder)


def _next_frame(stem: str, flo: Path) -> str:
    """frame_0001 -> frame_0002, keeping the zero padding."""
    match = _FRAME.match(stem)
    if not match:
        raise ArtifactError(f"{flo}: name does not end in a frame number (expected e.g. frame_0001.flo); "
                            "rename it or remove it")
    prefix, number = match.groups()
    return f"{prefix}{int(number) + 1:0{len(number)}d}"


def _scene_pairs(split_dir: Path, pass_name: str, scene: str) -> list[tuple[str, Path, Path, Path]]:
    """(scene, flow file, frame1, frame2) of one scene, in frame order; only checks the files exist."""
    flow_dir = split_dir / "flow" / scene
    if not flow_dir.is_dir():
        raise ArtifactError(f"{flow_dir}: flow folder of scene {scene} not found; expected "
                            f"{split_dir}/flow/{scene}/frame_0001.flo ... (incomplete download?)")
    flos = sorted(flow_dir.glob("*.flo"))
    if not flos:
        raise ArtifactError(f"{flow_dir}: no .flo files for scene {scene}; expected frame_0001.flo ... "
                            "(incomplete download?)")
    frames = split_dir / pass_name / scene
    found = []
    for flo in flos:
        first, second = frames / f"{flo.stem}.png", frames / f"{_next_frame(flo.stem, flo)}.png"
        for frame in (first, second):
            if not frame.is_file():
                raise ArtifactError(f"{flo}: needs frame {frame}, which is missing; restore the {pass_name} "
                                    "frames or remove the flow file")
        found.append((scene, flo, first, second))
    return found


def _read_frame(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ArtifactError(f"{path}: cannot read as an image (corrupt or not a PNG); re-download it")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _read_mask(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    """An optional 8-bit mask (255 = set) as bool; all False when the file is absent."""
    if not path.is_file():
        return np.zeros(shape, bool)
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise ArtifactError(f"{path}: cannot read as an image (corrupt or not a PNG); re-download it")
    if mask.shape != shape:
        raise ArtifactError(f"{path}: mask is {mask.shape[1]}×{mask.shape[0]}, the flow is {shape[1]}×{shape[0]}; "
                            "re-download the mask or remove it")
    return mask > 127


def _read_pair(split_dir: Path, scene: str, flo: Path, first: Path, second: Path) -> Pair:
    """frame1, frame2, flow (unknown values set to 0) and valid of one pair."""
    flow = read_flo(flo)
    frame1, frame2 = _read_frame(first), _read_frame(second)
    for frame, path in ((frame1, first), (frame2, second)):
        if frame.shape[:2] != flow.shape[:2]:
            raise ArtifactError(f"{path}: frame is {frame.shape[1]}×{frame.shape[0]}, its flow {flo} is "
                                f"{flow.shape[1]}×{flow.shape[0]}; the scene {scene} is inconsistent, re-download it")
    known = (np.isfinite(flow) & (np.abs(flow) < UNKNOWN_FLOW)).all(-1)
    occluded = _read_mask(split_dir / "occlusions" / scene / f"{flo.stem}.png", known.shape)
    invalid = _read_mask(split_dir / "invalid" / scene / f"{flo.stem}.png", known.shape)
    flow = np.where(known[..., None], flow, 0).astype(np.float32)
    return frame1, frame2, flow, known & ~occluded & ~invalid


def _evenly(n: int, max_pairs: int) -> np.ndarray:
    """Indices of max_pairs of n items evenly spaced (first and last included); all when max_pairs is 0 or >= n."""
    if max_pairs <= 0 or max_pairs >= n:
        return np.arange(n)
    return np.round(np.linspace(0, n - 1, max_pairs)).astype(int)


def read_sintel(root: str | Path, pass_name: str = "clean", split: str = "training", max_pairs: int = 0) -> FlowPairs:
    """Every (frame_i, frame_i+1, flow_i, valid_i) pair of every scene, scenes sorted, as FlowPairs.

    valid = flow known (finite, |flow| < 1e9), not occluded and not invalid; the flow of unknown pixels is set
    to 0 so sums over all pixels stay finite. max_pairs > 0 keeps that many pairs evenly spaced over all of
    them (np.linspace, rounded) and reads only their files.
    """
    root = Path(root)
    if max_pairs < 0:
        raise ConfigError(f"max_pairs {max_pairs}: must be 0 (all pairs) or positive")
    if split == "test":
        raise ArtifactError(f"{root / split}: the MPI-Sintel test split has no ground-truth flow (it is scored on "
                            "the benchmark server); use split='training'")
    scenes = sintel_scenes(root, pass_name, split)
    split_dir = root / split
    extra = sorted(set(_subdirs(split_dir / "flow")) - set(scenes)) if (split_dir / "flow").is_dir() else []
    if extra:
        raise ArtifactError(f"{split_dir / 'flow' / extra[0]}: flow of scene {extra[0]} has no frames in "
                            f"{split_dir / pass_name}; restore the frames or remove the flow folder")
    listed = [pair for scene in scenes for pair in _scene_pairs(split_dir, pass_name, scene)]
    if not listed:
        raise ArtifactError(f"{split_dir / pass_name}: no frame pairs found (no scene folders); expected "
                            f"{split_dir}/{pass_name}/SCENE/frame_0001.png and {split_dir}/flow/SCENE/frame_0001.flo")
    pairs, size = [], None
    for i in _evenly(len(listed), max_pairs):
        scene, flo, first, second = listed[i]
        pair = _read_pair(split_dir, scene, flo, first, second)
        size = size or (pair[2].shape[:2], scene)
        if pair[2].shape[:2] != size[0]:
            h, w = pair[2].shape[:2]
            raise ArtifactError(f"{flo}: scene {scene} is {w}×{h}, scene {size[1]} is {size[0][1]}×{size[0][0]}; "
                                "all pairs must have one size, so read the scenes separately or resize them")
        pairs.append(pair)
    return FlowPairs.stack(pairs)
