"""The report's page: content blocks rendered by a Jinja2 template with autoescaping.

The report is built from files that other programs may have written (a foreign
``calibration.yaml`` in the output folder, a noise file mailed around), so no string
from a file ever becomes markup: :mod:`imucal.report.build` turns the files into plain
text held in the blocks below (:class:`Paragraph`, :class:`Table`, ...), and the single
template (:data:`TEMPLATE`) renders them with Jinja2's autoescaping on. Markup comes only
from the template; the only value inserted unescaped is the style sheet, a constant of
this module.

Figures are embedded as ``data:image/png`` URIs, and only PNG files that lie inside the
output folder (after resolving ``..`` and symbolic links): a name from a file cannot make
the report read, and publish, a file outside it (:func:`embed_figure`).

Everything is inline: no scripts, no external resources, so the file renders offline in
any browser.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from jinja2 import DictLoader, Environment, StrictUndefined

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

STYLE = """
body { font-family: -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       margin: 1.5em auto; max-width: 72em; padding: 0 1em; color: #1a1a1a; }
h1 { font-size: 1.6em; border-bottom: 2px solid #345; padding-bottom: .2em; }
h2 { font-size: 1.3em; margin-top: 1.8em; border-bottom: 1px solid #bbb; }
h3 { font-size: 1.05em; margin-top: 1.2em; }
.scroll { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: .5em 0 1em; font-size: .85em; }
th, td { border: 1px solid #ccc; padding: .25em .45em; text-align: right; }
td { white-space: nowrap; } th { white-space: normal; }
th { background: #eef1f5; }
td.text, th.text { text-align: left; white-space: normal; }
td.wrap { white-space: normal; text-align: left; max-width: 28em; }
tr:nth-child(even) td { background: #fafbfc; }
.banner { padding: .6em 1em; border-radius: 4px; margin: 1em 0; }
.failed { background: #fde2e1; border: 1px solid #d33; }
.complete { background: #e3f5e1; border: 1px solid #3a3; }
.status-ran { color: #060; } .status-skipped { color: #555; }
.status-failed { color: #b00; font-weight: bold; } .status-not-run { color: #a60; }
.answers td { white-space: normal; text-align: left; vertical-align: top; }
.mark { font-weight: bold; text-align: center !important; white-space: nowrap !important; }
.mark-pass { background: #e3f5e1 !important; color: #060; }
.mark-doubt { background: #fff4d6 !important; color: #8a5a00; }
.mark-fail { background: #fde2e1 !important; color: #b00; }
.mark-none { color: #555; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .85em; color: #444; max-width: 60em; }
.note { font-size: .88em; color: #333; } code { background: #f3f3f3; padding: 0 .2em;
        overflow-wrap: anywhere; }
details { margin: .3em 0 1em; font-size: .88em; }
p, li, summary, figcaption, td.wrap, .banner { overflow-wrap: anywhere; }
td.text { overflow-wrap: break-word; }
"""

TEMPLATE = """{% macro render(block) -%}
{% if block.kind == "heading" %}<h3>{{ block.text }}</h3>
{% elif block.kind == "paragraph" %}<p{% if block.note %} class="note"{% endif %}>
{%- for part in block.parts %}{% if part.code %}<code>{{ part.text }}</code>
{%- elif part.bold %}<b>{{ part.text }}</b>{% else %}{{ part.text }}{% endif %}{% endfor %}</p>
{% elif block.kind == "banner" %}<div class="banner {{ block.state }}"><b>{{ block.title }}</b>
{%- if block.text %} {{ block.text }}{% endif %}
{%- for line in block.lines %}<br>{{ line }}{% endfor %}</div>
{% elif block.kind == "bullets" %}<ul class="note">
{%- for item in block.items %}<li>{{ item }}</li>{% endfor %}</ul>
{% elif block.kind == "details" %}<details><summary>{{ block.summary }}</summary>
<ul class="note">{% for item in block.items %}<li>{{ item }}</li>{% endfor %}</ul></details>
{% elif block.kind == "table" %}<div class="scroll">
<table{% if block.css %} class="{{ block.css }}"{% endif %}><thead><tr>
{%- for h in block.header -%}
<th{% if loop.index0 < block.text_columns or loop.index0 in block.wrap_columns %}
 class="text"{% endif %}>{{ h }}</th>
{%- endfor %}</tr></thead><tbody>
{%- for row in block.rows %}<tr>
{%- for cell in row %}{{ render_cell(block, loop.index0, cell) }}{% endfor %}</tr>
{% endfor %}</tbody></table></div>
{% elif block.kind == "figure" %}<figure><img alt="{{ block.caption }}"
 src="{{ block.src }}" width="{{ block.width }}" height="{{ block.height }}">
<figcaption>{{ block.caption }}</figcaption></figure>
{%- endif %}
{%- endmacro %}
{% macro render_cell(block, index, cell) -%}
{%- set cls = [] -%}
{%- if index < block.text_columns %}{% set _ = cls.append("text") %}{% endif -%}
{%- if index in block.wrap_columns %}{% set _ = cls.append("wrap") %}{% endif -%}
{%- if cell.css %}{% set _ = cls.append(cell.css) %}{% endif -%}
<td{% if cls %} class="{{ cls|join(' ') }}"{% endif %}>{{ cell.text }}</td>
{%- endmacro %}
<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{{ title }}</title><style>{{ style|safe }}</style></head>
<body>
<h1>{{ title }}</h1>
{% for section in sections %}
{% if section.title %}<h2>{{ section.title }}</h2>{% endif %}
{% for block in section.blocks %}{{ render(block) }}
{% endfor %}{% endfor %}
</body></html>
"""

_ENVIRONMENT = Environment(
    loader=DictLoader({"report.html": TEMPLATE}),
    autoescape=True,  # every value from the blocks is escaped
    undefined=StrictUndefined,
    trim_blocks=False,
    keep_trailing_newline=True,
)


# ------------------------------------------------------------------------------ blocks


@dataclass(frozen=True)
class Text:
    """A run of plain text in a paragraph; ``code``/``bold`` choose how it is set."""

    text: str
    code: bool = False
    bold: bool = False


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of text runs (``note``: the smaller type of explanations)."""

    parts: tuple[Text, ...]
    note: bool = False
    kind: ClassVar[str] = "paragraph"


@dataclass(frozen=True)
class Heading:
    """A sub-heading (``<h3>``)."""

    text: str
    kind: ClassVar[str] = "heading"


@dataclass(frozen=True)
class Banner:
    """A coloured box: ``state`` is ``"complete"`` or ``"failed"``."""

    state: str
    title: str
    text: str = ""
    lines: tuple[str, ...] = ()
    kind: ClassVar[str] = "banner"


@dataclass(frozen=True)
class Bullets:
    """A list of items."""

    items: tuple[str, ...]
    kind: ClassVar[str] = "bullets"


@dataclass(frozen=True)
class Details:
    """A folded list (``<details>``) with a one-line summary."""

    summary: str
    items: tuple[str, ...]
    kind: ClassVar[str] = "details"


@dataclass(frozen=True)
class Cell:
    """A table cell: text and an optional style class (e.g. ``mark-pass``)."""

    text: str
    css: str = ""


@dataclass(frozen=True)
class Table:
    """A table of plain-text cells.

    The first ``text_columns`` columns are left-aligned (names), the rest right-aligned;
    ``wrap_columns`` may break lines (long notes), the others do not.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[Cell, ...], ...]
    text_columns: int = 1
    wrap_columns: frozenset[int] = field(default_factory=frozenset)
    css: str = ""
    kind: ClassVar[str] = "table"


@dataclass(frozen=True)
class Figure:
    """An embedded PNG (``src`` a ``data:image/png;base64,`` URI) with its caption."""

    caption: str
    src: str
    width: int
    height: int
    kind: ClassVar[str] = "figure"


Block = Paragraph | Heading | Banner | Bullets | Details | Table | Figure


@dataclass(frozen=True)
class Section:
    """A numbered part of the report: a title (``<h2>``, may be empty) and its blocks."""

    title: str
    blocks: tuple[Block, ...]


# ------------------------------------------------------------------------------ helpers


def paragraph(*parts: str | Text, note: bool = False) -> Paragraph:
    """A paragraph from strings (plain text) and :class:`Text` runs."""
    return Paragraph(tuple(p if isinstance(p, Text) else Text(p) for p in parts), note=note)


def note(*parts: str | Text) -> Paragraph:
    """A paragraph in the smaller type of explanations."""
    return paragraph(*parts, note=True)


def table(
    header: Sequence[str],
    rows: Iterable[Sequence[str | Cell]],
    *,
    text_columns: int = 1,
    wrap_columns: Iterable[int] = (),
    css: str = "",
) -> Table:
    """A :class:`Table` from plain strings (or :class:`Cell`)."""
    return Table(
        header=tuple(header),
        rows=tuple(tuple(c if isinstance(c, Cell) else Cell(c) for c in row) for row in rows),
        text_columns=text_columns,
        wrap_columns=frozenset(wrap_columns),
        css=css,
    )


def bullets(items: Iterable[str]) -> list[Block]:
    """A :class:`Bullets` block, or nothing when there are no items."""
    entries = tuple(str(item) for item in items)
    return [Bullets(entries)] if entries else []


def number(value: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; ``—`` for None/NaN.

    A value that rounds to zero at that precision is written ``0`` (never ``-0``).
    Anything that is not a number is returned as its text (escaped by the template).
    """
    if value is None:
        return "—"
    if isinstance(value, bool):
        return str(value)
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return str(value)
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    if x == 0:
        return "0"
    text = f"{x:.{digits}g}" if 1e-3 <= abs(x) < 1e5 else f"{x:.{digits - 1}e}"
    return "0" if float(text) == 0 else text


def finite(value: Any) -> float | None:
    """``value`` as a finite float, or None (foreign files may hold anything there)."""
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return x if math.isfinite(x) else None


def vector(values: Any, digits: int = 4) -> str:
    """``[a, b, c]`` with :func:`number` formatting (``—`` when not a sequence of numbers)."""
    if values is None:
        return "—"
    if isinstance(values, str | bytes) or not isinstance(values, Iterable):
        return number(values, digits)
    return "[" + ", ".join(number(v, digits) for v in values) + "]"


def inside(path: Path, folder: Path) -> bool:
    """Whether ``path`` lies inside ``folder`` once ``..`` and symbolic links are resolved."""
    try:
        Path(path).resolve().relative_to(Path(folder).resolve())
    except (ValueError, OSError):
        return False
    return True


def _png_size(data: bytes) -> tuple[int, int]:
    """Width and height (px) from a PNG's IHDR chunk."""
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def embed_figure(path: Path, caption: str, *, root: Path) -> list[Block]:
    """The PNG at ``path`` as a :class:`Figure`, when it lies inside ``root``.

    Parameters
    ----------
    path
        The PNG file.
    caption
        Plain-text caption.
    root
        The output folder: a file outside it (a ``..`` in a name from a foreign file, a
        symbolic link) is never read; the report says so instead.

    Returns
    -------
    ``[]`` when the file is missing, a note when it is outside ``root`` or not a PNG,
    else ``[Figure]``.
    """
    path = Path(path)
    if not inside(path, root):
        return [note(f"A figure path outside the output folder ({path.name}) was not embedded.")]
    if not path.is_file():
        return []
    data = path.read_bytes()
    if not data.startswith(PNG_SIGNATURE) or len(data) < 24:
        return [note(f"{path.name} is not a PNG file; not embedded.")]
    width, height = _png_size(data)
    encoded = base64.b64encode(data).decode("ascii")
    return [Figure(caption, f"data:image/png;base64,{encoded}", width, height)]


def page(title: str, sections: Sequence[Section]) -> str:
    """A complete, self-contained HTML document (every value escaped)."""
    text = _ENVIRONMENT.get_template("report.html").render(
        title=title, style=STYLE, sections=list(sections)
    )
    return text.lstrip()
