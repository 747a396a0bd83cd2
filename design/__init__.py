"""design/: the first stage of the pipeline.

Modules: ``robot`` (frozen chain descriptions: joints, bodies, drives),
``models`` (the canonical models: pendulum, the paper's arm, planar chains,
PUMA 560, URDF arms), ``urdf`` (URDF import), ``dynamics`` (the Lagrangian
derivation: M, C, c, g, fd, E, D as CasADi Functions; the sympy face),
``split`` (the decentralized split and the matching condition), ``gains``
(reference models, K_x, K_b, P by ``control.lyap``), ``law`` (the per-joint
control law as one CasADi Function), ``trajectory`` (desired trajectories as
piecewise polynomials), ``config`` (design files: parsing and validation), ``spec`` (the validated Design it returns), ``synthesis`` (the design
step), ``cases`` (the built-in designs).

Nothing here imports a later stage (verify, simulate, codegen, reports).
Import the modules themselves (``from dracon.design.law import joint_law``);
the package namespace exports nothing, so that ``import dracon.design`` stays
cheap.
"""

__all__: list[str] = []
