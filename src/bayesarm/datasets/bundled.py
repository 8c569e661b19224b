"""The bundled datasets, by name: folders in this package written in the dataset format."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["BUNDLED", "PAPER_DATASET"]


def _paper_path() -> Path:
    return Path(str(resources.files("bayesarm.datasets") / "paper"))


#: Folder of the bundled dataset of the paper (Table I, Table VII).
PAPER_DATASET = _paper_path()
#: The bundled datasets by name: the paper's, the simulated six-joint design of the validation
#: suite, the same arm measured by a (simulated) laser tracker, points only, and by both an
#: artifact and the tracker, a UR5e described by its URDF, measured by the tracker, and a PR2
#: measured by motion capture on three days with what a real robot has
#: (:mod:`bayesarm.datasets.recipes`).
BUNDLED = {
    "paper": PAPER_DATASET,
    "six-dof": PAPER_DATASET.parent / "six_dof",
    "six-dof-tracker": PAPER_DATASET.parent / "six_dof_tracker",
    "six-dof-mixed": PAPER_DATASET.parent / "six_dof_mixed",
    "ur5e-tracker": PAPER_DATASET.parent / "ur5e_tracker",
    "pr2-mocap": PAPER_DATASET.parent / "pr2_mocap",
}
