"""A validation problem: a model, a measurement design, held-out measurements and a prior, and
the simulation of data from them.

Every simulation ``i`` draws from ``fold_in(PRNGKey(seed), i)``: the parameters ``theta`` from
the prior, then the observed values of the design and of the held-out measurements from the
model at ``theta`` (the CORRECT, "gaussian" likelihood). Every engine sees the same data, and a
resumed run the same simulations.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.compilation import MANY, model_program
from bayesarm.errors import DataError, check_seed, require_x64
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.model import Model
from bayesarm.model.priors import Prior, prior_for
from bayesarm.model.registry import model_for

__all__ = [
    "PLACEMENT_SD",
    "Problem",
    "load_problem",
    "problem_from_dataset",
    "simulate",
]

#: Prior sds of a placement (rotation, rad; translation, m) in validation, about the design's own
#: placement, unless the dataset declares its own (see :func:`problem_from_dataset`).
PLACEMENT_SD = (0.05, 0.05)
#: Above this rotation sd (rad), prior draws of a rotation vector reach |omega| ~ pi, where the
#: posterior has several equivalent modes: SBC cannot be run.
_MAX_ROTATION_SD = 0.3


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """A measurement design to validate on; equal (and hashable) by its :attr:`fingerprint`.

    ``design`` and ``held_out`` are ``{kind: data}``; their observed values are ignored
    (simulations replace them). ``model`` is the simulating model (its normalisation the
    correct "gaussian").
    """

    name: str
    model: Model
    design: dict
    held_out: dict
    prior: Prior

    def __post_init__(self):
        object.__setattr__(self, "design", self.model.check_data(self.design, "design"))
        self.model.check_enough(self.design, "design")
        object.__setattr__(self, "held_out", self.model.check_data(self.held_out, "held-out"))
        if self.prior.names != self.model.names:
            raise DataError(f"the prior is over {self.prior.names}, the model's {self.model.names}")

    @functools.cached_property
    def fingerprint(self) -> str:
        """A digest of everything that defines the simulations (to refuse mixing runs)."""
        h = hashlib.sha256()
        arm = self.model.arm
        key = (arm.rolled()._key(), self.model.keys, self.prior.names, self.model.terms)
        h.update(repr(key).encode())
        for part in (self.prior.mean, self.prior.cov):
            h.update(np.ascontiguousarray(part, dtype=np.float64).tobytes())
        for data in (self.design, self.held_out):
            for key in sorted(data):
                for leaf in jax.tree_util.tree_leaves(data[key]):
                    h.update(np.ascontiguousarray(np.asarray(leaf), dtype=np.float64).tobytes())
        return h.hexdigest()[:16]

    def __eq__(self, other):
        return isinstance(other, Problem) and self.fingerprint == other.fingerprint

    def __hash__(self):
        return hash(self.fingerprint)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "fingerprint": self.fingerprint,
            "joints": self.model.arm.num_joints,
            "free": list(self.model.arm.free),
            "kinds": list(self.model.keys),
            "error_models": self.model.error_models,
            "num_design": self.model.num_values(self.design),
            "num_held_out": self.model.num_values(self.held_out),
            "prior": {
                "mean": dict(zip(self.prior.names, self.prior.mean.tolist(), strict=True)),
                "sd": dict(zip(self.prior.names, self.prior.sd.tolist(), strict=True)),
            },
        }


def _placement_settings(dataset: Dataset, model: Model) -> dict:
    """Prior settings that centre every placement at the design's own (the nominal arm placed on
    the calibration data) with the sds of :data:`PLACEMENT_SD` or the dataset's."""
    if not model.layout.of_kind("placement"):
        return {}
    declared = dataset.prior_settings
    rot = declared.get("base_rotation_sd_rad", PLACEMENT_SD[0])
    trans = declared.get("base_translation_sd_m", PLACEMENT_SD[1])
    if rot > _MAX_ROTATION_SD:
        raise DataError(
            f"{dataset.source}: [prior] base_rotation_sd_rad = {rot} is too wide to validate on: "
            f"prior draws of the rotation vector would reach |omega| ~ pi, where one rotation has "
            f"several parameter values (use <= {_MAX_ROTATION_SD}, or leave it out: validation "
            f"then uses {PLACEMENT_SD[0]} rad about the design's placement)"
        )
    x0 = model.initial_point(dataset.measurements("calibration"))
    base = x0[model.layout.slice("base")]
    return {"base_mean": base, "base_rotation_sd_rad": rot, "base_translation_sd_m": trans}


def problem_from_dataset(dataset: Dataset, name: str | None = None) -> Problem:
    """The design of a dataset: its calibration measurements, its verification ones held out,
    and the prior declared with it. A placement's prior (points: the base transform) is centred
    at the design's own placement, with sds :data:`PLACEMENT_SD` unless the dataset declares
    them: the calibration default (pi/2 rad, a wide zero-mean prior) would draw rotation vectors
    where one rotation has several parameter values, which SBC cannot rank."""
    model = model_for(dataset)
    settings = _placement_settings(dataset, model)
    return Problem(
        name=name or dataset.name,
        model=model,
        design=dataset.measurements("calibration"),
        held_out=dataset.measurements("verification"),
        prior=prior_for(dataset, model, **settings),
    )


def load_problem(spec: str, error_model: str | None = None) -> Problem:
    """A bundled dataset's name (``"paper"``, ``"six-dof"``, ``"six-dof-tracker"``) or the path
    of a dataset folder, under ``error_model`` (None: the dataset's)."""
    from bayesarm.datasets import BUNDLED, load_dataset

    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str):
        raise DataError(
            f"load_problem: expected {', '.join(BUNDLED)} or a dataset folder, got "
            f"{type(spec).__name__}"
        )
    if spec in BUNDLED and not Path(spec).exists():
        dataset, name = load_dataset(BUNDLED[spec]), spec
    elif not Path(spec).exists():
        raise DataError(
            f"--arm {spec!r}: expected {', '.join(BUNDLED)} or the path of a dataset folder"
        )
    else:
        dataset, name = load_dataset(spec), None
    dataset = dataset.with_error_model(error_model)
    model = model_for(dataset)
    if name is not None and model.error_models != {k: "iid" for k in model.keys}:
        name = f"{name}-{'-'.join(sorted(set(model.error_models.values()) - {'iid'}))}"
    return problem_from_dataset(dataset, name)


def _batched_simulation(model: Model):
    def one(design, held_out, mean, chol, key):
        k_theta, k_design, k_held = jax.random.split(key, 3)
        theta = mean + chol @ jax.random.normal(k_theta, mean.shape)
        observed = model.simulate(k_design, theta, design)
        held = model.simulate(k_held, theta, held_out)
        return theta, model.observed(observed), model.observed(held)

    return jax.vmap(one, in_axes=(None, None, None, None, 0))


def _simulate_fn(model: Model):
    """``(design, held_out, prior mean, prior chol, keys) -> (theta, observed, held)``,
    compiled: the design and the prior are arguments, so one program serves every problem of
    a shape."""
    return model_program(_batched_simulation, model, calls=MANY)


def simulate(problem: Problem, seed: int, indices) -> tuple:
    """``(theta (N, p), design {kind: values}, held_out {kind: values})`` of simulations
    ``indices``, each kind's values a tuple of (N, n) arrays per component: ``theta`` from the
    prior, observed values from the model's Gaussian noise."""
    require_x64()
    base = jax.random.PRNGKey(check_seed(seed))
    keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(indices, dtype=jnp.uint32))
    mean = jnp.asarray(problem.prior.mean)
    chol = jnp.asarray(np.linalg.cholesky(problem.prior.cov))
    theta, design, held = _simulate_fn(problem.model)(
        problem.design, problem.held_out, mean, chol, keys
    )
    as_numpy = functools.partial(jax.tree_util.tree_map, np.asarray)
    return np.asarray(theta), as_numpy(design), as_numpy(held)
