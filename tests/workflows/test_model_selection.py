"""The models compare-models compares: noise models with the joint models they switch on, the
default list, and the names refused before any fit. (The comparisons themselves run in the
error models' slow tests: tests/model/test_student.py, test_seating.py, test_encoders.py.)"""

import dataclasses

import pytest

from bayesarm import DataError, compare_models, load_dataset, model_for
from bayesarm.cli import main
from bayesarm.model.registry import (
    joint_model_notes,
    model_variant,
    model_variants_for,
    variant_name,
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
