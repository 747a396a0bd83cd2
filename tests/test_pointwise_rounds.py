"""The pointwise form's decision searches and exchange rounds (verify/exchange.py, shared_max(threshold=))."""

import casadi as ca
import numpy as np
import pytest

from dracon.verify import exchange
from dracon.verify.certify.shared import shared_max
from dracon.verify.exchange import RatioSampler, RoundOutcome
from dracon.verify.operating import operating_set, quantities
from dracon.verify.rho import lp_terms_function, pointwise_lhs
from dracon.verify.structured import pointwise_problem_on
from dracon.verify.verdicts import Bound


@pytest.fixture(scope="module")
def paper_ratio(paper_design):
    """The structured pointwise problem (shared_max's) of the paper's arm on a sub-box of 4 % of its set,
    and the ratios on the derived graph built here from pointwise_lhs (the independent float evaluation)."""
    Q, op = quantities(paper_design, compact=False), operating_set(paper_design.design)
    rho = np.array([j.rho for j in paper_design.design.joints])
    P, idx, Xr = pointwise_problem_on(paper_design, Q, op.lo, op.hi, rho)
    lo0, hi0 = op.lo[idx], op.hi[idx]
    lo = lo0 + 0.3 * (hi0 - lo0)
    hi = lo + 0.04 * (hi0 - lo0)
    f = ca.Function("r", [Xr], [ca.substitute(pointwise_lhs(Q, rho), Q.X[idx.tolist()], Xr)])
    plain = shared_max(P, lo, hi, gap=0.05, work=20_000)
    return P, f, lo, hi, plain


def _fields(res):
    return [(r.lower, r.upper, None if r.witness is None else r.witness.tolist(), r.work, r.status, r.notes)
            for r in res]


def test_no_threshold_is_the_plain_search(paper_ratio):
    # threshold=None is the default: the same results, bit for bit
    P, _, lo, hi, plain = paper_ratio
    assert _fields(shared_max(P, lo, hi, gap=0.05, work=20_000, threshold=None)) == _fields(plain)


def test_threshold_above_the_sup_passes_below_it(paper_ratio):
    # T 10 % above the plain search's certified max: every row's certified bound <= T, and 10^4 seeded
    # samples of the derived graph stay below the bound (relative 1e-12: the float evaluation)
    P, f, lo, hi, plain = paper_ratio
    T = 1.1 * max(r.upper for r in plain)
    res = shared_max(P, lo, hi, gap=0.05, work=20_000, threshold=T)
    up_ = max(r.upper for r in res)
    assert up_ <= T and res[0].notes == ["at most the threshold"]
    S = lo + (hi - lo) * np.random.default_rng(3).random((10_000, lo.size))
    assert np.max(np.asarray(f.map(10_000)(S.T), float)) <= up_ * (1 + 1e-12)


def test_threshold_below_the_sup_stops_at_a_witness(paper_ratio):
    # T 10 % below the plain search's attained max: a row is certainly above T at a point of the box,
    # and the derived graph's CasADi float value there is > T too (no tolerance needed: 10 % margin
    # against rounding of order 1e-15); the search stops with "above threshold"
    P, f, lo, hi, plain = paper_ratio
    T = 0.9 * max(r.lower for r in plain)
    res = shared_max(P, lo, hi, gap=0.05, work=20_000, threshold=T)
    k = int(np.argmax([r.lower for r in res]))
    w = res[k].witness
    assert res[k].lower > T and "above threshold" in res[k].notes
    assert np.all(lo <= w) and np.all(w <= hi)
    assert float(np.asarray(f(w), float).ravel()[k]) > T
    assert res[k].work <= plain[0].work


def test_sampler_ratios_are_the_derived_graph(paper_design, paper_lp_terms):
    # the float search's ratios from the LP's terms equal pointwise_lhs on the derived graph at any rho
    # (200 seeded points of the set, relative 1e-12)
    Q, op = quantities(paper_design, compact=False), operating_set(paper_design.design)
    beta = np.asarray(paper_design.beta, float)
    s = RatioSampler(paper_lp_terms, beta, op.lo, op.hi, count=200, seed=5)
    rho = np.array([300.0, 70.0])
    f = ca.Function("r", [Q.X], [pointwise_lhs(Q, rho)])
    ref = np.asarray(f.map(200)(s.X.T), float).T
    assert np.allclose(s.ratios(rho, s.a, s.B), ref, rtol=1e-12, atol=0)


def test_rounds_rho_survives_dense_sampling(robust_verify):
    # The robust case (2 joints, certify_le rounds): the certified rho of the pointwise form is never
    # violated by 2 x 10^4 seeded points of the operating set (half with the velocities and references
    # at their ends), on the derived graph in CasADi floats (max ratio <= 1 + 1e-12: the float rounding)
    res = robust_verify
    form = {c.name: c for c in res.forms}["pointwise_form"]
    rho = np.array(res.rho_required["pointwise"])
    assert form.verdict == "pass" and np.all(rho >= np.array(res.rho_required["pointwise_lower"]))
    design = res.design
    Q, op = quantities(design, compact=False), operating_set(design.design)
    n = design.design.n
    rng = np.random.default_rng(11)
    X = op.lo + (op.hi - op.lo) * rng.random((20_000, op.lo.size))
    X[::2, n:] = np.where(rng.random((10_000, 2 * n)) < 0.5, op.lo[n:], op.hi[n:])
    vals = np.asarray(ca.Function("r", [Q.X], [pointwise_lhs(Q, rho)]).map(20_000)(X.T), float)
    assert np.max(vals) <= 1 + 1e-12


class _Limits:
    work = 100_000

    @staticmethod
    def expired():
        return False


class _Run:
    """What pointwise_form reads of a verification run (verify/checks.py), without its searches."""

    def __init__(self, design):
        op = operating_set(design.design)
        # a gap below the ladder's smaller margins, so that it does not end the rounds first
        self.result, self.lo, self.hi, self.gap = design, op.lo, op.hi, 1e-4
        self.bounds, self.limits, self.said = {}, _Limits(), []

    def say(self, text):
        self.said.append(text)

    def report(self, bound):
        pass


class _NoSlack:
    @staticmethod
    def ratio(rho, k_sup):
        return 0.0


def test_rounds_replay_a_margin_after_a_point_above_then_tighten(robust_verify, monkeypatch):
    # The ladder's control flow (exchange's module docstring), with the certified decisions scripted
    # (above, pass, pass, undecided) on the robust case's real LP terms and float exchange: a round
    # that finds a point above before any pass is played again at the same margin with that point
    # added to the LP's set; each pass tightens the margin; the first round that does not pass after
    # a pass ends the rounds, and the form's rho is the tightest pass's candidate
    design = robust_verify.design
    run = _Run(design)
    above = 0.5 * (run.lo + run.hi)
    script = iter([("above", above[None]), ("pass", np.zeros((0, run.lo.size))),
                   ("pass", np.zeros((0, run.lo.size))), ("undecided", np.zeros((0, run.lo.size)))])
    cands = []

    def scripted(run_, name, cand, slack, work, hints, structured=None):
        verdict, pts = next(script)
        cands.append(np.array(cand))
        b = Bound(name, 0.9, 0.99 if verdict == "pass" else 1.2, above, "decided", 0.0, 1, "float")
        return RoundOutcome(verdict, b, pts, "scripted")

    monkeypatch.setattr(exchange, "decide_round", scripted)
    rho_req = {}
    check = exchange.pointwise_form(run, rho_req, np.array([j.rho for j in design.design.joints]), _NoSlack(),
                                    np.zeros(design.design.n), lp_terms_function(design))
    asked = [t for t in run.said if t.startswith("certifying")]
    margins = [t.split("1/(1 + ")[1].split(")")[0] for t in asked]
    sizes = [int(t.split("least rho on ")[1].split(" ")[0]) for t in asked]
    # the robust case meets no margin above 0.05 on the points (those are passed over without a search)
    ladder = [f"{m:g}" for m in exchange.ROUND_MARGINS]
    k = ladder.index(margins[0])
    assert margins == [ladder[k], ladder[k], ladder[k + 1], ladder[k + 2]]
    assert sizes[1] >= sizes[0] + 1  # the point above joined the LP's set
    assert check.verdict == "pass" and f"1/(1 + {margins[2]})" in check.message and "not tighter: round 3" in check.message
    assert rho_req["pointwise"] == cands[2].tolist()
    assert [b.why == "" for b in (run.bounds[f"pointwise_ratio_least_rho[{k}]"] for k in range(4))] == \
        [False, True, True, False]  # a why for each round that did not pass


def test_a_decided_round_shows_what_it_decided_not_a_gap():
    # a round stops once it knows which side of 1 the ratio is on: its gap column says that side
    # (the bracket's width is not a target missed); a bracket that straddles 1 keeps its gap
    x = np.zeros(6)
    below = Bound("pointwise_ratio_least_rho[0]", 0.8, 0.97, x, "decided", 0.0, 26, "float")
    above = Bound("pointwise_ratio_least_rho[1]", 1.2, 1.6, x, "decided", 0.0, 9, "float")
    open_ = Bound("pointwise_ratio_least_rho[2]", 0.99, 1.02, x, "budget", 0.0, 2000, "float")
    assert (below.gap_text(), above.gap_text(), open_.gap_text()) == ("<= 1", "> 1", "3.03%")
    assert below.headline().endswith("] decided <= 1, decided") and "] gap 3.03%, budget" in open_.headline()


def test_progress_of_a_max_over_rows_shows_its_attained_end(paper_ratio):
    # The pointwise ratio asks for max_i sup ratio_i only: the progress line's bracket is that
    # quantity's, so its lower end is the largest row's attained value (it was the smallest row's,
    # which read as far below the result). A clock that moves 1 s a call makes every round report.
    P, _, lo, hi, plain = paper_ratio
    ticks, seen = iter(range(10**6)), []
    res = shared_max(P, lo, hi, gap=0.05, work=20_000, progress=seen.append, clock=lambda: float(next(ticks)))
    assert [(r.lower, r.upper) for r in res] == [(r.lower, r.upper) for r in plain]  # the clock changes nothing
    lows = [r.lower for r in res]
    assert seen and min(lows) < seen[-1]["lower"] <= max(lows)
    assert all(a["lower"] <= b["lower"] for a, b in zip(seen, seen[1:]))  # attained values only grow
