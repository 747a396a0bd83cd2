"""URDF import (design/urdf.py, issue 10).

References: a URDF written here for a planar two-link arm must give the same
M, c, g as the planar model entered by hand (planar_chain); a fixed child
link must give the exactly combined body; limits and <dynamics> map to the
fields the issue names; every error names its link or joint; unsafe XML is
refused, never expanded or fetched. Tolerances at each assert.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from dracon.cli import main
from dracon.design.config import load_design
from dracon.design.dynamics import derive
from dracon.design.robot import PlanarLink, PointMass, planar_chain
from dracon.design.urdf import load_urdf, parse_urdf
from dracon.errors import DesignError


def link(name, mass=1.0, com=0.5, izz=0.08, extra=""):
    return f"""
  <link name="{name}">
    <inertial>
      <origin xyz="{com} 0 0" rpy="0 0 0"/>
      <mass value="{mass}"/>
      <inertia ixx="{izz / 2}" ixy="0" ixz="0" iyy="{izz}" iyz="0" izz="{izz}"/>
    </inertial>{extra}
  </link>"""


def joint(name, parent, child, x=0.0, kind="revolute", limit=True, dynamics=""):
    lim = '<limit lower="-1.5" upper="2.0" velocity="3.0" effort="40"/>' if limit else ""
    return f"""
  <joint name="{name}" type="{kind}">
    <parent link="{parent}"/><child link="{child}"/>
    <origin xyz="{x} 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>{lim}{dynamics}
  </joint>"""


def two_link(extra_links="", extra_joints="", j2kind="revolute", dyn2=""):
    return (
        '<?xml version="1.0"?>\n<robot name="two">\n  <link name="base"/>'
        + link("l1") + link("l2", mass=2.0, com=0.4, izz=0.1) + extra_links
        + joint("j1", "base", "l1", 0.0, dynamics='<dynamics damping="0.2" friction="0.5"/>')
        + joint("j2", "l1", "l2", 1.0, kind=j2kind, limit=j2kind != "continuous", dynamics=dyn2)
        + extra_joints + "\n</robot>\n"
    )


def planar_reference(tip_mass=0.0):
    pm = (PointMass(1.0, tip_mass),) if tip_mass else ()  # at the far end of link 2
    links = [PlanarLink("j1", 1.0, 1.0, 0.5, 0.08), PlanarLink("j2", 1.0, 2.0, 0.4, 0.1, pm)]
    return planar_chain("ref", links, (0.0, 0.0, 0.0))


def agree(a, b, seed=0):
    da, db = derive(a), derive(b)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        q, dq = rng.uniform(-3, 3, 2), rng.normal(size=2)
        for f in ("M", "g"):
            x, y = np.array(getattr(da, f)(q)), np.array(getattr(db, f)(q))
            # same physics, different frames: 1e-12 relative
            assert np.abs(x - y).max() <= 1e-12 * max(np.abs(y).max(), 1.0)
        x, y = np.array(da.c(q, dq)), np.array(db.c(q, dq))
        assert np.abs(x - y).max() <= 1e-12 * max(np.abs(y).max(), 1.0)


def test_two_link_urdf_matches_the_planar_model():
    # Planar model bodies sit at the far joint; URDF bodies at their own
    # joint: the derived dynamics must agree (gravity off: the planar model
    # is in the x-y plane with gravity -y, the URDF's z-up).
    chain = parse_urdf(two_link(), "base", "l2", gravity=(0.0, 0.0, 0.0))
    assert chain.joint_names == ("j1", "j2")
    agree(chain, planar_reference())


def test_gravity_in_the_urdf_frame():
    ch = parse_urdf(two_link(), "base", "l2", gravity=(0.0, -9.81, 0.0))
    ref = planar_chain("ref", [PlanarLink("j1", 1.0, 1.0, 0.5, 0.08), PlanarLink("j2", 1.0, 2.0, 0.4, 0.1)])
    agree(ch, ref)


def test_fixed_child_is_folded_into_its_parent():
    # A 3 kg point-like tool (tiny inertia) fixed at the end of link 2.
    tool = link("tool", mass=3.0, com=0.0, izz=1e-12)
    fixed = """
  <joint name="tool_joint" type="fixed">
    <parent link="l2"/><child link="tool"/><origin xyz="1.0 0 0"/>
  </joint>"""
    ch = parse_urdf(two_link(tool, fixed), "base", "l2", gravity=(0.0, 0.0, 0.0))
    assert ch.n == 2
    # 1e-12 relative (the tool's 1e-12 inertia is below that)
    agree(ch, planar_reference(tip_mass=3.0))
    # tip = the tool link itself gives the same chain
    ch2 = parse_urdf(two_link(tool, fixed), "base", "tool", gravity=(0.0, 0.0, 0.0))
    agree(ch2, planar_reference(tip_mass=3.0))


def test_limits_and_dynamics_map_to_the_joint():
    ch = parse_urdf(two_link(), "base", "l2")
    j1 = ch.joints[0]
    assert j1.position_limit == (-1.5, 2.0)
    assert j1.velocity_limit == 3.0 and j1.effort_limit == 40.0
    assert (j1.drive.viscous, j1.drive.coulomb, j1.drive.armature) == (0.2, 0.5, 0.0)


def test_continuous_joint_has_no_position_limit():
    ch = parse_urdf(two_link(j2kind="continuous"), "base", "l2")
    assert ch.joints[1].position_limit is None


def test_subtree_off_the_chain_is_left_out_and_named():
    finger = link("finger", mass=0.5)
    fj = """
  <joint name="finger_joint" type="prismatic">
    <parent link="l2"/><child link="finger"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" velocity="0.2" effort="10"/>
  </joint>"""
    ch = parse_urdf(two_link(finger, fj), "base", "l2", gravity=(0.0, 0.0, 0.0))
    agree(ch, planar_reference())
    assert "finger (finger_joint, prismatic)" in ch.source


# --------------------------------------------------------------------------
# Errors: each names its link or joint; all at exit status 2 from the CLI.


def problems_of(text, base="base", tip="l2"):
    with pytest.raises(DesignError) as e:
        parse_urdf(text, base, tip)
    return " | ".join(e.value.problems)


def test_missing_inertial_names_the_link():
    text = two_link().replace(link("l2", mass=2.0, com=0.4, izz=0.1), '\n  <link name="l2"/>')
    assert "link 'l2': missing <inertial>" in problems_of(text)


def test_inertia_not_positive_definite_names_the_link():
    bad = two_link().replace('ixx="0.05"', 'ixx="-0.05"', 1)
    assert "link 'l2': inertia is not positive definite" in problems_of(bad)


def test_triangle_inequality_names_the_link():
    # principal moments 0.01, 0.01, 0.1: 0.01 + 0.01 < 0.1
    bad = two_link().replace('<inertia ixx="0.05" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>',
                             '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.1"/>')
    assert "link 'l2': principal moments" in problems_of(bad)


def test_prismatic_in_the_chain_names_the_joint():
    assert "joint 'j2': type 'prismatic' is not supported" in problems_of(two_link(j2kind="prismatic"))


def test_unreachable_tip_and_unknown_links():
    assert "tip link 'l1' is not reachable from base link 'l2'" in problems_of(two_link(), "l2", "l1")
    assert "tip link 'nope' not in the file" in problems_of(two_link(), "base", "nope")


def test_malformed_xml():
    assert "malformed XML" in problems_of(two_link()[:-20])


def test_missing_file(tmp_path):
    with pytest.raises(DesignError) as e:
        load_urdf(tmp_path / "absent.urdf", "base", "l2")
    assert "absent.urdf" in str(e.value)


BOMB = """<?xml version="1.0"?>
<!DOCTYPE robot [
  <!ENTITY a "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa">
  <!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
  <!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">
  <!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">
  <!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;">
  <!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">
  <!ENTITY g "&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;">
  <!ENTITY h "&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;">
]>
<robot name="&h;"><link name="base"/></robot>
"""


def test_entity_bomb_is_refused():
    # 16^7 * 48 bytes (~13 GB) if expanded: refused at the DTD instead.
    assert "refused unsafe XML" in problems_of(BOMB)


def test_external_entity_is_refused(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET-CONTENT")
    text = (f'<?xml version="1.0"?>\n<!DOCTYPE robot [ <!ENTITY x SYSTEM "file://{secret}"> ]>\n'
            '<robot name="&x;"><link name="base"/><link name="l2"/></robot>\n')
    msg = problems_of(text)
    assert "refused unsafe XML" in msg and "SECRET-CONTENT" not in msg


# --------------------------------------------------------------------------
# Design files naming a URDF


DESIGN = """
name = "two-urdf"
beta = [0.5, 1.0]
[robot]
name = "two"
kind = "urdf"
urdf = "arm/two.urdf"
base = "base"
tip = "l2"
gravity = [0.0, 0.0, 0.0]
armature = [0.1, 0.05]
[defaults]
reference = { a1 = -4.0, a2 = -4.0, beta_m = 4.0 }
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 50.0
delta = 0.05
alpha = 10.0
trajectory = { kind = "quintic", q0 = 0.0, qf = 1.0, duration = 2.0 }
[[joints]]
[[joints]]
"""


def write_design(tmp_path, urdf_text, design=DESIGN):
    (tmp_path / "arm").mkdir()
    (tmp_path / "arm" / "two.urdf").write_text(urdf_text)
    p = tmp_path / "d.toml"
    p.write_text(textwrap.dedent(design))
    return p


def test_design_file_with_urdf_relative_path_and_limit_boxes(tmp_path, monkeypatch):
    p = write_design(tmp_path, two_link())
    monkeypatch.chdir("/")  # the path is relative to the design file, not the cwd
    d = load_design(p)
    assert d.robot.joint_names == ("j1", "j2")
    np.testing.assert_array_equal(d.robot.armature, [0.1, 0.05])
    assert d.robot.joints[0].drive.viscous == 0.2  # from <dynamics damping>
    np.testing.assert_array_equal(d.q_box[0], [-1.5, -1.5])
    np.testing.assert_array_equal(d.q_box[1], [2.0, 2.0])
    np.testing.assert_array_equal(d.dq_box[1], [3.0, 3.0])


def test_continuous_joint_needs_a_box_in_the_design(tmp_path):
    p = write_design(tmp_path, two_link(j2kind="continuous"))
    with pytest.raises(DesignError) as e:
        load_design(p)
    assert any(x.startswith("joints[1].position") and "missing" in x for x in e.value.problems)


def test_cli_exit_status_2_names_the_link(tmp_path, capsys):
    text = two_link().replace(link("l2", mass=2.0, com=0.4, izz=0.1), '\n  <link name="l2"/>')
    p = write_design(tmp_path, text)
    assert main(["design", str(p)]) == 2
    err = capsys.readouterr().err
    assert "robot.urdf" in err and "link 'l2': missing <inertial>" in err


def test_joint_naming_a_missing_link_and_non_tree():
    bad = two_link().replace('<child link="l2"/>', '<child link="zz"/>')
    assert "joint 'j2': child link 'zz' not in the file" in problems_of(bad, tip="l1")
    twice = two_link() + ""
    twice = twice.replace("</robot>", """
  <joint name="j3" type="fixed"><parent link="base"/><child link="l2"/></joint>
</robot>""")
    assert "link 'l2' is the child of more than one joint" in problems_of(twice)


def test_revolute_without_limit_and_zero_axis_name_the_joint():
    no_limit = two_link().replace('<limit lower="-1.5" upper="2.0" velocity="3.0" effort="40"/>', "", 1)
    assert "joint 'j1': revolute joint without <limit" in problems_of(no_limit)
    zero_axis = two_link().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1)
    assert "joint 'j1': axis must be a nonzero finite vector" in problems_of(zero_axis)


@pytest.mark.parametrize("attr", ['velocity="-3.0"', 'effort="-1"', 'effort="nan"', 'velocity="inf"'])
def test_a_bad_velocity_or_effort_limit_names_the_joint(attr):
    # Reported with every other problem (it was a ValueError from the joint's constructor: exit 3).
    key = attr.split("=")[0]
    bad = two_link().replace(f'{key}="{"3.0" if key == "velocity" else "40"}"', attr, 1)
    assert f"joint 'j1': limit {key} must be finite and > 0, got " in problems_of(bad)


def test_packaged_panda_limits_become_the_design_boxes():
    from dracon.design.cases import load_case

    d = load_case("franka-panda")
    # panda.urdf: joint4 limits [-3.0718, -0.0698], joint6 [-0.0175, 3.7525]; velocity 2.175 / 2.61
    np.testing.assert_array_equal(d.joints[3].position, [-3.0718, -0.0698])
    np.testing.assert_array_equal(d.joints[5].position, [-0.0175, 3.7525])
    np.testing.assert_array_equal(d.joints[0].velocity, [-2.175, 2.175])
    np.testing.assert_array_equal(d.joints[6].velocity, [-2.61, 2.61])
    assert d.robot.joints[0].effort_limit == 87.0 and d.robot.joints[6].effort_limit == 12.0
    assert d.robot.n == 7 and "panda_leftfinger" in d.robot.source
