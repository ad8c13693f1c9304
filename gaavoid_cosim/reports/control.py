"""Fixed versus adaptive PID gains on the 30 Hz speed loop, analysed and reported.

:func:`analyse_control` runs everything and :func:`write_control_report` writes
``report.html`` (self-contained: figures embedded as base64 PNG), ``report.md``
(figures in ``figures/``) and ``numbers.json`` (every number in the tables).
``gaavoid report control`` and ``analysis/fixed_vs_adaptive.py`` call both.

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
6. Beyond the nominal linear loop (:mod:`gaavoid_cosim.reports.control_robust`):
   saturation and windup, robust margins over an uncertainty box, the projected
   normalised-gradient law on a checked gain set beside fixed gains and the MIT
   rule, and the paper's Eq. 10-11 as printed.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.reports import control_certificates
from gaavoid_cosim.reports.control_claims import claims_rows
from gaavoid_cosim.reports.control_common import (
    metrics_dict,
    png,
    replay_metrics,
    tracking_metrics,
)
from gaavoid_cosim.reports.control_robust import (
    RobustAnalysis,
    RobustReportConfig,
    analyse_robustness,
    verdict_lines,
    write_sections,
)
from gaavoid_cosim.reports.document import ReportDocument

__all__ = [
    "DEFAULT_OUT",
    "PHASE_TOLERANCE",
    "ROBUSTNESS_TOLERANCE",
    "ControlAnalysis",
    "ControlReportConfig",
    "RunPair",
    "SweepCell",
    "analyse_control",
    "gain_box_envelope",
    "median_final_gains",
    "command_line",
    "tracking_metrics",
    "write_control_report",
]

#: Default report directory (git-ignored).
DEFAULT_OUT = Path("analysis/reports/control")

#: Relative change of Ms, disk margin or gain margin that counts as a robustness cost.
ROBUSTNESS_TOLERANCE = 0.01

#: Loss of phase margin that counts as a robustness cost, deg.
PHASE_TOLERANCE = 5.0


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


@dataclass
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


@dataclass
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
    from gaavoid_cosim.experiments.runner import resolve_scenario, run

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
    scenario = resolve_scenario(rc.scenario)
    stack = rc.stack_config(scenario.run.frame_rate)
    if adaptive and scale != 1.0:
        eta = tuple(scale * x for x in stack.speed.learning_rates)
        stack = replace(stack, speed=replace(stack.speed, learning_rates=eta))
    if gains is not None and not adaptive:
        stack = replace(stack, speed=linear.with_gains(stack.speed, *gains))
    result = run(rc, controller=PaperController(stack))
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
    replay = {}
    for mode, stack in (("fixed", fstack), ("adaptive", astack)):
        rep = linear.replay_log(fixed.log, stack.speed, stack.steering)
        replay[mode] = replay_metrics(rep, h)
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


def _retune(config: ControlReportConfig, pairs: list[RunPair], ex: Any = None) -> None:
    """Run every seed once more with fixed gains at the median final adapted gains."""
    from gaavoid_cosim.experiments.executor import Executor

    gains = median_final_gains(pairs)
    tasks = [(config, p.seed, p.fixed.log, gains) for p in pairs]
    results = (ex or Executor()).imap(_retune_one, tasks)
    for p, (metrics, replay) in zip(pairs, results, strict=True):
        p.retuned = {"gains": list(gains), "metrics": metrics}
        p.replay["retuned"] = replay


def _sweep(config: ControlReportConfig, progress: bool = False, ex: Any = None) -> list[SweepCell]:
    from gaavoid_cosim.experiments.executor import Executor

    tasks = [
        (config, seed, period, scale if scale > 0 else None)
        for period in config.sweep_periods
        for scale in config.rate_scales
        for seed in config.sweep_seeds
    ]
    runs = (ex or Executor()).imap(_stack_run, tasks, progress="sweep" if progress else None)
    cells = []
    for period in config.sweep_periods:
        for scale in config.rate_scales:
            rows, worst, adapted, final = [], [], [], []
            for _seed in config.sweep_seeds:
                res, stack = next(runs)
                m = res.metrics()
                extra = tracking_metrics(res.log, stack.speed)
                rows.append((m.mean_abs_error, m.rmse, m.control_error_paper, extra["charge_rmse"]))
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
                worst.append(env.worst())
                adapted.append(env.worst(_adapted_or_all(env)))
                final.append(float(env.ms[-1]))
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


def analyse_control(
    config: ControlReportConfig | None = None, progress: bool = False
) -> ControlAnalysis:
    """Run the whole analysis (linear models, co-simulations, sweep).

    Parameters
    ----------
    config : ControlReportConfig, optional
        Settings; the defaults take about a minute and a half.
    progress : bool
        Print one line per stage to stderr.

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

    started = time.perf_counter()

    def say(text: str) -> None:
        # one line per stage, with the time since the start (information only: no result
        # depends on it)
        if progress:
            elapsed = time.perf_counter() - started
            print(f"[control report {elapsed:6.1f} s] {text}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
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
    ex = Executor(config.jobs)
    say(
        f"co-simulating seeds {config.seeds[0]}..{config.seeds[-1]} (fixed and adaptive; "
        f"{ex.describe()})"
    )
    pairs = list(ex.imap(_pair, [(config, seed) for seed in config.seeds]))
    if pairs:
        say("co-simulating the retuned fixed gains")
        _retune(config, pairs, ex)
    timings["pairs"] = time.perf_counter() - t2
    say("frozen-gain analysis over the MIT rule's gain box")
    box = gain_box_envelope(speed, config.nominal_speed, n_freq=max(200, config.n_freq // 2))
    frozen = _frozen(config, speed, pairs, box)
    t3 = time.perf_counter()
    say(
        f"sweep: {len(config.rate_scales)} rate scales x {len(config.sweep_periods)} periods "
        f"x {len(config.sweep_seeds)} seeds"
    )
    sweep = _sweep(config, progress, ex)
    timings["sweep"] = time.perf_counter() - t3
    verdict = _verdict(config, pairs, margins["discrete"], box)
    t4 = time.perf_counter()
    try:
        robust = analyse_robustness(config, speed, plant, pairs, say, ex)
    finally:
        ex.close()
    timings["robustness"] = time.perf_counter() - t4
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
    )


# ================================================================================= document


from gaavoid_cosim.reports.render import pct as _pct  # noqa: E402
from gaavoid_cosim.reports.render import sig as _f  # noqa: E402


def _db(x: float) -> str:
    return "inf" if not math.isfinite(x) else f"{20 * math.log10(x):.2f} dB"


# ================================================================================== figures


_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")


def _fig_step(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    st = an.step
    free = linear.limits_off(an.speed)
    lin = linear.linearise_casadi(an.config.step_speed)
    ax = axes[0]
    ax.plot(st.t, st.response, "k.", ms=4, label=f"co-simulation (FMU), step {st.dv:g} m/s")
    for name, kw, style in (
        ("discrete 30 Hz model", {}, "-"),
        ("discrete + 1 extra frame (wrong)", {"extra_delay": 1}, "--"),
        ("continuous model", {"continuous": True}, ":"),
    ):
        t, y = linear.step_response(linear.speed_loop(free, lin, **kw), float(st.t[-1]))
        ax.plot(t, y, style, lw=1.6, label=name)
    ax.set_xlim(0, min(3.0, st.t[-1]))
    ax.set_xlabel("time since the step (s)")
    ax.set_ylabel("speed change / step (-)")
    ax.set_title("Model validation: reference step, fixed gains")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    horizon = 3.0
    for i, (name, fz) in enumerate(an.frozen.items()):
        loop = fz["loop"]
        if not loop.stable:
            continue
        t, y = linear.step_response(loop, horizon)
        ax.step(
            t,
            y,
            where="post",
            color=_COLORS[i % len(_COLORS)],
            lw=1.6,
            label=f"{name}: Kp {fz['kp']:.3g}, Ki {fz['ki']:.3g}, Kd {fz['kd']:.3g}",
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed / step (-)")
    ax.set_title("Step overlay: fixed vs frozen adaptive gains (discrete loop)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return png(fig)


_PLOT_LOOPS = (
    ("adaptive, median final gains", _COLORS[2], "-"),
    ("adaptive, largest Ms after adapting", _COLORS[3], "-"),
    ("gain box, largest Ms", _COLORS[1], "-."),
)


def _loops_for_plots(an: ControlAnalysis) -> list[tuple[str, linear.SpeedLoop, str, str]]:
    out = [
        ("fixed, discrete 30 Hz", an.loops["discrete"], _COLORS[0], "-"),
        ("fixed, continuous", an.loops["continuous"], "#777777", ":"),
    ]
    for name, color, style in _PLOT_LOOPS:
        if name in an.frozen:
            out.append((name, an.frozen[name]["loop"], color, style))
    return out


def _fig_bode(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, (am, ap) = plt.subplots(2, 1, figsize=(9.5, 7), sharex=True)
    nyq = an.loops["discrete"].nyquist_frequency
    for name, loop, color, style in _loops_for_plots(an):
        w = np.logspace(-2, math.log10(nyq if loop.discrete else 1e3), 1500)
        if loop.discrete:
            w[-1] = nyq
        lv = loop.loop_response(w)
        m = linear.loop_margins(loop, an.config.n_freq)
        label = f"{name}: GM {_db(m.gain_margin)}, PM {m.phase_margin:.1f} deg"
        am.semilogx(w, 20 * np.log10(np.abs(lv)), style, color=color, label=label)
        ap.semilogx(w, np.degrees(np.unwrap(np.angle(lv))), style, color=color)
        if math.isfinite(m.gain_crossover):
            ap.plot(m.gain_crossover, -180 + m.phase_margin, "o", color=color)
            ap.vlines(m.gain_crossover, -180, -180 + m.phase_margin, color=color, lw=2)
        if math.isfinite(m.gain_margin):
            am.vlines(m.phase_crossover, -20 * math.log10(m.gain_margin), 0, color=color, lw=3)
            am.plot(m.phase_crossover, -20 * math.log10(m.gain_margin), "s", color=color)
    for ax in (am, ap):
        ax.axvline(nyq, color="k", lw=0.8, ls="--")
        ax.grid(alpha=0.3, which="both")
    am.axhline(0, color="k", lw=0.8)
    ap.axhline(-180, color="k", lw=0.8)
    am.set_ylabel("|L| (dB)")
    ap.set_ylabel("arg L (deg)")
    ap.set_xlabel("frequency (rad/s); dashed: Nyquist frequency pi/h")
    am.set_ylim(-30, 60)
    am.legend(fontsize=7.5)
    am.set_title(
        "Loop gain L = C P: gain margin (bar and square at the phase crossover), "
        "phase margin (bar and dot)",
        fontsize=10,
    )
    return png(fig)


def _fig_nyquist(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 7))
    th = np.linspace(0, 2 * np.pi, 400)
    for name, loop, color, style in _loops_for_plots(an):
        w = loop.frequency_grid(4000, 1e-2)
        lv = loop.loop_response(w)
        m = linear.loop_margins(loop, an.config.n_freq)
        ax.plot(lv.real, lv.imag, style, color=color, label=f"{name} (Ms {m.ms:.3f})")
        ax.plot(lv.real, -lv.imag, style, color=color, alpha=0.3)
        r = 1.0 / m.ms
        ax.plot(-1 + r * np.cos(th), r * np.sin(th), "--", color=color, lw=1, alpha=0.9)
    ax.plot([-1], [0], "k+", ms=12, mew=2)
    ax.set_xlim(-3, 1.5)
    ax.set_ylim(-2.5, 2.0)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(fontsize=7.5, loc="lower right")
    ax.set_title("Nyquist (0 < w <= pi/h; pale: mirror) with circles |1 + L| = 1/Ms", fontsize=10)
    return png(fig)


def _fig_gang(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    nyq = an.loops["discrete"].nyquist_frequency
    for name, loop, color, style in _loops_for_plots(an):
        w = np.logspace(-2, math.log10(nyq if loop.discrete else 1e3), 1200)
        if loop.discrete:
            w[-1] = nyq
        lv = loop.loop_response(w)
        p = loop.plant_response(w)
        c = loop.controller_response(w)
        s = 1 / (1 + lv)
        for ax, val, title in (
            (axes[0, 0], s, "S = 1/(1+L): reference -> error"),
            (axes[0, 1], lv * s, "T = L/(1+L): reference -> speed"),
            (axes[1, 0], p * s, "PS: load torque -> speed ((m/s)/(N.m))"),
            (axes[1, 1], c * s, "CS: reference / noise -> torque (N.m/(m/s))"),
        ):
            ax.loglog(w, np.abs(val), style, color=color, label=name)
            ax.set_title(title, fontsize=10)
    for ax in axes.flat:
        ax.axvline(nyq, color="k", lw=0.8, ls="--")
        ax.grid(alpha=0.3, which="both")
    for ax in axes[1]:
        ax.set_xlabel("frequency (rad/s)")
    axes[0, 0].legend(fontsize=7.5)
    fig.suptitle("Gang of four (magnitudes; dashed: Nyquist frequency)")
    return png(fig)


def _fig_gains(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    sp = an.speed
    for i, p in enumerate(an.pairs):
        log = p.adaptive.log
        for ax, k in zip(axes, ("kp", "ki", "kd"), strict=True):
            ax.plot(log["t"], log[k], color=_COLORS[i % len(_COLORS)], lw=1, label=f"seed {p.seed}")
    for ax, k, unit, fixed in zip(
        axes,
        ("Kp", "Ki", "Kd"),
        ("N.m.s/m", "N.m/m", "N.m.s2/m"),
        (sp.kp, sp.ki, sp.kd),
        strict=True,
    ):
        ax.axhline(fixed, color="k", ls="--", lw=1, label="fixed (Table 4)")
        ax.set_ylabel(f"{k} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=6)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("Adapted gains along the co-simulated runs")
    return png(fig)


def _fig_envelope(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    fm = an.margins["discrete"]
    for i, p in enumerate(an.pairs):
        env = p.envelope
        c = _COLORS[i % len(_COLORS)]
        axes[0].plot(env.t, env.ms, color=c, lw=1, label=f"seed {p.seed}")
        axes[1].plot(env.t, 20 * np.log10(env.gain_margin), color=c, lw=1)
        axes[2].plot(env.t, env.spectral_radius, color=c, lw=1)
    axes[0].axhline(fm.ms, color="k", ls="--", lw=1, label=f"fixed gains {fm.ms:.3f}")
    axes[1].axhline(fm.gain_margin_db, color="k", ls="--", lw=1)
    axes[2].axhline(fm.spectral_radius, color="k", ls="--", lw=1)
    axes[2].axhline(1.0, color="r", lw=0.8)
    axes[0].set_ylabel("Ms (-)")
    axes[1].set_ylabel("gain margin (dB)")
    axes[2].set_ylabel("spectral radius (-)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=6)
    axes[0].set_title("Frozen-gain envelope along the adaptive runs")
    return png(fig)


def _fig_nlsys(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    p = an.pairs[0]
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for mode, color in (("fixed", _COLORS[0]), ("adaptive", _COLORS[1])):
        log = getattr(p, mode).log
        rep = p.nlsys[mode]
        axes[0].plot(
            log["t"], log["v"], color=color, lw=2.5, alpha=0.4, label=f"{mode}: co-simulation"
        )
        axes[0].plot(rep.t, rep.v, "--", color=color, lw=1, label=f"{mode}: nlsys")
        if mode == "adaptive":
            axes[1].plot(
                log["t"], log["kp"], color=color, lw=2.5, alpha=0.4, label="Kp co-simulation"
            )
            axes[1].plot(rep.t, rep.kp, "--", color=color, lw=1, label="Kp nlsys")
    axes[0].plot(p.fixed.log["t"], p.fixed.log["v_ref"], "k:", lw=1, label="set point (fixed run)")
    axes[0].set_ylabel("speed (m/s)")
    axes[1].set_ylabel("Kp (N.m.s/m)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title(f"Nonlinear loop model (control.nlsys) vs co-simulation, seed {p.seed}")
    return png(fig)


def _fig_tracking(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    for ax, key, label in (
        (axes[0], "mean_abs_error", "mean |e| (m/s)"),
        (axes[1], "rmse", "RMSE (m/s)"),
        (axes[2], "charge_rmse", "RMSE, PID in charge (m/s)"),
    ):
        f = np.array([p.metrics["fixed"][key] for p in an.pairs], dtype=float)
        a = np.array([p.metrics["adaptive"][key] for p in an.pairs], dtype=float)
        ax.plot(f, a, "o", color=_COLORS[1])
        for p, x, y in zip(an.pairs, f, a, strict=True):
            ax.annotate(str(p.seed), (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        both = np.r_[f, a]
        both = both[np.isfinite(both)]
        if both.size:
            lo, hi = float(both.min()) * 0.9, float(both.max()) * 1.1
            ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_xlabel(f"fixed: {label}")
        ax.set_ylabel(f"adaptive: {label}")
        ax.grid(alpha=0.3)
    fig.suptitle("Co-simulated tracking error per seed (below the diagonal: adaptive lower)")
    return png(fig)


def _fig_sweep(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    fm = an.margins["discrete"]
    for i, period in enumerate(an.config.sweep_periods):
        cells = sorted((c for c in an.sweep if c.period == period), key=lambda c: c.scale)
        x = [c.scale for c in cells]
        col = _COLORS[i % len(_COLORS)]
        axes[0].plot(x, [c.mean_abs_error for c in cells], "o-", color=col, label=f"M = {period}")
        axes[0].plot(x, [c.charge_rmse for c in cells], "s--", color=col, ms=4)
        axes[1].plot(x, [c.ms_adapted_max for c in cells], "o-", color=col, label=f"M = {period}")
        axes[1].plot(x, [c.ms_final for c in cells], "s--", color=col, ms=4)
        axes[2].plot(
            x, [c.phase_margin_adapted_min for c in cells], "o-", color=col, label=f"M = {period}"
        )
    axes[1].axhline(fm.ms, color="k", ls=":", lw=1, label="fixed gains")
    axes[2].axhline(fm.phase_margin, color="k", ls=":", lw=1, label="fixed gains")
    axes[0].set_ylabel("mean |e| (solid), RMSE in charge (dashed), m/s")
    axes[1].set_ylabel("Ms: worst after adapting (solid), final (dashed)")
    axes[2].set_ylabel("PM after adapting, worst frame (deg)")
    for ax in axes:
        ax.set_xlabel("adaptation-rate scale (0 = fixed gains)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5)
    fig.suptitle("Sweep over the adaptation rates and the period M (means / worst over seeds)")
    return png(fig)


# ==================================================================================== writing


def _definitions(doc: ReportDocument, an: ControlAnalysis) -> None:
    c = an.config
    doc.h(2, "1. Metric definitions")
    doc.p(
        "Notation: frame period h = 1/30 s; speed v (m/s); set point r = |v_ref| (m/s); speed "
        "error e = r - v (m/s, the PID input); u = total drive torque of the four wheels (N.m, "
        "negative = brake); z = e^{j w h}. Loop L = C P, S = 1/(1+L), T = L/(1+L)."
    )
    doc.table(
        ["metric", "formula", "units", "scenario"],
        [
            [
                "a, b",
                "a = df/dv, b = df/du at f(v0, u0) = 0",
                "1/s, (m/s^2)/(N.m)",
                "plant linearised at v0 (CasADi Jacobian; FMU directional derivatives)",
            ],
            [
                "a_d, b_d",
                "a_d = e^{a h}, b_d = b (e^{a h} - 1)/a (ZOH)",
                "-, (m/s)/(N.m)",
                "one frame, torque held",
            ],
            [
                "closed-loop poles, spectral radius rho",
                "roots of den_L + num_L; rho = max |z_i|",
                "-",
                "frozen LTI loop; stable iff rho < 1",
            ],
            [
                "gain margin GM",
                "1/|L| at arg L = -180 deg (incl. z = -1); also 20 log10 GM",
                "factor, dB",
                "frozen loop; cross-checked with 1/|L(-1)| and a gain scan",
            ],
            [
                "phase margin PM, crossover w_gc",
                "180 deg - |arg L| at |L| = 1",
                "deg, rad/s",
                "frozen loop",
            ],
            ["Ms, Mt", "max_w |S|, max_w |T| over 0 < w <= pi/h", "-", "frozen loop"],
            [
                "disk margin alpha (skew 0)",
                "alpha = 1/max_w |S - 1/2|; gain range "
                "((2-alpha)/(2+alpha), (2+alpha)/(2-alpha)), phase 2 atan(alpha/2)",
                "-, factor, deg",
                "frozen loop",
            ],
            ["bandwidth w_B", "lowest w with |T| = |T(1)| 10^(-3/20)", "rad/s", "frozen loop"],
            [
                "rise / settling time, overshoot",
                "10-90 %; last entry into the 2 % band; peak above final",
                "s, s, %",
                f"unit reference step, linear loop, {c.step_horizon:g} s",
            ],
            [
                "IAE, ISE, ITAE (step)",
                "sum |e_k| h, sum e_k^2 h, sum t_k |e_k| h",
                "m, m^2/s, m.s",
                "per 1 m/s reference step, linear loop",
            ],
            [
                "IAE, ISE (run)",
                "sum |e_k| h, sum e_k^2 h over the logged frames",
                "m, m^2/s",
                f"co-simulation, scenario {c.scenario!r}, M = {c.period}",
            ],
            [
                "mean |e|, RMSE",
                "mean_k |e_k|, sqrt(mean_k e_k^2) over all frames",
                "m/s",
                "co-simulation (what the run really tracked)",
            ],
            [
                "RMSE, PID in charge",
                "RMSE over frames with the steering brake idle and the torque inside its limits",
                "m/s",
                "co-simulation",
            ],
            [
                "control error (paper Eq. 10)",
                "mean |(r_{k-1} - v_k)/e_{k-1}|, |e_{k-1}| >= 0.05 m/s",
                "-",
                "co-simulation (gaavoid_cosim.experiments.metrics)",
            ],
            [
                "frozen-gain envelope",
                "the above per frame with that frame's gains and the plant "
                f"at clip(v_k, {c.speed_band[0]:g}, {c.speed_band[1]:g}) m/s",
                "per frame",
                "along each adaptive co-simulation",
            ],
            [
                "replay IAE",
                "IAE of the nlsys loop driven by the fixed run's set points and brake flags",
                "m",
                "same reference for both controllers",
            ],
            [
                "largest linear step",
                "(u_max - u0) / max_k y_u(k), y_u the step response of CS (first frame "
                "Kp + Ki h + Kd/(T_f + h))",
                "m/s",
                "linear loop; beyond it the torque saturates",
            ],
            [
                "circle criterion (sector [k1, 1], k1 > 0)",
                "nominal loop stable and L(e^{jwh}) outside the disk on [-1/k1, -1]; Re L > -1 "
                "for all w: passes for every k1 > 0 (never for k1 = 0: integrator)",
                "-",
                "saturation as a sector nonlinearity, PID linear; regional (commands up to "
                "1/k1 times the headroom), no region of attraction computed",
            ],
            [
                "describing-function limit cycle",
                "L(e^{jwh}) = -1/N(A), N the saturation's describing function",
                "rad/s, N.m",
                "symmetric saturation at the smaller torque headroom",
            ],
            [
                "worst case over a box",
                "max Ms, min GM, min PM, max rho over every grid point of the box",
                "-, factor, deg, -",
                "plant box: mass, wheel radius, losses, latency at 30 Hz; full box: also "
                "frame rate and T_f",
            ],
            [
                "noise to torque",
                "|C(-1)|; ||CS||_2 = sqrt(sum of the squared impulse response)",
                "N.m per m/s",
                "nominal plant, white speed-measurement noise",
            ],
            [
                "Lyapunov decay rho",
                "V = x' P x with A_i' P A_i <= rho^2 P at every vertex (cvxpy LMI); time "
                "constant -h/ln rho; transient growth <= sqrt(cond P)",
                "per frame; s; factor",
                "gain set Theta x the plant's input gain b, one P per grid point of (loss "
                "pole, latency)",
            ],
        ],
    )


def _verdict_section(doc: ReportDocument, an: ControlAnalysis) -> None:
    v = an.verdict
    doc.h(2, "2. Verdict")
    if not v:
        doc.p("No co-simulated runs: no verdict.")
        return
    env, fx, box = v["envelope"], v["fixed"], v["gain_box"]
    seeds = v["seeds"]

    def cmp(d: dict[str, Any], unit: str, digits: int = 4) -> str:
        return (
            f"fixed {_f(d['fixed_mean'], digits)}{unit} vs adaptive "
            f"{_f(d['adaptive_mean'], digits)}{unit} ({_pct(d['relative_change'])}; adaptive "
            f"lower in {d['adaptive_lower']}/{d['pairs']} seeds, sign test p = "
            f"{_f(d['sign_test_p'], 2)})"
        )

    stable_text = (
        "every frozen loop stable" if v["all_frozen_stable"] else "SOME FROZEN LOOP UNSTABLE"
    )
    ms_at = tuple(round(x, 3) for x in box["ms_at"])
    sp = an.speed
    kd_down = sum(1 for p in an.pairs if p.envelope.kd[-1] < sp.kd)
    kp_top = sum(1 for p in an.pairs if p.envelope.kp[-1] >= 0.95 * sp.kp_bounds[1])
    doc.p(f"**{v['summary']}**")
    doc.p(
        f"Scenario `{an.config.scenario}`, M = {an.config.period}, seeds {seeds[0]}..{seeds[-1]} "
        f"(n = {len(seeds)}), each run once with fixed and once with adaptive gains; the 30 Hz "
        "loop exactly as co-simulated (FMU plant, one frame per step)."
    )
    doc.items(
        [
            "Controller alone, same set points and brake flags for both (nlsys replay of the "
            "fixed runs; the nlsys model reproduces the co-simulation, see section 6): IAE "
            + cmp(v["replay_iae"], " m")
            + "; RMSE "
            + cmp(v["replay_rmse"], " m/s")
            + ".",
            "Co-simulated, frames with the PID in charge (no steering brake, torque inside its "
            "limits): RMSE " + cmp(v["charge_rmse"], " m/s") + ".",
            "Co-simulated, whole runs (start from rest, steering brake and the planner's "
            "reaction to the robot included): mean |e| "
            + cmp(v["mean_abs_error"], " m/s")
            + "; RMSE "
            + cmp(v["rmse"], " m/s")
            + "; IAE "
            + cmp(v["iae"], " m", 3)
            + ".",
            "Paper's control error (Eq. 10 ratio): "
            + cmp(v["control_error_paper"], "")
            + "; the paper reports 0.35569 vs 0.29003 (-18.5 %). At 30 Hz the error changes "
            "little from one frame to the next, so the ratio sits near 1 for both.",
            f"Robustness, fixed gains (discrete 30 Hz loop): Ms {_f(fx['ms'], 4)}, GM "
            f"{_f(fx['gain_margin'], 4)} ({_db(fx['gain_margin'])}), PM {_f(fx['phase_margin'], 4)}"
            f" deg, disk margin {_f(fx['disk_margin'], 4)}, spectral radius "
            f"{_f(fx['spectral_radius'], 6)}.",
            f"Robustness, adaptive frozen-gain envelope over {env['frames']} frames: worst Ms "
            f"{_f(env['ms_max'], 4)} (median {_f(env['ms_median'], 4)}; "
            f"{100 * env['frames_ms_above_fixed']:.1f} % of frames above the fixed Ms), worst GM "
            f"{_f(env['gain_margin_min'], 4)} ({_db(env['gain_margin_min'])}), worst PM "
            f"{_f(env['phase_margin_min'], 4)} deg, worst disk margin "
            f"{_f(env['disk_margin_min'], 4)}, largest spectral radius "
            f"{_f(env['spectral_radius_max'], 6)} ({stable_text}). Over the frames whose gains "
            f"had moved: worst Ms {_f(env['adapted_ms_max'], 4)}, worst GM "
            f"{_f(env['adapted_gain_margin_min'], 4)}; median Ms at the final gains "
            f"{_f(env['final_ms_median'], 4)}. The worst values of the envelope are those of the "
            "first frames, which still carry the Table-4 gains.",
            f"What the bounds would allow: over a {box['points']}^3 grid of the gain box, Ms "
            f"reaches {_f(box['ms'], 4)} at (Kp, Ki, Kd) = {ms_at}, GM falls to "
            f"{_f(box['gain_margin'], 4)}, PM to {_f(box['phase_margin'], 4)} deg "
            f"({'all stable' if box['all_stable'] else 'some unstable'}). Kd ended below its "
            f"initial value in {kd_down}/{len(an.pairs)} runs and Kp at or near its upper bound "
            f"(within 5 %) in {kp_top}/{len(an.pairs)}; lowering Kd is what keeps the 30 Hz loop "
            "away from the worst corner, and nothing in the MIT rule guarantees that direction.",
            *_retuned_lines(an),
            f"Rule: a robustness cost is declared when, over the envelope, Ms rises or the disk "
            f"or gain margin falls by more than {100 * ROBUSTNESS_TOLERANCE:g} % against the fixed "
            f"loop, the phase margin falls by more than {PHASE_TOLERANCE:g} deg, or a frozen loop "
            "is unstable. Better tracking is declared when, with the same set points, the IAE "
            "and the in-charge RMSE are lower on average and in most seeds. These robustness "
            "numbers are for the nominal plant; the plant box follows.",
            *(verdict_lines(an.robust) if an.robust is not None else []),
        ]
    )


def _load_text(an: ControlAnalysis) -> str:
    """The slow pole's time constant and the error a 1 N.m load leaves, for the text."""
    rho = an.margins["discrete"].spectral_radius
    tau = -an.speed.sample_time / math.log(rho) if 0 < rho < 1 else math.nan
    load = an.robust.load if an.robust is not None else {}
    if not load:
        return f"time constant {tau:.3g} s"
    err = ", ".join(f"{x['error']:.3g} m/s after {x['t']:g} s" for x in load["points"])
    return (
        f"time constant {tau:.3g} s; a 1 N.m load torque leaves a speed error of {err} "
        f"(python-control step of PS; the state-space recursion agrees to "
        f"{load['cross_check']:.1e} m/s"
    )


def _retuned_lines(an: ControlAnalysis) -> list[str]:
    rt = an.verdict.get("retuned")
    if not rt:
        return []
    kp, ki, kd = rt["gains"]
    fz = an.frozen.get("adaptive, median final gains", {}).get("margins", {})

    def side(d: dict[str, Any], unit: str) -> str:
        return (
            f"retuned {_f(d['fixed_mean'], 4)}{unit} vs adaptive {_f(d['adaptive_mean'], 4)}{unit}"
            f" ({_pct(d['adaptive_mean'] / d['fixed_mean'] - 1.0)} for the adaptive law; lower in "
            f"{d['adaptive_lower']}/{d['pairs']} seeds)"
        )

    return [
        f"Fixed PID retuned to the median final adapted gains (Kp {kp:.3g}, Ki {ki:.3g}, Kd "
        f"{kd:.3g}; frozen Ms {_f(fz.get('ms', math.nan), 4)}, GM "
        f"{_f(fz.get('gain_margin', math.nan), 4)}): replay IAE "
        + side(rt["replay_iae"], " m")
        + "; co-simulated RMSE in charge "
        + side(rt["charge_rmse"], " m/s")
        + "; whole-run mean |e| "
        + side(rt["mean_abs_error"], " m/s")
        + ". This separates what the adaptation finds (better fixed gains) from what "
        "adapting during the run adds.",
    ]


def _build_doc(an: ControlAnalysis) -> ReportDocument:
    c = an.config
    sp = an.speed
    doc = ReportDocument()
    doc.h(1, "Speed loop: fixed versus adaptive PID gains (python-control analysis)")
    doc.p(
        f"Produced by `{an.command or 'gaavoid report control'}`; python-control "
        f"{_version('control')}, numpy {np.__version__}. Speed PID: Kp {sp.kp:g}, Ki {sp.ki:g}, "
        f"Kd {sp.kd:g} (Table 4), T_f {sp.derivative_time_constant:g} s, h = "
        f"{sp.sample_time:.6g} s, torque limits [{sp.u_min:g}, {sp.u_max:g}] N.m, adaptation "
        f"rates {tuple(sp.learning_rates)}, gain bounds Kp {sp.kp_bounds}, Ki {sp.ki_bounds}, "
        f"Kd {sp.kd_bounds}. Total time {an.timings.get('total', math.nan):.1f} s."
    )
    doc.h(2, "Claims and their methods")
    doc.p(
        "Every claim of this report, the domain it holds on (gains, plant, frame rate and "
        "latency, input sizes) and how it was obtained: proof (an argument over the whole "
        "domain), certified numerical bound (a solver's answer rechecked independently, valid "
        "at the stated grid points only), computed (exact on the linear model), measurement "
        "(observed on a grid, samples or seeds; nothing is bounded between them), "
        "approximation. No sentence below states more than its row."
    )
    doc.table(["claim", "domain", "method", "section"], claims_rows(an))
    if an.robust is not None and an.robust.certificate.get("lyapunov") is None:
        doc.p(
            "cvxpy is not installed: the LMI certificate of section 10 and the LMI column of "
            "its other-frame-rate table are skipped (pip install 'gaavoid-cosim[lmi]')."
        )
    _definitions(doc, an)
    _verdict_section(doc, an)

    # linearisation
    doc.h(2, "3. Linearisation of the speed dynamics")
    doc.p(
        "The speed equation m_eff dv/dt = u/r_w - c_rr m g tanh(v/v_eps) - b_v v is affine in u; "
        "its slope in v only departs from -b_v/m_eff where tanh(v/v_eps) bends, far below 0.5 m/s. "
        "So the linear plant is the same over the whole operating band; the CasADi Jacobian and "
        "the FMU's directional derivatives agree to rounding."
    )
    doc.table(
        [
            "v0 (m/s)",
            "u0 (N.m)",
            "a CasADi (1/s)",
            "a FMU (1/s)",
            "b CasADi",
            "b FMU",
            "a_d",
            "b_d ((m/s)/(N.m))",
            "max rel. diff",
        ],
        [
            [
                _f(r["v0"]),
                _f(r["u0_casadi"], 6),
                _f(r["a_casadi"], 8),
                _f(r["a_fmu"], 8),
                _f(r["b_casadi"], 6),
                _f(r["b_fmu"], 6),
                _f(r["ad"], 8),
                _f(r["bd"], 6),
                f"{r['max_rel_diff']:.1e}",
            ]
            for r in an.linearisation
        ],
    )

    # loop models
    doc.h(2, "4. Loop models and their validation")
    doc.p(
        "Timing: row k of the log holds v_k at t_k; the PID computes u_k from v_k in the same "
        "frame and the plant holds u_k over [t_k, t_k + h). Thus u_k first shows in v_{k+1}: the "
        "one frame of delay of the co-simulation IS the ZOH plant's own z^-1, "
        "P(z) = b_d/(z - a_d), and L(z) = C(z) P(z) with no further delay. The PID is "
        "pid_discrete_coefficients (backward-rectangle integral, backward-Euler derivative filter "
        f"T_f = {sp.derivative_time_constant:g} s), limits off. The continuous model uses "
        "C(s) = Kp + Ki/s + Kd s/(T_f s + 1) and no delay."
    )
    st = an.step
    doc.p(
        f"Validation: two co-simulations (master loop, FMU) of the speed PID alone, set point "
        f"{st.v0:g} m/s, one with a step of {st.dv:g} m/s at t = {st.t_step:g} s; their "
        "difference over the step is the loop's step response (the plant is affine above "
        f"~0.3 m/s). Largest |co-simulation - model| of the normalised response over "
        f"{st.t[-1]:.1f} s (tolerance {c.step_tolerance:g}):"
    )
    doc.table(
        ["model", "max |error|", "within tolerance"],
        [
            [k, f"{v:.2e}", "yes" if v <= c.step_tolerance else "no"]
            for k, v in an.step_errors.items()
        ],
    )
    doc.figure(
        "step",
        _fig_step(an),
        "Left: the co-simulated step against the three loop models. Right: step "
        "responses of the discrete loop with the fixed gains and with frozen adaptive "
        "gains (see section 6).",
    )

    # fixed gains
    doc.h(2, "5. Fixed gains (Table 4)")
    poles = an.margins["discrete"].poles
    doc.p(
        "Poles first: discrete closed-loop poles "
        + ", ".join(f"{abs(p):.6f}" if abs(p.imag) < 1e-12 else f"{p:.4f}" for p in poles)
        + f" (spectral radius {an.margins['discrete'].spectral_radius:.6f} < 1: stable). The "
        "slowest pole sits next to the PI zero (Kp/Ki = "
        f"{sp.kp / sp.ki if sp.ki else math.inf:.3g} s): the integral action is nearly inert, "
        + _load_text(an)
        + ")."
    )
    names = list(an.loops)
    rows = []

    def row(label, fun):
        rows.append([label] + [fun(k) for k in names])

    mg = an.margins
    row("stable", lambda k: "yes" if mg[k].stable else "NO")
    row("spectral radius (discrete) / max Re pole (1/s)", lambda k: _f(mg[k].spectral_radius, 6))
    row("gain margin (factor)", lambda k: _f(mg[k].gain_margin, 4))
    row("gain margin (dB)", lambda k: _db(mg[k].gain_margin))
    row("phase crossover (rad/s)", lambda k: _f(mg[k].phase_crossover, 4))
    row("phase margin (deg)", lambda k: _f(mg[k].phase_margin, 4))
    row("gain crossover (rad/s)", lambda k: _f(mg[k].gain_crossover, 4))
    row("Ms", lambda k: _f(mg[k].ms, 4))
    row("Ms at (rad/s)", lambda k: _f(mg[k].ms_frequency, 4))
    row("Mt", lambda k: _f(mg[k].mt, 4))
    row("disk margin alpha", lambda k: _f(mg[k].disk_margin, 4))
    row("disk gain margin (factor)", lambda k: _f(mg[k].disk_gain_margin, 4))
    row("disk phase margin (deg)", lambda k: _f(mg[k].disk_phase_margin, 4))
    row("bandwidth -3 dB of T (rad/s)", lambda k: _f(mg[k].bandwidth, 4))
    row("sensitivity bandwidth (rad/s)", lambda k: _f(mg[k].sensitivity_bandwidth, 4))
    sm = an.step_metrics
    row("rise time 10-90 % (s)", lambda k: _f(sm[k].rise_time, 4) if k in sm else "n/a")
    row("settling time 2 % (s)", lambda k: _f(sm[k].settling_time, 4) if k in sm else "n/a")
    row("overshoot (%)", lambda k: _f(sm[k].overshoot, 4) if k in sm else "n/a")
    row("IAE per 1 m/s step (m)", lambda k: _f(sm[k].iae, 4) if k in sm else "n/a")
    row("ISE per 1 m/s step (m^2/s)", lambda k: _f(sm[k].ise, 4) if k in sm else "n/a")
    row("ITAE per 1 m/s step (m.s)", lambda k: _f(sm[k].itae, 4) if k in sm else "n/a")
    doc.table(
        ["fixed gains, v0 = " + f"{c.nominal_speed:g} m/s"] + [an.loops[k].label for k in names],
        rows,
    )
    doc.p(
        "The continuous model flatters the loop: no phase crossover (infinite gain margin) and "
        "Ms = 1, where the loop as it runs at 30 Hz has a finite gain margin at the Nyquist "
        "frequency and Ms > 1. The extra-frame model (not how the co-simulation runs, see "
        "section 4) shows what one more frame of latency would cost."
    )
    doc.h(3, "Cross-check of the margins")
    pcd = an.python_control
    cross = []
    for k in names:
        if not an.loops[k].discrete:
            continue
        kmin, kmax = an.gain_limits.get(k, (math.nan, math.nan))
        cross.append(
            [
                an.loops[k].label,
                _f(mg[k].gain_margin, 6),
                _f(an.nyquist_gm.get(k, math.nan), 6),
                _f(kmax, 6),
                f"{_f(pcd[k].gain_margin, 4)} at {_f(pcd[k].phase_crossover, 4)} rad/s",
                f"{_f(mg[k].phase_margin, 5)} / {_f(pcd[k].phase_margin, 5)}",
                f"{_f(mg[k].ms, 5)} / {_f(1 / pcd[k].stability_margin, 5)}",
                f"{_f(mg[k].disk_margin, 5)} / {_f(pcd[k].disk_margin, 5)}",
                _f(pcd[k].bandwidth) if math.isfinite(pcd[k].bandwidth) else "raised",
            ]
        )
    doc.table(
        [
            "loop",
            "GM (this module)",
            "1/|L(-1)|",
            "gain scan: k_max",
            "python-control GM",
            "PM here / p-c (deg)",
            "Ms here / p-c",
            "disk alpha here / p-c",
            "p-c bandwidth",
        ],
        cross,
    )
    doc.p(
        "python-control 0.10.2's discrete stability_margins puts a phase crossover at w = 0 "
        "(where the integrator makes |L| infinite) and reports a gain margin near 0; its bandwidth "
        "evaluates the discrete T at z = j w and fails. Its phase margin, stability margin (1/Ms) "
        "and disk margin agree with the independent numbers. Every gain margin in this report is "
        "this module's, confirmed by 1/|L(-1)| and by the root scan of den_L + k num_L."
    )
    doc.h(3, "Over the operating band")
    doc.table(
        [
            "v0 (m/s)",
            "spectral radius",
            "GM",
            "PM (deg)",
            "Ms",
            "Mt",
            "disk alpha",
            "bandwidth (rad/s)",
        ],
        [
            [
                _f(r["v0"]),
                _f(r["spectral_radius"], 7),
                _f(r["gain_margin"], 5),
                _f(r["phase_margin"], 5),
                _f(r["ms"], 5),
                _f(r["mt"], 5),
                _f(r["disk_margin"], 5),
                _f(r["bandwidth"], 5),
            ]
            for r in an.margins_by_speed
        ],
    )
    doc.figure(
        "bode",
        _fig_bode(an),
        "Bode plot of L: fixed gains (discrete and continuous) and "
        "frozen adaptive gains, with the gain margin (vertical bar at the phase crossover) "
        "and the phase margin (bar at the gain crossover).",
    )
    doc.figure("nyquist", _fig_nyquist(an), "Nyquist plot of L with the circles |1 + L| = 1/Ms.")
    doc.figure("gang_of_four", _fig_gang(an), "Gang of four: S, T, PS, CS.")

    # adaptive
    doc.h(2, "6. Adaptive gains")
    if an.pairs:
        doc.p(
            f"Each seed is run twice through the full stack (GA planner, reference filter "
            f"M = {c.period}, speed PID, steering with the brake rule, FMU plant): fixed gains and "
            "the MIT rule. The gains used in each frame are logged; the frozen-gain envelope "
            "analyses the discrete loop with each frame's gains."
        )
        doc.figure("gains", _fig_gains(an), "Adapted gains vs time (dashed: Table 4).")
        doc.figure(
            "envelope",
            _fig_envelope(an),
            "Ms, gain margin and spectral radius of the "
            "frozen-gain loop along each adaptive run (dashed: fixed gains).",
        )
        per_seed = []
        for p in an.pairs:
            env = p.envelope
            w_all, w_ad = env.worst(), env.worst(_adapted_or_all(env))
            per_seed.append(
                [
                    p.seed,
                    len(env),
                    f"{env.kp.min():.3g}-{env.kp.max():.3g}",
                    f"{env.ki.min():.3g}-{env.ki.max():.3g}",
                    f"{env.kd.min():.3g}-{env.kd.max():.3g}",
                    _f(w_all["ms_max"], 4),
                    _f(w_ad["ms_max"], 4),
                    _f(float(env.ms[-1]), 4),
                    _f(w_all["gain_margin_min"], 4),
                    _f(w_all["phase_margin_min"], 4),
                    _f(w_all["spectral_radius_max"], 6),
                    f"{p.nlsys_error['fixed']['v']:.1e} / {p.nlsys_error['adaptive']['v']:.1e}",
                    f"{p.nlsys_error['adaptive']['kp']:.1e}",
                ]
            )
        doc.table(
            [
                "seed",
                "frames",
                "Kp range",
                "Ki range",
                "Kd range",
                "worst Ms",
                "worst Ms after adapting",
                "final Ms",
                "worst GM",
                "worst PM (deg)",
                "max rho",
                "nlsys |dv| fixed / adaptive (m/s)",
                "nlsys |dKp|",
            ],
            per_seed,
        )
        box = an.gain_box
        box_text = (
            "every loop of the grid stable" if box["all_stable"] else "UNSTABLE loops in the box"
        )
        doc.p(
            f"The gain box the adaptation may roam (Kp {sp.kp_bounds}, Ki {sp.ki_bounds}, Kd "
            f"{sp.kd_bounds}; {box['points']} points per gain, {box['loops']} frozen loops): "
            f"worst Ms {_f(box['ms'], 4)} at {tuple(round(x, 3) for x in box['ms_at'])}, worst "
            f"GM {_f(box['gain_margin'], 4)} at {tuple(round(x, 3) for x in box['gain_margin_at'])}"
            f", worst PM {_f(box['phase_margin'], 4)} deg at "
            f"{tuple(round(x, 3) for x in box['phase_margin_at'])}, worst disk margin "
            f"{_f(box['disk_margin'], 4)}, largest spectral radius "
            f"{_f(box['spectral_radius'], 6)} ({box_text})."
        )
        doc.p("Frozen loops named in the plots (discrete, plant at the nominal speed):")
        doc.table(
            [
                "loop",
                "Kp",
                "Ki",
                "Kd",
                "from",
                "Ms",
                "GM",
                "PM (deg)",
                "disk alpha",
                "rho",
                "rise (s)",
                "settle (s)",
                "IAE/1 m/s (m)",
            ],
            [
                [
                    name,
                    _f(fz["kp"], 4),
                    _f(fz["ki"], 4),
                    _f(fz["kd"], 4),
                    fz["where"],
                    _f(fz["margins"]["ms"], 4),
                    _f(fz["margins"]["gain_margin"], 4),
                    _f(fz["margins"]["phase_margin"], 4),
                    _f(fz["margins"]["disk_margin"], 4),
                    _f(fz["margins"]["spectral_radius"], 6),
                    _f(fz["step"]["rise_time"], 3) if fz["step"] else "unstable",
                    _f(fz["step"]["settling_time"], 3) if fz["step"] else "unstable",
                    _f(fz["step"]["iae"], 4) if fz["step"] else "unstable",
                ]
                for name, fz in an.frozen.items()
            ],
        )
        doc.figure(
            "nlsys",
            _fig_nlsys(an),
            "The nonlinear loop model with the adaptation law "
            "as states (control.nlsys), driven by the logged set points and steering-brake "
            "flags, against the co-simulation.",
        )
        doc.h(3, "Tracking error, co-simulated")
        keys = (
            ("mean_abs_error", "mean |e| (m/s)"),
            ("rmse", "RMSE (m/s)"),
            ("iae", "IAE (m)"),
            ("ise", "ISE (m^2/s)"),
            ("charge_rmse", "RMSE in charge (m/s)"),
            ("control_error_paper", "Eq. 10 error"),
            ("travel_time", "travel time (s)"),
            ("collisions", "collisions"),
        )
        rows = []
        for p in an.pairs:
            for mode in ("fixed", "adaptive", "retuned"):
                if mode == "retuned" and not p.retuned:
                    continue
                m = p.retuned["metrics"] if mode == "retuned" else p.metrics[mode]
                rows.append([f"{p.seed} {mode}"] + [_f(float(m[k]), 4) for k, _ in keys])
        doc.table(["seed, gains"] + [label for _, label in keys], rows)
        doc.figure(
            "tracking", _fig_tracking(an), "Tracking error per seed, adaptive against fixed."
        )
        doc.p(
            "'retuned': the stack with fixed gains at the median final adapted gains "
            "(a third co-simulation per seed)."
        )
        doc.h(3, "Same reference for both controllers (nlsys replay)")
        doc.table(
            [
                "seed",
                "IAE fixed (m)",
                "IAE adaptive (m)",
                "IAE retuned (m)",
                "RMSE fixed (m/s)",
                "RMSE adaptive (m/s)",
                "RMSE retuned (m/s)",
            ],
            [
                [
                    p.seed,
                    _f(p.replay["fixed"]["iae"], 4),
                    _f(p.replay["adaptive"]["iae"], 4),
                    _f(p.replay.get("retuned", {}).get("iae", math.nan), 4),
                    _f(p.replay["fixed"]["rmse"], 4),
                    _f(p.replay["adaptive"]["rmse"], 4),
                    _f(p.replay.get("retuned", {}).get("rmse", math.nan), 4),
                ]
                for p in an.pairs
            ],
        )
    else:
        doc.p("No seeds were run.")

    # sweep
    doc.h(2, "7. Sweep: adaptation rates and period M")
    if an.sweep:
        doc.p(
            f"Rates scaled from the default {tuple(sp.learning_rates)} (scale 0 = fixed gains); "
            f"seeds {list(c.sweep_seeds)} per cell; tracking numbers are means over the cell's "
            "runs; 'after adapting' is the worst frame, over the cell's runs, among the frames "
            "whose gains had left Table 4 (all frames for fixed gains); 'final Ms' is the mean "
            "over runs of the last frame's Ms."
        )
        doc.table(
            [
                "M",
                "rate scale",
                "runs",
                "mean |e| (m/s)",
                "RMSE (m/s)",
                "RMSE in charge (m/s)",
                "Eq. 10 error",
                "worst Ms after adapting",
                "final Ms",
                "worst PM after adapting (deg)",
                "worst GM (all frames)",
                "max rho",
            ],
            [
                [
                    cell.period,
                    _f(cell.scale),
                    cell.runs,
                    _f(cell.mean_abs_error, 4),
                    _f(cell.rmse, 4),
                    _f(cell.charge_rmse, 4),
                    _f(cell.control_error_paper, 4),
                    _f(cell.ms_adapted_max, 4),
                    _f(cell.ms_final, 4),
                    _f(cell.phase_margin_adapted_min, 4),
                    _f(cell.gain_margin_min, 4),
                    _f(cell.spectral_radius_max, 6),
                ]
                for cell in an.sweep
            ],
        )
        doc.figure("sweep", _fig_sweep(an), "Sweep over the adaptation-rate scale and M.")

    caveat = write_sections(doc, an.robust, sp, 8) if an.robust is not None else 8
    caveat = control_certificates.write_sections(doc, an, caveat)
    doc.h(2, f"{caveat}. Caveats")
    doc.items(
        [
            "A frozen-gain envelope is a necessary check, not a proof: a loop whose gains move "
            "can misbehave although every frozen loop is stable. The nlsys model, which carries "
            "the adaptation law as states and reproduces the co-simulation, is the time-varying "
            "check; the co-simulation is the final word.",
            "Frames in which the torque saturates or the steering brake overrides the drive are "
            "part of every run; there the loop is not the linear one (the envelope still shows "
            "the frozen gains' linear loop).",
            "Tracking errors of the runs include the start from rest (torque at its limit) and "
            "the steering brake; 'RMSE in charge' leaves those frames out.",
            "Fixed and adaptive runs of one seed see different references after their first "
            "difference (the planner reacts to the robot); the nlsys replay gives both the same.",
            "Not covered by this report: a Lyapunov function for the projected law's gain "
            "box Theta over the continuum with the saturation (the Theta certificate holds "
            "at grid points, unsaturated; the certificates section covers fixed gains), and a "
            "comparison free of confounds (fixed-gain arms at the projected start and at each "
            "law's final gains, a fixed PID tuned over the box).",
        ]
    )
    return doc


def _version(pkg: str) -> str:
    try:
        from importlib.metadata import version

        return version(pkg)
    except Exception:  # noqa: BLE001
        return "unknown"


def write_control_report(an: ControlAnalysis, out_dir: str | Path = DEFAULT_OUT) -> dict[str, Path]:
    """Write ``report.html``, ``report.md``, ``figures/*.png`` and ``numbers.json``.

    Parameters
    ----------
    an : ControlAnalysis
        From :func:`analyse_control`.
    out_dir : path
        Report directory (created).

    Returns
    -------
    dict
        Paths by kind: ``html``, ``markdown``, ``numbers``, ``figures``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from gaavoid_cosim.experiments.outfolder import written

    out = Path(out_dir)
    doc = _build_doc(an)
    doc.write(out, "Speed loop: fixed versus adaptive PID gains")
    with written(out / "numbers.json") as tmp:
        tmp.write_text(json.dumps(an.numbers(), indent=2) + "\n", encoding="utf-8")
    return {
        "html": out / "report.html",
        "markdown": out / "report.md",
        "numbers": out / "numbers.json",
        "figures": out / "figures",
    }


# ============================================================================= command line


def command_line(config: ControlReportConfig, out: str | Path) -> str:
    """The ``gaavoid report control`` command that reproduces ``config`` (when it can)."""
    parts = ["gaavoid report control", f"--out {out}", f"--seeds {len(config.seeds)}"]
    first = config.seeds[0]
    block = tuple(range(first, first + len(config.seeds)))
    sweep_block = tuple(range(first, first + len(config.sweep_seeds)))
    if config.seeds != block or config.sweep_seeds != sweep_block:
        parts[-1] = f"(seeds {list(config.seeds)}, sweep seeds {list(config.sweep_seeds)})"
    elif first:
        parts.append(f"--first-seed {first}")
    if config.duration is not None:
        parts.append(f"--duration {config.duration:g}")
    parts.append(f"--period {config.period}")
    parts.append(f"--sweep-seeds {len(config.sweep_seeds)}")
    parts.append("--rate-scales " + ",".join(f"{x:g}" for x in config.rate_scales))
    parts.append("--periods " + ",".join(str(x) for x in config.sweep_periods))
    if config.plant:
        parts.append(f"--plant {config.plant}")
    if config.scenario != "paper":
        parts.append(f"--scenario {config.scenario}")
    return " ".join(parts)
