"""Coupled frame-crane integration (cases I and III) against independent references.

References: a tight-tolerance scipy solution of the same monolithic equations (Sec. 5.3
MSD-pendulum), quasi-static support-flexibility formulas, an independently written
Cartesian elastic pendulum, energy balance, rigid limits, and convergence rates.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from gantryctl.cases import BangBang, Harmonic, run_crane
from gantryctl.coupled import CoupledSimulator, DirectSupport, TopBeamSupport, rk4_dt_limit
from gantryctl.eom import CraneParams, build_crane_model, direct_field, static_stretch
from gantryctl.errors import GantryError, SimulationError
from gantryctl.fe.assemble import assemble
from gantryctl.io import load_model

G = 9.81
THESIS_CRANE = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5)  # Table 5.3


@pytest.fixture(scope="module")
def fem():
    return assemble(load_model("thesis_frame").frame)


def crossing_frequency(t, x):
    """Mean frequency from upward zero crossings (linear interpolation) [Hz]."""
    zc = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tz = t[zc] - x[zc] * (t[zc + 1] - t[zc]) / (x[zc + 1] - x[zc])
    return (len(tz) - 1) / (tz[-1] - tz[0])


# ----------------------------------------------------------------------------------------
# Sec. 5.3: pendulum hanging from a vertical mass-spring-damper (Table 5.2)
# ----------------------------------------------------------------------------------------
MSD_M, MSD_C, MSD_K = 4.0, 20.0, 5000.0
PEND = CraneParams(m_T=1e-9, m_p=0.9, l_p=0.5, k=math.inf)  # massless pivot on the MSD
Y_ST = -(MSD_M + PEND.m_p + PEND.m_T) * G / MSD_K
MSD_T = 3.0


@pytest.fixture(scope="module")
def msd_reference():
    cm = build_crane_model(direct_field("y"), rigid_cable=True, planar=True, trolley="acceleration")
    ps = cm.pack_support([[MSD_M]], [[MSD_C]], [[MSD_K]], [-MSD_M * G])
    pv = cm.pack_params(PEND)
    x0 = np.array([Y_ST + 1e-6, 0.0, math.radians(5.0), 0.0, 0.0, 0.0])  # y0 = 1e-3 mm above rest
    f = lambda t, x: np.asarray(cm.rhs(x, [0, 0, 0], pv, ps)[0]).ravel()  # noqa: E731
    return solve_ivp(f, (0, MSD_T), x0, method="DOP853", rtol=1e-12, atol=1e-15, dense_output=True)


def msd_run(coupling, dt):
    sim = CoupledSimulator(sp.csr_matrix([[MSD_M]]), sp.csr_matrix([[MSD_C]]), sp.csr_matrix([[MSD_K]]),
                           DirectSupport([0], "y"), PEND, dt, rigid_cable=True, planar=True,
                           trolley="acceleration", coupling=coupling, output_dofs=[0], output_names=["y"],
                           F_ext=np.array([-MSD_M * G]))
    return sim.run([0.0, math.radians(5.0), 0.0, 0.0], MSD_T, lambda t: (0.0, 0.0, 0.0),
                   q0=np.array([Y_ST + 1e-6]), v0=np.zeros(1), progress=False)


def msd_errors(ref, run):
    X = ref.sol(run.time)
    ey = np.abs(run["y"] - X[0]).max() / np.abs(X[0] - Y_ST).max()
    et = np.abs(run["theta"] - X[2]).max() / np.abs(X[2]).max()
    return ey, et


def test_msd_pendulum_matches_tight_ode_solution_and_converges(msd_reference):
    dts = (2e-3, 1e-3, 5e-4)
    res = {c: [msd_errors(msd_reference, msd_run(c, dt)) for dt in dts] for c in ("thesis", "corrected")}
    th_thesis = np.array([e[1] for e in res["thesis"]])
    th_corr = np.array([e[1] for e in res["corrected"]])
    y_corr = np.array([e[0] for e in res["corrected"]])
    # swing angle: thesis scheme first order in the coupling, corrected second order
    assert np.allclose(np.log2(th_thesis[:-1] / th_thesis[1:]), 1.0, atol=0.1), th_thesis
    assert np.allclose(np.log2(th_corr[:-1] / th_corr[1:]), 2.0, atol=0.15), th_corr
    # observed: theta 5.4e-8 / 1.4e-8 / 3.4e-9 of its amplitude (corrected)
    assert th_corr[-1] < 1e-8
    # the MSD displacement carries Newmark's own O(dt^2) period error at 5 Hz
    assert np.allclose(np.log2(y_corr[:-1] / y_corr[1:]), 2.0, atol=0.1), y_corr
    assert y_corr[-1] < 1e-4  # observed 8.1e-5 of the peak at dt = 0.5 ms
    # Richardson extrapolation of the two finest runs removes the dt^2 term
    r1, r2 = msd_run("corrected", 1e-3), msd_run("corrected", 5e-4)
    X = msd_reference.sol(r1.time)
    y_rich = (4 * r2["y"][::2] - r1["y"]) / 3
    err = np.abs(y_rich - X[0]).max()
    assert err / np.abs(X[0] - Y_ST).max() < 1e-5  # observed 4.0e-6 of the peak
    assert err < 1e-10  # [m]; observed 8.4e-11 m


def _spectrum_peaks(t, x, fmax=8.0):
    x = (x - x.mean()) * np.hanning(x.size)
    n = 1 << (int(np.ceil(np.log2(x.size))) + 3)
    F = np.abs(np.fft.rfft(x, n))
    f = np.fft.rfftfreq(n, t[1] - t[0])
    keep = f < fmax
    return f[keep], F[keep]


def test_msd_spectra_pendulum_msd_and_second_harmonic():
    # 20 s: pendulum at sqrt(g/l)/2pi = 0.705 Hz; the MSD at sqrt(K/(M+m))/2pi = 5.084 Hz
    # (the thesis prints 5.804); the hanging pendulum drives the vertical MSD at twice
    # its frequency through the tension's theta^2 term only
    sim = CoupledSimulator(sp.csr_matrix([[MSD_M]]), sp.csr_matrix([[MSD_C]]), sp.csr_matrix([[MSD_K]]),
                           DirectSupport([0], "y"), PEND, 2e-3, rigid_cable=True, planar=True,
                           trolley="acceleration", output_dofs=[0], output_names=["y"],
                           F_ext=np.array([-MSD_M * G]))
    r = sim.run([0.0, math.radians(5.0), 0, 0], 20.0, lambda t: (0, 0, 0), q0=np.array([Y_ST + 1e-6]),
                v0=np.zeros(1), progress=False)
    f, S = _spectrum_peaks(r.time, r["theta"])
    assert f[np.argmax(S)] == pytest.approx(math.sqrt(G / 0.5) / (2 * math.pi), rel=5e-3)
    f, S = _spectrum_peaks(r.time[r.time > 3.0], r["y"][r.time > 3.0])  # after the 5 Hz transient decays
    assert f[np.argmax(S)] == pytest.approx(2 * math.sqrt(G / 0.5) / (2 * math.pi), rel=5e-3)
    f, S = _spectrum_peaks(r.time[r.time < 2.0], r["y"][r.time < 2.0], fmax=12)
    band = (f > 3) & (f < 8)
    assert f[band][np.argmax(S[band])] == pytest.approx(math.sqrt(MSD_K / (MSD_M + 0.9)) / (2 * math.pi), rel=0.03)
    # with a tenth of the swing the 2f component falls 100x: quadratic, i.e. nonlinear
    sim2 = CoupledSimulator(sp.csr_matrix([[MSD_M]]), sp.csr_matrix([[MSD_C]]), sp.csr_matrix([[MSD_K]]),
                            DirectSupport([0], "y"), PEND, 2e-3, rigid_cable=True, planar=True,
                            trolley="acceleration", output_dofs=[0], output_names=["y"],
                            F_ext=np.array([-MSD_M * G]))
    r2 = sim2.run([0.0, math.radians(0.5), 0, 0], 20.0, lambda t: (0, 0, 0), q0=np.array([Y_ST]),
                  v0=np.zeros(1), progress=False)
    a1 = np.ptp(r["y"][r.time > 5])
    a2 = np.ptp(r2["y"][r2.time > 5])
    assert a1 / a2 == pytest.approx(100.0, rel=0.02)


# ----------------------------------------------------------------------------------------
# the thesis frame
# ----------------------------------------------------------------------------------------
def test_flexible_support_lowers_swing_frequency_as_quasi_static_theory_predicts(fem, cp_compliance):
    # a support of stiffness k_s lengthens the pendulum by m_p g / k_s (the support
    # follows the cable force quasi-statically: frame modes ~6.6 Hz >> 0.5 Hz)
    k = {d: 1.0 / c for d, c in cp_compliance.items()}
    crane = CraneParams(50.0, 1200.0, 1.0, math.inf)
    f_rigid = math.sqrt(G / 1.0) / (2 * math.pi)
    r = run_crane(fem, crane, theta0=math.radians(0.5), t_end=40.0, flexibility="frame", planar=True)
    fx = crossing_frequency(r.time, r["theta"])
    assert fx == pytest.approx(math.sqrt(G / (1.0 + 1200 * G / k["ux"])) / (2 * math.pi), rel=1e-4)
    r = run_crane(fem, crane, phi0=math.radians(0.5), t_end=40.0, flexibility="frame")
    fz = crossing_frequency(r.time, r["phi"])
    # lateral: the top beam's own mass moves too, so the quasi-static estimate is a bound
    assert fz == pytest.approx(math.sqrt(G / (1.0 + 1200 * G / k["uz"])) / (2 * math.pi), rel=1e-3)
    assert fz < fx < f_rigid


def test_every_flexible_model_swings_lower_than_rigid_and_full_lowest(fem):
    f = {}
    for flex in ("rigid", "cable", "frame", "full"):
        r = run_crane(fem, THESIS_CRANE, theta0=math.radians(2), t_end=30.0, flexibility=flex, planar=True)
        f[flex] = crossing_frequency(r.time, r["theta"])
    # rigid: sqrt(g/l)/2pi = 0.4985 Hz (2 deg: amplitude correction 8e-5)
    assert f["rigid"] == pytest.approx(0.49849, rel=1e-4)
    # cable: the static stretch lengthens the pendulum: sqrt(g/(l + m_p g/k))
    assert f["cable"] == pytest.approx(math.sqrt(G / (1 + static_stretch(THESIS_CRANE))) / (2 * math.pi), rel=2e-4)
    assert f["full"] < min(f["cable"], f["frame"]) and max(f["cable"], f["frame"]) < f["rigid"]


def test_energy_balance_undamped_unforced(fem):
    # total mechanical energy of frame + crane; drift relative to the swing energy
    xc0 = [6.0, math.radians(5), math.radians(5), static_stretch(THESIS_CRANE), 0, 0, 0, 0]
    e_swing = THESIS_CRANE.m_p * G * (1 + static_stretch(THESIS_CRANE)) * (1 - math.cos(math.radians(5)) ** 2)
    drift = {}
    for c in ("thesis", "corrected", "iterated"):
        sim = CoupledSimulator(fem.Mff, 0 * fem.Mff, fem.Kff, TopBeamSupport(fem), THESIS_CRANE, 0.005,
                               trolley="acceleration", coupling=c)
        E = sim.run(xc0, 20.0, lambda t: (0, 0, 0), energy=True)["energy"]
        drift[c] = np.abs(E - E[0]).max() / e_swing
    # observed at dt = 5 ms over 20 s: thesis 1.9e-3, corrected 1.1e-6, iterated 2.4e-8
    assert drift["thesis"] > 1e-3
    assert drift["corrected"] < 5e-6
    assert drift["iterated"] < 3e-7


def test_rigid_model_energy_conserved_over_100_s():
    # rigid frame and cable, free trolley, spherical swing, unforced: RK4 inside CasADi
    r = run_crane(load_model("thesis_frame").frame, CraneParams(50.0, 200.0, 1.0, math.inf),
                  drive=Harmonic(1e-9, 1.0, t_off=0.0), theta0=math.radians(10), phi0=math.radians(5),
                  t_end=100.0, dt=0.001, flexibility="rigid")
    cm = build_crane_model(None, rigid_cable=True)
    p = cm.pack_params(CraneParams(50.0, 200.0, 1.0, math.inf))
    n = len(cm.crane_names)
    X = r.states.T  # x_T, theta, phi and their rates (a rigid cable has no delta)
    T, V = cm.energy.map(X.shape[0])(X[:, :n].T, X[:, n:].T, np.repeat(p[:, None], X.shape[0], axis=1))
    E = np.asarray(T).ravel() + np.asarray(V).ravel()
    e_swing = E[0] - (-200.0 * G * 1.0)  # above the hanging rest state
    # observed 6e-10 at dt = 1 ms (3.7e-7 at the thesis' 5 ms: RK4's error ~ dt^4)
    assert np.abs(E - E[0]).max() / e_swing < 1e-8
    # trolley and payload momentum along x is conserved too (no horizontal force)
    assert np.ptp(50 * r["x_T_dot"] + 200 * (r["x_T_dot"] + np.cos(r["theta"]) * np.cos(r["phi"]) * r["theta_dot"]
                                             - np.sin(r["theta"]) * np.sin(r["phi"]) * r["phi_dot"])) < 1e-9


def test_thesis_scheme_slowly_unstable_where_corrected_is_not(fem):
    # undamped case I, Table 5.3 crane, dt = 5 ms: the single-pass stagger pumps energy
    # into the vertical frame response (growth ~5x per 5 s after 15 s); two passes do not
    xc0 = [6.0, math.radians(5), math.radians(5), static_stretch(THESIS_CRANE), 0, 0, 0, 0]
    out = fem.free_index([fem.dof(fem.frame.cp_node, "uy")])
    ptp = {}
    for c in ("thesis", "corrected"):
        sim = CoupledSimulator(fem.Mff, 0 * fem.Mff, fem.Kff, TopBeamSupport(fem), THESIS_CRANE, 0.005,
                               trolley="acceleration", coupling=c, output_dofs=out, output_names=["uy"])
        uy = sim.run(xc0, 40.0, lambda t: (0, 0, 0))["uy"]
        n = uy.size
        ptp[c] = (np.ptp(uy[: n // 8]), np.ptp(uy[-n // 8:]))
    assert ptp["thesis"][1] > 10 * ptp["thesis"][0]
    assert ptp["corrected"][1] < 1.2 * ptp["corrected"][0]


def test_case_three_converges_at_the_expected_order(fem):
    # harmonic drive of a trolley rolling back and forth across a node, full flexibility.
    # (A bang-bang force kicks the frame's high modes at each switch; their Newmark
    # period error keeps dt = 1-4 ms out of the asymptotic range: see docs/coupled.md.)
    drive = Harmonic(300.0, 3.0)
    ref = run_crane(fem, THESIS_CRANE, drive=drive, x0=3.0, t_end=4.0, dt=0.00025, coupling="iterated")
    errs = {}
    for c in ("thesis", "corrected"):
        errs[c] = []
        for dt in (0.004, 0.002, 0.001):
            r = run_crane(fem, THESIS_CRANE, drive=drive, x0=3.0, t_end=4.0, dt=dt, coupling=c)
            step = int(round(dt / 0.00025))
            errs[c].append(np.abs(r["theta"] - ref["theta"][::step]).max())
    e = np.array(errs["thesis"])
    rate = np.log2(e[:-1] / e[1:])
    assert np.all((rate > 0.8) & (rate < 1.3)), e  # first order
    e = np.array(errs["corrected"])
    assert np.all(np.log2(e[:-1] / e[1:]) > 1.9), e  # observed 3.2, 2.4 (3.4e-8 -> 7.3e-10 rad)


def test_stiff_frame_and_cable_tend_to_the_rigid_model():
    frame = load_model("thesis_frame").frame
    rigid = run_crane(frame, THESIS_CRANE, theta0=math.radians(5), t_end=10.0, flexibility="rigid", planar=True)
    errs = []
    for s in (1.0, 6.0, 40.0):
        mats = tuple(type(m)(m.name, m.E * s, m.G * s, m.rho) for m in frame.materials)
        fr = frame.replace(materials=mats)
        crane = CraneParams(50.0, 1200.0, 1.0, 2.5e5 * s)
        dt = min(0.005, 0.5 * rk4_dt_limit(crane))
        r = run_crane(fr, crane, theta0=math.radians(5), t_end=10.0, flexibility="full", planar=True, dt=dt)
        step = int(round(0.005 / dt)) if dt < 0.005 else 1
        errs.append(np.abs(r["theta"][::step][: rigid.time.size] - rigid["theta"]).max())
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.04 * errs[0]  # falls like 1/stiffness: observed 0.026 at 40x


def test_elastic_cable_fixed_pivot_matches_cartesian_pendulum():
    # independent model: the payload as a free point mass on a linear spring from a fixed
    # pivot, in Cartesian coordinates
    crane = CraneParams(50.0, 200.0, 1.0, 2.0e4)
    th0, ph0 = math.radians(8), math.radians(4)
    r = run_crane(load_model("thesis_frame").frame, crane, theta0=th0, phi0=ph0, t_end=5.0, dt=0.001,
                  flexibility="cable")
    m, k, l0 = crane.m_p, crane.k, crane.l_p

    def f(t, y):
        x = y[:3]
        d = np.linalg.norm(x)
        a = -k * (d - l0) / m * x / d + np.array([0, -G, 0])
        return np.concatenate([y[3:], a])

    rho = l0 + static_stretch(crane)
    x0 = rho * np.array([math.sin(th0) * math.cos(ph0), -math.cos(th0) * math.cos(ph0), -math.sin(ph0)])
    sol = solve_ivp(f, (0, 5.0), np.concatenate([x0, np.zeros(3)]), method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=r.time)
    x, y, z = sol.y[:3]
    d = np.sqrt(x**2 + y**2 + z**2)
    phi = -np.arcsin(z / d)
    theta = np.arctan2(x, -y)
    assert np.abs(r["theta"] - theta).max() < 1e-9 * 1e3 * abs(th0)  # observed ~1e-8 rad
    assert np.abs(r["phi"] - phi).max() < 1e-6 * abs(ph0) * 1e3
    assert np.abs(r["delta"] - (d - l0)).max() < 1e-8


def test_bad_input_is_reported_with_field_and_limit(fem):
    with pytest.raises(GantryError, match=r"dt.*RK4.*dt <= "):
        run_crane(fem, CraneParams(50.0, 1200.0, 1.0, 2.5e9), theta0=0.1, t_end=1.0, dt=0.005)
    with pytest.raises(GantryError, match="phi"):
        run_crane(fem, THESIS_CRANE, phi0=math.radians(89.0), t_end=1.0)
    with pytest.raises(GantryError, match="x0"):
        run_crane(fem, THESIS_CRANE, x0=13.0, t_end=1.0)
    with pytest.raises(GantryError, match="flexibility"):
        run_crane(fem, THESIS_CRANE, t_end=1.0, flexibility="soft")
    # a drive that pushes the trolley past the right end: the run stops there and returns
    # what it computed, marked truncated with the time (issue 8)
    for flex in ("full", "rigid"):
        run = run_crane(fem, THESIS_CRANE, drive=BangBang(2000.0, 10.0), x0=6.0, t_end=8.0, flexibility=flex)
        assert run.info["truncated"] and "top beam" in run.info["message"] and "at t = " in run.info["message"]
        assert run.time[-1] < 8.0 and run["x_T"][-1] <= 12.0 + 1e-9 and run.states.shape[1] == run.time.size


@pytest.mark.parametrize("flexibility", ["rigid", "cable"])
def test_bang_bang_moves_the_centre_of_mass_exactly_the_design_distance(flexibility):
    # on a rigid frame only the drive acts along x: the pulse F, -F over 2 t1 takes the
    # trolley-payload centre of mass exactly d = F t1^2 / M and leaves it at rest,
    # whatever the swing does
    fr = load_model("thesis_frame").frame
    d, T = 6.0, 13.0
    drive = BangBang.for_distance(d, THESIS_CRANE.m_T + THESIS_CRANE.m_p, T)
    r = run_crane(fr, THESIS_CRANE, drive=drive, x0=2.0, t_end=16.0, dt=0.005, flexibility=flexibility)
    rho = THESIS_CRANE.l_p + (r["delta"] if "delta" in r else 0.0)  # a rigid cable has no delta
    xp = r["x_T"] + rho * np.sin(r["theta"]) * np.cos(r["phi"])
    mt, mp = THESIS_CRANE.m_T, THESIS_CRANE.m_p
    xcm = (mt * r["x_T"] + mp * xp) / (mt + mp)
    after = r.time >= T
    assert np.abs(xcm[after] - (2.0 + d)).max() < 1e-9 * d
    assert np.degrees(np.abs(r["theta"][after]).max()) > 0.5  # the payload still swings


def test_msd_pendulum_small_swing_matches_the_linear_model():
    # linearised Sec. 5.3 system: theta'' + g/l theta = 0 and (M + m) y'' + C y' + K y = 0,
    # decoupled; the nonlinear run at 0.05 deg approaches it to O(theta0^2)
    from gantryctl.cases import MSDPendulum

    sys_ = MSDPendulum(MSD_M, MSD_C, MSD_K, 0.9, 0.5)
    th0 = math.radians(0.05)
    r = sys_.run(theta0=th0, y0=0.0, t_end=10.0, dt=5e-4)
    w = math.sqrt(G / 0.5)
    assert np.abs(r["theta"] - th0 * np.cos(w * r.time)).max() / th0 < 1e-5  # observed 2e-6
    # the products y theta (vertical pivot motion modulating gravity) are second order: test
    # the MSD with a larger offset on its own
    y0 = 1e-4
    r = sys_.run(theta0=th0, y0=y0, t_end=10.0, dt=5e-4)
    # y: damped oscillator from y0 at rest (Newmark: O(dt^2) period error at 5 Hz)
    mt = MSD_M + 0.9
    wn, z = math.sqrt(MSD_K / mt), MSD_C / (2 * math.sqrt(MSD_K * mt))
    wd = wn * math.sqrt(1 - z * z)
    y_lin = y0 * np.exp(-z * wn * r.time) * (np.cos(wd * r.time) + z / math.sqrt(1 - z * z) * np.sin(wd * r.time))
    # observed 8e-5 of y0 (the swing's quadratic forcing adds ~1e-9 m)
    assert np.abs(r["y"] - sys_.static_y - y_lin).max() / y0 < 2e-4
    f = sys_.frequencies_hz
    assert f[0] == pytest.approx(0.70497, rel=1e-4) and f[1] == pytest.approx(5.0840, rel=1e-4)


def test_blow_up_is_stopped_with_time_and_state(fem):
    # the thesis' literal moving mass (m_T + m_p) implicit with an elastic cable: the
    # payload's share comes back one step late as a negative explicit mass and the
    # stagger diverges (docs/coupled.md); the run must stop with the time, not return NaN
    xc0 = [6.0, math.radians(5), math.radians(5), static_stretch(THESIS_CRANE), 0, 0, 0, 0]
    sim = CoupledSimulator(fem.Mff, 0 * fem.Mff, fem.Kff, TopBeamSupport(fem), THESIS_CRANE, 0.005,
                           trolley="acceleration", coupling="thesis", moving_mass="total")
    with pytest.raises(SimulationError, match=r"(diverged|non-finite).*t = \d"):
        sim.run(xc0, 5.0, lambda t: (0, 0, 0))
    with pytest.raises(GantryError, match="xc0"):
        sim.run([6.0, math.nan, 0, 0, 0, 0, 0, 0], 1.0, lambda t: (0, 0, 0))
    with pytest.raises(GantryError, match="inputs"):
        sim.run(xc0, 1.0, lambda t: (math.inf, 0, 0))


def test_top_beam_refinement_converges_and_exercises_the_sparse_path():
    # 1x (306 free DOFs, dense inverse) vs 16x (1206 DOFs, sparse LU): same physics
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from benchmarks.moving_loads import thesis_frame

    drive = BangBang.for_distance(6.0, 1250.0, 13.0)
    r1 = run_crane(thesis_frame(1), THESIS_CRANE, drive=drive, x0=1.0, t_end=15.0)
    r16 = run_crane(thesis_frame(16), THESIS_CRANE, drive=drive, x0=1.0, t_end=15.0)
    assert r16.info["n_free"] > 600  # the sparse branch of MovingNewmark
    uy1, uy16 = np.abs(r1["cp_y"]).max(), np.abs(r16["cp_y"]).max()
    assert uy16 == pytest.approx(uy1, rel=1e-4)  # observed 3e-6
    assert r16["x_T"][-1] == pytest.approx(r1["x_T"][-1], abs=1e-3)
    assert np.abs(r16["theta"] - r1["theta"]).max() < 1e-3 * np.abs(r1["theta"]).max() + 1e-6


# -- the node-crossing rule -------------------------------------------------------------
def _cubic(x0, v0, a0, j):
    return lambda t: (x0 + v0 * t + 0.5 * a0 * t * t + j * t**3 / 6.0, v0 + a0 * t + 0.5 * j * t * t)


def test_crossing_time_is_exact_on_a_quadratic_path():
    from gantryctl.coupled import crossing_time

    x0, v0, a0, node = 0.3, 0.8, 1.5, 0.305
    exact = (-v0 + math.sqrt(v0 * v0 + 2 * a0 * (node - x0))) / a0
    assert crossing_time(node, 0.01, x0, v0, a0, _cubic(x0, v0, a0, 0.0), 1.0) == pytest.approx(exact, rel=1e-13)


def test_crossing_time_converges_at_sixth_order_and_beats_linear_interpolation():
    """A cubic path (jerk 40 m/s^3): the prediction is O(h^3) in time, the Newton step on
    the integrated path squares it (observed rate ~6 in h); the linear interpolation between
    the step's ends that the coupled pass used before is O(h^2)."""
    from gantryctl.coupled import crossing_time

    x0, v0, a0, j = 0.0, 0.5, 2.0, 40.0
    path = _cubic(x0, v0, a0, j)
    err_new, err_lin = [], []
    for h in (0.02, 0.01, 0.005):
        t_true = 0.6 * h
        node = path(t_true)[0]
        err_new.append(abs(crossing_time(node, h, x0, v0, a0, path, 1.0) - t_true))
        x1 = path(h)[0]
        err_lin.append(abs(h * (node - x0) / (x1 - x0) - t_true))
    rate_new = np.log2(err_new[0] / err_new[1]), np.log2(err_new[1] / err_new[2])
    rate_lin = np.log2(err_lin[0] / err_lin[1]), np.log2(err_lin[1] / err_lin[2])
    assert min(rate_new) > 5.5, rate_new
    assert max(abs(r - 2.0) for r in rate_lin) < 0.2, rate_lin
    assert err_new[0] < 1e-3 * err_lin[0]


def test_crossing_time_symbolic_equals_numeric():
    """The one rule evaluates in CasADi too (the reduced plant's call) with the same value."""
    import casadi as ca

    from gantryctl.coupled import crossing_time

    x0, v0, a0, j, h = 1.0, -0.7, 0.9, -3.0, 0.01
    path = _cubic(x0, v0, a0, j)
    node = path(0.37 * h)[0]
    s = ca.SX.sym("s", 4)
    tau = crossing_time(s[0], s[1], s[2], s[3], a0, lambda t: path(t), 2.0)
    num = crossing_time(node, h, x0, v0, a0, path, 2.0)
    assert float(ca.Function("f", [s], [tau])(ca.DM([node, h, x0, v0]))) == pytest.approx(num, rel=1e-13)
    # at rest: no Newton step, no division by zero
    assert crossing_time(0.5, h, 0.5, 0.0, 0.0, lambda t: (0.5, 0.0), 1.0) == h
