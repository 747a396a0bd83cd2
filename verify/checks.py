"""Bound verification: every workspace sup by two methods, and the verdicts.

For each quantity of METHOD.md s.5 over the operating set (position box,
velocity box, reference input range) dracon reports

- ``lower``: a value attained at a point of the set (multi-start IPOPT via
  :mod:`dracon.verify.local_search`, or the branch and bound's best point), so the
  true sup is at least this;
- ``upper``: a certified enclosure from outward-rounded interval branch and
  bound, so the true sup is at most this;
- their relative gap.

Checks then get a verdict: ``pass`` (certified), ``fail`` (with a witness
point of the set where the condition breaks, or a proof that no finite rho
exists by a form), or ``undecided`` (budget ran out before the gap closed).
"""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from dracon.errors import DraconError

from flint import arb

from .closed_form import linear_abs_sup, lyapunov_certificate, up
from .closure import closure
from .verdicts import CHECK_NAMES, FORM_NAMES, Bound, Check, VerifyResult
from .operating import operating_set, quantities, restrict
from .exchange import ROUNDS_NOTE, pointwise_form
from .structured import inverse_problem, load_problem, pointwise_problem, structured_E, structured_d, structured_ratio
from .trig_model import difference_expressions
from .weighted import WEIGHTED_WHY, WeightedInertia, inverse_beta, weighted_norm_at
from .widening import CompactSlack, widen, widen_down
from dracon.design.split import inertia_eigen_range

from .certify import arb_engine, diagnose, float_engine, float_ops, quadratic
from .certify.inverse import certify_pd
from .certify.results import DEFAULT_WORK
from .rho import boundary_layer, elementwise_form, lp_terms_function, pointwise_lhs, scalar_form
from .local_search import smooth_abs, sup_local

__all__ = ["Bound", "Check", "VerifyResult", "verify", "restrict", "coordinate_names", "CHECK_NAMES", "FORM_NAMES", "DEFAULT_WORK",
           "ARITHMETICS", "DIFFERENCE_WORK"]

# Cells of the certified sup of each compact-minus-derived difference (E, M,
# each D_i): a fixed count, so the widening depends only on the input.
DIFFERENCE_WORK = 20_000
ARITHMETICS = ("float", "arb")
# DEFAULT_WORK (from certify): cells of the certified branch and bound per
# quantity. It converges every built-in case to the default 1 % gap with a
# wide margin (the most any quantity needs is about 3100 cells, see
# bench/bench_verify.py); a quantity that reaches it is reported "budget".


# ---------------------------------------------------------------------------


class _Ticker:
    """Progress of one certified quantity as a line on the run's ``say``.

    Called by the branch and bound (about every 0.25 s) with its state;
    prints at most one line every 2 s: quantity, cells done of the budget,
    current bracket, seconds on it and on the whole run (and seconds left
    under a ``max_seconds`` cap).
    """

    def __init__(self, name, run, work):
        self.name, self.run, self.work, self.last = name, run, work, time.perf_counter()

    def __call__(self, info):
        now = time.perf_counter()
        if now - self.last < 2.0:
            return
        self.last = now
        left = self.run.limits.seconds_left()
        cap = "" if left is None else f", {left:.0f} s left of the cap"
        self.run.say(f"  ... {self.name}: {info['cells']} of {self.work} cells, "
                     f"[{info['lower']:.8g}, {info['upper']:.8g}], {info['elapsed']:.1f} s "
                     f"(run {now - self.run.t0:.1f} s{cap})")


class _Limits:
    """The work each certified quantity may use, and the optional clock cap.

    ``work`` is a count of cells, the same for every quantity, so a verdict
    depends only on the input; ``max_seconds`` (None by default) caps the
    whole run's wall time on top of it, and only then can the machine's
    speed change a result.
    """

    def __init__(self, work, max_seconds):
        self.work, self.max_seconds = int(work), max_seconds
        self.end = None if max_seconds is None else time.perf_counter() + float(max_seconds)

    def seconds_left(self):
        """Seconds left under the cap (None without a cap)."""
        if self.end is None:
            return None
        return max(self.end - time.perf_counter(), 0.0)

    def expired(self):
        """bool: the cap has passed."""
        return self.end is not None and time.perf_counter() >= self.end

    def status(self, res):
        """A certified result's status: "time cap" when the cap stopped it short (or it had passed), else its own."""
        status = getattr(res, "status", None) or ("converged" if res.verdict == "pass" else "budget")
        said = " ".join([getattr(res, "reason", "") or ""] + list(getattr(res, "notes", None) or []))
        return "time cap" if status == "budget" and ("time cap" in said or self.expired()) else status


def coordinate_names(n, idx=None):
    """Names of the components ``idx`` of X = [q, dq, r]: ``q1, ..., q1', ..., r1, ...``."""
    names = [f"q{i + 1}" for i in range(n)] + [f"q{i + 1}'" for i in range(n)] + [f"r{i + 1}" for i in range(n)]
    return names if idx is None else [names[int(i)] for i in idx]


def _max_over_outputs(sub, absolute):
    """The scalar the local search maximizes: max over outputs, |.| if asked."""
    scal = sub[0]
    for k in range(1, sub.numel()):
        scal = ca.fmax(scal, sub[k])
    return ca.fabs(scal) if absolute else scal


class _Run:
    """One verification run: what every certified quantity shares.

    Parameters
    ----------
    result : DesignResult
    gap : float
    limits : _Limits
    arithmetic : {"float", "arb"}
    say : callable(str)
    """

    def __init__(self, result, gap, limits, arithmetic, say, compact=True, verbose=False, evaluator=None):
        self.result, self.gap, self.limits, self.arithmetic, self.say = result, gap, limits, arithmetic, say
        self.evaluator = evaluator  # bounds the cells (parallel.*; None: here), owned by the caller
        self.ahead, self.ahead_index = None, {}  # quantities computed whole on workers (see start_ahead)
        self.verbose, self.compact = verbose, compact
        self.t0 = time.perf_counter()
        self.engine = arb_engine if arithmetic == "arb" else float_engine
        self.opset = operating_set(result.design)
        self.Q = quantities(result, compact=compact)
        self.X, self.lo, self.hi = self.Q.X, self.opset.lo, self.opset.hi
        # Sylvester certificates use the derived M itself: they need no widening.
        self.M_derived = result.dynamics.M(self.X[:result.design.n])
        self.bounds = {}
        # (id of a FloatFunction, its box dims, with diag) -> (that function, its diagnosis): the rows of a
        # shared search share their tape and box, so one diagnosis serves them all (see why)
        self.diagnoses = {}
        # (InverseProblem, idx, Xr) of the structured path, set by the run (None: not used)
        self.structured_inverse = None

    def ticker(self, name, work=None):
        """The branch and bound's progress callback for ``name`` (None when nobody listens)."""
        return _Ticker(name, self, self.limits.work if work is None else work) if self.verbose else None

    def start_ahead(self, tasks):
        """Have the evaluator's workers compute these quantities whole, now, while this process goes on.

        ``tasks`` are ``("difference", name, (expr,))`` or ``("measure", name,
        (expr, smooth, hints, absolute))``: exactly the calls the run makes
        later, which then take the worker's Bound (the same numbers: each is
        computed by the same code from the same inputs, as a fork of this
        process). Nothing happens without an evaluator that has workers.
        """
        start = getattr(self.evaluator, "ahead", None)
        self.ahead = None if start is None or not tasks else start(_AheadTask(self, tasks), len(tasks))
        if self.ahead is not None:
            self.ahead_index = {(kind, name): i for i, (kind, name, _) in enumerate(tasks)}

    def stop_ahead(self):
        """Stop the workers of :meth:`start_ahead` (quantities not asked for are dropped)."""
        if self.ahead is not None:
            self.ahead.close()
        self.ahead, self.ahead_index = None, {}

    def taken(self, kind, name):
        """The worker's Bound of a quantity given to :meth:`start_ahead`, else None.

        Under a time cap it is waited for until the cap only (then None: the
        caller finds the cap passed and does not start it either).
        """
        i = self.ahead_index.pop((kind, name), None)
        if i is None:
            return None
        try:
            return self.ahead.get(i, self.limits.seconds_left())
        except TimeoutError:
            return None

    def difference(self, name, expr):
        """Certified sup of |expr|, recorded and reported (see :meth:`difference_bound`)."""
        b = self.taken("difference", name)
        b = self.difference_bound(name, expr) if b is None else b
        self.bounds[name] = b
        self.report(b)
        return b

    def difference_bound(self, name, expr):
        """Certified sup of |expr| (max over its outputs), an expression that is 0 up to rounding.

        Converges when the enclosure is below 1e-9 of the expression's
        scale; else stops after :data:`DIFFERENCE_WORK` cells per output
        group. Always in the float arithmetic (the arb one is two orders
        slower and no tighter on these graphs).
        """
        if self.limits.expired():
            b = self.past_cap(name, expr, True)
            return replace(b, lower=max(b.lower, 0.0), arithmetic="float")
        t0 = time.perf_counter()
        expr = ca.SX(expr)
        Xr, sub, idx, mid = restrict(expr, self.X, self.lo, self.hi)
        lo, hi = self.lo[idx], self.hi[idx]
        # upper - lower <= 1e-12 ends the search; on these graphs the work does first.
        kw = dict(absolute=True, gap=1.0, tiny=1e-12, work=DIFFERENCE_WORK, max_seconds=self.limits.seconds_left(),
                  progress=self.ticker(name, DIFFERENCE_WORK), evaluator=self.evaluator)
        quad = quadratic.quadratic_variables(sub, Xr) if sub.numel() == 1 else []
        if quad and len(quad) < Xr.numel():
            res = quadratic.certified_max_quadratic_in(sub, Xr, quad, lo, hi, **kw)
        else:
            res = float_engine.certified_max(float_engine.FloatFunction.from_expr(sub, Xr), lo, hi,
                                             output=list(range(sub.numel())), **kw)
        w = mid.copy()
        if res.witness is not None:
            w[idx] = res.witness
        return Bound(name, max(float(res.lower), 0.0), float(res.upper), w, self.limits.status(res),
                     time.perf_counter() - t0, int(res.work), "float")

    def compile(self, sub, Xr):
        """The certified evaluator of ``sub(Xr)`` in this run's arithmetic."""
        if self.arithmetic == "arb":
            return self.engine.ArbFunction.from_expr(sub, Xr)
        return self.engine.FloatFunction.from_expr(sub, Xr)

    def bracket(self, name, expr, smooth=None, hints=(), absolute=False, slack=0.0):
        """Attained and certified sup of a scalar (or max over a vector) expression.

        ``slack`` (>= 0, certified) widens the certified upper end: what the
        difference between the compact and the derived graph can add.
        """
        self.say(f"certifying {name} ...")
        b = widen(self.measure(name, expr, smooth, hints, absolute), slack)
        self.bounds[name] = b
        self.report(b)
        return b

    def report(self, b):
        self.say(f"  {b.name}: [{b.lower:.8g}, {b.upper:.8g}] {b.gap_label()} "
                 f"({b.work} cells, {b.arithmetic}, {b.seconds:.2f} s, {b.status})")

    def measure(self, name, expr, smooth, hints, absolute):
        """The Bound of one quantity (not recorded, not reported: see :meth:`bracket`)."""
        b = self.taken("measure", name)
        return self.measure_here(name, expr, smooth, hints, absolute) if b is None else b

    def past_cap(self, name, expr, absolute, hints=()):
        """The Bound of a quantity not started because the time cap has passed.

        Attained: the largest float value at the box's centre and the hints;
        certified: inf (nothing was bounded). Status "time cap".
        """
        pts = [0.5 * (self.lo + self.hi)] + [np.asarray(h, float) for h in hints]
        f = ca.Function("v", [self.X], [ca.SX(expr)])
        vals = []
        for p in pts:
            y = np.asarray(f(p), float).ravel()
            y = np.abs(y) if absolute else y
            vals.append(float(np.max(y)) if np.all(np.isfinite(y)) else -math.inf)
        k = int(np.argmax(vals))
        return Bound(name, vals[k], math.inf, pts[k], "time cap", 0.0, 0, self.arithmetic)

    def measure_here(self, name, expr, smooth, hints, absolute):
        """:meth:`measure` in this process."""
        if self.limits.expired():
            return self.past_cap(name, expr, absolute, hints)
        t0 = time.perf_counter()
        X, lo, hi = self.X, self.lo, self.hi
        expr = ca.SX(expr)
        vec_max = expr.numel() > 1
        Xr, sub, idx, mid = restrict(expr, X, lo, hi)
        # Attained value by local optimization (of the max over outputs); a
        # fixed number of starts, so it never depends on the clock.
        local = sup_local(Xr, _max_over_outputs(sub, absolute), lo[idx], hi[idx],
                          smooth=None if smooth is None else ca.substitute(smooth, X[idx.tolist()], Xr),
                          extra_points=[np.asarray(h)[idx] for h in hints], n_samples=512, n_starts=6)
        quad = [] if vec_max or self.arithmetic == "arb" else quadratic.quadratic_variables(sub, Xr)
        quad = quad if quad and len(quad) < Xr.numel() else []
        fun = None if quad else self.compile(sub, Xr)  # compiled before the cap's clock is read
        limits = dict(gap=self.gap, work=self.limits.work, max_seconds=self.limits.seconds_left(),
                      lower_hint=np.atleast_2d(local.witness), absolute=absolute, progress=self.ticker(name),
                      evaluator=self.evaluator)
        if quad:
            # Quadratic in some variables (D in dq): the structured path bounds
            # the quadratic part exactly per cell of the others (ivec_quad).
            res = quadratic.certified_max_quadratic_in(sub, Xr, quad, lo[idx], hi[idx], **limits)
        else:
            out = list(range(sub.numel())) if vec_max else None
            res = self.engine.certified_max(fun, lo[idx], hi[idx], output=out, **limits)
        # Independent re-check: the optimizer's attained value must lie inside the
        # certified enclosure; if not, one of the two is wrong and nothing is reported.
        if local.value > res.upper:
            raise DraconError(f"{name}: attained value {local.value!r} exceeds the certified upper bound "
                              f"{res.upper!r}: inconsistent certificate, please report")
        better = res.witness is not None and res.lower >= local.value
        lower, wx = (res.lower, res.witness) if better else (local.value, local.witness)
        w = mid.copy()
        w[idx] = wx
        return Bound(name, float(lower), float(res.upper), w, self.limits.status(res),
                     time.perf_counter() - t0, int(res.work), self.arithmetic,
                     self.why(name, float(lower), res, sub, Xr, idx))

    def diagnosis(self, sub, Xr, idx, names, diag):
        """Why the enclosure of ``sub`` is infinite on the box (:func:`_diagnosed`), computed once per tape.

        The rows of a shared search (Ebar's 36 entries and the norms on puma560 and ur5) pass one
        FloatFunction and one ``diag`` of the same problem: the diagnosis (1024 test cells and the
        inverse's own, 0.3 to 2 s) is the same text for each, so it is kept (with the function, so
        that its id is not reused). An expression is diagnosed each time.
        """
        if not isinstance(sub, float_engine.FloatFunction):
            return _diagnosed(sub, Xr, self.lo[idx], self.hi[idx], names, diag)
        key = (id(sub), tuple(int(i) for i in idx), diag is not None)
        hit = self.diagnoses.get(key)
        if hit is None:
            hit = self.diagnoses[key] = (sub, _diagnosed(sub, Xr, self.lo[idx], self.hi[idx], names, diag))
        return hit[1]

    def why(self, name, lower, res, sub, Xr, idx, diag=None, work=None):
        """What kept ``res`` (a MaxResult of ``sub(Xr)``) from the gap, and what would help ("" if nothing).

        ``work`` is the cell budget ``res`` ran under (default the
        per-quantity ``--work``; the shared searches get n times it), so that
        a search the time cap stopped is not said to have run out of work.

        For an infinite bound, the float tape of ``sub`` (an expression or
        a FloatFunction) is diagnosed on a grid of test cells
        (:func:`dracon.verify.certify.diagnose.diagnose_function`; in the
        arb arithmetic too, as the place where intervals blow up), and
        ``diag()`` adds its own diagnosis if given.
        """
        if math.isfinite(res.upper) and res.upper - lower <= self.gap * max(abs(lower), 1e-300):
            return ""
        names = coordinate_names(self.result.design.n, idx)
        if res.work >= (self.limits.work if work is None else work):
            reason = "the work budget"
        elif self.limits.end is not None and self.limits.seconds_left() == 0:
            reason = "the time cap (--max-seconds)"
        else:
            reason = "; ".join(res.notes)
        found = None
        if not math.isfinite(res.upper):
            found = self.diagnosis(sub, Xr, idx, names, diag)
        return diagnose.explain(name, lower, float(res.upper), self.gap, int(res.work), reason, found,
                                box=", ".join(names))


def _diagnosed(sub, Xr, lo, hi, names, diag):
    """diagnose_function of ``sub`` on the box, with ``diag()``'s own text added when it found infinite cells."""
    fun = sub if isinstance(sub, float_engine.FloatFunction) else float_engine.FloatFunction.from_expr(sub, Xr)
    found = diagnose.diagnose_function(fun, lo, hi, names=names)
    if diag is not None:
        extra = diag()
        if extra.infinite > 0:
            found = replace(found, detail=(found.detail + "; " if found.detail else "") + extra.text())
    return found


def verify(result, gap=0.01, work=DEFAULT_WORK, max_seconds=None, arithmetic="float", progress=None, compact=True,
           evaluator=None):
    """Verify a design's bounds over its operating set.

    Parameters
    ----------
    result : DesignResult
    gap : float
        Target relative gap between attained and certified values.
    work : int
        Most cells the certified branch and bound evaluates for each
        quantity (:data:`DEFAULT_WORK` converges the built-in cases). The
        verdicts and numbers depend only on the input and this count.
    max_seconds : float or None
        Optional wall-clock cap on the whole run (None: no cap). With a cap
        a slow machine can leave a quantity undecided.
    arithmetic : {"float", "arb"}
        Certified evaluator: outward-rounded float64 vectors (default) or arb
        balls (the slower, independent second opinion).
    progress : callable(str), optional
        Receives a line per quantity and, while one runs long, a line every
        2 s (quantity, cells done, current bracket, seconds).
    compact : bool or CompactModel
        As in :func:`dracon.verify.operating.quantities` (a CompactModel is
        used as given: tests plant differences this way).
    evaluator : object, optional
        Bounds the branch and bound's cells (:func:`dracon.verify.certify.parallel.make_workers`;
        None: in this process). The numbers do not depend on it; the caller closes it.

    Returns
    -------
    VerifyResult
    """
    if arithmetic not in ARITHMETICS:
        raise ValueError(f"arithmetic: must be one of {ARITHMETICS}, got {arithmetic!r}")
    t_start = time.perf_counter()
    run = _Run(result, gap, _Limits(work, max_seconds), arithmetic, progress or _quiet, compact, progress is not None,
               evaluator)
    plan = _Plan(run)
    run.start_ahead(plan.tasks())
    try:
        return _verify_run(run, plan, t_start)
    finally:
        run.stop_ahead()


def _verify_run(run, plan, t_start):
    """The body of :func:`verify` (workers may be computing ``plan``'s quantities meanwhile)."""
    result = run.result
    opset, bounds, Q = run.opset, run.bounds, run.Q
    rho_d = plan.rho_d
    # First what needs no certified quantity, while workers compute them: the
    # closure check (arb) and, when workers run and no clock cap is set, the
    # LP terms of the pointwise form (a symbolic step of seconds from 3 joints).
    closed = closure(result)
    lp_terms_fn = lp_terms_function(result) if run.ahead is not None and run.limits.end is None else None
    slack = _compact_slack(run, plan)
    run.structured_inverse = plan.inverse  # the eigenvalue bounds use its M from CENTRED_EIGEN_JOINTS on
    _eigen_bounds(run, slack, plan.eigen)
    _weighted_eigen_bounds(run)
    if plan.inverse is not None:
        structured_E(run, plan.inverse)
    _model_bounds(run, plan.model, slack)
    if plan.load is not None:
        structured_d(run, plan.load)
    k_sup, kx_sup, kb_sup = _linear_bounds(run)
    rho_req, rad = _elementwise_forms(run, k_sup, kx_sup, kb_sup)
    Einf = bounds["norm_inf_E"]
    checks = [_reference_check(result), _lyapunov_check(result), _matching_check(run)]
    forms = [
        _form_check("scalar_form", "(3-10) needs sup ||E||_inf < 1", Einf.lower, Einf.upper,
                    Einf.witness, rho_req["scalar"]),
        _form_check("elementwise_form", "needs spectral radius of Ebar < 1", rad[0], rad[1],
                    None, rho_req["jointwise"]),
    ]
    # The design's rho against the pointwise condition (the least conservative
    # form): this is the `rho` check.
    if plan.pointwise is not None:  # n >= 4: one shared search on the structured load and inverse
        ratio = structured_ratio(run, plan.pointwise, slack.ratio(rho_d, k_sup))
    else:
        ratio = run.bracket("pointwise_ratio", plan.ratio, slack=slack.ratio(rho_d, k_sup))
    checks.append(_rho_check(ratio, rho_d, opset))
    # The guarantee holds only while the state stays in the operating set:
    # each joint's invariant V-level set must lie inside its boxes.
    checks.append(Check(*closed.check_args()))
    notes = [slack.note()] if Q.compact is not None else []
    if result.dynamics.has_friction:
        notes.append("D includes joint friction (Coulomb by sign, enclosed by [-1, 1] across dq = 0); "
                     "E, D and M were certified on the derived graph")
    elif Q.compact is None:
        notes.append("E, D and M were certified on the derived graph")
    forms.append(pointwise_form(run, rho_req, rho_d, slack, k_sup, lp_terms_fn, plan.pointwise))
    if any(name.startswith("pointwise_ratio_least_rho[") for name in bounds):
        notes.append(ROUNDS_NOTE)
    rho_req["design"] = rho_d.tolist()
    rho_req["design_certified"] = checks[3].verdict == "pass"
    bl = _boundary_layers(result)
    capped = [b.name for b in bounds.values() if b.status == "time cap"]
    if capped:
        notes.append(f"stopped by the time cap (max_seconds = {run.limits.max_seconds:g}): {len(capped)} of "
                     f"{len(bounds)} quantities stopped short or were not started (status \"time cap\"; their "
                     f"brackets are those reached, certified all the same, inf where nothing was bounded)")
    return VerifyResult(result, opset, bounds, rho_req, tuple(checks), tuple(forms), bl, notes,
                        time.perf_counter() - t_start, closed, bool(capped))


_SLACK_CACHE = {}


class _Plan:
    """The quantities of a run that need nothing from each other, built once.

    The serial code takes their expressions from here, and so do the workers
    that compute them ahead (:meth:`_Run.start_ahead`), so both compute the
    same thing. ``diffs``: (name, expr) of the compact-vs-derived differences
    still to certify (none when cached); ``eigen``: (name, expr, smooth,
    hints, absolute) of the closed-form eigenvalues (n = 2); ``model``:
    (name, expr, smooth, absolute, widening) of Ebar, d and the norms of E;
    ``ratio``: the pointwise ratio at the design's rho.
    """

    def __init__(self, run):
        self.rho_d = np.array([j.rho for j in run.result.design.joints])
        self.slack_key, self.slack_hit, self.diffs = _slack_plan(run)
        self.eigen = _eigen_specs(run)
        self.load = load_problem(run)
        self.inverse = inverse_problem(run, self.rho_d)
        self.model = _model_specs(run, self.rho_d, with_d=self.load is None, with_e=self.inverse is None)
        self.ratio = pointwise_lhs(run.Q, self.rho_d)
        self.pointwise = pointwise_problem(run, self.rho_d) if self.load is not None else None

    def tasks(self):
        """The calls :meth:`_Run.start_ahead` takes, the long ones first (workers take them in order)."""
        out = [("difference", name, (expr,)) for name, expr in self.diffs]
        out += [("measure", name, (expr, smooth, hints, absolute)) for name, expr, smooth, hints, absolute in self.eigen]
        out += [("measure", name, (expr, smooth, (), absolute)) for name, expr, smooth, absolute, _ in self.model]
        if self.pointwise is None:
            out.append(("measure", "pointwise_ratio", (self.ratio, None, (), False)))
        long = ("compact_vs_derived_D", "d[", "pointwise_ratio")
        return sorted(out, key=lambda t: not t[1].startswith(long))


class _AheadTask:
    """Task ``i`` of a plan, as a worker forked from the run computes it (in that worker, serially)."""

    def __init__(self, run, tasks):
        self.run, self.tasks = run, tasks

    def __call__(self, i):
        kind, name, args = self.tasks[i]
        run = self.run
        # this worker's copy of the run: no pool of its own; its progress lines
        # (a long quantity's "... cells, bracket") go to the same stderr
        run.evaluator = None
        if kind == "difference":
            return run.difference_bound(name, *args)
        return run.measure_here(name, *args)


def _slack_plan(run):
    """(cache key or None, cached entry or None, [(name, expr)] of the differences to certify)."""
    n, cm = run.result.design.n, run.Q.compact
    if cm is None:
        return None, None, []
    # The differences depend on the model (the chain, gravity removed or not), beta and
    # the operating box alone, not on rho, delta, the name, the source or the run's
    # arithmetic: keyed by those pickled, a fresh design of the same arm (another CLI
    # call, a design that changes only rho, a test in the same process) reuses them;
    # by the dynamics' identity when the chain does not pickle.
    design = run.result.design
    try:
        ident = pickle.dumps((design.robot, design.gravity, run.lo.tobytes(), run.hi.tobytes()))
    except (pickle.PicklingError, TypeError, AttributeError):
        ident = id(run.result.dynamics)
    # Not the run's arithmetic: the differences are always certified in floats (difference_bound).
    key = (ident, tuple(np.asarray(run.result.beta, float).tolist()))
    # Only the compact graph dracon builds itself is cached (not one passed in).
    hit = _SLACK_CACHE.get(key) if run.compact is True else None
    if hit is not None and (isinstance(ident, bytes) or hit[0] is run.result.dynamics):
        return key, hit, []
    ex = difference_expressions(run.result, cm, run.X)
    names = ["compact_vs_derived_E", "compact_vs_derived_M"] + [f"compact_vs_derived_D[{i}]" for i in range(n)]
    return key, None, list(zip(names, [ex["E"], ex["M"]] + [ex["D"][i] for i in range(n)]))


def _compact_slack(run, plan):
    """Certified differences between the compact graph the bounds use and the derived model.

    They depend only on the model, beta and :data:`DIFFERENCE_WORK`, so an
    uncapped run reuses them for the same design result (tests verify one
    design many times).
    """
    n, cm = run.result.design.n, run.Q.compact
    if cm is None:
        return CompactSlack(0.0, 0.0, (0.0,) * n, n)
    hit = plan.slack_hit
    if hit is not None:
        for b in hit[3]:
            run.bounds[b.name] = b
            run.report(b)
        return hit[2]
    names = [name for name, _ in plan.diffs]
    ups = [run.difference(name, expr).upper for name, expr in plan.diffs]
    slack = CompactSlack(ups[0], ups[1], tuple(ups[2:]), n)
    key, cacheable = plan.slack_key, run.compact is True
    if cacheable and run.limits.end is None:
        if len(_SLACK_CACHE) >= 8:
            _SLACK_CACHE.pop(next(iter(_SLACK_CACHE)))
        _SLACK_CACHE[key] = (run.result.dynamics, cm, slack, tuple(run.bounds[k] for k in names))
    return slack


def _quiet(_message):
    """The progress callback when none is given."""


def _model_specs(run, rho_d, with_d=True, with_e=True):
    """(name, expr, smooth, absolute, widening) of Ebar, d and the norms of E (see :func:`_widening`).

    ``with_d`` False: d is left to the structured-load search (:func:`structured_d`);
    ``with_e`` False: Ebar and the norms of E to the structured-inverse search (:func:`structured_E`).
    """
    Q, n = run.Q, run.result.design.n
    eps = 1e-9
    out = [(f"Ebar[{i},{j}]", Q.E[i, j], smooth_abs(Q.E[i, j], eps), True, ("entry",))
           for i in range(n) for j in range(n)] if with_e else []
    if with_d:
        out += [(f"d[{i}]", Q.D[i], smooth_abs(Q.D[i], eps), True, ("D", i)) for i in range(n)]
    if not with_e:
        return out
    rows = ca.vertcat(*[sum(ca.fabs(Q.E[i, j]) for j in range(n)) for i in range(n)])
    out.append(("norm_inf_E", rows, None, False, ("row",)))
    # The rho-weighted infinity norm ||W^-1 |E| W||_inf, W = diag(design rho):
    # the induced norm the pointwise form needs below 1.
    wrows = ca.vertcat(*[sum(ca.fabs(Q.E[i, j]) * (rho_d[j] / rho_d[i]) for j in range(n)) for i in range(n)])
    out.append(("norm_inf_E_weighted", wrows, None, False, ("row", rho_d)))
    # The 2-norm: exact for n = 2 (largest singular value in closed form),
    # the Frobenius norm (an upper bound) beyond.
    fro2 = ca.sumsqr(Q.E)
    if n == 2:
        det = Q.E[0, 0] * Q.E[1, 1] - Q.E[0, 1] * Q.E[1, 0]
        out.append(("norm_2_E", ca.sqrt(0.5 * (fro2 + ca.sqrt(ca.fmax(fro2 * fro2 - 4 * det * det, 0)))), None,
                    False, ("norm2",)))
    else:
        out.append(("norm_F_E", ca.sqrt(fro2), None, False, ("norm2",)))
    return out


def _widening(slack, how):
    """The certified widening ``how`` names: ("D", i) is slack.D[i], else slack.<how[0]>(*how[1:])."""
    return slack.D[how[1]] if how[0] == "D" else getattr(slack, how[0])(*how[1:])


def _model_bounds(run, specs, slack):
    """Ebar, d and the norms of E (the brackets the rho forms rest on), from :func:`_model_specs`."""
    for name, expr, smooth, absolute, how in specs:
        run.bracket(name, expr, smooth=smooth, absolute=absolute, slack=_widening(slack, how))


def _linear_bounds(run):
    """k_j = |K_x x_j + K_b r_j| and its parts: linear, so exact at corners."""
    result, opset, lo, hi = run.result, run.opset, run.lo, run.hi
    n = result.design.n
    qlo, qhi = opset.part("q")
    dlo, dhi = opset.part("dq")
    rlo, rhi = opset.part("r")
    k_sup, kx_sup, kb_sup = [], [], []
    for j, g in enumerate(result.joints):
        coef = [g.K_x[0], g.K_x[1], g.K_b]
        up_, corner = linear_abs_sup(coef, [qlo[j], dlo[j], rlo[j]], [qhi[j], dhi[j], rhi[j]])
        k_sup.append(up_)
        kx_sup.append(linear_abs_sup(g.K_x, [qlo[j], dlo[j]], [qhi[j], dhi[j]])[0])
        kb_sup.append(linear_abs_sup([g.K_b], [rlo[j]], [rhi[j]])[0])
        w = 0.5 * (lo + hi)
        w[[j, n + j, 2 * n + j]] = corner
        val = abs(g.K_x[0] * corner[0] + g.K_x[1] * corner[1] + g.K_b * corner[2])
        run.bounds[f"k[{j}]"] = Bound(f"k[{j}]", float(val), up_, w, "exact (linear)", 0.0, 0, "exact")
    return np.array(k_sup), kx_sup, kb_sup


def _elementwise_forms(run, k_sup, kx_sup, kb_sup):
    """rho by the scalar (3-10) and elementwise forms, from the brackets."""
    bounds, n = run.bounds, run.result.design.n
    Ebar_lo = np.array([[bounds[f"Ebar[{i},{j}]"].lower for j in range(n)] for i in range(n)])
    Ebar_hi = np.array([[bounds[f"Ebar[{i},{j}]"].upper for j in range(n)] for i in range(n)])
    d_lo = np.array([bounds[f"d[{i}]"].lower for i in range(n)])
    d_hi = np.array([bounds[f"d[{i}]"].upper for i in range(n)])
    Einf = bounds["norm_inf_E"]
    rho_req = {}
    rho_req["scalar"] = scalar_form(Einf.upper, d_hi.max(), max(kx_sup), max(kb_sup), n)
    rho_req["scalar_lower"] = scalar_form(Einf.lower, d_lo.max(), max(kx_sup), max(kb_sup), n, upward=False)
    rho_req["jointwise"], rad_hi = elementwise_form(Ebar_hi, d_hi, k_sup)
    rho_req["jointwise_lower"], rad_lo = elementwise_form(Ebar_lo, d_lo, k_sup, upward=False)
    # Perron-Frobenius: the spectral radius of a nonnegative matrix grows with
    # its entries, so bounds at the bracket ends bracket that of Ebar; each
    # is certified in arb (Collatz-Wielandt, rho.spectral_radius_bounds).
    bounds["spectral_radius_Ebar"] = Bound("spectral_radius_Ebar", rad_lo, rad_hi, 0.5 * (run.lo + run.hi),
                                           "derived from the Ebar brackets", 0.0, 0, "arb (derived)")
    rho_req["pointwise"] = None
    return rho_req, (rad_lo, rad_hi)


def _reference_check(result):
    """Reference models: Hurwitz iff a1 < 0 and a2 < 0 (exact comparisons)."""
    bad = [jd.name for jd in result.design.joints if not (jd.reference.a1 < 0 and jd.reference.a2 < 0)]
    poles = [max(p.real for p in g.reference.poles) for g in result.joints]
    return Check("reference_model", "fail" if bad else "pass", max(poles), max(poles), None,
                 f"not Hurwitz: {bad}" if bad else "every A_mi is Hurwitz (a_mi1 < 0 and a_mi2 < 0, exact)")


def _lyapunov_check(result):
    """Lyapunov (3-4), certified in ball arithmetic."""
    certs = [lyapunov_certificate(g.reference.A, g.P, g.Q) for g in result.joints]
    ok = all(c.passed for c in certs)
    res_up = max(c.residual_upper for c in certs)
    return Check("lyapunov", "pass" if ok else "fail", res_up, res_up, None,
                 "P > 0 and A_m^T P + P A_m < 0 certified in ball arithmetic; residual/||Q|| <= "
                 f"{res_up:.2e}" if ok else f"certificate failed: {certs}")


def _matching_check(run):
    """Matching (2-7a): ||E|| < 1 in an induced norm; passes when one is certified < 1."""
    bounds = run.bounds
    norms = [("beta^1/2-weighted 2", bounds["norm_2_E_beta_weighted"]), ("2", bounds.get("norm_2_E")),
             ("inf", bounds["norm_inf_E"]), ("rho-weighted inf", bounds["norm_inf_E_weighted"])]
    if "norm_F_E" in bounds:
        norms[1] = ("Frobenius (>= 2)", bounds["norm_F_E"])
    text = "; ".join(f"sup ||E||_{nm} in [{b.lower:.6g}, {b.upper:.6g}]" for nm, b in norms)
    m2 = run.result.matching
    good = [nm for nm, b in norms if b.upper < 1.0]
    why = f" ({WEIGHTED_WHY})" if "beta^1/2-weighted 2" in good else ""
    if good:
        return Check("matching", "pass", min(b.lower for _, b in norms), min(b.upper for _, b in norms), None,
                     f"certified < 1 in the {', '.join(good)} norm{why}; {text}")
    induced = [b for nm, b in norms if not nm.startswith("Frobenius")]
    if all(b.lower >= 1.0 for b in induced) and m2.value >= 1.0:
        return Check("matching", "fail", m2.value, None, _full_point(m2.argmax, run.opset),
                     f"sup ||E|| >= 1 (attained) in every norm checked: {text}; the witness is "
                     f"where the 2-norm reaches {m2.value:.6g}")
    best_nm, best = min(norms, key=lambda t: t[1].upper)
    bo = np.asarray(run.result.beta_optimal.diagonal, float)
    why = (f"the smallest certified bound is sup ||E||_{best_nm} <= {best.upper:.6g} (>= 1) while the attained "
           f"values stay below 1 ({best.work} cells); would help: more --work (the bounds' why lines say what "
           f"limits each), a smaller q box, or a beta closer to beta_optimal = "
           f"{np.round(bo, 6).tolist()} (E shrinks as beta^-1 approaches M over the box)")
    return Check("matching", "undecided", m2.value, None, None,
                 f"no norm certified < 1 within the budget: {text}", why)


def _rho_check(bratio, rho_d, opset):
    check = _rho_verdict(bratio, rho_d, opset)
    if check.verdict != "undecided":
        return check
    why = (f"the pointwise ratio's bracket [{bratio.lower:.6g}, {bratio.upper:.6g}] contains 1 after "
           f"{bratio.work} cells; " + (bratio.why or "the gap is within the target but 1 lies inside it")
           + "; would help: more --work (closes the bracket), or a larger rho (ratio_i falls as rho_i grows; "
           "the pointwise form's certified rho is in the forms above)")
    return replace(check, why=why)


def _rho_verdict(bratio, rho_d, opset):
    """The design's rho against the pointwise ratio bracket."""
    if bratio.upper <= 1.0:
        return Check("rho", "pass", bratio.lower, bratio.upper, None,
                     f"design rho {rho_d.tolist()} satisfies the pointwise form: max_i sup ratio_i <= "
                     f"{bratio.upper:.6g} <= 1 (certified)")
    if bratio.lower > 1.0:
        return Check("rho", "fail", bratio.lower, bratio.upper, _full_point(bratio.witness, opset),
                     f"design rho {rho_d.tolist()} is too small: the pointwise bound needs ratio <= 1, "
                     f"attained {bratio.lower:.6g} at the witness")
    return Check("rho", "undecided", bratio.lower, bratio.upper, None,
                 f"ratio in [{bratio.lower:.6g}, {bratio.upper:.6g}] straddles 1")


def _boundary_layers(result):
    """Boundary-layer facts per joint (whether the loop stays in the box is the closure check)."""
    bl = []
    for g, jd in zip(result.joints, result.design.joints):
        f = boundary_layer(g, jd.rho, jd.delta)
        margin = _trajectory_margin(jd)
        bl.append({"joint": jd.name, "ultimate_bound": f.ultimate_bound, "gain": f.gain.tolist(),
                   "e_reach": f.e_reach, "box_margin": margin,
                   "within_operating_set": bool(f.ultimate_bound <= margin)})
    return bl


def _eigen_specs(run):
    """(name, expr, smooth, hints, absolute) of the closed-form eigenvalues of M (n = 2; none beyond).

    ``"neg"`` is minus the least eigenvalue (its sup is the inf sought).
    """
    n, eig, lo, hi = run.result.design.n, run.result.eigen, run.lo, run.hi
    if n != 2:
        return []
    full = lambda qpt: np.r_[qpt, 0.5 * (lo[n:] + hi[n:])]
    M = run.Q.M
    half = 0.5 * (M[0, 0] + M[1, 1])
    rad = ca.sqrt(0.25 * (M[0, 0] - M[1, 1]) ** 2 + M[0, 1] ** 2)
    return [("lambda_max_M", half + rad, None, [full(eig.argmax)], False),
            ("neg", -(half - rad), None, [full(eig.argmin)], False)]


def _eigen_bounds(run, slack, specs):
    """Certified range of the eigenvalues of M over the position box.

    n = 2: the eigenvalues in closed form, tr/2 -+ sqrt(((M11 - M22)/2)^2 +
    M12^2), bracketed like every other quantity. n > 2: from the attained
    values of the design step, a bound L (U) is certified by showing M - L I
    (U I - M) positive definite over the box, with L = lambda_min / (1 + gap)
    and U = lambda_max (1 + gap): by the centred test where the structured
    inverse applies (:data:`CENTRED_EIGEN_JOINTS`), else every leading
    principal minor positive (Sylvester).
    The closed form runs on the compact graph and is widened by its
    certified difference (Weyl); the minors use the derived M. ``specs``:
    :func:`_eigen_specs`.
    """
    n, eig, lo, hi = run.result.design.n, run.result.eigen, run.lo, run.hi
    full = lambda qpt: np.r_[qpt, 0.5 * (lo[n:] + hi[n:])]
    if n == 2:
        run.bounds["lambda_max_M"] = run.measure(*specs[0])
        b = run.measure(*specs[1])
        # An inf: the attained value is the upper end, the certified one the lower.
        run.bounds["lambda_min_M"] = replace(b, name="lambda_min_M", lower=-b.upper, upper=-b.lower)
    else:
        for name, att, sign, qpt in (("lambda_min_M", eig.min, 1.0, eig.argmin),
                                     ("lambda_max_M", eig.max, -1.0, eig.argmax)):
            run.bounds[name] = _sylvester_bound(run, name, att, sign, full(qpt))
    if n == 2:
        run.bounds["lambda_max_M"] = widen(run.bounds["lambda_max_M"], slack.eig())
        run.bounds["lambda_min_M"] = widen_down(run.bounds["lambda_min_M"], slack.eig())
    for name in ("lambda_min_M", "lambda_max_M"):
        run.report(run.bounds[name])


def _weighted_eigen_bounds(run):
    """Eigenvalue range of B^1/2 M B^1/2 (B = diag(beta)) and the beta^1/2-weighted 2-norm of E.

    E = B^-1 M^-1 - I = B^-1/2 (B^-1/2 M^-1 B^-1/2 - I) B^1/2, so
    ||B^1/2 E B^-1/2||_2 = max over the eigenvalues mu of B^1/2 M B^1/2 of
    |1/mu - 1|: an induced norm (of the vector norm ||B^1/2 x||_2) for
    any n. A bound L <= mu is certified by the leading minors of
    M - L C > 0 with C = diag(c), c_i >= 1/beta_i (congruent to
    B^1/2 M B^1/2 - L I, and C >= B^-1 makes it stronger); U likewise
    with c_i <= 1/beta_i.
    """
    res, n = run.result, run.result.design.n
    dyn, beta = res.dynamics, np.asarray(res.beta, float)
    Bh = ca.DM(np.diag(np.sqrt(beta)))
    scaled = WeightedInertia(n, dyn.q, ca.Function("BMB", [dyn.q], [Bh @ dyn.M(dyn.q) @ Bh]),
                              Bh @ dyn.M_expr @ Bh)
    qlo, qhi = run.opset.part("q")
    att = inertia_eigen_range(scaled, qlo, qhi)
    full = lambda qpt: np.r_[qpt, 0.5 * (run.lo[n:] + run.hi[n:])]
    # The norm's side 1/L - 1 magnifies L's relative gap t by 1/(1 - mu): aim L at
    # 0.99 gap (1 - mu) so the derived norm meets the gap too (mu < 1; else as is).
    t_min = 0.99 * run.gap * (1.0 - att.min) if 0.0 < att.min < 1.0 else None
    lo_b = _sylvester_bound(run, "mu_min_BMB", att.min, 1.0, full(att.argmin), inverse_beta(beta, 1.0), t_min)
    if math.isfinite(lo_b.lower) and not 1.0 / lo_b.lower - 1.0 < 1.0 and 2 * att.min > 1.0:
        # The bracket at the gap does not decide matching; aim between the
        # attained value and 1/2 (where the norm reaches 1).
        t = min(t_min if t_min is not None else 0.99 * run.gap, 0.5 * (2 * att.min - 1.0))
        lo_b = _sylvester_bound(run, "mu_min_BMB", att.min, 1.0, full(att.argmin), inverse_beta(beta, 1.0), t)
    hi_b = _sylvester_bound(run, "mu_max_BMB", att.max, -1.0, full(att.argmax), inverse_beta(beta, -1.0))
    run.bounds["mu_min_BMB"], run.bounds["mu_max_BMB"] = lo_b, hi_b
    # max(1/L - 1, 1 - 1/U) bounds the norm; the attained one is at the
    # attained eigenvalues (each at its own witness).
    if lo_b.lower > 0 and math.isfinite(hi_b.upper):
        L, U = arb(float(lo_b.lower)), arb(float(hi_b.upper))
        upper = max(up(1 / L - 1), up(1 - 1 / U))
    else:
        upper = math.inf
    # Attained: the norm itself at each eigenvalue's witness (numpy
    # eigenvalues of B^1/2 M B^1/2 of the derived model there).
    lower, wit = max(((weighted_norm_at(res, w[:n]), w) for w in (lo_b.witness, hi_b.witness)),
                     key=lambda t: t[0])
    st = "converged" if math.isfinite(upper) else "budget"
    run.bounds["norm_2_E_beta_weighted"] = Bound("norm_2_E_beta_weighted", lower, max(upper, lower), wit, st,
                                                 lo_b.seconds + hi_b.seconds, lo_b.work + hi_b.work,
                                                 run.arithmetic)
    for name in ("mu_min_BMB", "mu_max_BMB", "norm_2_E_beta_weighted"):
        run.report(run.bounds[name])


#: From this many joints (where the structured inverse applies: float arithmetic, the derived
#: graph) the eigenvalue bounds of M are certified by the centred test of M - L C
#: (:func:`dracon.verify.certify.inverse.certify_pd`, on the structured inverse's enclosure of M)
#: instead of Sylvester's leading minors. The same bounds (L is aimed at from the attained value
#: either way) in far fewer cells: puma560's lambda_min/max and mu_min/max of B^1/2 M B^1/2 in
#: 1/7/29/11 cells against the minors' 54/2394/28680/5274; at 7 joints the symbolic determinants
#: closed on no box tried (franka-panda, bench/franka-task-box.toml: not after 100001 cells).
CENTRED_EIGEN_JOINTS = 3


def _sylvester_bound(run, name, att, sign, witness, scale=None, target=None):
    """An eigenvalue bound of M (or of M against diag(scale)) certified by the leading minors.

    Certifies sign (M - L diag(scale)) > 0 with L = att / (1 + t) (sign > 0)
    or att (1 + t), t = ``target`` (default 0.99 gap); from
    :data:`CENTRED_EIGEN_JOINTS` joints on the structured path by the centred
    test (:func:`_centred_eigen_bound`).
    """
    n = run.result.design.n
    if run.limits.expired():  # not started: the time cap has passed
        lo_b, hi_b = (-math.inf, att) if sign > 0 else (att, math.inf)
        return Bound(name, lo_b, hi_b, witness, "time cap", 0.0, 0, run.arithmetic)
    t0 = time.perf_counter()
    c = np.ones(n) if scale is None else np.asarray(scale, float)
    t = 0.99 * run.gap if target is None else target  # a hair inside the target, so rounding cannot cross it
    L = att / (1 + t) if sign > 0 else att * (1 + t)
    if n >= CENTRED_EIGEN_JOINTS and run.structured_inverse is not None:
        return _centred_eigen_bound(run, name, (att, L, t), sign, witness, c)
    S = sign * (run.M_derived - L * ca.DM(np.diag(c)))
    minors = ca.vertcat(*[-ca.det(S[:k, :k]) / float(np.prod(abs(L) * c[:k])) for k in range(1, n + 1)])
    Xr, sub, idx, _ = restrict(minors, run.X, run.lo, run.hi)
    res = run.engine.certify_le(run.compile(sub, Xr), run.lo[idx], run.hi[idx], -1e-12, output=list(range(n)),
                                work=run.limits.work, max_seconds=run.limits.seconds_left(),
                                progress=run.ticker(name), evaluator=run.evaluator)
    cert = L if res.verdict == "pass" else (-math.inf if sign > 0 else math.inf)
    lo_b, hi_b = (cert, att) if sign > 0 else (att, cert)
    why = ""
    if res.verdict != "pass":
        names = coordinate_names(n, idx)
        diag = ""
        if not math.isfinite(res.upper):
            fun = float_engine.FloatFunction.from_expr(sub, Xr)
            diag = "; " + diagnose.diagnose_function(fun, run.lo[idx], run.hi[idx], names=names).text()
        why = (f"{name}: the leading principal minors of {'M - L' if sign > 0 else 'U - M'} (L/U = {L:.6g}, "
               f"the attained value {att:.6g} moved by {t:.3g}) were not all certified > 0 after {res.work} "
               f"cells ({res.reason}){diag}; would help: more --work, a smaller q box ({', '.join(names)}), or a "
               f"larger --gap (the bound aimed at is L = attained / (1 + 0.99 gap))")
    return Bound(name, lo_b, hi_b, witness, run.limits.status(res),
                 time.perf_counter() - t0, int(res.work), run.arithmetic, why)


def _centred_eigen_bound(run, name, aim, sign, witness, c):
    """:func:`_sylvester_bound` by the centred test: ``sign (M - L diag(c)) > 0`` on the q box, M as the
    structured inverse encloses it (positions M does not depend on left out); ``aim`` = (attained value,
    L, t). The shift ``L c`` enters rounded outward, so the statement holds for the exact product."""
    att, L, t = aim
    P, idx, Xr = run.structured_inverse
    t0 = time.perf_counter()
    Lc = L * c
    shift = (float_ops.round_down(Lc), float_ops.round_up(Lc))
    res = certify_pd(P.Menc, run.lo[idx], run.hi[idx], shift, sign, work=run.limits.work,
                     max_seconds=run.limits.seconds_left())
    cert = L if res.verdict == "pass" else (-math.inf if sign > 0 else math.inf)
    lo_b, hi_b = (cert, att) if sign > 0 else (att, cert)
    why = ""
    if res.verdict != "pass":
        names = coordinate_names(run.result.design.n, idx)
        found = (f"found a point where it is not ({', '.join(f'{nm} = {v:.6g}' for nm, v in zip(names, res.witness))}: "
                 "the attained value is not the extremum)" if res.verdict == "fail"
                 else f"did not close after {res.work} cells ({res.reason})")
        why = (f"{name}: the centred test of {'M - L' if sign > 0 else 'U - M'} (L/U = {L:.6g}, the attained value "
               f"{att:.6g} moved by {t:.3g}) {found}; would help: more --work, a smaller q box "
               f"({', '.join(names)}), or a larger --gap (the bound aimed at is L = attained / (1 + 0.99 gap))")
    return Bound(name, lo_b, hi_b, witness, run.limits.status(res), time.perf_counter() - t0, int(res.work),
                 run.arithmetic, why)


def _trajectory_margin(jd):
    """Exact smallest distance of the desired state to the edge of the joint's box (PPoly roots)."""
    from dracon.design.trajectory import box_margin  # here, not at the top, to keep the merge with checks.py local

    return box_margin(jd.trajectory, jd.position, jd.velocity)


def _full_point(x, opset):
    x = np.asarray(x, float)
    if x.size == opset.lo.size:
        return x.tolist()
    # A q-only witness: complete with the centre of the other components.
    full = 0.5 * (opset.lo + opset.hi)
    full[: x.size] = x
    return full.tolist()


def _form_check(name, cond, lower, upper, witness, rho_hi):
    """Verdict on a form of the bound: does a finite rho exist by it?"""
    if lower is not None and lower >= 1.0:
        return Check(name, "fail", lower, upper, None if witness is None else witness.tolist(),
                     f"{cond}: attained {lower:.6g} >= 1, so no finite rho exists by this form")
    if rho_hi is not None:
        return Check(name, "pass", lower, upper, None,
                     f"{cond} holds (<= {upper:.6g}); it requires rho = {np.round(rho_hi, 6).tolist()} "
                     f"(certified sufficient)")
    return Check(name, "undecided", lower, upper, None,
                 f"{cond}: not decided within the budget (attained {lower:.6g})")
