"""Desired joint trajectories: trapezoidal velocity profile and quintic.

Each trajectory is a frozen description with ``evaluate(t)`` returning
position, velocity and acceleration (closed forms); after ``duration`` it
holds the final position. Infeasible parameters raise
:class:`TrajectoryError` naming the offending parameter.

Each trajectory also gives its exact pieces as one piecewise polynomial,
``traj.ppoly`` (a :class:`scipy.interpolate.PPoly` on breakpoints
``[0, ..., duration, inf]``, the last piece the held final position). That
one encoding serves

- the simulation: :func:`segments` cuts time at every breakpoint and hands
  the integrator one polynomial per joint and segment; :func:`desired`
  samples q_d, q_d', q_d'' (right-continuous at the breakpoints);
- the operating set: :func:`reference_input_range` gives the exact range of
  r(t) = (q_d'' - a_m2 q_d' - a_m1 q_d) / beta_m;
- the box checks: :func:`box_margin` gives the exact smallest distance of
  (q_d, q_d') to the edges of a joint's box.

Extrema come from the real roots of the derivative on each piece and the
pieces' one-sided end values (:func:`ppoly_range`), never from samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly

from dracon.errors import DraconError

__all__ = ["Trapezoid", "Quintic", "TrajectoryError", "DEGREE", "Segment", "trajectory_pieces",
           "desired", "segments", "ppoly_range", "reference_input_range", "box_margin"]

DEGREE = 5  # highest polynomial degree of a piece (the quintic); pieces are padded to it

# A real root of a piece's derivative counts when its imaginary part is below
# this (relative to the piece's length); the candidate is then a real point.
_IMAG_TOL = 1e-9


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

    @property
    def ppoly(self):
        """scipy.interpolate.PPoly: the exact pieces (ramp, cruise, ramp, hold).

        Breakpoints ``[0, t_a, T - t_a, T, inf]`` (no cruise piece for a
        triangle, one constant piece for no motion); coefficients in
        powers of ``t - x[i]``, highest first (scipy's convention).
        """
        ta, T = self.accel_time, self.duration
        if ta == 0.0:
            return PPoly(np.array([[float(self.q0)]]), np.array([0.0, math.inf]))
        sg = math.copysign(1.0, self.qf - self.q0)
        a = self.acceleration
        v = a * ta
        # ascending coefficients (c0, c1, c2) of each piece, then its start
        pieces = [((self.q0, 0.0, sg * a / 2), 0.0)]
        if T - 2 * ta > 0:
            pieces.append(((self.q0 + sg * a * ta**2 / 2, sg * v, 0.0), ta))
        pieces.append(((self.qf - sg * a * ta**2 / 2, sg * v, -sg * a / 2), T - ta))
        pieces.append(((self.qf, 0.0, 0.0), T))
        c = np.array([p[0][::-1] for p in pieces], float).T
        return PPoly(c, np.array([*(p[1] for p in pieces), math.inf]))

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

    @property
    def ppoly(self):
        """scipy.interpolate.PPoly: the quintic on [0, T], then the hold.

        Breakpoints ``[0, T, inf]``; coefficients highest power first.
        """
        T, d = self.duration, self.qf - self.q0
        up = [6 * d / T**5, -15 * d / T**4, 10 * d / T**3, 0.0, 0.0, float(self.q0)]
        hold = [0.0] * 5 + [float(self.qf)]
        return PPoly(np.array([up, hold], float).T, np.array([0.0, T, math.inf]))

    def evaluate(self, t):
        """Position, velocity, acceleration at times ``t`` ((k,) arrays)."""
        T = self.duration
        tau = np.clip(np.asarray(t, float) / T, 0.0, 1.0)
        d = self.qf - self.q0
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
        return self.q0 + d * s, d * ds, d * dds


# --------------------------------------------------------------------------
# The pieces, for the simulation


def _ppoly(traj):
    pp = getattr(traj, "ppoly", None)
    if not isinstance(pp, PPoly):
        raise TrajectoryError(f"trajectory of kind {type(traj).__name__} has no polynomial pieces")
    return pp


def trajectory_pieces(traj):
    """A trajectory's pieces in ascending powers, padded to :data:`DEGREE`.

    Parameters
    ----------
    traj : Trapezoid or Quintic

    Returns
    -------
    list of (float, float, (DEGREE + 1,) array)
        (start, end, c): on [start, end), q_d(t) = sum_k c_k (t - start)^k.
        The last piece ends at +inf (the final position is held).

    Raises
    ------
    TrajectoryError
        For an object without ``ppoly``.
    """
    pp = _ppoly(traj)
    k = pp.c.shape[0]
    out = []
    for i in range(pp.c.shape[1]):
        c = np.zeros(DEGREE + 1)
        c[:k] = pp.c[::-1, i]
        out.append((float(pp.x[i]), float(pp.x[i + 1]), c))
    return out


def desired(trajectories, t):
    """Desired positions, velocities, accelerations of every joint.

    Right-continuous at the breakpoints (the value of the piece that starts
    there), which is what a sampled controller holds over the next period.
    Before t = 0 the first piece is continued.

    Parameters
    ----------
    trajectories : sequence of Trapezoid or Quintic
        One per joint (n).
    t : (N,) array_like

    Returns
    -------
    qd, dqd, ddqd : (N, n) arrays
    """
    t = np.asarray(t, float)
    out = np.zeros((3, len(t), len(trajectories)))
    for i, traj in enumerate(trajectories):
        pp = _ppoly(traj)
        for k in range(3):
            out[k, :, i] = pp(t, nu=k)
    return out[0], out[1], out[2]


@dataclass(frozen=True)
class Segment:
    """A span of time on which every joint's desired trajectory is one polynomial.

    Attributes
    ----------
    start, end : float
        s.
    pieces : tuple of (float, (DEGREE + 1,) array)
        Per joint, (t_s, c): q_d(t) = sum_k c_k (t - t_s)^k on [start, end).
    """

    start: float
    end: float
    pieces: tuple


def segments(trajectories, t_end):
    """Cut [0, t_end] at every breakpoint of every joint's trajectory.

    Parameters
    ----------
    trajectories : sequence of Trapezoid or Quintic
    t_end : float
        > 0, s.

    Returns
    -------
    list of Segment
        Consecutive, from 0 to ``t_end``.
    """
    pieces = [trajectory_pieces(tr) for tr in trajectories]
    cuts = sorted({p[0] for ps in pieces for p in ps if 0.0 < p[0] < t_end})
    edges = [0.0, *cuts, float(t_end)]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        per_joint = []
        for ps in pieces:
            start, _, c = next(p for p in ps if p[0] <= a < p[1])
            per_joint.append((start, c))
        out.append(Segment(a, b, tuple(per_joint)))
    return out


# --------------------------------------------------------------------------
# Exact extrema, for the operating set and the box checks


def _piece_range(c, width):
    """(min, max) of the polynomial with descending coefficients c on [0, width]."""
    c = np.trim_zeros(np.asarray(c, float), "f")
    if c.size <= 1:
        v = float(c[0]) if c.size else 0.0
        return v, v
    if not math.isfinite(width):
        return -math.inf, math.inf  # a non-constant polynomial on a half line
    cand = [0.0, width]
    if c.size > 2:
        for z in np.roots(np.polyder(c)):
            if abs(z.imag) <= _IMAG_TOL * max(1.0, width) and 0.0 < z.real < width:
                cand.append(float(z.real))
    vals = np.polyval(c, np.array(cand))
    return float(vals.min()), float(vals.max())


def ppoly_range(pp, start=0.0, end=math.inf):
    """Exact range of a piecewise polynomial on [start, end].

    On each piece the extremes are at the piece's one-sided end values and at
    the real roots of its derivative inside it (no sampling).

    Parameters
    ----------
    pp : scipy.interpolate.PPoly
        Increasing breakpoints, one polynomial per piece.
    start, end : float
        The span (``end`` may be inf; ``start`` >= pp.x[0]).

    Returns
    -------
    (float, float)
        min and max (-inf / inf for a non-constant piece on a half line).
    """
    lo, hi = math.inf, -math.inf
    for i in range(pp.c.shape[1]):
        a, b = max(float(pp.x[i]), start), min(float(pp.x[i + 1]), end)
        if a > b or (a == b and a != start):
            continue
        c = _shifted(pp.c[:, i], a - float(pp.x[i]))
        m, M = _piece_range(c, b - a)
        lo, hi = min(lo, m), max(hi, M)
    return lo, hi


def _shifted(c, d):
    """Descending coefficients of p(tau + d) from those of p(tau) (same length)."""
    c = np.asarray(c, float)
    if d == 0.0:
        return c
    q = np.poly1d(c)(np.poly1d([1.0, d])).coeffs
    out = np.zeros(len(c))
    out[len(c) - len(q):] = q
    return out


def _combination(pp, weights):
    """sum_k weights[k] * pp^(k) as one PPoly on pp's breakpoints."""
    k = pp.c.shape[0]
    c = np.zeros_like(pp.c, dtype=float)
    for nu, w in enumerate(weights):
        if w == 0.0 or nu >= k:
            continue
        d = pp.derivative(nu) if nu else pp
        c[k - d.c.shape[0]:] += w * d.c
    return PPoly(c, pp.x)


def reference_input_range(traj, ref):
    """Exact range of r(t) = (q_d'' - a2 q_d' - a1 q_d) / beta_m over t >= 0.

    r is a piecewise polynomial on the trajectory's pieces (the same pieces
    the simulation integrates); its extremes are taken at the pieces'
    one-sided end values and at the real roots of its derivative
    (:func:`ppoly_range`). After the move r is constant. The range is widened
    by 1e-9 (relative plus absolute) to cover rounding in this computation.

    Parameters
    ----------
    traj : Trapezoid or Quintic
    ref : ReferenceModel
        a1, a2, beta_m.

    Returns
    -------
    (float, float)
    """
    r = _combination(_ppoly(traj), (-ref.a1 / ref.beta_m, -ref.a2 / ref.beta_m, 1.0 / ref.beta_m))
    lo, hi = ppoly_range(r)
    pad = 1e-9 * (1.0 + max(abs(lo), abs(hi)))
    return lo - pad, hi + pad


def box_margin(traj, position, velocity):
    """Exact smallest distance of (q_d, q_d') to the edges of a joint's box over t >= 0.

    Parameters
    ----------
    traj : Trapezoid or Quintic
    position, velocity : (2,) array_like
        [lo, hi] of the joint's position (rad) and velocity (rad/s) box.

    Returns
    -------
    float
        min over t of min(q_d - lo, hi - q_d, q_d' - v_lo, v_hi - q_d');
        negative when the trajectory leaves the box.
    """
    pp = _ppoly(traj)
    q_lo, q_hi = ppoly_range(pp)
    v_lo, v_hi = ppoly_range(pp.derivative())
    return float(min(q_lo - position[0], position[1] - q_hi, v_lo - velocity[0], velocity[1] - v_hi))
