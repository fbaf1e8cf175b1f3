"""The one page builder behind every report.html: tables from markdown, figures embedded
byte for byte, one document whose text is escaped."""
from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path

from cosim_opt.outputs import page


class Cells(HTMLParser):
    """Every table's cells, row by row, as a browser would read them."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self.cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self.cell is not None:
            self.tables[-1][-1].append("".join(self.cell))
            self.cell = None

    def handle_data(self, data: str) -> None:
        if self.cell is not None:
            self.cell.append(data)


def test_markdown_tables_become_html_tables_with_their_cells_escaped() -> None:
    markdown = "| a | b<c |\n|---|---|\n| 1 | x&y |\n\ntext between\n| k |\n|---|\n| 2 |\n"
    parser = Cells()
    parser.feed(page.tables_html(markdown))
    assert parser.tables == [[["a", "b<c"], ["1", "x&y"]], [["k"], ["2"]]]


def test_figures_are_embedded_byte_for_byte_with_their_captions(tmp_path: Path) -> None:
    data = bytes(range(256)) * 3
    (tmp_path / "f.png").write_bytes(data)
    text = page.figures_html(tmp_path, ["f.png"], {"f.png": "a <caption>"})
    embedded = re.search(r'src="data:image/png;base64,([^"]+)"', text)
    assert embedded and base64.b64decode(embedded.group(1)) == data
    assert "<figcaption>a &lt;caption&gt;</figcaption>" in text


def test_a_page_is_one_escaped_document_written_whole(tmp_path: Path) -> None:
    path = page.write_page(tmp_path / "report.html", "study <x>", "<p>body</p>", ".extra { color: red; }")
    text = path.read_text()
    assert text.startswith("<!doctype html>") and text.count("<html") == 1 and text.rstrip().endswith("</html>")
    assert "<title>study &lt;x&gt;</title>" in text and "<p>body</p>" in text and ".extra { color: red; }" in text
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind
