"""bayesarm: Bayesian kinematic calibration of serial robot arms and coordinate-measuring arms.

The layers, first to last; a module imports only from its own layer and the ones before it
(tests/test_layers.py checks)::

    errors, files, compilation, _arviz   error types and argument checks, atomic results, what is
                                         compiled and cached, the one module that knows ArviZ
    arms/          what an engine asks of an arm; DH tables, URDF chains
    measurements/  data types, a dataset and its split, plausibility checks
    model/         parameter layout, the log-likelihood, kinds of measurement composed with
                   noise models, the Model every engine takes, the registries, priors, Posterior
    inference/     engines (regression, MLE, FSBM, Laplace, NUTS), draws, MCMC diagnostics
    analysis/      predictions and bounds, agreement with the exact posterior,
                   identifiability, Bayesian design
    datasets/      the dataset format, the bundled datasets, templates, simulation
    workflows/     calibrate, compare, model selection, sensitivity, the next experiment,
                   leave-one-session-out
    validation/    simulation-based calibration, NUTS simulations on Dask
    plots/, report/, cli/   figures, reports, the command line

Everything public is re-exported here.

Importing bayesarm switches JAX to float64 (calibration lives at the micrometre level); every
entry point refuses to run if x64 is switched off afterwards.
"""

import jax

jax.config.update("jax_enable_x64", True)

from importlib.metadata import PackageNotFoundError, version  # noqa: E402

from bayesarm.analysis.conformity import Limit, Specification  # noqa: E402
from bayesarm.analysis.identifiability import (  # noqa: E402
    Identifiability,
    free_set_advice,
    identifiability,
)
from bayesarm.analysis.prediction import Prediction, k_for_level, predict  # noqa: E402
from bayesarm.arms.dh import (  # noqa: E402
    Arm,
    forward_kinematics,
    link_transforms,
    probe_positions,
)
from bayesarm.arms.serial import SerialArm  # noqa: E402
from bayesarm.arms.urdf import UrdfArm  # noqa: E402
from bayesarm.datasets import PAPER_DATASET, load_dataset, paper_dataset  # noqa: E402
from bayesarm.datasets.specification import load_specification  # noqa: E402
from bayesarm.datasets.urdf import calibrated_urdf, read_urdf_arm  # noqa: E402
from bayesarm.errors import BayesarmError, DataError, NumericalError  # noqa: E402
from bayesarm.inference.fsbm import fit_fsbm, fsbm_update  # noqa: E402
from bayesarm.inference.laplace import fit_laplace_map  # noqa: E402
from bayesarm.inference.mle import fit_mle  # noqa: E402
from bayesarm.inference.regression import fit_regression  # noqa: E402
from bayesarm.measurements.data import LengthData, PointData  # noqa: E402
from bayesarm.measurements.dataset import SPLITS, Dataset  # noqa: E402
from bayesarm.model.kind import Kind  # noqa: E402
from bayesarm.model.layout import Block, Layout  # noqa: E402
from bayesarm.model.lengths import Lengths, length_residuals, predicted_lengths  # noqa: E402
from bayesarm.model.likelihood import NORMALISATIONS  # noqa: E402
from bayesarm.model.model import Model  # noqa: E402
from bayesarm.model.noise import Iid, NoiseModel  # noqa: E402
from bayesarm.model.points import Points, predicted_points  # noqa: E402
from bayesarm.model.posterior import Posterior  # noqa: E402
from bayesarm.model.priors import Prior, block_correlation, lambda_prior, make_prior, prior_for  # noqa: E402
from bayesarm.model.registry import KINDS, NOISE_MODELS, model_for  # noqa: E402
from bayesarm.model.seating import AnisotropicSeating, Seating, SeatingScale  # noqa: E402
from bayesarm.model.sessions import Sessions  # noqa: E402
from bayesarm.model.student import StudentT  # noqa: E402
from bayesarm.model.term import Term  # noqa: E402
from bayesarm.workflows.calibration import Calibration, calibrate  # noqa: E402
from bayesarm.workflows.comparison import Comparison, compare  # noqa: E402
from bayesarm.workflows.sensitivity import sensitivity  # noqa: E402
from bayesarm.workflows.sessions import leave_one_session_out  # noqa: E402
from bayesarm.workflows.verification import Verification, verify  # noqa: E402

# NUTS, SVI, Pathfinder and the ArviZ boundary import NumPyro/ArviZ (slow); they load on first use.
_LAZY = {
    "fit_nuts": "bayesarm.inference.nuts",
    "sample_nuts": "bayesarm.inference.nuts",
    "fit_svi": "bayesarm.inference.svi",
    "fit_pathfinder": "bayesarm.inference.pathfinder",
    "fit_flow": "bayesarm.inference.flow",
    "mcmc_diagnostics": "bayesarm.inference.diagnostics",
    "to_inference_data": "bayesarm.inference.draws",
    "load_draws": "bayesarm.inference.draws",
    "gaussian_metrics": "bayesarm.analysis.agreement",
    "psis_khat": "bayesarm.analysis.agreement",
    "compare_models": "bayesarm.workflows.model_selection",
    "ModelComparison": "bayesarm.workflows.model_selection",
    "recommend": "bayesarm.workflows.recommendation",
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
    "KINDS",
    "NOISE_MODELS",
    "NORMALISATIONS",
    "PAPER_DATASET",
    "SPLITS",
    "AnisotropicSeating",
    "Arm",
    "BayesarmError",
    "Block",
    "Calibration",
    "Comparison",
    "DataError",
    "Dataset",
    "Identifiability",
    "Iid",
    "Kind",
    "Layout",
    "LengthData",
    "Lengths",
    "Limit",
    "Model",
    "ModelComparison",
    "NoiseModel",
    "NumericalError",
    "PointData",
    "Points",
    "Posterior",
    "Prediction",
    "Prior",
    "Seating",
    "SeatingScale",
    "SerialArm",
    "Sessions",
    "Specification",
    "StudentT",
    "Term",
    "UrdfArm",
    "Verification",
    "block_correlation",
    "calibrate",
    "calibrated_urdf",
    "compare",
    "compare_models",
    "fit_flow",
    "fit_fsbm",
    "fit_laplace_map",
    "fit_mle",
    "fit_nuts",
    "fit_pathfinder",
    "fit_regression",
    "fit_svi",
    "forward_kinematics",
    "free_set_advice",
    "fsbm_update",
    "gaussian_metrics",
    "identifiability",
    "k_for_level",
    "lambda_prior",
    "leave_one_session_out",
    "length_residuals",
    "link_transforms",
    "load_dataset",
    "load_draws",
    "load_specification",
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
    "recommend",
    "sample_nuts",
    "sensitivity",
    "to_inference_data",
    "verify",
]
