"""PID crane controller (gantryctl.controllers.pid): thesis gains, tuned design, linear form.

References: np.roots for the Routh counts (and textbook examples), python-control
``feedback`` of a continuous PID written here for the closed-form characteristic
polynomial, python-control ``feedback`` / ``forced_response`` / ``dcgain`` and a manual
closed-loop matrix for the discrete loops, the placed poles for the pole placement.
"""

import math

import control
import numpy as np
import pytest

from gantryctl.controllers.base import Controller
from gantryctl.controllers.pid import (PIDCraneController, PIDGains, place_pid, rigid_characteristic_polynomial,
                                       rigid_crane_plant, routh_array, routh_sign_changes, thesis_gains,
                                       transfer_reference, tuned_pid, velocity_servo, _tuned_poles)
from gantryctl.errors import GantryError
from gantryctl.linearize import linearize, load_crane_params
from gantryctl.reduce import ReducedPlant, modal_basis

SENS = ("x_T", "x_T_dot", "theta", "theta_dot")


@pytest.fixture(scope="module")
def crane():
    return load_crane_params(variant="chapter6")


@pytest.fixture(scope="module")
def flex_acc(frame, crane):
    """Flexible linear plant at mid-span (6 modes, 0.5 % Rayleigh), acceleration input."""
    b = modal_basis(frame, 6, rayleigh_zeta=0.005)
    return linearize(ReducedPlant(b, crane, planar=True, trolley="acceleration", outputs=SENS), 6.0)


def rigid_elastic(crane, trolley):
    """Rigid frame, elastic cable (the closed form's rho = l_p + m_p g / k)."""
    return linearize(ReducedPlant(None, crane, planar=True, trolley=trolley, outputs=SENS), 0.0)


def manual_closed_loop(P, K):
    """Closed loop of a plant (A, B, C, 0) and a controller (Ac, Bc, Cc, Dc), u = Cc xc + Dc y."""
    A, B, C = (np.asarray(m) for m in (P.A, P.B, P.C))
    Ac, Bc, Cc, Dc = (np.asarray(m) for m in (K.A, K.B, K.C, K.D))
    top = np.hstack([A + B @ Dc @ C, B @ Cc])
    bot = np.hstack([Bc @ C, Ac])
    return np.vstack([top, bot])


def continuous_pid(pos, sway):
    """Ideal continuous PIDs as a state-space controller, inputs SENS, u = C_x(-x) + C_theta theta."""
    A = np.zeros((2, 2))
    B = np.array([[-1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    C = np.array([[pos.ki, sway.ki]])
    D = np.array([[-pos.kp, -pos.kd, sway.kp, sway.kd]])
    return control.ss(A, B, C, D)


def sorted_roots(p):
    return p[np.lexsort((np.round(p.imag, 9), np.round(p.real, 9)))]


# ---------------------------------------------------------------------------------------
def test_routh_counts_match_roots():
    # textbook: s^3 + s^2 + 2 s + 24 has 2 RHP roots; s^5+2s^4+2s^3+4s^2+11s+10 (zero pivot) 2
    assert routh_sign_changes([1, 1, 2, 24]) == 2
    assert routh_sign_changes([1, 2, 2, 4, 11, 10]) == 2
    R = routh_array([1, 6, 11, 6])  # (s+1)(s+2)(s+3)
    assert np.allclose(R[:, 0], [1, 6, 10, 6])
    rng = np.random.default_rng(1)
    for _ in range(200):
        c = rng.normal(size=rng.integers(3, 8))
        n_rhp = int(np.sum(np.roots(c).real > 0))
        assert routh_sign_changes(c) == n_rhp


@pytest.mark.parametrize("trolley,inp", [("force", "f_x"), ("acceleration", "a_x")])
@pytest.mark.parametrize("scaled", [True, False])
def test_closed_form_polynomial_equals_python_control(crane, trolley, inp, scaled):
    pos, sway = thesis_gains(scaled)
    P = rigid_elastic(crane, trolley)
    cl = control.feedback(P, continuous_pid(pos, sway), sign=1)
    poles = cl.poles()
    w_cable = math.sqrt(crane.k / crane.m_p)  # the decoupled cable mode
    poles = poles[np.abs(np.abs(poles.imag) - w_cable) > 1e-6]
    # the anti-sway integral's structural eigenvalue at 0 (conserved payload speed)
    assert np.min(np.abs(poles)) < 1e-9
    poles = poles[np.abs(poles) > 1e-9]
    roots = np.roots(rigid_characteristic_polynomial(pos, sway, crane, inp))
    assert np.allclose(sorted_roots(poles), sorted_roots(roots), rtol=1e-7, atol=1e-9)


def test_velocity_servo_polynomial(crane):
    pos, sway = thesis_gains(True)
    P = velocity_servo(rigid_elastic(crane, "acceleration"), 0.05)
    poles = control.feedback(P, continuous_pid(pos, sway), sign=1).poles()
    poles = poles[np.abs(np.abs(poles.imag) - math.sqrt(crane.k / crane.m_p)) > 1e-6]
    poles = poles[np.abs(poles) > 1e-9]
    roots = np.roots(rigid_characteristic_polynomial(pos, sway, crane, "v_x", tau_v=0.05))
    assert np.allclose(sorted_roots(poles), sorted_roots(roots), rtol=1e-7, atol=1e-9)


def test_thesis_gains_force_unstable_velocity_stable(crane):
    """The stability decision of docs/control_pid_lqr.md Sec. 1.3."""
    for scaled in (True, False):
        pos, sway = thesis_gains(scaled)
        # as a force on the crane: two RHP roots (Routh), position loop alone too
        assert routh_sign_changes(rigid_characteristic_polynomial(pos, sway, crane, "f_x")) == 2
        assert routh_sign_changes(rigid_characteristic_polynomial(pos, None, crane, "f_x")) == 2
        # as a velocity command through a 50 ms servo: stable
        assert routh_sign_changes(rigid_characteristic_polynomial(pos, sway, crane, "v_x", tau_v=0.05)) == 0
    # the printed gains on the 250 kg crane: unstable pair near +2.5e-4 +- 1.016j
    pos, sway = thesis_gains(False)
    r = np.roots(rigid_characteristic_polynomial(pos, sway, crane, "f_x"))
    up = r[r.real > 0]
    assert up.size == 2 and np.allclose(np.abs(up.imag), 1.0157, atol=1e-3) and np.allclose(up.real, 2.49e-4, rtol=0.02)
    # the sampled controller (Ts = 10 ms) on the ZOH plant: same decision, |z| = |exp(p Ts)|
    Ts = 0.01
    for inp, P in (("f_x", rigid_elastic(crane, "force")),
                   ("v_x", velocity_servo(rigid_elastic(crane, "acceleration"), 0.05))):
        pos, sway = thesis_gains(True)
        K = PIDCraneController(pos, sway, sample_time=Ts, input=inp).to_statespace(reference=False)
        z = control.feedback(control.c2d(P, Ts), K, sign=1).poles()
        p = np.roots(rigid_characteristic_polynomial(pos, sway, crane, inp, tau_v=0.05))
        if inp == "f_x":
            assert np.max(np.abs(z)) > 1.0
            # the slow unstable pair: discrete pole = exp(p Ts) to O(Ts) (continuous-equivalent)
            zc = np.log(z.astype(complex)) / Ts
            pu = p[p.real > 0]
            assert all(np.min(np.abs(zc - q)) < 1e-3 for q in pu)
            assert all(zc[np.argmin(np.abs(zc - q))].real > 0 for q in pu)
        else:
            # the cable mode sits on the unit circle (undamped, decoupled): exclude it
            # and the anti-sway integral's neutral mode at z = 1
            zc = z[np.abs(np.abs(np.angle(z)) - math.sqrt(crane.k / crane.m_p) * Ts) > 1e-6]
            assert np.min(np.abs(zc - 1.0)) < 1e-9
            zc = zc[np.abs(zc - 1.0) > 1e-9]
            assert np.max(np.abs(zc)) < 1.0


def test_tuned_design_places_poles_and_matches_feedback(crane, flex_acc):
    Ts = 0.01
    ctl = tuned_pid(crane, sample_time=Ts)
    assert isinstance(ctl, Controller) and ctl.inputs == ("a_x",) and ctl.sensors == SENS
    K = ctl.to_statespace(reference=False)
    Pd = control.c2d(rigid_crane_plant(crane, "a_x"), Ts)
    z = control.feedback(Pd, K, sign=1).poles()
    want = np.exp(_tuned_poles(crane, 3.0, 0.7) * Ts)
    assert np.allclose(sorted_roots(z), sorted_roots(want), atol=1e-9)
    assert np.allclose(sorted_roots(np.linalg.eigvals(manual_closed_loop(Pd, K))), sorted_roots(want), atol=1e-9)
    # on the flexible plant at mid-span: python-control equals the manual assembly, and stable
    Fd = control.c2d(flex_acc, Ts)
    zf = control.feedback(Fd, K, sign=1).poles()
    zm = np.linalg.eigvals(manual_closed_loop(Fd, K))
    assert np.allclose(sorted_roots(zf), sorted_roots(zm), atol=1e-9)
    assert np.max(np.abs(zf)) < 0.9999
    # each designed pole has a neighbour on the flexible plant (the clustered real poles are
    # the most sensitive, like eps^(1/3); observed distances <= 0.025 in z)
    for w in want:
        assert np.min(np.abs(zf - w)) < 0.03


def test_small_step_settles_at_dcgain(crane, flex_acc):
    """Callable on the ZOH plant = python-control's closed loop; final value = dcgain = 1."""
    Ts = 0.01
    ctl = tuned_pid(crane, sample_time=Ts, u_max=None, setpoint_weights=(0.5, 0.0))
    Fd = control.c2d(flex_acc, Ts)
    K = ctl.to_statespace(reference=True)  # inputs r, sensors; signals connect by name
    T = control.interconnect([Fd, K], inplist=["r"], outlist=["x_T"])
    n = 2000
    r = 0.01
    res = control.forced_response(T, np.arange(n) * Ts, np.full(n, r))
    dc = float(np.real(control.dcgain(T)))
    assert abs(dc - 1.0) < 1e-9  # integral action: x_T follows r exactly
    assert abs(np.ravel(res.outputs)[-1] - dc * r) < 1e-6 * r
    ctl.reset()
    ctl.reference = r
    A, B, C = np.asarray(Fd.A), np.asarray(Fd.B), np.asarray(Fd.C)
    x = np.zeros(A.shape[0])
    xs = np.empty(n)
    for k in range(n):
        y = C @ x
        xs[k] = y[0]
        x = A @ x + B @ ctl(k * Ts, y)
    assert np.max(np.abs(xs - np.ravel(res.outputs))) < 1e-12


def test_12m_transfer_no_overshoot_within_limits(crane, flex_acc):
    Ts = 0.01
    ctl = tuned_pid(crane, sample_time=Ts, reference=transfer_reference(crane))
    Fd = control.c2d(flex_acc, Ts)
    A, B, C = np.asarray(Fd.A), np.asarray(Fd.B), np.asarray(Fd.C)
    n = 2000
    x = np.zeros(A.shape[0])
    X, U, TH = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        y = C @ x
        u = ctl(k * Ts, y)
        X[k], U[k], TH[k] = y[0], u[0], y[2]
        x = A @ x + B @ u
    t = np.arange(n) * Ts
    assert X.max() - 12.0 < 1e-3  # no overshoot (1 mm)
    assert np.max(np.abs(U)) <= 1.0 + 1e-12  # |x_T''| <= 1 m/s^2
    out = np.abs(X - 12.0) > 0.01
    out |= np.abs(TH) > math.radians(0.5)
    t_settle = t[np.nonzero(out)[0][-1] + 1]
    assert t_settle < 10.5  # observed 10.29 s


def test_statespace_equals_callable_filtered_and_differenced():
    rng = np.random.default_rng(3)
    Ts = 0.005
    for derivative, kw in (("sensor", dict(filter_n=8.0)), ("difference", dict(filter_time=0.02)),
                           ("sensor", dict(filter_time=0.0))):
        c = PIDCraneController((40.0, 3.0, 9.0), (12.0, 0.5, -2.0), sample_time=Ts, input="f_x",
                               derivative=derivative, reference=0.3, anti_windup="none", **kw)
        S = c.to_statespace(reference=True)
        Y = rng.normal(size=(200, 4))
        u = np.array([c(k * Ts, Y[k])[0] for k in range(200)])
        res = control.forced_response(S, np.arange(200) * Ts, np.vstack([np.full(200, 0.3), Y.T]))
        # the difference form starts with m_prev = m_0 (no kick); the state-space with 0
        if derivative == "difference":
            x0 = np.zeros(S.nstates)
            x0[list(S.state_labels).index("x_T_prev")] = Y[0, 0]
            x0[list(S.state_labels).index("theta_prev")] = Y[0, 2]
            res = control.forced_response(S, np.arange(200) * Ts, np.vstack([np.full(200, 0.3), Y.T]), X0=x0)
        assert np.max(np.abs(u - res.outputs[0])) < 1e-10


def test_saturation_rate_limit_and_antiwindup():
    Ts = 0.01
    m = 250.0  # a double integrator x'' = f / m, the crane's rigid mass
    Ad = np.array([[1, Ts], [0, 1]])
    Bd = np.array([Ts**2 / 2, Ts]) / m

    def run(aw):
        c = PIDCraneController((400.0, 200.0, 600.0), None, sample_time=Ts, input="f_x", reference=2.0,
                               u_max=250.0, rate_max=2000.0, anti_windup=aw)
        x = np.zeros(2)
        X, U = [], []
        for k in range(3000):
            u = c(k * Ts, [x[0], x[1], 0.0, 0.0])[0]
            U.append(u)
            x = Ad @ x + Bd * u
            X.append(x[0])
        return np.array(X), np.array(U)

    Xn, Un = run("none")
    for aw in ("back-calculation", "clamping"):
        X, U = run(aw)
        assert np.max(np.abs(U)) <= 250.0 + 1e-9
        assert np.max(np.abs(np.diff(np.r_[0.0, U]))) <= 2000.0 * Ts + 1e-9
        assert X.max() - 2.0 < 0.75 * (Xn.max() - 2.0)  # windup overshoot down by a quarter at least
        assert abs(X[-1] - 2.0) < 1e-3


def test_bad_input():
    with pytest.raises(GantryError, match="sample_time"):
        PIDCraneController((1, 0, 0), None, sample_time=0.0)
    with pytest.raises(GantryError, match="input"):
        PIDCraneController((1, 0, 0), None, sample_time=0.01, input="torque")
    with pytest.raises(GantryError, match="sensors"):
        PIDCraneController((1, 0, 0), None, sample_time=0.01, sensors=("x_T", "theta"))
    with pytest.raises(GantryError, match="filter_n"):
        PIDCraneController((1, 0, 1), None, sample_time=0.01, filter_time=0.1, filter_n=5)
    with pytest.raises(GantryError, match="setpoint_weights"):
        PIDCraneController((1, 0, 1), None, sample_time=0.01, setpoint_weights=(2.0, 0.0))
    with pytest.raises(GantryError, match="u_max"):
        PIDCraneController((1, 0, 1), None, sample_time=0.01, u_max=-1)
    with pytest.raises(GantryError, match="kp"):
        PIDGains(float("nan"))
    with pytest.raises(GantryError, match="poles"):
        place_pid(rigid_crane_plant(load_crane_params(variant="chapter6")), [1, -1, -2, -3, -4], 0.01)
