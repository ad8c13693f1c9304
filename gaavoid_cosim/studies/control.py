"""The control study: fixed versus adaptive PID gains on the 30 Hz speed loop.

:func:`analyse_control` runs everything and returns a :class:`ControlAnalysis`
of numbers and figure data; :mod:`gaavoid_cosim.reports.control` renders it.

What is computed (see :mod:`gaavoid_cosim.analysis.loops` for the models)
-------------------------------------------------------------------------
1. The plant's speed dynamics linearised at the operating speeds, from the
   CasADi Jacobian and from the FMU's directional derivatives.
2. The discrete loop model checked against a co-simulated small step.
3. The fixed (Table 4) gains: poles, step metrics, margins, Ms, Mt, disk margin,
   bandwidth, IAE/ISE/ITAE; python-control's own margins beside an independent
   computation (``1/|L(-1)|`` and a gain scan).
4. The adaptive gains: co-simulated runs of the paper's stack with fixed and with
   self-tuning gains on the same seeds; the frozen-gain envelope along each
   adaptive run; the nonlinear loop model (``control.nlsys``) replaying each
   run; the two controllers replayed on the same reference; a sweep over the
   adaptation rates and the period ``M``.
5. A verdict with numbers: does the adaptive law buy lower tracking error, and
   at what cost in robustness.
6. Beyond the nominal linear loop (:mod:`gaavoid_cosim.studies.control_robust`):
   saturation and windup, robust margins over an uncertainty box, the projected
   normalised-gradient law on a checked gain set beside fixed gains and the MIT
   rule, and the paper's Eq. 10-11 as printed.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.studies.control_baseline import (
    BaselineComparison,
    arm_row,
    compare_arms,
    tune_robust_pid,
)
from gaavoid_cosim.studies.control_robust import (
    RobustAnalysis,
    RobustReportConfig,
    analyse_robustness,
)
from gaavoid_cosim.studies.control_tracking import (
    cosimulate,
    metrics_dict,
    replay_metrics,
    scenario_of,
    start_tasks,
    tracking_metrics,
)

__all__ = [
    "PHASE_TOLERANCE",
    "ROBUSTNESS_TOLERANCE",
    "ControlAnalysis",
    "ControlReportConfig",
    "RunPair",
    "SweepCell",
    "analyse_control",
    "gain_box_envelope",
    "median_final_gains",
    "stage_printer",
    "tracking_metrics",
]

#: Relative change of Ms, disk margin or gain margin that counts as a robustness cost.
ROBUSTNESS_TOLERANCE = 0.01

#: Loss of phase margin that counts as a robustness cost, deg.
PHASE_TOLERANCE = 5.0


def _f(x: float, digits: int = 3) -> str:
    # numbers in the verdict's sentence, as the report prints them
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


# ================================================================================== settings


def _ints(name: str, values: Sequence[int], minimum: int) -> tuple[int, ...]:
    out = tuple(values)
    if not out or any(
        isinstance(v, bool) or not isinstance(v, int | np.integer) or v < minimum for v in out
    ):
        raise ValueError(
            f"ControlReportConfig.{name} must be a non-empty sequence of integers >= {minimum}, "
            f"got {values!r}"
        )
    return tuple(int(v) for v in out)


def _floats(name: str, values: Sequence[float], minimum: float, strict: bool) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    bad = [v for v in out if not math.isfinite(v) or v < minimum or (strict and v == minimum)]
    if not out or bad:
        op = ">" if strict else ">="
        raise ValueError(
            f"ControlReportConfig.{name} must be finite values {op} {minimum}, got {values!r}"
        )
    return out


@dataclass(frozen=True)
class ControlReportConfig:
    """Settings of the fixed-versus-adaptive analysis.

    Parameters
    ----------
    seeds : tuple of int
        Seeds of the fixed-vs-adaptive co-simulations (one fixed and one
        adaptive run each).
    duration : float, optional
        Simulated time limit per run, s; default the scenario's timeout (runs
        end at the goal).
    scenario : str
        Scenario name or TOML path.
    period : int
        ``M`` of the reference filter for the main comparison, frames.
    weights : tuple of float
        ``(alpha, beta, gamma)`` of the planner.
    plant : str, optional
        FMU path; default the reference plant (built if missing).
    operating_speeds : tuple of float
        Speeds of the linearisation table, m/s.
    nominal_speed : float
        Operating speed of the fixed-gain loop analysis, m/s.
    speed_band : tuple of float
        Band into which the envelope clips each frame's speed before
        linearising, m/s.
    step_speed, step_size : float
        Set point before the co-simulated validation step and the step, m/s.
    step_time, step_run : float
        Time of the validation step and length of its runs, s.
    step_tolerance : float
        Largest accepted ``|cosim - model|`` of the normalised step response
        (dimensionless).
    step_horizon : float
        Horizon of the linear step metrics, s.
    rate_scales : tuple of float
        Factors on the default adaptation rates ``(100, 10, 10)`` in the sweep
        (0 = fixed gains).
    sweep_periods : tuple of int
        Periods ``M`` of the sweep, frames.
    sweep_seeds : tuple of int
        Seeds of every sweep cell.
    n_freq : int
        Frequency-grid size of the margins and envelopes.
    jobs : int
        Worker processes of the co-simulations (1: in this process). The
        numbers do not depend on it: every run is seeded and deterministic.
    robust : RobustReportConfig
        Saturation, robust-margin and three-law settings
        (:mod:`gaavoid_cosim.reports.control_robust`).
    """

    seeds: tuple[int, ...] = tuple(range(10))
    duration: float | None = None
    scenario: str = "paper"
    period: int = 10
    weights: tuple[float, float, float] = (0.3, 0.7, 0.0)
    plant: str | None = None
    operating_speeds: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
    nominal_speed: float = 2.0
    speed_band: tuple[float, float] = (0.5, 3.5)
    step_speed: float = 1.0
    step_size: float = 0.05
    step_time: float = 3.0
    step_run: float = 10.0
    step_tolerance: float = 1e-3
    step_horizon: float = 60.0
    rate_scales: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
    sweep_periods: tuple[int, ...] = (5, 10, 15, 30, 50)
    sweep_seeds: tuple[int, ...] = (0, 1, 2)
    n_freq: int = 2000
    jobs: int = 1
    robust: RobustReportConfig = field(default_factory=RobustReportConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", _ints("seeds", self.seeds, 0))
        object.__setattr__(self, "sweep_seeds", _ints("sweep_seeds", self.sweep_seeds, 0))
        object.__setattr__(self, "sweep_periods", _ints("sweep_periods", self.sweep_periods, 1))
        object.__setattr__(
            self, "rate_scales", _floats("rate_scales", self.rate_scales, 0.0, strict=False)
        )
        object.__setattr__(
            self,
            "operating_speeds",
            _floats("operating_speeds", self.operating_speeds, 0.0, strict=True),
        )
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(
                f"ControlReportConfig.duration must be > 0 s or None, got {self.duration!r}"
            )
        if isinstance(self.period, bool) or not isinstance(self.period, int) or self.period < 1:
            raise ValueError(
                f"ControlReportConfig.period must be an integer >= 1, got {self.period!r}"
            )
        for name in (
            "nominal_speed",
            "step_speed",
            "step_time",
            "step_run",
            "step_tolerance",
            "step_horizon",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"ControlReportConfig.{name} must be finite and > 0, got {value!r}"
                )
        if not (math.isfinite(self.step_size) and self.step_size != 0):
            raise ValueError(
                f"ControlReportConfig.step_size must be finite and non-zero, got {self.step_size!r}"
            )
        if self.step_run <= self.step_time:
            raise ValueError(
                f"ControlReportConfig.step_run ({self.step_run!r}) must exceed "
                f"step_time ({self.step_time!r})"
            )
        lo, hi = self.speed_band
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(
                "ControlReportConfig.speed_band must satisfy 0 < low <= high, "
                f"got {self.speed_band!r}"
            )
        if isinstance(self.n_freq, bool) or not isinstance(self.n_freq, int) or self.n_freq < 200:
            raise ValueError(
                f"ControlReportConfig.n_freq must be an integer >= 200, got {self.n_freq!r}"
            )
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"ControlReportConfig.jobs must be an integer >= 1, got {self.jobs!r}")
        if len(self.weights) != 3:
            raise ValueError(
                f"ControlReportConfig.weights must be three numbers, got {self.weights!r}"
            )
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))


# ============================================================================== computation


@dataclass(frozen=True)
class RunPair:
    """One seed: the fixed and the adaptive run and what was derived from them.

    Attributes
    ----------
    seed : int
    fixed, adaptive : RunResult
        The co-simulations (full stack, same scenario, seed and period).
    metrics : dict
        ``{"fixed": {...}, "adaptive": {...}}``:
        :class:`~gaavoid_cosim.experiments.metrics.RunMetrics` fields plus
        :func:`tracking_metrics`.
    envelope : GainEnvelope
        Frozen-gain analysis along the adaptive run.
    nlsys_error : dict
        Largest ``|nlsys - cosim|`` of ``v`` (m/s) and of the gains, per mode.
    replay : dict
        IAE (m), RMSE and mean ``|e|`` (m/s) of both controllers replayed
        (nlsys) on the fixed run's set points and brake flags (and, under
        ``"retuned"``, of the fixed PID at the median final adapted gains).
    nlsys : dict
        The nlsys replays of each run (``NlsysRun``) for the plots.
    retuned : dict
        ``metrics`` of a co-simulated run with fixed gains at the median
        final adapted gains (filled after every seed has run).
    """

    seed: int
    fixed: Any
    adaptive: Any
    metrics: dict[str, dict[str, float]]
    envelope: linear.GainEnvelope
    nlsys_error: dict[str, dict[str, float]]
    replay: dict[str, dict[str, float]]
    nlsys: dict[str, linear.NlsysRun] = field(repr=False, default_factory=dict)
    retuned: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SweepCell:
    """Results of one (adaptation-rate scale, period) cell over the sweep seeds.

    Attributes
    ----------
    scale : float
        Factor on the default adaptation rates (0 = fixed gains).
    period : int
        ``M``, frames.
    runs : int
        Runs in the cell.
    mean_abs_error, rmse, control_error_paper : float
        Means over the runs (m/s, m/s, dimensionless).
    charge_rmse : float
        Mean over the runs of the RMSE with the PID in charge, m/s.
    ms_max, gain_margin_min, phase_margin_min, spectral_radius_max : float
        Worst frozen-gain values over every frame of every run (the first
        frames carry the initial Table-4 gains).
    ms_adapted_max, phase_margin_adapted_min : float
        Worst Ms and PM over the frames whose gains moved (all frames for
        fixed gains).
    ms_final : float
        Mean over the runs of the frozen-gain Ms at the last frame.
    """

    scale: float
    period: int
    runs: int
    mean_abs_error: float
    rmse: float
    control_error_paper: float
    charge_rmse: float
    ms_max: float
    gain_margin_min: float
    phase_margin_min: float
    spectral_radius_max: float
    ms_adapted_max: float
    phase_margin_adapted_min: float
    ms_final: float


@dataclass(frozen=True)
class ControlAnalysis:
    """Everything the report shows (numbers and the data behind the figures)."""

    config: ControlReportConfig
    speed: SpeedConfig
    linearisation: list[dict[str, float]]
    step: linear.CosimStep
    step_errors: dict[str, float]
    loops: dict[str, linear.SpeedLoop]
    margins: dict[str, linear.LoopMargins]
    python_control: dict[str, linear.PythonControlMargins]
    gain_limits: dict[str, tuple[float, float]]
    nyquist_gm: dict[str, float]
    step_metrics: dict[str, linear.StepMetrics]
    margins_by_speed: list[dict[str, float]]
    pairs: list[RunPair]
    gain_box: dict[str, Any]
    frozen: dict[str, dict[str, Any]]
    sweep: list[SweepCell]
    verdict: dict[str, Any]
    timings: dict[str, float]
    command: str = ""
    robust: RobustAnalysis | None = None
    baseline: BaselineComparison | None = None

    def numbers(self) -> dict[str, Any]:
        """All reported numbers as plain JSON-ready values (non-finite floats as None)."""

        def clean(x: Any) -> Any:
            if isinstance(x, dict):
                return {str(k): clean(v) for k, v in x.items()}
            if isinstance(x, list | tuple):
                return [clean(v) for v in x]
            if isinstance(x, bool | np.bool_):
                return bool(x)
            if isinstance(x, int | np.integer):
                return int(x)
            if isinstance(x, float | np.floating):
                return float(x) if math.isfinite(x) else None
            if isinstance(x, complex):
                return [clean(x.real), clean(x.imag)]
            return x

        cfg = asdict(self.config)
        return clean(
            {
                "config": cfg,
                "speed_controller": asdict(self.speed),
                "linearisation": self.linearisation,
                "step_validation": {
                    "v0": self.step.v0,
                    "dv": self.step.dv,
                    "t_step": self.step.t_step,
                    "max_abs_error": self.step_errors,
                    "tolerance": self.config.step_tolerance,
                },
                "margins": {k: m.as_dict() for k, m in self.margins.items()},
                "python_control": {k: asdict(m) for k, m in self.python_control.items()},
                "gain_limits": {k: list(v) for k, v in self.gain_limits.items()},
                "nyquist_gain_margin": self.nyquist_gm,
                "step_metrics": {k: asdict(m) for k, m in self.step_metrics.items()},
                "margins_by_speed": self.margins_by_speed,
                "runs": [
                    {
                        "seed": p.seed,
                        "metrics": p.metrics,
                        "envelope_worst": p.envelope.worst(),
                        "envelope_worst_adapted": p.envelope.worst(_adapted_or_all(p.envelope)),
                        "envelope_final": {
                            "kp": p.envelope.kp[-1],
                            "ki": p.envelope.ki[-1],
                            "kd": p.envelope.kd[-1],
                            "ms": p.envelope.ms[-1],
                            "gain_margin": p.envelope.gain_margin[-1],
                            "phase_margin": p.envelope.phase_margin[-1],
                        },
                        "frames": len(p.envelope),
                        "nlsys_error": p.nlsys_error,
                        "replay": p.replay,
                        "retuned": p.retuned,
                    }
                    for p in self.pairs
                ],
                "frozen": {
                    k: {kk: vv for kk, vv in v.items() if kk != "loop"}
                    for k, v in self.frozen.items()
                },
                "gain_box": self.gain_box,
                "sweep": [asdict(c) for c in self.sweep],
                "verdict": self.verdict,
                "robustness": self.robust.numbers() if self.robust is not None else None,
                "baseline": self.baseline.numbers() if self.baseline is not None else None,
                "timings": self.timings,
                "command": self.command,
            }
        )


def _stack_run(
    config: ControlReportConfig,
    seed: int,
    period: int,
    scale: float | None,
    gains: tuple[float, float, float] | None = None,
):
    """One co-simulation of the paper's stack; ``scale=None`` is fixed gains (``gains``
    replaces Table 4 for a fixed run)."""
    from gaavoid_cosim.controllers.stack import PaperController
    from gaavoid_cosim.experiments.config import RunConfig

    adaptive = scale is not None and scale > 0
    rc = RunConfig(
        scenario=config.scenario,
        seed=seed,
        period=period,
        weights=config.weights,
        pid="adaptive" if adaptive else "fixed",
        plant=config.plant,
        duration=config.duration,
    )
    stack = rc.stack_config(scenario_of(rc.scenario).run.frame_rate)
    if adaptive and scale != 1.0:
        eta = tuple(scale * x for x in stack.speed.learning_rates)
        stack = replace(stack, speed=replace(stack.speed, learning_rates=eta))
    if gains is not None and not adaptive:
        stack = replace(stack, speed=linear.with_gains(stack.speed, *gains))
    result = cosimulate(rc, PaperController(stack))
    if result.error:
        raise RuntimeError(f"co-simulation seed {seed}, M {period}: {result.error}")
    return result, stack


def _pair(config: ControlReportConfig, seed: int) -> RunPair:
    fixed, fstack = _stack_run(config, seed, config.period, None)
    adaptive, astack = _stack_run(config, seed, config.period, 1.0)
    metrics = {}
    for mode, res, stack in (("fixed", fixed, fstack), ("adaptive", adaptive, astack)):
        m = res.metrics()
        metrics[mode] = metrics_dict(m, tracking_metrics(res.log, stack.speed))
    log = adaptive.log
    env = linear.frozen_gain_envelope(
        log["t"],
        log["kp"],
        log["ki"],
        log["kd"],
        log["v"],
        astack.speed,
        speed_band=config.speed_band,
        n_freq=config.n_freq,
    )
    nl_err: dict[str, dict[str, float]] = {}
    nl: dict[str, linear.NlsysRun] = {}
    for mode, res, stack in (("fixed", fixed, fstack), ("adaptive", adaptive, astack)):
        rep = linear.replay_log(res.log, stack.speed, stack.steering)
        nl[mode] = rep
        nl_err[mode] = {
            "v": float(np.max(np.abs(rep.v - res.log["v"]))),
            "kp": float(np.max(np.abs(rep.kp - res.log["kp"]))),
            "ki": float(np.max(np.abs(rep.ki - res.log["ki"]))),
            "kd": float(np.max(np.abs(rep.kd - res.log["kd"]))),
        }
    # both controllers on the same set points and brake flags (the fixed run's)
    h = fstack.speed.sample_time
    # the fixed controller on its own run's set points is the replay above: reused
    replay = {
        "fixed": replay_metrics(nl["fixed"], h),
        "adaptive": replay_metrics(linear.replay_log(fixed.log, astack.speed, astack.steering), h),
    }
    return RunPair(seed, fixed, adaptive, metrics, env, nl_err, replay, nl)


def _adapted_or_all(env: linear.GainEnvelope) -> np.ndarray:
    mask = env.adapted()
    return mask if np.any(mask) else np.ones(len(env), dtype=bool)


def median_final_gains(pairs: Sequence[RunPair]) -> tuple[float, float, float]:
    """Median over runs of the gains of the last frame of each adaptive run."""
    finals = np.array([[p.envelope.kp[-1], p.envelope.ki[-1], p.envelope.kd[-1]] for p in pairs])
    med = np.median(finals, axis=0)
    return float(med[0]), float(med[1]), float(med[2])


def _retune_one(
    config: ControlReportConfig, seed: int, fixed_log: Any, gains: tuple[float, float, float]
) -> tuple[dict[str, float], dict[str, float]]:
    """One seed with fixed gains at ``gains``: its metrics and its replay on ``fixed_log``."""
    res, stack = _stack_run(config, seed, config.period, None, gains)
    m = res.metrics()
    rep = linear.replay_log(fixed_log, stack.speed, stack.steering)
    return (
        metrics_dict(m, tracking_metrics(res.log, stack.speed)),
        replay_metrics(rep, stack.speed.sample_time),
    )


def _retune(
    config: ControlReportConfig, pairs: list[RunPair], ex: Any = None, progress: bool = False
) -> list[RunPair]:
    """Every seed once more with fixed gains at the median final adapted gains."""
    from gaavoid_cosim.experiments.executor import Executor

    gains = median_final_gains(pairs)
    tasks = [(config, p.seed, p.fixed.log, gains) for p in pairs]
    results = (ex or Executor()).imap(
        _retune_one, tasks, progress="retuned gains" if progress else None
    )
    return [
        replace(
            p,
            retuned={"gains": list(gains), "metrics": metrics},
            replay={**p.replay, "retuned": replay},
        )
        for p, (metrics, replay) in zip(pairs, results, strict=True)
    ]


def _arm_run(
    config: ControlReportConfig, seed: int, gains: tuple[float, float, float]
) -> dict[str, float]:
    """One seed with fixed gains at ``gains``: the compared metrics of the run."""
    res, stack = _stack_run(config, seed, config.period, None, gains)
    return arm_row(metrics_dict(res.metrics(), tracking_metrics(res.log, stack.speed)))


def _baseline(
    config: ControlReportConfig,
    speed: SpeedConfig,
    pairs: list[RunPair],
    rob: RobustAnalysis,
    ex: Any,
    progress: bool = False,
) -> BaselineComparison:
    """Fixed-gain arms on the comparison's seeds beside the two adaptive laws."""
    from gaavoid_cosim.analysis import robust as rb
    from gaavoid_cosim.controllers.adaptation import CERTIFIED_30HZ

    box = config.robust.plant_box
    tuning = tune_robust_pid(CERTIFIED_30HZ, box)
    start = tuple(float(x) for x in CERTIFIED_30HZ.project((speed.kp, speed.ki, speed.kd)))
    gains: dict[str, tuple[float, float, float]] = {
        "Table 4": (speed.kp, speed.ki, speed.kd),
        "projected start": (start[0], start[1], start[2]),
        "MIT finals": median_final_gains(pairs),
    }
    if "projected, median final" in rob.gain_sets:
        gains["projected finals"] = rob.gain_sets["projected, median final"]
    gains["robust fixed PID"] = tuning.gains
    new_arms = [name for name in gains if name not in ("Table 4", "MIT finals")]
    tasks = [(config, p.seed, gains[name]) for name in new_arms for p in pairs]
    rows = iter(list(ex.imap(_arm_run, tasks, progress="fixed-gain arms" if progress else None)))
    arms: dict[str, dict[str, Any]] = {}
    for name, g in gains.items():
        if name == "Table 4":
            per = [arm_row(p.metrics["fixed"]) for p in pairs]
        elif name == "MIT finals":
            per = [arm_row(p.retuned["metrics"]) for p in pairs]
        else:
            per = [next(rows) for _ in pairs]
        arms[name] = {"gains": [float(x) for x in g], "kind": "fixed", "per_seed": per}
    arms["MIT rule"] = {
        "gains": None,
        "kind": "adaptive",
        "per_seed": [arm_row(p.metrics["adaptive"]) for p in pairs],
    }
    projected = rob.laws.get("per_seed", {}).get("projected", [])
    laws = ["MIT rule"]
    if len(projected) == len(pairs):
        arms["projected law"] = {
            "gains": None,
            "kind": "adaptive",
            "per_seed": [arm_row(r) for r in projected],
        }
        laws.append("projected law")
    ms = {
        name: float(rb.robust_margins(g, box, n_theta=config.robust.n_theta).ms_max)
        for name, g in gains.items()
    }
    return compare_arms([p.seed for p in pairs], tuning, arms, laws, list(gains), ms)


def _sweep_run(
    config: ControlReportConfig, seed: int, period: int, scale: float | None
) -> tuple[tuple[float, float, float, float], dict[str, float], dict[str, float], float]:
    """One run of a sweep cell and its frozen-gain envelope (runs in a worker).

    Returns the tracking row ``(mean |e|, RMSE, Eq. 10, in-charge RMSE)``, the
    envelope's worst values over all frames and over the adapted frames, and its
    final Ms.
    """
    res, stack = _stack_run(config, seed, period, scale)
    m = res.metrics()
    extra = tracking_metrics(res.log, stack.speed)
    log = res.log
    env = linear.frozen_gain_envelope(
        log["t"],
        log["kp"],
        log["ki"],
        log["kd"],
        log["v"],
        stack.speed,
        speed_band=config.speed_band,
        n_freq=max(200, config.n_freq // 4),
    )
    row = (m.mean_abs_error, m.rmse, m.control_error_paper, extra["charge_rmse"])
    return row, env.worst(), env.worst(_adapted_or_all(env)), float(env.ms[-1])


def _sweep_start(config: ControlReportConfig, ex: Any) -> Any:
    """Start the sweep's runs on the workers; call the result for the cells."""
    tasks = [
        (config, seed, period, scale if scale > 0 else None)
        for period in config.sweep_periods
        for scale in config.rate_scales
        for seed in config.sweep_seeds
    ]
    pending = start_tasks(ex, _sweep_run, tasks)
    return lambda: _sweep_cells(config, pending())


def _sweep_cells(config: ControlReportConfig, results: list[Any]) -> list[SweepCell]:
    runs = iter(results)
    cells = []
    for period in config.sweep_periods:
        for scale in config.rate_scales:
            rows, worst, adapted, final = [], [], [], []
            for _seed in config.sweep_seeds:
                row, w_all, w_adapted, ms_final = next(runs)
                rows.append(row)
                worst.append(w_all)
                adapted.append(w_adapted)
                final.append(ms_final)
            arr = np.array(rows, dtype=float)

            def mean(col: int, arr: np.ndarray = arr) -> float:
                vals = arr[:, col]
                vals = vals[np.isfinite(vals)]
                return float(np.mean(vals)) if vals.size else math.nan

            cells.append(
                SweepCell(
                    scale=float(scale),
                    period=int(period),
                    runs=len(rows),
                    mean_abs_error=mean(0),
                    rmse=mean(1),
                    control_error_paper=mean(2),
                    charge_rmse=mean(3),
                    ms_max=max(w["ms_max"] for w in worst),
                    gain_margin_min=min(w["gain_margin_min"] for w in worst),
                    phase_margin_min=min(w["phase_margin_min"] for w in worst),
                    spectral_radius_max=max(w["spectral_radius_max"] for w in worst),
                    ms_adapted_max=max(w["ms_max"] for w in adapted),
                    phase_margin_adapted_min=min(w["phase_margin_min"] for w in adapted),
                    ms_final=float(np.mean(final)),
                )
            )
    return cells


def gain_box_envelope(
    speed: SpeedConfig, v0: float, points: int = 9, n_freq: int = 800
) -> dict[str, Any]:
    """Frozen-gain analysis over the whole box the adaptation may reach.

    Parameters
    ----------
    speed : SpeedConfig
        Gain bounds, sample time and ``T_f``.
    v0 : float
        Operating speed of the plant linearisation, m/s.
    points : int
        Grid points per gain (>= 2; the bounds are included).
    n_freq : int
        Frequency-grid size.

    Returns
    -------
    dict
        ``loops`` (number analysed), the worst ``ms``, ``gain_margin``,
        ``phase_margin``, ``disk_margin``, ``spectral_radius`` and, for each,
        the gains ``(kp, ki, kd)`` that reach it (``*_at``).
    """
    if points < 2:
        raise ValueError(f"gain_box_envelope: points must be >= 2, got {points!r}")
    axes = [
        np.linspace(lo, hi, points)
        for lo, hi in (speed.kp_bounds, speed.ki_bounds, speed.kd_bounds)
    ]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    env = linear.frozen_gain_envelope(
        np.arange(len(grid), dtype=float),
        grid[:, 0],
        grid[:, 1],
        grid[:, 2],
        np.full(len(grid), v0),
        speed,
        n_freq=n_freq,
    )
    out: dict[str, Any] = {"loops": len(grid), "points": points}
    for key, pick in (
        ("ms", np.argmax),
        ("gain_margin", np.argmin),
        ("phase_margin", np.argmin),
        ("disk_margin", np.argmin),
        ("spectral_radius", np.argmax),
    ):
        vals = getattr(env, key)
        i = int(pick(vals))
        out[key] = float(vals[i])
        out[f"{key}_at"] = [float(x) for x in grid[i]]
    out["all_stable"] = bool(np.all(env.spectral_radius < 1.0))
    return out


def _frozen(
    config: ControlReportConfig,
    speed: SpeedConfig,
    pairs: list[RunPair],
    box: dict[str, Any],
) -> dict[str, dict[str, Any]]:
    """Named frozen-gain loops: Table 4, envelope extremes after adapting, final gains, box."""
    lin = linear.linearise_casadi(config.nominal_speed)
    picks: dict[str, tuple[float, float, float, str]] = {
        "fixed (Table 4)": (speed.kp, speed.ki, speed.kd, "the fixed gains")
    }

    def extreme(key: str, largest: bool) -> tuple[float, float, float, str] | None:
        best = None
        for p in pairs:
            env = p.envelope
            mask = env.adapted()
            if not np.any(mask):
                continue
            vals = np.where(mask, getattr(env, key), -np.inf if largest else np.inf)
            i = int(np.argmax(vals) if largest else np.argmin(vals))
            if best is None or (vals[i] > best[0] if largest else vals[i] < best[0]):
                best = (vals[i], p.seed, i, env)
        if best is None:
            return None
        _, seed, i, env = best
        return (env.kp[i], env.ki[i], env.kd[i], f"seed {seed}, t = {env.t[i]:.2f} s")

    for name, key, largest in (
        ("adaptive, largest Ms after adapting", "ms", True),
        ("adaptive, smallest PM after adapting", "phase_margin", False),
    ):
        pick = extreme(key, largest)
        if pick is not None:
            picks[name] = pick
    if pairs:
        med = median_final_gains(pairs)
        picks["adaptive, median final gains"] = (*med, f"median over {len(pairs)} runs")
    kp, ki, kd = box["ms_at"]
    picks["gain box, largest Ms"] = (kp, ki, kd, "worst corner the bounds allow")
    out: dict[str, dict[str, Any]] = {}
    for name, (kp, ki, kd, where) in picks.items():
        loop = linear.speed_loop(linear.with_gains(speed, kp, ki, kd), lin, label=name)
        m = linear.loop_margins(loop, config.n_freq)
        sm = linear.step_metrics(loop, config.step_horizon) if loop.stable else None
        out[name] = {
            "kp": float(kp),
            "ki": float(ki),
            "kd": float(kd),
            "where": where,
            "margins": m.as_dict(),
            "step": asdict(sm) if sm else None,
            "loop": loop,
        }
    return out


def _paired(fixed: np.ndarray, adaptive: np.ndarray) -> dict[str, Any]:
    """Paired comparison: means, relative change, seeds lower, exact two-sided sign test."""
    from scipy.stats import binomtest

    f, a = np.asarray(fixed, dtype=float), np.asarray(adaptive, dtype=float)
    ok = np.isfinite(f) & np.isfinite(a)
    f, a = f[ok], a[ok]
    lower, higher = int(np.sum(a < f)), int(np.sum(a > f))
    n = lower + higher
    return {
        "fixed_mean": float(np.mean(f)) if f.size else math.nan,
        "adaptive_mean": float(np.mean(a)) if a.size else math.nan,
        "relative_change": float(np.mean(a) / np.mean(f) - 1.0) if f.size else math.nan,
        "adaptive_lower": lower,
        "pairs": int(f.size),
        "sign_test_p": float(binomtest(lower, n, 0.5).pvalue) if n else math.nan,
    }


def _verdict(
    config: ControlReportConfig,
    pairs: list[RunPair],
    fixed_margins: linear.LoopMargins,
    box: dict[str, Any],
) -> dict[str, Any]:
    """Tracking and robustness, fixed vs adaptive, with the rule the summary follows."""
    if not pairs:
        return {}
    out: dict[str, Any] = {"seeds": [p.seed for p in pairs]}
    for k in ("mean_abs_error", "rmse", "iae", "control_error_paper", "charge_rmse"):
        out[k] = _paired(
            np.array([p.metrics["fixed"][k] for p in pairs]),
            np.array([p.metrics["adaptive"][k] for p in pairs]),
        )
    for k in ("iae", "rmse", "mean_abs_error"):
        out[f"replay_{k}"] = _paired(
            np.array([p.replay["fixed"][k] for p in pairs]),
            np.array([p.replay["adaptive"][k] for p in pairs]),
        )
    worst = [p.envelope.worst() for p in pairs]
    adapted = [p.envelope.worst(_adapted_or_all(p.envelope)) for p in pairs]
    ms_all = np.concatenate([p.envelope.ms for p in pairs])
    env = {
        "frames": int(ms_all.size),
        "ms_max": max(w["ms_max"] for w in worst),
        "ms_median": float(np.median(ms_all)),
        "ms_p95": float(np.percentile(ms_all, 95)),
        "gain_margin_min": min(w["gain_margin_min"] for w in worst),
        "phase_margin_min": min(w["phase_margin_min"] for w in worst),
        "disk_margin_min": min(w["disk_margin_min"] for w in worst),
        "spectral_radius_max": max(w["spectral_radius_max"] for w in worst),
        "frames_ms_above_fixed": float(np.mean(ms_all > fixed_margins.ms * (1 + 1e-6))),
        "adapted_ms_max": max(w["ms_max"] for w in adapted),
        "adapted_gain_margin_min": min(w["gain_margin_min"] for w in adapted),
        "adapted_phase_margin_min": min(w["phase_margin_min"] for w in adapted),
        "final_ms_median": float(np.median([p.envelope.ms[-1] for p in pairs])),
    }
    out["envelope"] = env
    out["fixed"] = {
        "ms": fixed_margins.ms,
        "gain_margin": fixed_margins.gain_margin,
        "phase_margin": fixed_margins.phase_margin,
        "disk_margin": fixed_margins.disk_margin,
        "spectral_radius": fixed_margins.spectral_radius,
    }
    out["gain_box"] = {k: v for k, v in box.items()}
    if all(p.retuned for p in pairs):
        # fixed PID at the median final adapted gains: what adaptation adds beyond a retune
        out["retuned"] = {
            "gains": pairs[0].retuned["gains"],
            "charge_rmse": _paired(
                np.array([p.retuned["metrics"]["charge_rmse"] for p in pairs]),
                np.array([p.metrics["adaptive"]["charge_rmse"] for p in pairs]),
            ),
            "mean_abs_error": _paired(
                np.array([p.retuned["metrics"]["mean_abs_error"] for p in pairs]),
                np.array([p.metrics["adaptive"]["mean_abs_error"] for p in pairs]),
            ),
            "replay_iae": _paired(
                np.array([p.replay["retuned"]["iae"] for p in pairs]),
                np.array([p.replay["adaptive"]["iae"] for p in pairs]),
            ),
        }

    rep, charge, whole = out["replay_iae"], out["charge_rmse"], out["mean_abs_error"]
    controller_better = (
        rep["relative_change"] < 0
        and charge["relative_change"] < 0
        and 2 * rep["adaptive_lower"] > rep["pairs"]
        and 2 * charge["adaptive_lower"] > charge["pairs"]
    )
    cost_reasons = []
    if env["ms_max"] > fixed_margins.ms * (1 + ROBUSTNESS_TOLERANCE):
        cost_reasons.append(f"Ms up to {env['ms_max']:.3f} (fixed {fixed_margins.ms:.3f})")
    if env["disk_margin_min"] < fixed_margins.disk_margin * (1 - ROBUSTNESS_TOLERANCE):
        cost_reasons.append(
            f"disk margin down to {env['disk_margin_min']:.3f} "
            f"(fixed {fixed_margins.disk_margin:.3f})"
        )
    if env["gain_margin_min"] < fixed_margins.gain_margin * (1 - ROBUSTNESS_TOLERANCE):
        cost_reasons.append(
            f"GM down to {env['gain_margin_min']:.3f} (fixed {fixed_margins.gain_margin:.3f})"
        )
    if env["phase_margin_min"] < fixed_margins.phase_margin - PHASE_TOLERANCE:
        cost_reasons.append(
            f"PM down to {env['phase_margin_min']:.1f} deg (fixed {fixed_margins.phase_margin:.1f})"
        )
    if env["spectral_radius_max"] >= 1.0:
        cost_reasons.append("an unstable frozen loop")
    out["controller_better"] = bool(controller_better)
    out["whole_run_better"] = bool(
        whole["relative_change"] < 0 and 2 * whole["adaptive_lower"] > whole["pairs"]
    )
    out["robustness_cost"] = bool(cost_reasons)
    out["robustness_cost_reasons"] = cost_reasons
    out["all_frozen_stable"] = bool(env["spectral_radius_max"] < 1.0)
    if controller_better:
        track = (
            f"buys lower tracking error (same set points: IAE {_pct(rep['relative_change'])}, "
            f"lower in {rep['adaptive_lower']}/{rep['pairs']} seeds; RMSE with the PID in charge "
            f"{_pct(charge['relative_change'])}, {charge['adaptive_lower']}/{charge['pairs']})"
        )
    else:
        track = (
            f"does not buy lower tracking error (same set points: IAE "
            f"{_pct(rep['relative_change'])}; RMSE in charge {_pct(charge['relative_change'])})"
        )
    if cost_reasons:
        robust = "at a cost in robustness: " + "; ".join(cost_reasons)
    else:
        robust = (
            f"without a cost in robustness on the nominal plant (measured over the runs' "
            f"frames with the gains frozen: Ms never above the fixed "
            f"{fixed_margins.ms:.3f}, median {env['ms_median']:.3f}; GM never below "
            f"{fixed_margins.gain_margin:.3f}; PM at worst {env['phase_margin_min']:.1f} deg "
            f"vs {fixed_margins.phase_margin:.1f})"
        )
    out["summary"] = f"The adaptive law {track}, {robust}."
    rt = out.get("retuned")
    if rt:
        r_iae = rt["replay_iae"]
        kp, ki, kd = rt["gains"]
        better = r_iae["fixed_mean"] < r_iae["adaptive_mean"]
        out["retuned_better"] = bool(better)
        out["summary"] += (
            f" A fixed PID at the gains the law converges to (Kp {kp:.3g}, Ki {ki:.3g}, "
            f"Kd {kd:.3g}) tracks {'better still' if better else 'worse'} (same set points: "
            f"IAE {_f(r_iae['fixed_mean'], 4)} m vs {_f(r_iae['adaptive_mean'], 4)} m adaptive)."
        )
    return out


def stage_printer(enabled: bool, started: float | None = None) -> Any:
    """A ``say(text)`` that prints ``[control report  12.3 s] text`` on stderr.

    The time is the wall time since ``started`` (a :func:`time.perf_counter`
    value; default now): information only, no result depends on it.
    """
    origin = time.perf_counter() if started is None else started

    def say(text: str) -> None:
        if enabled:
            elapsed = time.perf_counter() - origin
            print(f"[control report {elapsed:6.1f} s] {text}", file=sys.stderr, flush=True)

    return say


def analyse_control(
    config: ControlReportConfig | None = None,
    progress: bool = False,
    *,
    stages: bool | None = None,
    started: float | None = None,
    ex: Any = None,
) -> ControlAnalysis:
    """Run the whole analysis (linear models, co-simulations, sweep).

    Parameters
    ----------
    config : ControlReportConfig, optional
        Settings; the defaults take about a minute and a half.
    progress : bool
        Show progress bars on stderr (and, unless ``stages`` says otherwise, the
        stage lines).
    stages : bool, optional
        Print one line per stage to stderr, with the wall time since ``started``;
        default: as ``progress``.
    started : float, optional
        :func:`time.perf_counter` value the stage lines count from (default: now).
    ex : Executor, optional
        Runs the co-simulations and the other parallel work; the caller closes it
        (default: a new ``Executor(config.jobs)``, closed at the end). The numbers
        do not depend on it.

    Returns
    -------
    ControlAnalysis
    """
    from gaavoid_cosim.core import interrupt
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.executor import Executor
    from gaavoid_cosim.experiments.runner import default_plant_path, open_plant, resolve_scenario

    config = config if config is not None else ControlReportConfig()
    timings: dict[str, float] = {}

    say = stage_printer(progress if stages is None else stages, started)

    t0 = time.perf_counter()
    say("loading the scenario and the plant (Model Exchange)")
    scenario = resolve_scenario(config.scenario)
    rc = RunConfig(scenario=config.scenario, period=config.period, weights=config.weights)
    speed = replace(rc.stack_config(scenario.run.frame_rate).speed, adaptive=False)
    # The linearisation reads the FMU's directional derivatives: Model Exchange.
    plant = open_plant(config.plant or default_plant_path(), kind="ME")

    # 1. linearisation
    say("linearising the plant")
    rows = []
    for v0 in config.operating_speeds:
        c = linear.linearise_casadi(v0)
        # The FMU's derivatives run in its C code: a signal then is recorded and
        # acted on once they return, as between two frames of a run.
        with interrupt.deferred():
            f = linear.linearise_fmu(plant, v0)
        interrupt.check("while linearising the plant")
        ad, bd = c.zoh(speed.sample_time)
        rows.append(
            {
                "v0": v0,
                "u0_casadi": c.u0,
                "u0_fmu": f.u0,
                "a_casadi": c.a,
                "a_fmu": f.a,
                "b_casadi": c.b,
                "b_fmu": f.b,
                "ad": ad,
                "bd": bd,
                "max_rel_diff": max(
                    abs(c.a - f.a) / abs(c.a),
                    abs(c.b - f.b) / abs(c.b),
                    abs(c.u0 - f.u0) / abs(c.u0),
                ),
            }
        )
    timings["linearisation"] = time.perf_counter() - t0

    # 2. loop models and the co-simulated step
    say("co-simulating the validation step")
    t1 = time.perf_counter()
    lin_nom = linear.linearise_casadi(config.nominal_speed)
    lin_step = linear.linearise_casadi(config.step_speed)
    loops = {
        "discrete": linear.speed_loop(speed, lin_nom, label="discrete 30 Hz (as co-simulated)"),
        "continuous": linear.speed_loop(speed, lin_nom, continuous=True, label="continuous"),
        "discrete + 1 frame": linear.speed_loop(
            speed, lin_nom, extra_delay=1, label="discrete + 1 extra frame of delay"
        ),
    }
    free = linear.limits_off(speed)
    step = linear.cosim_speed_step(
        plant,
        free,
        v0=config.step_speed,
        dv=config.step_size,
        t_step=config.step_time,
        duration=config.step_run,
        scenario=config.scenario,
    )
    interrupt.check("during the co-simulated validation step")
    horizon = float(step.t[-1])
    step_errors = {}
    for name, extra_delay in (("discrete", 0), ("discrete + 1 frame", 1)):
        loop = linear.speed_loop(free, lin_step, extra_delay=extra_delay)
        _, y = linear.step_response(loop, horizon)
        step_errors[name] = float(np.max(np.abs(y - step.response)))
    cont = linear.speed_loop(free, lin_step, continuous=True)
    tc, yc = linear.step_response(cont, horizon)
    step_errors["continuous"] = float(np.max(np.abs(np.interp(step.t, tc, yc) - step.response)))
    timings["step"] = time.perf_counter() - t1

    # 4 starts first: the workers co-simulate while this process analyses the fixed gains
    own = ex is None
    ex = Executor(config.jobs) if own else ex
    pending_pairs = start_tasks(ex, _pair, [(config, seed) for seed in config.seeds])

    # 3. fixed gains
    say("analysing the fixed gains")
    margins = {k: linear.loop_margins(loop, config.n_freq) for k, loop in loops.items()}
    pc = {k: linear.python_control_margins(loop, config.n_freq) for k, loop in loops.items()}
    limits = {k: linear.gain_stability_limits(loop) for k, loop in loops.items() if loop.stable}
    nyq = {k: linear.nyquist_point_gain_margin(loop) for k, loop in loops.items() if loop.discrete}
    steps = {
        k: linear.step_metrics(loop, config.step_horizon)
        for k, loop in loops.items()
        if loop.stable
    }
    by_speed = []
    for v0 in config.operating_speeds:
        m = linear.loop_margins(
            linear.speed_loop(speed, linear.linearise_casadi(v0)), config.n_freq
        )
        by_speed.append(
            {
                "v0": v0,
                "spectral_radius": m.spectral_radius,
                "gain_margin": m.gain_margin,
                "phase_margin": m.phase_margin,
                "ms": m.ms,
                "mt": m.mt,
                "disk_margin": m.disk_margin,
                "bandwidth": m.bandwidth,
            }
        )

    # 4. co-simulations: fixed vs adaptive
    t2 = time.perf_counter()
    say(
        f"co-simulating seeds {config.seeds[0]}..{config.seeds[-1]} (fixed and adaptive; "
        f"{ex.describe()})"
    )
    pairs = pending_pairs()
    if pairs:
        say("co-simulating the retuned fixed gains")
        pairs = _retune(config, pairs, ex, progress)
    timings["pairs"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    say(
        f"sweep started on the workers: {len(config.rate_scales)} rate scales x "
        f"{len(config.sweep_periods)} periods x {len(config.sweep_seeds)} seeds"
    )
    sweep_cells = _sweep_start(config, ex)
    say("frozen-gain analysis over the MIT rule's gain box")
    box = gain_box_envelope(speed, config.nominal_speed, n_freq=max(200, config.n_freq // 2))
    frozen = _frozen(config, speed, pairs, box)
    verdict = _verdict(config, pairs, margins["discrete"], box)
    t4 = time.perf_counter()
    try:
        robust = analyse_robustness(config, speed, plant, pairs, say, ex)
        sweep = sweep_cells()
        timings["sweep"] = time.perf_counter() - t3
        timings["robustness"] = time.perf_counter() - t4
        t5 = time.perf_counter()
        baseline = None
        if pairs:
            say("fixed-gain arms: projected start, each law's finals, the robust fixed PID")
            baseline = _baseline(config, speed, pairs, robust, ex, progress)
        timings["baseline"] = time.perf_counter() - t5
    finally:
        if own:
            ex.close()
    timings["total"] = time.perf_counter() - t0
    say(f"analysis done in {timings['total']:.1f} s")
    return ControlAnalysis(
        config=config,
        speed=speed,
        linearisation=rows,
        step=step,
        step_errors=step_errors,
        loops=loops,
        margins=margins,
        python_control=pc,
        gain_limits=limits,
        nyquist_gm=nyq,
        step_metrics=steps,
        margins_by_speed=by_speed,
        pairs=pairs,
        gain_box=box,
        frozen=frozen,
        sweep=sweep,
        verdict=verdict,
        timings=timings,
        robust=robust,
        baseline=baseline,
    )
