"""Certified maximization of CasADi SX functions over boxes (python-flint arb).

What this module proves
-----------------------
For a function ``y(x)`` given as a CasADi SX graph and a box ``[lo, hi]`` of
doubles, :func:`certified_max` returns ``lower <= max_box objective <= upper``
(objective: one output, ``|output|``, or the max over several outputs):

- ``upper`` is rigorous. A branch and bound bisects the box into cells that
  cover it (children share the split coordinate, a double). Every cell gets
  an outward-rounded arb enclosure of the objective (see *Enclosures*). A
  cell is removed only if (a) its certified upper bound is <= a value that
  is certainly attained, or (b) the objective is C^1 there and certainly
  increases (gradient sign certain on the closed cell) towards a face that
  is inside the box, so no maximizer of the box lies in the cell
  (monotonicity test; a cell whose increasing face is on the box boundary
  is replaced by that face). The reported float is arb's upper endpoint
  rounded up (checked exactly against the endpoint, nudged with
  :func:`math.nextafter`). Cells that doubles cannot split any further stay
  in the bound.
- ``lower`` is attained: the lower endpoint of an arb enclosure of the
  objective at a point ``x`` of the box (cell centres, optional hint
  points), so ``objective(x) >= lower`` exactly. ``value_float`` is CasADi's
  own float value at ``x``, re-checked against the arb enclosure there and
  against ``upper`` (an independent evaluator).

Enclosures
----------
``"taylor"`` (default): every node of the graph of ``[y, dy/dx]`` is carried
as a first-order Taylor form ``v + a . (x - c)`` (arb ball ``v``, arb row
``a``; products and nonlinear functions push rigorous Lagrange remainders
into ``v``), so that linear correlations survive (plain intervals blow up on
the elimination CasADi uses for ``M^-1``). The bound of ``y`` is the range of
its form, intersected with a second-order centred bound built from the forms
of the gradient (exact parabola per coordinate, ``|H_ij| r_i r_j`` for the
cross terms). ``"affine"``: the Taylor form of ``y`` only. ``"centred"``:
natural interval extension intersected with the mean-value form
``y(c) + J(X) (X - c)``. ``"natural"``: plain intervals.

Which function is certified
---------------------------
CasADi stores every constant as a double, and folds constant subexpressions
in double arithmetic when the graph is built. Each stored double is entered
into arb exactly (``arb(float)``), so the certificate is for the real-valued
function defined by the SX graph *with its double constants*, evaluated in
exact real arithmetic (the double-valued model). A decimal such as 9.81 or
0.001 in a design file was already rounded to the nearest double before it
reached the model. Parameters that should be exact decimals can be kept out
of the graph and passed as ``fixed`` values (e.g. ``{"beta": ["0.012",
"0.012"]}``); those are entered as arb balls containing the decimal.

Undefined points are never bounded finitely: an enclosure that is not finite
(division by an interval containing zero, log or sqrt of an interval reaching
below zero, ...) makes the cell's bound ``inf``. Operations with a bounded
range (sin, cos, atan, tanh, sign, erf, exp, division, comparisons) return
NaN when an input is not finite ("poison" semantics), so such a cell cannot
become finite further down the graph. Only ``if_else`` with a condition that
is exactly 0 discards its other branch, as the generated C code does.
Consequence: ``sqrt``/``log`` exactly at the edge of their domain (e.g.
``sqrt(x)`` with ``x`` down to 0) give non-finite enclosures (undecided).

Smoothness
----------
The mean-value and second-order forms need the function locally Lipschitz
with the gradient enclosure containing its (Clarke) generalized gradient:
true for graphs of smooth elementary functions on their domains plus
``fabs``, ``fmin``, ``fmax``. They are switched off when the function graph
contains a jump (comparison, ``if_else``, ``sign``, ``atan2`` with its branch
cut): ``ArbFunction.smooth``. The monotonicity test needs C^1 and is
also off when the graph contains ``fabs``/``fmin``/``fmax`` (use
``absolute=True`` for ``|y|`` of a C^1 ``y`` instead).

Modules
-------
This module is the public facade; the implementation is split into

- :mod:`dracon.verify.certify.arb_ops`: arb conversions (:func:`to_arb`,
  :func:`arb_upper_float`, :func:`arb_lower_float`) and the interval
  kernels of the CasADi operations;
- :mod:`dracon.verify.certify.arb_taylor`: the same operations on first-order
  Taylor forms;
- :mod:`dracon.verify.certify.arb_tape`: compiling an SX graph into tapes
  (generated evaluators), :class:`ArbFunction`;
- :mod:`dracon.verify.certify.arb_cell`: bounds on one cell for each of
  :data:`METHODS`;
- :mod:`dracon.verify.certify.arb_bb`: the arb back end of the shared
  branch and bound (:mod:`dracon.verify.certify.branch`), with the
  monotonicity test, :func:`certified_max`, :func:`certified_max_abs`,
  :func:`certify_le`.

The tapes come from the compiler shared with the float arithmetic
(:mod:`dracon.verify.certify.tape`); the generated evaluators
(``exec``) contain only integer indices, integer exponents and fixed helper
names, never a string from a model or a user.

"""

from __future__ import annotations

from dracon.verify.certify.results import DEFAULT_WORK, LeResult, MaxResult, UnsupportedOperationError
from dracon.verify.certify.arb_bb import (
    certified_max,
    certified_max_abs,
    certify_le,
)
from dracon.verify.certify.arb_cell import METHODS
from dracon.verify.certify.arb_ops import (
    NAN,
    ONE,
    TWO,
    ZERO,
    arb_lower_float,
    arb_upper_float,
    to_arb,
)
from dracon.verify.certify.arb_tape import ArbFunction

__all__ = [
    "METHODS",
    "ArbFunction",
    "MaxResult",
    "LeResult",
    "UnsupportedOperationError",
    "certified_max",
    "certified_max_abs",
    "certify_le",
    "DEFAULT_WORK",
    "arb_upper_float",
    "arb_lower_float",
    "to_arb",
]
