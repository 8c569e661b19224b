"""Simulated artifact campaigns written in the dataset format, and the bundled six-joint design.

:func:`write_simulated_dataset` places a plate of holes in random reachable poses of an arm,
solves the inverse kinematics of the TRUE arm (nominal table plus given deviations) for every
hole, adds encoder noise and writes ``dataset.toml``, ``artifact.csv`` and ``readings.csv``: a
campaign as a user would record it, for tests and for validation designs.

``python -m bayesarm.datasets.simulate`` regenerates the bundled ``six_dof`` design (a UR5-like
arm in generalized DH with a 50 mm probe, 30 plate poses x 5 holes); the tests check that it
reproduces the shipped files.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

from bayesarm.kinematics import Arm, probe_positions

__all__ = ["SIX_DOF_FREE", "six_dof_arm", "write_simulated_dataset"]

#: UR5-like nominal table (alpha, a, d, gamma, beta; rad, m).
SIX_DOF_NOMINAL = np.array(
    [
        [np.pi / 2, 0.0, 0.089, 0.0, 0.0],
        [0.0, -0.425, 0.0, 0.0, 0.0],
        [0.0, -0.392, 0.0, 0.0, 0.0],
        [np.pi / 2, 0.0, 0.109, 0.0, 0.0],
        [-np.pi / 2, 0.0, 0.095, 0.0, 0.0],
        [0.0, 0.0, 0.082, 0.0, 0.0],
    ]
)
SIX_DOF_FREE = ("a2", "a3", "d4", "d5", "alpha2", "alpha3", "gamma2", "gamma3", "gamma4")
SIX_DOF_PRIOR = "sigma_mm = 0.5\nsigma_halfrange_mm = 0.2\n"


def six_dof_arm(free=None, convention: str = "generalized-dh") -> Arm:
    """The UR5-like arm with a probe 50 mm along the last z axis, nine deviations free."""
    nominal = SIX_DOF_NOMINAL
    if convention == "modified-dh":
        # The same kind of arm in Craig's form: row i holds alpha_{i-1}, a_{i-1}.
        nominal = np.c_[np.r_[0.0, nominal[:-1, 0]], np.r_[0.0, nominal[:-1, 1]], nominal[:, 2:]]
    return Arm(
        nominal=nominal,
        free=tuple(free or SIX_DOF_FREE),
        tool=np.array([0.0, 0.0, 0.05]),
        name="six-dof",
        convention=convention,
    )


def write_simulated_dataset(
    folder: Path,
    arm: Arm,
    true_deviation,
    *,
    num_configs: int = 25,
    num_holes: int = 5,
    reading_noise_rad: float = 2e-6,
    seed: int = 0,
    prior_toml: str = "",
    name: str = "simulated",
) -> Path:
    """Simulate an artifact campaign on ``arm`` with ``true_deviation`` and write it in the
    dataset format (readings in degrees, holes in mm): a plate of holes placed in random
    reachable poses, the readings that put the probe in each hole (inverse kinematics by least
    squares on the TRUE arm), plus encoder noise. Verification hole: the last one."""
    rng = np.random.default_rng(seed)
    true_table = np.asarray(arm.table(np.asarray(true_deviation)))
    holes = np.c_[rng.uniform(-0.12, 0.12, (num_holes, 2)), np.zeros(num_holes)]

    def fk(q):
        return probe_positions(true_table, q, arm.tool, arm.convention)

    pos_fn, jac_fn = jax.jit(fk), jax.jit(jax.jacfwd(fk))
    rows, c = [], 0
    while c < num_configs:
        # A plate pose whose every hole the true arm reaches (else draw another pose).
        q0 = rng.uniform(-np.pi, np.pi, arm.num_joints)
        centre = np.asarray(pos_fn(q0))
        rot = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        config = []
        for h, hole in enumerate(holes):
            target = centre + rot @ hole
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
            config.append((c + 1, h + 1, *np.rad2deg(q)))
        if len(config) == num_holes:
            rows.extend(config)
            c += 1
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    joints = ",\n".join(
        "  { "
        + ", ".join(
            f"{f} = {float(v)!r}"
            for f, v in zip(("alpha", "a", "d", "gamma", "beta"), row, strict=True)
        )
        + " }"
        for row in arm.nominal
    )
    free = ", ".join(f'"{n}"' for n in arm.free)
    (folder / "dataset.toml").write_text(f"""name = "{name}"
[arm]
convention = "{arm.convention}"
free = [{free}]
tool = [{", ".join(repr(float(v)) for v in arm.tool)}]
joints = [
{joints}
]
[prior]
{prior_toml}
[artifact]
file = "artifact.csv"
unit = "mm"
[readings]
file = "readings.csv"
unit = "deg"
[split]
verification_holes = [{num_holes}]
""")
    (folder / "artifact.csv").write_text(
        "hole,x,y,z\n"
        + "".join(
            f"{h + 1},{float(x) * 1e3!r},{float(y) * 1e3!r},{float(z) * 1e3!r}\n"
            for h, (x, y, z) in enumerate(holes)
        )
    )
    qcols = ",".join(f"q{i + 1}" for i in range(arm.num_joints))
    (folder / "readings.csv").write_text(
        f"configuration,hole,{qcols}\n"
        + "".join(
            ",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in r) + "\n"
            for r in rows
        )
    )
    return folder


def write_six_dof_design(folder: Path) -> Path:
    """The bundled six-joint validation design (nominal arm, seed 0)."""
    arm = six_dof_arm()
    return write_simulated_dataset(
        folder,
        arm,
        np.zeros(arm.num_free),
        num_configs=30,
        num_holes=5,
        seed=0,
        prior_toml=SIX_DOF_PRIOR,
        name="six-dof",
    )


if __name__ == "__main__":
    out = write_six_dof_design(Path(__file__).parent / "six_dof")
    print(f"wrote {out}")
