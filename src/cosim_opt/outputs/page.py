"""The one builder of every HTML page cosim-opt writes (a run's report.html, a sensitivity
analysis's or a DOE's): one self-contained file, figures embedded, readable offline."""
from __future__ import annotations

import base64
import html
from pathlib import Path

from cosim_opt.files import write_atomic

BASE_CSS = """
body { font-family: system-ui, sans-serif; margin: 2rem auto; max-width: 1250px; color: #222; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.6rem; text-align: right; }
th { background: #f2f2f2; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1.5rem 0; } img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.9rem; } pre { background: #f7f7f7; padding: 1rem; overflow-x: auto; }
"""

# the browser tests read these: every figure decoded, no script error
LOAD_CHECK = """<script>
window.addEventListener("error", () => document.body.dataset.scriptErrors = "1");
window.addEventListener("load", () => {
  const images = [...document.images];
  document.body.dataset.imagesLoaded = images.filter(i => i.complete && i.naturalWidth > 0).length;
  document.body.dataset.images = images.length;
});
</script>"""


def tables_html(markdown: str) -> str:
    """The markdown tables of a text (rows starting with '|', the second row the rule) as HTML tables."""
    out: list[str] = []
    rows: list[list[str]] = []

    def flush() -> None:
        if rows:
            head, body = rows[0], rows[2:]
            out.append("<table><thead><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head)
                       + "</tr></thead><tbody>" + "".join(
                           "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body)
                       + "</tbody></table>")
            rows.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        else:
            flush()
    flush()
    return "\n".join(out)


def figures_html(folder: Path, names: list[str], captions: dict[str, str] | None = None) -> str:
    """The PNG files of a folder embedded as figures, each with its caption (default: its name)."""
    captions = captions or {}
    figures = []
    for name in names:
        data = base64.b64encode((folder / name).read_bytes()).decode("ascii")
        caption = html.escape(captions.get(name, name))
        figures.append(f'<figure><img alt="{caption}" src="data:image/png;base64,{data}">'
                       f"<figcaption>{caption}</figcaption></figure>")
    return "".join(figures)


def html_page(title: str, body: str, css: str = "") -> str:
    """A whole page: title (plain text), body (HTML), the shared style and any extra css."""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>{html.escape(title)}</title>
<style>{BASE_CSS}{css}</style></head>
<body>
{body}
{LOAD_CHECK}
</body></html>
"""


def write_page(path: Path, title: str, body: str, css: str = "") -> Path:
    """html_page written whole or not at all; returns its path."""
    write_atomic(path, html_page(title, body, css))
    return path
