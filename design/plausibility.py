"""Values a design file may legally hold but almost surely did not mean.

Each function returns the warnings of one kind as ``"key.path: message"``
strings; :mod:`dracon.design.config` collects them while it validates and,
when the file is valid, issues each as a
:class:`~dracon.errors.DesignWarning`. The thresholds are wide on purpose:
a warning must point at a mistake (a fraction instead of a distance, grams
instead of kilograms, degrees instead of radians), never at an unusual arm.
No built-in case triggers any of them (``tests/test_docs.py``).
"""

from __future__ import annotations

import math

__all__ = ["planar_link_warnings", "dh_link_warnings", "neighbour_mass_warnings", "box_warnings",
           "MASS_RATIO", "MAX_GYRATION_RADIUS", "FULL_TURN"]

MASS_RATIO = 100.0
"""Adjacent links whose masses differ by more than this factor are flagged."""

MAX_GYRATION_RADIUS = 10.0
"""m: a DH link whose sqrt(lambda_max(inertia) / mass) exceeds this is flagged."""

FULL_TURN = 2.0 * math.pi
"""rad: a position bound beyond this (in magnitude) is flagged."""


def planar_link_warnings(path, length, mass, com, inertia, point_masses=()):
    """Warnings for one planar link (``path`` = ``"robot.links[i]"``).

    Parameters
    ----------
    path : str
    length, mass, com, inertia : float
        As validated (length > 0, mass > 0, inertia >= 0).
    point_masses : sequence of (float, float)
        (position, mass) of each concentrated mass.

    Returns
    -------
    list of str
    """
    out = []
    if not 0.0 <= com <= length:
        out.append(f"{path}.com: {com:g} m from the joint lies outside the link [0, {length:g}] m "
                   f"(com is a distance from the joint along the link, not a fraction of its length)")
    for k, (pos, _) in enumerate(point_masses):
        if not 0.0 <= pos <= length:
            out.append(f"{path}.point_masses[{k}].position: {pos:g} m from the joint lies outside "
                       f"the link [0, {length:g}] m")
    # A body within its length L of its centre has inertia <= m L^2 (a uniform
    # rod: m L^2 / 12); more means kg m^2 was not the unit meant.
    if inertia > mass * length**2:
        out.append(f"{path}.inertia: {inertia:g} kg m^2 exceeds mass * length^2 = "
                   f"{mass * length**2:g} kg m^2 (a uniform rod has mass * length^2 / 12 about "
                   f"its centre of mass); is the unit kg m^2?")
    return out


def dh_link_warnings(path, mass, inertia_max):
    """Warnings for one DH link: an inertia far too large for any arm's link.

    Parameters
    ----------
    path : str
    mass : float
        > 0, kg.
    inertia_max : float
        Largest principal moment about the centre of mass, kg m^2.

    Returns
    -------
    list of str
    """
    radius = math.sqrt(max(inertia_max, 0.0) / mass)
    if radius > MAX_GYRATION_RADIUS:
        return [f"{path}.inertia: its radius of gyration sqrt(I_max / mass) = {radius:.3g} m exceeds "
                f"{MAX_GYRATION_RADIUS:g} m; is the unit kg m^2 (not kg mm^2 or g cm^2)?"]
    return []


def neighbour_mass_warnings(path, masses):
    """Warnings for link masses orders of magnitude off their neighbours'.

    Parameters
    ----------
    path : str
        ``"robot.links"``.
    masses : sequence of float
        Each link's own mass, base to tip (> 0).

    Returns
    -------
    list of str
        One per link i whose mass differs from link i-1's by more than
        :data:`MASS_RATIO` either way.
    """
    out = []
    for i in range(1, len(masses)):
        a, b = masses[i - 1], masses[i]
        if max(a, b) > MASS_RATIO * min(a, b):
            out.append(f"{path}[{i}].mass: {b:g} kg is more than {MASS_RATIO:g} times "
                       f"{'smaller' if b < a else 'larger'} than link {i - 1}'s {a:g} kg; "
                       f"are both in kg?")
    return out


def box_warnings(path, box):
    """Warnings for a joint's position box (``path`` = ``"joints[i].position"``).

    Parameters
    ----------
    path : str
    box : (2,) array_like
        [low, high], rad.

    Returns
    -------
    list of str
    """
    lo, hi = float(box[0]), float(box[1])
    if max(abs(lo), abs(hi)) > FULL_TURN * (1 + 1e-9):
        return [f"{path}: [{lo:g}, {hi:g}] reaches beyond a full turn (|q| > 2 pi = 6.283 rad); "
                f"positions are in rad, not degrees"]
    return []
