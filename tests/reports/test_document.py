"""The report document renders the same content as Markdown and as one HTML file."""

from __future__ import annotations

import base64
from pathlib import Path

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


def test_write_puts_every_file_in_place(tmp_path) -> None:
    html_path, md_path, figures = _doc().write(tmp_path / "r", "T")
    assert html_path.read_text().endswith("</html>\n")
    assert md_path.read_text().startswith("# Title")
    assert figures == [tmp_path / "r" / "figures" / "fig1.png"]
    assert figures[0].read_bytes() == PNG


def test_an_interrupt_while_writing_leaves_the_earlier_page_and_no_partial_file(
    tmp_path, monkeypatch
) -> None:
    from gaavoid_cosim.core.interrupt import Interrupted

    out = tmp_path / "r"
    _doc().write(out, "T")
    earlier = (out / "report.html").read_text()
    doc = _doc()
    doc.p("a second version")

    real = Path.write_text

    def stopped(self: Path, data: str, *args, **kwargs) -> int:
        if self.suffix == ".html":  # the signal lands halfway through the page
            real(self, data[: len(data) // 2], *args, **kwargs)
            raise Interrupted(15)
        return real(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", stopped)
    with pytest.raises(Interrupted):
        doc.write(out, "T")
    assert (out / "report.html").read_text() == earlier
    left = [p.name for p in out.rglob("*") if p.name.startswith(".partial-")]
    assert left == []
