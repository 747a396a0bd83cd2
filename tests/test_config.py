"""Design-file parsing and validation (design/config.py).

RELIABILITY.md test plan items 1, 2, 4 and 5: code in a file is never run,
names that may reach C or paths are checked, every numeric field rejects
NaN, Inf, huge magnitudes and non-numbers naming the field, and huge or
deeply nested files give a size/depth error. Every invalid input must raise
one DesignError listing all its problems, each starting with the exact key
path of the offending field.
"""

from __future__ import annotations

import copy
import json
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from dracon.design.cases import case_names, case_text, load_case
from dracon.design.config import (
    MAX_FILE_BYTES,
    Claims,
    Design,
    load_design,
    loads_design,
    parse_design,
)
from dracon.design.robot import SerialChain, rot_x, trans
from dracon.design.trajectory import Quintic, Trapezoid
from dracon.errors import DesignError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "yuan-book-1988.toml"


# --------------------------------------------------------------------------
# A tiny TOML writer (inline tables only), so designs can be built as dicts,
# mutated, and still go through tomllib exactly as a user's file does.


def _key(k):
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def tv(v):
    """TOML text of one value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(tv(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {tv(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def dumps(d):
    """TOML text of a design dict (one top-level key per line)."""
    return "".join(f"{_key(k)} = {tv(v)}\n" for k, v in d.items())


_PATH_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _tokens(path):
    return [int(i) if i else k for k, i in _PATH_TOKEN.findall(path)]


def set_in(d, path, value):
    """A deep copy of ``d`` with the field at ``path`` (e.g. "joints[1].Q[0][1]") set."""
    d = copy.deepcopy(d)
    toks = _tokens(path)
    node = d
    for t in toks[:-1]:
        node = node[t]
    node[toks[-1]] = value
    return d


def del_in(d, path):
    d = copy.deepcopy(d)
    toks = _tokens(path)
    node = d
    for t in toks[:-1]:
        node = node[t]
    del node[toks[-1]]
    return d


def problems(design):
    """The problem list of an invalid design (a dict or TOML text)."""
    text = dumps(design) if isinstance(design, dict) else design
    with pytest.raises(DesignError) as info:
        loads_design(text)
    probs = info.value.problems
    assert probs, "a DesignError must list at least one problem"
    assert all(isinstance(p, str) for p in probs)
    return probs


def find(probs, path, *fragments):
    """The problem about exactly ``path`` containing every fragment."""
    hits = [p for p in probs if p.startswith(f"{path}: ") and all(f in p for f in fragments)]
    assert hits, f"no problem '{path}: ...' containing {fragments!r} in {probs!r}"
    return hits[0]


# --------------------------------------------------------------------------
# Valid base designs.


def _joint(alpha, traj):
    return {
        "reference": {"a1": -1.0, "a2": -2.0, "beta_m": 1.0},
        "Q": [[2.0, 0.0], [0.0, 2.0]],
        "rho": 10.0,
        "delta": 1.0,
        "alpha": alpha,
        "position": [-0.1, 1.6],
        "velocity": [-1.0, 1.0],
        "trajectory": traj,
    }


TRAP = {"kind": "trapezoid", "q0": 0.0, "qf": 1.5, "duration": 5.0, "v_max": 0.4}
QUINTIC = {"kind": "quintic", "q0": 0.0, "qf": 1.5, "duration": 5.0}


def planar_design():
    """A custom two-link planar robot, every joint key given per joint."""
    return {
        "name": "planar-test",
        "description": "custom planar arm",
        "robot": {
            "name": "my-arm",
            "kind": "planar",
            "links": [
                {"name": "a", "length": 1.0, "mass": 2.0, "com": 0.5, "inertia": 0.1,
                 "point_masses": [{"position": 1.0, "mass": 3.0}]},
                {"name": "b", "length": 0.8, "mass": 1.5, "com": 0.4, "inertia": 0.08},
            ],
        },
        "gravity": True,
        "beta": [0.01, 0.02],
        "joints": [_joint(20.0, TRAP), _joint(10.0, QUINTIC)],
        "claims": {"source": "test", "K_b": 100.0, "K_x": [-100.0, -200.0],
                   "P": [[3.0, 1.0], [1.0, 1.0]], "inertia_eigenvalues": [1.0, 10.0],
                   "matching": True, "accel_time": 1.25, "acceleration": 0.32},
    }


def dh_design(convention="standard"):
    """A custom two-link DH robot."""
    return {
        "name": "dh-test",
        "robot": {
            "name": "my-dh",
            "kind": "dh",
            "convention": convention,
            "gravity": [0.0, 0.0, -9.81],
            "links": [
                {"name": "j1", "a": 0.0, "alpha": 1.5707963267948966, "d": 0.3, "offset": 0.1,
                 "mass": 2.0, "com": [0.0, 0.0, 0.1],
                 "inertia": [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]]},
                {"name": "j2", "a": 0.5, "alpha": 0.0, "d": 0.0,
                 "mass": 1.0, "com": [0.25, 0.0, 0.0],
                 "inertia": [[0.01, 0.001, 0.0], [0.001, 0.02, 0.0], [0.0, 0.0, 0.025]]},
            ],
        },
        "beta": 0.01,
        "joints": [_joint(20.0, TRAP), _joint(10.0, QUINTIC)],
    }


def yuan_design():
    """The paper's case written as a dict (built-in robot, [defaults])."""
    return {
        "name": "yuan-dict",
        "robot": "yuan-book-1988-arm",
        "gravity": True,
        "beta": 0.001,
        "defaults": {
            "reference": {"a1": -1.0, "a2": -2.0, "beta_m": 1.0},
            "Q": [[2.0, 0.0], [0.0, 2.0]],
            "rho": 1000.0,
            "delta": 5.0,
            "position": [-0.1, 1.6],
            "velocity": [-0.5, 0.5],
            "trajectory": dict(TRAP),
        },
        "joints": [{"alpha": 2000.0}, {"alpha": 1000.0}],
    }


@pytest.mark.parametrize("make", [planar_design, dh_design, lambda: dh_design("modified"), yuan_design])
def test_base_designs_are_valid(make):
    d = loads_design(dumps(make()))
    assert isinstance(d, Design) and d.n == 2


# --------------------------------------------------------------------------
# Valid robots and what they load to.


def test_planar_robot_table_loads_to_serial_chain():
    d = loads_design(dumps(planar_design()))
    r = d.robot
    assert isinstance(r, SerialChain)
    assert r.n == 2 and r.joint_names == ("a", "b") and r.name == "my-arm"
    np.testing.assert_array_equal(r.gravity, [0.0, -9.81, 0.0])  # planar default
    # Link a's body = rod (2 kg at 0.5 m) + point mass (3 kg at 1.0 m): exact composite.
    body = r.joints[0].body
    assert body.mass == pytest.approx(5.0, rel=1e-15)
    assert body.com[0] + 1.0 == pytest.approx((2.0 * 0.5 + 3.0 * 1.0) / 5.0, rel=1e-15)
    assert [j.name for j in d.joints] == ["a", "b"]  # joint names default to the links'
    np.testing.assert_array_equal(d.beta, [0.01, 0.02])
    assert isinstance(d.joints[0].trajectory, Trapezoid)
    assert isinstance(d.joints[1].trajectory, Quintic)
    assert d.claims == Claims(source="test", inertia_eigenvalues=(1.0, 10.0), K_x=(-100.0, -200.0),
                              K_b=100.0, P=((3.0, 1.0), (1.0, 1.0)), matching=True,
                              accel_time=1.25, acceleration=0.32)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_dh_robot_table_loads_to_serial_chain(convention):
    raw = dh_design(convention)
    d = loads_design(dumps(raw))
    r = d.robot
    assert isinstance(r, SerialChain) and r.n == 2 and r.joint_names == ("j1", "j2")
    np.testing.assert_array_equal(r.gravity, [0.0, 0.0, -9.81])
    np.testing.assert_array_equal(d.beta, [0.01, 0.01])  # a scalar beta applies to every joint
    for j, lk in zip(r.joints, raw["robot"]["links"]):
        assert j.body.mass == lk["mass"]
        np.testing.assert_array_equal(j.body.com, lk["com"])
        np.testing.assert_array_equal(j.body.inertia, lk["inertia"])
        assert j.offset == lk.get("offset", 0.0)
        # The convention decides where the fixed transforms go (robot.py docstring).
        a, al, dd = lk["a"], lk["alpha"], lk["d"]
        if convention == "standard":
            np.testing.assert_allclose(j.origin, np.eye(4), atol=0)
            np.testing.assert_allclose(j.post, trans(0, 0, dd) @ trans(a, 0, 0) @ rot_x(al), atol=1e-15)
        else:
            np.testing.assert_allclose(j.origin, rot_x(al) @ trans(a, 0, 0), atol=1e-15)
            np.testing.assert_allclose(j.post, trans(0, 0, dd), atol=1e-15)


@pytest.mark.parametrize("make", [planar_design, dh_design, yuan_design])
def test_gravity_false_zeroes_gravity_vector(make):
    on = loads_design(dumps(make()))
    assert on.gravity is True and np.linalg.norm(on.robot.gravity) == pytest.approx(9.81, rel=1e-15)
    off = loads_design(dumps(set_in(make(), "gravity", False)))
    assert off.gravity is False
    np.testing.assert_array_equal(off.robot.gravity, np.zeros(3))
    assert off.robot.n == on.robot.n


def test_builtin_robot_names_load():
    for name, n in [("pendulum", 1), ("yuan-book-1988-arm", 2), ("planar-3-link", 3)]:
        d = yuan_design()
        d["robot"] = name
        d["joints"] = [{"alpha": 1.0}] * n
        design = loads_design(dumps(d))
        assert design.robot.n == n and design.n == n


# --------------------------------------------------------------------------
# [defaults]


def test_defaults_applied_and_overridden_per_joint():
    raw = yuan_design()
    raw["joints"][1].update(rho=5.0, delta=0.5, Q=[[1.0, 0.0], [0.0, 3.0]], name="elbow2",
                            trajectory={"kind": "quintic", "q0": 0.0, "qf": 1.0, "duration": 4.0})
    d = loads_design(dumps(raw))
    j0, j1 = d.joints
    assert (j0.rho, j0.delta, j0.alpha) == (1000.0, 5.0, 2000.0)
    assert (j1.rho, j1.delta, j1.alpha) == (5.0, 0.5, 1000.0)
    np.testing.assert_array_equal(j0.Q, [[2.0, 0.0], [0.0, 2.0]])
    np.testing.assert_array_equal(j1.Q, [[1.0, 0.0], [0.0, 3.0]])
    assert j0.trajectory == Trapezoid(0.0, 1.5, 5.0, 0.4)
    assert j1.trajectory == Quintic(0.0, 1.0, 4.0)
    assert j0.name == "shoulder" and j1.name == "elbow2"
    for j in (j0, j1):
        np.testing.assert_array_equal(j.position, [-0.1, 1.6])
        np.testing.assert_array_equal(j.velocity, [-0.5, 0.5])
        assert (j.reference.a1, j.reference.a2, j.reference.beta_m) == (-1.0, -2.0, 1.0)


def test_defaults_problems_name_the_defaults_path_and_overrides_the_joint_path():
    raw = set_in(yuan_design(), "defaults.delta", -1.0)
    raw = set_in(raw, "joints[1].rho", 0.0)
    probs = problems(raw)
    find(probs, "defaults.delta", "must be > 0", "got -1")
    find(probs, "joints[1].rho", "must be > 0", "got 0")
    assert not any(p.startswith("defaults.rho") for p in probs)


def test_defaults_must_be_a_table_of_joint_keys():
    find(problems(set_in(yuan_design(), "defaults.name", "x")), "defaults.name", "unknown key")
    find(problems(set_in(yuan_design(), "defaults.rh0", 1.0)), "defaults.rh0", "unknown key")
    find(problems(set_in(yuan_design(), "defaults", 5)), "defaults", "must be a table", "got 5")


def test_an_unknown_key_is_named_short_and_escaped():
    # A bare key of up to 60 characters as it is; a longer one by its first characters and its
    # length (the message does not grow with it); a quoted one with a control character by its
    # repr (no escape code reaches the terminal).
    raw = yuan_design()
    raw["defaults"]["k" * 100000] = 1.0
    (p,) = [p for p in problems(raw) if "unknown key" in p]
    assert p.startswith("defaults.'kkkk") and "(100000 characters): unknown key" in p and len(p) < 300
    raw = yuan_design()
    raw["defaults"]["\x1b[31mred"] = 1.0
    (p,) = [p for p in problems(raw) if "unknown key" in p]
    assert p.startswith("defaults.'\\x1b[31mred': unknown key") and "\x1b" not in p


JOINT_KEYS = ["reference", "Q", "rho", "delta", "alpha", "position", "velocity", "trajectory"]


@pytest.mark.parametrize("key", [k for k in JOINT_KEYS if k != "alpha"])
def test_missing_joint_key_not_supplied_by_defaults(key):
    probs = problems(del_in(yuan_design(), f"defaults.{key}"))
    for i in (0, 1):
        find(probs, f"joints[{i}].{key}", "missing (and no [defaults] entry)")


def test_missing_alpha_not_supplied_by_defaults():
    # The paper's case gives alpha per joint only.
    probs = problems(del_in(yuan_design(), "joints[1].alpha"))
    assert probs == ["joints[1].alpha: missing (and no [defaults] entry)"]


@pytest.mark.parametrize("key", JOINT_KEYS)
def test_missing_joint_key_without_defaults(key):
    probs = problems(del_in(planar_design(), f"joints[1].{key}"))
    find(probs, f"joints[1].{key}", "missing")


# --------------------------------------------------------------------------
# Required keys, joint count, robot names.


@pytest.mark.parametrize("key", ["name", "robot", "joints"])
def test_missing_top_level_key(key):
    find(problems(del_in(planar_design(), key)), key, "missing")


@pytest.mark.parametrize("key", ["name", "kind", "links"])
def test_missing_robot_key(key):
    find(problems(del_in(planar_design(), f"robot.{key}")), f"robot.{key}", "missing")


@pytest.mark.parametrize("key", ["name", "length", "mass", "com", "inertia"])
def test_missing_planar_link_key(key):
    find(problems(del_in(planar_design(), f"robot.links[1].{key}")), f"robot.links[1].{key}", "missing")


@pytest.mark.parametrize("key", ["name", "a", "alpha", "d", "mass", "com", "inertia"])
def test_missing_dh_link_key(key):
    find(problems(del_in(dh_design(), f"robot.links[0].{key}")), f"robot.links[0].{key}", "missing")


@pytest.mark.parametrize("key", ["a1", "a2", "beta_m"])
def test_missing_reference_key(key):
    find(problems(del_in(planar_design(), f"joints[0].reference.{key}")), f"joints[0].reference.{key}", "missing")


@pytest.mark.parametrize("n", [1, 3])
def test_joint_count_must_match_builtin_robot(n):
    raw = yuan_design()
    raw["joints"] = [{"alpha": 1.0}] * n
    find(problems(raw), "joints", "'yuan-book-1988-arm' has 2 joints", f"gives {n}")


def test_joint_count_must_match_robot_table():
    raw = planar_design()
    raw["joints"].append(_joint(1.0, QUINTIC))
    find(problems(raw), "joints", "'my-arm' has 2 joints", "gives 3")


@pytest.mark.parametrize("value", [[], {}])
def test_joints_must_be_non_empty_list(value):
    find(problems(set_in(planar_design(), "joints", value)), "joints", "must be a non-empty list")


@pytest.mark.parametrize("name", ["puma", "yuan-book-1988", "PENDULUM", "", "__import__('os')"])
def test_unknown_builtin_robot(name):
    p = find(problems(set_in(yuan_design(), "robot", name)), "robot", "unknown built-in model")
    assert repr(name) in p


def test_robot_kind_and_convention():
    find(problems(set_in(planar_design(), "robot.kind", "sdf")), "robot.kind", "'sdf'")
    # kind = "urdf" takes its links from the file (tests/test_urdf.py)
    find(problems(set_in(planar_design(), "robot.kind", "urdf")), "robot.links", "not for kind = 'urdf'")
    find(problems(set_in(dh_design(), "robot.convention", "craig")), "robot.convention", "'craig'")
    find(problems(set_in(planar_design(), "robot.convention", "standard")), "robot.convention", "only for kind = 'dh'")


def test_duplicate_link_names():
    find(problems(set_in(planar_design(), "robot.links[1].name", "a")), "robot.links", "duplicate link name 'a'")


# --------------------------------------------------------------------------
# Unknown keys: a typo must not be ignored.


@pytest.mark.parametrize(
    "make, path",
    [
        (planar_design, "nmae"),
        (planar_design, "gravty"),
        (planar_design, "robot.grvity"),
        (planar_design, "robot.links[1].masss"),
        (planar_design, "robot.links[0].point_masses[0].mas"),
        (dh_design, "robot.links[0].offfset"),
        (planar_design, "joints[0].rh0"),
        (planar_design, "joints[1].beta"),
        (planar_design, "joints[0].reference.a3"),
        (planar_design, "joints[1].trajectory.vmax"),
        (planar_design, "joints[0].trajectory.v_max_"),
        (planar_design, "claims.K_y"),
        (yuan_design, "defaults.alpah"),
    ],
)
def test_unknown_key_is_an_error(make, path):
    p = find(problems(set_in(make(), path, 1.0)), path, "unknown key")
    assert "allowed:" in p


def test_unknown_key_with_code_in_its_name(tmp_path):
    marker = tmp_path / "PWNED_key"
    key = f"__import__('os').system('touch {marker}')"
    raw = planar_design()
    raw[key] = 1
    probs = problems(raw)
    # Named by its repr, shortened (it is longer than 60 characters).
    find(probs, f"{repr(key)[:57]}... ({len(key)} characters)", "unknown key")
    assert not marker.exists()


# --------------------------------------------------------------------------
# Numeric fields: NaN, Inf, magnitude, wrong types.

NUMERIC_FIELDS = [
    (planar_design, "robot.links[0].length"),
    (planar_design, "robot.links[1].mass"),
    (planar_design, "robot.links[0].com"),
    (planar_design, "robot.links[1].inertia"),
    (planar_design, "robot.links[0].point_masses[0].position"),
    (planar_design, "robot.links[0].point_masses[0].mass"),
    (dh_design, "robot.gravity[2]"),
    (dh_design, "robot.links[1].a"),
    (dh_design, "robot.links[0].alpha"),
    (dh_design, "robot.links[0].d"),
    (dh_design, "robot.links[0].offset"),
    (dh_design, "robot.links[1].mass"),
    (dh_design, "robot.links[1].com[2]"),
    (dh_design, "robot.links[1].inertia[1][1]"),
    (dh_design, "robot.links[0].inertia[0][2]"),
    (planar_design, "beta[1]"),
    (dh_design, "beta"),
    (planar_design, "joints[0].reference.a1"),
    (planar_design, "joints[1].reference.a2"),
    (planar_design, "joints[0].reference.beta_m"),
    (planar_design, "joints[1].Q[0][1]"),
    (planar_design, "joints[0].Q[1][1]"),
    (planar_design, "joints[0].rho"),
    (planar_design, "joints[1].delta"),
    (planar_design, "joints[0].alpha"),
    (planar_design, "joints[0].position[0]"),
    (planar_design, "joints[1].position[1]"),
    (planar_design, "joints[0].velocity[1]"),
    (planar_design, "joints[0].trajectory.q0"),
    (planar_design, "joints[0].trajectory.qf"),
    (planar_design, "joints[0].trajectory.duration"),
    (planar_design, "joints[0].trajectory.v_max"),
    (planar_design, "joints[1].trajectory.duration"),
    (yuan_design, "defaults.rho"),
    (yuan_design, "defaults.reference.a1"),
    (yuan_design, "defaults.Q[0][0]"),
    (yuan_design, "defaults.trajectory.v_max"),
    (yuan_design, "joints[1].alpha"),
    (planar_design, "claims.K_b"),
    (planar_design, "claims.K_x[0]"),
    (planar_design, "claims.P[1][0]"),
    (planar_design, "claims.inertia_eigenvalues[1]"),
    (planar_design, "claims.accel_time"),
    (planar_design, "claims.acceleration"),
]

BAD_NUMBERS = [
    (math.nan, "must be finite, got nan"),
    (math.inf, "must be finite, got inf"),
    (-math.inf, "must be finite, got -inf"),
    (1e308, "magnitude must be <= 1e12, got 1e+308"),
    (-1e308, "magnitude must be <= 1e12, got -1e+308"),
    (1e13, "magnitude must be <= 1e12, got 1e+13"),
]


@pytest.mark.parametrize("make, path", NUMERIC_FIELDS, ids=[f"{m.__name__}:{p}" for m, p in NUMERIC_FIELDS])
@pytest.mark.parametrize("value, message", BAD_NUMBERS, ids=["nan", "inf", "-inf", "1e308", "-1e308", "1e13"])
def test_non_finite_or_huge_number_names_the_field(make, path, value, message):
    probs = problems(set_in(make(), path, value))
    find(probs, path, message)


def test_toml_nan_and_inf_literals_exactly():
    # Written by hand, not by the helper: every TOML spelling of NaN and Inf.
    base = EXAMPLE.read_text(encoding="utf-8")
    for lit in ("nan", "+nan", "-nan", "inf", "+inf", "-inf"):
        probs = problems(base.replace("rho = 1000.0", f"rho = {lit}"))
        find(probs, "defaults.rho", "must be finite")


@pytest.mark.parametrize("path", ["joints[0].rho", "joints[1].trajectory.q0", "robot.links[1].mass",
                                  "claims.K_b", "beta", "joints[0].Q[0][0]"])
@pytest.mark.parametrize(
    "value",
    ["3", "1e3", "nan", "__import__('os')", [1.0], [], True, False, {"value": 1.0}],
    ids=["str", "str-exp", "str-nan", "code", "list", "empty-list", "true", "false", "table"],
)
def test_wrong_type_where_number(path, value):
    probs = problems(set_in(planar_design(), path, value))
    if path == "beta" and isinstance(value, (str, list)):
        # beta also accepts a per-joint list and the string "optimal".
        p = find(probs, path)
    else:
        p = find(probs, path, "must be a number")
    if isinstance(value, str):
        assert repr(value) in p


@pytest.mark.parametrize(
    "path, value, fragment",
    [
        ("joints[0].position", {"lo": 0.0, "hi": 1.0}, "must be a list of numbers"),
        ("joints[1].velocity", 1.0, "must be a list of numbers"),
        ("joints[0].position", [0.0], "must have 2 entries, got 1"),
        ("joints[0].velocity", [0.0, 1.0, 2.0], "must have 2 entries, got 3"),
        ("joints[0].Q", {"a": 1.0}, "must be a 2x2 list of lists"),
        ("joints[1].Q", [[2.0, 0.0]], "must be a 2x2 list of lists"),
        ("robot.links", {"name": "a"}, "must be a non-empty list of tables"),
        ("robot.links", [], "must be a non-empty list of tables"),
        ("robot.links[0].point_masses", {"position": 1.0, "mass": 1.0}, "must be a list of tables"),
        ("robot.gravity", {"x": 0.0}, "must be a list of numbers"),
        ("robot.gravity", [0.0, -9.81], "must have 3 entries, got 2"),
        ("joints", {"a": 1}, "must be a non-empty list of tables"),
        ("joints[0]", [1.0], "must be a table"),
        ("joints[0].reference", [-1.0, -2.0, 1.0], "must be a table"),
        ("joints[0].trajectory", [0.0, 1.5], "must be a table"),
        ("claims", [1.0], "must be a table"),
        ("claims.K_x", {"a": 1.0}, "must be a list of numbers"),
        ("claims.P", [1.0], "must be a 2x2 list of lists"),
        ("claims.matching", "yes", "must be true or false"),
        ("claims.source", 3, "must be a string"),
        ("gravity", "yes", "must be true or false"),
        ("gravity", 1, "must be true or false"),
        ("robot", 5, "must be a table"),
        ("robot.source", 5, "must be a string"),
        ("description", 5, "must be a string"),
    ],
)
def test_wrong_type_where_list_or_table(path, value, fragment):
    find(problems(set_in(planar_design(), path, value)), path, fragment)


def test_matrix_rows_must_be_lists():
    find(problems(set_in(planar_design(), "joints[0].Q", [2.0, 2.0])), "joints[0].Q[0]", "must be a list of numbers, got 2.0")
    find(problems(set_in(planar_design(), "joints[1].Q", [[2.0, 0.0], [0.0]])), "joints[1].Q[1]", "must have 2 entries, got 1")


def test_dh_com_must_be_a_3_vector():
    find(problems(set_in(dh_design(), "robot.links[0].com", 0.1)), "robot.links[0].com", "must be a list")
    find(problems(set_in(dh_design(), "robot.links[0].com", [0.1, 0.0])), "robot.links[0].com", "must have 3 entries")


def test_description_length_limit():
    find(problems(set_in(planar_design(), "description", "x" * 4001)), "description", "at most 4000")
    assert loads_design(dumps(set_in(planar_design(), "description", "x" * 4000))).description == "x" * 4000


# --------------------------------------------------------------------------
# Physical parameters.


@pytest.mark.parametrize("make", [planar_design, dh_design])
@pytest.mark.parametrize("mass, shown", [(-3, "-3"), (0, "0"), (-0.5, "-0.5"), (0.0, "0")])
def test_mass_must_be_positive(make, mass, shown):
    probs = problems(set_in(make(), "robot.links[1].mass", mass))
    assert f"robot.links[1].mass: must be > 0, got {shown}" in probs


def test_point_mass_must_be_positive():
    find(problems(set_in(planar_design(), "robot.links[0].point_masses[0].mass", -1.0)),
         "robot.links[0].point_masses[0].mass", "must be > 0, got -1")


def test_planar_length_must_be_positive():
    find(problems(set_in(planar_design(), "robot.links[0].length", 0.0)), "robot.links[0].length", "must be > 0, got 0")


def test_planar_negative_inertia():
    find(problems(set_in(planar_design(), "robot.links[1].inertia", -0.08)),
         "robot.links[1].inertia", "must be >= 0, got -0.08")
    # Zero is allowed: a point mass has no inertia about its centre.
    loads_design(dumps(set_in(planar_design(), "robot.links[1].inertia", 0.0)))


@pytest.mark.parametrize(
    "inertia, fragment",
    [
        ([[-0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]], "must be positive definite"),  # negative moment
        ([[0.1, 0.2, 0.0], [0.2, 0.1, 0.0], [0.0, 0.0, 0.15]], "must be positive definite"),  # eigenvalue -0.1
        ([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], "must be positive definite"),
        ([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.0]], "must be positive definite"),  # singular
        ([[0.1, 0.01, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.15]], "must be symmetric"),
        ([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.3]], "violate the triangle inequality"),
        ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.1]], "violate the triangle inequality"),
        ([[0.1, 0.0], [0.0, 0.1]], "must be a 3x3 list of lists"),
    ],
)
def test_dh_inertia_tensor_must_be_physical(inertia, fragment):
    find(problems(set_in(dh_design(), "robot.links[1].inertia", inertia)), "robot.links[1].inertia", fragment)


def test_dh_inertia_on_the_triangle_boundary_is_accepted():
    # A thin disc: I_zz = I_xx + I_yy exactly (limit of the triangle inequality).
    d = loads_design(dumps(set_in(dh_design(), "robot.links[1].inertia",
                                  [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])))
    np.testing.assert_array_equal(d.robot.joints[1].body.inertia, np.diag([1.0, 1.0, 2.0]))


# --------------------------------------------------------------------------
# Reference model, Q, rho, delta, alpha, beta.


@pytest.mark.parametrize("a1, a2", [(0.0, -2.0), (1.0, -2.0), (-1.0, 0.0), (-1.0, 0.5), (2.0, 3.0)])
def test_unstable_reference_model(a1, a2):
    raw = set_in(planar_design(), "joints[1].reference", {"a1": a1, "a2": a2, "beta_m": 1.0})
    find(problems(raw), "joints[1].reference", "not stable", f"[{a1:g}, {a2:g}]")


def test_unstable_reference_model_in_defaults():
    find(problems(set_in(yuan_design(), "defaults.reference.a2", 1.0)), "defaults.reference", "not stable")


@pytest.mark.parametrize("bm", [0.0, -1.0])
def test_reference_beta_m_must_be_positive(bm):
    find(problems(set_in(planar_design(), "joints[0].reference.beta_m", bm)), "joints[0].reference.beta_m", "must be > 0")


@pytest.mark.parametrize(
    "Q, fragment",
    [
        ([[1.0, 2.0], [2.0, 1.0]], "must be positive definite"),
        ([[0.0, 0.0], [0.0, 0.0]], "must be positive definite"),
        ([[1.0, 0.0], [0.0, 0.0]], "must be positive definite"),
        ([[-2.0, 0.0], [0.0, -2.0]], "must be positive definite"),
        ([[2.0, 1.0], [0.0, 2.0]], "must be symmetric"),
        ([[2.0, 0.0], [1e-6, 2.0]], "must be symmetric"),
    ],
)
def test_Q_must_be_symmetric_positive_definite(Q, fragment):
    find(problems(set_in(planar_design(), "joints[0].Q", Q)), "joints[0].Q", fragment)


@pytest.mark.parametrize("key", ["rho", "delta", "alpha"])
@pytest.mark.parametrize("value, shown", [(0.0, "0"), (-1.0, "-1"), (0, "0"), (-1e-300, "-1e-300")])
def test_rho_delta_alpha_must_be_positive(key, value, shown):
    probs = problems(set_in(planar_design(), f"joints[1].{key}", value))
    assert f"joints[1].{key}: must be > 0, got {shown}" in probs


@pytest.mark.parametrize("value, path, shown", [(0.0, "beta", "0"), (-0.001, "beta", "-0.001"),
                                                ([0.01, 0.0], "beta[1]", "0"), ([-1.0, 0.01], "beta[0]", "-1")])
def test_beta_must_be_positive(value, path, shown):
    assert f"{path}: must be > 0, got {shown}" in problems(set_in(planar_design(), "beta", value))


@pytest.mark.parametrize("value", [[0.01], [0.01, 0.01, 0.01], []])
def test_beta_list_of_wrong_length(value):
    find(problems(set_in(planar_design(), "beta", value)), "beta", f"must have 2 entries, got {len(value)}")


@pytest.mark.parametrize("value", ["foo", "Optimal", ""])
def test_beta_string_must_be_optimal(value):
    find(problems(set_in(planar_design(), "beta", value)), "beta", '"optimal"', repr(value))


def test_beta_optimal_and_default():
    assert loads_design(dumps(set_in(planar_design(), "beta", "optimal"))).beta == "optimal"
    assert loads_design(dumps(del_in(planar_design(), "beta"))).beta == "optimal"


def test_claims_positivity():
    find(problems(set_in(planar_design(), "claims.inertia_eigenvalues", [0.0, 1.0])),
         "claims.inertia_eigenvalues[0]", "must be > 0")
    find(problems(set_in(planar_design(), "claims.accel_time", -1.0)), "claims.accel_time", "must be >= 0")


# --------------------------------------------------------------------------
# Trajectories and workspace boxes.


def _trap(**kw):
    return {**TRAP, **kw}


@pytest.mark.parametrize(
    "traj, key, fragments",
    [
        (_trap(v_max=0.2), "v_max", ("0.3 <= v_max <= 0.6", "got 0.2", "infeasible")),  # too slow
        (_trap(v_max=0.7), "v_max", ("0.3 <= v_max <= 0.6", "got 0.7", "infeasible")),  # too fast
        (_trap(v_max=0.0), "v_max", ("must be > 0", "infeasible")),
        (_trap(v_max=-0.4), "v_max", ("must be > 0", "infeasible")),
        (_trap(duration=0.0), "duration", ("must be > 0", "infeasible")),
        (_trap(duration=-5.0), "duration", ("must be > 0", "infeasible")),
        ({**QUINTIC, "duration": 0.0}, "duration", ("must be > 0", "infeasible")),
        ({**QUINTIC, "duration": -1.0}, "duration", ("must be > 0", "infeasible")),
        (_trap(kind="cubic"), "kind", ("must be 'trapezoid' or 'quintic'", "'cubic'")),
        (_trap(kind="Trapezoid"), "kind", ("'Trapezoid'",)),
        ({k: v for k, v in TRAP.items() if k != "kind"}, "kind", ("got None",)),
        ({k: v for k, v in TRAP.items() if k != "v_max"}, "v_max", ("missing",)),
        ({k: v for k, v in QUINTIC.items() if k != "qf"}, "qf", ("missing",)),
        ({**QUINTIC, "v_max": 0.4}, "v_max", ("unknown key",)),
    ],
)
def test_infeasible_or_invalid_trajectory(traj, key, fragments):
    find(problems(set_in(planar_design(), "joints[0].trajectory", traj)), f"joints[0].trajectory.{key}", *fragments)


def test_trapezoid_limits_are_feasible():
    # |qf - q0| / T <= v_max <= 2 |qf - q0| / T, both ends included (the upper one is a triangle).
    for v in (0.3, 0.6):
        d = loads_design(dumps(set_in(planar_design(), "joints[0].trajectory", _trap(v_max=v))))
        assert d.joints[0].trajectory.v_max == v


def test_paper_trapezoid_ramp():
    # 0 -> 1.5 rad in 5 s, cruise 0.4 rad/s: t_a = 5 - 1.5/0.4 = 1.25 s, a = 0.4/1.25 = 0.32 (docs/method.md s.7).
    tr = loads_design(dumps(planar_design())).joints[0].trajectory
    assert tr.accel_time == pytest.approx(1.25, rel=1e-12)
    assert tr.acceleration == pytest.approx(0.32, rel=1e-12)


@pytest.mark.parametrize(
    "traj, box",
    [
        (_trap(qf=2.0, v_max=0.6), "position"),  # ends above the box [-0.1, 1.6]
        (_trap(q0=-0.5, qf=1.0), "position"),  # starts below it
        ({**QUINTIC, "q0": 1.6, "qf": -0.2}, "position"),
        ({**QUINTIC, "duration": 1.0}, "velocity"),  # peak 1.875 * 1.5 / 1 > 1
        (_trap(duration=1.0, v_max=1.6), "velocity"),
    ],
)
def test_trajectory_leaving_the_box(traj, box):
    p = find(problems(set_in(planar_design(), "joints[0].trajectory", traj)), "joints[0].trajectory",
             f"leaves the {box} box")
    assert ("[-0.1, 1.6]" if box == "position" else "[-1.0, 1.0]") in p


def test_trajectory_from_defaults_leaving_a_joint_box():
    find(problems(set_in(yuan_design(), "joints[1].velocity", [-0.1, 0.1])), "defaults.trajectory",
         "leaves the velocity box [-0.1, 0.1]")


@pytest.mark.parametrize("box", ["position", "velocity"])
@pytest.mark.parametrize("value", [[1.0, 1.0], [2.0, 1.0], [0.0, 0.0], [1.0, -1.0]])
def test_inverted_or_empty_box(box, value):
    find(problems(set_in(planar_design(), f"joints[1].{box}", value)), f"joints[1].{box}",
         "low < high", f"got {value}")


# --------------------------------------------------------------------------
# Names (RELIABILITY.md item 2).

BAD_NAMES = [
    'y);system("id");',
    "int",
    "main",
    "double",
    "return",
    "errno",
    "def",  # a Python keyword
    "a__b",
    "__init",
    "_x",
    "1abc",
    "ñame",
    "x" * 40,
    "x" * 33,
    "__import__('os')",
    "os.system",
    "a b",
    "a-b",
    "",
    "$(id)",
    "<script>",
    "lambda: 0",
]


@pytest.mark.parametrize("field", ["joints[0].name", "joints[1].name", "robot.links[0].name", "robot.links[1].name"])
@pytest.mark.parametrize("name", BAD_NAMES, ids=range(len(BAD_NAMES)))
def test_bad_identifier_names_rejected(field, name):
    p = find(problems(set_in(planar_design(), field, name)), field, "must be an identifier")
    assert repr(name) in p


@pytest.mark.parametrize("field", ["joints[0].name", "robot.links[1].name"])
def test_name_must_be_a_string(field):
    find(problems(set_in(planar_design(), field, 7)), field, "must be a string, got 7")


@pytest.mark.parametrize("field", ["joints[0].name", "robot.links[0].name"])
def test_good_identifier_names_accepted(field):
    for name in ["x", "J1", "shoulder_pitch", "a" * 32, "A_1_b"]:
        d = loads_design(dumps(set_in(planar_design(), field, name)))
        assert name in [j.name for j in d.joints] or name in d.robot.joint_names


@pytest.mark.parametrize("field", ["name", "robot.name"])
@pytest.mark.parametrize("name", ['y);system("id");', "ñame", "__import__('os')", "../x", "/etc/x",
                                  "a/b", "-x", ".x", "", "x" * 65, "a b"])
def test_bad_design_and_robot_names_rejected(field, name):
    p = find(problems(set_in(planar_design(), field, name)), field, "must be a name")
    assert repr(name)[:50] in p  # long values are shown truncated


@pytest.mark.parametrize("field", ["name", "robot.name"])
def test_design_and_robot_name_must_be_a_string(field):
    find(problems(set_in(planar_design(), field, 3)), field, "got 3")


@pytest.mark.parametrize(
    "path",
    ["joints[0].rho", "joints[0].Q[0][0]", "robot.links[0].mass", "joints[1].trajectory.qf", "claims.K_b"],
)
def test_code_as_a_number_value_rejected(path, tmp_path):
    marker = tmp_path / "PWNED_num"
    code = f"__import__('os').system('touch {marker}')"
    p = find(problems(set_in(planar_design(), path, code)), path, "must be a number")
    assert repr(code)[:40] in p
    assert not marker.exists()


# --------------------------------------------------------------------------
# No code from a file is ever executed (RELIABILITY.md item 1).


def _payloads(marker):
    return [
        f"__import__('os').system('touch {marker}')",
        f"lambda: __import__('os').system('touch {marker}')",
        f"(lambda: __import__('os').system('touch {marker}'))()",
        f"exec(\"__import__('os').system('touch {marker}')\")",
        f"os.system('touch {marker}')",
        f"{{{{ cycler.__init__.__globals__.os.system('touch {marker}') }}}}",
        f"$(touch {marker})",
    ]


def _every_string_field(design, payload):
    """``design`` with every string field (and every number field) set to ``payload``."""
    out = copy.deepcopy(design)

    def walk(node):
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in list(items):
            if isinstance(v, (dict, list)):
                walk(v)
            elif isinstance(v, (str, int, float)):
                node[k] = payload

    walk(out)
    return out


@pytest.mark.parametrize("make", [planar_design, dh_design, yuan_design])
@pytest.mark.parametrize("which", range(7))
def test_payload_in_every_field_is_rejected_and_not_executed(make, which, tmp_path):
    marker = tmp_path / "PWNED_x"
    payload = _payloads(marker)[which]
    raw = _every_string_field(make(), payload)
    path = tmp_path / "evil.toml"
    path.write_text(dumps(raw), encoding="utf-8")
    with pytest.raises(DesignError) as info:
        load_design(path)
    probs = info.value.problems
    for field in ("name",) + (("robot.name", "robot.kind") if make is not yuan_design else ("robot",)):
        find(probs, field)
    assert not marker.exists()


def test_payload_in_free_text_fields_is_kept_verbatim_not_run(tmp_path):
    marker = tmp_path / "PWNED_text"
    payload = f"__import__('os').system('touch {marker}')"
    raw = planar_design()
    raw["description"] = payload
    raw["robot"]["source"] = payload
    raw["claims"]["source"] = payload
    d = loads_design(dumps(raw))
    assert d.description == payload and d.robot.source == payload and d.claims.source == payload
    assert not marker.exists()


# --------------------------------------------------------------------------
# Every problem at once.


def test_five_distinct_errors_reported_together():
    raw = planar_design()
    raw = set_in(raw, "robot.links[1].mass", -3)
    raw = set_in(raw, "joints[0].delta", 0.0)
    raw = set_in(raw, "joints[1].Q", [[2.0, 1.0], [0.0, 2.0]])
    raw = set_in(raw, "beta", "foo")
    raw = set_in(raw, "claims.K_z", 1.0)
    with pytest.raises(DesignError) as info:
        loads_design(dumps(raw), "five.toml")
    probs = info.value.problems
    find(probs, "robot.links[1].mass", "must be > 0, got -3")
    find(probs, "joints[0].delta", "must be > 0, got 0")
    find(probs, "joints[1].Q", "must be symmetric")
    find(probs, "beta", "'foo'")
    find(probs, "claims.K_z", "unknown key")
    assert len(probs) == 5, probs
    msg = str(info.value)
    assert "five.toml" in msg and "5 problem(s)" in msg
    assert all(f"  - {p}" in msg for p in probs)
    assert info.value.source == "five.toml"


def test_errors_in_robot_and_joints_and_claims_all_reported():
    raw = dh_design()
    raw = set_in(raw, "robot.links[0].inertia", [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.3]])
    raw = set_in(raw, "robot.links[1].com[0]", math.nan)
    raw = set_in(raw, "joints[0].position", [2.0, 1.0])
    raw = set_in(raw, "joints[1].reference.a1", 1.0)
    raw = set_in(raw, "joints[1].trajectory.duration", -1.0)
    raw = set_in(raw, "gravity", "no")
    probs = problems(raw)
    for path in ("robot.links[0].inertia", "robot.links[1].com[0]", "joints[0].position",
                 "joints[1].reference", "joints[1].trajectory.duration", "gravity"):
        find(probs, path)


# --------------------------------------------------------------------------
# Files: missing, directories, malformed, encodings, size and depth limits.


def test_valid_file_loads(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text(dumps(planar_design()), encoding="utf-8")
    d = load_design(p)
    assert d.source == str(p) and d.name == "planar-test"
    assert load_design(str(p)).name == "planar-test"


def test_missing_file(tmp_path):
    p = tmp_path / "nope.toml"
    with pytest.raises(DesignError) as info:
        load_design(p)
    assert info.value.problems == ["<file>: cannot read: No such file or directory"]
    assert str(p) in str(info.value)


def test_directory(tmp_path):
    with pytest.raises(DesignError) as info:
        load_design(tmp_path)
    assert info.value.problems == ["<file>: not a regular file"]


@pytest.mark.parametrize(
    "text",
    [
        'name = "x',
        "name = \n",
        "[joints\n",
        'name = "a"\nname = "b"\n',  # duplicate key
        "x = 1 2\n",
        "= 1\n",
        "a = [1, 2\n",
        "a = {b = 1\n",
        "a = \x00\n",
    ],
)
def test_malformed_toml(text, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(DesignError) as info:
        load_design(p)
    assert len(info.value.problems) == 1
    assert info.value.problems[0].startswith("<file>: malformed TOML")


@pytest.mark.parametrize("data", [b"name = \"\xff\xfe\"\n", b"\xc3\x28 = 1\n", b"\xef\xbb", "name = 'é'".encode("latin-1")])
def test_non_utf8_bytes(data, tmp_path):
    p = tmp_path / "latin.toml"
    p.write_bytes(data)
    with pytest.raises(DesignError) as info:
        load_design(p)
    assert len(info.value.problems) == 1
    assert info.value.problems[0].startswith("<file>: not UTF-8")


def test_file_larger_than_1_mib(tmp_path):
    assert MAX_FILE_BYTES == 1 << 20
    p = tmp_path / "big.toml"
    body = EXAMPLE.read_bytes()
    p.write_bytes(body + b"#" * (MAX_FILE_BYTES + 1 - len(body)))
    assert p.stat().st_size == MAX_FILE_BYTES + 1
    with pytest.raises(DesignError) as info:
        load_design(p)
    assert info.value.problems == [f"<file>: {MAX_FILE_BYTES + 1} bytes exceeds the limit of {MAX_FILE_BYTES}"]


def test_file_of_exactly_1_mib_is_read(tmp_path):
    p = tmp_path / "edge.toml"
    body = EXAMPLE.read_bytes()
    p.write_bytes(body + b"\n" + b"#" * (MAX_FILE_BYTES - len(body) - 1))
    assert p.stat().st_size == MAX_FILE_BYTES
    assert load_design(p).name == "yuan-book-1988"


def test_huge_file_is_not_read(tmp_path):
    # 64 MiB sparse file: rejected by its size before any reading.
    p = tmp_path / "sparse.toml"
    with open(p, "wb") as f:
        f.truncate(64 << 20)
    with pytest.raises(DesignError) as info:
        load_design(p)
    assert "exceeds the limit" in info.value.problems[0]


@pytest.mark.parametrize(
    "text",
    [
        "a = " + "[" * 10000 + "]" * 10000,
        "name = \"x\"\nrobot = \"pendulum\"\njoints = " + "[" * 10000 + "1" + "]" * 10000,
        "a = " + "{b = " * 10000 + "1" + "}" * 10000,
        "a = " + "[{b = " * 5000 + "1" + "}]" * 5000,
        # dotted keys are refused before parsing (test_deep_dotted_key_is_refused_before_parsing)
        "a" + ".a" * 10000 + " = 1\n",
        "[a" + ".a" * 10000 + "]\n",
        "a = " + "[" * 12 + "]" * 12,  # parses fine, but deeper than the limit
    ],
    ids=["arrays", "arrays-in-joints", "inline-tables", "mixed", "dotted-key", "table-header", "depth-12"],
)
def test_deep_nesting_gives_clean_error(text, tmp_path):
    p = tmp_path / "deep.toml"
    p.write_text(text, encoding="utf-8")
    assert p.stat().st_size < MAX_FILE_BYTES
    for call in (lambda: load_design(p), lambda: loads_design(text)):
        with pytest.raises(DesignError) as info:
            call()
        assert info.value.problems == ["<file>: nesting deeper than 8 levels"]


def test_deep_dotted_key_is_refused_before_parsing(monkeypatch):
    # tomllib's time grows with the square of a dotted key's length (10000 segments: ~1 s, so
    # 400000, a 0.8 MB file under the size limit, would take it about half an hour): the key is
    # refused by a linear scan before the parser sees it; a dotted value in a string or a
    # comment is not a key and is left to the parser.
    import dracon.design.config as config

    def parser_must_not_run(text):
        raise AssertionError("tomllib.loads was called")

    deep = "a" + ".a" * 400000 + " = 1\n"
    assert len(deep.encode()) < MAX_FILE_BYTES
    monkeypatch.setattr(config.tomllib, "loads", parser_must_not_run)
    for text in (deep, "[t" + ".t" * 400000 + "]\n", '"q"' + '."q"' * 9 + " = 1\n"):
        with pytest.raises(DesignError) as info:
            loads_design(text)
        assert info.value.problems == ["<file>: nesting deeper than 8 levels"]
    for text in ('name = "' + "a." * 50 + '"\n', "# " + "a." * 50 + "\n", 'n = """\n' + "a." * 50 + '\n"""\n',
                 "a" + ".a" * 7 + " = 1\n"):
        with pytest.raises(AssertionError, match="tomllib.loads was called"):
            loads_design(text)


def test_deep_python_object_to_parse_design():
    deep = []
    for _ in range(100000):
        deep = [deep]
    with pytest.raises(DesignError) as info:
        parse_design({"name": "x", "robot": "pendulum", "joints": deep})
    assert info.value.problems == ["<file>: nesting deeper than 8 levels"]


def test_parse_design_rejects_non_table():
    with pytest.raises(DesignError):
        parse_design([1, 2, 3])


def test_loads_design_empty_text():
    probs = problems("")
    for key in ("name", "robot", "joints"):
        find(probs, key, "missing")


# --------------------------------------------------------------------------
# The paper's case: example file and built-in case.


def test_example_is_byte_identical_to_builtin_case():
    builtin = resources.files("dracon.design.cases").joinpath("yuan-book-1988.toml").read_bytes()
    assert EXAMPLE.read_bytes() == builtin
    assert (ROOT / "design" / "cases" / "yuan-book-1988.toml").read_bytes() == builtin
    assert case_text("yuan-book-1988").encode("utf-8") == builtin
    assert "yuan-book-1988" in case_names()


def _design_values(d):
    """Everything of a Design except its source, in comparable form."""
    r = d.robot
    return {
        "name": d.name,
        "description": d.description,
        "gravity": d.gravity,
        "beta": np.asarray(d.beta).tolist(),
        "claims": d.claims,
        "robot": (r.name, r.source, r.gravity.tolist(),
                  [(j.name, j.origin.tolist(), j.axis.tolist(), j.post.tolist(), j.offset,
                    j.body.mass, j.body.com.tolist(), j.body.inertia.tolist()) for j in r.joints]),
        "joints": [(j.name, j.reference, j.Q.tolist(), j.rho, j.delta, j.alpha, j.position.tolist(),
                    j.velocity.tolist(), j.trajectory) for j in d.joints],
    }


def test_example_and_builtin_case_load_to_same_design():
    ex = load_design(EXAMPLE)
    case = load_case("yuan-book-1988")
    assert _design_values(ex) == _design_values(case)
    assert ex.source == str(EXAMPLE) and case.source == "case yuan-book-1988"


def test_builtin_case_values_are_the_papers():
    d = load_case("yuan-book-1988")
    assert d.name == "yuan-book-1988" and d.n == 2 and d.gravity is True
    assert d.robot.name == "yuan-book-1988-arm"
    np.testing.assert_array_equal(d.beta, [0.001, 0.001])
    assert [j.alpha for j in d.joints] == [2000.0, 1000.0]
    for j in d.joints:
        assert (j.rho, j.delta) == (1000.0, 5.0)
        assert (j.reference.a1, j.reference.a2, j.reference.beta_m) == (-1.0, -2.0, 1.0)
        np.testing.assert_array_equal(j.Q, 2 * np.eye(2))
        assert j.trajectory == Trapezoid(0.0, 1.5, 5.0, 0.4)
    c = d.claims
    assert c.K_x == (-1000.0, -2000.0) and c.K_b == 1000.0
    assert c.P == ((1.5, 0.5), (0.5, 0.5)) and c.matching is True
    assert c.inertia_eigenvalues == (37.6, 1805.4)
    lo, hi = d.q_box
    np.testing.assert_array_equal(lo, [-0.1, -0.1])
    np.testing.assert_array_equal(hi, [1.6, 1.6])


def test_unknown_builtin_case():
    with pytest.raises(DesignError) as info:
        load_case("../../etc/passwd")
    find(info.value.problems, "case", "unknown built-in design")


# --------------------------------------------------------------------------
# Regressions for bugs found while writing this suite (each failed before).


def test_unhashable_trajectory_kind():
    for bad in (["trapezoid"], {"a": 1}):
        find(problems(set_in(yuan_design(), "defaults.trajectory.kind", bad)),
             "defaults.trajectory.kind", "must be 'trapezoid' or 'quintic'")


# 100000 digits: the check for deep dotted keys (run before parsing) is linear in the text; it
# once retried a run of digits from each digit, 5.3 s at 20000 digits and minutes at 100000.
@pytest.mark.parametrize("digits", [400, 5000, 100000])
def test_huge_integers(digits):
    text = case_text("yuan-book-1988").replace("rho = 1000.0", "rho = 1" + "0" * digits)
    with pytest.raises(DesignError) as ei:
        loads_design(text)
    assert any(p.startswith(("defaults.rho:", "<file>:")) for p in ei.value.problems)


@pytest.mark.parametrize("name", ["elbow\n", "elbow\r\n"])
def test_names_with_trailing_newline_rejected(name):
    d = yuan_design()
    d["joints"][0]["name"] = name
    find(problems(d), "joints[0].name", "must be an identifier")
    d = yuan_design()
    d["name"] = "yuan" + name
    find(problems(d), "name", "must be a name")


def test_defaults_problem_reported_once():
    probs = problems(set_in(yuan_design(), "defaults.rho", -1.0))
    assert probs.count("defaults.rho: must be > 0, got -1") == 1


def test_nearly_symmetric_Q_is_symmetrized_not_rejected_later():
    # Accepted by validation (asymmetry 5e-13 relative < 1e-12), so the design
    # step must not fail on it afterwards.
    text = case_text("yuan-book-1988").replace("Q = [[2.0, 0.0], [0.0, 2.0]]", "Q = [[2.0, 1e-12], [0.0, 2.0]]")
    d = loads_design(text)
    np.testing.assert_array_equal(d.joints[0].Q, d.joints[0].Q.T)
