"""The settings tables of dataset.toml: numbers, ``[prior]`` and ``[errors]``, each checked with
a message naming the file and key."""

from __future__ import annotations

import math

from bayesarm.arms.serial import SerialArm
from bayesarm.errors import DataError, number, positive
from bayesarm.model.holes import check_certificate_sd
from bayesarm.model.registry import check_error_model
from bayesarm.model.student import check_nu

__all__ = [
    "ANGLE_UNITS",
    "LENGTH_UNITS",
    "check_keys",
    "error_settings",
    "number",
    "prior_settings",
    "unit",
]

#: Unit names and their factors to m and rad.
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}


def unit(table: dict, key: str, units: dict, default: str, where: str) -> float:
    """The factor of ``table[key]`` (a name in ``units``; ``default`` when absent)."""
    name = table.get(key, default)
    if not isinstance(name, str) or name not in units:
        raise DataError(f"{where}: {key} = {name!r}; expected one of {', '.join(units)}")
    return units[name]


def check_keys(table: dict, allowed, label: str, where: str, required=()) -> None:
    """Refuse keys of a TOML table outside ``allowed``, and missing ``required`` ones."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise DataError(
            f"{where}: unknown key(s) {', '.join(unknown)} in {label}; "
            f"expected {', '.join(sorted(allowed))}"
        )
    missing = sorted(set(required) - set(table))
    if missing:
        raise DataError(f"{where}: missing key(s) {', '.join(missing)} in {label}")


def prior_settings(spec: dict, arm: SerialArm, where: str) -> dict:
    """Keyword arguments of :func:`bayesarm.model.priors.make_prior` from a ``[prior]`` table."""
    out = {}
    for key, value in spec.items():
        if key == "sd":
            if not isinstance(value, dict):
                raise DataError(f"{where}: [prior] sd must be a table {{name = sd}} (m, rad)")
            # Any parameter of the arm may be named: free = "auto" may hold some at nominal,
            # and a calibrated arm reloaded keeps its free set, not the dataset's (their sds
            # then apply to nothing). Every value is checked either way.
            unknown = sorted(set(value) - set(arm.parameter_names()))
            if unknown:
                raise DataError(
                    f"{where}: [prior] sd names {', '.join(unknown)}, which are not "
                    f"parameters of the arm ({', '.join(arm.parameter_names())})"
                )
            out["sd"] = {n: positive(v, f"{where}: [prior] sd.{n}") for n, v in value.items()}
        else:
            out[key] = number(value, f"{where}: [prior] {key}")
    if "encoder_resolution_rad" in out:
        if "angle_sd_rad" in out:
            raise DataError(
                f"{where}: [prior] give angle_sd_rad or encoder_resolution_rad, not both"
            )
        # Sec. 4.1: half the encoder resolution.
        out["angle_sd_rad"] = 0.5 * out.pop("encoder_resolution_rad")
    return out


def error_settings(spec: dict, kinds: list[str], where: str) -> dict:
    """The ``[errors]`` table: ``model`` (a name in NOISE_MODELS), ``floor_mm`` (> 0, the
    seating models'), ``nu`` (> 2, the Student-t's degrees of freedom) and
    ``certificate_sd_mm`` (> 0, the artifact's holes: any model of lengths)."""
    out = {}
    if "model" in spec:
        out["model"] = check_error_model(spec["model"], kinds, f"{where}: [errors] model")
    if "floor_mm" in spec:
        floor = number(spec["floor_mm"], f"{where}: [errors] floor_mm")
        if floor <= 0:
            raise DataError(
                f"{where}: [errors] floor_mm must be a positive number of mm (the smallest sd "
                f"of a length), got {floor}"
            )
        out["floor_mm"] = floor
    if "nu" in spec:
        out["nu"] = check_nu(spec["nu"], f"{where}: [errors] nu")
    if "certificate_sd_mm" in spec:
        if "lengths" not in kinds:
            raise DataError(
                f"{where}: [errors] certificate_sd_mm is the sd of the artifact's certified hole "
                "positions; these data have no artifact"
            )
        out["certificate_sd_mm"] = check_certificate_sd(spec["certificate_sd_mm"], where)
    return out
