"""Certified arithmetic over boxes: enclosures of CasADi SX graphs and branch and bound.

Two independent arithmetics behind the same calls, each with its written
soundness argument in its module docstring:

- :mod:`~dracon.verify.certify.float_engine`: outward-rounded float64
  vectors (a whole batch of cells per pass over the graph, affine
  arithmetic), :class:`FloatFunction`; the default.
- :mod:`~dracon.verify.certify.arb_engine`: python-flint arb balls with
  first-order Taylor forms, one cell at a time, :class:`ArbFunction`; the
  slower second opinion.

Both take an expression or a function through the same front end
(:mod:`~dracon.verify.certify.sxgraph`), count their work in cells
(``work=``, default :data:`DEFAULT_WORK`; ``max_seconds=`` is an optional
clock cap) and return :class:`MaxResult` / :class:`LeResult`.
:mod:`~dracon.verify.certify.quadratic` is one more enclosure kind of the
float arithmetic, for expressions quadratic in some variables.
"""

from dracon.verify.certify.arb_engine import ArbFunction
from dracon.verify.certify.float_engine import FloatFunction
from dracon.verify.certify.quadratic import certified_max_quadratic_in, quadratic_variables
from dracon.verify.certify.results import DEFAULT_WORK, LeResult, MaxResult, UnsupportedOperationError

__all__ = [
    "ArbFunction",
    "FloatFunction",
    "DEFAULT_WORK",
    "LeResult",
    "MaxResult",
    "UnsupportedOperationError",
    "certified_max_quadratic_in",
    "quadratic_variables",
]
