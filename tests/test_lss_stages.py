"""Stages concepts, itp and lss end to end on a tiny shapes world, the concept-space tools, and the paper-scale
open_clip loader on a random checkpoint the test writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from test_adapters import ucf  # noqa: F401  (a fixture: a tiny UCF-101 tree in the official layout)

from pipeline.concepts.labels import answer_lines, static_scene_caption, world_action_labels
from pipeline.concepts.params import ConceptsConfig
from pipeline.concepts.spaces import pca_representatives, spectral_dedup
from pipeline.concepts.stage import read_vocab, run_concepts
from pipeline.data.world import run_world
from pipeline.data.world_params import WorldConfig
from pipeline.errors import ArtifactError, LangvideoError
from pipeline.io import load_safetensors, read_table
from pipeline.itp.modeling_itp import ImageTower
from pipeline.itp.params import ITPConfig
from pipeline.itp.stage import run_itp
from pipeline.lss.downstream import Split
from pipeline.lss.params import ALL_ROWS, LSSConfig
from pipeline.lss.report import lss_claims, lss_outcomes, scored_videos
from pipeline.lss.stage import run_lss
from pipeline.report.claims import VERDICTS, recompute
from pipeline.text import load_encoder

ROOT = Path(__file__).resolve().parents[1]


def _concepts_cfg(tmp: Path, **llm) -> ConceptsConfig:
    return ConceptsConfig.model_validate({
        "vocab": str(ROOT / "data/fixtures/concept_vocab.json"),
        "llm": {"answers": str(ROOT / "data/fixtures/concept_answers.json"), "cache": str(tmp / "cache.parquet"),
                **llm},
        "variant_b": {"keep": 5}, "variant_c": {"videos": 4, "keep": 3}})


@pytest.fixture(scope="module")
def stages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("lss")
    reports = tmp / "reports"
    run_world(WorldConfig(num_videos=16, num_frames=6, size=32, max_objects=2), 0, tmp / "world", reports)
    run_concepts(_concepts_cfg(tmp), 0, tmp / "world", tmp / "concepts", reports)
    itp = ITPConfig.model_validate({"tower": {"image_size": 32, "width": 32, "layers": 2, "heads": 2},
                                    "train": {"steps": 4, "batch_size": 8, "checkpoint_every": 2, "log_every": 1}})
    run_itp(itp, 0, tmp / "world", tmp / "itp", reports, tmp / "ckpt" / "itp", device="cpu")
    lss = LSSConfig.model_validate({"views": {"frames": 2, "size": 32}, "transductive_steps": 2, "seeds": 2,
                                    "train": {"steps": 2, "batch_size": 2, "log_every": 1},
                                    "eval": {"frames": 2, "probe_steps": 5}})
    run_lss(lss, "a video of {label}.", 0, tmp / "world", tmp / "concepts", tmp / "itp", tmp / "lss", reports,
            tmp / "ckpt" / "lss", device="cpu")
    return {"tmp": tmp, "reports": reports}


def test_concepts_stage_writes_every_space(stages):
    tmp = stages["tmp"]
    rows = read_table(tmp / "concepts" / "concepts.parquet", "concepts").to_pylist()
    bases = load_safetensors(tmp / "concepts" / "bases.safetensors")
    a = [r for r in rows if r["space"] == "a"]
    assert [r["label"] for r in a] == world_action_labels()
    assert a[0]["category_text"] == "a video of a shape that moves to the left."
    assert len(a[0]["descriptions"]) >= 8  # the lines of both §3.5.1 answers
    for key, n in (("a.category", 11), ("a.description", 11), ("b.category", 5), ("c.description", 3),
                   ("unseen.category", 16), ("words.category", 30), ("sentences.description", 20)):
        assert bases[key].shape == (n, 384), key
        assert torch.allclose(bases[key].norm(dim=1), torch.ones(n), atol=1e-5)
    md = (stages["reports"] / "concepts.md").read_text()
    assert "hand-written, not generated" in md
    assert json.loads((stages["reports"] / "concepts.json").read_text())["llm"]["hand_written"] is True


def test_itp_stage_saves_a_tower_that_loads_back(stages):
    tower = ImageTower.from_pretrained(stages["tmp"] / "itp")
    assert tower.config["embed_dim"] == 384 and tower.config["text"] == "minilm"
    metrics = json.loads((stages["reports"] / "itp.json").read_text())
    assert 0 <= metrics["zero_shot"]["shape"]["accuracy"] <= 1 and metrics["train"]["steps"] == 4


def test_lss_report_has_every_row_of_the_contract(stages):
    m = json.loads((stages["reports"] / "lss.json").read_text())
    assert set(m["zero_shot"]) >= {"clip", "clip_dagger", "cd_c", "cd_c_d", "lss", "no_udp", "no_ws", "variant_a",
                                   "variant_b", "variant_c"}
    assert set(m["linear_probe"]) >= {"clip_dagger", "svt", "lss"}
    assert set(m["retrieval"]) >= {"r1", "r5", "r10"} and set(m["collapse"]) >= {"lss_entropy", "no_udp_entropy"}
    assert set(m["zero_shot_unseen"]) >= {"lss", "no_udp", "no_ws", "plus_words", "plus_sentences"}
    values = [*m["zero_shot"].values(), *m["zero_shot_unseen"].values(), *m["linear_probe"].values(),
              m["retrieval"]["r1"], *m["transductive"].values(), *m["zero_shot_objects"].values(),
              *(v for k, v in m["collapse"].items() if k != "student"), *m["collapse"]["student"].values()]
    assert all(isinstance(v, float) and 0 <= v <= 1 for v in values), values
    assert m["zero_shot"]["variant_a"] == m["zero_shot"]["lss"] and m["not_run"] == []
    assert set(m["training"]) == set(ALL_ROWS)
    assert (stages["reports"] / "plots" / "lss" / "collapse.png").stat().st_size > 1000
    md = (stages["reports"] / "lss.md").read_text()
    assert "thesis ZS (HMDB)" in md and "49.5" in md
    assert (stages["tmp"] / "lss" / "model.safetensors").is_file()
    claims = {c["id"]: c for c in m["claims"]}
    assert set(claims) == {"lss_zero_shot_vs_clip_dagger", "lss_udp_prevents_collapse",
                           "lss_zero_shot_vs_clip_dagger_motion"}
    zs = claims["lss_zero_shot_vs_clip_dagger"]
    # the trivial family on the claim's own videos: the majority class and CLIP†'s own zero-shot
    assert set(zs["trivial"]["candidates"]) == {"majority_class", "clip_dagger"}
    assert zs["trivial"]["candidates"]["clip_dagger"] == pytest.approx(m["zero_shot_typical"]["clip_dagger"])
    assert zs["split"].startswith("test: ") and zs["split"].endswith("typical-actor labels")
    # two seeds of the seed rows, drawn independently per arm; the interval over the test videos
    udp = claims["lss_udp_prevents_collapse"]
    for c in claims.values():
        assert c["interval_over"] == "videos" and c["interval_seeds"] == "independent", c["id"]
        assert c["n"] == c["clusters"] == m["trivial"]["items"] and c["verdict"] in VERDICTS, c["id"]
    assert zs["seeds"] == udp["seeds"] == 2 and zs["thesis_gap"] == 0.023 and udp["thesis_gap"] == 0.15
    assert udp["note"].startswith("seen setting, over 2 seeds")
    over = m["over_seeds"]["rows"]
    assert set(over) == {"lss", "no_udp", "lss_scale_1", "no_udp_scale_1"} and m["over_seeds"]["seeds"] == 2
    assert over["lss"]["zero_shot"][0] == m["zero_shot"]["lss"] and len(over["lss"]["teacher_entropy"]) == 2
    assert over["lss"]["zero_shot_typical"][0] == m["zero_shot_typical"]["lss"]
    assert zs["treatment"] == pytest.approx(float(np.mean(over["lss"]["zero_shot_typical"])))
    assert udp["control"] == pytest.approx(float(np.mean(over["no_udp"]["zero_shot_typical"])))
    # the text classifier's scale: the tower's learned one, except the diagnosis rows at 1
    tower = ImageTower.from_pretrained(stages["tmp"] / "itp")
    scale = m["logit_scale"]
    learned = float(tower.logit_scale.detach().exp())
    assert scale["set"] == "tower" and scale["value"] == pytest.approx(learned, rel=1e-5)
    assert scale["rows"]["lss_scale_1"] == scale["rows"]["no_udp_scale_1"] == 1.0
    assert scale["rows"]["lss"] == scale["value"]
    assert set(m["diagnosis"]) == {"lss", "no_udp", "lss_scale_1", "no_udp_scale_1"}
    assert set(m["training"]["lss"]["terms"]) == {"cd_c", "up_c"} and len(m["training"]["lss"]["terms"]["up_c"]) == 2
    assert "## The text classifier's logit scale: a diagnosis" in md
    # the shapes world's typical-actor labels: every row that scores zero-shot, and the claims read them
    assert set(m["zero_shot_typical"]) >= {"clip", "clip_dagger", "lss", "no_udp", "unseen_lss"}
    assert zs["statement"].endswith("(the typical-actor labels)")
    assert zs["control"] == pytest.approx(m["zero_shot_typical"]["clip_dagger"])
    motion = claims["lss_zero_shot_vs_clip_dagger_motion"]
    assert motion["control"] == pytest.approx(m["zero_shot"]["clip_dagger"]) and "limitation" in motion["thesis"]
    assert motion["split"].endswith("pure-motion labels") and motion["thesis_gap"] == 0.023
    assert motion["treatment"] == pytest.approx(float(np.mean(over["lss"]["zero_shot"])))
    assert 0 <= m["downstream"]["typical_actor_share"] <= 1 and "typical-actor labels" in md


def test_lss_writes_per_video_outcomes_every_claim_recomputes_from(stages):
    reports = stages["reports"]
    m = json.loads((reports / "lss.json").read_text())
    table = pd.read_parquet(reports / "outcomes" / "lss.parquet")
    assert list(table.columns) == ["claim", "arm", "seed", "item", "cluster", "stratum", "value"]
    for claim in m["claims"]:
        again = recompute(claim, table)
        assert again["diff"] == pytest.approx(claim["diff"]) and again["verdict"] == claim["verdict"], claim["id"]
        assert again["ci95"] == pytest.approx(claim["ci95"]) and again["ci95_trivial"] == pytest.approx(
            claim["ci95_trivial"]), claim["id"]
    # items are the world's test videos, each its own cluster; the trained arms at seeds 0 and 1, the rest seed-free
    test_ids = {v["video_id"] for v in read_table(stages["tmp"] / "world" / "videos.parquet", "videos").to_pylist()
                if v["split"] == "test"}
    assert set(table["item"]) == test_ids and (table["item"] == table["cluster"]).all()
    seeds = table.groupby("arm")["seed"].unique().map(sorted).to_dict()
    assert seeds["treatment"] == [0, 1] and seeds["majority_class"] == seeds["clip_dagger"] == [-1]
    assert set(table["value"]) <= {0.0, 1.0} | set(table.loc[table["arm"] == "majority_class", "value"])
    zs = table[table["claim"] == "lss_zero_shot_vs_clip_dagger"]
    assert zs[zs["arm"] == "control"]["value"].mean() == pytest.approx(m["zero_shot_typical"]["clip_dagger"])


def _split(train: list[int], test: list[int], name: str = "test") -> Split:
    frames = np.zeros((0, 1, 1, 1, 3), np.uint8)
    ids = [f"v{i:03d}" for i in range(len(test))]
    return Split(name, frames, torch.tensor(train), frames, torch.tensor(test), ids)


def _report(typical: bool = False) -> dict:
    return {"zero_shot": {"lss": 0.5}, "zero_shot_unseen": {"lss": None, "no_udp": None}, "downstream": {
        "dataset": "world"}, "zero_shot_typical": {"lss": 0.5} if typical else None, "trivial": {"items": 40},
            "collapse": {"lss_entropy": 0.5, "no_udp_entropy": 0.2}}


def test_the_majority_class_is_the_most_frequent_training_label_ties_as_expected_accuracy():
    videos = scored_videos([_split([0, 0, 1, 1, 2], [0, 1, 2, 0])])
    assert videos.majority.tolist() == [0.5, 0.5, 0.0, 0.5] and videos.items == videos.clusters
    two = scored_videos([_split([0], [0, 1]), _split([1], [1], "b")])
    assert two.items == ["test/v000", "test/v001", "b/v000"] and two.clusters == ["v000", "v001", "v000"]


def test_lss_claims_are_judged_against_the_best_of_the_majority_class_and_clip_dagger():
    n = 40
    hits = lambda k: np.arange(n) < k  # noqa: E731  (the first k videos right)
    correct = {"lss": {0: {"zero_shot": hits(30)}, 1: {"zero_shot": hits(28)}}, "no_udp": {0: {"zero_shot": hits(10)}},
               "clip_dagger": {-1: {"zero_shot": hits(12)}}}
    # training labels: class 0 most frequent; test labels 0..3 in turn, so the majority class scores 0.25
    videos = scored_videos([_split([0, 0, 1, 2, 3], [i % 4 for i in range(n)])])
    m = _report()
    table = lss_outcomes(m, correct, videos)
    zs, udp = lss_claims(m, table)
    assert zs["trivial"]["candidates"] == {"majority_class": 0.25, "clip_dagger": 0.3}
    assert zs["treatment"] == pytest.approx(0.725) and zs["control"] == 0.3 and zs["seeds"] == 2
    assert zs["ci95"][0] > 0 and zs["verdict"] == "reproduces" and zs["n"] == zs["clusters"] == n
    assert udp["control"] == 0.25 and udp["verdict"] == "reproduces" and udp["note"].startswith("seen setting")
    # a majority class above LSS: above the control but not above the best trivial
    videos = scored_videos([_split([0], [0] * 36 + [1] * 4)])
    zs = lss_claims(m, lss_outcomes(m, correct, videos))[0]
    assert zs["trivial"]["name"] == "majority_class" and zs["ci95_trivial"][1] < 0
    assert zs["ci95"][0] > 0 and zs["verdict"] == "does_not_reproduce"
    # the row not run: no arm, not measured
    del correct["no_udp"]
    udp = lss_claims(m, lss_outcomes(m, correct, videos))[1]
    assert udp["verdict"] == "not_measured" and "not run: control" in udp["note"]


def test_spectral_dedup_keeps_one_label_per_group_of_near_duplicates():
    enc = load_encoder()
    labels = ["a shape sliding to the left", "a shape gliding leftward", "a shape moving to the left",
              "a shape getting bigger", "a shape growing larger", "a shape spinning", "a shape rotating in place"]
    kept = spectral_dedup(labels, enc.encode(labels), 3, seed=0)
    assert len(kept) == 3
    groups = [labels[:3], labels[3:5], labels[5:]]
    assert all(sum(k in g for k in kept) == 1 for g in groups), kept
    assert spectral_dedup(["a", "a", "b"], enc.encode(["a", "a", "b"]), 5, 0) == ["a", "b"]


def test_pca_representatives_pick_one_video_per_cluster():
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(3, 20)) * 10
    feats = np.concatenate([c + rng.normal(size=(5, 20)) for c in centres])
    picks = pca_representatives(feats, 3, 4, seed=0)
    assert sorted(p // 5 for p in picks) == [0, 1, 2]


def test_static_scene_caption_and_answer_lines():
    assert static_scene_caption("an orange triangle moves to the left") == "an orange triangle"
    assert static_scene_caption("a yellow circle and a red cross swap places") == "a yellow circle"
    with pytest.raises(ValueError):
        static_scene_caption("a red circle")
    assert answer_lines("1. A red disc.\n\n- A flat shape\n2) Round") == ["A red disc.", "A flat shape", "Round"]


def test_bad_vocab_files_are_rejected_naming_the_file(tmp_path):
    path = tmp_path / "vocab.json"
    path.write_text("{not json")
    with pytest.raises(ArtifactError, match="vocab.json: not valid JSON"):
        read_vocab(path)
    good = json.loads((ROOT / "data/fixtures/concept_vocab.json").read_text())
    path.write_text(json.dumps({**good, "dataset_labels": ["x", "x"]}))
    with pytest.raises(ArtifactError, match="repeats a label"):
        read_vocab(path)


def test_a_cache_miss_with_no_backend_fails_naming_the_prompt(stages, tmp_path):
    cfg = _concepts_cfg(tmp_path, backend="none")
    miss = "no cached answer for prompt 'Categorize all common motions.*set concepts.llm.backend"
    with pytest.raises(LangvideoError, match=miss):
        run_concepts(cfg, 0, stages["tmp"] / "world", tmp_path / "out", tmp_path / "reports")
    assert not (tmp_path / "out").exists()


def test_open_clip_tower_loads_from_a_local_checkpoint(tmp_path):
    import open_clip

    cfg = {"embed_dim": 16,
           "vision_cfg": {"image_size": 32, "layers": 1, "width": 32, "patch_size": 8, "head_width": 16},
           "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1}}
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "tiny-clip-test.json").write_text(json.dumps(cfg))
    open_clip.add_model_config(tmp_path / "configs")
    torch.manual_seed(0)
    model = open_clip.create_model("tiny-clip-test")
    torch.save(model.state_dict(), tmp_path / "tiny.pt")
    from pipeline.text.encoder import open_clip_spec

    spec = open_clip_spec("tiny-clip-test", tmp_path / "tiny.pt")
    tower = ImageTower.from_open_clip("tiny-clip-test", tmp_path / "tiny.pt", spec).eval()
    images = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        want = model.encode_image((images - tower.mean) / tower.std)
        assert torch.allclose(tower(images), want, atol=1e-5)
    tower.save_pretrained(tmp_path / "itp")
    again = ImageTower.from_pretrained(tmp_path / "itp").eval()
    with torch.no_grad():
        assert torch.allclose(again(images), want, atol=1e-5)
    text = load_encoder(spec)
    emb = text.encode(["a photo of a dog", "a red circle"])
    assert emb.shape == (2, 16) and np.allclose(np.linalg.norm(emb, axis=1), 1, atol=1e-5)
    with pytest.raises(LangvideoError, match="not a file"):
        ImageTower.from_open_clip("tiny-clip-test", tmp_path / "missing.pt", spec)


def test_lss_self_distils_on_a_video_folder_and_scores_ucf101_over_three_splits(stages, ucf, tmp_path):  # noqa: F811
    videos, splits = ucf
    tmp = stages["tmp"]
    # the paper's setting in miniature: SSL on an unlabelled folder of video files, zero-shot on UCF-101
    lss = LSSConfig.model_validate({
        "data": {"source": "video_folder", "root": str(videos), "decode_frames": 4, "entropy_videos": 3},
        "views": {"frames": 2, "size": 32}, "rows": ["lss"], "train": {"steps": 2, "batch_size": 2},
        "eval": {"frames": 2, "probe_steps": 5, "downstream": {"dataset": "ucf101", "video_root": str(videos),
                                                              "splits_dir": str(splits)}}})
    m = run_lss(lss, "a video of {label}.", 0, tmp / "world", tmp / "concepts", tmp / "itp", tmp_path / "lss",
                tmp_path / "reports", tmp_path / "ckpt", device="cpu")
    assert m["downstream"]["dataset"] == "ucf101" and m["downstream"]["classes"] == 3
    assert m["videos"]["train"] == 6  # every .avi under the folder, labels never read
    assert m["downstream"]["splits"] == ["split 1", "split 2", "split 3"]
    per = m["downstream"]["per_split"]["lss"]["zero_shot"]
    assert len(per) == 3 and m["zero_shot"]["lss"] == pytest.approx(float(np.mean(per)))
    # three splits: one item per (split, test video), clustered by the video's file under the root
    table = pd.read_parquet(tmp_path / "reports" / "outcomes" / "lss.parquet")
    zs = table[(table["claim"] == "lss_zero_shot_vs_clip_dagger") & (table["arm"] == "treatment")]
    assert len(zs) == m["trivial"]["items"] and zs["item"].str.startswith("split ").all()
    assert all(i.endswith("/" + c) and (videos / c).is_file() for i, c in zip(zs["item"], zs["cluster"], strict=True))
    claims = {c["id"]: c for c in m["claims"]}
    assert claims["lss_udp_prevents_collapse"]["verdict"] == "not_measured"  # no_udp not in rows
    assert "ucf101's 3 classes, averaged over its split 1, split 2, split 3" in (tmp_path / "reports" / "lss.md"
                                                                                   ).read_text()


def test_the_image_tower_resizes_frames_of_any_side_to_its_own():
    from lss_tiny import TOWER

    torch.manual_seed(0)
    tower = ImageTower(TOWER).eval()  # a 32-px tower
    big = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        small = torch.nn.functional.interpolate(big, size=32, mode="bilinear", antialias=True)
        assert torch.allclose(tower(big), tower(small), atol=1e-6)
