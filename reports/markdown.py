"""The report as CommonMark (GitHub-flavoured tables, ``$$`` math).

All text passes through :func:`escape`: the characters that open markup
anywhere in a line (emphasis, code, links, images, tables, strikethrough,
math, raw HTML) are backslash-escaped or become entities (``<``, ``>``,
``&``), a line's first character is escaped when it could start a block
(heading, list, quote, rule), and GitHub's bare autolinks (``://``,
``www.``, e-mail ``@``) are broken, so text from a design file stays literal.
Figures are the SVG files written beside the report (``figures/``).
"""

from __future__ import annotations

import re

from .document import Code, Figure, Items, Math, Para, Table

__all__ = ["render_markdown", "escape"]

# Characters that open inline markup wherever they stand (CommonMark + GFM + $ math).
_INLINE = re.compile(r"([\\`*_{}\[\]|~$^@])")
# A first character that could open a block: heading, list, quote, rule, setext line.
_BLOCK_START = re.compile(r"^([#+\-=]|\d+(?=[.)]))")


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
    text = _INLINE.sub(r"\\\1", text)
    text = _BLOCK_START.sub(lambda m: m.group(1) + "\\" if m.group(1)[0].isdigit() else "\\" + m.group(1), text)
    return text.replace("://", "\\://").replace("www.", "www\\.")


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
