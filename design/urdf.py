"""Serial chains of revolute joints from URDF files.

Parsing is done by ``urdf_parser_py`` (PyPI ``urdf-parser-py``), the URDF
reader of the ROS project (``ros/urdf_parser_py``), whose element classes
follow the URDF specification one to one. It was chosen over ``yourdfpy``
(more frequent PyPI releases, but it imports ``trimesh`` and requires
``trimesh[easy]``, a dozen geometry packages for meshes dracon never reads)
and ``urchin`` (same, plus rendering dependencies): it needs only ``lxml``
and ``pyyaml`` and reads exactly the elements used here.

The XML itself is never parsed by ``urdf_parser_py``: the file's bytes go
through ``defusedxml.ElementTree.fromstring(..., forbid_dtd=True)`` and the
resulting element tree is handed to ``URDF.from_xml``. A URDF needs no DTD;
any ``<!DOCTYPE>`` (the only place an entity can be declared) is refused at
once, so an entity-expansion bomb is never expanded and an external entity
never fetched.

What is read, for the chain from ``base`` to ``tip``:

- each revolute or continuous joint on the path becomes a
  :class:`~dracon.design.robot.Joint` (origin, axis); fixed joints on the
  path are folded into the next joint's origin; prismatic, planar and
  floating joints on the path are errors;
- the body a joint moves is its child link plus every link rigidly attached
  to it through fixed joints (on the path or off it, e.g. a hand on the
  flange), combined exactly (parallel axis theorem). Links behind movable
  joints that are not on the path (gripper fingers) are left out, and named
  in the chain's source text;
- ``<limit lower upper>`` of a revolute joint -> ``position_limit`` (the
  default position box of a design); continuous joints have none (the
  design file must give the box); ``velocity`` -> ``velocity_limit`` (default
  velocity box [-v, v]); ``effort`` -> ``effort_limit``;
- ``<dynamics damping friction>`` -> viscous and Coulomb friction of the
  joint's :class:`~dracon.design.robot.Drive`. URDF carries no rotor
  inertia: the armature comes from the design file.

Inertial checks: the child link of a movable joint must have ``<inertial>``;
links attached by fixed joints may omit it (massless frames such as
``tool0``). A link with mass > 0 needs a positive definite inertia whose
principal moments satisfy the triangle inequality; mass 0 needs inertia 0.
Every error names the link or joint, and all are reported at once.

Roll-pitch-yaw angles within 1e-9 rad of a multiple of pi/2 are taken as
that multiple (files write pi/2 to 12 digits, e.g. 1.57079632679): that
keeps exact zeros out of the symbolic expressions, and moves the model by
less than the file's own precision.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from dracon.errors import DesignError

from .robot import Body, Drive, Joint, SerialChain

__all__ = ["MAX_URDF_BYTES", "load_urdf", "parse_urdf", "rpy_matrix"]

MAX_URDF_BYTES = 8 << 20
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
_MOVABLE = ("revolute", "continuous")
_SNAP = 1e-9


def _snap(a):
    k = a / (math.pi / 2)
    if abs(k - round(k)) * (math.pi / 2) < _SNAP:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[round(k) % 4]
    return math.cos(a), math.sin(a)


def rpy_matrix(rpy):
    """(3, 3) array: URDF's fixed-axis roll-pitch-yaw, Rz(yaw) Ry(pitch) Rx(roll)."""
    (cr, sr), (cp, sp), (cy, sy) = (_snap(float(a)) for a in rpy)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _pose(origin):
    """(4, 4) array of a URDF ``<origin>`` (identity when absent)."""
    t = np.eye(4)
    if origin is None:
        return t
    if origin.rpy is not None:
        t[:3, :3] = rpy_matrix(origin.rpy)
    if origin.xyz is not None:
        t[:3, 3] = [float(x) for x in origin.xyz]
    return t


def _read(path):
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise DesignError([f"urdf: cannot read {str(p)!r}: {exc.strerror or exc}"]) from None
    if not p.is_file():
        raise DesignError([f"urdf: {str(p)!r} is not a regular file"])
    if size > MAX_URDF_BYTES:
        raise DesignError([f"urdf: {str(p)!r} has {size} bytes, more than the limit of {MAX_URDF_BYTES}"])
    return p.read_bytes()


def _safe_tree(data, where):
    """Element tree of ``data``, refusing any DTD (entities) before expansion."""
    import defusedxml
    from defusedxml import ElementTree as dET

    try:
        return dET.fromstring(data, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except defusedxml.DefusedXmlException as exc:
        raise DesignError([f"urdf: {where}: refused unsafe XML ({type(exc).__name__}: a URDF needs no "
                           "<!DOCTYPE>; entity declarations and external references are not read)"]) from None
    except dET.ParseError as exc:
        raise DesignError([f"urdf: {where}: malformed XML: {exc}"]) from None


def _robot_model(root, where):
    """urdf_parser_py's Robot from a parsed element (its warnings collected, not printed)."""
    import urdf_parser_py.xml_reflection.core as core
    from urdf_parser_py.urdf import URDF

    if root.tag != "robot":
        raise DesignError([f"urdf: {where}: root element must be <robot>, got <{root.tag}>"])
    notes = []
    # urdf_parser_py reports unknown tags/attributes (e.g. Gazebo extensions)
    # through this module-level hook, by default to stderr.
    saved = core.on_error
    core.on_error = notes.append
    try:
        from xml.etree import ElementTree as ET

        return URDF.from_xml(root, core.Path(URDF.XML_REFL.tag, tree=ET.ElementTree(root)))
    except Exception as exc:  # the parser raises bare Exception/ValueError/KeyError on bad content
        raise DesignError([f"urdf: {where}: invalid URDF: {type(exc).__name__}: {exc}"]) from None
    finally:
        core.on_error = saved


def _path(model, base, tip, where):
    """Joints from ``base`` to ``tip`` (base first), or DesignError."""
    links = {lk.name for lk in model.links}
    problems = [f"urdf: {where}: {role} link {nm!r} not in the file"
                for role, nm in (("base", base), ("tip", tip)) if nm not in links]
    if problems:
        raise DesignError(problems)
    for j in model.joints:
        for role, nm in (("parent", j.parent), ("child", j.child)):
            if nm not in links:
                problems.append(f"urdf: {where}: joint {j.name!r}: {role} link {nm!r} not in the file")
    children = [j.child for j in model.joints]
    for nm in sorted({c for c in children if children.count(c) > 1}):
        problems.append(f"urdf: {where}: link {nm!r} is the child of more than one joint (not a tree)")
    if problems:
        raise DesignError(problems)
    parent_joint = {j.child: j for j in model.joints}
    path, link, seen = [], tip, {tip}
    while link != base:
        j = parent_joint.get(link)
        if j is None or j.parent in seen:
            raise DesignError([f"urdf: {where}: tip link {tip!r} is not reachable from base link {base!r}"])
        path.append(j)
        link = j.parent
        seen.add(link)
    return path[::-1]


def _inertial_body(link, required, problems):
    """Body of one link's ``<inertial>`` in the link frame, or None (massless)."""
    ine = link.inertial
    if ine is None:
        if required:
            problems.append(f"link {link.name!r}: missing <inertial> (it is moved by a joint of the chain)")
        return None
    m = float(ine.mass or 0.0)
    I = np.array(ine.inertia.to_matrix(), float) if ine.inertia is not None else np.zeros((3, 3))
    if not (math.isfinite(m) and np.all(np.isfinite(I))):
        problems.append(f"link {link.name!r}: inertial values must be finite")
        return None
    if m < 0:
        problems.append(f"link {link.name!r}: mass must be >= 0, got {m:g}")
        return None
    if m == 0:
        if np.any(I != 0):
            problems.append(f"link {link.name!r}: mass 0 with a nonzero inertia")
        return None
    w = np.linalg.eigvalsh(I)
    if w[0] <= 1e-12 * max(w[-1], 1e-300) or w[0] <= 0:
        problems.append(f"link {link.name!r}: inertia is not positive definite (eigenvalues {w.tolist()})")
        return None
    if w[0] + w[1] < w[2] * (1 - 1e-9):
        problems.append(f"link {link.name!r}: principal moments {w.tolist()} violate the triangle inequality")
        return None
    T = _pose(ine.origin)
    R = T[:3, :3]
    return Body(m, T[:3, 3], R @ I @ R.T)


def _in_frame(body, T):
    """``body`` (in frame B) expressed in frame A, with T = A <- B."""
    R = T[:3, :3]
    return Body(body.mass, R @ body.com + T[:3, 3], R @ body.inertia @ R.T)


def _rigid_group(model, link_name, problems, required):
    """(Body or None, {link: T}, skipped) for the links rigidly fixed to ``link_name``.

    ``T`` maps each member's frame into ``link_name``'s frame; ``skipped``
    lists movable joints that leave the group (their subtrees are not part
    of this body).
    """
    children = {}
    for j in model.joints:
        children.setdefault(j.parent, []).append(j)
    frames, parts, skipped = {link_name: np.eye(4)}, [], []
    stack = [(link_name, np.eye(4), required)]
    while stack:
        name, T, req = stack.pop()
        b = _inertial_body(model.link_map[name], req, problems)
        if b is not None:
            parts.append(_in_frame(b, T))
        for j in children.get(name, ()):
            if j.child in frames:  # a loop of fixed joints (each link has one parent)
                problems.append(f"joint {j.name!r}: closes a loop of links (not a tree)")
                continue
            if j.type == "fixed":
                Tc = T @ _pose(j.origin)
                frames[j.child] = Tc
                stack.append((j.child, Tc, False))
            else:
                skipped.append(j)
    body = Body.combine(parts) if parts else None
    return body, frames, skipped


def _limits(j, problems):
    lim = j.limit
    pos = vel = eff = None
    if j.type == "revolute":
        if lim is None or lim.lower is None or lim.upper is None:
            problems.append(f"joint {j.name!r}: revolute joint without <limit lower upper>")
        elif not float(lim.lower) < float(lim.upper):
            problems.append(f"joint {j.name!r}: limit lower {lim.lower} must be < upper {lim.upper}")
        else:
            pos = (float(lim.lower), float(lim.upper))
    if lim is not None:
        vel = float(lim.velocity) if lim.velocity else None
        eff = float(lim.effort) if lim.effort else None
    def checked(k, v):  # a bad limit is reported and left out, so that the chain can still be built
        if v is not None and not (math.isfinite(v) and v > 0):
            problems.append(f"joint {j.name!r}: limit {k} must be finite and > 0, got {v}")
            return None
        return v

    return pos, checked("velocity", vel), checked("effort", eff)


def _drive(j, problems):
    d = j.dynamics
    if d is None:
        return Drive()
    vals = [float(d.damping or 0.0), float(d.friction or 0.0)]
    if not all(math.isfinite(v) and v >= 0 for v in vals):
        problems.append(f"joint {j.name!r}: <dynamics damping friction> must be finite and >= 0, got {vals}")
        return Drive()
    return Drive(0.0, vals[0], vals[1])


def _chain_joints(model, path, problems):
    """Joints of the chain and the movable joints whose subtrees are left out.

    A movable joint's origin is taken in the previous movable joint's body
    frame (its child link's frame): the fixed joints between them are
    composed in through that body's rigid group. Fixed joints between the
    base and the first movable joint are composed in by
    :func:`_base_transform`.
    """
    joints, left_out = [], []
    frames = None  # link -> transform into the previous movable body's frame
    for j in path:
        if j.type == "fixed":
            continue
        if j.type not in _MOVABLE:
            problems.append(f"joint {j.name!r}: type {j.type!r} is not supported inside the chain "
                            "(revolute and continuous only)")
            continue
        if not _NAME_RE.fullmatch(j.name) or "__" in j.name:
            problems.append(f"joint {j.name!r}: name must be an identifier [A-Za-z][A-Za-z0-9_]* "
                            "without '__' (it names C symbols and design keys)")
        T_parent = _base_transform(path) if frames is None else frames[j.parent]
        body, frames, skipped = _rigid_group(model, j.child, problems, True)
        left_out += [s for s in skipped if s not in path]
        pos, vel, eff = _limits(j, problems)
        axis = np.array(j.axis if j.axis is not None else (1.0, 0.0, 0.0), float)
        if not (np.all(np.isfinite(axis)) and np.linalg.norm(axis) > 0):
            problems.append(f"joint {j.name!r}: axis must be a nonzero finite vector, got {axis.tolist()}")
            axis = np.array([0.0, 0.0, 1.0])
        if body is None:
            body = Body(0.0, np.zeros(3), np.zeros((3, 3)))
        joints.append(Joint(j.name, T_parent @ _pose(j.origin), axis, np.eye(4), 0.0, body,
                            _drive(j, problems), pos, vel, eff))
    return joints, left_out


def _base_transform(path):
    """Fixed transform from the base link to the first movable joint's parent."""
    T = np.eye(4)
    for j in path:
        if j.type != "fixed":
            break
        T = T @ _pose(j.origin)
    return T


def parse_urdf(data, base, tip, where="<urdf>", name=None, gravity=(0.0, 0.0, -9.81), source=None, path=None):
    """Build a :class:`SerialChain` from URDF bytes.

    Parameters
    ----------
    data : bytes or str
        The URDF document.
    base, tip : str
        Link names: the chain runs from ``base`` (fixed to the ground) to
        ``tip``.
    where : str
        Shown in error messages (the file name).
    name : str, optional
        Chain name (default: the ``<robot name>``).
    gravity : (3,) array_like
        In the base link's frame, m/s^2 (URDF convention: z up).
    source : str, optional
        Citation text; the loader appends what it left out.
    path : str, optional
        Recorded as the chain's ``urdf``.

    Returns
    -------
    SerialChain

    Raises
    ------
    DesignError
        Every problem found, each naming its link or joint.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    model = _robot_model(_safe_tree(data, where), where)
    route = _path(model, base, tip, where)
    problems = []
    joints, left_out = _chain_joints(model, route, problems)
    if not joints and not problems:
        problems.append(f"chain {base!r} -> {tip!r}: no revolute or continuous joint")
    if problems:
        raise DesignError([f"urdf: {where}: {p}" for p in problems])
    text = source if source is not None else f"URDF {where}"
    if left_out:
        text += "; left out (behind joints not in the chain): " + ", ".join(
            f"{j.child} ({j.name}, {j.type})" for j in left_out)
    return SerialChain(name or model.name or tip, tuple(joints), gravity, text, path)


def load_urdf(path, base, tip, name=None, gravity=(0.0, 0.0, -9.81), source=None):
    """Read a URDF file and build the chain from ``base`` to ``tip``.

    Parameters
    ----------
    path : str or Path
    base, tip, name, gravity, source
        As in :func:`parse_urdf`.

    Returns
    -------
    SerialChain

    Raises
    ------
    DesignError
        Missing, unreadable or oversized file, unsafe or malformed XML,
        invalid URDF content (see :func:`parse_urdf`).
    """
    data = _read(path)
    return parse_urdf(data, base, tip, Path(path).name, name, gravity, source, str(Path(path).resolve()))
