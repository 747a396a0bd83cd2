"""The float arithmetic: outward-rounded float64 vectors, and certified maxima.

The faster of the two independent arithmetics (the other,
:mod:`dracon.verify.certify.arb_engine`, works in arb balls one cell at a
time): here every SX node holds two numpy arrays ``lo``, ``hi`` of shape
(k,), one entry per cell, so a whole batch of cells is bounded by one pass
over the graph. The graph is compiled by the shared compiler
(:mod:`dracon.verify.certify.tape`) and searched by the shared branch and
bound (:mod:`dracon.verify.certify.branch`, with the float back end of
:mod:`dracon.verify.certify.float_bb`). :func:`certified_max`,
:func:`certify_le` and :func:`certified_max_abs` return
:class:`MaxResult` / :class:`LeResult` (:mod:`dracon.verify.certify.results`).

Soundness argument (why every enclosure contains the exact value)
-----------------------------------------------------------------
*Which function.* The certificate is for the real function defined by the SX
graph with its double constants, in exact real arithmetic. CasADi stores
every constant as a double and every double is used as the exact binary
number it is (a decimal such as 0.001 was rounded when the graph was
built). Fixed parameters given as decimal strings or Fractions are entered
as the interval of the two doubles around them.

*Floating-point environment.* The arithmetic below is numpy float64 (SSE2 /
AVX on x86_64), which is IEEE 754 binary64 with round-to-nearest as long as
nobody changed the rounding mode or switched on flush-to-zero /
denormals-are-zero (some ``-ffast-math`` shared libraries do that when
loaded). :func:`check_fpu` tests both (a sum that rounds differently in each
directed mode, a sum with a subnormal result and one of subnormal operands,
in one numpy addition) before every evaluation batch and raises if the
environment is not the default one.

*Basic operations (+, -, *, /, sqrt).* IEEE 754 rounds them correctly: for a
finite computed result ``r`` of an exact real ``v``, ``|v - r| <= 2^-53 |r|``
when ``r`` is normal and ``<= 2^-1075`` otherwise. A lower endpoint is then
replaced by ``RN(r - d)``, an upper one by ``RN(r + d)``, with ``d = RN(|r| +
T) C``, ``C = 2^-51``, ``T = 2^-969`` (the product by the power of two ``C`` is
exact, ``d >= max(2^-51 |r|, 2^-1020)``, ``d <= 2^-50 |r| + 2^-1019``). If
``|r| >= 2^-1000``: ``RN(r - d) <= r - d + 2^-53 |r - d| + 2^-1075 <= r -
(3 * 2^-53 - 2^-103) |r| + 2^-1071 < r - 2^-53 |r| <= v``. If ``|r| <
2^-1000``: ``RN(r - d) <= r - 2^-1020 + 2^-1052 < r - 2^-1053 <= v``.
Symmetrically for upper endpoints. This costs four cheap numpy calls where
one ``np.nextafter`` costs as much as six adds, and widens by 2-4 ulp instead
of 1: immaterial at the 1e-2 gaps asked for. Negation, ``fabs``, ``fmin``,
``fmax``, the comparisons and the constants are exact and are not widened.
Interval rules: the product takes min/max of the four endpoint products
(each rounded, then the min and max widened); ``sq`` and ``fabs``
use the tight one-variable rules (``[min|x|^2, max|x|^2]``); a quotient or
reciprocal needs a denominator interval that excludes 0; ``sqrt`` needs
``lo >= 0``; integer powers (``pow``/``constpow`` whose exponent is a
constant integer) multiply magnitudes with the same rounding per step, using
monotonicity of ``x^k`` for odd ``k`` and ``|x|^k`` for even ``k``.

*Library functions (sin, cos, exp, log, atan, tanh).* numpy calls either
glibc (its manual's table of known errors lists 1 ulp for ``sin``/``cos`` in
double on x86_64) or, on AVX-512 CPUs, SVML kernels documented with a maximum
error of 4 ulp. Each value ``f`` is widened by ``d = |f| 2^-48 + 1e-300`` (at
least 16 ulp; the rounding of ``f - d`` costs at most one more; the absolute
guard covers subnormal results), then clamped to the function's range
(``[-1, 1]`` for sin/cos). The accuracy of the library on the machine is
checked against arb in ``tests/test_float_engine.py`` (measured here: 0.51 ulp).
Arguments of sin/cos beyond ``2^20`` in magnitude give
``[-1, 1]``. For ``[a, b]`` with ``b - a < 2 pi`` the range of sin is the
hull of ``sin a``, ``sin b`` plus +1 if the interval contains a point ``pi/2
+ 2 k pi`` and -1 if it contains ``-pi/2 + 2 k pi`` (cos: ``2 k pi`` and ``pi
+ 2 k pi``); between such points sin is monotone. The test uses ``a' = a -
1e-9 (1 + |a|)``, ``b' = b + 1e-9 (1 + |b|)`` and ``ceil((a' - p)/(2 pi)) <=
floor((b' - p)/(2 pi))`` in floats: for ``|a|, |b| <= 2^20`` the rounding
error of that float expression, including the errors of the double
constants ``pi/2`` and ``2 pi``, is below ``1e-14 (2 + |a|)`` in units of
``x``, five orders of magnitude less than the enlargement, so a critical point
inside ``[a, b]`` is never missed; the enlargement can only add an extremum
that lies within ``1e-9 (1 + |x|)`` of an endpoint, where the overestimate is
at most ``(1e-9 (1 + |x|))^2 / 2``. ``exp``, ``log``, ``atan`` and ``tanh`` are
monotone: endpoint values, widened as above.

*Undefined points and overflow ("poison").* Every operation keeps the rule:
if an endpoint of an operand is NaN or infinite, an endpoint of the result
is NaN or infinite. Arithmetic does so by itself (``inf - inf``, ``0 * inf``
give NaN); the operations that could turn a non-finite operand into a finite
result (division, reciprocal, sin, cos, exp, atan, tanh, sign, fmin, fmax,
comparisons, ``pow(x, 0)``) return NaN explicitly, and so do a denominator
interval containing 0, ``sqrt`` of an interval reaching below 0 and ``log`` of
one reaching 0. So an output is finite on a cell only if every intermediate
of its graph is finite there (the semantics of the arb engine), and a
non-finite output makes the cell's bound infinite: an undefined point or an
overflow can leave a cell unresolved but never produce a finite wrong bound.
Since overflow is poison, the widening formulas above only need to hold for
finite results.

*Mean-value form.* For a cell ``X`` with centre ``c`` (a double inside the
cell) ``f(X) ⊂ f([c, c]) + sum_i J_i(X) (X_i - c_i)``, where ``J(X)`` is the
interval evaluation of CasADi's Jacobian graph over the cell and
``f([c, c])`` the interval evaluation at the degenerate box (not a float).
This is the mean-value theorem along the segment from ``c`` to ``x``: for
graphs built from operations smooth on their domains plus ``fabs``, ``fmin``,
``fmax`` the function is Lipschitz on the cell when its natural enclosure and
``J(X)`` are finite (every factor of the chain rule is then bounded on the
cell), so along the segment it is absolutely continuous, its derivative
exists almost everywhere and equals the AD formula with ``sign``/comparison
values in their interval hulls (where an argument of ``fabs`` vanishes on a
set of positive length its derivative vanishes almost everywhere there), so
the increment lies in ``J(X) . (x - c)``. The result is intersected with the natural enclosure.
If the value graph itself contains a jump (comparisons, ``if_else``,
``sign``) the mean-value form and the monotonicity rule are switched off
(:attr:`FloatFunction.smooth`); a non-finite ``J(X)`` falls back to the natural
enclosure on that cell.

*Affine arithmetic.* With :attr:`FloatFunction.affine` = ``"full"`` (the
default) the value+Jacobian tape of the centred form is evaluated by
:func:`dracon.verify.certify.float_affine.run_affine` instead of plain intervals:
every node carries an affine form in the normalised box variables plus an
error term, intersected node by node with the interval rule above (see that
module's docstring for its soundness argument). It encloses the same node
values at every point of the cell, so the natural enclosure, ``J(X)`` and
everything built on them above stay valid; ``True`` only intersects the
output values with the affine enclosure, ``False`` is plain intervals. Small
batches (the few cells a round of a best-first search bisects) are evaluated
a group of equal instructions at a time
(:mod:`dracon.verify.certify.float_levels`), larger ones an instruction at a
time; both perform the float operations of the one-object-per-node
reference (``float_affine.run_affine_reference``) in the same order and give
its bits, so the path taken (which depends on the batch size, hence on how
the cells are shared among workers) never changes a number. Batches of at
most two distinct cells in at most 7 dimensions (the root and first round of
a search that closes at once) are bounded in Python floats by
:mod:`dracon.verify.certify.float_scalar`: the same rules operation for
operation (IEEE +, -, *, /, sqrt round the same in Python as in numpy;
``np.sin`` / ``np.cos`` of a float are the array functions), the same bits;
the float back end then finishes such a batch (faces, scores, attained values)
in Python floats as well, with the array code's rules (``np.maximum``'s tie rule
included), before the search takes it as arrays.

*Seed points.* A ``"max"`` search takes from its seed points only the
largest attained value and the first point holding it. Along the value
tape in plain floats each output's value lies in its enclosure at the point
(round-to-nearest is monotone, every interval rule contains the rounded
result of its operation at operands inside its operand intervals), so the
float objective bounds the attained value; only the points whose float
objective is not below the attained value of the best of them are enclosed
(``float_bb``), and the result is that of enclosing all of them, bit for bit.

*Branch and bound.* Why the search is sound: :mod:`dracon.verify.certify.branch`
(the attained values it uses are lower endpoints of interval evaluations at
points of the box, so the function there is >= them). The float back end's
monotonicity rule (under the conditions of the mean-value form) replaces a
cell by a face: if ``s J_ki(X) > 0`` on the cell
(``s`` = -1 for the ``-y_k`` part of ``|y_k|``) the objective part ``s y_k`` is
increasing in ``x_i`` on the cell, so its maximum over the cell is attained on
the face ``x_i = hi_i``; ``J_ki(X) = [0, 0]`` means ``y_k`` does not vary with
``x_i`` there. Bounds of a cell stay valid for its faces and children. The
reported ``upper`` is the maximum over the remaining cells (and the attained
value), so ``max f <= upper``; ``lower`` is attained at the returned
``witness``, which is re-evaluated in CasADi floats as an independent check.

Unsupported: CasADi operations other than those in :data:`SUPPORTED` (e.g.
``tan``, ``asin``, ``atan2``, ``erf``, non-integer or non-constant powers)
raise :class:`UnsupportedOperationError` when the function is compiled.
"""

from __future__ import annotations

from dracon.verify.certify.results import LeResult, MaxResult, UnsupportedOperationError
from dracon.verify.certify.results import DEFAULT_WORK
from dracon.verify.certify.float_bb import certified_max, certified_max_abs, certify_le
from dracon.verify.certify.float_ops import SUPPORTED, check_fpu
from dracon.verify.certify.float_tape import FloatFunction

__all__ = [
    "FloatFunction",
    "certified_max",
    "certified_max_abs",
    "certify_le",
    "DEFAULT_WORK",
    "check_fpu",
    "SUPPORTED",
    "MaxResult",
    "LeResult",
    "UnsupportedOperationError",
]
