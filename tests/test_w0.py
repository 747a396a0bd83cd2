"""The initial integral signal w_i(0) (a joint's ``w0``): parsing, its closed form, every consumer.

docs/method.md s.4 states w_i(0) = 0; ``w0`` (a number in N m, or
"holding": the nominal holding torque g_i(q_d(0))) is a documented
deviation. References here are independent of the code under test: the
pendulum's holding torque m g l_c cos(q0) in closed form, Newton's law at
t = 0 (a holding w(0) leaves the plant at rest, zero acceleration), the same
design without ``w0`` (w0 = 0 must change nothing, bit for bit), and the
Python sampled run the generated C is compared with.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from dracon import api
from dracon.codegen import generate
from dracon.design.config import loads_design
from dracon.design.law import initial_integral
from dracon.design.synthesis import compute_design
from dracon.errors import DesignError
from dracon.simulate import Law, SimOptions, run_law, run_sampled

M, LC, INERTIA, G, Q0 = 2.0, 0.5, 0.1667, 9.81, 0.3

# One link in the vertical x-y plane (gravity -y): g(q) = m g l_c cos(q). A quintic move starts
# with zero velocity and acceleration, so the law's feedforward is 0 at t = 0 and u(0) = w(0).
PENDULUM = f"""
name = "pendulum-w0"
beta = 1.0
[robot]
name = "pendulum"
kind = "planar"
links = [{{ name = "j1", length = 1.0, mass = {M}, com = {LC}, inertia = {INERTIA} }}]
[[joints]]
reference = {{ a1 = -100.0, a2 = -20.0, beta_m = 100.0 }}
Q = [[100.0, 0.0], [0.0, 1.0]]
rho = 10.0
delta = 1.0
alpha = 100.0
position = [-0.5, 1.5]
velocity = [-3.0, 3.0]
trajectory = {{ kind = "quintic", q0 = {Q0}, qf = 0.8, duration = 0.5 }}
W0LINE
[simulate]
period = 0.01
"""
HOLDING = M * G * LC * math.cos(Q0)  # closed form of the holding torque at q0
SHORT = SimOptions(t_end=0.1, baselines=False, check=False)


def _design(w0_line=""):
    return loads_design(PENDULUM.replace("W0LINE", w0_line))


def _with(result, design):
    """``result`` for a design differing only in w0 (the derived model does not depend on it)."""
    return replace(result, design=design)


@pytest.fixture(scope="module")
def pendulums():
    """{"none": no w0, "zero": w0 = 0.0, "holding": w0 = "holding"} design results (one derivation)."""
    base = compute_design(_design())
    return {"none": base, "zero": _with(base, _design("w0 = 0.0")),
            "holding": _with(base, _design('w0 = "holding"'))}


def test_holding_is_the_closed_form(pendulums):
    # tolerance: 1e-12 relative (the derived g(q) against m g l_c cos(q0))
    assert initial_integral(pendulums["holding"])[0] == pytest.approx(HOLDING, rel=1e-12)
    assert initial_integral(pendulums["none"])[0] == 0.0
    assert initial_integral(_with(pendulums["none"], _design("w0 = -12.5")))[0] == -12.5


def test_holding_starts_the_plant_at_rest(pendulums):
    # Newton at t = 0 (plant at rest on x_d(0), e = 0): with w(0) = 0, q''(0) = -g(q0) / M and
    # dq(h) = -g(q0) h / M to first order; with u(0) = w(0) = g(q0), q''(0) = 0 and the first term is the
    # feedforward's jerk: u'(0) = j / beta with j = q_d'''(0) = 60 (qf - q0) / T^3 of the quintic (e and s
    # stay 0 to first order), so dq(h) = j h^2 / (2 beta M).
    # tolerance: 5 % (the next Taylor terms are below 1 % at h = 1 ms)
    h, Mq = 1e-3, INERTIA + M * LC * LC
    opts = SimOptions(t_end=0.01, output_step=h, baselines=False, check=False)
    law = Law("decentralized", True, True)
    free = run_law(pendulums["none"], law, opts)
    held = run_law(pendulums["holding"], law, opts)
    assert free.dq[1, 0] == pytest.approx(-HOLDING / Mq * h, rel=0.05)
    jerk = 60.0 * (0.8 - Q0) / 0.5**3
    assert held.dq[1, 0] == pytest.approx(jerk * h * h / (2.0 * 1.0 * Mq), rel=0.05)
    assert held.w[0, 0] == pytest.approx(HOLDING, rel=1e-12)


def test_w0_zero_is_bit_identical(pendulums):
    # exact: an explicit w0 = 0 is the design without one, in every consumer
    a, b = pendulums["none"], pendulums["zero"]
    law = Law("decentralized", True, True)
    for run in (lambda r: run_law(r, law, SHORT), lambda r: run_sampled(r, 0.01, SHORT)):
        ra, rb = run(a), run(b)
        for sig in ("q", "dq", "w", "tau"):
            np.testing.assert_array_equal(getattr(ra, sig), getattr(rb, sig), sig)
    ga, gb = generate(a), generate(b)
    assert ga.hash == gb.hash and ga.files == gb.files
    assert a.to_dict() == b.to_dict() and "w0" not in a.to_dict()["joints"][0]


def test_without_the_integral_w_stays_zero(pendulums):
    # exact: (3-5) holds w = 0 whatever w0 is (the integral on/off comparison keeps its meaning)
    for run in (lambda r: run_law(r, Law("decentralized", True, False), SHORT),
                lambda r: run_sampled(r, 0.01, SHORT, integral=False)):
        ra, rb = run(pendulums["none"]), run(pendulums["holding"])
        np.testing.assert_array_equal(ra.tau, rb.tau)
        np.testing.assert_array_equal(ra.w, rb.w)
        assert rb.w[0, 0] == 0.0


def test_sampled_run_starts_at_w0(pendulums):
    # exact: w at the first sample is w(0), and the first torque (u = w(0) at rest, x = x_d) holds the arm
    r = run_sampled(pendulums["holding"], 0.01, SHORT)
    assert r.w[0, 0] == initial_integral(pendulums["holding"])[0]
    assert r.tau[0, 0] == pytest.approx(HOLDING, rel=1e-9)  # tolerance: K_x x + K_b r cancel to rounding


@pytest.mark.parametrize("value, words", [
    ("nan", ["joints[0].w0", "finite"]),
    ('"hold"', ["joints[0].w0", '"holding"', "'hold'"]),
    ("true", ["joints[0].w0", "number"]),
    ("1e13", ["joints[0].w0", "1e12"]),
])
def test_bad_w0_names_the_field(value, words):
    with pytest.raises(DesignError) as exc:
        loads_design(PENDULUM.replace("W0LINE", f"w0 = {value}"))
    text = str(exc.value)
    assert all(w in text for w in words), text


def test_bad_w0_in_defaults_names_defaults():
    text = PENDULUM.replace("W0LINE", "").replace("[[joints]]", '[defaults]\nw0 = "x"\n[[joints]]')
    with pytest.raises(DesignError, match=r"defaults\.w0"):
        loads_design(text)


def test_design_output_states_the_deviation(pendulums, capsys):
    d = pendulums["holding"].to_dict()["joints"][0]
    assert d["w0"] == pytest.approx(HOLDING, rel=1e-12) and d["w0_given"] == "holding"
    assert "method.md s.4" in d["w0_note"]
    text = pendulums["holding"].summary()
    assert "w(0) = " in text and "deviation" in text and "w_i(0) = 0" in text
    assert "w(0)" not in pendulums["none"].summary()


def test_closure_does_not_depend_on_w0(pendulums):
    # exact: the check covers (3-5), which holds w = 0; the limitation states the integral term's bound
    from dracon.verify.closure import INTEGRAL_LIMITATION, closure

    a, b = closure(pendulums["none"]), closure(pendulums["holding"])
    assert [j.to_dict() for j in a.joints] == [j.to_dict() for j in b.joints]
    assert a.limitation == INTEGRAL_LIMITATION
    bound = (HOLDING + 10.0) ** 2 / 100.0  # (|w0| + rho)^2 / alpha of the pendulum
    assert b.limitation.startswith(INTEGRAL_LIMITATION) and f"{bound:.4g}" in b.limitation


def test_tune_w0_bad_input_names_w0():
    with pytest.raises(DesignError) as exc:
        api.tune(case="yuan-book-1988", tolerance=0.0, w0=["holding", float("nan")])
    text = str(exc.value)
    assert "w0[1]" in text and "tolerance" in text  # every problem at once
    with pytest.raises(DesignError, match="w0: must be 1 or 2"):
        api.tune(case="yuan-book-1988", tolerance=0.01, w0=[1.0, 2.0, 3.0])


def test_writer_round_trips_w0(pendulums, tmp_path):
    from dracon.tune import design_toml

    text = design_toml(pendulums["holding"], text=PENDULUM.replace("W0LINE", 'w0 = "holding"'))
    again = loads_design(text)
    assert again.joints[0].w0 == "holding" and "deviation" in text
    text0 = design_toml(pendulums["none"], text=PENDULUM.replace("W0LINE", ""))
    assert "w0 =" not in text0  # w0 = 0 is not written


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler (gcc) on PATH")
def test_generated_c_starts_at_w0_and_matches_python(pendulums, tmp_path):
    # tolerance: 1e-9 of each signal's scale, as the software-in-the-loop check (cvodes at rtol 1e-14)
    from dracon.codegen.reference_run import sampled_run

    dr = pendulums["holding"]
    gen = generate(dr)
    assert repr(float(initial_integral(dr)[0])) in gen.files[f"{gen.prefix}_arm.c"]
    for name, text in gen.files.items():
        (tmp_path / name).write_text(text)
    srcs = [n for n in gen.files if n.endswith(".c")]
    subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", *srcs, "-o", "example", "-lm"], cwd=tmp_path,
                   check=True, capture_output=True)
    out = subprocess.run([tmp_path / "example", "--trace"], capture_output=True, text=True, check=True).stdout
    T = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    ref = sampled_run(dr, gen.period, gen.t_end)
    assert T.shape == (len(ref.t), 5)
    assert T[0, 3] == initial_integral(dr)[0]
    for j, sig in enumerate((ref.q, ref.dq, ref.w, ref.tau)):
        assert np.max(np.abs(T[:, 1 + j:2 + j] - sig)) <= 1e-9 * np.max(np.abs(sig)), j


def test_report_gains_section_states_w0(pendulums):
    from dracon.reports.content import gains_section

    def paras(section):
        return [b.text for b in section.blocks if hasattr(b, "text") and isinstance(b.text, str)]

    held = paras(gains_section(pendulums["holding"].to_dict()))
    assert any("w(0) = " in p and "deviation" in p for p in held)
    assert not any("w(0)" in p for p in paras(gains_section(pendulums["none"].to_dict())))


def test_cli_tune_bad_w0_exits_2(capsys):
    from dracon.cli import main

    assert main(["tune", "--case", "yuan-book-1988", "--tolerance", "0.01", "--w0", "hold"]) == 2
    assert "--w0" in capsys.readouterr().err


def test_tune_candidates_keep_w0(pendulums):
    # exact: a candidate replaces the gains only; with_w0 sets every joint's w0
    from dracon.tune import Knobs, candidate_result, with_w0

    base = replace(pendulums["none"], design=with_w0(pendulums["none"].design, "holding"))
    c = candidate_result(base, base.beta, Knobs((12.0,), (1.0,), (0.5,), (0.1,)), [10.0])
    assert c.design.joints[0].w0 == "holding"
    assert initial_integral(c)[0] == pytest.approx(HOLDING, rel=1e-12)
    assert with_w0(base.design, [-3]).joints[0].w0 == -3.0
