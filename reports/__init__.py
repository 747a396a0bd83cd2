"""reports/: what a person reads (``dracon.reports``): the figures of a simulation."""

from .figures import FigureError, write_figures

__all__ = ["write_figures", "FigureError"]
