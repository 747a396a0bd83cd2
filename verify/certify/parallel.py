"""Evaluation of the branch and bound's cells in this process, on local worker processes or on a Dask cluster.

The branch and bound (:mod:`dracon.verify.certify.branch`) runs in rounds:
the driver bisects a batch of cells, has an *evaluator* bound the children
(``evaluator.evaluate(backend, lo, hi, comp)``) and merges the result into
its pool. Only the evaluation is farmed out, so the search itself (which
cells, in which order, with which bounds) stays on the driver. The
evaluator is an argument of the search (``Goal.evaluator``; ``verify``
passes the one its run owns): nothing in this module holds a current one.

Why the numbers do not depend on the number of workers: a back end bounds
each cell of a batch on its own (every step of the float tape, of the affine
forms and of the quadratic path acts row by row; no quantity of one cell
enters another's), so evaluating a batch in contiguous parts and
concatenating the parts in their original order gives the same arrays, bit
for bit, as evaluating it at once. ``tests/test_scale.py`` checks the
identity on whole verification runs for 1 and 2 local workers and for a
Dask ``LocalCluster``.

Three evaluators, each a context manager owned by one run (closed at its end):

- :class:`Serial`: in the calling process;
- :class:`LocalWorkers`: ``n`` processes in all, this one and ``n - 1``
  worker processes (forked where the platform allows: they start with
  dracon, numpy and CasADi already imported), started on the first batch
  big enough to split and kept for the run. A batch of ``k >= MIN_SPLIT``
  cells is cut into ``n`` contiguous parts of equal size; each worker bounds
  one while this process bounds the last, so no core waits for the driver.
- :class:`DaskWorkers`: the workers of an existing ``dask.distributed``
  scheduler at an address (one part per Dask worker; this process waits).

A back end travels to a worker as bytes pickled once per back end (under
CasADi's pickle context) and is sent to each worker once; the parts carry
only the cells. A back end that cannot be pickled is evaluated in the
calling process (same numbers).

Whole tasks: :meth:`LocalWorkers.ahead` forks ``n`` workers that run
``fn(i)`` for a list of tasks, each worker taking the next index when it is
free (:class:`ForkedTasks`); ``verify`` gives them the quantities that need
nothing from each other, computed by the same code from the same inputs as
the serial run would, so the numbers do not change either.

:meth:`stats` of an evaluator says where the time went: cells bounded here
and on the workers, CPU seconds of each, seconds waiting for the workers,
start-up and transfer (:class:`WorkerStats`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
import signal
import time
import traceback

import numpy as np

from dracon.results import Result, jsonable

__all__ = ["MIN_SPLIT", "Serial", "LocalWorkers", "DaskWorkers", "WorkerStats", "ForkedTasks", "make_workers",
           "connect", "default_workers", "evaluate_part"]

#: fewest cells of a batch worth splitting among workers (smaller batches are
#: bound in the calling process: a part must pay for its transfer)
MIN_SPLIT = 512
_CONNECT_SECONDS = 3.0
_CACHE_SIZE = 4
_worker_cache = {}  # on a Dask worker: key -> back end (the last _CACHE_SIZE unpickled)


def default_workers():
    """The number of cores this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclasses.dataclass(frozen=True, repr=False)
class WorkerStats(Result):
    """Where an evaluator's time went (a run's totals).

    Attributes
    ----------
    kind : str
        "serial", "local" or "dask".
    workers : int
        Processes bounding cells (this one included for "local").
    batches, split : int
        Batches evaluated; of them, split among the workers.
    cells_here, cells_away : int
        Cells bounded in this process / on the workers.
    cpu_here : float
        CPU seconds this process spent bounding cells.
    cpu_big : float
        Of ``cpu_here``, on batches of at least :data:`MIN_SPLIT` cells (the
        ones workers share; for a farm, this process's part of them): with
        the process's whole CPU time it gives the serial fraction.
    cpu_away : tuple of float
        CPU seconds each worker spent bounding cells ("local"; empty for Dask).
    wait : float
        Wall seconds this process waited for the workers after its own part.
    transfer : float
        Wall seconds spent pickling and sending parts, back ends and results.
    start : float
        Wall seconds starting the workers (or connecting to the scheduler).
    backends_sent, bytes_sent : int
        Back ends sent to workers, and the bytes of every message sent.
    tasks : int
        Whole tasks (e.g. certified quantities) run on forked workers (:meth:`LocalWorkers.ahead`).
    cpu_tasks : tuple of float
        CPU seconds each task worker spent on them.
    """

    kind: str
    workers: int
    batches: int
    split: int
    cells_here: int
    cells_away: int
    cpu_here: float
    cpu_big: float
    cpu_away: tuple
    wait: float
    transfer: float
    start: float
    backends_sent: int
    bytes_sent: int
    tasks: int = 0
    cpu_tasks: tuple = ()

    def headline(self):
        return f"{self.kind}, {self.workers} worker(s)"

    def to_dict(self):
        return jsonable({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})

    def summary(self):
        away = ", ".join(f"{c:.2f}" for c in self.cpu_away)
        return (f"{self.kind} evaluator, {self.workers} worker(s): {self.batches} batches ({self.split} split); "
                f"cells here {self.cells_here} ({self.cpu_here:.2f} s CPU, {self.cpu_big:.2f} s of it on batches "
                f">= {MIN_SPLIT} cells), on workers {self.cells_away}"
                f"{f' ({away} s CPU)' if away else ''}; waited {self.wait:.2f} s, transfer {self.transfer:.2f} s, "
                f"start {self.start:.2f} s, {self.backends_sent} back end(s), {self.bytes_sent / 1e6:.1f} MB sent"
                + (f"; {self.tasks} whole tasks on workers ({', '.join(f'{c:.2f}' for c in self.cpu_tasks)} s CPU)"
                   if self.tasks else ""))


class _Tally:
    """The mutable counters behind :class:`WorkerStats` (one per evaluator)."""

    def __init__(self, kind, workers):
        self.kind, self.workers = kind, workers
        self.batches = self.split = self.cells_here = self.cells_away = 0
        self.cpu_here = self.cpu_big = self.wait = self.transfer = self.start = 0.0
        self.cpu_away = []
        self.backends_sent = self.bytes_sent = 0
        self.tasks, self.cpu_tasks = 0, []

    def here(self, backend, lo, hi, comp, big=False):
        """Bound cells in this process, counted (``big``: a batch workers share)."""
        c0 = time.process_time()
        ev = backend.evaluate(lo, hi, comp)
        dt = time.process_time() - c0
        self.cpu_here += dt
        self.cpu_big += dt if big else 0.0
        self.cells_here += int(comp.size)
        return ev

    def freeze(self):
        return WorkerStats(self.kind, self.workers, self.batches, self.split, self.cells_here, self.cells_away,
                           self.cpu_here, self.cpu_big, tuple(self.cpu_away), self.wait, self.transfer, self.start,
                           self.backends_sent, self.bytes_sent, self.tasks, tuple(self.cpu_tasks))


def _pickled(backend):
    """(key, bytes) of a back end, or None when it cannot be pickled."""
    import casadi as ca
    import cloudpickle

    try:
        with ca.global_pickle_context():
            blob = cloudpickle.dumps(backend)
    except Exception:  # noqa: BLE001 - any failure means: evaluate here
        return None
    return hashlib.sha256(blob).hexdigest(), blob


def _unpickled(blob):
    import casadi as ca

    with ca.global_unpickle_context():
        return pickle.loads(blob)


def _merge(parts):
    """One batch from its parts, in position order (``count`` adds up)."""
    first = parts[0]
    vals = {}
    for f in dataclasses.fields(first):
        xs = [getattr(p, f.name) for p in parts]
        vals[f.name] = int(sum(xs)) if f.name == "count" else np.concatenate(xs)
    return type(first)(**vals)


def _cuts(k, parts):
    """Bounds of ``parts`` contiguous slices of ``k`` cells of (nearly) equal size."""
    edges = [k * i // parts for i in range(parts + 1)]
    return list(zip(edges[:-1], edges[1:]))


class _Evaluator:
    """What every evaluator shares: the context manager and the statistics."""

    workers = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def stats(self):
        """WorkerStats: the totals so far."""
        return self._tally.freeze()

    def close(self):
        """Release the workers (nothing to release here)."""


class Serial(_Evaluator):
    """Bound every batch in the calling process."""

    def __init__(self):
        self._tally = _Tally("serial", 1)

    def evaluate(self, backend, lo, hi, comp):
        """``backend.evaluate(lo, hi, comp)``."""
        self._tally.batches += 1
        return self._tally.here(backend, lo, hi, comp, comp.size >= MIN_SPLIT)


class _Farm(_Evaluator):
    """Split batches among workers: the pickled back ends, the ordered merge."""

    def __init__(self, kind, workers):
        self._tally = _Tally(kind, workers)
        self.workers = workers
        self._blobs = {}  # id(backend) -> (backend, (key, bytes) or None)

    def _blob(self, backend):
        hit = self._blobs.get(id(backend))
        if hit is None or hit[0] is not backend:
            if len(self._blobs) > 64:
                self._blobs.clear()
            t0 = time.perf_counter()
            hit = (backend, _pickled(backend))
            self._tally.transfer += time.perf_counter() - t0
            self._blobs[id(backend)] = hit
        return hit[1]

    def evaluate(self, backend, lo, hi, comp):
        """Bound a batch of cells: split among the workers when it has at least :data:`MIN_SPLIT` cells."""
        t = self._tally
        t.batches += 1
        k = comp.size
        kb = self._blob(backend) if k >= MIN_SPLIT and self.workers > 1 else None
        if kb is None:
            return t.here(backend, lo, hi, comp)
        t.split += 1
        return _merge(self._run(backend, kb, lo, hi, comp))


def _serve(conn):
    """A local worker: bound the parts it receives with the back ends it was sent, until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    cache = {}
    while True:
        msg = conn.recv()
        if msg is None:
            return
        key, blob, lo, hi, comp = msg
        try:
            if blob is not None:
                if len(cache) >= _CACHE_SIZE:
                    cache.pop(next(iter(cache)))
                cache[key] = _unpickled(blob)
            c0 = time.process_time()
            ev = cache[key].evaluate(lo, hi, comp)
            conn.send((True, ev, time.process_time() - c0))
        except Exception:  # noqa: BLE001 - reported to the driver, which raises it
            conn.send((False, traceback.format_exc(), 0.0))


class LocalWorkers(_Farm):
    """``n`` local processes bound the cells: this one and ``n - 1`` workers.

    Parameters
    ----------
    n : int
        Processes in all (>= 1; 1 bounds everything in the calling process).
    """

    def __init__(self, n):
        super().__init__("local", int(n))
        self._procs = []  # (process, connection, keys it holds)
        self._tally.cpu_away = [0.0] * max(self.workers - 1, 0)

    def _start(self):
        import multiprocessing

        t0 = time.perf_counter()
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        for _ in range(self.workers - 1):
            here, there = ctx.Pipe()
            p = ctx.Process(target=_serve, args=(there,), daemon=True)
            p.start()
            there.close()
            self._procs.append((p, here, set()))
        self._tally.start += time.perf_counter() - t0

    def _run(self, backend, kb, lo, hi, comp):
        if not self._procs:
            self._start()
        t = self._tally
        key, blob = kb
        cuts = _cuts(comp.size, self.workers)
        t0 = time.perf_counter()
        for (p, conn, keys), (a, b) in zip(self._procs, cuts):
            send = None if key in keys else blob
            if send is not None:
                if len(keys) >= _CACHE_SIZE:
                    keys.clear()  # the worker's own cache is at least as fresh: resend from now on
                keys.add(key)
                t.backends_sent += 1
            msg = (key, send, lo[a:b], hi[a:b], comp[a:b])
            data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
            t.bytes_sent += len(data)
            conn.send_bytes(data)
        t.transfer += time.perf_counter() - t0
        a, b = cuts[-1]
        mine = t.here(backend, lo[a:b], hi[a:b], comp[a:b], True)
        t0 = time.perf_counter()
        parts = []
        for i, (p, conn, _) in enumerate(self._procs):
            ok, ev, cpu = conn.recv()
            if not ok:
                self.close()
                raise RuntimeError(f"a worker process failed:\n{ev}")
            t.cpu_away[i] += cpu
            parts.append(ev)
        t.wait += time.perf_counter() - t0
        t.cells_away += int(comp.size - (b - a))
        return parts + [mine]

    def ahead(self, fn, count):
        """Whole tasks ``fn(i)``, ``i < count``, on :attr:`workers` forked processes (:class:`ForkedTasks`).

        None where the platform cannot fork (then the caller runs them itself).
        """
        if _fork_context() is None or count < 2:
            return None
        return ForkedTasks(fn, count, self.workers, self._tally)

    def close(self):
        """Stop the worker processes."""
        for p, conn, _ in self._procs:
            try:
                conn.send(None)
                conn.close()
            except OSError:
                pass
        for p, _, _ in self._procs:
            p.join(timeout=2.0)
            if p.is_alive():
                p.terminate()
                p.join()
        self._procs = []


def evaluate_part(key, blob, lo, hi, comp):
    """Bound one part of cells with the back end ``blob`` (a Dask worker's task).

    Parameters
    ----------
    key : str
        Digest of ``blob`` (the worker's cache key).
    blob : bytes
        The pickled back end.
    lo, hi : (k, n) arrays
    comp : (k,) int array

    Returns
    -------
    Evaluated
    """
    be = _worker_cache.get(key)
    if be is None:
        be = _unpickled(blob)
        if len(_worker_cache) >= _CACHE_SIZE:
            _worker_cache.pop(next(iter(_worker_cache)))
        _worker_cache[key] = be
    return be.evaluate(lo, hi, comp)


def _reachable(address, timeout):
    """Raise ConnectionError at once when nothing listens at a tcp:// address (Dask would retry until its timeout)."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address if "://" in address else f"tcp://{address}")
    if u.scheme != "tcp":
        return  # another protocol (tls://, inproc://...): let Dask try
    try:
        port = u.port  # ValueError when it is not a number in 0..65535
    except ValueError as exc:
        port = exc
    if u.hostname is None or not isinstance(port, int):
        # Refused here: Dask's Client would fail too, then leave a half-made client whose
        # clean-up prints a traceback at exit.
        why = f": {port}" if isinstance(port, ValueError) else ""
        raise ConnectionError(f"scheduler: {address!r} is not a scheduler address: expected tcp://HOST:PORT "
                              f"(or HOST:PORT){why}")
    try:
        socket.create_connection((u.hostname, u.port), timeout=timeout).close()
    except OSError as exc:
        raise ConnectionError(f"scheduler: no Dask scheduler answered at {address!r} within {timeout:g} s "
                              f"({type(exc).__name__}: {exc})") from exc


def connect(address, timeout=_CONNECT_SECONDS):
    """A ``distributed.Client`` of the scheduler at ``address``; ConnectionError within about ``timeout`` s."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - dask is a dependency
        raise ConnectionError("scheduler: dask.distributed is not installed "
                              "(pip install 'dask[distributed]')") from exc
    _reachable(address, timeout)
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConnectionError(f"scheduler: no Dask scheduler answered at {address!r} within "
                              f"{timeout:g} s ({type(exc).__name__}: {exc})") from exc


class DaskWorkers(_Farm):
    """The workers of an existing ``dask.distributed`` scheduler.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``"tcp://10.0.0.5:8786"``.

    Raises
    ------
    ConnectionError
        If the scheduler does not answer within a few seconds.
    """

    def __init__(self, address):
        t0 = time.perf_counter()
        client = connect(address)
        super().__init__("dask", max(2, len(client.scheduler_info().get("workers", {}))))
        self.client, self.address = client, address
        self._tally.start += time.perf_counter() - t0
        self._scattered = {}

    def _run(self, backend, kb, lo, hi, comp):
        t = self._tally
        key, blob = kb
        t0 = time.perf_counter()
        fut = self._scattered.get(key)
        if fut is None:
            fut = self.client.scatter(blob, broadcast=True, hash=False)
            self._scattered = {key: fut}  # the previous back end is released
            t.backends_sent += 1
            t.bytes_sent += len(blob)
        futs = [self.client.submit(evaluate_part, key, fut, lo[a:b], hi[a:b], comp[a:b], pure=False)
                for a, b in _cuts(comp.size, self.workers)]
        t.transfer += time.perf_counter() - t0
        t0 = time.perf_counter()
        parts = self.client.gather(futs)
        t.wait += time.perf_counter() - t0
        t.cells_away += int(comp.size)
        return parts

    def close(self):
        """Disconnect (the cluster keeps running)."""
        self._scattered = {}
        self.client.close()


def make_workers(workers=None, scheduler=None):
    """The evaluator for ``workers`` local processes or a Dask ``scheduler`` address.

    Parameters
    ----------
    workers : int or None
        Local processes in all (None: :func:`default_workers`); ignored with a scheduler.
    scheduler : str or None
        Address of an existing Dask scheduler.

    Returns
    -------
    Serial, LocalWorkers or DaskWorkers
        A context manager: ``with make_workers(2) as ev: ...`` stops its workers at the end.

    Raises
    ------
    ConnectionError
        A scheduler that does not answer within a few seconds.
    """
    if scheduler is not None:
        return DaskWorkers(scheduler)
    n = default_workers() if workers is None else int(workers)
    return Serial() if n <= 1 else LocalWorkers(n)


def _fork_context():
    """multiprocessing's fork context, or None where the platform has no fork."""
    import multiprocessing

    return multiprocessing.get_context("fork") if "fork" in multiprocessing.get_all_start_methods() else None


def _pull(fn, count, nxt, conn):
    """A task worker: take the next task index, run ``fn(i)``, send the outcome; until none is left."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    while True:
        with nxt.get_lock():
            i = nxt.value
            nxt.value += 1
        if i >= count:
            conn.send(None)
            return
        c0 = time.process_time()
        try:
            out = (True, fn(i))
        except Exception as exc:  # noqa: BLE001 - handed to the driver, which raises it where fn(i) was asked for
            out = (False, exc)
        msg = (i, out, time.process_time() - c0)
        try:
            conn.send(msg)
        except Exception:  # noqa: BLE001 - an outcome that does not pickle
            conn.send((i, (False, RuntimeError(f"task {i} failed in a worker:\n{traceback.format_exc()}")), msg[2]))


class ForkedTasks:
    """``fn(i)`` for ``i < count`` on ``procs`` forked processes; :meth:`get` waits for one.

    The workers are forked when this object is made, so ``fn`` and what it
    refers to reach them as this process's memory at that moment (nothing is
    pickled on the way out; the outcomes are pickled back). Each worker takes
    the next index from a shared counter as soon as it is free, so long and
    short tasks balance themselves; the outcome of a task does not depend on
    which worker ran it or when. A task that raised raises again in
    :meth:`get`. Use as a context manager (the workers are stopped at exit).

    Parameters
    ----------
    fn : callable(int)
    count : int
    procs : int
    tally : _Tally, optional
        Where the CPU seconds of the workers are counted.
    """

    def __init__(self, fn, count, procs, tally=None):
        ctx = _fork_context()
        if ctx is None:
            raise RuntimeError("ForkedTasks needs the fork start method")
        self._tally = tally
        self._done, self._open = {}, []
        self._cpu = [0.0] * procs
        t0 = time.perf_counter()
        nxt = ctx.Value("l", 0)
        for _ in range(max(1, min(procs, count))):
            here, there = ctx.Pipe()
            p = ctx.Process(target=_pull, args=(fn, count, nxt, there), daemon=True)
            p.start()
            there.close()
            self._open.append((p, here))
        if tally is not None:
            tally.start += time.perf_counter() - t0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _pump(self, timeout=None):
        """Receive what the workers have sent (waits for at least one message, or ``timeout`` s)."""
        from multiprocessing.connection import wait

        conns = {c: k for k, (p, c) in enumerate(self._open) if p is not None}
        for c in wait(list(conns), timeout):
            k = conns[c]
            try:
                msg = c.recv()
            except EOFError:  # the worker died (its tasks not sent are reported by get)
                msg = None
            if msg is None:  # that worker found no task left and ended
                self._open[k][0].join()
                c.close()
                self._open[k] = (None, None)
                continue
            i, out, cpu = msg
            self._done[i] = out
            self._cpu[k] += cpu
            if self._tally is not None:
                self._tally.tasks += 1

    def get(self, i, timeout=None):
        """The outcome of ``fn(i)`` (waits for it; raises what it raised).

        With ``timeout`` (s), TimeoutError when it is not done by then.
        """
        end = None if timeout is None else time.perf_counter() + timeout
        while i not in self._done:
            if all(p is None for p, _ in self._open):
                raise RuntimeError(f"task {i} was not run (its worker ended)")
            left = None if end is None else max(end - time.perf_counter(), 0.0)
            self._pump(left)  # what has arrived is read even when no time is left
            if left == 0.0 and i not in self._done:
                raise TimeoutError(f"task {i} is not done")
        ok, val = self._done.pop(i)
        if not ok:
            raise val
        return val

    def close(self):
        """Stop the workers (tasks not taken yet are dropped)."""
        for p, c in self._open:
            if p is not None:
                p.terminate()
                p.join()
                c.close()
        self._open = []
        if self._tally is not None:
            t = self._tally.cpu_tasks
            t.extend([0.0] * (len(self._cpu) - len(t)))
            for k, c in enumerate(self._cpu):
                t[k] += c
            self._cpu = [0.0] * len(self._cpu)
