"""Whether dracon can write where a user asked it to, found out before any work is done.

``os.access`` answers from the permission bits alone: it says yes for root on
``/proc`` or ``/sys``, on a read-only mount for some file systems, and on a
full disk. The only reliable test is to write: :func:`folder_problem` makes an
empty directory in the folder and removes it again. The commands that write
(``codegen --out``, ``report --out``, ``propose``/``tune --write``,
``simulate``/``robustness --out``) call it on their output's folder before
they compute anything, so that an output that cannot be written is a clear
input error at once (exit 2), not an internal error after minutes of work.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ["path_problem", "folder_problem", "directory_problem", "write_problem"]


def path_problem(value, field):
    """A problem text when an output ``value`` is not a path (str or os.PathLike), else None."""
    if isinstance(value, (str, os.PathLike)):
        return None
    return f"{field}: must be a path (str or Path), got {type(value).__name__}"


def folder_problem(folder, field):
    """A problem text when nothing can be created in ``folder``, else None.

    Parameters
    ----------
    folder : str or Path
        An existing directory.
    field : str
        The parameter the problem names (``"out"``, ``"write"``; the CLI shows its flag).

    Returns
    -------
    str or None
    """
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".dracon-probe-", dir=os.fspath(folder)))
    except OSError as exc:
        return f"{field}: cannot write in {folder}: {exc.strerror or exc}"
    return None


def directory_problem(path, field):
    """A problem text when a directory of output files cannot be made or written at ``path``, else None.

    Nothing is created: ``path`` may be an existing directory (written into) or not exist yet
    (made later, with its missing parents, under its nearest existing ancestor).

    Parameters
    ----------
    path : str or Path
    field : str

    Returns
    -------
    str or None
    """
    p = os.path.abspath(os.fspath(path))
    if os.path.exists(p) and not os.path.isdir(p):
        return f"{field}: {path} exists and is not a directory"
    anc = p
    while not os.path.exists(anc) and os.path.dirname(anc) != anc:
        anc = os.path.dirname(anc)
    if not os.path.isdir(anc):
        return f"{field}: {anc} exists and is not a directory"
    return folder_problem(anc, field)


def write_problem(path, field, exc):
    """The problem text of a write to ``path`` that failed with the OSError ``exc`` (disk full, ...)."""
    return f"{field}: cannot write {path}: {exc.strerror or exc}"
