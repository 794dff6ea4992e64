"""Every notebook runs top to bottom at a small size (code cells executed in one namespace)."""

import json
import pathlib

import matplotlib
import pytest

matplotlib.use("Agg")

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


# their pieces are tested in test_design.py and test_sweep.py; the sweep notebook generates and
# compiles eight networks (about 4 min here at 400 nodes)
SLOW = {"design_stiffness_vs_toughness.ipynb", "sweep.ipynb"}


@pytest.mark.parametrize("path", [
    pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW else p for p in NOTEBOOKS],
    ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch, tmp_path):
    monkeypatch.setenv("DNET_N_MATRIX", "400")
    monkeypatch.setenv("DNET_SEEDS", "0")  # the sweep notebook: one seed, in this process
    monkeypatch.setenv("DNET_WORKERS", "0")
    monkeypatch.setenv("DNET_SWEEP_DIR", str(tmp_path / "sweep"))
    nb = json.loads(path.read_text())
    ns = {"__name__": "__notebook__"}
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] == "code":
            src = "".join(cell["source"])
            exec(compile(src, f"{path.name}[cell {i}]", "exec"), ns)
    import matplotlib.pyplot as plt
    plt.close("all")
