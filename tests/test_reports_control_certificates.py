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
    ],
)
def test_config_rejects_bad_values(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        study.CertificateConfig(**{field: value})
