"""The notebooks run top to bottom (short mode), show their figures, and print no warnings.

Each notebook is executed with nbclient under ``GANTRYCTL_SHORT=1``; the run fails on any
error, on any warning text in the outputs (a ``stderr`` stream, or "Warning" anywhere in a
text output), on progress-bar text, and if a notebook shows no figure (``display_data`` with
``image/png``). The notebooks use the public API only: ``import gantryctl`` and its
modules, never ``matplotlib.use``.
"""

import queue
import re
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
NAMES = ["01_tour", "02_moving_loads", "03_crane_on_flexible_frame", "04_linear_plants", "05_controller_design",
         "06_sweeps"]


#: Longest single wait on a kernel channel [s]; see _SlicedWaitClient.
WAIT_SLICE_S = 0.25


def _sliced(get_msg):
    """``get_msg(timeout)`` of a kernel channel, waiting at most WAIT_SLICE_S per poll."""

    async def wait(timeout=None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                return await get_msg(timeout=WAIT_SLICE_S if left is None else min(WAIT_SLICE_S, left))
            except queue.Empty:
                if left is not None and left <= WAIT_SLICE_S:
                    raise

    return wait


class _SlicedWaitClient(nbclient.NotebookClient):
    """A NotebookClient whose waits for kernel messages end every WAIT_SLICE_S.

    nbclient waits for a cell's ``execute_reply`` with one ``poll`` of the shell socket
    as long as the cell timeout. pyzmq's asyncio poll sometimes misses the wake-up of a
    message that has already arrived (the ZMQ descriptor is edge-triggered; it happens
    after the interact-widget cell of 05, jupyter/nbclient#312); the reply is then seen
    only when the poll times out and checks the socket once more: 300 s later, the test
    still passing (05 took 315 s instead of 21 s after test_docstrings.py with the BLAS
    pools unpinned, 2 of 2 times). An iopub message missed that way would be dropped
    after nbclient's 4 s iopub timeout, with its output. Polling in short slices ends
    each wait with that check, so a missed wake-up costs at most one slice.
    """

    async def async_start_new_kernel_client(self):
        kc = await super().async_start_new_kernel_client()
        for channel in (kc.shell_channel, kc.iopub_channel):
            channel.get_msg = _sliced(channel.get_msg)
        return kc


def _texts(out):
    if out.get("output_type") == "stream":
        yield out.get("name"), out.get("text", "")
    for key, val in (out.get("data") or {}).items():
        if key.startswith("text/"):
            yield key, val if isinstance(val, str) else "".join(val)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_shows_figures_and_no_warnings(path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_SHORT", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the notebook's %matplotlib inline decides
    nb = nbformat.read(path, as_version=4)
    src = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert "matplotlib.use" not in src and "%matplotlib inline" in src
    assert not re.search(r"from gantryctl\.(cases|coupled|eom|simulate|newmark|compiled)\b", src)
    client = _SlicedWaitClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    outs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outs if o.get("output_type") == "error"]
    assert not errors, errors[0].get("evalue") if errors else None
    for kind, text in (t for o in outs for t in _texts(o)):
        assert kind != "stderr", f"stderr output: {text[:300]}"
        assert "warning" not in text.lower(), text[:300]
        assert "it/s" not in text and "%|" not in text, f"progress bar in the output: {text[:200]}"
    images = [o for o in outs if o.get("output_type") in ("display_data", "execute_result")
              and "image/png" in o.get("data", {})]
    assert images, "no figure shown"
    assert all(len(o["data"]["image/png"]) > 10_000 for o in images)


def test_the_notebook_set():
    assert [p.stem for p in NOTEBOOKS] == NAMES
