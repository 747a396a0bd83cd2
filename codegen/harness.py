"""A test program around the generated API, its inputs, and CasADi's reference values.

The harness reads records of doubles on stdin and writes records of doubles
on stdout, converting to and from the generated ``REAL`` explicitly (so the
controller objects themselves contain no conversion). Modes::

    harness s K   q dq qm dqm r w      -> u s psi w_next     (joint K's step)
    harness d K   t                     -> qd dqd r            (joint K's trajectory)
    harness f 0   q[n] dq[n] tau[n]     -> ddq[n]              (plant model)
    harness a 0   q[n] dq[n] t w[n]     -> tau[n] w_next[n]    (whole-arm step)

The reference is CasADi's own evaluation of the Function each kernel was
generated from, on the same inputs (rounded to float first in the float
build).
"""

from __future__ import annotations

import numpy as np

from dracon.codegen.toolchain import run

__all__ = ["harness_source", "run_harness", "reference", "law_inputs", "desired_inputs", "plant_inputs",
           "record_sizes", "as_precision"]


def as_precision(X, precision):
    """X rounded to the generated precision (float: through float32), as float64."""
    return X.astype(np.float32).astype(np.float64) if precision == "float" else X


def record_sizes(mode, n):
    """(inputs, outputs) per record of a mode."""
    return {"s": (6, 4), "d": (1, 3), "f": (3 * n, n), "a": (3 * n + 1, 2 * n)}[mode]


def harness_source(prefix, n):
    """C source of the harness for a design with ``prefix`` and ``n`` joints."""
    p, real = prefix, f"{prefix}_real"
    steps = "\n".join(f"      case {k}: {p}_j{k}_step(({real})x[0], ({real})x[1], &d, ({real})x[5], &y); break;"
                      for k in range(1, n + 1))
    des = "\n".join(f"      case {k}: {p}_j{k}_desired(({real})x[0], &d); break;" for k in range(1, n + 1))
    return f"""#include <stdio.h>
#include <stdlib.h>
#include "{p}_plant.h"

#define N {n}

int main(int argc, char **argv) {{
  /* the largest row of any mode: a step reads 6 and writes 4 values, the arm 3N+1 and 2N */
  double x[{max(6, 3 * n + 1)}], y_out[{max(4, 2 * n)}];
  int mode, k, i, nin, nout;
  if (argc < 3) return 2;
  mode = argv[1][0];
  k = atoi(argv[2]);
  nin = mode == 's' ? 6 : mode == 'd' ? 1 : mode == 'f' ? 3 * N : 3 * N + 1;
  nout = mode == 's' ? 4 : mode == 'd' ? 3 : mode == 'f' ? N : 2 * N;
  while (fread(x, sizeof(double), (size_t)nin, stdin) == (size_t)nin) {{
    {p}_desired d;
    {p}_step y;
    if (mode == 's') {{
      d.q = ({real})x[2];
      d.dq = ({real})x[3];
      d.r = ({real})x[4];
      switch (k) {{
{steps}
      default: return 2;
      }}
      y_out[0] = (double)y.u; y_out[1] = (double)y.s; y_out[2] = (double)y.psi; y_out[3] = (double)y.w_next;
    }} else if (mode == 'd') {{
      switch (k) {{
{des}
      default: return 2;
      }}
      y_out[0] = (double)d.q; y_out[1] = (double)d.dq; y_out[2] = (double)d.r;
    }} else if (mode == 'f') {{
      {real} q[N], dq[N], tau[N], ddq[N];
      for (i = 0; i < N; ++i) {{ q[i] = ({real})x[i]; dq[i] = ({real})x[N + i]; tau[i] = ({real})x[2 * N + i]; }}
      {p}_plant_fd(q, dq, tau, ddq);
      for (i = 0; i < N; ++i) y_out[i] = (double)ddq[i];
    }} else {{
      {p}_arm a;
      {real} q[N], dq[N], tau[N];
      for (i = 0; i < N; ++i) {{ q[i] = ({real})x[i]; dq[i] = ({real})x[N + i]; a.w[i] = ({real})x[2 * N + 1 + i]; }}
      {p}_arm_step(&a, q, dq, ({real})x[2 * N], tau);
      for (i = 0; i < N; ++i) {{ y_out[i] = (double)tau[i]; y_out[N + i] = (double)a.w[i]; }}
    }}
    if (fwrite(y_out, sizeof(double), (size_t)nout, stdout) != (size_t)nout) return 3;
  }}
  return 0;
}}
"""


def run_harness(exe, mode, k, X, n, *, emulator=None, cwd=None):
    """Run the harness on the rows of X.

    Parameters
    ----------
    exe : Path
    mode : {"s", "d", "f", "a"}
    k : int
        Joint number (1-based) for "s" and "d".
    X : (m, nin) array
    n : int
    emulator : str, optional
        E.g. ``"qemu-arm"``.

    Returns
    -------
    (m, nout) array
    """
    nin, nout = record_sizes(mode, n)
    X = np.ascontiguousarray(X, dtype=np.float64)
    if X.shape[1] != nin:
        raise ValueError(f"mode {mode}: {nin} inputs per record, got {X.shape[1]}")
    argv = [*([emulator] if emulator else []), str(exe), mode, str(k)]
    out, _ = run(argv, stdin=X.tobytes(), cwd=cwd, what=f"harness {mode} {k}")
    Y = np.frombuffer(out, dtype=np.float64)
    if Y.size != X.shape[0] * nout:
        raise RuntimeError(f"harness {mode} {k}: {Y.size} values for {X.shape[0]} records of {nout}")
    return Y.reshape(X.shape[0], nout)


def reference(function, X, split=None):
    """CasADi's evaluation of ``function`` on the rows of X.

    Parameters
    ----------
    function : casadi.Function
        Dense inputs whose sizes add up to X's columns.
    X : (m, k) array
    split : sequence of int, optional
        Sizes of the inputs (default: ``function.nnz_in(i)``).

    Returns
    -------
    (m, total outputs) array
    """
    sizes = split or [function.nnz_in(i) for i in range(function.n_in())]
    if X.shape[0] == 0:  # an empty input class (e.g. no exact |s| = delta found): CasADi cannot map 0
        return np.zeros((0, sum(function.nnz_out(i) for i in range(function.n_out()))))
    F = function.map(X.shape[0], "serial")
    args, a = [], 0
    for s in sizes:
        args.append(np.ascontiguousarray(X[:, a:a + s].T))
        a += s
    outs = F(*args)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    return np.hstack([np.asarray(o.full()).T for o in outs])


def law_inputs(step, gains, joint, rng, count):
    """Inputs of joint i's step in labelled classes (q, dq, qm, dqm, r, w per row).

    Classes: ``typical`` (in and around the workspace, errors up to twice
    its size), ``huge`` (position and velocity errors of 1e3 to 1e6 in
    magnitude, w up to 1e6), ``s_zero``
    (x_m = x exactly, so s = 0 exactly), ``s_delta`` (|s| = delta exactly in
    CasADi's double evaluation, found by stepping q_m' one ulp at a time).

    Returns
    -------
    dict of str to (m, 6) array
        About ``count`` rows in all.
    """
    lo = np.array([joint.position[0], joint.velocity[0]])
    hi = np.array([joint.position[1], joint.velocity[1]])
    span = hi - lo
    m = count * 6 // 10
    x = rng.uniform(lo - span, hi + span, (m, 2))
    e = rng.uniform(-2, 2, (m, 2)) * span
    typical = np.column_stack([x, x + e, rng.normal(0, 2, m), rng.normal(0, 50, m)])
    m = count * 3 // 10
    x = rng.uniform(lo, hi, (m, 2))
    big = 10.0 ** rng.uniform(3, 6, (m, 2)) * rng.choice([-1, 1], (m, 2))
    huge = np.column_stack([x, x + big, rng.normal(0, 1e3, m), 10.0 ** rng.uniform(0, 6, m)])
    m = count // 20
    x = rng.uniform(lo, hi, (m, 2))
    s_zero = np.column_stack([x, x, rng.normal(0, 2, m), rng.normal(0, 50, m)])
    return {"typical": typical, "huge": huge, "s_zero": s_zero,
            "s_delta": _s_delta(step, gains, joint, rng, count - len(typical) - len(huge) - len(s_zero), lo, hi)}


def _s_delta(step, gains, joint, rng, m, lo, hi):
    x = rng.uniform(lo, hi, (m, 2))
    sign = rng.choice([-1.0, 1.0], m)
    target = sign * joint.delta
    X = np.column_stack([x, x[:, 0], x[:, 1] + target / (gains.beta * gains.P[1, 1]),
                         rng.normal(0, 2, m), rng.normal(0, 50, m)])
    hit = np.zeros(m, bool)
    for _ in range(64):
        s = reference(step, X)[:, 1]
        hit = s == target
        if hit.all():
            break
        X[:, 3] = np.where(hit, X[:, 3], np.nextafter(X[:, 3], np.where(s < target, np.inf, -np.inf)))
    return X[hit]


def desired_inputs(breakpoints, rng, count, t_end):
    """Times: uniform on [-1, t_end + 1] plus every breakpoint and its neighbours ((m, 1) array)."""
    cuts = np.array(sorted(set(breakpoints)))
    near = np.concatenate([cuts, np.nextafter(cuts, -np.inf), np.nextafter(cuts, np.inf)])
    return np.concatenate([rng.uniform(-1.0, t_end + 1.0, count), near])[:, None]


def plant_inputs(design, rng, count):
    """Rows q, dq, tau: positions and velocities in the workspace box, |tau| up to 1e3 ((m, 3n) array)."""
    qlo, qhi = design.q_box
    vlo, vhi = design.dq_box
    n = design.n
    return np.column_stack([rng.uniform(qlo, qhi, (count, n)), rng.uniform(vlo, vhi, (count, n)),
                            rng.uniform(-1e3, 1e3, (count, n))])
