"""NUTS in the validation suite: one Dask task per simulation, resumable.

Each task simulates its dataset, fits FSBM to whiten by (the prior where FSBM fails: NUTS
targets the exact posterior whatever it is whitened by), samples with the engine of
:mod:`bayesarm.inference.nuts`, and returns a record: its summaries, its draws and sampler
statistics.
The client writes every record atomically into ``out/tasks`` as it arrives (workers need no
shared filesystem), so an interrupted run, rerun with the same arguments, computes only what is
missing; a run with other settings in the same folder is refused.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np

from bayesarm.analysis.prediction import k_for_level, predict
from bayesarm.errors import DataError, NumericalError
from bayesarm.files import write_atomic
from bayesarm.model.model import Model
from bayesarm.validation.gaussian import LEVELS
from bayesarm.validation.problem import Problem, simulate

__all__ = ["draws_summary", "nuts_task", "run_nuts"]


def _task_path(folder: Path, index: int) -> Path:
    return folder / f"nuts-{index:06d}.npz"


def _record_bytes(record: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **record)
    return buf.getvalue()


def draws_summary(model: Model, belief, theta, held_data, num_rank_draws: int) -> dict:
    """What the suite records of a belief given by draws (NUTS's, a flow's) for one simulation:
    mean and sd, the SBC rank of the truth ``theta`` among ``num_rank_draws`` draws spread
    evenly over them, whether each central interval of :data:`LEVELS` (draws' quantiles) holds
    it, and the held-out coverage per kind (``coverage_<kind>``)."""
    p = theta.shape[0]
    flat = belief.draws.reshape(-1, p)
    thin = flat[np.linspace(0, flat.shape[0] - 1, num_rank_draws).round().astype(int)]
    lo = np.quantile(flat, [0.5 - 0.5 * c for c in LEVELS], axis=0)
    hi = np.quantile(flat, [0.5 + 0.5 * c for c in LEVELS], axis=0)
    ks = np.array([k_for_level(c) for c in LEVELS])
    coverage = {}
    for kind, pred in predict(model, belief, held_data).items():
        err, sd = np.ravel(pred.error), np.ravel(pred.sd)
        coverage[f"coverage_{kind}"] = np.mean(
            np.abs(err)[None, :] <= ks[:, None] * sd[None, :], axis=1
        )
    return {
        "mean": belief.mean,
        "sd": belief.sd,
        "ranks": np.sum(thin < theta, axis=0),
        "inside": (lo <= theta) & (theta <= hi),
        **coverage,
    }


def nuts_task(
    problem: Problem,
    model: Model,
    seed: int,
    index: int,
    options: dict,
    num_rank_draws: int,
) -> dict[str, np.ndarray]:
    """One simulation with NUTS (a Dask task), fitted with ``model``: simulate, whiten by FSBM,
    sample, summarise.

    Returns the record (small arrays). A numerical failure is recorded (``ok`` False,
    ``message``), not raised, so a resumed run does not redo it; any other exception fails the
    task (and the run).
    """
    from bayesarm.compilation import enable_compilation_cache
    from bayesarm.inference.diagnostics import mcmc_diagnostics
    from bayesarm.inference.fsbm import fit_fsbm
    from bayesarm.inference.nuts import fit_nuts

    enable_compilation_cache()
    theta, observed, held = simulate(problem, seed, [index])
    theta = theta[0]
    first = jax.tree_util.tree_map(lambda a: a[0], (observed, held))
    data = model.with_observed(problem.design, first[0])
    held_data = model.with_observed(problem.held_out, first[1])
    record = {"index": index, "theta": theta, "ok": False, "message": ""}
    start = time.perf_counter()
    try:
        try:
            whiten = fit_fsbm(model, data, problem.prior)
        except NumericalError:
            whiten = problem.prior.to_posterior()
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 3), index)
        run = fit_nuts(key, model, data, problem.prior, fsbm=whiten, **options)
        diag = mcmc_diagnostics(run)
        record.update(
            ok=True,
            **draws_summary(model, run, theta, held_data, num_rank_draws),
            rhat_max=diag["rhat_max"],
            ess_bulk_min=diag["ess_bulk_min"],
            divergences=diag["divergences"],
            draws=run.draws,
            **{f"stat_{k}": v for k, v in run.diagnostics["sample_stats"].items()},
        )
    except NumericalError as err:
        record["message"] = str(err)
    record["seconds"] = time.perf_counter() - start
    return {k: np.asarray(v) for k, v in record.items()}


def _load_task(path: Path, p: int, kinds) -> dict:
    with np.load(path) as f:
        rec = {k: f[k] for k in f.files}
    nan = np.full(p, np.nan)
    levels = len(LEVELS)
    rec.setdefault("mean", nan)
    rec.setdefault("sd", nan)
    rec.setdefault("ranks", np.zeros(p, int))
    rec.setdefault("inside", np.zeros((levels, p), bool))
    for kind in kinds:
        rec.setdefault(f"coverage_{kind}", np.full(levels, np.nan))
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
    write_atomic(path, json.dumps(manifest, indent=2).encode())


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Start worker processes inside this: a terminal's Ctrl-C goes to its whole foreground
    process group, and each Dask worker would print its own KeyboardInterrupt traceback. Started
    while SIGINT is ignored, they inherit the ignore through exec (Python and asyncio keep an
    inherited SIG_IGN), so only this process is interrupted, and it closes them. (A Ctrl-C in
    the seconds the workers take to start is lost: press it again.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _quiet_logs() -> None:
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def run_nuts(
    problem: Problem,
    model: Model,
    seed: int,
    indices,
    folder: Path,
    options: dict,
    num_rank_draws: int,
    scheduler: str | None,
    num_workers: int,
    progress: bool,
) -> tuple[dict, int]:
    """Run the missing NUTS tasks on Dask; returns (records, number of tasks computed)."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm.auto import tqdm

    manifest = {
        "problem": problem.fingerprint,
        "normalisation": model.normalisation,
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
            with _workers_ignore_ctrl_c():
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
                    model,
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
                    path = _task_path(folder, int(record["index"]))
                    write_atomic(path, _record_bytes(record))
                    bar.update(1)
        except KeyboardInterrupt:
            # Closing the cluster now logs every nanny's cancelled work as an ERROR with a
            # traceback: not news to a user who pressed Ctrl-C.
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
            with contextlib.suppress(Exception):  # and each worker cancelling its task
                client.run(_quiet_logs, wait=True)
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    p = len(problem.prior.names)
    recs = [_load_task(_task_path(folder, int(i)), p, model.keys) for i in indices]
    # The draws and sampler statistics of every simulation that has them (for posterior.nc);
    # task files of bayesarm < 0.2 and failed simulations have none.
    per_run = [
        {k: r.pop(k) for k in list(r) if k == "draws" or k.startswith("stat_")} for r in recs
    ]
    stacked = {k: np.stack([np.asarray(r[k]) for r in recs]) for k in recs[0] if k != "message"}
    stacked["runs"] = per_run
    stacked["messages"] = [str(r.get("message", "")) for r in recs]
    stacked["ok"] = stacked["ok"].astype(bool)
    stacked["seconds"] = float(np.sum(stacked["seconds"]))
    return stacked, len(todo)
