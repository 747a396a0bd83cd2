"""The report as CommonMark (GitHub-flavoured tables, ``$$`` math).

All text passes through :func:`escape`: every ASCII punctuation character
CommonMark may give meaning to is backslash-escaped, and ``<``, ``>``,
``&`` become entities, so names from a design file stay literal text.
Figures are the SVG files written beside the report (``figures/``).
"""

from __future__ import annotations

import re

from .document import Code, Figure, Items, Math, Para, Table

__all__ = ["render_markdown", "escape"]

# CommonMark: any ASCII punctuation may be backslash-escaped.
_PUNCT = re.compile(r"([\\`*_{}\[\]()#+\-.!|~\"'$:=^])")


def escape(text):
    """Plain text made literal in Markdown (one line; newlines become spaces).

    Parameters
    ----------
    text : str

    Returns
    -------
    str
    """
    text = " ".join(str(text).split())
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _PUNCT.sub(r"\\\1", text)


def _table(t):
    out = []
    if t.caption:
        out += [f"**{escape(t.caption)}**", ""]
    out.append("| " + " | ".join(escape(h) for h in t.header) + " |")
    out.append("|" + "---|" * len(t.header))
    out += ["| " + " | ".join(escape(c) for c in row) + " |" for row in t.rows]
    return "\n".join(out)


def _fence(text):
    # A fence longer than any run of backticks inside.
    longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
    return "`" * max(3, longest + 1)


def _block(b):
    if isinstance(b, Para):
        lead = {"fail": "**Failed:** ", "note": "", "pass": ""}.get(b.kind, "")
        return lead + escape(b.text)
    if isinstance(b, Items):
        return "\n".join(f"- {escape(i)}" for i in b.items)
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Math):
        return f"$$\n\\mathrm{{{b.label}}} = {b.latex}\n$$" if re.fullmatch(r"[A-Za-z]+", b.label) else \
            f"{escape(b.label)} =\n\n$$\n{b.latex}\n$$"
    if isinstance(b, Figure):
        return f"![{escape(b.caption)}](figures/{b.stem}.svg)\n\n*{escape(b.caption)}*"
    if isinstance(b, Code):
        f = _fence(b.text)
        return f"{f}text\n{b.text}\n{f}"
    raise TypeError(f"unknown block {type(b).__name__}")


def render_markdown(doc):
    """The document as Markdown.

    Parameters
    ----------
    doc : Document

    Returns
    -------
    str
    """
    out = [f"# {escape(doc.title)}", "", escape(doc.subtitle), "", escape(doc.timestamp), ""]
    for s in doc.sections:
        out += [f"## {escape(s.title)}", ""]
        for b in s.blocks:
            out += [_block(b), ""]
    return "\n".join(out)
