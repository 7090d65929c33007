"""EgoSchema and NExT-QA in their public on-disk layouts as one QAItem type, per-type accuracy, and the EgoSchema
submission CSV. Evaluation-only adapters for the paper tier (thesis §5.4.1, Tables 5.2 / 5.3): nothing trains on
them, and every broken input is one ArtifactError line naming the file and the fix."""

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import ArtifactError, ConfigError
from pipeline.io.atomic import atomic_path

NUM_OPTIONS = 5
NEXTQA_SPLITS = ("train", "val", "test")
NEXTQA_TYPES = {"CW": "causal", "CH": "causal", "TN": "temporal", "TC": "temporal", "TP": "temporal",
                "DC": "descriptive", "DL": "descriptive", "DO": "descriptive"}
NEXTQA_COLUMNS = ("video", "question", "answer", "qid", "type", *(f"a{i}" for i in range(NUM_OPTIONS)))


@dataclass(frozen=True)
class QAItem:
    """One 5-way multiple-choice video question; answer_idx is None where the dataset keeps the answer private."""

    qid: str
    video: Path
    question: str
    candidates: list[str]
    answer_idx: int | None
    qtype: str  # NExT-QA: "causal" | "temporal" | "descriptive"; EgoSchema: "egoschema"


def _need_file(path: Path, fix: str) -> None:
    """Fail with the file named when the layout's file is absent."""
    if not path.is_file():
        raise ArtifactError(f"{path}: not found; {fix}")


def _read_json(path: Path, fix: str) -> Any:
    """A JSON file's value; a missing or malformed file is one error line naming it."""
    _need_file(path, fix)
    try:
        return json.loads(path.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{path}: malformed JSON ({exc.msg} at line {exc.lineno}); {fix}") from None


def _answer(raw: Any, where: str, fix: str) -> int:
    """An answer index in 0..4 (an int, or a digit string from a CSV)."""
    value = raw.strip() if isinstance(raw, str) else raw
    if isinstance(value, str) and value.lstrip("-").isdigit():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < NUM_OPTIONS:
        raise ArtifactError(f"{where}: answer {raw!r} is not an option index 0..{NUM_OPTIONS - 1}; {fix}")
    return value


def _options(row: dict[str, Any], keys: list[str], where: str, fix: str) -> list[str]:
    """The five option texts; a missing or blank one is an error."""
    for key in keys:
        if not isinstance(row.get(key), str) or not row[key].strip():
            raise ArtifactError(f"{where}: option {key!r} is missing or empty; {fix}")
    return [row[key].strip() for key in keys]


def _question(raw: str | None, where: str, fix: str) -> str:
    """The question text; an empty one is an error (nothing to ask the model)."""
    if not (raw or "").strip():
        raise ArtifactError(f"{where}: the question is empty; {fix}")
    return (raw or "").strip()


def _video(path: Path, fix: str) -> Path:
    """The video file, which must exist: nothing is skipped silently."""
    if not path.is_file():
        raise ArtifactError(f"{path}: video not found; {fix}")
    return path


def read_egoschema(root: Path, subset: bool = True) -> list[QAItem]:
    """EgoSchema (github.com/egoschema/EgoSchema): questions.json, subset_answers.json, videos/{q_uid}.mp4.
    subset=True: the 500 questions with public answers; False: all questions, answer_idx None where private."""
    root = Path(root)
    if not root.is_dir():
        raise ArtifactError(f"{root}: EgoSchema root not found; clone github.com/egoschema/EgoSchema there")
    q_path, a_path = root / "questions.json", root / "subset_answers.json"
    fix = "restore it from github.com/egoschema/EgoSchema"
    questions, answers = _read_json(q_path, fix), _read_json(a_path, fix)
    if not isinstance(questions, list):
        raise ArtifactError(f"{q_path}: expected a JSON list of questions, got {type(questions).__name__}; {fix}")
    if not isinstance(answers, dict):
        raise ArtifactError(f"{a_path}: expected a JSON object {{q_uid: answer}}, got {type(answers).__name__}; {fix}")
    answers = {uid: _answer(v, f"{a_path}: q_uid {uid!r}", fix) for uid, v in answers.items()}
    keys = [f"option {i}" for i in range(NUM_OPTIONS)]
    items, seen = [], set()
    for n, q in enumerate(questions):
        uid = q.get("q_uid") if isinstance(q, dict) else None
        where = f"{q_path}: question {n} (q_uid {uid!r})"
        if not isinstance(uid, str) or not uid or not isinstance(q.get("question"), str):
            raise ArtifactError(f"{where}: needs string 'q_uid' and 'question' fields; {fix}")
        _question(q["question"], where, fix)
        if uid in seen:
            raise ArtifactError(f"{where}: duplicate q_uid; {fix}")
        seen.add(uid)
        if subset and uid not in answers:
            continue
        candidates = _options(q, keys, where, fix)
        video = _video(root / "videos" / f"{uid}.mp4", "download the EgoSchema videos into videos/ (download.py)")
        items.append(QAItem(uid, video, q["question"].strip(), candidates, answers.get(uid), "egoschema"))
    if stray := sorted(set(answers) - seen):
        raise ArtifactError(f"{a_path}: {len(stray)} answered q_uid(s) absent from questions.json, e.g. "
                            f"{stray[0]!r}; restore both files from the same EgoSchema release")
    return items


def write_egoschema_submission(path: Path, predictions: dict[str, int]) -> None:
    """The CSV EgoSchema's evaluation server takes: header q_uid,answer, rows sorted by q_uid; written atomically."""
    path = Path(path)
    if not predictions:
        raise ArtifactError(f"{path}: no predictions to write; run MVU on the EgoSchema questions first")
    rows = [(uid, _answer(a, f"{path}: prediction for q_uid {uid!r}", "predict an option index"))
            for uid, a in sorted(predictions.items())]
    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(("q_uid", "answer"))
        writer.writerows(rows)


def read_nextqa(root: Path, split: str) -> list[QAItem]:
    """NExT-QA (github.com/doc-doc/NExT-QA): {split}.csv, map_vid_vidorID.json, NExTVideo/{dir}/{vidorid}.mp4;
    qid is f"{video}_{qid}", the type code mapped to causal / temporal / descriptive."""
    if split not in NEXTQA_SPLITS:
        raise ConfigError(f"split: got {split!r}; NExT-QA has the splits {', '.join(NEXTQA_SPLITS)} - use one")
    root = Path(root)
    if not root.is_dir():
        raise ArtifactError(f"{root}: NExT-QA root not found; put the doc-doc/NExT-QA annotations and NExTVideo there")
    csv_path, map_path = root / f"{split}.csv", root / "map_vid_vidorID.json"
    fix = "restore it from the NExT-QA release (github.com/doc-doc/NExT-QA)"
    vid_map = _read_json(map_path, fix)
    if not isinstance(vid_map, dict):
        raise ArtifactError(f"{map_path}: expected a JSON object {{video id: 'dir/vidorid'}}; {fix}")
    _need_file(csv_path, fix)
    items, seen = [], set()
    with csv_path.open(newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f)
        if missing := [c for c in NEXTQA_COLUMNS if c not in (reader.fieldnames or [])]:
            raise ArtifactError(f"{csv_path}: header lacks column(s) {', '.join(missing)}; {fix}")
        for row in reader:
            where = f"{csv_path}:{reader.line_num}"
            video_id, code = (row["video"] or "").strip(), (row["type"] or "").strip()
            if code not in NEXTQA_TYPES:
                raise ArtifactError(f"{where}: unknown question type {code!r}; expected one of "
                                    f"{', '.join(NEXTQA_TYPES)}; {fix}")
            if not isinstance(vid_map.get(video_id), str):
                raise ArtifactError(f"{where}: video id {video_id!r} has no 'dir/vidorid' entry in {map_path}; {fix}")
            qid = f"{video_id}_{(row['qid'] or '').strip()}"
            if qid in seen:
                raise ArtifactError(f"{where}: duplicate question {qid!r}; {fix}")
            seen.add(qid)
            question = _question(row["question"], f"{where} (question {qid!r})", fix)
            candidates = _options(row, [f"a{i}" for i in range(NUM_OPTIONS)], where, fix)
            answer = _answer(row["answer"], where, fix)
            video = _video(root / "NExTVideo" / f"{vid_map[video_id]}.mp4", "download NExTVideo into the root")
            items.append(QAItem(qid, video, question, candidates, answer, NEXTQA_TYPES[code]))
    return items


def accuracy_by_qtype(items: Sequence[QAItem], predictions: dict[str, int]) -> dict[str, dict[str, float]]:
    """Per qtype and "all": {"accuracy": fraction right, "n": items}, over the items with a public answer
    (Table 5.3's Cau. / Tem. / Des. / All). A missing prediction for an answered item is an error."""
    right: dict[str, list[bool]] = {}
    for item in items:
        if item.answer_idx is None:
            continue
        if item.qid not in predictions:
            raise ArtifactError(f"predictions: none for question {item.qid!r}; predict every answered item")
        hit = predictions[item.qid] == item.answer_idx
        right.setdefault(item.qtype, []).append(hit)
        right.setdefault("all", []).append(hit)
    if not right:
        raise ArtifactError("items: none has a public answer; score the EgoSchema full set on its evaluation server")
    return {k: {"accuracy": sum(v) / len(v), "n": len(v)} for k, v in sorted(right.items())}
