"""Canonical robot models shared by tests, examples, benchmarks and reports.

Each function returns a fresh :class:`~dracon.design.robot.SerialChain`;
``MODELS`` maps the built-in names a design file may use to them.
"""

from __future__ import annotations

import math

from .robot import DHLink, Drive, PlanarLink, PointMass, dh_chain, planar_chain

__all__ = [
    "pendulum",
    "yuan_book_arm",
    "planar_n_link",
    "puma560",
    "puma560_nomotor",
    "PUMA560_MOTORS",
    "spatial_7dof",
    "franka_panda",
    "ur5",
    "packaged_urdf",
    "MODELS",
    "MODEL_URDF",
    "YUAN_BOOK_ASSUMPTIONS",
]

G0 = 9.81

YUAN_BOOK_ASSUMPTIONS = (
    "Yuan & Book (ACC 1988) Section IV gives link lengths (3 m each), link "
    "masses (12 kg lower, 13 kg upper) and concentrated masses (20 kg at the "
    "elbow, 30 kg at the tip). Not given, and assumed here: each link is a "
    "uniform slender rod (centre of mass at mid-length, inertia m l^2 / 12 "
    "about it); joint 2 is a relative angle driven directly (the parallel "
    "actuating link is not modelled); q = 0 is horizontal; gravity 9.81 m/s^2 "
    "along -y in the vertical x-y plane."
)


def pendulum(length=1.0, mass=1.0, gravity=G0):
    """A point-mass pendulum on a massless rod, hanging along -y at q = -pi/2.

    Its closed form is ``M = m l^2``, ``g(q) = m g l cos(q)``, i.e.
    ``q'' = -(g / l) cos(q)`` unforced (``-g sin`` when measured from the
    downward vertical).
    """
    link = PlanarLink("pivot", length, 0.0, 0.0, 0.0, (PointMass(length, mass),))
    return _planar("pendulum", [link], gravity, "closed-form reference model")


def _planar(name, links, gravity, source):
    return planar_chain(name, links, (0.0, -gravity, 0.0), source)


def yuan_book_arm():
    """The two-link arm of Yuan & Book (1988), Section IV.

    See ``YUAN_BOOK_ASSUMPTIONS`` for what the paper does not give.
    """
    lengths, masses = (3.0, 3.0), (12.0, 13.0)
    tips = (20.0, 30.0)
    names = ("shoulder", "elbow")
    links = [
        PlanarLink(
            names[i],
            lengths[i],
            masses[i],
            lengths[i] / 2,
            masses[i] * lengths[i] ** 2 / 12,
            (PointMass(lengths[i], tips[i]),),
        )
        for i in range(2)
    ]
    return _planar("yuan-book-1988-arm", links, G0, YUAN_BOOK_ASSUMPTIONS)


def planar_n_link(n, length=1.0, mass=1.0):
    """An n-link planar chain of identical uniform rods in a vertical plane."""
    links = [
        PlanarLink(f"j{i + 1}", length, mass, length / 2, mass * length**2 / 12)
        for i in range(n)
    ]
    return _planar(f"planar-{n}-link", links, G0, "uniform slender rods")


# Rotor inertia J_m (kg m^2, motor side) and gear ratio G per joint, from
# Armstrong, Khatib & Burdick (1986) as entered in P. Corke's Robotics Toolbox
# for MATLAB, models/mdl_puma560akb.m (L(i).Jm, L(i).G; the same file's link
# parameters are those of puma560_nomotor). The sign of G is Corke's
# direction convention; the armature J_m G^2 does not depend on it. The same
# file gives no friction ("viscous friction (motor referenced) unknown",
# "Coulomb friction ... unknown"), so none is added.
PUMA560_MOTORS = (
    (291e-6, -62.6111),
    (409e-6, 107.815),
    (299e-6, -53.7063),
    (35e-6, 76.0364),
    (35e-6, 71.923),
    (35e-6, 76.686),
)

_AKB = "Armstrong, Khatib & Burdick (1986), via Corke's mdl_puma560akb"


def puma560():
    """Unimation PUMA 560 with its motors: :func:`puma560_nomotor` plus each
    joint's rotor inertia J_m behind its gear ratio G (armature J_m G^2),
    ``PUMA560_MOTORS``, from Armstrong, Khatib & Burdick (1986) as in Corke's
    ``mdl_puma560akb``. Armatures (kg m^2): 1.141, 4.754, 0.862, 0.202,
    0.181, 0.206; they dominate the wrist's diagonal of M (link inertias
    there are ~1e-3).
    """
    drives = [Drive.from_motor(jm, g) for jm, g in PUMA560_MOTORS]
    base = puma560_nomotor()
    return base.with_drives(drives, name="puma560",
                            source=f"{_AKB} (links, rotor inertias Jm and gear ratios G; no friction given)")


def puma560_nomotor():
    """Unimation PUMA 560, modified DH, inertial parameters of Armstrong,
    Khatib & Burdick (1986), "The Explicit Dynamic Model and Inertial
    Parameters of the PUMA 560 Arm", Proc. IEEE ICRA, as tabulated in
    P. Corke's Robotics Toolbox (``mdl_puma560akb``). Motor armature inertia
    and gearing are not included (:func:`puma560` has them). Link 1 has no
    mass entry (its centre of mass lies on its axis), only its inertia about
    that axis.
    """
    half = math.pi / 2
    alpha = (0.0, -half, 0.0, half, -half, half)
    a = (0.0, 0.0, 0.4318, -0.0203, 0.0, 0.0)
    d = (0.0, 0.2435, -0.0934, 0.4331, 0.0, 0.0)
    m = (0.0, 17.4, 4.8, 0.82, 0.34, 0.09)
    r = (
        (0.0, 0.0, 0.0),
        (0.068, 0.006, -0.016),
        (0.0, -0.070, 0.014),
        (0.0, 0.0, -0.019),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.032),
    )
    inertia = (
        (0.0, 0.0, 0.35),
        (0.13, 0.524, 0.539),
        (0.066, 0.0125, 0.066),
        (1.8e-3, 1.8e-3, 1.3e-3),
        (0.3e-3, 0.3e-3, 0.4e-3),
        (0.15e-3, 0.15e-3, 0.04e-3),
    )
    links = [
        DHLink(
            f"j{i + 1}",
            a[i],
            alpha[i],
            d[i],
            0.0,
            m[i],
            r[i],
            tuple(tuple(inertia[i][k] if k == c else 0.0 for c in range(3)) for k in range(3)),
        )
        for i in range(6)
    ]
    return dh_chain("puma560-nomotor", links, "modified", (0.0, 0.0, -G0),
                    f"{_AKB}; motors not included")


def spatial_7dof():
    """A synthetic 7-joint spatial arm (standard DH, alternating +-pi/2 twists).

    Not a real robot: its parameters are round numbers chosen to give a
    non-degenerate 7-DOF chain with full inertia tensors, for benchmarks and
    property tests.
    """
    links = []
    for i in range(7):
        alpha = math.pi / 2 if i % 2 == 0 else -math.pi / 2
        m = 4.0 - 0.4 * i
        inertia = (
            (0.02 * m, 0.001, 0.0005),
            (0.001, 0.018 * m, 0.0008),
            (0.0005, 0.0008, 0.012 * m),
        )
        links.append(
            DHLink(
                f"j{i + 1}",
                0.05 * (i % 3),
                alpha,
                0.3 if i % 2 == 0 else 0.0,
                0.0,
                m,
                (0.01 * i, 0.02, -0.03),
                inertia,
            )
        )
    return dh_chain("spatial-7dof", links, "standard", (0.0, 0.0, -G0), "synthetic")


def packaged_urdf(relpath):
    """Path of a URDF shipped by the PyPI package ``example-robot-data``.

    The package installs its robots under
    ``cmeel.prefix/share/example-robot-data/robots``; nothing is downloaded.

    Parameters
    ----------
    relpath : str
        Path below ``robots/``, e.g. ``"panda_description/urdf/panda.urdf"``.

    Returns
    -------
    pathlib.Path
    """
    from importlib import metadata
    from pathlib import Path

    from dracon.errors import DesignError

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise DesignError(["robot: the URDF comes from the package example-robot-data, which is not "
                           "installed (pip install example-robot-data)"]) from None
    return Path(dist.locate_file(f"cmeel.prefix/share/example-robot-data/robots/{relpath}"))


def franka_panda():
    """Franka Emika Panda, 7 joints, from ``panda.urdf`` of example-robot-data
    (upstream ``franka_ros`` ``franka_description``, Apache-2.0), base
    ``panda_link0``, tip ``panda_link8`` (the hand is folded in; the two
    prismatic fingers are left out). Its inertial parameters are those
    identified by Gaz, Cognetti, Oliva, Robuffo Giordano & De Luca, "Dynamic
    Identification of the Franka Emika Panda Robot With Retrieval of Feasible
    Parameters Using Penalty-Based Optimization", IEEE RA-L 4(4), 2019, as
    adopted by franka_description; joint damping 0.003 N m s/rad from the
    file. No rotor inertias are published: armature 0.
    """
    from .urdf import load_urdf

    path = packaged_urdf("panda_description/urdf/panda.urdf")
    return load_urdf(path, "panda_link0", "panda_link8", name="franka-panda",
                     source="example-robot-data panda.urdf (franka_description; inertias of Gaz et al., "
                            "RA-L 2019); no armature published")


def ur5():
    """Universal Robots UR5, 6 joints, from ``ur5_robot.urdf`` of
    example-robot-data (upstream ROS-Industrial ``universal_robot``
    ``ur_description``, BSD), base ``base_link``, tip ``wrist_3_link``.
    Link masses and centre-of-mass offsets are Universal Robots' published
    values ("Parameters for calculations of kinematics and dynamics"); the
    inertia tensors are ur_description's uniform-cylinder approximations.
    No friction (damping 0 in the file), no armature published.
    """
    from .urdf import load_urdf

    path = packaged_urdf("ur_description/urdf/ur5_robot.urdf")
    return load_urdf(path, "base_link", "wrist_3_link", name="ur5",
                     source="example-robot-data ur5_robot.urdf (ROS-Industrial ur_description: UR's published "
                            "masses, cylinder-approximated inertias); no armature published")


MODELS = {
    "pendulum": pendulum,
    "yuan-book-1988-arm": yuan_book_arm,
    "planar-3-link": lambda: planar_n_link(3),
    "puma560": puma560,
    "puma560-nomotor": puma560_nomotor,
    "spatial-7dof": spatial_7dof,
    "franka-panda": franka_panda,
    "ur5": ur5,
}

# The file each built-in model is read from (None: entered in this module).
MODEL_URDF = {
    "franka-panda": "example-robot-data:panda_description/urdf/panda.urdf",
    "ur5": "example-robot-data:ur_description/urdf/ur5_robot.urdf",
}
