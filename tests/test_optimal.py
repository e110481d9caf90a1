"""Time-optimal bound: the direct method against the analytic bang-bang solution."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gantryctl.controllers.optimal import (bang_bang_reference, thesis_time_optimal, time_optimal_plant,
                                           time_optimal_rigid)
from gantryctl.errors import GantryError

G, L = 9.81, 1.0
W = math.sqrt(G / L)


def _simulate(profile_edges, values, rhs, x0=(0, 0, 0, 0)):
    """Integrate arc by arc (the input is constant on each arc) with a tight tolerance."""
    x = np.asarray(x0, dtype=float)
    for t0, t1, a in zip(profile_edges[:-1], profile_edges[1:], values):
        if t1 <= t0:
            continue
        sol = solve_ivp(lambda t, y: rhs(y, a), (t0, t1), x, method="DOP853", rtol=1e-12, atol=1e-13)
        x = sol.y[:, -1]
    return x


def _linear(y, a):
    return [y[2], y[3], a, -(G * y[1] + a) / L]


def _nonlinear(y, a):
    return [y[2], y[3], a, -(G * math.sin(y[1]) + a * math.cos(y[1])) / L]


@pytest.mark.parametrize("D", [1.0, 3.0])
def test_analytic_switching_times_leave_no_swing(D):
    # independent of the OCP: the analytic three-switch profile, integrated by scipy
    bb = bang_bang_reference(D, 1.0, W)
    edges = np.r_[0.0, bb.switch_times, bb.T]
    x = _simulate(edges, np.array(bb.signs) * 1.0, _linear)
    np.testing.assert_allclose(x, [D, 0, 0, 0], atol=1e-9)
    assert bb.T > 2 * math.sqrt(D)  # longer than the plain bang-bang


@pytest.mark.parametrize("D", [1.0, 3.0])
def test_linear_ocp_matches_analytic_bang_bang(D):
    bb = bang_bang_reference(D, 1.0, W)
    res = time_optimal_rigid(D, 1.0, linear=True)
    assert res.refined
    assert abs(res.T_min - bb.T) < 1e-3  # required; measured ~1e-8
    np.testing.assert_allclose(res.switch_times, bb.switch_times, atol=1e-3)
    assert res.T_uniform >= res.T_min - 1e-9
    assert np.max(np.abs(res.control)) <= 1.0 + 1e-9


def test_nonlinear_pendulum_bound_and_residual():
    lin = time_optimal_rigid(1.0, 1.0, linear=True)
    res = time_optimal_rigid(1.0, 1.0)
    # large swing changes the bound slightly (theta reaches ~0.1 rad here)
    assert 0 < abs(res.T_min - lin.T_min) < 0.01
    # the optimal profile re-integrated by scipy on the nonlinear pendulum: at rest at D
    edges = res.time
    x = _simulate(edges, res.control, _nonlinear)
    np.testing.assert_allclose(x, [1.0, 0, 0, 0], atol=2e-5)


def test_velocity_bound_respected():
    res = time_optimal_rigid(3.0, 1.0, v_max=1.0, refine=False, n_intervals=40)
    assert np.max(np.abs(res.state("x_T_dot"))) <= 1.0 + 1e-8
    assert res.T_min > time_optimal_rigid(3.0, 1.0, refine=False, n_intervals=40).T_min


def test_flexible_bound_not_shorter_than_rigid(tmp_path):
    from gantryctl.io import load_model
    from gantryctl.linearize import load_crane_params
    from gantryctl.reduce import ReducedPlant, modal_basis

    crane = load_crane_params(variant="chapter6")
    basis = modal_basis(load_model("thesis_frame").frame, 1)
    plant = ReducedPlant(basis, crane, planar=True, rigid_cable=True, trolley="acceleration")
    flex = time_optimal_plant(plant, 2.0, 1.0, s0=5.0, n_intervals=40, linear=True)
    rigid = time_optimal_rigid(2.0, 1.0, linear=True, n_intervals=40)
    assert flex.T_min >= rigid.T_min
    assert flex.T_min >= rigid.T_uniform - 1e-9
    assert flex.T_min < rigid.T_min + 0.2
    assert np.max(np.abs(flex.control)) <= 1.0 + 1e-9


def test_thesis_transfer():
    res = thesis_time_optimal()
    bb = bang_bang_reference(12.0, 1.0, W)
    # the eom-derived nonlinear rigid crane: 6.9945 s; the linear analytic value 6.9953 s
    assert abs(res.T_min - 6.99453) < 1e-4
    assert abs(res.T_min - bb.T) < 2e-3
    assert res.T_min > 2 * math.sqrt(12.0)


def test_bad_input_raises():
    with pytest.raises(GantryError):
        time_optimal_rigid(-1.0, 1.0)
    with pytest.raises(GantryError):
        time_optimal_rigid(1.0, 0.0)
    with pytest.raises(GantryError):
        time_optimal_rigid(1.0, 1.0, n_intervals=2)
