"""Bound verification: operating set, brackets, verdicts, CLI.

Independent references: the hand-computed M(q2) of the paper's arm (E then
depends on q2 only, so a fine 1-D grid gives its sups), dense sampling,
closed forms for the boundary-layer facts. Tolerances are stated per test.
"""

import json
import math

import numpy as np
import pytest

from dracon import api
from dracon.cli import main
from dracon.design.cases import case_text
from dracon.verify.checks import CHECK_NAMES, verify
from dracon.verify.operating import operating_set, reference_range
from dracon.verify.rho import elementwise_form, pointwise_lp, scalar_form


def yb_M(q2):
    c = np.cos(q2)
    return np.array([[912 + 657 * c, 309 + 328.5 * c], [309 + 328.5 * c, 309.0]])


@pytest.fixture(scope="module")
def paper(paper_design):
    # api.design() and (the fixture paper_verify) api.verify of it at gap
    # 0.01, computed once per test process (tests/conftest.py).
    return paper_design


def test_reference_range_paper(paper):
    # r = q'' + 2 q' + q for the paper's reference model; on a 10^6-point time
    # grid its extremes are 0.32 (t = 0) and 2.05 (end of cruise, t = 3.75 s).
    jd = paper.design.joints[0]
    lo, hi = reference_range(jd.trajectory, jd.reference)
    t = np.union1d(np.linspace(0, 6, 1_000_001), [3.75 - 1e-12])
    r = jd.reference.reference_input(*jd.trajectory.evaluate(t))
    assert lo <= r.min() and r.max() <= hi
    assert lo == pytest.approx(0.32, abs=1e-8) and hi == pytest.approx(2.05, abs=1e-8)


def test_reference_range_quintic():
    # Quintic pieces: the range encloses 10^6 samples and is tight to 1e-8.
    from dracon.design.gains import ReferenceModel
    from dracon.design.trajectory import Quintic

    tr, ref = Quintic(-0.4, 1.2, 1.7), ReferenceModel(-9.0, -5.0, 3.0)
    lo, hi = reference_range(tr, ref)
    t = np.linspace(0, 3, 1_000_001)
    r = ref.reference_input(*tr.evaluate(t))
    assert lo <= r.min() <= lo + 1e-8 and hi - 1e-8 <= r.max() <= hi


def test_brackets_contain_grid_sups(paper_verify):
    # E = M^-1 / 0.001 - I depends on q2 only: its entries' sups on a grid of
    # 20001 points (plus q2 = 0) must lie inside [lower, upper] up to the grid's
    # own error (lower <= true sup, grid <= true sup <= upper; 1e-3 slack on lower).
    q2 = np.union1d(np.linspace(-0.1, 1.6, 20001), [0.0])
    E = np.array([np.linalg.inv(yb_M(x)) / 0.001 - np.eye(2) for x in q2])
    for i in range(2):
        for j in range(2):
            b = paper_verify.bounds[f"Ebar[{i},{j}]"]
            grid = np.abs(E[:, i, j]).max()
            assert grid <= b.upper * (1 + 1e-12)
            assert b.lower <= grid * (1 + 1e-9) + 1e-12
            assert b.lower >= grid * (1 - 1e-3)
            assert b.gap <= 0.011
    rows = np.abs(E).sum(axis=2).max()
    b = paper_verify.bounds["norm_inf_E"]
    assert b.lower <= rows * (1 + 1e-9) and rows <= b.upper * (1 + 1e-12)


def test_d_bracket_contains_samples(paper, paper_verify):
    # 2*10^5 random points of the (q, dq) box: every |D_i| <= certified upper,
    # and the attained lower is reached (evaluating D at the witness).
    rng = np.random.default_rng(7)
    op = operating_set(paper.design)
    lo, hi = op.lo[:4], op.hi[:4]
    pts = lo + rng.random((200_000, 4)) * (hi - lo)
    f = paper.dynamics.D.map(len(pts))
    D = np.abs(np.array(f(pts[:, :2].T, pts[:, 2:].T, np.tile([[0.001], [0.001]], (1, len(pts))))))
    for i in range(2):
        b = paper_verify.bounds[f"d[{i}]"]
        assert D[i].max() <= b.upper
        w = b.witness
        val = abs(float(paper.dynamics.D(w[:2], w[2:4], [0.001, 0.001])[i]))
        assert val == pytest.approx(b.lower, rel=1e-9)
        assert np.all(w >= op.lo) and np.all(w <= op.hi)


def test_paper_verdicts(paper, paper_verify):
    # Independent: lambda_min(M) at q2 = 0 gives sup ||E||_2 = 1/(0.001 lmin) - 1
    # (about 22.4) >= 1, so matching fails; every rho form fails with it.
    lmin = np.linalg.eigvalsh(yb_M(0.0))[0]
    v = {c.name: c for c in paper_verify.checks}
    assert set(v) == set(CHECK_NAMES)
    assert v["reference_model"].verdict == "pass"
    assert v["lyapunov"].verdict == "pass"
    assert v["matching"].verdict == "fail"
    assert v["matching"].lower == pytest.approx(1 / (0.001 * lmin) - 1, rel=1e-8)
    w = np.array(v["matching"].witness)
    op = operating_set(paper.design)
    assert np.all(w >= op.lo) and np.all(w <= op.hi)
    f = {c.name: c for c in paper_verify.forms}
    assert f["scalar_form"].verdict == "fail"
    assert f["elementwise_form"].verdict == "fail"
    assert f["pointwise_form"].verdict == "fail"
    assert v["rho"].verdict == "fail"
    assert paper_verify.rho_required["scalar"] is None
    assert paper_verify.rho_required["jointwise"] is None
    assert paper_verify.rho_required["pointwise"] is None
    assert not paper_verify.passed


def test_boundary_layer_closed_form(paper_verify):
    # P = [[3,1],[1,1]]: eigenvalues 2 -+ sqrt 2; Q = 2I; rho = 1000, delta = 5,
    # beta = 0.001 -> ultimate bound sqrt(rho delta lmax(P) / (2 lmin(Q) lmin(P))),
    # psi = (rho/delta) beta (e1 + e2), |s| = delta needs ||e|| >= delta / (beta sqrt 2).
    ub = math.sqrt(1000 * 5 * (2 + math.sqrt(2)) / (2 * 2 * (2 - math.sqrt(2))))
    for bl in paper_verify.boundary_layer:
        assert bl["ultimate_bound"] == pytest.approx(ub, rel=1e-12)
        np.testing.assert_allclose(bl["gain"], [0.2, 0.2], rtol=1e-12)
        assert bl["e_reach"] == pytest.approx(5 / (0.001 * math.sqrt(2)), rel=1e-12)


def test_rho_forms_closed_form():
    # Scalar (3-10): (D + E (kx + kb)) / (1 - E); elementwise: (I - Ebar)^-1 (d + Ebar k)
    # solves rho = d + Ebar (k + rho) (residual 1e-12); both None when the condition fails.
    assert scalar_form(0.5, 10.0, 2.0, 3.0, 2) == [pytest.approx(25.0)] * 2
    assert scalar_form(1.0, 10.0, 2.0, 3.0, 2) is None
    Eb, d, k = np.array([[0.2, 0.3], [0.1, 0.4]]), np.array([1.0, 2.0]), np.array([5.0, 6.0])
    rho, rad = elementwise_form(Eb, d, k)
    np.testing.assert_allclose(rho, d + Eb @ (k + np.array(rho)), rtol=1e-12)
    assert rad < 1
    assert elementwise_form(np.array([[0.9, 0.5], [0.5, 0.9]]), d, k)[0] is None


def test_pointwise_lp_matches_fixed_point_and_detects_infeasible():
    # One point: rho = a + B rho has the solution (I - B)^-1 a when rho(B) < 1,
    # which is also the least feasible rho; with rho(B) > 1 the LP is infeasible.
    a = np.array([[1.0, 2.0]])
    B = np.array([[[0.2, 0.3], [0.1, 0.4]]])
    lp = pointwise_lp(a, B)
    np.testing.assert_allclose(lp.rho, np.linalg.solve(np.eye(2) - B[0], a[0]), rtol=1e-9)
    assert not pointwise_lp(a, np.array([[[1.1, 0.0], [0.0, 0.5]]])).feasible


def test_cli_verify_paper_exit_1_and_json(capsys, shared_stages):
    assert main(["verify", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    names = {c["name"] for c in out["checks"]}
    assert {"matching", "rho", "reference_model", "lyapunov"} <= names
    for c in out["checks"]:
        assert set(c) >= {"name", "verdict", "lower", "upper", "gap", "witness"}
    assert set(out["rho_required"]) >= {"scalar", "jointwise", "pointwise"}
    assert set(out["beta_optimal"]) == {"scalar", "diagonal"}


@pytest.mark.parametrize(
    "argv,fragment",
    [
        # fragments hold whether the message names the parameter or its flag
        (["verify", "--check", "nosuch"], "unknown check 'nosuch'"),
        (["verify", "--gap", "nan"], "gap"),
        (["verify", "--budget", "-1"], "seconds"),
        (["verify", "--max-seconds", "inf"], "seconds"),
        (["verify", "--work", "0"], "work"),
    ],
)
def test_cli_verify_bad_arguments(argv, fragment, capsys):
    assert main(argv) == 2
    assert fragment in capsys.readouterr().err


@pytest.mark.parametrize(
    "old,new,fragment",
    [
        ("position = [-0.1, 1.6]", "position = [1.6, -0.1]", "defaults.position: must be [low, high]"),
        ("position = [-0.1, 1.6]", "position = [0.5, 0.5]", "defaults.position: must be [low, high]"),
        ("velocity = [-0.5, 0.5]", "velocity = [nan, 0.5]", "defaults.velocity[0]: must be finite"),
    ],
)
def test_cli_verify_bad_boxes(tmp_path, old, new, fragment, capsys):
    p = tmp_path / "d.toml"
    text = case_text("yuan-book-1988")
    assert old in text
    p.write_text(text.replace(old, new))
    assert main(["verify", str(p)]) == 2
    assert fragment in capsys.readouterr().err


def test_eigen_and_k_brackets(paper_verify):
    # lambda(M) over q2 in [-0.1, 1.6]: both extremes at q2 = 0 (hand M); the
    # bracket must contain them, with the gap <= 1 % (+ rounding).
    lmin, lmax = np.linalg.eigvalsh(yb_M(0.0))
    b = paper_verify.bounds["lambda_min_M"]
    assert b.lower <= lmin <= b.upper * (1 + 1e-12) and b.gap <= 0.0101
    b = paper_verify.bounds["lambda_max_M"]
    assert b.lower * (1 - 1e-12) <= lmax <= b.upper and b.gap <= 0.0101
    # k_j = sup |K_x x + K_b r| = |-1000 (-0.1) - 2000 (-0.5) + 1000 (2.05)| = 3150
    # (the r range is padded outward by 1e-9 relative, hence 1e-8 here).
    for j in range(2):
        k = paper_verify.bounds[f"k[{j}]"]
        assert 3150.0 <= k.lower <= k.upper <= 3150.0 * (1 + 1e-8)


def test_two_engines_agree(paper, paper_verify):
    # The arb-ball engine and the vectorized one are independent evaluators:
    # their brackets of every quantity must overlap and the verdicts agree.
    other = verify(paper, gap=0.01, arithmetic="arb")
    # The compact-vs-derived differences always run in floats (the arb
    # arithmetic is two orders slower and no tighter on them); the rest in arb.
    diff = [b for b in other.bounds.values() if b.name.startswith("compact_vs_derived")]
    assert len(diff) == 4 and {b.arithmetic for b in diff} == {"float"}
    assert {b.arithmetic for b in other.bounds.values() if b.work and b not in diff} == {"arb"}
    for name, b in paper_verify.bounds.items():
        o = other.bounds[name]
        assert max(b.lower, o.lower) <= min(b.upper, o.upper), name
    assert [c.verdict for c in other.checks] == [c.verdict for c in paper_verify.checks]


PENDULUM = """
name = "pendulum-test"
robot = "pendulum"
gravity = true
beta = 0.8

[[joints]]
reference = { a1 = -4.0, a2 = -4.0, beta_m = 4.0 }
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 20.0
delta = 0.1
alpha = 1.0
position = [-1.0, 0.5]
velocity = [-1.0, 1.0]
trajectory = { kind = "quintic", q0 = 0.0, qf = 0.4, duration = 2.0 }
"""


def test_pendulum_closed_forms():
    # Point-mass pendulum, l = m = 1: M = 1, E = 1/(beta M) - 1 = 0.25 everywhere,
    # D = -(g / (beta l)) cos q, so sup |D| = 9.81 / 0.8 at q = 0 (inside the box).
    # Brackets must contain the closed forms, within 1 %.
    from dracon.design.config import loads_design
    from dracon.design.synthesis import compute_design

    res = verify(compute_design(loads_design(PENDULUM)), gap=0.01)
    b = res.bounds
    assert b["lambda_min_M"].lower <= 1.0 <= b["lambda_min_M"].upper * (1 + 1e-12)
    assert b["lambda_max_M"].lower * (1 - 1e-12) <= 1.0 <= b["lambda_max_M"].upper
    assert b["Ebar[0,0]"].lower <= 0.25 * (1 + 1e-12) and 0.25 <= b["Ebar[0,0]"].upper * (1 + 1e-12)
    d = 9.81 / 0.8
    assert b["d[0]"].lower <= d * (1 + 1e-12) and d <= b["d[0]"].upper and b["d[0]"].gap <= 0.01
    # The pointwise ratio (|D| + |E| (|k| + rho)) / rho with the closed forms
    # D = 12.2625 cos q, E = 0.25, k = 5 (r - q - dq), on a 101^3 grid of
    # (q, dq, r): the grid max lies inside the certified bracket.
    checks = {c.name: c.verdict for c in res.checks}
    assert checks["matching"] == "pass"
    r_lo, r_hi = res.opset.part("r")
    q, dq, r = np.meshgrid(np.linspace(-1, 0.5, 101), np.linspace(-1, 1, 101),
                           np.linspace(r_lo[0], r_hi[0], 101), indexing="ij")
    ratio = (d * np.abs(np.cos(q)) + 0.25 * (np.abs(5 * (r - q - dq)) + 20.0)) / 20.0
    br = b["pointwise_ratio"]
    assert ratio.max() <= br.upper and br.lower >= ratio.max() * (1 - 1e-3)
    assert checks["rho"] == ("pass" if br.upper <= 1 else "fail" if br.lower > 1 else "undecided")


def _numbers(res):
    """Everything of a verification except the elapsed times."""
    d = res.to_dict()
    d.pop("seconds")
    for q in d["quantities"]:
        q.pop("seconds")
    return d


def test_same_input_same_numbers(paper, paper_verify):
    # The budget is a count of cells: a second run gives identical numbers,
    # verdicts and work, bit for bit (no tolerance); asking for progress lines
    # changes none of them, and the lines name the quantity, the cells and the arithmetic.
    lines = []
    again = verify(paper, gap=0.01, progress=lines.append)
    assert _numbers(again) == _numbers(paper_verify)
    assert all(b.work >= 1 for b in again.bounds.values() if b.arithmetic == "float")
    rep = [x for x in lines if x.startswith("  d[0]:")]
    assert rep and "cells" in rep[0] and "float" in rep[0] and " s, " in rep[0]


def test_verify_workers_same_verdict(stages, paper):
    # The paper's arm in one process and on 2 local workers: same bounds, work and
    # verdicts, bit for bit, with quantities certified whole on the workers. The
    # one-process run is the memo's api.verify(workers=1) (under pytest-xdist the
    # shared paper_verify itself, tests/conftest.py); the one on workers runs here.
    from dracon.verify.certify import parallel

    a = stages.verify(case="yuan-book-1988", workers=1)
    with parallel.LocalWorkers(2) as ev:
        b = verify(paper, gap=0.01, evaluator=ev)
        assert ev.stats().tasks > 0
    assert {k: (v.lower, v.upper, v.work) for k, v in a.bounds.items()} == \
        {k: (v.lower, v.upper, v.work) for k, v in b.bounds.items()}
    assert [c.verdict for c in a.checks] == [c.verdict for c in b.checks]


def test_slow_clock_changes_nothing(paper, paper_verify, monkeypatch):
    # A clock that runs 1000 s per reading (a very slow or loaded machine)
    # must not change any number or verdict when no max_seconds is set.
    import time as time_module

    ticks = iter(range(10**9))
    monkeypatch.setattr(time_module, "perf_counter", lambda: 1000.0 * next(ticks))
    slow = verify(paper, gap=0.01)
    monkeypatch.undo()
    assert _numbers(slow) == _numbers(paper_verify)


def test_max_seconds_caps_and_stays_sound(paper, paper_verify, monkeypatch):
    # With a cap and the same slow clock every branch and bound stops early:
    # the quantities that needed bisection end "budget", and each bracket
    # still contains the converged one's attained value (soundness).
    import time as time_module

    ticks = iter(range(10**9))
    monkeypatch.setattr(time_module, "perf_counter", lambda: 1000.0 * next(ticks))
    capped = verify(paper, gap=0.01, max_seconds=1.0)
    monkeypatch.undo()
    assert any(b.status == "budget" for b in capped.bounds.values())
    for name, b in capped.bounds.items():
        ref = paper_verify.bounds[name]
        assert b.upper >= ref.lower * (1 - 1e-12), name


def test_work_cap_is_counted(paper, paper_verify):
    # work = 50 cells per quantity: d[0] needs about 2000, so it stops at the
    # cap ("budget"), within one round of bisection (a round can overshoot by a
    # cell or two), and stays sound.
    small = verify(paper, gap=0.01, work=50)
    b, ref = small.bounds["d[0]"], paper_verify.bounds["d[0]"]
    assert b.status == "budget" and ref.status == "converged"
    assert 50 <= b.work <= 52
    assert b.upper >= ref.lower and b.lower <= ref.upper
    # Its bound, wider than the gap, says so with the work spent and what would
    # help, in the text and in the JSON; a converged one has no such line.
    assert b.gap > 0.01 and f"after {b.work} cells" in b.why and "more --work" in b.why
    text = small.summary()
    assert "why some bounds are infinite or wider than the gap:" in text and b.why in text
    doc = json.loads(json.dumps(small.to_dict()))
    assert any(q["name"] == "d[0]" and q["why"] == b.why for q in doc["quantities"])
    conv = [q for q in doc["quantities"] if q["status"] == "converged" and q["gap"] <= 0.01]
    assert conv and all(q["why"] == "" for q in conv)


def test_cli_help_states_the_default_work(capsys):
    # --help promises the default number of cells; it must be the one used.
    from dracon.verify.checks import DEFAULT_WORK

    with pytest.raises(SystemExit):
        main(["verify", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"default {DEFAULT_WORK}" in out
    assert "deprecated former name of --max-seconds" in out and "vec is an alias of float" in out


# ---------------------------------------------------------------------------
# design and verify never contradict: matching for any n.


@pytest.fixture(scope="module")
def planar3(planar3_design):
    return planar3_design


@pytest.fixture(scope="module")
def planar3_verify(planar3):
    # A small deterministic budget: the weighted-eigenvalue certificates
    # these tests read converge within 500 cells (mu_min_BMB 387,
    # mu_max_BMB 91, norm_2_E_beta_weighted 478), so their numbers are the
    # ones any larger budget gives; the rest of the table (stopped by the
    # budget) is not what these tests check.
    return verify(planar3, gap=0.01, work=600)


def test_planar_3_link_matching_certified_where_design_says_satisfied(planar3, planar3_verify):
    assert planar3.matching.satisfied and planar3.design.n == 3
    m = next(c for c in planar3_verify.checks if c.name == "matching")
    assert m.verdict == "pass" and "beta^1/2-weighted 2" in m.message and "induced" in m.message
    b = planar3_verify.bounds["norm_2_E_beta_weighted"]
    assert b.lower <= b.upper < 1.0
    # The attained value is the norm at the witness, recomputed here from
    # numpy eigenvalues of B^1/2 M B^1/2 (tolerance 1e-12 relative).
    n = planar3.design.n
    bh = np.sqrt(np.asarray(planar3.beta, float))
    mu = np.linalg.eigvalsh(bh[:, None] * np.array(planar3.dynamics.M(b.witness[:n])) * bh[None, :])
    assert b.lower == pytest.approx(float(np.max(np.abs(1 / mu - 1))), rel=1e-12)
    # Independent: the norm of B^1/2 E B^-1/2 from E itself (numpy 2-norm)
    # on a dense seeded sample never exceeds the certified end.
    from dracon.design.split import sample_box

    qlo, qhi = (np.asarray(x, float) for x in planar3.design.q_box)
    worst = 0.0
    for q in sample_box(qlo, qhi, 3000, 3):
        E = np.array(planar3.dynamics.E(q, planar3.beta))
        worst = max(worst, np.linalg.norm(bh[:, None] * E / bh[None, :], 2))
    assert worst <= b.upper and worst >= 0.98 * b.lower


def test_centred_eigen_bounds_equal_sylvesters_on_planar_3_link(planar3, planar3_verify, monkeypatch):
    # Two methods for the same certificates: the centred test of M - L C
    # (dracon.verify.certify.inverse.certify_pd, what planar3_verify used, from CENTRED_EIGEN_JOINTS
    # joints) and the leading minors (the threshold raised above 3 here). Both aim at the same L from
    # the same attained values, so where both prove it the four bounds are the same floats (exactly)
    from dracon.verify import checks

    monkeypatch.setattr(checks, "CENTRED_EIGEN_JOINTS", 99)
    res = api.verify(planar3, gap=0.01, work=600, checks=["matching"])
    for name in ("lambda_min_M", "lambda_max_M", "mu_min_BMB", "mu_max_BMB"):
        a, b = res.bounds[name], planar3_verify.bounds[name]
        assert a.status == b.status == "converged" and (a.lower, a.upper) == (b.lower, b.upper)
    m = next(c for c in res.checks if c.name == "matching")
    assert m.verdict == "pass"


def test_weighted_norm_is_the_induced_norm(planar3):
    # ||B^1/2 E B^-1/2||_2 = max |1/mu - 1|: two computations at seeded
    # points agree to 1e-10 (relative), and it bounds |E u| in the weighted
    # vector norm (the property the method's argument uses).
    from dracon.verify.weighted import weighted_norm_at

    rng = np.random.default_rng(5)
    bh = np.sqrt(np.asarray(planar3.beta, float))
    qlo, qhi = (np.asarray(x, float) for x in planar3.design.q_box)
    for _ in range(20):
        q = rng.uniform(qlo, qhi)
        E = np.array(planar3.dynamics.E(q, planar3.beta))
        nrm = np.linalg.norm(bh[:, None] * E / bh[None, :], 2)
        assert weighted_norm_at(planar3, q) == pytest.approx(nrm, rel=1e-10)
        u = rng.normal(size=3)
        assert np.linalg.norm(bh * (E @ u)) <= nrm * np.linalg.norm(bh * u) * (1 + 1e-12)


# ---------------------------------------------------------------------------
# What a user sees.


def test_failing_check_prints_named_witness(paper_verify):
    from dracon.results import to_json

    rho = next(c for c in paper_verify.checks if c.name == "rho")
    assert rho.verdict == "fail" and len(rho.witness) == 6
    w = rho.witness
    text = paper_verify.summary()
    line = next(x for x in text.splitlines() if x.strip().startswith("witness:") and f"q1 = {w[0]:.6g}" in x)
    for part in (f"q2 = {w[1]:.6g}", f"q1' = {w[2]:.6g}", f"q2' = {w[3]:.6g}", f"r1 = {w[4]:.6g}",
                 f"r2 = {w[5]:.6g}", "joint 1 = shoulder", "joint 2 = elbow"):
        assert part in line
    d = json.loads(to_json(paper_verify))
    jr = next(c for c in d["checks"] if c["name"] == "rho")
    assert jr["witness"] == w  # the flat list stays
    assert jr["witness_coordinates"] == {"q": w[:2], "qd": w[2:4], "r": w[4:]}
    # Bounds carry the same split of their witness.
    jb = next(b for b in d["quantities"] if b["name"] == "d[0]")
    assert jb["witness_coordinates"]["qd"] == jb["witness"][2:4]


def test_table_says_work_and_arithmetic(paper_verify):
    lines = paper_verify.summary().splitlines()
    head = next(x for x in lines if x.startswith("quantity"))
    assert "work" in head and "arithmetic" in head
    for b in paper_verify.bounds.values():
        row = next(x for x in lines if x.startswith(b.name + " "))
        assert row.split()[-2:] == [str(b.work), b.arithmetic] or row.endswith(f"{b.work}  {b.arithmetic}")
    assert paper_verify.bounds["d[0]"].arithmetic == "float" and paper_verify.bounds["d[0]"].work > 0


def test_gap_above_one_is_an_error(capsys):
    from dracon.errors import DesignError

    with pytest.raises(DesignError, match=r"gap: must be a number in \(0, 1\], got 1.5"):
        api.verify(gap=1.5)
    assert main(["verify", "--gap", "2", "--json"]) == 2
    out, err = capsys.readouterr()
    assert json.loads(out) == {"errors": ["--gap: must be a number in (0, 1], got 2.0"]}


# The progress lines: test_same_input_same_numbers (with the check that they change no number).


def test_design_labels_its_matching_figures_as_attained(planar3):
    # design reports attained values of the plain 2-norm and says so (text
    # and JSON; the old keys stay).
    d = planar3.to_dict()["matching"]
    assert {"norm", "norm_E_sup", "satisfied", "bound_kind"} <= d.keys()
    assert d["attained"] is True and d["certified"] is False and "unweighted 2-norm" in d["norm_name"]
    assert "beta^1/2-weighted" in d["certified_by"]
    text = planar3.summary()
    assert "attained, not certified" in text and "attained" in repr(planar3)


def test_lyapunov_certificate_when_the_residual_ball_straddles_zero():
    # The tuned case's joint 1 (A_m, P, Q as printed by dracon design): in arb
    # the sum of squared residual entries is a ball around 0 ([+/- 2e-25]),
    # whose sqrt is NaN; the certificate must pass with a tiny bound, not inf.
    from dracon.verify.closed_form import lyapunov_certificate

    A = np.array([[0.0, 1.0], [-1183.36, -96.32]])
    P = np.array([[60.445714285714295, 0.5000000000000001], [0.5000000000000001, 0.010382059800664454]])
    cert = lyapunov_certificate(A, P, np.diag([1183.36, 1.0]))
    assert cert.passed and 0.0 <= cert.residual_upper <= 1e-12


def test_shared_search_stopped_by_the_time_cap_says_so(planar3_design, monkeypatch):
    # On 3 joints the E quantities come from one shared search with n x --work cells
    # (verify/structured.py). Here the time cap "fires" once that search has spent 2 x --work
    # cells (a clock that jumps past the cap right after it; no wall time is measured): its
    # bounds must say the time cap stopped them, not the work budget, which they did not use up.
    import time as time_module

    from dracon.verify import structured

    W = 60
    real_clock, real_search = time_module.perf_counter, structured.shared.shared_max
    jump = {"s": 0.0}

    def search_then_cap(P, lo, hi, *, work, **kw):
        res = real_search(P, lo, hi, work=2 * W, **kw)
        jump["s"] = 1e9
        return res

    monkeypatch.setattr(time_module, "perf_counter", lambda: real_clock() + jump["s"])
    monkeypatch.setattr(structured.shared, "shared_max", search_then_cap)
    r = verify(planar3_design, gap=0.01, work=W, max_seconds=1e6)
    monkeypatch.undo()
    b = r.bounds["Ebar[0,1]"]
    # Preconditions of what is tested: the search stopped short of the gap after more than
    # --work cells and fewer than its n x --work.
    # (a round may overshoot its budget by a few cells)
    assert b.upper - b.lower > 0.01 * abs(b.lower) and W < b.work < 3 * W, (b.work, b.lower, b.upper)
    assert "time cap" in b.why and "work budget" not in b.why, b.why
    # and its advice is the cap, not more --work
    assert "a larger --max-seconds" in b.why and "more --work" not in b.why, b.why
