"""The design step: from a validated :class:`Design` to a :class:`DesignResult`.

Derives the model, resolves beta, evaluates the matching condition over the
workspace, computes every joint's gains, and compares every number the
design's source states (``[claims]``) with what dracon computes. Each
disagreement becomes a :class:`Finding` with the numbers that show it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import derive
from dracon.errors import DesignError
from dracon.results import Result, jsonable

from .gains import LyapunovError, joint_gains
from .law import initial_integral
from .split import inertia_eigen_range, optimal_beta, sup_norm_E

__all__ = ["Finding", "DesignResult", "compute_design", "MAX_INERTIA_CONDITION"]

# Relative difference above which a stated number "differs" from dracon's.
CLAIM_RTOL = 0.01
# Largest lambda_max / lambda_min of M over the position box a design may have. Real arms are at
# 1e1 to 1e4 (the paper's arm 43, franka-panda without armature ~700); past 1e12 float64 no longer
# resolves M's smallest eigenvalue (its rounding error is ~1e-16 lambda_max), so M^-1, E and the
# gains are noise: values each valid alone (a 1e11 m point mass arm, a 1e11 gear ratio) gave
# ZeroDivisionError and LinAlgError ("SVD did not converge") in the design step.
MAX_INERTIA_CONDITION = 1e12


@dataclass(frozen=True)
class Finding:
    """A discrepancy or warning the design reveals.

    Attributes
    ----------
    code : str
        Stable identifier, e.g. ``"matching-violated"``.
    message : str
        With the numbers that show it.
    severity : str
        ``"discrepancy"`` (a stated number is wrong), ``"violation"`` (a
        condition of the method fails) or ``"note"``.
    """

    code: str
    message: str
    severity: str = "discrepancy"


@dataclass(frozen=True, repr=False)
class DesignResult(Result):
    """Everything the design step computes.

    ``repr`` is one line, ``str`` the readable summary (:meth:`summary`),
    :meth:`to_dict` the JSON form of ``dracon design --json``.

    Attributes
    ----------
    design : Design
    dynamics : Dynamics
    beta : (n,) array
        The beta used (resolved when the design says "optimal").
    joints : tuple of JointGains
    eigen : EigenRange
        Of M over the joint-position box.
    matching : NormSup
        sup ||E||_2 over the box for ``beta``.
    beta_optimal : BetaOptimal
    findings : tuple of Finding
    """

    design: object
    dynamics: object
    beta: np.ndarray
    joints: tuple
    eigen: object
    matching: object
    beta_optimal: object
    findings: tuple

    def headline(self):
        """str: name, joints, matching verdict and number of findings."""
        d, m = self.design, self.matching
        verdict = "satisfied" if m.satisfied else "violated"
        return (f"{d.name}: {d.n} joints, beta = {_fmt(self.beta)}, matching {verdict} "
                f"(sup ||E||_2 = {m.value:.4g} attained), {len(self.findings)} finding(s)")

    def to_dict(self):
        """dict: the JSON form printed by ``dracon design --json`` (plain values)."""
        d = self.design
        return jsonable({
            "case": d.name,
            "source": d.source,
            "robot": {
                "name": d.robot.name,
                "joints": d.n,
                "gravity": d.gravity,
                "assumptions": d.robot.source,
            },
            "joints": [
                {
                    "name": jd.name,
                    "beta": g.beta,
                    "K_x": g.K_x.tolist(),
                    "K_b": g.K_b,
                    "A_m": g.reference.A.tolist(),
                    "b_m": g.reference.b.tolist(),
                    "poles": [[p.real, p.imag] for p in g.reference.poles],
                    "Q": g.Q.tolist(),
                    "P": g.P.tolist(),
                    "lyapunov_residual": g.lyapunov_residual,
                    "rho": jd.rho,
                    "delta": jd.delta,
                    "alpha": jd.alpha,
                    "position": jd.position.tolist(),
                    "velocity": jd.velocity.tolist(),
                    **_w0_entry(jd, w0),
                }
                for jd, g, w0 in zip(d.joints, self.joints, initial_integral(self))
            ],
            "inertia_eigenvalues": {
                "min": self.eigen.min,
                "max": self.eigen.max,
                "argmin": self.eigen.argmin.tolist(),
                "argmax": self.eigen.argmax.tolist(),
                "method": self.eigen.method,
            },
            "matching": {
                "norm": "2",
                "norm_E_sup": self.matching.value,
                "argmax": self.matching.argmax.tolist(),
                "satisfied": bool(self.matching.satisfied),
                "bound_kind": "attained (lower bound on the sup); certified by dracon verify",
                "norm_name": _NORM_NAME,
                "attained": True,
                "certified": False,
                "certified_by": _CERTIFIED_BY,
            },
            "beta_optimal": {
                "scalar": self.beta_optimal.scalar,
                "scalar_norm_E_sup": self.beta_optimal.scalar_norm,
                "diagonal": self.beta_optimal.diagonal.tolist(),
                "diagonal_norm_E_sup": self.beta_optimal.diagonal_norm,
                "norm_name": _NORM_NAME,
                "bound_kind": "attained (lower bound on the sup)",
            },
            "findings": [
                {"code": f.code, "severity": f.severity, "message": f.message} for f in self.findings
            ],
        })

    def summary(self):
        """str: the readable summary printed by ``dracon design``."""
        d, e, m, bo = self.design, self.eigen, self.matching, self.beta_optimal
        lines = [
            f"design {d.name}: {d.description}".rstrip(": "),
            f"robot {d.robot.name}, {d.n} joints, gravity {'on' if d.gravity else 'off'}",
            f"  model assumptions: {d.robot.source}" if d.robot.source else None,
            "",
            "inertia matrix M(q) over the position box:",
            f"  lambda_min = {e.min:.6g} at q = {_fmt(e.argmin)}",
            f"  lambda_max = {e.max:.6g} at q = {_fmt(e.argmax)}",
            f"  condition number = {e.condition:.6g}",
            "",
            f"beta = {_fmt(self.beta)}",
            f"matching (2-7a): sup ||E||_2 = {m.value:.6g} at q = {_fmt(m.argmax)}"
            f"  -> {'satisfied (< 1)' if m.satisfied else 'VIOLATED (>= 1)'}",
            f"  (attained, not certified: a lower bound on the sup of the {_NORM_NAME}, found by "
            f"optimization; {_CERTIFIED_BY})",
            f"optimal beta: scalar {bo.scalar:.6g} (sup ||E||_2 = {bo.scalar_norm:.6g}), "
            f"diagonal {_fmt(bo.diagonal)} (sup ||E||_2 = {bo.diagonal_norm:.6g}), attained values",
            "",
        ]
        for jd, g, w0 in zip(d.joints, self.joints, initial_integral(self)):
            lines += [
                f"joint {jd.name}: beta = {g.beta:.6g}",
                f"  A_m = {_fmt(g.reference.A)}, b_m = {_fmt(g.reference.b)}, "
                f"poles {_fmt(g.reference.poles.real)}",
                f"  K_x = {_fmt(g.K_x)}, K_b = {g.K_b:.6g}",
                f"  Q = {_fmt(g.Q)}, P = {_fmt(g.P)} (residual {g.lyapunov_residual:.1e})",
                f"  rho = {jd.rho:g}, delta = {jd.delta:g}, alpha = {jd.alpha:g}",
            ]
            if _has_w0(jd):
                lines.append(f"  w(0) = {w0:.6g} N m (w0 = {jd.w0 if isinstance(jd.w0, str) else f'{jd.w0:g}'}"
                             f"{': the nominal holding torque g_i(q_d(0))' if isinstance(jd.w0, str) else ''}; "
                             f"{W0_DEVIATION})")
        lines.append("")
        if self.findings:
            lines.append(f"findings ({len(self.findings)}):")
            for f in self.findings:
                lines.append(f"  [{f.severity}] {f.code}: {f.message}")
        else:
            lines.append("findings: none")
        return "\n".join(x for x in lines if x is not None)


# What design's matching figures are: attained values of the plain 2-norm.
_NORM_NAME = "unweighted 2-norm ||E||_2 (largest singular value)"
_CERTIFIED_BY = ("dracon verify certifies matching, for any n, in the beta^1/2-weighted 2-norm "
                 "||B^1/2 E B^-1/2||_2 (and for n = 2 in this one)")


# Said wherever a w0 other than 0 is shown.
W0_DEVIATION = ("not 0: a documented deviation from docs/method.md s.4, which states w_i(0) = 0 "
                "(the paper gives only w_i')")


def _has_w0(jd):
    return isinstance(jd.w0, str) or jd.w0 != 0.0


def _w0_entry(jd, w0):
    """The JSON of a joint's w(0): only when the design gives one (the keys of other designs are unchanged)."""
    if not _has_w0(jd):
        return {}
    return {"w0": float(w0), "w0_given": jd.w0, "w0_note": W0_DEVIATION}


def _fmt(a):
    """One-line text of a scalar, vector or matrix, 6 significant digits."""
    a = np.asarray(a, float)
    if a.ndim == 0:
        return f"{float(a) + 0.0:.6g}"  # + 0.0 turns -0 into 0
    return "[" + ", ".join(_fmt(x) for x in a) + "]"


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def compute_design(design):
    """Run the design step on a validated design.

    Parameters
    ----------
    design : Design

    Returns
    -------
    DesignResult
    """
    dyn = derive(design.robot)
    q_lo, q_hi = design.q_box
    eig = _usable_eigen_range(dyn, q_lo, q_hi, design.source)
    bo = optimal_beta(dyn, q_lo, q_hi, eig)
    beta = bo.diagonal if isinstance(design.beta, str) else np.asarray(design.beta, float)
    match = sup_norm_E(dyn, beta, q_lo, q_hi)
    joints, problems = [], []
    for i, (b, jd) in enumerate(zip(beta, design.joints)):
        try:
            joints.append(joint_gains(b, jd.reference, jd.Q))
        except LyapunovError as exc:
            problems.append(f"joints[{i}]: (3-4) with this reference model and Q: {exc}")
    if problems:
        raise DesignError(problems, design.source)
    joints = tuple(joints)
    findings = _findings(design, eig, match, bo, beta, joints)
    return DesignResult(design, dyn, beta, joints, eig, match, bo, tuple(findings))


def _usable_eigen_range(dyn, q_lo, q_hi, source):
    """inertia_eigen_range, or DesignError when M is not numerically positive definite on the box."""
    try:
        eig = inertia_eigen_range(dyn, q_lo, q_hi)
        lo, hi = eig.min, eig.max
    except np.linalg.LinAlgError:  # non-finite entries
        eig, lo, hi = None, float("nan"), float("nan")
    if eig is not None and np.isfinite(lo) and np.isfinite(hi) and 0 < lo and hi <= MAX_INERTIA_CONDITION * lo:
        return eig
    raise DesignError([f"robot: M(q) over the position box has eigenvalues from {lo:.4g} to {hi:.4g} kg m^2: "
                       f"it must be positive with lambda_max / lambda_min <= {MAX_INERTIA_CONDITION:g} for float64 "
                       "to resolve M^-1 (real arms: 1e1 to 1e4); the links' masses, lengths, centres of mass, "
                       "point masses and armatures are each within their limits but together out of scale: "
                       "check their units"], source)


def _findings(design, eig, match, bo, beta, joints):
    out = []
    c = design.claims
    src = f" ({c.source})" if c.source else ""
    # Matching condition (2-3) / (2-7a).
    if not match.satisfied:
        equal = np.allclose(beta, beta[0])
        need = 1.0 / (2.0 * eig.min)
        msg = (
            f"sup ||E||_2 = {match.value:.4g} >= 1 at q = {_fmt(match.argmax)} for beta = "
            f"{_fmt(beta)}: (2-3)/(2-7a) fails"
        )
        if equal:
            msg += (
                f"; equal betas need beta > 1/(2 lambda_min) = {need:.4g}"
                f" (by lambda_min = {eig.min:.4g} of this model)"
            )
            if c.inertia_eigenvalues:
                msg += (
                    f", or > {1.0 / (2.0 * c.inertia_eigenvalues[0]):.4g} by the stated "
                    f"lambda_min = {c.inertia_eigenvalues[0]:g}"
                )
            msg += (
                f"; (2-3) as printed, beta >= ||M^-1 - beta||_2, reads {beta[0]:.4g} >= "
                f"{1.0 / eig.min - beta[0]:.4g}"
            )
        if c.matching:
            msg += f"; the source states the condition holds{src}"
        out.append(Finding("matching-violated", msg, "violation"))
    elif c.matching is False:
        out.append(Finding("matching-claim",
                           f"the source states matching fails, but sup ||E||_2 = {match.value:.4g} < 1"))
    if bo.scalar_norm > 0.9:
        out.append(Finding(
            "matching-margin",
            f"even the best equal beta ({bo.scalar:.4g}) leaves sup ||E||_2 = {bo.scalar_norm:.4g}, "
            f"the best diagonal beta {bo.diagonal_norm:.4g}: the factor 1/(1 - ||E||) in (3-10) is "
            f"at least {1.0 / (1.0 - min(bo.scalar_norm, bo.diagonal_norm)):.3g}",
            "note",
        ))
    # Stated numbers.
    if c.inertia_eigenvalues:
        lo, hi = c.inertia_eigenvalues
        r = max(abs(eig.min - lo) / lo, abs(eig.max - hi) / hi)
        if r > CLAIM_RTOL:
            out.append(Finding(
                "inertia-eigenvalues-differ",
                f"stated eigenvalue range of M [{lo:g}, {hi:g}]{src}; this model gives "
                f"[{eig.min:.4g}, {eig.max:.4g}] (relative difference {r:.1%}) under the model's "
                f"stated assumptions (robot.assumptions)",
            ))
    for i, (jd, g) in enumerate(zip(design.joints, joints)):
        if c.K_x is not None and _rel(g.K_x, c.K_x) > 1e-9:
            out.append(Finding("K_x-differs", f"joint {jd.name}: K_x = {_fmt(g.K_x)}, stated {list(c.K_x)}{src}"))
        if c.K_b is not None and _rel(g.K_b, c.K_b) > 1e-9:
            out.append(Finding("K_b-differs", f"joint {jd.name}: K_b = {g.K_b:.6g}, stated {c.K_b:g}{src}"))
        if c.P is not None:
            Ps = np.array(c.P)
            if _rel(g.P, Ps) > 1e-9:
                A = g.reference.A
                Q_implied = -(A.T @ Ps + Ps @ A)
                res = np.linalg.norm(A.T @ Ps + Ps @ A + g.Q) / np.linalg.norm(g.Q)
                out.append(Finding(
                    "P-differs",
                    f"joint {jd.name}: (3-4) with Q = {_fmt(g.Q)} gives P = {_fmt(g.P)}; the stated "
                    f"P = {_fmt(Ps)}{src} has relative residual {res:.3g} in (3-4) and solves it for "
                    f"Q = {_fmt(Q_implied)} instead",
                ))
        tr = jd.trajectory
        for attr, label in (("accel_time", "acceleration time"), ("acceleration", "acceleration")):
            stated = getattr(c, attr)
            if stated is not None and hasattr(tr, attr) and abs(getattr(tr, attr) - stated) > CLAIM_RTOL * stated:
                out.append(Finding(f"{attr}-differs",
                                   f"joint {jd.name}: trajectory {label} {getattr(tr, attr):.4g}, stated {stated:g}{src}"))
    return _merge_joint_findings(out)


def _merge_joint_findings(out):
    """Per-joint findings that say the same for several joints become one."""
    groups = {}
    for f in out:
        if f.message.startswith("joint "):
            name, rest = f.message[len("joint "):].split(": ", 1)
        else:
            name, rest = None, f.message
        groups.setdefault((f.code, rest, f.severity), []).append(name)
    merged = []
    for (code, rest, sev), names in groups.items():
        if names[0] is None:
            merged.append(Finding(code, rest, sev))
        else:
            label = "joint" if len(names) == 1 else "joints"
            merged.append(Finding(code, f"{label} {', '.join(names)}: {rest}", sev))
    return merged
