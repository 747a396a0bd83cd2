"""The commands of the ``dracon`` CLI as plain Python functions.

Each returns a result object; the CLI (:mod:`dracon.cli`) only parses
arguments, calls one of these and prints. A notebook can call them directly::

    >>> from dracon import api
    >>> result = api.design(case="yuan-book-1988")
    >>> result.matching.satisfied
    False
"""

from __future__ import annotations

from dracon.design.cases import case_names, load_case
from dracon.design.config import load_design
from dracon.design.synthesis import compute_design
from dracon.errors import DesignError

__all__ = ["DEFAULT_CASE", "cases", "load", "design"]

DEFAULT_CASE = "yuan-book-1988"


def cases():
    """List the built-in designs.

    Returns
    -------
    list of (str, str)
        (name, description) pairs, sorted by name.
    """
    return [(name, load_case(name).description) for name in case_names()]


def load(file=None, case=None):
    """Load a design from a TOML file or a built-in case (default: the paper's).

    Parameters
    ----------
    file : str or Path, optional
    case : str, optional
        Built-in design name; exclusive with ``file``.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
    """
    if file is not None and case is not None:
        raise DesignError(["arguments: give a FILE or --case, not both"])
    if file is not None:
        return load_design(file)
    return load_case(case or DEFAULT_CASE)


def design(file=None, case=None):
    """Run the design step (model, split, gains, findings).

    Parameters
    ----------
    file : str or Path, optional
        A TOML design file.
    case : str, optional
        A built-in design (default ``"yuan-book-1988"``).

    Returns
    -------
    DesignResult
        ``.summary()`` is the readable text, ``.to_dict()`` the JSON form.
    """
    return compute_design(load(file, case))
