"""Experiment: does the articulated-body algorithm enclose M(q)^-1 of a 7-joint arm on larger cells?

``tools/probe_schur_inverse.py`` measured the reverse LDL^T of M's entries;
this measures Featherstone's articulated-body recursion itself, built as a
CasADi SX graph from the chain (q' = 0, no gravity, tau = e_j for each
column j; the shared pass from tip to base gives the articulated inertias
``I^A_k``, ``U_k = I^A_k s_k`` and the pivots ``D_k = s_k^T U_k + armature_k``),
evaluated in dracon's outward-rounded affine arithmetic
(:func:`dracon.verify.certify.float_affine.run_affine`) on seeded cubes 1/N of
the operating box (q1, on which M does not depend, fixed at its midpoint):

1. as it is: on how many cells every ``D_k`` is certified > 0 and every
   entry of M^-1 finite;
2. with each pivot clamped below by its a priori bound ``D_k >= s_k^T I_k s_k
   + armature_k`` (``I^A_k`` is the link's own spatial inertia plus PSD terms:
   ``I^A - U U^T / D`` is PSD by Cauchy-Schwarz), as ``fmax(D_k, bound)``, an
   identity of the real function: every cell is then finite, and the table
   gives the enclosures' width over the largest |M^-1| entry sampled on the
   cell (median of 16 cells, 64 samples each).

An experiment, not a certificate (the clamp constant is a float, lowered by
1e-9 relative). Usage::

    python tools/probe_aba_inverse.py [--case franka-panda]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from dracon import api
from dracon.verify.certify.float_affine import run_affine
from dracon.verify.certify.float_tape import FloatFunction
from dracon.verify.operating import operating_set


def skew(v):
    """(3, 3) SX: the cross-product matrix of ``v``."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def rotation(axis, angle):
    """(4, 4) SX: rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    a = ca.DM(axis)
    R = ca.cos(angle) * ca.DM.eye(3) + ca.sin(angle) * skew(a) + (1 - ca.cos(angle)) * (a @ a.T)
    return ca.vertcat(ca.horzcat(R, ca.DM.zeros(3, 1)), ca.DM([[0, 0, 0, 1]]))


def spatial_inertia(m, c, Ic):
    """(6, 6) DM, angular part first: mass ``m`` with centre ``c`` and inertia ``Ic`` about it."""
    cx = skew(ca.DM(c))
    return ca.vertcat(ca.horzcat(ca.DM(Ic) + m * cx @ cx.T, m * cx), ca.horzcat(m * cx.T, m * ca.DM.eye(3)))


def motion_transform(R, p):
    """(6, 6) SX: motion coordinates of the parent frame to those of a frame at pose (R, p) in it."""
    E = R.T
    return ca.vertcat(ca.horzcat(E, ca.SX.zeros(3, 3)), ca.horzcat(-E @ skew(p), E))


def aba_inverse(chain, q, clamp=False):
    """(M^-1 as (n, n) SX, [D_k]) by the articulated-body recursion with q' = 0 and no gravity."""
    n, Xs, Is, S, prev = chain.n, [], [], [], np.eye(4)
    for k, j in enumerate(chain.joints):
        A = ca.SX(prev @ j.origin) @ rotation(j.axis, q[k] + j.offset)  # the joint frame after rotation
        Xs.append(motion_transform(A[:3, :3], A[:3, 3]))
        Pr, Pp = j.post[:3, :3], j.post[:3, 3]
        Is.append(spatial_inertia(j.body.mass, Pr @ j.body.com + Pp, Pr @ j.body.inertia @ Pr.T))
        S.append(ca.DM(np.r_[j.axis, 0, 0, 0]))
        prev = j.post
    arm = [j.drive.armature for j in chain.joints]
    IA, U, D = [ca.SX(I) for I in Is], [None] * n, [None] * n
    for k in range(n - 1, -1, -1):
        U[k] = IA[k] @ S[k]
        D[k] = (S[k].T @ U[k])[0, 0] + arm[k]
        if clamp:
            D[k] = ca.fmax(D[k], (float((S[k].T @ Is[k] @ S[k])[0, 0]) + arm[k]) * (1 - 1e-9))
        if k > 0:
            IA[k - 1] = IA[k - 1] + Xs[k].T @ (IA[k] - U[k] @ U[k].T / D[k]) @ Xs[k]
    cols = []
    for col in range(n):
        pA, u = [ca.SX.zeros(6, 1) for _ in range(n)], [None] * n
        for k in range(n - 1, -1, -1):
            u[k] = (1.0 if k == col else 0.0) - (S[k].T @ pA[k])[0, 0]
            if k > 0:
                pA[k - 1] = pA[k - 1] + Xs[k].T @ (pA[k] + U[k] * (u[k] / D[k]))
        a, qdd = ca.SX.zeros(6, 1), []
        for k in range(n):
            a = Xs[k] @ a
            qdd.append((u[k] - (U[k].T @ a)[0, 0]) / D[k])
            a = a + S[k] * qdd[-1]
        cols.append(ca.vertcat(*qdd))
    return ca.horzcat(*cols), D


def probe(case, clamp, sizes=(4, 8, 16, 32, 64, 128), k=128):
    r = api.design(case=case)
    dyn, n = r.dynamics, r.design.n
    op = operating_set(r.design)
    lo, hi = np.asarray(op.lo[:n], float), np.asarray(op.hi[:n], float)
    q, mid = dyn.q, ca.DM(0.5 * (lo[0] + hi[0]))
    Minv, D = aba_inverse(dyn.chain, q, clamp)
    Minv, D = ca.substitute(Minv, q[0], mid), [ca.substitute(d, q[0], mid) for d in D]
    xs, Lo, Hi = q[1:], lo[1:], hi[1:]
    f, Mf = ca.Function("f", [xs], [Minv]), ca.Function("M", [xs], [ca.substitute(dyn.M_expr, q[0], mid)])
    pts = Lo + (Hi - Lo) * np.random.default_rng(0).random((20, n - 1))
    err = max(np.max(np.abs(np.array(f(x)) - np.linalg.inv(np.array(Mf(x))))) / np.max(np.abs(np.array(f(x))))
              for x in pts)
    tri = [(i, j) for i in range(n) for j in range(i + 1)]
    kern = FloatFunction.from_expr(ca.vertcat(*[Minv[i, j] for i, j in tri]), xs).kernel(tuple(range(len(tri))))
    kd = FloatFunction.from_expr(ca.vertcat(*D), xs).kernel(tuple(range(n)))
    print(f"{case}, pivots {'clamped by their a priori bounds' if clamp else 'as they are'}: the recursion's M^-1 "
          f"against numpy's inverse at 20 points: relative difference {err:.2g}")
    print(f"  {'N':>5} {'finite':>7} {'D_k certified > 0, k = 1..n':>40} {'width / max|M^-1| (median)':>27} "
          f"{'ms per cell':>12}")
    for N in sizes:
        w = (Hi - Lo) / N
        L = Lo + (Hi - Lo - w) * np.random.default_rng(1).random((k, n - 1))
        t = time.perf_counter()
        alo, ahi = run_affine(kern.val, L.T.copy(), (L + w).T.copy(), n - 1)
        ms = (time.perf_counter() - t) * 1e3 / k
        dlo, _ = run_affine(kd.val, L.T.copy(), (L + w).T.copy(), n - 1)
        fin = np.all(np.isfinite(alo) & np.isfinite(ahi), axis=0)
        ratios = []
        for c in range(0, k, 8):
            if fin[c]:
                vals = np.array([np.array(f(p))[tuple(zip(*tri))]
                                 for p in L[c] + w * np.random.default_rng(c).random((64, n - 1))])
                ratios.append(np.max((ahi[:, c] - alo[:, c]) / np.abs(vals).max()))
        pos = " ".join(f"{np.mean(dlo[i] > 0):.0%}" for i in range(n))
        print(f"  {N:>5} {fin.mean():>7.0%} {pos:>40} {np.median(ratios) if ratios else float('nan'):>27.3g} "
              f"{ms:>12.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="franka-panda")
    args = ap.parse_args(argv)
    for clamp in (False, True):
        probe(args.case, clamp)


if __name__ == "__main__":
    main()
