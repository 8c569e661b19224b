"""Posterior validation by simulation: does a 95 % bound cover 95 %?

For a fixed measurement design (the encoder pairs of the calibration lengths, and held-out pairs)
the suite repeats: draw the parameters ``theta`` (deviations and lambda) from the prior, simulate
the measured lengths from the model with the CORRECT ("gaussian") likelihood, fit every engine
with the likelihood under test, and record where ``theta`` falls in each engine's posterior and
whether new measurements at the held-out pairs fall within its predictive bounds. An engine whose
posterior is right passes every check below up to Monte Carlo noise (simulation-based
calibration, Talts et al. 2018); fitting with the "paper" normalisation is the misspecified case.

Engines: ``fsbm`` (MLE, then eqs. (19)-(20) expanded there: the paper's method), ``laplace-map``
(the same equations at the posterior mode: the usual Laplace approximation) and ``nuts`` (the
exact posterior). Every simulation ``i`` draws from ``fold_in(PRNGKey(seed), i)``, so every
engine sees the same data and a resumed run the same simulations.

Metrics, per engine:

- SBC ranks: the number of ``num_rank_draws`` posterior draws below the truth, per parameter.
  Gaussian engines draw independently; NUTS's draws are thinned evenly over all chains (a
  simulation whose bulk ESS is below the number of rank draws is counted and reported). Their
  ECDF minus the uniform CDF is checked against the simultaneous band of Säilynoja et al. (2022;
  :func:`arviz.stats.ecdf_utils.ecdf_confidence_band`, "optimized"), with the band's level
  ``1 - 0.05 / p`` so that a right engine is flagged for ANY of its p parameters with
  probability <= 5 % (``rank_ecdf_ok``).
- Coverage of central 50/80/90/95 % intervals (Gaussian: ``mean +- z sd``; NUTS: quantiles of the
  draws), with Clopper-Pearson 95 % intervals; per parameter, and pooled over parameters.
- Coverage of the predictive bounds of new LENGTHS at the held-out pairs (bayesarm's bounds,
  ``E l +- k sd`` with ``sd`` of eq. (27), noise included): what a user of the arm relies on.
  Pooled over the held-out pairs; its Clopper-Pearson interval counts each simulation as ONE
  trial (conservative: the lengths of one simulation share the parameter error), as does the
  pooled parameter coverage.
- Against NUTS, per simulation: mean error in NUTS sds and sd ratio; PSIS k-hat of each Gaussian
  as a proposal for the exact posterior.

NUTS simulations are independent Dask tasks (a LocalCluster by default, or a running scheduler);
the client writes each task's result file atomically into ``out/tasks`` as it arrives (workers
need no shared filesystem), so an interrupted run resumes where it stopped. The Gaussian
engines run as one vectorised JAX program over all simulations.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from bayesarm.bounds import gaussian_length_moments, k_for_level, predict
from bayesarm.data import Dataset, LengthData
from bayesarm.errors import DataError, NumericalError, require_x64
from bayesarm.fsbm import fit_fsbm, fsbm_moments
from bayesarm.kinematics import Arm
from bayesarm.laplace import map_fn
from bayesarm.likelihood import NORMALISATIONS, LengthModel, log_likelihood, predicted_lengths
from bayesarm.mle import mle_fn
from bayesarm.priors import Prior

__all__ = [
    "ENGINES",
    "LEVELS",
    "Problem",
    "Validation",
    "clopper_pearson",
    "load_problem",
    "problem_from_dataset",
    "rank_ecdf",
    "simulate",
    "validate",
]

ENGINES = ("fsbm", "laplace-map", "nuts")
GAUSSIAN_ENGINES = ("fsbm", "laplace-map")
LEVELS = (0.5, 0.8, 0.9, 0.95)
#: Evaluation points of the rank ECDF: ``num_rank_draws + 1`` must be a multiple of this.
ECDF_POINTS = 20
_CHUNK = 128


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """A measurement design to validate on: arm, encoder pairs, held-out pairs, prior.

    ``design.length`` and ``held_out.length`` are ignored: simulations replace them.
    """

    name: str
    arm: Arm
    design: LengthData
    held_out: LengthData
    prior: Prior

    @functools.cached_property
    def fingerprint(self) -> str:
        """A digest of everything that defines the simulations (to refuse mixing runs)."""
        h = hashlib.sha256()
        arm = self.arm
        for part in (
            arm.nominal,
            arm.tool,
            np.asarray(self.design.angles_a),
            np.asarray(self.design.angles_b),
            np.asarray(self.held_out.angles_a),
            np.asarray(self.held_out.angles_b),
            self.prior.mean,
            self.prior.cov,
        ):
            h.update(np.ascontiguousarray(part, dtype=np.float64).tobytes())
        h.update(repr((arm.free, arm.convention, self.prior.names)).encode())
        return h.hexdigest()[:16]


def problem_from_dataset(dataset: Dataset, name: str | None = None) -> Problem:
    """The design of a dataset: its calibration pairs, its verification pairs held out, and the
    prior declared with it."""
    from bayesarm.pipeline import prior_for

    if dataset.has_points:
        kind = "points and lengths" if dataset.has_lengths else "points only"
        raise DataError(
            f"{dataset.source}: validation simulates artifact length designs; this dataset has "
            f"{kind} (the point model is checked against simulated truth in the tests, not "
            "by SBC)"
        )
    return Problem(
        name=name or dataset.name,
        arm=dataset.arm,
        design=dataset.lengths("calibration"),
        held_out=dataset.lengths("verification"),
        prior=prior_for(dataset),
    )


def load_problem(spec: str) -> Problem:
    """``"paper"`` (Table VII's readings), ``"six-dof"`` (the bundled UR5-like design) or the
    path of a dataset folder."""
    from bayesarm.datasets import BUNDLED, load_dataset

    if spec in BUNDLED:
        return problem_from_dataset(load_dataset(BUNDLED[spec]), spec)
    if not Path(spec).exists():
        raise DataError(
            f"--arm {spec!r}: expected {', '.join(BUNDLED)} or the path of a dataset folder"
        )
    return problem_from_dataset(load_dataset(spec))


# --------------------------------------------------------------------------------------------
# Simulation


@functools.lru_cache(maxsize=8)
def _simulate_fn(problem: Problem):
    arm, design, held = problem.arm, problem.design, problem.held_out
    mean = jnp.asarray(problem.prior.mean)
    chol = jnp.asarray(np.linalg.cholesky(problem.prior.cov))
    p = arm.num_free

    def one(key):
        k_theta, k_design, k_held = jax.random.split(key, 3)
        theta = mean + chol @ jax.random.normal(k_theta, mean.shape)
        sigma = jnp.exp(theta[p])
        exact = predicted_lengths(theta[:p], arm, design)
        exact_held = predicted_lengths(theta[:p], arm, held)
        noise = jax.random.normal(k_design, exact.shape)
        noise_held = jax.random.normal(k_held, exact_held.shape)
        return theta, exact + sigma * noise, exact_held + sigma * noise_held

    return jax.jit(jax.vmap(one))


def simulate(problem: Problem, seed: int, indices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(theta (N, p+1), lengths (N, m), held_out_lengths (N, h))`` of simulations ``indices``:
    ``theta`` from the prior, measured lengths from the Gaussian model with sd ``exp(lambda)``."""
    require_x64()
    base = jax.random.PRNGKey(seed)
    keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(indices, dtype=jnp.uint32))
    return tuple(np.asarray(v) for v in _simulate_fn(problem)(keys))


# --------------------------------------------------------------------------------------------
# The Gaussian engines, vectorised


@functools.lru_cache(maxsize=8)
def _gaussian_fits_fn(problem: Problem, normalisation: str, engines=GAUSSIAN_ENGINES):
    """``lengths (N, m) -> {engine: (mean, cov, ok)}`` for fsbm and/or laplace-map, jitted
    (laplace-map starts from FSBM, which is always computed)."""
    arm, design = problem.arm, problem.design
    prior_mean = jnp.asarray(problem.prior.mean)
    prior_precision = jnp.asarray(problem.prior.precision)
    scale = jnp.asarray(problem.prior.sd[:-1])
    mle, mode = mle_fn(arm, normalisation), map_fn(arm, normalisation)

    def one(lengths):
        data = design._replace(length=lengths)
        x, g, h, ok_mle = mle(data, scale)
        mean, cov, pd = fsbm_moments(g, h, x, prior_mean, prior_precision)
        ok_fsbm = ok_mle & pd
        if "laplace-map" not in engines:
            return {"fsbm": (mean, cov, ok_fsbm)}
        # Laplace starts at and whitens by FSBM's result (the prior's where FSBM failed).
        start = jnp.where(ok_fsbm, mean, prior_mean)
        whiten = jnp.linalg.cholesky(jnp.where(ok_fsbm, cov, jnp.asarray(problem.prior.cov)))
        xm, gm, hm, ok_map = mode(data, prior_mean, prior_precision, start, whiten)
        mean_l, cov_l, pd_l = fsbm_moments(gm, hm, xm, prior_mean, prior_precision)
        return {
            "fsbm": (mean, cov, ok_fsbm),
            "laplace-map": (mean_l, cov_l, ok_map & pd_l),
        }

    return jax.jit(jax.vmap(one))


@functools.lru_cache(maxsize=8)
def _gaussian_metrics_fn(problem: Problem, num_rank_draws: int):
    """Ranks, interval hits and held-out length coverage of Gaussian beliefs, jitted."""
    arm, held = problem.arm, problem.held_out
    ks = jnp.asarray([k_for_level(c) for c in LEVELS])
    p1 = problem.prior.mean.shape[0]

    def one(key, theta, held_lengths, mean, cov):
        chol = jnp.linalg.cholesky(cov)
        draws = mean + jax.random.normal(key, (num_rank_draws, p1)) @ chol.T
        ranks = jnp.sum(draws < theta, axis=0)
        sd = jnp.sqrt(jnp.diag(cov))
        inside = jnp.abs(theta - mean)[None, :] <= ks[:, None] * sd[None, :]
        length, s1, s2, s3 = gaussian_length_moments(mean, cov, arm, held)
        total = jnp.sqrt(s1**2 + s2 + s3)
        covered = jnp.abs(held_lengths - length)[None, :] <= ks[:, None] * total[None, :]
        return ranks, inside, covered.mean(axis=1)

    return jax.jit(jax.vmap(one))


@functools.lru_cache(maxsize=8)
def _log_weights_fn(problem: Problem, normalisation: str, num_draws: int):
    """Importance log weights ``log p(x | data) - log N(x; mean, cov)`` (up to constants) of
    ``num_draws`` draws from each Gaussian: PSIS k-hat's input, jitted."""
    arm, design, prior = problem.arm, problem.design, problem.prior
    prior_mean = jnp.asarray(prior.mean)
    prior_root = jnp.asarray(np.linalg.cholesky(prior.precision))  # P = R R^T

    def log_posterior(x, data):
        r = prior_root.T @ (x - prior_mean)
        return log_likelihood(x, arm, data, normalisation) - 0.5 * r @ r

    def one(key, lengths, mean, cov):
        z = jax.random.normal(key, (num_draws, mean.shape[0]))
        x = mean + z @ jnp.linalg.cholesky(cov).T
        log_p = jax.vmap(log_posterior, in_axes=(0, None))(x, design._replace(length=lengths))
        return log_p + 0.5 * jnp.sum(z * z, axis=1)

    return jax.jit(jax.vmap(one))


def _chunked(fn, *arrays):
    """``fn`` over the leading axis in chunks of one size (padded), so it compiles once."""
    n = arrays[0].shape[0]
    chunk = min(_CHUNK, n)
    outs = []
    for start in range(0, n, chunk):
        part = [a[start : start + chunk] for a in arrays]
        pad = chunk - part[0].shape[0]
        if pad:
            part = [np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) for a in part]
        out = jax.tree_util.tree_map(np.asarray, fn(*part))
        outs.append(jax.tree_util.tree_map(lambda v, k=chunk - pad: v[:k], out))
    return jax.tree_util.tree_map(lambda *v: np.concatenate(v), *outs)


def _rank_keys(seed: int, indices, salt: int):
    base = jax.random.fold_in(jax.random.PRNGKey(seed), salt)
    return np.asarray(jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(indices)))


def _run_gaussian(problem, normalisation, seed, indices, sims, num_rank_draws, khat, engines):
    """Records of the Gaussian engines, one row per simulation. ``khat = (num_simulations,
    num_draws)``: PSIS k-hat on the first simulations only (it costs ~25 ms per simulation and
    1000 draws on the paper arm, where a fit costs ~10 ms); NaN for the others."""
    from bayesarm.comparison import khat_from_log_weights

    start = time.perf_counter()
    theta, lengths, held = sims
    fits = _chunked(_gaussian_fits_fn(problem, normalisation, engines), lengths)
    seconds_fit = time.perf_counter() - start
    metrics = _gaussian_metrics_fn(problem, num_rank_draws)
    num_khat = min(khat[0], len(indices))
    records = {}
    for salt, engine in enumerate(GAUSSIAN_ENGINES, start=1):
        if engine not in engines:
            continue
        t0 = time.perf_counter()
        mean, cov, ok = fits[engine]
        safe_cov = np.where(ok[:, None, None], cov, problem.prior.cov)
        safe_mean = np.where(ok[:, None], mean, problem.prior.mean)
        keys = _rank_keys(seed, indices, salt)
        ranks, inside, covered = _chunked(metrics, keys, theta, held, safe_mean, safe_cov)
        khats = np.full(len(indices), np.nan)
        if num_khat:
            is_keys = _rank_keys(seed, indices[:num_khat], salt + 100)
            log_w = _chunked(
                _log_weights_fn(problem, normalisation, khat[1]),
                is_keys,
                lengths[:num_khat],
                safe_mean[:num_khat],
                safe_cov[:num_khat],
            )
            khats[:num_khat] = [khat_from_log_weights(w) for w in log_w]
        records[engine] = {
            "index": np.asarray(indices),
            "ok": ok.astype(bool),
            "theta": theta,
            "mean": mean,
            "sd": np.sqrt(np.diagonal(cov, axis1=1, axis2=2)),
            "ranks": ranks,
            "inside": inside,
            "length_coverage": covered,
            "khat": khats,
            "seconds": seconds_fit + time.perf_counter() - t0,
            "seconds_shared_fit": seconds_fit,
        }
    return records


# --------------------------------------------------------------------------------------------
# NUTS, one Dask task per simulation

_WORKER_PROBLEMS: dict[str, Problem] = {}


def _task_path(folder: Path, index: int) -> Path:
    return folder / f"nuts-{index:06d}.npz"


def _save_npz(path: Path, **arrays) -> None:
    """Atomically: a reader (or a resumed run) sees the whole file or none."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def nuts_task(
    problem: Problem,
    normalisation: str,
    seed: int,
    index: int,
    options: dict,
    num_rank_draws: int,
) -> dict[str, np.ndarray]:
    """One simulation with NUTS (a Dask task): simulate, whiten by FSBM (:func:`fit_fsbm`, the
    prior where it fails), sample, summarise.

    Returns the record (small arrays); the client writes it, so workers need no shared
    filesystem. A numerical failure is recorded (``ok`` False, ``message``), not raised, so a
    resumed run does not redo it; any other exception fails the task (and the run).
    """
    from bayesarm.compilation import enable_compilation_cache
    from bayesarm.diagnostics import mcmc_diagnostics
    from bayesarm.nuts import fit_nuts

    enable_compilation_cache()
    # One Problem object per worker and fingerprint: compiled functions are cached by identity.
    problem = _WORKER_PROBLEMS.setdefault(problem.fingerprint, problem)
    theta, lengths, held = (v[0] for v in simulate(problem, seed, [index]))
    p1 = theta.shape[0]
    record = {"index": index, "theta": theta, "ok": False, "message": ""}
    start = time.perf_counter()
    try:
        model = LengthModel(
            problem.arm, problem.design._replace(length=jnp.asarray(lengths)), normalisation
        )
        try:
            whiten = fit_fsbm(model, problem.prior)
        except NumericalError:  # NUTS targets the exact posterior whatever it is whitened by
            whiten = problem.prior.to_posterior()
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 3), index)
        run = fit_nuts(key, model, problem.prior, fsbm=whiten, **options)
        diag = mcmc_diagnostics(run)
        flat = run.draws.reshape(-1, p1)
        thin = flat[np.linspace(0, flat.shape[0] - 1, num_rank_draws).round().astype(int)]
        lo = np.quantile(flat, [0.5 - 0.5 * c for c in LEVELS], axis=0)
        hi = np.quantile(flat, [0.5 + 0.5 * c for c in LEVELS], axis=0)
        pred = predict(problem.arm, run, problem.held_out._replace(length=jnp.asarray(held)))
        ks = np.array([k_for_level(c) for c in LEVELS])
        covered = np.abs(pred.error)[None, :] <= ks[:, None] * pred.sd[None, :]
        record.update(
            ok=True,
            mean=run.mean,
            sd=run.sd,
            ranks=np.sum(thin < theta, axis=0),
            inside=(lo <= theta) & (theta <= hi),
            length_coverage=covered.mean(axis=1),
            rhat_max=diag["rhat_max"],
            ess_bulk_min=diag["ess_bulk_min"],
            divergences=diag["divergences"],
        )
    except NumericalError as err:
        record["message"] = str(err)
    record["seconds"] = time.perf_counter() - start
    return {k: np.asarray(v) for k, v in record.items()}


def _load_task(path: Path, p1: int) -> dict:
    with np.load(path) as f:
        rec = {k: f[k] for k in f.files}
    nan = np.full(p1, np.nan)
    levels = len(LEVELS)
    rec.setdefault("mean", nan)
    rec.setdefault("sd", nan)
    rec.setdefault("ranks", np.zeros(p1, int))
    rec.setdefault("inside", np.zeros((levels, p1), bool))
    rec.setdefault("length_coverage", np.full(levels, np.nan))
    for key in ("rhat_max", "ess_bulk_min", "divergences"):
        rec.setdefault(key, np.nan)
    return rec


def _run_manifest(folder: Path, manifest: dict) -> None:
    """Refuse to mix task files of different runs in one folder."""
    path = folder / "run.json"
    if path.exists():
        old = json.loads(path.read_text())
        if old != manifest:
            diff = sorted(k for k in manifest if old.get(k) != manifest[k])
            raise DataError(
                f"{folder} holds NUTS results of a different run (differs in "
                f"{', '.join(diff)}); choose another --out or remove it"
            )
        return
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".run.json.", dir=folder)
    with os.fdopen(fd, "w") as fh:
        json.dump(manifest, fh, indent=2)
    os.replace(tmp, path)


def _run_nuts(
    problem,
    normalisation,
    seed,
    indices,
    folder: Path,
    options,
    num_rank_draws,
    scheduler,
    num_workers,
    progress,
) -> tuple[dict, int]:
    """Run the missing NUTS tasks on Dask; returns (records, number of tasks computed)."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm.auto import tqdm

    manifest = {
        "problem": problem.fingerprint,
        "normalisation": normalisation,
        "seed": int(seed),
        "num_rank_draws": int(num_rank_draws),
        "nuts": {k: options[k] for k in sorted(options)},
    }
    _run_manifest(folder, manifest)
    for stale in folder.glob(".nuts-*.tmp"):  # left by a run killed while writing
        stale.unlink(missing_ok=True)
    todo = [int(i) for i in indices if not _task_path(folder, int(i)).exists()]
    if todo:
        cluster = None
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except OSError as err:
                raise DataError(f"cannot reach the Dask scheduler at {scheduler}: {err}") from None
        else:
            cluster = LocalCluster(
                n_workers=num_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",
            )
            client = Client(cluster)
        try:
            problem_future = client.scatter(problem, broadcast=True)
            futures = [
                client.submit(
                    nuts_task,
                    problem_future,
                    normalisation,
                    seed,
                    i,
                    options,
                    num_rank_draws,
                    key=f"bayesarm-nuts-{problem.fingerprint}-{seed}-{i}",
                    pure=False,
                )
                for i in todo
            ]
            with tqdm(
                total=len(indices),
                initial=len(indices) - len(todo),
                desc="NUTS simulations",
                unit="sim",
                disable=not progress,
                file=sys.stderr,
            ) as bar:
                for future in as_completed(futures):
                    record = future.result()
                    _save_npz(_task_path(folder, int(record["index"])), **record)
                    bar.update(1)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    p1 = len(problem.prior.names)
    recs = [_load_task(_task_path(folder, int(i)), p1) for i in indices]
    stacked = {k: np.stack([np.asarray(r[k]) for r in recs]) for k in recs[0] if k != "message"}
    stacked["messages"] = [str(r.get("message", "")) for r in recs]
    stacked["ok"] = stacked["ok"].astype(bool)
    stacked["seconds"] = float(np.sum(stacked["seconds"]))
    return stacked, len(todo)


# --------------------------------------------------------------------------------------------
# Summaries


def clopper_pearson(successes, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for a proportion (``successes`` may be fractional: pooled)."""
    a = 1.0 - level
    x, n = float(successes), int(trials)
    lo = 0.0 if x <= 0 else float(scipy.stats.beta.ppf(a / 2, x, n - x + 1))
    hi = 1.0 if x >= n else float(scipy.stats.beta.ppf(1 - a / 2, x + 1, n - x))
    return lo, hi


def _coverage_entry(fraction: float, trials: int) -> dict:
    lo, hi = clopper_pearson(fraction * trials, trials)
    return {"value": float(fraction), "lo": lo, "hi": hi}


@functools.lru_cache(maxsize=32)
def _ecdf_band(num_simulations: int, prob: float) -> tuple[np.ndarray, np.ndarray]:
    from bayesarm._arviz import ecdf_confidence_band

    z = np.arange(1, ECDF_POINTS) / ECDF_POINTS
    lo, hi = ecdf_confidence_band(num_simulations, z, z, prob=prob, method="optimized")
    return np.asarray(lo), np.asarray(hi)


def rank_ecdf(ranks, num_rank_draws: int, *, prob: float = 0.95) -> dict:
    """ECDF of SBC ranks at ``k / ECDF_POINTS`` against the simultaneous band at ``prob``.

    ``ranks`` (N, p) in ``0 .. num_rank_draws``. Returns ``z``, ``ecdf`` (p, K), ``lower``,
    ``upper`` (K,) and ``ok`` (p,): the ECDF stays within the band at every point.
    """
    ranks = np.asarray(ranks)
    n_values = num_rank_draws + 1
    if n_values % ECDF_POINTS:
        raise DataError(f"num_rank_draws + 1 must be a multiple of {ECDF_POINTS}, got {n_values}")
    z = np.arange(1, ECDF_POINTS) / ECDF_POINTS
    u = (ranks + 0.5) / n_values
    ecdf = np.mean(u[:, :, None] <= z[None, None, :], axis=0)
    lower, upper = _ecdf_band(ranks.shape[0], prob)
    ok = np.all((ecdf >= lower - 1e-12) & (ecdf <= upper + 1e-12), axis=1)
    return {"z": z, "ecdf": ecdf, "lower": lower, "upper": upper, "ok": ok}


def _summarise(rec: dict, names, num_rank_draws: int, reference=None) -> dict:
    ok = rec["ok"]
    n_total, n = int(ok.size), int(ok.sum())
    p1 = len(names)
    out: dict = {
        "num_simulations": n_total,
        "num_failed": n_total - n,
        "seconds": float(rec["seconds"]),
        "problems": [],
    }
    if "seconds_shared_fit" in rec:
        # The Gaussian engines are fitted by one program: its time is in each engine's seconds.
        out["seconds_shared_fit"] = float(rec["seconds_shared_fit"])
    if n_total - n:
        reasons = sorted({m for m in rec.get("messages", []) if m})
        why = f" ({'; '.join(reasons[:3])})" if reasons else ""
        out["problems"].append(
            f"{n_total - n} of {n_total} simulations failed (non-convergence or a non-positive-"
            f"definite curvature){why}; the metrics below exclude them, which can bias them"
        )
    if n < 2:
        out["problems"].append("fewer than two successful simulations: nothing to summarise")
        out["calibrated"] = False
        return out
    inside, cov_len = rec["inside"][ok], rec["length_coverage"][ok]
    coverage = {"parameters": {}, "lengths": {}, "per_parameter": {name: {} for name in names}}
    for j, level in enumerate(LEVELS):
        key = f"{level:g}"
        coverage["parameters"][key] = _coverage_entry(float(inside[:, j, :].mean()), n)
        coverage["lengths"][key] = _coverage_entry(float(cov_len[:, j].mean()), n)
        for i, name in enumerate(names):
            coverage["per_parameter"][name][key] = _coverage_entry(float(inside[:, j, i].mean()), n)
    out["coverage"] = coverage
    # Where the truth sits, in posterior sds: 0 +- se for a calibrated engine; the sign and size
    # of a bias the rank test may not yet resolve.
    z = (rec["theta"][ok] - rec["mean"][ok]) / rec["sd"][ok]
    out["truth_z"] = {
        name: {"mean": float(np.mean(z[:, i])), "se": float(np.std(z[:, i], ddof=1) / np.sqrt(n))}
        for i, name in enumerate(names)
    }
    ecdf = rank_ecdf(rec["ranks"][ok], num_rank_draws, prob=1.0 - 0.05 / p1)
    out["rank_ecdf_ok"] = dict(zip(names, map(bool, ecdf["ok"]), strict=True))
    out["rank_ecdf_band_level"] = 1.0 - 0.05 / p1
    for name, good in out["rank_ecdf_ok"].items():
        if not good:
            out["problems"].append(f"{name}: SBC ranks are not uniform (ECDF leaves the band)")
    for kind in ("parameters", "lengths"):
        bad = [k for k, v in coverage[kind].items() if not v["lo"] <= float(k) <= v["hi"]]
        if bad:
            vals = ", ".join(f"{100 * coverage[kind][k]['value']:.1f} % at {k}" for k in bad)
            out["problems"].append(f"{kind}: coverage differs from nominal ({vals})")
    if "khat" in rec and np.any(np.isfinite(rec["khat"][ok])):
        k = rec["khat"][ok]
        k = k[~np.isnan(k)]
        out["psis_khat"] = {
            "num_simulations": int(k.size),
            "median": float(np.median(k)),
            "p90": float(np.quantile(k, 0.9)),
            "max": float(np.max(k)),
            "fraction_above_0.5": float(np.mean(k > 0.5)),
            "fraction_above_0.7": float(np.mean(k > 0.7)),
        }
    if "rhat_max" in rec:
        rhat, ess, div = rec["rhat_max"][ok], rec["ess_bulk_min"][ok], rec["divergences"][ok]
        out["sampler"] = {
            "rhat_max": float(np.max(rhat)),
            "simulations_rhat_above_1.01": int(np.sum(rhat > 1.01)),
            "ess_bulk_min": float(np.min(ess)),
            "simulations_ess_below_rank_draws": int(np.sum(ess < num_rank_draws)),
            "simulations_with_divergences": int(np.sum(div > 0)),
            "divergences": int(np.sum(div)),
        }
        if out["sampler"]["simulations_with_divergences"]:
            out["problems"].append(
                f"{out['sampler']['simulations_with_divergences']} simulations had divergences"
            )
    if reference is not None:
        both = ok & reference["ok"]
        if both.sum() >= 1:
            z = (rec["mean"][both] - reference["mean"][both]) / reference["sd"][both]
            r = rec["sd"][both] / reference["sd"][both]

            def stats(v):
                return {
                    "mean": float(np.mean(v)),
                    "mean_abs": float(np.mean(np.abs(v))),
                    "median": float(np.median(v)),
                    "p05": float(np.quantile(v, 0.05)),
                    "p95": float(np.quantile(v, 0.95)),
                }

            out["vs_nuts"] = {
                "num_simulations": int(both.sum()),
                "z_error": {nm: stats(z[:, i]) for i, nm in enumerate(names)},
                "sd_ratio": {nm: stats(r[:, i]) for i, nm in enumerate(names)},
            }
    out["calibrated"] = not out["problems"]
    return out


# --------------------------------------------------------------------------------------------
# The run


@dataclasses.dataclass(frozen=True, eq=False)
class Validation:
    """A validation run: the summary (what validation.json holds) and the per-simulation
    records of every engine (``ranks``, ``inside``, ``length_coverage``, ``mean``, ``sd``...)."""

    problem: Problem
    summary: dict
    records: dict

    @property
    def num_rank_draws(self) -> int:
        return self.summary["num_rank_draws"]

    @property
    def calibrated(self) -> dict[str, bool]:
        return {e: s["calibrated"] for e, s in self.summary["engines"].items()}


def validate(
    problem: Problem,
    *,
    engines: Sequence[str] = ("fsbm", "laplace-map"),
    num_simulations: int = 200,
    normalisation: str = "gaussian",
    seed: int = 0,
    num_rank_draws: int = 99,
    num_khat_simulations: int = 200,
    num_khat_draws: int = 1000,
    out: str | Path | None = None,
    scheduler: str | None = None,
    num_workers: int = 2,
    num_chains: int = 2,
    num_warmup: int = 500,
    num_samples: int = 500,
    progress: bool = False,
) -> Validation:
    """Simulate ``num_simulations`` datasets of ``problem`` and validate ``engines`` on them.

    Parameters
    ----------
    problem : Problem
        :func:`load_problem` (``"paper"``, ``"six-dof"``, a dataset folder) or
        :func:`problem_from_dataset`.
    engines : sequence of {"fsbm", "laplace-map", "nuts"}
    normalisation : {"gaussian", "paper"}
        The likelihood the engines FIT with; data are always simulated from the Gaussian
        model, so "paper" is the misspecified case.
    num_rank_draws : int
        Posterior draws per simulation for the SBC ranks; ``num_rank_draws + 1`` must be a
        multiple of 20.
    num_khat_simulations, num_khat_draws : int
        PSIS k-hat of the Gaussian engines on the first ``num_khat_simulations`` simulations,
        from ``num_khat_draws`` draws each (0 switches it off).
    out : path, optional
        Required with ``"nuts"``: its per-simulation results go to ``out/tasks`` (resumable).
    scheduler : str, optional
        Address of a running Dask scheduler; by default a LocalCluster of ``num_workers``
        processes is started for the NUTS tasks and closed after.
    num_chains, num_warmup, num_samples : int
        NUTS per simulation.
    """
    require_x64()
    engines = tuple(dict.fromkeys(engines))
    unknown = [e for e in engines if e not in ENGINES]
    if unknown or not engines:
        raise DataError(f"unknown engine(s) {unknown}: expected some of {', '.join(ENGINES)}")
    if normalisation not in NORMALISATIONS:
        raise DataError(f"unknown likelihood {normalisation!r}: expected {NORMALISATIONS}")
    if int(num_simulations) != num_simulations or num_simulations < 2:
        raise DataError(f"num_simulations must be an integer >= 2, got {num_simulations}")
    if (num_rank_draws + 1) % ECDF_POINTS:
        raise DataError(
            f"num_rank_draws + 1 must be a multiple of {ECDF_POINTS} (e.g. 99, 199), got "
            f"{num_rank_draws}"
        )
    if "nuts" in engines and out is None:
        raise DataError("validating NUTS needs an output folder (its per-simulation results)")
    start = time.perf_counter()
    indices = np.arange(int(num_simulations))
    sims = simulate(problem, seed, indices)
    records = {}
    if any(e in GAUSSIAN_ENGINES for e in engines):
        gauss = _run_gaussian(
            problem,
            normalisation,
            seed,
            indices,
            sims,
            num_rank_draws,
            (int(num_khat_simulations), int(num_khat_draws)),
            tuple(e for e in GAUSSIAN_ENGINES if e in engines),
        )
        records.update(gauss)
    computed = 0
    if "nuts" in engines:
        options = dict(num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples)
        records["nuts"], computed = _run_nuts(
            problem,
            normalisation,
            seed,
            indices,
            Path(out) / "tasks",
            options,
            num_rank_draws,
            scheduler,
            num_workers,
            progress,
        )
    names = problem.prior.names
    reference = records.get("nuts")
    summary = {
        "problem": {
            "name": problem.name,
            "fingerprint": problem.fingerprint,
            "joints": problem.arm.num_joints,
            "free": list(problem.arm.free),
            "num_lengths": problem.design.num_lengths,
            "num_held_out": problem.held_out.num_lengths,
        },
        "likelihood_simulated": "gaussian",
        "likelihood_fitted": normalisation,
        "misspecified": normalisation != "gaussian",
        "num_simulations": int(num_simulations),
        "seed": int(seed),
        "num_rank_draws": int(num_rank_draws),
        "levels": list(LEVELS),
        "engines": {
            e: _summarise(
                records[e],
                names,
                num_rank_draws,
                reference if e != "nuts" else None,
            )
            for e in engines
        },
        "nuts_tasks_computed": computed,
        "seconds": time.perf_counter() - start,
    }
    return Validation(problem, summary, records)
