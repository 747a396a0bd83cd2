"""Design files: TOML in, a validated frozen :class:`Design` out.

Validation happens once, here, at the boundary. Every problem of a file is
collected with its key path (``robot.links[1].mass: must be > 0, got -3``)
and raised together as one :class:`~dracon.errors.DesignError`. Nothing from
a file is evaluated as code: values are read by ``tomllib`` and checked as
plain numbers, strings and tables. Names that may later reach C identifiers
or file paths must match ``[A-Za-z][A-Za-z0-9_]*`` (at most 32 characters,
no ``__``, no C keyword).

Which tables and keys exist, their types, defaults and ranges, is the
table :data:`dracon.design.schema.SCHEMA`; the validator takes the keys it
allows and requires from it, and the documentation's schema reference is
generated from it. Legal values that are almost surely mistakes (a planar
link's ``com`` outside the link, a box in degrees, ...) are issued as
:class:`~dracon.errors.DesignWarning` naming the field
(:mod:`dracon.design.plausibility`).

Layout of a design file (dracon docs, "Design files")::

    name = "my-design"
    robot = "yuan-book-1988-arm"   # a built-in model, or a [robot] table
    gravity = true
    beta = 0.001                   # number, per-joint list, or "optimal"

    [defaults]                     # optional; any per-joint key
    ...

    [[joints]]                     # one table per joint, base to tip
    reference = { a1 = -1.0, a2 = -2.0, beta_m = 1.0 }
    Q = [[2.0, 0.0], [0.0, 2.0]]
    rho = 1000.0
    delta = 5.0
    alpha = 2000.0
    # w0 = "holding"               # optional: w_i(0), N m or "holding" (default 0)
    position = [0.0, 1.5]          # workspace box of q_i, rad
    velocity = [-0.5, 0.5]         # workspace box of dq_i, rad/s
    trajectory = { kind = "trapezoid", q0 = 0.0, qf = 1.5, duration = 5.0, v_max = 0.4 }

    [claims]                       # optional: published numbers to check
    ...

    [drive]                        # optional: the drive of the sampled-data run
    encoder_counts = 131072        # per joint revolution (a list: per joint)
    velocity = "difference"        # "exact", "difference" or "filter"
    delay = 1                      # whole samples
    torque_limit = [5000.0, 2000.0]  # N m, or "effort" (the robot's limits)
"""

from __future__ import annotations

import keyword
import math
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np

from dracon.errors import DesignError, DesignWarning

from . import models, plausibility
from . import schema as sch
from .drive_model import DRIVE_KEYS, DriveModel
from .spec import Claims, Design, JointDesign
from .gains import ReferenceModel
from .law import W0_HOLDING
from .robot import DHLink, Drive, PlanarLink, PointMass, dh_chain, planar_chain
from .trajectory import Quintic, TrajectoryError, Trapezoid

__all__ = ["Design", "JointDesign", "Claims", "load_design", "loads_design", "parse_design", "MAX_FILE_BYTES",
           "MAX_MAGNITUDE"]

MAX_FILE_BYTES = 1 << 20
MAX_DEPTH = 8
MAX_JOINTS = 32

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
_CASE_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_C_KEYWORDS = frozenset(
    """auto break case char const continue default do double else enum extern
    float for goto if inline int long register restrict return short signed
    sizeof static struct switch typedef union unsigned void volatile while
    _Bool _Complex _Imaginary main errno assert""".split()
)


# Every number of a design file has a magnitude of at most this (the validator's num; its
# messages write it "1e12").
MAX_MAGNITUDE = 1e12

# --------------------------------------------------------------------------
# A small collecting validator.


class _V:
    def __init__(self):
        self.problems = []
        self.warnings = []

    def err(self, path, msg):
        self.problems.append(f"{path}: {msg}")

    def table(self, path, obj, allowed, required=()):
        if not isinstance(obj, dict):
            self.err(path, f"must be a table, got {_show(obj)}")
            return None
        for k in obj:
            if k not in allowed:
                self.err(f"{path}.{_key(k)}" if path else _key(k), f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in required:
            if k not in obj:
                self.err(f"{path}.{k}" if path else k, "missing")
        return obj

    def num(self, path, v, lo=None, lo_strict=False, hi=None):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.err(path, f"must be a number, got {_show(v)}")
            return None
        try:
            v = float(v)
        except OverflowError:
            self.err(path, f"magnitude must be <= 1e12, got an integer of {len(str(v))} digits")
            return None
        if not math.isfinite(v):
            self.err(path, f"must be finite, got {v}")
            return None
        if abs(v) > MAX_MAGNITUDE:
            self.err(path, f"magnitude must be <= 1e12, got {v:g}")  # MAX_MAGNITUDE
            return None
        if lo is not None and (v <= lo if lo_strict else v < lo):
            self.err(path, f"must be {'>' if lo_strict else '>='} {lo:g}, got {v:g}")
            return None
        if hi is not None and v > hi:
            self.err(path, f"must be <= {hi:g}, got {v:g}")
            return None
        return v

    def vec(self, path, v, size=None, **kw):
        if not isinstance(v, list):
            self.err(path, f"must be a list of numbers, got {_show(v)}")
            return None
        if size is not None and len(v) != size:
            self.err(path, f"must have {size} entries, got {len(v)}")
            return None
        out = [self.num(f"{path}[{i}]", x, **kw) for i, x in enumerate(v)]
        return None if any(x is None for x in out) else out

    def mat(self, path, v, rows, cols):
        if not isinstance(v, list) or len(v) != rows:
            self.err(path, f"must be a {rows}x{cols} list of lists, got {_show(v)}")
            return None
        out = [self.vec(f"{path}[{i}]", r, cols) for i, r in enumerate(v)]
        return None if any(r is None for r in out) else np.array(out)

    def spd(self, path, v, size, semi=False):
        m = self.mat(path, v, size, size)
        if m is None:
            return None
        scale = max(np.abs(m).max(), 1e-300)
        if np.abs(m - m.T).max() > 1e-12 * scale:
            self.err(path, f"must be symmetric, got {m.tolist()}")
            return None
        w = np.linalg.eigvalsh(m)
        if (w.min() < -1e-12 * scale) if semi else (w.min() <= 1e-12 * scale):
            kind = "positive semi-definite" if semi else "positive definite"
            self.err(path, f"must be {kind}, got eigenvalues {w.tolist()}")
            return None
        return 0.5 * (m + m.T)  # symmetric to the last bit from here on

    def name(self, path, v):
        if not isinstance(v, str):
            self.err(path, f"must be a string, got {_show(v)}")
            return None
        if not _NAME_RE.fullmatch(v) or "__" in v or v in _C_KEYWORDS or keyword.iskeyword(v):
            self.err(
                path,
                f"must be an identifier [A-Za-z][A-Za-z0-9_]* of at most 32 characters, "
                f"without '__' and not a C keyword, got {_show(v)}",
            )
            return None
        return v

    def interval(self, path, v):
        x = self.vec(path, v, 2)
        if x is None:
            return None
        if not x[0] < x[1]:
            self.err(path, f"must be [low, high] with low < high, got {x}")
            return None
        return np.array(x)


def _any_none(*xs):
    return any(x is None for x in xs)


def _show(v):
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]{1,60}")


def _key(k):
    """An unknown key as the error names it: a bare key of at most 60 characters as it is, any
    other (longer, or quoted in the file with blanks, quotes or control characters) as its
    shortened repr, so that no message grows with the key or writes escape codes to a terminal."""
    if _BARE_KEY.fullmatch(k):
        return k
    return f"{_show(k)} ({len(k)} characters)" if len(k) > 60 else _show(k)


def _depth(obj, d=0):
    if d > MAX_DEPTH:
        return d
    if isinstance(obj, dict):
        return max([_depth(v, d + 1) for v in obj.values()] or [d + 1])
    if isinstance(obj, list):
        return max([_depth(v, d + 1) for v in obj] or [d + 1])
    return d


# Strings and comments of TOML text (triple-quoted first, so their quotes are not read as
# single-line strings), then a chain of more than MAX_DEPTH dotted key segments. A chain starts
# only where a run of key characters starts (the lookbehind), and a segment never gives back
# characters (possessive ``++``: the next one must be a blank or a dot, outside the class anyway):
# without both, a run of L key characters (a 20000-digit number) was retried from each of its
# characters with backtracking, O(L^2): 5.3 s for 20000 digits. Now linear in the text.
_TOML_STRINGS = re.compile(r'"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'')
_TOML_COMMENT = re.compile(r"#[^\n]*")
_DEEP_DOTTED_KEY = re.compile(r"(?<![A-Za-z0-9_-])[A-Za-z0-9_-]++(?:[ \t]*\.[ \t]*[A-Za-z0-9_-]++){%d,}" % MAX_DEPTH)


def _deep_dotted_key(text):
    """True when ``text`` has a dotted key (or table header) of more than MAX_DEPTH segments.

    Checked before parsing because tomllib's time grows with the square of a
    dotted key's length: a 1 MB file holding one 500000-segment key would
    take it most of an hour. Strings and comments are blanked first, so a
    dotted value inside them never counts.
    """
    bare = _TOML_COMMENT.sub("", _TOML_STRINGS.sub("s", text))
    return _DEEP_DOTTED_KEY.search(bare) is not None


# --------------------------------------------------------------------------
# Robot


# Allowed and required keys of each table: the schema's (design/schema.py).
_PLANAR_LINK = sch.keys("planar_link")
_DH_LINK = sch.keys("dh_link")
_ROBOT_KEYS = sch.keys("robot")
_DRIVE_KEYS = ("armature", "rotor_inertia", "gear_ratio", "viscous", "coulomb")


def _robot(v, raw, base_dir=None):
    if isinstance(raw, str):
        if raw not in models.MODELS:
            v.err("robot", f"unknown built-in model {_show(raw)} (known: {', '.join(models.MODELS)})")
            return None
        return models.MODELS[raw]()
    before = len(v.problems)
    t = v.table("robot", raw, _ROBOT_KEYS, sch.required_keys("robot"))
    if t is None:
        return None
    name = t.get("name")
    if not isinstance(name, str) or not _CASE_RE.fullmatch(name):
        v.err("robot.name", f"must be a name [A-Za-z0-9][A-Za-z0-9_.-]* (<= 64), got {_show(name)}")
    kind = t.get("kind")
    if kind not in ("planar", "dh", "urdf"):
        v.err("robot.kind", f"must be 'planar', 'dh' or 'urdf', got {_show(kind)}")
        return None
    default_g = [0.0, -9.81, 0.0] if kind == "planar" else [0.0, 0.0, -9.81]
    grav = v.vec("robot.gravity", t.get("gravity", default_g), 3)
    src = t.get("source", "")
    if not isinstance(src, str):
        v.err("robot.source", f"must be a string, got {_show(src)}")
    if kind == "urdf":
        chain = _urdf_robot(v, t, name, grav, src, base_dir)
    else:
        chain = _link_robot(v, t, kind, name, grav, src)
    if chain is None or len(v.problems) > before:
        return None
    return _drives(v, t, chain)


def _urdf_robot(v, t, name, grav, src, base_dir):
    """The chain of a ``kind = "urdf"`` robot table (path relative to the design file)."""
    from .urdf import load_urdf

    for k in ("links", "convention"):
        if k in t:
            v.err(f"robot.{k}", "not for kind = 'urdf' (the URDF file gives the links)")
    vals = {}
    for k in ("urdf", "base", "tip"):
        x = t.get(k)
        if not isinstance(x, str) or not x or len(x) > 4096:
            v.err(f"robot.{k}", f"must be a non-empty string, got {_show(x)}" if k in t else "missing")
        vals[k] = x
    if any(not isinstance(x, str) or not x for x in vals.values()) or grav is None:
        return None
    path = Path(vals["urdf"])
    if not path.is_absolute():
        path = Path(base_dir or ".") / path
    try:
        return load_urdf(path, vals["base"], vals["tip"], name=name, gravity=grav,
                         source=src or f"URDF {vals['urdf']}")
    except DesignError as exc:
        for p in exc.problems:
            v.err("robot.urdf", p)
        return None


def _link_robot(v, t, kind, name, grav, src):
    """The chain of a ``kind = "planar"`` or ``"dh"`` robot table."""
    before = len(v.problems)
    for k in ("urdf", "base", "tip"):
        if k in t:
            v.err(f"robot.{k}", "only for kind = 'urdf'")
    conv = t.get("convention", "standard")
    if kind == "planar" and "convention" in t:
        v.err("robot.convention", "only for kind = 'dh'")
    elif conv not in ("standard", "modified"):
        v.err("robot.convention", f"must be 'standard' or 'modified', got {_show(conv)}")
    if "links" not in t:
        v.err("robot.links", "missing")
        return None
    links = t.get("links")
    if not isinstance(links, list) or not links:
        v.err("robot.links", f"must be a non-empty list of tables, got {_show(links)}")
        return None
    if len(links) > MAX_JOINTS:
        v.err("robot.links", f"at most {MAX_JOINTS} links, got {len(links)}")
        return None
    parsed = []
    for i, lk in enumerate(links):
        p = f"robot.links[{i}]"
        parsed.append(_planar_link(v, p, lk) if kind == "planar" else _dh_link(v, p, lk))
    names = [lk.name for lk in parsed if lk is not None]
    for nm in {x for x in names if names.count(x) > 1}:
        v.err("robot.links", f"duplicate link name {_show(nm)}")
    if any(lk is None for lk in parsed) or grav is None or len(v.problems) > before:
        return None
    v.warnings += plausibility.neighbour_mass_warnings("robot.links", [lk.mass for lk in parsed])
    if kind == "planar":
        return planar_chain(name, parsed, grav, src)
    return dh_chain(name, parsed, conv, grav, src)


def _drives(v, t, chain):
    """``chain`` with the table's per-joint motor and friction lists applied.

    ``armature`` (J_m G^2) or ``rotor_inertia`` with ``gear_ratio``; then
    ``viscous`` and ``coulomb``, which replace a URDF's ``<dynamics>``
    values when given. Each is a list with one number per joint.
    """
    given = {k: t[k] for k in _DRIVE_KEYS if k in t}
    if not given:
        return chain
    before = len(v.problems)
    n = chain.n
    vals = {}
    for k, raw in given.items():
        vals[k] = v.vec(f"robot.{k}", raw, n, **({} if k == "gear_ratio" else {"lo": 0}))
    if "armature" in given and ("rotor_inertia" in given or "gear_ratio" in given):
        v.err("robot.armature", "give either armature or rotor_inertia with gear_ratio, not both")
    if ("rotor_inertia" in given) != ("gear_ratio" in given):
        v.err("robot.rotor_inertia" if "gear_ratio" in given else "robot.gear_ratio",
              "rotor_inertia and gear_ratio go together")
    if vals.get("gear_ratio") is not None:
        for i, g in enumerate(vals["gear_ratio"]):
            if g == 0:
                v.err(f"robot.gear_ratio[{i}]", "must be nonzero")
    if len(v.problems) > before:
        return None
    drives = []
    for i, j in enumerate(chain.joints):
        visc = vals["viscous"][i] if "viscous" in vals else j.drive.viscous
        coul = vals["coulomb"][i] if "coulomb" in vals else j.drive.coulomb
        if "rotor_inertia" in vals:
            drives.append(Drive.from_motor(vals["rotor_inertia"][i], vals["gear_ratio"][i], visc, coul))
        else:
            arm = vals["armature"][i] if "armature" in vals else j.drive.armature
            drives.append(Drive(arm, visc, coul))
    return chain.with_drives(drives)


def _planar_link(v, p, raw):
    t = v.table(p, raw, _PLANAR_LINK, sch.required_keys("planar_link"))
    if t is None:
        return None
    name = v.name(f"{p}.name", t["name"]) if "name" in t else None
    length = v.num(f"{p}.length", t.get("length"), lo=0, lo_strict=True) if "length" in t else None
    mass = v.num(f"{p}.mass", t.get("mass"), lo=0, lo_strict=True) if "mass" in t else None
    com = v.num(f"{p}.com", t.get("com")) if "com" in t else None
    inertia = v.num(f"{p}.inertia", t.get("inertia"), lo=0) if "inertia" in t else None
    pms = []
    raw_pm = t.get("point_masses", [])
    if not isinstance(raw_pm, list):
        v.err(f"{p}.point_masses", f"must be a list of tables, got {_show(raw_pm)}")
        raw_pm = []
    for k, pm in enumerate(raw_pm):
        q = f"{p}.point_masses[{k}]"
        tt = v.table(q, pm, sch.keys("point_mass"), sch.required_keys("point_mass"))
        if tt is None or "position" not in tt or "mass" not in tt:
            continue
        pos = v.num(f"{q}.position", tt["position"])
        m = v.num(f"{q}.mass", tt["mass"], lo=0, lo_strict=True)
        if pos is not None and m is not None:
            pms.append(PointMass(pos, m))
    if _any_none(name, length, mass, com, inertia):
        return None
    v.warnings += plausibility.planar_link_warnings(p, length, mass, com, inertia,
                                                    [(pm.position, pm.mass) for pm in pms])
    return PlanarLink(name, length, mass, com, inertia, tuple(pms))


def _dh_link(v, p, raw):
    t = v.table(p, raw, _DH_LINK, sch.required_keys("dh_link"))
    if t is None:
        return None
    name = v.name(f"{p}.name", t["name"]) if "name" in t else None
    vals = {k: v.num(f"{p}.{k}", t[k]) if k in t else None for k in ("a", "alpha", "d")}
    offset = v.num(f"{p}.offset", t.get("offset", 0.0))
    mass = v.num(f"{p}.mass", t["mass"], lo=0, lo_strict=True) if "mass" in t else None
    com = v.vec(f"{p}.com", t["com"], 3) if "com" in t else None
    inertia = v.spd(f"{p}.inertia", t["inertia"], 3) if "inertia" in t else None
    if inertia is not None:
        w = np.linalg.eigvalsh(inertia)
        # Principal moments of a real body satisfy the triangle inequality.
        if w[0] + w[1] < w[2] * (1 - 1e-9):
            v.err(f"{p}.inertia", f"principal moments {w.tolist()} violate the triangle inequality")
            inertia = None
    if _any_none(name, offset, mass, com, inertia, *vals.values()):
        return None
    v.warnings += plausibility.dh_link_warnings(p, mass, float(np.linalg.eigvalsh(inertia)[-1]))
    return DHLink(name, vals["a"], vals["alpha"], vals["d"], offset, mass, tuple(com),
                  tuple(map(tuple, inertia)))


# --------------------------------------------------------------------------
# Joints


_JOINT_KEYS = sch.keys("joint")


def _limit_defaults(rj):
    """Position and velocity boxes a robot joint's URDF limits give (if any)."""
    out = {}
    if rj is not None and rj.position_limit is not None:
        out["position"] = list(rj.position_limit)
    if rj is not None and rj.velocity_limit is not None:
        out["velocity"] = [-rj.velocity_limit, rj.velocity_limit]
    return out


def _joint(v, p, raw, defaults, robot_name, robot_joint=None):
    t = v.table(p, raw, _JOINT_KEYS)
    if t is None:
        return None
    # Boxes: the joint's table, else [defaults], else the robot's limits.
    limits = _limit_defaults(robot_joint)
    merged = {**limits, **defaults, **t}

    def get(k):
        if k not in merged:
            v.err(f"{p}.{k}", "missing (and no [defaults] entry)")
            return None
        return merged[k]

    def where(k):
        if k in t:
            return f"{p}.{k}"
        return f"defaults.{k}" if k in defaults or k not in limits else f"robot.joints[{robot_name}].limit"

    name = t.get("name", robot_name)
    if "name" in t:
        name = v.name(f"{p}.name", name)
    ref = None
    r = get("reference")
    if r is not None:
        rp = where("reference")
        rt = v.table(rp, r, sch.keys("reference"), sch.required_keys("reference"))
        if rt is not None and all(k in rt for k in ("a1", "a2", "beta_m")):
            a1 = v.num(f"{rp}.a1", rt["a1"])
            a2 = v.num(f"{rp}.a2", rt["a2"])
            bm = v.num(f"{rp}.beta_m", rt["beta_m"], lo=0, lo_strict=True)
            if None not in (a1, a2, bm):
                ref = ReferenceModel(a1, a2, bm)
                if not ref.hurwitz:
                    v.err(rp, f"reference model is not stable: A_m = [[0, 1], [{a1:g}, {a2:g}]] "
                              f"has eigenvalues {np.round(ref.poles, 6).tolist()} (need a1 < 0 and a2 < 0)")
                    ref = None
    Q = v.spd(where("Q"), get("Q"), 2) if "Q" in merged else get("Q")
    rho = v.num(where("rho"), get("rho"), lo=0, lo_strict=True) if "rho" in merged else get("rho")
    delta = v.num(where("delta"), get("delta"), lo=0, lo_strict=True) if "delta" in merged else get("delta")
    alpha = v.num(where("alpha"), get("alpha"), lo=0, lo_strict=True) if "alpha" in merged else get("alpha")
    pos = v.interval(where("position"), get("position")) if "position" in merged else get("position")
    vel = v.interval(where("velocity"), get("velocity")) if "velocity" in merged else get("velocity")
    traj = _trajectory(v, where("trajectory"), get("trajectory")) if "trajectory" in merged else get("trajectory")
    w0 = _w0(v, where("w0"), merged["w0"]) if "w0" in merged else 0.0
    if _any_none(name, ref, Q, rho, delta, alpha, pos, vel, traj, w0):
        return None
    # The desired trajectory must stay in the operating set it is verified on.
    ts = np.linspace(0.0, traj.duration, 2001)
    q, dq, _ = traj.evaluate(ts)
    if q.min() < pos[0] - 1e-12 or q.max() > pos[1] + 1e-12:
        v.err(f"{where('trajectory')}", f"leaves the position box {pos.tolist()}: "
                                       f"q ranges over [{q.min():g}, {q.max():g}]")
        return None
    if dq.min() < vel[0] - 1e-12 or dq.max() > vel[1] + 1e-12:
        v.err(f"{where('trajectory')}", f"leaves the velocity box {vel.tolist()}: "
                                       f"dq ranges over [{dq.min():g}, {dq.max():g}]")
        return None
    if not where("position").startswith("robot."):  # a robot's own limits are not the user's typo
        v.warnings += plausibility.box_warnings(where("position"), pos)
    return JointDesign(name, ref, Q, rho, delta, alpha, pos, vel, traj, w0)


def _w0(v, p, raw):
    """w_i(0): a number (N m) or "holding"; None (with the problem recorded) otherwise."""
    if isinstance(raw, str):
        if raw == W0_HOLDING:
            return raw
        v.err(p, f'must be a number (N m) or "{W0_HOLDING}", got {_show(raw)}')
        return None
    x = v.num(p, raw)
    return None if x is None else x + 0.0  # -0.0 -> 0.0


_TRAJECTORY_KINDS = ("trapezoid", "quintic")


def _trajectory(v, p, raw):
    if not isinstance(raw, dict):
        v.err(p, f"must be a table, got {_show(raw)}")
        return None
    kind = raw.get("kind")
    if not isinstance(kind, str) or kind not in _TRAJECTORY_KINDS:
        v.err(f"{p}.kind", f"must be 'trapezoid' or 'quintic', got {_show(kind)}")
        return None
    params = tuple(k for k in sch.required_keys("trajectory", kind) if k != "kind")
    t = v.table(p, raw, sch.keys("trajectory", kind), params)
    if t is None or any(k not in t for k in params):
        return None
    vals = {k: v.num(f"{p}.{k}", t[k]) for k in params}
    if _any_none(*vals.values()):
        return None
    try:
        return (Trapezoid if kind == "trapezoid" else Quintic)(**vals)
    except TrajectoryError as exc:
        for part in str(exc).split("; "):
            key, _, msg = part.partition(": ")
            v.err(f"{p}.{key}", f"{msg} (trajectory infeasible)")
        return None


# --------------------------------------------------------------------------
# Claims


def _claims(v, raw, n):
    t = v.table("claims", raw, sch.keys("claims"))
    if t is None:
        return Claims()
    kw = {}
    if "source" in t:
        if isinstance(t["source"], str):
            kw["source"] = t["source"]
        else:
            v.err("claims.source", f"must be a string, got {_show(t['source'])}")
    if "inertia_eigenvalues" in t:
        x = v.vec("claims.inertia_eigenvalues", t["inertia_eigenvalues"], 2, lo=0, lo_strict=True)
        kw["inertia_eigenvalues"] = tuple(x) if x else None
    if "K_x" in t:
        x = v.vec("claims.K_x", t["K_x"], 2)
        kw["K_x"] = tuple(x) if x else None
    if "K_b" in t:
        kw["K_b"] = v.num("claims.K_b", t["K_b"])
    if "P" in t:
        m = v.mat("claims.P", t["P"], 2, 2)
        kw["P"] = tuple(map(tuple, m)) if m is not None else None
    for key in ("matching", "positions_converge", "integral_faster"):
        if key in t:
            if isinstance(t[key], bool):
                kw[key] = t[key]
            else:
                v.err(f"claims.{key}", f"must be true or false, got {_show(t[key])}")
    for k in ("accel_time", "acceleration"):
        if k in t:
            kw[k] = v.num(f"claims.{k}", t[k], lo=0)
    return Claims(**kw)


# --------------------------------------------------------------------------

_TOP = sch.keys("design")

# Simulation settings are checked for meaning by dracon.simulate
# (SimOptions); here only their keys and value types.
SIMULATE_KEYS = sch.keys("simulate")


def _simulate(v, raw):
    t = v.table("simulate", raw, SIMULATE_KEYS)
    if t is None:
        return {}
    out = {}
    for k, val in t.items():
        if k not in SIMULATE_KEYS:
            continue
        p = f"simulate.{k}"
        if k == "baselines":
            if isinstance(val, bool):
                out[k] = val
            else:
                v.err(p, f"must be true or false, got {_show(val)}")
        elif k in ("q_offset", "dq_offset", "mass_scale") and isinstance(val, list):
            x = v.vec(p, val)
            if x is not None:
                out[k] = tuple(x)
        else:
            x = v.num(p, val)
            if x is not None:
                out[k] = x
    return out


def _drive(v, raw, robot):
    """The ``[drive]`` table as a DriveModel checked against ``robot`` (None: problems recorded)."""
    t = v.table("drive", raw, set(DRIVE_KEYS))
    if t is None:
        return None
    # Unknown keys are reported by v.table; the known ones are still checked.
    kw = {k: (tuple(x) if isinstance(x, list) else x) for k, x in t.items() if k in DRIVE_KEYS}
    try:
        model = DriveModel(**kw)
        return model if robot is None else model.checked(robot)
    except DesignError as exc:
        for p in exc.problems:  # already named drive.<key>[j]
            path, _, msg = p.partition(": ")
            v.err(path, msg)
        return None


def parse_design(data, source="<memory>", base_dir=None):
    """Validate a parsed design (a dict as ``tomllib`` returns it).

    Parameters
    ----------
    data : dict
    source : str
        For error messages.
    base_dir : str or Path, optional
        Directory a robot's relative ``urdf`` path is taken from (the design
        file's; default the current directory).

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        With every problem found.

    Warns
    -----
    DesignWarning
        For each legal value that is almost surely a mistake (only when the
        design is valid), named by its key path.
    """
    v = _V()
    if _depth(data) > MAX_DEPTH:
        raise DesignError([f"<file>: nesting deeper than {MAX_DEPTH} levels"], source)
    t = v.table("", data, _TOP, sch.required_keys("design"))
    if t is None:
        raise DesignError(v.problems, source)
    name = t.get("name")
    if "name" in t and (not isinstance(name, str) or not _CASE_RE.fullmatch(name)):
        v.err("name", f"must be a name [A-Za-z0-9][A-Za-z0-9_.-]* (<= 64), got {_show(name)}")
    desc = t.get("description", "")
    if not isinstance(desc, str) or len(desc) > 4000:
        v.err("description", "must be a string of at most 4000 characters")
    gravity = t.get("gravity", True)
    if not isinstance(gravity, bool):
        v.err("gravity", f"must be true or false, got {_show(gravity)}")
    robot = _robot(v, t["robot"], base_dir) if "robot" in t else None

    defaults = t.get("defaults", {})
    if v.table("defaults", defaults, _JOINT_KEYS - {"name"}) is None:
        defaults = {}
    joints = _joints(v, t, defaults, robot)
    n = robot.n if robot is not None else len(joints)
    beta = _beta(v, t.get("beta", "optimal"), n)
    claims = _claims(v, t["claims"], n) if "claims" in t else Claims()
    simulate = _simulate(v, t["simulate"]) if "simulate" in t else {}
    drive = _drive(v, t["drive"], robot) if "drive" in t else DriveModel()
    if v.problems:
        raise DesignError(v.problems, source)
    for w in dict.fromkeys(v.warnings):  # a [defaults] value inherited by every joint: once
        warnings.warn(DesignWarning(w), stacklevel=2)
    if not gravity:
        robot = robot.without_gravity()
    return Design(name, desc, robot, gravity, beta, tuple(joints), claims, source, simulate, drive)


def _joints(v, t, defaults, robot):
    """The [[joints]] tables, checked against the robot's joint count."""
    joints_raw = t.get("joints")
    joints = []
    if "joints" in t:
        if not isinstance(joints_raw, list) or not joints_raw:
            v.err("joints", f"must be a non-empty list of tables ([[joints]]), got {_show(joints_raw)}")
        elif robot is not None and len(joints_raw) != robot.n:
            v.err("joints", f"robot {robot.name!r} has {robot.n} joints, the design gives {len(joints_raw)}")
        else:
            for i, jr in enumerate(joints_raw[:MAX_JOINTS]):
                rname = robot.joint_names[i] if robot is not None else f"j{i + 1}"
                rj = robot.joints[i] if robot is not None else None
                joints.append(_joint(v, f"joints[{i}]", jr, defaults, rname, rj))
    return joints


def _beta(v, beta, n):
    """beta: "optimal", one number or n numbers (an (n,) array), None when invalid."""
    if isinstance(beta, str):
        if beta != "optimal":
            v.err("beta", f"must be a number, a list of {n} numbers, or \"optimal\", got {_show(beta)}")
        return beta
    if isinstance(beta, list):
        if len(beta) == n:
            b = [_beta_value(v, f"beta[{i}]", x) for i, x in enumerate(beta)]
            b = None if any(x is None for x in b) else b
        else:
            b = v.vec("beta", beta, n, lo=0, lo_strict=True)
        return np.array(b) if b is not None else None
    b = _beta_value(v, "beta", beta)
    return np.full(n, b) if b is not None else None


# beta scales the whole design: the gains K_x = [a1, a2] / beta (3-2) and
# K_b = beta_m / beta (3-3), E = beta^-1 M^-1 - I and D = -beta^-1 M^-1 (c + g)
# of the split (2-3) to (2-8) grow as 1/beta, and q'' = beta (tau + E tau + D) as
# beta. Verification multiplies and squares these, so outside this range
# float64 overflows (to inf, then nan) before any check can decide.
# The upper end is the limit of every number of a design (_V.num).
BETA_RANGE = (1e-12, 1e12)


def _beta_value(v, path, x):
    """One beta: a number > 0 within BETA_RANGE, or None (problem recorded)."""
    lo, hi = BETA_RANGE
    f = x if isinstance(x, float) else math.nan  # ints and non-numbers: v.num alone
    if isinstance(x, int) and not isinstance(x, bool) and abs(x) <= 10**15:
        f = float(x)
    if math.isfinite(f) and f > 0 and not lo <= f <= hi:
        if f < lo:
            v.err(path, f"must be >= {lo:g}, got {f:g}: too small, the gains K_x = [a1, a2]/beta, "
                        f"K_b = beta_m/beta and E = beta^-1 M^-1 - I grow as 1/beta and their products "
                        f"in the verification overflow float64")
        else:
            v.err(path, f"magnitude must be <= 1e12, got {f:g}: too large, the plant's acceleration "
                        f"q'' = beta (tau + E tau + D) grows as beta and its products in the verification "
                        f"overflow float64")
        return None
    return v.num(path, x, lo=0, lo_strict=True)


def load_design(path):
    """Read and validate a TOML design file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Missing or oversized file, malformed TOML, or invalid content.
    """
    p = Path(path)
    src = str(p)
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise DesignError([f"<file>: cannot read: {exc.strerror or exc}"], src) from None
    if not p.is_file():
        raise DesignError(["<file>: not a regular file"], src)
    if size > MAX_FILE_BYTES:
        raise DesignError([f"<file>: {size} bytes exceeds the limit of {MAX_FILE_BYTES}"], src)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignError([f"<file>: not UTF-8 ({exc.reason} at byte {exc.start})"], src) from None
    except OSError as exc:
        raise DesignError([f"<file>: cannot read: {exc.strerror or exc}"], src) from None
    return loads_design(text, src, p.parent)


def loads_design(text, source="<string>", base_dir=None):
    """Parse and validate design TOML text (see :func:`load_design`, :func:`parse_design`)."""
    if _deep_dotted_key(text):
        raise DesignError([f"<file>: nesting deeper than {MAX_DEPTH} levels"], source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError([f"<file>: malformed TOML: {exc}"], source) from None
    except RecursionError:
        raise DesignError([f"<file>: nesting deeper than {MAX_DEPTH} levels"], source) from None
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        raise DesignError([f"<file>: unreadable value: {exc}"], source) from None
    return parse_design(data, source, base_dir)
