"""The control report's certificates: certified Ms bounds and invariant ellipsoids per gain set.

For each gain set of the report (Table 4, the laws' median final gains, the
worst grid gains of the projected law's box ``Theta``) this study computes

* a certified upper bound of Ms over the continuous plant box
  (:func:`gaavoid_cosim.analysis.ms_bound.certified_ms`), and on the nominal
  plant;
* when cvxpy is installed (the ``lmi`` extra), the invariant ellipsoid of the
  saturated loop on the nominal plant and, for Table 4's gains, over the
  continuous plant box (:func:`gaavoid_cosim.analysis.certificates.invariant_ellipsoid`).

It formats nothing; :mod:`gaavoid_cosim.reports.control_certificates` renders
it.  The result is cached per argument set, so the claims table and the
sections of one report share one computation.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any

from gaavoid_cosim.analysis import certificates, ms_bound, robust
from gaavoid_cosim.controllers.adaptation import GainSet, certified_gain_set

__all__ = ["CertificateConfig", "CertificateStudy", "certificate_study"]


@dataclass(frozen=True)
class CertificateConfig:
    """Settings of the certificate study.

    Parameters
    ----------
    ms_gap : float
        Relative gap at which the Ms branch and bound stops (> 0).
    ms_max_cells : int
        Cells the branch and bound may evaluate per gain set (a work budget).
    rho : float, optional
        Decay of ``sqrt(V)`` per frame certified by the ellipsoids (0 < rho <
        1); default from each loop's slowest pole
        (:func:`~gaavoid_cosim.analysis.certificates.invariant_ellipsoid`).
    eps_values : tuple of float
        Sector bounds tried by the ellipsoids, in (0, 1].
    speeds : tuple of float
        Set points covered by the ellipsoids, m/s.
    load_reserve : float
        Torque headroom kept for load steps, N.m (>= 0).
    box_ellipsoid : bool
        Also certify Table 4's gains over the continuous plant box (24 LMI
        solves of 128 corners, 31 s measured on the shared 2-core machine;
        the nominal-plant ellipsoids take about 1 s each).
    theta_ms : bool
        Also bound Ms over the projected law's gain box ``Theta`` x the plant
        box (gains as three more coordinates of the branch and bound, 2 % gap:
        about 600 000 cells, 14 s measured on the shared 2-core machine).
    """

    ms_gap: float = 0.01
    ms_max_cells: int = 2_000_000
    rho: float | None = None
    eps_values: tuple[float, ...] = (0.5, 0.3, 0.15)
    speeds: tuple[float, float] = (0.5, 3.5)
    load_reserve: float = 2.0
    box_ellipsoid: bool = False
    theta_ms: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ms_gap) and self.ms_gap > 0):
            raise ValueError(f"CertificateConfig.ms_gap must be > 0, got {self.ms_gap!r}")
        if (
            isinstance(self.ms_max_cells, bool)
            or not isinstance(self.ms_max_cells, int)
            or self.ms_max_cells < 1000
        ):
            raise ValueError(
                f"CertificateConfig.ms_max_cells must be an integer >= 1000, got "
                f"{self.ms_max_cells!r}"
            )
        if self.rho is not None and not (0.0 < self.rho < 1.0):
            raise ValueError(f"CertificateConfig.rho must be in (0, 1), got {self.rho!r}")
        eps = tuple(float(x) for x in self.eps_values)
        if not eps or any(not (0.0 < e <= 1.0) for e in eps):
            raise ValueError(
                f"CertificateConfig.eps_values must lie in (0, 1], got {self.eps_values!r}"
            )
        object.__setattr__(self, "eps_values", eps)
        lo, hi = (float(x) for x in self.speeds)
        if not (0.0 < lo <= hi):
            raise ValueError(
                f"CertificateConfig.speeds must be 0 < low <= high m/s, got {self.speeds!r}"
            )
        object.__setattr__(self, "speeds", (lo, hi))
        if not (math.isfinite(self.load_reserve) and self.load_reserve >= 0):
            raise ValueError(
                f"CertificateConfig.load_reserve must be >= 0 N.m, got {self.load_reserve!r}"
            )


@dataclass(frozen=True)
class CertificateStudy:
    """Certified Ms bounds and invariant ellipsoids of the report's gain sets.

    Attributes
    ----------
    config : CertificateConfig
    box : UncertaintyBox
        The plant box (one frame rate and ``T_f``).
    nominal : UncertaintyBox
        The nominal plant as a point box.
    ms_box, ms_nominal : dict
        Gain-set name to :class:`~gaavoid_cosim.analysis.ms_bound.MsBound`.
    ellipsoid_nominal : dict
        Gain-set name to
        :class:`~gaavoid_cosim.analysis.certificates.EllipsoidCertificate`
        (empty without cvxpy).
    ellipsoid_box : EllipsoidCertificate or None
        Table 4's gains over the plant box (None without cvxpy or when not asked).
    ms_theta : MsBound or None
        Ms over ``Theta`` x the plant box (None when not asked).
    lmi : bool
        cvxpy was available.
    timings : dict
        Seconds per part (wall clock, for the report's stage times only).
    """

    config: CertificateConfig
    box: robust.UncertaintyBox
    nominal: robust.UncertaintyBox
    ms_box: dict[str, ms_bound.MsBound]
    ms_nominal: dict[str, ms_bound.MsBound]
    ellipsoid_nominal: dict[str, certificates.EllipsoidCertificate]
    ellipsoid_box: certificates.EllipsoidCertificate | None
    lmi: bool
    ms_theta: ms_bound.MsBound | None = None
    timings: dict[str, float] = field(default_factory=dict)

    def numbers(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "ms_box": {k: v.summary() for k, v in self.ms_box.items()},
            "ms_nominal": {k: v.summary() for k, v in self.ms_nominal.items()},
            "ellipsoid_nominal": {k: v.summary() for k, v in self.ellipsoid_nominal.items()},
            "ellipsoid_box": self.ellipsoid_box.summary() if self.ellipsoid_box else None,
            "lmi": self.lmi,
            "ms_theta": self.ms_theta.summary() if self.ms_theta else None,
            "timings": self.timings,
        }


def _point(gains: tuple[float, float, float], h: float, tf: float) -> GainSet:
    return GainSet(
        kp=(gains[0], gains[0]),
        ki=(gains[1], gains[1]),
        kd=(gains[2], gains[2]),
        sample_time=h,
        derivative_time_constant=tf,
    )


@functools.lru_cache(maxsize=4)
def certificate_study(
    gain_sets: tuple[tuple[str, tuple[float, float, float]], ...],
    box: robust.UncertaintyBox,
    u_limits: tuple[float, float],
    config: CertificateConfig = CertificateConfig(),
    table4: str = "fixed (Table 4)",
) -> CertificateStudy:
    """Run the study for ``gain_sets`` over ``box`` (cached per argument set).

    Parameters
    ----------
    gain_sets : tuple of (name, gains)
        ``(K_p, K_i, K_d)`` per name (a tuple, so the call can be cached).
    box : UncertaintyBox
        Plant box with one frame rate and one ``T_f``.
    u_limits : tuple of float
        Total torque limits ``(u_min, u_max)``, N.m.
    config : CertificateConfig
    table4 : str
        Name of the gain set certified over the plant box by an ellipsoid.
    """
    if box.frame_rate[0] != box.frame_rate[1] or (
        box.derivative_time_constant[0] != box.derivative_time_constant[1]
    ):
        raise ValueError("certificate_study: the box must fix one frame rate and one T_f")
    rate, tf = box.frame_rate[0], box.derivative_time_constant[0]
    nom = robust.nominal_point(rate, tf)
    nominal = robust.UncertaintyBox(
        mass=(nom.mass, nom.mass),
        wheel_radius=(nom.wheel_radius, nom.wheel_radius),
        viscous_loss=(nom.viscous_loss, nom.viscous_loss),
        rolling_resistance=(0.015, 0.015),
        latency=(0.0, 0.0),
        frame_rate=(rate, rate),
        derivative_time_constant=(tf, tf),
    )
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    ms_box = {
        name: ms_bound.certified_ms(g, box, gap=config.ms_gap, max_cells=config.ms_max_cells)
        for name, g in gain_sets
    }
    ms_nominal = {
        name: ms_bound.certified_ms(g, nominal, gap=config.ms_gap) for name, g in gain_sets
    }
    ms_theta = None
    if config.theta_ms:
        ms_theta = ms_bound.certified_ms(
            certified_gain_set(1.0 / rate, tf),
            box,
            gap=max(config.ms_gap, 0.02),
            max_cells=config.ms_max_cells,
        )
    timings["ms_bound"] = time.perf_counter() - t0
    lmi = robust.lmi_available()
    ell_nom: dict[str, certificates.EllipsoidCertificate] = {}
    ell_box = None
    if lmi:
        t1 = time.perf_counter()
        h = 1.0 / rate

        def ellipsoid(
            g: tuple[float, float, float], bx: robust.UncertaintyBox
        ) -> certificates.EllipsoidCertificate:
            return certificates.invariant_ellipsoid(
                _point(g, h, tf),
                bx,
                u_min=u_limits[0],
                u_max=u_limits[1],
                speeds=config.speeds,
                load_reserve=config.load_reserve,
                rho=config.rho,
                eps_values=config.eps_values,
            )

        for name, g in gain_sets:
            ell_nom[name] = ellipsoid(g, nominal)
        timings["ellipsoid_nominal"] = time.perf_counter() - t1
        g4 = dict(gain_sets).get(table4)
        if config.box_ellipsoid and g4 is not None:
            t2 = time.perf_counter()
            ell_box = ellipsoid(g4, box)
            timings["ellipsoid_box"] = time.perf_counter() - t2
    return CertificateStudy(
        config=config,
        box=box,
        nominal=nominal,
        ms_box=ms_box,
        ms_nominal=ms_nominal,
        ellipsoid_nominal=ell_nom,
        ellipsoid_box=ell_box,
        lmi=lmi,
        ms_theta=ms_theta,
        timings=timings,
    )
