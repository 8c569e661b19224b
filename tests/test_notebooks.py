"""Every notebook in notebooks/ runs top to bottom (they call the library; outputs not kept):
small in the default tier (its ``parameters`` cell overridden), as committed in the slow tier.
Notebooks 02 (NUTS), 03 (validation: a Dask cluster and three models' programs) and 05 (NUTS
under two error models) run at full size only, in the slow tier: even small, each compiles for
minutes (a small run beside the full one would check nothing more)."""

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))
#: What the default tier runs instead of each notebook's ``parameters`` cell.
SMALL = {
    "02_fsbm_vs_nuts": {"NUM_CHAINS": 2, "NUM_WARMUP": 150, "NUM_SAMPLES": 150},
    "05_error_models": {"NUM_CHAINS": 2, "NUM_WARMUP": 150, "NUM_SAMPLES": 150},
    "06_design": {"NUM_RANDOM": 50, "CHECK_SIMULATIONS": 4, "CHECK_DESIGNS": 2},
    "03_posterior_validation": {
        "NUM_SIMULATIONS": 24,
        "NUM_NUTS_SIMULATIONS": 2,
        "NUTS_WARMUP": 150,
        "NUTS_DRAWS": 150,
    },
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
        names = set(SMALL.get(path.stem, {}))
        assert len(tagged) == (1 if names else 0), path.name
        for name in names:
            assert f"{name} = " in tagged[0].source or f"{name}," in tagged[0].source, name


def _run(path: Path, tmp_path: Path, small: bool) -> None:
    book = nbformat.read(path, as_version=4)
    if small and path.stem in SMALL:
        where = next(
            i for i, c in enumerate(book.cells) if "parameters" in c.metadata.get("tags", [])
        )
        values = "\n".join(f"{k} = {json.dumps(v)}" for k, v in SMALL[path.stem].items())
        injected = nbformat.v4.new_code_cell(f"# injected by the tests\n{values}")
        book.cells.insert(where + 1, injected)
    NotebookClient(
        book, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [o for c in book.cells for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert not errors


#: Notebooks too costly to run even small in the default tier: the slow tier runs them at full
#: size only (see the module docstring).
SLOW = {"02_fsbm_vs_nuts", "03_posterior_validation", "05_error_models"}
SMALL_RUNS = [p for p in NOTEBOOKS if p.stem not in SLOW]


@pytest.mark.parametrize("path", SMALL_RUNS, ids=[p.stem for p in SMALL_RUNS])
def test_notebook_runs_small(path, tmp_path):
    _run(path, tmp_path, small=True)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_at_full_size(path, tmp_path):
    _run(path, tmp_path, small=False)
