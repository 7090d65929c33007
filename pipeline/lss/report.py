"""reports/lss.md: our fixture numbers beside the thesis's, laid out like Tables 3.2–3.7."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from pipeline.lss.downstream import Split
from pipeline.lss.params import LSSConfig
from pipeline.report import markdown_table
from pipeline.report.claims import claim_from_outcomes, claims_markdown, interval95
from pipeline.report.outcomes import CONTROL, TREATMENT, concat_outcomes, outcome_rows


def _pct(x: float | None) -> str:
    return "not run" if x is None else f"{100 * x:.1f}"


def _downstream(d: dict[str, Any]) -> str:
    if d["dataset"] == "world":
        return f"the shapes world's {d['classes']} action labels (its motion programs) on its test videos"
    return f"{d['dataset']}'s {d['classes']} classes, averaged over its {', '.join(d['splits'])}"


def _ent(x: float | None) -> str:
    return "not run" if x is None else f"{x:.4f}"


def _thesis(x: float | None) -> str:
    return "—" if x is None else f"{x:.1f}"


def _zero_shot(m: dict[str, Any], key: str, row: str) -> float | None:
    """A row's zero-shot on one label set: `zero_shot` (the dataset's labels; unseen_* rows from zero_shot_unseen)
    or `zero_shot_typical` (every row)."""
    if key == "zero_shot" and row.startswith("unseen_"):
        return m["zero_shot_unseen"].get(row.removeprefix("unseen_"))
    return (m.get(key) or {}).get(row)


# a row's per-video zero-shot correctness: row -> training seed (-1: CLIP†, no training) -> label set -> values
Correct = dict[str, dict[int, dict[str, np.ndarray]]]


@dataclass(frozen=True)
class ScoredVideos:
    """The scored test videos of every split in order: item ids (the video id, prefixed by its split where there
    are several), clusters (the video id) and the majority class's per-video expected accuracy."""

    items: list[str]
    clusters: list[str]
    majority: np.ndarray


def scored_videos(splits: list[Split]) -> ScoredVideos:
    """The test videos of the splits: the majority class is the most frequent training label of the video's split,
    ties counted as expected accuracy (1/k when the video's label is among k tied labels)."""
    items, clusters, majority = [], [], []
    for split in splits:
        train, test = split.train_labels.numpy(), split.test_labels.numpy()
        counts = np.bincount(train, minlength=int(max(train.max(), test.max())) + 1)
        top = np.flatnonzero(counts == counts.max())
        majority += [1.0 / len(top) if y in top else 0.0 for y in test]
        items += [v if len(splits) == 1 else f"{split.name}/{v}" for v in split.test_ids]
        clusters += split.test_ids
    return ScoredVideos(items, clusters, np.asarray(majority, float))


@dataclass(frozen=True)
class ClaimRows:
    """One claim's arms: the label set (`zero_shot` or `zero_shot_typical`) and the treatment and control rows."""

    id: str
    key: str
    treatment: str
    control: str


def _udp_rows(m: dict[str, Any], key: str) -> tuple[str, str, bool, bool]:
    """Table 3.6's rows (treatment, control), whether the seen rows ran on several seeds, whether the unseen rows
    are read: the unseen setting (as the thesis's) unless the seen rows ran on several seeds or the unseen did not."""
    seeded = len(m.get("over_seeds", {}).get("rows", {}).get("no_udp", {}).get(key) or []) > 1
    unseen = not seeded and _zero_shot(m, key, "unseen_lss") is not None and \
        _zero_shot(m, key, "unseen_no_udp") is not None
    return (*(("unseen_lss", "unseen_no_udp") if unseen else ("lss", "no_udp")), seeded, unseen)


def claim_rows(m: dict[str, Any]) -> list[ClaimRows]:
    """The arms of every claim of lss_claims: on the typical-actor labels when the report has them."""
    key = "zero_shot_typical" if m.get("zero_shot_typical") is not None else "zero_shot"
    rows = [ClaimRows("lss_zero_shot_vs_clip_dagger", key, "lss", "clip_dagger"),
            ClaimRows("lss_udp_prevents_collapse", key, *_udp_rows(m, key)[:2])]
    if key == "zero_shot_typical":
        rows.append(ClaimRows("lss_zero_shot_vs_clip_dagger_motion", "zero_shot", "lss", "clip_dagger"))
    return rows


def _arm(claim: str, arm: str, by_seed: dict[int, dict[str, np.ndarray]], key: str, videos: ScoredVideos
         ) -> list[pd.DataFrame]:
    return [outcome_rows(claim, arm, videos.items, values[key], seed=seed, clusters=videos.clusters)
            for seed, values in sorted(by_seed.items()) if values.get(key) is not None]


def lss_outcomes(m: dict[str, Any], correct: Correct, videos: ScoredVideos) -> pd.DataFrame:
    """Every claim's per-video outcomes: treatment and control rows at each of their training seeds (a row not run
    has no arm), and the trivial family on the same videos: the majority class and CLIP†'s own zero-shot."""
    frames = []
    for c in claim_rows(m):
        frames += _arm(c.id, TREATMENT, correct.get(c.treatment, {}), c.key, videos)
        frames += _arm(c.id, CONTROL, correct.get(c.control, {}), c.key, videos)
        frames.append(outcome_rows(c.id, "majority_class", videos.items, videos.majority, clusters=videos.clusters))
        frames += _arm(c.id, "clip_dagger", correct.get("clip_dagger", {}), c.key, videos)
    return concat_outcomes(frames)


def lss_claims(m: dict[str, Any], outcomes: pd.DataFrame) -> list[dict[str, Any]]:
    """Tables 3.4 and 3.6's claims from the per-video outcomes of lss_outcomes (pipeline/report/claims.py): the
    interval over test videos with each arm's training seeds drawn independently (lss.seeds), against the best of
    the majority class and CLIP†'s own zero-shot on the same videos. On the shapes world the claims read the
    typical-actor labels (appearance carries part of the label, world.typical_actor), and Table 3.4's claim is
    repeated on the pure-motion labels: the thesis's own limitation case (§3.4)."""
    col = m["collapse"]
    rows = {c.id: c for c in claim_rows(m)}
    typical = "lss_zero_shot_vs_clip_dagger_motion" in rows
    labels = " (the typical-actor labels)" if typical else ""
    n = m["trivial"]["items"]
    dataset = "the shapes world" if m["downstream"]["dataset"] == "world" else m["downstream"]["dataset"]

    def claim(id: str, thesis: str, statement: str, figure: str, gap: float, note: str = "") -> dict[str, Any]:
        label_set = "typical-actor labels" if rows[id].key == "zero_shot_typical" else \
            "pure-motion labels" if typical else "the dataset's labels"
        return claim_from_outcomes(outcomes, id, thesis, statement, "zero-shot top-1",
                                   split=f"test: {n} test videos of {dataset}, {label_set}",
                                   interval_over="videos", interval_seeds="independent", thesis_figure=figure,
                                   thesis_gap=gap, note=note)

    figure = "LSS 49.5 % vs CLIP† 47.2 % (HMDB-51)"
    # Table 3.4: 49.5 vs 47.2 (HMDB-51 zero-shot)
    claims = [claim("lss_zero_shot_vs_clip_dagger", "Table 3.4", "LSS's zero-shot top-1 above CLIP† (frame mean) "
                    f"on the same videos{labels}", figure, 0.023)]
    # Table 3.6 is the unseen setting; with several seeds the seen rows (the seed rows) are read
    treatment, control, seeded, unseen = _udp_rows(m, rows["lss_udp_prevents_collapse"].key)
    ent = [col.get(f"{r}_entropy") for r in (treatment, control)]
    where = f"seen setting, over {m['over_seeds']['seeds']} seeds; " if seeded else \
        "" if unseen else "seen setting: the unseen rows were not run; "
    # Table 3.6: 48.4 vs 33.4 without UDP (HMDB-51, unseen)
    claims.append(claim("lss_udp_prevents_collapse", "Table 3.6", "with the uniform prior (UDP) LSS's zero-shot "
                        f"top-1 is above the same training without it{labels}",
                        "48.4 % vs 33.4 % without UDP (HMDB-51, unseen)", 0.15,
                        note=where + "teacher entropy/log n with UDP {}, without {}".format(*map(_ent, ent))))
    if typical:
        claims.append(claim("lss_zero_shot_vs_clip_dagger_motion", "Table 3.4, §3.4 (limitation)", "the same on "
                            "the pure-motion labels, which no single frame shows: the thesis's limitation case",
                            figure, 0.023))
    return claims


def _mean_ci(values: list[float] | None) -> str:
    if not values:
        return "not run"
    mean, ci = interval95(values)
    return f"{mean:.4f}" + ("" if ci is None else f" ± {(ci[1] - ci[0]) / 2:.4f}")


def diagnosis_rows(m: dict[str, Any]) -> list[list[Any]]:
    """The logit-scale diagnosis: lss and no_udp at the configured scale and at scale 1, with the entropies, the
    zero-shot and linear probe (mean ± 95 % over the seeds where several ran) and the ends of L_CD^C and L_UP^C."""
    over, rows = m.get("over_seeds", {}).get("rows", {}), []
    keys = ("teacher_entropy", "student_entropy", "zero_shot", "linear_probe")
    for name, d in m.get("diagnosis", {}).items():
        per = over.get(name) or {q: [d[q]] for q in keys}
        terms = m["training"].get(name, {}).get("terms", {})
        ends = ["—" if not terms.get(t) else f"{terms[t][0]:.3f} → {terms[t][1]:.3f}" for t in ("cd_c", "up_c")]
        rows.append([name, _ent(m["logit_scale"]["rows"].get(name)), "no" if "no_udp" in name else "yes",
                     *[_mean_ci(per[q]) for q in keys], *ends, len(per["zero_shot"])])
    return rows


def lss_markdown(m: dict[str, Any], cfg: LSSConfig) -> str:
    zs, zsu, lp, tr, col = m["zero_shot"], m["zero_shot_unseen"], m["linear_probe"], m["transductive"], m["collapse"]
    n = m["videos"]
    objectives = [  # Table 3.4: (row, CD^C, CD^D, CA, ours key, thesis LP, thesis ZS on HMDB-51)
        ("CLIP (centre frame)", "✗", "✗", "✗", "clip", 63.9, 46.5),
        ("CLIP† (frame mean)", "✗", "✗", "✗", "clip_dagger", 67.3, 47.2),
        ("SVT§ (DINO loss, same init)", "✗", "✗", "✗", "svt", 62.2, None),
        ("Ours", "✓", "✗", "✗", "cd_c", 68.5, 48.8),
        ("Ours", "✓", "✓", "✗", "cd_c_d", 69.0, 49.2),
        ("Ours (LSS)", "✓", "✓", "✓", "lss", 69.2, 49.5),
    ]
    t34 = [(r, c, d, a, _pct(lp.get(k)), _pct(zs.get(k)) if k != "svt" else "— (no language alignment)",
            _thesis(tlp), _thesis(tzs)) for r, c, d, a, k, tlp, tzs in objectives]
    variants = [("CLIP (1 frame)", "clip", 46.5, 69.8), ("CLIP (frame mean)", "clip_dagger", 47.2, 70.3),
                ("LSS-A (dataset labels)", "variant_a", 49.5, 72.0),
                ("LSS-B (LLM label lists)", "variant_b", 50.2, 73.8),
                ("LSS-C (captions of PCA-picked videos)", "variant_c", 51.4, 74.2)]
    t32 = [(r, _pct(zs.get(k)), _pct(lp.get("lss" if k == "variant_a" else k)), _thesis(h), _thesis(u))
           for r, k, h, u in variants]
    spaces = [("CLIP", "clip_dagger", 47.2, 70.3), ("Ours, unseen labels only (K400 w/o U,H)", "lss", 48.4, 71.1),
              ("Ours, + words (category space)", "plus_words", 48.6, 71.8),
              ("Ours, + sentences (description space)", "plus_sentences", 49.6, 71.4)]
    t35 = [(r, _pct(zsu.get(k)), _thesis(h), _thesis(u)) for r, k, h, u in spaces]
    t35.insert(2, ("Ours, seen labels (A)", _pct(zs.get("lss")), "49.5", "72.0"))
    t36 = [("LSS", _pct(zsu.get("lss")), _pct(zs.get("lss")), _ent(col.get("unseen_lss_entropy")), "48.4", "71.1"),
           ("LSS w/o UDP", _pct(zsu.get("no_udp")), _pct(zs.get("no_udp")), _ent(col.get("unseen_no_udp_entropy")),
            "33.4", "54.3"),
           ("LSS w/o w_s", _pct(zsu.get("no_ws")), _pct(zs.get("no_ws")), "—", "47.2", "70.3")]
    ret = m["retrieval"]
    cd = ret.get("clip_dagger") or {}
    t37 = [("CLIP† (frame mean)", _pct(cd.get("r1")), _pct(cd.get("r5")), _pct(cd.get("r10")), "30.6", "54.4", "64.3"),
           ("LSS", _pct(ret.get("r1")), _pct(ret.get("r5")), _pct(ret.get("r10")), "33.8", "58.2", "70.3")]
    t33 = [("CLIP† (not transductive)", _pct(tr.get("clip_dagger")), "47.2"),
           ("LSS, further SSL on the unlabelled evaluation videos", _pct(tr.get("lss")), "55.0")]
    not_run = f"\nRows not run (`lss.rows`): {', '.join(m['not_run'])}.\n" if m["not_run"] else ""
    return "\n".join([
        "# LSS: Language-based Self-Supervision\n",
        f"Self-supervised on {n['train']} unlabelled shapes-world training videos ({cfg.train.steps} steps of batch "
        f"{cfg.train.batch_size}, two views of {cfg.views.frames} frames at {cfg.views.size}²), the image tower of "
        f"stage `itp` as initialisation. Zero-shot classification of {_downstream(m['downstream'])} by a text "
        "classifier of the prompted labels, and a linear probe on frozen features trained on the labels of its "
        f"training videos; text-to-video retrieval with the captions of the world's {n['held_out']} test "
        "videos (the val videos are kept for selection). Features average "
        f"{cfg.eval.crops} crops × {cfg.eval.frames} frames. Ours: top-1 (%) on "
        "the fixture; thesis: top-1 (%) on HMDB-51 / UCF-101 (ViT-B/16, Kinetics-400). The fixture's numbers "
        "come from minutes of training on a few dozen videos: read them as a smoke test of the whole method, "
        "not as evidence for or against the thesis's claims (the quality tier, results/quality/lss.md, is that).\n",
        "## The thesis's claims on this run\n",
        claims_markdown(m["claims"]),
        "## Table 3.4 analog: SSL objectives (linear probe LP, zero-shot ZS)\n",
        markdown_table(["method", "CD^C", "CD^D", "CA", "ours LP", "ours ZS", "thesis LP (HMDB)", "thesis ZS (HMDB)"],
                       t34),
        *(["## Table 3.4's zero-shot on the typical-actor labels\n",
           "Each motion named with its typical actor (\"a red circle that moves to the left\"): appearance carries "
           "part of such a label, as in HMDB-51 and UCF-101; the test videos whose actor is the typical one: "
           f"{_pct(m['downstream'].get('typical_actor_share'))} % (world.typical_actor). The claims read these labels; "
           "the table above, the pure-motion labels, is the thesis's limitation case (§3.4).\n",
           markdown_table(["method", "ours ZS, typical-actor labels", "ours ZS, motion labels"],
                          [[k, _pct(m["zero_shot_typical"].get(k)), _pct(zs.get(k))]
                           for k in ("clip", "clip_dagger", "cd_c", "cd_c_d", "lss", "no_udp", "no_ws",
                                     "lss_scale_1", "no_udp_scale_1") if k in m["zero_shot_typical"]])]
          if m.get("zero_shot_typical") else []),
        "## Table 3.2 analog: concept-space variants, zero-shot\n",
        markdown_table(["method", "ours ZS", "ours LP", "thesis ZS HMDB", "thesis ZS UCF"], t32),
        "## Table 3.5 analog: concept spaces without the evaluation labels (unseen), zero-shot\n",
        markdown_table(["method", "ours ZS", "thesis HMDB", "thesis UCF"], t35),
        "## Table 3.6 analog: uniform prior and significance weight\n",
        "Zero-shot in the unseen setting (as the thesis's Table 3.6) and the seen one; entropy: the teacher's mean "
        "score distribution over the training videos at the end of training, divided by log n (1: uniform; "
        "collapse drives it toward 0). Figure: `reports/plots/lss/collapse.png` (seen setting).\n",
        markdown_table(["method", "ours ZS unseen", "ours ZS seen", "entropy/log n (unseen)", "thesis HMDB",
                        "thesis UCF"], t36),
        f"Seen setting: entropy/log n with UDP {_ent(col.get('lss_entropy'))}, without "
        f"{_ent(col.get('no_udp_entropy'))}; of the students (which collapse first; the teacher follows at the "
        f"EMA's pace, momentum {cfg.objective.momentum} over {cfg.train.steps} steps): with UDP "
        f"{_ent(col['student'].get('lss'))}, without {_ent(col['student'].get('no_udp'))}.\n",
        "## The text classifier's logit scale: a diagnosis (§3.2.3)\n",
        f"Scale s multiplies the cosine scores before every softmax (`lss.objective.logit_scale: "
        f"{m['logit_scale']['set']}` = {m['logit_scale']['value']:.4g}); the `_scale_1` rows train at s = 1 (raw "
        "cosines, the reading before this param). Entropy / log n of the teacher's and the students' mean "
        "distribution over the training videos (1: uniform, 0: one concept); L_CD^C and L_UP^C: first → last "
        "logged value of the seed-0 curves (reports/train/lss/<row>/); mean ± 95 % over the seeds where several "
        "ran.\n",
        markdown_table(["row", "s", "UDP", "teacher entropy", "student entropy", "ZS", "LP", "L_CD^C", "L_UP^C",
                        "seeds"], diagnosis_rows(m)) if m.get("diagnosis") else "(no diagnosis row ran)\n",
        "## Static labels: zero-shot on the actor's colour and shape (36 classes)\n",
        "Not a thesis table: a label one frame shows (as much of HMDB-51 and UCF-101 is recognisable from one frame), "
        "beside the motion labels above, which no single frame shows.\n",
        markdown_table(["method", "ours ZS"], [(k, _pct(v)) for k, v in m["zero_shot_objects"].items()]),
        "## Table 3.3 analog: transductive zero-shot\n",
        markdown_table(["method", "ours ZS", "thesis HMDB"], t33),
        "## Table 3.7 analog: text-to-video retrieval on held-out captions\n",
        markdown_table(["method", "ours R@1", "ours R@5", "ours R@10", "thesis R@1 (MSR-VTT)", "thesis R@5",
                        "thesis R@10"], t37),
        not_run,
    ])
