"""Figures of a Monte-Carlo robustness study (``dracon robustness --out DIR``).

``write_robustness_figures(result, out_dir)`` writes, as SVG and PNG:

=======================  ================================================
file stem                content
=======================  ================================================
``robustness_errors``    per joint, the histogram of the runs' maximum
                         tracking error max |q_d - q| (rad)
``robustness_worst``     per joint, the worst run's tracking error
                         q_d - q over time, with its parameters
=======================  ================================================

In the style of :mod:`dracon.reports.figures`: the Agg and SVG canvases
without pyplot, fixed metadata, every path inside ``out_dir``.
"""

from __future__ import annotations


import numpy as np

from .figures import FigureError, new_figure, output_dir, save_figure

__all__ = ["write_robustness_figures", "robustness_histograms", "robustness_worst"]


def robustness_histograms(res):
    """Per joint, the histogram of the runs' max |q_d - q| (Figure, stem ``robustness_errors``)."""
    n = len(res.joints)
    fig, axes = new_figure(n, f"{res.design_name}: maximum tracking error of {len(res.outcomes)} runs "
                        f"({res.drive}, h = {res.period:g} s)", sharex=False)
    for i, (ax, j) in enumerate(zip(axes, res.joints)):
        e = np.array([o.max_abs_error[i] for o in res.outcomes])
        e = e[np.isfinite(e)]
        ax.hist(e, bins=min(50, max(5, len(e) // 10)), color="C0", alpha=0.8)
        ax.axvline(res.worst.max_abs_error[i], color="C3", linestyle="--", linewidth=1.0, label="worst run")
        ax.set_xlabel(f"{j}: max |q_d - q| [rad]")
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    return fig


def robustness_worst(res):
    """Per joint, the worst run's q_d - q over time (Figure, stem ``robustness_worst``), or None."""
    run = res.worst_run
    if run is None:
        return None
    p = res.worst.perturbation
    n = len(res.joints)
    fig, axes = new_figure(n, f"{res.design_name}: worst run #{p.index} (payload {p.payload:.3g} kg, mass scale "
                        f"{', '.join(f'{x:.3g}' for x in p.mass_scale)})", sharex=True)
    for i, (ax, j) in enumerate(zip(axes, res.joints)):
        ax.plot(run.t, run.qd[:, i] - run.q[:, i], color="C3", linewidth=1.2)
        ax.set_ylabel(f"{j}: q_d - q [rad]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig


def write_robustness_figures(result, out_dir):
    """Write the figures of a robustness study as SVG and PNG.

    Parameters
    ----------
    result : RobustnessResult
    out_dir : str or Path
        Created if missing; nothing is written outside it.

    Returns
    -------
    list of Path

    Raises
    ------
    FigureError
    """
    out = output_dir(out_dir)
    written = []
    save_figure(robustness_histograms(result), out, "robustness_errors", written)
    worst = robustness_worst(result)
    if worst is not None:
        save_figure(worst, out, "robustness_worst", written)
    return written
