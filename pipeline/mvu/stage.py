"""Stage `mvu` (thesis chapter 5): the vision tools extract GOI / OSL / OMT from every shapes-world video
(data/mvu/modalities.parquet), one V-LLM is fine-tuned once on training-video QA drawn uniformly over the row
configurations (a deviation: no pretrained VLM exists here, §5.4 uses one untrained), and every row is that same
model given different inputs, answering by likelihood selection (eqs 5.4–5.5) on held-out videos; plus the
MetaWorld instruction QA (Tables 5.4 / 5.10), evaluation only."""

from __future__ import annotations

import copy
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.boxes.detect import ColourShapeDetector, OwlViTDetector, segmentation_boxes
from pipeline.data.videos import WorldVideos, uniform_frames
from pipeline.data.world import SPLITS
from pipeline.data.world_qa import MOTIONS
from pipeline.errors import ArtifactError, one_line
from pipeline.io import atomic_dir, check_replaceable, load_npy, read_table
from pipeline.locvlm.data import CAPTION_QUESTION
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.mvu.extract import (
    Modalities,
    Timer,
    caption_texts,
    oracle_modalities,
    tool_modalities,
    track_modalities,
    write_modalities,
)
from pipeline.mvu.likelihood import likelihood_scores_vlm, likelihood_select
from pipeline.mvu.open_ended import Judge, Judgement, judge_all, make_judge, open_prompt
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.report import mvu_claims, mvu_markdown, mvu_outcomes, seed_mean_accuracy
from pipeline.mvu.templates import (
    NWAY_QUESTION,
    PAPER_CAPTIONER_PROMPT,
    frame_item,
    listed,
    ls_prompt,
    naive_prompt,
    parse_object_list,
    with_modality,
)
from pipeline.mvu.tracker import Track, Tracker, idf1_many
from pipeline.mvu.vlm import Captioner, Trainee, check_text_llm, frames_to_pixels, load_vlm, widen
from pipeline.report import write_report
from pipeline.report.claims import interval95
from pipeline.report.outcomes import NO_SEED, outcomes_path, write_outcomes
from pipeline.train import fit
from pipeline.train.device import resolve_device, set_deterministic

# the public MVU code's robotics question (§5.6.4), asked with 5 instructions as candidates
METAWORLD_QUESTION = ("Taking into account all the actions performed by the robot, what can you deduce about the "
                      "primary objective and focus within the video content?")


@dataclass(frozen=True)
class Row:
    """One row's inputs to the same model: which frames, which modality list from where, which prompt form."""

    image: str | None = "centre"   # None: Just-LLM; centre: the video's centre frame; other: another video's;
    #                                video: `frames` uniform frames pooled (§4.5.4, the multi-frame VLM)
    modality: str | None = None    # goi | osl | omt (eq 5.1: each replaces the previous list, §5.3.3) | frames
    source: str = "tools"          # tools | oracle (the world's exact boxes) | other (another video's tools) |
    #                                f<n> (the tools on n frames, Table 5.16)
    form: str = "ls"               # ls: Table 5.11, candidates listed; naive: LS-Naive (Table 5.12); nway: every
    #                                motion label a candidate under a generic question (§5.2.1, Table 5.15);
    #                                open: no candidates, the answer generated (§5.6.10, Table 5.13)
    frames: int = 0                # frames of the LLoVi descriptions or of the pooled video
    trained: bool = True           # a configuration the fine-tune draws from
    base: bool = False             # scored with the untuned V-LLM (the thesis's protocol)


ROWS: dict[str, Row] = {
    "just_llm": Row(image=None), "sf_vlm": Row(), "goi": Row(modality="goi"), "osl": Row(modality="osl"),
    "omt": Row(modality="omt"), "ls_naive": Row(modality="omt", form="naive"),
    "nway_sf_vlm": Row(form="nway"), "nway_omt": Row(modality="omt", form="nway"),
    "omt_other_video": Row(modality="omt", source="other", trained=False),
    "frame_other_video": Row(image="other", modality="omt", trained=False),
    "oracle_osl": Row(modality="osl", source="oracle", trained=False),
    "oracle_omt": Row(modality="omt", source="oracle", trained=False),
    "zero_shot": Row(modality="omt", trained=False, base=True),
}
MAIN_ROWS = ("just_llm", "sf_vlm", "goi", "osl", "omt")  # Tables 5.1 / 5.5, on every question type
OPEN_ROWS = {r: Row(modality=ROWS[r].modality, form="open", trained=False) for r in ("sf_vlm", "omt")}  # Table 5.13


def all_rows(cfg: MVUConfig) -> dict[str, Row]:
    """ROWS and the rows whose frame counts are params: OMT at other frame counts (Table 5.16), LLoVi-style
    descriptions (Table 5.7, trained: the same final model answers from them) and the untuned multi-frame V-LLM
    (Table 5.18)."""
    rows = dict(ROWS)
    rows |= {f"omt_{n}f": Row(modality="omt", source=f"f{n}", trained=False) for n in cfg.frame_counts}
    rows |= {f"llovi_{n}": Row(modality="frames", frames=n) for n in cfg.llovi_frames}
    rows |= {f"multi_frame_{n}": Row(image="video", frames=n, trained=False, base=True) for n in cfg.multi_frame}
    return rows


@dataclass(frozen=True)
class Question:
    video_id: str
    question: str
    candidates: tuple[str, ...]
    answer_idx: int
    qtype: str


def read_questions(path: Path) -> list[Question]:
    """qa.parquet's items, each checked: a question, at least two candidates and an answer index among them."""
    out = []
    for i, q in enumerate(read_table(path, "qa").to_pylist()):
        cands = q["candidates"] or []
        if not q["question"] or len(cands) < 2 or q["answer_idx"] is None or not 0 <= q["answer_idx"] < len(cands):
            raise ArtifactError(f"{path}: row {i} (video {q['video_id']}) has question {q['question']!r}, "
                                f"{len(cands)} candidates and answer_idx {q['answer_idx']}; each item needs a "
                                "question, two or more candidates and an answer index among them (regenerate with "
                                "`dvc repro world`)")
        out.append(Question(q["video_id"], q["question"], tuple(cands), int(q["answer_idx"]), q["qtype"]))
    return out


@dataclass
class Context:
    """What a row's inputs are read from: frames, modality lists and the 'other video' of each video."""

    frames: dict[str, np.ndarray]           # video_id -> its centre frame (H, W, 3)
    tools: dict[str, Modalities]
    oracle: dict[str, Modalities]
    other: dict[str, str]                   # video_id -> another video (the controls' source)
    videos: dict[str, np.ndarray] = field(default_factory=dict)         # video_id -> (T, H, W, 3)
    captions: dict[str, dict[int, str]] = field(default_factory=dict)   # video_id -> frame -> captioner's text
    by_frames: dict[int, dict[str, Modalities]] = field(default_factory=dict)  # the tools on n frames


def split_questions(questions: Sequence[Question], splits: dict[str, str], eval_split: str,
                    ablation_qtypes: Sequence[str]) -> tuple[list[Question], list[Question], list[int]]:
    """(the training videos' questions, the `eval_split` videos' questions, the indices among the latter of the
    ablation questions), each in qa.parquet's order: the order of every row's per-question correctness."""
    train = [q for q in questions if splits.get(q.video_id) == "train"]
    items = [q for q in questions if splits.get(q.video_id) == eval_split]
    return train, items, [i for i, q in enumerate(items) if q.qtype in ablation_qtypes]


def row_input(row: Row, q: Question, ctx: Context) -> tuple[np.ndarray | None, str, list[str], int]:
    """(frame(s) or None, prompt, the candidates as scored, the answer's index among them) of one question."""
    vid = ctx.other[q.video_id] if row.source == "other" else q.video_id
    if row.modality == "frames":
        picked = uniform_frames(len(ctx.videos[vid]), row.frames)
        items = [frame_item(k, ctx.captions[vid][f]) for k, f in enumerate(picked)]
    else:
        mods = ctx.oracle[vid] if row.source == "oracle" else \
            ctx.by_frames[int(row.source[1:])][vid] if row.source.startswith("f") else ctx.tools[vid]
        items = {"goi": mods.goi, "osl": mods.osl, "omt": mods.omt}.get(row.modality or "", [])
    question, candidates, answer = q.question, list(q.candidates), q.answer_idx
    if row.form == "nway":  # every motion label, the generic question (§5.2.1)
        question, candidates, answer = NWAY_QUESTION, list(MOTIONS), MOTIONS.index(q.candidates[q.answer_idx])
    qs = with_modality(row.modality, items, question)
    seen = ctx.other[q.video_id] if row.image == "other" else q.video_id
    frame = None if row.image is None else ctx.frames[seen] if row.image != "video" else \
        ctx.videos[seen][uniform_frames(len(ctx.videos[seen]), row.frames)]
    if row.form == "naive":
        return frame, naive_prompt(qs, len(candidates)), candidates, answer
    if row.form == "open":
        return frame, open_prompt(qs), candidates, answer
    return frame, ls_prompt(qs, candidates), listed(candidates), answer


def row_questions(row: Row, questions: Sequence[Question]) -> list[Question]:
    """The N-way form asks only the motion questions (its candidates are the motion labels)."""
    return [q for q in questions if q.qtype == "motion"] if row.form == "nway" else list(questions)


def score_row(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, batch: int = 8) -> list[bool]:
    """Likelihood selection (eqs 5.4–5.5) of every question under `row`: correct or not, in order."""
    correct = []
    for i in range(0, len(questions), batch):
        chunk = [row_input(row, q, ctx) for q in questions[i:i + batch]]
        pixels = None if row.image is None else frames_to_pixels(np.stack([c[0] for c in chunk]))
        scores = likelihood_scores_vlm(vlm, pixels, [c[1] for c in chunk], [c[2] for c in chunk])
        correct += [int(np.argmin(s)) == c[3] for s, c in zip(scores, chunk, strict=True)]
    return correct


def generate_answers(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, max_new_tokens: int,
                     batch: int = 8) -> list[str]:
    """Greedy answers to `row`'s prompts (the row sees an image)."""
    texts = []
    for i in range(0, len(questions), batch):
        chunk = [row_input(row, q, ctx) for q in questions[i:i + batch]]
        texts += vlm.generate(frames_to_pixels(np.stack([c[0] for c in chunk])), [c[1] for c in chunk], max_new_tokens)
    return texts


def generate_and_match(vlm: Any, encoder: Any, questions: Sequence[Question], ctx: Context, max_new_tokens: int
                       ) -> tuple[list[bool], int]:
    """The generation baseline (Table 5.6): generate an answer to MVU's prompt, match it to the listed candidates by
    sentence-embedding cosine (MiniLM); also the generated tokens in all (each one a forward pass)."""
    correct, tokens = [], 0
    texts = generate_answers(vlm, ROWS["omt"], questions, ctx, max_new_tokens)
    for text, q in zip(texts, questions, strict=True):
        emb = encoder.encode([text, *listed(q.candidates)])
        correct.append(int(np.argmax(emb[1:] @ emb[0])) == q.answer_idx)
        tokens += len(vlm.tokenizer(text, add_special_tokens=False)["input_ids"]) + 1
    return correct, tokens


def open_ended(vlm: Any, rows: Sequence[str], questions: Sequence[Question], ctx: Context, judge: Judge,
               max_new_tokens: int) -> dict[str, list[tuple[str, Judgement]]]:
    """Table 5.13: each row's generated answers to the open prompt and the judge's verdicts against the answers."""
    out = {}
    for r in rows:
        texts = generate_answers(vlm, OPEN_ROWS[r], questions, ctx, max_new_tokens)
        verdicts = judge_all(judge, [(q.question, q.candidates[q.answer_idx], t)
                                     for q, t in zip(questions, texts, strict=True)],
                             [q.candidates for q in questions])  # a hedge naming other candidates is wrong
        out[r] = list(zip(texts, verdicts, strict=True))
    return out


def answer_counts(train: Sequence[Question]) -> dict[str, Counter]:
    """How often each answer is right on the training questions, per question type."""
    common: dict[str, Counter] = {}
    for q in train:
        common.setdefault(q.qtype, Counter())[q.candidates[q.answer_idx]] += 1
    return common


def majority_answers(train: Sequence[Question], items: Sequence[Question]) -> list[str]:
    """The trivial open-ended answer: the answer most often right on the training questions of the item's type."""
    common = answer_counts(train)
    return [common[q.qtype].most_common(1)[0][0] if q.qtype in common else "" for q in items]


def prompt_tokens(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, visual: int) -> float:
    """Mean context length of a row's prompts, visual tokens included (Table 5.17)."""
    n = [len(vlm.tokenizer(row_input(row, q, ctx)[1], add_special_tokens=False)["input_ids"]) for q in questions]
    return float(np.mean(n)) + (0 if row.image is None else visual + (row.frames if row.image == "video" else 0))


def text_llm_row(folder: str | Path, questions: Sequence[Question]) -> list[bool]:
    """Just-LLM with a text LLM (§5.6.2): Table 5.11's prompt, likelihood selection by any `transformers` causal LM
    and its fast tokenizer from a local folder."""
    from transformers import AutoModelForCausalLM, AutoTokenizer

    folder = check_text_llm(folder)
    try:
        tokenizer = AutoTokenizer.from_pretrained(folder, local_files_only=True)
        model = AutoModelForCausalLM.from_pretrained(folder, local_files_only=True).eval()
    except Exception as exc:  # transformers raises OSError, SafetensorError … for a corrupt folder
        raise ArtifactError(f"{folder}: not a readable text LLM ({one_line(exc)}); restore the checkpoint or unset "
                            "mvu.text_llm") from None
    return [likelihood_select(model, tokenizer, ls_prompt(q.question, q.candidates), listed(q.candidates))[0]
            == q.answer_idx for q in questions]


def accuracy(correct: Sequence[bool]) -> dict[str, Any]:
    if not correct:
        return {"accuracy": None, "ci95": None, "n": 0}
    mean, ci = interval95([float(c) for c in correct])
    return {"accuracy": mean, "ci95": ci, "n": len(correct)}


def trivial_accuracy(train: Sequence[Question], items: Sequence[Question]) -> dict[str, Any]:
    """The best trivial predictors on `items`: the candidate most often right on the training questions of its
    type (majority answer), and the best constant position."""
    common = answer_counts(train)
    majority = []
    for q in items:
        counts = common.get(q.qtype, Counter())
        majority.append(int(np.argmax([counts.get(c, 0) for c in q.candidates])) == q.answer_idx)
    positions = [float(np.mean([q.answer_idx == k for q in items])) for k in range(5)] if items else [0.0]
    return {"majority_answer": float(np.mean(majority)) if items else None, "best_position": max(positions),
            "chance": float(np.mean([1 / len(q.candidates) for q in items])) if items else None}


# --- the tools on the world --------------------------------------------------------------------------------------

def world_modalities(world: WorldVideos, cfg: MVUConfig, captioner: Captioner, detector: Any, tracker: Tracker,
                     timer: Timer) -> tuple[Context, dict[str, Any]]:
    """The rows' context for every video (centre frames, tool and oracle lists, the tools on other frame counts,
    the captions), and the tools' accuracy: GOI precision / recall of each name source against the world's objects
    on the captioned frames, and the tracker's IDF1 against the exact tracks."""
    t = world.frames.shape[1]
    h, w = world.frames.shape[2:4]
    cap_idx, det_idx = uniform_frames(t, cfg.tools.caption_frames), uniform_frames(t, cfg.tools.detect_frames)
    captioned = sorted(set(cap_idx).union(*(uniform_frames(t, n) for n in cfg.llovi_frames)))
    ctx = Context({}, {}, {}, {}, {}, {}, {n: {} for n in cfg.frame_counts})
    pairs, goi_hits = [], {"captioner": [0, 0, 0], "detector": [0, 0, 0]}
    for i, vid in enumerate(world.ids):
        frames = world.frames[i]
        start = time.perf_counter()
        texts = dict(zip(captioned, caption_texts(captioner, frames[captioned]), strict=True))  # each frame once
        timer.add("captioner", start, len(captioned))
        names = [parse_object_list(texts[f]) for f in cap_idx]
        oracle = oracle_modalities(world.objects[i], det_idx, w, h, cap_idx)
        truth = set(oracle.goi)
        detected = list(dict.fromkeys(d.category for f in cap_idx for d in detector(frames[f]))) \
            if isinstance(detector, ColourShapeDetector) else []
        for source, got in (("captioner", {n for per in names for n in per}), ("detector", set(detected))):
            goi_hits[source][0] += len(got & truth)
            goi_hits[source][1] += len(got)
            goi_hits[source][2] += len(truth)
        goi = {"captioner": None, "detector": detected, "oracle": oracle.goi}[cfg.tools.goi_source]
        detected_frames: dict[int, list] = {}  # this video's detections a frame, shared by every frame count
        tools = tool_modalities(frames, names, detector, tracker, cfg.tools.detect_frames, timer, goi, detected_frames)
        pairs.append((list(tools.tracks), _truth_tracks(oracle.tracks, det_idx)))
        for n in cfg.frame_counts:
            ctx.by_frames[n][vid] = tool_modalities(frames, names, detector, tracker, n, timer, goi, detected_frames)
        ctx.frames[vid], ctx.videos[vid], ctx.captions[vid] = frames[t // 2], frames, texts
        ctx.tools[vid], ctx.oracle[vid] = tools, oracle
    goi_acc = {s: {"precision": tp / max(n, 1), "recall": tp / max(m, 1)} for s, (tp, n, m) in goi_hits.items()}
    return ctx, {"goi": goi_acc, "tracker": idf1_many(pairs), "goi_source": cfg.tools.goi_source}


def _truth_tracks(tracks: Sequence[Track], frames: Sequence[int]) -> dict[int, dict[int, tuple]]:
    """Exact tracks in the tracker's frame numbering (0..len(frames)-1)."""
    pos = {f: k for k, f in enumerate(frames)}
    return {t.track_id: {pos[f]: b for f, b in zip(t.frames, t.boxes, strict=True)} for t in tracks}


# --- MetaWorld instruction QA (§5.6.4) ------------------------------------------------------------------------------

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


def score_metaworld(vlm: Any, items: Sequence[dict[str, Any]], model_seed: int = NO_SEED) -> dict[str, Any]:
    """Just-LLM, SF-VLM and MVU (OMT) on the instruction QA, per camera and weighted by size (Tables 5.4 / 5.10);
    `model_seed`: the fine-tune seed of `vlm` (every row is that model)."""
    questions = [it["question"] for it in items]
    named, anon = metaworld_context(items, False), metaworld_context(items, True)
    rows: dict[str, list[bool]] = {
        "just_llm": score_row(vlm, ROWS["just_llm"], questions, named),
        "sf_vlm": score_row(vlm, ROWS["sf_vlm"], questions, named),
        "omt": score_row(vlm, ROWS["omt"], questions, named),
        "omt_anonymous": score_row(vlm, ROWS["omt"], questions, anon),
    }
    cameras = sorted({it["camera"] for it in items})
    per_camera = {c: {r: accuracy([ok for ok, it in zip(v, items, strict=True) if it["camera"] == c])
                      for r, v in rows.items()} for c in cameras}
    return {"rows": {r: accuracy(v) for r, v in rows.items()}, "per_camera": per_camera, "chance": 0.2,
            "correct": {r: [int(c) for c in v] for r, v in rows.items()}, "episodes": len(items),
            "model_seed": model_seed}


# --- the stage -----------------------------------------------------------------------------------------------------

def _batch_fn(train: Sequence[Question], ctx: Context, rows: dict[str, Row], batch_size: int):
    """The fine-tune's batches: one trained row configuration a step, drawn uniformly, then its questions."""
    names = [k for k, r in rows.items() if r.trained]

    def batch(step: int, g: torch.Generator) -> dict[str, Any]:
        row = rows[names[int(torch.randint(len(names), (1,), generator=g))]]
        pool = row_questions(row, train) or list(train)
        picked = [pool[i] for i in torch.randint(len(pool), (batch_size,), generator=g).tolist()]
        inputs = [row_input(row, q, ctx) for q in picked]
        pixels = None if row.image is None else frames_to_pixels(np.stack([x[0] for x in inputs]))
        return {"pixels": pixels, "prompts": [x[1] for x in inputs], "answers": [x[2][x[3]] for x in inputs]}

    return batch


def _loss(model: torch.nn.Module, b: dict[str, Any]) -> dict[str, torch.Tensor]:
    return {"loss": model(b["pixels"], b["prompts"], b["answers"])}


def run_mvu(cfg: MVUConfig, seed: int, world_dir: Path, demos_dir: Path, locvlm_dir: Path, out_dir: Path,
            model_dir: Path, reports_dir: Path, ckpt_dir: Path, *, device: str = "auto", deterministic: bool = True
            ) -> dict[str, Any]:
    """Stage entry point: data/mvu/modalities.parquet, models/mvu/seed<k> and reports/mvu.{json,md}."""
    start = time.perf_counter()
    set_deterministic(deterministic)
    check_replaceable(out_dir, "mvu")
    check_replaceable(model_dir, "mvu")
    dev = str(resolve_device(device))
    timer = Timer()
    if cfg.text_llm:
        check_text_llm(cfg.text_llm)  # a wrong folder is one error line now, not after the untuned rows
    base = widen(LocVLM.from_llava(cfg.pretrained), cfg.max_positions) if cfg.pretrained else \
        load_vlm(Path(locvlm_dir) / cfg.vlm, cfg.max_positions)
    questions = read_questions(Path(world_dir) / "qa.parquet")
    world = WorldVideos.load(world_dir, SPLITS)
    splits = {v["video_id"]: v["split"] for v in read_table(Path(world_dir) / "videos.parquet", "videos").to_pylist()}

    prompt = PAPER_CAPTIONER_PROMPT if base.config.get("kind") == "llava" else CAPTION_QUESTION
    detector = OwlViTDetector(cfg.tools.owlvit_dir, dev) if cfg.tools.detector == "owlvit" else ColourShapeDetector()
    tracker = Tracker(cfg.tools.feature_weight, cfg.tools.iou_weight, cfg.tools.max_cost, cfg.tools.max_age)
    ctx, tool_metrics = world_modalities(world, cfg, Captioner(base, prompt), detector, tracker, timer)
    ids = list(world.ids)
    by_split = {s: [v for v in ids if splits[v] == s] for s in SPLITS}
    ctx.other = {v: vs[(k + 1) % len(vs)] for vs in by_split.values() for k, v in enumerate(vs)}  # same split

    rows = all_rows(cfg)
    train, items, abl_idx = split_questions(questions, splits, cfg.eval_split, cfg.ablation_qtypes)
    ablation = [items[i] for i in abl_idx]
    if not train or not ablation:
        raise ArtifactError(f"{world_dir}/qa.parquet: {len(train)} training questions and {len(ablation)} "
                            f"{cfg.eval_split} questions of types {cfg.ablation_qtypes}; make world.num_videos larger")
    asked = {r: row_questions(row, items if r in MAIN_ROWS else ablation) for r, row in rows.items()}

    from pipeline.text import load_encoder

    encoder = load_encoder()
    judge, judge_label = make_judge(cfg.open_ended.judge, cfg.open_ended.llm)
    opened: list[dict[str, list[tuple[str, Judgement]]]] = []
    per_seed: list[dict[str, list[bool]]] = []
    training, live = {}, Path(reports_dir) / "train" / "mvu"
    gen_tokens = 0
    base.eval()
    untuned = {r: score_row(base, row, asked[r], ctx) for r, row in rows.items() if row.base}  # the thesis protocol
    if cfg.text_llm:
        untuned["just_llm_text"], asked["just_llm_text"] = text_llm_row(cfg.text_llm, items), items
    with atomic_dir(model_dir, "mvu") as models_tmp:
        for k in range(cfg.seeds if cfg.finetune else 1):
            vlm = copy.deepcopy(base) if cfg.finetune else base
            if cfg.finetune:
                for p in vlm.vision.parameters():
                    p.requires_grad_(False)  # the vision tower stays frozen; the adapter and the LM are tuned
                s = time.perf_counter()
                result = fit(Trainee(vlm), _batch_fn(train, ctx, rows, cfg.train.batch_size), _loss, cfg.train,
                             seed=seed + k, ckpt_dir=Path(ckpt_dir) / f"seed{k}", live_dir=live / f"seed{k}",
                             desc=f"mvu seed {k}", fingerprint={"mvu": cfg.model_dump(), "train": len(train)},
                             device=dev)
                timer.add("fine_tune", s)
                vlm = result.model.vlm.cpu().eval()
                training[f"seed{k}"] = {"first_loss": float(np.mean(result.losses[:5])),
                                        "last_loss": float(np.mean(result.losses[-5:]))}
            s = time.perf_counter()
            scored = {r: score_row(vlm, row, asked[r], ctx) for r, row in rows.items() if not row.base}
            timer.add("likelihood_selection", s, sum(len(asked[r]) for r in scored))
            s = time.perf_counter()
            scored["generation"], tokens = generate_and_match(vlm, encoder, ablation, ctx, cfg.max_new_tokens)
            timer.add("generation", s, len(ablation))
            gen_tokens += tokens
            s = time.perf_counter()
            opened.append(open_ended(vlm, cfg.open_ended.rows, ablation, ctx, judge, cfg.open_ended.max_new_tokens))
            timer.add("open_ended", s, len(ablation) * len(cfg.open_ended.rows))
            per_seed.append({**scored, **untuned})
            if cfg.finetune:  # an untuned model is its own folder already
                vlm.save_pretrained(models_tmp / f"seed{k}")
        finetune_seeds = [seed + k for k in range(len(per_seed))] if cfg.finetune else [NO_SEED]
        metaworld, mw_items = None, None
        if cfg.metaworld:  # scored by the last fine-tune's model
            mw_items = metaworld_items(Path(demos_dir), cfg.metaworld_frames, seed)
            metaworld = score_metaworld(vlm, mw_items, finetune_seeds[-1])
        asked["generation"] = ablation
        rows_out = {r: _row_metrics(per_seed if r not in untuned else per_seed[:1], r, asked[r]) for r in asked}
        visual = int(base.visual_tokens(frames_to_pixels(ctx.frames[ids[0]][None])).shape[1])
        paired = [r for r in asked if asked[r] == ablation]  # rows asked exactly the ablation questions
        metrics = {
            "split": cfg.eval_split, "questions": {"all": len(items), "ablation": len(ablation),
                                                   "train": len(train)},
            "qtypes": dict(sorted(Counter(q.qtype for q in items).items())),
            "rows": rows_out, "trivial": trivial_accuracy(train, items),
            "trivial_ablation": trivial_accuracy(train, ablation),
            # the correctness of every row asked the ablation questions (seeds × questions): the claims' pairs
            "correct": {r: [[int(s[r][i]) for i in abl_idx] if r in MAIN_ROWS else [int(c) for c in s[r]]
                            for s in per_seed] for r in [*MAIN_ROWS, *paired]},
            "ablation_question_qtypes": [q.qtype for q in ablation],
            "seeds": len(per_seed), "finetune_seeds": finetune_seeds, "finetune": cfg.finetune,
            "tools": tool_metrics, "training": training,
            "tokens": {r: prompt_tokens(base, row, asked[r], ctx, visual) for r, row in rows.items()},
            "forward_passes": {"likelihood_selection": 1.0,
                               "generation": gen_tokens / max(len(per_seed) * len(ablation), 1)},
            "metaworld": metaworld, "ablation_qtypes": list(cfg.ablation_qtypes),
            "open_ended": _open_metrics(opened, judge, judge_label, train, ablation),
            "frame_counts": {"omt": cfg.tools.detect_frames, "others": list(cfg.frame_counts)},
        }
        outcomes = mvu_outcomes(metrics, ablation, train, mw_items)
        metrics["claims"] = mvu_claims(metrics, outcomes)
    with atomic_dir(out_dir, "mvu") as tmp:
        write_modalities(tmp / "modalities.parquet",
                         [(v, "tools", ctx.tools[v]) for v in ids] + [(v, "oracle", ctx.oracle[v]) for v in ids])
    total = time.perf_counter() - start
    timings = {"seconds": round(total, 2), "tools": {k: round(v, 3) for k, v in timer.seconds.items()},
               "calls": timer.calls,
               "questions_per_s": {k: timer.calls[k] / max(timer.seconds[k], 1e-9)
                                   for k in ("likelihood_selection", "generation") if k in timer.calls}}
    write_outcomes(outcomes_path(reports_dir, "mvu"), outcomes)
    write_report(reports_dir, "mvu", metrics, mvu_markdown(metrics), timings=timings)
    print(f"mvu: {len(items)} {cfg.eval_split} questions; SF-VLM {rows_out['sf_vlm']['accuracy']:.3f}, MVU (OMT) "
          f"{rows_out['omt']['accuracy']:.3f}; {total:.1f} s")
    return metrics


def _open_metrics(opened: Sequence[dict[str, list[tuple[str, Judgement]]]], judge: Judge, label: str,
                  train: Sequence[Question], items: Sequence[Question]) -> dict[str, Any] | None:
    """Table 5.13's rows: the share judged correct (over seeds and questions) and the mean 0–5 score, beside the
    majority training answer judged by the same judge; three answers of the first seed as examples."""
    if not opened or not opened[0]:
        return None
    trivial = judge_all(judge, [(q.question, q.candidates[q.answer_idx], a)
                                for q, a in zip(items, majority_answers(train, items), strict=True)],
                        [q.candidates for q in items])

    def summary(per_seed: Sequence[Sequence[Judgement]]) -> dict[str, Any]:
        flat = [j for seed in per_seed for j in seed]
        return {**seed_mean_accuracy([[float(j.correct) for j in seed] for seed in per_seed]),
                "score": float(np.mean([j.score for j in flat])),
                "per_seed": [float(np.mean([j.correct for j in seed])) for seed in per_seed]}

    rows = {r: summary([[j for _, j in seed[r]] for seed in opened]) for r in opened[0]}
    examples = [{"row": r, "question": q.question, "answer": q.candidates[q.answer_idx], "prediction": text,
                 "correct": j.correct, "score": j.score}
                for r in opened[0] for q, (text, j) in list(zip(items, opened[0][r], strict=True))[:3]]
    return {"judge": label, "n": len(items), "rows": rows, "trivial": {"majority_answer": summary([trivial])},
            "correct": {r: [[int(j.correct) for _, j in seed[r]] for seed in opened] for r in opened[0]},
            "examples": examples}


def _row_metrics(per_seed: Sequence[dict[str, list[bool]]], row: str, qs: Sequence[Question]) -> dict[str, Any]:
    """Accuracy over seeds and questions, and per question type; intervals over questions, seeds averaged."""
    out = seed_mean_accuracy([[float(c) for c in s[row]] for s in per_seed])
    out["per_seed"] = [float(np.mean(s[row])) for s in per_seed]
    out["per_qtype"] = {qt: seed_mean_accuracy([[float(c) for c, q in zip(s[row], qs, strict=True) if q.qtype == qt]
                                                for s in per_seed]) for qt in sorted({q.qtype for q in qs})}
    return out
