"""Tables V and VI: the update's sensitivity to the prior correlation and the prior sigma."""

import pytest

from bayesarm import DataError, make_prior, model_for, sensitivity


@pytest.fixture(scope="module")
def rows(paper):
    return {(r["vary"], r["value"]): r for r in sensitivity(paper, normalisation="paper")}


def test_table_v_rho(rows):
    # Formulas give 1.555/1.950 and 1.631/2.041; the paper prints 1.564/1.960 and 1.654/2.078
    # (close, not exact: the paper does not define the blocks precisely).
    for rho, (cal, ver) in {0.0: (1.537, 1.927), 0.2: (1.555, 1.950), 0.5: (1.631, 2.041)}.items():
        fsbm = rows[("rho", rho)]["fsbm"]["lengths"]
        assert round(fsbm["calibration"]["rms_mm"], 3) == cal
        assert round(fsbm["verification"]["rms_mm"], 3) == ver
        # s1 and sqrt(s2) do not depend on rho (the shaded cells of Table V).
        assert round(fsbm["calibration"]["s1"], 3) == 2.177
        assert round(fsbm["calibration"]["s2"], 3) == 0.101


def test_table_vi_sigma(rows):
    expected = {2.0: (2.000, 0.973, 2.100, 0.100), 6.0: (6.000, 0.766, 2.388, 0.107)}
    for sigma, (pri_s1, pri_s2, pos_s1, pos_s2) in expected.items():
        row = rows[("sigma_mm", sigma)]
        prior, fsbm = row["prior"]["lengths"], row["fsbm"]["lengths"]
        for split in ("calibration", "verification"):
            assert round(prior[split]["s1"], 3) == pri_s1
            assert round(prior[split]["s2"], 3) == pri_s2
            assert round(fsbm[split]["s1"], 3) == pos_s1
            assert round(fsbm[split]["s2"], 3) == pos_s2
        # The posterior mean errors barely move with sigma (Table VI: 1.537 / 1.927 throughout).
        assert round(fsbm["verification"]["rms_mm"], 2) == 1.93


def test_prior_settings_are_validated(paper):
    model = model_for(paper)
    with pytest.raises(DataError, match="sigma_mm > sigma_halfrange_mm > 0"):
        make_prior(model, sigma_mm=1.0)
    with pytest.raises(DataError, match="rho must lie in"):
        make_prior(model, rho=1.0)
    with pytest.raises(DataError, match="not positive definite"):
        make_prior(model, rho=-0.9)
    with pytest.raises(DataError, match="not a free parameter"):
        make_prior(model, sd={"a1": 1e-3})
    with pytest.raises(DataError, match=r"sigma_points_mm do not apply to this model \(kinds"):
        make_prior(model, sigma_points_mm=0.02)
    with pytest.raises(DataError, match="must be a positive number"):
        make_prior(model, length_sd_mm=0.0)
    with pytest.raises(DataError, match="takes a bayesarm Model"):
        make_prior(paper.arm)


def test_the_rows_and_a_skipped_factor(paper):
    rows = sensitivity(paper, rhos=(0.0,), sigma_factors=(0.25, 1.0))
    assert [(r["vary"], r["value"]) for r in rows] == [
        ("rho", 0.0),
        ("sigma_mm", 1.0),
        ("sigma_mm", 4.0),
    ]
    # 0.25 x 4 mm is below the 1.5 mm half-range: skipped, and said so.
    assert "not above its half-range 1.5" in rows[1]["skipped"]
    assert set(rows[2]["fsbm"]) == {"lengths"}
