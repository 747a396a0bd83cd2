"""The source's statements about the responses (the paper's Figures 2 to 7), held against a simulation."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ClaimCheck", "response_claims", "CONVERGED_FRACTION", "FASTER_FRACTION"]

CONVERGED_FRACTION = 0.01  # |final position error| <= 1 % of the joint's move
# "Faster with the integral signal" needs a material change: every joint's RMS
# position error at least 5 % below that of (3-5); a smaller change (the paper's
# design gives 0.2 %) is within what a retuned gain or a different move shifts.
FASTER_FRACTION = 0.05


@dataclass(frozen=True)
class ClaimCheck:
    """One stated claim against the simulation.

    Attributes
    ----------
    claim : str
        ``positions_converge`` or ``integral_faster``.
    stated, measured : bool
        What the source says and what the simulation shows.
    holds : bool
        stated == measured.
    message : str
        The numbers behind the verdict.
    """

    claim: str
    stated: bool
    measured: bool
    holds: bool
    message: str

    def to_dict(self):
        return {"claim": self.claim, "stated": self.stated, "measured": self.measured,
                "holds": self.holds, "message": self.message}


def _positions_converge(design, metrics, src):
    c = design.claims
    rows = []
    ok = True
    for m, jd in zip(metrics["adaptive"], design.joints):
        move = abs(jd.trajectory.qf - jd.trajectory.q0) or 1.0
        final = abs(m.position_error_vs_desired.final)
        ok &= final <= CONVERGED_FRACTION * move
        rows.append(f"{m.joint} {final:.3g} rad ({final / move:.1%} of the move)")
    return ClaimCheck("positions_converge", bool(c.positions_converge), bool(ok), bool(ok) == c.positions_converge,
                      f"stated {c.positions_converge}{src}; final position error under (3-5): "
                      f"{', '.join(rows)}; criterion <= {CONVERGED_FRACTION:.0%} of the move")


def _integral_faster(design, metrics, src):
    c = design.claims
    rows = []
    ok = True
    for a, b in zip(metrics["adaptive"], metrics["adaptive_integral"]):
        ra, rb = a.position_error_vs_desired.rms, b.position_error_vs_desired.rms
        ok &= rb <= (1.0 - FASTER_FRACTION) * ra
        rows.append(f"{a.joint} {ra:.4g} -> {rb:.4g} rad ({(rb - ra) / ra:+.2%})")
    return ClaimCheck("integral_faster", bool(c.integral_faster), bool(ok), bool(ok) == c.integral_faster,
                      f"stated {c.integral_faster}{src}; RMS position error (3-5) -> (3-13): {', '.join(rows)}; "
                      f"criterion: every joint at least {FASTER_FRACTION:.0%} lower")


def response_claims(design, metrics):
    """Check the source's statements about the responses.

    ``positions_converge``: every joint's final position error (desired
    minus plant) under (3-5) is at most 1 % of its move. ``integral_faster``:
    with (3-13) every joint's RMS position error is at least
    ``FASTER_FRACTION`` (5 %) below that of (3-5).

    Parameters
    ----------
    design : Design
        Its ``claims``.
    metrics : dict of str to tuple of JointMetrics
        Per run name (``adaptive``, ``adaptive_integral`` are used).

    Returns
    -------
    tuple of ClaimCheck
        One per stated claim.
    """
    c = design.claims
    src = f" ({c.source})" if c.source else ""
    out = []
    if c.positions_converge is not None and "adaptive" in metrics:
        out.append(_positions_converge(design, metrics, src))
    if c.integral_faster is not None and {"adaptive", "adaptive_integral"} <= set(metrics):
        out.append(_integral_faster(design, metrics, src))
    return tuple(out)
