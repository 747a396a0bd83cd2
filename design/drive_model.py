"""The joint drive as the sampled-data controller sees it: :class:`DriveModel`.

A drive does not hand the controller the true q and q', and the torque it
computes does not reach the joint at once. The ``[drive]`` table of a design
file describes, per joint where a list is given:

- ``encoder_counts``: encoder resolution, counts per joint revolution. The
  controller reads q quantized to the nearest count, q_meas = D round(q / D)
  with D = 2 pi / counts, so |q_meas - q| <= D / 2 (an encoder behind a gear
  of ratio G has G times its own counts per joint revolution).
- ``velocity``: ``"exact"`` (the true q' at the sample, a tachometer),
  ``"difference"`` (v_k = (q_meas,k - q_meas,k-1) / h) or ``"filter"``
  (that difference through a first-order low-pass of time constant
  ``velocity_time_constant`` T, discretized exactly for a held input:
  v_k = a v_k-1 + (1 - a) (q_meas,k - q_meas,k-1) / h, a = exp(-h / T)).
- ``delay``: whole samples d >= 0 between reading the encoder and applying
  the torque computed from it (u_k reaches the joint at t_k+d).
- ``torque_limit``: N m per joint, or ``"effort"`` for the robot's effort
  limits (URDF ``<limit effort>``); the plant saturates each joint there,
  in the continuous runs as well.
- ``torque_rate_limit``: N m / s per joint; the applied torque moves by at
  most ``torque_rate_limit * h`` from one sample to the next.

An absent table is the ideal drive (today's sampled-data run: the true
state, no delay, no limit). Every invalid field is reported at once, named
``drive.<field>``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dracon.errors import DesignError

__all__ = ["DriveModel", "VELOCITY_SOURCES", "MAX_DELAY", "MAX_COUNTS", "DRIVE_KEYS"]

VELOCITY_SOURCES = ("exact", "difference", "filter")
MAX_DELAY = 1000  # samples: a longer computation delay is not a drive any more
MAX_COUNTS = 2**40  # counts per revolution (a 40-bit encoder; float64 still resolves 2 pi / 2^40)
DRIVE_KEYS = ("encoder_counts", "velocity", "velocity_time_constant", "delay", "torque_limit",
              "torque_rate_limit")
_PER_JOINT = ("encoder_counts", "torque_limit", "torque_rate_limit")


def _is_int(v):
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_number(v):
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _tuple_or_scalar(v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(v.tolist() if isinstance(v, np.ndarray) else v)
    return v


class _Check:
    """Appends to ``out`` the problem of one value, if any."""

    def __init__(self, out):
        self.out = out

    def positive(self, path, v, hi=None):
        if not _is_number(v) or not math.isfinite(float(v)):
            self.out.append(f"{path}: must be a finite number, got {v!r}")
        elif v <= 0:
            self.out.append(f"{path}: must be > 0, got {float(v):g}")
        elif hi is not None and v > hi:
            self.out.append(f"{path}: must be <= {hi:g}, got {float(v):g}")

    def counts(self, path, v):
        if not _is_int(v):
            self.out.append(f"{path}: must be a whole number of counts per revolution, got {v!r}")
        elif not 2 <= v <= MAX_COUNTS:
            self.out.append(f"{path}: must be in [2, 2^40 = {MAX_COUNTS}], got {v}")

    def per_joint(self, path, v, one, n):
        if isinstance(v, tuple):
            if not v:
                self.out.append(f"{path}: must be a number or a list of one number per joint, got []")
            elif n is not None and len(v) != n:
                self.out.append(f"{path}: must be a number or {n} numbers (one per joint), got {len(v)}")
            for j, x in enumerate(v):
                one(f"{path}[{j}]", x)
        else:
            one(path, v)


@dataclass(frozen=True)
class DriveModel:
    """Encoder, velocity estimate, delay and torque limits of the joint drives.

    Parameters
    ----------
    encoder_counts : int, sequence of int, or None
        Counts per joint revolution (>= 2); None: the true q.
    velocity : {"exact", "difference", "filter"}
    velocity_time_constant : float or None
        T > 0, s; required by (and only for) ``velocity = "filter"``.
    delay : int
        Computation delay, whole samples (0 <= d <= ``MAX_DELAY``).
    torque_limit : float, sequence of float, "effort", or None
        |tau_i| limit, N m (> 0); ``"effort"``: the robot's effort limits.
    torque_rate_limit : float, sequence of float, or None
        |d tau_i / dt| limit, N m / s (> 0).

    Raises
    ------
    DesignError
        With every invalid field, named ``drive.<field>``.
    """

    encoder_counts: object = None
    velocity: str = "exact"
    velocity_time_constant: float | None = None
    delay: int = 0
    torque_limit: object = None
    torque_rate_limit: object = None

    def __post_init__(self):
        for k in _PER_JOINT:
            object.__setattr__(self, k, _tuple_or_scalar(getattr(self, k)))
        problems = self.problems()
        if problems:
            raise DesignError(problems)

    def problems(self, n=None):
        """list of str: every invalid field (``n`` joints, when known)."""
        out = []
        chk = _Check(out)
        if self.encoder_counts is not None:
            chk.per_joint("drive.encoder_counts", self.encoder_counts, chk.counts, n)
        if self.velocity not in VELOCITY_SOURCES:
            out.append(f"drive.velocity: must be one of {', '.join(VELOCITY_SOURCES)}, got {self.velocity!r}")
        tc = self.velocity_time_constant
        if self.velocity == "filter" and tc is None:
            out.append("drive.velocity_time_constant: missing (velocity = \"filter\" needs it, s)")
        elif tc is not None and self.velocity != "filter":
            out.append(f"drive.velocity_time_constant: only for velocity = \"filter\", "
                       f"not {self.velocity!r}")
        elif tc is not None:
            chk.positive("drive.velocity_time_constant", tc, 1e5)
        if not _is_int(self.delay):
            out.append(f"drive.delay: must be a whole number of samples, got {self.delay!r}")
        elif not 0 <= self.delay <= MAX_DELAY:
            out.append(f"drive.delay: must be in [0, {MAX_DELAY}] samples, got {self.delay}")
        if isinstance(self.torque_limit, str):
            if self.torque_limit != "effort":
                out.append(f"drive.torque_limit: must be a number, one per joint, or \"effort\" "
                           f"(the robot's effort limits), got {self.torque_limit!r}")
        elif self.torque_limit is not None:
            chk.per_joint("drive.torque_limit", self.torque_limit, lambda p, x: chk.positive(p, x, 1e12), n)
        if self.torque_rate_limit is not None:
            chk.per_joint("drive.torque_rate_limit", self.torque_rate_limit,
                          lambda p, x: chk.positive(p, x, 1e15), n)
        return out

    @property
    def ideal(self):
        """bool: the true state, no delay, no limit (the ideal sampled-data run)."""
        return (self.encoder_counts is None and self.velocity == "exact" and self.delay == 0
                and self.torque_limit is None and self.torque_rate_limit is None)

    def _vector(self, name, n, cast=float):
        v = getattr(self, name)
        return np.array([cast(x) for x in v], float) if isinstance(v, tuple) else np.full(n, float(cast(v)))

    def checked(self, chain):
        """Raise unless this drive fits ``chain`` (joint count, effort limits present).

        Raises
        ------
        DesignError
        """
        problems = self.problems(chain.n)
        if not problems and self.torque_limit == "effort":
            missing = [j.name for j in chain.joints if j.effort_limit is None]
            if missing:
                problems.append(f"drive.torque_limit: \"effort\" needs the robot's effort limits; "
                                f"joint(s) {', '.join(missing)} of {chain.name!r} have none")
        if problems:
            raise DesignError(problems)
        return self

    def quantum(self, n):
        """(n,) array of the encoder step 2 pi / counts (rad), or None (true q)."""
        if self.encoder_counts is None:
            return None
        return 2.0 * math.pi / self._vector("encoder_counts", n, int)

    def limits(self, chain):
        """(n,) array of the torque limits (N m) on ``chain``, or None (unlimited)."""
        if self.torque_limit is None:
            return None
        self.checked(chain)
        if self.torque_limit == "effort":
            return np.array([j.effort_limit for j in chain.joints], float)
        return self._vector("torque_limit", chain.n)

    def rate_limits(self, n):
        """(n,) array of the torque rate limits (N m / s), or None."""
        return None if self.torque_rate_limit is None else self._vector("torque_rate_limit", n)

    def to_dict(self):
        """dict: JSON form (the ``[drive]`` keys)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}

    def describe(self):
        """str: one line, e.g. ``17-bit encoder, difference velocity, 1 sample delay``."""
        if self.ideal:
            return "ideal drive (true q and q', no delay, no torque limit)"
        parts = []
        if self.encoder_counts is not None:
            c = self.encoder_counts
            one = c if not isinstance(c, tuple) else (c[0] if len(set(c)) == 1 else None)
            bits = math.log2(one) if one is not None else None
            parts.append(f"{int(bits)}-bit encoder" if bits is not None and bits == int(bits)
                         else f"encoder {c} counts/rev")
        if self.velocity == "filter":
            parts.append(f"filtered velocity (T = {self.velocity_time_constant:g} s)")
        else:
            parts.append(f"{'exact' if self.velocity == 'exact' else 'finite-difference'} velocity")
        parts.append(f"{self.delay} sample{'s' if self.delay != 1 else ''} delay")
        if self.torque_limit is not None:
            parts.append(f"torque limit {self.torque_limit}")
        if self.torque_rate_limit is not None:
            parts.append(f"torque rate limit {self.torque_rate_limit} N m/s")
        return ", ".join(parts)
