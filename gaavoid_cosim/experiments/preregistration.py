"""A preregistration of the fidelity study: the file that fixes a calibration and its confirmation.

Before any run on its seed blocks, a TOML file (``analysis/preregistration/fidelity-v1.toml``
is the first) fixes

* the design: the named sweeps whose grids one reading is run on, and the Table 5 condition;
* the loss: its terms (``PREREG_TERMS`` of :mod:`gaavoid_cosim.experiments.fidelity`) and weights;
* the constraints: each Table 2 set's arrival share, plane exits, measurable terms;
* the search space: option values (``[space.options]``), the Eq. 10 forms searched from the
  runs' own rows (``[space.metric]``), and whether readings outside the speed loop's
  stability window are pruned;
* the calibration block (first seed, seeds per cell, budget, sampler seed, starts, the
  preset's name) and the confirmation block (first seed, seeds per cell, readings compared);
* the claims judged on the confirmation, each with the paper's number (checked against
  :mod:`gaavoid_cosim.core.paper_numbers`) and how its 95 % interval is made.

:func:`load_preregistration` reads and validates it: a bad file raises one
:class:`PreregistrationError` naming the file, the key and what to change.  The
file's sha256 (:attr:`Preregistration.sha256`) is printed by the report, so a
confirmation can be matched to the exact text fixed before it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gaavoid_cosim.core.paper_numbers import (
    ABSTRACT_ALPHA_GROWTH,
    ABSTRACT_PERIOD_CHANGE,
    TABLE2,
    TABLE3,
    TABLE5_PID_CHANGE,
)
from gaavoid_cosim.core.tomlfile import TomlFileError, read_toml
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.readings import (
    METRIC_OPTIONS,
    OPTIONS,
    Reading,
    ReadingError,
    load_reading,
)

__all__ = [
    "CLAIMS",
    "INTERVALS",
    "LOSS_TERM_NAMES",
    "Preregistration",
    "PreregistrationError",
    "block_configs",
    "load_preregistration",
    "paper_value",
]


class PreregistrationError(ValueError):
    """A preregistration file that cannot be used; the message names the file and the key."""


#: Loss terms a preregistration may weigh (defined in :mod:`gaavoid_cosim.experiments.fidelity`).
LOSS_TERM_NAMES = (
    "cell_control_error",
    "cell_travel_time",
    "cell_collisions",
    "period_change",
    "pid_change",
    "alpha_growth",
    "contacts_per_run",
    "travel_time_trend",
)

#: Interval methods a claim may name.
INTERVALS = ("t", "bca-pairs", "bca-seeds", "wilson")


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values)


def _travel_time_trend() -> float:
    first = _mean([TABLE3[(5, k)][1] for k in TABLE2])
    last = _mean([TABLE3[(50, k)][1] for k in TABLE2])
    return last / first - 1.0


#: Claims a preregistration may judge -> the paper's number (``"TABLE3"``: per cell or set,
#: from Table 3; ``"none"``: the paper gives none).
CLAIMS: dict[str, float | str] = {
    "table3_control_error": "TABLE3",
    "table3_travel_time": "TABLE3",
    "period_change": ABSTRACT_PERIOD_CHANGE,
    "pid_change": TABLE5_PID_CHANGE,
    "alpha_growth": ABSTRACT_ALPHA_GROWTH,
    "contacts_per_run": _mean([v[2] for v in TABLE3.values()]),
    "set_travel_time": "TABLE3",
    "travel_time_trend": _travel_time_trend(),
    "wall_contacts": "none",
    "left_plane": 0.0,
    "arrival_per_set": 1.0,
}

#: How close a file's number must be to the paper's (the file rounds to 4 digits).
_PAPER_TOLERANCE = 5e-4


def paper_value(claim: str) -> float | str:
    """The paper's number for ``claim`` (:data:`CLAIMS`)."""
    return CLAIMS[claim]


@dataclass(frozen=True)
class Preregistration:
    """A validated preregistration file (module doc); see :func:`load_preregistration`.

    Attributes
    ----------
    path : Path
        The file.
    sha256 : str
        Hex digest of the file's bytes.
    name, date : str
        From ``[preregistration]``.
    sweeps : tuple of str
        Named sweeps one reading runs (their grids, with the block's seeds).
    table5_period, table5_set : int
        The Table 5 condition (frames, Table 2 set).
    terms : tuple of str
        Loss terms, in order; ``weights`` their weights (> 0).
    arrival_per_set : float
        Least share of each set's Table 3 runs that reach the goal.
    left_plane : int
        Most runs whose centre leaves the plane (0).
    measurable : bool
        Whether an unmeasurable loss term makes a reading violate the constraints.
    options : tuple of (str, tuple of str)
        Searched run options and their values, as reading text.
    metric : tuple of (str, tuple of str)
        Searched Eq. 10 options and their values.
    in_window : bool
        Prune readings whose speed loop is unstable at their own wheel radius.
    calibration_first_seed, calibration_seeds : int
        Calibration block: seeds ``first .. first + seeds - 1`` per cell.
    trials : int
        Readings measured by the search (pruned ones not counted).
    max_asks : int
        Most readings the sampler is asked for (measured or pruned).
    sampler_seed : int
        Seed of the TPE sampler.
    start : tuple of str
        Readings measured first (presets or reading texts).
    preset : str
        Name the best reading is frozen under in ``readings.PRESETS``.
    confirmation_first_seed, confirmation_seeds : int
        Confirmation block.
    compare : tuple of str
        Readings shown beside the preset on the confirmation block.
    claims : tuple of (str, str)
        Claim name and interval method, in the file's order.
    """

    path: Path
    sha256: str
    name: str
    date: str
    sweeps: tuple[str, ...]
    table5_period: int
    table5_set: int
    terms: tuple[str, ...]
    weights: tuple[float, ...]
    arrival_per_set: float
    left_plane: int
    measurable: bool
    options: tuple[tuple[str, tuple[str, ...]], ...]
    metric: tuple[tuple[str, tuple[str, ...]], ...]
    in_window: bool
    calibration_first_seed: int
    calibration_seeds: int
    trials: int
    max_asks: int
    sampler_seed: int
    start: tuple[str, ...]
    preset: str
    confirmation_first_seed: int
    confirmation_seeds: int
    compare: tuple[str, ...]
    claims: tuple[tuple[str, str], ...]

    @property
    def calibration_block(self) -> range:
        """Seeds of the calibration block."""
        return range(
            self.calibration_first_seed, self.calibration_first_seed + self.calibration_seeds
        )

    @property
    def confirmation_block(self) -> range:
        """Seeds of the confirmation block."""
        return range(
            self.confirmation_first_seed, self.confirmation_first_seed + self.confirmation_seeds
        )

    @property
    def weight_of(self) -> dict[str, float]:
        """Loss term -> weight."""
        return dict(zip(self.terms, self.weights, strict=True))

    def metric_forms(self) -> list[dict[str, str]]:
        """Every combination of the searched Eq. 10 options, as option -> value."""
        combos: list[dict[str, str]] = [{}]
        for name, values in self.metric:
            combos = [{**c, name: v} for c in combos for v in values]
        return combos


def _fail(where: str, key: str, why: str) -> PreregistrationError:
    return PreregistrationError(f"preregistration {where}: {key}: {why}")


def _section(data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise _fail(where, f"[{key}]", "missing table (see docs/fidelity.md, The preregistration)")
    return value


def _int(table: Mapping[str, Any], key: str, where: str, section: str, low: int) -> int:
    value = table.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise _fail(where, f"{section}.{key}", f"must be an integer >= {low}, got {value!r}")
    return value


def _strings(table: Mapping[str, Any], key: str, where: str, section: str) -> tuple[str, ...]:
    value = table.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise _fail(where, f"{section}.{key}", f"must be a non-empty list of text, got {value!r}")
    return tuple(value)


def _values(
    table: Any, where: str, section: str, *, metric: bool
) -> tuple[tuple[str, tuple[str, ...]], ...]:
    if not isinstance(table, Mapping) or not table:
        raise _fail(where, f"[{section}]", "missing or empty table of option = [values]")
    out = []
    for name, values in table.items():
        if name not in OPTIONS:
            raise _fail(where, f"{section}.{name}", f"unknown option (known: {', '.join(OPTIONS)})")
        if (name in METRIC_OPTIONS) != metric:
            other = "[space.metric]" if name in METRIC_OPTIONS else "[space.options]"
            raise _fail(where, f"{section}.{name}", f"belongs under {other}")
        if not isinstance(values, list) or not values:
            raise _fail(where, f"{section}.{name}", f"must be a non-empty list, got {values!r}")
        option = OPTIONS[name]
        try:
            texts = tuple(option.text(option.parse(v)) for v in values)
        except ReadingError as exc:
            raise _fail(where, f"{section}.{name}", str(exc)) from None
        if len(set(texts)) != len(texts):
            raise _fail(where, f"{section}.{name}", f"repeats a value: {list(texts)}")
        out.append((name, texts))
    return tuple(out)


def _claims(data: Mapping[str, Any], where: str) -> tuple[tuple[str, str], ...]:
    table = _section(data, "claims", where)
    out = []
    for name, entry in table.items():
        key = f"claims.{name}"
        if name not in CLAIMS:
            raise _fail(where, key, f"unknown claim (known: {', '.join(CLAIMS)})")
        if not isinstance(entry, Mapping):
            raise _fail(where, key, "must be a table with paper and interval")
        interval = entry.get("interval")
        if interval not in INTERVALS:
            raise _fail(
                where, f"{key}.interval", f"{interval!r} is not one of {', '.join(INTERVALS)}"
            )
        ours, theirs = CLAIMS[name], entry.get("paper")
        if isinstance(ours, str):
            if theirs != ours:
                raise _fail(where, f"{key}.paper", f"must be {ours!r}, got {theirs!r}")
        elif (
            isinstance(theirs, bool)
            or not isinstance(theirs, int | float)
            or not abs(float(theirs) - ours) <= _PAPER_TOLERANCE
        ):
            raise _fail(
                where,
                f"{key}.paper",
                f"{theirs!r} is not the paper's number {ours:.4g} (core/paper_numbers.py)",
            )
        out.append((name, str(interval)))
    return tuple(out)


def load_preregistration(path: str | os.PathLike[str]) -> Preregistration:
    """Read and validate a preregistration file (module doc).

    Parameters
    ----------
    path : str or path-like
        The TOML file.

    Returns
    -------
    Preregistration

    Raises
    ------
    PreregistrationError
        The file is missing, not TOML, or a key is missing or wrong; the message
        names the file and the key.
    """
    p = Path(path)
    where = str(p)
    try:
        data = read_toml(p, "preregistration file")
    except FileNotFoundError:
        raise PreregistrationError(f"preregistration {where}: no such file") from None
    except TomlFileError as exc:
        raise PreregistrationError(f"preregistration {exc}") from None
    sha = hashlib.sha256(p.read_bytes()).hexdigest()
    known = {"preregistration", "design", "loss", "constraints", "space", "calibration"}
    known |= {"confirmation", "claims"}
    extra = sorted(set(data) - known)
    if extra:
        raise _fail(where, f"[{extra[0]}]", f"unknown table (known: {', '.join(sorted(known))})")
    head = _section(data, "preregistration", where)
    name, date = head.get("name"), head.get("date")
    if not isinstance(name, str) or not name or not isinstance(date, str):
        raise _fail(where, "preregistration.name/date", "must be text")

    design = _section(data, "design", where)
    sweeps = _strings(design, "sweeps", where, "design")
    bad = [s for s in sweeps if s not in ("table3", "table5", "alpha")]
    if bad or "table3" not in sweeps:
        raise _fail(where, "design.sweeps", f"takes table3, table5, alpha (table3 required): {bad}")
    t5_period = _int(design, "table5_period", where, "design", 1)
    t5_set = _int(design, "table5_set", where, "design", 1)
    if t5_set not in TABLE2:
        raise _fail(where, "design.table5_set", f"must be a Table 2 set 1-6, got {t5_set}")

    loss = _section(data, "loss", where)
    terms = _strings(loss, "terms", where, "loss")
    unknown = [t for t in terms if t not in LOSS_TERM_NAMES]
    if unknown or len(set(terms)) != len(terms):
        raise _fail(
            where,
            "loss.terms",
            f"unknown or repeated {unknown or list(terms)} (known: {', '.join(LOSS_TERM_NAMES)})",
        )
    weights = loss.get("weights")
    if (
        not isinstance(weights, list)
        or len(weights) != len(terms)
        or not all(
            isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w) and w > 0
            for w in weights
        )
    ):
        raise _fail(
            where,
            "loss.weights",
            f"must be {len(terms)} finite numbers > 0 (one per term), got {weights!r}",
        )

    cons = _section(data, "constraints", where)
    arrival = cons.get("arrival_per_set")
    if isinstance(arrival, bool) or not isinstance(arrival, int | float) or not 0 < arrival <= 1:
        raise _fail(where, "constraints.arrival_per_set", f"must be in (0, 1], got {arrival!r}")
    left = _int(cons, "left_plane", where, "constraints", 0)
    measurable = cons.get("measurable")
    if not isinstance(measurable, bool):
        raise _fail(where, "constraints.measurable", f"must be true or false, got {measurable!r}")

    space = _section(data, "space", where)
    in_window = space.get("in_window")
    if not isinstance(in_window, bool):
        raise _fail(where, "space.in_window", f"must be true or false, got {in_window!r}")
    options = _values(space.get("options"), where, "space.options", metric=False)
    metric = _values(space.get("metric"), where, "space.metric", metric=True)

    cal = _section(data, "calibration", where)
    c_first = _int(cal, "first_seed", where, "calibration", 0)
    c_seeds = _int(cal, "seeds", where, "calibration", 8)
    trials = _int(cal, "trials", where, "calibration", 1)
    max_asks = _int(cal, "max_asks", where, "calibration", trials)
    sampler_seed = _int(cal, "sampler_seed", where, "calibration", 0)
    start = tuple(cal.get("start", []))
    for s in start:
        try:
            reading = load_reading(s)
        except (ReadingError, TypeError) as exc:
            raise _fail(where, "calibration.start", f"{s!r}: {exc}") from None
        searched = {n: v for n, v in options}
        outside = [
            n
            for n, o in OPTIONS.items()
            if n not in METRIC_OPTIONS and n not in searched and reading[n] != o.default
        ]
        off_grid = [n for n, v in searched.items() if OPTIONS[n].text(reading[n]) not in v]
        if outside or off_grid:
            raise _fail(
                where,
                "calibration.start",
                f"{s!r} sets options outside the space: {outside + off_grid}",
            )
    preset = cal.get("preset")
    if not isinstance(preset, str) or not preset or "," in preset or "=" in preset:
        raise _fail(where, "calibration.preset", f"must be a preset name, got {preset!r}")
    if preset in ("today", "paper-calibrated"):
        raise _fail(where, "calibration.preset", f"{preset!r} is taken: name a new preset")

    conf = _section(data, "confirmation", where)
    f_first = _int(conf, "first_seed", where, "confirmation", 0)
    f_seeds = _int(conf, "seeds", where, "confirmation", 25)
    compare = _strings(conf, "compare", where, "confirmation")
    for s in compare:
        try:
            load_reading(s)
        except (ReadingError, TypeError) as exc:
            raise _fail(where, "confirmation.compare", f"{s!r}: {exc}") from None
    overlap = set(range(c_first, c_first + c_seeds)) & set(range(f_first, f_first + f_seeds))
    if overlap:
        raise _fail(
            where,
            "confirmation.first_seed",
            f"the blocks share seeds {min(overlap)}-{max(overlap)}: a confirmation needs seeds "
            "the calibration never used",
        )
    used = _used_seeds()
    for key, first, n in (("calibration", c_first, c_seeds), ("confirmation", f_first, f_seeds)):
        clash = set(range(first, first + n)) & used
        if clash:
            raise _fail(
                where,
                f"{key}.first_seed",
                f"seeds {min(clash)}-{max(clash)} were used before (the study, the held-out "
                "sweeps, the reviewers' reruns): pick a block from 30000 on",
            )
    return Preregistration(
        path=p,
        sha256=sha,
        name=name,
        date=date,
        sweeps=sweeps,
        table5_period=t5_period,
        table5_set=t5_set,
        terms=terms,
        weights=tuple(float(w) for w in weights),
        arrival_per_set=float(arrival),
        left_plane=left,
        measurable=measurable,
        options=options,
        metric=metric,
        in_window=in_window,
        calibration_first_seed=c_first,
        calibration_seeds=c_seeds,
        trials=trials,
        max_asks=max_asks,
        sampler_seed=sampler_seed,
        start=start,
        preset=preset,
        confirmation_first_seed=f_first,
        confirmation_seeds=f_seeds,
        compare=compare,
        claims=_claims(data, where),
    )


def _used_seeds() -> set[int]:
    """Seeds the project looked at before the first preregistration (docs/fidelity.md)."""
    used = set(range(0, 100))  # the named sweeps' own (0-19), held-out blocks from 20 on
    used |= set(range(1000, 1004))  # the study's screen and calibration
    used |= set(range(7000, 7010))  # the reviewers' reruns
    return used


def block_configs(
    prereg: Preregistration,
    reading: Reading,
    first_seed: int,
    seeds: int,
    plant: str | os.PathLike[str] | None = None,
) -> dict[str, list[RunConfig]]:
    """The runs of one reading on one block: sweep name -> its RunConfigs, in grid order.

    The named sweeps' grids (:func:`~gaavoid_cosim.experiments.sweep.load_sweep`) with the
    block's seeds, the Table 5 sweep at the preregistered condition, under ``reading``'s run
    options (the metric options score the rows, they do not change a run).
    """
    from gaavoid_cosim.experiments.sweep import load_sweep

    run = reading.run_options()
    spec_text = None if run.is_default else run.spec
    out: dict[str, list[RunConfig]] = {}
    for name in prereg.sweeps:
        spec = load_sweep(name, seeds=seeds, first_seed=first_seed)
        changes: dict[str, Any] = {"reading": spec_text}
        if name == "table5":
            changes["period"] = prereg.table5_period
            changes["weights"] = TABLE2[prereg.table5_set]
        spec = spec.replaced(**changes)
        configs = spec.configs()
        if plant is not None:
            configs = [dataclasses.replace(c, plant=Path(plant)) for c in configs]
        out[name] = configs
    return out
