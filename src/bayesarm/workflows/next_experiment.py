"""The next experiment for a dataset: a design (:mod:`bayesarm.analysis.design`) from its candidate
pool,
scored against random designs, and proved by simulation.

- pool: the dataset's calibration measurements (which of them would have been worth taking),
  the measurements of a candidate dataset (the same arm: its configurations or readings, both
  splits; observed values are not used), or probe positions sampled by quasi-Monte Carlo within
  the range of the dataset's readings (points);
- start: the prior, or, for candidates from elsewhere (the default then), the FSBM posterior of
  the dataset's calibration data (sequential design: "I have measured these; what next?");
- region of interest: the dataset's verification measurements.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.analysis.design import Design, Pool
from bayesarm.errors import FAR_M, DataError, NumericalError, count
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior, prior_for
from bayesarm.model.registry import model_for

__all__ = ["STARTS", "Experiment", "check_design", "plan_experiment", "select"]

#: Where a design starts: the prior, or the posterior of the dataset's calibration data.
STARTS = ("prior", "posterior")


@dataclasses.dataclass(frozen=True, eq=False)
class Experiment:
    """A designed experiment and its baselines (what design.json holds).

    Attributes
    ----------
    dataset : Dataset
    model : Model
    prior : Prior
    start : str
        ``"prior"`` or ``"posterior"``.
    belief : Posterior
        The Gaussian the design starts from.
    pool : Pool
    design : Design
    random : (num_random, K) array
        The region's mean parameter-driven sd (m) of random designs of each size 1..K.
    check : dict or None
        :func:`check_design`'s result.
    """

    dataset: Dataset
    model: Model
    prior: Prior
    start: str
    belief: Posterior
    pool: Pool
    design: Design
    random: np.ndarray
    check: dict | None = None


def select(model: Model, pool, selected) -> dict:
    """The pool's measurements of the ``selected`` candidates, as a model's data."""
    pool = model.check_data(pool)
    out = {}
    for term in model.terms:
        groups = np.asarray(term.kind.groups(pool[term.key]), dtype=str)
        index = np.flatnonzero(np.isin(groups, list(selected)))
        if len(index):
            out[term.key] = term.kind.take(pool[term.key], index)
    if not out:
        raise DataError(f"design: none of {list(selected)} is in the pool")
    return out


def sample_candidates(dataset: Dataset, model: Model, num: int, seed: int = 0) -> dict:
    """``num`` measurements at readings drawn by a scrambled Sobol sequence (scipy's QMC)
    within the joints' limits where the arm's description gives them (a URDF), else within
    the range of the dataset's own readings, joint by joint; values unknown (zeros). For a
    model of one kind whose measurement is one reading (:meth:`Kind.from_readings`: probe
    positions)."""
    from scipy.stats import qmc

    kind = model.terms[0].kind
    if len(model.terms) != 1 or kind.from_readings(np.zeros((1, model.arm.num_joints))) is None:
        raise DataError(
            "design: sampled candidates are probe positions, for a points-only dataset; for "
            "artifact lengths give --candidates (a dataset folder of planned configurations)"
        )
    count(num, "design: the number of sampled candidates", 1)
    q = kind.readings(dataset.measurements("all")[kind.key])
    lo, hi = q.min(axis=0), q.max(axis=0)
    limits = dataset.arm.reading_limits()
    if limits is not None:
        lo = np.where(np.isfinite(limits[:, 0]), limits[:, 0], lo)
        hi = np.where(np.isfinite(limits[:, 1]), limits[:, 1], hi)
    # A revolute joint repeats every turn: two turns hold every pose its limits allow. A
    # prismatic stroke must be one the arm could have (a huge limit overflows the scaling).
    turn = 2.0 * np.pi
    slide = dataset.arm.prismatic
    lo, hi = np.where(slide, lo, np.maximum(lo, -turn)), np.where(slide, hi, np.minimum(hi, turn))
    for j in np.flatnonzero(slide & ((np.abs(lo) > FAR_M) | (np.abs(hi) > FAR_M))):
        raise DataError(
            f"design: joint {dataset.arm.joint_names[j]!r} (prismatic) has limits "
            f"[{lo[j]:.3g}, {hi[j]:.3g}] m, beyond {FAR_M:.0e} m: give its real stroke"
        )
    hi = np.where(hi > lo, hi, lo + 1e-9)
    unit = qmc.Sobol(d=q.shape[1], scramble=True, seed=seed).random(num)
    readings = qmc.scale(unit, lo, hi)
    return {kind.key: kind.from_readings(readings)}


def plan_experiment(
    dataset: Dataset,
    num_select: int,
    *,
    criterion: str = "i",
    candidates: Dataset | None = None,
    num_sampled: int = 0,
    start: str | None = None,
    num_random: int = 200,
    seed: int = 0,
) -> Experiment:
    """Design ``num_select`` measurements for ``dataset`` (module docstring) and score random
    designs of every size up to it on the same linearisation. The pool: the dataset's
    calibration data, ``candidates`` (a dataset of the same arm) or ``num_sampled`` probe
    positions (:func:`sample_candidates`)."""
    for label, value in (("dataset", dataset), ("candidates", candidates)):
        if value is not None and not isinstance(value, Dataset):
            raise DataError(
                f"design: {label} must be a bayesarm Dataset (bayesarm.load_dataset(path)), got "
                f"{type(value).__name__}"
            )
    model = model_for(dataset)
    prior = prior_for(dataset, model)
    if candidates is not None and num_sampled:
        raise DataError("design: give candidates or sampled candidates, not both")
    elsewhere = candidates is not None or bool(num_sampled)
    start = start or ("posterior" if elsewhere else "prior")
    if start not in STARTS:
        raise DataError(f"design: start {start!r}; expected one of {', '.join(STARTS)}")
    if start == "posterior" and not elsewhere:
        raise DataError(
            "design: starting from the posterior of the calibration data needs candidates "
            "from elsewhere (--candidates): the pool is that same data"
        )
    if candidates is not None and candidates.arm != dataset.arm:
        raise DataError(
            f"design: the candidates ({candidates.source}) are for another arm than the "
            f"dataset's ({dataset.source}); give the same [arm]"
        )
    count(num_random, "design: num_random", 0)
    if start == "prior":
        belief = prior.to_posterior()
    else:
        from bayesarm.inference.fsbm import fit_fsbm

        belief = fit_fsbm(model, dataset.measurements("calibration"), prior)
    if num_sampled:
        pool_data = sample_candidates(dataset, model, num_sampled, seed)
    elif candidates is not None:
        pool_data = _all_measurements(candidates, model)
    else:
        pool_data = dataset.measurements("calibration")
    region = dataset.measurements("verification")
    if not any(model.term(k).kind.num_measurements(d) for k, d in region.items()):
        raise DataError(f"{dataset.source}: no verification measurements to design for ([split])")
    pool = Pool.from_data(model, belief, pool_data, region)
    chosen = pool.design(num_select, criterion)
    rng = np.random.default_rng(seed)
    random = np.empty((num_random, num_select))
    for r in range(num_random):
        order = rng.permutation(len(pool.ids))[:num_select]
        for k in range(1, num_select + 1):
            random[r, k - 1] = pool.evaluate([pool.ids[i] for i in order[:k]])["region_sd"]
    return Experiment(dataset, model, prior, start, belief, pool, chosen, random)


def _all_measurements(dataset: Dataset, model: Model) -> dict:
    data = dataset.measurements("all")
    missing = sorted(set(model.keys) - set(data))
    if missing or set(data) - set(model.keys):
        raise DataError(
            f"design: the candidates ({dataset.source}) hold {', '.join(sorted(data))}; the "
            f"dataset's model measures {', '.join(model.keys)}"
        )
    return data


def check_design(
    experiment: Experiment,
    *,
    num_random: int = 10,
    num_simulations: int = 20,
    seed: int = 0,
    k: float = 2.0,
) -> dict:
    """Prove a design by simulation: for it and for ``num_random`` random designs of the same
    size, draw ``num_simulations`` truths from the prior, simulate the design's measurements
    and the region's, fit FSBM (at the MLE) and measure the realised mean parameter-driven sd
    of the region's values and the coverage of their +-k sd bounds. Returns ``{"designed":
    {...}, "random": [{...}, ...], "rank": r}``, ``r`` the number of random designs whose
    realised region sd is below the designed one's. Fits that fail are counted (``failed``).
    From the prior only: a sequential design's truth would be the real arm's.
    """
    from bayesarm.analysis.prediction import predict
    from bayesarm.inference.fsbm import fit_fsbm
    from bayesarm.inference.mle import fit_mle

    if experiment.start != "prior":
        raise DataError("design: --check simulates from the prior; it needs start = prior")
    model, prior = experiment.model, experiment.prior
    ids = list(experiment.pool.ids)
    pool_data = experiment.dataset.measurements("calibration")
    region = model.check_data(experiment.dataset.measurements("verification"))
    selected = list(experiment.design.selected)
    rng = np.random.default_rng(seed)
    designs = [selected] + [
        [str(c) for c in rng.choice(ids, len(selected), replace=False)] for _ in range(num_random)
    ]

    def realise(chosen, stream):
        data = model.check_data(select(model, pool_data, chosen))
        sds, covers, failed = [], [], 0
        for _ in range(num_simulations):
            theta = stream.multivariate_normal(prior.mean, prior.cov)
            k1, k2 = jax.random.split(jax.random.PRNGKey(int(stream.integers(2**31))))
            sim = model.simulate(k1, jnp.asarray(theta), data)
            held = model.simulate(k2, jnp.asarray(theta), region)
            try:
                fsbm = fit_fsbm(model, sim, prior, mle=fit_mle(model, sim))
            except (NumericalError, DataError):
                failed += 1
                continue
            for pred in predict(model, fsbm, held, k=k).values():
                sds.append(float(np.mean(np.sqrt(pred.s2 + pred.s3))))
                covers.append(pred.coverage())
        return {
            "candidates": chosen,
            "region_sd": float(np.mean(sds)) if sds else float("nan"),
            "coverage": float(np.mean(covers)) if covers else float("nan"),
            "failed": failed,
        }

    # The same truths and noise keys for every design (common random numbers): the designs'
    # differences are theirs, not the draws'.
    results = [realise(d, np.random.default_rng(seed)) for d in designs]
    designed, random = results[0], results[1:]
    return {
        "designed": designed,
        "random": random,
        "rank": int(sum(r["region_sd"] < designed["region_sd"] for r in random)),
        "num_simulations": num_simulations,
        "k": k,
    }
