"""The statistics layer every claim goes through (pipeline/report/claims.py, outcomes.py, trivial.py) against hand
computations and scipy, the verdict rule, the audit of the committed reports, and the generated claims sections."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from pipeline.errors import ArtifactError
from pipeline.report.claims import Arm, bootstrap_difference, claim_from_outcomes, judge, recompute
from pipeline.report.outcomes import COLUMNS, concat_outcomes, outcome_rows, read_outcomes, write_outcomes
from pipeline.report.trivial import keyed_prior, qa_trivials

ROOT = Path(__file__).resolve().parents[1]


def _arm(values: list[list[float]], clusters: list[str] | None = None, strata: list[str] | None = None,
         seeds: list[int] | None = None) -> Arm:
    n = len(values[0])
    items = [f"i{j:03d}" for j in range(n)]
    frames = [outcome_rows("c", "treatment", items, v, seed=s, clusters=clusters, strata=strata or "")
              for s, v in zip(seeds or range(len(values)), values, strict=True)]
    return Arm.of(concat_outcomes(frames), "test")


def test_one_level_bootstrap_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    t, c = rng.normal(1.0, 1.0, 80), rng.normal(0.6, 1.0, 80)
    ours = bootstrap_difference(_arm([list(t)]), _arm([list(c)]))
    ref = stats.bootstrap((t - c,), np.mean, method="percentile", n_resamples=10_000,
                          random_state=0).confidence_interval
    assert ours.diff == pytest.approx(float(np.mean(t - c)))
    assert ours.ci95 == pytest.approx([ref.low, ref.high], abs=0.03)  # two Monte Carlo estimates of one interval
    assert not ours.stratified and ours.clusters == 80


def test_clusters_widen_the_interval_when_their_items_move_together() -> None:
    rng = np.random.default_rng(0)
    per_video = rng.normal(0.0, 1.0, 20)
    d = list(np.repeat(per_video, 10) + rng.normal(0.0, 0.05, 200))  # 10 questions of a video share its effect
    videos = [f"v{j // 10}" for j in range(200)]
    zero = [[0.0] * 200]
    as_items = bootstrap_difference(_arm([d]), _arm(zero))
    as_videos = bootstrap_difference(_arm([d], clusters=videos), _arm(zero, clusters=videos))
    width = lambda i: i.ci95[1] - i.ci95[0]  # noqa: E731
    assert as_videos.clusters == 20 and width(as_videos) > 2 * width(as_items)


def test_joint_seeds_keep_a_per_seed_gap_exact_and_independent_seeds_do_not() -> None:
    t = [[0.9] * 10, [0.5] * 10, [0.1] * 10]  # three trained models, each arm 0.1 below the treatment
    c = [[0.8] * 10, [0.4] * 10, [0.0] * 10]
    joint = bootstrap_difference(_arm(t), _arm(c), joint_seeds=True)
    assert joint.diff == pytest.approx(0.1) and joint.ci95 == pytest.approx([0.1, 0.1])
    independent = bootstrap_difference(_arm(t), _arm(c))
    assert independent.ci95[0] < 0 < independent.ci95[1]


def test_strata_are_used_only_when_every_one_has_two_clusters() -> None:
    values = [[1.0, 0.0, 1.0, 1.0, 0.0, 1.0]]
    two = bootstrap_difference(_arm(values, ["a/0", "a/1", "a/2", "b/0", "b/1", "b/2"], list("aaabbb")),
                               _arm([[0.0] * 6], ["a/0", "a/1", "a/2", "b/0", "b/1", "b/2"], list("aaabbb")))
    one = bootstrap_difference(_arm(values, ["a/0", "a/1", "b/0", "c/0", "c/1", "c/2"], list("aabccc")),
                               _arm([[0.0] * 6], ["a/0", "a/1", "b/0", "c/0", "c/1", "c/2"], list("aabccc")))
    assert two.stratified and not one.stratified


def test_the_interval_is_byte_identical_on_a_rerun() -> None:
    rng = np.random.default_rng(1)
    a, b = _arm([list(rng.random(50)), list(rng.random(50))]), _arm([list(rng.random(50))])
    assert bootstrap_difference(a, b) == bootstrap_difference(a, b)


def _claim_table(t: list[float], c: list[float], trivials: dict[str, list[float]]) -> pd.DataFrame:
    items = [f"v{j}/q" for j in range(len(t))]
    clusters = [f"v{j}" for j in range(len(t))]
    return concat_outcomes([outcome_rows("x", "treatment", items, t, seed=0, clusters=clusters),
                            outcome_rows("x", "control", items, c, seed=0, clusters=clusters),
                            *[outcome_rows("x", k, items, v, clusters=clusters) for k, v in trivials.items()]])


def test_a_lower_is_better_claim_whose_treatment_is_worse_is_reversed() -> None:
    # EPE: the treatment's error 1.0 above the control's on every call, so the signed diff is −1 (control − treatment)
    table = _claim_table([2.0, 2.5, 3.0, 2.2] * 5, [1.0, 1.5, 2.0, 1.2] * 5, {"zero_flow": [1.8] * 20})
    c = claim_from_outcomes(table, "x", "§6.2", "s", "EPE px", better="lower", split="test", interval_over="episodes")
    assert c["diff"] == pytest.approx(-1.0) and c["ci95"] == pytest.approx([-1.0, -1.0])
    assert c["verdict"] == "not_measured"  # every resample gives the same difference: no width, nothing measured
    table = _claim_table([2.0, 2.5, 3.0, 2.2] * 5, [1.0, 1.9, 2.0, 1.2] * 5, {"zero_flow": [1.8] * 20})
    c = claim_from_outcomes(table, "x", "§6.2", "s", "EPE px", better="lower", split="test", interval_over="episodes")
    assert c["ci95"][1] < 0 and c["verdict"] == "reversed"
    assert c["trivial"] == {"name": "zero_flow", "value": pytest.approx(1.8), "candidates": {"zero_flow":
                                                                                           pytest.approx(1.8)}}


def test_above_the_control_but_not_the_best_trivial_does_not_reproduce() -> None:
    t = [1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0] * 5  # 0.75
    table = _claim_table(t, [0.0, 1.0, 0.0, 0.0] * 10, {"chance": [0.2] * 40, "question_prior": [1.0, 1.0, 0.0,
                                                                                                  1.0] * 10})
    c = claim_from_outcomes(table, "x", "Table 1", "s", "accuracy", split="test", interval_over="videos")
    assert c["ci95"][0] > 0 and c["trivial"]["name"] == "question_prior" and c["ci95_trivial"][0] < 0
    assert set(c["trivial"]["candidates"]) == {"chance", "question_prior"}
    assert c["verdict"] == "does_not_reproduce"
    table = _claim_table(t, [0.0, 1.0, 0.0, 0.0] * 10, {"chance": [0.2] * 40})
    assert claim_from_outcomes(table, "x", "T", "s", "accuracy", split="test",
                               interval_over="videos")["verdict"] == "reproduces"


def test_an_arm_with_no_usable_answer_is_not_measured_and_a_missing_arm_says_not_run() -> None:
    table = _claim_table([0.0, 1.0] * 10, [0.0] * 20, {"majority_class": [0.5] * 20})
    c = claim_from_outcomes(table, "x", "T", "s", "accuracy", split="test", interval_over="videos",
                            unusable="control: no answer names a side")
    assert c["verdict"] == "not_measured" and "no answer names a side" in c["note"]
    c = claim_from_outcomes(table[table["arm"] != "control"], "x", "T", "s", "accuracy", split="test",
                            interval_over="videos")
    assert c["verdict"] == "not_measured" and c["ci95"] is None and "not run: control" in c["note"]


@pytest.mark.parametrize(("ci", "ci_trivial", "unusable", "expected"), [
    ([0.1, 0.3], [0.05, 0.2], "", "reproduces"),
    ([0.1, 0.3], [-0.05, 0.2], "", "does_not_reproduce"),
    ([-0.1, 0.3], [0.05, 0.2], "", "does_not_reproduce"),
    ([-0.3, -0.1], [0.05, 0.2], "", "reversed"),
    ([0.0, 0.0], [0.05, 0.2], "", "not_measured"),
    ([0.1, 0.3], [0.05, 0.2], "no answer", "not_measured"),
    (None, None, "", "not_measured"),
])
def test_the_verdict_rule(ci, ci_trivial, unusable, expected) -> None:
    assert judge(ci, ci_trivial, unusable)[0] == expected


def test_the_power_note_says_when_the_interval_cannot_see_the_thesis_gap() -> None:
    rng = np.random.default_rng(2)
    table = _claim_table(list((rng.random(30) < 0.5) * 1.0), list((rng.random(30) < 0.5) * 1.0), {"chance":
                                                                                                [0.5] * 30})
    c = claim_from_outcomes(table, "x", "T", "s", "accuracy", split="test", interval_over="videos", thesis_gap=0.023)
    half = (c["ci95"][1] - c["ci95"][0]) / 2
    assert c["thesis_gap"] == 0.023 and f"underpowered: ±{half:.3g} against the thesis's gap 0.023" in c["note"]


def test_qa_trivials_by_hand() -> None:
    train = pd.DataFrame({"question": ["What moves?", "What moves?", "What moves?", "Is it red?"],
                          "candidates": [["left", "right"], ["left", "right"], ["right", "left"], ["yes", "no"]],
                          "answer_idx": [0, 0, 1, 0], "qtype": ["motion", "motion", "motion", "static"]})
    items = pd.DataFrame({"question": ["What moves?", "What grows?", "Is it blue?"],
                          "candidates": [["right", "left"], ["up", "left"], ["no", "yes"]],
                          "answer_idx": [0, 0, 1], "qtype": ["motion", "motion", "static"]})
    t = qa_trivials(items, train)
    assert list(t["chance"]) == [0.5, 0.5, 0.5]
    # "left" was the answer 3 times: the majority answer picks it where offered; "yes" once, "right" never
    assert list(t["majority_answer"]) == [0.0, 0.0, 1.0]
    # the same question string: "left" 3 of 3; an unseen string falls back to its type (motion: left); static: yes
    assert list(t["question_prior"]) == [0.0, 0.0, 1.0]
    assert list(t["constant_position"]) == [1.0, 1.0, 0.0]  # position 0 is best on these items (2 of 3)
    assert list(t["shortest_candidate"]) == [0.0, 1.0, 0.0]  # "left" (4) under "right" (5); "up"; "no"
    assert list(t["longest_candidate"]) == [1.0, 0.0, 1.0]


def test_keyed_prior_ties_count_as_expected_accuracy() -> None:
    train = pd.DataFrame({"object": ["star", "star", "cube"], "candidates": [["yes", "no"]] * 3,
                          "answer_idx": [0, 1, 0]})
    items = pd.DataFrame({"object": ["star", "cube", "ring"], "candidates": [["yes", "no"]] * 3,
                          "answer_idx": [0, 0, 1]})
    assert list(keyed_prior(items, train, "object")) == [0.5, 1.0, 0.5]  # a tie; yes; never seen: a tie


def test_outcome_tables_roundtrip_and_bad_tables_get_one_clear_error(tmp_path: Path) -> None:
    table = _claim_table([1.0, 0.0], [0.0, 0.0], {"chance": [0.5, 0.5]})
    path = tmp_path / "outcomes" / "x.parquet"
    write_outcomes(path, table)
    back = pd.read_parquet(path)
    assert list(back.columns) == list(COLUMNS) and len(back) == 6 and back["seed"].dtype == np.int64
    first = path.read_bytes()
    write_outcomes(path, table.sample(frac=1.0, random_state=0))  # row order does not change the bytes
    assert path.read_bytes() == first
    with pytest.raises(ArtifactError, match="scores item v0/q twice"):
        write_outcomes(tmp_path / "dup.parquet", pd.concat([table, table.iloc[:1]]))
    with pytest.raises(ArtifactError, match="has value nan"):
        write_outcomes(tmp_path / "nan.parquet", table.assign(value=[np.nan, 0, 0, 0, 0, 0]))
    assert not (tmp_path / "dup.parquet").exists() and not (tmp_path / "nan.parquet").exists()
    table.drop(columns=["cluster"]).to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(ArtifactError, match=r"bad.parquet: outcome table lacks column\(s\) cluster"):
        read_outcomes(tmp_path / "bad.parquet")
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(ArtifactError, match="not a readable Parquet file"):
        read_outcomes(tmp_path / "junk.parquet")


def test_recompute_gives_back_the_claim() -> None:
    table = _claim_table([1.0, 0.0, 1.0, 1.0] * 4, [0.0, 0.0, 1.0, 0.0] * 4, {"chance": [0.25] * 16})
    c = claim_from_outcomes(table, "x", "T", "s", "accuracy", split="test", interval_over="videos", thesis_gap=0.1)
    assert recompute(json.loads(json.dumps(c)), table) == c


def test_the_audit_passes_on_the_committed_reports_and_names_an_edited_outcome(tmp_path: Path,
                                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from pipeline.cli import app

    for tier in ("reports", "results/quality"):
        shutil.copytree(ROOT / tier, tmp_path / tier, ignore=shutil.ignore_patterns("plots", "train", "val"))
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    ok = runner.invoke(app, ["claims", "--audit"])
    assert ok.exit_code == 0, ok.output
    tables = sorted((tmp_path / "reports" / "outcomes").glob("*.parquet"))
    assert tables, "make repro writes reports/outcomes/<stage>.parquet"
    table = read_outcomes(tables[0])
    row = table.index[table["arm"] == "treatment"][0]
    table.loc[row, "value"] = table.loc[row, "value"] + 1.0  # one hand-edited outcome
    write_outcomes(tables[0], table)
    bad = runner.invoke(app, ["claims", "--audit"])
    assert bad.exit_code == 1 and f"claim {table.loc[row, 'claim']}:" in bad.output


def test_every_stage_with_claims_commits_its_outcome_table() -> None:
    for tier in ("reports", "results/quality"):
        for path in sorted((ROOT / tier).glob("*.json")):
            report = json.loads(path.read_text())
            stored = [c for c in report.get("claims", []) if not (c.get("note") or "").startswith(
                "outcomes not stored")] if isinstance(report, dict) else []
            if stored:
                table = pd.read_parquet(ROOT / tier / "outcomes" / f"{path.stem}.parquet")
                assert {c["id"] for c in stored} <= set(table["claim"]), path


def test_claims_check_passes_on_the_committed_files() -> None:
    from pipeline.claims_pages import sync

    assert sync(ROOT, check=True) == []  # regenerate with `langvideo claims` after a run changes a report


def test_claims_check_fails_after_a_hand_edit_and_the_command_repairs_it(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from pipeline.claims_pages import BEGIN, END
    from pipeline.cli import app

    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    shutil.copytree(ROOT / "results" / "quality", tmp_path / "results" / "quality",
                    ignore=shutil.ignore_patterns("plots", "train"))
    (tmp_path / "reports").mkdir()
    for path in (ROOT / "reports").glob("*.json"):
        shutil.copy(path, tmp_path / "reports" / path.name)
    report = json.loads((tmp_path / "reports" / "eval_metaworld.json").read_text())
    table = _claim_table([1.0, 0.0, 0.0, 1.0] * 2, [0.0, 0.0, 0.0, 1.0] * 2, {"random_policy": [0.0] * 8})
    report["claims"] = [claim_from_outcomes(table, "x", "Table 6.1", "LTM-S beats BC", "success rate", split="test",
                                            interval_over="starts", thesis_figure="53.6 vs 16.2")]
    (tmp_path / "reports" / "eval_metaworld.json").write_text(json.dumps(report))
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    assert runner.invoke(app, ["claims", "--check"]).exit_code == 1  # a new claim: the section is stale
    assert runner.invoke(app, ["claims"]).exit_code == 0
    assert runner.invoke(app, ["claims", "--check"]).exit_code == 0
    readme = (tmp_path / "README.md").read_text()
    section = readme[readme.index(BEGIN):readme.index(END)]
    assert "| x |" in section and "53.6 vs 16.2" in section and "| 0.25 |" in section
    (tmp_path / "README.md").write_text(readme.replace("| 0.25 |", "| 0.5 |"))  # a figure typed by hand
    result = runner.invoke(app, ["claims", "--check"])
    assert result.exit_code == 1 and "README.md" in result.output
    assert (tmp_path / "results" / "quality" / "claims.md").is_file()


def test_no_probe_under_bench_reads_a_test_split() -> None:
    """Val selects, test reports (docs/design.md §7): the probes in bench/ are where settings get picked by looking
    at results, so none of them names the test split (a string literal "test" passed to a loader)."""
    import ast

    found = []
    for path in sorted((ROOT / "bench").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value == "test":
                found.append(f"{path.name}:{node.lineno}")
    assert not found, f"bench/ reads the test split at {found}; read the val split (docs/design.md §7)"
