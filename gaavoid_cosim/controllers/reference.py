r"""Reference smoothing of the planner output (paper Eq. 12).

The planner may change its decision sharply from one frame to the next.  The
speed and steering controllers follow a weighted moving average of the last
``M`` planner outputs instead:

.. math::

    v_{ref,t} = \sum_{i=1}^{M} w_i \, v_{plan,t-i+1},
    \qquad w_i = \frac{2 (M - i + 1)}{M (M + 1)},

where ``i = 1`` is the newest sample.  The weights decrease linearly with age
and sum to 1.  That is the ``"linear"`` profile, the paper's; the others
(:data:`PROFILES`, chosen by :attr:`ReferenceConfig.profile`) read the
"weighted average" of Eq. 12 otherwise:

* ``"uniform"``: ``w_i = 1 / M``, the plain moving average;
* ``"exponential"``: ``w_i = q^{i-1} (1 - q) / (1 - q^M)`` with
  ``q = 1 - 2 / (M + 1)``, the exponential moving average of span ``M``
  (the span convention gives it the centre of mass ``(M - 1) / 2`` of the
  uniform average) cut at ``M`` samples and renormalised; ``M = 1`` gives
  ``w_1 = 1``.

Until ``M`` samples have been seen, the average runs over the
``k < M`` available samples with the first ``k`` weights renormalised to sum
to 1 (``w_i * (sum_{j<=k} w_j)^-1``), so the first output equals the first
planner output and the filter never averages in made-up zeros.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.core.loop import MAX_FRAMES

__all__ = ["PROFILES", "ReferenceConfig", "ReferenceFilter", "reference_weights"]

#: Weight profiles of Eq. 12 (module docstring), the paper's first.
PROFILES = ("linear", "uniform", "exponential")


def reference_weights(period: int, profile: str = "linear") -> np.ndarray:
    """Eq. 12 weights, newest first.

    Parameters
    ----------
    period : int
        Number ``M`` of averaged samples (frames), ``M >= 1``.
    profile : str
        One of :data:`PROFILES` (module docstring); default the paper's linear fall.

    Returns
    -------
    numpy.ndarray, shape (M,)
        Dimensionless, non-increasing with age, summing to 1; ``"linear"``:
        ``w_i = 2 (M - i + 1) / (M (M + 1))`` for ``i = 1 .. M``.
    """
    m = int(period)
    if profile == "linear":
        i = np.arange(1, m + 1)
        return 2.0 * (m - i + 1) / (m * (m + 1))
    if profile == "uniform":
        return np.full(m, 1.0 / m)
    if profile == "exponential":
        q = 1.0 - 2.0 / (m + 1.0)
        w = q ** np.arange(m)
        return w / w.sum()
    raise ValueError(f"reference profile must be one of {', '.join(PROFILES)}, got {profile!r}")


@dataclass(frozen=True)
class ReferenceConfig:
    """Configuration of the reference filter.

    Parameters
    ----------
    period : int
        ``M``, the number of planner outputs (frames) averaged; an integer
        in [1, 1,000,000] (the most frames a run may have).  The paper uses
        5, 10, 15, 30 and 50.
    profile : str
        How the weights fall with age, one of :data:`PROFILES`: ``"linear"``
        (Eq. 12 as printed, the default), ``"uniform"`` or ``"exponential"``.
    """

    period: int = 10
    profile: str = "linear"

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(
                f"ReferenceConfig.profile must be one of {', '.join(PROFILES)}, "
                f"got {self.profile!r}"
            )
        p = self.period
        if isinstance(p, bool) or not isinstance(p, numbers.Integral) or p < 1:
            raise ValueError(f"ReferenceConfig.period must be a positive integer, got {p!r}")
        if p > MAX_FRAMES:
            raise ValueError(
                f"ReferenceConfig.period must be at most {MAX_FRAMES:,} frames (the most a run "
                f"may have; the filter keeps its last M outputs), got {p!r}"
            )


class ReferenceFilter:
    """Weighted moving average of the planner's 2-D velocity decisions.

    Parameters
    ----------
    config : ReferenceConfig
        Filter period ``M``.
    """

    def __init__(self, config: ReferenceConfig | None = None) -> None:
        self.config = config if config is not None else ReferenceConfig()
        self._weights = reference_weights(self.config.period, self.config.profile)
        self._buffer = np.zeros((self.config.period, 2))  # row 0 = newest
        self._count = 0

    @property
    def weights(self) -> np.ndarray:
        """The ``M`` weights, newest first (dimensionless, sum 1); a copy."""
        return self._weights.copy()

    @property
    def count(self) -> int:
        """Number of samples in the window (``<= M``)."""
        return self._count

    @property
    def history(self) -> np.ndarray:
        """The window of planner outputs, shape (M, 2), row 0 the newest, m/s; a copy."""
        return self._buffer.copy()

    def reset(self) -> None:
        """Forget every stored sample."""
        self._buffer[:] = 0.0
        self._count = 0

    def step(self, t: float, v_plan: np.ndarray) -> np.ndarray:
        """Add the planner output of this frame and return the smoothed reference.

        Parameters
        ----------
        t : float
            Time of the frame, s (not used by the filter; the master owns time).
        v_plan : array_like, shape (2,)
            Planner output, m/s, world frame.

        Returns
        -------
        numpy.ndarray, shape (2,)
            Smoothed reference velocity ``v_ref``, m/s.
        """
        v = np.asarray(v_plan, dtype=float)
        if v.shape != (2,):
            raise ValueError(f"ReferenceFilter.step: v_plan must be a finite (2,) vector, got {v}")
        vx, vy = float(v[0]), float(v[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(f"ReferenceFilter.step: v_plan must be a finite (2,) vector, got {v}")
        rx, ry, self._count = K.reference_push(self._buffer, self._count, self._weights, vx, vy)
        return np.array([rx, ry])
