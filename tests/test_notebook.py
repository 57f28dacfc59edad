"""Execute experiments/reward_surfaces.ipynb top to bottom (CPU, no display)."""

import os
import pathlib
import time

import nbformat
import pytest

import fars_jax

nbclient = pytest.importorskip("nbclient")

NOTEBOOK = (
    pathlib.Path(__file__).resolve().parent.parent
    / "experiments"
    / "reward_surfaces.ipynb"
)


def test_notebook_committed_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def test_reward_surfaces_notebook_runs(monkeypatch):
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # The kernel must import the same fars_jax as this process (installed, or
    # the checkout via PYTHONPATH); its working directory is experiments/.
    here = str(pathlib.Path(fars_jax.__file__).resolve().parent.parent)
    parts = [here, *os.environ.get("PYTHONPATH", "").split(os.pathsep)]
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(os.path.abspath(p) for p in parts if p)
    )
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=120,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError on the first failing cell
    elapsed = time.perf_counter() - start
    assert elapsed < 120, f"notebook took {elapsed:.0f} s"
    text = "".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs
    )
    assert "mamdani (81, 81)" in text and "(4, 81, 81)" in text
    images = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {})
    ]
    assert len(images) == 5
    # the monotone table's R does not grow with distance (Mamdani's centroid: < 0.01);
    # the paper's rises at speed
    rise = {
        line.split(":")[0]: float(line.rsplit("=", 1)[1])
        for line in text.splitlines()
        if "largest rise of R with distance" in line
    }
    assert rise["monotone"] < 0.01 < 0.05 < rise["paper"]
