"""Tests of the drive model of the sampled-data run (design/drive_model.py, simulate/sampled.py).

References are independent of the code under test: numpy rounding for the
encoder, closed forms of finite differences and of the first-order filter,
a scipy replay of the plant under the applied torque, and the limits
themselves. Each test states its tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dracon import api
from dracon.design.cases import case_text
from dracon.design.config import loads_design
from dracon.design.drive_model import MAX_DELAY, DriveModel
from dracon.design.law import arm_step
from dracon.errors import DesignError
from dracon.simulate import SimOptions, drive_readings, run_sampled

H = 1e-3
OPTS = SimOptions(t_end=1.5, baselines=False, check=False)
DRIVE_17 = DriveModel(encoder_counts=2**17, velocity="difference", delay=1)


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


def _max(a):
    return float(np.max(np.abs(a)))


# --------------------------------------------------------------------------
# Measurement


def test_encoder_error_within_half_a_count_and_on_the_grid():
    # Tolerance: |q_meas - q| <= D/2 (1 + 1e-12), q_meas / D an integer to 1e-9.
    rng = np.random.default_rng(11)
    q = rng.uniform(-7.0, 7.0, (5000, 2))
    drive = DriveModel(encoder_counts=[2**12, 1000])
    qm, v = drive_readings(drive, H, q, np.zeros_like(q))
    step = 2 * math.pi / np.array([2**12, 1000])
    assert np.all(np.abs(qm - q) <= 0.5 * step * (1 + 1e-12))
    k = qm / step
    assert _max(k - np.round(k)) < 1e-9
    # The nearest count: equal to numpy's rounding (ties are measure-zero here).
    assert _max(qm - step * np.round(q / step)) < 1e-12
    assert np.array_equal(v, np.zeros_like(q))  # velocity = "exact" passes dq through


def test_finite_difference_of_a_known_trajectory():
    # q = sin(t): (sin t_k - sin(t_k - h)) / h = cos(t_k - h/2) sin(h/2) / (h/2)
    # exactly; the first sample differences against q(0) - h q'(0).
    # Tolerance 1e-9 (round-off of a difference over h = 1 ms).
    t = H * np.arange(2001)
    q, dq = np.sin(t)[:, None], np.cos(t)[:, None]
    _, v = drive_readings(DriveModel(velocity="difference"), H, q, dq)
    want = np.cos(t[1:] - H / 2) * math.sin(H / 2) / (H / 2)
    assert _max(v[1:, 0] - want) < 1e-9
    assert abs(v[0, 0] - dq[0, 0]) < 1e-9
    # With an encoder: the difference of the quantized positions. Tolerance 1e-9.
    drive = DriveModel(encoder_counts=2**17, velocity="difference")
    qm, vq = drive_readings(drive, H, q, dq)
    assert _max(vq[1:, 0] - np.diff(qm[:, 0]) / H) < 1e-9


def test_first_order_filter_closed_form():
    # q = c t from rest in the filter's memory (q'(0) given as 0): the
    # difference is c from the second sample on, and the filter's output is
    # v_k = c (1 - a^k), a = exp(-h / T). Tolerance 1e-9 relative.
    c, T = 0.7, 0.02
    t = H * np.arange(400)
    q = (c * t)[:, None]
    _, v = drive_readings(DriveModel(velocity="filter", velocity_time_constant=T), H, q, np.zeros_like(q))
    a = math.exp(-H / T)
    k = np.arange(len(t))
    # k = 0 differences q(0) - (q(0) - h * 0) = 0, so the filter starts at v_0 = 0.
    want = c * (1 - a**k)
    assert _max(v[:, 0] - want) < 1e-9 * c


# --------------------------------------------------------------------------
# Delay, saturation, rate limit in the closed loop


def _replay(dr, run, h):
    """The plant under the run's applied torque, ZOH, by scipy DOP853 (sample by sample)."""
    dyn = dr.dynamics
    n = dr.design.n
    x = np.concatenate([run.q[0], run.dq[0]])
    out = [x]
    for k in range(len(run.t) - 1):
        tau = run.tau[k]
        sol = solve_ivp(lambda t, z: np.concatenate([z[n:], np.array(dyn.fd(z[:n], z[n:], tau)).ravel()]),
                        (0.0, h), x, method="DOP853", rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def test_delay_shifts_the_law_torque_exactly(paper):
    # d = 2: the torque applied at t_k is the law's u at t_k-2, bit for bit;
    # before that the drive holds the law's torque at the first reading. The
    # law's u is the law Function at what the drive read (tolerance 1e-9 N m
    # relative to |u|), and the plant is the plant under the applied torque
    # (scipy replay, tolerance 1e-6 rad).
    opts = SimOptions(t_end=0.3, baselines=False, check=False, rtol=1e-10, atol=1e-12)
    run = run_sampled(paper, H, opts, drive=DriveModel(encoder_counts=2**16, velocity="difference", delay=2))
    assert np.array_equal(run.tau[2:], run.tau_demand[:-2])
    assert np.array_equal(run.tau[0], run.tau[1])
    step = arm_step(paper, H)
    N = len(run.t)
    u = np.array(step.map(N)(run.q_meas.T, run.dq_meas.T, run.qd.T, run.dqd.T,
                             _r(paper, run).T, run.w.T)[0]).T
    assert _max(u - run.tau_demand) < 1e-9 * _max(u)
    assert _max(run.tau[0] - u[0]) < 1e-9 * _max(u)
    x = _replay(paper, run, H)
    assert _max(x[:, :2] - run.q) < 1e-6


def _r(dr, run):
    from dracon.simulate.sampled import sample_inputs

    return sample_inputs(dr, run.t)[2]


def test_saturation_never_exceeded_and_flagged(paper):
    # |tau| <= limit exactly (clipping); saturated exactly where the law
    # asks for more (no delay, no rate limit); some samples do saturate.
    lim = np.array([2500.0, 800.0])
    run = run_sampled(paper, H, OPTS, drive=DriveModel(torque_limit=lim.tolist()))
    assert np.all(np.abs(run.tau) <= lim)
    assert np.array_equal(run.saturated, np.abs(run.tau_demand) > lim)
    assert run.saturated.any() and not run.saturated.all()
    assert np.array_equal(run.tau[~run.saturated], run.tau_demand[~run.saturated])


def test_rate_limit_bounds_every_step(paper):
    # |tau_k+1 - tau_k| <= R h (tolerance 1e-9 N m of round-off in the
    # difference), and the limit binds somewhere (the move's start).
    R = np.array([2e4, 1e4])
    run = run_sampled(paper, H, OPTS, drive=DriveModel(torque_rate_limit=R.tolist(), torque_limit=[4000, 3000]))
    d = np.abs(np.diff(run.tau, axis=0))
    assert np.all(d <= R * H + 1e-9)
    assert np.any(d >= R * H - 1e-9)
    assert np.all(np.abs(run.tau) <= [4000, 3000])


def test_ideal_table_equals_no_table(paper):
    # An explicit ideal [drive] gives today's run, bit for bit.
    text = case_text("yuan-book-1988") + '\n[drive]\nvelocity = "exact"\ndelay = 0\n'
    dr = api.design(loads_design(text, "ideal-drive"))
    a = run_sampled(dr, H, OPTS)
    b = run_sampled(paper, H, OPTS)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
    assert a.tau_demand is None and "drive" not in a.info


def test_seventeen_bit_drive_tracks_close_to_ideal(paper):
    # On the paper's design (slow reference poles) a 17-bit encoder, FD
    # velocity and one sample of delay change the maximum tracking error by
    # less than 1 % (tolerance stated; the drive's effect is second order here).
    ideal = run_sampled(paper, H, OPTS)
    real = run_sampled(paper, H, OPTS, drive=DRIVE_17)
    e0, e1 = _max(ideal.qd - ideal.q), _max(real.qd - real.q)
    assert abs(e1 - e0) < 0.01 * e0
    assert real.info["drive"]["delay"] == 1


# --------------------------------------------------------------------------
# Validation


def test_design_file_drive_every_problem_with_its_key_path():
    text = case_text("yuan-book-1988") + (
        '\n[drive]\nencoder_counts = [131072, 1.5]\nvelocity = "kalman"\ndelay = 1.0\n'
        'torque_limit = [nan, -3.0]\ntorque_rate_limit = inf\nvelocity_time_constant = 0.01\nspeed = 2\n')
    with pytest.raises(DesignError) as exc:
        loads_design(text, "bad-drive")
    probs = exc.value.problems
    for head in ("drive.speed: unknown key", "drive.encoder_counts[1]: must be a whole number",
                 "drive.velocity: must be one of", "drive.delay: must be a whole number",
                 "drive.torque_limit[0]: must be a finite number", "drive.torque_limit[1]: must be > 0",
                 "drive.torque_rate_limit: must be a finite number",
                 "drive.velocity_time_constant: only for"):
        assert any(p.startswith(head) for p in probs), (head, probs)


@pytest.mark.parametrize("kw, head", [
    ({"delay": -1}, "drive.delay: must be in"),
    ({"delay": MAX_DELAY + 1}, "drive.delay: must be in"),
    ({"delay": True}, "drive.delay: must be a whole number"),
    ({"encoder_counts": 1}, "drive.encoder_counts: must be in"),
    ({"encoder_counts": 0}, "drive.encoder_counts: must be in"),
    ({"velocity": "filter"}, "drive.velocity_time_constant: missing"),
    ({"velocity": "filter", "velocity_time_constant": 0.0}, "drive.velocity_time_constant: must be > 0"),
    ({"torque_limit": 0.0}, "drive.torque_limit: must be > 0"),
    ({"torque_limit": "max"}, "drive.torque_limit: must be a number"),
    ({"torque_rate_limit": []}, "drive.torque_rate_limit: must be a number or a list"),
])
def test_drive_model_rejects(kw, head):
    with pytest.raises(DesignError) as exc:
        DriveModel(**kw)
    assert any(p.startswith(head) for p in exc.value.problems), exc.value.problems


def test_drive_checked_against_the_robot():
    # Joint count of per-joint lists, and "effort" without effort limits.
    text = case_text("yuan-book-1988") + '\n[drive]\ntorque_limit = [1.0, 2.0, 3.0]\nencoder_counts = [4096]\n'
    with pytest.raises(DesignError) as exc:
        loads_design(text, "x")
    assert any(p.startswith("drive.torque_limit: must be a number or 2 numbers") for p in exc.value.problems)
    assert any(p.startswith("drive.encoder_counts: must be a number or 2 numbers") for p in exc.value.problems)
    text = case_text("yuan-book-1988") + '\n[drive]\ntorque_limit = "effort"\n'
    with pytest.raises(DesignError, match="effort limits"):
        loads_design(text, "x")


# --------------------------------------------------------------------------
# Torque limits in the continuous runs and the metrics


def test_continuous_saturation_matches_an_independent_clipped_loop(paper):
    # Computed torque (nominal model) clipped at the limit, written here in
    # numpy and integrated by scipy DOP853, against the simulated loop.
    # Tolerance 1e-6 rad (both at rtol <= 1e-10).
    from dracon.design.trajectory import desired
    from dracon.simulate import Law, run_law

    lim = np.array([2500.0, 1200.0])
    dyn = paper.dynamics
    kp = np.array([-g.reference.a1 for g in paper.joints])
    kd = np.array([-g.reference.a2 for g in paper.joints])
    trajs = [j.trajectory for j in paper.design.joints]

    def f(t, z):
        q, dq = z[:2], z[2:]
        qd, dqd, ddqd = (a[0] for a in desired(trajs, np.array([t])))
        M = np.array(dyn.M(q))
        h = np.array(dyn.c(q, dq)).ravel() + np.array(dyn.g(q)).ravel()
        u = M @ (ddqd + kd * (dqd - dq) + kp * (qd - q)) + h
        tau = np.clip(u, -lim, lim)
        return np.concatenate([dq, np.linalg.solve(M, tau - h)])

    opts = SimOptions(t_end=2.0, output_step=0.01, rtol=1e-10, atol=1e-12)
    run = run_law(paper, Law("computed_torque"), opts, torque_limit=lim)
    x0 = np.concatenate([run.q[0], run.dq[0]])
    # Cut at the trapezoid's breakpoint (acceleration jump) as the simulation does.
    ys = []
    for a, b, grid in ((0.0, 1.25, run.t[run.t <= 1.25]), (1.25, 2.0, run.t[run.t >= 1.25])):
        sol = solve_ivp(f, (a, b), x0, method="DOP853", t_eval=grid, rtol=1e-11, atol=1e-12, max_step=0.01)
        x0 = sol.y[:, -1]
        ys.append(sol.y.T if a == 0.0 else sol.y.T[1:])
    y = np.vstack(ys)
    assert _max(y[:, :2] - run.q) < 1e-6
    assert np.all(np.abs(run.tau) <= lim) and run.saturated.any()
    assert np.array_equal(run.saturated, np.abs(run.tau_demand) > lim)


def test_limit_above_the_demand_changes_nothing_and_below_is_flagged(paper):
    # A limit the demand never reaches: the same numbers as without one
    # (tolerance 0: the clip is inactive), nothing saturated or flagged.
    base = api.simulate(paper, t_end=2.0, check=False, baselines=False)
    hi = case_text("yuan-book-1988") + "\n[drive]\ntorque_limit = 1e5\n"
    res = api.simulate(loads_design(hi, "hi"), t_end=2.0, check=False, baselines=False)
    for name, run in base.runs.items():
        assert np.array_equal(run.q, res.runs[name].q)
        for m in res.metrics[name]:
            assert m.time_saturated == 0.0 and not m.demand_exceeds_limit
            assert m.peak_abs_demand == m.peak_abs_torque
    assert "TORQUE LIMIT" not in res.summary()
    lo = case_text("yuan-book-1988") + "\n[drive]\ntorque_limit = [2500.0, 1e5]\n"
    res = api.simulate(loads_design(lo, "lo"), t_end=2.0, check=False, baselines=False)
    sh = res.metrics["adaptive_integral_sampled"][0]
    assert sh.peak_abs_torque == 2500.0 and sh.peak_abs_demand > 2500.0
    # Sampled: held samples x h. Tolerance: exact count.
    run = res.runs["adaptive_integral_sampled"]
    assert sh.time_saturated == pytest.approx(np.count_nonzero(run.saturated[:-1, 0]) * H, rel=1e-12)
    assert sh.time_saturated > 0.1 and sh.demand_exceeds_limit
    assert "TORQUE LIMIT: run adaptive_integral_sampled, joint shoulder" in res.summary()
    assert "run adaptive_integral_sampled reads and drives through: exact velocity" in res.summary()
    # JSON: every earlier key still there, in order, the new ones after.
    keys = list(res.to_dict()["runs"]["adaptive"]["joints"][0])
    assert keys[:16] == ["joint", "operating_box", "position_error_vs_model", "velocity_error_vs_model",
                         "position_error_vs_desired", "velocity_error_vs_desired", "peak_abs_torque",
                         "max_abs_s", "delta", "fraction_in_boundary_layer", "final_w",
                         "psi_full_reversals_per_s", "chattering", "velocity_sign_changes",
                         "velocity_error_sign_changes", "ultimate_bound"]
    assert keys[-5:] == ["peak_abs_demand", "torque_limit", "effort_limit", "time_saturated",
                         "demand_exceeds_limit"]


# --------------------------------------------------------------------------
# Coulomb friction in the simulated plant (regularized; the design keeps sign)

ONE_LINK = """
name = "coulomb-link"
gravity = false
beta = 1.0
[robot]
name = "coulomb-link"
kind = "planar"
viscous = [0.0]
coulomb = [{fc!r}]
links = [{{ name = "a", length = 1.0, mass = 2.0, com = 0.5, inertia = 0.1 }}]
[[joints]]
reference = {{ a1 = -4.0, a2 = -4.0, beta_m = 4.0 }}
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 2.0
delta = 0.05
alpha = 1.0
position = [-1.0, 2.0]
velocity = [-2.0, 2.0]
trajectory = {{ kind = "quintic", q0 = 0.0, qf = 0.5, duration = 2.0 }}
"""


def test_coulomb_friction_brakes_a_free_link_as_the_closed_form():
    # One link, no gravity, tau = 0, q'(0) = v0: J q'' = -F_c sign(q') gives
    # q = v0 t - F_c t^2 / (2 J) until t* = J v0 / F_c, then rest. J = m c^2
    # + I_c = 0.6. The regularized law differs only while |q'| < eps: by at
    # most 2 J eps^2 / F_c in q (the creep distance), tolerance that + 1e-7.
    from dracon.simulate import Law, run_law

    fc, eps, v0, J = 0.5, 1e-3, 1.0, 0.6
    dr = api.design(loads_design(ONE_LINK.format(fc=fc), "coulomb-link"))
    ts = J * v0 / fc
    run = run_law(dr, Law("zero"), SimOptions(t_end=2 * ts, dq_offset=v0, coulomb_eps=eps, output_step=0.01,
                                              rtol=1e-10, atol=1e-12))
    t = run.t
    tc = np.minimum(t, ts)
    want = v0 * tc - fc * tc**2 / (2 * J)
    assert _max(run.q[:, 0] - want) < 2 * J * eps**2 / fc + 1e-7
    assert abs(run.dq[-1, 0]) < eps  # at rest (inside the band)


def test_regularized_friction_is_exact_outside_the_band(paper):
    # |q'| >= eps: the simulated plant's fd equals the design's (sign) fd;
    # inside, |f| <= F_c. Tolerance 1e-12 relative.
    from dracon.design.dynamics import derive
    from dracon.simulate.plant import ParametricPlant, RegularizedPlant

    dr = api.design(loads_design(ONE_LINK.format(fc=0.5), "coulomb-link"))
    exact, reg = dr.dynamics, RegularizedPlant(dr.dynamics.chain, 1e-3)
    for dq in (-0.7, -1e-3, 2e-3, 1.5):
        a = float(reg.fd([0.2], [dq], [0.3]))
        b = float(exact.fd([0.2], [dq], [0.3]))
        assert abs(a - b) <= 1e-12 * abs(b)
    inside = float(reg.fd([0.2], [4e-4], [0.0]))  # -f / J with f = F_c * 0.4
    assert inside == pytest.approx(-0.5 * 0.4 / 0.6, rel=1e-12)
    # The Monte-Carlo plant regularizes the same way. Tolerance 1e-12 relative.
    par = ParametricPlant(dr.dynamics.chain, 1e-3)
    from dracon.simulate import perturbed_chain

    ref = RegularizedPlant(perturbed_chain(dr.dynamics.chain, 1.5, 1.2), 1e-3)
    for dq in (-0.3, 5e-4, 0.9):
        a = float(par.fd([0.4], [dq], [0.2], par.theta(1.5, 1.2, 1)))
        b = float(ref.fd([0.4], [dq], [0.2]))
        assert abs(a - b) <= 1e-12 * abs(b)
    assert derive(dr.dynamics.chain).has_friction  # the design's model keeps its friction


def test_simulate_with_coulomb_friction_runs_and_says_how():
    # cvodes on sign(q') gives up ("too much work") where a joint reverses;
    # the regularized plant runs, and the result states the regularization.
    dr = api.design(loads_design(ONE_LINK.format(fc=0.5), "coulomb-link"))
    res = api.simulate(dr, check=False, baselines=False, q_offset=0.05)
    reg = res.plant["coulomb_regularization"]
    assert reg["eps"] == 1e-3 and "max(|q'|, eps)" in reg["law"]
    assert "Coulomb friction in the simulated plant" in res.summary()
    assert res.to_dict()["plant"]["coulomb_regularization"]["eps"] == 1e-3


# --------------------------------------------------------------------------
# Delay and finite-difference velocity against the linear recursion they make

UNIT_MASS = """
name = "unit-mass"
robot = "pendulum"
gravity = false
beta = 1.0                      # M = m l^2 = 1: the plant is q'' = tau exactly
[[joints]]
reference = {{ a1 = {a1!r}, a2 = {a2!r}, beta_m = {bm!r} }}
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 2.0
delta = 1e9                     # |s| stays in the layer: psi = rho s / delta, linear
alpha = 3.0
position = [-1.0, 1.0]
velocity = [-3.0, 3.0]
trajectory = {{ kind = "trapezoid", q0 = 0.0, qf = 0.0, duration = 1.0, v_max = 0.2 }}
"""


def _linear_recursion(g, jd, h, q0, N):
    """q_k of q'' = tau under the law with FD velocity and one sample of delay (numpy, exact ZOH).

    z = [q, dq, q_prev, w, u_prev]; regulation to 0 (x_d = 0, r = 0), so
    e = -x_meas and s = -beta (P10 q + P11 v).
    """
    P10, P11 = float(g.P[1, 0]), float(g.P[1, 1])
    k1, k2, kp = float(g.K_x[0]), float(g.K_x[1]), jd.rho / jd.delta
    A = np.zeros((5, 5))
    # v = (q - q_prev) / h; s = -beta (P10 q + P11 v); u = k1 q + k2 v + kp s + w
    cq = np.array([1.0, 0, 0, 0, 0])
    cv = np.array([1.0, 0, -1.0, 0, 0]) / h
    cs = -g.beta * (P10 * cq + P11 * cv)
    cu = k1 * cq + k2 * cv + kp * cs + np.array([0, 0, 0, 1.0, 0])
    tau = np.array([0, 0, 0, 0, 1.0])  # the delayed command
    A[0] = cq + h * np.array([0, 1.0, 0, 0, 0]) + h * h / 2 * tau
    A[1] = np.array([0, 1.0, 0, 0, 0]) + h * tau
    A[2] = cq
    A[3] = np.array([0, 0, 0, 1.0, 0]) + h * jd.alpha * cs
    A[4] = cu
    # The drive starts as if it had run at x(0): q_prev = q(0) (q'(0) = 0), u_prev = u at the first reading.
    z = np.array([q0, 0.0, q0, 0.0, 0.0])
    z[4] = cu @ z
    qs = [z[0]]
    for _ in range(N):
        z = A @ z
        qs.append(z[0])
    return np.array(qs), float(np.max(np.abs(np.linalg.eigvals(A))))


@pytest.mark.parametrize("w", [60.0, 700.0])
def test_delay_and_difference_match_the_linear_recursion(w):
    # The sampled run (cvodes, rtol 1e-11) against the numpy recursion of the
    # same loop; tolerance 1e-8 relative to max |q|. The recursion's spectral
    # radius says which design the delay destabilizes (w = 700 rad/s at 1 kHz)
    # and the run grows or decays accordingly.
    h, q0 = 1e-3, 0.1
    dr = api.design(loads_design(UNIT_MASS.format(a1=-w * w, a2=-2 * w, bm=w * w), "unit-mass"))
    opts = SimOptions(t_end=0.15, q_offset=q0, rtol=1e-11, atol=1e-13, baselines=False, check=False)
    run = run_sampled(dr, h, opts, drive=DriveModel(velocity="difference", delay=1))
    want, radius = _linear_recursion(dr.joints[0], dr.design.joints[0], h, q0, len(run.t) - 1)
    scale = float(np.max(np.abs(want)))
    assert _max(run.q[:, 0] - want) < 1e-8 * scale
    if w < 100:
        assert radius < 1 and abs(run.q[-1, 0]) < 0.1 * q0
    else:
        assert radius > 1 and abs(run.q[-1, 0]) > 10 * q0
