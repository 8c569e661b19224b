"""bayesarm: Bayesian kinematic calibration of serial robot arms and coordinate-measuring arms.

The pipeline, one module per step::

    kinematics (Arm, FK) -> data / datasets (lengths, split) -> likelihood (THE log-likelihood)
        -> regression, mle, fsbm, nuts (engines, each returns a Posterior) -> bounds (predict,
        coverage) -> diagnostics (ArviZ), comparison -> pipeline, sensitivity, report, cli

Importing bayesarm switches JAX to float64 (calibration lives at the micrometre level); every
entry point refuses to run if x64 is switched off afterwards.
"""

import jax

jax.config.update("jax_enable_x64", True)

from importlib.metadata import PackageNotFoundError, version  # noqa: E402

from bayesarm.bounds import LengthPrediction, k_for_level, predict  # noqa: E402
from bayesarm.data import SPLITS, Dataset, LengthData  # noqa: E402
from bayesarm.datasets import PAPER_DATASET, load_dataset, paper_dataset  # noqa: E402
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
from bayesarm.likelihood import (  # noqa: E402
    NORMALISATIONS,
    LengthModel,
    length_residuals,
    log_likelihood,
    predicted_lengths,
)
from bayesarm.mle import fit_mle  # noqa: E402
from bayesarm.pipeline import Calibration, Comparison, calibrate, compare, prior_for  # noqa: E402
from bayesarm.posterior import Posterior  # noqa: E402
from bayesarm.priors import Prior, block_correlation, lambda_prior, make_prior  # noqa: E402
from bayesarm.regression import fit_regression  # noqa: E402
from bayesarm.sensitivity import sensitivity  # noqa: E402

# NUTS and the ArviZ boundary import NumPyro/ArviZ (slow); they load on first use.
_LAZY = {
    "fit_nuts": "bayesarm.nuts",
    "sample_nuts": "bayesarm.nuts",
    "mcmc_diagnostics": "bayesarm.diagnostics",
    "to_inference_data": "bayesarm.diagnostics",
    "gaussian_metrics": "bayesarm.comparison",
    "psis_khat": "bayesarm.comparison",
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
    "NORMALISATIONS",
    "PAPER_DATASET",
    "SPLITS",
    "Arm",
    "BayesarmError",
    "Calibration",
    "Comparison",
    "DataError",
    "Dataset",
    "Identifiability",
    "LengthData",
    "LengthModel",
    "LengthPrediction",
    "NumericalError",
    "Posterior",
    "Prior",
    "block_correlation",
    "calibrate",
    "compare",
    "fit_fsbm",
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
    "log_likelihood",
    "make_prior",
    "mcmc_diagnostics",
    "paper_dataset",
    "predict",
    "predicted_lengths",
    "prior_for",
    "probe_positions",
    "psis_khat",
    "sample_nuts",
    "sensitivity",
    "to_inference_data",
]
