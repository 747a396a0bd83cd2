"""The Python sampled-data run the software-in-the-loop check reproduces.

The only module of ``dracon.codegen`` that imports the simulation.
"""

from __future__ import annotations

from dracon.simulate import SimOptions, run_sampled

__all__ = ["sampled_run", "REFERENCE_RTOL", "REFERENCE_ATOL"]

# cvodes tolerances of the reference: tight enough that its own error is far
# below the 1e-9 the loop test asks for (the paper's arm: ~3e-11 at 1e-14,
# ~3e-9 at 1e-12); the check measures it by a second run at 10x the tolerance.
REFERENCE_RTOL = 1e-14
REFERENCE_ATOL = 1e-14


def sampled_run(design_result, period, t_end, rtol=REFERENCE_RTOL, atol=REFERENCE_ATOL):
    """(3-13) sampled every ``period`` s up to ``t_end`` s, from x(0) = x_d(0), w(0) = 0.

    Parameters
    ----------
    design_result : DesignResult
    period, t_end : float
        s.
    rtol, atol : float
        cvodes tolerances between samples.

    Returns
    -------
    Run
        ``t, q, dq, w, tau`` at the samples t_k = k period.
    """
    opts = SimOptions(t_end=float(t_end), rtol=rtol, atol=atol, baselines=False, check=False)
    return run_sampled(design_result, period, opts)
