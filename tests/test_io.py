"""Artifact I/O: schema rejection with a clear message, atomic writes, no pickle."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from pipeline.errors import ArtifactError
from pipeline.io import (
    MARKER,
    atomic_dir,
    atomic_path,
    check_replaceable,
    load_npy,
    load_safetensors,
    read_table,
    save_npy,
    save_safetensors,
    to_table,
    write_table,
)

ROW = {"video_id": "v0", "question": "What is the red circle doing?", "candidates": ["a", "b", "c", "d", "e"],
       "answer_idx": 2, "qtype": "motion"}


def test_table_roundtrip(tmp_path: Path) -> None:
    write_table(tmp_path / "qa.parquet", [ROW], "qa")
    table = read_table(tmp_path / "qa.parquet", "qa")
    assert table.to_pylist() == [ROW]


def test_wrong_typed_column_is_rejected_naming_file_and_column(tmp_path: Path) -> None:
    path = tmp_path / "qa.parquet"
    bad = pa.table({**{k: [v] for k, v in ROW.items()}, "answer_idx": ["two"]})
    pq.write_table(bad, path)
    with pytest.raises(ArtifactError, match=rf"{path}: column 'answer_idx' has type string, expected int32"):
        read_table(path, "qa")


def test_missing_column_and_corrupt_file_are_rejected(tmp_path: Path) -> None:
    path = tmp_path / "qa.parquet"
    pq.write_table(to_table([ROW], "qa").drop_columns(["qtype"]), path)
    with pytest.raises(ArtifactError, match=r"missing column 'qtype'"):
        read_table(path, "qa")
    write_table(path, [ROW], "qa")
    path.write_bytes(path.read_bytes()[: 40])  # truncated file
    with pytest.raises(ArtifactError, match=rf"{path}: not a readable Parquet file"):
        read_table(path, "qa")
    with pytest.raises(ArtifactError, match="file not found"):
        read_table(tmp_path / "absent.parquet", "qa")


def test_rows_that_do_not_fit_are_rejected_before_writing(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match="do not fit"):
        write_table(tmp_path / "qa.parquet", [{**ROW, "answer_idx": "x"}], "qa")
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "out.npy"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("crash mid-write")
    assert list(tmp_path.iterdir()) == []


def test_npy_and_safetensors(tmp_path: Path) -> None:
    arr = np.arange(24, dtype=np.uint8).reshape(2, 3, 4)
    save_npy(tmp_path / "a.npy", arr)
    np.testing.assert_array_equal(load_npy(tmp_path / "a.npy", dtype="uint8", ndim=3), arr)
    with pytest.raises(ArtifactError, match="dtype uint8, expected float32"):
        load_npy(tmp_path / "a.npy", dtype="float32")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ArtifactError, match="not a readable .npy"):
        load_npy(tmp_path / "obj.npy", mmap=False)  # object arrays need pickle: refused
    save_safetensors(tmp_path / "w.safetensors", {"w": torch.ones(2, 2)})
    assert torch.equal(load_safetensors(tmp_path / "w.safetensors")["w"], torch.ones(2, 2))
    (tmp_path / "bad.safetensors").write_bytes(b"\x00" * 5)
    with pytest.raises(ArtifactError, match="bad.safetensors"):
        load_safetensors(tmp_path / "bad.safetensors")


def test_atomic_dir_replaces_whole_or_keeps_the_old_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with atomic_dir(out, "s") as tmp:  # a new folder
        (tmp / "old.txt").write_text("old")
    assert (out / MARKER).read_text() == "s\n"
    with pytest.raises(RuntimeError), atomic_dir(out, "s") as tmp:
        (tmp / "new.txt").write_text("half")
        raise RuntimeError("crash mid-stage")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and (out / "old.txt").is_file()
    with atomic_dir(out, "s") as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "new.txt"]  # old.txt did not survive
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("owner", [None, "other"])
def test_atomic_dir_refuses_a_folder_it_did_not_make_and_leaves_it_untouched(tmp_path: Path, owner) -> None:
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "holiday.mp4").write_bytes(b"precious")
    if owner:
        (clips / MARKER).write_text(f"{owner}\n")
    with pytest.raises(ArtifactError, match=f"{clips}: not empty and not a folder of stage `s`"), \
            atomic_dir(clips, "s") as tmp:
        (tmp / "x").write_text("never swapped in")
    assert (clips / "holiday.mp4").read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clips"]
    file = tmp_path / "file"
    file.write_text("a file")
    with pytest.raises(ArtifactError, match="is not a folder"):
        check_replaceable(file, "s")
    (tmp_path / "empty").mkdir()
    check_replaceable(tmp_path / "empty", "s")  # an empty folder may be filled


@pytest.mark.parametrize("stage", ["world", "demos", "flow"])
def test_every_stage_refuses_an_out_folder_it_did_not_make_before_any_work(tmp_path: Path, stage: str) -> None:
    """`langvideo flow --out ~/clips` (the VIDEO argument forgotten) must not train and then wipe ~/clips."""
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "holiday.mp4").write_bytes(b"precious")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-m", "pipeline", stage, "--out", str(clips), "--reports",
                           str(tmp_path / "reports")], cwd=root, capture_output=True, text=True)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"error: {clips}: not empty"), lines
    assert sorted(p.name for p in clips.iterdir()) == ["holiday.mp4"] and not (tmp_path / "reports").exists()
    assert (clips / "holiday.mp4").read_bytes() == b"precious"
