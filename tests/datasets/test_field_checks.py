"""Dataset fields of the wrong type or range named with file and key, implausible sizes refused
or warned, the public API's refusal of wrong arguments, and the CSV reader's behaviour at scale."""

import shutil

import numpy as np
import pytest

from bayesarm import DataError, load_dataset
from bayesarm.datasets import BUNDLED
from bayesarm.datasets import text as csv_text
from bayesarm.measurements.plausibility import SCALE_WARN, scale_ratios

from helpers import edited_dataset

PAPER_FREE = 'free = ["a2", "a3", "d3", "alpha1", "alpha2", "gamma2", "gamma3", "beta2"]'


@pytest.mark.parametrize(
    ("name", "old", "new", "message"),
    [
        # class 1: wrong TOML types where a string is expected
        ("paper", 'length_unit = "m"', "length_unit = [1, 2]", r"\[arm\]: length_unit = \[1, 2\]"),
        ("paper", 'unit = "deg"', "unit = {a = 1}", r"\[readings\]: unit = \{'a': 1\}; expected"),
        ("paper", 'name = "paper"', "name = 5", r"dataset.toml: name must be a string, got 5"),
        ("paper", 'file = "artifact.csv"', 'file = ""', r"\[artifact\] file must be a file name"),
        (
            "paper",
            'file = "readings.csv"',
            'file = "r.csv"',
            r"dataset.toml: \[readings\] file = 'r.csv': .*r.csv is not a file",
        ),
        # class 4: a joint with a or d missing is not silently 0
        (
            "paper",
            "{ alpha = 0.0000, a = 0.295, d = 0.000,",
            "{ alpha = 0.0000, d = 0.000,",
            r"\[arm\] joints\[1\]: missing a; every joint needs alpha, a, d, gamma",
        ),
        # class 5: range errors of [prior] and [arm] free, named with file and key, at load
        ("paper", "length_sd_mm = 1.0", "length_sd_mm = -1.0", r"toml: prior length_sd_mm must"),
        ("paper", "angle_sd_rad = 0.00314", "angle_sd_rad = 0", r"toml: prior angle_sd_rad must"),
        ("paper", "rho = 0.0", "rho = 1.0", r"toml: prior correlation rho must lie in \(-1, 1\)"),
        ("paper", PAPER_FREE, 'free = ["q7"]', r"toml: \[arm\] free: unknown parameter name 'q7'"),
        (
            "paper",
            PAPER_FREE,
            'free = ["a2", "a2"]',
            r"toml: \[arm\]: free parameters listed twice",
        ),
        (
            "six-dof-tracker",
            "[prior]",
            "[prior]\nbase_translation_sd_m = 0.0",
            r"toml: prior base_translation_sd_m must be a positive number, got 0.0",
        ),
        # class 4: sizes no arm error explains (units)
        (
            "six-dof-tracker",
            'unit = "mm"',
            'unit = "m"',
            r"toml: the measured points' spread is 99\d\.\d times what the nominal arm gives.*"
            r"check the \[points\] unit",
        ),
        (
            "paper",
            'unit = "mm"',
            'unit = "m"',
            r"toml: the artifact's lengths are 100\d times .*\[artifact\] unit and the arm's",
        ),
    ],
)
def test_bad_fields_name_the_file_and_key(tmp_path, name, old, new, message):
    folder = edited_dataset(tmp_path, name, "dataset.toml", old, new)
    with pytest.raises(DataError, match=message) as err:
        load_dataset(folder)
    assert "\n" not in str(err.value)


def test_bundled_data_are_at_the_arms_scale():
    for name in BUNDLED:
        if name == "pr2-mocap":
            # its markers sit 8-11 cm past the tool frame the nominal arm is given (their point
            # is unknown, tool_sd_mm = 200): its spread is larger by design, and loading it
            # (free = "auto" over 59 deviations) is the reproducibility test's
            continue
        for ratio in scale_ratios(load_dataset(name)).values():
            assert abs(ratio - 1.0) < 2e-3, (name, ratio)


def test_a_wrong_nominal_link_is_warned(tmp_path):
    # a3 = 0.305 m written as 0.505: lengths still possible, but 1/SCALE_WARN off the arm's.
    folder = edited_dataset(tmp_path, "paper", "dataset.toml", "a = 0.305,", "a = 0.505,")
    notes = load_dataset(folder).plausibility()
    assert len(notes) == 1 and "the artifact's lengths are 0.77" in notes[0], notes
    assert scale_ratios(load_dataset(folder))["lengths"] < 1 / SCALE_WARN


def _write_csv(path, header, rows):
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows))
    return path


def test_csv_reader_columns_rows_and_blank_lines(tmp_path, monkeypatch):
    monkeypatch.setattr(csv_text, "_CHUNK", 3)  # several chunks, a bad cell in a later one
    rows = [f"{i}, {i * 0.5} ,1e-3" for i in range(1, 8)]
    rows.insert(2, "")
    rows.insert(4, " , , ")
    path = _write_csv(tmp_path / "t.csv", "id,x,y", rows)
    table = csv_text.read_csv(path, ["id", "x", "y"], {"id"})
    assert table["id"].dtype == np.int64 and table["id"].tolist() == list(range(1, 8))
    np.testing.assert_array_equal(table["x"], 0.5 * np.arange(1, 8))
    assert table.rows.tolist() == [2, 3, 5, 7, 8, 9, 10]  # the header is row 1
    assert table.at(3, "x") == f"{path}, row 7, column x"


@pytest.mark.parametrize(
    ("row", "message"),
    [
        # Python's float takes 1_0 (numpy's parser does not: the cell-by-cell path), abc is bad
        ("7,1_0,abc", r"t.csv, row 9, column y: 'abc' is not a number"),
        ("99999999999999999999,1,2", r"row 9, column id: 99999999999999999999 is too large"),
        ("7.0,1,2", r"row 9, column id: '7.0' is not an integer"),
        ("7,1e400,2", r"row 9, column x: 1e400 is not finite"),
    ],
)
def test_csv_reader_names_the_first_bad_cell(tmp_path, monkeypatch, row, message):
    monkeypatch.setattr(csv_text, "_CHUNK", 3)  # the bad cell in a later chunk than the first
    rows = [f"{i},{i * 0.5},1e-3" for i in range(1, 9)]
    rows[7] = row  # file row 9
    path = _write_csv(tmp_path / "t.csv", "id,x,y", rows)
    with pytest.raises(DataError, match=message):
        csv_text.read_csv(path, ["id", "x", "y"], {"id"})


def test_csv_reader_encodings(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(b"\xef\xbb\xbfid,x\n1,2.5\n")  # Excel's UTF-8 with a byte-order mark
    assert csv_text.read_csv(path, ["id", "x"], {"id"})["x"].tolist() == [2.5]
    path.write_bytes(b"id,x\n1,2.5\n2,3\xb05\n")  # Latin-1 degree sign
    with pytest.raises(DataError, match=r"t.csv: not UTF-8 text \(byte 14: b'\\xb05\\n'\)"):
        csv_text.read_csv(path, ["id", "x"], {"id"})


def test_absurd_sizes_are_refused_before_they_overflow(tmp_path):
    folder = edited_dataset(tmp_path, "paper", "artifact.csv", "1,40.609,", "1,1e200,")
    with pytest.raises(DataError, match=r"hole coordinates: 1e\+197 m .* is beyond 1e\+06 m"):
        load_dataset(folder)
    shutil.rmtree(folder)
    folder = edited_dataset(tmp_path, "paper", "dataset.toml", "a = 0.295,", "a = 1e300,")
    with pytest.raises(DataError, match=r"joints\[1\]\.a: 1e\+300 m is beyond 1e\+06 m"):
        load_dataset(folder)
    shutil.rmtree(folder)
    folder = edited_dataset(
        tmp_path, "paper", "dataset.toml", "length_sd_mm = 1.0", "length_sd_mm = 1e300"
    )
    with pytest.raises(DataError, match=r"prior sds up to 1e\+297 \(m, rad\) are too large"):
        load_dataset(folder)


def _api_calls():
    """``(call, message)``: public functions given an argument of the wrong type or range."""
    import jax

    import bayesarm as ba
    from bayesarm.validation import load_problem

    ds = ba.paper_dataset()
    model, data = ba.model_for(ds), ds.measurements("calibration")
    prior = ba.prior_for(ds)
    post = prior.to_posterior()
    key = jax.random.PRNGKey(0)
    return [
        (lambda: ba.model_for("paper"), r"model_for: dataset: expected a Dataset"),
        (lambda: ba.prior_for(ds.angles), r"prior_for: dataset: expected a Dataset"),
        (lambda: ba.identifiability("paper"), r"identifiability: dataset: expected a Dataset"),
        (lambda: ba.fit_mle("model", data), r"fit_mle: model: expected a Model"),
        (lambda: ba.fit_regression(None, data), r"fit_regression: model: expected a Model"),
        (lambda: ba.fit_fsbm(model, data, prior, mle=5), r"fit_fsbm: mle: expected a Posterior"),
        (lambda: ba.fit_laplace_map(1, data, prior, init=post), r"fit_laplace_map: model"),
        (lambda: ba.fit_nuts(5, model, data, prior, fsbm=post), r"fit_nuts: rng_key must be"),
        (
            lambda: ba.fit_nuts(key, model, data, prior, fsbm=post, num_chains=True),
            r"NUTS: num_chains must be an integer >= 1, got True",
        ),
        (
            lambda: ba.compare(ds, num_samples="1000"),
            r"NUTS: num_samples must be an integer >= 1, got '1000'",
        ),
        (lambda: ba.calibrate(ds, k=True), r"k \(the bounds' number of sds\) must be a positive"),
        (lambda: ba.calibrate(ds, k=-1), r"k \(the bounds' number of sds\) must be a positive"),
        (lambda: ba.predict(model, post, data, k=0), r"must be a positive number, got 0"),
        (lambda: post.marginal("a2"), r"marginal: names must be a list of names, got 'a2'"),
        (lambda: post.marginal(["a9"]), r"has no parameter\(s\) \['a9'\]"),
        (lambda: post.value("a9"), r"has no parameter 'a9'"),
        (lambda: ba.mcmc_diagnostics(post), r"has no draws"),
        (lambda: ba.mcmc_diagnostics({}), r"mcmc_diagnostics: posterior: expected a Posterior"),
        (lambda: ba.gaussian_metrics(post, "x"), r"gaussian_metrics: reference: expected"),
        (lambda: ba.to_inference_data(None), r"to_inference_data: posterior: expected"),
        (lambda: ba.load_draws(5), r"load_draws: path: expected a str or PathLike"),
        (lambda: ba.load_dataset(5), r"load_dataset: expected a folder"),
        (lambda: load_problem(["paper"]), r"load_problem: expected paper"),
        (lambda: ba.predicted_lengths([0.0] * 3, ds.arm, data["lengths"]), r"shape \(8,\)"),
        (lambda: ba.predicted_lengths([0.0] * 8, "arm", data["lengths"]), r"arm: expected a"),
        (lambda: ba.length_residuals([0.0] * 8, ds.arm, ds.angles), r"data: expected a Length"),
        (lambda: ba.probe_positions("table", ds.angles), r"probe_positions: table: expected"),
        (lambda: ba.forward_kinematics(ds.arm.nominal, ds.angles[:, :2]), r"readings \(\.\.\."),
        (lambda: ba.sensitivity(ds, rhos=0.2), r"rhos must be a sequence of numbers, got 0.2"),
        (lambda: ba.block_correlation("abc", 0.1), r"blocks must be one label per parameter"),
        (lambda: ba.block_correlation(["a"], True), r"rho must lie in \(-1, 1\), got True"),
        (lambda: ba.Arm(nominal=ds.arm.nominal, free=5), r"free must be a list of parameter"),
        (lambda: ba.calibrated_urdf(ds.arm), r"calibrated_urdf: arm: expected a UrdfArm"),
        (lambda: ba.compare_models(ds, "iid"), r"error_models must be a list of names"),
    ]


def test_the_api_refuses_wrong_arguments_with_data_errors():
    """Issue 15 class 8: a DataError naming the function and argument, never an AttributeError,
    TypeError or KeyError from inside."""
    for call, message in _api_calls():
        with pytest.raises(DataError, match=message):
            call()


def test_identical_points_are_refused_naming_the_file(tmp_path):
    folder = tmp_path / "ds"
    shutil.copytree(BUNDLED["six-dof-tracker"], folder)
    lines = (folder / "points.csv").read_text().splitlines()
    first = lines[1].split(",", 1)[1]
    body = [f"{line.split(',', 1)[0]},{first}" for line in lines[1:]]
    (folder / "points.csv").write_text("\n".join([lines[0], *body]) + "\n")
    with pytest.raises(DataError, match=r"dataset.toml: the points' probe positions lie on one"):
        load_dataset(folder)
