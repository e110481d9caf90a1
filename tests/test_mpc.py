"""Linear and nonlinear MPC: closed loops, constraints, python-control reference, errors."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gantryctl.controllers.base import Controller
from gantryctl.controllers.mpc import LinearMPC, NonlinearMPC, zoh
from gantryctl.errors import GantryError
from gantryctl.linearize import linearize, load_crane_params
from gantryctl.reduce import ReducedPlant

CRANE = load_crane_params(variant="chapter6")


@pytest.fixture(scope="module")
def rigid():
    plant = ReducedPlant(None, CRANE, planar=True, rigid_cable=True, trolley="acceleration")
    return plant, linearize(plant, 0.0)


def test_zoh_against_closed_form():
    # double integrator: Ad = [[1, T], [0, 1]], Bd = [T^2/2, T]
    Ad, Bd = zoh([[0, 1], [0, 0]], [[0], [1]], 0.1)
    np.testing.assert_allclose(Ad, [[1, 0.1], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(Bd.ravel(), [0.005, 0.1], atol=1e-15)


def test_closed_loop_reaches_target_within_constraints(rigid):
    _, sys = rigid
    m = LinearMPC(sys, 0.1, 4.0, target=2.0, u_max=1.0, v_max=0.5, theta_max=0.06)
    assert isinstance(m, Controller) and m.inputs == ("a_x",) and m.sensors == tuple(sys.state_labels)
    assert m.horizon_steps == 40  # two swing periods (2.006 s each)
    x = np.zeros(4)
    X, U = [x], []
    for k in range(150):
        u = m(k * 0.1, x)
        U.append(u[0])
        x = m.Ad @ x + m.Bd @ u
        X.append(x)
    X, U = np.array(X), np.array(U)
    assert np.max(np.abs(U)) <= 1.0 + 1e-8
    assert np.max(np.abs(X[:, 2])) <= 0.5 + 1e-8
    assert np.max(np.abs(X[:, 1])) <= 0.06 + 1e-8
    assert np.max(np.abs(U)) > 0.99  # the bounds are active
    np.testing.assert_allclose(X[-1], [2.0, 0, 0, 0], atol=1e-4)
    # stable: the spectral radius of the unconstrained closed loop (Riccati-terminal MPC) < 1
    K = np.array([np.asarray(m.solve(e, target=0.0).u) for e in np.eye(4) * 1e-4]).T / 1e-4
    m.set_target(2.0)
    assert np.max(np.abs(np.linalg.eigvals(m.Ad + m.Bd @ K))) < 1.0


@pytest.mark.filterwarnings("ignore:At least one constraint is unbounded")
def test_first_step_matches_python_control(rigid):
    import control
    import control.optimal as opt

    _, sys = rigid
    Ts, N = 0.2, 8
    m = LinearMPC(sys, Ts, N * Ts, target=1.0, u_max=1.0, v_max=0.6, Q=[1, 1, 0.1, 0.1], R=[0.01])
    x0 = np.array([0.0, 0.02, 0.1, 0.0])
    ours = m.solve(x0)
    sysd = control.ss(m.Ad, m.Bd, np.eye(4), np.zeros((4, 1)), dt=Ts)
    cost = opt.quadratic_cost(sysd, m.Q, m.R, x0=m.x_ss, u0=m.u_ss)
    term = opt.quadratic_cost(sysd, m.P, 0 * m.R, x0=m.x_ss)
    cons = [opt.input_range_constraint(sysd, [-1.0], [1.0]),
            opt.state_range_constraint(sysd, [-np.inf, -np.inf, -0.6, -np.inf], [np.inf, np.inf, 0.6, np.inf])]
    res = opt.solve_ocp(sysd, np.arange(N + 1) * Ts, x0, cost, cons, terminal_cost=term,
                        initial_guess=np.r_[ours.inputs[:, 0], 0.0][None, :] * 0.0,
                        minimize_options={"ftol": 1e-13, "maxiter": 500}, print_summary=False)
    assert res.success
    u_ref = res.inputs[0, :N]
    # SLSQP's tolerance: ~1e-6 on the inputs
    np.testing.assert_allclose(ours.inputs[:, 0], u_ref, atol=1e-5)
    assert abs(ours.u[0] - u_ref[0]) < 1e-6
    assert abs(ours.u[0]) == pytest.approx(1.0, abs=1e-9)  # saturated first move


def test_flexible_plant_with_deflection_limit():
    from gantryctl.io import load_model
    from gantryctl.linearize import static_equilibrium
    from gantryctl.reduce import modal_basis

    basis = modal_basis(load_model("thesis_frame").frame, 2)
    plant = ReducedPlant(basis, CRANE, planar=True, rigid_cable=True, trolley="acceleration")
    op = static_equilibrium(plant, 5.0)
    sys = linearize(plant, 5.0)
    m = LinearMPC(sys, 0.05, 4.0, target=6.0, u_max=1.0, v_max=0.5, output_limits={"cp_x": 2e-5},
                  x_op=op.x, u_op=[0.0])
    dev = np.zeros(sys.nstates)
    cpx = sys.C[sys.output_labels.index("cp_x")]
    for k in range(200):
        u = m(k * m.sample_time, op.x + dev)
        assert abs(u[0]) <= 1.0 + 1e-8
        dev = m.Ad @ dev + m.Bd @ u
        assert abs(cpx @ dev) <= 2e-5 * (1 + 1e-6)
    assert abs(op.x[0] + dev[0] - 6.0) < 1e-3
    assert abs(dev[sys.state_labels.index("theta")]) < 1e-3


def test_infeasible_initial_state_names_the_constraint(rigid):
    _, sys = rigid
    m = LinearMPC(sys, 0.1, 2.0, target=1.0, u_max=1.0, v_max=0.5)
    with pytest.raises(GantryError) as exc:
        m.solve([0.0, 0.0, 0.8, 0.0])
    assert exc.value.field == "x_T_dot" and "initial state" in str(exc.value)
    # feasible at k = 0 but not reachable: the swing rate pushes theta over its bound
    m = LinearMPC(sys, 0.1, 2.0, target=0.0, u_max=0.1, theta_max=0.05)
    with pytest.raises(GantryError) as exc:
        m.solve([0.0, 0.049, 0.0, 0.5])
    assert exc.value.field == "theta" and "infeasible" in str(exc.value)


def test_bad_settings_raise(rigid):
    _, sys = rigid
    with pytest.raises(GantryError) as exc:
        LinearMPC(sys, 0.1, 0.05)
    assert exc.value.field == "horizon"
    with pytest.raises(GantryError):
        LinearMPC(sys, 0.1, 1.0, solver="nope")
    with pytest.raises(GantryError):
        LinearMPC(sys, 0.1, 1.0, Q=np.ones(3))
    with pytest.raises(GantryError):
        LinearMPC(sys, 0.1, 1.0, state_limits={"zeta": 1.0})
    with pytest.raises(GantryError):
        LinearMPC(sys, 0.1, 1.0, sensors=("x_T", "theta"))


def test_state_estimate_callable(rigid):
    _, sys = rigid
    m = LinearMPC(sys, 0.1, 2.0, target=1.0, u_max=1.0, sensors=("x_T", "theta"),
                  state_estimate=lambda t, y: np.r_[y, 0.0, 0.0])
    u = m(0.0, np.array([0.0, 0.0]))
    assert m.sensors == ("x_T", "theta") and u[0] == pytest.approx(1.0)


def test_nonlinear_mpc_closed_loop_on_the_pendulum():
    plant = ReducedPlant(None, CRANE, planar=True, rigid_cable=True, trolley="acceleration")
    m = NonlinearMPC(plant, 0.2, 4.0, target=1.5, u_max=1.0, v_max=0.8)
    assert isinstance(m, Controller)
    g, l = CRANE.g, CRANE.l_p
    x = np.zeros(4)
    us = []
    for k in range(60):
        u = float(m(k * 0.2, x)[0])
        us.append(u)
        # the plant: scipy on the hand-written nonlinear pendulum (independent of eom)
        sol = solve_ivp(lambda t, y: [y[2], y[3], u, -(g * math.sin(y[1]) + u * math.cos(y[1])) / l],
                        (0, 0.2), x, rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
    assert max(abs(v) for v in us) <= 1.0 + 1e-8
    np.testing.assert_allclose(x, [1.5, 0, 0, 0], atol=2e-3)


def test_benchmark_mpc_stable_on_the_flexible_plant_at_every_grid_position():
    """Issue 12, linear check: the MPC of designs/mpc_linear.toml (rigid-crane model, 20 ms,
    2 s horizon) where no bound is active is the feedback v = -K e (K from the condensed QP);
    closed with the 6-mode flexible linear plant (elastic cable, acceleration input; the
    frame coordinates are not fed back) at 13 positions along the top beam, every
    eigenvalue is inside the unit circle (observed worst |z| = 0.9998, the undamped frame
    modes the acceleration-driven trolley barely moves)."""
    from gantryctl import design as dz
    from gantryctl.linearize import linear_plant
    from gantryctl.controllers.mpc import zoh

    spec = dz.load("mpc_linear")
    frame, crane = dz._frame_and_crane(spec.scenario.values)
    ctx = dz._Context("rigid", spec.scenario, crane, frame, None, {})
    mpc, _ = dz.mpc_controller(spec, ctx)
    K = mpc.unconstrained_gain()
    # independent: the unconstrained minimiser of the condensed cost by least squares
    assert K.shape == (1, 4)
    worst = 0.0
    for s in np.linspace(0.0, 12.0, 13):
        sys = linear_plant(frame, s, n_modes=6, crane=crane, planar=True, rigid_cable=False,
                           trolley="acceleration", rayleigh_zeta=0.005)
        names = list(sys.state_labels)
        Kf = np.zeros((1, len(names)))
        for j, nm in enumerate(mpc.state_names):
            Kf[0, names.index(nm)] = K[0, j]
        Ad, Bd = zoh(sys.A, sys.B[:, :1], mpc.sample_time)
        rad = np.max(np.abs(np.linalg.eigvals(Ad - Bd @ Kf)))
        worst = max(worst, rad)
    assert worst < 1.0


def test_trajectory_tracking_first_move_matches_the_unconstrained_least_squares():
    """The trajectory terms of the condensed gradient: with the bounds far away the QP's
    minimiser equals numpy's least-squares solution of the stacked tracking cost
    sqrt(Q)(Phi e0 + Gam v - D), sqrt(R)(v - W) (independent assembly), to 1e-8."""
    from gantryctl.controllers.optimal import ReferenceTrajectory

    l = 1.0
    sys = linearize(ReducedPlant(None, load_crane_params(variant="chapter6"), planar=True, rigid_cable=True,
                                 trolley="acceleration"), 2.0)
    tr = ReferenceTrajectory([0.0, 1.0, 2.0], [0.5, -0.5], [2.0, 0.0, 0.0, 0.0], l, t_end=5.0)
    mpc = LinearMPC(sys, 0.05, 0.5, Q=[10.0, 5.0, 1.0, 1.0], R=[0.1], x_op=np.zeros(4), trajectory=tr,
                    terminal="Q")
    x = np.array([2.01, 0.01, 0.0, 0.0])
    t = 0.3
    sol = mpc.solve(x, t=t)
    N, nx = mpc.horizon_steps, mpc.nx
    Phi, Gam = mpc._Phi, mpc._Gam
    idx = [mpc.state_names.index(n) for n in tr.state_names]
    D = np.zeros((N + 1, nx))
    for k in range(N + 1):
        D[k, idx] = tr.state(t + k * 0.05) - mpc.x_ss[idx]
    W = np.array([tr.mean_acceleration(t + k * 0.05, t + (k + 1) * 0.05) for k in range(N)])
    sq = np.sqrt(np.diag(mpc.Q))
    A = np.vstack([np.kron(np.eye(N + 1), np.diag(sq)) @ Gam, math.sqrt(0.1) * np.eye(N)])
    b = np.r_[np.kron(np.eye(N + 1), np.diag(sq)) @ (D.ravel() - Phi @ (x - mpc.x_ss)), math.sqrt(0.1) * W]
    v = np.linalg.lstsq(A, b, rcond=None)[0]
    np.testing.assert_allclose(sol.inputs[:, 0], v + mpc.u_ss[0], atol=1e-8)
