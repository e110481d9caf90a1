"""The notebooks run top to bottom (short mode), show their figures, and print no warnings.

Each notebook is executed with nbclient under ``GANTRYCTL_SHORT=1``; the run fails on any
error, on any warning text in the outputs (a ``stderr`` stream, or "Warning" anywhere in a
text output), on progress-bar text, and if a notebook shows no figure (``display_data`` with
``image/png``). The notebooks use the public API only: ``import gantryctl`` and its
modules, never ``matplotlib.use``.
"""

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
NAMES = ["01_tour", "02_moving_loads", "03_crane_on_flexible_frame", "04_linear_plants", "05_controller_design",
         "06_sweeps"]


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
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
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
