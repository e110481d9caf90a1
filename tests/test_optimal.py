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


def _chapter6_pendulum(l):
    import dataclasses

    from gantryctl.linearize import load_crane_params
    from gantryctl.reduce import ReducedPlant

    crane = dataclasses.replace(load_crane_params(variant="chapter6"), l_p=l)
    return ReducedPlant(None, crane, planar=True, rigid_cable=True, trolley="acceleration")


@pytest.mark.parametrize("theta0_deg", [5.0, -5.0])
def test_bound_from_an_initial_swing_ends_at_rest(theta0_deg):
    """The chapter 6 benchmark's bound (11 m from 0.5 m, |a| <= 1, the statically stretched
    pendulum l = 1.00785 m) from a 5 deg swing at rest. Re-integrated by scipy on the
    nonlinear pendulum from (0.5, theta0, 0, 0): the trolley ends at 11.5 m at rest and the
    swing amplitude is below 1e-4 rad. Still bang-bang with three switches; the bound differs
    from the rest-to-rest one by less than a tenth of a swing period (observed 6.7577 s for
    +5 deg, 6.7277 s for -5 deg, 6.7372 s from rest)."""
    l = 1.0 + 200 * 9.81 / 2.5e5
    plant = _chapter6_pendulum(l)
    th0 = math.radians(theta0_deg)
    res = time_optimal_plant(plant, 11.0, 1.0, s0=0.5, theta0=th0)
    rest = time_optimal_plant(plant, 11.0, 1.0, s0=0.5)
    w = math.sqrt(G / l)
    rhs = lambda y, a: [y[2], y[3], a, -(G * math.sin(y[1]) + a * math.cos(y[1])) / l]  # noqa: E731
    x = _simulate(res.time, res.control, rhs, x0=(0.5, th0, 0.0, 0.0))
    assert abs(x[0] - 11.5) < 1e-4 and abs(x[2]) < 1e-4
    assert math.hypot(x[1], x[3] / w) < 1e-4
    assert res.refined and len(res.switch_times) == 3
    assert np.max(np.abs(res.control)) <= 1.0 + 1e-12
    assert abs(res.T_min - rest.T_min) < 0.1 * 2 * math.pi / w
    assert res.state("theta")[0] == pytest.approx(th0, abs=1e-12)


def test_initial_swing_out_of_range_raises():
    plant = _chapter6_pendulum(1.0)
    with pytest.raises(GantryError) as ei:
        time_optimal_plant(plant, 1.0, 1.0, s0=0.0, theta0=2.0)
    assert ei.value.field == "theta0"
    with pytest.raises(GantryError) as ei:
        time_optimal_plant(plant, 1.0, 1.0, s0=0.0, theta_dot0=float("nan"))
    assert ei.value.field == "theta_dot0"


def test_reference_trajectory_of_a_bang_bang():
    """ReferenceTrajectory against closed forms: x_T of +a on [0, 1), -a on [1, 2) is the
    parabola pair; the mean acceleration over [0.5, 1.5] is 0 and over [0.9, 1.0] is 1; the
    swing equals a scipy integration of the same nonlinear pendulum to 1e-7 rad (1 ms table,
    linear interpolation)."""
    from gantryctl.controllers.optimal import ReferenceTrajectory

    tr = ReferenceTrajectory([0.0, 1.0, 2.0], [1.0, -1.0], [0.0, 0.0, 0.0, 0.0], 1.0, t_end=4.0)
    for t in (0.3, 0.8, 1.25, 1.9, 3.0):
        x = 0.5 * t * t if t < 1 else (0.5 + (t - 1) - 0.5 * (t - 1) ** 2 if t < 2 else 1.0)
        assert tr.state(t)[0] == pytest.approx(x, abs=1e-9)
    assert tr.mean_acceleration(0.5, 1.5) == pytest.approx(0.0, abs=1e-12)
    assert tr.mean_acceleration(0.9, 1.0) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(tr.mean_accelerations(0.0, 0.5, 5), [1, 1, -1, -1, 0], atol=1e-12)
    ref = _simulate(np.array([0.0, 1.0, 2.0, 3.1234]), [1.0, -1.0, 0.0], _nonlinear)
    assert tr.state(3.1234)[1] == pytest.approx(ref[1], abs=1e-7)
    with pytest.raises(GantryError):
        ReferenceTrajectory([0.0, 1.0], [1.0, 2.0], [0, 0, 0, 0], 1.0)
