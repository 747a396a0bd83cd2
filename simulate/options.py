"""What to simulate and how: :class:`SimOptions`, and the simulation's error.

Every field is checked at construction (and against the design's joint
count when resolved); every invalid field is reported at once, named
``simulate.<field>``.
"""

from __future__ import annotations

import contextlib
import io
import math
import re
from dataclasses import dataclass, replace

import numpy as np

from dracon.errors import DesignError, DraconError

__all__ = ["SimOptions", "SimulationError", "solver_quiet", "solver_reason", "MAX_OUTPUT_SAMPLES",
           "MAX_SAMPLED_STEPS", "MAX_T_END"]

# Limits that keep a run's memory and time bounded.
MAX_OUTPUT_SAMPLES = 2_000_000
MAX_SAMPLED_STEPS = 1_000_000
MAX_T_END = 1.0e5


class SimulationError(DraconError):
    """The integrator failed (e.g. the closed loop diverged)."""


@contextlib.contextmanager
def solver_quiet():
    """Keep CasADi's own messages of a failing call off the terminal.

    When an integration fails, CasADi prints the numerical inputs of every
    Function on the way down (about 40 lines for a sampled-data run) and
    CVODES its ``mxstep`` line, through Python's ``sys.stderr``; the exception
    that follows carries what happened (:func:`solver_reason`). What a
    successful call prints (nothing, with these options) is dropped too.
    """
    with contextlib.redirect_stderr(io.StringIO()):
        yield


_SUNDIALS_FLAG = re.compile(r'returned "(CV_[A-Z_]+)"')
_CV_MEANING = {"CV_TOO_MUCH_WORK": "the step count ran out within one interval: the loop is likely unstable or "
                                   "very stiff there",
               "CV_CONV_FAILURE": "the corrector did not converge: the loop is likely unstable or very stiff there",
               "CV_ERR_FAILURE": "the error test failed repeatedly: the loop is likely unstable or very stiff there"}


def solver_reason(exc):
    """One short line of a CasADi integrator's RuntimeError: the CVODES flag and what it means, or the
    error's last line."""
    text = str(exc)
    m = _SUNDIALS_FLAG.search(text)
    if m is not None:
        flag = m.group(1)
        return f"cvodes returned {flag}" + (f" ({_CV_MEANING[flag]})" if flag in _CV_MEANING else "")
    lines = [x.strip() for x in text.strip().splitlines() if x.strip()]
    return lines[-1][:300] if lines else type(exc).__name__


def _finite(v):
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


class _NumberCheck:
    """Appends to ``out`` the problem of one numeric field, if any."""

    def __init__(self, out):
        self.out = out

    def __call__(self, k, v, lo=None, strict=False, hi=None, allow_none=False):
        if v is None and allow_none:
            return
        if not _finite(v):
            self.out.append(f"simulate.{k}: must be a finite number, got {v!r}")
        elif lo is not None and (v <= lo if strict else v < lo):
            self.out.append(f"simulate.{k}: must be {'>' if strict else '>='} {lo:g}, got {v:g}")
        elif hi is not None and v > hi:
            self.out.append(f"simulate.{k}: must be <= {hi:g}, got {v:g}")


def _per_joint(v):
    """Scalar or sequence -> tuple of values (unchecked)."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(v.tolist() if isinstance(v, np.ndarray) else v)
    return v


@dataclass(frozen=True)
class SimOptions:
    """What to simulate and how.

    Parameters
    ----------
    t_end : float, optional
        Final time, s (> 0). Default: the longest trajectory duration plus
        ``settle`` (5 s for the paper's case). Past a trajectory's duration
        the trajectory holds its final position.
    settle : float
        Extra time after the trajectory when ``t_end`` is not given, s (>= 0).
    output_step : float
        Output grid spacing of the continuous runs, s (> 0); the grid restarts
        at every trajectory breakpoint, which is also an output time.
    period : float or None
        Sampling period h of the sampled-data run, s (> 0, <= t_end); None
        skips that run.
    q_offset, dq_offset : float or sequence of float
        Added to the plant's initial state x(0) = x_d(0) + offset (rad,
        rad/s; a number applies to every joint); the reference model starts
        at x_d(0).
    payload : float
        Extra point mass at the tip of the simulated plant, kg (>= 0).
    mass_scale : float or sequence of float
        Factor (> 0) on every mass of each joint's body (link and concentrated
        masses) and its inertia, in the simulated plant only.
    rtol, atol : float
        cvodes tolerances.
    coulomb_eps : float
        Velocity band (rad/s, > 0) of the simulated plant's Coulomb
        friction, F_c q' / max(|q'|, eps) instead of F_c sign(q'), which
        cvodes cannot integrate through a sticking joint (the design and
        the verifier keep sign; see :mod:`dracon.simulate.plant`). Only
        used when the robot has Coulomb friction.
    baselines : bool
        Also run the PD and computed-torque baselines.
    check : bool
        Re-run the two adaptive controllers at rtol 1e-12, atol 1e-13 and
        report the largest difference.

    Raises
    ------
    DesignError
        With every invalid field, named ``simulate.<field>``.
    """

    t_end: float | None = None
    settle: float = 0.0
    output_step: float = 1e-3
    period: float | None = 1e-3
    q_offset: object = 0.0
    dq_offset: object = 0.0
    payload: float = 0.0
    mass_scale: object = 1.0
    rtol: float = 1e-8
    atol: float = 1e-10
    coulomb_eps: float = 1e-3
    baselines: bool = True
    check: bool = True

    def __post_init__(self):
        for k in ("q_offset", "dq_offset", "mass_scale"):
            object.__setattr__(self, k, _per_joint(getattr(self, k)))
        problems = self.problems()
        if problems:
            raise DesignError(problems)

    def problems(self, n=None):
        """list of str: every invalid field (``n`` joints, when known)."""
        out = []
        num = _NumberCheck(out)
        num("t_end", self.t_end, 0.0, True, MAX_T_END, allow_none=True)
        num("settle", self.settle, 0.0, False, MAX_T_END)
        num("output_step", self.output_step, 0.0, True)
        num("period", self.period, 0.0, True, allow_none=True)
        num("payload", self.payload, 0.0, False, 1e6)
        num("rtol", self.rtol, 1e-14, False, 1e-2)
        num("atol", self.atol, 0.0, True, 1.0)
        num("coulomb_eps", self.coulomb_eps, 0.0, True, 1e3)
        for k, lo, strict in (("q_offset", None, False), ("dq_offset", None, False),
                              ("mass_scale", 0.0, True)):
            v = getattr(self, k)
            vals = v if isinstance(v, tuple) else (v,)
            if isinstance(v, tuple) and n is not None and len(v) != n:
                out.append(f"simulate.{k}: must be a number or {n} numbers, got {len(v)}")
            for j, x in enumerate(vals):
                name = f"{k}[{j}]" if isinstance(v, tuple) else k
                num(name, x, lo, strict, 1e6)
        for k in ("baselines", "check"):
            if not isinstance(getattr(self, k), bool):
                out.append(f"simulate.{k}: must be true or false, got {getattr(self, k)!r}")
        if out:
            return out
        if self.t_end is not None:
            if self.t_end / self.output_step > MAX_OUTPUT_SAMPLES:
                out.append(f"simulate.output_step: t_end / output_step = "
                           f"{self.t_end / self.output_step:.3g} exceeds {MAX_OUTPUT_SAMPLES}")
            if self.period is not None:
                if self.period > self.t_end:
                    out.append(f"simulate.period: must be <= t_end = {self.t_end:g}, got {self.period:g}")
                elif self.t_end / self.period > MAX_SAMPLED_STEPS:
                    out.append(f"simulate.period: t_end / period = {self.t_end / self.period:.3g} "
                               f"exceeds {MAX_SAMPLED_STEPS}")
        return out

    def resolved(self, design):
        """SimOptions with ``t_end`` filled in and checked against ``design``.

        Raises
        ------
        DesignError
        """
        opts = self
        source = design.source or None
        if self.t_end is None:
            dur = max(j.trajectory.duration for j in design.joints)
            try:
                opts = replace(self, t_end=float(dur + self.settle))
            except DesignError as exc:
                raise DesignError(exc.problems, source) from None
        problems = opts.problems(design.n)
        if problems:
            raise DesignError(problems, source)
        return opts

    def vector(self, name, n):
        """(n,) array of a per-joint option."""
        v = getattr(self, name)
        return np.array(v, float) if isinstance(v, tuple) else np.full(n, float(v))

    def to_dict(self):
        """dict: JSON form."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}
