"""``dracon codegen --check``: compile the generated files and prove them equal to the model.

Every check is independent of the code under test: the reference values are
CasADi's own evaluation of the Function each kernel was generated from, the
Python sampled-data run (cvodes), compiler diagnostics, and the symbol
tables and disassembly of the objects (metrics in :mod:`dracon.codegen.report`).
"""

from __future__ import annotations

import tempfile

import numpy as np

from dracon.codegen import checks_host, checks_target
from dracon.codegen.build import Build
from dracon.codegen.report import CheckReport
from dracon.codegen.toolchain import require
from dracon.errors import DesignError

__all__ = ["check", "tools_for", "TARGETS"]

TARGETS = ("host", "cortex-m4")


def tools_for(target):
    """list of str: the programs ``check`` runs for ``target``."""
    tools = ["gcc", "clang", "nm", "objdump"]
    if target == "cortex-m4":
        tools += ["arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "arm-linux-gnueabihf-gcc",
                  "qemu-arm"]
    return tools


def check(design_result, generated, target="host", *, count=10000, seed=0, loop=True):
    """Compile the generated files and run every check.

    Parameters
    ----------
    design_result : DesignResult
        The design the files were generated from.
    generated : Generated
    target : {"host", "cortex-m4"}
        ``cortex-m4`` adds the cross build, its sizes and the armhf run
        under qemu-arm.
    count : int
        Random inputs per joint for the back-to-back comparison (>= 10000
        for the issue's proof).
    seed : int
    loop : bool
        Run the software-in-the-loop comparison (double precision; two
        Python sampled-data runs, about a second each for the paper's arm).

    Returns
    -------
    CheckReport

    Raises
    ------
    DesignError
        Unknown target, or a compiler or emulator missing.

    Notes
    -----
    The builds' compiles go through :data:`dracon.codegen.toolchain.COMPILE_CACHE`:
    in one process, a file compiled before from the same bytes with the same
    compiler and flags is not compiled again (``DRACON_COMPILE_CACHE=0``
    turns that off).
    """
    if target not in TARGETS:
        raise DesignError([f"target: must be one of {', '.join(TARGETS)}, got {target!r}"])
    require(*tools_for(target))
    with tempfile.TemporaryDirectory(prefix="dracon-codegen-") as tmp:
        b = Build(design_result, generated, tmp)
        checks = checks_host.run_all(b, np.random.default_rng(seed), count, loop=loop)
        sizes = ()
        if target == "cortex-m4":
            more, sizes = checks_target.run_all(b, np.random.default_rng(seed + 1), min(count, 2000))
            checks += more
    return CheckReport(generated.prefix, generated.precision, target, tuple(checks), tuple(sizes))


