"""Reports: JSON, figures and printed summaries of a calibration
(:mod:`~bayesarm.report.calibration`), a comparison with NUTS
(:mod:`~bayesarm.report.comparison`) and a validation run (:mod:`~bayesarm.report.validation`),
rendered in memory (:mod:`~bayesarm.report.render`) and written by :mod:`bayesarm.files`."""

from bayesarm.report.calibration import (
    calibrated_arm_toml,
    calibration_figures,
    calibration_report,
    render_calibration,
)
from bayesarm.report.comparison import (
    comparison_figures,
    comparison_report,
    format_comparison,
    render_comparison,
)
from bayesarm.report.models import (
    format_model_comparison,
    model_comparison_report,
    render_model_comparison,
)
from bayesarm.report.summary import format_summary
from bayesarm.report.validation import format_validation, render_validation, validation_figures

__all__ = [
    "calibrated_arm_toml",
    "calibration_figures",
    "calibration_report",
    "comparison_figures",
    "comparison_report",
    "format_comparison",
    "format_model_comparison",
    "format_summary",
    "format_validation",
    "model_comparison_report",
    "render_calibration",
    "render_comparison",
    "render_model_comparison",
    "render_validation",
    "validation_figures",
]
