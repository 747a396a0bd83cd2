"""The generated file set: header, per-joint sources, arm wrapper, plant, example, build files.

File layout for a design with prefix ``P`` and n joints (k = 1..n)::

    P.h            API, units, period, every number of the design, hash, version
    P_jk.c         joint k's controller: trajectory generator and step (one per drive)
    P_arm.c        the whole arm: every joint's step side by side, no coupling
    P_plant.h/.c   the design's plant model fd(q, dq, tau) and an RK4 step
    main.c         example: the controllers against the plant, prints the tracking error
    Makefile, CMakeLists.txt
    dracon_codegen.json   manifest: hash, options, files

Nothing from the design reaches the C text except numbers (Python ``repr``
of floats: digits, ``.``, ``e``, ``-``) and names checked as C identifiers
(:func:`dracon.codegen.functions.check_identifier`).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import casadi as ca

from dracon import __version__
from dracon.codegen.emit import kernel
from dracon.codegen.functions import controller_functions
from dracon.design.law import initial_integral
from dracon.errors import DesignError

__all__ = ["Generated", "generate", "FORMAT_VERSION", "MANIFEST", "PLANT_SUBSTEPS"]

FORMAT_VERSION = 1
MANIFEST = "dracon_codegen.json"
PLANT_SUBSTEPS = 10  # RK4 steps of the plant per control period in the example


@dataclass(frozen=True)
class Generated:
    """The generated sources of one design (nothing written yet).

    Attributes
    ----------
    prefix, precision : str
    period : float
    n : int
    hash : str
        sha256 of the design numbers, options and generated kernels.
    files : dict of str to str
        File name -> content.
    functions : ControllerFunctions
    t_end : float
        Duration of the example run, s.
    """

    prefix: str
    precision: str
    period: float
    n: int
    hash: str
    files: dict
    functions: object
    t_end: float


def _num(x, precision):
    """A C literal of float x (exact in double; rounded by the compiler in float)."""
    s = repr(float(x))
    if "e" not in s and "." not in s:
        s += ".0"
    return s + ("f" if precision == "float" else "")


def _design_numbers(dr, period):
    d = dr.design
    joints = []
    w0 = initial_integral(dr)
    for g, jd, w0_i in zip(dr.joints, d.joints, w0):
        t = jd.trajectory
        joints.append({
            "name": jd.name, "beta": float(g.beta), "K_x": [float(v) for v in g.K_x], "K_b": float(g.K_b),
            "P": [[float(v) for v in row] for row in g.P], "Q": [[float(v) for v in row] for row in g.Q],
            "a1": float(g.reference.a1), "a2": float(g.reference.a2), "beta_m": float(g.reference.beta_m),
            "rho": float(jd.rho), "delta": float(jd.delta), "alpha": float(jd.alpha),
            "position": [float(v) for v in jd.position], "velocity": [float(v) for v in jd.velocity],
            "trajectory": {"kind": type(t).__name__.lower(), "q0": float(t.q0), "qf": float(t.qf),
                           "duration": float(t.duration),
                           **({"v_max": float(t.v_max)} if hasattr(t, "v_max") else {})},
            # w(0) only when not 0 (a deviation from docs/method.md s.4): the numbers, and the
            # hash, of a design without one are what they were before w0 existed.
            **({"w0": float(w0_i)} if w0_i != 0.0 else {}),
        })
    chain = dr.dynamics.chain
    plant = {"gravity": [float(v) for v in chain.gravity],
             "bodies": [{"mass": float(j.body.mass), "com": [float(v) for v in j.body.com],
                         "inertia": [[float(v) for v in row] for row in j.body.inertia],
                         "axis": [float(v) for v in j.axis], "offset": float(j.offset),
                         "origin": [[float(v) for v in row] for row in j.origin[:3]],
                         "post": [[float(v) for v in row] for row in j.post[:3]]} for j in chain.joints]}
    return {"design": d.name, "n": d.n, "period": float(period), "joints": joints, "plant": plant}


def generate(design_result, precision="double", period=None):
    """Generate the C sources of a design (in memory).

    Parameters
    ----------
    design_result : DesignResult
    precision : {"double", "float"}
    period : float, optional
        Sample period, s (default as :func:`controller_functions`).

    Returns
    -------
    Generated

    Raises
    ------
    DesignError
        Bad precision, period or names.
    """
    if precision not in ("double", "float"):
        raise DesignError([f"precision: must be 'double' or 'float', got {precision!r}"])
    fns = controller_functions(design_result, period)
    p, real = fns.prefix, f"{fns.prefix}_real"
    steps = [kernel(f, f"{p}_j{k + 1}_law_kernel", real, precision) for k, f in enumerate(fns.steps)]
    desired = [kernel(f, f"{p}_j{k + 1}_desired_kernel", real, precision) for k, f in enumerate(fns.desired)]
    fd = kernel(fns.fd, f"{p}_fd_kernel", real, precision)
    numbers = _design_numbers(design_result, fns.period)
    spec = {"format": FORMAT_VERSION, "dracon": __version__, "casadi": ca.__version__, "precision": precision,
            "prefix": p, "numbers": numbers, "kernels": [k.code for k in (*steps, *desired, fd)]}
    digest = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()
    n = design_result.design.n
    t_end = max(jd.trajectory.duration for jd in design_result.design.joints) + 1.0
    ctx = _Ctx(p, real, precision, n, fns.period, digest, numbers, t_end)
    files = {f"{p}.h": _header(ctx)}
    for k in range(n):
        files[f"{p}_j{k + 1}.c"] = _joint_source(ctx, k, steps[k], desired[k])
    files[f"{p}_arm.c"] = _arm_source(ctx)
    files[f"{p}_plant.h"] = _plant_header(ctx)
    files[f"{p}_plant.c"] = _plant_source(ctx, fd)
    files["main.c"] = _main(ctx)
    files["Makefile"] = _makefile(ctx)
    files["CMakeLists.txt"] = _cmake(ctx)
    files[MANIFEST] = json.dumps({"hash": digest, "prefix": p, "precision": precision, "period": fns.period,
                                  "dracon": __version__, "casadi": ca.__version__, "format": FORMAT_VERSION,
                                  "files": sorted([*files, MANIFEST])}, indent=2) + "\n"
    return Generated(p, precision, fns.period, n, digest, files, fns, t_end)


@dataclass(frozen=True)
class _Ctx:
    p: str
    real: str
    precision: str
    n: int
    period: float
    hash: str
    numbers: dict
    t_end: float

    @property
    def P(self):
        return self.p.upper()

    def num(self, x):
        return _num(x, self.precision)


def _numbers_comment(ctx):
    lines = []
    for k, j in enumerate(ctx.numbers["joints"]):
        t = j["trajectory"]
        traj = ", ".join(f"{key} = {val!r}" for key, val in t.items() if key != "kind")
        lines += [
            f" * Joint {k + 1} ({j['name']}): functions {ctx.p}_j{k + 1}_*",
            f" *   beta = {j['beta']!r}   (decentralization gain, (2-3))",
            f" *   reference model (3-1): a1 = {j['a1']!r}, a2 = {j['a2']!r}, beta_m = {j['beta_m']!r}",
            f" *   K_x = [{j['K_x'][0]!r}, {j['K_x'][1]!r}], K_b = {j['K_b']!r}   ((3-2), (3-3))",
            f" *   Q = {j['Q']!r}, P = {j['P']!r}   ((3-4))",
            f" *   rho = {j['rho']!r}, delta = {j['delta']!r}, alpha = {j['alpha']!r}   ((3-6), (3-15))",
            f" *   workspace: q in {j['position']!r} rad, dq in {j['velocity']!r} rad/s",
            f" *   trajectory: {t['kind']}, {traj}",
        ]
        if "w0" in j:
            lines.append(f" *   w(0) = {j['w0']!r}   (initial integral signal, set by {ctx.p}_arm_init; not 0: "
                         f"a deviation from the method's w(0) = 0)")
    plant = ctx.numbers["plant"]
    lines.append(f" * Plant model ({ctx.p}_plant.c; for the example and the loop test), gravity "
                 f"{plant['gravity']!r} m/s^2 in the base frame:")
    for k, body in enumerate(plant["bodies"], 1):
        lines += [f" *   body {k}: mass {body['mass']!r} kg, com {body['com']!r} m, inertia {body['inertia']!r} kg m^2",
                  f" *     joint: axis {body['axis']!r}, offset {body['offset']!r} rad,",
                  f" *     origin [R | p] {body['origin']!r},",
                  f" *     post [R | p] {body['post']!r}"]
    return "\n".join(lines)


def _float_note(ctx):
    if ctx.precision != "float":
        return ""
    return ("\n * In float, t has a resolution of 2^-24 t (60 us at t = 1000 s): a drive running for long\n"
            " * should restart t at each move, or call _step with its own desired sample.")


def _header(ctx):
    p, P, real = ctx.p, ctx.P, ctx.real
    ctype = ctx.precision
    protos = "\n".join(
        f"void {p}_j{k}_desired({real} t, {p}_desired *d);\n"
        f"void {p}_j{k}_step({real} q, {real} dq, const {p}_desired *d, {real} w, {p}_step *y);\n"
        f"void {p}_j{k}_step_at({real} q, {real} dq, {real} t, {real} w, {p}_step *y);"
        for k in range(1, ctx.n + 1))
    return f"""/* {p}.h: decentralized robust adaptive controller (Yuan & Book, ACC 1988)
 * generated by dracon {__version__} with CasADi {ca.__version__} from design "{ctx.numbers['design']}".
 * Design content hash (sha256): {ctx.hash}
 *
 * The law of joint i, sampled every {P}_PERIOD = {ctx.period!r} s (zero-order hold):
 *   e = [qd - q, dqd - dq]                    (reference-model state minus joint state)
 *   s = beta P[1][0] e[0] + beta P[1][1] e[1]  (s_i = b_i^T P_i e_i)
 *   psi = rho s / max(|s|, delta)              (3-6), boundary layer
 *   u = K_x[0] q + K_x[1] dq + K_b r + psi + w (3-13)
 *   w_next = w + {P}_PERIOD alpha s           (3-15), explicit Euler over one period
 * Each joint's functions read that joint's signals only: one controller per drive,
 * no communication between joints.
 *
 * Units: q rad, dq rad/s, t s; u (= tau) and w in the joint's torque unit, N m;
 * r in rad/s^2 divided by beta_m; s in the units of beta times rad/s.
 * Precision: {ctype} ({p}_real); the float build performs no double arithmetic.{_float_note(ctx)}
 *
 * Embedded rules: no heap, no recursion, no global or static mutable state (every
 * instance is the caller's {p}_arm or w variable), needs only C99 and <math.h>
 * ({"fabsf, fmaxf" if ctype == "float" else "fabs, fmax"}); no pointer argument may be NULL.
 * NaN: a NaN input gives NaN in every output that depends on it (C99 fmax returns the
 * other operand for one NaN, so a NaN s gives psi = NaN, not +-rho); s = +-inf gives
 * psi = NaN. The caller must test u with isnan() and hold a safe torque.
 *
 * Design numbers (every number the code is generated from):
{_numbers_comment(ctx)}
 */
#ifndef {P}_H
#define {P}_H

#ifdef __cplusplus
extern "C" {{
#endif

typedef {ctype} {real};

#define {P}_N_JOINTS {ctx.n}
#define {P}_PERIOD {ctx.num(ctx.period)}
#define {P}_DESIGN_HASH "{ctx.hash}"
#define {P}_DRACON_VERSION "{__version__}"

/* Desired sample of one joint at time t: q_d (rad), dq_d (rad/s), r (reference input). */
typedef struct {{ {real} q, dq, r; }} {p}_desired;

/* One step of one joint: u = tau (N m) to hold for a period, s, psi, and w at the next sample. */
typedef struct {{ {real} u, s, psi, w_next; }} {p}_step;

/* Joint k (1..{ctx.n}):
 *   {p}_jk_desired(t, &d)              the trajectory generator
 *   {p}_jk_step(q, dq, &d, w, &y)      the law at a desired sample d
 *   {p}_jk_step_at(q, dq, t, w, &y)    the same at time t (d = desired(t))
 * The caller keeps w: w = {_w0_text(ctx)} at t = 0, then w = y.w_next after every step. */
{protos}

/* The whole arm: every joint's step_at side by side (no coupling). */
typedef struct {{ {real} w[{P}_N_JOINTS]; }} {p}_arm;
void {p}_arm_init({p}_arm *a);
void {p}_arm_step({p}_arm *a, const {real} q[{P}_N_JOINTS], const {real} dq[{P}_N_JOINTS], {real} t,
                  {real} tau[{P}_N_JOINTS]);

#ifdef __cplusplus
}}
#endif

#endif /* {P}_H */
"""


def _joint_source(ctx, k, step, desired):
    p, real, j = ctx.p, ctx.real, k + 1
    return f"""/* {p}_j{j}.c: joint {j}'s controller ({ctx.numbers['joints'][k]['name']}), design hash {ctx.hash}.
 * Reads joint {j}'s signals only. Generated by dracon {__version__}; do not edit. */
#include <math.h>
#include "{p}.h"

{desired.code}
{step.code}
void {p}_j{j}_desired({real} t, {p}_desired *d) {{
  {real} out[3];
  {desired.name}(&t, out);
  d->q = out[0];
  d->dq = out[1];
  d->r = out[2];
}}

void {p}_j{j}_step({real} q, {real} dq, const {p}_desired *d, {real} w, {p}_step *y) {{
  {real} in[6];
  {real} out[4];
  in[0] = q;
  in[1] = dq;
  in[2] = d->q;
  in[3] = d->dq;
  in[4] = d->r;
  in[5] = w;
  {step.name}(in, out);
  y->u = out[0];
  y->s = out[1];
  y->psi = out[2];
  y->w_next = out[3];
}}

void {p}_j{j}_step_at({real} q, {real} dq, {real} t, {real} w, {p}_step *y) {{
  {p}_desired d;
  {p}_j{j}_desired(t, &d);
  {p}_j{j}_step(q, dq, &d, w, y);
}}
"""


def _arm_source(ctx):
    p, P, real = ctx.p, ctx.P, ctx.real
    calls = "\n".join(f"  {p}_j{k + 1}_step_at(q[{k}], dq[{k}], t, a->w[{k}], &y);\n"
                      f"  tau[{k}] = y.u;\n  a->w[{k}] = y.w_next;" for k in range(ctx.n))
    return f"""/* {p}_arm.c: the whole arm, design hash {ctx.hash}. Joint k's output reads joint k's inputs only. */
#include "{p}.h"

void {p}_arm_init({p}_arm *a) {{
{_arm_init_body(ctx)}
}}

void {p}_arm_step({p}_arm *a, const {real} q[{P}_N_JOINTS], const {real} dq[{P}_N_JOINTS], {real} t,
                  {real} tau[{P}_N_JOINTS]) {{
  {p}_step y;
{calls}
}}
"""


def _plant_header(ctx):
    p, P, real = ctx.p, ctx.P, ctx.real
    return f"""/* {p}_plant.h: the design's plant model M(q) ddq + c(q, dq) + g(q) = tau, for the
 * example and the software-in-the-loop test (not for the drive). Design hash {ctx.hash}. */
#ifndef {P}_PLANT_H
#define {P}_PLANT_H
#include "{p}.h"

/* ddq = M(q)^-1 (tau - c(q, dq) - g(q)); q rad, dq rad/s, tau N m, ddq rad/s^2. */
void {p}_plant_fd(const {real} q[{P}_N_JOINTS], const {real} dq[{P}_N_JOINTS], const {real} tau[{P}_N_JOINTS],
                  {real} ddq[{P}_N_JOINTS]);
/* Advance (q, dq) over h seconds with tau held: `substeps` classical Runge-Kutta steps. */
void {p}_plant_rk4({real} q[{P}_N_JOINTS], {real} dq[{P}_N_JOINTS], const {real} tau[{P}_N_JOINTS], {real} h,
                   int substeps);

#endif /* {P}_PLANT_H */
"""


def _plant_source(ctx, fd):
    p, P, real, n = ctx.p, ctx.P, ctx.real, ctx.n
    two, six, half = ctx.num(2.0), ctx.num(6.0), ctx.num(0.5)
    return f"""/* {p}_plant.c: plant model of design hash {ctx.hash}. Generated by dracon {__version__}. */
#include <math.h>
#include "{p}_plant.h"

{fd.code}
void {p}_plant_fd(const {real} q[{P}_N_JOINTS], const {real} dq[{P}_N_JOINTS], const {real} tau[{P}_N_JOINTS],
                  {real} ddq[{P}_N_JOINTS]) {{
  {real} in[{3 * n}];
  int k;
  for (k = 0; k < {n}; ++k) {{
    in[k] = q[k];
    in[{n} + k] = dq[k];
    in[{2 * n} + k] = tau[k];
  }}
  {fd.name}(in, ddq);
}}

void {p}_plant_rk4({real} q[{P}_N_JOINTS], {real} dq[{P}_N_JOINTS], const {real} tau[{P}_N_JOINTS], {real} h,
                   int substeps) {{
  {real} dt = h / ({real})substeps;
  {real} qs[{n}], vs[{n}], k1[{n}], k2[{n}], k3[{n}], k4[{n}], v2[{n}], v3[{n}], v4[{n}];
  int i, k;
  for (i = 0; i < substeps; ++i) {{
    {p}_plant_fd(q, dq, tau, k1);
    for (k = 0; k < {n}; ++k) {{ qs[k] = q[k] + {half} * dt * dq[k]; vs[k] = dq[k] + {half} * dt * k1[k]; }}
    for (k = 0; k < {n}; ++k) v2[k] = vs[k];
    {p}_plant_fd(qs, vs, tau, k2);
    for (k = 0; k < {n}; ++k) {{ qs[k] = q[k] + {half} * dt * v2[k]; vs[k] = dq[k] + {half} * dt * k2[k]; }}
    for (k = 0; k < {n}; ++k) v3[k] = vs[k];
    {p}_plant_fd(qs, vs, tau, k3);
    for (k = 0; k < {n}; ++k) {{ qs[k] = q[k] + dt * v3[k]; vs[k] = dq[k] + dt * k3[k]; }}
    for (k = 0; k < {n}; ++k) v4[k] = vs[k];
    {p}_plant_fd(qs, vs, tau, k4);
    for (k = 0; k < {n}; ++k) {{
      q[k] += dt / {six} * (dq[k] + {two} * v2[k] + {two} * v3[k] + v4[k]);
      dq[k] += dt / {six} * (k1[k] + {two} * k2[k] + {two} * k3[k] + k4[k]);
    }}
  }}
}}
"""


def _main(ctx):
    p, P, real = ctx.p, ctx.P, ctx.real
    steps = int(math.floor(ctx.t_end / ctx.period + 1e-9))  # as the Python sampled run counts them
    return f"""/* main.c: example. Runs {p}_arm against the plant model for {steps} periods ({ctx.t_end!r} s) from
 * the desired initial state, w = {_w0_text(ctx)}, and prints the largest and the final tracking error
 * of every joint. `example --trace` prints every sample instead: t, q[], dq[], w[], tau[].
 * Generated by dracon {__version__}; design hash {ctx.hash}. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "{p}_plant.h"

#define STEPS {steps}L
#define SUBSTEPS {PLANT_SUBSTEPS}

static void print_row(double t, const {real} *q, const {real} *dq, const {real} *w, const {real} *tau) {{
  int k;
  printf("%.17g", t);
  for (k = 0; k < {P}_N_JOINTS; ++k) printf(" %.17g", (double)q[k]);
  for (k = 0; k < {P}_N_JOINTS; ++k) printf(" %.17g", (double)dq[k]);
  for (k = 0; k < {P}_N_JOINTS; ++k) printf(" %.17g", (double)w[k]);
  for (k = 0; k < {P}_N_JOINTS; ++k) printf(" %.17g", (double)tau[k]);
  printf("\\n");
}}

int main(int argc, char **argv) {{
  {p}_arm arm;
  {real} q[{P}_N_JOINTS], dq[{P}_N_JOINTS], tau[{P}_N_JOINTS], w[{P}_N_JOINTS];
  double emax[{P}_N_JOINTS], efinal[{P}_N_JOINTS];
  int trace = argc > 1 && strcmp(argv[1], "--trace") == 0;
  long i;
  int k;
  {p}_desired d;
  {p}_arm_init(&arm);
{_initial_state(ctx)}
  for (k = 0; k < {P}_N_JOINTS; ++k) emax[k] = 0.0;
  for (i = 0; i <= STEPS; ++i) {{
    {real} t = ({real})i * {P}_PERIOD;
    for (k = 0; k < {P}_N_JOINTS; ++k) w[k] = arm.w[k];
    {p}_arm_step(&arm, q, dq, t, tau);
    if (trace) print_row((double)t, q, dq, w, tau);
{_errors(ctx)}
    if (i < STEPS) {p}_plant_rk4(q, dq, tau, {P}_PERIOD, SUBSTEPS);
  }}
  if (!trace) {{
    for (k = 0; k < {P}_N_JOINTS; ++k)
      printf("joint %d: max |q_d - q| = %.6e rad, final |q_d - q| = %.6e rad\\n", k + 1, emax[k], efinal[k]);
  }}
  return 0;
}}
"""


def _w0s(ctx):
    """Per joint, w(0) of the design (0 unless it gives a w0)."""
    return [j.get("w0", 0.0) for j in ctx.numbers["joints"]]


def _w0_text(ctx):
    w0 = _w0s(ctx)
    return "0" if not any(w0) else "w(0) (" + ", ".join(repr(x) for x in w0) + " N m)"


def _arm_init_body(ctx):
    """The integral signals' initial values: 0 (the method's w(0)), or the design's w0 per joint."""
    w0 = _w0s(ctx)
    if not any(w0):
        return f"  int k;\n  for (k = 0; k < {ctx.P}_N_JOINTS; ++k) a->w[k] = {ctx.num(0.0)};"
    return "\n".join(f"  a->w[{k}] = {ctx.num(x)};" for k, x in enumerate(w0))


def _initial_state(ctx):
    return "\n".join(f"  {ctx.p}_j{k + 1}_desired({ctx.num(0.0)}, &d);\n  q[{k}] = d.q;\n  dq[{k}] = d.dq;"
                     for k in range(ctx.n))


def _errors(ctx):
    return "\n".join(
        f"    {ctx.p}_j{k + 1}_desired(({ctx.real})i * {ctx.P}_PERIOD, &d);\n"
        f"    efinal[{k}] = fabs((double)d.q - (double)q[{k}]);\n"
        f"    if (efinal[{k}] > emax[{k}]) emax[{k}] = efinal[{k}];" for k in range(ctx.n))


def _makefile(ctx):
    p = ctx.p
    ctrl = " ".join(f"{p}_j{k + 1}.o" for k in range(ctx.n)) + f" {p}_arm.o"
    return f"""# Generated by dracon {__version__} (design hash {ctx.hash}).
# make            builds lib{p}.a (the controller) and ./example (controller + plant)
CC ?= cc
CFLAGS ?= -std=c99 -pedantic -Wall -Wextra -Wfloat-conversion -Wdouble-promotion -O2
CTRL_OBJS = {ctrl}

all: lib{p}.a example

lib{p}.a: $(CTRL_OBJS)
\t$(AR) rcs $@ $(CTRL_OBJS)

example: main.o {p}_plant.o lib{p}.a
\t$(CC) $(CFLAGS) -o $@ main.o {p}_plant.o lib{p}.a -lm

%.o: %.c {p}.h {p}_plant.h
\t$(CC) $(CFLAGS) -c -o $@ $<

clean:
\trm -f *.o lib{p}.a example

.PHONY: all clean
"""


def _cmake(ctx):
    p = ctx.p
    srcs = " ".join(f"{p}_j{k + 1}.c" for k in range(ctx.n)) + f" {p}_arm.c"
    return f"""# Generated by dracon {__version__} (design hash {ctx.hash}).
cmake_minimum_required(VERSION 3.10)
project({p} C)
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
add_library({p} STATIC {srcs})
target_include_directories({p} PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})
find_library(M_LIB m)
if(M_LIB)
  target_link_libraries({p} PUBLIC ${{M_LIB}})
endif()
add_executable({p}_example main.c {p}_plant.c)
target_link_libraries({p}_example PRIVATE {p})
"""
