"""`dracon dynamics` and `dracon cases --json` (issue 10)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dracon.cli import main


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_dynamics_json_against_the_hand_values(capsys):
    # The paper's arm at q = (0.3, 0): M = [[1569, 637.5], [637.5, 309]] by
    # hand (tests/test_dynamics.py); at dq = 0, c = 0; no friction.
    rc, out, _ = run(capsys, "dynamics", "--case", "yuan-book-1988", "--q", "0.3,0", "--json")
    assert rc == 0
    d = json.loads(out)
    assert set(d) == {"M", "c", "g", "friction"}
    np.testing.assert_allclose(d["M"], [[1569.0, 637.5], [637.5, 309.0]], rtol=1e-12)  # 1e-12 relative
    assert d["c"] == [0.0, 0.0] and d["friction"] == [0.0, 0.0]
    # g_2 = 9.81 (13 * 1.5 + 30 * 3) cos(0.3): 1e-12 relative
    assert d["g"][1] == pytest.approx(9.81 * (13 * 1.5 + 30 * 3) * np.cos(0.3), rel=1e-12)


def test_dynamics_friction_of_the_panda(capsys):
    # URDF damping 0.003 N m s/rad on every joint, no Coulomb term: f = 0.003 dq
    qd = [1.0, -2.0, 0.0, 0.5, 0.0, 0.0, 3.0]
    rc, out, _ = run(capsys, "dynamics", "--case", "franka-panda", "--q", "0,0,0,-1,0,1,0",
                     "--qd", ",".join(map(str, qd)), "--json")
    assert rc == 0
    np.testing.assert_allclose(json.loads(out)["friction"], 0.003 * np.array(qd), rtol=1e-15)  # exact


@pytest.mark.parametrize("argv,flag", [
    (["--q", "0.1"], "--q"),
    (["--q", "0.1,0.2", "--qd", "1,2,3"], "--qd"),
    (["--q", "0.1,abc"], "--q"),
    (["--q", "0.1,nan"], "--q"),
])
def test_dynamics_bad_flags_exit_2(capsys, argv, flag):
    # argparse rejects non-numbers itself (SystemExit 2); the rest come back as 2
    try:
        rc = main(["dynamics", "--case", "yuan-book-1988", *argv])
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    assert flag in capsys.readouterr().err


def test_dynamics_bad_length_names_the_flag(capsys):
    rc, _, err = run(capsys, "dynamics", "--case", "yuan-book-1988", "--q", "0.1,0.2", "--qd", "1,2,3")
    assert rc == 2 and "--qd" in err and "2 joints, got 3" in err
    rc, _, err = run(capsys, "dynamics", "--case", "yuan-book-1988", "--q", "0.1,nan")
    assert rc == 2 and "--q" in err and "finite" in err


def test_cases_json_fields(capsys):
    rc, out, _ = run(capsys, "cases", "--json")
    assert rc == 0
    rows = {c["name"]: c for c in json.loads(out)["cases"]}
    for c in rows.values():
        assert {"name", "description", "joints", "robot", "urdf"} <= set(c)
    assert rows["franka-panda"]["joints"] == 7 and rows["franka-panda"]["urdf"].endswith("panda.urdf")
    assert rows["ur5"]["joints"] == 6 and rows["ur5"]["urdf"].endswith("ur5_robot.urdf")
    assert rows["puma560"]["robot"] == "puma560" and rows["puma560"]["urdf"] is None
    assert rows["yuan-book-1988"]["joints"] == 2
