"""Identifiability of the paper's arm from its lengths (shared/REPRODUCTION.md, issue 6)."""

import json

import numpy as np
import pytest

from bayesarm import Arm, Dataset
from bayesarm.analysis.identifiability import all_parameters, free_set_advice, identifiability
from bayesarm.cli import main

from helpers import six_joint_arm


@pytest.fixture(scope="module")
def ident(paper):
    return identifiability(paper)


def test_paper_arm_has_rank_nine(ident):
    assert len(ident.names) == 15 and ident.rank == 9
    assert set(ident.no_effect) == {"d1", "gamma1", "beta1", "alpha3", "beta3"}
    assert ident.collinear_groups == (("d2", "d3"),)
    assert "a1" in ident.identifiable_set and len(ident.identifiable_set) == 9
    s = ident.singular_values / ident.singular_values[0]
    assert s[8] > 0.05 and s[9] < 1e-12  # a clean gap: rank 9 is not a threshold artefact


def test_a1_is_identifiable_and_lowers_the_regression_rms(paper, ident):
    advice = free_set_advice(paper, ident)
    assert advice["free_rank"] == 8 and advice["not_identifiable"] == []
    assert list(advice["could_free"]) == ["a1"]  # found by itself, nothing else
    a1 = advice["could_free"]["a1"]
    assert round(a1["rms_mm"]["calibration"], 3) == 1.453
    assert round(a1["rms_mm"]["verification"], 3) == 1.763
    assert round(a1["deviation"] * 1e3, 1) == 1.2
    assert round(advice["rms_mm"]["calibration"], 3) == 1.485


def test_a_collinear_free_set_is_reported(paper):
    ds = paper.with_arm(paper.arm.with_free((*paper.arm.free, "d2")))
    advice = free_set_advice(ds, identifiability(ds))
    assert advice["free_rank"] == 8
    assert set(advice["not_identifiable"]) == {"d2", "d3"}
    assert advice["could_free"] == {}


def test_all_parameters_order():
    assert all_parameters(Arm(nominal=np.zeros((2, 5)), free=("a1",))) == (
        "alpha1",
        "a1",
        "d1",
        "gamma1",
        "beta1",
        "alpha2",
        "a2",
        "d2",
        "gamma2",
        "beta2",
    )


def test_six_joint_arm_rank_is_below_thirty():
    """A random design on a 6-joint arm: base and last-link parameters still do not move lengths."""
    arm = six_joint_arm()
    rng = np.random.default_rng(0)
    angles = rng.uniform(-np.pi, np.pi, (60, 6))
    ds = Dataset(
        arm=arm,
        holes=rng.uniform(0, 0.3, (4, 3)),
        hole_ids=np.arange(1, 5),
        angles=angles,
        pose_config=np.repeat(np.arange(15), 4),
        pose_hole=np.tile(np.arange(1, 5), 15),
        verification_holes=(4,),
    )
    ident = identifiability(ds)
    assert ident.rank < 30
    assert {"d1", "gamma1"} <= set(ident.no_effect)


def test_identify_cli(tmp_path, capsys):
    assert main(["identify", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "rank 9" in out and "a1 is identifiable too but not free" in out
    rep = json.loads((tmp_path / "identify.json").read_text())
    assert rep["rank"] == 9 and rep["collinear_groups"] == [["d2", "d3"]]
    assert list(rep["free_set"]["could_free"]) == ["a1"]
    # free = "auto": the paper's eight plus a1, with d2 for the collinear d2/d3 (gamma before
    # a and d before the angles; of the pair the first in the table's order).
    assert rep["auto_free"] == [
        "alpha1",
        "a1",
        "alpha2",
        "a2",
        "d2",
        "gamma2",
        "beta2",
        "a3",
        "gamma3",
    ]
    assert 'free = "auto" (preference order) chooses: alpha1, a1' in out


@pytest.mark.slow
def test_identify_a_subset_of_parameters(tmp_path, capsys):
    # The free set is judged beside the subset (it used to fail: tuple.index(x): x not in tuple).
    assert main(["identify", "--params", "a2,a3", "--out", str(tmp_path / "out")]) == 0
    rep = json.loads((tmp_path / "out" / "identify.json").read_text())
    assert rep["names"][:2] == ["a2", "a3"] and rep["free_set"]["free_rank"] == 8
