"""Small HTML building blocks of the report: escaping, numbers, tables, embedded images.

Everything is inline: styles in a ``<style>`` element, figures as ``data:image/png``
URIs, no scripts and no external resources, so the file renders offline in any browser.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

STYLE = """
body { font-family: -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       margin: 1.5em auto; max-width: 72em; padding: 0 1em; color: #1a1a1a; }
h1 { font-size: 1.6em; border-bottom: 2px solid #345; padding-bottom: .2em; }
h2 { font-size: 1.3em; margin-top: 1.8em; border-bottom: 1px solid #bbb; }
h3 { font-size: 1.05em; margin-top: 1.2em; }
table { border-collapse: collapse; margin: .5em 0 1em; font-size: .88em; }
th, td { border: 1px solid #ccc; padding: .25em .5em; text-align: right; white-space: nowrap; }
th { background: #eef1f5; }
td.text, th.text { text-align: left; white-space: normal; }
tr:nth-child(even) td { background: #fafbfc; }
.banner { padding: .6em 1em; border-radius: 4px; margin: 1em 0; }
.failed { background: #fde2e1; border: 1px solid #d33; }
.complete { background: #e3f5e1; border: 1px solid #3a3; }
.status-ran { color: #060; } .status-skipped { color: #555; }
.status-failed { color: #b00; font-weight: bold; } .status-not-run { color: #a60; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: .85em; color: #444; }
.note { font-size: .88em; color: #333; } code { background: #f3f3f3; padding: 0 .2em; }
details { margin: .3em 0 1em; font-size: .88em; }
"""


def esc(value: Any) -> str:
    """HTML-escaped text of ``value``."""
    return html.escape(str(value), quote=True)


def number(value: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; ``—`` for None/NaN."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return str(value)
    try:
        x = float(value)
    except (TypeError, ValueError):
        return esc(value)
    if math.isnan(x):
        return "—"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def vector(values: Any, digits: int = 4) -> str:
    """``[a, b, c]`` with :func:`number` formatting."""
    if values is None:
        return "—"
    return "[" + ", ".join(number(v, digits) for v in values) + "]"


def table(header: Sequence[str], rows: Iterable[Sequence[str]], *, text_columns: int = 1) -> str:
    """A table; cells are HTML already (escape text with :func:`esc`).

    The first ``text_columns`` columns are left-aligned (names), the rest right-aligned.
    """

    def cell(tag: str, index: int, content: str) -> str:
        cls = ' class="text"' if index < text_columns else ""
        return f"<{tag}{cls}>{content}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(cell("td", i, c) for i, c in enumerate(row)) + "</tr>" for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>\n"


def figure(path: Path, caption: str) -> str:
    """The PNG at ``path`` embedded as a data URI, with a caption (empty if missing)."""
    path = Path(path)
    if not path.is_file():
        return ""
    data = path.read_bytes()
    if not data.startswith(PNG_SIGNATURE):
        return f'<p class="note">{esc(path.name)} is not a PNG file; not embedded.</p>'
    encoded = base64.b64encode(data).decode("ascii")
    return (
        f'<figure><img alt="{esc(caption)}" src="data:image/png;base64,{encoded}">'
        f"<figcaption>{esc(caption)}</figcaption></figure>\n"
    )


def bullet_list(items: Iterable[str]) -> str:
    """A ``<ul>`` of escaped items (empty string when there are none)."""
    entries = [f"<li>{esc(item)}</li>" for item in items]
    return f'<ul class="note">{"".join(entries)}</ul>\n' if entries else ""


def page(title: str, body: str) -> str:
    """A complete, self-contained HTML document."""
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title><style>{STYLE}</style></head>\n"
        f"<body>\n<h1>{esc(title)}</h1>\n{body}</body></html>\n"
    )
