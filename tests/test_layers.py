"""The package's import structure, enforced by import-linter and grimp.

The contracts in ``pyproject.toml`` (``[tool.importlinter]``) are the one
statement of the layers, bottom to top (a module may import its own layer's
package and any layer below; the packages of one layer never import each
other)::

    core < world < fmi | controllers < experiments < analysis | gym < studies
        < reports | bench < cli

and of the rules beside them: no import cycle between the modules or packages
of any one package, only ``fmi`` imports fmpy, ``core``, ``world`` and
``controllers`` reach neither the FMI nor CasADi, and ``plant_models`` knows
nothing of the co-simulation.  :func:`test_import_contracts_are_kept` runs
``lint-imports`` on them.  Function-level (lazy) imports and imports under
``if TYPE_CHECKING:`` count like any other: a type a lower layer needs from a
higher one is named through a protocol in the lower layer
(:class:`gaavoid_cosim.core.protocols.FrameController` is generic in the world
it reads).

``acyclic_siblings`` sees cycles between the children of a package; a cycle
that runs through a package's own ``__init__`` (a module importing the package
that imports it back) is not one of them, so :func:`test_no_module_is_on_an_import_cycle`
looks for every cycle over single modules with grimp, the graph import-linter
builds.  The tests at the end check what importing actually loads.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import gaavoid_cosim

PACKAGE = Path(gaavoid_cosim.__file__).parent
ROOT = PACKAGE.parent

#: Cycles left to other work, as sets of modules; each is also an ignored import of the
#: "acyclic" contract in pyproject.toml.  None is left: every cycle fails.
KNOWN_CYCLES: list[set[str]] = []


def _lint_imports() -> str:
    found = Path(sys.executable).with_name("lint-imports")
    path = str(found) if found.is_file() else shutil.which("lint-imports")
    if path is None:
        pytest.fail("lint-imports is missing: pip install -e '.[test]' installs import-linter")
    return path


def _run_lint(cwd: Path, *extra: str, env: dict[str, str] | None = None) -> tuple[int, str]:
    proc = subprocess.run(
        [_lint_imports(), "--no-cache", "--no-logo", *extra],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,  # guards a hung run only; the check takes about a second
        env=env,
    )
    return proc.returncode, proc.stdout + proc.stderr


def _cycles(*packages: str) -> list[set[str]]:
    """Every strongly connected set of two or more modules in the import graph (Tarjan)."""
    import grimp

    graph = grimp.build_graph(*packages, include_external_packages=False, cache_dir=None)
    modules = sorted(graph.modules)
    edges = {m: sorted(graph.find_modules_directly_imported_by(m) & graph.modules) for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(start: str) -> None:
        # Iterative, so that a deep import chain cannot exhaust the recursion limit.
        work = [(start, iter(edges[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(component)

    for module in modules:
        if module not in index:
            visit(module)
    return found


def test_import_contracts_are_kept() -> None:
    code, out = _run_lint(ROOT)
    assert code == 0, f"an import contract of pyproject.toml is broken:\n{out}"
    assert "0 broken" in out, out


def test_the_contracts_count_lazy_and_type_checking_imports() -> None:
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert not options.get("exclude_type_checking_imports", False)
    kinds = {c["type"] for c in options["contracts"]}
    assert {"layers", "independence", "acyclic_siblings", "forbidden"} <= kinds
    layers = next(c for c in options["contracts"] if c["type"] == "layers")
    assert layers["exhaustive"], "every subpackage must have a layer"


def test_no_module_is_on_an_import_cycle() -> None:
    cycles = [c for c in _cycles("gaavoid_cosim", "plant_models") if c not in KNOWN_CYCLES]
    assert not cycles, f"modules that import each other, directly or around: {cycles}"


def test_the_checks_see_a_lazy_and_a_type_checking_cycle(tmp_path: Path) -> None:
    # A package whose two modules import each other only inside a function and under
    # TYPE_CHECKING: both checks must call it a cycle.
    pkg = tmp_path / "cyclic_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from cyclic_pkg import b\n\n    return b\n")
    (pkg / "b.py").write_text(
        "from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from cyclic_pkg.a import f\n"
    )
    (tmp_path / "pyproject.toml").write_text(
        textwrap.dedent(
            """\
            [tool.importlinter]
            root_packages = ["cyclic_pkg"]

            [[tool.importlinter.contracts]]
            name = "acyclic"
            type = "acyclic_siblings"
            ancestors = ["cyclic_pkg"]
            """
        )
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    code, out = _run_lint(tmp_path, env=env)
    assert code != 0 and "No cycles are allowed in cyclic_pkg" in out, out
    sys.path.insert(0, str(tmp_path))
    try:
        assert _cycles("cyclic_pkg") == [{"cyclic_pkg.a", "cyclic_pkg.b"}]
    finally:
        sys.path.remove(str(tmp_path))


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
