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

**Conditional predictions** (``predict(..., given=calibration data)``). Where the error model
correlates errors (a seating shared by several lengths, a configuration's scale error), a new
value measured in a calibrated configuration shares errors with calibration values whose
residuals are known. Its prediction is then the conditional law given them, at every parameter
value ``x``: with ``r_g(x)`` the given values' residuals, ``m`` the errors' mean and ``N`` their
covariance over the given (``g``) and new (``n``) values together,

    y_n | x, y_g ~ N(y_n(x) + m_n + A (r_g(x) - m_g),  N_nn - A N_gn),   A = N_ng N_gg^-1,

and the moments above are taken of that conditional mean and sd (``s1`` the conditional noise
sd, ``s3`` the spread of the conditional mean). The marginal prediction is the right one for a
new placement of the artifact, the conditional one for the same placement. Independent errors
make both the same. ``N``'s pattern at the belief's mean splits the values into independent
groups (configurations, for seatings): each new value is conditioned on its own group's given
values, one small factorisation per group.

:func:`predictive_moments` (JAX, vmappable) is what :func:`predict` and the validation suite
both compute; :func:`predictive_covariance` gives the full covariance of new measurements.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from scipy.special import ndtri

from bayesarm.compilation import model_program
from bayesarm.errors import DataError, NumericalError, positive, require_x64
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


class _Blocks(NamedTuple):
    """Independent groups of a joint (given, then new) set of values, each padded: positions in
    the stacked joint vector of its given values ``(c, G)`` and new values ``(c, M)``, their
    masks, and where every new value (in order) lies in the flattened ``(c * M)`` groups."""

    given: np.ndarray
    given_mask: np.ndarray
    new: np.ndarray
    new_mask: np.ndarray
    placed: np.ndarray


def _blocks(cov: np.ndarray, num_given: int, n: int, c: int) -> _Blocks:
    """The connected components of the joint covariance's pattern (``n`` measurements of ``c``
    components, the first ``num_given`` given) that hold a new value, as :class:`_Blocks`:
    values in different components are independent, so each new value's conditional law is
    its own component's."""
    labels = scipy.sparse.csgraph.connected_components(
        scipy.sparse.csr_matrix(cov != 0.0), directed=False
    )[1]
    position = np.arange(n * c)
    is_new = (position % n) >= num_given
    new_positions = position[is_new]
    slot_of = np.full(n * c, -1)  # a new value's place among the new values
    slot_of[new_positions] = np.arange(new_positions.size)
    comps = np.unique(labels[is_new])
    members = [position[labels == k] for k in comps]
    given = [m[~is_new[m]] for m in members]
    new = [m[is_new[m]] for m in members]

    def pad(rows):
        width = max(1, max(len(r) for r in rows))
        out = np.zeros((len(rows), width), dtype=int)
        mask = np.zeros((len(rows), width), dtype=bool)
        for i, r in enumerate(rows):
            out[i, : len(r)], mask[i, : len(r)] = r, True
        return out, mask

    (g, gm), (m, mm) = pad(given), pad(new)
    placed = np.empty(new_positions.size, dtype=int)
    placed[slot_of[m[mm]]] = np.flatnonzero(mm.reshape(-1))
    return _Blocks(g, gm, m, mm, placed)


def _conditional_values(model: Model):
    """``f(x, joint, blocks) -> {kind: (mean, sd)}``: the new values' conditional mean and noise
    sd given the given ones (:class:`_Blocks` of ``joint``, one kind), each a tuple per
    component (see the module docstring); one small factorisation per independent group."""
    (term,) = model.terms
    key = term.key
    c = len(term.kind.components)

    def conditional(x, joint, blocks: _Blocks):
        data = joint[key]
        pred = jnp.concatenate(model.predict(x, joint)[key])
        resid = jnp.concatenate(model.residuals(x, joint)[key])
        mean = term.noise_model.mean(term.kind, model.split(x)[term.noise], data)
        mean = jnp.zeros_like(resid) if mean is None else jnp.concatenate(mean)
        cov = model.noise_covariance(x, joint)[key]
        g, gm, m, mm = blocks.given, blocks.given_mask, blocks.new, blocks.new_mask
        eye = jnp.eye(g.shape[1])
        both = gm[:, :, None] & gm[:, None, :]
        cov_gg = jnp.where(both, cov[g[:, :, None], g[:, None, :]], eye)
        cross = jnp.where(mm[:, :, None] & gm[:, None, :], cov[m[:, :, None], g[:, None, :]], 0.0)
        factor = jnp.linalg.cholesky(cov_gg)
        solve = jax.vmap(lambda f, b: jsl.cho_solve((f, True), b))
        gain = jnp.swapaxes(solve(factor, jnp.swapaxes(cross, 1, 2)), 1, 2)
        innovation = jnp.where(gm, resid[g] - mean[g], 0.0)
        value = pred[m] + mean[m] + jnp.einsum("bij,bj->bi", gain, innovation)
        var = jnp.diagonal(cov)[m] - jnp.sum(gain * cross, axis=2)
        size = blocks.placed.shape[0]
        value, var = value.reshape(-1)[blocks.placed], var.reshape(-1)[blocks.placed]
        split = np.cumsum([size // c] * (c - 1))
        return {key: (tuple(jnp.split(value, split)), tuple(jnp.split(jnp.sqrt(var), split)))}

    return conditional


def _conditional_gaussian(model: Model):
    values = _conditional_values(model)

    def moments(mean, cov, joint, blocks):
        (out,) = values(mean, joint, blocks).values()
        (jac,) = jax.jacfwd(values)(mean, joint, blocks).values()

        def var(j):
            return jnp.einsum("ni,ij,nj->n", j, cov, j)

        return out[0], out[1], tuple(var(j) for j in jac[1]), tuple(var(j) for j in jac[0])

    return moments


def _conditional_draws(model: Model):
    values = _conditional_values(model)

    def over_draws(draws, joint, blocks):
        (out,) = jax.lax.map(lambda x: values(x, joint, blocks), draws, batch_size=64).values()
        return out

    return over_draws


def _noise_covariance(model: Model):
    return model.noise_covariance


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
    out = {}
    for term in model.terms:
        if term.noise_model.independent or term.key not in given:
            continue
        kind, new = term.kind, data[term.key]
        sub = Model(model.arm, (term,), model.normalisation)
        sub_belief = belief.marginal(sub.names)
        old = sub.check_data({term.key: given[term.key]}, "predict: given")[term.key]
        joint = sub.check_data({term.key: kind.concatenate([old, new])}, "predict")
        cov = model_program(_noise_covariance, sub)(jnp.asarray(sub_belief.mean), joint)
        num, n = kind.num_measurements(old), kind.num_measurements(joint[term.key])
        blocks = _blocks(np.asarray(cov[term.key]), num, n, len(kind.components))
        num = int(np.sum(blocks.given_mask)) // len(kind.components)
        if num == 0:
            continue
        blocks = _Blocks(*(jnp.asarray(b) for b in blocks))
        if sub_belief.draws is not None:
            flat = jnp.asarray(sub_belief.draws.reshape(-1, sub.num_params))
            fn = model_program(_conditional_draws, sub, calls="many")
            moments = _draw_moments(*fn(flat, joint, blocks))
        else:
            cov = np.zeros((sub.num_params,) * 2) if sub_belief.cov is None else sub_belief.cov
            fn = model_program(_conditional_gaussian, sub)
            moments = fn(jnp.asarray(sub_belief.mean), jnp.asarray(cov), joint, blocks)
        out[term.key] = _prediction(term, new, moments, k, belief.engine, given=num)
    return out
