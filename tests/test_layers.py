"""The package's layers: imports point down only, and no import cycle at module level.

envs < common < agents < evaluation < training < experiments < cli (docs/architecture.md). Every
import counts, also one inside a function or under ``TYPE_CHECKING``: a lazy import is still a
dependency. The package root (``highway_crosswalk/__init__.py``) is the facade over all layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "highway_crosswalk"
ROOT = "highway_crosswalk"

#: The layers each layer may import ("root": the package's own __init__, its version).
ALLOWED = {
    "envs": set(),
    "common": {"envs"},
    "agents": {"envs"},
    "evaluation": {"envs", "common", "agents"},
    "training": {"envs", "common", "agents", "evaluation"},
    "experiments": {"envs", "common", "agents", "evaluation", "training"},
    "cli": {"envs", "common", "agents", "evaluation", "training", "experiments", "root"},
}
#: Longest module, in lines (one concern per module; split by concern beyond this).
MAX_LINES = 650


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def _layer(module: str) -> str:
    parts = module.split(".")
    return "root" if len(parts) == 1 else parts[1]


def _resolve(name: str) -> str:
    """The package module an imported name is: itself, or the nearest module above it."""
    while name not in MODULES and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def _imports(path: Path, module_level_only: bool = False) -> set[str]:
    """The package modules ``path`` imports (``from a import b`` counts ``a.b`` if a module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    found: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        found |= {_resolve(name) for name in names if name.split(".")[0] == ROOT}
    return found


def test_the_layout_has_only_known_layers():
    assert {_layer(module) for module in MODULES} == {"root", *ALLOWED}


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) != "root"))
def test_imports_point_down(module):
    layer = _layer(module)
    upward = sorted(
        imported
        for imported in _imports(MODULES[module])
        if _layer(imported) != layer and _layer(imported) not in ALLOWED[layer]
    )
    assert not upward, (
        f"{module} ({layer}) imports {upward}; {layer} may import {sorted(ALLOWED[layer])}"
    )


def test_no_import_cycle_at_module_level():
    graph = {
        module: _imports(path, module_level_only=True) - {module}
        for module, path in MODULES.items()
    }
    state: dict[str, str] = {}

    def visit(module: str, trail: list[str]) -> None:
        state[module] = "open"
        for imported in sorted(graph.get(module, ())):
            if state.get(imported) == "open":
                cycle = (
                    trail[trail.index(imported) :] + [imported]
                    if imported in trail
                    else [module, imported]
                )
                raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
            if imported not in state:
                visit(imported, [*trail, imported])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_the_checker_sees_an_upward_import(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from highway_crosswalk.experiments.sweep import run_sweep\n")
    assert _imports(probe) == {"highway_crosswalk.experiments.sweep"}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_stay_small(module):
    lines = len(MODULES[module].read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{module} has {lines} lines; split it by concern"


def test_the_architecture_page_names_every_module():
    """docs/architecture.md's table names each module of each layer (as `name` in its row)."""
    page = (PACKAGE.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = {
        line.split("|")[1].strip(" `/"): line
        for line in page.splitlines()
        if line.startswith("| `")
    }
    missing = []
    for module in MODULES:
        parts = module.split(".")
        if len(parts) < 3 or MODULES[module].name in ("__init__.py", "__main__.py"):
            continue  # the facade, and the packages themselves
        row = rows.get(parts[1], "")
        if f"`{parts[-1]}`" not in row:
            missing.append(module)
    assert not missing, f"docs/architecture.md does not list {missing}"
