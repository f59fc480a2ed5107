"""The λ exploration notebook: its jupytext pair is in sync, its kernel is pinned, and it executes.

The execution overrides the parameter cell with a 2 × 2 closed-loop grid, one gradient arrow and a short horizon
(CI runs it in a fresh kernel, named "python3", which jupyter_client starts with this interpreter).
"""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbformat
import pytest
from nbclient import NotebookClient

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
IPYNB = NB_DIR / "lambda_exploration.ipynb"
PAIRED = NB_DIR / "lambda_exploration.py"
SMALL = """
# --- test overrides ---
GRID = 2
HORIZON = 8
ITERS = 30
BATCH = 8
ZIGZAG_POINTS = 3
CLOSED_LOOP_MAX_TIME = 6.0
GRAD_GRID = 1
"""


def _cells(nb):
    return [(c.cell_type, c.source.strip()) for c in nb.cells]


def test_pair_is_in_sync_and_kernel_pinned():
    ipynb = jupytext.read(IPYNB)
    py = jupytext.read(PAIRED)
    assert _cells(ipynb) == _cells(py), "run `jupytext --sync notebooks/lambda_exploration.py`"
    raw = nbformat.read(IPYNB, as_version=4)
    assert raw.metadata["kernelspec"]["name"] == "python3"
    assert sum("parameters" in c.metadata.get("tags", []) for c in raw.cells) == 1
    assert all(not c.get("outputs") for c in raw.cells if c.cell_type == "code"), "commit the notebook without outputs"


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    nb = nbformat.read(IPYNB, as_version=4)
    params = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    params.source += SMALL
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGIBOT_JAX_CACHE", "off")
    try:
        NotebookClient(nb, timeout=1500, kernel_name="python3",  # per cell (a hang guard): the gradient field compiles 2-6 min
                       resources={"metadata": {"path": str(tmp_path_factory.mktemp("nb"))}}).execute()
    finally:
        mp.undo()
    return nb


def _text(nb) -> str:
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs
                   if o.output_type == "stream")


def test_notebook_executes(executed):
    errors = [o for c in executed.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    text = _text(executed)
    assert "w = 8" in text  # the overrides took effect
    assert "warm replan" in text
    assert "λ change: median replan" in text and "replan + redraw" in text  # the slider callback ran
    assert "5 closed-loop runs in 1 batches of 8" in text  # the 2 × 2 closed-loop sweep plus its baseline
    assert "arrived: 4/4" in text
    assert "gradient field: 1 points" in text and "dJ/dλ_sim" in text  # the gradient over the heatmap
    assert "front (λ_sim, λ_fov, L soft, overhead %)" in text
    assert "mean lateral shift" in text
    assert "first λ_sim with ≥ 2 heading reversal(s)" in text
    kinds = [k for c in executed.cells if c.cell_type == "code" for o in c.outputs for k in o.get("data", {})]
    assert kinds.count("image/png") >= 5  # heatmaps, Pareto front, Fig. 6, closed loop, zig-zag
    assert "application/vnd.jupyter.widget-view+json" in kinds  # the sliders
