"""Writing a generated file set to its output directory, all or nothing.

The files are written into a fresh temporary directory beside the target
and renamed into place, so the target holds either the previous complete
set or the new complete set, never a mixture and never a stale file. A
target that already holds the same design (same content hash in its
manifest, same files) is left untouched.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from dracon.codegen.sources import MANIFEST
from dracon.errors import DesignError
from dracon.writable import folder_problem, path_problem, write_problem

__all__ = ["write_files", "check_out_dir", "existing_hash"]


def check_out_dir(out):
    """Resolve and check an output directory.

    Parameters
    ----------
    out : str or Path
        Where the user asked for the files: a directory that does not exist
        yet (missing parents are created, below the nearest existing
        directory, which must be writable), an empty directory, or a
        directory written by a previous ``dracon codegen`` (it holds the
        manifest).

    Returns
    -------
    Path
        Absolute path of the directory (not resolved through a symlink: a
        symlink is refused).

    Raises
    ------
    DesignError
        The path is a file or a symlink, its parent is missing or not
        writable, or it is a non-empty directory dracon did not write.
    """
    if out is None or str(out) == "":
        raise DesignError(["out: an output directory is required"])
    if (problem := path_problem(out, "out")) is not None:
        raise DesignError([problem])
    path = Path(os.path.abspath(os.fspath(out)))
    problems = []
    if path.is_symlink():
        problems.append(f"out: {out} is a symbolic link; give the directory itself")
    elif path.exists() and not path.is_dir():
        problems.append(f"out: {out} exists and is not a directory")
    elif not _ancestor(path).is_dir():
        problems.append(f"out: {_ancestor(path)} exists and is not a directory")
    elif not os.access(_ancestor(path), os.W_OK | os.X_OK):
        problems.append(f"out: the directory {_ancestor(path)} is not writable")
    elif path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            problems.append(f"out: {out} is not writable")
        elif any(path.iterdir()) and not (path / MANIFEST).is_file():
            problems.append(f"out: {out} is a non-empty directory without {MANIFEST} "
                            f"(not written by dracon codegen); refusing to replace its files")
    # The files are written beside the directory first (then renamed into place): its folder must
    # take a new entry, whatever the permission bits say (root on /proc, a read-only mount).
    if not problems:
        problem = folder_problem(_ancestor(path), "out")
        if problem is not None:
            problems.append(problem)
    if problems:
        raise DesignError(problems)
    return path


def _ancestor(path):
    """The nearest existing parent of ``path`` (path itself excluded)."""
    p = path.parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def existing_hash(path):
    """The content hash recorded in ``path``'s manifest, or None."""
    try:
        data = json.loads((path / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data.get("hash") if isinstance(data, dict) else None


def _safe_name(root, name):
    """root / name, refusing any name that is not a plain file name inside root."""
    target = (root / name)
    if (Path(name).name != name or name in ("", ".", "..") or os.path.isabs(name)
            or target.resolve().parent != root.resolve()):
        raise DesignError([f"codegen: generated file name {name!r} would leave the output directory"])
    return target


def write_files(files, out, digest):
    """Write ``files`` into ``out`` unless it already holds ``digest``.

    Parameters
    ----------
    files : dict of str to str
        File name (plain names, no directories) -> content.
    out : str or Path
    digest : str
        Content hash (recorded in the manifest, which is one of ``files``).

    Returns
    -------
    (Path, bool)
        The directory and whether anything was written.

    Raises
    ------
    DesignError
        From :func:`check_out_dir`, or a file name that would leave ``out``.
    """
    path = check_out_dir(out)
    if path.is_dir() and existing_hash(path) == digest and sorted(p.name for p in path.iterdir()) == sorted(files):
        if all((path / name).read_text() == text for name, text in files.items()):
            return path, False
    try:
        _replace_with(files, path)
    except OSError as exc:
        raise DesignError([write_problem(path, "out", exc)]) from None
    return path, True


def _replace_with(files, path):
    """Write ``files`` into a new directory beside ``path``, then rename it to ``path`` (OSError passes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        for name, text in files.items():
            _safe_name(tmp, name).write_text(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it 0700
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
            os.rename(path, old / "d")
        try:
            os.rename(tmp, path)
        except OSError:
            if old is not None:
                os.rename(old / "d", path)  # put the previous set back
            raise
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
