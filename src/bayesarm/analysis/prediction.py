"""Predicted measurements with their sd and confidence bounds, eqs. (21)-(27), for any model and
any belief.

For a Gaussian belief (mean ``mu``, covariance ``Sigma``) the first-order second-moment prediction
of a measured value ``y`` (a length, a coordinate of a point) is (eqs. (21)-(27))::

    E y   = y(mu)
    sd(y) = sqrt(s1^2 + s2 + s3),   s1 = sigma(mu)                the noise sd at the mean
                                     s2 = G^T Sigma G, G = dsigma/dx  uncertainty of the noise
                                     s3 = J^T Sigma J, J = dy/dx      uncertainty of the arm
                                                                      (and placement)

With ``sigma = exp(lambda)`` this is the paper's ``s1 = exp(E lambda)``, ``s2 = exp(2 E lambda)
var(lambda)``. For a belief given by draws (a sampler) the three terms are the exact moments over
the draws: ``E y = mean y(x_s)``, ``s1 = mean sigma(x_s)``, ``s2 = var sigma(x_s)``, ``s3 = var
y(x_s)`` (law of total variance). A point estimate has ``s2 = s3 = 0``. Bounds are
``E y +- k sd(y)``; the paper uses ``k = 2`` and calls it 95 %.

**Conditional predictions** (``predict(..., given=calibration data)``): where the error model
correlates errors, a new value measured in a calibrated placement predicted from the law of its
errors given the calibration residuals it shares errors with
(:mod:`bayesarm.analysis.conditional`), with the same moments.

:func:`predictive_moments` (JAX, vmappable) is what :func:`predict` and the validation suite
both compute; :func:`predictive_covariance` gives the full covariance of new measurements.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import ndtri

from bayesarm.analysis.conditional import conditional_draws, conditional_gaussian, joint_blocks
from bayesarm.compilation import model_program
from bayesarm.errors import DataError, NumericalError, positive, require_x64, typed_fields
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior

__all__ = [
    "Prediction",
    "k_for_level",
    "predict",
    "predictive_covariance",
    "predictive_moments",
]


def k_for_level(level: float) -> float:
    """Half-width in sds of a central normal interval with this probability (0.95 -> 1.95996)."""
    if not (isinstance(level, int | float) and 0.0 < level < 1.0):
        raise DataError(f"confidence level must lie in (0, 1), got {level}")
    return float(ndtri(0.5 + 0.5 * level))


@dataclasses.dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted values of one kind's measurements with their sd components and +-k sd bounds
    (m). Arrays are (n,) for a scalar kind (lengths) and (n, c) for a kind with components
    (points: x, y, z).

    Attributes
    ----------
    kind : str
        ``"lengths"``, ``"points"``, ...
    data : the kind's data
        The measurements predicted (labels; the observed values, where known).
    measured : array
        Observed values (for new measurements without any, a placeholder: ignore ``error``).
    mean, s1, s2, s3 : array
        ``E y``, the noise sd, and the variance contributions of the noise level and of the
        other parameters, eq. (27).
    k : float
        Half-width of the bounds in sds.
    engine : str
        What made the belief.
    quantity : str
        What one value is ("length", "coordinate").
    components : tuple of str
    sort_key : array or None
        What figures order the measurements by (the artifact length).
    given : int
        How many given measurements (calibration data sharing errors with these) the
        predictions are conditional on; 0 for the marginal predictions.
    """

    kind: str
    data: object
    measured: np.ndarray
    mean: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    s3: np.ndarray
    k: float
    engine: str
    quantity: str = "value"
    components: tuple[str, ...] = ("",)
    sort_key: np.ndarray | None = None
    given: int = 0

    def __post_init__(self):
        typed_fields(self)

    @property
    def sd(self) -> np.ndarray:
        """Total sd of each predicted value, eq. (27)."""
        return np.sqrt(self.s1**2 + self.s2 + self.s3)

    @property
    def lower(self) -> np.ndarray:
        return self.mean - self.k * self.sd

    @property
    def upper(self) -> np.ndarray:
        return self.mean + self.k * self.sd

    @property
    def error(self) -> np.ndarray:
        """Measured minus predicted (for lengths ``L - E l``, eq. (6))."""
        return np.asarray(self.measured) - self.mean

    @property
    def covered(self) -> np.ndarray:
        """Whether each measured value lies within the bounds."""
        return np.abs(self.error) <= self.k * self.sd

    def coverage(self) -> float:
        """Fraction of measured values within the +-k sd bounds."""
        return float(np.mean(self.covered))

    def rms_error(self) -> float:
        """RMS over measurements of the error's norm (m): of ``L - E l`` for lengths (the paper's
        Err), of the 3-D distance for points."""
        err = self.error.reshape(self.error.shape[0], -1)
        return float(np.sqrt(np.mean(np.sum(err**2, axis=-1))))

    def subset(self, index, data) -> Prediction:
        """The predictions of the measurements at ``index`` (``data``: theirs)."""
        key = None if self.sort_key is None else np.asarray(self.sort_key)[index]
        return dataclasses.replace(
            self,
            data=data,
            measured=np.asarray(self.measured)[index],
            mean=self.mean[index],
            s1=self.s1[index],
            s2=self.s2[index],
            s3=self.s3[index],
            sort_key=key,
        )

    def summary_mm(self) -> dict[str, float]:
        """Table V/VI entries in mm (per value): s1, sqrt(mean s2), mean and RMS of sqrt(s3),
        mean total sd."""
        return {
            "s1": float(np.mean(self.s1) * 1e3),
            "s2": float(np.sqrt(np.mean(self.s2)) * 1e3),
            "s3": float(np.mean(np.sqrt(self.s3)) * 1e3),
            "s3_rms": float(np.sqrt(np.mean(self.s3)) * 1e3),
            "total_mean": float(np.mean(self.sd) * 1e3),
        }


def predictive_moments(model: Model, mean, cov, data) -> dict:
    """Eqs. (21)-(27) for a Gaussian belief, in JAX (traceable, vmappable): ``{kind: (E y, s1,
    s2, s3)}``, each a tuple of (n,) arrays per component. A point estimate is ``cov = 0``."""
    pred = model.predict(mean, data)
    jac = jax.jacfwd(model.predict)(mean, data)
    sd = model.noise_sd(mean, data)
    jac_sd = jax.jacfwd(model.noise_sd)(mean, data)

    def var(j):
        return jnp.einsum("ni,ij,nj->n", j, cov, j)

    return {
        k: (
            pred[k],
            sd[k],
            tuple(var(j) for j in jac_sd[k]),
            tuple(var(j) for j in jac[k]),
        )
        for k in pred
    }


def predictive_covariance(model: Model, mean, cov, data) -> dict:
    """``{kind: (C, E y)}``: the full first-order covariance ``J Sigma J^T + N + diag(s2)`` of a
    kind's new values (components stacked: x of every point, then y, then z), in JAX, with
    ``N`` the error model's noise covariance (diagonal ``s1^2`` for iid errors; shared seating
    errors correlate the lengths of a configuration). ``data`` checked
    (:meth:`Model.check_data`)."""
    pred = model.predict(mean, data)
    jac = jax.jacfwd(model.predict)(mean, data)
    moments = predictive_moments(model, mean, cov, data)
    noise = model.noise_covariance(mean, data)
    out = {}
    for k in pred:
        j = jnp.concatenate(jac[k], axis=0)
        _, _, s2, _ = moments[k]
        out[k] = (
            j @ cov @ j.T + noise[k] + jnp.diag(jnp.concatenate(s2)),
            jnp.concatenate(pred[k]),
        )
    return out


def _gaussian_moments(model: Model):
    return functools.partial(predictive_moments, model)


def _moments_over_draws(model: Model):
    def over_draws(x, data):
        return model.predict(x, data), model.noise_sd(x, data)

    return jax.vmap(over_draws, in_axes=(0, None))


def _moment_fns(model: Model):
    return model_program(_gaussian_moments, model), model_program(_moments_over_draws, model)


def predict(model: Model, belief: Posterior, data, *, k: float = 2.0, given=None):
    """Predicted measurements with sd components and +-k sd bounds, eqs. (21)-(27).

    Parameters
    ----------
    model : Model
        Its parameters must all be in ``belief`` (a belief over more, e.g. a mixed lengths +
        points posterior predicting lengths, is marginalised).
    belief : Posterior
        Any engine's result, or ``Prior.to_posterior()``. Draws are used if present, else the
        covariance, else the mean as a point estimate.
    data : {kind: data}, or one kind's data
        Calibration, verification, or new measurements (e.g.
        :meth:`bayesarm.LengthData.from_pairs`).
    k : float
        Half-width of the bounds in sds (2 in the paper; :func:`k_for_level` for a level).
    given : {kind: data}, or one kind's data, optional
        Measurements already made (the calibration data) whose errors the new ones may share,
        numbered alike (configurations, seatings): the new values are predicted from their
        conditional law given those residuals (the module docstring), for measurements in a
        calibrated placement. None (default): the marginal prediction, for a new placement.
        Kinds with independent errors are predicted marginally either way.

    Returns
    -------
    dict of Prediction by kind, or a Prediction
        One per kind in ``data``; a :class:`Prediction` when ``data`` is one kind's data given
        bare.
    """
    require_x64()
    if not isinstance(model, Model):
        raise DataError(f"predict takes a bayesarm Model, got {type(model).__name__}")
    if not isinstance(belief, Posterior):
        raise DataError(f"predict takes a Posterior as the belief, got {type(belief).__name__}")
    positive(k, "k (the bounds' number of sds)")
    bare = not isinstance(data, dict)
    if bare:
        kinds = [t for t in model.terms if isinstance(data, t.kind.data_type)]
        if len(kinds) != 1:
            raise DataError(f"predict: {type(data).__name__} is not data of the model's kinds")
    else:
        unknown = sorted(set(data) - set(model.keys))
        if unknown or not data:
            raise DataError(f"predict: the model has kinds {model.keys}, not {sorted(data)}")
        kinds = [t for t in model.terms if t.key in data]
    sub = model if len(kinds) == len(model.terms) else Model(model.arm, tuple(kinds))
    data = sub.check_data({kinds[0].key: data} if bare else data, "predict")
    missing = [n for n in sub.names if n not in belief.names]
    if missing:
        raise DataError(
            f"the belief ({belief.engine}) is over {list(belief.names)}; predicting "
            f"{', '.join(sub.keys)} needs {missing} too"
        )
    belief = belief.marginal(sub.names)
    if given is not None:
        given = given if isinstance(given, dict) else {kinds[0].key: given}
        conditional = _predict_conditional(sub, belief, data, given, k)
    else:
        conditional = {}
    gaussian_fn, draws_fn = _moment_fns(sub)
    if belief.draws is not None:
        flat = belief.draws.reshape(-1, sub.num_params)
        values, noise = draws_fn(jnp.asarray(flat), data)
        moments = {key: _draw_moments(values[key], noise[key]) for key in values}
    else:
        cov = np.zeros((sub.num_params,) * 2) if belief.cov is None else belief.cov
        moments = gaussian_fn(jnp.asarray(belief.mean), jnp.asarray(cov), data)
    out = {}
    for term in sub.terms:
        if term.key in conditional:
            out[term.key] = conditional[term.key]
            continue
        out[term.key] = _prediction(term, data[term.key], moments[term.key], k, belief.engine)
    return out[kinds[0].key] if bare else out


def _draw_moments(values: tuple, noise: tuple) -> tuple:
    """``(E y, s1, s2, s3)``, each a tuple per component, over draws of the values and of
    their noise sds (per component, (draws, n)): the law of total variance."""
    per = [
        (
            np.mean(v, axis=0),
            np.mean(s, axis=0),
            np.var(s, axis=0, ddof=1),
            np.var(v, axis=0, ddof=1),
        )
        for v, s in zip(values, noise, strict=True)
    ]
    return tuple(zip(*per, strict=True))


def _prediction(term, data, moments, k: float, engine: str, given: int = 0) -> Prediction:
    """The :class:`Prediction` of one kind's ``data`` from its moments, checked finite."""
    kind = term.kind
    mean, s1, s2, s3 = (kind.flat(v) for v in moments)
    pred = Prediction(
        kind=term.key,
        data=data,
        measured=kind.flat(kind.observed(data)),
        mean=mean,
        s1=s1,
        s2=s2,
        s3=s3,
        k=float(k),
        engine=engine,
        quantity=kind.quantity,
        components=kind.components,
        sort_key=kind.sort_key(data),
        given=given,
    )
    if not (np.all(np.isfinite(pred.sd)) and np.all(np.isfinite(pred.mean))):
        raise NumericalError(f"{engine}: predicted {term.key} or their sds not finite")
    return pred


def _predict_conditional(model: Model, belief: Posterior, data: dict, given: dict, k: float):
    """``{kind: Prediction}`` conditional on ``given`` for every kind of ``data`` whose errors
    are correlated and that ``given`` has measurements of, connected to the new ones."""
    unknown = sorted(set(given) - set(model.keys))
    if unknown:
        raise DataError(f"predict: given has kinds {unknown} the model has not ({model.keys})")
    for term in model.terms:
        if term.key in given:  # checked even where the errors are independent (nothing to use)
            sub = Model(model.arm, (term,), model.normalisation)
            sub.check_data({term.key: given[term.key]}, "predict: given")
    out = {}
    for term in model.terms:
        if term.noise_model.independent or term.key not in given:
            continue
        new = data[term.key]
        sub = Model(model.arm, (term,), model.normalisation)
        sub_belief = belief.marginal(sub.names)
        old = sub.check_data({term.key: given[term.key]}, "predict: given")[term.key]
        found = joint_blocks(sub, sub_belief.mean, old, new)
        if found is None:
            continue
        joint, blocks, num = found
        if sub_belief.draws is not None:
            flat = jnp.asarray(sub_belief.draws.reshape(-1, sub.num_params))
            fn = model_program(conditional_draws, sub, calls="many")
            moments = _draw_moments(*fn(flat, joint, blocks))
        else:
            cov = np.zeros((sub.num_params,) * 2) if sub_belief.cov is None else sub_belief.cov
            fn = model_program(conditional_gaussian, sub)
            moments = fn(jnp.asarray(sub_belief.mean), jnp.asarray(cov), joint, blocks)
        out[term.key] = _prediction(term, new, moments, k, belief.engine, given=num)
    return out
