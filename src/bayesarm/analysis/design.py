"""Which measurements next? Greedy Bayesian design from a candidate pool, on any model.

The belief before the new data is Gaussian (the prior, or the posterior of the data already
taken: sequential design), mean ``x`` and covariance ``C0``. A candidate ``g`` (an artifact
configuration with all its lengths, or one probe position: :meth:`Kind.groups`) adds its
expected Fisher information at ``x``,

    F_g = J_g^T J_g + N_g,

``J_g`` the Jacobian of its whitened residuals at noise-free data (``-L^-1 d mu / d x``, exact
for the model's mean and whitening, error models included) and ``N_g`` the information on the
noise levels, ``1/2 tr(Sigma^-1 dSigma_i Sigma^-1 dSigma_j)`` from the model's own noise
covariance. The linearised posterior after a design ``S`` is ``C_S = (C0^-1 + sum F_g)^-1``.
Criteria (smaller is better except ``d``):

- ``d``: expected information gain ``1/2 log det(C0 C_S^-1)`` (D-optimal in the whitened
  parameters, noise levels included);
- ``a``: ``tr(W C_S)``, the posterior variances in prior-sd units (``W = diag(1/sd0^2)``);
- ``i`` / ``g``: the mean / maximum predicted sd of the region's values due to the parameters
  (``sqrt(g_r^T C_S g_r)``, the part of eq. (27) a design can reduce), over a region of interest
  (by default the dataset's verification measurements).

Greedy selection adds, at each step, the candidate that improves the criterion most, with exact
rank-r updates (Woodbury; ``r`` the candidate's number of values plus noise levels). For ``d``
the gain ``S -> log det(C0^-1 + sum F)`` is monotone submodular, so greedy reaches at least
``1 - 1/e`` of the best gain of any ``K``-subset (Nemhauser et al. 1978); ``a``, ``i`` and ``g``
are not submodular and greedy has no such guarantee (it is a heuristic, checked by simulation:
:func:`check_design`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.compilation import model_program
from bayesarm.errors import DataError, NumericalError, count
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior

__all__ = [
    "CRITERIA",
    "Design",
    "Pool",
    "design",
    "information_factors",
    "observability_indices",
]

#: Criterion names: expected information gain, A-, I- (mean sd) and G- (max sd) optimality.
CRITERIA = ("d", "a", "i", "g")


def _flat(values: dict, keys) -> jnp.ndarray:
    return jnp.concatenate([jnp.ravel(jnp.stack(values[k], axis=0)) for k in keys])


def _noise_free(model: Model, x, data) -> dict:
    """``data`` with every observed value replaced by the model's mean at ``x`` (residual 0)."""
    residuals = model.residuals(x, data)
    out = {}
    for term in model.terms:
        d = data[term.key]
        observed = term.kind.observed(d)
        clean = tuple(o - r for o, r in zip(observed, residuals[term.key], strict=True))
        out[term.key] = term.kind.with_observed(d, clean)
    return out


def _whitened_jacobian(model: Model):
    return jax.jacfwd(lambda x, d: _flat(model.whitened_residuals(x, d), model.keys))


def _prediction_jacobian(model: Model):
    return jax.jacfwd(lambda x, d: _flat(model.predict(x, d), model.keys))


def _jacobian_fn(model: Model):
    return model_program(_whitened_jacobian, model)


def _prediction_jacobian_fn(model: Model):
    return model_program(_prediction_jacobian, model)


def _members(groups: np.ndarray) -> dict[str, np.ndarray]:
    """``{group: indices of its values}``, in one pass."""
    names, inverse = np.unique(groups, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.cumsum(np.bincount(inverse, minlength=len(names)))[:-1]
    return dict(zip(names.tolist(), np.split(order, bounds), strict=True))


def _noise_information(model: Model, x, data, groups: np.ndarray) -> dict:
    """``{group: N_g}``, (p, p) each, nonzero in the noise blocks only."""
    p = model.num_params
    out = {g: np.zeros((p, p)) for g in np.unique(groups)}
    start = 0
    for term in model.terms:
        d = data[term.key]
        n = term.kind.num_values(d)
        members = _members(groups[start : start + n])
        start += n
        idx = np.arange(p)[model.layout.slice(term.noise)]
        block = np.ix_(idx, idx)
        if term.independent:
            # Independent values: N = 2 sum_v grad(log sd_v) grad(log sd_v)^T.
            def log_sd(v, d=d, term=term, idx=idx):
                sd = term.noise_sd(model.split(x.at[idx].set(v)), d)
                return jnp.log(jnp.concatenate(sd))

            grad = np.asarray(jax.jacfwd(log_sd)(x[idx]))  # (n, k)
            for g, sel in members.items():
                out[g][block] += 2.0 * grad[sel].T @ grad[sel]
            continue

        def cov(v, d=d, term=term, idx=idx):
            return term.noise_covariance(model.split(x.at[idx].set(v)), d)

        sigma = np.asarray(cov(x[idx]))
        dsigma = np.asarray(jax.jacfwd(cov)(x[idx]))  # (n, n, k)
        for g, sel in members.items():
            s = sigma[np.ix_(sel, sel)]
            ds = dsigma[np.ix_(sel, sel)]  # (m, m, k)
            a = np.linalg.solve(s, ds.reshape(len(sel), -1)).reshape(ds.shape)
            out[g][block] += 0.5 * np.einsum("ijk,jil->kl", a, a)
    return out


def information_factors(model: Model, belief: Posterior, data) -> tuple[list, list, list]:
    """Candidate ids (in order of first appearance) and, per candidate, ``L_g`` (p, r) with
    ``L_g L_g^T = F_g``, the expected Fisher information of its measurements at the belief's
    mean (module docstring), and its whitened Jacobian rows (m_g, p)."""
    data = model.check_data(data)
    x = jnp.asarray(belief.mean)
    clean = _noise_free(model, x, data)
    jac = np.asarray(_jacobian_fn(model)(x, clean))
    groups = np.concatenate(
        [
            np.tile(np.asarray(t.kind.groups(data[t.key]), dtype=str), len(t.kind.components))
            for t in model.terms
        ]
    )
    noise = _noise_information(model, x, data, groups)
    members = _members(groups)
    ids = list(dict.fromkeys(groups.tolist()))
    factors, whitened = [], []
    for g in ids:
        rows = jac[members[g]]
        w, v = np.linalg.eigh(noise[g])
        keep = w > 1e-12 * max(1.0, float(w.max(initial=0.0)))
        factors.append(np.concatenate([rows.T, v[:, keep] * np.sqrt(w[keep])], axis=1))
        whitened.append(rows)
    return ids, factors, whitened


def observability_indices(jacobian) -> dict[str, float]:
    """Sun and Hollerbach's observability indices of an identification Jacobian (m, p), from its
    singular values ``s_1 >= ... >= s_p``: O1 = (prod s)^(1/p) / sqrt(m) (Borm and Menq), O2 =
    s_p / s_1 (Driels and Pathre), O3 = s_p (Nahvi and Hollerbach), O4 = s_p^2 / s_1 (noise
    amplification), O5 = 1 / sum(1 / s) (Sun and Hollerbach). Larger is better."""
    jacobian = np.asarray(jacobian)
    m, p = jacobian.shape
    s = np.linalg.svd(jacobian, compute_uv=False)
    if p == 0 or m < p or s[-1] <= 0:
        return {f"O{i}": 0.0 for i in range(1, 6)}
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(m)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
        "O5": float(1.0 / np.sum(1.0 / s)),
    }


@dataclasses.dataclass(frozen=True)
class Design:
    """A greedy design and what it predicts.

    Attributes
    ----------
    criterion : str
    selected : tuple of str
        Candidate ids, in selection order.
    values : (K,) array
        The criterion after each pick.
    region_sd : (K,) array
        Mean parameter-driven sd of the region's values after each pick (m), whatever the
        criterion.
    cov : (p, p) array
        Linearised posterior covariance after the whole design.
    names : tuple of str
    prior_region_sd : float
        The region's mean parameter-driven sd before the design (m).
    """

    criterion: str
    selected: tuple[str, ...]
    values: np.ndarray
    region_sd: np.ndarray
    cov: np.ndarray
    names: tuple[str, ...]
    prior_region_sd: float


class _State:
    """A linearised posterior under rank-r updates."""

    def __init__(self, cov, weights, region):
        self.cov = cov
        self.weights = weights
        self.region = region  # (R, p)
        self.region_var = np.einsum("rp,pq,rq->r", region, cov, region)
        self.logdet = 0.0

    def trial(self, factor):
        c_l = self.cov @ factor
        m = np.eye(factor.shape[1]) + factor.T @ c_l
        chol = np.linalg.cholesky(m)
        half = np.linalg.solve(chol, c_l.T)  # (r, p): C' = C - half^T half
        var = self.region_var - np.sum((half @ self.region.T) ** 2, axis=0)
        return half, 2.0 * np.sum(np.log(np.diag(chol))), np.maximum(var, 0.0)

    def score(self, criterion, half, gain, var):
        if criterion == "d":
            return -(self.logdet + gain)  # minimised: minus the information gain (x2)
        if criterion == "a":
            return float(np.sum(self.weights * (np.diag(self.cov) - np.sum(half**2, axis=0))))
        sd = np.sqrt(var)
        return float(np.mean(sd) if criterion == "i" else np.max(sd))

    def apply(self, half, gain, var):
        self.cov = self.cov - half.T @ half
        self.cov = 0.5 * (self.cov + self.cov.T)
        self.region_var = var
        self.logdet += gain


@dataclasses.dataclass(frozen=True, eq=False)
class Pool:
    """Candidates and a region of interest, linearised at a belief: what designs are chosen
    from and scored on (built once: :meth:`from_data`).

    Attributes
    ----------
    ids : tuple of str
        Candidate ids (:meth:`Kind.groups`), in order of first appearance.
    factors : tuple of (p, r) arrays
        ``L_g`` with ``L_g L_g^T = F_g`` per candidate.
    whitened : tuple of (m_g, p) arrays
        Each candidate's whitened Jacobian rows (for observability indices).
    region : (R, p) array
        Jacobian of the region's predicted values (empty without a region).
    belief : Posterior
        The Gaussian before the design.
    """

    ids: tuple[str, ...]
    factors: tuple[np.ndarray, ...]
    whitened: tuple[np.ndarray, ...]
    region: np.ndarray
    belief: Posterior

    @classmethod
    def from_data(cls, model: Model, belief: Posterior, pool, region=None) -> Pool:
        """``pool`` and ``region``: a model's data (observed values are not used)."""
        if not isinstance(model, Model):
            raise DataError(f"design takes a bayesarm Model, got {type(model).__name__}")
        if not isinstance(belief, Posterior):
            raise DataError(
                f"design takes a Posterior as the belief (e.g. prior.to_posterior()), got "
                f"{type(belief).__name__}"
            )
        if belief.cov is None or tuple(belief.names) != model.names:
            raise DataError("design needs a Gaussian belief (mean and covariance) over the model")
        ids, factors, whitened = information_factors(model, belief, pool)
        grad = np.zeros((0, model.num_params))
        if region is not None:
            region = model.check_data(region)
            grad = np.asarray(_prediction_jacobian_fn(model)(jnp.asarray(belief.mean), region))
            if grad.shape[0] == 0:
                raise DataError("the region of interest has no measurements")
        return cls(tuple(ids), tuple(factors), tuple(whitened), grad, belief)

    def _state(self, weights=None) -> _State:
        cov0 = np.asarray(self.belief.cov, dtype=np.float64)
        w = 1.0 / np.diag(cov0) if weights is None else np.asarray(weights, dtype=np.float64)
        return _State(cov0.copy(), w, self.region)

    def design(self, num_select: int, criterion: str = "d", *, weights=None) -> Design:
        """Choose ``num_select`` candidates greedily by ``criterion`` (:data:`CRITERIA`);
        ``weights`` (p,) scale the ``a`` criterion's variances (default ``1 / diag(C0)``)."""
        if criterion not in CRITERIA:
            raise DataError(f"unknown design criterion {criterion!r}: expected one of {CRITERIA}")
        n = len(self.ids)
        count(num_select, "the number to select", 1)
        if not 1 <= num_select <= n:
            raise DataError(f"cannot select {num_select} of a pool of {n} candidates (1..{n})")
        if criterion in ("i", "g") and not len(self.region):
            raise DataError(f"criterion {criterion!r} needs a region of interest")
        state = self._state(weights)
        before = _region_sd(state)
        remaining = list(range(n))
        chosen, values, region_sd = [], [], []
        for _ in range(num_select):
            best = None
            for i in remaining:
                trial = state.trial(self.factors[i])
                score = state.score(criterion, *trial)
                if best is None or score < best[0]:
                    best = (score, i, trial)
            score, i, trial = best
            state.apply(*trial)
            remaining.remove(i)
            chosen.append(self.ids[i])
            values.append(0.5 * state.logdet if criterion == "d" else score)
            region_sd.append(_region_sd(state))
        if not np.all(np.isfinite(state.cov)):
            raise NumericalError("design: the linearised posterior covariance is not finite")
        return Design(
            criterion=criterion,
            selected=tuple(chosen),
            values=np.array(values),
            region_sd=np.array(region_sd),
            cov=state.cov,
            names=tuple(self.belief.names),
            prior_region_sd=before,
        )

    def evaluate(self, selected) -> dict:
        """The linearised posterior after the candidates ``selected``: ``cov``, ``gain`` (the
        expected information gain, nats), ``region_sd`` and ``region_max_sd`` (the mean and
        largest parameter-driven sd of the region's values, m)."""
        index = {g: i for i, g in enumerate(self.ids)}
        unknown = [s for s in selected if s not in index]
        if unknown:
            raise DataError(f"design: candidates {unknown} are not in the pool")
        state = self._state()
        for s in selected:
            state.apply(*state.trial(self.factors[index[s]]))
        sd = np.sqrt(state.region_var)
        return {
            "cov": state.cov,
            "gain": 0.5 * state.logdet,
            "region_sd": float(np.mean(sd)) if len(sd) else float("nan"),
            "region_max_sd": float(np.max(sd)) if len(sd) else float("nan"),
        }

    def observability(self, selected, columns) -> dict[str, float]:
        """O1-O5 (:func:`observability_indices`) of the selected candidates' whitened Jacobian,
        ``columns`` (indices: the kinematic ones) scaled by the belief's sds."""
        index = {g: i for i, g in enumerate(self.ids)}
        rows = np.concatenate([self.whitened[index[s]] for s in selected], axis=0)
        scale = np.sqrt(np.diag(np.asarray(self.belief.cov)))[columns]
        return observability_indices(rows[:, columns] * scale)


def _region_sd(state) -> float:
    return float(np.mean(np.sqrt(state.region_var))) if len(state.region) else float("nan")


def design(
    model: Model,
    belief: Posterior,
    pool,
    num_select: int,
    *,
    criterion: str = "d",
    region=None,
    weights=None,
) -> Design:
    """Choose ``num_select`` candidates of ``pool`` (a model's data: their observed values are
    not used) greedily by ``criterion`` (:data:`CRITERIA`), starting from ``belief`` (a
    Gaussian: the prior, or a posterior of data already taken); ``region`` (a model's data) is
    where the predicted sds are measured (needed by ``i`` and ``g``). See :class:`Pool`."""
    return Pool.from_data(model, belief, pool, region).design(
        num_select, criterion, weights=weights
    )
