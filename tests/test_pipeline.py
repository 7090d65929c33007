"""End to end: `dvc repro` on CI-sized params in a temporary copy of the repository.

Checks the stage order, that an unchanged repro does nothing, that a forced rerun of every stage after the
two simulators gives the same hashes in dvc.lock (byte-identical outputs), that bytecode never makes a stage look
changed, that a code edit retrains instead of resuming the old checkpoint, and that `dvc exp run -S ...` runs a
variant.
The params are the fixture's own (params.yaml) with only the sizes shrunk, so the real augmentation path runs.
"""

import csv
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pipeline.config import merge

# overrides of params.yaml: sizes, and one worker where a stage spawns processes (test_demos / test_langtomo run
# two); every other setting (augmentation included) is the fixture's
CI_SIZES = {
    "world": {"num_videos": 6, "num_frames": 8, "size": 64, "max_objects": 2},
    "demos": {"tasks": ["button-press-topdown-v3", "handle-press-v3"], "cameras": ["corner"],
              "train_seeds": {"start": 0, "stop": 1}, "eval_seeds": {"start": 1000, "stop": 1001},
              "resolution": 64, "workers": 1, "pretrain": {"tasks": ["reach-v3"], "cameras": ["corner2"]}},
    "flow": {"train": {"steps": 6, "batch_size": 2, "checkpoint_every": 3, "log_every": 2},
             "model": {"num_updates": 4}, "eval_pairs": 8, "demos": {"offset": 4}},
    "concepts": {"variant_b": {"keep": 4}, "variant_c": {"videos": 2, "keep": 2}},
    "itp": {"tower": {"image_size": 32, "width": 32, "layers": 2, "heads": 2},
            "train": {"steps": 4, "batch_size": 8, "checkpoint_every": 2, "log_every": 2}},
    "lss": {"views": {"frames": 2, "size": 32}, "transductive_steps": 2, "eval": {"frames": 2, "probe_steps": 5},
            "train": {"steps": 2, "batch_size": 2, "checkpoint_every": 2, "log_every": 1}},
    "langtomo": {"system2": {"unet": {"resolution": 16, "block_out_channels": [16, 32]}, "ddim_steps": 2,
                             "eval_pairs": 4,
                             "pretrain": {"steps": 2, "batch_size": 4, "checkpoint_every": 2, "log_every": 1},
                             "finetune": {"steps": 2, "batch_size": 4, "checkpoint_every": 2, "log_every": 1}},
                 "system1": {"vit": {"width": 24, "layers": 1, "heads": 2},
                             "train": {"steps": 2, "batch_size": 4, "checkpoint_every": 2, "log_every": 1}},
                 "bc": {"vit": {"width": 24, "layers": 1, "heads": 2},
                        "train": {"steps": 2, "batch_size": 4, "checkpoint_every": 2, "log_every": 1}}},
    "eval_metaworld": {"seeds": 1, "max_steps": 12, "batch_episodes": 2, "workers": 1},
    "boxes": {"frames": 2},
    "mvu": {"tools": {"caption_frames": 2, "detect_frames": 3}, "max_positions": 2048, "max_new_tokens": 4,
            "metaworld": False,  # the CI demos hold 2 instructions; the QA needs 5 (tests/test_mvu.py runs it)
            "train": {"steps": 2, "batch_size": 2, "checkpoint_every": 2, "log_every": 1}},
    "locvlm": {"vocab_size": 300, "eval_frames": 1, "max_new_tokens": 8,
               "lm": {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
                      "num_key_value_heads": 2},
               "lm_pretrain": {"steps": 4, "batch_size": 4, "checkpoint_every": 2, "log_every": 1},
               "stage1": {"steps": 2, "batch_size": 4, "checkpoint_every": 2, "log_every": 1},
               "stage2": {"steps": 4, "batch_size": 4, "checkpoint_every": 2, "log_every": 1},
               "video": {"frames": 2, "train": {"steps": 2, "batch_size": 2, "checkpoint_every": 2, "log_every": 1}}},
}
FORCED = ("flow", "locvlm_world", "boxes", "concepts", "itp", "lss", "locvlm", "mvu", "langtomo",
          "eval_metaworld")  # world, demos:
# their byte identity is tested on their own (test_world.py, test_demos.py), so the forced rerun spares them
SKIP = {".venv", ".git", "data", "models", "reports", "results", "dvclive", ".pytest_cache", ".ruff_cache"}
ROOT = Path(__file__).resolve().parents[1]


def ci_params() -> dict:
    return merge(yaml.safe_load((ROOT / "params.yaml").read_text()), CI_SIZES)


def _run(args: list[str], cwd: Path, bytecode: bool = False) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1"}
    if bytecode:  # as on a machine without PYTHONDONTWRITEBYTECODE
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def _lock_hashes(repo: Path) -> dict[str, str]:
    """md5 of every output in dvc.lock: data, models, reports, figures and curves (timings are no outputs)."""
    lock = yaml.safe_load((repo / "dvc.lock").read_text())
    return {f"{stage}:{out['path']}": out["md5"] for stage, body in lock["stages"].items()
            for out in body.get("outs", [])}


def _git(repo: Path, *args: str) -> str:
    return _run(["git", "-c", "user.email=ci@example.org", "-c", "user.name=ci", *args], repo).stdout


@pytest.fixture(scope="module")
def repo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = Path(__file__).resolve().parents[1]
    dst = tmp_path_factory.mktemp("e2e") / "repo"
    shutil.copytree(src, dst, ignore=lambda d, names: [n for n in names if (Path(d) == src and n in SKIP)
                                                          or n == "__pycache__"])
    for folder in ("data", "models", "reports"):
        (dst / folder).mkdir()
        (dst / folder / ".gitkeep").touch()
    shutil.copytree(src / "data" / "fixtures", dst / "data" / "fixtures")  # committed inputs (hand-written answers)
    (dst / "params.yaml").write_text(yaml.safe_dump(ci_params(), sort_keys=False))
    _git(dst, "init", "-q")
    _git(dst, "add", "-A")
    _git(dst, "commit", "-qm", "ci")
    _run([sys.executable, "-m", "dvc", "repro"], dst)
    _git(dst, "add", "-A")  # dvc.lock with the reports, figures and curves it describes, as main carries them
    _git(dst, "commit", "-qm", "baseline")
    return dst


@pytest.mark.slow
def test_repro_builds_every_stage_in_order(repo: Path) -> None:
    for stage in ("world", "demos", "flow", "locvlm_world", "boxes", "concepts", "itp", "lss", "locvlm", "mvu",
                  "langtomo", "metaworld"):
        assert json.loads((repo / "reports" / f"{stage}.json").read_text())
        assert (repo / "reports" / f"{stage}.md").read_text().strip()
    status = _run([sys.executable, "-m", "dvc", "repro"], repo)
    assert "up to date" in status.stdout.lower() or "didn't change" in status.stdout.lower()


@pytest.mark.slow
def test_every_parquet_artifact_reads_with_pandas_and_every_claim_recomputes_from_its_outcomes(repo: Path) -> None:
    import pandas as pd

    tables = sorted(p for folder in ("data", "models", "reports") for p in (repo / folder).rglob("*.parquet"))
    assert len(tables) > 5 and all(len(pd.read_parquet(p).columns) for p in tables)
    stages = {p.stem for p in (repo / "reports" / "outcomes").glob("*.parquet")}
    assert stages == {"lss", "locvlm", "mvu", "langtomo", "eval_metaworld"}
    audit = _run([sys.executable, "-m", "pipeline", "claims", "--audit"], repo)
    assert "all match" in audit.stdout


@pytest.mark.slow
def test_forced_rerun_is_byte_identical_and_leaves_git_clean_but_for_timings(repo: Path) -> None:
    stages = list(yaml.safe_load((repo / "dvc.yaml").read_text())["stages"])
    assert stages == ["world", "demos", *FORCED], stages  # a new stage joins FORCED
    before = _lock_hashes(repo)
    assert any(k.startswith("flow:reports/") for k in before) and any(k.startswith("flow:models/") for k in before)
    _run([sys.executable, "-m", "dvc", "repro", "-f", "-s", *FORCED], repo)
    assert _lock_hashes(repo) == before
    changed = [line[3:] for line in _git(repo, "status", "--porcelain").splitlines()]
    assert changed and all(path.startswith("reports/timings/") for path in changed), changed


def test_ci_params_keep_the_fixture_augmentation() -> None:
    flow = ci_params()["flow"]
    assert flow["max_shift"] > 0 and flow["paste_shift"] > 0 and flow["pan_fraction"] > 0


@pytest.mark.slow
def test_bytecode_does_not_change_any_stage(repo: Path) -> None:
    _run([sys.executable, "-c", "import pipeline, pipeline.flow.stage, pipeline.cli"], repo, bytecode=True)
    assert list((repo / "pipeline").rglob("*.pyc"))  # bytecode was written
    status = _run([sys.executable, "-m", "dvc", "status"], repo)
    assert "up to date" in status.stdout.lower(), status.stdout
    again = _run([sys.executable, "-m", "dvc", "repro"], repo, bytecode=True)
    assert "Running stage" not in again.stdout, again.stdout


def _epe_column(rows: list[dict[str, str]]) -> str:
    (column,) = [c for c in rows[0] if c.endswith("benchmarks.test.shapes.raft.epe")]
    return column


@pytest.mark.slow
def test_experiments_carry_their_metrics_and_plots(repo: Path, tmp_path: Path) -> None:
    """`dvc exp run -S` then `dvc exp show` / `dvc metrics diff` / `dvc plots diff` compare the revisions."""
    _git(repo, "checkout", "-q", "--", "reports/timings")  # the forced rerun above changed only the timings
    # a flow-stage param: flow reruns, its demo flows come out identical, so nothing downstream reruns (seconds)
    _run([sys.executable, "-m", "dvc", "exp", "run", "-n", "more-pairs", "-S", "flow.eval_pairs=6"], repo)
    shown = _run([sys.executable, "-m", "dvc", "exp", "show", "--csv"], repo).stdout
    rows = list(csv.DictReader(io.StringIO(shown)))
    epe = _epe_column(rows)
    baseline = [r for r in rows if r["typ"] == "baseline" and r["rev"] != "workspace"]  # the branch's commit
    experiment = [r for r in rows if r["Experiment"] == "more-pairs"]
    assert baseline and experiment, shown
    for row in (*baseline, *experiment):
        assert float(row[epe]) >= 0, (row["rev"], row[epe])  # a number, not "!" or empty
    diff = _run([sys.executable, "-m", "dvc", "metrics", "diff", "HEAD", "more-pairs"], repo).stdout
    assert "benchmarks.test.shapes.raft.epe" in diff and "pairs.test.shapes" in diff, diff
    out = tmp_path / "plots"
    plots = _run([sys.executable, "-m", "dvc", "plots", "diff", "HEAD", "more-pairs", "--json", "-o", str(out)],
                 repo).stdout
    data = json.loads(plots)["data"]
    curves = [k for k in data if "loss.tsv" in k]
    images = [k for k in data if k.endswith(".png")]
    assert curves and images, list(data)
    for key in (*curves, *images):  # both revisions rendered
        revisions = {r for item in data[key] for r in item.get("revisions", [item.get("revision")])}
        assert {"HEAD", "more-pairs"} <= revisions, (key, data[key])


@pytest.mark.slow
def test_a_code_edit_retrains_instead_of_resuming_the_old_checkpoint(repo: Path) -> None:
    """Runs last (it edits the copy): DVC reruns flow after a loss edit, and the model must change."""
    _run([sys.executable, "-m", "dvc", "repro"], repo)  # the experiment above left other params in the workspace
    before = (repo / "models" / "flow" / "model.safetensors").read_bytes()
    loss = repo / "pipeline" / "flow" / "loss.py"
    loss.write_text(loss.read_text().replace(".abs().sum(dim=2)", ".pow(2).sum(dim=2)"))  # L1 -> squared L2
    rerun = _run([sys.executable, "-m", "dvc", "repro", "flow"], repo)
    assert "flow train: 6 steps (6 in this run)" in rerun.stdout + rerun.stderr
    assert (repo / "models" / "flow" / "model.safetensors").read_bytes() != before
