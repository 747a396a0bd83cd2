"""Tests of the closed-loop simulation (simulate/, reports/figures.py).

They test that the simulation is right (closed forms, invariants,
independent integrators, limits), never that the paper's claims hold. Each
test states its tolerance.
"""

from __future__ import annotations

import dataclasses
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dracon import api
from dracon.design.cases import case_text
from dracon.design.config import loads_design
from dracon.design.dynamics import derive
from dracon.design.synthesis import compute_design
from dracon.design.trajectory import Quintic, Trapezoid
from dracon.errors import DesignError
from dracon.design.trajectory import desired, trajectory_pieces
from dracon.reports.figures import FigureError, save_figure, simulation_figures, write_figures
from dracon.simulate import (
    Law,
    SimOptions,
    perturbed_chain,
    run_law,
    run_sampled,
    simulate,
    ultimate_bound,
)

PENDULUM = """
name = "pendulum-test"
robot = "pendulum"
gravity = false
beta = 1.0                      # = 1 / M with M = m l^2 = 1: E = 0, D = 0

[[joints]]
reference = { a1 = -4.0, a2 = -4.0, beta_m = 4.0 }
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 2.0
delta = 0.02                    # small enough for |s| to leave the layer
alpha = 3.0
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


@pytest.fixture(scope="module")
def paper_sim(paper):
    return simulate(paper, SimOptions(period=0.002))


def _max(a):
    return float(np.max(np.abs(a)))


# --------------------------------------------------------------------------
# Trajectory pieces and plant perturbation


@pytest.mark.parametrize("traj", [
    Trapezoid(0.0, 1.5, 5.0, 0.4),
    Trapezoid(1.0, -0.5, 2.0, 1.5),  # triangular (v_max = 2 |d| / T), descending
    Trapezoid(0.3, 0.3, 1.0, 0.2),  # no motion
    Quintic(-0.2, 0.9, 3.0),
])
def test_trajectory_pieces_match_evaluate(traj):
    # Tolerance 1e-12: the pieces are the same polynomials, re-centred.
    pieces = trajectory_pieces(traj)
    t = np.linspace(0.0, traj.duration + 1.0, 2001)
    q, dq, ddq = traj.evaluate(t)
    for a, b, c in pieces:
        m = (t >= a) & (t < b) if math.isfinite(b) else t >= a
        tau = t[m] - a
        qp = sum(c[k] * tau**k for k in range(6))
        dqp = sum(k * c[k] * tau ** (k - 1) for k in range(1, 6))
        assert np.allclose(qp, q[m], atol=1e-12, rtol=0)
        assert np.allclose(dqp, dq[m], atol=1e-12, rtol=0)
        # ddq: compare away from the jumps (evaluate() picks a side there).
        ddqp = sum(k * (k - 1) * c[k] * tau ** (k - 2) for k in range(2, 6))
        inner = (tau > 1e-9) & (t[m] < b - 1e-9)
        assert np.allclose(ddqp[inner], ddq[m][inner], atol=1e-12, rtol=0)


def test_desired_matches_evaluate(paper):
    # desired() (right-continuous pieces) equals Trapezoid.evaluate for q and
    # dq everywhere, and for ddq off the breakpoints. Tolerance 1e-12.
    t = np.linspace(0.0, 6.0, 6001)
    qd, dqd, ddqd = desired([j.trajectory for j in paper.design.joints], t)
    for i, jd in enumerate(paper.design.joints):
        q, dq, ddq = jd.trajectory.evaluate(t)
        assert _max(qd[:, i] - q) < 1e-12 and _max(dqd[:, i] - dq) < 1e-12
        off = np.min(np.abs(t[:, None] - np.array([1.25, 3.75, 5.0])), axis=1) > 1e-9
        assert _max((ddqd[:, i] - ddq)[off]) < 1e-12


def test_perturbed_plant_closed_form(paper):
    # Planar arm, point payload m at the tip (l1 = l2 = 3 m): M gains
    # m [[l1^2 + l2^2 + 2 l1 l2 c2, l2^2 + l1 l2 c2], [., l2^2]]. Tolerance 1e-9.
    chain = paper.dynamics.chain
    m, q = 7.0, np.array([0.3, 0.7])
    dM = np.array(derive(perturbed_chain(chain, payload=m)).M(q)) - np.array(paper.dynamics.M(q))
    c2 = math.cos(q[1])
    want = m * np.array([[18 + 18 * c2, 9 + 9 * c2], [9 + 9 * c2, 9]])
    assert np.allclose(dM, want, atol=1e-9, rtol=0)
    # Scaling every body by s scales M and g by s. Tolerance 1e-12 relative.
    pert = derive(perturbed_chain(chain, mass_scale=1.3))
    assert np.allclose(np.array(pert.M(q)), 1.3 * np.array(paper.dynamics.M(q)), rtol=1e-12)
    assert np.allclose(np.array(pert.g(q)), 1.3 * np.array(paper.dynamics.g(q)), rtol=1e-12)


# --------------------------------------------------------------------------
# Closed forms and invariants


@pytest.mark.parametrize("integral", [False, True])
def test_constant_inertia_tracks_reference_exactly(pendulum, integral):
    # beta = 1/M makes E = 0 and D = 0: with x(0) = x_m(0) the error system
    # e' = A_m e - b (psi + w) starts at rest and stays there. Tolerance 1e-8
    # at rtol 1e-10, atol 1e-12.
    run = run_law(pendulum, Law("decentralized", True, integral),
                  SimOptions(t_end=3.0, rtol=1e-10, atol=1e-12))
    assert _max(run.qm - run.q) < 1e-8
    assert _max(run.dqm - run.dq) < 1e-8
    assert _max(run.qd - run.q) < 1e-8  # and x_m = x_d


def test_constant_inertia_error_system_matches_independent_solution(pendulum):
    # Off-trajectory start: the plant error must follow the 3-state error
    # system e' = A_m e - b (psi(s) + w), w' = alpha s (E = D = 0), solved here
    # independently by scipy DOP853, with |s| leaving the boundary layer.
    # Tolerance 1e-7 (both at rtol <= 1e-10).
    g, jd = pendulum.joints[0], pendulum.design.joints[0]
    run = run_law(pendulum, Law("decentralized", True, True),
                  SimOptions(t_end=3.0, q_offset=0.4, dq_offset=0.5, rtol=1e-10, atol=1e-12))
    A, b, P = g.reference.A, g.b, g.P

    def f(t, z):
        e, w = z[:2], z[2]
        s = b @ P @ e
        psi = jd.rho * s / max(abs(s), jd.delta)
        return np.concatenate([A @ e - b * (psi + w), [jd.alpha * s]])

    sol = solve_ivp(f, (0.0, 3.0), [-0.4, -0.5, 0.0], method="DOP853", t_eval=run.t,
                    rtol=1e-12, atol=1e-13)
    assert _max(sol.y[0] - (run.qm - run.q)[:, 0]) < 1e-7
    assert _max(sol.y[1] - (run.dqm - run.dq)[:, 0]) < 1e-7
    assert _max(sol.y[2] - run.w[:, 0]) < 1e-7
    inside = np.abs(run.s[:, 0]) <= jd.delta
    assert 0.0 < inside.mean() < 1.0


def test_unforced_arm_conserves_energy(paper):
    # tau = 0, no friction, gravity on: T + V is constant. Tolerance: drift
    # <= 1e-8 of the energy exchanged (max T) at rtol 1e-11, atol 1e-12.
    run = run_law(paper, Law("zero"), SimOptions(t_end=3.0, q_offset=(0.3, -0.5),
                                                 dq_offset=(0.5, -0.2), rtol=1e-11, atol=1e-12))
    T, V = paper.dynamics.energy.map(len(run.t))(run.q.T, run.dq.T)
    H = np.array(T).ravel() + np.array(V).ravel()
    scale = float(np.max(np.array(T)))
    assert scale > 100.0  # the arm really swings
    assert _max(H - H[0]) <= 1e-8 * scale


# --------------------------------------------------------------------------
# Independent integrators and limits


def _delta_variant(delta):
    text = case_text("yuan-book-1988").replace("delta = 5.0", f"delta = {delta!r}")
    return compute_design(loads_design(text, "variant"))


@pytest.mark.parametrize("delta", [None, 0.001])
def test_cvodes_agrees_with_scipy_dop853(paper, delta):
    # The paper's case with the boundary layer (delta = 5: |s| stays inside)
    # and a variant with delta = 0.001 so that |s| crosses the kink of psi.
    # Tolerance 1e-8 on q, dq and w, both at rtol 1e-11, atol 1e-13.
    dr = paper if delta is None else _delta_variant(delta)
    law = Law("decentralized", True, True)
    opts = SimOptions(t_end=5.0, output_step=0.01)
    a = run_law(dr, law, opts, rtol=1e-11, atol=1e-13)
    b = run_law(dr, law, opts, method="DOP853", rtol=1e-11, atol=1e-13)
    assert np.array_equal(a.t, b.t)
    assert _max(a.state - b.state) < 1e-8
    inside = np.abs(a.s[:, 0]) <= dr.design.joints[0].delta
    if delta is not None:
        assert 0.0 < inside.mean() < 1.0  # the kink is crossed
    else:
        assert inside.all()


def test_sampled_converges_linearly_to_continuous(paper):
    # ZOH control and Euler w-update are first order in h: halving h should
    # roughly halve the deviation from the continuous run. Tolerance: each
    # ratio in [1.6, 2.5], deviation at h = 2 ms < 1e-2 rad.
    opts = SimOptions(t_end=5.0, output_step=0.001, rtol=1e-10, atol=1e-12)
    cont = run_law(paper, Law("decentralized", True, True), opts)
    errs = []
    for h in (0.008, 0.004, 0.002):
        s = run_sampled(paper, h, opts)
        qc = np.column_stack([np.interp(s.t, cont.t, cont.q[:, i]) for i in range(2)])
        errs.append(_max(s.q - qc))
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    assert 1.6 <= r1 <= 2.5 and 1.6 <= r2 <= 2.5, errs
    assert errs[-1] < 1e-2


def test_psi_and_w_off_equal_pd_baseline(paper):
    # The PD baseline is written in error form (kp e + kd e' + ff); (3-5)
    # with psi and w off is K_x x + K_b r: the same law. Tolerance 1e-9 on
    # q, dq (rtol 1e-10) and 1e-9 relative on tau.
    opts = SimOptions(t_end=5.0, rtol=1e-10, atol=1e-12)
    a = run_law(paper, Law("decentralized", psi=False, integral=False), opts)
    b = run_law(paper, Law("pd"), opts)
    assert _max(a.q - b.q) < 1e-9 and _max(a.dq - b.dq) < 1e-9
    assert _max(a.tau - b.tau) < 1e-9 * _max(b.tau)
    assert _max(a.w) < 1e-20  # w' = 0 when off (cvodes' linear algebra leaves round-off)


def test_computed_torque_on_nominal_plant_tracks(paper_sim):
    # Exact model, x(0) = x_d(0): the error stays at integrator level. Tolerance 1e-6 rad.
    ct = paper_sim.runs["computed_torque"]
    assert _max(ct.qd - ct.q) < 1e-6


# --------------------------------------------------------------------------
# Options


@pytest.mark.parametrize("kw, field", [
    ({"period": -1.0}, "simulate.period"),
    ({"period": float("nan")}, "simulate.period"),
    ({"t_end": 0.0}, "simulate.t_end"),
    ({"t_end": -2.0}, "simulate.t_end"),
    ({"t_end": float("inf")}, "simulate.t_end"),
    ({"output_step": 0.0}, "simulate.output_step"),
    ({"payload": -1.0}, "simulate.payload"),
    ({"mass_scale": 0.0}, "simulate.mass_scale"),
    ({"mass_scale": (1.0, float("nan"))}, "simulate.mass_scale[1]"),
    ({"q_offset": "1"}, "simulate.q_offset"),
    ({"rtol": True}, "simulate.rtol"),
    ({"t_end": 1.0, "period": 2.0}, "simulate.period"),
    ({"t_end": 10.0, "output_step": 1e-6}, "simulate.output_step"),
    ({"check": 1}, "simulate.check"),
])
def test_bad_options_raise_naming_the_field(kw, field):
    with pytest.raises(DesignError) as exc:
        SimOptions(**kw)
    assert any(p.startswith(field + ":") for p in exc.value.problems), exc.value.problems


def test_bad_options_all_reported_and_joint_count_checked(paper):
    with pytest.raises(DesignError) as exc:
        SimOptions(period=-1.0, t_end=-1.0)
    assert {p.split(":")[0] for p in exc.value.problems} == {"simulate.period", "simulate.t_end"}
    with pytest.raises(DesignError, match=r"simulate\.q_offset: must be a number or 2 numbers"):
        simulate(paper, SimOptions(q_offset=(0.1, 0.2, 0.3)))


def test_default_t_end_and_settle(paper):
    assert SimOptions().resolved(paper.design).t_end == 5.0
    assert SimOptions(settle=2.0).resolved(paper.design).t_end == 7.0


# --------------------------------------------------------------------------
# Result, metrics, figures


def test_result_json_and_metrics(paper, paper_sim):
    d = json.loads(json.dumps(paper_sim.to_dict(), allow_nan=False))
    assert set(d["runs"]) == {"adaptive", "adaptive_integral", "adaptive_integral_sampled", "pd",
                              "computed_torque"}
    m = d["runs"]["adaptive"]["joints"][0]
    for key in ("position_error_vs_model", "velocity_error_vs_desired", "peak_abs_torque",
                "fraction_in_boundary_layer", "ultimate_bound", "operating_box"):
        assert key in m
    # The tighter-tolerance run agrees to 1e-6 (rtol 1e-8 against 1e-12).
    assert d["checks"]["tolerance"]["max_abs_diff"] < 1e-6
    # x_m is integrated alongside and equals x_d. Tolerance 1e-6.
    assert d["checks"]["reference_model_max_abs_diff"] < 1e-6
    # The bound of docs/method.md s.6, by hand for P = [[3, 1], [1, 1]], Q = 2 I:
    # rho delta lambda_max(P) / (2 lambda_min(Q) lambda_min(P)). Tolerance 1e-12.
    lmax, lmin = 2 + math.sqrt(2), 2 - math.sqrt(2)
    want = math.sqrt(1000 * 5 * lmax / (2 * 2 * lmin))
    assert ultimate_bound(paper.joints[0], 1000.0, 5.0) == pytest.approx(want, rel=1e-12)


JOINT_KEYS = ["joint", "operating_box", "position_error_vs_model", "velocity_error_vs_model",
              "position_error_vs_desired", "velocity_error_vs_desired", "peak_abs_torque", "max_abs_s",
              "delta", "fraction_in_boundary_layer", "final_w", "psi_full_reversals_per_s", "chattering",
              "velocity_sign_changes", "velocity_error_sign_changes", "ultimate_bound",
              # added with the torque limits (issue 11), after every earlier key
              "peak_abs_demand", "torque_limit", "effort_limit", "time_saturated", "demand_exceeds_limit"]


def _numpy_scalars(o, path="result"):
    """Paths of numpy scalars anywhere inside o (dataclass fields, dicts, lists)."""
    if isinstance(o, np.generic):
        return [path]
    if isinstance(o, dict):
        return [p for k, v in o.items() for p in _numpy_scalars(v, f"{path}[{k!r}]")]
    if isinstance(o, (list, tuple)):
        return [p for i, v in enumerate(o) for p in _numpy_scalars(v, f"{path}[{i}]")]
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return [p for f in dataclasses.fields(o) for p in _numpy_scalars(getattr(o, f.name), f"{path}.{f.name}")]
    return []


def test_result_printing_keys_and_plain_values(paper_sim):
    # One-line reprs (arrays never print); the metrics' JSON keys are
    # exactly those of dracon simulate --json before the dataclasses; no
    # numpy scalar in any metric, check, plant field or run info.
    assert "\n" not in repr(paper_sim) and len(repr(paper_sim)) < 120
    run = paper_sim.runs["adaptive"]
    assert repr(run) == "<Run adaptive: 2 joints, 5001 samples, 0 .. 5 s>"
    assert str(paper_sim) == paper_sim.summary()
    d = paper_sim.to_dict()
    assert list(d) == ["case", "source", "options", "plant", "runs", "checks"]
    m = d["runs"]["adaptive"]["joints"][0]
    assert list(m) == JOINT_KEYS
    assert list(m["operating_box"]) == ["position", "velocity", "max_position_excursion",
                                        "max_velocity_excursion", "fraction_outside"]
    assert list(m["position_error_vs_model"]) == ["max_abs", "rms", "final"]
    assert list(m["ultimate_bound"]) == ["bound_norm_e", "max_norm_e", "holds_from", "holds", "note"]
    found = _numpy_scalars([paper_sim.metrics, paper_sim.checks, paper_sim.plant,
                            [r.info for r in paper_sim.runs.values()]])
    assert found == []


def test_non_finite_numbers_use_the_one_encoding(paper):
    # A non-finite number is the string "inf" in the JSON (dracon.results'
    # one encoder), not null as before. Here: a final_w of inf put into a
    # copy of real metrics; the dataclass itself keeps the float.
    sim = simulate(paper, SimOptions(t_end=0.5, period=None, baselines=False, check=False))
    m = sim.metrics["adaptive"][0]
    bad = dataclasses.replace(m, final_w=math.inf)
    assert bad.to_dict()["final_w"] == math.inf
    res = dataclasses.replace(sim, metrics={**sim.metrics, "adaptive": (bad, *sim.metrics["adaptive"][1:])})
    assert res.to_dict()["runs"]["adaptive"]["joints"][0]["final_w"] == "inf"
    json.dumps(res.to_dict(), allow_nan=False)


def test_write_figures(paper_sim, tmp_path):
    paths = write_figures(paper_sim, tmp_path / "figs")
    names = {p.name for p in paths}
    for stem in ("positions", "velocities", "position_error_1_shoulder", "position_error_2_elbow",
                 "velocity_error_1_shoulder", "velocity_error_2_elbow", "torques", "baselines"):
        assert f"{stem}.svg" in names and f"{stem}.png" in names
    for p in paths:
        assert p.parent == (tmp_path / "figs").resolve() and p.stat().st_size > 1000
        if p.suffix == ".svg":
            ET.parse(p)
    text = (tmp_path / "figs" / "positions.svg").read_text()
    assert "yuan-book-1988" in text
    # Reproducible: drawn again, a figure gives identical bytes. Every figure is written by the
    # same save_figure (fixed metadata, SVG hash salt); two are redrawn (each figure's drawing
    # costs ~0.25 s): the first, and the one with every run's lines.
    again = tmp_path / "again"
    again.mkdir()
    redrawn = []
    for stem, fig in simulation_figures(paper_sim):
        if stem in ("positions", "baselines"):
            save_figure(fig, again.resolve(), stem, redrawn)
    assert len(redrawn) == 4
    for p in redrawn:
        assert p.read_bytes() == (tmp_path / "figs" / p.name).read_bytes(), p.name


def test_figures_refuse_symlink_escape(paper_sim, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    outside = tmp_path / "elsewhere.svg"
    (out / "positions.svg").symlink_to(outside)
    with pytest.raises(FigureError):
        write_figures(paper_sim, out)
    assert not outside.exists()


def test_design_file_simulate_table(tmp_path):
    # The [simulate] table of a design file sets the options (here t_end,
    # payload, no sampled run); a bad value is a DesignError naming the field.
    from dracon.design.cases import case_text
    from dracon.errors import DesignError

    text = case_text("yuan-book-1988") + "\n[simulate]\nt_end = 1.5\npayload = 5.0\nbaselines = false\n"
    p = tmp_path / "d.toml"
    p.write_text(text)
    res = api.simulate(file=str(p), period=None)
    d = res.to_dict()
    assert d["options"]["t_end"] == 1.5 and d["options"]["payload"] == 5.0
    p.write_text(case_text("yuan-book-1988") + "\n[simulate]\nt_end = -1.0\n")
    with pytest.raises(DesignError) as ei:
        api.simulate(file=str(p))
    assert any(x.startswith("simulate.t_end") for x in ei.value.problems)
    p.write_text(case_text("yuan-book-1988") + "\n[simulate]\nt_ned = 1.0\n")
    with pytest.raises(DesignError) as ei:
        api.simulate(file=str(p))
    assert any(x.startswith("simulate.t_ned: unknown key") for x in ei.value.problems)


def test_chattering_flagged_for_a_thin_layer_not_for_a_wide_one():
    # RELIABILITY item 20: a boundary layer far thinner than the motion makes
    # psi switch between +-rho (the sampled run at 1 ms shows it), a wide one
    # does not. Pendulum with gravity on and a wrong beta, so eta != 0.
    from dracon.design.config import loads_design
    from dracon.design.synthesis import compute_design
    from dracon.simulate import SimOptions, simulate

    base = """
name = "pend-chatter"
robot = "pendulum"
gravity = true
beta = 0.5
[[joints]]
reference = {{ a1 = -4.0, a2 = -4.0, beta_m = 4.0 }}
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 30.0
delta = {delta}
alpha = 1.0
position = [-1.0, 1.0]
velocity = [-2.0, 2.0]
trajectory = {{ kind = "quintic", q0 = 0.0, qf = 0.5, duration = 2.0 }}
"""
    flags = {}
    for delta in (1e-6, 10.0):
        res = compute_design(loads_design(base.format(delta=delta)))
        sim = simulate(res, SimOptions(t_end=2.0, period=1e-3, baselines=False, check=False))
        m = sim.to_dict()
        runs = {r["name"]: r for r in m["runs"]} if isinstance(m["runs"], list) else m["runs"]
        sampled = runs["adaptive_integral_sampled"]
        joints = sampled["joints"] if isinstance(sampled, dict) and "joints" in sampled else sampled
        flags[delta] = joints[0]["chattering"]
    assert flags[1e-6] is True and flags[10.0] is False


def test_response_claims_are_checked():
    # A stated "positions converge" is held against the final error: for a
    # constant-inertia pendulum with beta = 1/M and no gravity the plant tracks
    # exactly (E = D = 0), so the claim holds; a claim that the integral
    # signal is faster is judged on RMS errors and reported either way.
    from dracon.design.config import loads_design
    from dracon.design.synthesis import compute_design
    from dracon.simulate import SimOptions, simulate

    text = """
name = "pend-claims"
robot = "pendulum"
gravity = false
beta = 1.0
[[joints]]
reference = { a1 = -4.0, a2 = -4.0, beta_m = 4.0 }
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 1.0
delta = 0.1
alpha = 1.0
position = [-1.0, 1.0]
velocity = [-2.0, 2.0]
trajectory = { kind = "quintic", q0 = 0.0, qf = 0.5, duration = 2.0 }
[claims]
positions_converge = true
integral_faster = true
"""
    sim = simulate(compute_design(loads_design(text)), SimOptions(t_end=2.5, period=None, baselines=False))
    claims = {c.claim: c for c in sim.checks.claims}
    assert claims["positions_converge"].measured is True and claims["positions_converge"].holds
    assert "integral_faster" in claims and isinstance(claims["integral_faster"].holds, bool)
