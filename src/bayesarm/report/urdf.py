"""A URDF arm's calibrated description: ``calibrated.urdf`` (the user's file with the FSBM
posterior mean folded into the movable joints' origins) and ``calibrated_urdf.json``, the
posterior of every deviation keyed by joint and parameter name."""

from __future__ import annotations

import numpy as np

from bayesarm.arms.urdf import FIELDS, TOOL
from bayesarm.report.render import version
from bayesarm.workflows.calibration import Calibration

__all__ = ["urdf_sidecar"]

#: File names in the ``--out`` folder.
URDF_FILE = "calibrated.urdf"
SIDECAR_FILE = "calibrated_urdf.json"


def urdf_sidecar(cal: Calibration) -> dict:
    """The recommended posterior of a URDF arm's deviations (FSBM's, or NUTS's where the check
    rejected FSBM: ``engine`` says which), JSON-ready.

    ``joints``: ``{joint: {field: {"mean", "sd", "unit"}}}`` for the free deviations (fields
    x, y, z, roll, pitch, yaw, offset; see :mod:`bayesarm.arms.urdf` for what each moves), ``tool``
    likewise; ``held_at_nominal``: the parameters not calibrated (``free``'s complement: not
    identifiable from these data, or left out); ``correlation``: names and matrix over the free
    deviations; ``calibrated_tool_m``: the probe centre in the tip link; ``folded_offsets``:
    the zero offsets that ``calibrated.urdf`` folds into its origins (rad or m).
    """
    arm, fsbm = cal.dataset.arm, cal.recommended
    block = fsbm.block("deviation")
    mean, sd = np.asarray(block.mean), np.asarray(block.sd)
    joints: dict = {j: {} for j in arm.joint_names}
    tool: dict = {}
    for name, m, s, unit in zip(arm.free, mean, sd, arm.units, strict=True):
        joint, _, field = name.rpartition(".")
        entry = {"mean": float(m), "sd": float(s), "unit": unit}
        (tool if joint == TOOL else joints[joint])[field] = entry
    corr = np.asarray(block.corr)
    calibrated = arm.calibrated(fsbm.deviation)
    return {
        "bayesarm": version(),
        "engine": fsbm.engine,
        "dataset": cal.dataset.name,
        "urdf": URDF_FILE,
        "source": arm.source,
        "base_link": arm.base_link,
        "tip_link": arm.tip_link,
        "fields": list(FIELDS),
        "joints": {j: v for j, v in joints.items() if v},
        "tool": tool,
        "held_at_nominal": [n for n in arm.parameter_names() if n not in arm.free],
        "correlation": {"names": list(arm.free), "matrix": corr.tolist()},
        "calibrated_tool_m": calibrated.tool.tolist(),
        "folded_offsets": dict(zip(arm.joint_names, calibrated.offset.tolist(), strict=True)),
    }
