"""UCF-101 / HMDB-51 readers on tiny real layouts, uniform frame sampling, and the errors for broken inputs."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.data.adapters import (
    ActionVideo,
    class_names,
    label_text,
    read_dataset,
    read_hmdb51,
    read_ucf101,
    sample_frames,
)
from pipeline.errors import ArtifactError, ConfigError

UCF_CLASSES = ["ApplyEyeMakeup", "HandstandPushups", "YoYo"]  # HandstandPushups files say "HandStand", as upstream
HMDB_CLASSES = ["ride_bike", "brush_hair", "cartwheel"]  # deliberately unsorted on disk
COLOURS = [(i * 25, 255 - i * 25, 128) for i in range(10)]  # RGB of frame i


def _write_avi(path: Path, frames: list[np.ndarray]) -> Path:
    """Write RGB frames as an MJPG .avi."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    assert writer.isOpened()
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def _colour_video(path: Path, w: int = 32, h: int = 24) -> Path:
    """Ten flat frames, frame i coloured COLOURS[i]."""
    return _write_avi(path, [np.full((h, w, 3), c, np.uint8) for c in COLOURS])


def _ucf_stem(name: str) -> str:
    return "HandStandPushups" if name == "HandstandPushups" else name


def _ucf_groups(split: int) -> tuple[str, str]:
    """(train group, test group) of the fixture's split."""
    return ("g01", "g08") if split == 2 else ("g08", "g01")


@pytest.fixture
def ucf(tmp_path: Path) -> tuple[Path, Path]:
    videos, splits = tmp_path / "UCF-101", tmp_path / "ucfTrainTestlist"
    splits.mkdir()
    for name in UCF_CLASSES:
        for group in ("g01", "g08"):
            _colour_video(videos / name / f"v_{_ucf_stem(name)}_{group}_c01.avi")
    crlf = "\r\n"
    (splits / "classInd.txt").write_bytes(
        (crlf.join(f"{i} {n}" for i, n in enumerate(UCF_CLASSES, 1)) + crlf * 2).encode())
    for split in (1, 2, 3):
        train, test = _ucf_groups(split)
        rel = [f"{n}/v_{_ucf_stem(n)}_{{}}_c01.avi" for n in UCF_CLASSES]
        (splits / f"trainlist0{split}.txt").write_bytes(
            (crlf.join(f"{r.format(train)} {i}" for i, r in enumerate(rel, 1)) + crlf * 2).encode())
        (splits / f"testlist0{split}.txt").write_bytes((crlf.join(r.format(test) for r in rel) + crlf).encode())
    return videos, splits


def _hmdb_name(name: str, k: int) -> str:
    return f"#{k}_{name.title()}_(Kino)_u_nm_np1_fr_goo_{k}.avi"


@pytest.fixture
def hmdb(tmp_path: Path) -> tuple[Path, Path]:
    videos, splits = tmp_path / "hmdb51", tmp_path / "testTrainMulti_7030_splits"
    splits.mkdir()
    for name in HMDB_CLASSES:
        for k in (1, 2):
            _colour_video(videos / name / _hmdb_name(name, k))
        for split in (1, 2, 3):
            ids = (2, 1) if split == 2 else (1, 2)
            names = [_hmdb_name(name, 1), _hmdb_name(name, 3), _hmdb_name(name, 2)]
            lines = [f"{n} {i} " for n, i in zip(names, (ids[0], 0, ids[1]), strict=True)]  # trailing spaces
            (splits / f"{name}_test_split{split}.txt").write_text("\n".join(lines) + "\n")
    return videos, splits


@pytest.mark.parametrize("split", [1, 2, 3])
def test_ucf101_reads_labels_indices_and_split(ucf: tuple[Path, Path], split: int) -> None:
    videos, splits = ucf
    got = read_ucf101(videos, splits, split)
    train, test = _ucf_groups(split)
    texts = ["apply eye makeup", "handstand pushups", "yo yo"]
    want = [ActionVideo(videos / n / f"v_{_ucf_stem(n)}_{g}_c01.avi", texts[i], i, part)
            for part, g in (("train", train), ("test", test)) for i, n in enumerate(UCF_CLASSES)]
    assert got == want
    assert all(v.path.is_file() for v in got)
    assert read_dataset("ucf101", videos, splits, split) == got


@pytest.mark.parametrize("split", [1, 2, 3])
def test_hmdb51_reads_sorted_classes_and_skips_unused(hmdb: tuple[Path, Path], split: int) -> None:
    videos, splits = hmdb
    got = read_hmdb51(videos, splits, split)
    assert len(got) == 6  # the id-0 entry of each class is not part of the split
    classes = sorted(HMDB_CLASSES)
    for v in got:
        assert v.label == classes[v.label_index].replace("_", " ") and v.path.parent.name == classes[v.label_index]
    first = {v.split for v in got if v.path.name.startswith("#1_")}
    assert first == {"test" if split == 2 else "train"}
    assert [v.split for v in got].count("train") == 3
    assert read_dataset("hmdb51", videos, splits, split) == got


def test_class_names_and_label_text(ucf: tuple[Path, Path], hmdb: tuple[Path, Path]) -> None:
    assert class_names("ucf101", ucf[1]) == UCF_CLASSES
    assert class_names("hmdb51", hmdb[1]) == sorted(HMDB_CLASSES)
    assert label_text("ucf101", "CuttingInKitchen") == "cutting in kitchen"
    assert label_text("ucf101", "YoYo") == "yo yo"
    assert label_text("hmdb51", "brush_hair") == "brush hair"


def _nearest(frame: np.ndarray) -> int:
    mean = frame.reshape(-1, 3).mean(axis=0)
    return int(np.argmin([np.abs(mean - c).sum() for c in COLOURS]))


@pytest.mark.parametrize("num_frames, want", [(4, [0, 3, 6, 9]), (5, [0, 2, 4, 7, 9]), (1, [0]),
                                              (12, [0, 1, 2, 2, 3, 4, 5, 6, 7, 7, 8, 9])])
def test_sample_frames_is_uniform_over_the_video(tmp_path: Path, num_frames: int, want: list[int]) -> None:
    clip = sample_frames(_colour_video(tmp_path / "c.avi"), num_frames, 16)
    assert clip.shape == (num_frames, 16, 16, 3) and clip.dtype == np.uint8
    assert [_nearest(f) for f in clip] == want
    assert np.abs(clip[0].astype(int) - COLOURS[0]).max() < 12  # RGB, not BGR


def test_three_crops_landscape_and_portrait(tmp_path: Path) -> None:
    half = np.zeros((24, 32, 3), np.uint8)
    half[:, :16] = (255, 0, 0)
    half[:, 16:] = (0, 0, 255)
    crops = sample_frames(_write_avi(tmp_path / "wide.avi", [half] * 6), 3, 12, three_crops=True)
    assert crops.shape == (3, 3, 12, 12, 3) and crops.dtype == np.uint8
    left, centre, right = crops[:, 0]
    assert left[:, 0, 0].min() > 200 and right[:, -1, 2].min() > 200  # red left edge, blue right edge
    assert np.array_equal(centre, sample_frames(tmp_path / "wide.avi", 3, 12)[0])
    tall = sample_frames(_colour_video(tmp_path / "tall.avi", w=24, h=32), 2, 12, three_crops=True)
    assert tall.shape == (3, 2, 12, 12, 3)


def test_missing_video_names_split_file_line_and_path(ucf: tuple[Path, Path]) -> None:
    videos, splits = ucf
    gone = videos / "HandstandPushups" / "v_HandStandPushups_g01_c01.avi"
    gone.unlink()
    with pytest.raises(ArtifactError) as exc:
        read_ucf101(videos, splits, 1)
    msg = str(exc.value)
    assert f"{splits / 'testlist01.txt'}:2:" in msg and str(gone) in msg and "\n" not in msg


def test_missing_hmdb_video_names_split_file_line(hmdb: tuple[Path, Path]) -> None:
    videos, splits = hmdb
    (videos / "cartwheel" / _hmdb_name("cartwheel", 2)).unlink()
    with pytest.raises(ArtifactError, match=r"cartwheel_test_split3\.txt:3: listed video .*#2_Cartwheel"):
        read_hmdb51(videos, splits, 3)


@pytest.mark.parametrize("line, match", [("YoYo/v_YoYo_g01_c01.avi 3 extra", "malformed line"),
                                         ("v_YoYo_g01_c01.avi 3", "malformed line"),
                                         ("YoYo/v_YoYo_g01_c01.avi three", "malformed line"),
                                         ("Rafting/v_Rafting_g01_c01.avi 3", "unknown class 'Rafting'"),
                                         ("YoYo/v_YoYo_g01_c01.avi 1", "class index 1 but")])
def test_bad_ucf_lines(ucf: tuple[Path, Path], line: str, match: str) -> None:
    videos, splits = ucf
    path = splits / "trainlist02.txt"
    path.write_bytes(path.read_bytes() + f"{line}\r\n".encode())
    with pytest.raises(ArtifactError, match=match) as exc:
        read_ucf101(videos, splits, 2)
    assert f"{path}:5:" in str(exc.value)  # 3 entries and a trailing blank line come first


def test_bad_hmdb_line_and_missing_split_file(hmdb: tuple[Path, Path]) -> None:
    videos, splits = hmdb
    path = splits / "brush_hair_test_split1.txt"
    path.write_text(path.read_text() + "clip.avi 7\n")
    with pytest.raises(ArtifactError, match=rf"{path}:4: malformed line"):
        read_hmdb51(videos, splits, 1)
    (splits / "cartwheel_test_split2.txt").unlink()  # present for splits 1 and 3, so a class is missing
    with pytest.raises(ArtifactError, match=r"cartwheel_test_split2\.txt: split file not found"):
        read_hmdb51(videos, splits, 2)


def test_missing_ucf_split_file(ucf: tuple[Path, Path]) -> None:
    (ucf[1] / "testlist03.txt").unlink()
    with pytest.raises(ArtifactError, match=r"testlist03\.txt: split file not found"):
        read_ucf101(*ucf, 3)


@pytest.mark.parametrize("dataset", ["ucf101", "hmdb51"])
@pytest.mark.parametrize("split", [0, 4, True])
def test_split_outside_official_three(ucf: tuple[Path, Path], dataset: str, split: int) -> None:
    with pytest.raises(ConfigError, match="official splits 1, 2, 3"):
        read_dataset(dataset, *ucf, split)  # type: ignore[arg-type]


def test_unknown_dataset_and_missing_root(ucf: tuple[Path, Path], tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="kinetics"):
        read_dataset("kinetics", *ucf, 1)  # type: ignore[arg-type]
    with pytest.raises(ArtifactError, match="video root not found"):
        read_ucf101(tmp_path / "nowhere", ucf[1], 1)


@pytest.mark.parametrize("content", [b"not a video at all " * 50, b""])
def test_corrupt_video_is_named(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "v_Broken_g01_c01.avi"
    path.write_bytes(content)
    with pytest.raises(ArtifactError, match="corrupt or unsupported video") as exc:
        sample_frames(path, 4, 16)
    assert str(path) in str(exc.value)


def test_video_in_train_and_test_is_refused(ucf: tuple[Path, Path]) -> None:
    videos, splits = ucf
    path = splits / "testlist01.txt"
    path.write_bytes(path.read_bytes() + b"YoYo/v_YoYo_g08_c01.avi\r\n")  # already in trainlist01
    with pytest.raises(ArtifactError, match=r"split 1 lists .*v_YoYo_g08_c01\.avi twice"):
        read_ucf101(videos, splits, 1)
