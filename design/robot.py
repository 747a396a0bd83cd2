"""Robot descriptions: serial chains of revolute joints.

One generic description, :class:`SerialChain`, serves every way of entering a
robot (planar links, standard or modified Denavit-Hartenberg parameters, and
later URDF). Each joint ``i`` contributes the homogeneous transform

    T_{i-1,i}(q_i) = origin_i @ Rot(axis_i, q_i + offset_i) @ post_i

and carries a rigid :class:`Body` whose centre of mass and inertia tensor are
expressed in frame ``i`` (the frame after ``post_i``). This is URDF's form
(``origin`` = joint origin, ``post`` = identity) and contains both DH
conventions:

- standard DH:  Rz(theta) Tz(d) Tx(a) Rx(alpha)  ->  origin = I,
  post = Tz(d) Tx(a) Rx(alpha);
- modified DH (Craig): Rx(alpha) Tx(a) Rz(theta) Tz(d) -> origin = Rx(alpha)
  Tx(a), post = Tz(d).

Everything here is a frozen description; what is computed from it lives in
:mod:`dracon.design.dynamics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "Body",
    "Drive",
    "Joint",
    "SerialChain",
    "PointMass",
    "PlanarLink",
    "DHLink",
    "planar_chain",
    "dh_chain",
    "rot_x",
    "rot_z",
    "trans",
]


def _freeze(a, shape):
    arr = np.array(a, dtype=float).reshape(shape)
    arr.setflags(write=False)
    return arr


def trans(x=0.0, y=0.0, z=0.0):
    """(4, 4) array: pure translation."""
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def _cos_sin(a):
    """cos and sin, exact (0, +-1) at multiples of pi/2.

    DH twists such as pi/2 would otherwise leave cos = 6.1e-17 in every
    expression built from them: physically nothing, but it bloats symbolic
    expressions (and sympy's far more than CasADi's).
    """
    k = a / (math.pi / 2)
    if abs(k - round(k)) < 1e-12:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[round(k) % 4]
    return math.cos(a), math.sin(a)


def rot_x(a):
    """(4, 4) array: rotation by ``a`` rad about x."""
    c, s = _cos_sin(a)
    t = np.eye(4)
    t[1:3, 1:3] = [[c, -s], [s, c]]
    return t


def rot_z(a):
    """(4, 4) array: rotation by ``a`` rad about z."""
    c, s = _cos_sin(a)
    t = np.eye(4)
    t[0:2, 0:2] = [[c, -s], [s, c]]
    return t


@dataclass(frozen=True)
class Body:
    """A rigid body's inertial data, in the frame of the joint that moves it.

    Parameters
    ----------
    mass : float
        Mass in kg (> 0).
    com : (3,) array
        Centre of mass in the body frame, m.
    inertia : (3, 3) array
        Inertia tensor about the centre of mass, body-frame axes, kg m^2
        (symmetric, positive semi-definite; a point mass has zero).
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "com", _freeze(self.com, (3,)))
        object.__setattr__(self, "inertia", _freeze(self.inertia, (3, 3)))

    @staticmethod
    def combine(parts):
        """Exact composite of rigid parts fixed to one frame.

        Parameters
        ----------
        parts : sequence of Body
            Parts in the same frame.

        Returns
        -------
        Body
            Total mass, common centre of mass, and inertia about it (parallel
            axis theorem).
        """
        m = sum(p.mass for p in parts)
        c = sum(p.mass * p.com for p in parts) / m
        inertia = np.zeros((3, 3))
        for p in parts:
            r = p.com - c
            inertia += p.inertia + p.mass * (r @ r * np.eye(3) - np.outer(r, r))
        return Body(m, c, inertia)


def _nonneg(name, v):
    v = float(v)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
    return v


@dataclass(frozen=True)
class Drive:
    """A joint's motor and friction, all referred to the joint side.

    The rotor of a motor with inertia J_m behind a gear of ratio G (motor
    turns per joint turn) adds the armature J_m G^2 to the joint's diagonal
    entry of M (its kinetic energy J_m (G q')^2 / 2; the rotor's gyroscopic
    coupling to the other joints is neglected, as in Pinocchio's
    ``armature`` and Corke's toolbox). Friction is

        f_i(q'_i) = viscous_i q'_i + coulomb_i sign(q'_i)

    and enters the plant as M q'' + c + g + f = tau. Coulomb friction is
    modelled by CasADi's ``sign`` (sliding friction, no stiction, f = 0 at
    q' = 0 exactly): that is the physical law itself, and both certified
    engines enclose ``sign`` over an interval containing 0 by [-1, 1], which
    contains every value of the set-valued (Filippov) friction law, so
    bounds on D stay sound. A smooth approximation (tanh(q'/eps)) would
    understate |f| near q' = 0 and make the bound a bound on another plant.

    Parameters
    ----------
    armature : float
        J_m G^2, kg m^2 (>= 0).
    viscous : float
        N m s / rad (>= 0).
    coulomb : float
        N m (>= 0).
    rotor_inertia, gear_ratio : float or None
        J_m (kg m^2) and G, when the armature was given through them
        (provenance only; :meth:`from_motor`).
    """

    armature: float = 0.0
    viscous: float = 0.0
    coulomb: float = 0.0
    rotor_inertia: float | None = None
    gear_ratio: float | None = None

    def __post_init__(self):
        for k in ("armature", "viscous", "coulomb"):
            object.__setattr__(self, k, _nonneg(k, getattr(self, k)))

    @staticmethod
    def from_motor(rotor_inertia, gear_ratio, viscous=0.0, coulomb=0.0):
        """Drive of a rotor J_m behind a gear G: armature J_m G^2.

        The sign of ``gear_ratio`` (a direction convention in Corke's
        toolbox) does not change the armature.
        """
        jm, g = _nonneg("rotor_inertia", rotor_inertia), float(gear_ratio)
        if not math.isfinite(g) or g == 0:
            raise ValueError(f"gear_ratio: must be finite and nonzero, got {gear_ratio!r}")
        return Drive(jm * g * g, viscous, coulomb, jm, g)

    @property
    def has_friction(self):
        """True when viscous or Coulomb friction is nonzero."""
        return self.viscous != 0 or self.coulomb != 0


@dataclass(frozen=True)
class Joint:
    """A revolute joint and the body it moves.

    Parameters
    ----------
    name : str
        Joint name (an identifier; checked where names reach C or paths).
    origin : (4, 4) array
        Fixed transform from the previous frame to the joint frame.
    axis : (3,) array
        Unit rotation axis in the joint frame.
    post : (4, 4) array
        Fixed transform after the rotation, to the body frame.
    offset : float
        Constant added to q_i before the rotation (DH theta offset), rad.
    body : Body
        The body moved by this joint, in the body frame.
    drive : Drive
        Motor armature and friction (default: none).
    position_limit : (float, float) or None
        [lower, upper] of q_i, rad (URDF ``<limit>``; None: unlimited, e.g. a
        continuous joint). The default position box of a design.
    velocity_limit : float or None
        |q'_i| limit, rad/s: the default velocity box is [-v, v].
    effort_limit : float or None
        |tau_i| limit, N m (kept for torque checks).
    """

    name: str
    origin: np.ndarray
    axis: np.ndarray
    post: np.ndarray
    offset: float
    body: Body
    drive: Drive = field(default_factory=Drive)
    position_limit: tuple | None = None
    velocity_limit: float | None = None
    effort_limit: float | None = None

    def __post_init__(self):
        if self.position_limit is not None:
            lo, hi = (float(x) for x in self.position_limit)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"joint {self.name!r}: position_limit must be finite, lower < upper, "
                                 f"got {self.position_limit!r}")
            object.__setattr__(self, "position_limit", (lo, hi))
        for k in ("velocity_limit", "effort_limit"):
            v = getattr(self, k)
            if v is not None:
                v = float(v)
                if not (math.isfinite(v) and v > 0):
                    raise ValueError(f"joint {self.name!r}: {k} must be finite and > 0, got {v!r}")
                object.__setattr__(self, k, v)
        object.__setattr__(self, "origin", _freeze(self.origin, (4, 4)))
        ax = np.array(self.axis, dtype=float).reshape(3)
        ax = ax / np.linalg.norm(ax)
        object.__setattr__(self, "axis", _freeze(ax, (3,)))
        object.__setattr__(self, "post", _freeze(self.post, (4, 4)))
        object.__setattr__(self, "offset", float(self.offset))


@dataclass(frozen=True)
class SerialChain:
    """A serial chain of revolute joints with its gravity vector.

    Parameters
    ----------
    name : str
        Model name.
    joints : tuple of Joint
        Base to tip.
    gravity : (3,) array
        Gravitational acceleration in the base frame, m/s^2
        (e.g. ``[0, -9.81, 0]`` for a vertical x-y plane).
    source : str
        Where the parameters come from (citation or assumption).
    urdf : str or None
        The URDF file the chain was read from (None otherwise).
    """

    name: str
    joints: tuple
    gravity: np.ndarray
    source: str = ""
    urdf: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "gravity", _freeze(self.gravity, (3,)))

    @property
    def n(self):
        """Number of joints."""
        return len(self.joints)

    @property
    def joint_names(self):
        """Tuple of joint names, base to tip."""
        return tuple(j.name for j in self.joints)

    def without_gravity(self):
        """The same chain with zero gravity."""
        return replace(self, gravity=np.zeros(3))

    @property
    def armature(self):
        """(n,) array: each joint's armature J_m G^2, kg m^2."""
        return np.array([j.drive.armature for j in self.joints])

    @property
    def has_friction(self):
        """True when any joint has viscous or Coulomb friction."""
        return any(j.drive.has_friction for j in self.joints)

    @property
    def has_drives(self):
        """True when any joint has armature or friction."""
        return any(j.drive != Drive() for j in self.joints)

    def with_drives(self, drives, name=None, source=None):
        """The same chain with these drives (motors and friction).

        Parameters
        ----------
        drives : sequence of Drive
            One per joint, base to tip.
        name, source : str, optional
            Replace the chain's name and source text.

        Returns
        -------
        SerialChain
        """
        drives = tuple(drives)
        if len(drives) != self.n:
            raise ValueError(f"drives: need {self.n}, got {len(drives)}")
        joints = tuple(replace(j, drive=d) for j, d in zip(self.joints, drives))
        return replace(self, joints=joints, name=name or self.name,
                       source=self.source if source is None else source)


@dataclass(frozen=True)
class PointMass:
    """A concentrated mass on a planar link.

    Parameters
    ----------
    position : float
        Distance along the link from its joint, m.
    mass : float
        kg.
    """

    position: float
    mass: float


@dataclass(frozen=True)
class PlanarLink:
    """One link of a planar chain moving in the base x-y plane.

    Parameters
    ----------
    name : str
        Joint name.
    length : float
        Joint-to-joint length along the link, m.
    mass : float
        Mass of the link itself, kg.
    com : float
        Distance of the link's own centre of mass from its joint, m.
    inertia : float
        The link's own moment of inertia about its centre of mass, about the
        axis normal to the plane, kg m^2.
    point_masses : tuple of PointMass
        Concentrated masses along the link.
    """

    name: str
    length: float
    mass: float
    com: float
    inertia: float
    point_masses: tuple = field(default_factory=tuple)


def planar_chain(name, links, gravity=(0.0, -9.81, 0.0), source=""):
    """Build a :class:`SerialChain` from planar links.

    Joint angles are relative (q_i is link i's angle from link i-1), every
    axis is the base z axis, and q = 0 lays the arm along the base x axis.

    Parameters
    ----------
    name : str
    links : sequence of PlanarLink
    gravity : (3,) array_like
    source : str

    Returns
    -------
    SerialChain
    """
    joints = []
    for link in links:
        # Body frame i sits at the link's far end (standard DH, a = length).
        lz = float(link.inertia)
        parts = [
            Body(link.mass, (link.com - link.length, 0.0, 0.0), np.diag([0.0, lz, lz]))
        ]
        parts += [
            Body(pm.mass, (pm.position - link.length, 0.0, 0.0), np.zeros((3, 3)))
            for pm in link.point_masses
        ]
        joints.append(
            Joint(
                name=link.name,
                origin=np.eye(4),
                axis=(0.0, 0.0, 1.0),
                post=trans(link.length, 0.0, 0.0),
                offset=0.0,
                body=Body.combine(parts),
            )
        )
    return SerialChain(name, tuple(joints), gravity, source)


@dataclass(frozen=True)
class DHLink:
    """One link given by Denavit-Hartenberg parameters.

    Parameters
    ----------
    name : str
    a, alpha, d, offset : float
        DH parameters (m, rad, m, rad); in the modified convention ``a`` and
        ``alpha`` are Craig's a_{i-1} and alpha_{i-1}.
    mass : float
    com : (3,) array_like
        Centre of mass in the link frame, m.
    inertia : (3, 3) array_like
        Inertia tensor about the centre of mass, link-frame axes, kg m^2.
    """

    name: str
    a: float
    alpha: float
    d: float
    offset: float
    mass: float
    com: tuple
    inertia: tuple


def dh_chain(name, links, convention="standard", gravity=(0.0, 0.0, -9.81), source=""):
    """Build a :class:`SerialChain` from DH parameters.

    Parameters
    ----------
    name : str
    links : sequence of DHLink
    convention : {"standard", "modified"}
    gravity : (3,) array_like
    source : str

    Returns
    -------
    SerialChain
    """
    if convention not in ("standard", "modified"):
        raise ValueError(f"convention: must be 'standard' or 'modified', got {convention!r}")
    joints = []
    for link in links:
        if convention == "standard":
            origin = np.eye(4)
            post = trans(0, 0, link.d) @ trans(link.a, 0, 0) @ rot_x(link.alpha)
        else:
            origin = rot_x(link.alpha) @ trans(link.a, 0, 0)
            post = trans(0, 0, link.d)
        body = Body(link.mass, link.com, link.inertia)
        joints.append(Joint(link.name, origin, (0, 0, 1), post, link.offset, body))
    return SerialChain(name, tuple(joints), gravity, source)
