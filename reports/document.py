"""The design report as a small document tree, rendered by :mod:`.html` and :mod:`.markdown`.

Every piece of text in the tree is plain text: the renderers escape it for
their format, so a design name such as ``<script>`` or ``*x*`` cannot
inject markup. Only two kinds of block carry markup, and neither is built
from a design file's text: :class:`Math` (MathML printed by sympy from
expressions whose symbols are dracon's own, ``q1``, ``dq1``, ...) and
:class:`Figure` (SVG drawn by matplotlib, whose text nodes matplotlib
escapes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Para", "Items", "Table", "Math", "Figure", "Code", "Section", "Document"]


@dataclass(frozen=True)
class Para:
    """A paragraph of plain text; ``kind`` ``"note"`` / ``"fail"`` / ``"pass"`` styles it."""

    text: str
    kind: str = ""


@dataclass(frozen=True)
class Items:
    """A bulleted list of plain-text items."""

    items: tuple


@dataclass(frozen=True)
class Table:
    """A table of plain-text cells.

    Attributes
    ----------
    header : tuple of str
    rows : tuple of tuple of str
    caption : str
    verdict_column : int or None
        Column whose cells (``pass``, ``fail``, ...) are coloured in HTML.
    """

    header: tuple
    rows: tuple
    caption: str = ""
    verdict_column: int | None = None


@dataclass(frozen=True)
class Math:
    """A displayed equation ``label = ...``.

    Attributes
    ----------
    label : str
        Plain text, e.g. ``"M(q)"``.
    mathml : str
        Presentation MathML of the right-hand side (no ``<math>`` wrapper).
    latex : str
        The same in LaTeX (for Markdown).
    """

    label: str
    mathml: str
    latex: str


@dataclass(frozen=True)
class Figure:
    """A figure: SVG markup (inline in HTML) and the file stem it is written as."""

    stem: str
    caption: str
    svg: str


@dataclass(frozen=True)
class Code:
    """Preformatted plain text (a file list, a command)."""

    text: str


@dataclass(frozen=True)
class Section:
    """A titled section; ``key`` is its HTML id and results.json key (ASCII, ours)."""

    key: str
    title: str
    blocks: tuple = field(default_factory=tuple)


@dataclass(frozen=True)
class Document:
    """The whole report: title, subtitle, the one timestamp line, sections."""

    title: str
    subtitle: str
    timestamp: str
    sections: tuple
