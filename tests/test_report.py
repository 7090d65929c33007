"""keep_results: a tier's reports copied into git with the commit, and a dirty flag that ignores DVC's own edits."""

import json
import subprocess
from pathlib import Path

import pytest

from pipeline.errors import LangvideoError
from pipeline.report import markdown_table
from pipeline.tiers import keep_results


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True).stdout


@pytest.fixture
def repo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    _git(tmp_path, "init", "-q")
    for name in ("params.yaml", "dvc.lock", "code.py"):
        (tmp_path / name).write_text("a: 1\n")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    reports = tmp_path / "reports"
    (reports / "plots" / "flow").mkdir(parents=True)
    (reports / "flow.json").write_text('{"epe": 0.1}')
    (reports / "flow.md").write_text("# Flow\n")
    (reports / "plots" / "flow" / "a.png").write_bytes(b"png")
    (reports / "timings").mkdir()
    (reports / "timings" / "flow.json").write_text('{"fps": 3}')
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_keep_results_copies_reports_and_plots_with_the_commit(repo: Path) -> None:
    # dvc exp run -S rewrites params.yaml, dvc.lock and the git-tracked reports: the tree still counts as clean
    _git(repo, "add", "reports")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "reports")
    (repo / "reports" / "flow.json").write_text('{"epe": 0.2}')
    (repo / "params.yaml").write_text("a: 2\n")
    (repo / "dvc.lock").write_text("changed\n")
    kept = keep_results("quality", repo / "reports", repo / "results" / "quality")
    dest = repo / "results" / "quality"
    assert sorted(p.name for p in kept) == ["flow.json", "flow.md"]
    assert (dest / "plots" / "flow" / "a.png").read_bytes() == b"png"
    assert (dest / "timings" / "flow.json").read_text() == '{"fps": 3}'
    prov = json.loads((dest / "provenance.json").read_text())["last_run"]
    assert prov["commit"] == _git(repo, "rev-parse", "HEAD").strip()
    assert prov["dirty"] is False and prov["command"] == "make quality"


def test_keep_results_marks_other_edits_dirty(repo: Path) -> None:
    (repo / "code.py").write_text("a: 3\n")
    keep_results("quality", repo / "reports", repo / "results" / "quality")
    assert json.loads((repo / "results" / "quality" / "provenance.json").read_text())["last_run"]["dirty"] is True


def test_keep_results_without_reports_fails_and_writes_nothing(repo: Path) -> None:
    with pytest.raises(LangvideoError, match="no reports"):
        keep_results("quality", repo / "empty", repo / "results" / "quality")
    assert not (repo / "results").exists()


def test_markdown_table_by_hand() -> None:  # floats to 4 significant digits, None as a dash
    assert markdown_table(["a", "b"], [[1, 0.12345], ["x", None]]) == (
        "| a | b |\n|---|---|\n| 1 | 0.1235 |\n| x | — |\n")


def test_keep_results_of_one_stage_group_says_which_tier_each_stage_ran_at(repo: Path) -> None:
    (repo / "dvc.yaml").write_text("stages:\n  flow: {cmd: x}\n  concepts: {cmd: x}\n  lss: {cmd: x}\n")
    dest = repo / "results" / "quality"
    keep_results("quality", repo / "reports", dest)  # a full run first: flow's reports
    (repo / "reports" / "lss.json").write_text('{"zero_shot": 0.5}')
    (repo / "reports" / "flow.json").write_text('{"epe": 9.9}')  # a fixture-tier flow report in the workspace
    keep_results("quality", repo / "reports", dest, stages=["concepts", "lss"])
    prov = json.loads((dest / "provenance.json").read_text())
    assert prov["stages"]["lss"]["stage_tiers"] == {"flow": "fixture", "concepts": "quality", "lss": "quality"}
    assert prov["last_run"]["command"] == 'make quality STAGES="concepts lss"'
    keep_results("quality", repo / "reports", dest, stages=["lss"], sets=["lss.seeds=1", "lss.rows=[lss]"])
    assert json.loads((dest / "provenance.json").read_text())["last_run"]["command"] == (
        "make quality STAGES=\"lss\" SET='lss.seeds=1 lss.rows=[lss]'")  # a stated subset, as it was typed
    keep_results("quality", repo / "reports", dest, stages=["concepts", "lss"])
    assert prov["stages"]["flow"]["command"] == "make quality" and prov["stages"]["lss"]["command"].endswith('lss"')
    # flow was not kept by the second run: its entry still says the full run made it, every stage at quality
    assert prov["stages"]["flow"]["stage_tiers"] == {"flow": "quality", "concepts": "quality", "lss": "quality"}
    assert json.loads((dest / "flow.json").read_text()) == {"epe": 0.1}  # the full run's flow report stays
    assert json.loads((dest / "lss.json").read_text()) == {"zero_shot": 0.5}


def test_keep_results_of_an_only_rerun_keeps_that_stage_and_records_the_tier_of_the_others(repo: Path) -> None:
    """`make quality STAGES="concepts lss" ONLY="lss"`: lss reran on the quality concepts already in the workspace."""
    (repo / "dvc.yaml").write_text("stages:\n  flow: {cmd: x}\n  concepts: {cmd: x}\n  lss: {cmd: x}\n")
    (repo / "reports" / "lss.json").write_text('{"zero_shot": 0.5}')
    (repo / "reports" / "concepts.json").write_text('{"n": 3}')
    dest = repo / "results" / "quality"
    keep_results("quality", repo / "reports", dest, stages=["concepts", "lss"], only=["lss"])
    prov = json.loads((dest / "provenance.json").read_text())
    assert set(prov["stages"]) == {"lss"} and not (dest / "concepts.json").exists()  # concepts was not rerun
    assert prov["last_run"]["command"] == 'make quality STAGES="concepts lss" ONLY="lss"'
    assert prov["last_run"]["stage_tiers"] == {"flow": "fixture", "concepts": "quality", "lss": "quality"}
    with pytest.raises(LangvideoError, match="ONLY"):
        keep_results("quality", repo / "reports", dest, stages=["concepts"], only=["lss"])


def test_keeping_a_stage_again_replaces_its_kept_files_whole_and_leaves_the_others(repo: Path) -> None:
    (repo / "dvc.yaml").write_text("stages:\n  flow: {cmd: x}\n  lss: {cmd: x}\n")
    (repo / "reports" / "lss.json").write_text("{}")
    (repo / "reports" / "plots" / "lss").mkdir()
    (repo / "reports" / "plots" / "lss" / "old_curve.png").write_bytes(b"png")
    dest = repo / "results" / "quality"
    keep_results("quality", repo / "reports", dest)
    (dest / "claims.md").write_text("# claims\n")  # not a stage's report: never removed
    (repo / "reports" / "plots" / "flow" / "a.png").unlink()
    (repo / "reports" / "plots" / "flow" / "b.png").write_bytes(b"png")  # the row that runs now
    (repo / "reports" / "plots" / "lss" / "old_curve.png").unlink()
    keep_results("quality", repo / "reports", dest, stages=["flow"])
    assert sorted(p.name for p in (dest / "plots" / "flow").iterdir()) == ["b.png"]  # no stale a.png
    assert (dest / "plots" / "lss" / "old_curve.png").is_file() and (dest / "lss.json").is_file()  # not kept now
    assert (dest / "claims.md").is_file()


def test_a_stage_group_keeps_the_reports_its_stages_declare_under_other_names(repo: Path) -> None:
    (repo / "dvc.yaml").write_text("stages:\n  eval_metaworld:\n    cmd: x\n    outs:\n      - reports/metaworld.md:\n"
                                   "          cache: false\n      - reports/plots/metaworld\n    metrics:\n"
                                   "      - reports/eval_metaworld.json\n  flow: {cmd: x}\n")
    (repo / "reports" / "metaworld.md").write_text("# table\n")
    (repo / "reports" / "eval_metaworld.json").write_text("{}")
    (repo / "reports" / "plots" / "metaworld").mkdir()
    (repo / "reports" / "plots" / "metaworld" / "v.mp4").write_bytes(b"mp4")
    dest = repo / "results" / "quality"
    keep_results("quality", repo / "reports", dest, stages=["eval_metaworld"])
    assert (dest / "metaworld.md").is_file() and (dest / "eval_metaworld.json").is_file()
    assert (dest / "plots" / "metaworld" / "v.mp4").is_file()
    assert not (dest / "flow.json").exists()  # another stage's report stays out
