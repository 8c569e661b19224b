"""A sampler's draws as an ArviZ InferenceData file (``posterior.nc``), and back.

:func:`to_inference_data` builds the groups ArviZ expects from a :class:`~bayesarm.Posterior`
with draws: ``posterior`` (one variable per parameter, SI units), ``sample_stats`` (ArviZ's
names: ``diverging``, ``tree_depth``, ``energy``, ``step_size``, ``n_steps``,
``acceptance_rate``, ``lp``), and, given the model and its data, ``log_likelihood`` (the
model's own pointwise log-likelihood at every draw, one variable per kind of measurement:
``lengths`` over dimension ``length``, ``points`` over ``point`` x ``coordinate``; its sum over
the observations is the log-likelihood every engine uses) and ``observed_data`` (the same
names and coordinates, m); given the prior, ``prior`` (as many draws from it, seeded). The
measurement coordinates are names: ``c3:1-2`` is the length between holes 1 and 2 in
configuration 3, ``p17`` is point 17.

The file is netCDF-4 (h5netcdf), readable by ArviZ 0.x (``az.from_netcdf``), ArviZ 1.x and
xarray (``xr.open_datatree``); :func:`load_draws` reads it back into a Posterior, with its
parameter blocks when bayesarm wrote it (their layout is kept in the attributes of the
``posterior`` group).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm import _arviz
from bayesarm.compilation import MANY, model_program
from bayesarm.errors import DataError, check_seed, expect
from bayesarm.model.layout import Block, Layout
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = [
    "SAMPLE_STATS",
    "draws_file",
    "load_draws",
    "pointwise_log_likelihood_fn",
    "simulations_file",
    "to_inference_data",
]

#: bayesarm's names of the sampler statistics -> ArviZ's.
SAMPLE_STATS = {
    "diverging": "diverging",
    "tree_depth": "tree_depth",
    "energy": "energy",
    "step_size": "step_size",
    "num_steps": "n_steps",
    "accept_prob": "acceptance_rate",
    "lp": "lp",
}
#: Sampler settings kept in the file's attributes.
_SETTINGS = (
    "num_chains",
    "num_warmup",
    "num_samples",
    "dense_mass",
    "max_tree_depth",
    "target_accept_prob",
    "seconds",
)


def _pointwise_over_draws(model):
    return jax.vmap(model.pointwise_log_likelihood, in_axes=(0, None))


def pointwise_log_likelihood_fn(model):
    """``(draws (n, p), data) -> {kind: pointwise log-likelihood of every draw}``, compiled
    for many evaluations (every draw)."""
    return model_program(_pointwise_over_draws, model, calls=MANY)


def to_inference_data(posterior: Posterior, *, model=None, data=None, prior=None, seed: int = 0):
    """ArviZ InferenceData (ArviZ 0.x) or DataTree (1.x) of a Posterior with draws; see the
    module's description for the groups. ``model`` and ``data`` (``{kind: data}``) add
    ``log_likelihood`` and ``observed_data``; ``prior`` (a :class:`~bayesarm.Prior`) adds
    ``prior``."""
    expect(posterior, Posterior, "to_inference_data: posterior", "fit_nuts's result")
    if posterior.draws is None:
        raise DataError(f"{posterior.engine} result has no draws to write")
    if model is not None:
        expect(model, Model, "to_inference_data: model", "the Model the draws are from")
    if prior is not None:
        expect(prior, Prior, "to_inference_data: prior", "the Prior the draws are from")
    seed = check_seed(seed)
    draws = posterior.draws
    chains, num, p = draws.shape
    groups = {"posterior": {n: draws[..., i] for i, n in enumerate(posterior.names)}}
    dims, coords = {}, {}
    stats = posterior.diagnostics.get("sample_stats")
    if stats:
        groups["sample_stats"] = {
            SAMPLE_STATS[k]: np.asarray(v) for k, v in stats.items() if k in SAMPLE_STATS
        }
    if model is not None and data is not None:
        data = model.check_data(data)
        flat = jnp.asarray(draws.reshape(-1, p))
        pointwise = pointwise_log_likelihood_fn(model)(flat, data)
        groups["log_likelihood"], groups["observed_data"] = {}, {}
        ll_dims = {}
        for term in model.terms:
            values = term.kind.flat(pointwise[term.key])
            groups["log_likelihood"][term.key] = values.reshape(chains, num, *values.shape[1:])
            groups["observed_data"][term.key] = term.kind.flat(term.kind.observed(data[term.key]))
            per_value = [term.kind.dim] + (["coordinate"] if len(term.kind.components) > 1 else [])
            dims[term.key] = per_value
            coords[term.kind.dim] = term.kind.ids(data[term.key])
            if len(term.kind.components) > 1:
                coords["coordinate"] = list(term.kind.components)
            units = term.pointwise_units(data[term.key])
            if units is not None:  # units other than the values (a configuration)
                ll_dims[term.key] = [units[0]]
                coords[units[0]] = units[1]
        if ll_dims:
            groups, dims = _split_dims(groups, dims, ll_dims)
    if prior is not None:
        rng = np.random.default_rng(seed)
        chol = np.linalg.cholesky(prior.cov)
        x = prior.mean + rng.standard_normal((chains, num, p)) @ chol.T
        groups["prior"] = {n: x[..., i] for i, n in enumerate(prior.names)}
    attrs = _attrs(posterior.names, posterior.layout, posterior.engine, posterior.diagnostics)
    attrs["normalisation"] = posterior.normalisation or ""
    if model is not None:
        attrs["model"] = json.dumps(model.describe())
    return _arviz.from_groups(groups, coords=coords, dims=dims, attrs=attrs)


def _split_dims(groups: dict, dims: dict, ll_dims: dict) -> tuple[dict, dict]:
    """Rename the log-likelihood variables whose units are not the measured values (the seating
    model's configurations): a variable has one set of dims in every group, so they are named
    ``{kind}_{unit}`` (``log_likelihood/lengths_configuration``)."""
    for key, ll_dim in ll_dims.items():
        name = f"{key}_{ll_dim[0]}"
        groups["log_likelihood"][name] = groups["log_likelihood"].pop(key)
        dims[name] = ll_dim
    return groups, dims


def _attrs(names, layout: Layout, engine: str, diagnostics) -> dict:
    return {
        "inference_library": "bayesarm",
        "engine": engine,
        "parameter_names": json.dumps(list(names)),
        "layout": json.dumps(
            [[b.name, list(b.names), b.kind, list(b.units)] for b in layout.blocks]
        ),
        "sampler": json.dumps({k: diagnostics[k] for k in _SETTINGS if k in diagnostics}),
    }


def _file_bytes(idata) -> bytes:
    with tempfile.TemporaryDirectory(prefix="bayesarm-draws-") as tmp:
        path = Path(tmp) / "posterior.nc"
        _arviz.write_netcdf(idata, path)
        return path.read_bytes()


def draws_file(posterior: Posterior, **kwargs) -> bytes:
    """The netCDF file of :func:`to_inference_data` as bytes (to be written with the other results
    in one step)."""
    return _file_bytes(to_inference_data(posterior, **kwargs))


def simulations_file(names, layout: Layout, index, theta, runs) -> bytes:
    """The NUTS draws of a validation run's simulations as one InferenceData netCDF file: every
    variable of ``posterior`` and ``sample_stats`` has a ``simulation`` dimension after
    ``(chain, draw)``, and ``constant_data`` holds each simulation's true parameters (the prior
    draw its data were simulated from). Simulations without draws (failed) are left out; the
    ``simulation`` coordinate is their index in the run. No ``log_likelihood``: every simulation
    has its own data, and 200 paper simulations would need 700 MB for it."""
    keep = [i for i, run in enumerate(runs) if "draws" in run]
    draws = np.stack([runs[i]["draws"] for i in keep], axis=-2)  # (chain, draw, sim, p)
    groups = {
        "posterior": {n: draws[..., j] for j, n in enumerate(names)},
        "constant_data": {f"true_{n}": np.asarray(theta)[keep, j] for j, n in enumerate(names)},
    }
    stats = {k[5:] for k in runs[keep[0]] if k.startswith("stat_")} & set(SAMPLE_STATS)
    groups["sample_stats"] = {
        SAMPLE_STATS[k]: np.stack([runs[i][f"stat_{k}"] for i in keep], axis=-1) for k in stats
    }
    dims = {n: ["simulation"] for group in groups.values() for n in group}
    coords = {"simulation": np.asarray(index)[keep].astype(int)}
    attrs = _attrs(names, layout, "nuts", {})
    idata = _arviz.from_groups(groups, coords=coords, dims=dims, attrs=attrs)
    return _file_bytes(idata)


def load_draws(path, simulation: int | None = None) -> Posterior:
    """A Posterior with the draws of an InferenceData netCDF file (``posterior.nc`` of
    ``bayesarm compare``, or any file whose ``posterior`` group has scalar variables over
    ``(chain, draw)``); from the file of a validation run (``bayesarm validate --engines nuts``),
    the draws of one ``simulation`` (its index in the run).

    Raises
    ------
    DataError
        If the file is missing, not an InferenceData netCDF file, or has no such draws.
    """
    expect(path, (str, os.PathLike), "load_draws: path", "a posterior.nc file")
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        idata = _arviz.read_netcdf(path)
    except Exception as exc:  # the netCDF/HDF5 stack raises many types
        raise DataError(f"{path}: not a netCDF InferenceData file ({exc})") from None
    post = _arviz.group(idata, "posterior")
    if post is None:
        raise DataError(f"{path}: no 'posterior' group (has {_arviz.group_names(idata)})")
    stats = _arviz.group(idata, "sample_stats")
    if "simulation" in post.dims:
        held = [int(v) for v in post["simulation"].values]
        if simulation is None or int(simulation) not in held:
            raise DataError(
                f"{path}: holds the draws of {len(held)} validation simulations; pass "
                f"simulation= one of {held[:5]}{' ...' if len(held) > 5 else ''} "
                f"(got {simulation})"
            )
        post = post.sel(simulation=int(simulation))
        stats = None if stats is None else stats.sel(simulation=int(simulation))
    elif simulation is not None:
        raise DataError(f"{path}: holds one posterior, not a validation run's simulations")
    attrs = dict(post.attrs)
    if "parameter_names" in attrs:
        names = tuple(json.loads(attrs["parameter_names"]))
    else:
        names = tuple(str(n) for n, v in post.data_vars.items() if v.dims == ("chain", "draw"))
    missing = [n for n in names if n not in post.data_vars]
    if not names or missing:
        raise DataError(
            f"{path}: the posterior group needs scalar variables over (chain, draw); "
            f"missing {missing or 'all'}"
        )
    draws = np.stack([np.asarray(post[n].transpose("chain", "draw").values) for n in names], -1)
    layout = None
    if "layout" in attrs:
        blocks = json.loads(attrs["layout"])  # [name, names, kind, units] per block
        layout = Layout(tuple(Block(*block) for block in blocks))
    diagnostics = json.loads(attrs.get("sampler", "{}"))
    if stats is not None:
        back = {v: k for k, v in SAMPLE_STATS.items()}
        diagnostics["sample_stats"] = {
            back[str(n)]: np.asarray(v.transpose("chain", "draw").values)
            for n, v in stats.data_vars.items()
            if str(n) in back
        }
    diagnostics["source"] = str(path)
    return Posterior(
        names=names,
        mean=draws.reshape(-1, len(names)).mean(axis=0),
        draws=draws,
        engine=str(attrs.get("engine", "draws")),
        normalisation=attrs.get("normalisation") or None,
        diagnostics=diagnostics,
        layout=layout,
    )
