"""A failing integration: one short line, nothing of CasADi's own on the terminal, exit status 1."""

from __future__ import annotations

import casadi as ca
import pytest

from dracon import api
from dracon.cli import main
from dracon.simulate import SimulationError
from dracon.simulate.options import solver_quiet, solver_reason


def _failing_period():
    # x' = p x^3 from x = 1 blows up at t = 1 / (2p): cvodes runs out of steps for p = 1e6.
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    F = ca.integrator("plant", "cvodes", {"x": x, "p": p, "ode": p * x**3}, 0.0, [1.0], {"max_num_steps": 100})
    X, P = ca.MX.sym("X"), ca.MX.sym("P")
    return ca.Function("period", [X, P], [F(x0=X, p=P)["xf"]]).mapaccum("steps", 3)


def test_casadi_messages_of_a_failing_call_stay_off_the_terminal(capfd):
    f = _failing_period()
    with pytest.raises(RuntimeError) as info:
        f(1.0, 1e6)  # unquieted: CasADi prints the inputs of each Function, CVODES its mxstep line
    loud = capfd.readouterr().err
    assert "Input 0" in loud and "mxstep" in loud
    with pytest.raises(RuntimeError), solver_quiet():
        f(1.0, 1e6)
    assert capfd.readouterr().err == ""
    assert solver_reason(info.value) == ("cvodes returned CV_TOO_MUCH_WORK (the step count ran out within one "
                                         "interval: the loop is likely unstable or very stiff there)")


def test_a_failed_simulation_exits_1_with_one_line(monkeypatch, capsys):
    def diverges(*args, **kwargs):
        raise SimulationError("sampled-data run (h = 0.001 s) failed: cvodes returned CV_TOO_MUCH_WORK")

    monkeypatch.setattr(api, "simulate", diverges)
    assert main(["simulate"]) == 1  # a numerical outcome (--help: "a numerical solver failed"), not bad input
    out, err = capsys.readouterr()
    assert out == "" and err == "dracon simulate: sampled-data run (h = 0.001 s) failed: cvodes returned CV_TOO_MUCH_WORK\n"
