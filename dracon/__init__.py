"""dracon: decentralized robust adaptive control of robot manipulators.

Implements the controller of Yuan & Book, "Decentralized Adaptive Control of
Robot Manipulators with Robust Stabilization Design", Proc. 1988 American
Control Conference, pp. 102-107, as a design pipeline:
``design`` (model, split, gains) -> ``verify`` -> ``codegen`` -> ``reports``.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
