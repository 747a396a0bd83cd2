"""The cross checks: Cortex-M4F build, its sizes and float proof; armhf under qemu-arm vs the host.

Cortex-M4F: every controller source compiles warning-free with the strict
set and ``-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard``;
``arm-none-eabi-size`` gives flash (text + data) and RAM (data + bss) per
object, ``-fstack-usage`` the largest frame, and a linked image (newlib
nano) with and without a call of the joint's step measures the library
functions (``fmaxf``, soft-double helpers) the joint pulls in. In float, the
object must not reference ``__aeabi_f2d``, ``__aeabi_d2f``, any other
``__aeabi_d*`` helper, or a double libm function.

armhf: the harness and sources built with ``arm-linux-gnueabihf-gcc
-static -ffp-contract=off`` run under ``qemu-arm`` on the inputs of the
back-to-back check; the law and the trajectory (only + - * /, fabs, fmax:
correctly rounded on both) must equal the host build exactly; the plant
(libm sin, cos) within the back-to-back tolerance.
"""

from __future__ import annotations

import numpy as np

from dracon.codegen import harness as hz
from dracon.codegen.checks_host import DOUBLE_SYMBOLS, HOST_FLAGS, undefined_symbols
from dracon.codegen.emit import CodegenError
from dracon.codegen.report import TOLERANCE, Check, rel_error
from dracon.codegen.toolchain import CORTEX_M4, STRICT, compile_c, run

__all__ = ["run_all", "M4_FLAGS", "ARMHF_FLAGS", "FLASH_PER_JOINT"]

M4_FLAGS = (*STRICT, *CORTEX_M4, "-ffp-contract=off", "-ffunction-sections", "-fdata-sections", "-fstack-usage")
ARMHF_FLAGS = (*STRICT, "-ffp-contract=off", "-static")
FLASH_PER_JOINT = 1024  # bytes: the target for one joint's step on a Cortex-M4F
_LINK = (*CORTEX_M4, "-O2", "--specs=nano.specs", "--specs=nosys.specs", "-Wl,--gc-sections")


def run_all(b, rng, count):
    """(list of Check, list of size dicts) for the Cortex-M4F and armhf targets."""
    checks, sizes = [], []
    try:
        objs = b.objects("arm-none-eabi-gcc", M4_FLAGS, "m4")
    except CodegenError as exc:
        return [Check("cortex-m4 strict", False, str(exc))], []
    checks.append(Check("cortex-m4 strict", True, f"arm-none-eabi-gcc {' '.join(M4_FLAGS)}: no diagnostics"))
    for src in b.controller:
        sizes.append(_sizes(b, src, objs[src]))
    if b.gen.precision == "float":
        checks.append(_float_m4(b, [objs[s] for s in b.controller]))
        # The flash target is the float build's: in double the single-precision
        # FPU needs soft-double helpers (sizes are reported, not judged).
        worst = max(s["step"] for s in sizes if s["file"] in b.joints)
        checks.append(Check("cortex-m4 flash per joint step", bool(worst <= FLASH_PER_JOINT),
                            "largest joint: the step function (law kernel inlined) plus the library functions "
                            "it calls, from linked images; the whole object (step + trajectory) is in the sizes",
                            float(worst), float(FLASH_PER_JOINT)))
    checks.append(_qemu(b, rng, count))
    return checks, sizes


def _size(obj_or_elf):
    out, _ = run(["arm-none-eabi-size", obj_or_elf], what="arm-none-eabi-size")
    text, data, bss = (int(v) for v in out.decode().splitlines()[1].split()[:3])
    return text, data, bss


def _function_sizes(obj):
    out, _ = run(["arm-none-eabi-nm", "-S", "--defined-only", obj], what="arm-none-eabi-nm")
    sizes = {}
    for line in out.decode().splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "Tt":
            sizes[parts[3]] = int(parts[1], 16)
    return sizes


def _library_bytes(b, obj, call):
    """Flash of the library functions ``call`` pulls in: linked image with the call minus without."""
    p = b.gen.prefix
    real = f"{p}_real"
    body = (f"{p}_step y; {p}_desired d; d.q = sink; d.dq = sink; d.r = sink; "
            f"{call}(sink, sink, &d, sink, &y); sink = y.u;")
    src = (f'#include "{p}.h"\nvolatile {real} sink;\nint main(void) {{\n#ifdef CALL\n  {body}\n#endif\n'
           f"  return 0;\n}}\n")
    (b.root / "m4_main.c").write_text(src)
    text = []
    for flag in ((), ("-DCALL",)):
        compile_c("arm-none-eabi-gcc", (*_LINK, *flag), ["m4_main.c", obj.name], f"m4_image{len(flag)}.elf",
                  cwd=b.root, link=True)
        text.append(_size(b.root / f"m4_image{len(flag)}.elf")[0])
    return text[1] - text[0]


def _sizes(b, src, obj):
    text, data, bss = _size(obj)
    su = (b.root / (obj.name[:-2] + ".su")).read_text().splitlines()
    stack = max((int(line.split("\t")[1]) for line in su if line.count("\t") == 2), default=0)
    row = {"file": src, "flash": text + data, "ram": data + bss, "stack": stack, "library": 0, "step": 0}
    if src in b.joints:
        call = f"{b.gen.prefix}_j{b.joints.index(src) + 1}_step"
        linked = _library_bytes(b, obj, call)  # the step and what it calls
        row["library"] = max(linked - _function_sizes(obj).get(call, 0), 0)
        row["step"] = linked
    return row


def _float_m4(b, objs):
    problems = []
    for o in objs:
        bad = {u for u in undefined_symbols(o, "arm-none-eabi-nm")
               if u in DOUBLE_SYMBOLS or u.startswith("__aeabi_d") or u.endswith("df3") or u.endswith("df2")}
        if bad:
            problems.append(f"{o.name}: {sorted(bad)}")
    return Check("float means float (cortex-m4 nm)", not problems, "; ".join(problems) or
                 f"{len(objs)} objects: no __aeabi_f2d, __aeabi_d2f, __aeabi_d*, soft-double or double libm symbol")


def _qemu(b, rng, count):
    name = "armhf under qemu-arm equals host"
    try:
        arm = b.program("arm-linux-gnueabihf-gcc", ARMHF_FLAGS, "armhf")
        host = b.program("gcc", HOST_FLAGS, "gcc")
    except CodegenError as exc:
        return Check(name, False, str(exc))
    n, fns, prec = b.gen.n, b.gen.functions, b.gen.precision
    worst_exact, worst_plant, rows = 0.0, 0.0, 0
    for k in range(1, n + 1):
        classes = hz.law_inputs(fns.steps[k - 1], b.dr.joints[k - 1], b.dr.design.joints[k - 1], rng, count)
        cases = [("s", hz.as_precision(X, prec)) for X in classes.values()]
        cases.append(("d", hz.as_precision(hz.desired_inputs(fns.breakpoints[k - 1], rng, 500, b.gen.t_end), prec)))
        for mode, X in cases:
            A = hz.run_harness(arm, mode, k, X, n, emulator="qemu-arm", cwd=b.root)
            H = hz.run_harness(host, mode, k, X, n, cwd=b.root)
            same = (A == H) | (np.isnan(A) & np.isnan(H))
            worst_exact = max(worst_exact, float(np.sum(~same)))
            rows += len(X)
    X = hz.as_precision(hz.plant_inputs(b.dr.design, rng, 500), prec)
    worst_plant = rel_error(hz.run_harness(arm, "f", 0, X, n, emulator="qemu-arm", cwd=b.root),
                            hz.run_harness(host, "f", 0, X, n, cwd=b.root))
    tol = TOLERANCE[b.gen.precision]["plant"]
    ok = worst_exact == 0 and worst_plant <= tol
    return Check(name, ok, f"{rows} law and trajectory inputs: {int(worst_exact)} outputs differ (must be 0, "
                           f"bit for bit); plant (libm sin/cos) relative difference {worst_plant:.2g} <= {tol:g}; "
                           f"both sides -ffp-contract=off", worst_plant, tol)
