"""The documentation stands alone, matches the code, and its API reference builds cleanly.

* The API reference (``docs/api``, Sphinx + napoleon) builds with warnings as
  errors and documents every public name and every module.
* The README's Python snippets run as they stand; its tables of log columns and
  metrics name exactly the columns (with their units) and fields the code writes.
* No file in the repository points to a document outside it, and the relative
  links of the Markdown docs lead to files that exist.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import gaavoid_cosim

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
API_SOURCES = ROOT / "docs" / "api"


def _fenced(text: str, lang: str) -> list[str]:
    """The bodies of the ``lang`` fenced blocks of a Markdown text, in order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def _table(text: str, heading: str) -> list[list[str]]:
    """The body rows (cells stripped) of the first Markdown table after ``heading``."""
    rows: list[list[str]] = []
    for line in text[text.index(heading) :].splitlines():
        if line.startswith("|"):
            rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
        elif rows:
            break
    return rows[2:]  # the header and separator rows dropped


# ----------------------------------------------------------------------------- API reference


@pytest.fixture(scope="module")
def built_api(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The API reference built into a temp folder, warnings as errors (as in CI)."""
    pytest.importorskip("sphinx", reason="the docs/test extra installs Sphinx")
    out = tmp_path_factory.mktemp("api-html")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    cmd += ["-d", str(out / ".doctrees"), str(API_SOURCES), str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stdout}\n{proc.stderr}"
    return out


@pytest.mark.slow
def test_api_reference_lists_the_public_api(built_api: Path) -> None:
    index = (built_api / "index.html").read_text()
    for name in ("CoSimulation", "register_planner", "RunConfig", "sweep", "Planner"):
        assert f">{name}<" in index, name
    for name in gaavoid_cosim.__all__:
        assert f">{name}<" in index, f"gaavoid_cosim.{name} is missing from the API index"
    # The public names link to the pages that document them.
    assert 'href="experiments.html#gaavoid_cosim.experiments.cosim.CoSimulation"' in index
    assert 'href="controllers.html#gaavoid_cosim.controllers.registry.register_planner"' in index


@pytest.mark.slow
def test_api_reference_documents_every_module(built_api: Path) -> None:
    pages = "".join(p.read_text() for p in built_api.glob("*.html"))
    modules = [
        m.name
        for m in pkgutil.walk_packages(gaavoid_cosim.__path__, "gaavoid_cosim.")
        if not m.name.rsplit(".", 1)[-1].startswith("_")
    ]
    assert len(modules) > 30
    missing = [m for m in modules if f'id="module-{m}"' not in pages]
    assert not missing, missing


def _conf():
    spec = importlib.util.spec_from_file_location("gaavoid_api_conf", API_SOURCES / "conf.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_references_resolve_to_the_defining_module() -> None:
    pytest.importorskip("sphinx", reason="the docs/test extra installs Sphinx")
    conf = _conf()
    for dotted, canonical in [
        ("gaavoid_cosim.run", "gaavoid_cosim.experiments.runner.run"),
        ("gaavoid_cosim.world.World", "gaavoid_cosim.world.runtime.World"),
        ("gaavoid_cosim.RobotState.x", "gaavoid_cosim.core.signals.RobotState.x"),
    ]:
        obj = conf._lookup(dotted)
        assert obj is not conf._MISSING, dotted
        assert conf._canonical(dotted, obj) == canonical
    # A path that names nothing (a module moved away) is caught: the build warns on it.
    assert conf._lookup("gaavoid_cosim.master.run") is conf._MISSING
    assert conf._lookup("gaavoid_cosim.RunConfig.no_such_field") is conf._MISSING


# ----------------------------------------------------------------------------- README


def test_readme_keeps_the_two_fresh_machine_commands_first() -> None:
    blocks = _fenced(README.read_text(), "bash")
    install_run, install_test = blocks[0].strip(), blocks[1].strip()
    assert README.read_text().index("```bash") < README.read_text().index("```python")
    assert install_run.endswith("gaavoid run --animate --out runs/paper")
    assert install_test.endswith("pytest")
    assert install_test in (ROOT / ".ci" / "run").read_text().splitlines()


def test_readme_log_columns_match_the_log() -> None:
    from gaavoid_cosim.core.runlog import COLUMNS

    documented: dict[str, str] = {}
    for cells in _table(README.read_text(), "**Log columns**"):
        names = re.findall(r"`(\w+(?:\{j\}_\w)?)`", cells[0])
        units = [u.strip() for u in cells[1].split(",")]
        units = units if len(units) == len(names) else units * len(names)
        documented.update(zip(names, units, strict=True))
    obstacles = {k: documented.pop(k) for k in ("obs{j}_x", "obs{j}_y")}
    assert documented == COLUMNS
    assert set(obstacles.values()) == {"m"}


def test_readme_metrics_fields_match_the_metrics_file() -> None:
    from gaavoid_cosim.experiments.metrics import RunMetrics

    documented = []
    for cells in _table(README.read_text(), "**Metrics**"):
        documented += re.findall(r"`(\w+)`", cells[0])
    fields = [f.name for f in dataclasses.fields(RunMetrics)]
    assert documented == [*fields, "config", "plant", "plant_model", "error", "interrupted"]


def test_readme_picture_is_a_small_png() -> None:
    links = re.findall(r"!\[[^\]]+\]\(([^)]+)\)", README.read_text())
    assert links == ["docs/images/run.png"]
    picture = ROOT / links[0]
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert picture.stat().st_size <= 150_000


def _readme_scripts() -> list[str]:
    """The README's Python snippets as scripts; a block without imports continues the last."""
    scripts: list[str] = []
    for block in _fenced(README.read_text(), "python"):
        if block.startswith("import ") or not scripts:
            scripts.append(block)
        else:
            scripts[-1] += "\n" + block
    return scripts


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(_readme_scripts())))
def test_readme_snippet_runs(index: int, tmp_path: Path) -> None:
    script = _readme_scripts()[index]
    if "gymnasium" in script:
        pytest.importorskip("gymnasium", reason="the gym/test extra installs Gymnasium")
    path = tmp_path / f"snippet_{index}.py"
    path.write_text(script)
    proc = subprocess.run(
        [sys.executable, str(path)], capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert proc.returncode == 0, f"README snippet {index} failed:\n{script}\n{proc.stderr}"
    if "print(" in script:
        assert proc.stdout.strip(), f"README snippet {index} printed nothing"
    if 'result.save("runs/seed1")' in script:
        written = sorted(p.name for p in (tmp_path / "runs" / "seed1").iterdir())
        assert written == [
            "log_adaptive_pid.csv",
            "metrics_adaptive_pid.json",
            "speed_tracking.png",
            "trajectory_adaptive_pid.png",
        ]
        header = (tmp_path / "runs" / "seed1" / "log_adaptive_pid.csv").open().readline()
        assert header.startswith("t [s],x [m],y [m],psi [rad],v [m/s]")


def test_readme_sweep_snippet_is_guarded() -> None:
    sweeps = [s for s in _readme_scripts() if "gc.sweep(" in s]
    assert sweeps
    for script in sweeps:
        guard = script.index('if __name__ == "__main__":')
        assert guard < script.index("gc.sweep(")


# ----------------------------------------------------------------------------- standing alone


def _tracked_files() -> list[Path]:
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the tracked files are unknown")
    out = subprocess.run(
        [git, "ls-files", "-z"], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout
    return [ROOT / name for name in out.split("\0") if name and (ROOT / name).is_file()]


def test_no_file_refers_to_a_document_outside_the_repository() -> None:
    # Assembled from parts so that this file does not match itself.
    outside = re.compile("|".join(["DES" + "IGN", r"\.\./sha" + "red", "/work/sha" + "red"]))
    hits = []
    for path in _tracked_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # binary (the README's picture)
        for number, line in enumerate(text.splitlines(), 1):
            if outside.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_markdown_links_lead_to_files_that_exist() -> None:
    docs = [README, ROOT / "examples" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    docs += sorted((ROOT / "fmu").glob("*.md"))
    broken = []
    for doc in docs:
        if not doc.exists():
            continue
        for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text()):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            if not (doc.parent / target.split("#", 1)[0]).exists():
                broken.append(f"{doc.relative_to(ROOT)}: {target}")
    assert not broken, broken


def test_license_matches_pyproject() -> None:
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "MIT"}
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 the gaavoid-cosim authors" in text


# ----------------------------------------------------------------------------- commands


@pytest.fixture(scope="module")
def full_parser():
    from gaavoid_cosim.cli.main import build_parser

    return build_parser(full=True)


def test_readme_commands_table_is_the_parsers(full_parser) -> None:
    from gaavoid_cosim.cli import doc

    text = README.read_text()
    wanted = doc.with_table(text, doc.render_table(full_parser))
    assert text == wanted, "README.md's table is stale: run python -m gaavoid_cosim.cli.doc"
    reference = ROOT / doc.REFERENCE
    assert reference.read_text() == doc.render_reference(full_parser), (
        "docs/cli.md is stale: run python -m gaavoid_cosim.cli.doc"
    )


def test_commands_table_names_every_command_and_option(full_parser) -> None:
    from gaavoid_cosim.cli import doc
    from gaavoid_cosim.experiments.sweep import list_sweeps

    table = doc.render_table(full_parser)
    rows = {r[0].strip("`"): r for r in _table("## x\n" + table, "## x")}
    heads = {
        c.prog: " ".join([c.prog, *(a.metavar or a.dest.upper() for a in c.positionals())])
        for c in doc.commands(full_parser)
    }
    heads["gaavoid sweep"] = "gaavoid sweep [SWEEP]"  # nargs="?"
    assert sorted(rows) == sorted(heads.values()) and len(rows) == 15
    assert {"gaavoid report fidelity", "gaavoid run", "gaavoid bench safety"} <= set(rows)
    for command in doc.commands(full_parser):
        row = rows[heads[command.prog]]
        for action in command.options():
            assert f"`{action.option_strings[0]}`" in row[2], (command.prog, action.option_strings)
    for name in list_sweeps():  # the calibrated sweeps too
        assert name in rows["gaavoid sweep [SWEEP]"][1]
    assert any(n.endswith("-calibrated") for n in list_sweeps())
    for flag in ("--reading", "--overwrite", "--isolate"):
        assert flag in rows["gaavoid run"][2]


def test_generator_check_fails_on_a_stale_readme(tmp_path: Path, capsys) -> None:
    from gaavoid_cosim.cli import doc

    (tmp_path / "docs").mkdir()
    stale = README.read_text().replace("| `gaavoid run` |", "| `gaavoid walk` |")
    (tmp_path / "README.md").write_text(stale)
    assert doc.main(["--check", "--root", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "README.md differs from the parsers" in err and "cli.md differs" in err
    assert doc.main(["--root", str(tmp_path)]) == 0  # rewrites both
    assert (tmp_path / "README.md").read_text() == README.read_text()
    assert doc.main(["--check", "--root", str(tmp_path)]) == 0
    (tmp_path / "README.md").write_text("# no markers\n")
    assert doc.main(["--check", "--root", str(tmp_path)]) == 1
    assert "no generated commands block" in capsys.readouterr().err


def test_readme_lists_every_doc() -> None:
    text = README.read_text()
    listed = text[text.index("## Documentation") :]
    missing = [
        p.name for p in sorted((ROOT / "docs").glob("*.md")) if f"docs/{p.name}" not in listed
    ]
    assert not missing, f"README.md's Documentation list lacks {missing}"
