"""Bayesian design (issue 13): the expected Fisher information of a candidate against the score's
outer product by simulation (iid and seating errors, points), the greedy design's exact updates
and its guarantee, the paper's 11 configurations against random 11, sequential design, the
observability indices, and bad input refused in one line."""

from __future__ import annotations

import itertools
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bayesarm
from bayesarm import DataError, model_for, prior_for
from bayesarm.analysis.design import Pool, information_factors, observability_indices
from bayesarm.cli import main
from bayesarm.datasets import BUNDLED
from bayesarm.workflows.next_experiment import plan_experiment, select


@pytest.fixture(scope="module")
def paper_pool(paper):
    model = model_for(paper)
    prior = prior_for(paper, model).to_posterior()
    pool = Pool.from_data(
        model, prior, paper.measurements("calibration"), paper.measurements("verification")
    )
    return model, prior, pool


def _score_outer_product(model, x, data, num, seed):
    """E[s s^T] of the score s = grad log p(y | x) over ``num`` simulated datasets."""
    keys = jax.random.split(jax.random.PRNGKey(seed), num)

    def score(key):
        sim = model.simulate(key, x, data)
        return jax.grad(model.log_likelihood)(x, sim)

    s = np.asarray(jax.jit(jax.vmap(score))(keys))
    return s.T @ s / num


@pytest.mark.parametrize("error_model", ["iid", "seating"])
@pytest.mark.slow_for("seating")
def test_information_is_the_score_covariance(paper, error_model):
    """F_g = J^T J + N_g is the Fisher information E[s s^T] of a configuration's lengths."""
    ds = paper.with_error_model(error_model)
    model = model_for(ds)
    belief = prior_for(ds, model).to_posterior()
    data = model.check_data(ds.measurements("calibration"))
    one = model.check_data(select(model, data, ["c3"]))
    ids, factors, _ = information_factors(model, belief, one)
    assert ids == ["c3"]
    info = factors[0] @ factors[0].T
    mc = _score_outer_product(model, jnp.asarray(belief.mean), one, 20000, seed=1)
    d = np.sqrt(np.diag(info))
    corr = info / np.outer(d, d)
    mc_d = np.sqrt(np.diag(mc))
    # Diagonal to MC precision (sd of a mean square over 20000: ~1-2 %), correlations to 0.05.
    np.testing.assert_allclose(mc_d, d, rtol=0.03)
    np.testing.assert_allclose(mc / np.outer(mc_d, mc_d), corr, atol=0.05)


def test_points_information_has_two_per_value_on_the_noise_level():
    ds = bayesarm.load_dataset("six-dof-tracker")
    model = model_for(ds)
    belief = prior_for(ds, model).to_posterior()
    ids, factors, rows = information_factors(model, belief, ds.measurements("calibration"))
    assert len(ids) == 40 and rows[0].shape == (3, model.num_params)
    i = model.names.index("lambda_points")
    info = factors[0] @ factors[0].T
    assert info[i, i] == pytest.approx(6.0, rel=1e-9)  # 3 coordinates x 2
    scale = np.sqrt(info[i, i] * np.diag(info)[:i])
    np.testing.assert_allclose(info[i, :i] / scale, 0.0, atol=1e-9)  # mean and noise: orthogonal


def test_greedy_updates_are_exact_and_d_reaches_its_guarantee(paper_pool):
    _, prior, pool = paper_pool
    chosen = pool.design(4, "d")
    p0 = np.linalg.inv(prior.cov)
    index = {g: i for i, g in enumerate(pool.ids)}
    precision = p0 + sum(pool.factors[index[g]] @ pool.factors[index[g]].T for g in chosen.selected)
    np.testing.assert_allclose(chosen.cov, np.linalg.inv(precision), rtol=1e-8, atol=1e-14)
    gain = 0.5 * (np.linalg.slogdet(precision)[1] - np.linalg.slogdet(p0)[1])
    assert chosen.values[-1] == pytest.approx(gain, rel=1e-9)
    assert pool.evaluate(chosen.selected)["gain"] == pytest.approx(gain, rel=1e-9)
    # Greedy >= (1 - 1/e) of the best 3 of the first 9 candidates (exhaustive: 84 subsets).
    sub = Pool(pool.ids[:9], pool.factors[:9], pool.whitened[:9], pool.region, prior)
    best = max(sub.evaluate(s)["gain"] for s in itertools.combinations(sub.ids, 3))
    greedy = sub.design(3, "d").values[-1]
    assert greedy >= (1 - 1 / np.e) * best and greedy <= best + 1e-9


def test_paper_design_of_11_beats_nearly_all_random_11(paper):
    """The issue's measure: the mean parameter-driven bound of the verification lengths."""
    exp = plan_experiment(paper, 11, criterion="i", num_random=200, seed=3)
    final = exp.random[:, -1]
    assert np.mean(final > exp.design.region_sd[-1]) >= 0.95
    assert np.all(np.diff(exp.design.region_sd) < 0)  # every pick narrows the bounds
    for criterion in ("d", "a", "g"):
        other = exp.pool.design(11, criterion)
        assert len(set(other.selected)) == 11
        assert np.mean(final > other.region_sd[-1]) >= 0.5


def test_sequential_design_from_the_posterior(paper):
    """Candidates from elsewhere (here the paper's own configurations, both splits), starting
    from the posterior of the calibration data: the bounds shrink from the posterior's."""
    exp = plan_experiment(paper, 3, candidates=paper, num_random=10)
    assert exp.start == "posterior" and exp.belief.engine == "fsbm"
    assert exp.design.prior_region_sd > exp.design.region_sd[-1]
    before = np.sqrt(np.diag(exp.belief.cov))
    assert np.all(np.sqrt(np.diag(exp.design.cov)) <= before + 1e-15)


def test_observability_indices():
    j = np.diag([4.0, 2.0, 1.0])
    o = observability_indices(np.vstack([j, np.zeros((1, 3))]))
    assert o["O1"] == pytest.approx(2.0 / 2.0)  # (4*2*1)^(1/3) / sqrt(4)
    assert o["O2"] == pytest.approx(0.25)
    assert o["O3"] == pytest.approx(1.0)
    assert o["O4"] == pytest.approx(0.25)
    assert o["O5"] == pytest.approx(1 / (0.25 + 0.5 + 1.0))
    assert observability_indices(np.zeros((3, 3)))["O3"] == 0.0


def test_design_cli_writes_design_json(tmp_path):
    out = tmp_path / "d"
    assert main(["design", "--select", "5", "--random", "20", "--out", str(out)]) == 0
    rep = json.loads((out / "design.json").read_text())
    assert len(rep["selected_configurations"]) == 5 and rep["pool_size"] == 44
    assert len(rep["criterion_after_each"]) == 5 and rep["criterion"] == "i"
    assert set(rep["observability"]["designed"]) == {"O1", "O2", "O3", "O4", "O5"}
    assert rep["region"]["mean_sd_mm_after"] < rep["region"]["mean_sd_mm_before"]
    assert (out / "design.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--select", "45"], "cannot select 45 of a pool of 44 candidates"),
        (["--start", "posterior", "--select", "2"], "needs candidates from elsewhere"),
        (["--candidates", "six-dof", "--select", "2"], "for another arm"),
    ],
)
def test_design_bad_input_is_one_line(tmp_path, capsys, args, message):
    assert main(["design", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_design_refuses_an_empty_region(tmp_path, capsys):
    folder = tmp_path / "t"
    shutil.copytree(BUNDLED["six-dof-tracker"], folder)
    text = (folder / "dataset.toml").read_text()
    (folder / "dataset.toml").write_text(
        text.replace("verification_points = [", "verification_points = [] # [")
    )
    assert main(["design", str(folder), "--select", "3", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "verification split of the points is empty" in err and len(err.splitlines()) == 1
    # Through the API, a region without measurements.
    model = model_for(bayesarm.load_dataset("six-dof-tracker"))
    belief = prior_for(bayesarm.load_dataset("six-dof-tracker"), model).to_posterior()
    data = model.check_data(bayesarm.load_dataset("six-dof-tracker").measurements("calibration"))
    empty = {"points": model.term("points").kind.take(data["points"], [])}
    with pytest.raises(DataError):
        Pool.from_data(model, belief, data, empty)


@pytest.mark.slow
def test_design_takes_every_model(paper):
    """Points, and lengths under the seating error model, through the one model interface."""
    tracker = bayesarm.load_dataset("six-dof-tracker")
    exp = plan_experiment(tracker, 8, criterion="d", num_random=20)
    assert len(exp.design.selected) == 8 and exp.design.values[-1] > 0
    seating = plan_experiment(paper.with_error_model("seating"), 4, criterion="a", num_random=5)
    assert len(seating.design.selected) == 4
    with pytest.raises(DataError, match="unknown design criterion"):
        exp.pool.design(3, "e")
    with pytest.raises(DataError, match="needs a region"):
        Pool(
            exp.pool.ids, exp.pool.factors, exp.pool.whitened, np.zeros((0, 1)), exp.belief
        ).design(2, "i")


@pytest.mark.slow
def test_check_by_simulation_is_honest_and_compares_with_random(paper):
    """--check: the designed configurations' FSBM bounds cover (truths drawn from the prior,
    the same for every design) and are narrower than the random designs' (common truths)."""
    from bayesarm.workflows.next_experiment import check_design

    exp = plan_experiment(paper, 11, criterion="i", num_random=0)
    check = check_design(exp, num_random=3, num_simulations=6, seed=1)
    d = check["designed"]
    assert d["failed"] == 0 and 0.85 <= d["coverage"] <= 1.0
    assert check["rank"] <= 1
    assert all(r["region_sd"] > 0 for r in check["random"])


def test_sampled_candidates_for_points(tmp_path, capsys):
    """Quasi-Monte Carlo readings within the measured range, from the tracker posterior."""
    from bayesarm.workflows.next_experiment import sample_candidates

    ds = bayesarm.load_dataset("six-dof-tracker")
    model = model_for(ds)
    pool = sample_candidates(ds, model, 64, seed=2)["points"]
    q, measured = np.asarray(pool.angles), np.asarray(ds.point_data("all").angles)
    assert q.shape == (64, 6)
    assert np.all(q >= measured.min(axis=0)) and np.all(q <= measured.max(axis=0))
    exp = plan_experiment(ds, 6, num_sampled=64, criterion="g", num_random=20)
    assert exp.start == "posterior" and exp.design.region_sd[-1] < exp.design.prior_region_sd
    assert main(["design", "--sample", "10", "--select", "2", "--out", str(tmp_path / "o")]) == 2
    assert "for artifact lengths give --candidates" in capsys.readouterr().err


def test_sampled_candidates_take_the_urdf_joint_limits():
    from bayesarm.workflows.next_experiment import sample_candidates

    ds = bayesarm.load_dataset("ur5e-tracker")
    q = np.asarray(sample_candidates(ds, model_for(ds), 256, seed=0)["points"].angles)
    lo, hi = ds.arm.limits.T
    assert np.all(q >= lo) and np.all(q <= hi)
    # The limits (+-2 pi, +-pi for the elbow), wider than the measured +-pi.
    assert q[:, 0].max() > np.pi and q[:, 2].max() <= np.pi


def test_huge_joint_limits_sample_two_turns_or_are_refused_for_a_slide():
    import dataclasses

    from bayesarm.workflows.next_experiment import sample_candidates

    ds = bayesarm.load_dataset("ur5e-tracker")
    huge = ds.arm.limits.copy()
    huge[0] = (-1e300, 1e300)  # legal numbers, no real joint: two turns hold every pose
    arm = dataclasses.replace(ds.arm, limits=huge)
    with np.errstate(all="raise"):  # an overflow in the scaling used to warn, then fail
        q = np.asarray(sample_candidates(ds.with_arm(arm), model_for(ds), 64)["points"].angles)
    assert np.all(np.abs(q[:, 0]) <= 2 * np.pi) and q[:, 0].max() > np.pi
    slide = dataclasses.replace(arm, joint_types=("prismatic", *arm.joint_types[1:]))
    with pytest.raises(DataError, match=r"'shoulder_pan_joint' \(prismatic\) has limits"):
        sample_candidates(ds.with_arm(slide), model_for(ds), 64)


def test_api_argument_types_are_data_errors(paper):
    """Issue 15 class 8 for the design API: wrong types are the package's own error."""
    model = model_for(paper)
    prior = prior_for(paper, model).to_posterior()
    data = paper.measurements("calibration")
    with pytest.raises(DataError, match="must be a bayesarm Dataset"):
        plan_experiment("paper", 3)
    with pytest.raises(DataError, match="candidates must be a bayesarm Dataset"):
        plan_experiment(paper, 3, candidates="paper")
    with pytest.raises(DataError, match="takes a Posterior as the belief"):
        Pool.from_data(model, "prior", data)
    with pytest.raises(DataError, match="takes a bayesarm Model"):
        Pool.from_data("model", prior, data)
    with pytest.raises(DataError, match="must be an integer"):
        plan_experiment(paper, 3.0, num_random=1)
