"""Exceptions of dracon.

A small hierarchy, in the manner of python-control's ``exception.py``: every
error that dracon raises on purpose derives from :class:`DraconError`, so a
caller (and the CLI) can tell a user mistake from a bug.
"""

from __future__ import annotations

__all__ = ["DraconError", "DesignError", "NotComputedError", "DesignWarning"]


class DraconError(Exception):
    """Base class of every error that dracon raises deliberately."""


class DesignError(DraconError):
    """An invalid design or robot description.

    Parameters
    ----------
    problems : list of str
        Every problem found, each starting with the key path of the offending
        field, e.g. ``"robot.links[1].mass: must be > 0, got -3"``, or, for
        an argument of a :mod:`dracon.api` function, with the parameter's
        name (``"gap: must be a number in (0, 10), got -1"``), which the CLI
        shows as its flag (``--gap``).
    source : str, optional
        Where the description came from (a file path or a case name).
    """

    def __init__(self, problems, source=None):
        # The same problem found twice (e.g. a [defaults] value inherited by
        # several joints) is reported once.
        self.problems = list(dict.fromkeys(problems))
        self.source = source
        head = f"invalid design {source}" if source else "invalid input"
        lines = [f"{head}: {len(self.problems)} problem(s)"]
        lines += [f"  - {p}" for p in self.problems]
        super().__init__("\n".join(lines))


class NotComputedError(DraconError):
    """A result was read before the step that computes it was run."""


class DesignWarning(UserWarning):
    """A design value that is legal but almost surely wrong.

    The message starts with the key path of the field, as a
    :class:`DesignError`'s problems do (``"robot.links[0].com: 4 m from the
    joint lies beyond the link's length 3 m ..."``). The design is still
    used as given; the ``dracon`` command prints each warning on stderr.
    """
