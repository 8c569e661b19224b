"""Which belief calibrate recommends (issue 25): FSBM where PSIS k-hat of its Gaussian against
the exact posterior accepts it, NUTS where it does not; bad options are one-line errors."""

from __future__ import annotations

import pytest

from bayesarm import DataError
from bayesarm.workflows.recommendation import KHAT_LIMIT, recommend


def test_an_accepted_gaussian_is_recommended_without_sampling(cal_gaussian):
    rec = recommend(cal_gaussian, exact="never")
    checks = rec.recommendation["checks"]
    assert rec.recommendation["recommended"] == "fsbm" and rec.recommendation["reasons"] == []
    assert 0.0 <= checks["psis_khat"] <= KHAT_LIMIT
    assert rec.nuts is None and rec.recommended is rec.fsbm and "nuts" not in rec.beliefs
    # 440 calibration lengths, 8 deviations that move them: the MLE noise level is low by
    # 1 - sqrt(432 / 440) of itself (log), 0.27 of its own sd (1 / sqrt(880)).
    lengths = checks["kinds"]["lengths"]
    assert (lengths["values"], lengths["parameters"]) == (440, 8)
    assert lengths["noise_level_bias_sds"] == pytest.approx(0.272, abs=0.001)
    assert rec.warnings == cal_gaussian.warnings  # nothing to say


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"exact": "sometimes"}, "exact must be one of auto, always, never"),
        ({"num_khat_draws": 10}, "num_khat_draws"),
        ({"num_chains": 0}, "num_chains"),
    ],
)
def test_bad_options_are_refused(cal_gaussian, options, message):
    with pytest.raises(DataError, match=message):
        recommend(cal_gaussian, **options)


def test_only_a_calibration_is_taken():
    with pytest.raises(DataError, match="must be a Calibration"):
        recommend("paper")
