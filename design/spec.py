"""The validated design: what :func:`dracon.design.config.parse_design` returns.

:class:`Design` (the robot, beta, one :class:`JointDesign` per joint, the
source's :class:`Claims`, the ``[simulate]`` and ``[drive]`` tables) is built
only by the parser in :mod:`dracon.design.config`, which checks every field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .drive_model import DriveModel
from .gains import ReferenceModel

__all__ = ["Design", "JointDesign", "Claims"]


@dataclass(frozen=True)
class JointDesign:
    """Design choices for one joint.

    Attributes
    ----------
    name : str
    reference : ReferenceModel
    Q : (2, 2) array
    rho, delta, alpha : float
    position, velocity : (2,) arrays
        [low, high] of the workspace box for q_i and dq_i.
    trajectory : Trapezoid or Quintic
    w0 : float or str
        Initial integral signal w_i(0), N m, or ``"holding"`` (the nominal
        model's holding torque g_i(q(0)) at the trajectory's start, resolved
        by :func:`dracon.design.law.initial_integral`). Default 0, as
        docs/method.md s.4 states it; any other value is a documented
        deviation from that statement (the paper gives only w_i').
    """

    name: str
    reference: ReferenceModel
    Q: np.ndarray
    rho: float
    delta: float
    alpha: float
    position: np.ndarray
    velocity: np.ndarray
    trajectory: object
    w0: object = 0.0


@dataclass(frozen=True)
class Claims:
    """Numbers a source states about the design, to be checked, not trusted.

    Each attribute is None when not stated.
    """

    source: str = ""
    inertia_eigenvalues: tuple | None = None
    K_x: tuple | None = None
    K_b: float | None = None
    P: tuple | None = None
    matching: bool | None = None
    accel_time: float | None = None
    acceleration: float | None = None
    positions_converge: bool | None = None
    integral_faster: bool | None = None


@dataclass(frozen=True, repr=False)
class Design:
    """A validated design.

    Attributes
    ----------
    name : str
    description : str
    robot : SerialChain
        With gravity already removed when ``gravity`` is false.
    gravity : bool
    beta : (n,) array or str
        Per-joint beta, or ``"optimal"`` (resolved by the design step).
    joints : tuple of JointDesign
    claims : Claims
    source : str
        File path or built-in case name.
    simulate : dict
        The ``[simulate]`` table (keys of ``SIMULATE_KEYS``), checked for
        meaning by ``dracon.simulate.SimOptions``.
    drive : DriveModel
        The ``[drive]`` table: encoder, velocity estimate, delay, torque
        limits of the sampled-data run (default: the ideal drive).
    """

    name: str
    description: str
    robot: object
    gravity: bool
    beta: object
    joints: tuple
    claims: Claims = field(default_factory=Claims)
    source: str = ""
    simulate: dict = field(default_factory=dict)
    drive: DriveModel = field(default_factory=DriveModel)

    @property
    def n(self):
        return len(self.joints)

    def __repr__(self):
        beta = self.beta if isinstance(self.beta, str) else "[" + ", ".join(f"{b:g}" for b in self.beta) + "]"
        return f"<Design {self.name}: robot {self.robot.name}, {self.n} joints, beta = {beta}>"

    @property
    def q_box(self):
        """(lo, hi): (n,) arrays of the joint-position box."""
        b = np.array([j.position for j in self.joints])
        return b[:, 0], b[:, 1]

    @property
    def dq_box(self):
        """(lo, hi): (n,) arrays of the joint-velocity box."""
        b = np.array([j.velocity for j in self.joints])
        return b[:, 0], b[:, 1]
