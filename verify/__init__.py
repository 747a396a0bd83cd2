"""verify/: the robotics verification of a design.

Modules: ``operating`` (the operating set and the quantities over it),
``local_search`` (attained sups by multi-start IPOPT), ``closed_form``
(exact and ball-arithmetic certificates: Lyapunov, linear sups), ``trig_model``
(the compact trigonometric model of E, D, M), ``rho`` (the forms of the rho
bound), ``checks`` (the brackets and the verdicts), ``verdicts`` (the result types: Bound, Check, VerifyResult), ``widening`` (bounds on the compact
graph widened to hold for the derived model), ``weighted`` (the
beta^1/2-weighted norm of E matching is certified in), ``witness`` (points
by coordinate name), ``propose`` (the design helper).
The certified arithmetic they rest on is the subpackage :mod:`dracon.verify.certify`.
"""

__all__: list[str] = []
