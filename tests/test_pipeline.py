"""End to end: `dvc repro` on CI-sized params in a temporary copy of the repository.

Checks the stage order, that an unchanged repro does nothing, that a forced rerun gives the same
hashes in dvc.lock (byte-identical outputs), and that `dvc exp run -S ...` runs a variant.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

CI_PARAMS = {
    "seed": 0,
    "world": {"num_videos": 6, "num_frames": 8, "size": 64, "max_objects": 2},
    "demos": {"tasks": ["button-press-topdown-v3", "handle-press-v3"], "cameras": ["corner"],
              "train_seeds": {"start": 0, "stop": 1}, "eval_seeds": {"start": 1000, "stop": 1001},
              "resolution": 64, "workers": 2},
    "flow": {"train": {"steps": 6, "batch_size": 2, "checkpoint_every": 3, "log_every": 2},
             "model": {"num_updates": 4}, "eval_pairs": 8, "demos": {"offset": 4}},
}
SKIP = {".venv", ".git", "data", "models", "reports", "results", "dvclive", ".pytest_cache", ".ruff_cache"}


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1"}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def _lock_hashes(repo: Path) -> dict[str, str]:
    """md5 of every data output in dvc.lock (reports are left out: they carry wall times)."""
    lock = yaml.safe_load((repo / "dvc.lock").read_text())
    return {f"{stage}:{out['path']}": out["md5"] for stage, body in lock["stages"].items()
            for out in body.get("outs", []) if out["path"].startswith("data/")}


@pytest.fixture(scope="module")
def repo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = Path(__file__).resolve().parents[1]
    dst = tmp_path_factory.mktemp("e2e") / "repo"
    shutil.copytree(src, dst, ignore=lambda d, names: [n for n in names if Path(d) == src and n in SKIP])
    for folder in ("data", "models", "reports"):
        (dst / folder).mkdir()
        (dst / folder / ".gitkeep").touch()
    (dst / "params.yaml").write_text(yaml.safe_dump(CI_PARAMS, sort_keys=False))
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"],
                ["git", "-c", "user.email=ci@example.org", "-c", "user.name=ci", "commit", "-qm", "ci"]):
        _run(cmd, dst)
    _run([sys.executable, "-m", "dvc", "repro"], dst)
    return dst


@pytest.mark.slow
def test_repro_builds_every_stage_in_order(repo: Path) -> None:
    for stage in ("world", "demos", "flow"):
        assert json.loads((repo / "reports" / f"{stage}.json").read_text())
        assert (repo / "reports" / f"{stage}.md").read_text().strip()
    status = _run([sys.executable, "-m", "dvc", "repro"], repo)
    assert "up to date" in status.stdout.lower() or "didn't change" in status.stdout.lower()


@pytest.mark.slow
def test_forced_rerun_is_byte_identical(repo: Path) -> None:
    before = _lock_hashes(repo)
    _run([sys.executable, "-m", "dvc", "repro", "-f", "-s", "world"], repo)
    _run([sys.executable, "-m", "dvc", "repro", "-f", "-s", "demos"], repo)
    after = _lock_hashes(repo)
    assert {k: v for k, v in after.items() if k.startswith(("world:", "demos:"))} == \
        {k: v for k, v in before.items() if k.startswith(("world:", "demos:"))}


@pytest.mark.slow
def test_experiment_variant_is_listed(repo: Path) -> None:
    _run(["git", "add", "-A"], repo)
    _run(["git", "-c", "user.email=ci@example.org", "-c", "user.name=ci", "commit", "-qm", "lock"], repo)
    _run([sys.executable, "-m", "dvc", "exp", "run", "world", "-n", "more-videos", "-S", "world.num_videos=7"], repo)
    shown = _run([sys.executable, "-m", "dvc", "exp", "show", "--json"], repo)
    assert "more-videos" in shown.stdout
