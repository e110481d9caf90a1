"""Figures are drawn from results: panels, data and files."""

import math

import numpy as np
import pytest

from gantryctl.cases import run_crane
from gantryctl.eom import CraneParams
from gantryctl.errors import GantryError
from gantryctl.io import load_model
from gantryctl.report import crane_figure, phase_portrait, save_crane_figure


@pytest.fixture(scope="module")
def runs():
    fr = load_model("thesis_frame").frame
    p = CraneParams(50.0, 1200.0, 1.0, 2.5e5)
    return {f: run_crane(fr, p, theta0=math.radians(3), phi0=math.radians(1), t_end=4.0, flexibility=f)
            for f in ("rigid", "full")}


def test_phase_portrait_is_the_run_data(runs):
    th, thd = phase_portrait(runs["full"], "theta")
    assert np.array_equal(th, runs["full"]["theta"]) and np.array_equal(thd, runs["full"]["theta_dot"])
    with pytest.raises(GantryError, match="angle"):
        phase_portrait(runs["full"], "delta")


def test_crane_figure_panels_and_file(runs, tmp_path):
    fig = crane_figure(runs, title="t")
    axes = fig.axes
    assert len(axes) == 6
    # the deviation panel shows flexible minus rigid, the data we computed
    line = axes[2].lines[0]
    assert np.allclose(line.get_ydata(), np.degrees(runs["full"]["theta"] - runs["rigid"]["theta"]))
    out = save_crane_figure(runs, tmp_path / "f.png")
    assert out.stat().st_size > 20_000
    with pytest.raises(GantryError, match="nothing to plot"):
        crane_figure({})
