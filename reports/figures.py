"""Figures of a simulation: the counterparts of the paper's Figures 2-7, and more.

``write_figures(sim_result, out_dir)`` writes each figure as SVG and PNG:

=========================  ==============================================
file stem                  content (paper counterpart for two joints)
=========================  ==============================================
``positions``              joint positions, (3-5) without w (Fig. 2)
``velocities``             joint velocities, (3-5) without w (Fig. 3)
``position_error_<k>_<j>`` position error of joint j, with and without w
                           (Figs. 4, 5)
``velocity_error_<k>_<j>`` velocity error of joint j, with and without w
                           (Figs. 6, 7)
``torques``                joint torques of every run
``sliding_variable``       s_i = b_i^T P_i e_i against the layer +-delta_i
``baselines``              position errors of every run, with the PD and
                           computed-torque baselines
=========================  ==============================================

Errors are model minus plant, e_i = x_mi - x_i (docs/method.md s.4). Matplotlib
runs on the Agg canvas without pyplot (no global state); every path is
resolved and must lie inside ``out_dir``.
"""

from __future__ import annotations

import re
import textwrap
from contextlib import contextmanager
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

from dracon.errors import DraconError

__all__ = ["write_figures", "simulation_figures", "FigureError", "save_figure", "new_figure", "output_dir",
           "laid_out"]

_STYLE = {
    "adaptive": ("C0", "-"),
    "adaptive_integral": ("C1", "--"),
    "adaptive_integral_sampled": ("C2", ":"),
    "pd": ("C3", "-."),
    "computed_torque": ("C4", (0, (5, 1, 1, 1))),
}
_SHORT = {
    "adaptive": "(3-5), no integral",
    "adaptive_integral": "(3-13), with integral w",
    "adaptive_integral_sampled": "(3-13) sampled-data",
    "pd": "PD baseline",
    "computed_torque": "computed torque",
}


class FigureError(DraconError):
    """A figure cannot be written where asked."""


def _safe(name):
    return re.sub(r"[^A-Za-z0-9_]", "_", name)[:32] or "joint"


def _target(out, stem, ext):
    p = (out / f"{stem}.{ext}").resolve()
    if not p.is_relative_to(out):
        raise FigureError(f"refusing to write {p}: outside the output directory {out}")
    return p


@contextmanager
def laid_out(fig):
    """``fig`` laid out once, its layout engine off while it is saved (restored after).

    matplotlib's ``savefig`` draws the whole figure once more, unrendered, before it prints
    whenever the figure has a layout engine (even the ``"none"`` placeholder): laid out here,
    each file saved inside the block costs one draw. The layout is the one ``savefig`` would
    compute (the same renderer measures the text: the figure's canvas), so the files are the
    same, byte for byte.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        With its canvas set (FigureCanvasSVG or FigureCanvasAgg).
    """
    engine, dpi = fig.get_layout_engine(), fig.dpi
    try:
        if engine is not None:
            engine.execute(fig)
            # A vector canvas measures at 72 dpi and leaves the figure there: back to its own dpi
            # (the resolution of any rasterized artist), as savefig restores it.
            fig.dpi = dpi
            fig.set_layout_engine(None)  # None, not "none": see above
        yield fig
    finally:
        fig.dpi = dpi
        fig.set_layout_engine(engine)


def save_figure(fig, out, stem, written):
    """Write ``fig`` as ``out/stem.svg`` and ``.png`` (reproducible metadata), appending the paths to ``written``.

    Raises
    ------
    FigureError
        A path outside ``out`` (a resolved directory), or a write that fails.
    """
    paths = [(_target(out, stem, ext), ext, canvas) for ext, canvas in (("svg", FigureCanvasSVG),
                                                                        ("png", FigureCanvasAgg))]
    FigureCanvasSVG(fig)
    # Laid out once (measured on the SVG canvas, as before the first file), not once per file.
    with laid_out(fig):
        for p, ext, canvas in paths:
            canvas(fig)
            # Fixed metadata keeps the files reproducible.
            meta = {"Date": None} if ext == "svg" else {"Software": None}
            try:
                with matplotlib.rc_context({"svg.hashsalt": "dracon"}):
                    fig.savefig(p, format=ext, dpi=120, metadata=meta)
            except OSError as exc:
                raise FigureError(f"cannot write {p}: {exc.strerror or exc}") from None
            written.append(p)


def output_dir(out_dir):
    """The resolved output directory, created if missing (FigureError if it cannot be)."""
    out = Path(out_dir).resolve()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FigureError(f"cannot create the output directory {out}: {exc.strerror or exc}") from None
    return out


def new_figure(nrows, title, sharex=True):
    """A figure of ``nrows`` stacked axes under a wrapped title: (Figure, (nrows,) array of Axes)."""
    fig = Figure(figsize=(7.5, 2.6 * nrows + 0.8), layout="constrained")
    axes = fig.subplots(nrows, 1, squeeze=False, sharex=sharex)[:, 0]
    # Long titles wrap instead of running off the figure.
    fig.suptitle(textwrap.fill(title, 80), fontsize=11)
    return fig, axes


def _cf(n, number):
    return f" (cf. paper Fig. {number})" if n == 2 and number else ""


def _line(ax, run, y, name=None):
    color, ls = _STYLE.get(run.name, ("k", "-"))
    ax.plot(run.t, y, color=color, linestyle=ls, linewidth=1.3, label=name or _SHORT.get(run.name, run.name))


def _finish(fig, axes, stem, legend_first=True):
    """Legend on the first axes, time label on the last; returns (stem, fig)."""
    if legend_first:
        axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time [s]")
    return stem, fig


def _states(sim_result):
    """Figs. 2 and 3: positions and velocities without the integral signal."""
    base = sim_result.runs["adaptive"]
    joints = sim_result.design_result.design.joints
    n, name = len(joints), sim_result.design_name
    for stem, attr, dattr, unit, number, what in (
        ("positions", "q", "qd", "rad", 2, "joint positions"),
        ("velocities", "dq", "dqd", "rad/s", 3, "joint velocities"),
    ):
        fig, axes = new_figure(n, f"{name}: {what}, (3-5) without the integral signal{_cf(n, number)}")
        for i, (ax, jd) in enumerate(zip(axes, joints)):
            ax.plot(base.t, getattr(base, dattr)[:, i], "k--", linewidth=1.0, label="desired")
            _line(ax, base, getattr(base, attr)[:, i], "plant")
            ax.set_ylabel(f"{jd.name} [{unit}]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="best")
        yield _finish(fig, axes, stem, legend_first=False)


def _pair(runs):
    return [runs[k] for k in ("adaptive", "adaptive_integral") if k in runs]


def _errors(sim_result):
    """Figs. 4-7: errors of each joint with and without the integral signal."""
    pair = _pair(sim_result.runs)
    joints = sim_result.design_result.design.joints
    n, name = len(joints), sim_result.design_name
    for kind, attr, mattr, unit, first in (("position", "q", "qm", "rad", 4),
                                           ("velocity", "dq", "dqm", "rad/s", 6)):
        for i, jd in enumerate(joints):
            fig, axes = new_figure(1, f"{name}: {kind} error of joint {jd.name}, with and without "
                                f"the integral signal{_cf(n, first + i)}")
            ax = axes[0]
            for r in pair:
                _line(ax, r, getattr(r, mattr)[:, i] - getattr(r, attr)[:, i])
            ax.axhline(0.0, color="0.6", linewidth=0.6)
            ax.set_ylabel(f"e [{unit}] (model - plant)")
            ax.grid(True, alpha=0.3)
            yield _finish(fig, axes, f"{kind}_error_{i + 1}_{_safe(jd.name)}")


def _torques(sim_result):
    """Torques of every run."""
    joints = sim_result.design_result.design.joints
    fig, axes = new_figure(len(joints), f"{sim_result.design_name}: joint torques")
    for i, (ax, jd) in enumerate(zip(axes, joints)):
        for r in sim_result.runs.values():
            _line(ax, r, r.tau[:, i])
        ax.set_ylabel(f"{jd.name} torque [N m]")
        ax.grid(True, alpha=0.3)
    yield _finish(fig, axes, "torques")


def _sliding(sim_result):
    """Sliding variable and boundary layer."""
    pair = _pair(sim_result.runs)
    joints = sim_result.design_result.design.joints
    fig, axes = new_figure(len(joints), f"{sim_result.design_name}: s = b^T P e and the boundary layer |s| <= delta")
    for i, (ax, jd) in enumerate(zip(axes, joints)):
        for r in pair:
            _line(ax, r, r.s[:, i])
        smax = max(np.max(np.abs(r.s[:, i])) for r in pair)
        if jd.delta <= 20 * smax:
            for sgn in (1, -1):
                ax.axhline(sgn * jd.delta, color="0.3", linewidth=0.8, linestyle=":")
            note = f"delta = {jd.delta:g} (dotted)"
        else:
            note = f"delta = {jd.delta:g}, {jd.delta / max(smax, 1e-300):.3g} x max |s|: off the scale"
        ax.set_title(note, fontsize=8, loc="right")
        # s = beta_i (P_i e_i)_2 carries beta's unit 1/(kg m^2) times P e's.
        ax.set_ylabel(f"s, {jd.name} [1/(kg m^2) x P e]")
        ax.grid(True, alpha=0.3)
    yield _finish(fig, axes, "sliding_variable")


def _baselines(sim_result):
    """Position error with respect to the desired trajectory, every run."""
    joints = sim_result.design_result.design.joints
    fig, axes = new_figure(len(joints), f"{sim_result.design_name}: position error q_d - q of every run, "
                                  f"with the baselines")
    for i, (ax, jd) in enumerate(zip(axes, joints)):
        for r in sim_result.runs.values():
            _line(ax, r, r.qd[:, i] - r.q[:, i])
        ax.axhline(0.0, color="0.6", linewidth=0.6)
        ax.set_ylabel(f"{jd.name} error [rad]")
        ax.grid(True, alpha=0.3)
    yield _finish(fig, axes, "baselines")


def write_figures(sim_result, out_dir):
    """Write the figures of a simulation as SVG and PNG.

    Parameters
    ----------
    sim_result : SimulationResult
    out_dir : str or Path
        Created if missing; nothing is written outside it.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    FigureError
        If a target path resolves outside ``out_dir``, or cannot be written.
    """
    out = output_dir(out_dir)
    written = []
    for stem, fig in simulation_figures(sim_result):
        save_figure(fig, out, stem, written)
    return written


def simulation_figures(sim_result):
    """The figures of a simulation, in the order of the table above, not written.

    Parameters
    ----------
    sim_result : SimulationResult

    Returns
    -------
    list of (str, matplotlib.figure.Figure)
        (file stem, figure) pairs.
    """
    return [pair for build in (_states, _errors, _torques, _sliding, _baselines) for pair in build(sim_result)]
