"""tune/: from a specification to a design (``dracon.tune``).

A design-helper stage downstream of design, verify and simulate: it turns
each joint's reference model, boundary layer and integral gain (with beta
and rho from :mod:`dracon.verify.propose`), simulates every candidate in
sampled data over the payload range, keeps the certificate's closure check
beside it, and writes the chosen design as a commented TOML file.
"""

from .candidate import Knobs, candidate_result
from .evaluate import CornerRun, Evaluation, Evaluator, TuneSpec
from .result import TuneResult
from .tuning import certify, tune, tune_problems, with_w0, write_tuned
from .writer import design_toml, write_design, write_path_problems, write_proposal

__all__ = ["tune", "TuneSpec", "TuneResult", "Evaluation", "CornerRun", "Evaluator", "Knobs",
           "candidate_result", "certify", "tune_problems", "with_w0", "write_tuned", "design_toml", "write_design",
           "write_proposal", "write_path_problems"]
