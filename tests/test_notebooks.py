"""Every notebook in notebooks/ runs top to bottom (they call the library; outputs not kept),
as committed, in the slow tier. The default tier checks that each is committed clean and
declares the ``parameters`` a user's quick run overrides (:data:`PARAMETERS`), and runs none: 01
and 04 have no parameters, so their small run was the slow tier's run again (105 s of the
default tier on the 2-core machine, 2026-12-17), and 06 small (57 s) checked nothing its full
run does not."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))
#: The parameters each notebook declares in its ``parameters`` cell (a user shrinks a run by
#: overriding them, papermill-style).
PARAMETERS = {
    "02_fsbm_vs_nuts": ("NUM_CHAINS", "NUM_WARMUP", "NUM_SAMPLES"),
    "05_error_models": ("NUM_CHAINS", "NUM_WARMUP", "NUM_SAMPLES"),
    "06_design": ("NUM_RANDOM", "CHECK_SIMULATIONS", "CHECK_DESIGNS"),
    "03_posterior_validation": (
        "NUM_SIMULATIONS",
        "NUM_NUTS_SIMULATIONS",
        "NUTS_WARMUP",
        "NUTS_DRAWS",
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
        for name in names:
            assert f"{name} = " in tagged[0].source or f"{name}," in tagged[0].source, name


def _run(path: Path, tmp_path: Path) -> None:
    book = nbformat.read(path, as_version=4)
    NotebookClient(
        book, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [o for c in book.cells for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert not errors


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_at_full_size(path, tmp_path):
    _run(path, tmp_path)
