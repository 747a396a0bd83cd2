"""An output dracon cannot write is a clear input error, found before any work (dracon/writable.py).

``os.access`` says yes to root everywhere (this project's machines run the
tests as root), so the commands that write try it: they make and remove an
empty directory in the output's folder before they compute anything.
``/proc`` takes no new entry even from root (Linux). A write that fails
later (disk full) is the same kind of error, naming the output, with
nothing left behind.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from dracon import api
from dracon.cli import main
from dracon.errors import DesignError

PROC = Path("/proc")
needs_proc = pytest.mark.skipif(not PROC.is_dir(), reason="needs Linux's /proc")


class Forbidden:
    """A compute step that must not run: the output was refused first."""

    def __init__(self, name):
        self.name = name

    def __call__(self, *args, **kwargs):
        raise AssertionError(f"{self.name} ran before the output was checked")


@needs_proc
@pytest.mark.parametrize("argv,flag", [
    (["codegen", "--out", "/proc/dracon-out"], "--out"),
    (["report", "--out", "/proc/dracon-out"], "--out"),
    (["propose", "--write", "/proc/dracon.toml"], "--write"),
    (["tune", "--tolerance", "0.01", "--write", "/proc/dracon.toml"], "--write"),
    (["simulate", "--out", "/proc/dracon-out"], "--out"),
    (["robustness", "--runs", "2", "--out", "/proc/dracon-out"], "--out"),
])
def test_an_unwritable_output_is_refused_before_any_work(argv, flag, capsys, monkeypatch):
    import dracon.api as dracon_api
    import dracon.codegen.run as codegen_run
    import dracon.reports.pipeline as pipeline
    import dracon.tune as tune
    import dracon.verify.propose as propose

    # The costly step of each command: none of them may start.
    monkeypatch.setattr(codegen_run, "generate", Forbidden("codegen"))
    monkeypatch.setattr(pipeline, "run_pipeline", Forbidden("the report's stages"))
    monkeypatch.setattr(propose, "propose", Forbidden("the design helper"))
    monkeypatch.setattr(tune, "tune", Forbidden("the tuner"))
    monkeypatch.setattr(dracon_api, "simulate", Forbidden("the simulation"))
    monkeypatch.setattr(dracon_api, "robustness", Forbidden("the Monte-Carlo study"))
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "internal error" not in err
    assert f"  - {flag}: cannot write in /proc: " in err, err


@pytest.mark.parametrize("command", [["simulate"], ["robustness", "--runs", "2"]])
def test_a_file_is_not_a_figure_directory(command, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(api, "simulate", Forbidden("the simulation"))
    monkeypatch.setattr(api, "robustness", Forbidden("the Monte-Carlo study"))
    f = tmp_path / "f"
    f.write_text("x")
    assert main([*command, "--out", str(f)]) == 2
    assert f"  - --out: {f} exists and is not a directory" in capsys.readouterr().err
    assert f.read_text() == "x" and sorted(tmp_path.iterdir()) == [f]


def test_a_directory_is_not_a_design_file(tmp_path):
    with pytest.raises(DesignError, match=r"write: '.*' is a directory"):
        api.propose(case="yuan-book-1988", write=tmp_path)


def test_a_write_that_fails_later_names_the_output_and_leaves_nothing(tmp_path, monkeypatch, paper_design):
    # Disk full while the design file is written: a DesignError naming it, no temporary file left.
    from dracon.tune import writer

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(writer.os, "replace", full)
    out = tmp_path / "d.toml"
    with pytest.raises(DesignError) as info:
        writer.write_design(paper_design, out)
    assert info.value.problems == [f"write: cannot write {out}: No space left on device"]
    assert list(tmp_path.iterdir()) == []


@needs_proc
def test_the_output_is_one_problem_among_the_others():
    # Every bad parameter at once: the margin and the file.
    with pytest.raises(DesignError) as info:
        api.propose(case="yuan-book-1988", margin=2.0, write="/proc/dracon.toml")
    assert [p.split(":")[0] for p in info.value.problems] == ["margin", "write"]


@pytest.mark.parametrize("stage", ["report", "codegen"])
def test_an_output_that_is_not_a_path_is_named(stage, paper_design):
    with pytest.raises(DesignError, match=r"^invalid input: 1 problem\(s\)\n  - out: must be a path \(str or Path\), got int$"):
        getattr(api, stage)(paper_design, out=5)
