"""Every name in ``bayesarm.__all__``, called with wrong arguments, answers with a DataError
(issue 27 item 7's sweep; ``test_api_types.py`` holds the cases the issue lists by name).

For each public callable there is one valid call (``VALID``). Each of its arguments in turn is
replaced by values of the wrong type or shape, chosen from the valid value's type (a string for
a number, a number for a name, a string for an array, ...): every such call must raise
:class:`bayesarm.DataError`, not a foreign exception (TypeError, AttributeError, ...), and must
not be accepted silently. ``LEGAL`` lists the substitutions an argument does take (a path for a
dataset, None where None is the documented default). A public name neither swept nor listed in
``NOT_CALLABLE`` fails the coverage test, so a new function comes with its sweep.

Not covered, on purpose: calling with more positional arguments than a signature has (Python's
own TypeError before bayesarm runs), the fields of ``LengthData``/``PointData`` (JAX pytrees that
``Dataset.lengths``/``point_data`` build; every function taking them checks their type), and the
values (not the types) of the result types' fields (``Calibration``, ``Prediction``, ...: built
by bayesarm; their constructors check each field's type against its annotation).
"""

from __future__ import annotations

import dataclasses
import inspect
import tempfile
from pathlib import Path

import jax
import numpy as np
import pytest

import bayesarm as b
import bayesarm.datasets
from bayesarm import DataError

NOT_CALLABLE = {"KINDS", "NOISE_MODELS", "NORMALISATIONS", "PAPER_DATASET", "SPLITS"}
#: Exceptions the sweep does not call: their constructors take no arguments to get wrong.
NO_ARGUMENTS = {"BayesarmError", "DataError", "NumericalError", "paper_dataset"}
#: Pytrees bayesarm builds (see the module docstring).
PYTREES = {"LengthData", "PointData"}


class Context:
    """Valid arguments, built once."""

    def __init__(self, cal):
        self.cal, self.ds = cal, cal.dataset
        self.model, self.data, self.prior = cal.model, cal.data, cal.prior
        self.fsbm, self.mle = cal.fsbm, cal.mle
        self.key = jax.random.PRNGKey(0)
        self.lengths = self.ds.lengths("calibration")
        self.zero = np.zeros(self.ds.arm.num_free)
        self.readings = np.zeros((2, 3))
        self.tracker = b.load_dataset("six-dof-tracker")
        self.points = self.tracker.point_data("calibration")
        urdf = Path(bayesarm.datasets.__file__).parent / "ur5e_tracker" / "ur5e.urdf"
        self.urdf = (str(urdf), "world", "tool0")
        self.ur5e = b.read_urdf_arm(*self.urdf, free=("tool.x", "tool.y"))
        rng = np.random.default_rng(0)
        draws = self.fsbm.mean + 1e-6 * rng.normal(size=(2, 50, len(self.fsbm.names)))
        self.nuts = b.Posterior(names=self.fsbm.names, mean=self.fsbm.mean, draws=draws)
        self.ident = b.identifiability(self.ds)
        self.prediction = b.predict(self.model, self.fsbm, self.data["lengths"])
        self.spec = b.Specification({"lengths": b.Limit(a=2.5e-3, test_uncertainty=1e-4)})
        self.verification = b.verify(cal, self.spec, num_draws=200)
        self.spec_path = str(Path(tempfile.mkdtemp()) / "spec.toml")
        Path(self.spec_path).write_text("[lengths]\nmpe_a_um = 20\ntest_uncertainty_um = 1\n")


def _fields(obj):
    return [getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init], {}


def _fit(c):
    return [c.key, c.model, c.data, c.prior]


#: name -> c -> (positional arguments, keyword arguments) of a valid call.
VALID = {
    "AnisotropicSeating": lambda c: ([], {"floor_mm": 0.001}),
    "Seating": lambda c: ([], {"floor_mm": 0.001}),
    "SeatingScale": lambda c: ([], {"floor_mm": 0.001}),
    "StudentT": lambda c: ([], {"nu": 4.0}),
    "Iid": lambda c: ([], {}),
    "Lengths": lambda c: ([], {"holes": None}),
    "Points": lambda c: ([], {"sessions": None, "markers": None, "compliance": None}),
    "Sessions": lambda c: ([("s1", "s2")], {"joints": None, "base": True}),
    "Term": lambda c: ([b.Lengths()], {"noise_model": b.Iid()}),
    "Model": lambda c: ([c.ds.arm, (b.Term(b.Lengths()),)], {"normalisation": "gaussian"}),
    "Layout": lambda c: ([c.model.layout.blocks], {}),
    "Block": lambda c: (["arm", ("a",), "kinematic", ("m",)], {}),
    "Posterior": lambda c: ([("a", "b"), np.zeros(2)], {"cov": np.eye(2), "engine": "x"}),
    "Prior": lambda c: ([("a", "b"), np.zeros(2), np.eye(2)], {}),
    "Arm": lambda c: ([c.ds.arm.nominal, c.ds.arm.free], {"tool": c.ds.arm.tool}),
    "UrdfArm": lambda c: _fields(c.ur5e),
    "Dataset": lambda c: _fields(c.ds),
    "Calibration": lambda c: _fields(c.cal),
    "Identifiability": lambda c: _fields(c.ident),
    "Prediction": lambda c: _fields(c.prediction),
    "Comparison": lambda c: ([c.cal, c.nuts, c.nuts, {}, {}, {}, {}, {}], {"engines": {}}),
    "ModelComparison": lambda c: ([c.ds, {}, ["c1"], {}, "iid", "iid", ()], {}),
    "Kind": lambda c: ([], {}),
    "NoiseModel": lambda c: ([], {}),
    "SerialArm": lambda c: ([], {}),
    "block_correlation": lambda c: ([["a", "a", "b"], 0.2], {}),
    "Limit": lambda c: ([], {"a": 2e-5, "slope": 1e-5, "cap": 6e-5, "test_uncertainty": 2e-6}),
    "Specification": lambda c: ([{"lengths": b.Limit(a=1e-3)}], {"rule": "guarded", "name": "x"}),
    "Verification": lambda c: _fields(c.verification),
    "verify": lambda c: ([c.cal, c.spec], {"num_draws": 200, "seed": 0}),
    "load_specification": lambda c: ([c.spec_path], {}),
    "calibrate": lambda c: (
        [c.ds],
        {"normalisation": "gaussian", "k": 2.0, "prior": c.prior, "mle": c.mle, "expansion": "mle"},
    ),
    "calibrated_urdf": lambda c: ([c.ur5e], {}),
    "compare": lambda c: (
        [c.ds],
        {
            "normalisation": "gaussian",
            "k": 2.0,
            "seed": 0,
            "num_chains": 2,
            "num_warmup": 20,
            "num_samples": 20,
            "dense_mass": "auto",
            "num_khat_draws": 100,
            "expansion": "mle",
            "engines": ("fsbm",),
        },
    ),
    "compare_models": lambda c: (
        [c.ds, ["iid"]],
        {"seed": 0, "num_chains": 2, "num_warmup": 20, "num_samples": 20, "loo_refits": 0},
    ),
    "fit_fsbm": lambda c: ([c.model, c.data, c.prior], {"mle": c.mle, "expansion": "mle"}),
    "fit_laplace_map": lambda c: ([c.model, c.data, c.prior], {"init": c.fsbm}),
    "fit_mle": lambda c: ([c.model, c.data], {"init": c.mle, "gtol": 1e-6, "max_steps": 200}),
    "fit_regression": lambda c: ([c.model, c.data], {"init": None, "max_steps": 200}),
    "fit_nuts": lambda c: (
        _fit(c),
        {"fsbm": c.fsbm, "leave_out": None, "num_chains": 1, "num_warmup": 20, "num_samples": 20},
    ),
    "fit_svi": lambda c: (
        _fit(c),
        {"init": c.fsbm, "num_steps": 100, "num_particles": 1, "learning_rate": 0.02},
    ),
    "fit_pathfinder": lambda c: (
        _fit(c),
        {"init": c.fsbm, "num_paths": 1, "start_sd": 2.0, "maxiter": 5, "num_draws": 100},
    ),
    "fit_flow": lambda c: (
        _fit(c),
        {"init": c.fsbm, "num_steps": 100, "num_particles": 1, "num_draws": 100, "num_flows": 1},
    ),
    "forward_kinematics": lambda c: (
        [c.ds.arm.nominal, c.readings],
        {"tool": None, "convention": "generalized-dh", "prismatic": None},
    ),
    "link_transforms": lambda c: (
        [c.ds.arm.nominal, c.readings],
        {"convention": "generalized-dh", "prismatic": None},
    ),
    "probe_positions": lambda c: (
        [c.ds.arm.nominal, c.readings],
        {"tool": np.zeros(3), "convention": "generalized-dh", "prismatic": None},
    ),
    "free_set_advice": lambda c: ([c.ds, c.ident], {}),
    "fsbm_update": lambda c: (
        [lambda x: (np.zeros(x.size), -np.eye(x.size)), c.prior, c.fsbm.mean],
        {},
    ),
    "gaussian_metrics": lambda c: ([c.fsbm, c.mle], {}),
    "identifiability": lambda c: (
        [c.ds],
        {"names": None, "length_sd_mm": 1.0, "angle_sd_rad": 0.00314, "rtol": 1e-5},
    ),
    "k_for_level": lambda c: ([0.95], {}),
    "lambda_prior": lambda c: ([4.0, 1.5], {"what": "a length"}),
    "leave_one_session_out": lambda c: ([c.tracker], {}),
    "length_residuals": lambda c: ([c.zero, c.ds.arm, c.lengths], {}),
    "predicted_lengths": lambda c: ([c.zero, c.ds.arm, c.lengths], {}),
    "predicted_points": lambda c: (
        [np.zeros(c.tracker.arm.num_free), np.zeros(6), c.tracker.arm, c.points],
        {},
    ),
    "load_dataset": lambda c: (["paper"], {}),
    "load_draws": lambda c: (["draws.nc"], {"simulation": None}),
    "make_prior": lambda c: ([c.model], {}),
    "mcmc_diagnostics": lambda c: ([c.nuts], {}),
    "model_for": lambda c: ([c.ds], {"normalisation": "gaussian"}),
    "predict": lambda c: ([c.model, c.fsbm, c.data], {"k": 2.0, "given": None}),
    "prior_for": lambda c: ([c.ds], {"model": c.model}),
    "psis_khat": lambda c: (
        [c.key, lambda x: -0.5 * (x @ x), c.fsbm],
        {"num_draws": 100, "over_draws": False},
    ),
    "read_urdf_arm": lambda c: ([*c.urdf], {"free": ("tool.x",), "tool": (0.0, 0.0, 0.0)}),
    "recommend": lambda c: ([c.cal], {"exact": "never", "seed": 0}),
    "sample_nuts": lambda c: (
        [c.key, lambda x, d: -0.5 * (x @ x), None, ("a", "b")],
        {"shift": np.zeros(2), "chol": np.eye(2), "num_chains": 1, "num_warmup": 20},
    ),
    "sensitivity": lambda c: ([c.ds], {"rhos": (0.0,), "sigma_factors": (1.0,), "k": 2.0}),
    "to_inference_data": lambda c: ([c.nuts], {"model": c.model, "data": c.data, "seed": 0}),
}

#: Valid calls that are not made (their baseline needs what the sweep does not build); their
#: wrong arguments are still swept.
NO_BASELINE = {
    "compare",  # NUTS: minutes; the wrong arguments are refused before it
    "compare_models",
    "fit_nuts",
    "fit_svi",
    "fit_pathfinder",
    "fit_flow",
    "sample_nuts",
    "sensitivity",
    "leave_one_session_out",  # six-dof-tracker has no sessions: a DataError of its own
    "load_draws",  # no such file: a DataError of its own
    "Kind",  # interfaces: a DataError whatever the arguments
    "NoiseModel",
    "SerialArm",
}

#: (name, argument) -> labels of substitutions the argument takes (documented meanings).
LEGAL = {
    ("calibrate", 0): {"None"},  # the paper's dataset
    ("compare", 0): {"None"},
    ("sensitivity", 0): {"None"},
    ("load_dataset", 0): {"None", "text"},  # the paper's dataset; a path (refused: not found)
    ("load_draws", 0): {"text"},
    ("Posterior", 1): {"numbers"},
    ("Prior", 1): {"numbers"},
    ("Block", 0): {"text"},
    ("Posterior", "engine"): {"text"},
    ("lambda_prior", "what"): {"text"},
    ("read_urdf_arm", 1): {"text"},  # another link name: refused as not in the URDF
    ("read_urdf_arm", 2): {"text"},
    ("block_correlation", 0): {"numbers", "list"},  # labels of any kind
    ("Dataset", 7): {"numbers"},  # verification holes 1 and 2 (whole numbers, as CSV gives)
    ("Prediction", 1): {"text", "number", "None"},  # the measurements' data, any kind's
    ("sensitivity", "rhos"): {"numbers"},
    ("sensitivity", "sigma_factors"): {"numbers"},
    ("Sessions", 0): {"numbers"},  # session labels read as text
    ("sample_nuts", 2): {"text", "number", "numbers", "array"},  # passed to the density as is
}


#: Result types: their constructors check each field's type, not its value or shape, nor the
#: contents of its containers (the module docstring).
RESULT_TYPES = {
    "Calibration",
    "Comparison",
    "ModelComparison",
    "Prediction",
    "Identifiability",
    "Verification",
}
VALUES_NOT_CHECKED = {"nan", "array", "list", "numbers"}


def _defaults_none(name, slot) -> bool:
    """Whether the argument's default is None or its annotation names None (a legal value)."""
    params = list(inspect.signature(getattr(b, name)).parameters.values())
    named = [p for p in params if p.name == slot]
    if not isinstance(slot, int) and not named:
        return False  # passed through **options
    param = params[slot] if isinstance(slot, int) else named[0]
    return param.default is None or "None" in str(param.annotation)


def _bad_values(valid):
    """(label, value) of the wrong kind for an argument whose valid value is ``valid``."""
    text, number, numbers = ("text", "x"), ("number", 3.5), ("numbers", [1.0, 2.0])
    none, array, flag = ("None", None), ("array", np.zeros((2, 2, 2))), ("flag", True)
    if isinstance(valid, bool):
        return [text, number, none]
    if isinstance(valid, int | float | np.floating):
        return [text, none, numbers, ("nan", float("nan")), flag]
    if isinstance(valid, str):
        return [number, none, ("list", ["a"])]
    if isinstance(valid, tuple | list) and valid and all(isinstance(v, str) for v in valid):
        return [text, number, none, ("list", [1.0])]
    if isinstance(valid, np.ndarray | jax.Array):
        return [text, none, array, flag]
    return [text, number, none, numbers]


def _cases():
    cases = []
    for name in VALID:
        for slot in _SLOTS[name]:
            cases.append(pytest.param(name, slot, id=f"{name}-{slot}"))
    return cases


#: The arguments a valid call passes, by position or keyword (listed here so that the cases are
#: known at collection, before any fixture is built).
_SLOTS = {
    "AnisotropicSeating": ["floor_mm"],
    "Seating": ["floor_mm"],
    "SeatingScale": ["floor_mm"],
    "StudentT": ["nu"],
    "Iid": [],
    "Lengths": ["holes"],
    "Points": ["sessions", "markers", "compliance"],
    "Sessions": [0, "joints", "base"],
    "Term": [0, "noise_model"],
    "Model": [0, 1, "normalisation"],
    "Layout": [0],
    "Block": [0, 1, 2, 3],
    "Posterior": [0, 1, "cov", "engine"],
    "Prior": [0, 1, 2],
    "Arm": [0, 1, "tool"],
    "UrdfArm": list(range(17)),
    "Dataset": list(range(21)),
    "Calibration": list(range(12)),
    "Identifiability": list(range(8)),
    "Prediction": list(range(13)),
    "Comparison": [0, 1, 2, 3, 4, 5, 6, 7, "engines"],
    "ModelComparison": list(range(7)),
    "Kind": ["args"],
    "NoiseModel": ["args"],
    "SerialArm": ["args"],
    "block_correlation": [0, 1],
    "Limit": ["a", "slope", "cap", "test_uncertainty"],
    "Specification": [0, "rule", "name"],
    "Verification": list(range(8)),
    "verify": [0, 1, "num_draws", "seed"],
    "load_specification": [0],
    "calibrate": [0, "normalisation", "k", "prior", "mle", "expansion"],
    "calibrated_urdf": [0],
    "compare": [
        *(0, "normalisation", "k", "seed", "num_chains", "num_warmup", "num_samples"),
        *("dense_mass", "num_khat_draws", "expansion", "engines"),
    ],
    "compare_models": [0, 1, "seed", "num_chains", "num_warmup", "num_samples", "loo_refits"],
    "fit_fsbm": [0, 1, 2, "mle", "expansion"],
    "fit_laplace_map": [0, 1, 2, "init"],
    "fit_mle": [0, 1, "init", "gtol", "max_steps"],
    "fit_regression": [0, 1, "init", "max_steps"],
    "fit_nuts": [0, 1, 2, 3, "fsbm", "leave_out", "num_chains", "num_warmup", "num_samples"],
    "fit_svi": [0, 1, 2, 3, "init", "num_steps", "num_particles", "learning_rate"],
    "fit_pathfinder": [0, 1, 2, 3, "init", "num_paths", "start_sd", "maxiter", "num_draws"],
    "fit_flow": [0, 1, 2, 3, "init", "num_steps", "num_particles", "num_draws", "num_flows"],
    "forward_kinematics": [0, 1, "tool", "convention", "prismatic"],
    "link_transforms": [0, 1, "convention", "prismatic"],
    "probe_positions": [0, 1, "tool", "convention", "prismatic"],
    "free_set_advice": [0, 1],
    "fsbm_update": [0, 1, 2],
    "gaussian_metrics": [0, 1],
    "identifiability": [0, "names", "length_sd_mm", "angle_sd_rad", "rtol"],
    "k_for_level": [0],
    "lambda_prior": [0, 1, "what"],
    "leave_one_session_out": [0],
    "length_residuals": [0, 1, 2],
    "predicted_lengths": [0, 1, 2],
    "predicted_points": [0, 1, 2, 3],
    "load_dataset": [0],
    "load_draws": [0, "simulation"],
    "make_prior": [0],
    "mcmc_diagnostics": [0],
    "model_for": [0, "normalisation"],
    "predict": [0, 1, 2, "k", "given"],
    "prior_for": [0, "model"],
    "psis_khat": [0, 1, 2, "num_draws", "over_draws"],
    "read_urdf_arm": [0, 1, 2, "free", "tool"],
    "recommend": [0, "exact", "seed"],
    "sample_nuts": [0, 1, 2, 3, "shift", "chol", "num_chains", "num_warmup"],
    "sensitivity": [0, "rhos", "sigma_factors", "k"],
    "to_inference_data": [0, "model", "data", "seed"],
}


@pytest.fixture(scope="module")
def ctx(cal_gaussian):
    return Context(cal_gaussian)


def test_every_public_name_is_swept():
    swept = set(VALID) | NOT_CALLABLE | NO_ARGUMENTS | PYTREES
    assert set(b.__all__) - swept == set(), "public names without a sweep"
    assert swept - set(b.__all__) == set(), "swept names that are not public"
    assert set(_SLOTS) == set(VALID)


def _call(name, args, kwargs):
    return getattr(b, name)(*args, **kwargs)


@pytest.mark.parametrize("name", sorted(set(VALID) - NO_BASELINE))
def test_the_valid_call_runs(ctx, name):
    args, kwargs = VALID[name](ctx)
    _call(name, args, kwargs)


@pytest.mark.parametrize(("name", "slot"), _cases())
def test_a_wrong_argument_is_a_data_error(ctx, tmp_path, monkeypatch, name, slot):
    monkeypatch.chdir(tmp_path)  # nothing a call might write lands in the checkout
    args, kwargs = VALID[name](ctx)
    if slot == "args":  # an interface class: refused with any argument
        substitutions = [("text", "x"), ("None", None), ("number", 3.5)]
    else:
        valid = args[slot] if isinstance(slot, int) else kwargs[slot]
        substitutions = _bad_values(valid)
        if valid is None or _defaults_none(name, slot):
            substitutions = [(label, bad) for label, bad in substitutions if bad is not None]
    legal = LEGAL.get((name, slot), set()) | (VALUES_NOT_CHECKED if name in RESULT_TYPES else set())
    for label, bad in substitutions:
        if label in legal:
            continue
        a, k = list(args), dict(kwargs)
        if slot == "args":
            a = [bad]
        elif isinstance(slot, int):
            a[slot] = bad
        else:
            k[slot] = bad
        try:
            _call(name, a, k)
        except DataError:
            continue
        except Exception as error:  # the point of the test: no foreign exception
            pytest.fail(f"{name}({slot}={label}): {type(error).__name__}: {error}")
        pytest.fail(f"{name}({slot}={label}): accepted")
