"""The control report's certificates: certified Ms bounds and invariant ellipsoids per gain set.

For each gain set of the report (Table 4, the laws' median final gains, the
worst grid gains of the projected law's box ``Theta``) this study computes

* a certified upper bound of Ms over the continuous plant box
  (:func:`gaavoid_cosim.analysis.ms_bound.certified_ms`), and on the nominal
  plant;
* when cvxpy is installed (the ``lmi`` extra), the invariant ellipsoid of the
  saturated loop on the nominal plant and, for Table 4's gains, over the
  continuous plant box (:func:`gaavoid_cosim.analysis.certificates.invariant_ellipsoid`);
* with cvxpy, the smallest sector bound ``eps`` (largest covered command) of
  the Lur'e-Postnikov region with the slope multiplier
  (:func:`gaavoid_cosim.analysis.absolute_stability.lure_region`) beside the
  quadratic ellipsoid's on the same ``eps`` list, nominal plant;
* on request (``rate_bounded``), the moving-gain loop under the projected
  law's rate bound (:func:`gaavoid_cosim.analysis.rate_bounded.rate_bounded_certificate`).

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

from gaavoid_cosim.analysis import absolute_stability, certificates, ms_bound, rate_bounded, robust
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
    lure_eps : tuple of float
        Sector bounds tried, smallest first, by the Lur'e region and by the
        quadratic ellipsoid it is compared with (nominal plant, each gain
        set); in (0, 1).  Empty: the comparison is skipped.
    rate_bounded : bool
        Also certify the moving-gain loop with the saturation under the
        projected law's rate bound on the nominal plant (parameter-dependent
        Lyapunov function, 216 vertex LMIs per solve): ``Theta`` and
        ``Theta`` with ``K_i`` held at Table 4's value, each beside arbitrary
        switching (about 1 min measured on the shared 2-core machine).
    rate_box : bool
        Also certify the enlarged box ``K_p`` 8-32 (``K_i``, ``K_d`` as
        ``Theta``), unsaturated, under the rate bound at every plant-box grid
        point where arbitrary switching fails (432 vertex LMIs per point,
        about 1 min per point: 10-15 min).
    rate_e_max : float
        Speed error bound (m/s) under which the rate bound is used, unsaturated (> 0);
        0.05 m/s certifies the enlarged box at every grid point (0.25 m/s misses one).
    rate_e_max_saturated : float
        The same with the saturation (> 0): a step that saturates is about
        1 m/s, and the covered step is at most this bound.
    rate_rho : float
        Decay of ``sqrt(V)`` per frame certified under the rate bound, in (0, 1).
    rate_eps : float
        Sector bound of the rate-bounded certificates with the saturation.
    """

    ms_gap: float = 0.01
    ms_max_cells: int = 2_000_000
    rho: float | None = None
    eps_values: tuple[float, ...] = (0.5, 0.3, 0.15)
    speeds: tuple[float, float] = (0.5, 3.5)
    load_reserve: float = 2.0
    box_ellipsoid: bool = False
    theta_ms: bool = False
    lure_eps: tuple[float, ...] = (0.02, 0.03, 0.05)
    rate_bounded: bool = False
    rate_box: bool = False
    rate_e_max: float = 0.05
    rate_e_max_saturated: float = 1.0
    rate_rho: float = 0.9999
    rate_eps: float = 0.3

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
        lure = tuple(float(x) for x in self.lure_eps)
        if any(not (0.0 < e < 1.0) for e in lure):
            raise ValueError(
                f"CertificateConfig.lure_eps must lie in (0, 1), got {self.lure_eps!r}"
            )
        object.__setattr__(self, "lure_eps", lure)
        for name in ("rate_e_max", "rate_e_max_saturated"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"CertificateConfig.{name} must be > 0 m/s, got {value!r}")
        if not (0.0 < self.rate_rho < 1.0):
            raise ValueError(f"CertificateConfig.rate_rho must be in (0, 1), got {self.rate_rho!r}")
        if not (0.0 < self.rate_eps < 1.0):
            raise ValueError(f"CertificateConfig.rate_eps must be in (0, 1), got {self.rate_eps!r}")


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
    lure : dict
        Gain-set name to ``(Lur'e region, quadratic ellipsoid)``: the first
        certified over ``config.lure_eps`` of each (nominal plant; empty
        without cvxpy).
    rate : dict
        Case name to
        :class:`~gaavoid_cosim.analysis.rate_bounded.RateBoundedCertificate`
        with the saturation, nominal plant (empty unless ``config.rate_bounded``).
    rate_switching : dict
        The same cases with arbitrary switching (one ``P``,
        :func:`~gaavoid_cosim.analysis.certificates.invariant_ellipsoid`).
    rate_grid : GridCertificate or None
        The enlarged box (``K_p`` from 8) under the rate bound at the plant-box
        grid points where arbitrary switching fails (``config.rate_box``).
    rate_common : LyapunovCertificate or None
        Arbitrary switching over the enlarged box on the plant-box grid.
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
    lure: dict[
        str, tuple[absolute_stability.LureCertificate, certificates.EllipsoidCertificate]
    ] = field(default_factory=dict)
    rate: dict[str, rate_bounded.RateBoundedCertificate] = field(default_factory=dict)
    rate_switching: dict[str, certificates.EllipsoidCertificate] = field(default_factory=dict)
    rate_grid: rate_bounded.GridCertificate | None = None
    rate_common: robust.LyapunovCertificate | None = None

    def numbers(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "ms_box": {k: v.summary() for k, v in self.ms_box.items()},
            "ms_nominal": {k: v.summary() for k, v in self.ms_nominal.items()},
            "ellipsoid_nominal": {k: v.summary() for k, v in self.ellipsoid_nominal.items()},
            "ellipsoid_box": self.ellipsoid_box.summary() if self.ellipsoid_box else None,
            "lmi": self.lmi,
            "ms_theta": self.ms_theta.summary() if self.ms_theta else None,
            "lure": {
                k: {"lure": a.summary(), "quadratic": q.summary()}
                for k, (a, q) in self.lure.items()
            },
            "rate_bounded": {k: v.summary() for k, v in self.rate.items()},
            "rate_switching": {k: v.summary() for k, v in self.rate_switching.items()},
            "rate_grid": self.rate_grid.summary() if self.rate_grid else None,
            "rate_common": self.rate_common.summary() if self.rate_common else None,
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
    lure: dict[
        str, tuple[absolute_stability.LureCertificate, certificates.EllipsoidCertificate]
    ] = {}
    rate_certs: dict[str, rate_bounded.RateBoundedCertificate] = {}
    rate_switching: dict[str, certificates.EllipsoidCertificate] = {}
    rate_grid = None
    rate_common = None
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
        if config.lure_eps:
            t3 = time.perf_counter()
            for name, g in gain_sets:
                lure[name] = _lure_pair(_point(g, h, tf), nominal, u_limits, config)
            timings["lure"] = time.perf_counter() - t3
        if config.rate_bounded or config.rate_box:
            t4 = time.perf_counter()
            rate_certs, rate_switching, rate_grid, rate_common = _rate_cases(
                nominal, box, h, tf, dict(gain_sets).get(table4), u_limits, config
            )
            timings["rate_bounded"] = time.perf_counter() - t4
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
        lure=lure,
        rate=rate_certs,
        rate_switching=rate_switching,
        rate_grid=rate_grid,
        rate_common=rate_common,
    )


def _lure_pair(
    gains: GainSet,
    nominal: robust.UncertaintyBox,
    u_limits: tuple[float, float],
    config: CertificateConfig,
) -> tuple[absolute_stability.LureCertificate, certificates.EllipsoidCertificate]:
    """The first certified ``eps`` of ``config.lure_eps`` for each form (same ``rho``)."""
    kw: dict[str, Any] = dict(
        u_min=u_limits[0], u_max=u_limits[1], speeds=config.speeds, load_reserve=config.load_reserve
    )
    lure = absolute_stability.smallest_eps(gains, nominal, config.lure_eps, rho=config.rho, **kw)
    quad = None
    for e in config.lure_eps:
        quad = certificates.invariant_ellipsoid(
            gains, nominal, rho=lure.rho, eps_values=(e,), max_depth=0, **kw
        )
        if quad.feasible:
            break
    assert quad is not None
    return lure, quad


#: The enlarged gain box of the rate-bounded grid certificate: Theta with K_p down to 8.
ENLARGED_KP = (8.0, 32.0)


def _rate_cases(
    nominal: robust.UncertaintyBox,
    box: robust.UncertaintyBox,
    h: float,
    tf: float,
    table4: tuple[float, float, float] | None,
    u_limits: tuple[float, float],
    config: CertificateConfig,
) -> tuple[
    dict[str, rate_bounded.RateBoundedCertificate],
    dict[str, certificates.EllipsoidCertificate],
    rate_bounded.GridCertificate | None,
    robust.LyapunovCertificate | None,
]:
    """The rate-bounded cases beside arbitrary switching (see :class:`CertificateConfig`)."""
    theta = certified_gain_set(h, tf)
    plant = robust.nominal_point(1.0 / h, tf)
    rate: dict[str, rate_bounded.RateBoundedCertificate] = {}
    switching: dict[str, certificates.EllipsoidCertificate] = {}
    grid = common = None
    if config.rate_bounded:
        cases = {"Theta": theta}
        if table4 is not None:
            cases["Theta at Table 4's Ki"] = GainSet(
                kp=theta.kp,
                ki=(table4[1], table4[1]),
                kd=theta.kd,
                sample_time=h,
                derivative_time_constant=tf,
            )
        for name, gs in cases.items():
            rate[name] = rate_bounded.rate_bounded_certificate(
                gs,
                plant,
                e_max=config.rate_e_max_saturated,
                rho=config.rate_rho,
                eps=config.rate_eps,
                box=nominal,
                u_limits=u_limits,
                speeds=config.speeds,
                load_reserve=config.load_reserve,
            )
            switching[name] = certificates.invariant_ellipsoid(
                gs,
                nominal,
                u_min=u_limits[0],
                u_max=u_limits[1],
                speeds=config.speeds,
                load_reserve=config.load_reserve,
                rho=config.rate_rho,
                eps_values=(config.rate_eps,),
                max_depth=0,
            )
    if config.rate_box:
        big = GainSet(
            kp=ENLARGED_KP, ki=theta.ki, kd=theta.kd, sample_time=h, derivative_time_constant=tf
        )
        common = robust.common_lyapunov(big, box, rho=config.rate_rho)
        grid = rate_bounded.grid_certificate(
            big, box, list(common.failed), e_max=config.rate_e_max, rho=config.rate_rho
        )
    return rate, switching, grid, common
