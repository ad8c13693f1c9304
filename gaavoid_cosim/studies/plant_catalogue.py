"""The catalogue of plants the plant comparison runs, and how they are built.

Six plants satisfy the plant interface contract:

===========  =======================================================  =====================
name         what                                                     FMU
===========  =======================================================  =====================
reference    the paper's robot: four-wheel steering, body fixed       CasADi, FMI 3.0 ME
bicycle      car-like kinematic bicycle, centre between the axles     CasADi, FMI 3.0 ME
tyre         four steered wheels on slipping tyres, rigid-body yaw    CasADi, FMI 3.0 ME
cs2_robot    the reference equations in Python, RK4 inside the FMU    pythonfmu, FMI 2.0 CS
cs3_rover    compass degrees, km/h, total torque, motor lag; mapped   pythonfmu3, FMI 3.0 CS
rate_car     car steered by a rate, foreign names, no units; mapped   pythonfmu3, FMI 3.0 CS
===========  =======================================================  =====================

:func:`prepare_plants` builds them into a work directory (the CasADi ones with
:func:`plant_models.export.build_fmu`, the Python ones with
:func:`build_foreign_fmu` from the sources in ``fmu/foreign/``; no binary is
committed).  Plants of one's own (:class:`UserPlant`: an FMU and its mapping)
join them as :class:`PlantEntry` through :func:`user_entries`.  Building
writes FMU files into the work directory and nothing else.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "FOREIGN",
    "FOREIGN_DIR",
    "PLANT_NAMES",
    "ForeignBuildError",
    "PlantEntry",
    "UserPlant",
    "build_foreign_fmu",
    "build_python_fmus",
    "prepare_plants",
    "user_entries",
]

#: Sources of the Python-built plants (in the repository, not an import package).
FOREIGN_DIR = Path(__file__).resolve().parents[2] / "fmu" / "foreign"


@dataclass(frozen=True)
class _Foreign:
    script: str
    tool: str  # "pythonfmu" (FMI 2.0 CS) or "pythonfmu3" (FMI 3.0 CS)
    mapping: str | None
    description: str


#: The Python-built plants: name -> source, exporter, mapping file.
FOREIGN: dict[str, _Foreign] = {
    "cs2_robot": _Foreign(
        "cs2_robot.py",
        "pythonfmu",
        None,
        "reference equations in Python, RK4 inside the FMU (pythonfmu, FMI 2.0 CS)",
    ),
    "cs3_rover": _Foreign(
        "cs3_rover.py",
        "pythonfmu3",
        "cs3_rover.map.toml",
        "compass degrees, km/h, one total torque, motor lag; through its mapping "
        "(pythonfmu3, FMI 3.0 CS)",
    ),
    "rate_car": _Foreign(
        "rate_car.py",
        "pythonfmu3",
        "rate_car.map.toml",
        "car-like (front steering, body yaws), steered by a steering rate, no units, no "
        "start pose, no course output; through its version 2 mapping (pythonfmu3, FMI 3.0 CS)",
    ),
    "heavy_awd": _Foreign(
        "heavy_awd.py",
        "pythonfmu3",
        "heavy_awd.map.toml",
        "300 kg, four-wheel steering, 5 N.m motors, steering servo with a 0.2 s lag; "
        "through its mapping (pythonfmu3, FMI 3.0 CS)",
    ),
}

_CASADI = {
    "reference": "paper's robot: four-wheel steering, body does not yaw (CasADi, FMI 3.0 ME)",
    "bicycle": "kinematic bicycle, front steering, body yaws, centre between the axles "
    "(CasADi, FMI 3.0 ME)",
    "tyre": "four steered wheels on slipping tyres, rigid-body dynamics (CasADi, FMI 3.0 ME)",
}

#: Every plant of the comparison, in table order.
PLANT_NAMES: tuple[str, ...] = (*_CASADI, *FOREIGN)


class ForeignBuildError(RuntimeError):
    """A Python plant could not be exported; the message names the script and the tool."""


# ------------------------------------------------------------------ building

_DRIVER = r"""
import json, sys
jobs = json.loads(sys.argv[1])
for job in jobs:
    if job["tool"] == "pythonfmu":
        from pythonfmu import FmuBuilder
        opts = {"canGetAndSetFMUstate": True} if job["state"] else {}
    else:
        from pythonfmu3 import FmuBuilder
        opts = {"canGetAndSetFMUState": True} if job["state"] else {}
    import os, pathlib, shutil, tempfile
    with tempfile.TemporaryDirectory() as tmp:
        built = pathlib.Path(FmuBuilder.build_FMU(job["script"], dest=tmp, **opts))
        shutil.move(str(built), job["dest"] + ".partial")
        os.replace(job["dest"] + ".partial", job["dest"])
    print(job["dest"], flush=True)
"""


def build_python_fmus(jobs: Sequence[dict[str, Any]], timeout: float = 300.0) -> list[Path]:
    """Export Python plant classes to FMUs, all in one child process.

    The exporters import the script to describe it; doing that in a child
    keeps the caller's modules and ``sys.path`` clean.

    Parameters
    ----------
    jobs : sequence of dict
        Each with ``script`` (path of a ``.py`` file holding one slave class),
        ``dest`` (the ``.fmu`` path to write), ``tool`` (``"pythonfmu"`` for
        FMI 2.0 CS, ``"pythonfmu3"`` for FMI 3.0 CS) and ``state`` (bool:
        declare FMU state get/set).  Two scripts must not share a file name:
        the name is the module name inside the interpreter that runs the FMU.
    timeout : float
        Seconds for the whole batch.

    Returns
    -------
    list of pathlib.Path
        The FMUs written.

    Raises
    ------
    ForeignBuildError
        A tool is missing or a script could not be exported.
    """
    import json

    payload = []
    stems: dict[str, str] = {}
    for job in jobs:
        script = Path(job["script"]).resolve()
        if job["tool"] not in ("pythonfmu", "pythonfmu3"):
            raise ForeignBuildError(f"{script}: unknown exporter {job['tool']!r}")
        if script.stem in stems and stems[script.stem] != str(script):
            raise ForeignBuildError(f"{script}: module name {script.stem!r} is used twice")
        stems[script.stem] = str(script)
        dest = Path(job["dest"]).resolve()
        dest.parent.mkdir(parents=True, exist_ok=True)
        payload.append(
            {"script": str(script), "dest": str(dest), "tool": job["tool"], "state": job["state"]}
        )
    if not payload:
        return []
    with tempfile.TemporaryDirectory(prefix="gaavoid-pyfmu-") as cwd:
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _DRIVER, json.dumps(payload)],
                capture_output=True,
                text=True,
                timeout=timeout,
                cwd=cwd,
                check=False,
            )
        except subprocess.TimeoutExpired:
            raise ForeignBuildError(
                f"exporting {len(payload)} Python FMUs took > {timeout} s"
            ) from None
    if proc.returncode != 0:
        done = set(proc.stdout.split())
        failed = next((j["script"] for j in payload if j["dest"] not in done), "?")
        last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
        raise ForeignBuildError(f"{failed}: export failed: {last}")
    return [Path(j["dest"]) for j in payload]


def build_foreign_fmu(name: str, out_dir: str | Path) -> Path:
    """Build one of the :data:`FOREIGN` plants into ``out_dir/<name>.fmu``.

    Its mapping file, if it has one, is copied beside it as the sidecar
    ``<name>.map.toml``, which the plant adapter picks up.

    Parameters
    ----------
    name : str
        A key of :data:`FOREIGN`.
    out_dir : path
        Destination directory.

    Returns
    -------
    pathlib.Path
    """
    return _build_foreign([name], Path(out_dir))[name]


def _up_to_date(target: Path, source: Path) -> bool:
    return target.is_file() and target.stat().st_mtime > source.stat().st_mtime


def _build_foreign(names: Sequence[str], out: Path, reuse: bool = False) -> dict[str, Path]:
    unknown = sorted(set(names) - set(FOREIGN))
    if unknown:
        raise ValueError(f"unknown foreign plants {unknown}; known: {sorted(FOREIGN)}")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        {
            "script": FOREIGN_DIR / FOREIGN[n].script,
            "dest": out / f"{n}.fmu",
            "tool": FOREIGN[n].tool,
            "state": True,
        }
        for n in names
        if not (reuse and _up_to_date(out / f"{n}.fmu", FOREIGN_DIR / FOREIGN[n].script))
    ]
    build_python_fmus(jobs)
    paths = {}
    for n in names:
        paths[n] = out / f"{n}.fmu"
        side = out / f"{n}.map.toml"
        mapping = FOREIGN[n].mapping
        if mapping:
            shutil.copyfile(FOREIGN_DIR / mapping, side)
        else:
            side.unlink(missing_ok=True)
    return paths


@dataclass(frozen=True)
class PlantEntry:
    """A plant ready to run.

    Attributes
    ----------
    name : str
        Catalogue name.
    path : pathlib.Path
        Its FMU.
    mapping : pathlib.Path or None
        Its mapping file (the sidecar beside the FMU), if any.
    description : str
        One line.
    """

    name: str
    path: Path
    mapping: Path | None
    description: str


def prepare_plants(
    work_dir: str | Path, names: Sequence[str] = PLANT_NAMES, *, reuse: bool = True
) -> list[PlantEntry]:
    """Build the named plants into ``work_dir``.

    Parameters
    ----------
    work_dir : path
        Where the FMUs go (created).
    names : sequence of str
        Names from :data:`PLANT_NAMES`.
    reuse : bool
        Keep an FMU already in ``work_dir`` that is newer than its sources
        (``plant_models`` for the CasADi plants, the script for the Python ones).

    Returns
    -------
    list of PlantEntry
        In the order of ``names``.
    """
    from plant_models.export import build_fmu

    unknown = [n for n in names if n not in PLANT_NAMES]
    if unknown:
        raise ValueError(f"unknown plants {unknown}; known: {list(PLANT_NAMES)}")
    out = Path(work_dir)
    foreign = _build_foreign([n for n in names if n in FOREIGN], out, reuse=reuse)
    entries = []
    for n in names:
        if n in FOREIGN:
            side = out / f"{n}.map.toml"
            entries.append(
                PlantEntry(n, foreign[n], side if side.is_file() else None, FOREIGN[n].description)
            )
        else:
            path = build_fmu(n, out_dir=out, force=not reuse)
            entries.append(PlantEntry(n, path, None, _CASADI[n]))
    return entries


@dataclass(frozen=True)
class UserPlant:
    """A plant of one's own, compared beside the packaged ones (``report plants --plant``).

    Parameters
    ----------
    path : pathlib.Path
        Its FMU file.
    mapping : pathlib.Path, optional
        Its mapping file (``fmu/README.md``); None: the sidecar
        ``<stem>.map.toml`` beside the FMU when there is one, else no mapping.

    Raises
    ------
    ValueError
        The FMU or the mapping file does not exist, or the mapping is not valid
        (the message names the file and what is wrong).
    """

    path: Path
    mapping: Path | None = None

    def __post_init__(self) -> None:
        from gaavoid_cosim.fmi.mapping import load_mapping, sidecar_path

        path = Path(self.path)
        if not path.is_file():
            raise ValueError(f"plant FMU {path} does not exist")
        mapping = Path(self.mapping) if self.mapping is not None else sidecar_path(path)
        if self.mapping is not None and not mapping.is_file():
            raise ValueError(f"mapping file {mapping} (for {path.name}) does not exist")
        if mapping.is_file():
            load_mapping(mapping)  # a MappingError (a ValueError) names the key
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "mapping", mapping if mapping.is_file() else None)

    def entry(self, name: str) -> PlantEntry:
        """This plant as a :class:`PlantEntry` named ``name``."""
        how = f"mapping {self.mapping}" if self.mapping is not None else "no mapping"
        return PlantEntry(name, self.path, self.mapping, f"your plant: {self.path}, {how}")


def user_entries(plants: Sequence[UserPlant], taken: Sequence[str] = ()) -> list[PlantEntry]:
    """Entries for the user's plants, named by their FMU's stem (``-2``, ``-3`` ... when taken)."""
    used, out = set(taken), []
    for plant in plants:
        name, k = plant.path.stem, 1
        while name in used:
            k += 1
            name = f"{plant.path.stem}-{k}"
        used.add(name)
        out.append(plant.entry(name))
    return out
