"""DVC invalidation: each stage's code deps in dvc.yaml are exactly the code it can import, and bytecode or an
unrelated edit never makes a stage look changed."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pipeline"


def _module_file(name: str) -> Path | None:
    """pipeline.a.b -> pipeline/a/b.py or pipeline/a/b/__init__.py (None when it is not a module)."""
    base = ROOT.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _with_parents(name: str) -> list[str]:
    """pipeline.a.b -> [pipeline, pipeline.a, pipeline.a.b]: importing a module runs its packages' __init__."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def _imports(path: Path) -> set[str]:
    """Every pipeline module that `path` imports, at top level or inside functions."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "pipeline"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "pipeline":
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names if _module_file(f"{node.module}.{a.name}")}
    return found


def import_closure(stage: str) -> set[Path]:
    """Files `python -m pipeline STAGE` can run: pipeline/__main__.py (whose fallback to the full app is not
    taken for a stage name, so its imports are not followed) plus the closure of pipeline/commands/STAGE.py."""
    files = {PACKAGE / "__main__.py"}
    todo = _with_parents(f"pipeline.commands.{stage}")
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen or (path := _module_file(name)) is None:
            continue
        seen.add(name)
        files.add(path)
        for imported in _imports(path):
            todo += _with_parents(imported)
    return files


def _stages() -> dict[str, dict]:
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


@pytest.mark.parametrize("stage", list(_stages()))
def test_code_deps_are_exactly_the_code_the_stage_imports(stage: str) -> None:
    deps = [d for d in _stages()[stage]["deps"] if d.startswith("pipeline")]
    needed = import_closure(stage)
    covered: set[Path] = set()
    for dep in deps:
        path = ROOT / dep
        assert path.exists(), f"dvc.yaml: stage {stage} lists {dep}, which does not exist"
        files = set(path.rglob("*.py")) if path.is_dir() else {path}
        unused = sorted(str(f.relative_to(ROOT)) for f in files - needed)
        assert not unused, f"dvc.yaml: stage {stage} depends on {dep}, but never imports {unused}"
        covered |= files
    missing = sorted(str(f.relative_to(ROOT)) for f in needed - covered)
    assert not missing, f"dvc.yaml: stage {stage} imports {missing}, which are not among its deps"


def test_import_closure_follows_function_level_imports() -> None:
    closure = {str(p.relative_to(ROOT)) for p in import_closure("flow")}
    # commands/flow.py imports both of these inside its function body only
    assert {"pipeline/flow/stage.py", "pipeline/flow/video.py", "pipeline/train/loop.py"} <= closure
    assert "pipeline/cli.py" not in closure and "pipeline/data/world.py" not in closure


def test_dvcignore_covers_bytecode() -> None:
    lines = (ROOT / ".dvcignore").read_text().splitlines()
    assert "__pycache__/" in lines and "*.pyc" in lines
