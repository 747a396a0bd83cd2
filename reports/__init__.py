"""reports/: what a person reads (``dracon.reports``): the figures of a simulation and the design report."""

from .build import ReportResult, build_report, default_out
from .figures import FigureError, simulation_figures, write_figures
from .robustness_figures import write_robustness_figures
from .tune_figures import front_figure

__all__ = ["build_report", "ReportResult", "default_out", "write_figures", "simulation_figures", "FigureError",
           "write_robustness_figures", "front_figure"]
