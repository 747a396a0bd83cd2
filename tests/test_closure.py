"""The closure check: the invariant V-level set of each joint inside its boxes.

References are independent of dracon.verify.closure: numpy/scipy floats
(generalized eigenvalues, dense sampling of the trajectory), closed forms,
and a closed-loop simulation.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
import scipy.linalg

from dracon.design.config import loads_design
from dracon.design.synthesis import compute_design
from dracon.design.trajectory import Quintic, Trapezoid
from dracon.results import to_json
from dracon.verify.closure import closure, closure_lines, exact_pieces, initial_error, state_margin

CASES = ("yuan-book-1988", "yuan-book-1988-robust")

# A one-joint case that can pass: point-mass pendulum, l = m = 1, so M = 1 and
# with beta = 1, E = 0 and eta = D = -9.81 cos q, |eta| <= 9.81 < rho = 12
# everywhere (the rho check's premise holds on any box).
PENDULUM = """
name = "pendulum-closure"
robot = "pendulum"
gravity = true
beta = 1.0

[[joints]]
reference = { a1 = -4.0, a2 = -4.0, beta_m = 4.0 }
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 12.0
delta = 0.1
alpha = 1.0
position = [-0.5, 1.5]
velocity = [-1.5, 1.5]
trajectory = { kind = "quintic", q0 = 0.0, qf = 1.0, duration = 2.0 }
"""


@pytest.fixture(scope="module")
def designs(stages):
    # api.design of each case, shared with the process's other tests (tests/conftest.py)
    return {c: stages.design(case=c) for c in CASES}


def with_delta(result, deltas):
    """The design result with every joint's delta replaced (gains unchanged)."""
    d = result.design
    joints = tuple(dataclasses.replace(jd, delta=float(x)) for jd, x in zip(d.joints, deltas))
    return dataclasses.replace(result, design=dataclasses.replace(d, joints=joints))


def run_closed_loop(result, e0, settle):
    """The robust law (3-5) without w from plant offset -e0 (the one simulation import)."""
    from dracon.simulate import Law, SimOptions, run_law

    opts = SimOptions(q_offset=[-e[0] for e in e0], dq_offset=[-e[1] for e in e0], period=None,
                      baselines=False, check=False, settle=settle)
    return run_law(result, Law("decentralized", psi=True, integral=False), opts)


def float_reference(g, jd, e0, t_grid):
    """Every number of the check in plain floats, by other means."""
    lam = scipy.linalg.eigh(g.P, g.Q, eigvals_only=True)[-1]  # lambda_max(Q^-1 P)
    Pinv = np.linalg.inv(g.P)
    c = max(e0 @ g.P @ e0, jd.rho * jd.delta / 2 * lam)
    ext = np.sqrt(c * np.diag(Pinv))
    q, dq, _ = jd.trajectory.evaluate(t_grid)
    mq = np.minimum(q - jd.position[0], jd.position[1] - q).min()
    mv = np.minimum(dq - jd.velocity[0], jd.velocity[1] - dq).min()
    wP, wQ = np.linalg.eigvalsh(g.P), np.linalg.eigvalsh(g.Q)
    ub = math.sqrt(jd.rho * jd.delta * wP[-1] / (2 * wQ[0] * wP[0]))  # docs/method.md s.6
    cmax = min(mq**2 / Pinv[0, 0], mv**2 / Pinv[1, 1])
    return dict(lam=lam, c=c, ext=ext, margin=np.array([mq, mv]), ub=ub, delta_max=2 * cmax / (jd.rho * lam))


def errors_and_levels(run, result):
    """(N, 2) errors e_i = x_mi - x_i and V_i(t) of every joint of a run."""
    out = []
    for i, g in enumerate(result.joints):
        e = np.c_[run.qm[:, i] - run.q[:, i], run.dqm[:, i] - run.dq[:, i]]
        out.append((e, np.einsum("ki,ij,kj->k", e, g.P, e)))
    return out


def inside_boxes(run, result):
    """True when every joint's q and q' stay strictly inside their boxes."""
    ok = True
    for i, jd in enumerate(result.design.joints):
        ok &= bool(np.all((run.q[:, i] > jd.position[0]) & (run.q[:, i] < jd.position[1])))
        ok &= bool(np.all((run.dq[:, i] > jd.velocity[0]) & (run.dq[:, i] < jd.velocity[1])))
    return ok


@pytest.mark.parametrize("case", CASES)
def test_published_and_robust_cases_fail_and_delta_max_closes_them(designs, case):
    res = designs[case]
    cl = closure(res)
    assert cl.verdict == "fail" and not cl.passed
    assert all(j.verdict == "fail" for j in cl.joints)
    assert cl.lower > 1.0 and cl.lower <= cl.upper
    w = cl.witness
    # The witness state lies outside the box of its coordinate.
    box = w["box"]
    assert not (box[0] <= w[w["coordinate"]] <= box[1])
    dmax = [j.delta_max for j in cl.joints]
    assert all(d is not None and 0 < d < j.delta for d, j in zip(dmax, cl.joints))
    # Substituted, the reported delta_max closes the loop (certified) ...
    ok = closure(with_delta(res, dmax))
    assert ok.verdict == "pass", ok.message
    # The ratio is below 1 by about one double's rounding, so its upper bound
    # rounded out to a double may read 1.0 (the verdict is decided at PREC bits).
    assert ok.upper <= 1.0
    # ... and 1 % more does not: the extent grows as sqrt(1.01) ~ 1.005 past the margin.
    bad = closure(with_delta(res, [1.01 * d for d in dmax]))
    assert bad.verdict == "fail"
    assert all(1.004 < j.ratio[0] < 1.006 for j in bad.joints)


def test_robust_case_numbers(designs):
    # The figure: s.6 ultimate bound of the robust case, 751 rad, against
    # 0.1 rad of margin. Closed form in floats, relative 1e-12.
    cl = closure(designs["yuan-book-1988-robust"])
    j1 = cl.joints[0]
    g, jd = designs["yuan-book-1988-robust"].joints[0], designs["yuan-book-1988-robust"].design.joints[0]
    ref = float_reference(g, jd, np.zeros(2), np.linspace(0, 6, 60001))
    assert j1.ultimate_bound == pytest.approx(ref["ub"], rel=1e-12)
    assert 751 < j1.ultimate_bound < 752
    assert j1.margin == pytest.approx((0.1, 0.1), rel=1e-12)


@pytest.mark.parametrize("case", CASES + ("planar-3-link",))
def test_certified_numbers_agree_with_float_recomputation(case, stages):
    # Independent floats: scipy's generalized eigenvalues, numpy inverse, and
    # the margin sampled on 200001 times over [0, 1.2 T]. Certified and float
    # numbers agree to 1e-9 relative; a sampled margin is never below the
    # certified (exact) minimum, and comes within 1e-9 of it (the extremes sit
    # at grid points or on plateaus for these trajectories).
    res = stages.design(case=case)  # api.design(case=case), shared (tests/conftest.py)
    cl = closure(res)
    for g, jd, j in zip(res.joints, res.design.joints, cl.joints):
        t = np.linspace(0.0, 1.2 * jd.trajectory.duration, 200001)
        ref = float_reference(g, jd, np.zeros(2), t)
        assert j.lambda_max == pytest.approx(ref["lam"], rel=1e-9)
        assert j.level == pytest.approx(ref["c"], rel=1e-9)
        np.testing.assert_allclose(j.extent, ref["ext"], rtol=1e-9)
        assert np.all(ref["margin"] >= np.array(j.margin))
        np.testing.assert_allclose(j.margin, ref["margin"], rtol=1e-9)
        assert j.delta_max == pytest.approx(ref["delta_max"], rel=1e-9)
        assert j.ultimate_bound == pytest.approx(ref["ub"], rel=1e-9)
        # The ratio the verdict rests on, from the float numbers.
        assert j.ratio[1] == pytest.approx(max(ref["ext"] / ref["margin"]), rel=1e-9)


def test_exact_pieces_reproduce_the_trajectories():
    # The exact rational pieces against the trajectory's own float evaluate()
    # at 1000 seeded random times: 1e-12 absolute in position and velocity.
    rng = np.random.default_rng(7)
    for traj in (Trapezoid(0.0, 1.5, 5.0, 0.4), Trapezoid(0.3, -0.9, 3.0, 0.7), Quintic(0.0, -0.5, 2.0)):
        t = rng.uniform(0.0, 1.5 * traj.duration, 1000)
        q, dq, _ = traj.evaluate(t)
        pieces = exact_pieces(traj)
        for tk, qk, dqk in zip(t, q, dq):
            start, width, p = next(pc for pc in pieces[::-1] if float(pc[0]) <= tk)
            x = tk - float(start)
            val = sum(float(c) * x**i for i, c in enumerate(p.coeffs()))
            dval = sum(i * float(c) * x ** (i - 1) for i, c in enumerate(p.coeffs()) if i > 0)
            assert abs(val - qk) <= 1e-12 and abs(dval - dqk) <= 1e-12


def test_margin_with_an_irrational_critical_point():
    # p(t) = t^3 - 2 t on [0, 2], then held at p(2) = 4; box [-2, 10]. The
    # minimum of p is at t = sqrt(2/3), p = -(4/3) sqrt(2/3): margin to the lower
    # edge 2 - (4/3) sqrt(2/3) = 0.9113..., to the upper 10 - 4 = 6. The
    # certified ball must contain the closed form and be narrower than 1e-40.
    from flint import arb, fmpq, fmpq_poly

    pieces = [(fmpq(0), fmpq(2), fmpq_poly([0, -2, 0, 1])), (fmpq(2), None, fmpq_poly([4]))]
    m = state_margin(pieces, -2.0, 10.0)
    exact = 2 - 4 / 3 * math.sqrt(2 / 3)
    assert float(m.ball.mid()) == pytest.approx(exact, rel=1e-15)
    assert m.ball.rad() < arb(1e-40)
    assert m.edge == "lower" and m.t == pytest.approx(math.sqrt(2 / 3), rel=1e-15)
    # Velocity p' = 3 t^2 - 2 on [0, 2], then 0 (a jump at t = 2): extremes -2
    # at 0 and 10 at 2, so the margin in [-3, 11] is 1 (both edges), exactly.
    v = state_margin(pieces, -3.0, 11.0, derivative=True)
    assert v.ball == 1


def test_initial_error_from_the_design_and_too_large_an_error():
    # [simulate] offsets give e(0) = -offset; V(e0) = e0^T P e0 in floats
    # (relative 1e-12). An initial error whose level exceeds what the box allows
    # leaves no delta that closes the loop, whatever delta is.
    text = PENDULUM + "\n[simulate]\nq_offset = 0.05\ndq_offset = -0.02\n"
    res = compute_design(loads_design(text))
    e0 = initial_error(res.design)
    np.testing.assert_array_equal(e0, [[-0.05, 0.02]])
    j = closure(res).joints[0]
    P = res.joints[0].P
    assert j.level_initial == pytest.approx(float(e0[0] @ P @ e0[0]), rel=1e-12)
    assert j.initial_error == (-0.05, 0.02)
    far = closure(res, initial_errors=[[0.6, 0.0]]).joints[0]  # 0.6 rad > the 0.5 rad margin
    assert far.verdict == "fail" and far.delta_max is None
    assert "initial error alone" in far.delta_max_note
    with pytest.raises(Exception, match="initial_errors"):
        closure(res, initial_errors=[[0.1, math.nan]])


def test_invariance_in_simulation():
    # At 0.9 x delta_max the pendulum passes. From 8 points on the boundary of
    # Omega (V = c (1 - 1e-9)), the simulated state stays in both boxes and
    # V(t) <= c (1 + 1e-6) (integrator rtol 1e-8), while |eta| = |D| stays below
    # rho on the run, the premise of the argument. The first point is the
    # extreme of Omega along q: its |e_q| must equal the certified extent
    # (relative 1e-6).
    res = compute_design(loads_design(PENDULUM))
    base = closure(res).joints[0]
    assert base.verdict == "fail"
    res = with_delta(res, [0.9 * base.delta_max])
    j = closure(res).joints[0]
    assert j.verdict == "pass", j.message
    g, jd = res.joints[0], res.design.joints[0]
    P, c = g.P, j.level
    Pinv = np.linalg.inv(P)
    starts = [math.sqrt(c) * Pinv[:, 0] / math.sqrt(Pinv[0, 0])]
    for ang in np.linspace(0, 2 * np.pi, 8)[:-1]:
        u = np.array([np.cos(ang), np.sin(ang)])
        starts.append(u * math.sqrt(c / (u @ P @ u)))
    assert abs(starts[0][0]) == pytest.approx(j.extent[0], rel=1e-6)
    reached = 0.0
    for e0 in starts:
        e0 = e0 * (1 - 1e-9)
        run = run_closed_loop(res, [e0], settle=2.0)
        (e, V), = errors_and_levels(run, res)
        assert V.max() <= c * (1 + 1e-6)
        assert inside_boxes(run, res)
        D = [float(res.dynamics.D(q, dq, res.beta)) for q, dq in zip(run.q[::20, 0], run.dq[::20, 0])]
        assert max(abs(x) for x in D) < jd.rho
        reached = max(reached, float(np.max(np.abs(e[:, 0]))))
    # The runs do use the set: some error reaches 99 % of the q-extent.
    assert reached >= 0.99 * j.extent[0]


def test_summary_lines_check_args_and_json(designs):
    res = designs["yuan-book-1988-robust"]
    cl = closure(res)
    lines = closure_lines(cl)
    assert len(lines) == res.design.n + 1
    j1 = cl.joints[0]
    assert lines[0].startswith(f"closure: joint {res.design.joints[0].name}: [FAIL]")
    assert f"{j1.extent[0]:.4g} rad" in lines[0] and f"{j1.delta_max:.6g}" in lines[0]
    assert f"{j1.ultimate_bound:.4g}" in lines[0]
    assert "(3-14)" in lines[-1] and "(3-14)" in cl.message
    name, verdict, lo, hi, witness, message = cl.check_args()
    assert (name, verdict, lo, hi) == ("closure", "fail", cl.lower, cl.upper)
    assert witness["joint"] in {jd.name for jd in res.design.joints} and message == cl.message
    d = json.loads(to_json(cl))
    assert d["verdict"] == "fail" and len(d["joints"]) == res.design.n
    assert d["joints"][0]["delta_max"] == pytest.approx(j1.delta_max, rel=0)
    assert repr(cl) == "<ClosureResult yuan-book-1988-robust: fail>"


def test_robust_arm_in_simulation_leaves_at_design_delta_and_stays_at_delta_max(designs):
    # The two coupled joints of the robust case. At the design's delta = 5 the
    # closure fails and the simulated arm does leave the operating box (it sags
    # ~2.75 rad). At 0.9 x delta_max it passes, and from 4 points on the
    # boundary of every joint's Omega at once (V_i = c_i (1 - 1e-9)) no joint
    # leaves its boxes and V_i(t) <= c_i (1 + 1e-6) (integrator rtol 1e-8); the
    # rho check certifies |eta_i| <= rho_i on the boxes (tests/test_robust_case.py).
    res = designs["yuan-book-1988-robust"]
    run = run_closed_loop(res, [np.zeros(2)] * 2, settle=0.0)
    assert not inside_boxes(run, res)
    base = closure(res)
    res = with_delta(res, [0.9 * j.delta_max for j in base.joints])
    cl = closure(res)
    assert cl.verdict == "pass", cl.message
    for ang in (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi):
        u = np.array([np.cos(ang), np.sin(ang)])
        e0 = [u * math.sqrt(j.level / (u @ g.P @ u)) * (1 - 1e-9) for g, j in zip(res.joints, cl.joints)]
        run = run_closed_loop(res, e0, settle=2.0)
        assert inside_boxes(run, res)
        for (e, V), j in zip(errors_and_levels(run, res), cl.joints):
            assert V.max() <= j.level * (1 + 1e-6)
