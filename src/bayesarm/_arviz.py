"""The one module that imports ArviZ, and the only one that knows which ArviZ it is.

ArviZ 0.x (the line that installs on Python 3.11) and ArviZ 1.x (arviz-base / arviz-stats /
arviz-plots, Python >= 3.12) differ in their API: ``from_dict`` takes its groups as keywords in
0.x and as one mapping in 1.x; an InferenceData is ``arviz.InferenceData`` in 0.x and an
``xarray.DataTree`` in 1.x; the array-level PSIS takes log weights in 0.x and their negative in
1.x; the "optimized" simultaneous ECDF band (Säilynoja et al. 2022) exists in 0.x only, where
1.x offers the simulated band. Everything else in bayesarm calls the functions below with NumPy
arrays and never asks for a version.

Measured on the same arrays (2026-12-14, ArviZ 0.23.4 and 1.3.0): R-hat, bulk and tail ESS,
MCSE and E-BFMI agree to every digit; PSIS k-hat differs in the second decimal (0.514 and 0.508
on one test sample: 1.x refines the tail fit).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

with warnings.catch_warnings():
    # 0.x's daily "undergoing a major refactor" notice begins with a newline; the filter's
    # pattern must allow for it.
    warnings.filterwarnings("ignore", message=r"\s*ArviZ is undergoing", category=FutureWarning)
    import arviz as az

__all__ = [
    "MAJOR",
    "az",
    "bfmi",
    "ecdf_band",
    "ess",
    "from_groups",
    "group",
    "group_names",
    "loo",
    "mcse",
    "psis_khat",
    "read_netcdf",
    "rhat",
    "write_netcdf",
]

#: The ArviZ major version (0 or 1).
MAJOR = int(az.__version__.split(".")[0])

if MAJOR >= 1:
    from arviz_stats.base import array_stats as _array_stats
    from arviz_stats.ecdf_utils import get_pointwise_confidence_band, simulate_confidence_bands
else:
    from arviz.stats.ecdf_utils import ecdf_confidence_band

#: Tail ESS quantiles (0.x's default, stated for 1.x, whose array path needs them).
_TAIL_PROB = (0.05, 0.95)
#: Simulations behind 1.x's simulated simultaneous ECDF band.
_BAND_SIMULATIONS = 5000


# --- MCMC diagnostics of one scalar quantity's draws, (chains, draws) -------------------------


def rhat(draws: np.ndarray) -> float:
    """Rank-normalised split R-hat (Vehtari et al. 2021)."""
    return float(az.rhat(np.asarray(draws, dtype=np.float64), method="rank"))


def ess(draws: np.ndarray, method: str) -> float:
    """Effective sample size, ``method`` ``"bulk"``, ``"tail"`` (5 % and 95 % quantiles) or
    ``"mean"`` (of the mean itself, no rank normalisation)."""
    extra = {"prob": _TAIL_PROB} if MAJOR >= 1 and method == "tail" else {}
    return float(az.ess(np.asarray(draws, dtype=np.float64), method=method, **extra))


def mcse(draws: np.ndarray, method: str) -> float:
    """Monte Carlo standard error of the ``"mean"`` or the ``"sd"``."""
    return float(az.mcse(np.asarray(draws, dtype=np.float64), method=method))


def bfmi(energy: np.ndarray) -> np.ndarray:
    """E-BFMI of every chain from the Hamiltonian energy, (chains, draws) -> (chains,)."""
    energy = np.asarray(energy, dtype=np.float64)
    out = _array_stats.bfmi(energy) if MAJOR >= 1 else az.bfmi(energy)
    return np.asarray(out, dtype=np.float64)


def psis_khat(log_weights: np.ndarray) -> float:
    """Pareto k-hat of PSIS for importance log weights ``log p - log q`` (1-D)."""
    log_weights = np.asarray(log_weights, dtype=np.float64)
    if MAJOR >= 1:
        _, khat = _array_stats.psislw(-log_weights)  # 1.x smooths the negated array
    else:
        _, khat = az.psislw(log_weights)
    return float(khat)


def loo(log_likelihood: np.ndarray, ids: list[str]) -> dict:
    """PSIS-LOO (ArviZ's ``loo``) of a pointwise log-likelihood (chains, draws, n) over ``n``
    units named ``ids``: ``elpd``, ``se``, ``p`` (effective parameters), ``pareto_k`` and
    ``elpd_i`` per unit, ``good_k`` (ArviZ's k threshold for this sample size)."""
    idata = from_groups(
        {
            "posterior": {"_": np.zeros(log_likelihood.shape[:2])},
            "log_likelihood": {"y": np.asarray(log_likelihood)},
        },
        coords={"unit": list(ids)},
        dims={"y": ["unit"]},
        attrs={},
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # high k-hat is reported by the caller, per unit
        out = az.loo(idata, pointwise=True, var_name="y")
    first = "elpd" if MAJOR >= 1 else "elpd_loo"
    return {
        "elpd": float(out[first]),
        "se": float(out["se"]),
        "p": float(out["p" if MAJOR >= 1 else "p_loo"]),
        "pareto_k": np.asarray(out["pareto_k"], dtype=float),
        "elpd_i": np.asarray(out["elpd_i" if MAJOR >= 1 else "loo_i"], dtype=float),
        "good_k": float(out["good_k"]),
    }


@functools.lru_cache(maxsize=32)
def _band(num_values: int, points: tuple[float, ...], prob: float):
    z = np.asarray(points)
    if MAJOR >= 1:
        rng = np.random.default_rng(20220101)
        pointwise = simulate_confidence_bands(num_values, 1, z, prob, _BAND_SIMULATIONS, rng)
        lo, hi = get_pointwise_confidence_band(pointwise, num_values, z)
    else:
        lo, hi = ecdf_confidence_band(num_values, z, z, prob=prob, method="optimized")
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def ecdf_band(num_values: int, points, prob: float) -> tuple[np.ndarray, np.ndarray]:
    """The simultaneous ``prob`` band of the ECDF of ``num_values`` uniform values at
    ``points`` in (0, 1): ArviZ 0.x's exact "optimized" band, or 1.x's simulated one
    (5000 simulations, a fixed seed)."""
    return _band(int(num_values), tuple(float(p) for p in points), float(prob))


# --- InferenceData: build, write, read ---------------------------------------------------------


def from_groups(groups: dict, *, coords: dict, dims: dict, attrs: dict):
    """InferenceData (0.x) / DataTree (1.x) from ``{group: {variable: array}}``, arrays with
    ``(chain, draw)`` leading in the sample groups; ``dims`` names the other axes; ``attrs``
    are set on the ``posterior`` group (neither version's ``from_dict`` keeps them as given)."""
    if MAJOR >= 1:
        idata = az.from_dict(groups, coords=coords, dims=dims)
    else:
        idata = az.from_dict(**groups, coords=coords, dims=dims)
    if attrs:
        node = idata["posterior"] if MAJOR >= 1 else idata.posterior  # the group itself
        node.attrs.update(attrs)
    return idata


def group_names(idata) -> list[str]:
    if MAJOR >= 1:
        return [str(name) for name in idata.children]
    return list(idata.groups())


def group(idata, name: str):
    """One group as an ``xarray.Dataset``, or None where there is no such group."""
    if name not in group_names(idata):
        return None
    return idata[name].to_dataset() if MAJOR >= 1 else getattr(idata, name)


def write_netcdf(idata, path) -> None:
    """Write to a netCDF-4 file (h5netcdf: groups need netCDF-4)."""
    idata.to_netcdf(str(path), engine="h5netcdf")


def read_netcdf(path):
    """Read an InferenceData netCDF file into memory (the file is closed on return)."""
    if MAJOR >= 1:
        import xarray as xr

        with xr.open_datatree(str(path), engine="h5netcdf") as tree:
            return tree.load()
    return az.from_netcdf(str(path), engine="h5netcdf").map(lambda ds: ds.load())
