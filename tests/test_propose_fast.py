"""The design helper's fast path: policy iteration for the pointwise LP, split LP terms.

References: scipy's linprog (HiGHS) with tight tolerances, an independent
LP solver, for least_rho; the casadi function itself, bit for bit, for
LPTerms' evaluation from the point-only parts.
"""

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog

from dracon.design.split import sample_box
from dracon.verify.operating import operating_set
from dracon.verify.rho import LPTerms, least_rho, pointwise_lp

# The paper's design and compact model are computed by that group's files
# anyway (tests/conftest.py's memo and trig_model's cache).
pytestmark = pytest.mark.xdist_group("paper")


def _tight_lp(a, B, scale):
    """The pointwise LP by HiGHS with feasibility tolerances 1e-10 (not pointwise_lp's 1e-7)."""
    k, n = a.shape
    amax = float(np.max(a))
    A_ub = (B - scale * np.eye(n)[None]).reshape(k * n, n)
    res = linprog(np.ones(n), A_ub=A_ub, b_ub=-(a / amax).reshape(k * n), bounds=[(0, None)] * n,
                  method="highs", options={"primal_feasibility_tolerance": 1e-10,
                                           "dual_feasibility_tolerance": 1e-10})
    return res.status, (res.x * amax if res.status == 0 else None)


def _instance(rng):
    n = int(rng.integers(1, 5))
    k = int(rng.integers(1, 30))
    a = rng.uniform(0.01, 1.0, (k, n)) * 10.0 ** rng.uniform(-3, 3)
    # Row sums of B around scale: about half the instances are infeasible.
    B = rng.uniform(0.0, 1.0, (k, n, n))
    B *= rng.uniform(0.3, 1.4) / B.sum(axis=2, keepdims=True).max()
    return a, B, float(rng.choice([1.0, 1 / 1.05]))


def test_least_rho_is_the_lp_optimum_on_random_instances():
    rng = np.random.default_rng(7)
    feasible = infeasible = 0
    for _ in range(100):
        a, B, scale = _instance(rng)
        got = least_rho(a, B, scale)
        status, ref = _tight_lp(a, B, scale)
        assert got is not None  # these instances are well conditioned: always decided
        if got.feasible:
            feasible += 1
            assert status == 0
            # The least element is the LP's unique optimum: equal to HiGHS's
            # within its tolerance 1e-10 on the scaled LP (amplified by at
            # most 1/(1 - r) ~ 1e3 here).
            np.testing.assert_allclose(got.rho, ref, rtol=1e-6)
            # Feasible in the original units, as tight as rounding allows.
            lhs = a + B @ got.rho
            assert np.max(lhs - scale * got.rho) <= 1e-12 * np.max(scale * got.rho)
        else:
            infeasible += 1
            assert status == 2
    # Both outcomes occur (the test is not vacuous either way).
    assert feasible > 20 and infeasible > 20


def test_least_rho_is_below_every_feasible_point():
    # rho* <= any feasible rho: compare with HiGHS under other weights (the
    # least element minimizes every positive weighting) and with a feasible
    # point scaled up.
    rng = np.random.default_rng(3)
    done = 0
    while done < 20:
        a, B, scale = _instance(rng)
        got = least_rho(a, B, scale)
        if got is None or not got.feasible:
            continue
        k, n = a.shape
        w = rng.uniform(0.1, 10.0, n)
        res = linprog(w, A_ub=(B - scale * np.eye(n)[None]).reshape(k * n, n), b_ub=-a.reshape(k * n),
                      bounds=[(0, None)] * n, method="highs")
        # HiGHS's vertex may violate its constraints by 1e-7 (relative), so
        # it can sit that much below rho*.
        assert np.all(got.rho <= res.x * (1 + 1e-6) + 1e-7 * np.max(a))
        done += 1


def test_least_rho_undecided_and_degenerate_inputs():
    # A row with a = 0 everywhere: no strictly positive a_pi, so no proof either way.
    a = np.array([[1.0, 0.0], [2.0, 0.0]])
    B = np.full((2, 2, 2), 0.1)
    assert least_rho(a, B) is None
    # Spectral radius of one point's B exactly 1: singular, left to the LP solver.
    assert least_rho(np.array([[1.0]]), np.array([[[1.0]]])) is None
    # One point, r(B) = 2 > 1: rho = a / (1 - 2) < 0 proves infeasibility, as HiGHS finds.
    lp = least_rho(np.array([[1.0]]), np.array([[[2.0]]]))
    assert lp is not None and not lp.feasible and not pointwise_lp(np.array([[1.0]]), np.array([[[2.0]]])).feasible
    # One point, scalar: rho = a / (s - b) exactly.
    lp = least_rho(np.array([[3.0]]), np.array([[[0.5]]]), scale=1.0)
    assert lp.feasible and lp.rho[0] == 6.0
    # All a = 0: no positive rho (pointwise_lp says the same).
    assert not least_rho(np.zeros((3, 2)), np.zeros((3, 2, 2))).feasible


@pytest.fixture(scope="module")
def paper_terms(paper_design, paper_lp_terms):
    opset = operating_set(paper_design.design)
    ab = paper_lp_terms
    S = sample_box(opset.lo, opset.hi, 256, 0)
    return paper_design, ab, S


def _betas(b0, n, rng, count):
    return [np.full(n, b0)] + [b0 * np.exp(rng.normal(0, 2, n)) for _ in range(count)]


def test_lp_terms_from_point_only_parts_are_the_casadi_doubles(paper_terms):
    result, ab, S = paper_terms
    terms = LPTerms(ab, S)
    assert terms.uses_parts  # the paper's arm's rest of the graph is plain arithmetic
    rng = np.random.default_rng(11)
    for beta in [np.array([0.003938, 0.01958])] + _betas(result.beta_optimal.scalar, 2, rng, 6):
        a, B = terms(beta)
        ea, eB = terms.exact(beta)
        # Same IEEE operations in the same order: equal bit for bit (tolerance 0).
        assert np.array_equal(a, ea) and np.array_equal(B, eB)
    assert terms.uses_parts  # the first call's comparison kept the fast path


def _hand_made_ab(op):
    """An n = 2 ab-like function with a sign (friction-like) in its point-only part."""
    X, b = ca.SX.sym("X", 6), ca.SX.sym("beta", 2)
    m = ca.vertcat(2.0 + ca.cos(X[0]), 0.3 * ca.sin(X[1]) * ca.sign(X[3]))
    E = ca.vertcat(m[0] / b[0] - 1.0, op(m[1], b[1]))
    k = ca.vertcat((3.0 * X[0] + X[2] + X[4]) / b[0], (X[1] - X[5]) / b[1])
    a = ca.vertcat(ca.fabs(-(X[3] / b[0])) + ca.fabs(E[0]) * ca.fabs(k[0]), ca.fabs(E[1]) * ca.fabs(k[1]))
    return ca.Function("ab", [X, b], [a, ca.vertcat(ca.fabs(E[0]), ca.fabs(E[1]), 0.5 * ca.fabs(E[0]),
                                                    ca.fabs(E[1]) + 1.0)])


def test_lp_terms_split_on_other_graphs_and_fallbacks():
    pts = np.random.default_rng(5).uniform(-1, 1, (9, 6))
    rng = np.random.default_rng(6)
    # Plain arithmetic past the point-only part: split, and bit for bit equal.
    terms = LPTerms(_hand_made_ab(lambda x, y: x / y), pts)
    assert terms.uses_parts
    for beta in _betas(1.0, 2, rng, 5):
        fa, fB = terms.fast(beta)
        ea, eB = terms.exact(beta)
        assert np.array_equal(fa, ea) and np.array_equal(fB, eB)  # tolerance 0
    # An exp of beta (not reproduced exactly by numpy): no split, ab itself.
    terms = LPTerms(_hand_made_ab(lambda x, y: x * ca.exp(y)), pts)
    assert not terms.uses_parts
    a, B = terms(np.array([0.7, 1.9]))
    assert np.array_equal(a, terms.exact(np.array([0.7, 1.9]))[0])


class _Off(LPTerms):
    def fast(self, beta):
        a, B = super().fast(beta)
        return a * (1 + 1e-15), B


def test_lp_terms_keep_to_the_function_when_the_first_comparison_fails(paper_terms):
    _, ab, S = paper_terms
    terms = _Off(ab, S)
    for beta in ([0.004, 0.02], [0.01, 0.01]):
        a, B = terms(np.array(beta))
        ea, eB = terms.exact(np.array(beta))
        assert np.array_equal(a, ea) and np.array_equal(B, eB)  # tolerance 0: ab's own values
    assert not terms.uses_parts


def test_least_rho_agrees_with_highs_on_the_paper_arms_lps(paper_terms):
    # The search's LPs on the paper's arm at betas around its optimum: the
    # same verdict as the tight LP, rho within 1e-9 (relative) of it, and
    # within 1e-6 of pointwise_lp's (HiGHS's default tolerance 1e-7).
    result, ab, S = paper_terms
    terms = LPTerms(ab, S)
    rng = np.random.default_rng(2)
    verdicts = set()
    for beta in [np.array([0.003938, 0.01958])] + [np.array([0.003938, 0.01958]) * np.exp(rng.normal(0, 1.5, 2))
                                                   for _ in range(7)]:
        a, B = terms(beta)
        got = least_rho(a, B, 1 / 1.05)
        status, ref = _tight_lp(a, B, 1 / 1.05)
        assert got is not None and got.feasible == (status == 0)
        verdicts.add(got.feasible)
        if got.feasible:
            np.testing.assert_allclose(got.rho, ref, rtol=1e-9)
            std = pointwise_lp(a, B, scale=1 / 1.05)
            if std.feasible:
                np.testing.assert_allclose(got.rho, std.rho, rtol=1e-6)
    assert verdicts == {True, False}
