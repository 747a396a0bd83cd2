"""reports/: what a person reads (``dracon.reports``): the figures of a simulation."""

from .figures import FigureError, write_figures
from .robustness_figures import write_robustness_figures

__all__ = ["write_figures", "FigureError", "write_robustness_figures"]
