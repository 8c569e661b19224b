"""THE log-likelihood core, written once, and the measurement kind (:class:`Term`) built on it.

A measurement kind predicts values from the parameters (lengths, point coordinates, ...) and
observes them with independent normal errors of sd ``exp(lambda)``, its own noise level. With
residuals ``Y = observed - predicted`` (eq. (6)) and ``m`` of them:

- ``"gaussian"`` (default, correct; eq. (B1) with its sign typo fixed)::

      l = -1/2 exp(-2 lambda) sum Y^2 - m lambda - m/2 ln(2 pi)

- ``"paper"``: the normalisation behind the paper's published posterior (eq. (34), Tables V-VI),
  which halves the information about every parameter (see shared/REPRODUCTION.md)::

      l = -1/2 exp(-2 lambda) sum Y^2 - m/2 lambda - m/2 ln(2 pi)

A :class:`~bayesarm.model.model.Model` sums the terms of its kinds. Everything about the noise (this
log-likelihood, the profile noise level, simulation, the noise sd of a prediction) is here;
a kind only says what it predicts (:meth:`Term.predict_values`). Regression, MLE, FSBM, Laplace,
NUTS, bounds and validation all derive from these functions.

Predictions are differentiated by their forward-mode Jacobian (:func:`_predicted`, one pass with
as many tangents as parameters): reverse mode then only transposes it instead of running
backwards through the kinematics, and second derivatives (the FSBM Hessian) differentiate through
the Jacobian exactly. Values are tuples of arrays, one per component (a length; x, y, z of a
point).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from bayesarm.arms.serial import SerialArm
from bayesarm.errors import DataError
from bayesarm.model.layout import Block

__all__ = [
    "NORMALISATIONS",
    "Term",
    "gaussian_log_likelihood",
    "gaussian_pointwise_log_likelihood",
    "lambda_prior",
    "profile_lambda",
    "split_key",
]

NORMALISATIONS = ("gaussian", "paper")
#: Weight of the ``lambda`` term per residual, and the profile's ``exp(2 lambda) = S / (c m)``.
_WEIGHT = {"gaussian": 1.0, "paper": 0.5}


def _sum_squares(residuals):
    return sum(jnp.sum(r * r) for r in jax.tree_util.tree_leaves(residuals))


def _size(residuals) -> int:
    return sum(int(np.prod(r.shape)) for r in jax.tree_util.tree_leaves(residuals))


def gaussian_pointwise_log_likelihood(residuals, lam, normalisation: str = "gaussian"):
    """``log N(r_i; 0, exp(2 lam))`` of every entry of ``residuals`` (a pytree of arrays, the
    same structure returned); with the "paper" normalisation the ``lam`` term weighs half. Its
    sum is :func:`gaussian_log_likelihood`."""
    weight = _WEIGHT[normalisation]

    def each(r):
        return -0.5 * jnp.exp(-2.0 * lam) * r * r - weight * lam - 0.5 * jnp.log(2 * jnp.pi)

    return jax.tree_util.tree_map(each, residuals)


def gaussian_log_likelihood(residuals, lam, normalisation: str = "gaussian"):
    """``sum log N(r_i; 0, exp(2 lam))`` over every entry of ``residuals`` (any pytree of
    arrays): the sum of :func:`gaussian_pointwise_log_likelihood` (tests check it), in closed
    form, which differentiates 3x faster (one sum of squares instead of m exponentials)."""
    m = _size(residuals)
    return (
        -0.5 * jnp.exp(-2.0 * lam) * _sum_squares(residuals)
        - _WEIGHT[normalisation] * m * lam
        - 0.5 * m * jnp.log(2 * jnp.pi)
    )


def profile_lambda(residuals, normalisation: str = "gaussian"):
    """The lambda that maximises the likelihood for fixed residuals: ``d l / d lambda =
    exp(-2 lambda) S - c m = 0``, so ``exp(lambda) = RMS`` ("gaussian") or ``sqrt(2) RMS``
    ("paper"). JAX-traceable."""
    m = _size(residuals)
    return 0.5 * jnp.log(_sum_squares(residuals) / (_WEIGHT[normalisation] * m))


def lambda_prior(
    sigma_mm: float,
    halfrange_mm: float,
    what: str = "a length",
    keys: tuple[str, str] = ("sigma_mm", "halfrange_mm"),
) -> tuple:
    """Mean and sd of a noise level's lambda from a central sd and a +-2 sd range (sec. 6.2.1).

    ``exp(lambda)`` is believed to lie in ``sigma +- halfrange`` with 95 % probability, read as
    +- 2 sd of lambda: ``sd = (ln(sigma + h) - ln(sigma - h)) / 4``; ``mean = ln(sigma)``.
    The paper's 4 +- 1.5 mm gives mean ln 0.004 = -5.521 and sd 0.19711. ``keys``: the two
    settings' names, for the message.
    """
    values = (sigma_mm, halfrange_mm)
    ok = all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values
    )
    if not (ok and sigma_mm > 0 and 0 < halfrange_mm < sigma_mm):
        k1, k2 = keys
        raise DataError(
            f"prior on the sd of {what}: need {k1} > {k2} > 0, got {k1}={sigma_mm!r}, "
            f"{k2}={halfrange_mm!r}"
        )
    s, h = sigma_mm * 1e-3, halfrange_mm * 1e-3
    return math.log(s), (math.log(s + h) - math.log(s - h)) / 4.0


def split_key(rng_key, num: int):
    """``num`` keys from one: the key itself when one is needed (so that a one-kind, one-component
    model draws what it drew before kinds had components), else ``jax.random.split``."""
    return [rng_key] if num == 1 else list(jax.random.split(rng_key, num))


def _split_theta(static, theta) -> dict:
    term, arm = static
    out, start = {}, 0
    for name, size in term.read_sizes(arm):
        out[name] = theta[start : start + size]
        start += size
    return out


def _predicted_values(static, theta, data):
    term, arm = static
    return tuple(term.predict_values(arm, _split_theta(static, theta), data))


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _predicted(static, theta, data):
    """A term's predicted values, differentiable in ``theta`` (the blocks it reads, ravelled)
    through their forward-mode Jacobian; not differentiable in ``data``."""
    return _predicted_values(static, theta, data)


def _predicted_jvp(static, primals, tangents):
    theta, data = primals
    t_theta, t_data = tangents
    if any(not isinstance(t, SymbolicZero) for t in jax.tree_util.tree_leaves(t_data)):
        raise NotImplementedError("predictions are differentiable in the parameters only")
    values = _predicted_values(static, theta, data)
    if isinstance(t_theta, SymbolicZero):
        return values, tuple(jnp.zeros_like(v) for v in values)
    jac = jax.jacfwd(_predicted_values, argnums=1)(static, theta, data)
    return values, tuple(j @ t_theta for j in jac)


_predicted.defjvp(_predicted_jvp, symbolic_zeros=True)


@dataclasses.dataclass(frozen=True)
class Term:
    """One kind of measurement and its error model: a summand of a model's log-likelihood. This
    class defines independent Gaussian errors of one noise level ("iid"); an error model of
    other errors (shared, correlated: :class:`bayesarm.model.seating.SeatingLengthTerm`) overrides
    the
    noise methods. Equal (and hashable) by value: compiled functions are cached by it.

    A subclass sets the class attributes and defines :meth:`predict_values`,
    :meth:`observed`, :meth:`with_observed`, :meth:`num_measurements` and :meth:`check`;
    placements (:meth:`placement_blocks`, :meth:`place`) where its instrument has a frame of
    its own. Parameters are passed as ``{block name: array}``.
    """

    #: Key of the kind in a model's data and in reports ("lengths", "points").
    key: ClassVar[str]
    #: Name of its noise parameter (the log sd of one value, log m).
    noise: ClassVar[str]
    #: What one value is, for labels ("length", "coordinate").
    quantity: ClassVar[str]
    #: Components of one measurement: ("",) for a scalar, ("x", "y", "z") for a point.
    components: ClassVar[tuple[str, ...]] = ("",)
    #: Name of the measurements' dimension in InferenceData files ("length", "point").
    dim: ClassVar[str]
    #: The data type (a pytree of arrays).
    data_type: ClassVar[type]
    #: Prior settings of this kind and their defaults: the noise level's central sd and
    #: half-range (mm, the first two), then those of its placement blocks.
    prior_defaults: ClassVar[Mapping[str, float]]
    #: The error model's name (:data:`bayesarm.model.model.ERROR_MODELS`): "iid", independent normal
    #: errors of one sd per value, is what this class defines; a subclass may define another.
    error_model: ClassVar[str] = "iid"
    #: Likelihood normalisations the error model has.
    normalisations: ClassVar[tuple[str, ...]] = NORMALISATIONS
    #: Whether :meth:`profile_noise` is in closed form with one noise level: the residuals then
    #: form one least-squares problem whose solution is the MLE of everything else (eq. (B2)).
    closed_form_profile: ClassVar[bool] = True
    #: Dimension of :meth:`pointwise_log_likelihood`'s independent units in InferenceData files
    #: (None: the measurements', :attr:`dim`).
    pointwise_dim: ClassVar[str | None] = None

    # --- what a kind defines -----------------------------------------------------------------

    def placement_blocks(self, arm: SerialArm) -> tuple[Block, ...]:
        """Blocks besides the deviations that its predictions read (e.g. a base transform)."""
        return ()

    def predict_values(self, arm: SerialArm, params: dict, data) -> tuple:
        """Predicted values, one array (num_measurements,) per component (JAX)."""
        raise NotImplementedError

    def observed(self, data) -> tuple:
        """Observed values, as :meth:`predict_values` (arrays per component)."""
        raise NotImplementedError

    def with_observed(self, data, values: tuple):
        """The same design with other observed values (simulation)."""
        raise NotImplementedError

    def num_measurements(self, data) -> int:
        raise NotImplementedError

    def check(self, arm: SerialArm, data) -> None:
        """Raise DataError if ``data`` cannot be this kind's data for ``arm``."""
        raise NotImplementedError

    def place(self, arm: SerialArm, data, deviation, near: dict) -> dict:
        """Initial values of the placement blocks for the arm with ``deviation`` (NumPy), the
        representation nearest ``near`` (prior means) where there are several."""
        return {}

    def placement_prior(self, arm: SerialArm, settings: dict) -> dict:
        """``{block: (mean, sd)}`` of the placement blocks from the prior settings."""
        return {}

    def sort_key(self, data) -> np.ndarray | None:
        """A value to order measurements by in figures (e.g. the artifact length), or None."""
        return None

    def labels(self, data) -> dict:
        """Identifying labels of each measurement, for reports."""
        return {}

    def label(self, labels: dict) -> str:
        """One measurement's name from its :meth:`labels` (a row of them)."""
        return ",".join(f"{k}={v}" for k, v in labels.items())

    def ids(self, data) -> list[str]:
        """A unique name of every measurement (repeats numbered ``#2``, ``#3``, ...), for the
        coordinates of InferenceData files."""
        labels = {k: np.asarray(v).tolist() for k, v in self.labels(data).items()}
        n = self.num_measurements(data)
        names = [self.label({k: v[i] for k, v in labels.items()}) or str(i) for i in range(n)]
        seen: dict[str, int] = {}
        out = []
        for name in names:
            seen[name] = seen.get(name, 0) + 1
            out.append(name if seen[name] == 1 else f"{name}#{seen[name]}")
        return out

    # --- everything else, written once -------------------------------------------------------

    def noise_block(self) -> Block:
        """The noise parameters (log sds, log m), in a block named :attr:`noise`, whose first
        parameter is also named :attr:`noise`."""
        return Block(self.noise, (self.noise,), "noise", ("log m",))

    def prepare(self, data):
        """``data`` with what the error model precomputes from the design attached (NumPy)."""
        return data

    def read_sizes(self, arm: SerialArm) -> tuple[tuple[str, int], ...]:
        """(block name, size) of every block the predictions read, in order."""
        blocks = self.placement_blocks(arm)
        return (("deviation", arm.num_free), *((b.name, len(b.names)) for b in blocks))

    def num_values(self, data) -> int:
        return self.num_measurements(data) * len(self.components)

    def noise_prior(self, settings: dict) -> tuple[np.ndarray, np.ndarray]:
        """Means and sds of the noise block's parameters from the prior settings."""
        sigma, half = list(self.prior_defaults)[:2]
        mean, sd = lambda_prior(
            settings[sigma], settings[half], f"a {self.quantity}", (sigma, half)
        )
        return np.array([mean]), np.array([sd])

    def predict(self, arm: SerialArm, params: dict, data) -> tuple:
        """Predicted values (differentiable in ``params``, by the forward-mode Jacobian)."""
        theta = jnp.concatenate([jnp.atleast_1d(params[name]) for name, _ in self.read_sizes(arm)])
        return _predicted((self, arm), theta, data)

    def residuals(self, arm: SerialArm, params: dict, data) -> tuple:
        """Observed minus predicted values, per component."""
        pred = self.predict(arm, params, data)
        return tuple(o - p for o, p in zip(self.observed(data), pred, strict=True))

    def whiten(self, residuals: tuple, params: dict, data) -> tuple:
        """The residuals (or any vector of their shape) mapped linearly so that, at the noise
        levels of ``params``, they are independent standard normal: here divided by their sd."""
        scale = jnp.exp(-params[self.noise][0])
        return tuple(r * scale for r in residuals)

    def whitened_residuals(self, arm: SerialArm, params: dict, data) -> tuple:
        """Residuals whose sum of squares is ``-2 x`` the log-likelihood's data part with the
        noise levels held: least squares on them is the MLE given the noise."""
        return self.whiten(self.residuals(arm, params, data), params, data)

    def pointwise_log_likelihood(self, arm: SerialArm, params: dict, data, normalisation: str):
        """The log-likelihood of every independent unit: here every value, per component; what
        sums to :meth:`log_likelihood`, and what PSIS-LOO needs per observation."""
        return gaussian_pointwise_log_likelihood(
            self.residuals(arm, params, data), params[self.noise][0], normalisation
        )

    def log_likelihood(self, arm: SerialArm, params: dict, data, normalisation: str):
        return gaussian_log_likelihood(
            self.residuals(arm, params, data), params[self.noise][0], normalisation
        )

    def profile_noise(self, arm: SerialArm, params: dict, data, normalisation: str):
        """The noise block maximising the likelihood given the other parameters, (k,)."""
        return jnp.reshape(profile_lambda(self.residuals(arm, params, data), normalisation), (1,))

    def noise_sd(self, params: dict, data) -> tuple:
        """The sd of every value's noise, per component (m)."""
        n = self.num_measurements(data)
        sd = jnp.exp(params[self.noise][0])
        return tuple(jnp.full((n,), sd) for _ in self.components)

    def describe_noise(self, values) -> dict[str, float]:
        """The noise levels at ``values`` (the noise block's, log m) in mm, for reports:
        ``sigma_mm``, the sd of one value, then the error model's own levels."""
        return {"sigma_mm": math.exp(float(values[0])) * 1e3}

    def noise_covariance(self, params: dict, data):
        """Covariance of the noise of the values (m^2), components stacked (every x, then y,
        ...): what :func:`bayesarm.analysis.prediction.predictive_covariance` adds to the arm's
        part."""
        return jnp.diag(jnp.concatenate(self.noise_sd(params, data)) ** 2)

    def pointwise_ids(self, data) -> list[str]:
        """Names of the units of :meth:`pointwise_log_likelihood`."""
        return self.ids(data)

    def take(self, data, index):
        """The measurements at ``index`` (integers) as data of this kind: every per-measurement
        array indexed, what an error model attached reset (:meth:`prepare` makes it again)."""
        n = self.num_measurements(data)
        index = np.asarray(index, dtype=int)
        fields = {}
        for name, value in data._asdict().items():
            if hasattr(value, "shape") and value.shape[:1] == (n,):
                fields[name] = value[index]
            elif hasattr(value, "shape"):
                fields[name] = value
            else:
                fields[name] = data._field_defaults.get(name, value)
        return type(data)(**fields)

    def design_groups(self, data) -> list[str]:
        """The candidate every measurement belongs to in a design (:mod:`bayesarm.analysis.design`):
        what is measured together; here each measurement alone."""
        return self.ids(data)

    def loo_groups(self, data) -> list[str]:
        """The group of every unit of :meth:`pointwise_log_likelihood`, left out together in
        PSIS-LOO (:mod:`bayesarm.workflows.model_selection`): here each measurement alone."""
        return self.ids(data)

    def simulate(self, rng_key, arm: SerialArm, params: dict, data):
        """``data`` with observed values drawn from this kind's model at ``params``."""
        pred = self.predict(arm, params, data)
        keys = split_key(rng_key, len(pred))
        sd = jnp.exp(params[self.noise][0])
        noisy = tuple(
            p + sd * jax.random.normal(k, p.shape) for p, k in zip(pred, keys, strict=True)
        )
        return self.with_observed(data, noisy)

    def flat(self, values: tuple) -> np.ndarray:
        """Per-component arrays as one NumPy array: (n,) for a scalar kind, (n, c) otherwise."""
        arrays = [np.asarray(v) for v in values]
        return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)

    def describe(self) -> dict[str, Any]:
        return {
            "noise": self.noise,
            "quantity": self.quantity,
            "components": self.components,
            "error_model": self.error_model,
        }
