"""Stage locvlm on a tiny world: both arms trained with the shared loop, scored on held-out videos; its report and
examples page; bad input refused."""

from __future__ import annotations

import pytest
import torch

from pipeline.boxes.params import BoxesConfig
from pipeline.boxes.stage import run_boxes
from pipeline.data.videos import WorldVideos
from pipeline.data.world import run_world
from pipeline.data.world_params import WorldConfig
from pipeline.errors import ArtifactError
from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.claims import (
    ClaimItems,
    locpred_claim_items,
    locvlm_claims,
    locvlm_outcomes,
    pope_object,
    qa_claim_items,
    qa_frame,
)
from pipeline.locvlm.data import Item
from pipeline.locvlm.evaluate import prior_accuracy
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.report import interval95
from pipeline.locvlm.stage import run_locvlm
from pipeline.locvlm.training import _probe_loss, stage2_batch_fn
from pipeline.report.claims import VERDICTS, recompute
from pipeline.report.outcomes import COLUMNS, outcomes_path
from pipeline.report.trivial import QA_TRIVIALS

TRAIN = {"batch_size": 4, "lr": 2e-3, "schedule": "cosine", "warmup_steps": 2, "checkpoint_every": 5,
         "log_every": 2}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("locvlm")
    run_world(WorldConfig(num_videos=12, num_frames=6, val_fraction=0.1, test_fraction=0.25), 0, root / "world",
              root / "reports")
    run_boxes(BoxesConfig(frames=2, demos=False), root / "world", None, root / "boxes", root / "reports")
    torch.manual_seed(0)
    ImageTower({"kind": "vit", "image_size": 32, "patch_size": 8, "width": 16, "layers": 2, "heads": 2,
                "mlp_ratio": 2.0, "embed_dim": 24, "text": "minilm"}).save_pretrained(root / "itp")
    cfg = LocVLMConfig.model_validate({
        "vocab_size": 300, "eval_frames": 1, "max_new_tokens": 12, "seeds": 2, "flips": True, "grid_positions": True,
        "image_position": "after", "shared_question": True, "localisation_batch": 6,
        "lm_pretrain_localisation": False,
        "lm": {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
               "num_key_value_heads": 2},
        "lm_pretrain": {**TRAIN, "steps": 10}, "stage1": {**TRAIN, "steps": 6}, "stage2": {**TRAIN, "steps": 10},
        "video": {"frames": 2, "train": {**TRAIN, "steps": 4}}})
    metrics = run_locvlm(cfg, 0, root / "world", root / "boxes", root / "itp", root / "models", root / "reports",
                         root / "ckpt", device="cpu")
    return root, cfg, metrics


def test_both_arms_train_and_are_scored_on_held_out_videos(tiny):
    root, cfg, m = tiny
    assert set(m["training"]) == {"lm_pretrain", "stage1", "stage2_baseline", "stage2_locvlm", "vid_b", "vid_b_plus"}
    assert set(m["video"]) == {"image_model", "vid_b", "vid_b_plus", "data", "absent_actions"}
    assert m["video"]["vid_b"]["items"] > 0 and m["video"]["absent_actions"]["vid_b_plus"]["items"] > 0
    assert m["data"]["stage2_baseline_items"] < m["data"]["baseline_items"]  # the novel shape left stage 2
    # the longer phases learn even at these sizes (the fixture's ≥ 40 % fall is the stage's own report)
    assert all(m["training"][k]["last_loss"] < m["training"][k]["first_loss"]
               for k in ("lm_pretrain", "stage2_baseline", "stage2_locvlm"))
    for t in m["training"].values():  # the fall is measured on the fixed probe batches, before and after
        assert t["fall"] == pytest.approx(1 - t["probe_after"] / t["probe_before"])
    for arm in ("baseline", "locvlm", "vid_b", "vid_b_plus"):
        assert LocVLM.from_pretrained(root / "models" / arm).config["adapter"] == "linear"
    for arm in ("baseline", "locvlm"):
        a = m["arms"][arm]
        assert a["locpred"]["items"] > 0 and 0 <= a["locpred"]["parse_rate"] <= 1
        # the best IoU with any object of the frame is at least the IoU with the question's object
        assert a["locpred"]["any_object_iou"] >= a["locpred"]["mean_iou"]
        assert a["locpred"]["mean_box_any_object_iou"] >= a["locpred"]["mean_box_iou"]
        assert set(a["pope"]) == {"random", "popular", "adversarial", "novel"}
        assert a["vqa"]["items"] > 0 and 0 <= a["vqa"]["accuracy"] <= 1
        assert a["vqa"]["trivial"]["value"] == max(a["vqa"]["chance"], a["vqa"]["training_prior"])
        for p in a["pope"].values():
            assert p["items"] > 0 and 0 <= p["generation"]["yes_ratio"] <= 1
    assert m["mechanics"]["sampling_reproducible"] is True
    iou = m["over_seeds"]["locvlm_locpred_iou"]
    assert m["over_seeds"]["seeds"] == 2 and len(iou["values"]) == 2 and iou["ci95"] is not None
    assert "## Over stage-2 seeds" in (root / "reports" / "locvlm.md").read_text()
    assert m["pseudo_captions"]["objects"] > 0 and m["data"]["localisation_items"] > 0
    text = (root / "reports" / "locvlm.md").read_text()
    assert "## Spatial reasoning" in text and "## Video stage" in text and "## Image VQA" in text and "thesis" in text
    claims = {c["id"]: c for c in m["claims"]}  # from per-item outcomes, both arms over the 2 stage-2 seeds
    assert set(claims) == {"locvlm_spatial_direct", "locvlm_spatial_in_context", "locvlm_image_vqa",
                           "locvlm_pope_random", "locvlm_pope_popular", "locvlm_pope_adversarial",
                           "locvlm_hallucination_novel", "locvlm_locpred"}
    assert all(c["split"].startswith("test: ") and c["interval_over"] == "videos" and c["seeds"] == 2
               and c["interval_seeds"] == "independent" and c["verdict"] in VERDICTS for c in claims.values())
    vqa = claims["locvlm_image_vqa"]  # the same items and accuracy as the arms' own scores, at seed 0 and 1
    assert vqa["n"] == m["arms"]["locvlm"]["vqa"]["items"] and vqa["clusters"] == m["data"]["test_videos"]
    assert vqa["treatment"] == pytest.approx(m["over_seeds"]["locvlm_vqa_accuracy"]["mean"])
    assert set(vqa["trivial"]["candidates"]) == set(QA_TRIVIALS) and vqa["thesis_gap"] == pytest.approx(0.026)
    pope = claims["locvlm_pope_random"]
    assert pope["metric"] == "accuracy" and set(pope["trivial"]["candidates"]) == {*QA_TRIVIALS, "object_prior"}
    assert pope["treatment"] == pytest.approx(m["over_seeds"]["locvlm_pope_random_accuracy"]["mean"])
    assert "always-yes F1" in pope["note"] and pope["thesis_gap"] == pytest.approx(0.375)
    # the keyword rule's mean over the sampled answers, per question: the arms' accuracy, averaged over seeds
    assert claims["locvlm_spatial_direct"]["treatment"] == pytest.approx(
        m["over_seeds"]["locvlm_spatial_direct_accuracy"]["mean"])
    loc = m["arms"]["locvlm"]["locpred"]  # the best constant box, fitted on the training objects, scored beside
    lp = claims["locvlm_locpred"]
    assert len(loc["best_box"]) == 4 and set(lp["trivial"]["candidates"]) == {"mean_box", "best_box"}
    assert lp["trivial"]["candidates"]["best_box"] == pytest.approx(loc["best_box_iou"])
    assert lp["control"] == pytest.approx(loc["mean_box_iou"]) and lp["n"] == loc["items"]
    assert lp["treatment"] == pytest.approx(m["over_seeds"]["locvlm_locpred_iou"]["mean"])
    assert "the mean box" in lp["note"] and "thesis_gap" not in lp
    assert "held-out image VQA accuracy" in text and "best constant box IoU" in text
    assert (root / "reports" / "plots" / "locvlm" / "examples.png").stat().st_size > 0
    # bins null: a bin per pixel of the 64-px frames; the adapter reads the penultimate block (LLaVA's)
    assert m["bins"] == 64 and m["vision_layer"] == -2
    assert LocVLM.from_pretrained(root / "models" / "locvlm").config["vision_layer"] == -2
    assert m["grid_positions"] and LocVLM.from_pretrained(root / "models" / "baseline").config["grid_cells"] == 16
    assert m["image_position"] == "after" and m["shared_question"]
    # without the localisation texts the LM pre-trains on the baseline items and one caption a training video
    assert m["training"]["lm_pretrain"]["texts"] == m["data"]["baseline_items"] + m["data"]["train_videos"]
    for arm in ("baseline", "locvlm"):
        a = m["arms"][arm]
        # §4.5.5 on sampled answers, greedy and likelihood beside; both phrasings, both settings
        assert set(a["spatial"]) == {"direct", "in_context", "direct_training_phrasing",
                                     "in_context_training_phrasing"}
        for s in a["spatial"].values():
            assert s["items"] == 0 or (s["samples"] == 3 and {"greedy_accuracy", "likelihood_accuracy"} <= set(s))
        r = a["readable"]  # the probe and LocPred on training images, each beside the mean box
        assert r["probe"]["items"]["test"] == a["locpred"]["items"] and r["probe"]["mean_box_test_iou"] is not None
        assert 0 < r["locpred_train"]["items"] <= a["locpred"]["items"]  # as many training objects, at most
    assert "## What the LM could read" in text
    assert m["localisation_batch"] == 6


def test_stage2_batches_hold_the_base_items_and_localisation_batch_extra_ones_beside(tiny):
    root, cfg, _ = tiny
    world = WorldVideos.load(root / "world", ("train",))
    base = [Item(0, 0, "q", "base.", "qa")] * 3
    extra = [Item(0, 0, "where", "loc.", "locpred")] * 3
    g = torch.Generator().manual_seed(0)
    locvlm = stage2_batch_fn(cfg, world, base, extra)(0, g)
    assert locvlm["answers"] == ["base."] * 4 + ["loc."] * 6  # stage2.batch_size 4, localisation_batch 6
    assert stage2_batch_fn(cfg, world, base, [])(0, g)["answers"] == ["base."] * 4  # the baseline arm: none
    one_to_one = cfg.model_copy(update={"localisation_batch": None})  # null: as many as the base items
    assert stage2_batch_fn(one_to_one, world, base, extra)(0, g)["answers"].count("loc.") == 4
    assert tuple(locvlm["pixels"].shape[:2]) == (10, 3)


def test_missing_boxes_are_refused_before_training(tiny, tmp_path):
    root, cfg, _ = tiny
    with pytest.raises(ArtifactError, match="videos.parquet: file not found"):
        run_locvlm(cfg, 0, root / "world", tmp_path / "no-boxes", root / "itp", tmp_path / "models",
                   tmp_path / "reports", tmp_path / "ckpt", device="cpu")
    assert not (tmp_path / "models").exists()


def test_the_paper_preset_trains_a_llava_checkpoint_from_a_local_folder(tiny, tmp_path):
    from locvlm_tiny import write_tiny_llava

    from pipeline.locvlm.tokenizer import train_tokenizer

    root, cfg, _ = tiny
    corpus = [c + "." for c in ("a red circle moves to the left", "There is a blue star", "It is located at [1, 2]")]
    write_tiny_llava(tmp_path / "llava", train_tokenizer(corpus * 20, 300))
    paper = cfg.model_copy(update={"pretrained": str(tmp_path / "llava"), "seeds": 1,
                                   "video": cfg.video.model_copy(update={"train": cfg.video.train.model_copy(
                                       update={"steps": 0})})})
    m = run_locvlm(paper, 0, root / "world", root / "boxes", root / "itp", tmp_path / "models", tmp_path / "reports",
                   tmp_path / "ckpt", device="cpu")
    assert m["data"]["model"] == "llava" and "lm_pretrain" not in m["training"]  # the checkpoint's LLM as is
    assert set(m["training"]) == {"stage1", "stage2_baseline", "stage2_locvlm"}
    assert LocVLM.from_pretrained(tmp_path / "models" / "locvlm").config["kind"] == "llava"


VIDEOS = [f"v{v:02d}" for v in range(8)]


def _yes_no_items(treatment: list[float], control: list[float]) -> ClaimItems:
    """Per video a present object ("red circle", always yes in training) and an absent one ("blue star", always
    no): the object prior answers every question right. `treatment` / `control`: the 16 outcomes of every seed."""
    ids = [f"{v}/0/{o}" for v in VIDEOS for o in ("red circle", "blue star")]
    objects = [i.split("/")[2] for i in ids]
    frame = qa_frame([f"Is there a {o} in the image?" for o in objects], [["yes", "no"]] * 16,
                     ["yes" if o == "red circle" else "no" for o in objects], "presence", object=objects)
    train = qa_frame([f"Is there a {o} in the image?" for o in ("red circle", "blue star")] * 3,
                     [["yes", "no"]] * 6, ["yes", "no"] * 3, "presence", object=["red circle", "blue star"] * 3)
    return qa_claim_items(ids, [i.split("/")[0] for i in ids], frame, train, {s: treatment for s in (1, 2, 3)},
                          {s: control for s in (1, 2, 3)}, prior_key="object")


def _spatial_items(treatment: dict[int, list[float]], control: dict[int, list[float]], unusable: str = ""
                   ) -> ClaimItems:
    ids = [f"{v}/0/Which side of the a{q} is the b located?" for v in VIDEOS for q in range(2)]
    targets = ["left" if (k // 2 + k) % 2 else "right" for k in range(16)]
    frame = qa_frame([i.split("/")[2] for i in ids], [["left", "right"]] * 16, targets, "spatial_direct")
    train = qa_frame(["Which side of the c is the d located?"] * 2, [["left", "right"]] * 2, ["left", "right"],
                     "spatial_direct")
    return qa_claim_items(ids, [i.split("/")[0] for i in ids], frame, train, treatment, control, unusable=unusable)


def test_locvlm_claims_come_from_per_item_outcomes_clustered_by_video_and_need_the_best_trivial_beaten():
    half = [float((k // 2 + k // 3) % 2) for k in range(16)]  # 1 / 0 with no pattern the trivial predictors know
    all_but_one = [1.0] * 15 + [0.0]
    scored = {
        # no answer of the baseline named a side: not measured, whatever the numbers say
        "locvlm_spatial_direct": _spatial_items({1: all_but_one}, {1: [0.0] * 16},
                                                unusable="baseline: no answer names a side"),
        # far above the baseline (independent seeds) and above every QA trivial: reproduces
        "locvlm_spatial_in_context": _spatial_items({1: all_but_one, 2: [1.0] * 16}, {1: half, 2: half[::-1]}),
        # above the baseline but below the object prior (right on every question): does not reproduce
        "locvlm_pope_random": _yes_no_items([1.0] * 12 + [0.0, 1.0, 0.0, 0.0], [0.0, 1.0] * 4 + half[8:]),
        # below the baseline: reversed
        "locvlm_pope_popular": _yes_no_items(half[:8] + [0.0] * 8, all_but_one),
        # LocPred: the arm's per-object IoU per seed against the mean box (control) and the best constant box
        "locvlm_locpred": locpred_claim_items(
            [f"{v}/0/{o}" for v in VIDEOS for o in ("a", "b")], [v for v in VIDEOS for _ in "ab"],
            {1: [0.5 + 0.02 * (k % 5) for k in range(16)], 2: [0.45 + 0.03 * (k % 4) for k in range(16)]},
            [0.1 + 0.01 * (k % 3) for k in range(16)], [0.2 + 0.02 * (k % 2) for k in range(16)])}
    table = locvlm_outcomes(scored)
    assert list(table.columns) == list(COLUMNS)
    assert (table["cluster"] == table["item"].str.split("/").str[0]).all()  # every item in its video's cluster
    assert set(table.loc[(table["arm"] == "control") & (table["claim"] == "locvlm_locpred"), "seed"]) == {-1}
    assert set(table.loc[~table["arm"].isin(["treatment", "control"]), "seed"]) == {-1}  # trivials: no seed
    arms = {"pope": {k: {"generation": {"f1": 0.6}, "always_yes": {"f1": 0.667}} for k in ("random", "popular")}}
    claims = {c["id"]: c for c in locvlm_claims({"arms": {"locvlm": arms, "baseline": arms}}, table, "test",
                                                {k: c.unusable for k, c in scored.items()})}
    direct = claims["locvlm_spatial_direct"]
    assert direct["verdict"] == "not_measured" and "no answer names a side" in direct["note"]
    assert direct["thesis_gap"] == pytest.approx(0.144) and claims["locvlm_spatial_in_context"]["thesis_gap"] == \
        pytest.approx(0.214)
    ctx = claims["locvlm_spatial_in_context"]
    assert ctx["verdict"] == "reproduces" and ctx["seeds"] == 2 and ctx["interval_seeds"] == "independent"
    assert ctx["clusters"] == 8 and ctx["n"] == 16 and ctx["interval_over"] == "videos"
    assert set(ctx["trivial"]["candidates"]) == set(QA_TRIVIALS) and ctx["ci95"][0] > 0 and ctx["ci95_trivial"][0] > 0
    pope = claims["locvlm_pope_random"]
    assert pope["ci95"][0] > 0 and pope["trivial"] == {"name": "object_prior", "value": 1.0,
                                                       "candidates": pope["trivial"]["candidates"]}
    assert set(pope["trivial"]["candidates"]) == {*QA_TRIVIALS, "object_prior"}
    assert pope["trivial"]["candidates"]["chance"] == 0.5 and pope["verdict"] == "does_not_reproduce"
    assert pope["ci95_trivial"][0] < 0 <= -pope["ci95_trivial"][1] and "always-yes F1 0.667" in pope["note"]
    assert claims["locvlm_pope_popular"]["verdict"] == "reversed"
    loc = claims["locvlm_locpred"]
    assert loc["metric"] == "mean IoU" and loc["verdict"] == "reproduces" and "thesis_gap" not in loc
    assert loc["trivial"]["name"] == "best_box" and set(loc["trivial"]["candidates"]) == {"mean_box", "best_box"}
    assert loc["control"] == pytest.approx(loc["trivial"]["candidates"]["mean_box"])
    ratio = loc["treatment"] / loc["control"]
    assert loc["note"].startswith(f"{ratio:.2f}x the mean box; ") and "x the best constant box" in loc["note"]
    # not scored (no novel shapes, no VQA rows): not measured, and said so
    assert claims["locvlm_hallucination_novel"]["verdict"] == "not_measured"
    assert "not run" in claims["locvlm_image_vqa"]["note"]
    for c in claims.values():  # each claim is what the table gives back
        again = recompute(c, table)
        assert all(again[k] == c[k] for k in ("diff", "ci95", "ci95_trivial", "verdict"))
    assert pope_object("Is there a red circle in the image?") == "red circle"


def test_the_over_seeds_rows_carry_a_t_interval():
    # t(0.975, 2) = 4.303: [0.1, 0.2, 0.3] -> 0.2 ± 4.303 * 0.1 / sqrt(3) = 0.2 ± 0.248 (a descriptive row only)
    assert interval95([0.1, 0.2, 0.3])["ci95"] == pytest.approx(0.2484, abs=1e-4)


def test_the_stage_writes_its_outcome_table_and_every_claim_recomputes_from_it(tiny):
    import pandas as pd

    root, _, m = tiny
    table = pd.read_parquet(outcomes_path(root / "reports", "locvlm"))
    assert list(table.columns) == list(COLUMNS)
    assert set(table["claim"]) == {c["id"] for c in m["claims"] if c["n"]}
    videos = set(WorldVideos.load(root / "world", ("test",)).ids)
    assert set(table["cluster"]) <= videos and (table["cluster"] == table["item"].str.split("/").str[0]).all()
    assert set(table.loc[table["arm"] == "treatment", "seed"]) == {0, 1}  # stage-2 seeds 0 and 1 of stage seed 0
    for c in m["claims"]:
        again = recompute(c, table)
        assert all(again[k] == c[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")), c["id"]


def test_probe_loss_is_the_mean_over_fixed_batches_in_eval_mode_without_gradients():
    model = torch.nn.Sequential(torch.nn.Linear(1, 1, bias=False), torch.nn.Dropout(0.9))
    with torch.no_grad():
        model[0].weight.fill_(2.0)
    batches = [{"x": torch.tensor([[1.0], [3.0]])}, {"x": torch.tensor([[-1.0]])}]
    loss_fn = lambda m, b: {"loss": (m(b["x"]) ** 2).mean()}  # noqa: E731
    # hand: batch 1 mean((2, 6)^2) = 20, batch 2 (-2)^2 = 4: mean 12; dropout off in eval mode
    assert _probe_loss(model, loss_fn, batches, "cpu") == pytest.approx(12.0)
    assert model.training and model[0].weight.grad is None


def test_val_selection_bench_scores_each_variant_on_val_and_refuses_a_bad_key_first(tiny, tmp_path):
    """bench/locvlm_val_select.py: one stage run per variant, the eval split forced to val, a row each; a variant
    with an unknown key stops the sweep before any training."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    import yaml

    root, cfg, _ = tiny
    repo = Path(__file__).resolve().parents[1]
    world = WorldConfig(num_videos=12, num_frames=6, val_fraction=0.35, test_fraction=0.2)  # val videos to score
    run_world(world, 0, tmp_path / "world", tmp_path / "reports")
    run_boxes(BoxesConfig(frames=2, demos=False), tmp_path / "world", None, tmp_path / "boxes", tmp_path / "reports")
    tier = tmp_path / "tier.yaml"  # the tiny stage of the fixture above, one seed, no video stage
    tiny_cfg = cfg.model_dump(mode="json") | {"seeds": 1, "pseudo_captions": 0}
    tiny_cfg["video"]["train"]["steps"] = 0
    tier.write_text(yaml.safe_dump({"locvlm": tiny_cfg}))
    base = [sys.executable, "bench/locvlm_val_select.py", "--tier", str(tier), "--world", str(tmp_path / "world"),
            "--boxes", str(tmp_path / "boxes"), "--tower", str(root / "itp"), "--out", str(tmp_path / "out")]
    bad = subprocess.run([*base, "--variant", "", "--variant", "locvlm.no_such_key=1"], cwd=repo,
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "no_such_key" in bad.stderr and not (tmp_path / "out" / "v0").exists()
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    proc = subprocess.run([*base, "--set", "locvlm.stage2.steps=4", "--variant", "", "--variant",
                           "locvlm.vision_layer=null"], cwd=repo, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [s["variant"] for s in summary] == ["", "locvlm.vision_layer=null"]
    for i, layer in ((0, -2), (1, None)):
        report = json.loads((tmp_path / "out" / f"v{i}" / "reports" / "locvlm.json").read_text())
        assert report["eval_split"] == "val" and report["vision_layer"] == layer
        assert report["arms"]["locvlm"]["locpred"]["items"] > 0  # scored on val objects
        assert report["training"]["stage2_locvlm"]["last_loss"] > 0 and report["over_seeds"]["seeds"] == 1
    assert "| (tier) |" in proc.stdout and "locvlm.vision_layer=null" in proc.stdout
    assert summary[0]["row"][7] is not None  # the probe's val IoU: the world has val videos


def test_the_training_prior_picks_each_questions_most_often_right_candidate():
    from collections import Counter

    qa = [{"candidates": ["red", "blue", "green"], "answer_idx": 1},  # blue (3) over red (1): right
          {"candidates": ["circle", "square"], "answer_idx": 0},  # square (2) over circle (0): wrong
          {"candidates": ["star", "heart"], "answer_idx": 0}]  # neither seen: the first, star: right
    assert prior_accuracy(qa, Counter(blue=3, red=1, square=2)) == pytest.approx(2 / 3)
    assert prior_accuracy([], Counter()) is None


def test_learn_locpred_bench_trains_locpred_alone_on_cached_tokens_and_scores_val_and_train(tiny, tmp_path):
    """bench/locvlm_learn_locpred.py: the IoU curve at every --eval-every steps on val and training objects, each
    IoU in [0, 1], beside the constant boxes on the same val objects."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    import yaml

    root, cfg, _ = tiny
    repo = Path(__file__).resolve().parents[1]
    run_world(WorldConfig(num_videos=12, num_frames=6, val_fraction=0.35, test_fraction=0.2), 0,
              tmp_path / "world", tmp_path / "reports")
    run_boxes(BoxesConfig(frames=2, demos=False), tmp_path / "world", None, tmp_path / "boxes", tmp_path / "reports")
    tier = tmp_path / "tier.yaml"
    tier.write_text(yaml.safe_dump({"locvlm": {"lm": cfg.lm.model_dump(), "vocab_size": 300, "max_new_tokens": 12}}))
    out = tmp_path / "learn.json"
    proc = subprocess.run([sys.executable, "bench/locvlm_learn_locpred.py", "--tier", str(tier), "--world",
                           str(tmp_path / "world"), "--boxes", str(tmp_path / "boxes"), "--tower", str(root / "itp"),
                           "--steps", "4", "--eval-every", "2", "--eval-items", "6", "--batch-size", "4",
                           "--grid-positions", "--out", str(out)], cwd=repo, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert [r["step"] for r in result["curve"]] == [2, 4] and result["grid_positions"]
    assert all(0 <= r[k] <= 1 for r in result["curve"] for k in ("val_iou", "train_iou"))
    assert 0 < result["val_objects"] <= 6 and result["train_objects"] > 0
    assert result["best_box_val_iou"] >= 0 and result["mean_box_val_iou"] >= 0
    assert "| 4 |" in proc.stdout
