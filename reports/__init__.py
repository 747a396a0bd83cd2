"""reports/: what a person reads (``dracon.reports``): the figures of a simulation."""

from .figures import FigureError, write_figures
from .robustness_figures import write_robustness_figures
from .tune_figures import front_figure

__all__ = ["write_figures", "FigureError", "write_robustness_figures", "front_figure"]
