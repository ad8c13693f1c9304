"""The package's layers, enforced: imports run one way, downwards.

Layers, bottom to top (a module may import its own layer's package and any
layer below; ``fmi`` and ``controllers`` never import each other):

    core < world < fmi, controllers < experiments < analysis, gym < reports, bench < cli

The Gymnasium environment (``gym``) is an application of the co-simulation,
beside the analysis; its benchmark (``bench.gym``) sits above it.

Imports under ``if TYPE_CHECKING:`` are annotations, not dependencies: they may
name a class of a higher layer (``core.protocols`` names ``World`` that way).
Function-level (lazy) imports count like any other.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import gaavoid_cosim

PACKAGE = Path(gaavoid_cosim.__file__).parent

LAYER = {
    "core": 0,
    "world": 1,
    "fmi": 2,
    "controllers": 2,
    "experiments": 3,
    "analysis": 4,
    "gym": 4,
    "reports": 5,
    "bench": 5,
    "cli": 6,
}


def _runtime_imports(tree: ast.AST) -> list[tuple[int, str]]:
    """``(line, module)`` of every gaavoid_cosim import outside ``if TYPE_CHECKING:``."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(child) for stmt in node.body for child in ast.walk(stmt))
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found += [(node.lineno, n) for n in names if n.startswith("gaavoid_cosim.")]
    return found


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.parent != PACKAGE or p.stem == "gym")


def test_every_subpackage_has_a_layer() -> None:
    folders = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert folders <= set(LAYER), folders - set(LAYER)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_point_down(path: Path) -> None:
    mine = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    upward = []
    for line, module in _runtime_imports(ast.parse(path.read_text())):
        other = module.split(".")[1]
        if other not in LAYER or other == mine:
            continue
        if LAYER[other] >= LAYER[mine]:
            upward.append(f"line {line}: {module}")
    assert not upward, f"{path.relative_to(PACKAGE)} imports a layer that is not below it: {upward}"


@pytest.mark.slow
def test_only_fmi_imports_fmpy() -> None:
    users = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = (
                [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else []
            )
            if any(n == "fmpy" or n.startswith("fmpy.") for n in names):
                users.append(path.relative_to(PACKAGE))
    assert users and all(p.parts[0] == "fmi" for p in users), users


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys, json; {statement}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    return set(json.loads(out))


def test_controllers_load_neither_fmpy_nor_casadi() -> None:
    loaded = _loaded_after("import gaavoid_cosim.controllers, gaavoid_cosim.controllers.stack")
    assert not {"fmpy", "casadi"} & loaded
    assert not any(m.startswith("gaavoid_cosim.fmi") for m in loaded)


def test_core_loads_neither_controllers_nor_fmpy() -> None:
    modules = ", ".join(f"gaavoid_cosim.core.{p.stem}" for p in (PACKAGE / "core").glob("*.py"))
    loaded = _loaded_after(f"import {modules}")
    assert "fmpy" not in loaded and "casadi" not in loaded
    assert not any(m.startswith("gaavoid_cosim.controllers") for m in loaded)
    assert not any(m.startswith("gaavoid_cosim.world") for m in loaded)


def test_the_package_itself_is_cheap_to_import() -> None:
    loaded = _loaded_after("import gaavoid_cosim")
    assert not {"fmpy", "casadi", "control", "distributed", "matplotlib"} & loaded


def test_plant_models_know_nothing_of_the_cosimulation() -> None:
    root = PACKAGE.parent / "plant_models"
    for path in root.glob("*.py"):
        text = path.read_text()
        assert "gaavoid_cosim" not in text, path
