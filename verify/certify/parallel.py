"""Evaluation of the branch and bound's cells on worker processes or a Dask cluster.

The branch and bound (:mod:`dracon.verify.certify.branch`) runs in rounds:
the driver bisects a fixed batch of cells, has a back end bound the children
(``backend.evaluate(lo, hi, comp)``) and merges the result into its pool.
Only the evaluation is farmed out, so the search itself (which cells, in
which order, with which bounds) stays on the driver.

Why the numbers do not depend on the number of workers: a back end bounds
each cell of a batch on its own (every step of the float tape, of the affine
forms and of the quadratic path acts row by row; no quantity of one cell
enters another's), so evaluating a batch in pieces and concatenating the
pieces in their original order gives the same arrays, bit for bit, as
evaluating it at once. The pieces are cut at fixed positions
(:data:`CHUNK` cells), not per worker, and merged in position order
whatever order the workers finish in. ``tests/test_scale.py`` checks the
identity on whole verification runs.

Three ways to evaluate, chosen for a whole run with :func:`use`:

- :class:`Serial`: in the calling process (what happens without :func:`use`);
- :class:`LocalWorkers`: ``n`` local processes (``concurrent.futures``,
  started on the first batch big enough to split, kept for the run);
- :class:`DaskWorkers`: the workers of an existing ``dask.distributed``
  scheduler at an address.

A back end travels to a worker as bytes pickled once per back end under
CasADi's pickle context (its SX graphs need it) with a key; each worker
keeps the last few back ends it unpickled. A back end that cannot be
pickled is evaluated in the calling process (same numbers).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import pickle

import numpy as np

__all__ = ["CHUNK", "Serial", "LocalWorkers", "DaskWorkers", "use", "current", "evaluate", "make_workers",
           "default_workers"]

#: cells per piece of a farmed-out batch (fixed: the pieces do not depend on
#: the number of workers)
CHUNK = 1024
_CONNECT_SECONDS = 3.0
_CACHE_SIZE = 4
_worker_cache = {}  # on a worker: key -> back end (the last _CACHE_SIZE unpickled)


def default_workers():
    """The number of cores this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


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


def evaluate_piece(key, blob, lo, hi, comp):
    """Bound one piece of cells with the back end ``blob`` (run on a worker).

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
        import casadi as ca

        with ca.global_unpickle_context():
            be = pickle.loads(blob)
        if len(_worker_cache) >= _CACHE_SIZE:
            _worker_cache.pop(next(iter(_worker_cache)))
        _worker_cache[key] = be
    return be.evaluate(lo, hi, comp)


def _merge(parts):
    """One batch from its pieces, in position order (``count`` adds up)."""
    first = parts[0]
    vals = {}
    for f in dataclasses.fields(first):
        xs = [getattr(p, f.name) for p in parts]
        vals[f.name] = int(sum(xs)) if f.name == "count" else np.concatenate(xs)
    return type(first)(**vals)


class Serial:
    """Evaluate in the calling process."""

    workers = 1

    def evaluate(self, backend, lo, hi, comp):
        """``backend.evaluate(lo, hi, comp)``."""
        return backend.evaluate(lo, hi, comp)

    def close(self):
        """Nothing to release."""


class _Farm:
    """What both pools share: pieces, pickled back ends, ordered merge."""

    workers = 1

    def __init__(self):
        self._blobs = {}  # id(backend) -> (backend, (key, bytes) or None)

    def _blob(self, backend):
        hit = self._blobs.get(id(backend))
        if hit is None or hit[0] is not backend:
            if len(self._blobs) > 64:
                self._blobs.clear()
            hit = (backend, _pickled(backend))
            self._blobs[id(backend)] = hit
        return hit[1]

    def evaluate(self, backend, lo, hi, comp):
        """Bound a batch of cells, in pieces of :data:`CHUNK` on the workers."""
        k = comp.size
        if k <= CHUNK or self.workers < 2:
            return backend.evaluate(lo, hi, comp)
        kb = self._blob(backend)
        if kb is None:
            return backend.evaluate(lo, hi, comp)
        cuts = list(range(0, k, CHUNK))
        return _merge(self._run(kb, [(lo[a:a + CHUNK], hi[a:a + CHUNK], comp[a:a + CHUNK]) for a in cuts]))


class LocalWorkers(_Farm):
    """``n`` local worker processes (started on the first batch to split).

    Parameters
    ----------
    n : int
        Number of processes (>= 1; 1 evaluates in the calling process).
    """

    def __init__(self, n):
        super().__init__()
        self.workers = int(n)
        self._pool = None

    def _run(self, kb, pieces):
        from concurrent.futures import ProcessPoolExecutor
        import multiprocessing

        if self._pool is None:
            # fork: the workers start with dracon and CasADi already imported
            ctx = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
            self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx)
        key, blob = kb
        futs = [self._pool.submit(evaluate_piece, key, blob, *p) for p in pieces]
        return [f.result() for f in futs]

    def close(self):
        """Stop the worker processes."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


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
        super().__init__()
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise ConnectionError("scheduler: dask.distributed is not installed "
                                  "(pip install 'dask[distributed]')") from exc
        try:
            self.client = Client(address, timeout=_CONNECT_SECONDS, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConnectionError(f"scheduler: no Dask scheduler answered at {address!r} within "
                                  f"{_CONNECT_SECONDS:g} s ({type(exc).__name__}: {exc})") from exc
        self.address = address
        self.workers = max(2, len(self.client.scheduler_info().get("workers", {})))
        self._scattered = {}

    def _run(self, kb, pieces):
        key, blob = kb
        fut = self._scattered.get(key)
        if fut is None:
            fut = self.client.scatter(blob, broadcast=True, hash=False)
            self._scattered = {key: fut}  # the previous back end is released
        futs = [self.client.submit(evaluate_piece, key, fut, *p, pure=False) for p in pieces]
        return self.client.gather(futs)

    def close(self):
        """Disconnect (the cluster keeps running)."""
        self._scattered = {}
        self.client.close()


_current = [Serial()]


def current():
    """The evaluator the branch and bound uses now (:class:`Serial` outside :func:`use`)."""
    return _current[-1]


def evaluate(backend, lo, hi, comp):
    """Bound a batch of cells with the current evaluator (see the module docstring)."""
    return _current[-1].evaluate(backend, lo, hi, comp)


def make_workers(workers=None, scheduler=None):
    """The evaluator for ``workers`` local processes or a Dask ``scheduler`` address.

    Parameters
    ----------
    workers : int or None
        Local processes (None: :func:`default_workers`); ignored with a scheduler.
    scheduler : str or None
        Address of an existing Dask scheduler.

    Returns
    -------
    Serial, LocalWorkers or DaskWorkers
    """
    if scheduler is not None:
        return DaskWorkers(scheduler)
    n = default_workers() if workers is None else int(workers)
    return Serial() if n <= 1 else LocalWorkers(n)


@contextlib.contextmanager
def use(evaluator):
    """Evaluate every branch and bound inside the block with ``evaluator`` (closed at the end)."""
    _current.append(evaluator)
    try:
        yield evaluator
    finally:
        _current.pop()
        evaluator.close()
