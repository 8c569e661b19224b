"""The kinds of measurement and the noise models by name, and the model of a dataset.

A new kind or noise model is registered here (one entry each); :func:`model_for` applies a
dataset's error model (``[errors] model``) to the kinds it fits, the others keep iid errors.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bayesarm.errors import DataError, expect
from bayesarm.measurements.dataset import ERROR_MODEL_NAMES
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
    "JOINT_MODELS",
    "KINDS",
    "NOISE_MODELS",
    "check_error_model",
    "error_models_for",
    "joint_model_notes",
    "model_for",
    "model_variant",
    "model_variants_for",
    "settings_of_kind",
    "variant_name",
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
ERROR_MODEL_NAMES.update(NOISE_MODELS)

#: The arm's opt-in parameter blocks beside its geometry, by the name a model variant gives them
#: (``"iid+compliance"``, :func:`model_variant`), with the Dataset field holding their settings
#: (the dataset.toml table of the same name).
JOINT_MODELS: dict[str, str] = {"compliance": "compliance_settings", "encoder": "encoder_settings"}
#: What builds each joint model from its settings: ``(arm, calibration readings, settings,
#: where) -> (model or None, notes on the joints left out)``.
_JOINT_BUILDERS = {"compliance": compliance_for, "encoder": encoder_errors_for}


def _joint_models(dataset) -> tuple[dict, list[str]]:
    """Each joint model the dataset declares (None where it does not), and the notes on the
    joints each leaves out, naming the dataset."""
    readings = dataset.point_data("calibration").angles if dataset.has_points else None
    models, notes = {}, []
    for name, field in JOINT_MODELS.items():
        settings = getattr(dataset, field)
        models[name], said = _JOINT_BUILDERS[name](dataset.arm, readings, settings, dataset.source)
        notes += [f"{dataset.source}: {n}" for n in said]
    return models, notes


def joint_model_notes(dataset) -> list[str]:
    """Which joints the dataset's joint models (``[compliance]``, ``[encoder]``) leave out or
    cannot identify, one note each."""
    return _joint_models(dataset)[1]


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


def variant_name(dataset) -> str:
    """The name of ``dataset``'s own model as a variant: its noise model, then ``+`` and each
    joint model it declares (``"iid"``, ``"seating"``, ``"iid+compliance+encoder"``)."""
    noise = dataset.error_settings.get("model", "iid")
    return "+".join(
        [noise, *(j for j, f in JOINT_MODELS.items() if getattr(dataset, f) is not None)]
    )


def model_variant(dataset, name: str):
    """``dataset`` under the model variant ``name``: a noise model (:data:`NOISE_MODELS`), then
    ``+`` and the joint models (:data:`JOINT_MODELS`) to switch on, e.g. ``"iid+compliance"``.
    The joint models named take the dataset's table where it declares one, else their defaults
    (``joints = "auto"``); those not named are off (``"iid"`` on a dataset that declares
    ``[compliance]`` is its geometric model). DataError for an unknown or repeated part or one
    these data cannot take (:func:`model_for` is tried)."""
    if not isinstance(name, str) or not name.strip():
        raise DataError(f"model variant: expected a name like iid or iid+compliance, got {name!r}")
    noise, *joints = [part.strip() for part in name.split("+")]
    where = f"{dataset.source}: model {name!r}"
    check_error_model(noise, dataset.kinds, where)
    unknown = [j for j in joints if j not in JOINT_MODELS]
    if unknown or len(set(joints)) != len(joints):
        problem = f"unknown joint model {unknown[0]!r}" if unknown else "a part repeated"
        raise DataError(
            f"{where}: {problem}: expected the noise model, then + and any of "
            f"{', '.join(JOINT_MODELS)}, each once"
        )
    settings = {
        f: ((getattr(dataset, f) or {}) if j in joints else None) for j, f in JOINT_MODELS.items()
    }
    variant = dataclasses.replace(dataset, **settings).with_error_model(noise)
    model_for(variant)  # refuses, before any fit, what these data cannot take
    return variant


def model_variants_for(dataset) -> tuple[str, ...]:
    """What ``compare-models`` compares by default: every noise model that fits the data
    (:func:`error_models_for`) with the joint models the dataset declares, and the dataset's own
    model with each joint model that applies to its data toggled (added where not declared,
    removed where declared): whether the data support compliance or encoder harmonics is a
    model comparison of its own."""
    own = variant_name(dataset)
    declared = own.split("+")[1:]
    names = ["+".join([n, *declared]) for n in error_models_for(dataset)]
    noise = own.split("+")[0]
    for joint in JOINT_MODELS:
        toggled = [j for j in JOINT_MODELS if (j in declared) != (j == joint)]
        candidate = "+".join([noise, *toggled])
        try:
            model_variant(dataset, candidate)
        except DataError:
            continue  # e.g. compliance on an arm without masses, or on lengths
        names.append(candidate)
    return tuple(dict.fromkeys(names))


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
    joints, _ = _joint_models(dataset)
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
            kind = KINDS[key](sessions, markers, joints["compliance"], joints["encoder"])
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
