"""One home for each shared piece (issue 46): no import circle in pipeline/, the shared video data in
pipeline/data/, and a stage module read by its command alone."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _is_module(name: str) -> bool:
    """pipeline.a.b names pipeline/a/b.py or pipeline/a/b/__init__.py."""
    base = ROOT.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imported_modules(path: Path) -> set[str]:
    """Every `pipeline…` module `path` imports, top level, in functions and under TYPE_CHECKING alike (with
    `module.name` for each name of a from-import, which may be a module)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "pipeline"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "pipeline":
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return found


def module_name(path: Path, root: Path) -> str:
    """pipeline/a/b.py -> pipeline.a.b; pipeline/a/__init__.py -> pipeline.a."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports (names that are not modules dropped)."""
    root = package.parent
    files = {module_name(p, root): p for p in package.rglob("*.py")}
    return {m: {i for i in imported_modules(p) if i in files and i != m} for m, p in files.items()}


def circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of the graph, or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        return list(exc.args[1])
    return None


def importers(of: str, folders: tuple[str, ...] = ("pipeline", "bench", "tools")) -> set[str]:
    """Files under `folders` that import module `of` or anything inside it."""
    return {str(p.relative_to(ROOT)) for f in folders for p in (ROOT / f).rglob("*.py")
            if any(m == of or m.startswith(f"{of}.") for m in imported_modules(p))}


def test_circle_finds_a_type_checking_loop(tmp_path: Path) -> None:
    pkg = tmp_path / "pipeline"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pipeline.b import B\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pipeline.a import A\n")
    (pkg / "c.py").write_text("def f():\n    from pipeline import a\n")
    found = circle(import_graph(pkg))
    assert found is not None and set(found) == {"pipeline.a", "pipeline.b"}
    (pkg / "b.py").write_text("B = 1\n")
    assert circle(import_graph(pkg)) is None


def test_pipeline_has_no_import_circle() -> None:
    assert circle(import_graph(ROOT / "pipeline")) is None


@pytest.mark.parametrize("module, allowed", [
    ("pipeline.boxes.stage", {"pipeline/commands/boxes.py"}),  # read_boxes and uniform_frames: pipeline/data/
    ("pipeline.itp.stage", {"pipeline/commands/itp.py"}),
    ("pipeline.mvu.stage", {"pipeline/commands/mvu.py"}),
    ("pipeline.locvlm.stage", {"pipeline/commands/locvlm.py"}),
])
def test_a_stage_module_is_imported_by_its_command_alone(module: str, allowed: set[str]) -> None:
    assert importers(module) == allowed


def test_other_methods_read_only_the_tower_and_params_of_itp() -> None:
    """lss, locvlm and mvu take their frames from pipeline/data/, so an edit to itp's own code reruns itp and the
    stages that read its tower, not every stage that reads videos."""
    for f in importers("pipeline.itp") - {"pipeline/commands/itp.py"}:
        if f.startswith("pipeline/itp/"):
            continue
        used = {m for m in imported_modules(ROOT / f) if m.startswith("pipeline.itp.") and _is_module(m)}
        assert used <= {"pipeline.itp.modeling_itp", "pipeline.itp.params"}, f"{f} imports {sorted(used)}"
