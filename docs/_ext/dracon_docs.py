"""Sphinx extension: the pages of the docs that dracon itself knows best.

At ``builder-inited`` it writes, into ``docs/reference/`` (not kept in git):

- ``schema.md``, the design-file reference, from the validator's schema
  table :data:`dracon.design.schema.SCHEMA` (and the lists of built-in
  models and cases);
- ``cli.md``, the command-line reference, from the ``--help`` of every
  ``dracon`` command as :func:`dracon.cli.main` prints it.

The same functions are what ``tests/test_docs.py`` checks, so the pages
cannot drift from the code they describe. Run alone
(``python docs/_ext/dracon_docs.py``) it writes the pages without Sphinx.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import tomllib
from pathlib import Path

from dracon.cli import main
from dracon.design import cases, models
from dracon.design.schema import SCHEMA

__all__ = ["schema_markdown", "cli_markdown", "cli_help", "cli_commands", "write_reference", "setup"]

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


def _builder_inited(app):
    write_reference(Path(app.srcdir) / "reference")


def setup(app):
    """Sphinx entry point."""
    app.connect("builder-inited", _builder_inited)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":  # pragma: no cover
    for path in write_reference():
        print(f"wrote {path}")
