"""The models compare-models compares: noise models with the joint models they switch on, the
default list, and the names refused before any fit. (The comparisons themselves run in the
error models' slow tests: tests/model/test_student.py, test_seating.py, test_encoders.py.)"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special

from bayesarm import DataError, _arviz, calibrate, compare_models, load_dataset, model_for
from bayesarm.cli import main
from bayesarm.inference.evidence import bridge_evidence, laplace_evidence
from bayesarm.inference.laplace import fit_laplace_map
from bayesarm.model.priors import prior_for
from bayesarm.model.registry import (
    joint_model_notes,
    model_variant,
    model_variants_for,
    variant_name,
)
from bayesarm.workflows.model_selection import (
    _loo_notes,
    _refit_groups,
    _with_refits,
    group_log_likelihood,
    group_weights,
)


@pytest.fixture(scope="module")
def pr2():
    """Motion-capture points on a URDF arm with masses, declaring [compliance]."""
    return load_dataset("pr2-mocap")


def _blocks(dataset) -> set[str]:
    return {b.name for b in model_for(dataset).layout.blocks}


def test_a_variant_switches_on_the_joint_models_it_names_and_no_others(pr2):
    assert pr2.compliance_settings is not None and pr2.encoder_settings is None
    assert variant_name(pr2) == "iid+compliance"
    plain = model_variant(pr2, "iid")  # the geometric model: the declared compliance off
    assert plain.compliance_settings is None and "compliance" not in _blocks(plain)
    same = model_variant(pr2, "iid+compliance")
    assert same.compliance_settings == pr2.compliance_settings and "compliance" in _blocks(same)
    both = model_variant(pr2, "student-t + encoder")
    assert both.compliance_settings is None and both.encoder_settings == {}
    assert {"encoder", "lambda_points"} <= _blocks(both) and "compliance" not in _blocks(both)
    assert model_for(both).error_models == {"points": "student-t"}
    assert variant_name(both) == "student-t+encoder"
    assert pr2.encoder_settings is None  # the dataset itself is unchanged
    # what calibrate warns: the joints each declared joint model leaves out, the file named
    notes = joint_model_notes(pr2)
    assert len(notes) == 1 and notes[0].startswith(f"{pr2.source}: [compliance] no compliance")
    assert "torso_lift_joint" in notes[0] and joint_model_notes(plain) == []


def test_the_default_list_toggles_each_joint_model_that_applies(pr2):
    assert model_variants_for(pr2) == (
        "iid+compliance", "student-t+compliance", "iid", "iid+compliance+encoder"
    )  # fmt: skip
    # a DH arm has no masses (no compliance); lengths take no joint models (yet)
    assert model_variants_for(load_dataset("six-dof-tracker")) == (
        "iid",
        "student-t",
        "iid+encoder",
    )
    paper = load_dataset("paper")
    assert model_variants_for(paper) == ("iid", "seating", "seating-scale", "student-t")
    declared = dataclasses.replace(
        load_dataset("six-dof-tracker"), encoder_settings={"harmonics": [1, 2]}
    ).with_error_model("student-t")
    assert model_variants_for(declared) == ("iid+encoder", "student-t+encoder", "student-t")
    assert model_variant(declared, "iid+encoder").encoder_settings == {"harmonics": [1, 2]}


@pytest.mark.parametrize(
    ("dataset", "name", "message"),
    [
        ("six-dof-tracker", "iid+backlash", r"unknown joint model 'backlash'.*compliance, encoder"),
        ("six-dof-tracker", "iid+encoder+encoder", "a part repeated"),
        ("six-dof-tracker", "gauss+encoder", "unknown error model 'gauss'"),
        ("six-dof-tracker", "", "expected a name like iid or iid\\+compliance"),
        ("six-dof-tracker", "iid+compliance", r"\[compliance\] needs the arm's masses"),
        ("paper", "iid+encoder", r"\[encoder\] is a model of points"),
    ],
)
def test_names_a_dataset_cannot_take_are_refused(dataset, name, message):
    with pytest.raises(DataError, match=message):
        model_variant(load_dataset(dataset), name)


def test_compare_models_refuses_a_bad_name_before_any_fit(tmp_path, capsys):
    with pytest.raises(DataError, match="is a model of points"):
        compare_models(load_dataset("paper"), ["iid", "iid+encoder"])
    with pytest.raises(DataError, match="two or more distinct models"):
        compare_models(load_dataset("paper"), ["iid"])
    out = tmp_path / "models"
    argv = ["compare-models", "six-dof-tracker", "--error-models", "iid,iid+backlash"]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown joint model 'backlash'" in err, err
    assert not out.exists()


@pytest.mark.parametrize("error_model", ["iid", "seating"])
def test_a_groups_weights_take_off_exactly_its_share_of_the_likelihood(error_model):
    """The oracle: the log-likelihood of the data with the group's measurements removed."""
    ds = load_dataset("paper").with_error_model(error_model)
    model = model_for(ds)
    data = model.check_data(ds.measurements("calibration"))
    x = jnp.asarray(prior_for(ds, model).mean) + 1e-4
    groups = group_log_likelihood(model, np.asarray(x)[None, None], data)[1]
    group = groups[3]
    weights = group_weights(model, data, x, group)
    assert set(weights) == {"lengths"} and 0 < weights["lengths"].sum() < weights["lengths"].size
    pointwise = model.pointwise_log_likelihood(x, data)["lengths"]
    taken = float(
        np.sum(weights["lengths"] * np.stack(pointwise, axis=-1).reshape(weights["lengths"].shape))
    )
    kind = model.term("lengths").kind
    keep = np.flatnonzero(np.asarray(kind.groups(data["lengths"])) != group.split(":", 1)[1])
    reduced = model.check_data({"lengths": kind.take(data["lengths"], keep)})
    full = float(model.log_likelihood(x, data))
    assert taken == pytest.approx(full - float(model.log_likelihood(x, reduced)), rel=1e-10)


OPTIONS = dict(num_chains=2, num_warmup=300, num_samples=600)


@pytest.fixture(scope="module")
def paper_nuts():
    """The paper's calibration (iid) and its exact posterior."""
    cal = calibrate(load_dataset("paper"))
    nuts, diag = cal.exact_posterior(jax.random.PRNGKey(0), **OPTIONS)
    assert diag["trustworthy"]
    return cal, nuts


def test_bridge_sampling_evidence_is_laplaces_on_a_near_gaussian_posterior(paper_nuts):
    """The paper's posterior under iid errors is close to Gaussian (440 lengths, 10
    parameters): bridge sampling from the NUTS draws and Laplace at the mode agree to a
    fraction of a nat, with a Monte Carlo error of hundredths."""
    cal, nuts = paper_nuts
    laplace = fit_laplace_map(cal.model, cal.data, cal.prior, init=cal.fsbm)
    by_laplace = laplace_evidence(cal.model, cal.data, cal.prior, laplace)
    bridge = bridge_evidence(jax.random.PRNGKey(3), cal.model, cal.data, cal.prior, nuts)
    assert bridge["se"] < 0.1 and abs(bridge["log_evidence"] - by_laplace) < 0.5, (
        bridge,
        by_laplace,
    )
    with pytest.raises(DataError, match="has no draws"):
        bridge_evidence(jax.random.PRNGKey(3), cal.model, cal.data, cal.prior, cal.fsbm)


def test_an_exact_refit_agrees_with_psis_where_psis_is_reliable(paper_nuts):
    """The most influential group of those PSIS estimates reliably (k < 0.7), refitted exactly
    (NUTS on the posterior without it): its elpd is PSIS's within the Monte Carlo error of
    both, where the posterior with it predicts it p_i nats better (3.3 on the paper, iid)."""
    cal, nuts = paper_nuts
    options = OPTIONS
    ll, groups = group_log_likelihood(cal.model, nuts.draws, cal.data)
    loo = _arviz.loo(ll, groups)
    flat = ll.reshape(-1, ll.shape[-1])
    lppd = scipy.special.logsumexp(flat, axis=0) - np.log(flat.shape[0])
    influence = np.where(loo["pareto_k"] < 0.7, lppd - loo["elpd_i"], -np.inf)
    index = int(np.argmax(influence))
    assert influence[index] > 2.0
    forced = {**loo, "good_k": 0.5}  # that group alone above the threshold: refitted
    forced["pareto_k"] = np.where(np.arange(len(groups)) == index, 1.0, 0.0)
    refits = _refit_groups(jax.random.PRNGKey(1), cal, forced, groups, 5, options)
    ((group, refit),) = refits.items()
    assert group == groups[index]
    assert refit["elpd"] == pytest.approx(loo["elpd_i"][index], abs=0.5)
    assert refit["seconds"] > 0 and refit["pareto_k"] == 1.0


def test_groups_beyond_the_refit_limit_or_untrustworthy_stay_unresolved():
    groups = ["lengths:a", "lengths:b", "lengths:c"]
    loo = {
        "elpd": -6.0, "se": 1.0, "p": 2.0, "good_k": 0.7,
        "pareto_k": np.array([0.2, 0.9, 1.3]), "elpd_i": np.array([-1.0, -2.0, -3.0]),
    }  # fmt: skip
    refits = {"lengths:c": {"elpd": -4.0, "psis_elpd": -3.0, "trustworthy": True, "problems": []}}
    merged = _with_refits(loo, groups, refits)
    assert merged["unresolved"] == ["lengths:b"]
    assert merged["elpd"] == -7.0 and merged["p"] == 3.0  # p = lppd - elpd, lppd unchanged
    np.testing.assert_allclose(merged["elpd_i"], [-1.0, -2.0, -4.0])
    refits["lengths:c"]["trustworthy"] = False
    assert _with_refits(loo, groups, refits)["unresolved"] == ["lengths:b", "lengths:c"]
    refits["lengths:c"].update(trustworthy=False, problems=["R-hat 1.2"])
    notes = _loo_notes("iid", _with_refits(loo, groups, refits), 3)
    assert any("refit without lengths:c fails its diagnostics (R-hat 1.2)" in n for n in notes)
    assert any("unreliable for 2 of 3 groups" in n for n in notes)
