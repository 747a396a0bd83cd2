"""The design-file schema: every table and key the validator accepts.

One table of facts, read by two readers: :mod:`dracon.design.config` takes
from it the keys it allows and requires in each table (so a key exists for
the validator exactly when it is here), and the documentation's schema
reference is generated from it (``docs/_ext/dracon_docs.py``), so the two
cannot drift apart. ``tests/test_docs.py`` checks the generated reference
against what the validator accepts and rejects, through its error messages.

The meaning of each constraint is enforced in ``config.py``; the text here
says it to a reader. It lives in its own module because ``config.py`` holds
the checks and would otherwise outgrow one reading.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SchemaField", "SchemaTable", "SCHEMA", "schema_table", "keys", "required_keys"]


@dataclass(frozen=True)
class SchemaField:
    """One key of a design-file table.

    Parameters
    ----------
    key : str
        The key as written in the file.
    type : str
        Its TOML type, in words (``"number"``, ``"list of n numbers"``, ...).
    doc : str
        What it means (one or two sentences; units are in ``unit``).
    required : bool
        True when the table must give it (for ``kinds``, only for those).
    default : str
        Its value when absent, as TOML text (``"0.001"``, ``"true"``), or a
        sentence when the default is computed; ``""`` when ``required``.
    constraint : str
        What the validator demands of the value, beyond its type.
    unit : str
        SI unit (``"m"``, ``"kg m^2"``, ``"rad/s"``), or ``""``.
    kinds : tuple of str or None
        The values of the table's ``kind`` for which the key applies
        (None: every kind).
    """

    key: str
    type: str
    doc: str
    required: bool = False
    default: str = ""
    constraint: str = ""
    unit: str = ""
    kinds: tuple | None = None


@dataclass(frozen=True)
class SchemaTable:
    """One table of a design file.

    Parameters
    ----------
    id : str
        Short name used by the validator (``"planar_link"``).
    path : str
        Where it sits in a file (``"robot.links[i]"``), as error messages
        spell its key paths.
    title : str
        Heading of its reference section.
    doc : str
        What the table is for.
    fields : tuple of SchemaField
        In the order the validator reports missing keys.
    """

    id: str
    path: str
    title: str
    doc: str
    fields: tuple


def _f(*args, **kwargs):
    return SchemaField(*args, **kwargs)


_IDENT = ("an identifier [A-Za-z][A-Za-z0-9_]* of at most 32 characters, without '__', "
          "not a C or Python keyword (it may reach generated C)")
_CASE_NAME = "[A-Za-z0-9][A-Za-z0-9_.-]*, at most 64 characters"
_NUMBER = "finite, |x| <= 1e12"

_DESIGN = SchemaTable(
    "design", "", "Top level",
    "The keys of the file itself. `robot` names the arm; `[defaults]` and one "
    "`[[joints]]` table per joint give the design choices; `[claims]` lists a "
    "source's numbers to check; `[simulate]` sets the simulation.",
    (
        _f("name", "string", "Name of the design (shown in every output).", True,
           constraint=_CASE_NAME),
        _f("robot", "string or table", "A built-in model name (see the list below) or a "
           "`[robot]` table describing the arm.", True),
        _f("joints", "array of tables", "One `[[joints]]` table per joint of the robot, base to "
           "tip; the count must equal the robot's.", True, constraint="1 to 32 tables"),
        _f("description", "string", "One line saying what the design is.", default='""',
           constraint="at most 4000 characters"),
        _f("gravity", "boolean", "false removes gravity from the model (g(q) = 0), e.g. for an "
           "arm in a horizontal plane described with a vertical gravity vector.", default="true"),
        _f("beta", "number, list of n numbers, or \"optimal\"",
           "The decentralized split's beta = diag(beta_1..beta_n) of (2-3) to (2-8): one number "
           "for every joint, one per joint, or \"optimal\" for the equal beta that minimizes "
           "sup ||E(q)||_2 over the position box.", default='"optimal"',
           constraint="each > 0, in [1e-12, 1e12]"),
        _f("defaults", "table", "Any `[[joints]]` key except `name`: the value of every joint "
           "that does not give its own.", default="{}"),
        _f("claims", "table", "Numbers a source states about this design, each checked by "
           "`dracon design` (see `[claims]`).", default="{}"),
        _f("simulate", "table", "Settings of `dracon simulate` (see `[simulate]`).", default="{}"),
        _f("drive", "table", "The joint drive the sampled-data controller runs on (see `[drive]`).",
           default="the ideal drive"),
    ),
)

_ROBOT = SchemaTable(
    "robot", "robot", "[robot]",
    "An arm of revolute joints, described by planar links, Denavit-Hartenberg links or a URDF "
    "file, with optional motors and friction. Every list of `armature`, `rotor_inertia`, "
    "`gear_ratio`, `viscous`, `coulomb` has one number per joint, base to tip.",
    (
        _f("name", "string", "Model name.", True, constraint=_CASE_NAME),
        _f("kind", "string", "How the links are given.", True,
           constraint='"planar", "dh" or "urdf"'),
        _f("gravity", "list of 3 numbers", "Gravitational acceleration in the base frame.",
           default="[0.0, -9.81, 0.0] for planar (the x-y plane is vertical), "
                   "[0.0, 0.0, -9.81] for dh and urdf", unit="m/s^2"),
        _f("source", "string", "Where the parameters come from (shown with the model).",
           default='""; for urdf "URDF <path>"'),
        _f("links", "array of tables", "The links, base to tip (see the link tables below).",
           True, constraint="1 to 32 tables, distinct names", kinds=("planar", "dh")),
        _f("convention", "string", "Which Denavit-Hartenberg convention `a`, `alpha`, `d` "
           "follow.", default='"standard"', constraint='"standard" or "modified" (Craig)',
           kinds=("dh",)),
        _f("urdf", "string", "Path of the URDF file, relative to the design file.", True,
           constraint="non-empty, at most 4096 characters", kinds=("urdf",)),
        _f("base", "string", "The URDF link the chain starts from.", True, kinds=("urdf",)),
        _f("tip", "string", "The URDF link the chain ends at (fixed joints before it are "
           "folded into their parent body).", True, kinds=("urdf",)),
        _f("armature", "list of n numbers", "Rotor inertia reflected to the joint, J_m G^2, "
           "added to M's diagonal.", default="0 for each joint", constraint=">= 0; not with "
           "rotor_inertia/gear_ratio", unit="kg m^2"),
        _f("rotor_inertia", "list of n numbers", "Motor rotor inertia J_m (motor side); the "
           "armature is J_m G^2.", constraint=">= 0; together with gear_ratio", unit="kg m^2"),
        _f("gear_ratio", "list of n numbers", "Gear ratio G, motor turns per joint turn (its "
           "sign does not matter).", constraint="nonzero; together with rotor_inertia"),
        _f("viscous", "list of n numbers", "Viscous friction B in f = B q' + F_c sign(q'); "
           "replaces a URDF's `<dynamics damping>`.", default="0, or the URDF's damping",
           constraint=">= 0", unit="N m s/rad"),
        _f("coulomb", "list of n numbers", "Coulomb friction F_c in f = B q' + F_c sign(q'); "
           "replaces a URDF's `<dynamics friction>`.", default="0, or the URDF's friction",
           constraint=">= 0", unit="N m"),
    ),
)

_PLANAR_LINK = SchemaTable(
    "planar_link", "robot.links[i]", "[[robot.links]] with kind = \"planar\"",
    "One link of an arm moving in the base x-y plane, joint axes along z. Joint angles are "
    "relative (q_i is link i's angle from link i-1) and q = 0 lays the arm along +x. "
    "Positions along a link (`com`, a point mass's `position`) are distances from the "
    "link's own joint, in metres, not fractions of its length.",
    (
        _f("name", "string", "The joint's name.", True, constraint=_IDENT),
        _f("length", "number", "Joint-to-joint length of the link.", True, constraint="> 0",
           unit="m"),
        _f("mass", "number", "Mass of the link itself (concentrated masses go in "
           "`point_masses`).", True, constraint="> 0", unit="kg"),
        _f("com", "number", "Distance of the link's centre of mass from its joint, along the "
           "link (length / 2 for a uniform rod). A value outside [0, length] is accepted with "
           "a warning.", True, constraint=_NUMBER, unit="m"),
        _f("inertia", "number", "The link's own moment of inertia about its centre of mass, "
           "about the axis normal to the plane (mass * length^2 / 12 for a uniform rod).", True,
           constraint=">= 0", unit="kg m^2"),
        _f("point_masses", "array of tables", "Concentrated masses on the link (a motor, a "
           "payload), each `{ position, mass }`.", default="[]"),
    ),
)

_POINT_MASS = SchemaTable(
    "point_mass", "robot.links[i].point_masses[k]", "Point masses of a planar link",
    "A concentrated mass on a planar link, e.g. `point_masses = [{ position = 3.0, mass = "
    "30.0 }]` for 30 kg at the far end of a 3 m link.",
    (
        _f("position", "number", "Distance from the link's joint along the link.", True,
           constraint=_NUMBER, unit="m"),
        _f("mass", "number", "Mass.", True, constraint="> 0", unit="kg"),
    ),
)

_DH_LINK = SchemaTable(
    "dh_link", "robot.links[i]", "[[robot.links]] with kind = \"dh\"",
    "One link by Denavit-Hartenberg parameters. Standard: T = Rz(q + offset) Tz(d) Tx(a) "
    "Rx(alpha), and the link's frame i sits at the distal end (on joint i+1's axis). "
    "Modified (Craig): T = Rx(alpha) Tx(a) Rz(q + offset) Tz(d), `a` and `alpha` are "
    "a_{i-1}, alpha_{i-1}, and frame i sits on joint i's own axis. `com` and `inertia` are "
    "given in that frame i, the frame that moves with the link.",
    (
        _f("name", "string", "The joint's name.", True, constraint=_IDENT),
        _f("a", "number", "Link length a (modified: a_{i-1}).", True, constraint=_NUMBER, unit="m"),
        _f("alpha", "number", "Link twist alpha (modified: alpha_{i-1}).", True, constraint=_NUMBER,
           unit="rad"),
        _f("d", "number", "Link offset d along the joint axis.", True, constraint=_NUMBER, unit="m"),
        _f("mass", "number", "Link mass.", True, constraint="> 0", unit="kg"),
        _f("com", "list of 3 numbers", "Centre of mass in the link frame i (see above).", True,
           constraint=_NUMBER, unit="m"),
        _f("inertia", "3x3 list of lists", "Inertia tensor about the centre of mass, with the "
           "axes of frame i.", True, constraint="symmetric, positive definite, principal "
           "moments obeying the triangle inequality", unit="kg m^2"),
        _f("offset", "number", "Constant added to q_i (the DH theta offset).", default="0.0",
           constraint=_NUMBER, unit="rad"),
    ),
)

_JOINT = SchemaTable(
    "joint", "joints[i]", "[[joints]] and [defaults]",
    "The design choices of one joint: its reference model (3-1), Q of (3-4), the robust "
    "term's rho and delta (3-6), the integral gain alpha (3-15), the operating box the bounds "
    "are verified on, and the desired trajectory. A key missing from a `[[joints]]` table "
    "comes from `[defaults]` (every key but `name`), and `position`/`velocity` from the "
    "robot's joint limits (URDF) when neither gives them.",
    (
        _f("name", "string", "The joint's name in outputs and generated C.",
           default="the robot's joint name", constraint=_IDENT),
        _f("reference", "table", "The reference model { a1, a2, beta_m } (see below).", True),
        _f("Q", "2x2 list of lists", "Q_i of the Lyapunov equation A_m^T P + P A_m = -Q (3-4).",
           True, constraint="symmetric positive definite"),
        _f("rho", "number", "Gain rho_i of the robust term psi_i (3-6); `dracon verify` says "
           "whether it dominates |eta_i| (3-9).", True, constraint="> 0"),
        _f("delta", "number", "Boundary-layer width delta_i of psi_i: |s_i| <= delta_i is "
           "the layer.", True, constraint="> 0"),
        _f("alpha", "number", "Integral gain alpha_i of w_i' = alpha_i s_i (3-15).", True,
           constraint="> 0"),
        _f("w0", "number or \"holding\"", "Initial integral signal w_i(0) of (3-13), (3-15); "
           "\"holding\" is the holding torque g_i(q(0)) of the nominal model at the trajectory's "
           "start (computed once from the derived model, so each joint's law still uses only its "
           "own signals). A value other than 0 deviates from docs/method.md s.4, which states "
           "w_i(0) = 0 (the paper gives only w_i'); the law without the integral signal (3-5) "
           "keeps w = 0.", default="0.0", constraint=_NUMBER + ', or "holding"', unit="N m"),
        _f("position", "list of 2 numbers", "[low, high] box of q_i over which every bound is "
           "verified; the trajectory must stay in it.", True, constraint="low < high; a bound "
           "beyond a full turn (|q| > 2 pi) is accepted with a warning", unit="rad"),
        _f("velocity", "list of 2 numbers", "[low, high] box of q_i'; the trajectory's "
           "velocity must stay in it.", True, constraint="low < high", unit="rad/s"),
        _f("trajectory", "table", "The desired motion q_di(t) (see below).", True),
    ),
)

_REFERENCE = SchemaTable(
    "reference", "joints[i].reference", "reference",
    "The reference model x_m' = A_m x_m + b_m r with A_m = [[0, 1], [a1, a2]], "
    "b_m = [0, beta_m] (3-1); the gains follow as K_x = [a1, a2] / beta_i (3-2) and "
    "K_b = beta_m / beta_i (3-3). Poles p1, p2 give a1 = -p1 p2, a2 = p1 + p2.",
    (
        _f("a1", "number", "A_m[1, 0].", True, constraint="< 0 (with a2 < 0: A_m Hurwitz)",
           unit="1/s^2"),
        _f("a2", "number", "A_m[1, 1].", True, constraint="< 0", unit="1/s"),
        _f("beta_m", "number", "b_m[1].", True, constraint="> 0"),
    ),
)

_TRAJECTORY = SchemaTable(
    "trajectory", "joints[i].trajectory", "trajectory",
    "A rest-to-rest move from q0 to qf: \"trapezoid\" (constant acceleration, cruise at "
    "v_max, constant deceleration; needs |qf - q0| / duration <= v_max <= 2 |qf - q0| / "
    "duration) or \"quintic\" (zero velocity and acceleration at both ends, peak velocity "
    "1.875 |qf - q0| / duration). After `duration` it holds qf.",
    (
        _f("kind", "string", "The profile.", True, constraint='"trapezoid" or "quintic"'),
        _f("q0", "number", "Start position.", True, constraint=_NUMBER, unit="rad"),
        _f("qf", "number", "Final position.", True, constraint=_NUMBER, unit="rad"),
        _f("duration", "number", "Time of the move.", True, constraint="> 0", unit="s"),
        _f("v_max", "number", "Cruise velocity.", True, constraint="> 0, feasible (see above)",
           unit="rad/s", kinds=("trapezoid",)),
    ),
)

_CLAIMS = SchemaTable(
    "claims", "claims", "[claims]",
    "Numbers a source (a paper, a data sheet) states about this design. dracon does not use "
    "them: `dracon design` computes each one and reports every disagreement as a finding "
    "with the numbers. Joint-wise claims (`K_x`, `K_b`, `P`) are compared with every joint.",
    (
        _f("source", "string", "Who states the numbers (shown with the findings).", default='""'),
        _f("inertia_eigenvalues", "list of 2 numbers", "[min, max] of the eigenvalues of M(q) "
           "over the position box.", constraint="> 0", unit="kg m^2"),
        _f("K_x", "list of 2 numbers", "The feedback gain K_x (3-2) of every joint."),
        _f("K_b", "number", "The feedforward gain K_b (3-3) of every joint.", constraint=_NUMBER),
        _f("P", "2x2 list of lists", "The solution P of (3-4) for every joint."),
        _f("matching", "boolean", "Whether the matching condition sup ||E(q)|| < 1 (2-7a) "
           "holds."),
        _f("accel_time", "number", "Acceleration time of the trapezoidal trajectories.",
           constraint=">= 0", unit="s"),
        _f("acceleration", "number", "Acceleration of the trapezoidal trajectories.",
           constraint=">= 0", unit="rad/s^2"),
        _f("positions_converge", "boolean", "Whether the joint positions converge to the "
           "reference in simulation (checked by `dracon simulate`)."),
        _f("integral_faster", "boolean", "Whether the integral signal (3-13) makes the errors "
           "converge faster (checked by `dracon simulate`)."),
    ),
)

_SIMULATE = SchemaTable(
    "simulate", "simulate", "[simulate]",
    "Settings of `dracon simulate` (its flags override them). Per-joint settings take one "
    "number for every joint or a list of n numbers. The ranges are checked when the "
    "simulation starts (`dracon.simulate.SimOptions`).",
    (
        _f("t_end", "number", "Final time.", default="the longest trajectory's duration + settle",
           constraint="> 0, <= 1e5", unit="s"),
        _f("settle", "number", "Time added after the trajectories when t_end is not given.",
           default="0.0", constraint=">= 0", unit="s"),
        _f("output_step", "number", "Output grid spacing of the continuous runs.",
           default="0.001", constraint="> 0", unit="s"),
        _f("period", "number", "Sampling period of the sampled-data run.", default="0.001",
           constraint="> 0, <= t_end", unit="s"),
        _f("q_offset", "number or list of n numbers", "Added to the plant's initial position "
           "(the reference model starts on the trajectory).", default="0.0", unit="rad"),
        _f("dq_offset", "number or list of n numbers", "Added to the plant's initial velocity.",
           default="0.0", unit="rad/s"),
        _f("payload", "number", "Extra point mass at the tip of the simulated plant (not of "
           "the design).", default="0.0", constraint=">= 0, <= 1e6", unit="kg"),
        _f("mass_scale", "number or list of n numbers", "Factor on each joint body's masses "
           "and inertia in the simulated plant only.", default="1.0", constraint="> 0"),
        _f("rtol", "number", "Relative tolerance of the integrator (CVODES).", default="1e-08",
           constraint="in [1e-14, 1e-2]"),
        _f("atol", "number", "Absolute tolerance of the integrator.", default="1e-10",
           constraint="in (0, 1]"),
        _f("baselines", "boolean", "Also run the PD and computed-torque baselines.",
           default="true"),
        _f("coulomb_eps", "number", "Half-width of the band |q'| < eps in which the simulated "
           "plant's Coulomb friction F_c q'/max(|q'|, eps) is linear (the design and the "
           "verification keep sign(q')); only chains with Coulomb friction use it.",
           default="1e-3", constraint="> 0", unit="rad/s"),
    ),
)

_DRIVE = SchemaTable(
    "drive", "drive", "[drive]",
    "The joint drive as the sampled-data controller sees it (`dracon.design.drive_model`): "
    "encoder quantization, the velocity estimate, a computation delay, torque saturation and "
    "rate limit. Per-joint settings take one value for every joint or a list of n values. "
    "An absent table is the ideal drive.",
    (
        _f("encoder_counts", "integer or list of n integers", "Encoder resolution in counts per "
           "joint revolution: the controller reads q rounded to the nearest count.",
           default="none (exact q)", constraint=">= 1, <= 2^40"),
        _f("velocity", "string", "Velocity the controller reads: \"exact\", \"difference\" "
           "(finite difference of the measured q) or \"filter\" (that difference through a "
           "first-order low-pass).", default="\"exact\""),
        _f("velocity_time_constant", "number", "Time constant of the \"filter\" velocity.",
           default="none", constraint="> 0", unit="s"),
        _f("delay", "integer", "Whole samples between reading the encoder and applying the "
           "torque computed from it.", default="0", constraint=">= 0, <= 1000"),
        _f("torque_limit", "number, list of n numbers or \"effort\"", "Torque saturation per "
           "joint (\"effort\": the robot's effort limits); the plant saturates there.",
           default="none", constraint="> 0", unit="N m"),
        _f("torque_rate_limit", "number or list of n numbers", "Most the applied torque moves "
           "per second.", default="none", constraint="> 0", unit="N m/s"),
    ),
)

SCHEMA = tuple((_DESIGN, _ROBOT, _PLANAR_LINK, _POINT_MASS, _DH_LINK, _JOINT, _REFERENCE,
                _TRAJECTORY, _CLAIMS, _SIMULATE, _DRIVE))
"""tuple of SchemaTable: every table of a design file, in reading order."""

_BY_ID = {t.id: t for t in SCHEMA}


def schema_table(table_id):
    """The :class:`SchemaTable` with this id (``"design"``, ``"robot"``, ...).

    Raises
    ------
    KeyError
        For an unknown id.
    """
    return _BY_ID[table_id]


def keys(table_id, kind=None):
    """frozenset of str: the keys the table allows (for ``kind``: those that apply to it)."""
    return frozenset(f.key for f in _BY_ID[table_id].fields
                     if kind is None or f.kinds is None or kind in f.kinds)


def required_keys(table_id, kind=None):
    """tuple of str: the keys the table must give, in schema order.

    With ``kind`` None only the keys required for every kind; otherwise also
    those required for that kind.
    """
    return tuple(f.key for f in _BY_ID[table_id].fields
                 if f.required and (f.kinds is None or (kind is not None and kind in f.kinds)))
