"""Tests of the Monte-Carlo robustness study (simulate/robustness.py, the parametric plant, the CLI).

References: the plant derived for each perturbation separately, the
cvodes sampled-data run, numpy's SeedSequence.spawn, and the study run with
other numbers of workers. Each test states its tolerance.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dracon import api
from dracon.cli import main
from dracon.design.drive_model import DriveModel
from dracon.design.dynamics import derive
from dracon.errors import DesignError
from dracon.simulate import SimOptions, perturbed_chain, run_sampled
from dracon.simulate.plant import ParametricPlant
from dracon.simulate.robustness import MAX_RUNS, StudyJob, StudySpec, run_study
from dracon.simulate.sampled import FixedStepSampled

SPEC = StudySpec(runs=6, payload=(0.0, 10.0), mass_scale=(0.8, 1.2), offset=0.02, seed=7)
OPTS = SimOptions(t_end=1.0, baselines=False, check=False)


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


@pytest.fixture(scope="module")
def study(paper):
    return run_study(paper, SPEC, period=1e-3, options=OPTS, workers=1)


def _max(a):
    return float(np.max(np.abs(a)))


def test_parametric_plant_equals_each_derived_plant(paper):
    # fd(q, dq, tau, theta) against derive(perturbed_chain(...)).fd at random
    # states. Tolerance 1e-12 relative (the same sums, regrouped).
    chain = paper.dynamics.chain
    P = ParametricPlant(chain)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, dq, tau = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2) * 2000
        pay, s = rng.uniform(0, 20), rng.uniform(0.5, 1.5, 2)
        a = np.array(P.fd(q, dq, tau, P.theta(pay, s, 2))).ravel()
        b = np.array(derive(perturbed_chain(chain, pay, s)).fd(q, dq, tau)).ravel()
        assert _max(a - b) <= 1e-12 * _max(b)


def test_run_parameters_from_seed_and_index_only():
    # Run i's draws are those of SeedSequence(seed).spawn(N)[i] (numpy's own
    # spawning, drawn here independently), inside the ranges.
    children = np.random.SeedSequence(SPEC.seed).spawn(SPEC.runs)
    for i in range(SPEC.runs):
        rng = np.random.default_rng(children[i])
        want_payload = rng.uniform(0.0, 10.0)
        want_scale = rng.uniform(0.8, 1.2, size=2)
        want_off = rng.uniform(-0.02, 0.02, size=2)
        p = SPEC.perturbation(i, 2)
        assert p.payload == want_payload and p.mass_scale == tuple(want_scale) and p.q_offset == tuple(want_off)
    assert SPEC.perturbation(3, 2) != StudySpec(runs=6, payload=(0.0, 10.0), seed=8).perturbation(3, 2)


def test_fixed_step_run_agrees_with_the_cvodes_run(paper):
    # RK4 (4 steps per ms) on the parametric plant against cvodes (rtol
    # 1e-11) on the derived perturbed plant, with delay, filtered velocity
    # and saturation (no encoder: a count flip would be a legitimate
    # difference). Tolerance 1e-7 rad on q, 1e-4 relative on tau.
    drive = DriveModel(velocity="filter", velocity_time_constant=0.005, delay=1, torque_limit=[3000.0, 1000.0])
    F = FixedStepSampled(paper, 1e-3, OPTS, drive=drive)
    a = F.run(7.5, [1.15, 0.85], [0.01, -0.02])
    b = run_sampled(paper, 1e-3, SimOptions(t_end=1.0, payload=7.5, mass_scale=(1.15, 0.85),
                                            q_offset=(0.01, -0.02), rtol=1e-11, atol=1e-12), drive=drive)
    assert _max(a.q - b.q) < 1e-7
    assert _max(a.tau - b.tau) < 1e-4 * _max(b.tau)
    assert a.saturated.any()


def test_outcome_matches_the_run_it_summarizes(paper, study):
    # The study's outcome of run 2 against the cvodes run of the same
    # parameters: max |e_q|, final e_q and peak torque. Tolerance 1e-6.
    p = study.outcomes[2].perturbation
    r = run_sampled(paper, 1e-3, SimOptions(t_end=1.0, payload=p.payload, mass_scale=p.mass_scale,
                                            q_offset=p.q_offset, rtol=1e-11, atol=1e-12))
    e = r.qd - r.q
    o = study.outcomes[2]
    assert np.allclose(o.max_abs_error, np.max(np.abs(e), axis=0), atol=1e-6, rtol=0)
    assert np.allclose(o.final_error, e[-1], atol=1e-6, rtol=0)
    assert np.allclose(o.peak_abs_torque, np.max(np.abs(r.tau), axis=0), rtol=1e-6)
    # The worst run is the largest error, and its signals are that run's.
    assert study.worst.worst_error == max(x.worst_error for x in study.outcomes)
    assert _max(np.max(np.abs(study.worst_run.qd - study.worst_run.q), axis=0)
                - np.array(study.worst.max_abs_error)) < 1e-12


def test_results_do_not_depend_on_the_number_of_workers(paper, study):
    # 1 worker (this process) against 2 local processes: the same outcomes,
    # bit for bit (deterministic per-run draws, merged in run order).
    two = run_study(paper, SPEC, period=1e-3, options=OPTS, workers=2)
    assert two.to_dict()["runs"] == study.to_dict()["runs"]
    assert two.execution["workers"] == 2
    assert len(two.execution["cpu_s_per_process"]) == 2  # both processes ran some


def test_dask_local_cluster_gives_the_same_results(paper, study):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=False, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        res = run_study(paper, SPEC, period=1e-3, options=OPTS, scheduler=cluster.scheduler_address)
    assert res.to_dict()["runs"] == study.to_dict()["runs"]
    assert res.execution["where"].startswith("dask")


def test_dask_job_carries_the_design_result(paper, monkeypatch):
    # A Dask worker does not fork from the driver: the job it receives (pickled, as Dask sends it)
    # must give it the driver's design result without deriving the design again, and that result
    # must run the same loop bit for bit (the driver's and the worker's runs of one perturbation).
    import pickle

    import dracon.design.synthesis as synthesis

    opts = OPTS.resolved(paper.design)
    job = pickle.loads(pickle.dumps(StudyJob.make(paper.design, 1e-3, opts, SPEC, design_result=paper)))
    assert job.result and not StudyJob.make(paper.design, 1e-3, opts, SPEC).result

    def derive_again(design):
        raise AssertionError("the worker derived the design again")

    monkeypatch.setattr(synthesis, "compute_design", derive_again)
    mine = job.design_result()
    p = SPEC.perturbation(3, 2)
    a = FixedStepSampled(paper, 1e-3, opts).run(p.payload, p.mass_scale, p.q_offset)
    b = FixedStepSampled(mine, 1e-3, opts).run(p.payload, p.mass_scale, p.q_offset)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)  # tolerance: none (same expressions)


def test_unreachable_scheduler_is_a_clear_error(paper):
    # Nothing listens on port 9 (discard) of localhost: refused or timed out.
    pytest.importorskip("distributed")
    with pytest.raises(DesignError) as exc:
        run_study(paper, StudySpec(runs=1), options=OPTS, scheduler="tcp://127.0.0.1:9")
    assert exc.value.problems[0].startswith("scheduler: no Dask scheduler answered at 'tcp://127.0.0.1:9'")


def test_a_malformed_scheduler_address_is_refused_before_dask(paper, capfd):
    # No Dask Client is made (a failed one prints a traceback from its clean-up at exit).
    pytest.importorskip("distributed")
    for address, why in (("notaurl", ""), ("127.0.0.1:99999", ": Port out of range 0-65535"), ("tcp://:8786", "")):
        with pytest.raises(DesignError) as exc:
            run_study(paper, StudySpec(runs=1), options=OPTS, scheduler=address)
        assert exc.value.problems == [f"scheduler: {address!r} is not a scheduler address: expected "
                                      f"tcp://HOST:PORT (or HOST:PORT){why}"]
    import gc

    gc.collect()  # a half-made Client's clean-up would run (and print) here
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.parametrize("kw, head", [
    ({"runs": 0}, "runs: must be in [1, "),
    ({"runs": MAX_RUNS + 1}, f"runs: must be in [1, {MAX_RUNS}]"),
    ({"runs": 2.5}, "runs: must be a whole number"),
    ({"payload": (5.0, 1.0)}, "payload: inverted range"),
    ({"payload": (-1.0, 1.0)}, "payload: LO must be >= 0"),
    ({"mass_scale": (0.0, 1.0)}, "mass_scale: LO must be > 0"),
    ({"mass_scale": (1.2, 0.8)}, "mass_scale: inverted range"),
    ({"payload": (0.0, float("nan"))}, "payload: must be two finite numbers"),
    ({"offset": -0.1}, "offset: must be a number of radians"),
    ({"seed": -1}, "seed: must be a whole number >= 0"),
])
def test_bad_study_parameters(kw, head):
    with pytest.raises(DesignError) as exc:
        StudySpec(**kw)
    assert any(p.startswith(head) for p in exc.value.problems), exc.value.problems


def test_cli_reports_every_bad_flag(capsys):
    code = main(["robustness", "--runs", "0", "--payload", "5,1", "--mass-scale=0.5", "--workers", "0", "--json"])
    assert code == 2
    errs = json.loads(capsys.readouterr().out)["errors"]
    for head in ("--runs: must be in", "--payload: inverted range", "--mass-scale: must be two finite",
                 "--workers: must be a whole number"):
        assert any(e.startswith(head) for e in errs), (head, errs)
    assert main(["robustness", "--runs", "2", "--workers", "2", "--scheduler", "tcp://x:1"]) == 2  # exclusive


def test_cli_study_json_and_figures(tmp_path, capsys):
    code = main(["robustness", "--runs", "3", "--payload", "0,10", "--offset", "0.01", "--seed", "4",
                 "--out", str(tmp_path), "--json", "--progress"])
    assert code == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert "3 of 3 runs" in cap.err  # --progress: progress on stderr beside the JSON
    assert [r["index"] for r in out["runs"]] == [0, 1, 2]
    assert out["spec"]["seed"] == 4 and out["diverged"] == 0
    assert set(out["distribution"]) == {"max_abs_error", "final_error", "peak_abs_torque", "peak_abs_demand",
                                        "time_saturated"}
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["robustness_errors.png", "robustness_errors.svg", "robustness_worst.png",
                     "robustness_worst.svg"]
    worst = max(out["runs"], key=lambda r: max(r["max_abs_error"]))
    assert out["worst"]["index"] == worst["index"]


def test_drive_override_reaches_every_run(paper):
    # A torque limit given to the study saturates every run: peak |tau| is
    # the limit exactly and time saturated > 0 (the paper's move asks for
    # more than 2500 N m at the shoulder).
    res = api.robustness(paper, runs=2, payload=(5.0, 10.0), drive=DriveModel(torque_limit=[2500.0, 1e5]))
    for o in res.outcomes:
        assert o.peak_abs_torque[0] == 2500.0 and o.peak_abs_demand[0] > 2500.0
        assert o.time_saturated[0] > 0.0 and o.time_saturated[1] == 0.0
    assert "torque limit" in res.drive
