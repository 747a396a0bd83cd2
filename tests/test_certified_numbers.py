"""Every number called certified is certified: the rho forms, the spectral
radius of Ebar and the matching norm in outward-rounded arithmetic, and the
compact graph's certified difference to the derived model.

References are independent: exact rational arithmetic (fractions), numpy
floats, dense sampling of the derived model.
"""

from __future__ import annotations

import math
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from dracon.verify.rho import elementwise_form, scalar_form, spectral_radius_bounds

F = Fraction


def _exact_scalar(E, D, Kx, Kb):
    E, D, Kx, Kb = (F(float(v)) for v in (E, D, Kx, Kb))
    return (D + E * (Kx + Kb)) / (1 - E)


def _float_scalar(E, D, Kx, Kb):
    return (D + E * (Kx + Kb)) / (1.0 - E)


def _exact_solve(A, b):
    """x with A x = b, in fractions (Gauss-Jordan; A small and regular)."""
    n = len(b)
    M = [[F(A[i][j]) for j in range(n)] + [F(b[i])] for i in range(n)]
    for c in range(n):
        p = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[p] = M[p], M[c]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [a - f * bb for a, bb in zip(M[r], M[c])]
    return [M[i][n] / M[i][i] for i in range(n)]


def _cases(seed, count, n):
    """Seeded nonnegative Ebar (spectral radius < 1), d, k."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        E = rng.uniform(0, 1, (n, n))
        E *= rng.uniform(0.3, 0.97) / max(abs(np.linalg.eigvals(E)))
        out.append((E, rng.uniform(0.1, 1e3, n), rng.uniform(0.1, 1e3, n)))
    return out


def test_scalar_form_rounds_outward_where_floats_round_down():
    # Search seeded cases for ones where the float formula lands below the
    # exact value (rounding matters there); the arb result must be >= the
    # exact value, within 1e-14 (relative) of it and 1e-12 of the float one.
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(2000):
        E, D, Kx, Kb = rng.uniform(0.01, 0.99), rng.uniform(0, 1e4), rng.uniform(0, 1e3), rng.uniform(0, 1e3)
        exact = _exact_scalar(E, D, Kx, Kb)
        flt = _float_scalar(E, D, Kx, Kb)
        if F(flt) >= exact:
            continue
        found += 1
        hi = scalar_form(E, D, Kx, Kb, 2)
        lo = scalar_form(E, D, Kx, Kb, 2, upward=False)
        assert hi[0] == hi[1] and F(hi[0]) >= exact > F(flt)
        assert F(lo[0]) <= exact
        assert F(hi[0]) - exact <= F(1e-14) * exact and F(lo[0]) >= exact * (1 - F(1e-14))
        assert abs(hi[0] - flt) <= 1e-12 * flt
    assert found > 100  # the float formula rounds down in a good share of cases


def test_scalar_form_none_when_norm_reaches_one():
    assert scalar_form(1.0, 1.0, 1.0, 1.0, 3) is None
    assert scalar_form(math.inf, 1.0, 1.0, 1.0, 3) is None


@pytest.mark.parametrize("n", [2, 3, 6])
def test_elementwise_form_is_sufficient_exactly(n):
    # The float solve can miss rho >= d + Ebar (k + rho) by rounding; the
    # arb one satisfies it in exact rational arithmetic, is >= the exact
    # least rho, and agrees with the float solve to 1e-12 (relative).
    float_misses = 0
    for E, d, k in _cases(n, 40, n):
        rho, radius = elementwise_form(E, d, k)
        assert rho is not None and radius < 1
        Ef = [[F(float(x)) for x in row] for row in E]
        df, kf = [F(float(x)) for x in d], [F(float(x)) for x in k]
        rhs = [df[i] + sum(Ef[i][j] * kf[j] for j in range(n)) for i in range(n)]
        IE = [[(1 if i == j else 0) - Ef[i][j] for j in range(n)] for i in range(n)]
        exact = _exact_solve(IE, rhs)
        rf = [F(x) for x in rho]
        for i in range(n):
            assert rf[i] >= exact[i]
            assert rf[i] >= df[i] + sum(Ef[i][j] * (kf[j] + rf[j]) for j in range(n))
        flt = np.linalg.solve(np.eye(n) - E, d + E @ k)
        np.testing.assert_allclose(rho, flt, rtol=1e-12)
        fr = [F(float(x)) for x in flt]
        float_misses += any(fr[i] < df[i] + sum(Ef[i][j] * (kf[j] + fr[j]) for j in range(n)) for i in range(n))
        lo, _ = elementwise_form(E, d, k, upward=False)
        assert all(F(lo[i]) <= exact[i] for i in range(n))
    assert float_misses > 0  # rounding matters in these cases


def test_spectral_radius_bounds_bracket_known_radii():
    # [[0, 1], [2, 0]] has spectral radius sqrt(2): lower^2 <= 2 <= upper^2 exactly.
    lo, hi = spectral_radius_bounds(np.array([[0.0, 1.0], [2.0, 0.0]]))
    assert F(lo) ** 2 <= 2 <= F(hi) ** 2 and hi - lo < 1e-14
    # Random nonnegative matrices: numpy's radius inside, bracket width <= 1e-13 relative.
    rng = np.random.default_rng(1)
    for _ in range(50):
        A = rng.uniform(0, 1, (4, 4))
        r = max(abs(np.linalg.eigvals(A)))
        lo, hi = spectral_radius_bounds(A)
        assert lo <= r * (1 + 1e-14) and r * (1 - 1e-14) <= hi and hi - lo <= 1e-13 * r
    # Reducible (a zero Perron component): still valid, upper >= radius.
    lo, hi = spectral_radius_bounds(np.array([[0.5, 0.0], [0.3, 0.2]]))
    assert lo <= 0.5 <= hi


# ---------------------------------------------------------------------------
# The compact graph: bounds certified for the derived model.


@pytest.fixture(scope="module")
def robust(stages):
    # api.design(case="yuan-book-1988-robust"), shared (tests/conftest.py)
    return stages.design(case="yuan-book-1988-robust")


def _derived_sample_max(result, m=4000, seed=7):
    """Dense seeded sample of the derived model: max |E_ij|, max |D_i|, lambda_max(M) (lower bounds of the sups)."""
    from dracon.design.split import sample_box
    from dracon.verify.operating import operating_set

    dyn, op = result.dynamics, operating_set(result.design)
    n = dyn.n
    X = sample_box(op.lo, op.hi, m, seed)
    m = X.shape[0]
    beta = np.tile(np.asarray(result.beta, float)[:, None], (1, m))
    E = np.array(dyn.E.map(m)(X[:, :n].T, beta)).reshape(n, m, n).transpose(1, 0, 2)
    D = np.array(dyn.D.map(m)(X[:, :n].T, X[:, n:2 * n].T, beta)).T
    M = np.array(dyn.M.map(m)(X[:, :n].T)).reshape(n, m, n).transpose(1, 0, 2)
    return np.abs(E).max(axis=0), np.abs(D).max(axis=0), np.linalg.eigvalsh(M)[:, -1].max()


def test_planted_compact_error_is_covered(robust):
    # A compact graph 2 % too small in E, D and M (twice the 1 % gap, so its
    # own brackets end below the derived model's values): the certified
    # difference widens every bound to cover the derived model's sampled
    # values (a lower bound of its sups; tolerance: none, exact comparisons).
    from dataclasses import replace

    from dracon.verify.checks import verify
    from dracon.verify.trig_model import compact_model

    cm = compact_model(robust)
    planted = replace(cm, E=0.98 * cm.E, D=0.98 * cm.D, M=0.98 * cm.M)
    res = verify(robust, compact=planted)
    Emax, Dmax, lmax = _derived_sample_max(robust)
    b, n = res.bounds, 2
    sE, sM = b["compact_vs_derived_E"].upper, b["compact_vs_derived_M"].upper
    uncovered = 0
    for i in range(n):
        for j in range(n):
            assert b[f"Ebar[{i},{j}]"].upper >= Emax[i, j]
            uncovered += b[f"Ebar[{i},{j}]"].upper - sE < Emax[i, j]
        assert b[f"d[{i}]"].upper >= Dmax[i]
        uncovered += b[f"d[{i}]"].upper - b[f"compact_vs_derived_D[{i}]"].upper < Dmax[i]
    assert b["lambda_max_M"].upper >= lmax and b["lambda_max_M"].upper - n * sM < lmax
    assert uncovered >= 4  # without the widening most bounds would miss the derived values
    # The certified difference finds the planted error: at least 2 % of the
    # sampled largest |E_ij| (sound), at most twice it (the enclosure's excess
    # at DIFFERENCE_WORK cells; measured 1.34x).
    assert 0.02 * Emax.max() <= sE <= 0.04 * Emax.max()


# robust_verify (tests/conftest.py): api.verify of the robust case at the
# default gap and work, shared with the other files that read it.


def test_true_compact_difference_is_tiny(robust_verify):
    # The real compact graph: certified sup |compact - derived| is far below
    # the 1 % gap (E 1e-6 absolute against entries of order 1; D 1e-2
    # relative to d; from the branch and bound at DIFFERENCE_WORK cells).
    res = robust_verify
    b = res.bounds
    assert b["compact_vs_derived_E"].upper < 1e-6
    assert b["compact_vs_derived_M"].upper < 1e-6 * b["lambda_max_M"].upper
    for i in range(2):
        assert b[f"compact_vs_derived_D[{i}]"].upper < 1e-2 * b[f"d[{i}]"].lower
        assert b[f"compact_vs_derived_D[{i}]"].arithmetic == "float"
    assert any("widened by the certified sup" in note for note in res.notes)


def test_rho_lines_never_contradict(robust_verify):
    # The robust case: the pointwise form's rounds certify a least rho, at most the design's (whose
    # rho check passes); with none certified (the same result without it) the table says "least rho
    # not certified", never "no finite rho", next to a passing rho check.
    res = robust_verify
    rho = next(c for c in res.checks if c.name == "rho")
    assert rho.verdict == "pass"
    assert np.all(np.array(res.rho_required["pointwise"]) <= np.array(res.rho_required["design"]))
    for r in (res, replace(res, rho_required={**res.rho_required, "pointwise": None})):
        text = r.summary()
        table = text[text.index("rho required by each form"):text.index("boundary layer")]
        point = next(x for x in table.splitlines() if x.strip().startswith("pointwise"))
        assert "no finite rho" not in point.split("/")[0]
        assert ("least rho not certified" in point) == (r.rho_required["pointwise"] is None)
    assert "design rho [77460.0, 35120.0]: certified sufficient by the pointwise form" in table
    assert res.rho_required["design_certified"] is True
    assert res.rho_required["design"] == [77460.0, 35120.0]
    # The paper's verdicts and the robust one's are unchanged: all pass but closure.
    assert [c.verdict for c in res.checks] == ["pass", "pass", "pass", "pass", "fail"]


def test_spectral_radius_of_ebar_is_certified_from_the_brackets(robust_verify):
    # Its ends are Collatz-Wielandt bounds at the Ebar bracket ends (arb):
    # numpy's radius of each end matrix lies inside (tolerance 1e-14 relative).
    b, n = robust_verify.bounds, 2
    lo = np.array([[b[f"Ebar[{i},{j}]"].lower for j in range(n)] for i in range(n)])
    hi = np.array([[b[f"Ebar[{i},{j}]"].upper for j in range(n)] for i in range(n)])
    r = b["spectral_radius_Ebar"]
    assert r.lower <= max(abs(np.linalg.eigvals(lo))) * (1 + 1e-14)
    assert r.upper >= max(abs(np.linalg.eigvals(hi))) * (1 - 1e-14)
    assert r.arithmetic.startswith("arb")
