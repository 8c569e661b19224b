"""Datasets on disk: a folder with ``dataset.toml`` (arm, prior, units, split) and CSV files
(:mod:`~bayesarm.datasets.load`), the bundled ones (:mod:`~bayesarm.datasets.bundled`), templates
to edit (:mod:`~bayesarm.datasets.template`) and simulated campaigns
(:mod:`~bayesarm.datasets.simulate`; the bundled ones' recipes in
:mod:`~bayesarm.datasets.recipes`)."""

from bayesarm.datasets.bundled import BUNDLED, PAPER_DATASET
from bayesarm.datasets.load import load_dataset, paper_dataset
from bayesarm.datasets.template import arm_to_toml, write_template

__all__ = [
    "BUNDLED",
    "PAPER_DATASET",
    "arm_to_toml",
    "load_dataset",
    "paper_dataset",
    "write_template",
]
