"""The claims schema (pipeline/report/claims.py) against hand computations."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from pipeline.report.claims import interval95, make_claim, proportion_interval95, verdict


def test_interval95_by_hand() -> None:
    mean, ci = interval95([1.0, 2.0, 3.0])  # sd 1, t(0.975, 2) = 4.302653: half-width 4.302653 / sqrt(3)
    assert mean == 2.0 and ci == pytest.approx([2 - 2.484138, 2 + 2.484138], abs=1e-6)
    assert interval95([0.5]) == (0.5, None)


def test_proportion_interval_by_hand() -> None:
    # 0.6 against 0.4 on 100 items each: 1.96 · sqrt(0.24 / 100 + 0.24 / 100) = 0.135793
    assert proportion_interval95(0.6, 0.4, 100, 100) == pytest.approx([0.2 - 0.135793, 0.2 + 0.135793], abs=1e-6)


@pytest.mark.parametrize(("ci", "treatment", "trivial", "better", "expected"), [
    ([0.1, 0.3], 0.7, 0.5, "higher", "reproduces"),
    ([0.1, 0.3], 0.4, 0.5, "higher", "does_not_reproduce"),  # above the control, not above always-yes
    ([-0.1, 0.3], 0.7, 0.5, "higher", "does_not_reproduce"),
    ([-0.3, -0.1], 0.7, 0.5, "higher", "reversed"),
    ([0.1, 0.3], 0.2, 0.5, "lower", "reproduces"),  # an EPE below zero flow's
    ([0.1, 0.3], 0.6, 0.5, "lower", "does_not_reproduce"),
    (None, 0.9, 0.5, "higher", "does_not_reproduce"),
])
def test_verdict_needs_the_whole_interval_above_zero_and_the_trivial_predictor_beaten(ci, treatment, trivial, better,
                                                                                      expected) -> None:
    assert verdict(ci, treatment, trivial, better) == expected


def test_a_claim_over_seeds_and_one_over_items_with_lower_is_better() -> None:
    c = make_claim("x", "Table 1", "t beats c", "accuracy", 0.7, 0.5, n=100, trivial=("always-yes", 0.5),
                   diffs=[0.1, 0.2, 0.3])
    assert c["diff"] == pytest.approx(0.2) and c["interval_over"] == "seeds" and c["seeds"] == 3
    assert c["ci95"] == pytest.approx([0.2 - 0.248414, 0.2 + 0.248414], abs=1e-6) and c["verdict"] == \
        "does_not_reproduce"
    e = make_claim("epe", "§6.3", "forecast beats last motion", "EPE px", 0.2, 0.6, n=100,
                   trivial=("zero flow", 0.5), diffs=[-0.4, -0.35, -0.45], better="lower")
    assert e["diff"] == pytest.approx(0.4) and e["ci95"][0] > 0 and e["verdict"] == "reproduces"
    r = make_claim("s", "Table 6.1", "LTM-S beats BC", "success", 0.6, 0.4, n=100, trivial=("random", 0.03),
                   rate_counts=(100, 100))  # one seed: the interval over the episodes
    assert r["interval_over"] == "items (unpaired)" and r["ci95"] == pytest.approx([0.064207, 0.335793], abs=1e-6)
    assert set(c) == {"id", "thesis", "thesis_figure", "statement", "metric", "better", "treatment", "control",
                      "diff", "ci95", "interval_over", "n", "seeds", "trivial", "split", "verdict"}


ROOT = Path(__file__).resolve().parents[1]


def test_claims_check_passes_on_the_committed_files() -> None:
    from pipeline.claims import sync

    assert sync(ROOT, check=True) == []  # regenerate with `langvideo claims` after a run changes a report


def test_claims_check_fails_after_a_hand_edit_and_the_command_repairs_it(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from pipeline.claims import BEGIN, END
    from pipeline.cli import app

    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    shutil.copytree(ROOT / "results" / "quality", tmp_path / "results" / "quality",
                    ignore=shutil.ignore_patterns("plots", "train"))
    (tmp_path / "reports").mkdir()
    for path in (ROOT / "reports").glob("*.json"):
        shutil.copy(path, tmp_path / "reports" / path.name)
    report = json.loads((tmp_path / "reports" / "eval_metaworld.json").read_text())
    report["claims"] = [make_claim("ltm_s_vs_bc_scratch", "Table 6.1", "LTM-S beats BC", "success rate", 0.25, 0.125,
                                   n=8, trivial=("random policy", 0.0), diffs=[1, 0, 0, 0, 1, 0, 0, -1],
                                   over="episodes (paired by start)", thesis_figure="53.6 vs 16.2")]
    (tmp_path / "reports" / "eval_metaworld.json").write_text(json.dumps(report))
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    assert runner.invoke(app, ["claims", "--check"]).exit_code == 1  # a new claim: the section is stale
    assert runner.invoke(app, ["claims"]).exit_code == 0
    assert runner.invoke(app, ["claims", "--check"]).exit_code == 0
    readme = (tmp_path / "README.md").read_text()
    section = readme[readme.index(BEGIN):readme.index(END)]
    assert "| ltm_s_vs_bc_scratch |" in section and "53.6 vs 16.2" in section and "0.125" in section
    (tmp_path / "README.md").write_text(readme.replace("| 0.125 |", "| 0.5 |"))  # a figure typed by hand
    result = runner.invoke(app, ["claims", "--check"])
    assert result.exit_code == 1 and "README.md" in result.output
    assert (tmp_path / "results" / "quality" / "claims.md").is_file()


def test_no_probe_under_bench_reads_a_test_split() -> None:
    """Val selects, test reports (docs/design.md §7): the probes in bench/ are where settings get picked by looking
    at results, so none of them names the test split (a string literal "test" passed to a loader)."""
    import ast

    root = Path(__file__).resolve().parents[1]
    found = []
    for path in sorted((root / "bench").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value == "test":
                found.append(f"{path.name}:{node.lineno}")
    assert not found, f"bench/ reads the test split at {found}; read the val split (docs/design.md §7)"
