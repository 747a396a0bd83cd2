"""Every example in the README runs (the shell lines through the CLI in-process)."""

import re
import shlex
from pathlib import Path

import pytest

from dracon.cli import main
from dracon.reports import figures

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")


def blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_python_example_runs(shared_stages):
    # api.design / api.verify answer from the session's memo (tests/conftest.py).
    (code,) = blocks("python")
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)  # our own documentation, not input
    assert ns["r"].eigen.min > 0


USE = [line.split("#")[0].strip() for line in blocks("sh")[2].splitlines() if line.strip()]


@pytest.mark.parametrize("line", USE)
def test_use_lines_run(line, tmp_path, capsys, monkeypatch, shared_stages):
    # The stages answer from the session's memo (tests/conftest.py): the
    # paper's verify and propose are computed once for this file and the
    # others that use them; the CLI's parsing, printing and status still run.
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    argv = shlex.split(line)
    assert argv[0] == "dracon"
    argv = [str(tmp_path / "figures") if a == "figures/" else a for a in argv[1:]]
    # `--out figures/`: the CLI hands the run to write_figures with that directory (checked
    # below); the drawing itself (about 1.5 s of CPU for the paper's nine figures, SVG and
    # PNG) is not repeated here: tests/test_simulate.py::test_write_figures draws the paper's
    # figures and checks them (tests/test_docs.py checks the tutorial's `--out figures/` alike).
    drawn = []
    monkeypatch.setattr(figures, "write_figures", lambda res, out: drawn.append((res, out)) or [])
    status = main(argv)
    # verify fails its checks on both shipped cases (the paper's bounds; the
    # robust case's closure), exit 1; all else 0.
    expected = 1 if argv[:1] == ["verify"] else 0
    assert status == expected, capsys.readouterr().err
    if "--out" in argv:
        (res, out), = drawn
        assert out == str(tmp_path / "figures") and res is shared_stages.simulate()
    else:
        assert drawn == []
