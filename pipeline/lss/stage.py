"""Stage `lss`: train Language-based Self-Supervision and its ablations on the shapes world's training videos with
no labels, and score them against the image-tower baselines (Tables 3.2–3.6, 3.7's retrieval)."""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from pipeline.concepts.labels import static_scene_caption
from pipeline.data.adapters import VideoFolder
from pipeline.data.videos import WorldVideos, with_article
from pipeline.data.world_qa import TYPICAL_ACTORS
from pipeline.data.world_spec import CATEGORIES, COLORS
from pipeline.errors import ArtifactError, ConfigError
from pipeline.io import atomic_dir, check_replaceable, load_safetensors
from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.classify import classifier_scale, label_classes
from pipeline.lss.downstream import Downstream, action_downstream, world_downstream
from pipeline.lss.evaluate import linear_probe, retrieval_recall, video_features, zero_shot_accuracy, zero_shot_correct
from pipeline.lss.figures import write_collapse_plot
from pipeline.lss.losses import (
    concept_alignment_loss,
    concept_distillation_loss,
    dino_loss,
    mean_sharpened_distribution,
    normalized_entropy,
)
from pipeline.lss.modeling_lss import LSSModel, SVTModel, VideoEncoder
from pipeline.lss.params import ALL_ROWS, LSSConfig
from pipeline.lss.report import lss_claims, lss_markdown, lss_outcomes, scored_videos
from pipeline.lss.views import view_batch_fn
from pipeline.report import write_report
from pipeline.report.outcomes import NO_SEED, outcomes_path, write_outcomes
from pipeline.text import load_encoder
from pipeline.train import fit
from pipeline.train.device import resolve_device, set_deterministic


@dataclass(frozen=True)
class Row:
    """One trained row: its concept space and which terms of eq 3.11 it keeps."""

    space: str = "a"
    cd_c: bool = True               # L_CD^C (+ L_UP^C)
    cd_d: bool = True               # L_CD^D (+ L_UP^D)
    ca: bool = True                 # L_CA (eq 3.10)
    udp: bool = True                # the uniform prior (eq 3.9)
    ws: bool = True                 # the significance weight (eq 3.5)
    extra_category: str | None = None     # Table 3.5: words added to the category space (CD, UP only)
    extra_description: str | None = None  # Table 3.5: sentences added to the description space
    logit_scale: float | None = None      # the text classifier's scale; None: lss.objective.logit_scale


ROWS: dict[str, Row] = {
    "cd_c": Row(cd_d=False, ca=False), "cd_c_d": Row(ca=False), "lss": Row(), "no_udp": Row(udp=False),
    "no_ws": Row(ws=False), "variant_b": Row(space="b"), "variant_c": Row(space="c"),
    "unseen_lss": Row(space="unseen"), "unseen_no_udp": Row(space="unseen", udp=False),
    "unseen_no_ws": Row(space="unseen", ws=False), "plus_words": Row(space="unseen", extra_category="words"),
    "plus_sentences": Row(space="unseen", extra_description="sentences"),
    "lss_scale_1": Row(logit_scale=1.0), "no_udp_scale_1": Row(udp=False, logit_scale=1.0),
}
DIAGNOSIS = ("lss", "no_udp", "lss_scale_1", "no_udp_scale_1")  # the logit-scale diagnosis: scale × UDP


def lss_loss_fn(row: Row, cfg: LSSConfig, n_base: int):
    """loss_fn of the shared loop: eq 3.11 with the row's terms; CA on the base labels only (Table 3.5)."""
    o = cfg.objective
    kw = {"lambda_teacher": o.lambda_teacher, "lambda_student": o.lambda_student, "weighted": row.ws}

    def loss_fn(model: LSSModel, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        s = model(batch["view1"], batch["view2"])
        core = model.module if hasattr(model, "module") else model
        terms: dict[str, torch.Tensor] = {}
        if row.cd_c:
            terms["cd_c"] = concept_distillation_loss(s["teacher_c"], s["student_c"], **kw)
            if row.udp:
                terms["up_c"] = core.prior_category(s["student_c"], o.lambda_student)
        if row.cd_d:
            terms["cd_d"] = concept_distillation_loss(s["teacher_d"], s["student_d"], **kw)
            if row.udp:
                terms["up_d"] = core.prior_description(s["student_d"], o.lambda_student)
        if row.ca:
            terms["ca"] = concept_alignment_loss(s["teacher_c"][:, :n_base], s["student_c"][:, :n_base],
                                                 s["teacher_d"][:, :n_base], s["student_d"][:, :n_base], **kw)
        return {"loss": sum(terms.values()), **{k: v.detach() for k, v in terms.items()}}

    return loss_fn


def svt_loss_fn(model: SVTModel, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    out = model(batch["view1"], batch["view2"])
    core = model.module if hasattr(model, "module") else model
    loss = dino_loss(out["teacher"], out["student"], core.center)
    core.update_center(out["teacher"])
    return {"loss": loss}


def _space(bases: dict[str, torch.Tensor], row: Row) -> tuple[torch.Tensor, torch.Tensor, int]:
    cat, desc = bases[f"{row.space}.category"], bases[f"{row.space}.description"]
    n = len(cat)
    if row.extra_category:
        cat = torch.cat([cat, bases[f"{row.extra_category}.category"]])
    if row.extra_description:
        desc = torch.cat([desc, bases[f"{row.extra_description}.description"]])
    return cat, desc, n


def train_row(name: str, model: torch.nn.Module, loss_fn, frames: np.ndarray | VideoFolder, cfg: LSSConfig, seed: int,
              ckpt_dir: Path, live_dir: Path | None, device: str, steps: int | None = None) -> dict[str, Any]:
    """Train a teacher–student model with the shared loop; the teacher follows by momentum after every step."""
    train = cfg.train if steps is None else cfg.train.model_copy(update={"steps": steps})
    result = fit(model, view_batch_fn(frames, cfg.views, train.batch_size), loss_fn, train, seed=seed,
                 ckpt_dir=ckpt_dir / name, live_dir=live_dir, desc=f"lss {name}",
                 fingerprint={"row": name, "lss": cfg.model_dump(mode="json", exclude={"rows", "eval"}),
                              "videos": len(frames)},
                 device=device, after_step=lambda m, _: m.momentum_update(cfg.objective.momentum))
    return {"first_loss": result.losses[0], "last_loss": result.losses[-1], "seconds": result.seconds}


def term_ends(live_dir: Path, terms: tuple[str, ...] = ("cd_c", "up_c")) -> dict[str, list[float]]:
    """[first, last] logged value of each loss term of one row's curves (dvclive's plots/metrics/train/*.tsv)."""
    out = {}
    for term in terms:
        path = live_dir / "plots" / "metrics" / "train" / f"{term}.tsv"
        if path.is_file():
            rows = [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]
            out[term] = [float(rows[0][1]), float(rows[-1][1])] if rows else []
    return out


def _fresh_encoder(tower_dir: Path, frames: int, device: torch.device) -> VideoEncoder:
    return VideoEncoder(ImageTower.from_pretrained(tower_dir), frames).to(device)


def _check_bases(bases: dict[str, torch.Tensor], concepts_dir: Path, dim: int) -> None:
    for key in ("a.category", "a.description", "unseen.category", "words.category", "sentences.description"):
        if key not in bases:
            raise ArtifactError(f"{concepts_dir}/bases.safetensors: no {key!r}; rerun stage concepts")
    if bases["a.category"].shape[1] != dim:
        raise ArtifactError(f"{concepts_dir}/bases.safetensors: concept vectors are {bases['a.category'].shape[1]}-d "
                            f"but the image tower's text space is {dim}-d; give concepts.encoder and itp.text the "
                            "same encoder and rerun both stages")


def save_video_encoder(folder: Path, encoder: VideoEncoder) -> None:
    """config.json (the tower's config + frames) and model.safetensors of the trained student."""
    folder.mkdir(parents=True, exist_ok=True)
    config = {"tower": encoder.tower.config, "frames": int(encoder.time_embedding.shape[0])}
    (folder / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    save_file({k: v.detach().contiguous().cpu() for k, v in encoder.state_dict().items()},
              str(folder / "model.safetensors"))


def ssl_videos(cfg: LSSConfig, train: WorldVideos) -> np.ndarray | VideoFolder:
    """The unlabelled training videos (§3.3): the world's (N, F, H, W, 3), or every video under lss.data.root."""
    d = cfg.data
    if d.source == "world":
        return train.frames
    if not d.root:
        raise ConfigError("lss.data.root: empty; with lss.data.source video_folder, name the folder of training "
                          "videos")
    return VideoFolder(Path(d.root), d.decode_frames, d.decode_size or cfg.views.size, d.max_videos)


def evenly_spaced(videos: np.ndarray | VideoFolder, count: int) -> np.ndarray:
    """`count` videos evenly spaced (0 or ≥ len: all) as one (N, F, H, W, 3) array."""
    if count == 0 or count >= len(videos):
        return videos if isinstance(videos, np.ndarray) else np.stack(list(videos))
    return np.stack([videos[int(i)] for i in np.round(np.linspace(0, len(videos) - 1, count))])


def run_lss(cfg: LSSConfig, prompt: str, seed: int, world_dir: Path, concepts_dir: Path, tower_dir: Path,
            model_dir: Path, reports_dir: Path, ckpt_dir: Path, *, device: str = "auto",
            deterministic: bool = True) -> dict:
    """Stage `lss`: every row of cfg.rows trained and scored; the `lss` row's student saved to model_dir."""
    start = time.perf_counter()
    set_deterministic(deterministic)
    check_replaceable(model_dir, "lss")
    dev = resolve_device(device)
    tower = ImageTower.from_pretrained(tower_dir)
    text = load_encoder(tower.config["text"])
    bases = load_safetensors(Path(concepts_dir) / "bases.safetensors")
    _check_bases(bases, Path(concepts_dir), int(text.dim))
    # scored on the test videos only: the val videos are kept for choices made by looking at results (docs/design.md §7)
    train, held = WorldVideos.load(world_dir, ("train",)), WorldVideos.load(world_dir, ("test",))
    videos = ssl_videos(cfg, train)
    entropy_videos = evenly_spaced(videos, cfg.data.entropy_videos)
    ev = cfg.eval
    world_eval = ev.downstream.dataset == "world"
    down = world_downstream(train, held) if world_eval else \
        action_downstream(ev.downstream, ev.frames, round(cfg.views.size / ev.crop_fraction))
    classes = label_classes(text, prompt, down.labels)
    typical = None if down.typical_labels is None else label_classes(text, prompt, down.typical_labels)
    captions = torch.from_numpy(text.encode(held.captions))
    # a static label beside the action labels: the actor's colour and shape, which one frame shows
    objects = [with_article(f"{c} {k}") for c in COLORS for k in CATEGORIES]
    object_classes = label_classes(text, prompt, objects)
    y_objects = torch.tensor([objects.index(static_scene_caption(c)) for c in held.captions])
    # the share of test videos whose actor is its motion's typical one (world.typical_actor at work)
    typical_share = float(np.mean([static_scene_caption(c) == with_article(" ".join(TYPICAL_ACTORS[mo]))
                                   for c, mo in zip(held.captions, held.motions, strict=True)]))
    live = reports_dir / "train" / "lss"

    def score(encoder: torch.nn.Module, centre_frame: bool = False) -> dict[str, Any]:
        """Zero-shot and linear probe on the downstream set (mean over its splits); retrieval and the static
        labels on the world's held-out videos."""
        zero_shot, probe, zero_shot_typical = [], [], []
        correct: dict[str, list[torch.Tensor]] = {"zero_shot": [], "zero_shot_typical": []}  # per test video
        for split in down.splits:
            f_train = video_features(encoder, split.train_frames, ev, centre_frame)
            f_test = video_features(encoder, split.test_frames, ev, centre_frame)
            correct["zero_shot"].append(zero_shot_correct(f_test, classes, split.test_labels, scale))
            zero_shot.append(float(correct["zero_shot"][-1].float().mean()))
            if typical is not None:
                correct["zero_shot_typical"].append(zero_shot_correct(f_test, typical, split.test_labels, scale))
                zero_shot_typical.append(float(correct["zero_shot_typical"][-1].float().mean()))
            probe.append(linear_probe(f_train, split.train_labels, f_test, split.test_labels, len(down.labels),
                                      ev, seed))
        f_held = f_test if world_eval else video_features(encoder, held.frames, ev, centre_frame)
        return {"zero_shot": float(np.mean(zero_shot)), "linear_probe": float(np.mean(probe)),
                "zero_shot_typical": float(np.mean(zero_shot_typical)) if zero_shot_typical else None,
                "per_split": {"zero_shot": zero_shot, "linear_probe": probe},
                "zero_shot_objects": zero_shot_accuracy(f_held, object_classes, y_objects, scale),
                "retrieval": retrieval_recall(captions, f_held),
                "correct": {k: torch.cat(v).float().numpy() if v else None for k, v in correct.items()}}

    def mean_distribution(model: LSSModel, encoder: VideoEncoder) -> torch.Tensor:
        """The mean over the training videos of the sharpened (λ1) distribution of the model's own (scaled) category
        scores."""
        f = video_features(encoder, entropy_videos, ev)
        return mean_sharpened_distribution(model.category(f.to(dev)), cfg.objective.lambda_teacher).cpu()

    def train_scored(name: str, k: int) -> tuple[LSSModel, dict[str, Any], dict[str, Any], torch.Tensor]:
        """Row `name` trained from seed + k and scored: (model, scores with the two entropies, training ends,
        the teacher's mean distribution). Seed 0 keeps its curves and checkpoints under the row's name."""
        row = ROWS[name]
        cat, desc, n_base = _space(bases, row)
        torch.manual_seed(seed + k)
        model = LSSModel(_fresh_encoder(tower_dir, cfg.views.frames, dev), cat, desc, cfg.objective.tau,
                         scale if row.logit_scale is None else row.logit_scale)
        trained = train_row(name if k == 0 else f"{name}_seed{k}", model, lss_loss_fn(row, cfg, n_base), videos, cfg,
                            seed + k, ckpt_dir, live / name if k == 0 else None, device)
        model = model.to(dev)
        # the student is what we evaluate: at momentum 1 − 2e-4 the teacher stays close to its initialisation
        scores = score(model.student)
        teacher = mean_distribution(model, model.teacher)
        scores["teacher_entropy"] = normalized_entropy(teacher)
        # the student collapses first; the teacher follows at the EMA's pace (slow at few steps)
        scores["student_entropy"] = normalized_entropy(mean_distribution(model, model.student))
        return model, scores, trained, teacher

    results: dict[str, dict[str, Any]] = {}
    # §3.2.3: the text classifier's scale (Text4Vis's, [274]): the tower's own, or a number (1: raw cosines)
    scale = classifier_scale(cfg.objective, tower)
    base_encoder = _fresh_encoder(tower_dir, cfg.views.frames, dev)
    # CLIP: the centre frame alone; at step 0 the video encoder of one frame is exactly the image tower
    results["clip"] = score(base_encoder, centre_frame=True)
    results["clip_dagger"] = score(base_encoder)
    training: dict[str, dict[str, Any]] = {}
    distributions: dict[str, torch.Tensor] = {}
    lss_model: LSSModel | None = None
    lss_student: VideoEncoder | None = None
    per_seed: dict[str, list[dict[str, Any]]] = {}
    for name in [r for r in ALL_ROWS if r in cfg.rows and r in ROWS]:
        model, results[name], training[name], distributions[name] = train_scored(name, 0)
        training[name]["terms"] = term_ends(live / name)
        if name == "lss":
            lss_model, lss_student = model, copy.deepcopy(model.student).cpu()
        if cfg.seeds > 1 and name in cfg.seed_rows:  # the claims' rows again from seed + 1, …: paired intervals
            per_seed[name] = [results[name]] + [train_scored(name, k)[1] for k in range(1, cfg.seeds)]
    if "svt" in cfg.rows:
        torch.manual_seed(seed)
        svt = SVTModel(_fresh_encoder(tower_dir, cfg.views.frames, dev), int(text.dim))
        training["svt"] = train_row("svt", svt, svt_loss_fn, videos, cfg, seed, ckpt_dir, live / "svt", device)
        results["svt"] = score(svt.to(dev).student["encoder"])
        results["svt"]["zero_shot"] = results["svt"]["zero_shot_typical"] = None  # no language alignment (§3.3.3)
        results["svt"]["retrieval"] = results["svt"]["zero_shot_objects"] = None
        results["svt"]["per_split"]["zero_shot"] = None
        results["svt"]["correct"] = {}
    if "transductive" in cfg.rows and lss_model is not None:
        # Table 3.3: further SSL on the unlabelled evaluation videos themselves, then zero-shot on them
        training["transductive"] = train_row("transductive", lss_model, lss_loss_fn(ROWS["lss"], cfg,
                                             len(bases["a.category"])), down.splits[0].test_frames, cfg, seed + 1,
                                             ckpt_dir, live / "transductive", device, steps=cfg.transductive_steps)
        results["transductive"] = score(lss_model.to(dev).student)

    with atomic_dir(model_dir, "lss") as tmp:
        if lss_student is not None:
            save_video_encoder(tmp, lss_student)
    plots = reports_dir / "plots" / "lss"
    if {"lss", "no_udp"} <= distributions.keys():
        write_collapse_plot(plots / "collapse.png", distributions["lss"], distributions["no_udp"])
    metrics = _metrics(results, training, cfg, len(videos), down)
    if world_eval:
        metrics["downstream"]["typical_actor_share"] = typical_share
    metrics["logit_scale"] = {"set": cfg.objective.logit_scale, "value": scale,
                              "rows": {k: scale if ROWS[k].logit_scale is None else ROWS[k].logit_scale
                                       for k in training if k in ROWS}}
    keys = ("zero_shot", "zero_shot_typical", "linear_probe", "teacher_entropy", "student_entropy")
    metrics["over_seeds"] = {"seeds": cfg.seeds, "rows": {k: {q: [s[q] for s in v] for q in keys}
                                                          for k, v in per_seed.items()}}
    seconds = time.perf_counter() - start
    # per test video, each trained row's zero-shot correctness at each of its training seeds; CLIP† has none
    correct = {name: {seed + k: s["correct"] for k, s in enumerate(per_seed.get(name, [results[name]]))}
               for name in results if name in ROWS}
    correct["clip_dagger"] = {NO_SEED: results["clip_dagger"]["correct"]}
    outcomes = lss_outcomes(metrics, correct, scored_videos(down.splits))
    metrics["claims"] = lss_claims(metrics, outcomes)
    write_outcomes(outcomes_path(reports_dir, "lss"), outcomes)
    write_report(reports_dir, "lss", metrics, lss_markdown(metrics, cfg),
                 timings={"seconds": round(seconds, 2),
                          "train_seconds": {k: round(v["seconds"], 1) for k, v in training.items()}})
    zs = metrics["zero_shot"]
    print(f"lss: zero-shot lss {_fmt(zs.get('lss'))} vs clip† {_fmt(zs['clip_dagger'])}; "
          f"{len(training)} rows trained in {seconds:.1f} s -> {model_dir}")
    return metrics


def _fmt(x: float | None) -> str:
    return "not run" if x is None else f"{x:.3f}"


SEEN = ("clip", "clip_dagger", "cd_c", "cd_c_d", "lss", "no_udp", "no_ws")
UNSEEN = {"clip": "clip", "clip_dagger": "clip_dagger", "lss": "unseen_lss", "no_udp": "unseen_no_udp",
          "no_ws": "unseen_no_ws", "plus_words": "plus_words", "plus_sentences": "plus_sentences"}


def _metrics(results: dict[str, dict[str, Any]], training: dict[str, dict[str, Any]], cfg: LSSConfig,
             n_train: int, down: Downstream) -> dict[str, Any]:
    def get(row: str, key: str) -> Any:
        return results[row][key] if row in results else None

    zero_shot = {k: get(k, "zero_shot") for k in SEEN}
    zero_shot |= {"variant_a": get("lss", "zero_shot"), "variant_b": get("variant_b", "zero_shot"),
                  "variant_c": get("variant_c", "zero_shot")}
    probe_rows = ("clip", "clip_dagger", "svt", "cd_c", "cd_c_d", "lss", "no_udp", "no_ws", "variant_b",
                  "variant_c", "unseen_lss")
    retrieval = get("lss", "retrieval") or {"r1": None, "r5": None, "r10": None}
    # the best constant answer on the scored items (the trivial predictor of every zero-shot claim), mean over splits
    majority = float(np.mean([np.bincount(sp.test_labels.numpy()).max() / len(sp.test_labels) for sp in down.splits]))
    return {
        "videos": {"train": n_train, "held_out": len(down.splits[0].test_frames)},
        "trivial": {"majority_class": majority, "items": int(sum(len(sp.test_labels) for sp in down.splits))},
        "downstream": {"dataset": down.name, "classes": len(down.labels), "splits": [sp.name for sp in down.splits],
                       "per_split": {k: v["per_split"] for k, v in results.items()}},
        "zero_shot": zero_shot,
        "zero_shot_unseen": {k: get(row, "zero_shot") for k, row in UNSEEN.items()},
        # the typical-actor labels (the shapes world only), every row that scores zero-shot
        "zero_shot_typical": {k: v["zero_shot_typical"] for k, v in results.items() if k != "svt"}
        if down.typical_labels else None,
        "linear_probe": {k: get(k, "linear_probe") for k in probe_rows},
        "retrieval": {**retrieval, "clip": get("clip", "retrieval"), "clip_dagger": get("clip_dagger", "retrieval")},
        "transductive": {"clip_dagger": get("clip_dagger", "zero_shot"), "lss": get("transductive", "zero_shot")},
        "zero_shot_objects": {k: get(k, "zero_shot_objects") for k in (*SEEN, "variant_b", "variant_c")},
        "collapse": {"lss_entropy": get("lss", "teacher_entropy"), "no_udp_entropy": get("no_udp", "teacher_entropy"),
                     "unseen_lss_entropy": get("unseen_lss", "teacher_entropy"),
                     "unseen_no_udp_entropy": get("unseen_no_udp", "teacher_entropy"),
                     "student": {k: get(k, "student_entropy") for k in ("lss", "no_udp", "unseen_lss",
                                                                          "unseen_no_udp")}},
        "diagnosis": {k: {q: get(k, q) for q in ("zero_shot", "linear_probe", "teacher_entropy", "student_entropy")}
                      for k in DIAGNOSIS if k in results},
        "not_run": [r for r in ALL_ROWS if r not in cfg.rows],
        "training": {k: {"first_loss": v["first_loss"], "last_loss": v["last_loss"], **({"terms": v["terms"]}
                                                                                        if "terms" in v else {})}
                     for k, v in training.items()},
    }
