"""Compilers, emulator and binutils the checks call, with the flags they must pass.

Nothing here is needed to *generate* code; ``--check`` and the tests need a
host C compiler, and ``--target cortex-m4`` the ARM cross tools and qemu.
A missing tool is a :class:`~dracon.errors.DesignError` naming it and the
Debian package that provides it (the CLI exits with status 2).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from dracon.codegen.emit import CodegenError
from dracon.errors import DesignError

__all__ = ["STRICT", "SANITIZE", "CORTEX_M4", "PACKAGES", "require", "have", "run", "compile_c"]

# The warning set every generated file must pass, no -Wno-* anywhere.
STRICT = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wfloat-conversion", "-Wdouble-promotion",
          "-Werror", "-O2")
# -fsanitize=undefined does not include float-divide-by-zero (RELIABILITY.md).
SANITIZE = ("-fsanitize=address,undefined,float-divide-by-zero", "-fno-sanitize-recover=all", "-g")
CORTEX_M4 = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")

PACKAGES = {
    "gcc": "gcc", "clang": "clang", "nm": "binutils", "objdump": "binutils",
    "arm-none-eabi-gcc": "gcc-arm-none-eabi (and libnewlib-arm-none-eabi)",
    "arm-none-eabi-size": "binutils-arm-none-eabi", "arm-none-eabi-nm": "binutils-arm-none-eabi",
    "arm-linux-gnueabihf-gcc": "gcc-arm-linux-gnueabihf", "qemu-arm": "qemu-user",
}


def have(tool):
    """bool: ``tool`` is on PATH."""
    return shutil.which(tool) is not None


def require(*tools):
    """Raise DesignError naming every tool of ``tools`` that is not on PATH."""
    missing = [t for t in tools if not have(t)]
    if missing:
        raise DesignError([f"--check: {t} not found on PATH (Debian package: {PACKAGES.get(t, t)})"
                           for t in missing])


def run(argv, *, cwd=None, stdin=None, what=None, timeout=600):
    """Run a command; return its stdout (bytes).

    Raises
    ------
    CodegenError
        Non-zero exit status or any output on stderr from a compiler (a
        warning is a failure), with the command's stderr.
    """
    try:
        p = subprocess.run([str(a) for a in argv], cwd=cwd, input=stdin, capture_output=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise CodegenError(f"{what or argv[0]}: timed out after {timeout} s") from None
    if p.returncode != 0:
        err = p.stderr.decode(errors="replace").strip()
        raise CodegenError(f"{what or argv[0]} failed (exit {p.returncode}):\n{err[:4000]}")
    return p.stdout, p.stderr.decode(errors="replace")


def compile_c(cc, flags, sources, output, *, cwd, link=False, libs=("-lm",)):
    """Compile (and optionally link) C sources with ``flags``; no diagnostics allowed.

    Parameters
    ----------
    cc : str
    flags : sequence of str
    sources : sequence of str or Path
    output : str or Path
        An object file (``link=False``, one source) or an executable.
    cwd : Path
    link : bool
    libs : sequence of str

    Returns
    -------
    Path

    Raises
    ------
    CodegenError
        A compiler error or any warning (the compiler's stderr must be empty).
    """
    argv = [cc, *flags, *([] if link else ["-c"]), *map(str, sources), "-o", str(output)]
    if link:
        argv += list(libs)
    _, err = run(argv, cwd=cwd, what=" ".join(map(str, argv[:1] + list(flags))))
    if err.strip():
        raise CodegenError(f"{cc}: diagnostics (must be none):\n{err[:4000]}")
    return Path(cwd) / output
