"""The report as one self-contained HTML5 file.

Figures are inline SVG, equations MathML, the style sheet is inline (with
print rules); the file refers to nothing outside itself: no script, no
font, no image, no URL of any kind (matplotlib's ``xmlns`` declarations,
DOCTYPE and RDF metadata are dropped from each SVG; HTML5 does not need
them). All text is escaped with :func:`html.escape`.
"""

from __future__ import annotations

import html
import re

from .document import Code, Figure, Items, Math, Para, Table

__all__ = ["render_html", "inline_svg"]

_CSS = """
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; max-width: 60em; margin: 2em auto;
       padding: 0 1em; color: #111; line-height: 1.45; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #aaa; margin-top: 2em; }
.subtitle, .stamp { color: #444; } .stamp { font-size: 0.85em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; vertical-align: top; text-align: left; }
th { background: #eee; } caption { caption-side: top; text-align: left; font-weight: bold; padding: 0.3em 0; }
td.v-good { background: #e3f4e3; } td.v-bad { background: #fbe3e3; } td.v-open { background: #fff4d6; }
p.note { background: #f4f4f4; padding: 0.4em 0.6em; border-left: 3px solid #999; }
p.fail { background: #fbe3e3; padding: 0.4em 0.6em; border-left: 3px solid #c33; }
p.pass { background: #e3f4e3; padding: 0.4em 0.6em; border-left: 3px solid #3a3; }
figure { margin: 1em 0; } figure svg { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #333; }
pre { background: #f6f6f6; padding: 0.5em; overflow-x: auto; font-size: 0.85em; }
.eq { overflow-x: auto; margin: 0.6em 0; }
nav ol { columns: 2; font-size: 0.9em; }
@media print {
  body { max-width: none; margin: 0; font-size: 10pt; }
  nav { display: none; }
  h2 { break-after: avoid; } figure, table, .eq { break-inside: avoid; }
  .eq { overflow: visible; font-size: 85%; }
  td.v-good, td.v-bad, td.v-open, p.fail, p.pass, th { -webkit-print-color-adjust: exact;
       print-color-adjust: exact; }
  pre { white-space: pre-wrap; }
}
"""

_E = html.escape


_VERDICTS = {"pass": "good", "passed": "good", "holds": "good", "agrees": "good", "ok": "good",
             "fail": "bad", "fails": "bad", "failed": "bad", "differs": "bad",
             "undecided": "open", "not": "open", "skipped": "open"}


def _verdict_class(text):
    word = re.match(r"[a-z]+", text.strip().lower())
    kind = _VERDICTS.get(word.group(0)) if word else None
    return f' class="v-{kind}"' if kind else ""


def _table(t):
    out = ["<table>"]
    if t.caption:
        out.append(f"<caption>{_E(t.caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_E(h)}</th>" for h in t.header) + "</tr></thead><tbody>")
    for row in t.rows:
        cells = []
        for j, c in enumerate(row):
            cls = _verdict_class(c) if j == t.verdict_column else ""
            cells.append(f"<td{cls}>{_E(c)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def inline_svg(svg, prefix):
    """matplotlib's SVG made fit to be inlined in HTML5 with others.

    Parameters
    ----------
    svg : str
        A whole SVG document as matplotlib writes it.
    prefix : str
        Prepended to every ``id`` (and its references) so that several
        figures in one page do not share ids. ASCII letters, digits, ``_``.

    Returns
    -------
    str
        The ``<svg>`` element without XML declaration, DOCTYPE, metadata or
        namespace declarations; ``xlink:href`` becomes ``href``.
    """
    svg = svg[svg.index("<svg"):]
    svg = re.sub(r"<metadata>.*?</metadata>", "", svg, flags=re.S)
    svg = re.sub(r'\s+xmlns(:\w+)?="[^"]*"', "", svg)
    svg = svg.replace("xlink:href=", "href=")
    svg = re.sub(r'\bid="([^"]+)"', lambda m: f'id="{prefix}{m.group(1)}"', svg)
    svg = re.sub(r'href="#([^"]+)"', lambda m: f'href="#{prefix}{m.group(1)}"', svg)
    return re.sub(r"url\(#([^)]+)\)", lambda m: f"url(#{prefix}{m.group(1)})", svg)


def _block(b):
    if isinstance(b, Para):
        cls = f' class="{b.kind}"' if b.kind else ""
        return f"<p{cls}>{_E(b.text)}</p>"
    if isinstance(b, Items):
        return "<ul>" + "".join(f"<li>{_E(i)}</li>" for i in b.items) + "</ul>"
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Math):
        return (f'<div class="eq"><math display="block"><mrow><mtext>{_E(b.label)}</mtext><mo>=</mo>'
                f"{b.mathml}</mrow></math></div>")
    if isinstance(b, Figure):
        return (f'<figure id="fig-{b.stem}">{inline_svg(b.svg, b.stem + "-")}'
                f"<figcaption>{_E(b.caption)}</figcaption></figure>")
    if isinstance(b, Code):
        return f"<pre>{_E(b.text)}</pre>"
    raise TypeError(f"unknown block {type(b).__name__}")


def render_html(doc):
    """The document as one HTML5 page.

    Parameters
    ----------
    doc : Document

    Returns
    -------
    str
    """
    toc = "".join(f'<li><a href="#{s.key}">{_E(s.title)}</a></li>' for s in doc.sections)
    body = []
    for s in doc.sections:
        body.append(f'<section id="{s.key}"><h2>{_E(s.title)}</h2>')
        body.extend(_block(b) for b in s.blocks)
        body.append("</section>")
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_E(doc.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_E(doc.title)}</h1>",
        f'<p class="subtitle">{_E(doc.subtitle)}</p>',
        f'<p class="stamp">{_E(doc.timestamp)}</p>',
        f"<nav><ol>{toc}</ol></nav>",
        *body,
        "</body></html>",
        "",
    ])
