"""95 % intervals for the rates the benchmarks and reports print.

Two kinds of rate, two intervals:

* a **share of runs** (runs that arrived, runs without contact): ``k`` of
  ``n`` independent runs, each one seed.  :func:`wilson` gives the Wilson
  score interval, which stays inside ``[0, 1]`` and keeps a sensible width at
  ``k = 0`` and ``k = n``, where the normal (Wald) interval collapses to a
  point;
* a **count per run** (contact onsets per run): ``c`` events over ``n`` runs.
  :func:`poisson_rate` gives the exact (Garwood) interval of a Poisson mean,
  from the chi-square quantiles, divided by ``n``.  It treats the onsets as a
  Poisson count; onsets that cluster in a few runs (one run with several
  onsets) make the true spread wider than this interval says.

Both are closed-form: no resampling, no random numbers.
"""

from __future__ import annotations

import math

__all__ = ["Z95", "format_interval", "poisson_rate", "wilson"]

#: The standard normal quantile of 0.975 (two-sided 95 %).
Z95 = 1.959963984540054


def _check_counts(k: int, n: int, what: str, first: str = "k") -> None:
    for name, value in ((first, k), ("n", n)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{what}: {name} must be an integer >= 0, got {value!r}")


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n``.

    Parameters
    ----------
    k : int
        Successes, ``0 <= k <= n``.
    n : int
        Trials (runs), ``>= 0``.
    z : float
        Normal quantile of the two-sided level (default 95 %).

    Returns
    -------
    tuple of float
        ``(low, high)`` in ``[0, 1]``; ``(nan, nan)`` for ``n = 0``.

    Raises
    ------
    ValueError
        ``k`` or ``n`` not an integer ``>= 0``, or ``k > n``.

    Examples
    --------
    >>> [round(x, 4) for x in wilson(5, 10)]
    [0.2366, 0.7634]
    """
    _check_counts(k, n, "wilson")
    if k > n:
        raise ValueError(f"wilson: k must be <= n, got k={k}, n={n}")
    if n == 0:
        return math.nan, math.nan
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def poisson_rate(count: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson rate per run: ``count`` events over ``n`` runs.

    Parameters
    ----------
    count : int
        Events (contact onsets) summed over the runs, ``>= 0``.
    n : int
        Runs, ``>= 0``.
    level : float
        Two-sided confidence level, in (0, 1).

    Returns
    -------
    tuple of float
        ``(low, high)`` events per run; ``low = 0`` for ``count = 0``;
        ``(nan, nan)`` for ``n = 0``.

    Raises
    ------
    ValueError
        ``count`` or ``n`` not an integer ``>= 0``, or ``level`` outside (0, 1).

    Examples
    --------
    >>> [round(x, 5) for x in poisson_rate(0, 200)]
    [0.0, 0.01844]
    """
    from scipy.stats import chi2

    _check_counts(count, n, "poisson_rate", "count")
    if not 0.0 < level < 1.0:
        raise ValueError(f"poisson_rate: level must be in (0, 1), got {level!r}")
    if n == 0:
        return math.nan, math.nan
    alpha = 1.0 - level
    low = 0.0 if count == 0 else float(chi2.ppf(alpha / 2, 2 * count)) / 2
    high = float(chi2.ppf(1 - alpha / 2, 2 * count + 2)) / 2
    return low / n, high / n


def format_interval(value: float, interval: tuple[float, float], digits: int = 3) -> str:
    """``0.980 [0.950, 0.992]``; ``n/a`` for a value that is not finite."""
    if value is None or not math.isfinite(value):
        return "n/a"
    low, high = interval
    return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"
