"""Desired joint trajectories: trapezoidal velocity profile and quintic.

Each trajectory is a frozen description with ``evaluate(t)`` returning
position, velocity and acceleration; after ``duration`` it holds the final
position. Infeasible parameters raise :class:`TrajectoryError` naming the
offending parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dracon.errors import DraconError

__all__ = ["Trapezoid", "Quintic", "TrajectoryError"]


class TrajectoryError(DraconError):
    """Infeasible trajectory parameters."""


def _check_finite(**kw):
    bad = [f"{k}: must be finite, got {v!r}" for k, v in kw.items() if not math.isfinite(v)]
    if bad:
        raise TrajectoryError("; ".join(bad))


@dataclass(frozen=True)
class Trapezoid:
    """Rest-to-rest move on a trapezoidal velocity profile.

    Constant acceleration for t_a, cruise at v_max, constant deceleration for
    t_a, where t_a = duration - |qf - q0| / v_max.

    Parameters
    ----------
    q0, qf : float
        Start and end position, rad.
    duration : float
        Move time T > 0, s.
    v_max : float
        Cruise speed > 0, rad/s; feasible iff |qf - q0| / T <= v_max <=
        2 |qf - q0| / T (at the upper limit the profile is a triangle).
    """

    q0: float
    qf: float
    duration: float
    v_max: float

    def __post_init__(self):
        _check_finite(q0=self.q0, qf=self.qf, duration=self.duration, v_max=self.v_max)
        problems = []
        if self.duration <= 0:
            problems.append(f"duration: must be > 0, got {self.duration}")
        if self.v_max <= 0:
            problems.append(f"v_max: must be > 0, got {self.v_max}")
        if not problems:
            dist = abs(self.qf - self.q0)
            lo, hi = dist / self.duration, 2 * dist / self.duration
            if dist > 0 and not (lo * (1 - 1e-12) <= self.v_max <= hi * (1 + 1e-12)):
                problems.append(
                    f"v_max: a trapezoid covering {dist:g} rad in {self.duration:g} s needs "
                    f"{lo:g} <= v_max <= {hi:g}, got {self.v_max:g}"
                )
        if problems:
            raise TrajectoryError("; ".join(problems))

    @property
    def accel_time(self):
        """t_a, s."""
        dist = abs(self.qf - self.q0)
        return 0.0 if dist == 0 else min(self.duration - dist / self.v_max, self.duration / 2)

    @property
    def acceleration(self):
        """|acceleration| during the ramps, rad/s^2."""
        ta = self.accel_time
        return 0.0 if ta == 0 else self.v_max / ta

    def evaluate(self, t):
        """Position, velocity, acceleration at times ``t``.

        Parameters
        ----------
        t : array_like, shape (k,)

        Returns
        -------
        q, dq, ddq : (k,) arrays
        """
        t = np.clip(np.asarray(t, float), 0.0, None)
        T, ta = self.duration, self.accel_time
        sgn = math.copysign(1.0, self.qf - self.q0)
        if ta == 0.0:
            q = np.full_like(t, self.q0)
            return q, np.zeros_like(t), np.zeros_like(t)
        a = self.acceleration
        v = a * ta  # cruise speed actually reached (= v_max unless triangular)
        s = np.where(
            t < ta,
            0.5 * a * t**2,
            np.where(
                t <= T - ta,
                0.5 * a * ta**2 + v * (t - ta),
                abs(self.qf - self.q0) - 0.5 * a * np.clip(T - t, 0, None) ** 2,
            ),
        )
        ds = np.where(t < ta, a * t, np.where(t <= T - ta, v, a * np.clip(T - t, 0, None)))
        dds = np.where(t < ta, a, np.where(t <= T - ta, 0.0, np.where(t < T, -a, 0.0)))
        return self.q0 + sgn * s, sgn * ds, sgn * dds


@dataclass(frozen=True)
class Quintic:
    """Rest-to-rest quintic: s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T.

    Parameters
    ----------
    q0, qf : float
    duration : float
        > 0.
    """

    q0: float
    qf: float
    duration: float

    def __post_init__(self):
        _check_finite(q0=self.q0, qf=self.qf, duration=self.duration)
        if self.duration <= 0:
            raise TrajectoryError(f"duration: must be > 0, got {self.duration}")

    def evaluate(self, t):
        """Position, velocity, acceleration at times ``t`` ((k,) arrays)."""
        T = self.duration
        tau = np.clip(np.asarray(t, float) / T, 0.0, 1.0)
        d = self.qf - self.q0
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
        return self.q0 + d * s, d * ds, d * dds
