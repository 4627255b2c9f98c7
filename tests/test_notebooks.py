"""Every notebook in notebooks/ runs top to bottom (quick settings) without a cell error.

Each notebook is executed in a fresh kernel with nbclient, in the notebooks folder (as Jupyter
would run it), with ``VFDRAKE_NOTEBOOK_QUICK=1`` (few trials, short simulations) and its
outputs redirected to one temporary folder through ``VFDRAKE_NOTEBOOK_OUT`` (so the grasping and
drawing notebooks reuse the calibration the calibration notebook rendered, as they would in a
user's ``notebooks/out``).
"""
from __future__ import annotations

from pathlib import Path

import nbclient  # the test extra: pip install -e '.[test]'
import nbformat
import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
CELL_TIMEOUT_S = 300


def test_the_notebooks_folder_has_the_analysis_notebooks():
    names = {path.stem for path in NOTEBOOKS}
    missing = {"calibration", "grasping", "drawing", "dynamics"} - names
    assert not missing, f"notebooks missing from {NOTEBOOK_DIR}: {sorted(missing)}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    notebook = nbformat.read(path, as_version=4)
    with_outputs = [i for i, cell in enumerate(notebook.cells)
                    if cell.cell_type == "code" and (cell.get("outputs") or cell.get("execution_count"))]
    assert not with_outputs, f"{path.name}: cells {with_outputs} are stored with outputs (clear them)"


@pytest.fixture(scope="module")
def notebook_out(tmp_path_factory):
    """One output folder for the module: the notebooks share the rendered calibration in it."""
    return tmp_path_factory.mktemp("notebooks_out")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom_in_quick_mode(path, notebook_out, monkeypatch):
    monkeypatch.setenv("VFDRAKE_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("VFDRAKE_NOTEBOOK_OUT", str(notebook_out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(notebook, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as error:
        pytest.fail(f"{path.name}: a cell raised:\n{str(error)[-3000:]}")
    except nbclient.exceptions.CellTimeoutError as error:
        pytest.fail(f"{path.name}: a cell ran longer than {CELL_TIMEOUT_S} s: {error}")
    errors = [output for cell in notebook.cells if cell.cell_type == "code"
              for output in cell.get("outputs", []) if output.get("output_type") == "error"]
    assert not errors, f"{path.name}: error outputs {[e.get('ename') for e in errors]}"
    unexecuted = [i for i, cell in enumerate(notebook.cells) if cell.cell_type == "code"
                  and cell.get("execution_count") is None]
    assert not unexecuted, f"{path.name}: cells {unexecuted} did not run"
    figures = [output for cell in notebook.cells if cell.cell_type == "code"
               for output in cell.get("outputs", []) if "image/png" in output.get("data", {})]
    assert figures, f"{path.name}: ran but displayed no figure"
