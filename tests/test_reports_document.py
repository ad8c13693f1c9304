"""The report document renders the same content as Markdown and as one HTML file."""

from __future__ import annotations

import base64

import pytest

from gaavoid_cosim.reports.document import ReportDocument

PNG = b"\x89PNG\r\n\x1a\n fake"


def _doc() -> ReportDocument:
    doc = ReportDocument()
    doc.h(1, "Title with *italics*")
    doc.p("Some **bold** and `code` and a < sign.")
    doc.items(["first", "second | with bar"])
    doc.table(["a", "b|c"], [["1", "2"]])
    doc.figure("fig1", PNG, "A caption")
    return doc


def test_markdown() -> None:
    md = _doc().markdown("figures")
    assert md.startswith("# Title with *italics*\n")
    assert "- second | with bar" in md
    assert "| a | b\\|c |" in md and "|---|---|" in md
    assert "![A caption](figures/fig1.png)" in md


def test_html_is_self_contained() -> None:
    page = _doc().html("T")
    assert "<h1>Title with <i>italics</i></h1>" in page
    assert "<b>bold</b>" in page and "<code>code</code>" in page and "&lt; sign" in page
    assert base64.b64encode(PNG).decode() in page
    assert "figures/fig1.png" not in page


def test_figure_names_are_unique() -> None:
    doc = _doc()
    with pytest.raises(ValueError, match="added twice"):
        doc.figure("fig1", PNG, "again")
