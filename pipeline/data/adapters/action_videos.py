"""UCF-101 and HMDB-51 in their official on-disk layouts, and uniform frame sampling with OpenCV."""

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from pipeline.errors import ArtifactError, ConfigError

DATASETS = ("ucf101", "hmdb51")
SPLITS = (1, 2, 3)
HMDB_IDS = {1: "train", 2: "test"}  # 0 = not used by this split
_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])")


@dataclass(frozen=True)
class ActionVideo:
    """One labelled video of an official split; label_index is 0-based into class_names(...)."""

    path: Path
    label: str
    label_index: int
    split: str  # "train" | "test"


def label_text(dataset: str, raw: str) -> str:
    """The class name as text: UCF CamelCase split into lower-case words, HMDB underscores as spaces."""
    if dataset == "ucf101":
        return _CAMEL.sub(" ", raw).lower()
    return raw.replace("_", " ")


def _check_split(split: int) -> None:
    """Reject split numbers other than the official 1, 2, 3."""
    if isinstance(split, bool) or split not in SPLITS:
        raise ConfigError(f"split: got {split!r}; UCF-101 and HMDB-51 have the official splits 1, 2, 3 - use one")


def _check_dirs(dataset: str, video_root: Path, splits_dir: Path) -> None:
    """Fail early, with the folder named, when the video root or the split folder is absent."""
    for what, folder in (("video root", video_root), ("split folder", splits_dir)):
        if not folder.is_dir():
            raise ArtifactError(f"{folder}: {dataset} {what} not found; download and extract {dataset} there "
                                "or point the path at it")


def _lines(path: Path) -> list[tuple[int, str]]:
    """Non-blank stripped lines with 1-based line numbers; CRLF endings and a BOM are tolerated."""
    if not path.is_file():
        raise ArtifactError(f"{path}: split file not found; extract the official split lists into {path.parent}")
    text = path.read_text(encoding="utf-8-sig")
    return [(no, line.strip()) for no, line in enumerate(text.splitlines(), 1) if line.strip()]


def _ucf_classes(splits_dir: Path) -> list[str]:
    """Raw UCF-101 class names in classInd.txt order (its 1-based index minus one)."""
    path = splits_dir / "classInd.txt"
    by_index: dict[int, str] = {}
    for no, line in _lines(path):
        parts = line.split()
        if len(parts) != 2 or not parts[0].isdigit():
            raise ArtifactError(f"{path}:{no}: malformed line {line!r}; expected '<index> <ClassName>'")
        index, name = int(parts[0]), parts[1]
        if index in by_index or name in by_index.values():
            raise ArtifactError(f"{path}:{no}: duplicate class {index} {name!r}; restore the official classInd.txt")
        by_index[index] = name
    if sorted(by_index) != list(range(1, len(by_index) + 1)):
        raise ArtifactError(f"{path}: class indices {sorted(by_index)} are not 1..N; restore the official classInd.txt")
    return [by_index[i] for i in range(1, len(by_index) + 1)]


def _hmdb_files(splits_dir: Path) -> dict[str, str]:
    """Raw HMDB-51 class names, sorted, from the <class>_test_splitN.txt file names."""
    pattern = re.compile(r"(.+)_test_split[123]\.txt")
    names = sorted({m.group(1) for p in splits_dir.iterdir() if (m := pattern.fullmatch(p.name))})
    if not names:
        raise ArtifactError(f"{splits_dir}: no <class>_test_split1..3.txt files; extract testTrainMulti_7030_splits "
                            "there")
    return {name: label_text("hmdb51", name) for name in names}


def class_names(dataset: Literal["ucf101", "hmdb51"], splits_dir: Path) -> list[str]:
    """Raw class names (folder names) in label_index order."""
    splits_dir = Path(splits_dir)
    if dataset == "ucf101":
        return _ucf_classes(splits_dir)
    if dataset == "hmdb51":
        if not splits_dir.is_dir():
            raise ArtifactError(f"{splits_dir}: hmdb51 split folder not found; extract the official split lists there")
        return list(_hmdb_files(splits_dir))
    raise ConfigError(f"dataset: got {dataset!r}; use one of {', '.join(DATASETS)}")


def _existing(video: Path, where: str, video_root: Path) -> Path:
    """The video path, or an ArtifactError naming the split file line that lists it."""
    if not video.is_file():
        raise ArtifactError(f"{where}: listed video {video} not found; extract the complete dataset into {video_root}")
    return video


def _unique(videos: list[ActionVideo], splits_dir: Path, split: int) -> list[ActionVideo]:
    """Guard against a video listed twice (e.g. in train and test), which would leak test data."""
    seen: set[Path] = set()
    for video in videos:
        if video.path in seen:
            raise ArtifactError(f"{splits_dir}: split {split} lists {video.path} twice; restore the official split "
                                "files")
        seen.add(video.path)
    return videos


def read_ucf101(video_root: Path, splits_dir: Path, split: int) -> list[ActionVideo]:
    """The train then test videos of UCF-101 split 1..3, in split-file order."""
    video_root, splits_dir = Path(video_root), Path(splits_dir)
    _check_split(split)
    _check_dirs("ucf101", video_root, splits_dir)
    raw = _ucf_classes(splits_dir)
    index = {name: i for i, name in enumerate(raw)}
    videos = []
    for part in ("train", "test"):
        path = splits_dir / f"{part}list0{split}.txt"
        for no, line in _lines(path):
            where = f"{path}:{no}"
            parts = line.split()
            rel = Path(parts[0])
            # The official train lists carry the 1-based class index and the test lists do not; accept either form.
            if len(parts) > 2 or len(rel.parts) != 2 or rel.suffix.lower() != ".avi" or (
                    len(parts) == 2 and not parts[1].isdigit()):
                raise ArtifactError(f"{where}: malformed line {line!r}; expected '<ClassName>/<video>.avi [<index>]'")
            name = rel.parts[0]
            if name not in index:
                raise ArtifactError(f"{where}: unknown class {name!r}, not in {splits_dir / 'classInd.txt'}; "
                                    "restore the official split files")
            if len(parts) == 2 and int(parts[1]) != index[name] + 1:
                raise ArtifactError(f"{where}: class index {parts[1]} but classInd.txt gives {name} index "
                                    f"{index[name] + 1}; restore the official split files")
            video = _existing(video_root / rel, where, video_root)
            videos.append(ActionVideo(video, label_text("ucf101", name), index[name], part))
    return _unique(videos, splits_dir, split)


def read_hmdb51(video_root: Path, splits_dir: Path, split: int) -> list[ActionVideo]:
    """The train and test videos of HMDB-51 split 1..3, class by class in alphabetical order."""
    video_root, splits_dir = Path(video_root), Path(splits_dir)
    _check_split(split)
    _check_dirs("hmdb51", video_root, splits_dir)
    videos = []
    for i, (name, text) in enumerate(_hmdb_files(splits_dir).items()):
        path = splits_dir / f"{name}_test_split{split}.txt"
        for no, line in _lines(path):
            where = f"{path}:{no}"
            parts = line.rsplit(None, 1)
            if len(parts) != 2 or not parts[1].isdigit() or int(parts[1]) not in (0, *HMDB_IDS) or "/" in parts[0]:
                raise ArtifactError(f"{where}: malformed line {line!r}; expected '<video>.avi <0|1|2>'")
            if int(parts[1]) == 0:
                continue  # id 0: the official 70/30 protocol leaves this video out of this split
            video = _existing(video_root / name / parts[0], where, video_root)
            videos.append(ActionVideo(video, text, i, HMDB_IDS[int(parts[1])]))
    return _unique(videos, splits_dir, split)


def read_dataset(name: Literal["ucf101", "hmdb51"], video_root: Path, splits_dir: Path,
                 split: int) -> list[ActionVideo]:
    """Dispatch to read_ucf101 or read_hmdb51 by dataset name."""
    if name == "ucf101":
        return read_ucf101(video_root, splits_dir, split)
    if name == "hmdb51":
        return read_hmdb51(video_root, splits_dir, split)
    raise ConfigError(f"dataset: got {name!r}; use one of {', '.join(DATASETS)}")


def _resize_short(frame: np.ndarray, size: int) -> np.ndarray:
    """Resize so the shorter side is exactly size, keeping the aspect ratio."""
    h, w = frame.shape[:2]
    scale = size / min(h, w)
    new_w, new_h = (max(size, round(w * scale)), size) if w >= h else (size, max(size, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(frame, (new_w, new_h), interpolation=interp)


def _crops(frame: np.ndarray, size: int, three: bool) -> list[np.ndarray]:
    """The centre crop, or left/centre/right (top/centre/bottom when portrait) crops of a resized frame."""
    h, w = frame.shape[:2]
    long, along_x = (w, True) if w >= h else (h, False)
    offsets = [0, (long - size) // 2, long - size] if three else [(long - size) // 2]
    if along_x:
        return [frame[:size, o:o + size] for o in offsets]
    return [frame[o:o + size, :size] for o in offsets]


def _open(path: Path) -> cv2.VideoCapture:
    """An opened capture, or an ArtifactError naming the file."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        capture.release()
        raise ArtifactError(f"{path}: corrupt or unsupported video (OpenCV cannot open it); re-extract or re-download "
                            "this file")
    return capture


def sample_frames(path: Path, num_frames: int, size: int, three_crops: bool = False) -> np.ndarray:
    """num_frames uniform RGB frames, short side resized to size, cropped: (T, S, S, 3) or (3, T, S, S, 3) uint8."""
    path = Path(path)
    if isinstance(num_frames, bool) or num_frames < 1 or isinstance(size, bool) or size < 1:
        raise ConfigError(f"sample_frames: num_frames={num_frames!r}, size={size!r}; both must be positive integers")
    if not path.is_file():
        raise ArtifactError(f"{path}: video not found; check the dataset video root")
    # Count frames by decoding: the AVI header's frame count is often wrong, and seeking is not frame-exact.
    capture = _open(path)
    total = 0
    while capture.grab():
        total += 1
    capture.release()
    if total == 0:
        raise ArtifactError(f"{path}: corrupt or unsupported video (no frames decoded); re-extract or re-download "
                            "this file")
    wanted = [int(i) for i in np.round(np.linspace(0, total - 1, num_frames))]
    targets, picked = set(wanted), {}
    capture = _open(path)
    for index in range(wanted[-1] + 1):
        if not capture.grab():
            break
        if index in targets:
            ok, bgr = capture.retrieve()
            if not ok:
                break
            picked[index] = _crops(cv2.cvtColor(_resize_short(bgr, size), cv2.COLOR_BGR2RGB), size, three_crops)
    capture.release()
    if len(picked) != len(targets):
        raise ArtifactError(f"{path}: corrupt or unsupported video (decoded {total} frames, then fewer on a second "
                            "pass); re-extract or re-download this file")
    clips = np.stack([np.stack(picked[i]) for i in wanted], axis=1)  # (crops, T, S, S, 3)
    return np.ascontiguousarray(clips if three_crops else clips[0], dtype=np.uint8)
