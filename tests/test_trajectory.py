"""The trajectories' PPoly pieces against their closed forms, and the exact extrema against sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dracon.design.gains import ReferenceModel
from dracon.design.trajectory import (Quintic, Trapezoid, box_margin, desired, ppoly_range,
                                      reference_input_range, segments, trajectory_pieces)

TRAJECTORIES = [
    Trapezoid(0.0, 1.5, 5.0, 0.4),
    Trapezoid(1.0, -0.5, 2.0, 1.5),  # triangular (v_max = 2 |d| / T), descending
    Trapezoid(0.3, 0.3, 1.0, 0.2),  # no motion
    Trapezoid(0.2, 1.2, 5.0, 0.25),  # the paper's shoulder move shape
    Quintic(-0.2, 0.9, 3.0),
    Quintic(0.5, 0.5, 2.0),
]
IDS = ["trapezoid", "triangle", "rest", "paper-like", "quintic", "quintic-rest"]


def _breaks(traj):
    return np.array([p[0] for p in trajectory_pieces(traj)])


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=IDS)
def test_ppoly_matches_closed_form(traj):
    # q, q', q'' of the PPoly equal evaluate()'s closed forms on [0, T + 1]
    # (after T the hold). Tolerance 1e-12 absolute (same polynomials,
    # re-centred); q'' only off the breakpoints, where evaluate() picks a side.
    pp = traj.ppoly
    t = np.linspace(0.0, traj.duration + 1.0, 4001)
    want = traj.evaluate(t)
    off = np.min(np.abs(t[:, None] - _breaks(traj)[None, :]), axis=1) > 1e-9
    for nu in range(3):
        got = pp(t, nu=nu)
        m = off if nu == 2 else np.ones_like(off)
        assert np.max(np.abs(got[m] - want[nu][m])) <= 1e-12
    # continuity of q and q' at every breakpoint (left piece's end = right piece's start)
    for (a, b, c), (b2, _, c2) in zip(trajectory_pieces(traj)[:-1], trajectory_pieces(traj)[1:]):
        assert b == b2
        p = np.polynomial.Polynomial(c)
        assert abs(p(b - a) - c2[0]) <= 1e-12 and abs(p.deriv()(b - a) - c2[1]) <= 1e-12


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=IDS)
def test_pieces_segments_and_desired_agree(traj):
    # The same encoding three ways: desired() is the PPoly; each segment's
    # piece (ascending powers) reproduces it inside the segment. Tolerance 1e-12.
    t_end = traj.duration + 0.7
    segs = segments([traj, Quintic(0.0, 1.0, 1.3)], t_end)
    assert segs[0].start == 0.0 and segs[-1].end == t_end
    assert all(a.end == b.start for a, b in zip(segs[:-1], segs[1:]))
    for seg in segs:
        tt = np.linspace(seg.start, seg.end, 50, endpoint=False)
        qd, dqd, _ = desired([traj], tt)
        ts, c = seg.pieces[0]
        p = np.polynomial.Polynomial(c)
        assert np.max(np.abs(p(tt - ts) - qd[:, 0])) <= 1e-12
        assert np.max(np.abs(p.deriv()(tt - ts) - dqd[:, 0])) <= 1e-12


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=IDS)
def test_exact_range_contains_dense_samples(traj):
    # ppoly_range is exact: 200,001 samples never exceed it (tolerance 1e-12
    # for rounding of the two evaluations) and come within 1e-4 of it (an
    # extreme at a corner, e.g. a triangle's peak velocity, or a one-sided
    # limit at a jump is approached linearly: grid step 1.5e-5 times a slope
    # of a few units).
    pp = traj.ppoly
    t = np.linspace(0.0, traj.duration + 1.0, 200_001)
    for nu in range(3):
        lo, hi = ppoly_range(pp.derivative(nu) if nu else pp)
        v = pp(t, nu=nu)
        assert v.min() >= lo - 1e-12 and v.max() <= hi + 1e-12
        assert v.min() - lo <= 1e-4 and hi - v.max() <= 1e-4


def test_quintic_velocity_peak_closed_form():
    # The quintic's peak velocity is 15 d / (8 T) at t = T / 2 (exact root of q'').
    # Tolerance 1e-12 relative.
    tr = Quintic(0.0, 2.0, 4.0)
    lo, hi = ppoly_range(tr.ppoly.derivative())
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(15 * 2.0 / (8 * 4.0), rel=1e-12)


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=IDS)
def test_reference_input_range_contains_samples(traj):
    # r = (q'' - a2 q' - a1 q) / beta_m from closed forms on a dense grid
    # stays inside the exact range (widened by 1e-9 relative + absolute), and
    # reaches it to 1e-4 (r jumps with a trapezoid's q'': the one-sided limit
    # at the jump is approached linearly, grid step 1.5e-5 times r's slope).
    ref = ReferenceModel(-1.0, -2.0, 1.0)
    lo, hi = reference_input_range(traj, ref)
    t = np.linspace(0.0, traj.duration + 1.0, 200_001)
    q, dq, ddq = traj.evaluate(t)
    r = ref.reference_input(q, dq, ddq)
    assert r.min() >= lo and r.max() <= hi
    assert r.min() - lo <= 1e-4 and hi - r.max() <= 1e-4


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=IDS)
def test_box_margin_against_samples(traj):
    # The sampled margin is never smaller than the exact one (tolerance 1e-12)
    # and within 1e-4 of it (a corner of q' is approached linearly).
    position, velocity = (-1.0, 2.0), (-0.9, 1.1)
    m = box_margin(traj, position, velocity)
    t = np.linspace(0.0, traj.duration, 200_001)
    q, dq, _ = traj.evaluate(t)
    sampled = min(np.min(q - position[0]), np.min(position[1] - q),
                  np.min(dq - velocity[0]), np.min(velocity[1] - dq))
    assert sampled >= m - 1e-12 and sampled - m <= 1e-4


def test_box_margin_closed_form():
    # Trapezoid 0 -> 1.5 in 5 s at 0.4 rad/s inside [-0.1, 1.6] x [-0.5, 0.5]:
    # position margin 0.1 at both ends, velocity margin 0.5 - 0.4 = 0.1, so
    # min = 0.1 (tolerance 1e-12); moving the box's upper position edge to
    # 1.55 makes it 0.05.
    tr = Trapezoid(0.0, 1.5, 5.0, 0.4)
    assert box_margin(tr, (-0.1, 1.6), (-0.5, 0.5)) == pytest.approx(0.1, abs=1e-12)
    assert box_margin(tr, (-0.1, 1.55), (-0.5, 0.5)) == pytest.approx(0.05, abs=1e-12)
    assert box_margin(tr, (0.2, 1.6), (-0.5, 0.5)) == pytest.approx(-0.2, abs=1e-12)


def test_half_line_range():
    # The hold piece is constant, so the range over t >= 0 is finite; a
    # non-constant polynomial on a half line is unbounded.
    from scipy.interpolate import PPoly

    assert ppoly_range(Quintic(0.0, 1.0, 1.0).ppoly) == pytest.approx((0.0, 1.0), abs=1e-15)
    assert ppoly_range(PPoly(np.array([[1.0], [0.0]]), np.array([0.0, math.inf]))) == (-math.inf, math.inf)
