"""The between-session sds from calibration data that span several sessions (empirical Bayes).

Session effects (:mod:`bayesarm.model.sessions`) are zero-mean with sds ``tau_g`` per group of
effects that share a prior setting (joint offsets of revolute joints, of prismatic joints, base
rotations, base translations). With calibration data from one session those sds can only be
stated; with data from two or more, the spread of the sessions' effects measures them. Each
``tau_g`` is set to its posterior mode under a scaled inverse-chi^2 prior centred on the stated
sd with ``nu0`` = one session's worth of effects of the group (the stated value counts as much as
one session does), by EM on FSBM's Gaussian::

    tau_g^2 <- (nu0 tau0_g^2 + sum_i (mu_i^2 + Sigma_ii)) / (nu0 + n_g + 2)

the sum over the ``n_g`` effects of group ``g`` in the sessions that have calibration data,
``mu``, ``Sigma`` FSBM's posterior of them under the current sds. An iteration is one FSBM update
at the same MLE (the MLE does not depend on the prior) and the same expansion of the likelihood,
expanded again under the new sds until they hold. A session without calibration data
then has the estimated sd as its effects' posterior: what a new day's predictions carry.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bayesarm.errors import NumericalError
from bayesarm.inference.fsbm import fit_fsbm, fsbm_expansion, fsbm_update
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = ["estimate_between_session_sds", "measured_sessions"]

#: EM stops when no sd changes by more than this fraction, or after this many updates (0.1 %:
#: from two or three sessions an sd is known to tens of percent; on pr2-mocap EM's last updates
#: moved it 0.3 % and 0.05 %). An update is linear algebra on one expansion of the likelihood
#: (FSBM's gradient and Hessian at its expansion point, which depends on the sds through the
#: random effects' mode); the likelihood is expanded again under EM's sds until they hold
#: (at most this many times), so the fixed point is the one of EM with a new expansion at
#: every update, at a few expansions' cost instead of one per update.
_RTOL, _MAX_STEPS, _MAX_EXPANSIONS, _GTOL = 1e-3, 200, 20, 1e-6


def _with_sds(prior: Prior, groups: dict, sd: dict) -> Prior:
    """``prior`` with every group's session effects at its sd."""
    cov = np.array(prior.cov)
    for key, (pos, _) in groups.items():
        cov[pos, pos] = sd[key] ** 2
    return dataclasses.replace(prior, cov=cov)


def _sessions(model: Model):
    found = [t for t in model.terms if getattr(t.kind, "sessions", None) is not None]
    return found[0] if found else None


def measured_sessions(model: Model, data) -> np.ndarray:
    """The indices of the sessions the (checked) data have measurements in; empty for a model
    without sessions."""
    term = _sessions(model)
    if term is None:
        return np.zeros(0, int)
    return np.unique(np.asarray(data[term.key].session))


def _groups(model: Model, measured) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{setting: (positions of its effects, whether each is of a measured session)}``."""
    term = _sessions(model)
    arm, sessions = model.arm, term.kind.sessions
    index = {}
    of = sessions.session_of(arm)
    for block, keys in sessions.settings(arm).items():
        pos = model.layout.indices(model.layout.block(block).names)
        for key in sorted(set(keys)):
            mine = np.asarray(keys) == key
            index.setdefault(key, ([], []))
            index[key][0].extend(pos[mine])
            index[key][1].extend(np.isin(of[block][mine], measured))
    return {k: (np.asarray(p), np.asarray(m)) for k, (p, m) in index.items()}


def estimate_between_session_sds(
    model: Model, data, prior: Prior, mle: Posterior, *, expansion: str = "mle"
) -> tuple[Prior, Posterior, dict]:
    """``(prior, fsbm, summary)``: the prior with every session effect's sd at the estimate,
    FSBM under it, and ``{setting: {"stated", "estimated"} in mm or mrad, "sessions",
    "updates"}``. Needs calibration data from two or more sessions (else the stated sds stand:
    see the module's description).

    Raises
    ------
    NumericalError
        If EM does not settle within its budget, or FSBM fails on the way.
    """
    measured = measured_sessions(model, data)
    if measured.size < 2:
        raise NumericalError(
            "between-session sds need calibration data from two or more sessions; these data "
            f"have {measured.size}"
        )
    groups = _groups(model, measured)
    stated = {k: float(np.sqrt(prior.cov[p[0], p[0]])) for k, (p, _) in groups.items()}
    sd, updates, expansions = dict(stated), 0, 0
    data = model.check_data(data)
    for _ in range(_MAX_EXPANSIONS):
        # The likelihood expanded once under the current sds; EM then runs on that expansion
        # (each update linear algebra); the next expansion, under EM's sds, checks them.
        expansions += 1
        grad_hessian, x, _ = fsbm_expansion(
            model, data, _with_sds(prior, groups, sd), mle, expansion, _GTOL
        )
        g, h = grad_hessian(x)
        at_expansion = dict(sd)
        for _ in range(_MAX_STEPS):
            updates += 1
            fsbm = fsbm_update(lambda _x, gh=(g, h): gh, _with_sds(prior, groups, sd), x)
            moved = 0.0
            for key, (pos, mine) in groups.items():
                used = pos[mine]
                nu0 = mine.sum() / measured.size  # one session's worth of this group's effects
                second = np.sum(fsbm.mean[used] ** 2 + np.diag(fsbm.cov)[used])
                new = np.sqrt((nu0 * stated[key] ** 2 + second) / (nu0 + used.size + 2))
                moved = max(moved, abs(new / sd[key] - 1.0))
                sd[key] = float(new)
            if moved < _RTOL:
                break
        else:
            raise NumericalError(
                f"between-session sds: EM did not settle in {_MAX_STEPS} updates (last change "
                f"{moved:.2g}); state them ([prior] session_*) instead"
            )
        if max(abs(sd[k] / at_expansion[k] - 1.0) for k in sd) < _RTOL:
            break
    else:
        raise NumericalError(
            f"between-session sds: EM's sds still moved after {_MAX_EXPANSIONS} expansions of "
            "the likelihood; state them ([prior] session_*) instead"
        )
    final = _with_sds(prior, groups, sd)
    fsbm = fit_fsbm(model, data, final, mle=mle, expansion=expansion)
    summary = {
        key: {"stated": stated[key] * 1e3, "estimated": sd[key] * 1e3} for key in sorted(groups)
    }
    summary["sessions"] = int(measured.size)
    summary["updates"] = updates
    summary["expansions"] = expansions
    return final, fsbm, summary
