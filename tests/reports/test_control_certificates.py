"""The control report's certificate section and claim rows, from a stand-in analysis (no FMU)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from gaavoid_cosim.analysis import robust
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.reports import control_certificates as cc
from gaavoid_cosim.reports.control_claims import CLAIM_METHODS
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.studies import control_certificates as study

GAINS = {
    "projected, median final": (32.0, 0.865, 0.541),
    "Theta, worst grid gains": (32.0, 2.0, 1.0),
}


def _analysis() -> SimpleNamespace:
    robust_half = SimpleNamespace(
        gain_sets=GAINS, config=SimpleNamespace(plant_box=robust.PLANT_BOX)
    )
    return SimpleNamespace(robust=robust_half, speed=SpeedConfig())


def test_rows_and_section_state_bounds_above_the_grid() -> None:
    an = _analysis()
    rows = cc.claim_rows(an)
    assert rows and all(r[2] in (*CLAIM_METHODS, "not computed") for r in rows)
    st = cc.study_for(an)
    assert st is not None
    for name, g in GAINS.items():
        grid = robust.robust_margins(g, robust.PLANT_BOX).ms_max
        m = st.ms_box[name]
        assert m.converged and grid <= m.bound <= m.attained * (1 + st.config.ms_gap) * 1.0001
    doc = ReportDocument()
    assert cc.write_sections(doc, an, 12) == 13
    md = doc.markdown()
    assert "## 12. Certificates" in md and "certified upper bound" in md
    for word in ("Guarantee", "guaranteed", "global pass"):
        assert word not in md


def test_a_theta_bound_gets_its_sentence_and_row() -> None:
    from dataclasses import replace

    from gaavoid_cosim.analysis import ms_bound
    from gaavoid_cosim.controllers.adaptation import GainSet

    st = cc.study_for(_analysis())
    assert st is not None
    small = GainSet(kp=(31.5, 32.0), ki=(1.9, 2.0), kd=(0.9, 1.0))
    st2 = replace(st, ms_theta=ms_bound.certified_ms(small, robust.PLANT_BOX, gap=0.1))
    doc = ReportDocument()
    cc._ms_part(doc, st2, 12)
    assert "Over the projected law's gain box Theta" in doc.markdown()


def test_without_robustness_half_nothing_is_added() -> None:
    an = SimpleNamespace(robust=None, speed=SpeedConfig())
    doc = ReportDocument()
    assert cc.claim_rows(an) == [] and cc.write_sections(doc, an, 8) == 8 and not doc.blocks


def test_without_cvxpy_the_section_says_what_it_skips(monkeypatch: pytest.MonkeyPatch) -> None:
    study.certificate_study.cache_clear()
    monkeypatch.setattr(robust, "lmi_available", lambda: False)
    try:
        an = _analysis()
        rows = cc.claim_rows(an)
        assert any(r[2] == "not computed" and "cvxpy" in r[1] for r in rows)
        doc = ReportDocument()
        cc.write_sections(doc, an, 12)
        assert "Skipped: cvxpy is not installed" in doc.markdown()
    finally:
        study.certificate_study.cache_clear()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("ms_gap", 0.0),
        ("ms_max_cells", 10),
        ("rho", 1.5),
        ("eps_values", ()),
        ("speeds", (0, 1)),
        ("load_reserve", -1.0),
        ("lure_eps", (0.0,)),
        ("lure_eps", (1.0,)),
        ("rate_e_max", 0.0),
        ("rate_e_max_saturated", -1.0),
        ("rate_rho", 1.0),
        ("rate_eps", 0.0),
    ],
)
def test_config_rejects_bad_values(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        study.CertificateConfig(**{field: value})


def test_lure_rows_follow_their_comparison() -> None:
    """The Lur'e table and row: the (32, 2, 1) corner reaches a smaller eps than the ellipsoid."""
    pytest.importorskip("cvxpy")
    st = cc.study_for(_analysis())
    assert st is not None and set(st.lure) == set(GAINS)
    lu, qu = st.lure["Theta, worst grid gains"]
    assert lu.feasible and lu.eps == 0.02
    assert not (qu.feasible and qu.summary()["eps"][0] <= 0.02)
    rows = [r for r in cc.claim_rows(_analysis()) if "Lur'e" in r[0]]
    assert len(rows) == 1 and "smaller eps than the quadratic ellipsoid's for: Theta" in rows[0][0]
    # a step beyond the set-point range is stated as the range, with the linear plant's number
    assert "every step of the range (3 m/s" in rows[0][0]
    doc = ReportDocument()
    cc.write_sections(doc, _analysis(), 12)
    md = doc.markdown()
    assert "12.3 A less conservative test" in md and "12.4 Moving gains" in md
    assert "CertificateConfig(rate_bounded=True)" in md  # says which option adds the rest


def test_rate_rows_say_tracking_only_where_ki_is_fixed() -> None:
    """Rate-bounded rows from small certificates (only K_p moves: fast LMIs)."""
    pytest.importorskip("cvxpy")
    from dataclasses import replace

    from gaavoid_cosim.analysis import rate_bounded
    from gaavoid_cosim.controllers.adaptation import GainSet

    st = cc.study_for(_analysis())
    assert st is not None
    plant = robust.nominal_point()
    kp_only = GainSet(kp=(16.0, 32.0), ki=(0.8, 0.8), kd=(1.0, 1.0))
    moving_ki = GainSet(kp=(16.0, 16.0), ki=(0.8, 1.0), kd=(1.0, 1.0))
    sat = dict(e_max=1.0, rho=0.9999, eps=0.3, box=st.nominal)
    rate = {
        "fixed Ki": rate_bounded.rate_bounded_certificate(kp_only, plant, **sat),
        "moving Ki": rate_bounded.rate_bounded_certificate(moving_ki, plant, **sat),
    }
    assert all(r.feasible for r in rate.values())
    st2 = replace(st, rate=rate)
    rows = {r[0].split(")")[0]: r for r in cc._new_rows(st2) if r[0].startswith("Moving")}
    assert "converge" in rows["Moving gains (fixed Ki"][0]
    assert "no tracking" in rows["Moving gains (moving Ki"][0]
    assert all(r[2] == "certified numerical bound" for r in rows.values())
    doc = ReportDocument()
    cc._rate_part(doc, st2, 12)
    md = doc.markdown()
    assert "fixed Ki" in md and "shift is not covered" in md
