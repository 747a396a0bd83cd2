"""Does the closed loop stay where its certificate holds? (docs/method.md s.4, s.6)

The bound rho_i is verified only on the operating set (position box,
velocity box, reference range): |eta_i| <= rho_i is known there and nowhere
else. The Lyapunov argument of Theorem 1 therefore says something about the
closed loop only while the state stays in the boxes. This module certifies
that it does, joint by joint, for the robust law (3-5) without the integral
signal w.

The argument
------------
Joint i, e_i = x_mi - x_i, V_i = e_i^T P_i e_i, s_i = b_i^T P_i e_i, and the
error dynamics e_i' = A_mi e_i - b_i (psi_i + eta_i) (s.4, no w). With
Q_i := -(A_mi^T P_i + P_i A_mi), evaluated exactly from the stored P_i (V_i'
depends on P_i only, so the design's Q is not trusted to be solved exactly),

    V_i' = -e_i^T Q_i e_i - 2 s_i (psi_i + eta_i).

Where |eta_i| <= rho_i: outside the layer (|s_i| > delta_i) s_i psi_i =
rho_i |s_i| >= |s_i eta_i|; inside, s_i (psi_i + eta_i) >= rho_i s_i^2 /
delta_i - rho_i |s_i| >= -rho_i delta_i / 4. So everywhere

    V_i' <= -e_i^T Q_i e_i + rho_i delta_i / 2                      (s.6)

and V_i decreases wherever e_i^T Q_i e_i > rho_i delta_i / 2. Let

    c_i = max(V_i(e_i(0)), (rho_i delta_i / 2) lambda_max(Q_i^-1 P_i)),

the second term being sup{V_i(e) : e^T Q_i e <= rho_i delta_i / 2}. Where
V_i > c_i, V_i strictly decreases, so V_i cannot rise above c_i: Omega_i =
{V_i <= c_i} is invariant as long as |eta_i| <= rho_i. Its half-extent along
coordinate k is sqrt(c_i (P_i^-1)_kk). With the reference model started at
x_d(0), x_mi = x_di, so x_i(t) = x_di(t) - e_i(t) lies in the joint's boxes
whenever

    sqrt(c_i (P_i^-1)_11) < min_t dist(q_di(t), edges of the position box),
    sqrt(c_i (P_i^-1)_22) < min_t dist(q_di'(t), edges of the velocity box).

First exit: if this holds for every joint, let T be the first time any
joint's state leaves its box. On [0, T] every joint is in its boxes and r in
its range, so (by the ``rho`` check) every |eta_i| <= rho_i there and every
e_i(T) is in Omega_i, strictly inside the boxes by a positive distance; by
continuity no state leaves at T, a contradiction. So the state never leaves
the operating set and the bound on eta holds along the whole motion. The
inequalities are strict for that reason. The conclusion rests on the ``rho``
check passing; this check adds what that one leaves open.

Limitation: with the integral signal (3-13), V_i = e^T P e + w_i^2 / alpha_i
and eta_i carries E (w), which (3-14) leaves out: |eta_i| <= rho_i is then
not established by the rho check and this closure says nothing about it.

A design's initial integral signal w_i(0) (its ``w0``, 0 by docs/method.md
s.4) does not enter this check: (3-5) holds w = 0 from t = 0 whatever w0
is, so its V_i(0) = e_i(0)^T P_i e_i(0). In the integral law's V_i, written
in the integral error w_i + eta_i (the term that decreases when w takes
up eta), the initial level gains (w_i(0) + eta_i(0))^2 / alpha_i, at most
(|w_i(0)| + rho_i)^2 / alpha_i where |eta_i| <= rho_i; the limitation
text states that bound for a design whose w0 is not 0 (information, not a
certified verdict: that law is not covered).

Certified arithmetic
--------------------
Every number a verdict rests on is an arb ball at ``PREC`` bits (outward
rounded; the design's doubles are entered exactly): Q_i, lambda_max(Q_i^-1
P_i) in closed form for 2 x 2, P_i^-1, V_i(e_i(0)), c_i and the extents. The
margins come from the trajectory's polynomial pieces in exact rational
arithmetic (the trajectory as its parameters define it; the float pieces
the simulation integrates differ from it by rounding), with extremes at the
pieces' ends and at the roots of the derivative (rational roots exactly,
others as certified arb enclosures). A joint passes only when arb says both
inequalities certainly hold, fails when one certainly does not, and is
undecided otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from flint import arb, arb_poly, ctx, fmpq, fmpq_poly

from dracon.design.law import initial_integral
from dracon.design.trajectory import Quintic, Trapezoid
from dracon.errors import DesignError, DraconError
from dracon.results import Result

from .closed_form import down, up

__all__ = ["PREC", "JointClosure", "ClosureResult", "closure", "initial_error", "exact_pieces",
           "state_margin", "Margin", "closure_lines", "INTEGRAL_LIMITATION"]

# Working precision of every ball, bits: far above double, so that a delta
# one ulp below the largest closing delta is still decided.
PREC = 192

INTEGRAL_LIMITATION = (
    "covers the robust law (3-5) without w; with the integral signal (3-13) V_i gains w_i^2/alpha_i and "
    "eta_i carries E w, which (3-14) leaves out, so this check does not cover that law")


def _q(x):
    """Exact fmpq of a double (or int / Fraction)."""
    f = Fraction(x)
    return fmpq(f.numerator, f.denominator)


def _poly(*c):
    return fmpq_poly([_q(v) if not isinstance(v, fmpq) else v for v in c])


def exact_pieces(traj):
    """The desired trajectory as exact rational polynomial pieces.

    Parameters
    ----------
    traj : Trapezoid or Quintic

    Returns
    -------
    list of (fmpq, fmpq or None, fmpq_poly)
        (start, width, p): on [start, start + width), q_d(t) = p(t - start).
        The last piece has width None (t >= its start, the final position
        held) and is constant.

    Raises
    ------
    DesignError
        For a trajectory kind without polynomial pieces.
    """
    if isinstance(traj, Trapezoid):
        q0, qf, T, vmax = (_q(v) for v in (traj.q0, traj.qf, traj.duration, traj.v_max))
        dist = abs(qf - q0)
        if dist == 0:
            return [(fmpq(0), None, _poly(q0))]
        ta = min(T - dist / vmax, T / 2)
        sg = fmpq(1) if qf > q0 else fmpq(-1)
        a = vmax / ta
        v = a * ta
        out = [(fmpq(0), ta, _poly(q0, 0, sg * a / 2))]
        if T - 2 * ta > 0:
            out.append((ta, T - 2 * ta, _poly(q0 + sg * a * ta * ta / 2, sg * v)))
        out.append((T - ta, ta, _poly(qf - sg * a * ta * ta / 2, sg * v, -sg * a / 2)))
        out.append((T, None, _poly(qf)))
        return out
    if isinstance(traj, Quintic):
        q0, qf, T = (_q(v) for v in (traj.q0, traj.qf, traj.duration))
        d = qf - q0
        return [(fmpq(0), T, _poly(q0, 0, 0, 10 * d / T**3, -15 * d / T**4, 6 * d / T**5)),
                (T, None, _poly(qf))]
    raise DesignError([f"closure: trajectory of kind {type(traj).__name__} has no exact polynomial pieces"])


def _critical_points(p, width):
    """Balls (or exact fmpq) containing every root of p' inside (0, width)."""
    dp = p.derivative()
    if dp.degree() <= 0:
        return []
    out = []
    _, factors = dp.factor()
    for f, _mult in factors:
        if f.degree() == 1:
            c = f.coeffs()
            x = -c[0] / c[1]
            if 0 < x < width:
                out.append(x)
            continue
        for z, _m in f.complex_roots():
            if not z.imag.contains(0):
                continue  # certainly not real
            x = z.real
            if x < 0 or x > arb(width):
                continue  # certainly outside the piece
            out.append(x)
    return out


def _value(p, x):
    """p(x) as a ball: exact for a rational x, an enclosure for a ball."""
    if isinstance(x, fmpq):
        return arb(p(x))
    return arb_poly([arb(c) for c in p.coeffs()])(x)


def _ball_min(vals):
    """Enclosure of the min of balls: [min of lowers, min of uppers]."""
    lo, hi = vals[0].lower(), vals[0].upper()
    for v in vals[1:]:
        if v.lower() < lo:
            lo = v.lower()
        if v.upper() < hi:
            hi = v.upper()
    return lo.union(hi)


@dataclass(frozen=True)
class Margin:
    """Certified min over t >= 0 of the distance of a coordinate to its box's edges.

    Attributes
    ----------
    ball : arb
        Contains the exact minimum (negative when the coordinate leaves the box).
    t : float
        A time where it is attained (the candidate with the least upper end), s.
    edge : str
        ``"lower"`` or ``"upper"``: the edge it is attained at.
    """

    ball: arb
    t: float
    edge: str


def state_margin(pieces, lo, hi, derivative=False):
    """Smallest distance of q_d(t) (or q_d'(t)) to the edges of [lo, hi], t >= 0.

    Negative when the coordinate leaves the interval.

    Parameters
    ----------
    pieces : list
        From :func:`exact_pieces`.
    lo, hi : float
        The box, entered exactly.
    derivative : bool
        Use q_d' instead of q_d.

    Returns
    -------
    Margin
        Computed at ``PREC`` bits (or the caller's precision, if higher).
    """
    with ctx.workprec(max(PREC, ctx.prec)):
        return _state_margin(pieces, _q(lo), _q(hi), derivative)


def _state_margin(pieces, qlo, qhi, derivative):
    cands = []  # (ball of the distance, t, edge)
    for start, width, p in pieces:
        if derivative:
            p = p.derivative()
        if width is None:
            if p.degree() > 0:
                raise DraconError("closure: the held final piece of a trajectory is not constant")
            xs = [fmpq(0)]
        else:
            xs = [fmpq(0), width] + _critical_points(p, width)
        for x in xs:
            v = _value(p, x)
            t = float(start + x) if isinstance(x, fmpq) else float(arb(start) + x.mid())
            cands.append((v - arb(qlo), t, "lower"))
            cands.append((arb(qhi) - v, t, "upper"))
    ball = _ball_min([c[0] for c in cands])
    best = min(cands, key=lambda c: float(c[0].upper()))
    return Margin(ball, best[1], best[2])


def _amax(a, b):
    """Enclosure of max(a, b) of two balls."""
    lo = a.lower() if a.lower() > b.lower() else b.lower()
    hi = a.upper() if a.upper() > b.upper() else b.upper()
    return lo.union(hi)


def _sym2(M):
    """(m11, m12, m22) arb of a 2 x 2 symmetric double matrix, exactly."""
    M = np.asarray(M, float)
    if M[0, 1] != M[1, 0]:
        raise DraconError(f"closure: P is not exactly symmetric: {M.tolist()}")
    return arb(float(M[0, 0])), arb(float(M[0, 1])), arb(float(M[1, 1]))


def _eig2(a, b, d):
    """(lambda_min, lambda_max) balls of the symmetric [[a, b], [b, d]]."""
    r = (((a - d) / 2) ** 2 + b * b).sqrt()
    return (a + d) / 2 - r, (a + d) / 2 + r


@dataclass(frozen=True, repr=False)
class JointClosure(Result):
    """The closure check of one joint (certified floats: uppers and lowers as named).

    Attributes
    ----------
    joint : str
    verdict : str
        "pass", "fail" or "undecided".
    rho, delta : float
        The design's.
    initial_error : (2,) tuple
        e_i(0) = x_mi(0) - x_i(0).
    level : float
        Upper bound of c_i.
    level_initial, level_layer : float
        Upper bounds of V_i(e_i(0)) and (rho delta / 2) lambda_max(Q^-1 P).
    lambda_max : float
        Upper bound of lambda_max(Q_i^-1 P_i).
    extent : (2,) tuple
        Upper bounds of the half-extents of Omega_i along q and q'.
    margin : (2,) tuple
        Lower bounds of the distance of q_d and q_d' to their boxes' edges.
    margin_time : (2,) tuple
        Where each margin is attained, s.
    ratio : (2,) tuple
        Lower and upper bound of max_k extent_k / margin_k (pass needs < 1;
        inf when a margin is not certainly positive).
    delta_max : float or None
        A double strictly below the largest delta_i that closes the loop at
        this rho (so substituting it passes), or None with ``delta_max_note``.
    delta_max_note : str
    ultimate_bound : float
        Upper bound of the s.6 ultimate bound on ||e_i||, for comparison.
    witness : dict or None
        When failing: the point of the boundary of Omega_i that lies outside
        the box (float arithmetic, illustrative), with the time and coordinate.
    message : str
    """

    joint: str
    verdict: str
    rho: float
    delta: float
    initial_error: tuple
    level: float
    level_initial: float
    level_layer: float
    lambda_max: float
    extent: tuple
    margin: tuple
    margin_time: tuple
    ratio: tuple
    delta_max: float | None
    delta_max_note: str
    ultimate_bound: float
    witness: dict | None
    message: str

    def headline(self):
        return f"{self.joint}: {self.verdict}, ratio <= {self.ratio[1]:.4g}"

    def summary(self):
        return self.message

    def to_dict(self):
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


def _joint(name, g, jd, e0):
    """JointClosure of one joint; all certified work at PREC bits."""
    p11, p12, p22 = _sym2(g.P)
    A = np.asarray(g.reference.A, float)
    a = [[arb(float(A[i, j])) for j in range(2)] for i in range(2)]
    P = [[p11, p12], [p12, p22]]
    # Q = -(A^T P + P A), exactly from the stored P (V' depends on P only).
    Qe = [[-(sum((a[k][i] * P[k][j] for k in range(2)), arb(0)) +
             sum((P[i][k] * a[k][j] for k in range(2)), arb(0))) for j in range(2)] for i in range(2)]
    q11, q12, q22 = Qe[0][0], (Qe[0][1] + Qe[1][0]) / 2, Qe[1][1]
    detP, detQ = p11 * p22 - p12 * p12, q11 * q22 - q12 * q12
    if not (p11 > 0 and detP > 0 and q11 > 0 and detQ > 0):
        raise _Undecidable("P or -(A_m^T P + P A_m) is not certainly positive definite")
    # lambda_max(Q^-1 P) for 2 x 2: the roots of l^2 - tr l + det, real >= 0.
    tr = (q22 * p11 - 2 * q12 * p12 + q11 * p22) / detQ
    disc = tr * tr - 4 * detP / detQ
    if not disc >= 0:
        disc = arb(0).union(disc.upper()) if disc.upper() >= 0 else arb(0)
    lam = (tr + disc.sqrt()) / 2
    pinv = (p22 / detP, p11 / detP)  # (P^-1)_11, (P^-1)_22
    e = [arb(float(x)) for x in e0]
    V0 = p11 * e[0] * e[0] + 2 * p12 * e[0] * e[1] + p22 * e[1] * e[1]
    rho, delta = arb(float(jd.rho)), arb(float(jd.delta))
    c_layer = rho * delta / 2 * lam
    c = _amax(V0, c_layer)
    ext = [(c * pinv[k]).sqrt() for k in range(2)]
    pieces = exact_pieces(jd.trajectory)
    mq = state_margin(pieces, jd.position[0], jd.position[1])
    mv = state_margin(pieces, jd.velocity[0], jd.velocity[1], derivative=True)
    marg = [mq.ball, mv.ball]
    inside = all(ext[k] < marg[k] for k in range(2))
    outside = any(ext[k] > marg[k] for k in range(2))
    verdict = "pass" if inside else ("fail" if outside else "undecided")
    if all(m > 0 for m in marg):
        r = [ext[k] / marg[k] for k in range(2)]
        ratio = (max(down(x) for x in r), max(up(x) for x in r))
    else:  # a margin not certainly positive: no finite ratio to report
        ratio = (math.inf, math.inf)
    dmax, note = _delta_max(marg, pinv, V0, rho, lam)
    wQ = _eig2(q11, q12, q22)
    wP = _eig2(p11, p12, p22)
    ub = (rho * delta * wP[1] / (2 * wQ[0] * wP[0])).sqrt()
    witness = _witness(g.P, jd, c, ext, marg, (mq, mv)) if verdict == "fail" else None
    jc = dict(joint=name, verdict=verdict, rho=float(jd.rho), delta=float(jd.delta),
              initial_error=tuple(float(x) for x in e0), level=up(c), level_initial=up(V0),
              level_layer=up(c_layer), lambda_max=up(lam), extent=tuple(up(x) for x in ext),
              margin=tuple(down(m) for m in marg), margin_time=(mq.t, mv.t), ratio=ratio,
              delta_max=dmax, delta_max_note=note, ultimate_bound=up(ub), witness=witness)
    return JointClosure(**jc, message=_message(jc))


class _Undecidable(Exception):
    """Internal: the arithmetic cannot decide a precondition of the argument."""


def _delta_max(marg, pinv, V0, rho, lam):
    """(double strictly below the largest closing delta, or None; note)."""
    if not all(m > 0 for m in marg):
        return None, ("none: the desired trajectory reaches the box's edge (margin not certainly > 0), "
                      "so no delta closes it")
    c_max = _ball_min([marg[k] * marg[k] / pinv[k] for k in range(2)])
    if V0 >= c_max:
        return None, "none: the initial error alone leaves the box"
    if not V0 < c_max:
        return None, "undecided: the initial error's level is at the box's level"
    d = 2 * c_max / (rho * lam)
    # Strictly below the exact value: substituting it gives c < c_max and
    # extents certainly below the margins.
    return math.nextafter(down(d), 0.0), "largest delta closing the loop at this rho (a double just below it)"


def _witness(P, jd, c, ext, marg, margins):
    """Boundary point of Omega beyond the box along the worst coordinate (floats)."""
    r = [float(ext[k].mid()) / max(float(marg[k].mid()), 1e-300) for k in range(2)]
    k = int(np.argmax(r))
    Pinv = np.linalg.inv(np.asarray(P, float))
    e = math.sqrt(float(c.mid())) * Pinv[:, k] / math.sqrt(Pinv[k, k])  # e_k = extent_k
    m = margins[k]
    # x = x_d - e: at a lower edge the state moves down by e_k, at an upper up.
    if m.edge == "upper":
        e = -e
    qd, dqd, _ = jd.trajectory.evaluate([m.t])
    x = np.array([qd[0], dqd[0]]) - e
    return {"t": m.t, "coordinate": ("q", "dq")[k], "edge": m.edge, "e": e.tolist(),
            "q": float(x[0]), "dq": float(x[1]),
            "box": (jd.position if k == 0 else jd.velocity).tolist()}


def _message(j):
    ext, mar = j["extent"], j["margin"]
    reach = (f"the V-level set reaches {ext[0]:.4g} rad (q) and {ext[1]:.4g} rad/s (q') from the desired "
             f"state")
    edges = f"the margins {mar[0]:.4g} rad and {mar[1]:.4g} rad/s to the box edges"
    dm = j["delta_max"]
    tail = (f"largest delta closing it at rho = {j['rho']:g}: {dm:.6g} (design {j['delta']:g})"
            if dm is not None else f"largest delta closing it: {j['delta_max_note']}")
    if j["verdict"] == "pass":
        return f"stays in its boxes (certified): {reach}, inside {edges}; {tail}"
    if j["verdict"] == "fail":
        return (f"{reach}, beyond {edges} ({j['ratio'][0]:.4g}x too far): the certificate does not keep the "
                f"state where rho holds; {tail}")
    return f"undecided: {reach}, against {edges}; {tail}"


@dataclass(frozen=True, repr=False)
class ClosureResult(Result):
    """The closure check of every joint, and the verdict.

    Attributes
    ----------
    case : str
    joints : tuple of JointClosure
    limitation : str
        What the check does not cover (the integral signal w).
    """

    case: str
    joints: tuple
    limitation: str = INTEGRAL_LIMITATION

    name = "closure"

    @property
    def verdict(self):
        """"pass" if every joint passes, "fail" if one fails, else "undecided"."""
        v = [j.verdict for j in self.joints]
        return "pass" if all(x == "pass" for x in v) else ("fail" if "fail" in v else "undecided")

    @property
    def passed(self):
        return self.verdict == "pass"

    @property
    def lower(self):
        """Lower bound of max over joints of extent / margin (pass needs < 1)."""
        return max(j.ratio[0] for j in self.joints)

    @property
    def upper(self):
        return max(j.ratio[1] for j in self.joints)

    @property
    def witness(self):
        """The worst failing joint's witness (with its name), or None."""
        bad = [j for j in self.joints if j.witness is not None]
        if not bad:
            return None
        j = max(bad, key=lambda x: x.ratio[0])
        return {"joint": j.joint, **j.witness}

    @property
    def message(self):
        if self.verdict == "pass":
            text = ("every joint's V-level set (initial error and boundary layer) lies inside its boxes (certified), "
                    "so the state stays where rho was verified; this rests on the rho check (|eta_i| <= rho_i "
                    "on the boxes)")
        else:
            text = "; ".join(f"{j.joint}: {j.message}" for j in self.joints if j.verdict != "pass")
        return f"{text}; {self.limitation}"

    def check_args(self):
        """(name, verdict, lower, upper, witness, message) for ``checks.Check``."""
        return (self.name, self.verdict, self.lower, self.upper, self.witness, self.message)

    def headline(self):
        return f"{self.case}: {self.verdict}"

    def summary(self):
        return "\n".join(closure_lines(self))

    def to_dict(self):
        return {"name": self.name, "case": self.case, "verdict": self.verdict, "lower": self.lower,
                "upper": self.upper, "witness": self.witness, "message": self.message,
                "limitation": self.limitation, "joints": [j.to_dict() for j in self.joints]}


def closure_lines(res):
    """Text lines of the closure check for a summary, one per joint.

    Parameters
    ----------
    res : ClosureResult

    Returns
    -------
    list of str
    """
    out = []
    for j in res.joints:
        out.append(f"closure: joint {j.joint}: [{j.verdict.upper()}] {j.message}; "
                   f"for comparison, the s.6 ultimate bound is ||e|| <= {j.ultimate_bound:.4g}")
    out.append(f"closure: {res.limitation}")
    return out


def initial_error(design):
    """e(0) per joint from a design's ``[simulate]`` q_offset / dq_offset.

    The plant starts at x_d(0) + offset and the reference model at x_d(0),
    so e(0) = -offset (0 when the design gives none).

    Parameters
    ----------
    design : Design

    Returns
    -------
    (n, 2) array
    """
    n = design.n
    out = np.zeros((n, 2))
    for k, key in enumerate(("q_offset", "dq_offset")):
        v = design.simulate.get(key, 0.0)
        vals = np.array(v, float) if isinstance(v, (tuple, list)) else np.full(n, float(v))
        if vals.shape != (n,) or not np.all(np.isfinite(vals)):
            raise DesignError([f"simulate.{key}: must be a finite number or {n} numbers, got {v!r}"],
                              design.source or None)
        out[:, k] = 0.0 - vals  # 0.0 - 0.0 is +0.0, where -0.0 would print as "-0.0"
    return out


def closure(result, initial_errors=None):
    """Certify that each joint's invariant V-level set lies inside its boxes.

    Parameters
    ----------
    result : DesignResult
    initial_errors : (n, 2) array_like, optional
        e_i(0) = x_mi(0) - x_i(0) per joint; default from the design's
        ``[simulate]`` offsets (:func:`initial_error`), 0 when absent.

    Returns
    -------
    ClosureResult

    Raises
    ------
    DesignError
        For an initial error of the wrong shape or not finite.
    """
    design = result.design
    n = design.n
    e0 = initial_error(design) if initial_errors is None else np.asarray(initial_errors, float)
    if e0.shape != (n, 2) or not np.all(np.isfinite(e0)):
        raise DesignError([f"closure: initial_errors must be finite, shape ({n}, 2), got {e0.tolist()!r}"])
    joints = []
    with ctx.workprec(PREC):
        for i, (g, jd) in enumerate(zip(result.joints, design.joints)):
            try:
                joints.append(_joint(jd.name, g, jd, e0[i]))
            except _Undecidable as exc:
                joints.append(_undecided(jd, e0[i], str(exc)))
    return ClosureResult(design.name, tuple(joints), _limitation(result))


def _limitation(result):
    """INTEGRAL_LIMITATION, with the design's w(0) and its integral-term bound when a w0 is not 0."""
    w0 = initial_integral(result)
    if not np.any(w0 != 0.0):
        return INTEGRAL_LIMITATION
    d = result.design
    bound = [(abs(w) + float(jd.rho)) ** 2 / float(jd.alpha) for w, jd in zip(w0, d.joints)]
    return (f"{INTEGRAL_LIMITATION}; the design's w(0) = {[float(f'{w:.6g}') for w in w0]} N m (w0, not 0: a "
            f"deviation from docs/method.md s.4) does not enter this check ((3-5) holds w = 0); in the integral "
            f"law's V_i it adds (w_i(0) + eta_i(0))^2/alpha_i <= (|w_i(0)| + rho_i)^2/alpha_i = "
            f"{[float(f'{b:.4g}') for b in bound]} to the initial level (not certified)")


def _undecided(jd, e0, why):
    inf = math.inf
    return JointClosure(jd.name, "undecided", float(jd.rho), float(jd.delta), tuple(float(x) for x in e0),
                        inf, inf, inf, inf, (inf, inf), (0.0, 0.0), (0.0, 0.0), (inf, inf), None,
                        "none: " + why, inf, None, f"undecided: {why}")
