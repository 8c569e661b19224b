"""bayesarm: Bayesian kinematic calibration of serial robot arms and coordinate-measuring arms.

The pipeline, one module per step::

    kinematics (Arm, FK) -> data, dataset, datasets (measurements, split, files)
        -> likelihood (THE log-likelihood core, Term) -> lengths, points (kinds of measurement)
        -> model (Model: the one interface every engine takes), parameters (named blocks)
        -> priors -> regression, mle, fsbm, laplace, nuts (engines, each returns a Posterior)
        -> bounds (predict, coverage) -> diagnostics (ArviZ), comparison
        -> pipeline (calibrate, compare), sensitivity, identifiability, validation (SBC)
        -> report, plots, files -> cli

Importing bayesarm switches JAX to float64 (calibration lives at the micrometre level); every
entry point refuses to run if x64 is switched off afterwards.
"""

import jax

jax.config.update("jax_enable_x64", True)

from importlib.metadata import PackageNotFoundError, version  # noqa: E402

from bayesarm.arm import SerialArm  # noqa: E402
from bayesarm.bounds import Prediction, k_for_level, predict  # noqa: E402
from bayesarm.data import LengthData, PointData  # noqa: E402
from bayesarm.dataset import SPLITS, Dataset  # noqa: E402
from bayesarm.datasets import PAPER_DATASET, load_dataset, paper_dataset  # noqa: E402
from bayesarm.datasets.urdf import calibrated_urdf, read_urdf_arm  # noqa: E402
from bayesarm.errors import BayesarmError, DataError, NumericalError  # noqa: E402
from bayesarm.fsbm import fit_fsbm, fsbm_update  # noqa: E402
from bayesarm.identifiability import (  # noqa: E402
    Identifiability,
    free_set_advice,
    identifiability,
)
from bayesarm.kinematics import (  # noqa: E402
    Arm,
    forward_kinematics,
    link_transforms,
    probe_positions,
)
from bayesarm.laplace import fit_laplace_map  # noqa: E402
from bayesarm.lengths import LengthTerm, length_residuals, predicted_lengths  # noqa: E402
from bayesarm.likelihood import NORMALISATIONS, Term  # noqa: E402
from bayesarm.mle import fit_mle  # noqa: E402
from bayesarm.model import ERROR_MODELS, KINDS, Model, model_for  # noqa: E402
from bayesarm.parameters import Block, Layout  # noqa: E402
from bayesarm.pipeline import Calibration, Comparison, calibrate, compare  # noqa: E402
from bayesarm.points import PointTerm, predicted_points  # noqa: E402
from bayesarm.posterior import Posterior  # noqa: E402
from bayesarm.priors import Prior, block_correlation, lambda_prior, make_prior, prior_for  # noqa: E402
from bayesarm.regression import fit_regression  # noqa: E402
from bayesarm.seating import SeatingLengthTerm  # noqa: E402
from bayesarm.sensitivity import sensitivity  # noqa: E402
from bayesarm.urdf import UrdfArm  # noqa: E402

# NUTS and the ArviZ boundary import NumPyro/ArviZ (slow); they load on first use.
_LAZY = {
    "fit_nuts": "bayesarm.nuts",
    "sample_nuts": "bayesarm.nuts",
    "mcmc_diagnostics": "bayesarm.diagnostics",
    "to_inference_data": "bayesarm.draws",
    "load_draws": "bayesarm.draws",
    "gaussian_metrics": "bayesarm.comparison",
    "psis_khat": "bayesarm.comparison",
    "compare_models": "bayesarm.model_comparison",
    "ModelComparison": "bayesarm.model_comparison",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'bayesarm' has no attribute {name!r}")


try:
    __version__ = version("bayesarm")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0+unknown"

__all__ = [
    "ERROR_MODELS",
    "KINDS",
    "NORMALISATIONS",
    "PAPER_DATASET",
    "SPLITS",
    "Arm",
    "BayesarmError",
    "Block",
    "Calibration",
    "Comparison",
    "DataError",
    "Dataset",
    "Identifiability",
    "Layout",
    "LengthData",
    "LengthTerm",
    "Model",
    "ModelComparison",
    "NumericalError",
    "PointData",
    "PointTerm",
    "Posterior",
    "Prediction",
    "Prior",
    "SeatingLengthTerm",
    "SerialArm",
    "Term",
    "UrdfArm",
    "block_correlation",
    "calibrate",
    "calibrated_urdf",
    "compare",
    "compare_models",
    "fit_fsbm",
    "fit_laplace_map",
    "fit_mle",
    "fit_nuts",
    "fit_regression",
    "forward_kinematics",
    "free_set_advice",
    "fsbm_update",
    "gaussian_metrics",
    "identifiability",
    "k_for_level",
    "lambda_prior",
    "length_residuals",
    "link_transforms",
    "load_dataset",
    "load_draws",
    "make_prior",
    "mcmc_diagnostics",
    "model_for",
    "paper_dataset",
    "predict",
    "predicted_lengths",
    "predicted_points",
    "prior_for",
    "probe_positions",
    "psis_khat",
    "read_urdf_arm",
    "sample_nuts",
    "sensitivity",
    "to_inference_data",
]
