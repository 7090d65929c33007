"""MetaWorld instruction QA (§5.6.4, Tables 5.4 / 5.10), evaluation only: one question a demo episode, its
instruction among 4 others, answered by Just-LLM, SF-VLM and MVU (OMT of the segmentation tracks), per camera."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.boxes.detect import segmentation_boxes
from pipeline.data.videos import uniform_frames
from pipeline.errors import ArtifactError
from pipeline.io import load_npy, read_table
from pipeline.likelihood import Reduction
from pipeline.mvu.extract import Modalities, track_modalities
from pipeline.mvu.questions import Question
from pipeline.mvu.rows import ROWS, Context
from pipeline.mvu.scoring import accuracy, score_row
from pipeline.mvu.tracker import Track
from pipeline.report.outcomes import NO_SEED

# the public MVU code's robotics question (§5.6.4), asked with 5 instructions as candidates
METAWORLD_QUESTION = ("Taking into account all the actions performed by the robot, what can you deduce about the "
                      "primary objective and focus within the video content?")


def metaworld_items(demos_dir: Path, frames: int, seed: int) -> list[dict[str, Any]]:
    """One question per demo episode: its instruction among 4 others drawn from other tasks' instructions (the answer
    at a uniform position), the centre frame and segmentation tracks (task object and gripper) on `frames`."""
    episodes = sorted(read_table(Path(demos_dir) / "episodes.parquet", "episodes").to_pylist(),
                      key=lambda e: e["episode_id"])
    out = []
    for e, question in zip(episodes, metaworld_questions(episodes, seed, f"{demos_dir}/episodes.parquet"),
                           strict=True):
        folder = Path(demos_dir) / "episodes" / e["episode_id"]
        rgb = load_npy(folder / "rgb.npy", np.uint8, 4, mmap=True)
        seg = load_npy(folder / "seg.npy", np.uint8, 3, mmap=True)
        idx = uniform_frames(len(rgb), frames)
        tracks: dict[str, Track] = {}
        for k, f in enumerate(idx):
            for d in segmentation_boxes(np.asarray(seg[f]), e["object_name"]):
                t = tracks.setdefault(d.category, Track(len(tracks), d.category, [], []))
                t.frames.append(k)
                t.boxes.append(d.box)
        out.append({"episode_id": e["episode_id"], "task": e["task"], "camera": e["camera"], "seed": int(e["seed"]),
                    "split": e["split"], "frame": np.asarray(rgb[len(rgb) // 2]), "tracks": list(tracks.values()),
                    "object": next(iter(tracks), None), "question": question,
                    "width": int(rgb.shape[2]), "height": int(rgb.shape[1])})
    return out


def metaworld_questions(episodes: Sequence[dict[str, Any]], seed: int, where: str = "episodes") -> list[Question]:
    """The instruction QA of `episodes` (in this order, the stage's: by episode id): each one's instruction among 4
    others drawn from the other tasks' instructions, the answer at a uniform position."""
    instructions = sorted({e["instruction"] for e in episodes})
    if len(instructions) < 5:
        raise ArtifactError(f"{where}: {len(instructions)} distinct instructions; the MetaWorld QA needs 5 (add "
                            "demos.tasks) or set mvu.metaworld: false")
    rng = np.random.default_rng(seed)
    out = []
    for e in episodes:
        others = [i for i in instructions if i != e["instruction"]]
        wrong = [str(x) for x in rng.choice(others, 4, replace=False)]
        pos = int(rng.integers(5))
        out.append(Question(e["episode_id"], METAWORLD_QUESTION, tuple(wrong[:pos] + [e["instruction"]] + wrong[pos:]),
                            pos, "metaworld"))
    return out


def metaworld_context(items: Sequence[dict[str, Any]], anonymous: bool) -> Context:
    """OMT of the segmentation tracks; `anonymous` names the task object "object" (its MuJoCo name is the
    instruction's noun, e.g. "door" in "open the door")."""
    tools = {}
    for it in items:
        tracks = [Track(t.track_id, "object" if anonymous and t.category != "gripper" else t.category, t.frames,
                        t.boxes) for t in it["tracks"]]
        osl, omt = track_modalities(tracks, it["width"], it["height"])
        tools[it["episode_id"]] = Modalities([t.category for t in tracks], osl, omt)
    ids = [it["episode_id"] for it in items]
    return Context({it["episode_id"]: it["frame"] for it in items}, tools, tools,
                   {v: ids[(k + 1) % len(ids)] for k, v in enumerate(ids)})


def score_metaworld(vlm: Any, items: Sequence[dict[str, Any]], model_seed: int = NO_SEED, *,
                    reduction: Reduction = "mean") -> dict[str, Any]:
    """Just-LLM, SF-VLM and MVU (OMT) on the instruction QA, per camera and weighted by size (Tables 5.4 / 5.10);
    `model_seed`: the fine-tune seed of `vlm` (every row is that model)."""
    questions = [it["question"] for it in items]
    named, anon = metaworld_context(items, False), metaworld_context(items, True)
    rows: dict[str, list[bool]] = {
        "just_llm": score_row(vlm, ROWS["just_llm"], questions, named, reduction=reduction),
        "sf_vlm": score_row(vlm, ROWS["sf_vlm"], questions, named, reduction=reduction),
        "omt": score_row(vlm, ROWS["omt"], questions, named, reduction=reduction),
        "omt_anonymous": score_row(vlm, ROWS["omt"], questions, anon, reduction=reduction),
    }
    cameras = sorted({it["camera"] for it in items})
    per_camera = {c: {r: accuracy([ok for ok, it in zip(v, items, strict=True) if it["camera"] == c])
                      for r, v in rows.items()} for c in cameras}
    return {"rows": {r: accuracy(v) for r, v in rows.items()}, "per_camera": per_camera, "chance": 0.2,
            "correct": {r: [int(c) for c in v] for r, v in rows.items()}, "episodes": len(items),
            "model_seed": model_seed}
