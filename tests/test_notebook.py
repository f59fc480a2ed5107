"""The λ exploration notebook: its jupytext pair is in sync, its kernel is pinned, and it executes.

The execution overrides the parameter cell with a 2 × 2 closed-loop grid, one gradient arrow and a short horizon.
It runs in a fresh kernel named "python3", which jupyter_client starts with this interpreter, driven by
:func:`execute_notebook` below through jupyter_client's blocking client rather than nbclient's asyncio one: twice
(2026-12-24) nbclient waited for a reply that its asyncio socket poll never reported, while the kernel, which had
answered, sat idle (`ss` showed nothing queued; the kernel answered another client at once).
"""

from __future__ import annotations

import queue
import time
from pathlib import Path

import jupytext
import nbformat
import pytest
from jupyter_client.manager import start_new_kernel
from nbformat.v4 import output_from_msg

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


#: Message types of the kernel's IOPub channel that become a cell's outputs.
OUTPUT_TYPES = ("stream", "display_data", "execute_result", "error")


def _run_cell(km, kc, source: str, timeout: float, quiet: float = 30.0, settle: float = 10.0) -> list:
    """Execute one code cell; returns its outputs (nbformat nodes), in the order the kernel sent them.

    Waits for the execute reply on the shell channel and the "idle" status on IOPub, reading both with
    ``zmq_poll`` (level-triggered), and for the status at most ``settle`` seconds once the reply is in (the
    kernel sends it last; nbclient's ``iopub_timeout`` is the same guard). After ``quiet`` seconds without a
    message it sends a ``kernel_info`` request: a cell that compiles for minutes prints nothing, and a request
    makes the kernel's event loop read its sockets, so nothing it holds stays unsent. Raises TimeoutError after
    ``timeout`` seconds and RuntimeError if the kernel dies.
    """
    msg_id = kc.execute(source, allow_stdin=False, stop_on_error=True)
    outputs, idle, reply = [], False, None
    deadline, last = time.monotonic() + timeout, time.monotonic()
    while not (idle and reply is not None):
        if reply is not None and time.monotonic() > replied + settle:
            break
        if time.monotonic() > deadline:
            raise TimeoutError(f"notebook cell ran past {timeout:.0f} s:\n{source[:200]}")
        got = False
        for channel in (kc.iopub_channel, kc.shell_channel):
            try:
                msg = channel.get_msg(timeout=0.5)
            except queue.Empty:
                continue
            got = True
            if msg["parent_header"].get("msg_id") != msg_id:
                continue
            kind = msg["msg_type"]
            if channel is kc.shell_channel:
                reply, replied = msg, time.monotonic()
            elif kind == "status":
                idle = msg["content"]["execution_state"] == "idle"
            elif kind == "clear_output":
                outputs.clear()
            elif kind in OUTPUT_TYPES:
                outputs.append(output_from_msg(msg))
        if got:
            last = time.monotonic()
        elif not km.is_alive():
            raise RuntimeError(f"the notebook's kernel died in:\n{source[:200]}")
        elif time.monotonic() - last > quiet:
            kc.kernel_info()
            last = time.monotonic()
    return outputs


def execute_notebook(nb, cwd: Path, timeout: float) -> None:
    """Run every code cell of ``nb`` in order in a fresh "python3" kernel started in ``cwd``, filling its outputs.

    Stops at the first cell that raises (its error is among its outputs). ``timeout`` is per cell, a hang
    guard: the gradient field compiles for 2–6 minutes.
    """
    km, kc = start_new_kernel(kernel_name="python3", cwd=str(cwd), startup_timeout=120)
    try:
        for count, cell in enumerate((c for c in nb.cells if c.cell_type == "code"), 1):
            cell.outputs = _run_cell(km, kc, cell.source, timeout)
            cell.execution_count = count
            if any(o.output_type == "error" for o in cell.outputs):
                break
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    nb = nbformat.read(IPYNB, as_version=4)
    params = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    params.source += SMALL
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGIBOT_JAX_CACHE", "off")
    try:
        execute_notebook(nb, tmp_path_factory.mktemp("nb"), timeout=1500)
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


def test_the_executor_keeps_outputs_in_order_and_stops_at_a_failing_cell(tmp_path):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("print('a'); 6 * 7"),
                nbformat.v4.new_code_cell("from IPython.display import clear_output\nprint('gone'); clear_output()\n"
                                          "print('kept')"),
                nbformat.v4.new_markdown_cell("text"),
                nbformat.v4.new_code_cell("raise ValueError('cell three')"),
                nbformat.v4.new_code_cell("print('never')")]
    execute_notebook(nb, tmp_path, timeout=120)
    first, second, _, third, fourth = nb.cells
    assert [o.output_type for o in first.outputs] == ["stream", "execute_result"]
    assert first.outputs[0].text == "a\n" and first.outputs[1].data["text/plain"] == "42"
    assert [o.get("text") for o in second.outputs] == ["kept\n"]
    assert third.outputs[0].output_type == "error" and third.outputs[0].ename == "ValueError"
    assert fourth.outputs == [] and (first.execution_count, third.execution_count) == (1, 3)
