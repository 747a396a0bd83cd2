"""Every consumer of the control law against the law Functions of design/law.py.

The continuous runs (3-5) / (3-13) (psi on and off) and the sampled-data run
record tau, s, psi and w; here the law (``arm_law`` / ``arm_step``) is
evaluated on the recorded states and compared. Each test states its
tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dracon import api
from dracon.design.config import loads_design
from dracon.design.law import arm_law, arm_step
from dracon.design.synthesis import compute_design
from dracon.design.trajectory import desired, trajectory_pieces
from dracon.simulate import Law, SimOptions, run_law, run_sampled

# Gravity on and a wrong beta (eta != 0), a thin layer and an offset start:
# |s| leaves the boundary layer, so psi runs through its nonlinear part.
PENDULUM = """
name = "pendulum-law"
robot = "pendulum"
gravity = true
beta = 0.5
[[joints]]
reference = { a1 = -4.0, a2 = -4.0, beta_m = 4.0 }
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 3.0
delta = 0.05
alpha = 2.0
position = [-1.0, 2.0]
velocity = [-3.0, 3.0]
trajectory = { kind = "trapezoid", q0 = 0.0, qf = 1.0, duration = 2.0, v_max = 0.8 }
"""


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


@pytest.fixture(scope="module")
def pendulum():
    return compute_design(loads_design(PENDULUM, "test"))


def _r_left(design_result, t):
    """r(t) from each joint's piece on (start, end] (the left limit at a breakpoint).

    The continuous loop evaluates a segment's polynomial up to and including
    the segment's end, so at a breakpoint its sample carries the left piece's
    q_d'' (a trapezoid's acceleration jumps there).
    """
    out = np.zeros((len(t), design_result.design.n))
    for i, (jd, g) in enumerate(zip(design_result.design.joints, design_result.joints)):
        pieces = trajectory_pieces(jd.trajectory)
        starts = np.array([p[0] for p in pieces])
        k = np.clip(np.searchsorted(starts, t, side="left") - 1, 0, None)
        for j, (a, _, c) in enumerate(pieces):
            m = k == j
            p = np.polynomial.Polynomial(c)
            tau = t[m] - a
            out[m, i] = g.reference.reference_input(p(tau), p.deriv()(tau), p.deriv(2)(tau))
    return out


def _law_on(f, run, r):
    u, s, psi, w_dot = (np.asarray(v.full()).T for v in
                        f.map(len(run.t))(run.q.T, run.dq.T, run.qm.T, run.dqm.T, r.T, run.w.T))
    return u, s, psi, w_dot


def _scale(a):
    return max(1.0, float(np.max(np.abs(a))))


@pytest.mark.parametrize("case", ["paper", "pendulum"])
@pytest.mark.parametrize("psi, integral", [(True, False), (True, True), (False, True)])
def test_continuous_runs_record_the_law(case, psi, integral, request):
    # tau, s, psi of the run equal arm_law on the recorded (q, dq, q_m, dq_m, w)
    # and r. Tolerance: 1e-10 of the signal's scale for s and psi (the same
    # operations), 1e-9 for tau (r is evaluated here by numpy from the
    # pieces, there by the loop's SX polynomial). Without the integral signal
    # w' = 0, so w stays at 0 up to cvodes' linear-algebra round-off (< 1e-20).
    dr = request.getfixturevalue(case)
    opts = SimOptions(t_end=2.5, output_step=0.005, q_offset=0.3, dq_offset=-0.2)
    run = run_law(dr, Law("decentralized", psi, integral), opts)
    u, s, ps, w_dot = _law_on(arm_law(dr, psi=psi), run, _r_left(dr, run.t))
    assert np.max(np.abs(run.s - s)) <= 1e-10 * _scale(s)
    assert np.max(np.abs(run.psi - ps)) <= 1e-10 * _scale(ps)
    assert np.max(np.abs(run.tau - u)) <= 1e-9 * _scale(u)
    if not integral:
        assert np.max(np.abs(run.w)) < 1e-20
    else:
        # w' = alpha s (3-15): w(t) is the integral of the law's w_dot; the
        # trapezoid rule on the 5 ms grid is accurate to 1e-4 of max |w| here.
        w_int = np.concatenate([np.zeros((1, dr.design.n)),
                                np.cumsum(0.5 * (w_dot[1:] + w_dot[:-1]) * np.diff(run.t)[:, None], axis=0)])
        assert np.max(np.abs(run.w - w_int)) <= 1e-4 * _scale(run.w)
        assert np.max(np.abs(run.w)) > 0.0


def test_pendulum_leaves_the_layer(pendulum):
    # The pendulum case really exercises psi's nonlinear part (else the test
    # above would only see psi = rho s / delta).
    run = run_law(pendulum, Law("decentralized", True, True),
                  SimOptions(t_end=2.5, output_step=0.005, q_offset=0.3, dq_offset=-0.2))
    inside = np.abs(run.s[:, 0]) <= pendulum.design.joints[0].delta
    assert 0.0 < inside.mean() < 1.0


@pytest.mark.parametrize("case", ["paper", "pendulum"])
def test_sampled_run_steps_by_the_law(case, request):
    # tau, s, psi at t_k equal arm_step on the recorded (q_k, dq_k, w_k), the
    # desired sample and r(t_k); w_{k+1} is its w_next (exact, tolerance 0
    # up to 1e-12 of the scale); and the plant, integrated here by scipy
    # DOP853 with tau_k held, goes from x_k to x_{k+1} (tolerance 1e-7).
    dr = request.getfixturevalue(case)
    h = 0.01
    opts = SimOptions(t_end=2.5, q_offset=0.3, dq_offset=-0.2)
    run = run_sampled(dr, h, opts)
    trajs = [j.trajectory for j in dr.design.joints]
    qd, dqd, ddqd = desired(trajs, run.t)
    r = np.column_stack([g.reference.reference_input(qd[:, i], dqd[:, i], ddqd[:, i])
                         for i, g in enumerate(dr.joints)])
    step = arm_step(dr, h)
    u, s, ps, w_next = (np.asarray(v.full()).T for v in
                        step.map(len(run.t))(run.q.T, run.dq.T, qd.T, dqd.T, r.T, run.w.T))
    assert np.max(np.abs(run.tau - u)) <= 1e-12 * _scale(u)
    assert np.max(np.abs(run.s - s)) <= 1e-12 * _scale(s)
    assert np.max(np.abs(run.psi - ps)) <= 1e-12 * _scale(ps)
    assert np.max(np.abs(run.w[1:] - w_next[:-1])) <= 1e-12 * _scale(run.w)
    n = dr.design.n
    plant = dr.dynamics
    for k in (0, 37, 120, len(run.t) - 2):
        def f(_t, x, k=k):
            return np.concatenate([x[n:], np.asarray(plant.fd(x[:n], x[n:], run.tau[k])).ravel()])
        sol = solve_ivp(f, (0.0, h), np.concatenate([run.q[k], run.dq[k]]), method="DOP853",
                        rtol=1e-12, atol=1e-13)
        assert np.max(np.abs(sol.y[:, -1] - np.concatenate([run.q[k + 1], run.dq[k + 1]]))) < 1e-7
