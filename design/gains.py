"""Reference models and constant gains (3-1) to (3-4), docs/method.md s.3.

For joint i with nominal subsystem A = [[0, 1], [0, 0]], b_i = [0, beta_i]^T
and reference model

    x_mi' = A_mi x_mi + b_mi r_i,  A_mi = [[0, 1], [a_mi1, a_mi2]],
    b_mi = [0, beta_mi]^T,

the gains follow from A_mi = A + b_i K_xi (3-2) and b_mi = b_i K_bi (3-3),
and P_i solves A_mi^T P_i + P_i A_mi = -Q_i (3-4). python-control's
``lyap(A, Q)`` solves A X + X A^T + Q = 0, so P_i = ``lyap(A_mi.T, Q_i)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dracon.errors import DraconError

from .split import subsystem

__all__ = ["ReferenceModel", "JointGains", "joint_gains", "lyapunov_P", "LyapunovError"]


class LyapunovError(DraconError):
    """The Lyapunov equation (3-4) has no usable solution."""


@dataclass(frozen=True)
class ReferenceModel:
    """Second-order reference model of one joint (3-1).

    Parameters
    ----------
    a1, a2 : float
        a_mi1, a_mi2 in A_mi = [[0, 1], [a1, a2]].
    beta_m : float
        beta_mi in b_mi = [0, beta_m]^T.
    """

    a1: float
    a2: float
    beta_m: float

    @property
    def A(self):
        """(2, 2) array A_mi."""
        return np.array([[0.0, 1.0], [self.a1, self.a2]])

    @property
    def b(self):
        """(2,) array b_mi."""
        return np.array([0.0, self.beta_m])

    @property
    def hurwitz(self):
        """True when A_mi is Hurwitz, i.e. a1 < 0 and a2 < 0."""
        return self.a1 < 0 and self.a2 < 0

    @property
    def poles(self):
        """(2,) complex array: eigenvalues of A_mi."""
        return np.linalg.eigvals(self.A)

    def reference_input(self, q, dq, ddq):
        """r_i making x_mi follow (q, dq) exactly: (ddq - a2 dq - a1 q) / beta_m.

        Parameters
        ----------
        q, dq, ddq : array_like
            Desired position, velocity, acceleration (same shape).

        Returns
        -------
        array
        """
        q, dq, ddq = (np.asarray(x, float) for x in (q, dq, ddq))
        return (ddq - self.a2 * dq - self.a1 * q) / self.beta_m


def lyapunov_P(A_m, Q):
    """Solve A_m^T P + P A_m = -Q with python-control and check the result.

    Parameters
    ----------
    A_m : (k, k) array
        Must be Hurwitz.
    Q : (k, k) array
        Symmetric positive definite.

    Returns
    -------
    P : (k, k) array
        Symmetric positive definite solution.
    residual : float
        ||A_m^T P + P A_m + Q||_F / ||Q||_F.

    Raises
    ------
    LyapunovError
        If A_m is not Hurwitz, Q is not symmetric positive definite, or the
        solution fails the residual (1e-10), symmetry or Cholesky check.
    """
    A_m = np.asarray(A_m, float)
    Q = np.asarray(Q, float)
    eig = np.linalg.eigvals(A_m)
    if np.max(eig.real) >= 0:
        raise LyapunovError(f"A_m is not Hurwitz: eigenvalues {eig}")
    if not np.allclose(Q, Q.T, rtol=0, atol=1e-14 * np.abs(Q).max()):
        raise LyapunovError("Q is not symmetric")
    try:
        np.linalg.cholesky(Q)
    except np.linalg.LinAlgError:
        raise LyapunovError("Q is not positive definite") from None
    import control  # ~1 s to import; only the design step needs it

    P = control.lyap(A_m.T, Q)  # lyap(A, Q): A X + X A^T + Q = 0
    residual = float(np.linalg.norm(A_m.T @ P + P @ A_m + Q) / np.linalg.norm(Q))
    if residual > 1e-10:
        raise LyapunovError(f"Lyapunov residual {residual:.3e} exceeds 1e-10")
    asym = float(np.linalg.norm(P - P.T) / np.linalg.norm(P))
    if asym > 1e-12:
        raise LyapunovError(f"P is not symmetric (relative asymmetry {asym:.3e})")
    P = 0.5 * (P + P.T)
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise LyapunovError("P is not positive definite") from None
    return P, residual


@dataclass(frozen=True)
class JointGains:
    """Constant design of one joint.

    Attributes
    ----------
    beta : float
    A, b : (2, 2), (2,) arrays
        Nominal subsystem (2-5a), (2-5b).
    reference : ReferenceModel
    K_x : (2,) array
        From A_mi = A + b_i K_xi (3-2).
    K_b : float
        From b_mi = b_i K_bi (3-3).
    Q, P : (2, 2) arrays
        (3-4).
    lyapunov_residual : float
        ||A_m^T P + P A_m + Q||_F / ||Q||_F.
    """

    beta: float
    A: np.ndarray
    b: np.ndarray
    reference: ReferenceModel
    K_x: np.ndarray
    K_b: float
    Q: np.ndarray
    P: np.ndarray
    lyapunov_residual: float


def joint_gains(beta_i, reference, Q):
    """K_x, K_b and P for one joint, (3-2) to (3-4).

    Parameters
    ----------
    beta_i : float
        > 0.
    reference : ReferenceModel
        Hurwitz.
    Q : (2, 2) array_like
        Symmetric positive definite.

    Returns
    -------
    JointGains
    """
    A, b = subsystem(beta_i)
    # (3-2): A_m - A = b K_x. Only the second row of b is non-zero, so the
    # first rows of A_m and A must agree (they do for the companion form).
    diff = reference.A - A
    if np.any(diff[0] != 0):
        raise DraconError("A_m - A is not in the range of b: (3-2) has no solution")
    K_x = diff[1] / beta_i
    K_b = reference.beta_m / beta_i  # (3-3)
    P, res = lyapunov_P(reference.A, Q)
    return JointGains(float(beta_i), A, b, reference, K_x, float(K_b), np.asarray(Q, float), P, res)
