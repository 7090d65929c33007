"""EgoSchema / NExT-QA readers on tiny real layouts, the submission CSV, per-type accuracy, and the one-line errors."""

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.errors import ArtifactError, ConfigError
from pipeline.mvu.adapters import (
    QAItem,
    accuracy_by_qtype,
    read_egoschema,
    read_nextqa,
    write_egoschema_submission,
)

EGO_UIDS = ["b-uid", "a-uid", "c-uid"]  # c-uid has no public answer
EGO_ANSWERS = {"b-uid": 3, "a-uid": 0}
NEXT_HEADER = "video,frame_count,width,height,question,answer,qid,type,a0,a1,a2,a3,a4"
NEXT_ROWS = [  # video, question, answer, qid, type
    ("2440175990", "why did the boy pick up the ball", 1, 4, "CW"),
    ("2440175990", "what did the boy do after falling", 4, 7, "TN"),
    ("5333075105", "where is this video taken", 2, 0, "DL"),
]
NEXT_MAP = {"2440175990": "1106/2440175990", "5333075105": "0010/5333075105"}


def _write_mp4(path: Path) -> Path:
    """A real 8-frame 32x32 mp4v video."""
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 8, (32, 32))
    assert writer.isOpened()
    for i in range(8):
        writer.write(np.full((32, 32, 3), i * 30, np.uint8))
    writer.release()
    assert path.stat().st_size > 0
    return path


def _ego_question(uid: str) -> dict[str, str]:
    return {"q_uid": uid, "google_drive_id": f"drive-{uid}", "question": f"What is c doing in {uid}?",
            **{f"option {i}": f"{uid} option {i}" for i in range(5)}}


@pytest.fixture
def ego(tmp_path: Path) -> Path:
    root = tmp_path / "EgoSchema"
    root.mkdir()
    (root / "questions.json").write_text(json.dumps([_ego_question(u) for u in EGO_UIDS]))
    (root / "subset_answers.json").write_text(json.dumps(EGO_ANSWERS))
    for uid in EGO_UIDS:
        _write_mp4(root / "videos" / f"{uid}.mp4")
    return root


def _next_csv(rows: list[tuple]) -> str:
    lines = [NEXT_HEADER] + [f"{v},1200,640,480,{q},{a},{qid},{t},{v}-{qid} a0,{v}-{qid} a1,{v}-{qid} a2,"
                             f"{v}-{qid} a3,{v}-{qid} a4" for v, q, a, qid, t in rows]
    return "\n".join(lines) + "\n"


@pytest.fixture
def nextqa(tmp_path: Path) -> Path:
    root = tmp_path / "NExT-QA"
    root.mkdir()
    (root / "val.csv").write_text(_next_csv(NEXT_ROWS))
    (root / "map_vid_vidorID.json").write_text(json.dumps(NEXT_MAP))
    for rel in NEXT_MAP.values():
        _write_mp4(root / "NExTVideo" / f"{rel}.mp4")
    return root


def _fails(kind: type[Exception], call: Callable[[], object], *names: str) -> str:
    """The call raises `kind` with a one-line message naming every one of `names`."""
    with pytest.raises(kind) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for name in names:
        assert name in message, (name, message)
    return message


def test_egoschema_subset(ego: Path) -> None:
    items = read_egoschema(ego)
    assert [i.qid for i in items] == ["b-uid", "a-uid"]  # file order, answered only
    first = items[0]
    assert isinstance(first, QAItem)
    assert first.video == ego / "videos" / "b-uid.mp4"
    assert first.question == "What is c doing in b-uid?"
    assert first.candidates == [f"b-uid option {i}" for i in range(5)]
    assert first.answer_idx == 3 and items[1].answer_idx == 0
    assert {i.qtype for i in items} == {"egoschema"}


def test_egoschema_full(ego: Path) -> None:
    items = read_egoschema(ego, subset=False)
    assert [(i.qid, i.answer_idx) for i in items] == [("b-uid", 3), ("a-uid", 0), ("c-uid", None)]


def test_egoschema_full_needs_every_video_subset_only_its_own(ego: Path) -> None:
    (ego / "videos" / "c-uid.mp4").unlink()
    assert len(read_egoschema(ego)) == 2  # the subset does not need c-uid's video
    _fails(ArtifactError, lambda: read_egoschema(ego, subset=False), "c-uid.mp4")


def test_submission_csv(tmp_path: Path) -> None:
    path = tmp_path / "out" / "submission.csv"
    write_egoschema_submission(path, {"c-uid": 4, "a-uid": 0, "b-uid": 2})
    assert path.read_text() == "q_uid,answer\na-uid,0\nb-uid,2\nc-uid,4\n"
    assert [p.name for p in path.parent.iterdir()] == ["submission.csv"]  # no temp file left


def test_submission_rejects_bad_predictions(tmp_path: Path) -> None:
    path = tmp_path / "submission.csv"
    _fails(ArtifactError, lambda: write_egoschema_submission(path, {"a-uid": 5}), "submission.csv", "a-uid")
    _fails(ArtifactError, lambda: write_egoschema_submission(path, {}), "submission.csv")
    assert not path.exists()


def test_nextqa_parsing(nextqa: Path) -> None:
    items = read_nextqa(nextqa, "val")
    assert [i.qid for i in items] == ["2440175990_4", "2440175990_7", "5333075105_0"]
    assert [i.qtype for i in items] == ["causal", "temporal", "descriptive"]
    assert [i.answer_idx for i in items] == [1, 4, 2]
    first = items[0]
    assert first.video == nextqa / "NExTVideo" / "1106" / "2440175990.mp4"
    assert first.question == "why did the boy pick up the ball"
    assert first.candidates == [f"2440175990-4 a{i}" for i in range(5)]
    assert all(isinstance(i.answer_idx, int) for i in items)


@pytest.mark.parametrize("code, qtype", [("CW", "causal"), ("CH", "causal"), ("TN", "temporal"), ("TC", "temporal"),
                                         ("TP", "temporal"), ("DC", "descriptive"), ("DL", "descriptive"),
                                         ("DO", "descriptive")])
def test_nextqa_type_codes(nextqa: Path, code: str, qtype: str) -> None:
    (nextqa / "test.csv").write_text(_next_csv([("5333075105", "q", 0, 1, code)]))
    assert [i.qtype for i in read_nextqa(nextqa, "test")] == [qtype]


def test_accuracy_by_qtype(nextqa: Path, ego: Path) -> None:
    items = read_nextqa(nextqa, "val") + read_egoschema(ego, subset=False)
    predictions = {"2440175990_4": 1, "2440175990_7": 0, "5333075105_0": 2, "b-uid": 3, "a-uid": 1}  # c-uid: none
    assert accuracy_by_qtype(items, predictions) == {
        "all": {"accuracy": 3 / 5, "n": 5}, "causal": {"accuracy": 1.0, "n": 1},
        "descriptive": {"accuracy": 1.0, "n": 1}, "egoschema": {"accuracy": 0.5, "n": 2},
        "temporal": {"accuracy": 0.0, "n": 1}}
    del predictions["a-uid"]
    _fails(ArtifactError, lambda: accuracy_by_qtype(items, predictions), "a-uid")
    _fails(ArtifactError, lambda: accuracy_by_qtype([i for i in items if i.answer_idx is None], {}), "public answer")


def _edit_json(path: Path, edit: Callable[[object], object]) -> None:
    """Rewrite a JSON file after `edit` changed its value in place."""
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_egoschema_errors(ego: Path, tmp_path: Path) -> None:
    _fails(ArtifactError, lambda: read_egoschema(tmp_path / "nowhere"), "nowhere")
    (ego / "videos" / "a-uid.mp4").unlink()
    _fails(ArtifactError, lambda: read_egoschema(ego), "a-uid.mp4")
    _write_mp4(ego / "videos" / "a-uid.mp4")
    _edit_json(ego / "subset_answers.json", lambda d: d.update({"a-uid": 5}))
    _fails(ArtifactError, lambda: read_egoschema(ego), "subset_answers.json", "a-uid")
    _edit_json(ego / "subset_answers.json", lambda d: d.update({"a-uid": 0, "ghost": 1}))
    _fails(ArtifactError, lambda: read_egoschema(ego), "subset_answers.json", "ghost")
    (ego / "subset_answers.json").write_text(json.dumps(EGO_ANSWERS))
    _edit_json(ego / "questions.json", lambda d: d[1].pop("option 3"))
    _fails(ArtifactError, lambda: read_egoschema(ego), "questions.json", "option 3", "a-uid")
    (ego / "questions.json").write_text('[{"q_uid": "a-uid",')
    _fails(ArtifactError, lambda: read_egoschema(ego), "questions.json", "malformed JSON")
    (ego / "questions.json").unlink()
    _fails(ArtifactError, lambda: read_egoschema(ego), "questions.json", "not found")
    (ego / "questions.json").write_text(json.dumps([_ego_question(u) for u in EGO_UIDS]))
    (ego / "subset_answers.json").unlink()
    _fails(ArtifactError, lambda: read_egoschema(ego), "subset_answers.json", "not found")


def _nextqa_row(nextqa: Path, row: tuple) -> None:
    (nextqa / "val.csv").write_text(_next_csv([*NEXT_ROWS, row]))


def test_nextqa_errors(nextqa: Path, tmp_path: Path) -> None:
    _fails(ConfigError, lambda: read_nextqa(nextqa, "dev"), "dev")
    _fails(ArtifactError, lambda: read_nextqa(tmp_path / "nowhere", "val"), "nowhere")
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "test"), "test.csv", "not found")
    _nextqa_row(nextqa, ("5333075105", "q", 7, 1, "CW"))
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "val.csv:5", "answer")
    _nextqa_row(nextqa, ("5333075105", "q", 0, 1, "XX"))
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "val.csv:5", "'XX'")
    _nextqa_row(nextqa, ("999", "q", 0, 1, "CW"))
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "val.csv:5", "'999'", "map_vid_vidorID.json")
    (nextqa / "val.csv").write_text(_next_csv(NEXT_ROWS).replace("5333075105-0 a2", ""))
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "val.csv:4", "'a2'")
    (nextqa / "val.csv").write_text(_next_csv(NEXT_ROWS).replace(",a4\n", "\n", 1))
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "val.csv", "a4")
    (nextqa / "val.csv").write_text(_next_csv(NEXT_ROWS))
    (nextqa / "NExTVideo" / "0010" / "5333075105.mp4").unlink()
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "5333075105.mp4")
    (nextqa / "map_vid_vidorID.json").write_text("{not json")
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "map_vid_vidorID.json", "malformed JSON")
    (nextqa / "map_vid_vidorID.json").unlink()
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "map_vid_vidorID.json", "not found")


@pytest.mark.parametrize("blank", ["", "   "])
def test_an_empty_question_is_one_line_naming_the_file_and_row(nextqa: Path, ego: Path, blank: str) -> None:
    _nextqa_row(nextqa, ("5333075105", blank, 0, 1, "CW"))
    _fails(ArtifactError, lambda: read_nextqa(nextqa, "val"), "val.csv:5", "'5333075105_1'", "question is empty")
    _edit_json(ego / "questions.json", lambda d: d[1].update({"question": blank}))
    _fails(ArtifactError, lambda: read_egoschema(ego), "questions.json: question 1", "a-uid", "question is empty")
