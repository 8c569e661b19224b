"""A model's compiled entry points: its log-likelihood, exact derivatives, noise profile and
predictions, jitted once per equal model (:mod:`bayesarm.compilation` decides how) and shared
by every engine that asks (:func:`compiled`). Functions take a
:class:`~bayesarm.model.model.Model` (which calls them: not imported here)."""

from __future__ import annotations

from typing import NamedTuple

from bayesarm.compilation import model_program

__all__ = ["CompiledModel", "compiled"]


class CompiledModel(NamedTuple):
    """A model's jitted entry points, ``(x, data) -> ...``; shared by every equal model."""

    log_likelihood: object
    grad_hessian: object
    noise_grad_hessian: object
    profile_noise: object
    predict: object


def _log_likelihood(model):
    return model.log_likelihood


def _grad_hessian(model):
    return model.grad_hessian


def _noise_grad_hessian(model):
    return model.noise_grad_hessian


def _profile_noise(model):
    return model.profile_noise


def _predict(model):
    return model.predict


def compiled(model) -> CompiledModel:
    """The log-likelihood, its exact (gradient, Hessian), the noise profile and predictions,
    compiled (:mod:`bayesarm.compilation`) for a few calls per fit, where compiling dominates."""
    return CompiledModel(
        log_likelihood=model_program(_log_likelihood, model),
        grad_hessian=model_program(_grad_hessian, model),
        noise_grad_hessian=model_program(_noise_grad_hessian, model),
        profile_noise=model_program(_profile_noise, model, static_argnames=("normalisation",)),
        predict=model_program(_predict, model),
    )
