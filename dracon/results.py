"""What every result of dracon shares: printing and one JSON encoding.

Every stage returns a frozen dataclass that derives from :class:`Result`:

- ``repr(result)`` is one line (``<DesignResult yuan-book-1988: 2 joints, ...>``),
  from the result's :meth:`Result.headline`;
- ``str(result)`` is its readable summary (:meth:`Result.summary`), which
  IPython's pretty printer shows too;
- :meth:`Result.to_dict` is its JSON form, and :func:`to_json` the one
  encoder every command uses.

The JSON encoding (the same for every command)
----------------------------------------------
JSON has no infinities or NaN. dracon writes ``+inf`` as the string
``"inf"``, ``-inf`` as ``"-inf"`` and NaN as ``"nan"``; every other number
is a JSON number (numpy scalars and arrays become plain numbers and lists).
``None`` is ``null`` and means "not computed" or "does not exist" (e.g. no
finite rho by a form), never a number.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from pathlib import PurePath

import numpy as np

__all__ = ["Result", "jsonable", "to_json", "plain", "INF", "NEG_INF", "NAN"]

INF, NEG_INF, NAN = "inf", "-inf", "nan"


def plain(x):
    """A float, int or bool from a numpy scalar (anything else unchanged)."""
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return x


def _number(x):
    x = float(x)
    if math.isfinite(x):
        return x
    if math.isnan(x):
        return NAN
    return INF if x > 0 else NEG_INF


def jsonable(o):
    """``o`` as plain JSON values, with the documented encoding of inf and nan.

    Parameters
    ----------
    o : object
        dicts (keys become strings), lists, tuples, numpy arrays and
        scalars, floats, ints, bools, str, None, enums, paths, dataclasses
        (through their ``to_dict`` when they have one, else their fields)
        and complex numbers (``[re, im]``).

    Returns
    -------
    object
        Made of dict, list, str, int, float (finite), bool and None.

    Raises
    ------
    TypeError
        For anything else (a bug: every field of a result must be encodable).
    """
    if o is None or isinstance(o, (str, bool)):
        return o
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return _number(o)
    if isinstance(o, (complex, np.complexfloating)):
        return [_number(o.real), _number(o.imag)]
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, enum.Enum):
        return jsonable(o.value)
    if isinstance(o, PurePath):
        return str(o)
    if hasattr(o, "to_dict"):
        return jsonable(o.to_dict())
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return {f.name: jsonable(getattr(o, f.name)) for f in dataclasses.fields(o)}
    raise TypeError(f"cannot encode {type(o).__name__} as JSON")


def to_json(o, indent=2):
    """str: ``o`` as JSON text (:func:`jsonable`, then strict ``json.dumps``)."""
    return json.dumps(jsonable(o), indent=indent, allow_nan=False)


class Result:
    """Mixin of every result: one-line repr, summary as str, JSON form.

    Subclasses define :meth:`headline` (a short phrase), :meth:`summary`
    (the readable text) and :meth:`to_dict`, and are declared with
    ``@dataclass(frozen=True, repr=False)`` (else the dataclass's generated
    repr, thousands of characters for arrays, replaces the one-line one).
    """

    def headline(self):
        """str: what the one-line repr says after the class name."""
        return ""

    def summary(self):
        """str: the readable summary the CLI prints."""
        raise NotImplementedError

    def to_dict(self):
        """dict: the JSON form (plain values; see :func:`jsonable`)."""
        raise NotImplementedError

    def __repr__(self):
        head = self.headline()
        return f"<{type(self).__name__}{' ' + head if head else ''}>"

    def __str__(self):
        return self.summary()

    def _repr_pretty_(self, p, cycle):
        p.text(repr(self) if cycle else self.summary())
