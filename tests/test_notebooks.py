"""Every notebook runs top to bottom at a small size, as a user runs it: in a Jupyter kernel
(nbclient and ipykernel, from the test extra), in a fresh directory, with the size and the
sweep's seeds and workers set through environment variables that the notebooks read."""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


# their pieces are tested in test_design.py and test_sweep.py; the sweep notebook generates and
# compiles eight networks (about 4 min here at 400 nodes)
SLOW = {"design_stiffness_vs_toughness.ipynb", "sweep.ipynb"}


def run_notebook(path, cwd, timeout: int = 1200):
    """Execute the notebook at ``path`` in a new kernel whose working directory is ``cwd``;
    returns the executed notebook. A cell that raises fails with the cell's traceback."""
    nb = nbformat.read(str(path), as_version=4)
    NotebookClient(nb, timeout=timeout, kernel_name="python3",
                   resources={"metadata": {"path": str(cwd)}}).execute()
    return nb


@pytest.mark.parametrize("path", [
    pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW else p for p in NOTEBOOKS],
    ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch, tmp_path):
    monkeypatch.setenv("DNET_N_MATRIX", "400")
    monkeypatch.setenv("DNET_SEEDS", "0")  # the sweep notebook: one seed, in its kernel
    monkeypatch.setenv("DNET_WORKERS", "0")
    monkeypatch.setenv("DNET_SWEEP_DIR", str(tmp_path / "sweep"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = run_notebook(path, tmp_path)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.get("execution_count") for c in code)  # every cell ran
    errors = [o for c in code for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
