"""simulate/: the closed-loop simulation stage (``dracon.simulate``).

Closed loop with the design's law (3-5) / (3-13) (:mod:`.closed_loop`),
sampled data through a drive model (:mod:`.sampled`), Monte-Carlo
robustness studies (:mod:`.robustness`), the PD and computed-torque baselines,
per-joint metrics (:mod:`.metrics`) and the source's claims about the
responses (:mod:`.claims`). It reads ``dracon.design`` (the law Function,
the trajectories' pieces) and ``dracon.verify.rho`` (the ultimate bound);
nothing upstream imports it.
"""

from .claims import CONVERGED_FRACTION, ClaimCheck, response_claims
from .closed_loop import ClosedLoop, run_law
from .metrics import (CHATTER_PER_S, BoxExcursion, ErrorStats, JointMetrics, UltimateBoundCheck,
                      joint_metrics, ultimate_bound)
from .options import SimOptions, SimulationError
from .plant import ParametricPlant, initial_state, perturbed_chain, simulated_plant
from .result import SimulationResult
from .robustness import RobustnessResult, StudySpec, run_study
from .run import Law, Run
from .sampled import FixedStepSampled, drive_readings, run_sampled
from .simulation import (TIGHT_ATOL, TIGHT_RTOL, RunDifference, SimulationChecks, ToleranceCheck,
                         simulate)

__all__ = [
    "simulate",
    "SimOptions",
    "Run",
    "Law",
    "SimulationResult",
    "SimulationError",
    "ClosedLoop",
    "run_law",
    "run_sampled",
    "drive_readings",
    "FixedStepSampled",
    "ParametricPlant",
    "run_study",
    "StudySpec",
    "RobustnessResult",
    "perturbed_chain",
    "simulated_plant",
    "initial_state",
    "ultimate_bound",
    "joint_metrics",
    "JointMetrics",
    "ErrorStats",
    "BoxExcursion",
    "UltimateBoundCheck",
    "SimulationChecks",
    "ToleranceCheck",
    "RunDifference",
    "ClaimCheck",
    "response_claims",
    "CHATTER_PER_S",
    "CONVERGED_FRACTION",
    "TIGHT_RTOL",
    "TIGHT_ATOL",
]
