"""The host checks: strict builds, back-to-back against CasADi, NaN, decentralization, symbols, loop.

Tolerances and metrics are those of :mod:`dracon.codegen.report`.
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np

from dracon.codegen import harness as hz
from dracon.codegen.build import compile_check
from dracon.codegen.emit import MATH_FUNCTIONS, CodegenError
from dracon.codegen.reference_run import REFERENCE_ATOL, REFERENCE_RTOL, BackgroundRun
from dracon.codegen.report import SIL_TOLERANCE, TOLERANCE, Check, rel_error
from dracon.codegen.sources import PLANT_SUBSTEPS
from dracon.codegen.toolchain import SANITIZE, STRICT, run
from dracon.simulate import SimulationError

__all__ = ["run_all", "HOST_FLAGS", "DOUBLE_SYMBOLS", "allowed_undefined", "undefined_symbols",
           "defined_symbols", "double_instructions", "sil_errors", "reference_runs"]

# -ffp-contract=off: the reference (CasADi's virtual machine) never fuses a
# multiply and an add; x86-64 without -mfma would not either.
HOST_FLAGS = (*STRICT, "-ffp-contract=off")
_PAIRS = [p for p in MATH_FUNCTIONS.values() if p[0] not in ("SQ", "SIGN")]
# Symbols that mean double arithmetic in a float object.
DOUBLE_SYMBOLS = frozenset({p[0] for p in _PAIRS} | {"__aeabi_f2d", "__aeabi_d2f", "__extendsfdf2",
                                                     "__truncdfsf2"})
_DOUBLE_INSN = re.compile(r"\b(v?cvtss2sd|v?cvtsd2ss|v?addsd|v?subsd|v?mulsd|v?divsd|v?sqrtsd|v?maxsd|"
                          r"v?minsd|v?u?comisd)\b")


def allowed_undefined(precision):
    """The only external symbols a controller object may use: libm of its precision."""
    return frozenset(p[0 if precision == "double" else 1] for p in _PAIRS)


def undefined_symbols(obj, nm="nm"):
    """set of str: undefined symbols of an object file."""
    out, _ = run([nm, "-u", obj], what=nm)
    return {line.split()[-1] for line in out.decode().splitlines() if line.strip()}


def defined_symbols(obj, nm="nm"):
    """list of (type, name): defined symbols of an object file (``nm --defined-only``)."""
    out, _ = run([nm, "--defined-only", obj], what=nm)
    rows = [line.split() for line in out.decode().splitlines() if line.strip()]
    return [(r[1], r[2]) for r in rows if len(r) == 3]


def double_instructions(obj):
    """list of str: x86 double-precision instructions in an object's disassembly."""
    out, _ = run(["objdump", "-d", obj], what="objdump")
    return sorted(set(_DOUBLE_INSN.findall(out.decode())))


def reference_runs(b):
    """The loop check's two cvodes runs (reference, 10x looser), started in the background."""
    ref = BackgroundRun(b.dr, b.gen.period, b.gen.t_end)
    loose = BackgroundRun(b.dr, b.gen.period, b.gen.t_end, 10 * REFERENCE_RTOL, 10 * REFERENCE_ATOL)
    return ref, loose


def run_all(b, rng, count, *, loop=True):
    """Every host check of a build; returns a list of Check."""
    # The loop's reference runs are the costliest part: they run while the rest is built and compared.
    runs = reference_runs(b) if loop and b.gen.precision == "double" else ()
    try:
        return _run_all(b, rng, count, runs)
    finally:
        for r in runs:
            r.close()


def _run_all(b, rng, count, runs):
    prec = b.gen.precision
    checks = []
    gcc, exe = compile_check(b, "gcc", HOST_FLAGS, "gcc", "gcc strict")
    checks.append(gcc)
    c, clang_exe = compile_check(b, "clang", HOST_FLAGS, "clang", "clang strict")
    checks.append(c)
    c, san_exe = compile_check(b, "gcc", (*HOST_FLAGS, *SANITIZE), "san", "gcc sanitizers build")
    checks.append(c)
    if exe is None:
        return checks
    inputs = _inputs(b, rng, count)
    gcc_out = {}  # the gcc build's outputs on every input, shared by the comparisons below
    checks += _back_to_back(b, exe, inputs, "gcc", gcc_out)
    for other, tag in ((clang_exe, "clang"), (san_exe, "sanitizers")):
        if other is not None:
            checks += _same_as(b, gcc_out, other, inputs, tag)
    checks.append(_nan_check(b, exe, rng))
    checks.append(_decentralized(b, exe, rng))
    objs = b.objects("gcc", HOST_FLAGS, "gcc")
    checks.append(_symbols(b, [objs[s] for s in b.controller]))
    if prec == "float":
        checks.append(_float_only(b, [objs[s] for s in b.controller]))
    elif runs:
        checks.append(_sil(b, runs))
    return checks


def _inputs(b, rng, count):
    """{("s", k) or ("d", k) or ("f", 0): {class: X}} with X already rounded for the precision."""
    d, fns, prec = b.dr.design, b.gen.functions, b.gen.precision
    out = {}
    for k in range(1, b.gen.n + 1):
        classes = hz.law_inputs(fns.steps[k - 1], b.dr.joints[k - 1], d.joints[k - 1], rng, count)
        out[("s", k)] = {c: hz.as_precision(X, prec) for c, X in classes.items()}
        T = hz.desired_inputs(fns.breakpoints[k - 1], rng, 2000, b.gen.t_end)
        if prec == "float":
            # A float t within ~1 ulp of a breakpoint may fall on the other piece
            # than its double value; r jumps there (the trapezoid's acceleration).
            cuts = np.array(fns.breakpoints[k - 1])
            T = hz.as_precision(T[np.min(np.abs(T - cuts[None, :]), axis=1) > 1e-5], prec)
        out[("d", k)] = {"times": T}
    out[("f", 0)] = {"workspace": hz.as_precision(hz.plant_inputs(d, rng, 2000), prec)}
    return out


def _function(b, mode, k):
    fns = b.gen.functions
    return {"s": lambda: fns.steps[k - 1], "d": lambda: fns.desired[k - 1], "f": lambda: fns.fd}[mode]()


def _back_to_back(b, exe, inputs, tag, outputs):
    """Back-to-back against CasADi; fills ``outputs[(mode, k, class)]`` with the C outputs."""
    tol = TOLERANCE[b.gen.precision]
    worst = {"law": (0.0, ""), "desired": (0.0, ""), "plant": (0.0, "")}
    total = {"law": 0, "desired": 0, "plant": 0}
    for (mode, k), classes in inputs.items():
        kind = {"s": "law", "d": "desired", "f": "plant"}[mode]
        f = _function(b, mode, k)
        for cls, X in classes.items():
            C = outputs[(mode, k, cls)] = hz.run_harness(exe, mode, k, X, b.gen.n, cwd=b.root)
            e = rel_error(C, hz.reference(f, X))
            total[kind] += len(X)
            if e >= worst[kind][0]:
                worst[kind] = (e, f"{f.name()}/{cls}")
    out = []
    for kind, (e, where) in worst.items():
        out.append(Check(f"back-to-back {kind} ({tag} vs CasADi)", bool(e <= tol[kind]),
                         f"{total[kind]} inputs; worst at {where}; metric: max |C - CasADi| / max |CasADi| "
                         f"per output and input class", e, tol[kind]))
    return out


def _same_as(b, gcc_out, other, inputs, tag):
    """The other build gives the same outputs as the gcc build's ``gcc_out`` (sanitizers: and runs clean)."""
    worst = 0.0
    try:
        for (mode, k), classes in inputs.items():
            for cls, X in classes.items():
                A = gcc_out[(mode, k, cls)]
                B = hz.run_harness(other, mode, k, X, b.gen.n, cwd=b.root)
                worst = max(worst, rel_error(B, A))
    except CodegenError as exc:
        return [Check(f"{tag} build runs clean", False, str(exc)[:2000])]
    tol = TOLERANCE[b.gen.precision]["plant"]
    return [Check(f"{tag} build agrees with gcc", bool(worst <= tol),
                  "every back-to-back input (incl. huge errors); same metric as back-to-back", worst, tol)]


def _nan_check(b, exe, rng):
    """NaN / inf in each input: the C outputs are NaN exactly where CasADi's are, equal elsewhere."""
    bad = []
    n_rows = 0
    for k in range(1, b.gen.n + 1):
        f = b.gen.functions.steps[k - 1]
        base = hz.law_inputs(f, b.dr.joints[k - 1], b.dr.design.joints[k - 1], rng, 200)["typical"]
        variants = [(j, v) for j in range(6) for v in (np.nan, np.inf, -np.inf)]
        blocks = []
        for j, v in variants:
            X = hz.as_precision(base.copy(), b.gen.precision)
            X[:, j] = v
            blocks.append(X)
        # One harness run and one CasADi map for all variants of the joint (rows are independent).
        X_all = np.vstack(blocks)
        C_all, R_all = hz.run_harness(exe, "s", k, X_all, b.gen.n, cwd=b.root), hz.reference(f, X_all)
        for i, (j, v) in enumerate(variants):
            rows = slice(i * len(base), (i + 1) * len(base))
            C, R = C_all[rows], R_all[rows]
            n_rows += len(base)
            if not np.array_equal(np.isnan(C), np.isnan(R)):
                bad.append(f"j{k} input {f.name_in(j)} = {v}: NaN pattern differs")
                continue
            fin = ~np.isnan(R) & ~np.isinf(R)
            if not np.array_equal(C[~fin & ~np.isnan(R)], R[~fin & ~np.isnan(R)]) or np.any(np.abs(C[fin] - R[fin]) > TOLERANCE[b.gen.precision]["law"] * np.maximum(1, np.abs(R[fin]))):
                bad.append(f"j{k} input {f.name_in(j)} = {v}: non-NaN outputs differ")
    return Check("NaN/inf inputs give CasADi's defined result", not bad,
                 "; ".join(bad[:5]) or f"{n_rows} rows with NaN/+-inf in each input: NaN in exactly the "
                 "outputs CasADi gives NaN (a NaN reaching s gives NaN u, s, psi, w_next), others equal")


def _arm_function(b):
    """The arm built from the generated Functions: (q, dq, t, w) -> (tau, w_next)."""
    n, fns = b.gen.n, b.gen.functions
    q, dq, w = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("w", n)
    t = ca.SX.sym("t")
    tau, wn = [], []
    for i in range(n):
        qd, dqd, r = fns.desired[i](t)
        y = fns.steps[i](q[i], dq[i], qd, dqd, r, w[i])
        tau.append(y[0])
        wn.append(y[3])
    x = ca.vertcat(q, dq, t, w)
    return ca.jacobian(ca.vertcat(*tau, *wn), x).sparsity()


def _decentralized(b, exe, rng):
    """Joint i's function has joint i's inputs only; the C arm's dependencies equal CasADi's sparsity."""
    n = b.gen.n
    problems = []
    for i, f in enumerate(b.gen.functions.steps):
        if f.n_in() != 6 or any(f.nnz_in(j) != 1 for j in range(6)):
            problems.append(f"{f.name()}: inputs are not 6 scalars of joint {i + 1}")
    for k in range(1, n + 1):
        text = b.gen.files[f"{b.gen.prefix}_j{k}.c"]
        others = {m for m in re.findall(rf"\b{b.gen.prefix}_j(\d+)_", text)} - {str(k)}
        if others:
            problems.append(f"{b.gen.prefix}_j{k}.c refers to joints {sorted(others)}")
    sp = np.array(ca.DM(_arm_function(b), 1).full()) != 0
    d = b.dr.design
    m = 20
    X = np.column_stack([rng.uniform(*d.q_box, (m, n)), rng.uniform(*d.dq_box, (m, n)),
                         rng.uniform(0, b.gen.t_end, m), rng.normal(0, 10, (m, n))])
    X = hz.as_precision(X, b.gen.precision)
    blocks = [X]
    for j in range(3 * n + 1):
        Xp = X.copy()
        Xp[:, j] += 1e-2 * (1 + np.abs(Xp[:, j]))
        blocks.append(Xp)
    # One harness run for the base and every perturbation (the records are independent).
    Y = hz.run_harness(exe, "a", 0, np.vstack(blocks), n, cwd=b.root).reshape(len(blocks), m, 2 * n)
    seen = np.zeros_like(sp)
    for j in range(3 * n + 1):
        seen[:, j] = np.any(Y[1 + j] != Y[0], axis=0)
    if not np.array_equal(seen, sp):
        problems.append("the C arm's dependency pattern differs from the CasADi Jacobian sparsity")
    offdiag = sp[:n, :n] & ~np.eye(n, dtype=bool)
    if offdiag.any():
        problems.append("CasADi's Jacobian couples joints")
    return Check("decentralized", not problems, "; ".join(problems) or
                 f"each step Function has 6 scalar inputs of its joint; each joint file calls no other joint; "
                 f"perturbing each of the arm's {3 * n + 1} inputs changes exactly the outputs in the "
                 f"sparsity of CasADi's Jacobian (block diagonal in joints, plus t)")


def _symbols(b, objs):
    """Exports prefixed, no mutable data, no heap or stdio, only libm of the precision."""
    allowed = allowed_undefined(b.gen.precision)
    problems = []
    for o in objs:
        for typ, name in defined_symbols(o):
            if typ in "DdBbCGgSs":
                problems.append(f"{o.name}: data symbol {name} ({typ})")
            elif typ.isupper() and not name.startswith(b.gen.prefix + "_"):
                problems.append(f"{o.name}: export {name} not prefixed with {b.gen.prefix}_")
        extra = {u for u in undefined_symbols(o) - allowed if not u.startswith(b.gen.prefix + "_")}
        if extra:
            problems.append(f"{o.name}: calls {sorted(extra)}")
    used = sorted(allowed & set().union(*(undefined_symbols(o) for o in objs)))
    return Check("symbols (nm)", not problems, "; ".join(problems[:6]) or
                 f"{len(objs)} controller objects: every export prefixed {b.gen.prefix}_, no writable data or "
                 f"bss, external calls only to each other and to {used}")


def _float_only(b, objs):
    """No double arithmetic in the float controller objects (nm and disassembly)."""
    problems = []
    for o in objs:
        dbl = undefined_symbols(o) & DOUBLE_SYMBOLS
        if dbl:
            problems.append(f"{o.name}: calls {sorted(dbl)}")
        insn = double_instructions(o)
        if insn:
            problems.append(f"{o.name}: double instructions {insn}")
    return Check("float means float (host nm + objdump)", not problems, "; ".join(problems) or
                 f"{len(objs)} objects: no double libm symbol, no cvtss2sd/cvtsd2ss or *sd arithmetic")


def _trace_errors(n, T, run_):
    """max |C - Python| / max |Python| for q, dq, w, tau (a trace has columns t, q, dq, w, tau)."""
    ref = {"q": run_.q, "dq": run_.dq, "w": run_.w, "tau": run_.tau}
    out = {}
    for j, key in enumerate(("q", "dq", "w", "tau")):
        C = T[:, 1 + j * n:1 + (j + 1) * n]
        out[key] = float(np.max(np.abs(C - ref[key])) / max(np.max(np.abs(ref[key])), 1e-300))
    return out


def sil_errors(b, trace_text, runs=None):
    """The example's trace against the Python sampled-data run, and the run's own error.

    Returns
    -------
    errors : dict of str to float
        max |C - Python| / max |Python| for q, dq, w, tau.
    own : float
        The same metric (largest over the signals) between the reference run
        and a second one at 10 times its cvodes tolerances: when this
        exceeds the tolerance the loop itself is not reproducible (it
        chatters) and no implementation can match it.

    ``runs`` : (reference, loose) :class:`BackgroundRun` already started
    (default: started here).
    """
    n = b.gen.n
    T = np.array([[float(v) for v in line.split()] for line in trace_text.splitlines() if line.strip()])
    started = runs or reference_runs(b)
    try:
        ref = started[0].result()
        if T.shape != (len(ref.t), 1 + 4 * n):
            raise CodegenError(f"example --trace: {T.shape} values, expected {(len(ref.t), 1 + 4 * n)}")
        loose = started[1].result()
    finally:
        if not runs:
            for r in started:
                r.close()
    own = np.column_stack([ref.t, loose.q, loose.dq, loose.w, loose.tau])
    return _trace_errors(n, T, ref), max(_trace_errors(n, own, ref).values())


def _sil(b, runs):
    name = "software in the loop (example vs Python sampled run)"
    exe = b.root / "gcc_main"
    try:
        out, _ = run([exe, "--trace"], cwd=b.root, what="example --trace")
        errs, own = sil_errors(b, out.decode(), runs)
    except CodegenError as exc:
        return Check(name, False, str(exc))
    except SimulationError as exc:  # the loop diverges at this period: nothing to compare the example with
        return Check(name, False, f"UNDECIDED: the Python sampled-data run, the reference, fails ({exc}), so the "
                                  "example cannot be compared with it; every other check stands")
    worst = max(errs.values())
    detail = (f"controller + generated plant (RK4, {PLANT_SUBSTEPS} steps a period) vs the Python sampled-data "
              f"run (cvodes, rtol {REFERENCE_RTOL:g}), max |C - Python| / max |Python|: "
              + ", ".join(f"{k} {v:.2g}" for k, v in errs.items())
              + f"; the Python run's own error (vs rtol {10 * REFERENCE_RTOL:g}) {own:.2g}")
    # Agreement within the tolerance is a pass whatever the reference's own error: the two loops
    # were observed to agree. A disagreement is only a fault when the reference reproduces itself;
    # otherwise the loop amplifies integration error (it chatters) and the check cannot decide.
    if worst > SIL_TOLERANCE and own > SIL_TOLERANCE:
        detail = ("UNDECIDED: the Python sampled run is not reproducible to the tolerance (the sampled loop "
                  "chatters at this period), so no implementation can match it; " + detail)
    elif own > SIL_TOLERANCE:
        detail += (f" (the example agrees within {SIL_TOLERANCE:g} although a 10x looser reference "
                   "differs by more: the loop is sensitive, the implementations match)")
    return Check(name, bool(worst <= SIL_TOLERANCE), detail, worst, SIL_TOLERANCE)
