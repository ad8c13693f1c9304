"""A small document model for the HTML + Markdown reports."""

from __future__ import annotations

import base64
import html
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from gaavoid_cosim.experiments.outfolder import written


@dataclass
class ReportDocument:
    """Headings, paragraphs, lists, tables and figures, rendered twice.

    :meth:`markdown` writes figures as links to PNG files; :meth:`html` embeds
    them as base64 PNG so the page is one self-contained file.  Inline
    ``**bold**``, ``*italic*`` and ```code``` are rendered in the HTML.
    """

    blocks: list[tuple] = field(default_factory=list)
    figures: dict[str, bytes] = field(default_factory=dict)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def items(self, lines: Sequence[str]) -> None:
        self.blocks.append(("ul", list(lines)))

    def table(self, header: Sequence[object], rows: Sequence[Sequence[object]]) -> None:
        """A table; cells are shown as ``str(cell)``."""
        self.blocks.append(("table", [str(c) for c in header], [[str(c) for c in r] for r in rows]))

    def figure(self, name: str, png: bytes, caption: str) -> None:
        if name in self.figures:
            raise ValueError(f"figure {name!r} added twice")
        self.figures[name] = png
        self.blocks.append(("figure", name, caption))

    def write(
        self, out_dir: str | os.PathLike[str], title: str, figure_dir: str = "figures"
    ) -> tuple[Path, Path, list[Path]]:
        """Write ``report.html``, ``report.md`` and the figures' PNG files into ``out_dir``.

        Every file is written under a temporary name and renamed into place
        (:func:`~gaavoid_cosim.experiments.outfolder.written`): a signal or a
        full disk while a file is written leaves the earlier file, never half
        of one.  The figures go first and the two pages last, so a page never
        links a figure that is not yet on disk.

        Parameters
        ----------
        out_dir : path
            The report folder (created if missing).
        title : str
            The HTML page's title.
        figure_dir : str
            The figures' folder, relative to ``out_dir``.

        Returns
        -------
        tuple
            The HTML page, the Markdown page and the figures' paths.
        """
        out = Path(out_dir)
        figs = out / figure_dir
        figs.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, png in self.figures.items():
            path = figs / f"{name}.png"
            with written(path) as tmp:
                tmp.write_bytes(png)
            paths.append(path)
        html_path, md_path = out / "report.html", out / "report.md"
        with written(html_path) as tmp:
            tmp.write_text(self.html(title), encoding="utf-8")
        with written(md_path) as tmp:
            tmp.write_text(self.markdown(figure_dir), encoding="utf-8")
        return html_path, md_path, paths

    def markdown(self, figure_dir: str = "figures") -> str:
        out = []
        for block in self.blocks:
            kind = block[0]
            if kind == "h":
                out.append("#" * block[1] + " " + block[2])
            elif kind == "p":
                out.append(block[1])
            elif kind == "ul":
                out.append("\n".join(f"- {line}" for line in block[1]))
            elif kind == "table":
                header, rows = block[1], block[2]

                def cells(r: Sequence[str]) -> str:
                    return "| " + " | ".join(c.replace("|", "\\|") for c in r) + " |"

                lines = [cells(header), "|" + "|".join("---" for _ in header) + "|"]
                lines += [cells(r) for r in rows]
                out.append("\n".join(lines))
            elif kind == "figure":
                out.append(f"![{block[2]}]({figure_dir}/{block[1]}.png)\n\n*{block[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        def inline(text: str) -> str:
            text = html.escape(text)
            text = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", text)
            text = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<i>\1</i>", text)
            return re.sub(r"`(.+?)`", r"<code>\1</code>", text)

        body = []
        for block in self.blocks:
            kind = block[0]
            if kind == "h":
                body.append(f"<h{block[1]}>{inline(block[2])}</h{block[1]}>")
            elif kind == "p":
                body.append(f"<p>{inline(block[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{inline(x)}</li>" for x in block[1]) + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{inline(c)}</th>" for c in block[1])
                rows = "".join(
                    "<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in block[2]
                )
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif kind == "figure":
                data = base64.b64encode(self.figures[block[1]]).decode("ascii")
                body.append(
                    f'<figure><img alt="{html.escape(block[2])}" '
                    f'src="data:image/png;base64,{data}"><figcaption>{inline(block[2])}'
                    "</figcaption></figure>"
                )
        style = (
            "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
            "line-height:1.45;color:#222}table{border-collapse:collapse;margin:1em 0;"
            "font-size:90%}th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}"
            "th{background:#eee}td:first-child,th:first-child{text-align:left}"
            "figure{margin:1.5em 0}img{max-width:100%}figcaption{font-style:italic;"
            "font-size:90%}code{background:#f3f3f3;padding:0 3px}"
        )
        return (
            '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{html.escape(title)}</title><style>{style}</style></head><body>\n"
            + "\n".join(body)
            + "\n</body></html>\n"
        )
