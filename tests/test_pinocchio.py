"""Pinocchio as the independent check of M, c and g (issue 10).

Pinocchio (PyPI ``pin``) computes M by its composite rigid body algorithm
(``crba``, which adds ``model.armature`` on the diagonal), g and c by its
recursive Newton-Euler algorithm; dracon derives them symbolically from the
Lagrangian. For the built-in models the Pinocchio model is assembled here
from the chain's description (joint placements, axes, bodies); for the
shipped URDFs Pinocchio reads the file itself (its own urdfdom parser), so
the parsing is checked too. Tolerance: 1e-9 relative (max-norm of the
difference over max-norm of Pinocchio's value) at 100 seeded states.
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from dracon.design import models  # noqa: E402
from dracon.design.dynamics import derive  # noqa: E402
from dracon.design.robot import Drive  # noqa: E402
from dracon.design.urdf import load_urdf  # noqa: E402

RTOL = 1e-9
STATES = 100


def pin_from_chain(chain):
    """Pinocchio model of a SerialChain, from its description only."""
    model = pin.Model()
    model.gravity.linear = np.asarray(chain.gravity, float)
    parent, prev_post = 0, np.eye(4)
    for j in chain.joints:
        T = prev_post @ j.origin
        placement = pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
        jm = pin.JointModelRevoluteUnaligned(np.asarray(j.axis, float))
        jid = model.addJoint(parent, jm, placement, j.name)
        b = j.body
        post = pin.SE3(j.post[:3, :3].copy(), j.post[:3, 3].copy())
        model.appendBodyToJoint(jid, pin.Inertia(b.mass, np.asarray(b.com), np.asarray(b.inertia)), post)
        parent, prev_post = jid, j.post
    model.armature = np.asarray(chain.armature, float)
    return model


def pin_from_urdf(path, chain):
    """Pinocchio's own reading of ``path``, reduced to ``chain``'s joints.

    Joints not in the chain (gripper fingers) are locked at their neutral
    position with their bodies removed, as dracon's loader leaves them out.
    """
    model = pin.buildModelFromUrdf(str(path))
    lock = [model.getJointId(nm) for nm in model.names[1:] if nm not in chain.joint_names]
    for jid in lock:
        model.inertias[jid] = pin.Inertia.Zero()
    if lock:
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    assert tuple(model.names[1:]) == chain.joint_names
    model.armature = np.asarray(chain.armature, float)
    return model


def worst_relative(chain, model, offsets, seed):
    dyn = derive(chain)
    data = model.createData()
    rng = np.random.default_rng(seed)
    n = chain.n
    worst = {"M": 0.0, "c": 0.0, "g": 0.0}
    for _ in range(STATES):
        q = rng.uniform(-np.pi, np.pi, n)
        dq = rng.normal(size=n)
        qp = q + offsets
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        g = pin.computeGeneralizedGravity(model, data, qp)
        c = pin.rnea(model, data, qp, dq, np.zeros(n)) - g
        ours = {"M": np.array(dyn.M(q)), "c": np.array(dyn.c(q, dq)).ravel(), "g": np.array(dyn.g(q)).ravel()}
        for k, ref in (("M", M), ("c", c), ("g", g)):
            scale = max(np.abs(ref).max(), 1e-300)
            worst[k] = max(worst[k], float(np.abs(ours[k] - ref).max() / scale))
    return worst


@pytest.mark.parametrize("name", sorted(models.MODELS))
def test_builtin_models_agree_with_pinocchio(name):
    chain = models.MODELS[name]()
    model = pin_from_urdf(models.packaged_urdf(models.MODEL_URDF[name].split(":", 1)[1]), chain) \
        if name in models.MODEL_URDF else pin_from_chain(chain)
    offsets = np.array([j.offset for j in chain.joints])
    worst = worst_relative(chain, model, offsets, seed=11)
    # 1e-9 relative, max-norm (issue 10)
    assert max(worst.values()) <= RTOL, worst


def test_armature_from_a_design_agrees_with_pinocchio():
    # The UR5 URDF with an armature on every joint (what a design file adds):
    # Pinocchio's model.armature is the reference for the rotor terms.
    path = models.packaged_urdf("ur_description/urdf/ur5_robot.urdf")
    chain = load_urdf(path, "base_link", "wrist_3_link")
    chain = chain.with_drives([Drive.from_motor(3e-5 * (k + 1), 100.0) for k in range(chain.n)])
    worst = worst_relative(chain, pin_from_urdf(path, chain), np.zeros(chain.n), seed=12)
    # 1e-9 relative, max-norm
    assert max(worst.values()) <= RTOL, worst
    assert chain.armature[0] == pytest.approx(0.3, rel=1e-12)  # 3e-5 * 100^2


def test_example_urdf_design_agrees_with_pinocchio():
    # examples/two-link-urdf.toml: a shipped URDF with a folded fixed tool,
    # its armature from rotor_inertia and gear_ratio in the design file.
    from pathlib import Path

    from dracon.design.config import load_design

    root = Path(__file__).resolve().parents[1] / "examples"
    chain = load_design(root / "two-link-urdf.toml").robot
    model = pin_from_urdf(root / "urdf" / "two_link.urdf", chain)
    worst = worst_relative(chain, model, np.zeros(chain.n), seed=13)
    # 1e-9 relative, max-norm
    assert max(worst.values()) <= RTOL, worst
    np.testing.assert_allclose(model.armature, [1.0, 0.32], rtol=1e-12)  # J_m G^2 of the file
