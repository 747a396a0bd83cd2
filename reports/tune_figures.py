"""The figure of ``dracon tune``: the trade-off the chosen design sits on.

Two panels over the candidates simulated at every corner: worst-case
tracking error against peak torque demand over its limit (max over joints
and corners; N m without a limit; the front marked, the chosen design
circled), and worst-case tracking error against the certified ultimate
bound of docs/method.md s.6 (log scale), which shows how far the
certificate is from what the sampled loop does. When no candidate closes
the loop the second panel says so with the numbers of the tuner's finding:
the smallest certified ultimate bound, the delta it needs, and what the
chosen design does in sampled data with its delta at the closing one.
Agg canvas, no pyplot.
"""

from __future__ import annotations

import math
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dracon.errors import DesignError
from dracon.tune.tuning import torque_key

__all__ = ["front_figure", "front_plot"]


def _points(res, key):
    pts = []
    for i, e in enumerate(res.evaluations):
        if e.complete and math.isfinite(e.worst_error) and e.worst_error < 1.0:
            pts.append((i, e.worst_error, key(e)))
    return pts


class _TorqueKey:
    """The first panel's x coordinate of an evaluation (:func:`dracon.tune.tuning.torque_key`)."""

    def __init__(self, spec):
        self.spec = spec

    def __call__(self, e):
        return torque_key(e, self.spec)


def _closure_note(res):
    """The second panel's text when no candidate closes the loop (empty string otherwise)."""
    codes = {f.code for f in res.findings}
    if "closure-never-passes" not in codes:
        return ""
    best = min(res.evaluations, key=lambda e: max(e.ultimate_bound))
    lines = ["No candidate closes the loop (a finding about the method, not about this arm's tuning): "
             f"the smallest certified ultimate bound, {max(best.ultimate_bound):.3g} at w = "
             f"{[round(x, 1) for x in best.knobs.w]} rad/s,",
             "needs delta <= " + ", ".join("none" if d is None else f"{d:.2g}" for d in best.delta_max)
             + " (its delta " + ", ".join(f"{d:.2g}" for d in best.delta) + ")."]
    c = res.closing
    if c is not None:
        what = ("diverges" if c.diverged else
                f"max error {max(c.max_error):.3g} rad, peak demand {max(c.peak_torque):.3g} N m"
                + (", chattering" if any(c.chattering) else ""))
        lines.append(f"The chosen design with its delta at the closing one, in sampled data: {what}.")
    return "\n".join(lines)


def front_figure(res, path):
    """Draw the trade-off of a TuneResult to ``path`` (PNG or SVG by suffix).

    Parameters
    ----------
    res : TuneResult
    path : str or Path
        Its folder must exist; suffix ``.png`` or ``.svg``.

    Returns
    -------
    Path
    """
    out = Path(path)
    if out.suffix not in (".png", ".svg"):
        raise DesignError([f"figure: must end in .png or .svg, got {str(out)!r}"])
    if not out.resolve().parent.is_dir():
        raise DesignError([f"figure: folder {str(out.resolve().parent)!r} does not exist"])
    front_plot(res).savefig(out)
    return out


def front_plot(res):
    """The trade-off of a TuneResult as a matplotlib Figure (Agg canvas; two panels, see the module).

    Parameters
    ----------
    res : TuneResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(10, 4.2))
    FigureCanvasAgg(fig)
    limited = res.spec.torque_limit is not None or res.spec.torque_ratio is not None
    panels = ((fig.add_subplot(1, 2, 1), _TorqueKey(res.spec),
               "peak torque demand / limit (max over joints, corners)" if limited else
               "peak torque demand (max over joints), N m", set(res.front)),
              (fig.add_subplot(1, 2, 2), lambda e: max(e.ultimate_bound), "certified ultimate bound on ||e||",
               set(res.front_bound)))
    for ax, key, label, front in panels:
        pts = _points(res, key)
        ax.scatter([p[2] for p in pts], [p[1] for p in pts], s=14, c="0.6", label="candidates (every corner)")
        fr = sorted((p for p in pts if p[0] in front), key=lambda p: p[2])
        ax.plot([p[2] for p in fr], [p[1] for p in fr], "-o", ms=4, c="tab:blue", label="front")
        if res.chosen is not None and res.chosen.complete:
            ax.scatter([key(res.chosen)], [res.chosen.worst_error], s=90, facecolors="none",
                       edgecolors="tab:red", label="chosen")
        ax.axhline(res.spec.tolerance, ls="--", c="tab:green", lw=1, label="tolerance")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("worst max |q_d - q|, rad")
        ax.grid(True, which="both", alpha=0.3)
    panels[1][0].set_xscale("log")
    if limited:
        panels[0][0].axvline(1.0, ls="--", c="tab:orange", lw=1, label="torque limit")
    panels[0][0].legend(fontsize=7)
    note = _closure_note(res)
    fig.suptitle(f"dracon tune {res.case}: h = {res.spec.period:g} s, payload "
                 f"{res.spec.payload[0]:g}..{res.spec.payload[1]:g} kg", fontsize=9)
    if note:  # below both panels: the certificate's finding, stated as one about the method
        fig.set_size_inches(10, 5.2)
        fig.text(0.5, 0.01, note, ha="center", va="bottom", fontsize=7.5)
        fig.tight_layout(rect=(0, 0.17, 1, 1))
    else:
        fig.tight_layout()
    return fig
