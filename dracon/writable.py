"""Whether dracon can write where a user asked it to, found out before any work is done.

``os.access`` answers from the permission bits alone: it says yes for root on
``/proc`` or ``/sys``, on a read-only mount for some file systems, and on a
full disk. The only reliable test is to write: :func:`folder_problem` makes an
empty directory in the folder and removes it again. The commands that write
(``codegen --out``, ``report --out``, ``propose``/``tune --write``) call it on
their output's folder before they compute anything, so that an output that
cannot be written is a clear input error at once (exit 2), not an internal
error after minutes of work.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ["folder_problem", "write_problem"]


def folder_problem(folder, field):
    """A problem text when nothing can be created in ``folder``, else None.

    Parameters
    ----------
    folder : str or Path
        An existing directory.
    field : str
        What the problem names (``"--out"``, ``"write"``).

    Returns
    -------
    str or None
    """
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".dracon-probe-", dir=os.fspath(folder)))
    except OSError as exc:
        return f"{field}: cannot write in {folder}: {exc.strerror or exc}"
    return None


def write_problem(path, field, exc):
    """The problem text of a write to ``path`` that failed with the OSError ``exc`` (disk full, ...)."""
    return f"{field}: cannot write {path}: {exc.strerror or exc}"
