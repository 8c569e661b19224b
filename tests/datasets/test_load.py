"""The bundled paper dataset and the validation of dataset files."""

import numpy as np
import pytest

from bayesarm import DataError, Dataset, LengthData, load_dataset

from helpers import copy_paper_dataset, edited_dataset


def test_paper_dataset_matches_the_paper(paper):
    # Table VII: 44 configurations x 6 holes; sec. 5.4: 15 lengths from 63.658 to 508.683 mm.
    assert paper.num_configurations == 44
    assert paper.angles.shape == (264, 3)
    lengths = sorted(paper.artifact_lengths().values())
    assert len(lengths) == 15
    assert round(lengths[0] * 1e3, 3) == 63.658
    assert round(lengths[-1] * 1e3, 3) == 508.683
    assert round(paper.artifact_lengths()[(1, 4)] * 1e3, 3) == 63.658  # L14, sec. 6.2.3
    assert round(paper.artifact_lengths()[(1, 6)] * 1e3, 3) == 508.683
    cal, ver = paper.lengths("calibration"), paper.lengths("verification")
    assert (cal.num_lengths, ver.num_lengths) == (440, 220)  # sec. 6.1
    assert set(ver.hole_b.tolist()) == {6} and 6 not in set(cal.hole_a) | set(cal.hole_b)
    assert paper.lengths("all").num_lengths == 660
    # Table VII's first row, degrees -> rad.
    np.testing.assert_allclose(np.rad2deg(paper.angles[0]), [255.78, 53.46, 73.62], rtol=1e-14)
    assert paper.arm.free == ("a2", "a3", "d3", "alpha1", "alpha2", "gamma2", "gamma3", "beta2")
    assert paper.arm.nominal[2, 2] == 0.050  # mirrored convention, see dataset.toml


def _corrupt(tmp_path, file, old, new):
    return edited_dataset(tmp_path, "paper", file, old, new)


@pytest.mark.parametrize(
    ("file", "old", "new", "message"),
    [
        (
            "readings.csv",
            "1,1,255.78,53.46,73.62",
            "1,1,nan,53.46,73.62",
            r"readings.csv, row 2, column q1: nan is not finite",
        ),
        (
            "readings.csv",
            "1,1,255.78,53.46,73.62",
            "1,1,255.78,inf,73.62",
            r"row 2, column q2: inf is not finite",
        ),
        (
            "readings.csv",
            "1,1,255.78,53.46,73.62",
            "1,1,255.78,53.46",
            r"readings.csv, row 2: 4 values, expected 5",
        ),
        (
            "readings.csv",
            "1,1,255.78,53.46,73.62",
            "1,9,255.78,53.46,73.62",
            r"row 2, column hole: hole 9 is not in artifact.csv",
        ),
        (
            "readings.csv",
            "1,2,211.32",
            "1,1,211.32",
            r"row 3: configuration 1, hole 1 already read",
        ),
        (
            "readings.csv",
            "1,1,255.78",
            "x,1,255.78",
            r"row 2, column configuration: 'x' is not an integer",
        ),
        (
            "readings.csv",
            "configuration,hole,q1,q2,q3",
            "configuration,hole,q1,q2",
            r"header is configuration,hole,q1,q2; expected configuration,hole,q1,q2,q3",
        ),
        (
            "artifact.csv",
            "2,232.819",
            "1,232.819",
            r"artifact.csv, row 3, column hole: hole 1 is listed twice",
        ),
        (
            "dataset.toml",
            'unit = "deg"',
            'unit = "rad"',
            r"column q1: 255.78 exceeds 2 pi, but readings are declared in rad",
        ),
        ("dataset.toml", '"beta2"]', '"beta2", "theta4"]', r"unknown parameter name 'theta4'"),
        ("dataset.toml", '"beta2"]', '"beta2", "a7"]', r"joint 7 does not exist"),
        (
            "dataset.toml",
            "verification_holes = [6]",
            "verification_holes = [1, 2, 3, 4, 5]",
            r"the calibration split is empty",
        ),
        (
            "dataset.toml",
            "verification_holes = [6]",
            "verification_holes = [7]",
            r"verification hole\(s\) \[7\] are not artifact holes",
        ),
        ("dataset.toml", "rho = 0.0", "rhoo = 0.0", r"unknown key\(s\) rhoo in \[prior\]"),
        ("dataset.toml", 'unit = "mm"', 'unit = "inch"', r"unit = 'inch'; expected one of m, mm"),
        ("dataset.toml", "[split]", "[split\n", r"not valid TOML"),
        ("dataset.toml", "gamma = 2.5133", 'gamma = "x"', r"joints\[1\].gamma: expected a number"),
    ],
)
def test_bad_files_are_named_with_row_and_column(tmp_path, file, old, new, message):
    folder = _corrupt(tmp_path, file, old, new)
    with pytest.raises(DataError, match=message):
        load_dataset(folder)


def test_artifact_with_one_hole(tmp_path):
    folder = copy_paper_dataset(tmp_path / "ds")
    lines = (folder / "artifact.csv").read_text().splitlines()
    (folder / "artifact.csv").write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(DataError, match="at least two holes"):
        load_dataset(folder)


def test_missing_dataset(tmp_path):
    with pytest.raises(DataError, match="dataset file not found"):
        load_dataset(tmp_path / "nothing")


def test_partial_configurations_give_only_measured_pairs(paper):
    keep = ~((paper.pose_config == 3) & (paper.pose_hole == 2))
    ds = Dataset(
        arm=paper.arm,
        holes=paper.holes,
        hole_ids=paper.hole_ids,
        angles=paper.angles[keep],
        pose_config=paper.pose_config[keep],
        pose_hole=paper.pose_hole[keep],
        verification_holes=(6,),
    )
    assert ds.lengths("calibration").num_lengths == 440 - 4
    assert ds.lengths("verification").num_lengths == 220 - 1


def test_from_pairs_shapes():
    with pytest.raises(DataError, match="must both have shape"):
        LengthData.from_pairs(np.zeros((3, 3)), np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(DataError, match="float64 is required"):
        LengthData.from_pairs(np.zeros((3, 3), np.float32), np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(DataError, match="length must have 3 entries"):
        LengthData.from_pairs(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(2))


def test_prior_settings_from_the_file(tmp_path):
    folder = _corrupt(
        tmp_path,
        "dataset.toml",
        "angle_sd_rad = 0.00314",
        "encoder_resolution_rad = 0.00628\nsd = { a2 = 0.0005, gamma3 = 0.01 }",
    )
    from bayesarm import prior_for

    ds = load_dataset(folder)
    prior = prior_for(ds)
    sd = dict(zip(prior.names, prior.sd, strict=True))
    assert sd["a2"] == 0.0005 and sd["gamma3"] == 0.01
    assert sd["alpha1"] == pytest.approx(0.00314, rel=1e-12) and sd["a3"] == 0.001


@pytest.mark.parametrize(
    ("new", "message"),
    [
        ("sd = { zz = 0.001 }", r"sd names zz, which are not parameters of the arm"),
        ("sd = { a2 = 0.0 }", r"\[prior\] sd.a2 must be a positive number, got 0.0"),
        ("sd = 3", r"\[prior\] sd must be a table"),
        ("angle_sd_rad = 0.1\nencoder_resolution_rad = 0.2", "not both"),
    ],
)
def test_bad_prior_settings(tmp_path, new, message):
    folder = _corrupt(tmp_path, "dataset.toml", "angle_sd_rad = 0.00314", new)
    with pytest.raises(DataError, match=message):
        load_dataset(folder)


def test_verification_pairs(tmp_path):
    folder = _corrupt(
        tmp_path,
        "dataset.toml",
        "verification_holes = [6]",
        "verification_holes = [6]\nverification_pairs = [[4, 1], [2, 5]]",
    )
    ds = load_dataset(folder)
    assert (ds.lengths("calibration").num_lengths, ds.lengths("verification").num_lengths) == (
        440 - 88,
        220 + 88,
    )
    ver = ds.lengths("verification")
    assert {(1, 4), (2, 5)} <= set(zip(ver.hole_a.tolist(), ver.hole_b.tolist(), strict=True))
    bad = _corrupt(
        tmp_path / "b", "dataset.toml", "verification_holes = [6]", "verification_pairs = [[1, 9]]"
    )
    with pytest.raises(DataError, match=r"verification pair \[1, 9\] is not two artifact holes"):
        load_dataset(bad)
    boolean = _corrupt(
        tmp_path / "c",
        "dataset.toml",
        "verification_holes = [6]",
        "verification_pairs = [[true, 2]]",
    )
    with pytest.raises(DataError, match=r"verification_pairs must be a list of \[hole, hole\]"):
        load_dataset(boolean)  # TOML true is no hole id (it was taken as hole 1)


def test_a_byte_order_mark_is_accepted(tmp_path):
    """Spreadsheets save UTF-8 with a BOM; every file reads the same with one."""
    folder = copy_paper_dataset(tmp_path / "ds")
    for name in ("dataset.toml", "artifact.csv", "readings.csv"):
        path = folder / name
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    ds = load_dataset(folder)
    np.testing.assert_array_equal(ds.lengths().length, load_dataset("paper").lengths().length)


@pytest.mark.parametrize("name", ["dataset.toml", "readings.csv"])
def test_non_utf8_text_is_named(tmp_path, name):
    folder = copy_paper_dataset(tmp_path / "ds")
    path = folder / name
    text = path.read_text()
    # A Latin-1 degree sign in a comment / a header, as an old editor would save it.
    path.write_bytes(
        ("# angles in \u00b0\n" if name.endswith(".toml") else "").encode("latin-1")
        + text.replace("configuration", "configuration\u00b0", 1).encode("latin-1")
    )
    with pytest.raises(DataError, match=rf"{name}: not UTF-8 text \(byte \d+: b'\\xb0"):
        load_dataset(folder)


def _without_section(toml: str, section: str) -> str:
    start = toml.index(f"[{section}]")
    end = toml.find("\n[", start + 1)
    return toml[:start] + (toml[end + 1 :] if end >= 0 else "")


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda t: "prior = [1, 2]\n" + _without_section(t, "prior"),
            "prior must be a table",
        ),
        (
            lambda t: t.replace('file = "artifact.csv"', "file = 5", 1),
            r"\[artifact\] file must be a file name",
        ),
        (
            lambda t: t.replace('file = "artifact.csv"', 'file = ["a.csv"]', 1),
            r"\[artifact\] file must be a file name",
        ),
    ],
)
def test_wrong_toml_types_are_named(tmp_path, edit, message):
    folder = copy_paper_dataset(tmp_path / "ds")
    path = folder / "dataset.toml"
    path.write_text(edit(path.read_text()))
    with pytest.raises(DataError, match=message):
        load_dataset(folder)


def test_implausible_angles_are_warned(tmp_path):
    """Legal but implausible (issue 15 class 4): a DH angle of 90 declared in rad, a reading of
    1e20 deg; the bundled data have none."""
    from bayesarm.datasets import paper_dataset

    assert paper_dataset().plausibility() == []
    folder = copy_paper_dataset(tmp_path / "ds")
    toml = (folder / "dataset.toml").read_text().replace("alpha = 1.5708", "alpha = 90.0", 1)
    (folder / "dataset.toml").write_text(toml)
    rows = (folder / "readings.csv").read_text().replace("1,1,255.78,", "1,1,1e20,", 1)
    (folder / "readings.csv").write_text(rows)
    notes = load_dataset(folder).plausibility()
    assert len(notes) == 2
    assert "[arm] joint 1: alpha = 90 rad is beyond a full turn (degrees given as rad?" in notes[0]
    assert "1 readings of revolute joints exceed two turns (joint q1" in notes[1]


def test_a_huge_field_is_one_line_naming_the_row(tmp_path):
    folder = _corrupt(tmp_path, "readings.csv", "1,1,255.78,53.46,73.62", "1,1," + "7" * 200_000)
    with pytest.raises(DataError, match=r"readings.csv, row 2: not a CSV table of numbers") as err:
        load_dataset(folder)
    assert "at most 131072 characters" in str(err.value) and "\n" not in str(err.value)


def test_a_file_beyond_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    from bayesarm.datasets import text

    folder = _corrupt(tmp_path, "readings.csv", "1,1,255.78", "1,1,255.78")
    monkeypatch.setattr(text, "MAX_FILE_BYTES", 1000)  # the paper's readings are ~30 kB
    with pytest.raises(DataError, match=r"MiB, more than the 0 MiB bayesarm reads from one"):
        load_dataset(folder)
