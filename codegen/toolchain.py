"""Compilers, emulator and binutils the checks call, with the flags they must pass.

Nothing here is needed to *generate* code; ``--check`` and the tests need a
host C compiler, and ``--target cortex-m4`` the ARM cross tools and qemu.
A missing tool is a :class:`~dracon.errors.DesignError` naming it and the
Debian package that provides it (the CLI exits with status 2).

Compilations of the checks' scratch directories (:class:`dracon.codegen.build.Build`)
go through :data:`COMPILE_CACHE`: a compile or link whose inputs are all
the same as an earlier one in this process (the compiler binary, the flags,
the output's name, the bytes of every source and of every header beside
them; no ``-I`` or response file) writes the files that compile wrote
instead of running it again. Only a compile without diagnostics is kept, so
a hit is what the compiler gave for the same input. ``check`` of a design
whose files partly equal an earlier one's (another precision's harness, a
changed joint, a second ``check`` in a notebook) compiles only what changed.
One difference: with ``-g`` an object's debug information names the
directory it was first compiled in. ``DRACON_COMPILE_CACHE=0`` in the
environment turns the cache off.

With ``DRACON_COMPILE_CACHE_DIR`` set to a directory, each kept compile is
also written there (one file per entry, replaced atomically) and a compile
this process has not seen is looked up there, so other processes (a second
``dracon codegen --check`` or ``dracon report`` of the same design, parallel
test workers) reuse it, as with ccache. The entry is the same files the
memory cache keeps, under the same key; the directory is not cleaned up.
Its entries are taken as the compiler's output (checked for form, not for
origin), so the directory must be writable by the user alone, as ccache's.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path

from dracon.codegen.emit import CodegenError
from dracon.errors import DesignError

__all__ = ["STRICT", "SANITIZE", "CORTEX_M4", "PACKAGES", "require", "have", "run", "compile_c",
           "CompileCache", "COMPILE_CACHE"]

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
        raise DesignError([f"check: {t} not found on PATH (Debian package: {PACKAGES.get(t, t)})"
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


# Environment variables through which the same command line may compile differently.
_COMPILER_ENV = ("CPATH", "C_INCLUDE_PATH", "LIBRARY_PATH", "COMPILER_PATH", "GCC_EXEC_PREFIX")


def _listing(cwd):
    """{name: (size, mtime_ns)} of the regular files in ``cwd``."""
    out = {}
    with os.scandir(cwd) as it:
        for e in it:
            if e.is_file(follow_symlinks=False):
                st = e.stat(follow_symlinks=False)
                out[e.name] = (st.st_size, st.st_mtime_ns)
    return out


class CompileCache:
    """Files written by diagnostic-free compiles, keyed by everything the compile read (see the module).

    Parameters
    ----------
    max_bytes : int
        The least recently used entries go beyond this total size.
    """

    def __init__(self, max_bytes=256 * 2**20):
        self.max_bytes = max_bytes
        self.hits = self.misses = 0
        self._entries = OrderedDict()  # key -> ((name, mode, bytes), ...)
        self._size = 0
        self._lock = threading.Lock()

    @staticmethod
    def enabled():
        """bool: ``DRACON_COMPILE_CACHE`` is not ``0`` (or ``off``, ``false``, ``no``)."""
        return os.environ.get("DRACON_COMPILE_CACHE", "1").strip().lower() not in ("0", "off", "false", "no")

    @staticmethod
    def key(argv, cwd):
        """The key of ``argv`` run in ``cwd``, or None when the inputs are not all known."""
        if any(a.startswith(("-I", "-include", "-iquote", "-isystem", "-idirafter", "@", "-L", "-B"))
               for a in argv[1:]):
            return None
        exe = shutil.which(argv[0])
        if exe is None:
            return None
        st = os.stat(os.path.realpath(exe))
        root = Path(cwd)
        digest = hashlib.sha256()
        # Every file the command reads and every header beside them (what #include "..." finds).
        named = [a for i, a in enumerate(argv[1:], 1)
                 if not a.startswith("-") and argv[i - 1] != "-o" and (root / a).is_file()]
        for name in sorted(set(named) | {p.name for p in root.glob("*.h")}):
            digest.update(name.encode() + b"\0" + (root / name).read_bytes() + b"\0")
        env = tuple(os.environ.get(k) for k in _COMPILER_ENV)
        return (os.path.realpath(exe), st.st_size, st.st_mtime_ns, tuple(argv[1:]), env, digest.hexdigest())

    @staticmethod
    def directory():
        """Path or None: ``DRACON_COMPILE_CACHE_DIR``, where entries are shared with other processes."""
        d = os.environ.get("DRACON_COMPILE_CACHE_DIR", "").strip()
        return Path(d) if d else None

    @staticmethod
    def _entry_path(directory, key):
        return directory / (hashlib.sha256(repr(key).encode()).hexdigest() + ".entry")

    def _load(self, key):
        """The files of ``key`` from the shared directory, kept in memory too; None when absent."""
        directory = self.directory()
        if directory is None:
            return None
        try:
            data = self._entry_path(directory, key).read_bytes()
            head, _, body = data.partition(b"\n")
            meta = json.loads(head)
            if meta.get("key") != repr(key):
                return None
            files, at = [], 0
            for name, mode, size in meta["files"]:
                if not isinstance(name, str) or name != Path(name).name or name in ("", ".", ".."):
                    return None
                files.append((name, int(mode) & 0o777, body[at:at + size]))
                at += size
            if at != len(body):
                return None
        except (OSError, ValueError, TypeError, KeyError):
            return None
        files = tuple(files)
        self._keep(key, files)
        return files

    def _save(self, key, files):
        """Write the entry of ``key`` into the shared directory (atomically; errors ignored)."""
        directory = self.directory()
        if directory is None:
            return
        head = json.dumps({"key": repr(key), "files": [[n, m, len(b)] for n, m, b in files]}).encode()
        tmp = None
        try:
            directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=directory, suffix=".part")
            with os.fdopen(fd, "wb") as f:
                f.write(head + b"\n" + b"".join(b for _, _, b in files))
            os.replace(tmp, self._entry_path(directory, key))
        except OSError:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)

    def restore(self, key, cwd):
        """Write the files of ``key`` into ``cwd``; False when there is no such entry."""
        with self._lock:
            files = self._entries.get(key)
            if files is not None:
                self._entries.move_to_end(key)
        if files is None:
            files = self._load(key)
        with self._lock:
            if files is None:
                self.misses += 1
                return False
            self.hits += 1
        for name, mode, data in files:
            path = Path(cwd) / name
            path.unlink(missing_ok=True)  # a fresh file, as the compiler writes it
            path.write_bytes(data)
            os.chmod(path, mode)
        return True

    def store(self, key, cwd, output, before):
        """Keep the files the compile wrote in ``cwd``: ``output`` and its side files (``stem.su``),
        new or changed since the listing ``before`` (other compiles may write beside them meanwhile)."""
        after = _listing(cwd)
        stem = Path(output).stem + "."
        files = tuple((name, os.stat(Path(cwd) / name).st_mode & 0o777, (Path(cwd) / name).read_bytes())
                      for name, sig in sorted(after.items())
                      if (name == str(output) or name.startswith(stem)) and before.get(name) != sig)
        if self._keep(key, files):
            self._save(key, files)

    def _keep(self, key, files):
        """Keep ``files`` in memory under ``key``; False when already kept or too large."""
        size = sum(len(f[2]) for f in files)
        with self._lock:
            if key in self._entries or size > self.max_bytes:
                return False
            self._entries[key] = files
            self._size += size
            while self._size > self.max_bytes:
                _, old = self._entries.popitem(last=False)
                self._size -= sum(len(f[2]) for f in old)
        return True

    def clear(self):
        """Forget every entry kept in memory (the shared directory is left as it is)."""
        with self._lock:
            self._entries.clear()
            self._size = 0


COMPILE_CACHE = CompileCache()


def compile_c(cc, flags, sources, output, *, cwd, link=False, libs=("-lm",), cache=False):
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
    cache : bool
        Through :data:`COMPILE_CACHE` (see the module; off with
        ``DRACON_COMPILE_CACHE=0``).

    Returns
    -------
    Path

    Raises
    ------
    CodegenError
        A compiler error or any warning (the compiler's stderr must be empty).
    """
    argv = [cc, *map(str, flags), *([] if link else ["-c"]), *map(str, sources), "-o", str(output)]
    if link:
        argv += list(libs)
    key = CompileCache.key(argv, cwd) if cache and CompileCache.enabled() else None
    if key is not None and COMPILE_CACHE.restore(key, cwd):
        return Path(cwd) / output
    before = _listing(cwd) if key is not None else None
    _, err = run(argv, cwd=cwd, what=" ".join(map(str, argv[:1] + list(flags))))
    if err.strip():
        raise CodegenError(f"{cc}: diagnostics (must be none):\n{err[:4000]}")
    if key is not None:
        COMPILE_CACHE.store(key, cwd, output, before)
    return Path(cwd) / output
