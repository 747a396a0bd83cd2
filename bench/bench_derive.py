"""Benchmark: symbolic derivation of the dynamics, dracon (CasADi) vs sympy Kane.

What it measures
----------------
- **CasADi**: wall time of :func:`dracon.design.dynamics.derive` on a
  chain, i.e. building the CasADi SX expressions and the named functions
  ``M, C, c, g, fd, energy, E, D``. One untimed warm-up call, then
  ``--casadi-repeats`` (>= 20) timed calls in this process.
- **Kane** (baseline): wall time of a sympy.physics.mechanics model of the
  *same* chain -- ReferenceFrames, Points and RigidBodies built from the
  chain's joint transforms ``origin @ Rot(axis, q_i + offset) @ post``,
  bodies and gravity, velocities by ``v2pt_theory`` -- followed by
  ``KanesMethod.kanes_equations(bodies, loads)`` and reading
  ``mass_matrix`` and ``forcing``. No simplification. Each repeat runs in a
  fresh forked process (so sympy's cache starts cold every time, and a run
  can be stopped at ``--kane-timeout``); at most ``--kane-repeats`` runs,
  fewer if the next one would overrun ``--kane-budget``.

Models: ``spatial_7dof()`` (the target), plus ``yuan_book_arm()`` and
``planar_n_link(3)`` for context.

Cross-check: at one configuration drawn by ``np.random.default_rng(0)``,
Kane's mass matrix (``sympy.lambdify`` on symbols created here) must equal
``derive(chain).M(q)`` within 1e-9 relative (max-abs norm).

Targets (7-joint ``spatial_7dof``)
----------------------------------
- CasADi ``derive`` median <= 50 ms;
- Kane / CasADi median ratio >= 50x. If Kane is stopped at the timeout the
  ratio is reported as a lower bound (timeout / CasADi median).

Chain constants are passed to sympy with values within 1e-12 of an integer
made exact (e.g. ``cos(pi/2) = 6.1e-17`` in the DH twists becomes 0), as a
hand-written sympy model would have them; with the floats verbatim
(``--raw-floats``) Kane keeps the dead terms and is several times slower, so
the default makes the baseline faster and the ratio conservative.

Run ``python bench/bench_derive.py`` (about 2 minutes); exit status 1 if a
target or the cross-check fails.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import statistics
import sys
import time

import casadi as ca
import numpy as np
import sympy as sp
import sympy.physics.mechanics as me

from dracon.design import models
from dracon.design.dynamics import derive

TARGET_MODEL = "spatial-7dof"
TARGET_CASADI_S = 0.050
TARGET_RATIO = 50.0
RTOL = 1e-9

# name -> constructor; the target model last so its Kane runs come last.
CHAINS = {
    "yuan-book-1988-arm": models.yuan_book_arm,
    "planar-3-link": lambda: models.planar_n_link(3),
    "spatial-7dof": models.spatial_7dof,
}


# --------------------------------------------------------------------------
# sympy.physics.mechanics model of a SerialChain
# --------------------------------------------------------------------------


def _number(x, snap):
    """sympy number for a chain constant (exact integer if ``snap`` and close)."""
    x = float(x)
    if snap and abs(x - round(x)) < 1e-12:
        return sp.Integer(round(x))
    return sp.Float(x)


def _vector(frame, v, snap):
    """sympy Vector with components ``v`` (3,) in ``frame``."""
    out = me.Vector(0)
    for c, e in zip(v, (frame.x, frame.y, frame.z)):
        out += _number(c, snap) * e
    return out


def _fixed_frame(parent, name, rot, snap):
    """Frame rotated from ``parent`` by the constant 3x3 ``rot`` (child -> parent)."""
    if np.array_equal(rot, np.eye(3)):
        return parent
    dcm = sp.Matrix(3, 3, [_number(x, snap) for x in np.ravel(rot)])
    return parent.orientnew(name, "DCM", dcm)


def kane_model(chain, snap=True):
    """Kane's equations of ``chain`` with sympy.physics.mechanics.

    Parameters
    ----------
    chain : SerialChain
    snap : bool
        Make constants within 1e-12 of an integer exact.

    Returns
    -------
    kane : sympy.physics.mechanics.KanesMethod
        After ``kanes_equations``.
    q : list of sympy.Function
        Joint coordinates q1(t)..qn(t) (generalized speeds u_i = q_i').
    """
    n = chain.n
    q = me.dynamicsymbols(f"q1:{n + 1}")
    u = me.dynamicsymbols(f"u1:{n + 1}")
    N = me.ReferenceFrame("N")
    base = me.Point("O")
    base.set_vel(N, 0)
    gravity = _vector(N, chain.gravity, snap)
    frame, point = N, base
    bodies, loads = [], []
    for i, joint in enumerate(chain.joints):
        k = i + 1
        # origin: constant transform from the previous body frame.
        A = _fixed_frame(frame, f"A{k}", joint.origin[:3, :3], snap)
        O = point.locatenew(f"O{k}", _vector(frame, joint.origin[:3, 3], snap))
        O.v2pt_theory(point, N, frame)
        # joint rotation about its axis (in the joint frame A).
        axis = _vector(A, joint.axis, snap)
        B = me.ReferenceFrame(f"B{k}")
        B.orient_axis(A, axis, q[i] + _number(joint.offset, snap))
        B.set_ang_vel(A, u[i] * axis)
        # post: constant transform to the body frame F.
        F = _fixed_frame(B, f"F{k}", joint.post[:3, :3], snap)
        P = O.locatenew(f"P{k}", _vector(B, joint.post[:3, 3], snap))
        P.v2pt_theory(O, N, B)
        body = joint.body
        G = P.locatenew(f"G{k}", _vector(F, body.com, snap))
        G.v2pt_theory(P, N, F)
        I = body.inertia
        dyadic = me.inertia(
            F,
            *(_number(x, snap) for x in (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[1, 2], I[2, 0])),
        )
        mass = _number(body.mass, snap)
        bodies.append(me.RigidBody(f"L{k}", G, F, mass, (dyadic, G)))
        loads.append((G, mass * gravity))
        frame, point = F, P
    t = me.dynamicsymbols._t
    kd = [q[i].diff(t) - u[i] for i in range(n)]
    kane = me.KanesMethod(N, q_ind=q, u_ind=u, kd_eqs=kd)
    kane.kanes_equations(bodies, loads)
    return kane, q


def _kane_child(conn, name, snap, q_check):
    """Child process: time one Kane derivation, then optionally evaluate M."""
    chain = CHAINS[name]()
    t0 = time.perf_counter()
    kane, q = kane_model(chain, snap)
    M = kane.mass_matrix
    kane.forcing  # noqa: B018 -- part of the timed work
    elapsed = time.perf_counter() - t0
    conn.send(("time", elapsed))
    if q_check is not None:
        qs = sp.symbols(f"q1:{chain.n + 1}", real=True)  # our own symbols
        M_q = M.xreplace(dict(zip(q, qs)))
        f = sp.lambdify(qs, M_q, modules="numpy")
        conn.send(("M", np.array(f(*q_check), dtype=float)))
    conn.close()


def run_kane(name, snap, timeout, q_check=None, check_timeout=120.0):
    """One Kane repeat in a forked process.

    Returns
    -------
    elapsed : float or None
        Seconds, or None if stopped at ``timeout``.
    M : ndarray or None
        Kane's mass matrix at ``q_check`` (if requested and finished).
    """
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_kane_child, args=(child, name, snap, q_check), daemon=True)
    proc.start()
    child.close()
    elapsed = M = None
    try:
        if parent.poll(timeout):
            elapsed = parent.recv()[1]
            if q_check is not None and parent.poll(check_timeout):
                M = parent.recv()[1]
    except EOFError:
        pass
    finally:
        if proc.is_alive():
            proc.terminate()  # only this child, which we started
        proc.join()
        parent.close()
    return elapsed, M


# --------------------------------------------------------------------------
# CasADi timing
# --------------------------------------------------------------------------


def time_casadi(chain, repeats):
    """Seconds per ``derive(chain)`` call: list of ``repeats`` samples."""
    derive(chain)  # warm-up (first-call overheads), not counted
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        derive(chain)
        samples.append(time.perf_counter() - t0)
    return samples


# --------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------


def _fmt_s(s):
    if s is None:
        return "-"
    if s < 1.0:
        return f"{s * 1e3:.1f} ms"
    return f"{s:.2f} s"


def main(argv=None):
    """Run the benchmark and print the table; return the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--casadi-repeats", type=int, default=25)
    ap.add_argument("--kane-repeats", type=int, default=3)
    ap.add_argument(
        "--kane-timeout", type=float, default=120.0, help="stop one Kane run after this (s)"
    )
    ap.add_argument(
        "--kane-budget",
        type=float,
        default=100.0,
        help="no further Kane repeat of a model if it would end past this (s)",
    )
    ap.add_argument(
        "--raw-floats", action="store_true", help="pass chain floats to sympy verbatim"
    )
    args = ap.parse_args(argv)
    if args.casadi_repeats < 20:
        ap.error("--casadi-repeats: must be >= 20")
    snap = not args.raw_floats

    print(
        f"python {platform.python_version()}, casadi {ca.__version__}, "
        f"sympy {sp.__version__}, numpy {np.__version__}, {platform.machine()}"
    )
    print(f"sympy constants: {'near-integers made exact' if snap else 'verbatim floats'}")
    print()

    rows = []  # (method, name, n, median, min, repeats, ratio_text)
    casadi_med = {}
    failed = False

    for name, make in CHAINS.items():
        chain = make()
        s = time_casadi(chain, args.casadi_repeats)
        casadi_med[name] = statistics.median(s)
        rows.append(("casadi", name, chain.n, statistics.median(s), min(s), len(s), ""))

    checks = []  # (name, rel err or None, note)
    target_ratio = None  # (value, is_lower_bound)
    for name, make in CHAINS.items():
        chain = make()
        rng = np.random.default_rng(0)
        q_check = rng.uniform(-np.pi, np.pi, chain.n)
        samples, M_kane, timed_out = [], None, False
        t_start = time.perf_counter()
        while len(samples) < args.kane_repeats:
            want_M = not samples
            elapsed, M = run_kane(name, snap, args.kane_timeout, q_check if want_M else None)
            if elapsed is None:
                timed_out = True
                break
            samples.append(elapsed)
            if want_M:
                M_kane = M
            spent = time.perf_counter() - t_start
            if spent + max(samples) > args.kane_budget:
                break
        cas = casadi_med[name]
        if samples:
            med, lo = statistics.median(samples), min(samples)
            ratio, lower = med / cas, False
            ratio_txt = f"{ratio:.0f}x"
        else:
            med = lo = None
            ratio, lower = args.kane_timeout / cas, True
            ratio_txt = f">= {ratio:.0f}x (lower bound)"
        rows.append(
            (
                "kane" + (" (timeout)" if timed_out and not samples else ""),
                name,
                chain.n,
                med if samples else f"> {args.kane_timeout:.0f} s",
                lo,
                len(samples),
                ratio_txt,
            )
        )
        if name == TARGET_MODEL:
            target_ratio = (ratio, lower)
        if M_kane is None:
            checks.append((name, None, "not checked (Kane timed out)"))
        else:
            M_cas = np.array(derive(chain).M(q_check))
            rel = float(np.max(np.abs(M_kane - M_cas)) / np.max(np.abs(M_cas)))
            checks.append((name, rel, "PASS" if rel <= RTOL else "FAIL"))
            failed |= rel > RTOL

    # ---- table
    head = ("method", "model", "joints", "median", "min", "repeats", "Kane/CasADi")
    body = [
        (m, nm, str(n), med if isinstance(med, str) else _fmt_s(med), _fmt_s(lo), str(r), rt)
        for m, nm, n, med, lo, r, rt in rows
    ]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    line = "  ".join("{:<%d}" % w for w in widths)
    print(line.format(*head))
    print(line.format(*("-" * w for w in widths)))
    for r in body:
        print(line.format(*r))
    print()
    print("CasADi: derive() builds M, C, c, g, fd, energy, E, D;")
    print("Kane: kanes_equations + mass_matrix + forcing, each repeat in a fresh process.")
    print()

    # ---- cross-check
    print(f"mass-matrix cross-check, Kane vs derive().M at q ~ rng(0), tol {RTOL:g} rel:")
    for name, rel, note in checks:
        rel_txt = "-" if rel is None else f"{rel:.2e}"
        print(f"  {name:<20} rel err {rel_txt:<9} {note}")
    print()

    # ---- targets
    cas7 = casadi_med[TARGET_MODEL]
    ok_cas = cas7 <= TARGET_CASADI_S
    ratio, lower = target_ratio
    ok_ratio = ratio >= TARGET_RATIO
    print(f"targets ({TARGET_MODEL}, 7 joints):")
    print(
        f"  CasADi <= {TARGET_CASADI_S * 1e3:.0f} ms   median {_fmt_s(cas7):<12} "
        f"{'PASS' if ok_cas else 'FAIL'}"
    )
    bound = " (lower bound: Kane stopped at timeout)" if lower else ""
    print(
        f"  ratio >= {TARGET_RATIO:.0f}x      {('>= ' if lower else '') + f'{ratio:.0f}x':<19} "
        f"{'PASS' if ok_ratio else ('INCONCLUSIVE' if lower else 'FAIL')}{bound}"
    )
    failed |= not (ok_cas and ok_ratio)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
