"""Sphinx extension: the pages of the docs that dracon itself knows best.

At ``builder-inited`` it writes, into ``docs/reference/`` (not kept in git):

- ``schema.md``, the design-file reference, from the validator's schema
  table :data:`dracon.design.schema.SCHEMA` (and the lists of built-in
  models and cases);
- ``cli.md``, the command-line reference, from the ``--help`` of every
  ``dracon`` command as :func:`dracon.cli.main` prints it.

The same functions are what ``tests/test_docs.py`` checks, so the pages
cannot drift from the code they describe. Run alone
(``python docs/_ext/dracon_docs.py``) it writes the pages without Sphinx;
``python docs/_ext/dracon_docs.py --refresh docs/tutorial.md`` (from the
repository's root) rewrites the outputs shown in a page's ``console`` blocks
that no longer match what the commands print.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import shlex
import sys
import tomllib
from pathlib import Path

from dracon.cli import main
from dracon.design import cases, models
from dracon.design.schema import SCHEMA

__all__ = ["schema_markdown", "cli_markdown", "cli_help", "cli_commands", "write_reference", "setup",
           "console_blocks", "run_shown", "same_line", "shown_in", "refresh_page"]

REFERENCE_DIR = Path(__file__).resolve().parents[1] / "reference"
HELP_COLUMNS = "88"  # argparse wraps --help to $COLUMNS: fixed, so the page is the same everywhere

_SPECIAL = re.compile(r"([\\*_\[\]<>|])")


def _md(text):
    """Markdown of plain text: special characters escaped outside `code` spans."""
    parts = text.split("`")
    for i in range(0, len(parts), 2):
        parts[i] = _SPECIAL.sub(r"\\\1", parts[i])
    # Inside code spans only the table's column separator needs escaping.
    for i in range(1, len(parts), 2):
        parts[i] = parts[i].replace("|", "\\|")
    return "`".join(parts)


def _cell(text):
    return _md(text) if text else ""


def _default(text):
    """A default as code when it is a TOML value (``0.001``, ``"optimal"``), else as text."""
    try:
        tomllib.loads(f"x = {text}")
    except tomllib.TOMLDecodeError:
        return _cell(text)
    return f"`{text}`"


def _table_markdown(t):
    head = f"({'schema-' + t.id.replace('_', '-')})=\n## {_md(t.title)}\n\n"
    where = f"Key paths: `{t.path}.KEY`.\n\n" if t.path else ""
    rows = ["| key | type | required or default | constraint | meaning |",
            "| --- | --- | --- | --- | --- |"]
    for f in t.fields:
        if f.required:
            req = "required" + (" for kind " + ", ".join(f.kinds) if f.kinds else "")
        else:
            req = f"default {_default(f.default)}" if f.default else "optional"
            req += " (kind " + ", ".join(f.kinds) + " only)" if f.kinds else ""
        typ = _cell(f.type) + (f", {_cell(f.unit)}" if f.unit else "")
        rows.append(f"| `{f.key}` | {typ} | {req} | {_cell(f.constraint)} | {_cell(f.doc)} |")
    return head + _md(t.doc) + "\n\n" + where + "\n".join(rows) + "\n"


def schema_markdown():
    """str: the design-file schema reference page (MyST Markdown)."""
    intro = (
        "(schema)=\n# Design-file reference\n\n"
        "Generated from `dracon.design.schema.SCHEMA`, the table the validator "
        "(`dracon.design.config`) takes its allowed and required keys from; "
        "`tests/test_docs.py` checks this page against the validator's answers. "
        "Every key not listed here is an error, as is a missing required key, a "
        "value of the wrong type, NaN or infinity, or a magnitude above 1e12. "
        "Values that are legal but almost surely mistakes give a warning naming "
        "the field (see {ref}`guide-warnings`).\n\n"
        "Built-in robot models (`robot = \"NAME\"`): "
        + ", ".join(f"`{m}`" for m in models.MODELS) + ".\n\n"
        "Built-in designs (`--case NAME`): "
        + ", ".join(f"`{c}`" for c in cases.case_names()) + ".\n\n"
    )
    return intro + "\n".join(_table_markdown(t) for t in SCHEMA)


def cli_help(argv):
    """str: what ``dracon ARGV`` prints on stdout (``argv`` ends in ``--help``)."""
    out = io.StringIO()
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = HELP_COLUMNS
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            main(list(argv))
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old
    return out.getvalue()


def cli_commands():
    """list of (name, summary): the commands ``dracon --help`` lists, in its order."""
    text = cli_help(["--help"])
    block = text.split("positional arguments:", 1)[1].split("\n\n", 1)[0]
    return [(m.group(1), m.group(2).strip())
            for m in re.finditer(r"^    ([a-z][a-z0-9-]*)\s+(.*)$", block, flags=re.M)]


def cli_markdown():
    """str: the command-line reference page (MyST Markdown)."""
    cmds = cli_commands()
    lines = ["(cli)=", "# Command-line reference", "",
             "Generated from the `--help` of every command, as `dracon COMMAND --help` "
             "prints it. A command that works on a design takes it as a FILE or as `--case NAME` "
             "(default: the paper's case); `--json` prints one JSON object on stdout.", "",
             "| command | what it does |", "| --- | --- |"]
    lines += [f"| {{ref}}`dracon {n} <cli-{n}>` | {_md(s)} |" for n, s in cmds]
    lines += ["", "## dracon", "", "```text", cli_help(["--help"]).rstrip(), "```", ""]
    for n, _ in cmds:
        lines += [f"(cli-{n})=", f"## dracon {n}", "", "```text", cli_help([n, "--help"]).rstrip(),
                  "```", ""]
    return "\n".join(lines)


def write_reference(directory=REFERENCE_DIR):
    """Write ``schema.md`` and ``cli.md`` into ``directory``; returns their paths.

    A file is rewritten only when its text changed, so Sphinx rebuilds only
    what is new.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in (("schema.md", schema_markdown()), ("cli.md", cli_markdown())):
        p = directory / name
        if not p.exists() or p.read_text(encoding="utf-8") != text:
            p.write_text(text, encoding="utf-8")
        paths.append(p)
    return paths


# ---------------------------------------------------------------------------
# Console blocks of the pages: "$ dracon ..." and what it printed.

NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_CONSOLE = re.compile(r"```console\n(.*?)```", flags=re.S)


def console_blocks(text):
    """list of (command, shown lines) of every ```console block of a page.

    The block's first line is ``$ dracon ...`` (a trailing ``# exit status N``
    gives the expected status); a line ``...`` stands for lines left out.
    """
    out = []
    for block in _CONSOLE.findall(text):
        first, *shown = block.rstrip("\n").split("\n")
        if not first.startswith("$ dracon "):
            raise ValueError(f"a console block must start with '$ dracon ', got {first!r}")
        out.append((first[2:], shown))
    return out


def run_shown(command, figures=None):
    """(exit status, expected status, stdout lines) of a shown command, run in-process.

    ``figures``: directory replacing the argument ``figures/`` (and its
    siblings ``c-code`` and ``report`` the arguments ``c-code/``, ``report/``).
    """
    line, _, comment = command.partition("#")
    status = re.search(r"exit status (\d+)", comment)
    # Output directories shown as figures/, c-code/, report/ go to a scratch
    # directory beside ``figures`` when one is given.
    scratch = {"figures/": figures} if figures is None else {
        d: figures.parent / d.rstrip("/") for d in ("figures/", "c-code/", "report/")}
    argv = [str(scratch[a]) if scratch.get(a) is not None else a for a in shlex.split(line)[1:]]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        got = main(argv)
    return got, int(status.group(1)) if status else 0, out.getvalue().rstrip("\n").split("\n")


def same_line(shown, real):
    """Equal text; numbers equal to 1e-2 relative + 1e-6 absolute.

    The certified bounds stop at a 1 % gap, and the optimizers' witnesses and
    point sets may differ in their last digits from run to run.
    """
    a, b = " ".join(shown.split()), " ".join(real.split())
    if NUMBER.sub("#", a) != NUMBER.sub("#", b):
        return False
    return all(math.isclose(float(x), float(y), rel_tol=1e-2, abs_tol=1e-6)
               for x, y in zip(NUMBER.findall(a), NUMBER.findall(b)))


def shown_in(shown, real):
    """True when every run of shown lines between ``...`` appears in ``real``, in order."""
    chunks = [[]]
    for s in shown:
        if s == "...":
            chunks.append([])
        else:
            chunks[-1].append(s)
    pos = 0
    for chunk in (c for c in chunks if c):
        for i in range(pos, len(real) - len(chunk) + 1):
            if all(same_line(s, r) for s, r in zip(chunk, real[i:i + len(chunk)])):
                pos = i + len(chunk)
                break
        else:
            return False
    return True


def _elided(shown, real):
    """``real`` cut as ``shown`` was: only lines like a shown one, ``...`` for the rest."""
    if "..." not in shown:
        return real
    skeletons = {NUMBER.sub("#", " ".join(s.split())) for s in shown if s != "..."}
    out = []
    for r in real:
        if NUMBER.sub("#", " ".join(r.split())) in skeletons:
            out.append(r)
        elif not out or out[-1] != "...":
            out.append("...")
    return out


def refresh_page(path, figures="figures"):
    """Rewrite the outputs of a page's console blocks that no longer match.

    A block that still matches is left alone; one that does not gets the real
    output, cut where the old one was cut. Run it after a change of the
    outputs, then read the page's text again. Returns the commands rewritten.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    changed = []

    def redo(m):
        first, *shown = m.group(1).rstrip("\n").split("\n")
        got, expected, real = run_shown(first[2:], Path(figures))
        if got != expected:
            raise RuntimeError(f"{first[2:]!r} exited {got}, the page says {expected}")
        if shown_in(shown, real):
            return m.group(0)
        changed.append(first[2:])
        return "```console\n" + "\n".join([first, *_elided(shown, real)]) + "\n```"

    new = _CONSOLE.sub(redo, text)
    if new != text:
        path.write_text(new, encoding="utf-8")
    return changed


def _builder_inited(app):
    write_reference(Path(app.srcdir) / "reference")


def setup(app):
    """Sphinx entry point."""
    app.connect("builder-inited", _builder_inited)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":  # pragma: no cover
    if sys.argv[1:2] == ["--refresh"]:
        for page in sys.argv[2:]:
            for cmd in refresh_page(page):
                print(f"{page}: rewrote the output of {cmd}")
    else:
        for p in write_reference():
            print(f"wrote {p}")
