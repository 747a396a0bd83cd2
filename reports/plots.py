"""The report's figures as SVG text: the simulation figures and ||E(q)|| over the workspace.

SVG is written with text as text (``svg.fonttype = "none"``: small, and
selectable in the page), a fixed hash salt and no date, so the same input
gives byte-identical figures.
"""

from __future__ import annotations

import io

import matplotlib
import numpy as np
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

from .figures import laid_out, simulation_figures
from .robustness_figures import robustness_histograms, robustness_worst
from .tune_figures import front_plot

__all__ = ["svg_text", "simulation_svgs", "matching_heatmap", "tune_svgs", "robustness_svgs", "HEATMAP_POINTS"]

# Grid points per joint axis of the ||E(q)||_2 heat map.
HEATMAP_POINTS = 81

_CAPTIONS = {
    "positions": "Joint positions under (3-5), without the integral signal, against the desired trajectory",
    "velocities": "Joint velocities under (3-5), without the integral signal",
    "torques": "Joint torques of every run",
    "sliding_variable": "The sliding variable s = b^T P e of each joint against the boundary layer |s| <= delta",
    "baselines": "Position error q_d - q of every run, with the PD and computed-torque baselines",
}


def svg_text(fig):
    """A matplotlib Figure as reproducible SVG text.

    Parameters
    ----------
    fig : matplotlib.figure.Figure

    Returns
    -------
    str
    """
    FigureCanvasSVG(fig)
    buf = io.StringIO()
    # Laid out once: savefig would draw the figure twice (see laid_out).
    with matplotlib.rc_context({"svg.hashsalt": "dracon", "svg.fonttype": "none"}), laid_out(fig):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def _caption(stem, joint_names):
    if stem in _CAPTIONS:
        return _CAPTIONS[stem]
    kind, _, rest = stem.partition("_error_")
    k = int(rest.split("_", 1)[0])
    return f"{kind.capitalize()} error of joint {joint_names[k - 1]} (model minus plant), with and without " \
           f"the integral signal"


def simulation_svgs(sim_result):
    """The simulation figures (reports/figures.py) as (stem, caption, svg) triples.

    Parameters
    ----------
    sim_result : SimulationResult

    Returns
    -------
    list of (str, str, str)
    """
    names = [jd.name for jd in sim_result.design_result.design.joints]
    paper = {"positions": 2, "velocities": 3}
    out = []
    for stem, fig in simulation_figures(sim_result):
        caption = _caption(stem, names)
        number = paper.get(stem)
        if number is None and "_error_" in stem and len(names) == 2:
            k = int(stem.split("_error_")[1].split("_", 1)[0])
            number = (4 if stem.startswith("position") else 6) + k - 1
        if number and len(names) == 2:
            caption += f" (the paper's Fig. {number})"
        out.append((stem, caption, svg_text(fig)))
    return out


def matching_grid(design_result, points=HEATMAP_POINTS):
    """||E(q)||_2 on a grid of the joint-position box of a 2-joint design.

    Parameters
    ----------
    design_result : DesignResult
    points : int

    Returns
    -------
    q1, q2 : (points,) arrays
    norm : (points, points) array
        ``norm[j, i]`` = ||E(q1[i], q2[j])||_2 for the design's beta.
    """
    lo, hi = design_result.design.q_box
    q1 = np.linspace(lo[0], hi[0], points)
    q2 = np.linspace(lo[1], hi[1], points)
    g1, g2 = np.meshgrid(q1, q2)
    qs = np.vstack([g1.ravel(), g2.ravel()])
    E = design_result.dynamics.E.map(qs.shape[1])(qs, np.tile(design_result.beta[:, None], qs.shape[1]))
    E = np.asarray(E).reshape(2, qs.shape[1], 2).transpose(1, 0, 2)  # [E_0 | E_1 | ...]
    norm = np.linalg.norm(E, ord=2, axis=(1, 2)).reshape(g1.shape)
    return q1, q2, norm


def matching_heatmap(design_result):
    """The heat map of ||E(q)||_2 over the position box (2 joints only).

    Parameters
    ----------
    design_result : DesignResult

    Returns
    -------
    (str, str, str)
        (stem, caption, svg).
    """
    q1, q2, norm = matching_grid(design_result)
    joints = design_result.design.joints
    fig = Figure(figsize=(6.4, 4.6), layout="constrained")
    ax = fig.subplots()
    mesh = ax.pcolormesh(q1, q2, norm, shading="nearest", cmap="viridis",
                         rasterized=True)  # one embedded image, not 81 x 81 vector cells
    cbar = fig.colorbar(mesh, ax=ax)
    cbar.set_label("||E(q)||_2")
    if norm.min() < 1.0 < norm.max():
        ax.contour(q1, q2, norm, levels=[1.0], colors="w", linewidths=1.2)
    m = design_result.matching
    ax.plot([m.argmax[0]], [m.argmax[1]], "r+", markersize=12, mew=2, label="optimizer's sup")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel(f"q1, {joints[0].name} [rad]")
    ax.set_ylabel(f"q2, {joints[1].name} [rad]")
    ax.set_title(f"||E(q)||_2 for beta = {', '.join(f'{b:g}' for b in design_result.beta)}: "
                 f"grid max {norm.max():.4g}, min {norm.min():.4g}; (2-7a) needs < 1 everywhere", fontsize=9)
    caption = (f"||E(q)||_2 = ||beta^-1 M^-1(q) - I||_2 over the joint-position box ({HEATMAP_POINTS} x "
               f"{HEATMAP_POINTS} grid); the cross marks where the optimizer attains the sup; a white "
               f"contour, when present, is the level 1 of the matching condition (2-7a)")
    return "matching_heatmap", caption, svg_text(fig)


def tune_svgs(tune_result):
    """The tuner's trade-off figure: [(stem, caption, svg)] (none when no candidate completed)."""
    if not tune_result.evaluations:
        return []
    return [("tune_front", "dracon tune: worst tracking error of every candidate against its peak torque "
             "demand and against its certified ultimate bound; the front, the chosen design and the tolerance",
             svg_text(front_plot(tune_result)))]


def robustness_svgs(rob_result):
    """The Monte-Carlo figures: [(stem, caption, svg)]."""
    out = [("robustness_errors", "dracon robustness: histogram of each joint's maximum tracking error over "
            "the runs, the worst run marked", svg_text(robustness_histograms(rob_result)))]
    worst = robustness_worst(rob_result)
    if worst is not None:
        out.append(("robustness_worst", "dracon robustness: the worst run's tracking error q_d - q over time",
                    svg_text(worst)))
    return out
