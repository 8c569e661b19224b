"""Wrong argument types and values through the public API are the package's DataError naming
the argument, never a foreign exception or silent acceptance (issue 27 item 7: the cases it
lists, and methods beyond ``bayesarm.__all__``; tests/test_api_sweep.py sweeps every public
name)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import bayesarm as b
import bayesarm.datasets
from bayesarm import DataError

_DATA = Path(__file__).parent / "data"


def _ur5e():
    urdf = Path(bayesarm.datasets.__file__).parent / "ur5e_tracker" / "ur5e.urdf"
    return b.read_urdf_arm(str(urdf), "world", "tool0", free=("tool.x",))


def _KEY():
    import jax

    return jax.random.PRNGKey(0)


CASES = {
    "calibrate mle": (lambda c: b.calibrate(c.dataset, mle={}), "calibrate: mle"),
    "calibrate prior": (lambda c: b.calibrate(c.dataset, prior="x"), "calibrate: prior"),
    "fit_mle init": (lambda c: b.fit_mle(c.model, c.data, init="x"), "init .a belief.*numbers"),
    "fit_mle max_steps 0": (lambda c: b.fit_mle(c.model, c.data, max_steps=0), "max_steps"),
    "fit_mle max_steps 2.5": (lambda c: b.fit_mle(c.model, c.data, max_steps=2.5), "max_steps"),
    "fit_mle gtol": (lambda c: b.fit_mle(c.model, c.data, gtol=-1), "gtol must be a positive"),
    "identifiability rtol": (lambda c: b.identifiability(c.dataset, rtol="x"), "rtol"),
    "probe_positions tool": (
        lambda c: b.probe_positions(c.dataset.arm.nominal, np.zeros((1, 3)), tool=[0.1, 0.2]),
        "tool must be 3 numbers",
    ),
    "forward_kinematics convention": (
        lambda c: b.forward_kinematics(c.dataset.arm.nominal, np.zeros((1, 3)), convention="x"),
        "convention must be one of",
    ),
    "make_prior sd": (lambda c: b.make_prior(c.model, sd="x"), "prior sd must be a table"),
    "Posterior cov": (
        lambda c: b.Posterior(names=("a", "b"), mean=np.zeros(2), cov=np.eye(3)),
        "cov has shape",
    ),
    "Model terms": (lambda c: b.Model(c.dataset.arm, None), "terms must be a list of Term"),
    "Layout blocks": (lambda c: b.Layout(None), "blocks must be a list of Block"),
    "psis_khat key": (lambda c: b.psis_khat(0, lambda x: 0.0, c.fsbm), "PRNG key"),
    "fsbm_update fn": (lambda c: b.fsbm_update(None, c.prior, c.fsbm.mean), "must be a function"),
    "compare engines": (lambda c: b.compare(c.dataset, engines=["vi"]), "unknown engine 'vi'"),
    "compare engines str": (lambda c: b.compare(c.dataset, engines="svi"), "a list of names"),
    "fit_svi key": (lambda c: b.fit_svi(0, c.model, c.data, c.prior, init=c.fsbm), "PRNG key"),
    "fit_flow key": (lambda c: b.fit_flow(0, c.model, c.data, c.prior, init=c.fsbm), "PRNG key"),
    "fit_flow flows": (
        lambda c: b.fit_flow(_KEY(), c.model, c.data, c.prior, init=c.fsbm, num_flows=0),
        "num_flows",
    ),
    "fit_pathfinder key": (
        lambda c: b.fit_pathfinder(0, c.model, c.data, c.prior, init=c.fsbm),
        "PRNG key",
    ),
    "fit_pathfinder paths": (
        lambda c: b.fit_pathfinder(_KEY(), c.model, c.data, c.prior, init=c.fsbm, num_paths=0),
        "num_paths",
    ),
    "fit_pathfinder start_sd": (
        lambda c: b.fit_pathfinder(_KEY(), c.model, c.data, c.prior, init=c.fsbm, start_sd="x"),
        "start_sd",
    ),
    "fit_pathfinder init": (
        lambda c: b.fit_pathfinder(_KEY(), c.model, c.data, c.prior, init=c.fsbm.mean),
        "init",
    ),
    "fit_svi steps": (
        lambda c: b.fit_svi(_KEY(), c.model, c.data, c.prior, init=c.fsbm, num_steps=2.5),
        "SVI: num_steps",
    ),
    "fit_svi rate": (
        lambda c: b.fit_svi(_KEY(), c.model, c.data, c.prior, init=c.fsbm, learning_rate=0),
        "SVI: learning_rate",
    ),
    "with_error_model unknown": (
        lambda c: c.dataset.with_error_model("x"),
        "with_error_model: unknown error model 'x'",
    ),
    "positions on 2 of 3 joints (DH)": (
        lambda c: c.dataset.arm.positions(np.zeros(c.dataset.arm.num_free), np.zeros((4, 2))),
        "joint table|readings",
    ),
    "positions on 5 of 6 joints (URDF)": (
        lambda c: _ur5e().positions(np.zeros(1), np.zeros((4, 5))),
        r"positions: readings must be \(\.\.\., 6\)",
    ),
    "positions marker": (
        lambda c: _ur5e().positions(np.zeros(1), np.zeros((4, 6)), marker=[0.1, 0.2]),
        "marker must be 3 numbers",
    ),
    "calibrated_urdf of another robot": (
        lambda c: b.calibrated_urdf(_ur5e(), source=str(_DATA / "urdf" / "panda.urdf")),
        "is not a link of the URDF",
    ),
    "sample_nuts names": (
        lambda c: b.sample_nuts(
            _KEY(), lambda x, d: 0.0, None, "ab", shift=np.zeros(2), chol=np.eye(2)
        ),
        "NUTS: names must be a list of names",
    ),
    "marginal None": (lambda c: c.fsbm.marginal(None), "marginal: names must be a list"),
    "with_arm": (lambda c: c.dataset.with_arm("x"), "with_arm: arm: expected a SerialArm"),
    "predict_given belief": (
        lambda c: c.predict_given("x"),
        "Calibration.predict_given: belief",
    ),
    "outliers belief": (lambda c: c.outliers(None), "Calibration.outliers: belief"),
    "predict belief": (lambda c: c.predict(3.5), "Calibration.predict: belief"),
    "with_free None": (lambda c: c.dataset.arm.with_free(None), "free must be a list of names"),
    "calibrated DH": (lambda c: c.dataset.arm.calibrated(np.zeros(2)), "calibrated: deviation"),
    "calibrated URDF": (lambda c: _ur5e().calibrated("x"), "calibrated: deviation"),
    "fit_svi init": (
        lambda c: b.fit_svi(_KEY(), c.model, c.data, c.prior, init=c.fsbm.mean),
        "SVI starts at",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_wrong_argument_is_a_data_error_naming_it(cal_gaussian, case):
    call, message = CASES[case]
    with pytest.raises(DataError, match=message):
        call(cal_gaussian)
