"""CPU seconds of each test of a run, for tools/suite_balance.py on a loaded machine.

A pytest plugin. Wall-clock durations (``--durations``) grow with whatever
else the machine runs; the CPU a test uses does much less. Loaded with ``-p``,
it records for every test phase (setup, call, teardown) the CPU time of the
test process and of the children it waited for meanwhile (compilers, a fresh
``dracon``, Sphinx, Chromium), and at the end writes them in ``--durations``'
line format (``1.23s call tests/test_x.py::name``), one file for the run,
with each process's CPU outside the tests (start-up, collection) on comment
lines. Usage::

    SUITE_CPU_OUT=cpu.txt PYTHONPATH=tools python -m pytest -q -n 2 --dist loadgroup \\
        -p no:cacheprovider -p suite_cpu
    python tools/suite_balance.py cpu.txt

Without ``SUITE_CPU_OUT`` it records nothing.
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

import pytest

__all__ = ["cpu_seconds"]

_ROWS = []


def cpu_seconds():
    """(this process, its waited-for children): user + system CPU seconds so far."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _out():
    name = os.environ.get("SUITE_CPU_OUT")
    return Path(name) if name else None


def _worker():
    return os.environ.get("PYTEST_XDIST_WORKER")


def _timed(phase):
    @pytest.hookimpl(hookwrapper=True)
    def hook(item):
        a = cpu_seconds()
        yield
        b = cpu_seconds()
        _ROWS.append((b[0] - a[0] + b[1] - a[1], phase, item.nodeid))

    return hook


pytest_runtest_setup = _timed("setup")
pytest_runtest_call = _timed("call")
pytest_runtest_teardown = _timed("teardown")


def pytest_sessionfinish(session):
    out = _out()
    if out is None:
        return
    end = cpu_seconds()
    tests = sum(r[0] for r in _ROWS)
    whole = sum(end)
    name = _worker() or "main"
    # For the controller of an xdist run the children are its workers (those reaped by now).
    lines = [f"# {name}: {whole:.2f} s of CPU since it started ({end[0]:.2f} s its own, {end[1]:.2f} s of "
             f"waited-for children), {tests:.2f} s in tests, {whole - tests:.2f} s outside them "
             "(start-up, collection, reporting)"]
    lines += [f"{s:.3f}s {phase:<8} {nodeid}" for s, phase, nodeid in _ROWS]
    part = out.with_name(f"{out.name}.{name}")
    part.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if _worker() is None:  # the controller (or the only process) ends last: one file for the run
        parts = sorted(out.parent.glob(f"{out.name}.*"))
        out.write_text("".join(p.read_text(encoding="utf-8") for p in parts), encoding="utf-8")
        for p in parts:
            p.unlink()
