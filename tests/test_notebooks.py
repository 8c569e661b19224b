"""Every notebook in notebooks/ runs top to bottom (they call the library; outputs not kept) in
the slow tier: 01 and 04 as committed (they have no parameters), the others as a user's quick
run, their ``parameters`` cell followed by :data:`QUICK` (papermill-style): every cell runs, at a
size that does not decide the CI's 90 minutes (at their committed sizes 02, 03, 05 and 06 took
46 + 244 + 226 + 195 s of the slow tier on the 2-core machine, 2026-12-23; the notebooks hold no
assertion a size could change). The default tier checks that each is committed clean and
declares the parameters (:data:`PARAMETERS`), and runs none: 01 and 04 have no parameters, so
their small run was the slow tier's run again (105 s of the default tier on the 2-core machine,
2026-12-17)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))
#: The parameters each notebook declares in its ``parameters`` cell (a user shrinks a run by
#: overriding them, papermill-style).
PARAMETERS = {
    "02_fsbm_vs_nuts": ("NUM_CHAINS", "NUM_WARMUP", "NUM_SAMPLES"),
    "05_error_models": ("NUM_CHAINS", "NUM_WARMUP", "NUM_SAMPLES", "LOO_REFITS"),
    "06_design": ("NUM_RANDOM", "CHECK_SIMULATIONS", "CHECK_DESIGNS"),
    "07_real_robot": ("VARIANTS",),
    "03_posterior_validation": (
        "NUM_SIMULATIONS",
        "NUM_NUTS_SIMULATIONS",
        "NUTS_WARMUP",
        "NUTS_DRAWS",
    ),
}


#: The slow tier's sizes (a user's quick run): every cell runs, at a fraction of the cost.
QUICK = {
    "02_fsbm_vs_nuts": "NUM_CHAINS, NUM_WARMUP, NUM_SAMPLES = 2, 200, 200",
    "05_error_models": "NUM_CHAINS, NUM_WARMUP, NUM_SAMPLES, LOO_REFITS = 2, 150, 150, 0",
    "06_design": "NUM_RANDOM, CHECK_SIMULATIONS, CHECK_DESIGNS = 50, 8, 3",
    "07_real_robot": 'VARIANTS = ["geometric"]',
    "03_posterior_validation": (
        "NUM_SIMULATIONS, NUM_NUTS_SIMULATIONS = 40, 2\nNUTS_WARMUP = NUTS_DRAWS = 100"
    ),
}


def test_notebooks_exist_and_declare_their_parameters():
    assert [p.name for p in NOTEBOOKS][:2] == [
        "01_paper_reproduction.ipynb",
        "02_fsbm_vs_nuts.ipynb",
    ]
    for path in NOTEBOOKS:
        book = nbformat.read(path, as_version=4)
        assert all(not c.get("outputs") for c in book.cells if c.cell_type == "code"), (
            f"{path.name} is committed with outputs; clear them"
        )
        tagged = [c for c in book.cells if "parameters" in c.metadata.get("tags", [])]
        names = set(PARAMETERS.get(path.stem, ()))
        assert len(tagged) == (1 if names else 0), path.name
        assert set(QUICK) == set(PARAMETERS)
        for name in names:
            assert f"{name} = " in tagged[0].source or f"{name}," in tagged[0].source, name


def _run(path: Path, tmp_path: Path) -> None:
    book = nbformat.read(path, as_version=4)
    if path.stem in QUICK:
        at = next(i for i, c in enumerate(book.cells) if "parameters" in c.metadata.get("tags", []))
        book.cells.insert(at + 1, nbformat.v4.new_code_cell(QUICK[path.stem]))
    NotebookClient(
        book, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [o for c in book.cells for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert not errors


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    _run(path, tmp_path)
