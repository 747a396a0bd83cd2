"""What the certified arithmetic returns, defined once for both back ends.

:class:`MaxResult` (a certified maximum), :class:`LeResult` (a ``<=``
decision), :class:`UnsupportedOperationError` (a graph operation an
arithmetic cannot enclose) and :data:`DEFAULT_WORK`, the cell budget of one
certified maximum unless told otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["MaxResult", "LeResult", "UnsupportedOperationError", "DEFAULT_WORK"]

# Cells one certified maximum may evaluate unless told otherwise: the budget
# is a count, so a result depends only on its input, never on the machine.
DEFAULT_WORK = 100_000


class UnsupportedOperationError(ValueError):
    """The SX graph contains an operation the interval evaluator cannot enclose."""


@dataclass(frozen=True)
class MaxResult:
    """Outcome of a certified maximum (either arithmetic's ``certified_max``).

    Attributes
    ----------
    lower : float
        Certainly attained: ``objective(x) >= lower`` exactly (arb).
    upper : float
        Certified: ``objective <= upper`` on the whole box (``inf`` if no
        finite bound was found).
    witness : numpy.ndarray
        (n,) point of the box attaining ``lower``.
    value_float : float
        CasADi's float value of the objective at ``x`` (re-check).
    gap : float
        ``upper - lower``.
    rel_gap : float
        ``gap / max(|lower|, tiny)``.
    work : int
        Cells evaluated.
    open_cells : int
        Cells still unresolved at the end.
    seconds : float
        Elapsed wall time (reported, never decides anything).
    status : str
        ``"converged"`` (gap reached) or ``"budget"`` (time ran out, or the
        cells reached the resolution of doubles).
    output : tuple of int
        Selected outputs; the objective is their max (of ``|y_k|`` if
        ``absolute``).
    absolute : bool
    method : str
        Cell enclosure used.
    notes : list of str
    """

    lower: float
    upper: float
    witness: np.ndarray
    value_float: float
    gap: float
    rel_gap: float
    work: int
    open_cells: int
    seconds: float
    status: str
    output: tuple
    absolute: bool
    method: str
    notes: list = field(default_factory=list)


@dataclass(frozen=True)
class LeResult:
    """Outcome of either arithmetic's ``certify_le``.

    Attributes
    ----------
    verdict : str
        ``"pass"`` (certified max <= threshold), ``"fail"`` (a point ``x`` in
        the box with objective > threshold, certain in arb and confirmed in
        floats) or ``"undecided"``.
    threshold : float
        The threshold (nearest double if given as a string).
    upper : float
        Certified upper bound on the objective over the cells examined
        (for ``"pass"``: over the whole box, <= threshold).
    lower : float
        Best certainly attained value.
    witness : numpy.ndarray or None
        (n,) point of the box where the objective exceeds the threshold
        (``"fail"``; else the best point found).
    value_float : float
        CasADi's float value at ``x``.
    work, seconds, output, absolute, method
        As in :class:`MaxResult`.
    reason : str
        Why the verdict was reached.
    """

    verdict: str
    threshold: float
    upper: float
    lower: float
    witness: np.ndarray
    value_float: float
    work: int
    seconds: float
    output: tuple
    absolute: bool
    method: str
    reason: str
