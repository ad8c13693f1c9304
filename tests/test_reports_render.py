"""Tests of gaavoid_cosim.reports.render: one way to write a number, a figure, a missing value."""

from __future__ import annotations

import math

import pytest

from gaavoid_cosim.reports import render


@pytest.mark.parametrize(
    ("x", "text"),
    [(0.1234, "+12.3 %"), (-0.5, "-50.0 %"), (0.0, "+0.0 %"), (math.nan, "n/a"), (math.inf, "n/a")],
)
def test_pct(x, text):
    assert render.pct(x) == text


@pytest.mark.parametrize(
    ("x", "text"),
    [
        (0.012345, "0.0123"),
        (1234.5, "1.23e+03"),
        (1.2e-5, "1.20e-05"),
        (0, "0"),
        (None, "n/a"),
        (math.nan, "n/a"),
        (math.inf, "inf"),
        (-math.inf, "-inf"),
    ],
)
def test_sig(x, text):
    assert render.sig(x) == text


def test_fixed_and_cell():
    assert render.fixed(0.12345) == "0.123" and render.fixed(2, 1) == "2.0"
    assert render.fixed(0.25, pct=True) == "+25.0 %" and render.fixed(math.inf) == "n/a"
    assert render.cell(0.12345) == "0.12" and render.cell(0.12345, 3) == "0.123"
    assert render.cell(True) == "yes" and render.cell(False) == "no"
    assert render.cell(3) == "3" and render.cell("ga") == "ga"
    assert render.cell(None) == "n/a" and render.cell(math.nan) == "n/a"


def test_png_is_a_png_and_closes_a_pyplot_figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    fig = plt.figure(figsize=(2, 1))
    fig.subplots().plot([0, 1], [1, 0])
    data = render.png(fig)
    assert data.startswith(b"\x89PNG") and not plt.get_fignums()
    small = Figure(figsize=(2, 1))
    small.subplots()
    assert render.png(small, dpi=50, tight=False).startswith(b"\x89PNG")
    # 2 x 1 in at 50 dpi: the PNG header's width and height are 100 and 50 pixels.
    header = render.png(small, dpi=50, tight=False)[16:24]
    assert (int.from_bytes(header[:4], "big"), int.from_bytes(header[4:], "big")) == (100, 50)
