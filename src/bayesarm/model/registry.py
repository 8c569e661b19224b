"""The kinds of measurement and the noise models by name, and the model of a dataset.

A new kind or noise model is registered here (one entry each); :func:`model_for` applies a
dataset's error model (``[errors] model``) to the kinds it fits, the others keep iid errors.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bayesarm.errors import DataError, expect
from bayesarm.model.compliance import compliance_for
from bayesarm.model.encoders import encoder_errors_for
from bayesarm.model.holes import HoleErrors
from bayesarm.model.kind import Kind
from bayesarm.model.lengths import Lengths
from bayesarm.model.markers import markers_for
from bayesarm.model.model import Model
from bayesarm.model.noise import Iid, NoiseModel
from bayesarm.model.points import Points
from bayesarm.model.seating import AnisotropicSeating, Seating, SeatingScale
from bayesarm.model.sessions import sessions_for
from bayesarm.model.student import StudentT
from bayesarm.model.term import Term

__all__ = [
    "KINDS",
    "NOISE_MODELS",
    "check_error_model",
    "error_models_for",
    "model_for",
    "settings_of_kind",
]

#: The kinds of measurement, by data key.
KINDS: dict[str, type[Kind]] = {"lengths": Lengths, "points": Points}
#: The noise models, by the name users give (``[errors] model``, ``--error-model``). A dataset's
#: error model applies to the kinds it fits; the others keep iid errors (a tracker point is a
#: seating of its own, so per-seating errors are iid there).
NOISE_MODELS: dict[str, type[NoiseModel]] = {
    "iid": Iid,
    "seating": Seating,
    "seating-scale": SeatingScale,
    "seating-anisotropic": AnisotropicSeating,
    "student-t": StudentT,
}


def _fitted_kinds(name: str) -> list[str]:
    noise = NOISE_MODELS[name]()
    return [k for k in KINDS if noise.fits(KINDS[k]())]


def error_models_for(dataset) -> tuple[str, ...]:
    """The noise models (:data:`NOISE_MODELS`) that fit some of ``dataset``'s kinds and find
    what they need in it (:meth:`~bayesarm.model.noise.NoiseModel.missing`): what
    ``compare-models`` compares by default."""
    kinds = set(dataset.kinds)
    return tuple(
        n
        for n in NOISE_MODELS
        if set(_fitted_kinds(n)) & kinds and NOISE_MODELS[n]().missing(dataset) is None
    )


def check_error_model(name, kinds, where: str = "error model") -> str:
    """``name`` if it is a noise model (:data:`NOISE_MODELS`) that fits some of ``kinds`` (data
    keys), else DataError."""
    if not isinstance(name, str) or name not in NOISE_MODELS:
        raise DataError(
            f"{where}: unknown error model {name!r}: expected one of {', '.join(NOISE_MODELS)}"
        )
    fitted = _fitted_kinds(name)
    if not set(fitted) & set(kinds):
        raise DataError(
            f"{where}: the {name} error model is one of {', '.join(fitted)}; these data have "
            f"{', '.join(kinds)} only (use iid)"
        )
    return name


def settings_of_kind(key: str) -> set[str]:
    """Every prior setting a kind's term may take, under any noise model that fits it."""
    kind = KINDS[key]()
    noises = [cls() for cls in NOISE_MODELS.values()]
    return set(kind.placement_defaults).union(
        *(n.prior_defaults(kind) for n in noises if n.fits(kind))
    )


def model_for(dataset, normalisation: str = "gaussian") -> Model:
    """The model of a dataset's kinds of measurement (:meth:`Dataset.kinds`), on its arm, under
    its error model (``dataset.error_settings``: ``model``, default "iid", and the error model's
    options, e.g. ``floor_mm``); points of two or more sessions get the session effects
    ``dataset.session_settings`` asks for (:func:`bayesarm.model.sessions.sessions_for`), points
    of two or more markers a point in the tip link per marker (:mod:`bayesarm.model.markers`),
    ``[compliance]`` the joints' give under gravity (:mod:`bayesarm.model.compliance`),
    ``[encoder]`` the readings' periodic errors (:mod:`bayesarm.model.encoders`), lengths
    with ``[errors] certificate_sd_mm`` their holes' errors (:mod:`bayesarm.model.holes`)."""
    from bayesarm.measurements.dataset import Dataset

    expect(dataset, Dataset, "model_for: dataset", "bayesarm.load_dataset(path)")
    settings = dict(dataset.error_settings)
    name = check_error_model(settings.pop("model", "iid"), dataset.kinds, dataset.source)
    terms = []
    sessions = sessions_for(dataset.sessions, dataset.session_settings, dataset.source)
    markers = markers_for(dataset.markers)
    readings = dataset.point_data("calibration").angles if dataset.has_points else None
    compliance, _ = compliance_for(
        dataset.arm, readings, dataset.compliance_settings, dataset.source
    )
    encoder, _ = encoder_errors_for(dataset.arm, readings, dataset.encoder_settings, dataset.source)
    holes = None
    if settings.get("certificate_sd_mm") is not None:
        if not dataset.has_lengths:
            raise DataError(
                f"{dataset.source}: certificate_sd_mm is the sd of the artifact's certified hole "
                "positions; these data have no artifact"
            )
        ids = tuple(np.asarray(dataset.hole_ids).tolist())
        holes = HoleErrors(ids, settings["certificate_sd_mm"])
    for key in dataset.kinds:
        if key == "points":
            kind = KINDS[key](sessions, markers, compliance, encoder)
        else:
            kind = KINDS[key](holes)
        cls = NOISE_MODELS[name]
        fields = {f.name for f in dataclasses.fields(cls)}
        try:
            noise = cls(**{k: v for k, v in settings.items() if k in fields})
        except DataError as err:
            raise DataError(f"{dataset.source}: [errors] {err}") from None
        if noise.fits(kind) and (lacking := noise.missing(dataset)) is not None:
            raise DataError(f"{dataset.source}: {lacking}")
        terms.append(Term(kind, noise if noise.fits(kind) else Iid()))
    return Model(dataset.arm, tuple(terms), normalisation)
