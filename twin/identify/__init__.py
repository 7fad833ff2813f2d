"""System identification: fit the twin's uncertain parameters to recorded rig runs.

One concept a module: ``parameters`` (what is fitted, with bounds, and how values become a
model variant), ``fitting`` (least squares on the replay error), ``fitted_model`` (the MJCF
written), ``comparison`` (replay errors before and after), ``figure`` (the report's figure)
and ``cli`` (``python -m twin.identify``, whose help says how it all fits together). The
experiment it fits to is ``twin.excitation.Excitation``.
"""

from twin.identify.cli import main
from twin.identify.comparison import before_after, report
from twin.identify.figure import plot_report
from twin.identify.fitted_model import write_model
from twin.identify.fitting import Fit, FitConfig, fit
from twin.identify.parameters import (
    PARAMETERS,
    Parameter,
    model_params,
    nominal_values,
    plant_for,
)

__all__ = [
    "PARAMETERS",
    "Fit",
    "FitConfig",
    "Parameter",
    "before_after",
    "fit",
    "main",
    "model_params",
    "nominal_values",
    "plant_for",
    "plot_report",
    "report",
    "write_model",
]
