"""Simulated campaigns written in the dataset format: artifact lengths and instrument points.

:func:`write_simulated_dataset` places a plate of holes in random reachable poses of an arm,
solves the inverse kinematics of the TRUE arm (nominal table plus given deviations) for every
hole, adds encoder noise and writes ``dataset.toml``, ``artifact.csv`` and ``readings.csv``: a
campaign as a user would record it, for tests and for validation designs.

:func:`write_simulated_points` does the same for an external instrument (laser tracker): probe
positions of the true arm at random readings, moved into the instrument's frame by a base
transform, plus instrument noise, written as ``[points]`` + ``points.csv`` (alone, or added to a
length campaign for a mixed dataset).

The bundled simulated datasets are written by these from the recipes in
:mod:`bayesarm.datasets.recipes`.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

from bayesarm.arms.dh import Arm
from bayesarm.arms.urdf import UrdfArm
from bayesarm.datasets.template import arm_to_toml
from bayesarm.model.compliance import GRAVITY

__all__ = ["simulate_points", "write_simulated_dataset", "write_simulated_points"]


def write_simulated_dataset(
    folder: Path,
    arm: Arm,
    true_deviation,
    *,
    num_configs: int = 25,
    num_holes: int = 5,
    reading_noise_rad: float = 2e-6,
    seating_sd_mm: float = 0.0,
    quantum_rad: float | None = None,
    seed: int = 0,
    prior_toml: str = "",
    name: str = "simulated",
    ranges=None,
    mis_seated=None,
    hole_errors_mm: float | None = None,
    depth_mm: float = 0.0,
    axial_sd_mm: float | None = None,
) -> Path:
    """Simulate an artifact campaign on ``arm`` with ``true_deviation`` and write it in the
    dataset format (readings in degrees, mm for prismatic joints; holes in mm): a plate of
    holes placed in random reachable poses (``ranges``: (num_joints, 2) readings to draw the
    first from, default +-pi), the readings that put the probe in each hole (inverse kinematics
    by least squares on the TRUE arm), plus encoder noise. ``seating_sd_mm``: each seating's
    probe centre off the hole by a 3-D normal error of that sd per coordinate (a ball seated in
    a cone); ``quantum_rad``: readings rounded to that encoder resolution (before the noise is
    written: quantised encoders, no per-length noise); ``mis_seated`` ``(fraction, sd_mm)``:
    each seating, with probability ``fraction``, off by a further 3-D normal error of ``sd_mm``
    per coordinate (a probe seated on a burr or a chip: heavy tails); ``hole_errors_mm``: the
    holes' true positions off the ones written (the certificate) by a normal error of that sd
    per coordinate, the same in every configuration (drawn from a stream of its own: the rest
    of the campaign is the one drawn without); ``depth_mm``: the holes spread over that
    height (uniform, from a stream of its own), a non-coplanar artifact; ``axial_sd_mm``: the
    seating error along the holes' axis (the plate's normal, written as ``[artifact]
    hole_axis``) has that sd, ``seating_sd_mm`` the one across it (the same normal draws, split
    by the two projections). Verification hole: the last one."""
    rng = np.random.default_rng(seed)
    true_deviation = np.asarray(true_deviation)
    holes = np.c_[rng.uniform(-0.12, 0.12, (num_holes, 2)), np.zeros(num_holes)]
    if depth_mm:
        heights = np.random.default_rng(seed + 15485863).uniform(-0.5, 0.5, num_holes)
        holes[:, 2] = depth_mm * 1e-3 * heights
    true_holes = holes
    if hole_errors_mm is not None:
        errors = np.random.default_rng(seed + 104729).standard_normal(holes.shape)
        true_holes = holes + hole_errors_mm * 1e-3 * errors

    def fk(q):
        return arm.positions(true_deviation, q)

    pos_fn, jac_fn = jax.jit(fk), jax.jit(jax.jacfwd(fk))
    rows, c = [], 0
    while c < num_configs:
        # A plate pose whose every hole the true arm reaches (else draw another pose).
        q0 = _draw_readings(rng, arm, ranges, ())
        centre = np.asarray(pos_fn(q0))
        rot = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        config = []
        normal = rot[:, 2]  # the holes' axis in the base frame
        along = np.outer(normal, normal)
        for h, hole in enumerate(true_holes):
            target = centre + rot @ hole
            if seating_sd_mm or axial_sd_mm:  # (drawn only then: the bundled campaigns' streams)
                z = rng.standard_normal(3)
                if axial_sd_mm is None:
                    target = target + seating_sd_mm * 1e-3 * z
                else:
                    shape = seating_sd_mm * (np.eye(3) - along) + axial_sd_mm * along
                    target = target + 1e-3 * shape @ z
            if mis_seated is not None and rng.random() < mis_seated[0]:
                target = target + mis_seated[1] * 1e-3 * rng.standard_normal(3)
            sol = scipy.optimize.least_squares(
                lambda q, t=target: np.asarray(pos_fn(q)) - t,
                q0,
                jac=lambda q, t=target: np.asarray(jac_fn(q)),
                xtol=1e-15,
                ftol=1e-15,
                gtol=1e-15,
            )
            if np.max(np.abs(sol.fun)) > 1e-10:
                break
            q = sol.x + reading_noise_rad * rng.standard_normal(arm.num_joints)
            if quantum_rad is not None:
                q = np.round(q / quantum_rad) * quantum_rad
            config.append((c + 1, h + 1, *_reading_cells(arm, q)))
        if len(config) == num_holes:
            rows.extend(config)
            c += 1
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    axis_line = "" if axial_sd_mm is None else "hole_axis = [0.0, 0.0, 1.0]\n"
    (folder / "dataset.toml").write_text(
        _arm_toml(arm, name, prior_toml, folder=folder)
        + f"""
[artifact]
file = "artifact.csv"
unit = "mm"
{axis_line}[readings]
file = "readings.csv"
unit = "deg"
{_prismatic_unit(arm)}[split]
verification_holes = [{num_holes}]
"""
    )
    (folder / "artifact.csv").write_text(
        "hole,x,y,z\n"
        + "".join(
            f"{h + 1},{float(x) * 1e3!r},{float(y) * 1e3!r},{float(z) * 1e3!r}\n"
            for h, (x, y, z) in enumerate(holes)
        )
    )
    qcols = ",".join(arm.joint_names)
    (folder / "readings.csv").write_text(
        f"configuration,hole,{qcols}\n"
        + "".join(
            ",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in r) + "\n"
            for r in rows
        )
    )
    return folder


def _draw_readings(rng, arm, ranges, shape) -> np.ndarray:
    if ranges is None:
        if "prismatic" in arm.joint_types:
            raise ValueError("give the readings' ranges for an arm with prismatic joints")
        return rng.uniform(-np.pi, np.pi, (*shape, arm.num_joints))
    lo, hi = np.asarray(ranges, dtype=np.float64).T
    return rng.uniform(lo, hi, (*shape, arm.num_joints))


def _reading_cells(arm, q) -> np.ndarray:
    """Readings as the files hold them: degrees, mm for prismatic joints."""
    return np.where(arm.prismatic, np.asarray(q) * 1e3, np.rad2deg(q))


def _prismatic_unit(arm) -> str:
    return 'prismatic_unit = "mm"\n' if "prismatic" in arm.joint_types else ""


def _arm_toml(
    arm, name: str, prior_toml: str, description: str = "", folder=None, auto_free=False
) -> str:
    desc = f'description = "{description}"\n' if description else ""
    if isinstance(arm, UrdfArm):  # the file travels with the dataset
        target = Path(folder) / Path(arm.source).name
        if not target.exists() or not target.samefile(arm.source):
            shutil.copyfile(arm.source, target)
    table = arm_to_toml(arm, free=not auto_free)
    return f'name = "{name}"\n{desc}{table}[prior]\n{prior_toml}'


def simulate_points(
    arm: Arm,
    true_deviation,
    base,
    num_points: int,
    noise_m: float,
    reading_noise_rad: float = 2e-6,
    seed: int = 0,
    ranges=None,
    *,
    offsets=None,
    base_motion=None,
    markers=None,
    compliance=None,
    backlash=None,
    outliers=None,
    encoder=None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(readings (n, joints) rad or m, xyz (n, 3) m)``: random readings (uniform in ``ranges``,
    (num_joints, 2), default +-pi), the TRUE
    arm's probe positions (4x4-transform FK) moved by ``base`` = (rotation vector, translation)
    into the instrument's frame plus ``noise_m`` per coordinate; the readings returned carry
    encoder noise. A session's effects (:mod:`bayesarm.model.sessions`): ``offsets`` (joints,)
    added to the true joint positions, not to the readings (a re-homed arm), ``base_motion``
    (rotation vector, translation) moving the base frame (applied before ``base``). With
    ``markers`` ((k, 3) m: points in the tip link added to the true tool point), xyz is (n, k, 3):
    every marker at every posture, each with its own noise. With ``compliance`` (``(c, payload
    kg)``, ``c`` (joints,) rad/(N m) or m/N), every joint stands past its position by ``c`` times
    its gravity load (the TRUE arm's, :meth:`~bayesarm.arms.urdf.UrdfArm.gravity_torques`).
    With ``backlash`` ((joints,) rad or m: each joint's play), every joint stands half its play
    to one side or the other of where it would, the side drawn per posture (the direction the
    joint last moved in, which the data do not record). With ``outliers`` ``(fraction, sd_m)``,
    each measured position, with probability ``fraction``, off by a further 3-D normal error of
    ``sd_m`` per coordinate (a beam that clipped an edge, a mis-seated probe: heavy tails). With
    ``encoder`` (``(harmonics, amplitudes)``, amplitudes (joints, len(harmonics), 2) rad: the
    sine and cosine terms of every joint's harmonics, :mod:`bayesarm.model.encoders`), every
    joint stands past its reading by ``sum_k s_k sin(k q) + c_k cos(k q)``."""
    rng = np.random.default_rng(seed)
    q = _draw_readings(rng, arm, ranges, (num_points,))
    shift = np.zeros(arm.num_joints) if offsets is None else np.asarray(offsets, float)
    dev = np.asarray(true_deviation)
    if encoder is not None:
        orders, amp = encoder
        angle = q[..., None] * np.asarray(orders, dtype=np.float64)  # (n, joints, harmonics)
        amp = np.asarray(amp, dtype=np.float64)
        error = np.sum(amp[..., 0] * np.sin(angle) + amp[..., 1] * np.cos(angle), axis=-1)
        shift = shift + np.where(arm.prismatic, 0.0, error)
    if compliance is not None:
        give, payload = compliance
        loads = arm.calibrated(dev).gravity_torques(q + shift, GRAVITY, payload)
        shift = shift + np.asarray(give, dtype=np.float64) * np.asarray(loads)
    if backlash is not None:
        side = rng.choice([-1.0, 1.0], size=q.shape)
        shift = shift + 0.5 * np.asarray(backlash, dtype=np.float64) * side
    if markers is None:
        p = np.asarray(arm.positions(dev, q + shift))
    else:
        marker = np.asarray(markers, dtype=np.float64)
        at = np.broadcast_to((q + shift)[:, None, :], (num_points, len(marker), arm.num_joints))
        p = np.asarray(arm.positions(dev, at, marker[None]))
    if base_motion is not None:
        motion = np.asarray(base_motion, dtype=np.float64)
        p = p @ Rotation.from_rotvec(motion[:3]).as_matrix().T + motion[3:]
    base = np.asarray(base, dtype=np.float64)
    rot = Rotation.from_rotvec(base[:3]).as_matrix()
    xyz = p @ rot.T + base[3:] + noise_m * rng.standard_normal(p.shape)
    noise = np.where(arm.prismatic, 0.0, reading_noise_rad)
    readings = q + noise * rng.standard_normal(q.shape)
    if outliers is not None:  # (drawn only then: other simulations' streams stay as they are)
        fraction, sd = outliers
        hit = rng.random(p.shape[:-1]) < fraction
        xyz = xyz + np.where(hit[..., None], sd * rng.standard_normal(p.shape), 0.0)
    return readings, xyz


def write_simulated_points(
    folder: Path,
    arm: Arm,
    true_deviation,
    base,
    *,
    num_points: int = 60,
    num_verification: int = 20,
    noise_m: float = 20e-6,
    reading_noise_rad: float = 2e-6,
    seed: int = 0,
    prior_toml: str = "",
    name: str = "simulated-points",
    description: str = "",
    add: bool = False,
    ranges=None,
    auto_free: bool = False,
    sessions=None,
    verification_sessions=(),
    markers=None,
    missing: float = 0.0,
    compliance=None,
    backlash=None,
    outliers=None,
    encoder=None,
) -> Path:
    """Simulate instrument measurements of the probe (:func:`simulate_points`) and write them in
    the dataset format (positions in mm, readings in degrees). The last ``num_verification``
    points are for verification.

    With ``add``, the points are added to the dataset :func:`write_simulated_dataset` wrote in
    ``folder`` (a mixed dataset); otherwise a points-only dataset is written.

    With ``sessions`` (a list of ``(name, num_points, joint offsets or None, base motion or
    None)``), each session's points in turn with its effects, a ``session`` column, and the
    points of ``verification_sessions`` held out (``num_points`` and ``num_verification`` then
    unused).

    With ``markers`` (a list of ``(name, (3,) point in the tip link from the true tool point,
    m)``), a row per marker per posture with a ``marker`` column; each marker but the first is
    left out of a posture with probability ``missing`` (occlusions). ``compliance``,
    ``backlash``, ``outliers`` and ``encoder`` as :func:`simulate_points`'s.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = None if markers is None else [name for name, _ in markers]
    points = None if markers is None else np.array([m for _, m in markers], dtype=np.float64)
    if sessions is None:
        sessions, held = [(None, num_points, None, None)], ()
        first = num_points - num_verification + 1
        ver = ", ".join(str(i) for i in range(first, num_points + 1))
    else:
        held, ver = tuple(verification_sessions), ""
    parts = [
        simulate_points(arm, true_deviation, base, n, noise_m, reading_noise_rad,
                        seed + k, ranges, offsets=e, base_motion=m, markers=points,
                        compliance=compliance, backlash=backlash, outliers=outliers,
                        encoder=encoder)
        for k, (_, n, e, m) in enumerate(sessions)
    ]  # fmt: skip
    readings = np.concatenate([r for r, _ in parts])
    xyz = np.concatenate([x for _, x in parts])
    labels = [name for name, n, _, _ in sessions for _ in range(n)]
    split = f"verification_points = [{ver}]\n"
    if held:
        split += f"verification_sessions = [{', '.join(f'{chr(34)}{h}{chr(34)}' for h in held)}]\n"
    points_toml = (
        f'[points]\nfile = "points.csv"\nunit = "mm"\nangle_unit = "deg"\n{_prismatic_unit(arm)}'
    )
    toml_path = folder / "dataset.toml"
    if add:
        text = toml_path.read_text()
        assert text.rstrip().splitlines()[-2] == "[split]", "expected [split] last"
        toml_path.write_text(f"{text}{split}{points_toml}")
    else:
        toml_path.write_text(
            _arm_toml(arm, name, prior_toml, description, folder, auto_free)
            + f"{points_toml}[split]\n{split}"
        )
    rng = np.random.default_rng(seed + 7919)
    rows = []
    for i, (x, r) in enumerate(zip(xyz, readings, strict=True)):
        cells = [repr(float(v)) for v in _reading_cells(arm, r)]
        extra = [] if sessions[0][0] is None else [labels[i]]
        for k, at in enumerate(x[None] if names is None else x):
            if names is not None and k > 0 and rng.random() < missing:
                continue  # occluded (the first marker is always seen)
            mark = [] if names is None else [names[k]]
            rows.append(",".join([str(i + 1), *(repr(float(v)) for v in at * 1e3), *cells,
                                  *extra, *mark]) + "\n")  # fmt: skip
    header = ["point", "x", "y", "z", *arm.joint_names]
    header += [] if sessions[0][0] is None else ["session"]
    header += [] if names is None else ["marker"]
    (folder / "points.csv").write_text(",".join(header) + "\n" + "".join(rows))
    return folder
