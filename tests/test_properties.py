"""Property tests over random planar chains (hypothesis).

For any planar chain of 1-4 links with random lengths, masses, centres of
mass, inertias and point masses, the derived M(q) must equal an independent
2-D composite-body formula (Jacobians of the centres of mass by central
differences of their positions; tolerance 1e-6 relative), be symmetric
positive definite, and C(q, 0) must vanish.
"""

import numpy as np
from hypothesis import given, settings, strategies as st

from dracon.design.dynamics import derive
from dracon.design.robot import PlanarLink, PointMass, planar_chain

pos = st.floats(0.1, 3.0, allow_nan=False, allow_infinity=False)


@st.composite
def chains(draw):
    n = draw(st.integers(1, 4))
    links = []
    for i in range(n):
        length = draw(pos)
        links.append(PlanarLink(
            f"j{i}", length, draw(pos), draw(st.floats(0.0, 1.0)) * length, draw(st.floats(0.01, 2.0)),  # inertia > 0: M > 0
            tuple(PointMass(draw(st.floats(0.0, 1.0)) * length, draw(pos))
                  for _ in range(draw(st.integers(0, 2)))),
        ))
    q = np.array([draw(st.floats(-3.0, 3.0)) for _ in range(n)])
    return links, q


def reference_M(links, q):
    """Composite-body M of a planar chain, independent of dracon's kinematics."""
    n = len(links)

    def coms(qq):
        th = np.cumsum(qq)
        base = np.zeros(2)
        out = []
        for k, lk in enumerate(links):
            u = np.array([np.cos(th[k]), np.sin(th[k])])
            parts = [(lk.mass, lk.com)] + [(pm.mass, pm.position) for pm in lk.point_masses]
            out.append([(m, base + s * u) for m, s in parts])
            base = base + lk.length * u
        return out

    h = 1e-6
    M = np.zeros((n, n))
    c0 = coms(q)
    for k, lk in enumerate(links):
        # Rotation: omega_k = sum_{j <= k} dq_j about the plane normal.
        M[: k + 1, : k + 1] += lk.inertia
        for p in range(len(c0[k])):
            J = np.zeros((2, n))
            for j in range(n):
                e = np.zeros(n)
                e[j] = h
                J[:, j] = (coms(q + e)[k][p][1] - coms(q - e)[k][p][1]) / (2 * h)
            M += c0[k][p][0] * J.T @ J
    return M


@settings(max_examples=40, deadline=None)
@given(chains())
def test_random_planar_chains(data):
    links, q = data
    d = derive(planar_chain("random", links))
    M = np.array(d.M(q))
    ref = reference_M(links, q)
    assert np.max(np.abs(M - ref)) <= 1e-6 * np.max(np.abs(ref))
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    assert np.max(np.abs(np.array(d.C(q, np.zeros_like(q))))) == 0.0
