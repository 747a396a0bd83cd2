"""dracon tune: candidates, the TOML writer, the search end to end, the tuned case, bad input."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np

import pytest

from dracon import api
from dracon.design.dynamics import derive
from dracon.design.synthesis import compute_design
from dracon.errors import DesignError
from dracon.results import to_json
from dracon.simulate import Law, SimOptions, joint_metrics, run_law, run_sampled
from dracon.simulate.claims import FASTER_FRACTION
from dracon.simulate.plant import perturbed_chain
from dracon.tune import Evaluator, Knobs, TuneSpec, candidate_result, write_design, write_proposal, write_tuned
from dracon.tune.candidate import integral_alpha, knobs_of_gains, layer_delta, loop_gains, q_of, reference_of
from dracon.tune.evaluate import corners
from dracon.tune.result import pareto
from dracon.verify.rho import boundary_layer

PAPER = "yuan-book-1988"
BETA = np.array([0.003938, 0.01958])  # the design helper's beta for the paper's arm (yuan-book-1988-robust)


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


# ---------------------------------------------------------------------------
# Candidates: each knob against its closed form.


@pytest.mark.parametrize("w, zeta", [(1.0, 1.0), (34.4, 1.4), (120.0, 0.7)])
def test_reference_poles_and_surface_slope(w, zeta):
    ref = reference_of(w, zeta)
    # Poles of s^2 + 2 zeta w s + w^2, closed form (tolerance 1e-9 relative).
    disc = np.sqrt(complex(zeta * zeta - 1.0))
    want = np.sort_complex(np.array([-zeta * w + w * disc, -zeta * w - w * disc]))
    assert np.allclose(np.sort_complex(ref.poles), want, rtol=1e-9)
    from dracon.design.gains import joint_gains

    g = joint_gains(0.01, ref, q_of(w))
    # Lyapunov residual of (3-4) (1e-10 of ||Q||), and with Q = diag(w^2, 1) the slope of
    # s along e is zeta w: p12 / p22 = zeta w (tolerance 1e-9 relative).
    A = ref.A
    assert np.linalg.norm(A.T @ g.P + g.P @ A + g.Q) <= 1e-10 * np.linalg.norm(g.Q)
    assert g.P[0, 1] / g.P[1, 1] == pytest.approx(zeta * w, rel=1e-9)


def test_layer_and_integral_gains():
    from dracon.design.gains import joint_gains

    w, zeta, beta, rho = 50.0, 1.2, 0.004, 3.0e7
    g = joint_gains(beta, reference_of(w, zeta), q_of(w))
    delta = layer_delta(g, rho, 0.3, w, zeta)
    # Inside the layer psi = gain @ e (verify.rho.boundary_layer, a second path):
    # its velocity gain is 0.3 x the reference model's 2 zeta w / beta (1e-12 relative).
    assert boundary_layer(g, rho, delta).gain[1] == pytest.approx(0.3 * 2 * zeta * w / beta, rel=1e-12)
    alpha = integral_alpha(g, 0.1, w)
    # w_i = alpha * integral of s = alpha beta (p12 int e + p22 e): integral gain alpha beta p12.
    assert alpha * beta * g.P[0, 1] == pytest.approx(0.1 * w**3 / beta, rel=1e-12)


def test_loop_gains_are_the_laws_own_slopes(paper):
    from dracon.design.law import joint_laws

    k = Knobs((39.9, 86.4), (1.97, 0.281), (0.0204, 2.33), (0.0182, 0.035))
    c = candidate_result(paper, BETA, k, np.array([7.5e7, 3.4e7]))
    got = loop_gains(k, BETA)
    for law, (cv, kv, ki) in zip(joint_laws(c), got):
        # The law Function itself (a second path): inside the boundary layer u and w_dot are
        # linear in (q, dq), so central differences of 1e-9 rad are exact up to rounding
        # (tolerance 1e-6 relative). u = ... - c dq - (k - alpha beta p22) q, w_dot = -alpha s.
        h, args = 1e-9, dict(q=0.0, dq=0.0, qm=0.0, dqm=0.0, r=0.0, w=0.0)
        d = {}
        for x in ("q", "dq"):
            up, dn = law(**{**args, x: h}), law(**{**args, x: -h})
            d[x] = tuple(float(up[o] - dn[o]) / (2 * h) for o in ("u", "w_dot"))
        assert cv == pytest.approx(-d["dq"][0], rel=1e-6)
        assert kv == pytest.approx(-d["q"][0] - d["dq"][1], rel=1e-6)
        assert ki == pytest.approx(-d["q"][1], rel=1e-6)
    # knobs_of_gains inverts it at the same layer gains (1e-9 relative); a position gain below
    # what psi alone gives at that split has no reference model.
    back = knobs_of_gains(got, k.layer, BETA)
    for a, b in zip(back.to_dict().values(), k.to_dict().values()):
        assert a == pytest.approx(b, rel=1e-9)
    assert knobs_of_gains([(4e4, 1.0, 1.0), got[1]], (5.0, 1.0), BETA) is None


def test_candidate_reuses_the_model_and_equals_a_fresh_design(paper):
    k = Knobs((40.0, 60.0), (1.4, 1.0), (0.3, 0.5), (0.03, 0.1))
    c = candidate_result(paper, BETA, k, np.array([2e7, 1e7]))
    assert c.dynamics is paper.dynamics  # one derivation serves every candidate
    fresh = compute_design(c.design)  # the design step from scratch on the same Design
    for a, b in zip(c.joints, fresh.joints):
        # Same gains by both paths (exactly: the same arithmetic).
        assert np.array_equal(a.K_x, b.K_x) and a.K_b == b.K_b and np.array_equal(a.P, b.P)


def test_file_limits_agree_with_the_design_file_validator(paper):
    # A candidate whose design a file cannot hold is left out of the search (the paper's arm at
    # w = 400 rad/s and integral gain 1 has alpha = integral w^3 / (beta^2 p12) = 8.3e12 at the
    # shoulder). file_limits names the same field the file validator refuses in the written text
    # (write_design validates it so before writing), and finds nothing where the text loads.
    from dracon.design.config import loads_design
    from dracon.tune.evaluate import file_limits
    from dracon.tune.writer import design_toml

    for w, integral, bad in ((40.0, 0.1, False), (400.0, 0.1, False), (400.0, 1.0, True)):
        knobs = Knobs((w, w), (1.0, 1.0), (0.3, 0.3), (integral, integral))
        c = candidate_result(paper, BETA, knobs, np.array([2e7, 1e7]))
        over = file_limits(c)
        alpha = [integral_alpha(g, integral, w) for g in c.joints]
        assert bool(over) == bad == (max(alpha) > 1e12)
        if not bad:
            loads_design(design_toml(c))
            continue
        assert over[0].startswith("joints[0].alpha = ")
        with pytest.raises(DesignError) as info:
            loads_design(design_toml(c))  # what write_design checks before writing
        assert any(p.startswith("joints[0].alpha: magnitude must be <= 1e12") for p in info.value.problems)


def test_coarse_grid_reaches_down_at_short_periods():
    from dracon.tune.search import W_FLOOR, W_GRID, w_grid

    # At 1 kHz the grid is w h = W_GRID exactly (1e-12 relative): 10 to 300 rad/s.
    assert np.allclose(np.array(w_grid(1e-3)) * 1e-3, W_GRID, rtol=1e-12)
    g = np.array(w_grid(2.5e-4))
    # At 4 kHz: from W_FLOOR (not 0.01 / h = 40 rad/s) up to 0.3 / h = 1200 rad/s, geometric (1e-9).
    assert g[0] == pytest.approx(W_FLOOR, rel=1e-12) and g[-1] == pytest.approx(1200.0, rel=1e-12)
    ratios = g[1:] / g[:-1]
    assert np.allclose(ratios, ratios[0], rtol=1e-9) and ratios[0] <= (W_GRID[1] / W_GRID[0]) * (1 + 1e-9)


def test_nominal_torque_baseline_is_one_limit_at_every_payload(paper):
    from dracon.tune.evaluate import Evaluator

    spec = TuneSpec(0.01, 1e-3, None, (0.0, 10.0), (1.0, 1.0), 2.0, "nominal")
    ev = Evaluator(paper, spec)
    # The computed-torque run on the nominal plant, by run_law directly (a second path).
    ct = run_law(paper, Law("computed_torque"), SimOptions(baselines=False, check=False))
    want = 2.0 * np.max(np.abs(ct.tau), axis=0)
    # The paper's shoulder baseline peaks at 3.8 kN m (the figure, 1 %).
    assert want[0] / 2.0 == pytest.approx(3811.0, rel=0.01)
    for c in ev.corners:  # the same limit at 0 and 10 kg (1e-9 relative)
        assert np.allclose(ev.limit(c), want, rtol=1e-9)
    per = Evaluator(paper, replace(spec, torque_baseline="corner"))
    heavy = per.corners[-1]
    assert heavy == (10.0, 1.0) and ev.screen == len(ev.corners) - 1  # the heaviest corner screens
    # Per corner, 10 kg's own baseline is larger than the nominal one (payload adds gravity).
    assert all(a > b for a, b in zip(per.limit(heavy), want))


def test_pareto_and_corners():
    pts = [(1.0, 5.0), (2.0, 4.0), (1.5, 6.0), (3.0, 1.0), (2.5, 4.0)]
    # Non-dominated by hand: (1,5), (2,4), (3,1).
    assert pareto(pts) == [0, 1, 3]
    spec = TuneSpec(0.01, 1e-3, None, (0.0, 10.0), (0.9, 1.1))
    # Nominal first (lightest payload, mass x 1), then the range's four corners.
    assert corners(spec) == ((0.0, 1.0), (0.0, 0.9), (0.0, 1.1), (10.0, 0.9), (10.0, 1.1))
    assert corners(TuneSpec(0.01, 1e-3, None, (0.0, 0.0), (1.0, 1.0))) == ((0.0, 1.0),)


# ---------------------------------------------------------------------------
# The writer: every command accepts what it writes, with the numbers and the comments.


def test_written_design_reproduces_the_numbers_and_keeps_comments(paper, tmp_path):
    k = Knobs((34.4, 48.1), (1.4, 1.4), (0.3, 0.3), (0.03, 0.03))
    c = candidate_result(paper, BETA, k, np.array([2.749e7, 1.25e7]))
    c = replace(c, design=replace(c.design, drive=replace(c.design.drive, encoder_counts=2**17, delay=1,
                                                          velocity="difference")))
    out = write_design(c, tmp_path / "x.toml", name="x-tuned", joint_notes=["tuned: a", "tuned: b"])
    back = api.design(out)
    # Bit for bit: the shortest round-trip decimal of every double.
    assert np.array_equal(back.beta, c.beta)
    for a, b in zip(back.design.joints, c.design.joints):
        assert (a.rho, a.delta, a.alpha, a.reference) == (b.rho, b.delta, b.alpha, b.reference)
        assert np.array_equal(a.Q, b.Q)
    assert back.design.drive == c.design.drive
    text = out.read_text()
    # The paper's own comment lines survive; its gain claims are dropped (they are not these gains).
    assert "entered exactly as the paper states it" in text and "K_x =" not in text
    # Rewriting the file in place keeps a comment a user added, and replaces the writer's notes.
    out.write_text(text.replace('name = "x-tuned"', 'name = "x-tuned"  # my own note'))
    write_design(c, out, joint_notes=["tuned: c", "tuned: d"])
    text2 = out.read_text()
    assert "# my own note" in text2 and "# tuned: c" in text2 and "# tuned: a" not in text2


def test_writer_refuses_without_writing(paper, tmp_path):
    c = candidate_result(paper, BETA, Knobs((40.0, 40.0), (1.0, 1.0), (0.3, 0.3), (0.1, 0.1)),
                         np.array([2e7, 1e7]))
    with pytest.raises(DesignError, match="write: folder"):
        write_design(c, tmp_path / "missing" / "x.toml")
    bad = replace(c, design=replace(c.design, joints=tuple(replace(j, rho=-1.0) for j in c.design.joints)))
    with pytest.raises(DesignError, match="rho"):
        write_design(bad, tmp_path / "y.toml")
    assert list(tmp_path.iterdir()) == []  # nothing half-written, no temporary left


def test_write_proposal_round_trip(paper, tmp_path):
    from dracon.verify.propose import Proposal

    robust = api.load("yuan-book-1988-robust")
    rho = np.array([j.rho for j in robust.joints])
    prop = Proposal(True, robust.beta, rho, rho, np.zeros(2), rho, 0.05, 300, "from the robust case")
    out = write_proposal(paper, prop, tmp_path / "p.toml")
    back = api.load(out)
    # The shipped robust case's beta and rho, read back exactly; everything else the paper's.
    assert np.array_equal(back.beta, robust.beta)
    assert [j.rho for j in back.joints] == [j.rho for j in robust.joints]
    assert [j.alpha for j in back.joints] == [2000.0, 1000.0]
    assert "proposed by dracon propose" in out.read_text()


# ---------------------------------------------------------------------------
# The search end to end, on a pendulum (one joint: seconds, not a minute).

PENDULUM = (Path(__file__).parent / "data" / "pendulum-move.toml").read_text()
# Sampled at 250 Hz: 500 samples of the 2 s move a run (the search's grid scales with the rate,
# so every stage runs as at 1 kHz), and a few candidates in the explore and polish stages: what
# these tests check (the search's stages, the front, the file, the findings) holds at any size.
PERIOD = 4e-3
EXPLORE, POLISH = 4, 4
# The tuned pendulum's drive: a 12-bit encoder, finite-difference velocity, one sample of delay
# (the velocity-noise finding needs a velocity estimate; the ideal drive: test_tune_says_which_constraint_binds).
DRIVE = '\n[drive]\nencoder_counts = 4096\nvelocity = "difference"\ndelay = 1\n'


@pytest.fixture(scope="module")
def pendulum_tuned(tmp_path_factory):
    d = tmp_path_factory.mktemp("pend")
    src = d / "pendulum.toml"
    src.write_text(PENDULUM + DRIVE)
    res = api.tune(src, tolerance=0.005, period=PERIOD, payload=(0.0, 0.5), write=d / "tuned.toml",
                   certify_seconds=None, explore=EXPLORE, polish=POLISH)
    return res, d / "tuned.toml"


def test_tune_pendulum_meets_and_the_file_reproduces_it(pendulum_tuned):
    res, path = pendulum_tuned
    assert res.met, res.message
    c = res.chosen
    assert c.complete and len(c.runs) == 2 and c.worst_error <= 0.005
    # Re-simulate the written file independently, at the heaviest corner: the same worst error
    # as the tuner reports for that corner (same run, 1e-12 relative).
    back = api.design(path)
    plant = derive(perturbed_chain(back.dynamics.chain, 0.5, 1.0))
    run = run_sampled(back, PERIOD, SimOptions(payload=0.5, baselines=False, check=False), plant=plant)
    err = joint_metrics(run, back)[0].position_error_vs_desired.max_abs
    assert err == pytest.approx(c.runs[1].max_error[0], rel=1e-12)
    d = res.to_dict()
    assert set(d) >= {"candidates", "front", "chosen", "findings", "certificate", "met"}
    json.loads(to_json(res))  # the one encoder takes it whole
    # Every front member is a complete candidate not dominated by another complete one.
    comp = [e for e in res.evaluations if e.complete]
    for i in res.front:
        e = res.evaluations[i]
        assert not any(o.worst_error < e.worst_error and max(o.peak_torque) < max(e.peak_torque) for o in comp)


def test_ridge_stage_adds_to_the_same_search(pendulum_tuned, tmp_path):
    from dracon.tune.evaluate import with_beta
    from dracon.tune.search import search

    res, _ = pendulum_tuned
    # The fixture's search (no ridge stage), as api.tune set it up: the pendulum's design at the
    # helper's beta, the same spec (no torque limit) and margin.
    spec = res.spec
    assert spec.torque_limit is None and spec.torque_ratio is None
    src = tmp_path / "p.toml"
    src.write_text(PENDULUM + DRIVE)
    plain = res.evaluations
    chosen = min((e for e in plain if e.complete), key=lambda e: e.score(spec))
    ev = Evaluator(with_beta(api.design(src), res.beta), spec, 0.05)
    more, best = search(ev, spec, explore=EXPLORE, polish=POLISH, ridge=4)
    # ridge = 0 searches as before: the earlier stages evaluate the same candidates with the same
    # numbers (computed afresh here, by another Evaluator) when the ridge stage follows (it draws
    # from its own seed) ...
    assert [e.knobs.key() for e in plain] == [e.knobs.key() for e in more[:len(plain)]]
    assert [e.max_error for e in plain] == [e.max_error for e in more[:len(plain)]]
    # ... and it adds at most 4 candidates, from which the best complete one can only improve.
    assert 0 < len(more) - len(plain) <= 4 and all(e.stage == "ridge" for e in more[len(plain):])
    assert best.complete and best.score(spec) <= chosen.score(spec)
    # The written file's header names the stage only when it ran.
    assert "ridge" not in write_tuned(res, tmp_path / "a.toml").read_text()
    assert f"polish {POLISH}, ridge 4 (seeded)" in write_tuned(replace(res, search={**res.search, "ridge": 4}),
                                                                tmp_path / "b.toml").read_text()


def test_velocity_noise_finding_shows_the_spread_of_the_peak(pendulum_tuned):
    r, _ = pendulum_tuned
    assert (r.design.design.drive.encoder_counts, r.design.design.drive.velocity) == (4096, "difference")
    f = [x for x in r.findings if x.code == "velocity-noise"][0].message
    lo, hi = (float(x) for x in re.search(r"ranges over \[([-\d.e+]+)\] \.\. \[([-\d.e+]+)\]", f).groups())
    payload = float(re.search(r"binding corner \(payload ([\d.]+) kg", f).group(1))
    run = [x for x in r.chosen.runs if x.payload == payload][0]
    # The chosen design's own peak is one of the draws (rounded to 0.1 N m in the text) ...
    assert lo - 0.05 <= run.peak_torque[0] <= hi + 0.05
    # ... and with a 12-bit encoder differenced at 250 Hz, 1e-4 moves of the knobs move the peak.
    assert hi > lo


def test_tune_says_which_constraint_binds(tmp_path):
    src = tmp_path / "p.toml"
    src.write_text(PENDULUM)
    # A torque limit below the pendulum's own gravity torque (m g l / 2 ~ 4.9 N m) cannot be met,
    # at any rate (here 100 Hz: 200 samples a run).
    # torque_limit as one number for every joint (the CLI passes a list): it raised TypeError in the spec.
    r = api.tune(src, tolerance=0.005, period=1e-2, torque_limit=1.0, certify_seconds=None, explore=0, polish=0)
    assert not r.met
    assert "cannot be met" in r.message and "torque: joint 1" in r.message


# ---------------------------------------------------------------------------
# The shipped tuned case, checked without the tuner.


def test_tuned_case_meets_its_targets_at_10_kg():
    dr = api.design("yuan-book-1988-tuned")
    drive = dr.design.drive
    assert (drive.encoder_counts, drive.velocity, drive.delay) == (2**17, "difference", 1)
    # w(0) is the nominal holding torque (a documented deviation from docs/method.md s.4)
    assert all(jd.w0 == "holding" for jd in dr.design.joints)
    plant = derive(perturbed_chain(dr.dynamics.chain, 10.0, 1.0))
    opts = SimOptions(payload=10.0, baselines=False, check=False)
    m = joint_metrics(run_sampled(dr, 1e-3, opts, plant=plant), dr)
    # The computed-torque baseline on the nominal plant (0 kg, where its model is exact): 3.8 kN m
    # at the shoulder on the paper's trapezoid (the figure, 1 %).
    ct = run_law(dr, Law("computed_torque"), SimOptions(baselines=False, check=False))
    ct_peak = np.max(np.abs(ct.tau), axis=0)
    assert ct_peak[0] == pytest.approx(3811.0, rel=0.01)
    for j, x in enumerate(m):
        assert x.position_error_vs_desired.max_abs <= 0.01  # the target, rad
        # The strict reading: 2x the nominal baseline, at every payload (10 kg binds).
        assert x.peak_abs_demand <= 2.0 * ct_peak[j]
        assert not x.chattering


def test_integral_claim_states_its_tolerance():
    from dracon.simulate.claims import response_claims
    from dracon.simulate.metrics import ErrorStats

    class M:  # the two fields the claim reads
        def __init__(self, rms):
            self.joint = "j1"
            self.position_error_vs_desired = ErrorStats(1.0, rms, 0.0)

    d = api.load(PAPER)
    small = {"adaptive": (M(1.0),), "adaptive_integral": (M(1.0 - FASTER_FRACTION / 2),)}
    big = {"adaptive": (M(1.0),), "adaptive_integral": (M(1.0 - 2 * FASTER_FRACTION),)}
    c_small = [c for c in response_claims(d, small) if c.claim == "integral_faster"][0]
    c_big = [c for c in response_claims(d, big) if c.claim == "integral_faster"][0]
    # A drop of half the criterion is not "faster"; twice the criterion is.
    assert not c_small.measured and c_big.measured
    assert "at least 5% lower" in c_small.message


# ---------------------------------------------------------------------------
# Bad input and the CLI.


@pytest.mark.parametrize("kw, needle", [
    ({"tolerance": 0.0}, "tolerance: must be"),
    ({"tolerance": 0.01, "payload": (10.0, 0.0)}, "payload: inverted range"),
    ({"tolerance": 0.01, "period": 6.0}, "period: must be shorter than the move"),
    ({"tolerance": 0.01, "torque_limit": [100.0, -1.0]}, "torque_limit[1]: must be a torque > 0"),
    ({"tolerance": 0.01, "mass_scale": (0.0, 1.0)}, "mass_scale: out of range"),
    ({"tolerance": 0.01, "explore": -1}, "explore: must be a whole number"),
    ({"tolerance": 0.01, "polish": 2.5}, "polish: must be a whole number"),
    ({"tolerance": 0.01, "ridge": -2}, "ridge: must be a whole number"),
    ({"tolerance": 0.01, "torque_ratio": 2.0, "torque_baseline": "max"}, "torque_baseline: must be"),
])
def test_bad_input_names_the_parameter(kw, needle):
    with pytest.raises(DesignError) as exc:
        api.tune(PAPER, **kw)
    assert any(needle in p for p in exc.value.problems)


def test_cli_tune_bad_input_exit_2(capsys):
    from dracon.cli import main

    code = main(["tune", "--case", PAPER, "--tolerance", "-1", "--payload", "10,0", "--torque-limit", "-5x",
                 "--explore", "-3"])
    err = capsys.readouterr().err
    assert code == 2
    for flag in ("--tolerance", "--payload", "--torque-limit", "explore"):
        assert flag in err


def test_cli_propose_planar_3_link_is_consistent_and_hints(capsys, shared_stages):
    # The proposal answers from the session's memo (tests/conftest.py): the same call as
    # tests/test_robust_case.py's planar_proposal; the CLI's parsing and printing still run.
    from dracon.cli import main

    assert main(["propose", "--case", "planar-3-link", "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    named = re.search(r"the best beta tried \(the beta above\), \[([^\]]*)\]", d["message"])
    # The beta printed is the beta the message names (6 decimals, as it prints).
    assert named and np.allclose([float(x) for x in named.group(1).split(",")], np.round(d["beta"], 6),
                                 rtol=0, atol=1e-12)
    assert "hint:" in d["message"] and "cannot be certified by the pointwise form" in d["message"]


def test_jacobi_radius_decides_whether_any_beta_works():
    from dracon.verify.propose import jacobi_radius

    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(40):
        L = rng.normal(size=(3, 3))
        M = L @ L.T + rng.uniform(0.05, 3.0) * np.eye(3)
        A = np.linalg.inv(M)
        j = jacobi_radius(M)
        radius = [max(abs(np.linalg.eigvals(np.abs(np.diag(1.0 / b) @ A - np.eye(3)))))
                  for b in np.exp(rng.normal(size=(300, 3))) * np.diag(A)]
        if j >= 1.0:
            # No beta goes below 1 (rounding 1e-12).
            assert min(radius) >= 1.0 - 1e-12
            seen.add("coupled")
        else:
            # beta_i = a_ii attains the Jacobi radius (1e-12 relative).
            E = np.abs(np.diag(1.0 / np.diag(A)) @ A - np.eye(3))
            assert max(abs(np.linalg.eigvals(E))) == pytest.approx(j, rel=1e-12)
            seen.add("decoupled")
    assert seen == {"coupled", "decoupled"}  # both cases exercised


def test_front_figure(pendulum_tuned, tmp_path):
    from dracon.reports import front_figure

    res, _ = pendulum_tuned
    out = front_figure(res, tmp_path / "front.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # a PNG was written
    with pytest.raises(DesignError, match="figure: must end in"):
        front_figure(res, tmp_path / "front.pdf")
