"""What the report measures on the generated C itself: nanoseconds per step, flash per joint.

Nanoseconds per step are a wall-time measurement of this machine: they go
on the report's one machine-dependent line, beside the timestamp (and on
one line of results.json, ``measured_here``), never into the rest of the
report, which stays the same for the same input. Flash and RAM per joint
come from ``arm-none-eabi-gcc`` and ``arm-none-eabi-size`` (Cortex-M4F,
the flags of ``dracon codegen --target cortex-m4``) whenever that compiler
is installed: deterministic for a given compiler, so they are ordinary
report content (with the compiler's version).
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from dracon.codegen.checks_target import M4_FLAGS
from dracon.codegen.toolchain import compile_c, have, run

__all__ = ["step_timing", "joint_sizes", "TIMING_SAMPLES", "TIMING_PASSES", "HOST_FLAGS"]

TIMING_SAMPLES = 256
TIMING_PASSES = 40
HOST_FLAGS = ("-std=c99", "-O2")

_MAIN = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{h}"
#define M {m}
#define N {P}_N_JOINTS
static {p}_real Q[M][N], DQ[M][N], W[M][N];
static {p}_desired D[M][N];
static volatile double sink;
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }}
static double rnd(int i) {{ return (double)((i * 7919) % 1000) / 1000.0 - 0.5; }}
int main(void) {{
  int m, k, r;
  double best[N + 1];
  {p}_step y;
  {p}_real tau[N];
  {p}_arm arm;
  for (m = 0; m < M; ++m) for (k = 0; k < N; ++k) {{
    Q[m][k] = 0.5 * rnd(3 * m + k); DQ[m][k] = rnd(5 * m + k); W[m][k] = 0.1 * rnd(7 * m + k);
    D[m][k].q = Q[m][k] + 0.05 * rnd(11 * m + k); D[m][k].dq = DQ[m][k] + 0.05 * rnd(13 * m + k);
    D[m][k].r = rnd(17 * m + k);
  }}
  {p}_arm_init(&arm);
  for (k = 0; k <= N; ++k) best[k] = 1e300;
  /* Passes interleaved over the variants, the best of each kept: load hits all alike. */
  for (r = 0; r < {passes}; ++r) {{
{calls}
    double t0 = now(), acc = 0;
    for (m = 0; m < M; ++m) {{ {p}_arm_step(&arm, Q[m], DQ[m], 0.001 * m, tau); acc += tau[0]; }}
    t0 = now() - t0; if (t0 < best[N]) best[N] = t0; sink = acc;
  }}
  for (k = 0; k <= N; ++k) printf("%.3f\n", best[k] / M);
  return 0;
}}
"""

_JOINT = """    {{ double t0 = now(), acc = 0;
      for (m = 0; m < M; ++m) {{ {p}_j{k}_step(Q[m][{i}], DQ[m][{i}], &D[m][{i}], W[m][{i}], &y); acc += y.u; }}
      t0 = now() - t0; if (t0 < best[{i}]) best[{i}] = t0; sink = acc; }}"""


def _version(cc):
    out, _ = run([cc, "--version"], what=f"{cc} --version")
    return out.decode(errors="replace").splitlines()[0].strip()


def step_timing(c_dir, prefix, n):
    """ns per call of each joint's step and of the whole-arm step, measured now with the host's gcc.

    Parameters
    ----------
    c_dir : Path
        The generated sources (``dracon codegen``).
    prefix : str
    n : int
        Joints.

    Returns
    -------
    dict or None
        ``{"joint_step_ns": [n floats], "arm_step_ns": float, "compiler": str,
        "flags": [...], "samples": int, "passes": int}``; None without gcc.
    """
    if not have("gcc"):
        return None
    c_dir = Path(c_dir)
    calls = "\n".join(_JOINT.format(p=prefix, k=k + 1, i=k) for k in range(n))
    src = _MAIN.format(h=f"{prefix}.h", p=prefix, P=prefix.upper(), m=TIMING_SAMPLES, passes=TIMING_PASSES,
                       calls=calls)
    with tempfile.TemporaryDirectory(prefix="dracon-timing-") as tmp:
        (Path(tmp) / "timing.c").write_text(src, encoding="utf-8")
        sources = ["timing.c", *(c_dir / f"{prefix}_j{k}.c" for k in range(1, n + 1)), c_dir / f"{prefix}_arm.c"]
        exe = compile_c("gcc", (*HOST_FLAGS, f"-I{c_dir}"), sources, "timing", cwd=Path(tmp), link=True)
        out, _ = run([exe], what="the timing harness")
    ns = [float(x) for x in out.decode().split()]
    return {"joint_step_ns": ns[:n], "arm_step_ns": ns[n], "compiler": _version("gcc"), "flags": list(HOST_FLAGS),
            "samples": TIMING_SAMPLES, "passes": TIMING_PASSES}


def joint_sizes(c_dir, prefix, n):
    """Flash (text + data) and RAM (data + bss) of each joint's object for the Cortex-M4F.

    Parameters
    ----------
    c_dir : Path
    prefix : str
    n : int

    Returns
    -------
    dict or None
        ``{"compiler": str, "flags": [...], "joints": [{"file", "flash", "ram"}]}``;
        None without ``arm-none-eabi-gcc``.
    """
    if not (have("arm-none-eabi-gcc") and have("arm-none-eabi-size")):
        return None
    rows = []
    with tempfile.TemporaryDirectory(prefix="dracon-m4-") as tmp:
        for k in range(1, n + 1):
            src = Path(c_dir) / f"{prefix}_j{k}.c"
            obj = compile_c("arm-none-eabi-gcc", (*M4_FLAGS, f"-I{c_dir}"), [src], f"j{k}.o", cwd=Path(tmp))
            out, _ = run(["arm-none-eabi-size", obj], what="arm-none-eabi-size")
            text, data, bss = (int(x) for x in re.split(r"\s+", out.decode().splitlines()[1].strip())[:3])
            rows.append({"file": src.name, "flash": text + data, "ram": data + bss})
    return {"compiler": _version("arm-none-eabi-gcc"), "flags": list(M4_FLAGS), "joints": rows}
