"""The control report's comparison without confounds: fixed-gain arms and the robust fixed PID.

Renders :class:`~gaavoid_cosim.studies.control_baseline.BaselineComparison`
(computed by :func:`gaavoid_cosim.studies.control.analyse_control`): one section,
its lines of the verdict and its rows of the claims table.
"""

from __future__ import annotations

import math
from typing import Any

from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.studies.control_baseline import ARM_METRICS, BaselineComparison

__all__ = ["baseline_claims", "baseline_verdict_lines", "write_baseline_section"]

_DIGITS = {"charge_rmse": 4, "travel_time": 4, "contacts": 3}


def _g(x: Any, digits: int = 4) -> str:
    if x is None:
        return "n/a"
    x = float(x)
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


def _gains(g: Any) -> str:
    return "moving" if g is None else "(" + ", ".join(f"{x:.4g}" for x in g) + ")"


def _interval(iv: Any, digits: int) -> str:
    if iv.pairs == 0:
        return "n/a (no pair)"
    if iv.pairs < 2:
        return f"{_g(iv.mean_difference, digits)} (1 pair: no interval)"
    return (
        f"{_g(iv.mean_difference, digits)} [{_g(iv.low, digits)}, {_g(iv.high, digits)}] "
        f"(n = {iv.pairs})"
    )


def _seeds(b: BaselineComparison) -> str:
    s = b.seeds
    return f"seeds {s[0]}..{s[-1]} (n = {len(s)})" if s else "no seeds"


def baseline_verdict_lines(b: BaselineComparison | None) -> list[str]:
    """The verdict's lines on whether adaptation buys anything over the robust fixed PID."""
    if b is None:
        return []
    lines = []
    for law in ("MIT rule", "projected law"):
        key = f"{law} vs robust fixed PID"
        if key not in b.verdict:
            continue
        parts = []
        for metric, unit, what in ARM_METRICS:
            word = b.verdict[key][metric]
            iv = b.intervals[key][metric]
            parts.append(
                f"{what} {word} (difference {_interval(iv, _DIGITS[metric])}"
                f"{' ' + unit if unit else ''})"
            )
        bought = [w for m, _u, w in ARM_METRICS if b.verdict[key][m] == "lower"]
        cost = [w for m, _u, w in ARM_METRICS if b.verdict[key][m] == "higher"]
        gain = "a resolved improvement in " + ", ".join(bought) if bought else "no resolved gain"
        lines.append(
            f"Over the robust fixed PID {_gains(b.tuning.gains)} (worst plant-box Ms "
            f"{_g(b.ms.get('robust fixed PID'))}), the {law} buys {gain}"
            + (", at a resolved cost in " + ", ".join(cost) if cost else "")
            + f" (95 % over {_seeds(b)}): "
            + "; ".join(parts)
            + " (measured; law minus fixed, paired by seed)."
        )
    for law, finals in (("MIT rule", "MIT finals"), ("projected law", "projected finals")):
        key = f"{law} vs {finals}"
        if key not in b.verdict:
            continue
        iv = b.intervals[key]["charge_rmse"]
        word = {"lower": "lower", "higher": "higher", "not resolved": "not resolved"}[
            b.verdict[key]["charge_rmse"]
        ]
        lines.append(
            f"Moving gains against fixed gains at the {law}'s own median finals "
            f"{_gains(b.arms[finals]['gains'])}: in-charge RMSE {word} with the law "
            f"(difference {_interval(iv, 4)} m/s; measured)"
            + (
                ": what the law buys is the gains it finds, not their moving."
                if word == "higher"
                else "."
            )
        )
    return lines


def baseline_claims(b: BaselineComparison | None, section: int) -> list[list[str]]:
    """Rows ``[claim, domain, method, section]`` of the claims table."""
    if b is None:
        return []
    t = b.tuning
    return [
        [
            f"Robust fixed PID {_gains(t.gains)}: worst plant-box Ms {_g(t.ms)} (smallest found "
            f"{_g(t.ms_minimum)} at {_gains(t.ms_minimum_gains)}; K_i raised within "
            f"{100 * t.tolerance:g} % of it)",
            f"gains bounded to Theta {t.bounds}; {t.grid}^3 start grid and a bounded "
            "Nelder-Mead, the plant grid of section 9; a local search, not a proven optimum; "
            "nothing bounded between plant points",
            "measurement",
            str(section),
        ],
        [
            "Fixed-gain arms (projected start, each law's median finals, the robust fixed PID) "
            "against the MIT rule and the projected law: 95 % intervals of the paired "
            "difference in in-charge RMSE, travel time and contacts",
            f"scenario and period of the comparison, {_seeds(b)}; Student-t intervals over "
            "seeds (the runs are deterministic: the spread is over seeds only); travel time "
            "over the seeds where both runs reach the goal",
            "measurement",
            str(section),
        ],
    ]


def write_baseline_section(doc: ReportDocument, b: BaselineComparison | None, n: int) -> int:
    """Add the section (number ``n``); return the next section number."""
    if b is None:
        return n
    t = b.tuning
    doc.h(2, f"{n}. Comparisons without confounds: fixed-gain arms and a robust fixed PID")
    doc.p(
        "The three-way comparison above mixes where each law's gains start and end with "
        "whether they move: the projection cuts Kd from Table 4's value to its bound in the "
        "first frame, before any adaptation. Here fixed-gain arms run on the same seeds: at "
        "the projected law's start (Table 4 projected onto Theta), at the median final gains "
        "of each law, and a baseline tuned over the plant box. Each difference is law minus "
        "fixed arm, paired by seed, with a 95 % Student-t interval over the seeds; "
        "'lower'/'higher' means the whole interval lies below/above zero, else 'not "
        "resolved'. Measured on these seeds only."
    )
    doc.p(
        f"Baseline: a fixed PID with the smallest worst-case Ms over the plant box (the grid "
        f"of section 9), gains bounded to Theta {t.bounds}. The worst Ms is nearly flat in "
        f"K_i (smallest {_g(t.ms_minimum)} at {_gains(t.ms_minimum_gains)}), so the minimum "
        f"alone would take the weakest integral action the bounds allow; the baseline "
        f"takes, at the optimum's (K_p, K_d), the largest K_i within {100 * t.tolerance:g} % "
        f"of the minimum: {_gains(t.gains)}, worst Ms {_g(t.ms)} ({t.evaluations} box "
        f"evaluations; {t.grid}^3 start grid, then a bounded Nelder-Mead: a local search, "
        "not a proven optimum)."
    )
    header = ["arm", "gains (Kp, Ki, Kd)", "worst plant-box Ms"]
    header += [f"{what} ({unit})" if unit else what for _m, unit, what in ARM_METRICS]
    rows = []
    for name, arm in b.arms.items():
        row = [name, _gains(arm["gains"]), _g(b.ms.get(name)) if name in b.ms else "moving"]
        for metric, _u, _w in ARM_METRICS:
            vals = [r[metric] for r in arm["per_seed"] if math.isfinite(r[metric])]
            mean = sum(vals) / len(vals) if vals else math.nan
            row.append(f"{_g(mean, _DIGITS[metric])} (n = {len(vals)})")
        rows.append(row)
    doc.table(header, rows)
    header = ["law vs fixed arm"] + [
        f"{what} ({unit})" if unit else what for _m, unit, what in ARM_METRICS
    ]
    rows = []
    for key, ivs in b.intervals.items():
        rows.append(
            [key]
            + [f"{_interval(ivs[m], _DIGITS[m])}: {b.verdict[key][m]}" for m, _u, _w in ARM_METRICS]
        )
    doc.table(header, rows)
    doc.items(baseline_verdict_lines(b))
    return n + 1
