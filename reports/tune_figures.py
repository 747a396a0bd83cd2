"""The figure of ``dracon tune``: the trade-off the chosen design sits on.

Two panels over the candidates simulated at every corner: worst-case
tracking error against peak torque demand (the front marked, the chosen
design circled), and worst-case tracking error against the certified
ultimate bound of docs/method.md s.6 (log scale), which shows how far the
certificate is from what the sampled loop does. Agg canvas, no pyplot.
"""

from __future__ import annotations

import math
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dracon.errors import DesignError

__all__ = ["front_figure", "front_plot"]


def _points(res, key):
    pts = []
    for i, e in enumerate(res.evaluations):
        if e.complete and math.isfinite(e.worst_error) and e.worst_error < 1.0:
            pts.append((i, e.worst_error, key(e)))
    return pts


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
    panels = ((fig.add_subplot(1, 2, 1), lambda e: max(e.peak_torque), "peak torque demand (max over joints), N m",
               set(res.front)),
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
    panels[0][0].legend(fontsize=7)
    fig.suptitle(f"dracon tune {res.case}: h = {res.spec.period:g} s, payload "
                 f"{res.spec.payload[0]:g}..{res.spec.payload[1]:g} kg", fontsize=9)
    fig.tight_layout()
    return fig
