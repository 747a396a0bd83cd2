"""Monte-Carlo robustness of a design: payload, link masses and initial offsets drawn at random.

Each run is the sampled-data run of (3-13) through the design's drive
(:class:`~dracon.simulate.sampled.FixedStepSampled`: the plant's payload and
mass scales are parameters of one CasADi graph, compiled once per worker),
on a plant with

- a payload ~ U(payload_lo, payload_hi) kg at the tip,
- each link's mass and inertia scaled by s_k ~ U(scale_lo, scale_hi),
- each joint's initial position offset by ~ U(-offset, offset) rad,

drawn from ``np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,)))``
for run i (the i-th child of ``SeedSequence(seed).spawn``): a run's
parameters depend on its index and the seed only, so the results do not
depend on how the runs are split among workers, which are merged in run
order. Workers are local processes (``concurrent.futures``) or the workers
of a running Dask scheduler (``dask.distributed``).
"""

from __future__ import annotations

import hashlib
import math
import os
import pickle
import time
from dataclasses import dataclass

import numpy as np

from dracon.errors import DesignError
from dracon.results import Result, jsonable

from .options import SimOptions, SimulationError
from .sampled import FixedStepSampled

__all__ = ["StudySpec", "Perturbation", "RunOutcome", "StudyJob", "RobustnessResult", "run_study",
           "evaluate_chunk", "timed_chunk", "execution_problems", "MAX_RUNS", "MAX_WORKERS", "CONNECT_TIMEOUT"]

MAX_RUNS = 100_000  # runs of one study (at ~10-50 ms each, hours on one machine)
MAX_WORKERS = 64
CONNECT_TIMEOUT = 5.0  # s to reach a Dask scheduler


def _finite(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _range_problems(name, v, lo_min, strict, hi_max):
    """Problems of a (lo, hi) range parameter."""
    if not (isinstance(v, (tuple, list)) and len(v) == 2 and all(_finite(x) for x in v)):
        return [f"{name}: must be two finite numbers LO,HI, got {v!r}"]
    lo, hi = (float(x) for x in v)
    out = []
    if lo > hi:
        out.append(f"{name}: inverted range, LO = {lo:g} > HI = {hi:g}")
    if (lo <= lo_min) if strict else (lo < lo_min):
        out.append(f"{name}: LO must be {'>' if strict else '>='} {lo_min:g}, got {lo:g}")
    if hi > hi_max:
        out.append(f"{name}: HI must be <= {hi_max:g}, got {hi:g}")
    return out


@dataclass(frozen=True)
class Perturbation:
    """The plant and start of one run: payload (kg), mass scale and q offset per joint."""

    index: int
    payload: float
    mass_scale: tuple
    q_offset: tuple

    def to_dict(self):
        return {"index": self.index, "payload": self.payload, "mass_scale": list(self.mass_scale),
                "q_offset": list(self.q_offset)}


@dataclass(frozen=True)
class StudySpec:
    """What to draw, how many runs, from which seed.

    Parameters
    ----------
    runs : int
        1 <= runs <= ``MAX_RUNS``.
    payload : (float, float)
        Tip payload range, kg (0 <= LO <= HI <= 1e6).
    mass_scale : (float, float)
        Range of each link's mass factor (0 < LO <= HI <= 1e3).
    offset : float
        Initial position offsets are drawn in [-offset, offset] rad (0 <= offset <= pi).
    seed : int
        >= 0.

    Raises
    ------
    DesignError
        Every invalid parameter, by name.
    """

    runs: int = 100
    payload: tuple = (0.0, 0.0)
    mass_scale: tuple = (1.0, 1.0)
    offset: float = 0.0
    seed: int = 0

    def __post_init__(self):
        out = []
        if not (isinstance(self.runs, int) and not isinstance(self.runs, bool)):
            out.append(f"runs: must be a whole number, got {self.runs!r}")
        elif not 1 <= self.runs <= MAX_RUNS:
            out.append(f"runs: must be in [1, {MAX_RUNS}], got {self.runs}")
        out += _range_problems("payload", self.payload, 0.0, False, 1e6)
        out += _range_problems("mass_scale", self.mass_scale, 0.0, True, 1e3)
        if not _finite(self.offset) or not 0 <= self.offset <= math.pi:
            out.append(f"offset: must be a number of radians in [0, pi], got {self.offset!r}")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            out.append(f"seed: must be a whole number >= 0, got {self.seed!r}")
        if out:
            raise DesignError(out)
        object.__setattr__(self, "payload", tuple(float(x) for x in self.payload))
        object.__setattr__(self, "mass_scale", tuple(float(x) for x in self.mass_scale))
        object.__setattr__(self, "offset", float(self.offset))

    def perturbation(self, index, n):
        """Run ``index``'s parameters on an ``n``-joint arm (from the seed and the index only)."""
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(int(index),)))
        payload = float(rng.uniform(*self.payload))
        scale = tuple(float(x) for x in rng.uniform(*self.mass_scale, size=n))
        off = tuple(float(x) for x in rng.uniform(-self.offset, self.offset, size=n))
        return Perturbation(int(index), payload, scale, off)

    def to_dict(self):
        return {"runs": self.runs, "payload": list(self.payload), "mass_scale": list(self.mass_scale),
                "offset": self.offset, "seed": self.seed}


@dataclass(frozen=True)
class RunOutcome:
    """What one run gave, per joint (errors desired minus plant, rad; torque N m; time s)."""

    perturbation: Perturbation
    max_abs_error: tuple
    final_error: tuple
    peak_abs_torque: tuple
    peak_abs_demand: tuple
    time_saturated: tuple
    diverged: bool = False

    @property
    def worst_error(self):
        """float: max over joints of max |e_q| (inf when diverged)."""
        return math.inf if self.diverged else max(self.max_abs_error)

    def to_dict(self):
        return {**self.perturbation.to_dict(), "max_abs_error": list(self.max_abs_error),
                "final_error": list(self.final_error), "peak_abs_torque": list(self.peak_abs_torque),
                "peak_abs_demand": list(self.peak_abs_demand), "time_saturated": list(self.time_saturated),
                "diverged": self.diverged}


def _outcome(pert, run):
    e = run.qd - run.q
    h = run.info["period"]
    sat = (np.zeros(e.shape[1]) if run.saturated is None
           else np.count_nonzero(run.saturated[:-1], axis=0) * h)  # held samples x h
    return RunOutcome(pert, _floats(np.max(np.abs(e), axis=0)), _floats(e[-1]),
                      _floats(np.max(np.abs(run.tau), axis=0)), _floats(np.max(np.abs(run.demand), axis=0)),
                      _floats(sat))


def _floats(a):
    return tuple(float(x) for x in a)


def _diverged(pert, n):
    inf = (math.inf,) * n
    return RunOutcome(pert, inf, inf, inf, inf, inf, diverged=True)


@dataclass(frozen=True)
class StudyJob:
    """Everything a worker needs (picklable): the design, the sampling, the drive, the draws.

    ``key`` identifies the compiled evaluator in a worker's cache: a digest
    of what the evaluator depends on (design, period, options, drive; not the
    draws), computed once by :meth:`make` in the driver and carried as a
    string, so it is the same in every process (a digest of the job as a
    worker unpickled it could differ, and would make the worker compile again).

    ``result`` is the driver's DesignResult pickled under CasADi's pickle
    context (bytes; empty when not given or not picklable): a Dask worker
    that did not fork from the driver unpickles it in milliseconds instead
    of deriving the design again (seconds to minutes for a 6-joint URDF arm).
    """

    design: object
    period: float
    options: SimOptions
    spec: StudySpec
    drive: object = None  # DriveModel; None: the design's [drive]
    key: str = ""
    result: bytes = b""

    @classmethod
    def make(cls, design, period, options, spec, drive=None, design_result=None):
        """The job with its ``key`` (and ``design_result`` pickled, when given)."""
        key = hashlib.sha256(pickle.dumps((design, float(period), options, drive))).hexdigest()
        return cls(design, float(period), options, spec, drive, key, _pickled_result(design_result))

    def design_result(self):
        """The DesignResult of the job: unpickled from ``result``, else derived from ``design``."""
        if self.result:
            import casadi as ca

            with ca.global_unpickle_context():
                return pickle.loads(self.result)
        from dracon.design.synthesis import compute_design

        return compute_design(self.design)


def _pickled_result(design_result):
    """bytes of ``design_result`` under CasADi's pickle context (b"" for None or what cannot be pickled)."""
    if design_result is None:
        return b""
    import casadi as ca

    try:
        with ca.global_pickle_context():
            return pickle.dumps(design_result)
    except Exception:  # noqa: BLE001 - any unpicklable part: the worker derives the design instead
        return b""


class _Evaluators:
    """Per-process cache: one compiled evaluator per job key (the last one)."""

    def __init__(self):
        import threading

        self.cache = {}
        self.lock = threading.Lock()  # Dask workers may be threads of one process

    def peek(self, job):
        """The cached evaluator of ``job``, or None."""
        return self.cache.get(job.key)

    def get(self, job, design_result=None):
        """The evaluator of ``job``: cached, else built from ``design_result`` (else the job's) and compiled."""
        with self.lock:
            if job.key not in self.cache:
                if design_result is None:  # a worker that did not inherit the driver's
                    design_result = job.design_result()
                self.cache.clear()  # one study at a time per process
                self.cache[job.key] = FixedStepSampled(design_result, job.period, job.options, drive=job.drive,
                                                       jit=True)
            return self.cache[job.key]


EVALUATORS = _Evaluators()


def evaluate_chunk(job, indices):
    """The outcomes of runs ``indices`` of ``job`` (a worker's task), in that order.

    Parameters
    ----------
    job : StudyJob
    indices : sequence of int

    Returns
    -------
    list of RunOutcome
    """
    ev = EVALUATORS.get(job)
    n = job.design.n
    out = []
    for i in indices:
        pert = job.spec.perturbation(i, n)
        try:
            run = ev.run(pert.payload, pert.mass_scale, pert.q_offset)
        except SimulationError:
            out.append(_diverged(pert, n))
            continue
        out.append(_outcome(pert, run))
    return out


def timed_chunk(job, indices):
    """(outcomes, CPU seconds, process id) of :func:`evaluate_chunk` (what the workers run).

    The CPU seconds are the calling thread's: a Dask worker's own threads
    (communication, heartbeats) are not counted.
    """
    c0 = time.thread_time()
    out = evaluate_chunk(job, indices)
    return out, time.thread_time() - c0, os.getpid()


class _Tally:
    """CPU seconds of the runs per process, and the progress lines."""

    def __init__(self, progress):
        self.progress, self.cpu = progress, {}

    def add(self, part):
        outcomes, cpu, pid = part
        self.cpu[pid] = self.cpu.get(pid, 0.0) + cpu
        self.progress.add(outcomes)
        return outcomes


def _chunks(runs, workers):
    """Runs cut into about 16 chunks per worker: the last ones balance the load."""
    size = max(1, math.ceil(runs / (16 * workers)))
    return [list(range(a, min(a + size, runs))) for a in range(0, runs, size)]


class _Progress:
    """Progress lines of a study (runs done, worst so far, time, time left), at most one a second."""

    def __init__(self, say, runs):
        self.say, self.runs, self.t0, self.last = say, runs, time.perf_counter(), -math.inf
        self.done, self.worst = 0, 0.0

    def add(self, outcomes):
        if self.say is None:
            return
        self.done += len(outcomes)
        self.worst = max([self.worst] + [o.worst_error for o in outcomes])
        now = time.perf_counter()
        if now - self.last < 1.0 and self.done < self.runs:
            return
        self.last = now
        el = now - self.t0
        left = el * (self.runs - self.done) / max(self.done, 1)
        self.say(f"  ... robustness: {self.done} of {self.runs} runs, worst max|e_q| so far {self.worst:.4g} rad, "
                 f"{el:.1f} s, about {left:.0f} s left")


def _local(job, workers, tally):
    """Outcomes in run order, on this process (1 worker) or ``workers`` forked processes."""
    chunks = _chunks(job.spec.runs, workers)
    workers = min(workers, len(chunks))  # a small study: fewer processes (one chunk runs here)
    if workers == 1:
        return [o for c in chunks for o in tally.add(timed_chunk(job, c))]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("fork") if "fork" in multiprocessing.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futs = [pool.submit(timed_chunk, job, c) for c in chunks]
        parts = {f: tally.add(f.result()) for f in as_completed(futs)}
    return [o for f in futs for o in parts[f]]  # in chunk order


def _dask(job, address, tally):
    from dracon.verify.certify.parallel import connect

    try:
        client = connect(address, CONNECT_TIMEOUT)
    except ConnectionError as exc:
        raise DesignError([str(exc)]) from None
    try:
        nworkers = max(1, len(client.scheduler_info().get("workers", {})))
        chunks = _chunks(job.spec.runs, nworkers)
        remote = client.scatter(job, broadcast=True)
        futures = client.map(timed_chunk, [remote] * len(chunks), chunks, pure=False)
        parts = [tally.add(f.result()) for f in futures]  # in chunk order (progress too)
    finally:
        client.close()
    return [o for p in parts for o in p], nworkers


def _stats(values):
    a = np.asarray(values, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"min": math.nan, "median": math.nan, "p95": math.nan, "max": math.nan, "mean": math.nan}
    return {"min": float(a.min()), "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max()), "mean": float(a.mean())}


@dataclass(frozen=True, repr=False)
class RobustnessResult(Result):
    """A Monte-Carlo study: every run's outcome, their distribution, the worst run.

    Attributes
    ----------
    design_name : str
    spec : StudySpec
    period : float
    drive : str
        The drive's description.
    joints : tuple of str
    outcomes : tuple of RunOutcome
        In run order.
    worst : RunOutcome
        Largest max |e_q| over the joints (a diverged run first).
    worst_run : Run
        The worst run again, with its signals (for the figure).
    execution : dict
        Where it ran (``local`` processes or a ``dask`` scheduler, workers),
        wall time, seconds building the evaluator here (``setup_s``; ~0 when
        this process already compiled it), CPU seconds of the runs in all and
        per process, the plant integrator.
    """

    design_name: str
    spec: StudySpec
    period: float
    drive: str
    joints: tuple
    outcomes: tuple
    worst: RunOutcome
    worst_run: object
    execution: dict

    def headline(self):
        return (f"robustness of {self.design_name}: {len(self.outcomes)} runs, "
                f"worst max|e_q| = {self.worst.worst_error:.3g} rad")

    def distribution(self):
        """dict: per quantity, per joint, min / median / p95 / max / mean over the runs (finite ones)."""
        out = {}
        for key in ("max_abs_error", "final_error", "peak_abs_torque", "peak_abs_demand", "time_saturated"):
            out[key] = {j: _stats([(abs if key == "final_error" else float)(getattr(o, key)[i])
                                   for o in self.outcomes]) for i, j in enumerate(self.joints)}
        return out

    @property
    def diverged(self):
        """int: runs whose loop diverged."""
        return sum(o.diverged for o in self.outcomes)

    def to_dict(self):
        return jsonable({"case": self.design_name, "spec": self.spec.to_dict(), "period": self.period,
                         "drive": self.drive, "joints": list(self.joints), "diverged": self.diverged,
                         "distribution": self.distribution(), "worst": self.worst.to_dict(),
                         "execution": self.execution, "runs": [o.to_dict() for o in self.outcomes]})

    def summary(self):
        sp = self.spec
        lines = [f"robustness of {self.design_name}: {sp.runs} runs (seed {sp.seed}), payload "
                 f"{sp.payload[0]:g}..{sp.payload[1]:g} kg, mass scale {sp.mass_scale[0]:g}..{sp.mass_scale[1]:g}, "
                 f"offset +-{sp.offset:g} rad; h = {self.period:g} s, {self.drive}",
                 f"{'quantity':<18} {'joint':<10} {'min':>10} {'median':>10} {'p95':>10} {'max':>10}"]
        names = {"max_abs_error": "max|e_q| rad", "final_error": "|final e_q| rad",
                 "peak_abs_torque": "peak|tau| N m", "peak_abs_demand": "peak demand N m",
                 "time_saturated": "saturated s"}
        for key, per_joint in self.distribution().items():
            for j, st in per_joint.items():
                lines.append(f"{names[key]:<18} {j:<10} {st['min']:>10.4g} {st['median']:>10.4g} "
                             f"{st['p95']:>10.4g} {st['max']:>10.4g}")
        w = self.worst
        p = w.perturbation
        lines.append(f"worst run #{p.index}: max|e_q| = {w.worst_error:.4g} rad; payload {p.payload:.4g} kg, "
                     f"mass scale {[round(x, 4) for x in p.mass_scale]}, q offset {[round(x, 5) for x in p.q_offset]}"
                     f" (reproduce: --seed {sp.seed}, run index {p.index})")
        if self.diverged:
            lines.append(f"DIVERGED: {self.diverged} of {sp.runs} runs")
        ex = self.execution
        lines.append(f"ran on {ex['where']} with {ex['workers']} worker(s) in {ex['wall_time_s']:.3g} s "
                     f"({ex['integrator']})")
        return "\n".join(lines)


def execution_problems(workers=1, scheduler=None):
    """list of str: what is wrong with ``workers`` and ``scheduler`` (by name)."""
    problems = []
    if not (isinstance(workers, int) and not isinstance(workers, bool) and 1 <= workers <= MAX_WORKERS):
        problems.append(f"workers: must be a whole number in [1, {MAX_WORKERS}], got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        problems.append(f"scheduler: must be an address such as tcp://host:8786, got {scheduler!r}")
    if scheduler is not None and workers != 1:
        problems.append("workers: give workers or a scheduler, not both")
    return problems


def run_study(design_result, spec, *, period=1e-3, options=None, workers=1, scheduler=None, drive=None,
              progress=None):
    """Run a Monte-Carlo study of a design.

    Parameters
    ----------
    design_result : DesignResult
    spec : StudySpec
    period : float
        Sampling period h, s.
    options : SimOptions, optional
        Its ``t_end`` (payload, mass scale and offsets come from the draws).
    workers : int
        Local worker processes (1: in this process), 1 <= workers <= ``MAX_WORKERS``.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``) instead of local workers.
    drive : DriveModel, optional
        Default: the design's ``[drive]``.
    progress : callable(str), optional
        Receives a line at most every second: runs done, worst max|e_q| so
        far, seconds, seconds left (estimated).

    Returns
    -------
    RobustnessResult

    Raises
    ------
    DesignError
        Bad workers / scheduler (by name), or a scheduler that does not
        answer within ``CONNECT_TIMEOUT`` s.
    """
    problems = execution_problems(workers, scheduler)
    if problems:
        raise DesignError(problems)
    d = design_result.design
    opts = (options or SimOptions()).resolved(d)
    # A Dask worker gets the design result with the job (local workers fork and inherit it).
    job = StudyJob.make(d, float(period), opts, spec, None if drive is None else drive.checked(d.robot),
                        design_result=None if scheduler is None else design_result)
    t0 = time.perf_counter()
    tally = _Tally(_Progress(progress, spec.runs))
    if scheduler is None:
        # Compiled here once, from the design result at hand (cached for the
        # next study of the same design); forked workers inherit it.
        EVALUATORS.get(job, design_result)
        setup = time.perf_counter() - t0
        outcomes = _local(job, workers, tally)
        where, nw = "local processes" if workers > 1 else "this process", workers
    else:
        setup = 0.0
        outcomes, nw = _dask(job, scheduler, tally)
        where = f"dask scheduler {scheduler}"
    wall = time.perf_counter() - t0
    worst = max(outcomes, key=lambda o: (o.worst_error, -o.perturbation.index))
    # The worst run again, with its signals: on this process's evaluator, else one
    # built uncompiled (the same expressions; cheaper than compiling for one run).
    ev = EVALUATORS.peek(job) or FixedStepSampled(design_result, job.period, job.options, drive=drive)
    p = worst.perturbation
    try:
        worst_run = ev.run(p.payload, p.mass_scale, p.q_offset)
    except SimulationError:
        worst_run = None
    execution = {"where": where, "workers": nw, "wall_time_s": wall, "setup_s": setup,
                 "runs_cpu_s": sum(tally.cpu.values()), "cpu_s_per_process": sorted(tally.cpu.values(), reverse=True),
                 "integrator": f"{ev.m} RK4 steps per period{', compiled' if ev.compiled else ''}"}
    return RobustnessResult(d.name, spec, float(period), ev.drive_model.describe(), tuple(j.name for j in d.joints),
                            tuple(outcomes), worst, worst_run, execution)
