"""The layering of DESIGN.md, checked on the source: `gomp` imports only the library's public
modules; the library imports neither the pipeline, the CLI, the object sources nor `gomp`; the
sources never the pipeline or the CLI; the pipeline never the CLI or `gomp`."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PUBLIC = {"gomp_data", "gomp_data.errors", "gomp_data.files", "gomp_data.geometry", "gomp_data.gripper",
          "gomp_data.plots", "gomp_data.poses", "gomp_data.render", "gomp_data.sampler", "gomp_data.seeds", "gomp_data.shards",
          "gomp_data.shards.stream", "gomp_data.sim", "gomp_data.splits", "gomp_data.success"}
"""What `gomp` may import of gomp_data: the graspable sets and their readers, the simulations,
the hand's geometry (the arm ends in it), the conventions (poses, success, seeds, splits),
file helpers (hashes, atomic writes, the cache folder), errors, loss plots and pictures, the
grasp sampler's inference (`gomp_data.sampler`: the stop's grasp refined). Never
a stage's internals (assets, grasps, references, the shards' writer) or the pipeline."""


def _within(name: str, *packages: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


RULES = {
    "gomp": lambda name: not _within(name, "gomp_data") or name in PUBLIC,
    "gomp_data": lambda name: not _within(name, "gomp_data.pipelines", "gomp_data.cli", "gomp_data.datasets", "gomp"),
    "datasets": lambda name: not _within(name, "gomp_data.pipelines", "gomp_data.cli", "gomp"),
    "pipelines": lambda name: not _within(name, "gomp_data.cli", "gomp"),
}
"""Per source folder: whether it may import a module."""


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # a name inside a module, not a submodule
        return False


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, module) for every absolute import in a file, at any depth (imports inside functions
    too); `from a import b` gives a, and a.b as well when b is a module."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if _is_module(f"{node.module}.{a.name}")]
    return sorted(found)


def violations(folder: Path, allowed) -> list[str]:
    """Every import in the .py files under `folder` that `allowed(module)` refuses, as 'file:line imports module'."""
    bad = []
    for path in sorted(folder.rglob("*.py")):
        for line, name in imported_modules(path):
            if not allowed(name):
                bad.append(f"{path.relative_to(folder.parent)}:{line} imports {name}")
    return bad


def test_the_tree_keeps_its_layers():
    for folder, allowed in RULES.items():
        assert violations(ROOT / folder, allowed) == [], folder


def test_the_check_fails_on_a_gomp_module_that_imports_a_stage_internal(tmp_path):
    package = tmp_path / "gomp"
    package.mkdir()
    (package / "fine.py").write_text("from gomp_data.sim import SimObject\nfrom gomp_data import shards\nimport numpy\n")
    (package / "bad.py").write_text("import torch\nfrom gomp_data.references.build import run_checks\n\n\n"
                                    "def later():\n    from gomp_data.pipelines import stage\n    from gomp_data import grasps\n")
    assert violations(package, RULES["gomp"]) == ["gomp/bad.py:2 imports gomp_data.references.build",
                                                  "gomp/bad.py:6 imports gomp_data.pipelines",
                                                  "gomp/bad.py:6 imports gomp_data.pipelines.stage",
                                                  "gomp/bad.py:7 imports gomp_data.grasps"]
