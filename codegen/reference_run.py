"""The Python sampled-data run the software-in-the-loop check reproduces.

The only module of ``dracon.codegen`` that imports the simulation.
"""

from __future__ import annotations

import multiprocessing
import os
from dataclasses import dataclass

import numpy as np

from dracon.design.drive_model import DriveModel
from dracon.simulate import SimOptions, run_sampled

__all__ = ["sampled_run", "BackgroundRun", "Samples", "REFERENCE_RTOL", "REFERENCE_ATOL"]

# cvodes tolerances of the reference: tight enough that its own error is far
# below the 1e-9 the loop test asks for (the paper's arm: ~3e-11 at 1e-14,
# ~3e-9 at 1e-12); the check measures it by a second run at 10x the tolerance.
REFERENCE_RTOL = 1e-14
REFERENCE_ATOL = 1e-14


def sampled_run(design_result, period, t_end, rtol=REFERENCE_RTOL, atol=REFERENCE_ATOL):
    """(3-13) sampled every ``period`` s up to ``t_end`` s, from x(0) = x_d(0) and the design's w(0),
    through the ideal drive.

    The generated example reads the true state of its generated plant (the
    encoder, the velocity estimate and the delay of a ``[drive]`` table are
    the hardware's, not the controller's), so the reference it is compared
    with does too: with the design's quantizing drive the two loops would
    differ by the drive, not by the implementation.

    Parameters
    ----------
    design_result : DesignResult
    period, t_end : float
        s.
    rtol, atol : float
        cvodes tolerances between samples.

    Returns
    -------
    Run
        ``t, q, dq, w, tau`` at the samples t_k = k period.
    """
    opts = SimOptions(t_end=float(t_end), rtol=rtol, atol=atol, baselines=False, check=False)
    return run_sampled(design_result, period, opts, drive=DriveModel())


@dataclass(frozen=True)
class Samples:
    """The signals of a sampled run the loop check compares: each ``(N+1,)`` or ``(N+1, n)``."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    w: np.ndarray
    tau: np.ndarray


def _samples(run_):
    return Samples(run_.t, run_.q, run_.dq, run_.w, run_.tau)


def _cores():
    """int: CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _child(conn, design_result, period, t_end, rtol, atol):
    """Body of the forked process: one sampled run, its signals (or the exception) sent back."""
    try:
        conn.send(("ok", _samples(sampled_run(design_result, period, t_end, rtol, atol))))
    except BaseException as exc:  # noqa: BLE001 - re-raised in the parent
        conn.send(("error", exc))
    finally:
        conn.close()


class BackgroundRun:
    """:func:`sampled_run` computed in a forked process while the caller does other work.

    The cvodes runs of the loop check are the largest part of ``--check``
    (a minute of CPU each on the 7-joint arm); started first, they overlap
    the builds and the back-to-back runs and each other. The numbers are
    those of :func:`sampled_run` in this process (same inputs, same code).
    Without ``fork`` (not Linux) or on a single core the run is computed
    in-process on :meth:`result`.
    """

    def __init__(self, design_result, period, t_end, rtol=REFERENCE_RTOL, atol=REFERENCE_ATOL):
        self._args = (design_result, period, t_end, rtol, atol)
        self._value, self._proc, self._conn = None, None, None
        if "fork" in multiprocessing.get_all_start_methods() and _cores() > 1:
            ctx = multiprocessing.get_context("fork")
            self._conn, send = ctx.Pipe(duplex=False)
            # fork: the design is inherited, not pickled; only the signals come back.
            self._proc = ctx.Process(target=_child, args=(send, *self._args), daemon=True)
            self._proc.start()
            send.close()

    def result(self):
        """Samples of the run (waits for it); the run's own exception is raised here."""
        if self._value is None:
            if self._proc is None:
                self._value = ("ok", _samples(sampled_run(*self._args)))
            else:
                try:
                    self._value = self._conn.recv()
                except EOFError:
                    self._value = ("error", RuntimeError(
                        f"the reference sampled run's process died (exit code {self._proc.exitcode})"))
                self.close()
        kind, payload = self._value
        if kind == "error":
            raise payload
        return payload

    def close(self):
        """Stop the process if its result was not taken (the check ended early) and release it."""
        if self._proc is not None:
            if self._value is None:
                self._proc.terminate()
            self._proc.join()
            self._conn.close()
            self._proc = None
