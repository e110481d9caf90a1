"""Scheduled LQR and LQG (gantryctl.controllers.lqr) on the thesis frame, chapter 6 crane.

References: scipy.linalg.solve_discrete_are (solved here) for the LQR and Kalman gains;
exact linearizations between the schedule grid points (a finer plant family) for the
stability of the interpolated gains; the true state of the linear discrete plant for the
observer; frequency responses of the 12-mode plant for the mode selection.
"""

import control
import numpy as np
import pytest
import scipy.linalg as sla

from gantryctl.controllers.base import Controller
from gantryctl.controllers.lqr import (LQGController, ScheduledLQR, design_plant, pbh_uncontrollable,
                                       select_modes, _frf_peak_rel, _sub_basis)
from gantryctl.errors import GantryError
from gantryctl.linearize import linearize, load_crane_params, plant_family
from gantryctl.reduce import ReducedPlant, modal_basis

TS = 0.01


@pytest.fixture(scope="module")
def crane():
    return load_crane_params(variant="chapter6")


@pytest.fixture(scope="module")
def selection(frame, crane):
    return select_modes(frame, crane, n_candidates=12, n_keep=3)


@pytest.fixture(scope="module")
def design(frame, crane, selection):
    plant = design_plant(frame, crane, selection)
    fam = plant_family(plant, np.linspace(0.0, 12.0, 13))
    return plant, fam, ScheduledLQR(fam, sample_time=TS, travel=(0.0, 12.0))


def test_mode_selection_beats_the_lowest_modes(frame, crane, selection):
    """The selected modes reproduce f_x -> (x_T, theta, cp_x) of the 12-mode plant better than modes 1-3."""
    assert selection.indices[0] == 0  # the axial sway mode carries the trolley
    full = modal_basis(frame, 12, rayleigh_zeta=0.005)
    outs = ("x_T", "theta", "cp_x")
    w = 2 * np.pi * np.geomspace(0.05, 40.0, 300)
    for s in (3.0, 6.0, 9.0):
        ref = linearize(ReducedPlant(full, crane, planar=True, rigid_cable=True, outputs=outs), s)
        sel = linearize(ReducedPlant(_sub_basis(full, selection.indices), crane, planar=True, rigid_cable=True,
                                     outputs=outs), s)
        low = linearize(ReducedPlant(_sub_basis(full, [0, 1, 2]), crane, planar=True, rigid_cable=True,
                                     outputs=outs), s)
        e_sel, e_low = _frf_peak_rel(sel, ref, w), _frf_peak_rel(low, ref, w)
        assert e_sel <= e_low + 1e-12
        assert e_sel < 0.01  # 1 % of the peak response over 0.05-40 Hz


def test_lqr_gain_equals_independent_riccati(design):
    _, fam, lqr = design
    for i in range(fam.s.size):
        Aa, Ba = lqr.augmented(i)
        # python-control's ZOH discretisation agrees with the design's (block expm)
        d = control.c2d(fam.system(i), TS, "zoh")
        assert np.allclose(np.asarray(d.A), lqr.Ad[i], rtol=0, atol=1e-12)
        assert np.allclose(np.asarray(d.B), lqr.Bd[i], rtol=1e-10, atol=1e-16)
        P = sla.solve_discrete_are(Aa, Ba, lqr.Q, lqr.R)
        K = np.linalg.solve(lqr.R + Ba.T @ P @ Ba, Ba.T @ P @ Aa).ravel()
        assert np.allclose(lqr.K[i], K, rtol=1e-7, atol=1e-9 * np.max(np.abs(K)))


def test_kalman_gain_equals_independent_riccati(design):
    _, _, lqr = design
    lqg = LQGController(lqr, sensors=("x_T", "theta", "cp_x"))
    n = len(lqr.state_names)
    for i in (0, 6, 12):
        Ad, Bd, C = lqr.Ad[i], lqr.Bd[i], lqg.C[i]
        G = np.hstack([Bd, np.eye(n)])
        P = sla.solve_discrete_are(Ad.T, C.T, G @ lqg.QN @ G.T, lqg.V)
        M = P @ C.T @ np.linalg.inv(C @ P @ C.T + lqg.V)
        assert np.allclose(lqg.P[i], P, rtol=1e-6, atol=1e-9 * np.max(np.abs(P)))
        assert np.allclose(lqg.M[i], M, rtol=1e-6, atol=1e-9 * np.max(np.abs(M)))
        assert np.allclose(lqg.L[i], Ad @ M, rtol=1e-6, atol=1e-9 * np.max(np.abs(M)))


def test_stable_at_grid_points_and_between(design, frame, crane):
    plant, fam, lqr = design
    fine = np.linspace(0.0, 12.0, 49)  # grid points and three positions between each pair
    fine_fam = plant_family(plant, fine)  # exact linearizations there
    rep = lqr.check_stability(fine_fam, fine)
    assert rep.on_grid.sum() == 13 and (~rep.on_grid).sum() == 36
    assert rep.stable, rep.worst
    for sensors in (("x_T", "theta"), ("x_T", "theta", "cp_x")):
        lqg = LQGController(lqr, sensors=sensors)
        assert isinstance(lqg, Controller)
        rep = lqg.check_stability(fine_fam, fine)
        assert rep.stable, rep.worst
    # spillover: the LQG (3 modes) on the 12-mode plant
    big = ReducedPlant(modal_basis(frame, 12, rayleigh_zeta=0.005), crane, planar=True, rigid_cable=True,
                       outputs=("x_T", "theta", "cp_x"))
    rep = LQGController(lqr, sensors=("x_T", "theta")).check_stability(plant_family(big, fine), fine)
    assert rep.stable, rep.worst


def _observer_run(lqr, fam, sensors, i=6, t_end=5.0):
    s = fam.s[i]
    lqg = LQGController(lqr, sensors=sensors, reference=s)
    Ad, Bd, x0, u0 = lqr.model(s)
    C = lqg.C[i]
    names = lqr.state_names
    x = x0.copy()
    x[names.index("theta")] += 0.05
    x[names.index("eta_1")] += 2e-4
    x[names.index("x_T_dot")] += 0.02
    e0 = None
    for k in range(int(round(t_end / TS)) + 1):
        y = C @ x
        u = lqg(k * TS, y)[0]
        if e0 is None:
            e0 = lqg.estimate - x
        e = lqg.estimate - x
        x = x0 + Ad @ (x - x0) + Bd[:, 0] * (u - u0)
    return e0, e, x, names, s


def test_observer_converges_on_linear_plant(design):
    """LQG on the ZOH plant at mid-span, estimate from rest vs a swinging, vibrating truth."""
    _, fam, lqr = design
    # with c_p measured: whole-state error after 5 s below 2e-3 of the initial (observed 8.3e-4)
    e0, e, x, names, s = _observer_run(lqr, fam, ("x_T", "theta", "cp_x"))
    assert np.linalg.norm(e0) > 1e-2
    assert np.linalg.norm(e) < 2e-3 * np.linalg.norm(e0)
    assert abs(x[names.index("x_T")] - s) < 1e-3  # and the loop holds the trolley
    # with x_T and theta only: the crane states converge (observed 1.4e-3), the frame mode
    # at its own damping (0.5 %: exp(-0.206 * 5) = 0.36 of its initial error, or less)
    e0, e, x, names, s = _observer_run(lqr, fam, ("x_T", "theta"))
    crane_idx = [names.index(n) for n in ("x_T", "theta", "x_T_dot", "theta_dot")]
    assert np.linalg.norm(e[crane_idx]) < 5e-3 * np.linalg.norm(e0[crane_idx])
    k = names.index("eta_1")
    assert abs(e[k]) < 0.6 * abs(e0[k])


def test_bad_input(design, crane, frame):
    _, fam, lqr = design
    with pytest.raises(GantryError, match="sample_time"):
        ScheduledLQR(fam, sample_time=0.0)
    with pytest.raises(GantryError, match="semi-definite.*theta") as ei:
        ScheduledLQR(fam, sample_time=TS, q={"theta": -1.0, "x_T": 1.0})
    assert ei.value.field == "q"
    with pytest.raises(GantryError, match="positive definite") as ei:
        ScheduledLQR(fam, sample_time=TS, r=0.0)
    assert ei.value.field == "r"
    with pytest.raises(GantryError, match="does not cover"):
        ScheduledLQR(fam, sample_time=TS, travel=(0.0, 12.5))
    with pytest.raises(GantryError, match="not detectable.*xi"):
        ScheduledLQR(fam, sample_time=TS, q={"theta": 1.0}, q_integral=0.0)
    # the elastic cable on a rigid frame: delta is undamped and f_x cannot move it (PBH)
    rig = plant_family(ReducedPlant(None, crane, planar=True), np.array([0.0, 1.0]))
    with pytest.raises(GantryError, match="not stabilisable.*delta"):
        ScheduledLQR(rig, sample_time=TS)
    with pytest.raises(GantryError, match="sensors"):
        LQGController(lqr, sensors=("theta",))
    with pytest.raises(GantryError, match="measurement_noise"):
        LQGController(lqr, measurement_noise=(1e-3, 0.0))
    # PBH on a textbook pair: (diag(1.2, 0.5), [1, 0]^T) leaves 0.5 (stable) alone: stabilisable
    assert pbh_uncontrollable(np.diag([1.2, 0.5]), np.array([[1.0], [0.0]])) == []
    bad = pbh_uncontrollable(np.diag([0.5, 1.2]), np.array([[1.0], [0.0]]))
    assert len(bad) == 1 and abs(bad[0][0] - 1.2) < 1e-12 and abs(abs(bad[0][1][1]) - 1) < 1e-12


@pytest.fixture(scope="module")
def accel_lqg():
    """The LQG of designs/lqr_lqg.toml (acceleration input, sensors x_T, theta, cp_x,
    time-optimal reference), built by the design runner."""
    from gantryctl import design as dz

    spec = dz.load("lqr_lqg")
    frame, crane = dz._frame_and_crane(spec.scenario.values)
    ctx = dz._Context("reduced", spec.scenario, crane, frame, None, {})
    return spec, frame, crane, dz._build_lqg(spec, ctx).controller.ctl


def test_acceleration_lqg_stable_along_the_travel_on_a_12_mode_plant(accel_lqg):
    """Issue 12, linear check: the scheduled LQR on its 13-point grid and 49 positions between,
    and the LQG output-feedback loop (interpolated gains and filter) on the 12-mode plant at 24
    positions between the grid points: every spectral radius < 1 (observed worst 0.99817,
    the 0.5 % damped frame modes, exp(-zeta w Ts))."""
    from gantryctl import design as dz

    spec, frame, crane, lqg = accel_lqg
    rep = lqg.lqr.check_stability(lqg.lqr.family, np.linspace(0.0, 12.0, 49))
    assert rep.stable and rep.on_grid.sum() == 13
    fine = np.linspace(0.25, 11.75, 24)
    chk = design_plant(frame, dz._stretched_crane(spec.scenario, crane), list(range(12)), n_candidates=12,
                       trolley="acceleration")
    rep = lqg.check_stability(plant_family(chk, fine), fine)
    assert rep.stable and rep.worst[1] < 0.9999


def test_observer_frame_estimate_converges_in_the_nonlinear_run(accel_lqg):
    """Issue 12: the LQG's frame-coordinate estimate against the true modal coordinates of the
    nonlinear reduced crane on the same modes (12-mode basis, elastic cable, trolley on the
    time-optimal transfer from the 5 deg swing). Modes 0, 2, 6 of the basis are the design
    model's eta_1..3. After 5 s the estimate error is below 10 % of each coordinate's peak
    (observed 3.3 %, 7.6 %, 4.3 %; the static part of eta_3 differs by 3 % between the
    3-mode and the 12-mode crane coupling)."""
    import math

    from gantryctl.params import Drive, Initial
    from gantryctl.simulators import ReducedCrane

    spec, frame, crane, lqg = accel_lqg
    pl = ReducedPlant(modal_basis(frame, 12, rayleigh_zeta=0.005), crane, planar=True, rigid_cable=False,
                      trolley="acceleration")
    sim = ReducedCrane(pl, 0.005, drive=Drive("acceleration", a_max=1.0))
    est = []

    class Rec:
        sensors, sample_time, inputs = lqg.sensors, lqg.sample_time, lqg.inputs

        def reset(self):
            lqg.reset()
            est.clear()

        def __call__(self, t, y):
            u = lqg(t, y)
            est.append((t, lqg.estimate.copy()))
            return u

    res = sim.run(Initial(x_T=0.5, theta=math.radians(5.0), frame="static"), 10.0, controller=Rec(),
                  sample_time=0.01, sensors=lqg.sensors)
    T = np.array([e[0] for e in est])
    E = np.array([e[1] for e in est])
    for k, mode in enumerate((0, 2, 6)):
        true = np.interp(T, res.time, res[f"eta_{mode + 1}"])
        err = np.abs(E[:, lqg.state_names.index(f"eta_{k + 1}")] - true)
        assert np.max(err[T >= 5.0]) < 0.1 * np.max(np.abs(true)), mode
    assert abs(res["x_T"][-1] - 11.5) < 0.01
