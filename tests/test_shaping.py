"""Input shapers (gantryctl.controllers.shaping).

Independent references: the thesis' Eqs. 22-23 written out by hand; damped second-order
modes simulated with python-control's ``forced_response`` (chained over the constant pieces
of the shaped command, so every switch, on or off the 5 ms grid, is integrated exactly by
the matrix exponential) and with the closed-form step response summed over the impulses;
the closed-form undamped sensitivity curves ``|cos(pi r / 2)|^n`` and their insensitivity
widths; the EI closed form; the linear crane plant of ``gantryctl.linearize``, whose swing
and frame modal amplitudes are measured with numpy's left eigenvectors.
"""

import dataclasses
import math

import control
import numpy as np
import pytest

from gantryctl.controllers import shaping as sh
from gantryctl.errors import GantryError
from gantryctl.linearize import PlantFamily, linear_plant, linearize, load_crane_params, plant_family
from gantryctl.reduce import ReducedPlant, modal_basis

GRID = 0.005  # the simulators' 5 ms step [s]


@pytest.fixture(scope="module")
def ch6():
    return load_crane_params(variant="chapter6")


# ----------------------------------------------------------------------------------------
# independent simulation helpers
# ----------------------------------------------------------------------------------------
def _mode_ss(f_hz, zeta):
    """y'' + 2 zeta w y' + w^2 y = w^2 u: unit static gain, states (y, y')."""
    w = 2 * math.pi * f_hz
    return control.ss([[0.0, 1.0], [-w * w, -2 * zeta * w]], [[0.0], [w * w]], [[1.0, 0.0]], [[0.0]])


def _simulate(sys, cmd, t_end, window=0.0, n_window=2):
    """Chain forced_response over the constant pieces of ``cmd`` up to ``t_end``.

    Returns the state at ``t_end`` and, if ``window > 0``, the outputs on
    ``n_window`` equally spaced points of ``[t_end, t_end + window]`` (input held).
    """
    sw = np.asarray(cmd.switch_times, dtype=float)
    knots = np.unique(np.r_[0.0, sw[(sw > 0) & (sw < t_end)], t_end])
    x = np.zeros(sys.nstates)
    for a, b in zip(knots[:-1], knots[1:]):
        u = cmd(0.5 * (a + b))
        r = control.forced_response(sys, T=np.array([a, b]), U=np.full(2, u), X0=x, return_x=True)
        x = r.states[:, -1]
    if window <= 0:
        return x, None, None
    T = np.linspace(t_end, t_end + window, n_window)
    r = control.forced_response(sys, T=T, U=np.full(T.size, cmd(t_end + 1e-9)), X0=x, return_x=True)
    return x, T, np.atleast_2d(r.outputs)


def _envelope(x, u, f_hz, zeta):
    """Exact amplitude of the free oscillation of the mode about its equilibrium u."""
    w = 2 * math.pi * f_hz
    wd = w * math.sqrt(1 - zeta * zeta)
    e, de = x[0] - u, x[1]
    return math.hypot(e, (de + zeta * w * e) / wd)


def _step_closed_form(tau, f_hz, zeta):
    """Closed-form unit step response of the mode, 0 for tau < 0."""
    w = 2 * math.pi * f_hz
    wd = w * math.sqrt(1 - zeta * zeta)
    tau = np.asarray(tau, dtype=float)
    y = 1 - np.exp(-zeta * w * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * tau))
    return np.where(tau >= 0, y, 0.0)


def _off_grid(times):
    frac = np.abs(times / GRID - np.round(times / GRID))
    return np.all(frac[1:] > 1e-3)


# ----------------------------------------------------------------------------------------
# designs against the thesis' equations and the closed forms
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.0, 0.03, 0.3])
def test_zvdd_is_thesis_eq_22_23(zeta):
    f = 1.1147
    wn = 2 * math.pi * f
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    D = 1 + 3 * K + 3 * K ** 2 + K ** 3
    dt = math.pi / (wn * math.sqrt(1 - zeta ** 2))
    s = sh.zvdd(f, zeta)
    np.testing.assert_allclose(s.amplitudes, [1 / D, 3 * K / D, 3 * K ** 2 / D, K ** 3 / D], rtol=1e-14)
    np.testing.assert_allclose(s.times, [0, dt, 2 * dt, 3 * dt], rtol=1e-14, atol=0)
    np.testing.assert_allclose(sh.zv(f, zeta).amplitudes, [1 / (1 + K), K / (1 + K)], rtol=1e-14)
    np.testing.assert_allclose(sh.zvd(f, zeta).amplitudes, np.array([1, 2 * K, K * K]) / (1 + K) ** 2, rtol=1e-14)
    assert s.duration == pytest.approx(3 * dt, rel=1e-14)
    assert (s.frequency, s.damping, s.name) == (f, zeta, "zvdd")


@pytest.mark.parametrize("kind,n", [("zv", 1), ("zvd", 2), ("zvdd", 3)])
def test_undamped_sensitivity_is_cos_power(kind, n):
    f0 = 0.8
    s = sh.design_shaper(kind, f0)
    r = np.linspace(0.0, 3.0, 301)
    np.testing.assert_allclose(s.sensitivity(r * f0), 100 * np.abs(np.cos(np.pi * r / 2)) ** n, atol=1e-12)
    # normalised 5 % insensitivity: 2/pi (acos(-c) - acos(c)), c = 0.05^(1/n)
    c = 0.05 ** (1 / n)
    lo, hi = s.insensitivity(0.05)
    assert (hi - lo) / f0 == pytest.approx(2 / math.pi * (math.acos(-c) - math.acos(c)), rel=1e-10)
    assert lo == pytest.approx(f0 * 2 / math.pi * math.acos(c), rel=1e-10)


def test_ei_undamped_closed_form_and_insensitivity():
    V = 0.05
    s = sh.ei(2.0, 0.0, V)
    np.testing.assert_allclose(s.amplitudes, [(1 + V) / 4, (1 - V) / 2, (1 + V) / 4], rtol=1e-12)
    np.testing.assert_allclose(s.times, [0.0, 0.25, 0.5], rtol=1e-12, atol=1e-15)
    r = np.linspace(0.2, 1.8, 161)
    np.testing.assert_allclose(s.sensitivity(2.0 * r),
                               100 * np.abs((1 + V) / 2 * np.cos(np.pi * r) + (1 - V) / 2), atol=1e-10)
    # moving away from x = pi r = pi, V(x) rises through 0 to V at cos x = (3V - 1) / (1 + V)
    x_lo = math.acos((3 * V - 1) / (1 + V))
    lo, hi = s.insensitivity(V)
    assert lo == pytest.approx(2.0 * x_lo / math.pi, rel=1e-10)
    assert (hi - lo) / 2.0 == pytest.approx(2 - 2 * x_lo / math.pi, rel=1e-10)
    assert (hi - lo) / 2.0 == pytest.approx(0.3995, abs=5e-4)  # the published EI width at 5 %


def test_ei_damped_meets_its_constraints_on_a_simulated_mode():
    f0, zeta, V = 0.9, 0.05, 0.05
    s = sh.ei(f0, zeta, V)

    def sim_V(f):  # residual of the shaped step relative to a unit step applied at t_N
        cmd = s.shape(sh.step())
        x, _, _ = _simulate(_mode_ss(f, zeta), cmd, s.duration)
        return _envelope(x, 1.0, f, zeta) / _envelope(np.zeros(2), 1.0, f, zeta)

    assert sim_V(f0) == pytest.approx(V, rel=1e-9)
    h = 1e-4 * f0
    slope = (sim_V(f0 + h) - sim_V(f0 - h)) / (2 * h)  # dV/df = 0 at f0 (O(h^2) difference)
    assert abs(slope) * f0 / V < 1e-6
    f = np.linspace(0.6 * f0, 1.4 * f0, 801)
    Vs = s.sensitivity(f) / 100
    assert Vs[f < f0].min() < 2e-3 and Vs[f > f0].min() < 2e-3  # two zeros (grid-limited)
    assert Vs[np.abs(f - f0) < 0.05 * f0].max() == pytest.approx(V, rel=1e-6)  # the hump is at f0
    # the published curve fit (Singhose, Seering & Singer), a loose cross-check
    A1 = 0.24968 + 0.24961 * V + 0.80008 * zeta + 1.23328 * V * zeta + 0.49599 * zeta ** 2 + 3.17316 * V * zeta ** 2
    A3 = 0.25149 + 0.21474 * V - 0.83249 * zeta + 1.41498 * V * zeta + 0.85181 * zeta ** 2 - 4.90094 * V * zeta ** 2
    np.testing.assert_allclose(s.amplitudes, [A1, 1 - A1 - A3, A3], atol=1e-3)
    Td = 1 / (f0 * math.sqrt(1 - zeta ** 2))
    np.testing.assert_allclose(s.times / Td, [0, 0.5, 1.0], atol=5e-3)


# ----------------------------------------------------------------------------------------
# zero residual vibration on the design mode, impulse times off the 5 ms grid
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd"])
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.2])
def test_zero_residual_on_simulated_mode_off_grid(kind, zeta):
    f = 1.1103133904  # the linear plant's swing pole (force input), not a grid divisor
    s = sh.design_shaper(kind, f, zeta)
    assert _off_grid(s.times)
    cmd = s.shape(sh.step(0.3))
    tN = s.duration
    # python-control, chained over the staircase's pieces; residual sampled on the 5 ms grid
    x, T, y = _simulate(_mode_ss(f, zeta), cmd, tN, window=3.0, n_window=601)
    shaped_env = _envelope(x, 0.3, f, zeta)
    unshaped_env = _envelope(np.zeros(2), 0.3, f, zeta)  # a plain step applied at t_N
    assert shaped_env / unshaped_env < 1e-6
    assert np.max(np.abs(y[0] - 0.3)) < 1e-6 * 0.3
    # the closed-form step response summed over the impulses, on the 5 ms grid after t_N
    t = np.arange(math.ceil(tN / GRID), math.ceil(tN / GRID) + 600) * GRID
    y_cf = 0.3 * sum(a * _step_closed_form(t - ti, f, zeta) for ti, a in zip(s.times, s.amplitudes))
    y_un = 0.3 * _step_closed_form(t - t[0], f, zeta)
    assert np.max(np.abs(y_cf - 0.3)) < 1e-6 * np.max(np.abs(y_un - 0.3))
    y_tN = 0.3 * sum(a * _step_closed_form(tN - ti, f, zeta) for ti, a in zip(s.times, s.amplitudes))
    assert y[0, 0] == pytest.approx(y_tN, abs=1e-12)  # python-control and the closed form agree at t_N


def test_rounding_impulse_times_to_the_grid_leaves_vibration():
    """ZV's second impulse rounded to the 5 ms grid leaves ~1e-3; ZVDD's cubic zero hides it (~1e-9)."""
    f = 1.1103133904
    for design, bound in ((sh.zv(f), (1e-4, 1e-2)), (sh.zvdd(f), (1e-11, 1e-7))):
        rounded = sh.Shaper(np.round(design.times / GRID) * GRID, design.amplitudes, f, 0.0, "rounded")
        x, _, _ = _simulate(_mode_ss(f, 0.0), rounded.shape(sh.step()), rounded.duration)
        V = _envelope(x, 1.0, f, 0.0)
        assert bound[0] < V < bound[1]
        assert V == pytest.approx(rounded.residual_vibration(f, 0.0) / 100, rel=1e-6)


@pytest.mark.parametrize("kind", ["zvd", "zvdd", "ei"])
@pytest.mark.parametrize("zeta_mode", [0.0, 0.1])
def test_sensitivity_equals_simulated_residual(kind, zeta_mode):
    f0 = 0.7317
    s = sh.design_shaper(kind, f0, 0.05)
    freqs = f0 * np.array([0.5, 0.83, 1.0, 1.17, 1.6, 2.3])
    V = s.residual_vibration(freqs, zeta_mode) / 100
    cmd = s.shape(sh.step())
    for fi, Vi in zip(freqs, V):
        x, _, _ = _simulate(_mode_ss(fi, zeta_mode), cmd, s.duration)
        sim = _envelope(x, 1.0, fi, zeta_mode) / _envelope(np.zeros(2), 1.0, fi, zeta_mode)
        assert sim == pytest.approx(Vi, rel=1e-8, abs=1e-12)
        # direct evaluation |sum A_i exp(-conj(p) t_i)| |exp(p t_N)|
        w = 2 * math.pi * fi
        p = complex(-zeta_mode * w, w * math.sqrt(1 - zeta_mode ** 2))
        direct = abs(np.sum(s.amplitudes * np.exp(-np.conj(p) * s.times))) * abs(np.exp(p * s.duration))
        assert direct == pytest.approx(Vi, rel=1e-12, abs=1e-15)
    # vectorised over frequency and broadcast over damping
    assert s.sensitivity(freqs, zeta_mode).shape == (6,)
    assert s.residual_vibration(np.ones((2, 3)), [0.0, 0.1, 0.2]).shape == (2, 3)
    assert s.residual_vibration(0.0) == pytest.approx(100.0, rel=1e-14)


def test_multi_mode_shaper_cancels_both_modes():
    swing, frame = (0.49649, 0.0), (6.5327, 0.02)
    s = sh.multi_mode([swing, frame], kind=["zvdd", "zvd"])
    assert len(s.modes) == 2 and s.name == "zvdd*zvd"
    assert s.duration == pytest.approx(sh.zvdd(*swing).duration + sh.zvd(*frame).duration, rel=1e-14)
    assert np.sum(s.amplitudes) == pytest.approx(1.0, abs=1e-14) and len(s) == 12
    cmd = s.shape(sh.step())
    for f, z in (swing, frame):
        x, _, _ = _simulate(_mode_ss(f, z), cmd, s.duration)
        assert _envelope(x, 1.0, f, z) / _envelope(np.zeros(2), 1.0, f, z) < 1e-6
    # each factor alone leaves the other mode vibrating
    x, _, _ = _simulate(_mode_ss(*frame), sh.zvdd(*swing).shape(sh.step()), sh.zvdd(*swing).duration)
    assert _envelope(x, 1.0, *frame) > 1e-2


# ----------------------------------------------------------------------------------------
# shaping commands
# ----------------------------------------------------------------------------------------
def test_shaped_step_is_a_staircase_at_the_impulse_times():
    s = sh.zvdd(1.1103, 0.05)
    cmd = s.shape(sh.step(2.0, t0=0.3))
    np.testing.assert_allclose(cmd.switch_times, 0.3 + s.times, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cmd.values, 2.0 * np.cumsum(s.amplitudes), rtol=1e-15)
    t = np.random.default_rng(1).uniform(-1.0, 3.0, 500)
    direct = 2.0 * np.sum(s.amplitudes * (t[:, None] - 0.3 - s.times >= 0), axis=1)
    np.testing.assert_allclose(cmd(t), direct, atol=1e-15)
    # right-continuous at the (off-grid) switch times
    for k, ts in enumerate(cmd.switch_times):
        assert cmd(ts) == pytest.approx(2.0 * np.sum(s.amplitudes[:k + 1]), rel=1e-15)
    assert cmd(0.29) == 0.0
    assert list(cmd.switches_in(0.3, 0.3 + s.duration)) == list(cmd.switch_times[1:-1])


def test_shaped_bang_bang_keeps_the_travel_and_rests():
    bb = sh.bang_bang(12.0, 1.0)  # thesis chapter 6: 12 m at +-1 m/s^2
    np.testing.assert_allclose(bb.breaks, [0.0, math.sqrt(12.0), 2 * math.sqrt(12.0)], rtol=1e-15)
    s = sh.zvdd(0.4985)
    a = s.shape(bb)
    assert a.switch_times.size == 3 * 4
    dur = np.diff(a.breaks)
    vals = a.values[:-1]
    v = np.r_[0.0, np.cumsum(vals * dur)]
    x = np.sum(v[:-1] * dur + 0.5 * vals * dur ** 2)
    assert v[-1] == pytest.approx(0.0, abs=1e-12) and a.values[-1] == 0.0
    assert x == pytest.approx(12.0, rel=1e-12)
    assert np.max(np.abs(a.values)) <= 1.0 + 1e-15  # the shaper keeps the acceleration limit
    coast = sh.bang_bang(12.0, 1.0, v_max=1.5)
    np.testing.assert_allclose(coast.breaks, [0, 1.5, 1.5 + (12 - 2.25) / 1.5, 3 + 6.5], rtol=1e-15)


def test_shape_callables_and_samples():
    s = sh.zvd(0.9, 0.1)
    c = s.shape(np.sin)
    t = np.linspace(-0.5, 4.0, 91)
    ref = sum(a * np.where(t - ti >= 0, np.sin(t - ti), 0.0) for ti, a in zip(s.times, s.amplitudes))
    np.testing.assert_allclose(c(t), ref, atol=1e-15)
    np.testing.assert_allclose(s.shape(lambda x: math.cos(x), rest=1.0)(t),
                               sum(a * np.where(t - ti >= 0, np.cos(t - ti), 1.0)
                                   for ti, a in zip(s.times, s.amplitudes)), atol=1e-15)
    np.testing.assert_allclose(c.switch_times, s.times)
    tk, uk = np.array([0.0, 0.5, 1.0]), np.array([1.0, -1.0, 0.0])
    zoh = s.shape((tk, uk))
    assert isinstance(zoh, sh.PiecewiseConstant)
    lin = s.shape((tk, uk), hold="linear")
    ref_lin = sum(a * np.where(t - ti >= 0, np.interp(t - ti, tk, uk), 0.0) for ti, a in zip(s.times, s.amplitudes))
    np.testing.assert_allclose(lin(t), ref_lin, atol=1e-15)
    assert lin.switch_times.size == 9


# ----------------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("call,field", [
    (lambda: sh.zv(0.0), "f_hz"), (lambda: sh.zvdd(-1.0), "f_hz"), (lambda: sh.zvd(float("nan")), "f_hz"),
    (lambda: sh.zvdd(1.0, 1.0), "zeta"), (lambda: sh.zvdd(1.0, -0.01), "zeta"), (lambda: sh.zv(1.0, 1.5), "zeta"),
    (lambda: sh.ei(1.0, 0.0, 0.0), "vtol"), (lambda: sh.ei(1.0, 0.0, 1.0), "vtol"),
    (lambda: sh.ei(1.0, 0.0, 5.0), "vtol"), (lambda: sh.ei(1.0, 0.0, -0.05), "vtol"),
    (lambda: sh.design_shaper("zvddd", 1.0), "kind"),
    (lambda: sh.Shaper([0.0, 0.5], [0.5, 0.6], 1.0, 0.0), "amplitudes"),
    (lambda: sh.Shaper([0.0, 0.5, 0.4], [0.3, 0.3, 0.4], 1.0, 0.0), "times"),
    (lambda: sh.Shaper([0.1, 0.5], [0.5, 0.5], 1.0, 0.0), "times"),
    (lambda: sh.Shaper([0.0, 0.5], [0.5, 0.5], 0.0, 0.0), "frequency"),
    (lambda: sh.Shaper([0.0, 0.5], [0.5, 0.5], 1.0, 1.0), "damping"),
    (lambda: sh.zv(1.0).residual_vibration(-1.0), "f_hz"),
    (lambda: sh.zv(1.0).residual_vibration(1.0, 1.2), "zeta"),
    (lambda: sh.bang_bang(-1.0, 1.0), "distance"),
    (lambda: sh.zv(1.0).shape("step"), "reference"),
])
def test_bad_input_names_the_field(call, field):
    with pytest.raises(GantryError) as e:
        call()
    assert e.value.field == field
    assert e.value.expected


# ----------------------------------------------------------------------------------------
# the thesis' numbers (chapter 6, Table 6.1)
# ----------------------------------------------------------------------------------------
def test_thesis_table_6_1_implies_mass_ratio_3_and_zero_damping(ch6):
    printed = sh.thesis_zvdd("printed")
    np.testing.assert_array_equal(printed.times, [0, 0.5791, 1.1582, 1.7373])
    np.testing.assert_array_equal(printed.amplitudes, [0.125, 0.375, 0.375, 0.125])
    f, z = sh.implied_design(printed.times, printed.amplitudes)
    assert z == 0.0  # 0.375 / 0.125 = 3 K exactly: K = 1
    assert f == pytest.approx(1 / (2 * 0.5791), rel=1e-12)
    assert sh.implied_mass_ratio(f, 1.0, 9.81) == pytest.approx(3.0, abs=1e-4)  # not 1 + 200/50 = 5
    # the stated design: sqrt(g/l (1 + m_p/m_T)) / 2 pi = 1.1147 Hz, times 0/0.4486/0.8971/1.3457 s
    assert sh.swing_frequency(ch6, "f_x") == pytest.approx(math.sqrt(9.81 * 5) / (2 * math.pi), rel=1e-14)
    assert sh.swing_frequency(ch6, "f_x") == pytest.approx(1.1147, abs=5e-5)
    np.testing.assert_allclose(sh.thesis_zvdd("stated").times, [0, 0.4486, 0.8971, 1.3457], atol=5e-5)
    assert sh.swing_frequency(ch6, "a_x") == sh.swing_frequency(ch6, "v_x") == pytest.approx(
        math.sqrt(9.81) / (2 * math.pi), rel=1e-14)
    # the printed table on the stated mode leaves |cos^3(pi r / 2)|, r = 1.1147 / 0.8634
    r = sh.swing_frequency(ch6, "f_x") / f
    assert printed.residual_vibration(sh.swing_frequency(ch6, "f_x"), 0.0) == pytest.approx(
        100 * abs(math.cos(math.pi * r / 2)) ** 3, rel=1e-10)
    assert 8.0 < printed.residual_vibration(sh.swing_frequency(ch6, "f_x"), 0.0) < 9.0


def test_linear_plant_swing_pole_force_vs_acceleration(frame, ch6):
    """The swing pole of linear_plant: coupled for f_x, pendulum for a_x; frame and cable shifts."""
    out = {}
    for trolley, inp in (("force", "f_x"), ("acceleration", "a_x")):
        for rigid_cable in (True, False):
            sys = linear_plant(frame, 6.0, n_modes=6, crane=ch6, planar=True, trolley=trolley,
                               rigid_cable=rigid_cable)
            out[trolley, rigid_cable] = sh.select_mode(sys).f_hz
            if trolley == "force":
                # the lowest oscillatory pair is the trolley rolling in its own dip, not the swing
                modes = sh.oscillatory_modes(sys)
                assert modes[0].f_hz < 0.01 and sh.select_mode(sys).index == 1
        rigid = linearize(ReducedPlant(None, ch6, planar=True, rigid_cable=True, trolley=trolley), 0.0)
        out[trolley, "rigid frame"] = sh.select_mode(rigid).f_hz
        assert out[trolley, "rigid frame"] == pytest.approx(sh.swing_frequency(ch6, inp), rel=1e-9)
    f_coupled, f_pend = sh.swing_frequency(ch6, "f_x"), sh.swing_frequency(ch6, "a_x")
    # flexible frame, rigid cable: shift of the swing frequency by the frame
    d_force = out["force", True] / f_coupled - 1
    d_acc = out["acceleration", True] / f_pend - 1
    assert 0 < d_force < 2e-5  # +8.5e-6 (1.11466 vs 1.11465 Hz)
    assert -2e-4 < d_acc < -5e-5  # -1.05e-4 (0.49844 vs 0.49849 Hz): the frame's axial compliance
    # flexible cable: the static stretch m_p g / k lengthens the pendulum (-0.39 %)
    for trolley, inp in (("force", "f_x"), ("acceleration", "a_x")):
        assert out[trolley, False] == pytest.approx(sh.swing_frequency(ch6, inp, stretch=True), rel=2e-4)
        assert out[trolley, False] / sh.swing_frequency(ch6, inp) - 1 == pytest.approx(-0.0039, abs=2e-4)


# ----------------------------------------------------------------------------------------
# on the linear plant (acceleration input, theta output)
# ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def accel_plant(frame, ch6):
    crane = dataclasses.replace(ch6, c_theta=20.0)  # a lightly damped swing (zeta ~ 0.016)
    return linear_plant(frame, 6.0, n_modes=6, crane=crane, planar=True, trolley="acceleration", zeta=0.01)


def _modal_amplitude(sys, x, u, pole):
    """|z - z_ss| of the pole's modal coordinate (numpy left eigenvectors)."""
    lam, V = np.linalg.eig(sys.A)
    k = int(np.argmin(np.abs(lam - pole)))
    lamL, W = np.linalg.eig(sys.A.T)
    j = int(np.argmin(np.abs(lamL - lam[k])))
    w = W[:, j] / (W[:, j] @ V[:, k])
    return abs(w @ x + (w @ sys.B[:, 0]) * u / lam[k])


@pytest.mark.parametrize("kind", ["zv", "zvdd"])
def test_plant_swing_mode_cancelled_off_grid(accel_plant, kind):
    sys = accel_plant
    m = sh.select_mode(sys)
    assert m.zeta == pytest.approx(20.0 / (2 * 200.0 * (1 + 200 * 9.81 / 2.5e5) ** 2 * 2 * math.pi * m.f_hz), rel=0.02)
    s = sh.design_from_plant(sys, "swing", kind)
    assert (s.frequency, s.damping) == (m.f_hz, m.zeta)
    assert _off_grid(s.times)
    cmd = s.shape(sh.step(0.5))  # a_x step [m/s^2]
    x, _, _ = _simulate(sys, cmd, s.duration)
    residual = _modal_amplitude(sys, x, 0.5, m.pole)
    unshaped = _modal_amplitude(sys, np.zeros(sys.nstates), 0.5, m.pole)  # a plain step at t_N
    assert residual / unshaped < 1e-6


def test_plant_multi_mode_cancels_swing_and_frame_in_theta(accel_plant):
    sys = accel_plant
    swing = sh.select_mode(sys)
    frame_mode = sh.select_mode(sys, (5.5, 9.0), output="cp_x")  # the axial frame mode
    assert 6.4 < frame_mode.f_hz < 6.7 and frame_mode.zeta == pytest.approx(0.01, rel=0.05)
    s = sh.design_from_plant(sys, ["swing", (5.5, 9.0)], ["zvdd", "zvd"], output=[None, "cp_x"])
    assert [f for f, _ in s.modes] == [swing.f_hz, frame_mode.f_hz]
    ref = sh.bang_bang(1.0, 1.0)  # rest to rest, 1 m
    iy = list(sys.output_labels).index("theta")
    ptp = {}
    for name, cmd in (("unshaped", ref), ("swing only", sh.design_from_plant(sys).shape(ref)), ("both", s.shape(ref))):
        t_end = cmd.switch_times[-1]
        x, T, y = _simulate(sys, cmd, t_end, window=8.0, n_window=1601)
        ptp[name] = np.ptp(y[iy])
        for mode in (swing, frame_mode):
            unsh = _modal_amplitude(sys, np.zeros(sys.nstates), 1.0, mode.pole)
            if name == "both":
                assert _modal_amplitude(sys, x, 0.0, mode.pole) / unsh < 1e-6
    assert ptp["both"] < 1e-6 * ptp["unshaped"]
    assert ptp["swing only"] > 10 * ptp["both"]  # the frame mode's share of theta


def test_design_from_plant_selectors_and_errors(accel_plant):
    sys = accel_plant
    modes = sh.oscillatory_modes(sys)
    assert [m.index for m in modes] == list(range(len(modes)))
    assert all(a.f_hz <= b.f_hz for a, b in zip(modes, modes[1:]))
    by_index = sh.design_from_plant(sys, mode=0, kind="zv")
    assert by_index.frequency == modes[0].f_hz
    assert sh.select_mode(sys, (5.5, 9.0)).f_hz == min(m.f_hz for m in modes if 5.5 <= m.f_hz <= 9.0)
    with pytest.raises(GantryError) as e:
        sh.select_mode(sys, (20.0, 30.0))
    assert e.value.field == "mode"
    with pytest.raises(GantryError) as e:
        sh.select_mode(sys, 99)
    assert e.value.field == "mode"
    with pytest.raises(GantryError) as e:
        sh.select_mode(sys, "swing", output="psi")
    assert e.value.field == "output"


def _sdof_family(freqs, zeta=0.0):
    A, B, C = [], [], []
    for f in freqs:
        w = 2 * math.pi * f
        A.append([[0.0, 1.0], [-w * w, -2 * zeta * w]])
        B.append([[0.0], [1.0]])
        C.append([[1.0, 0.0]])
    n = len(freqs)
    return PlantFamily(np.arange(n, dtype=float), np.array(A), np.array(B), np.array(C), np.zeros((n, 1, 1)), (),
                       ("theta", "theta_dot"), ("a_x",), ("theta",))


@pytest.mark.parametrize("kind", ["zv", "zvdd"])
def test_design_from_family_mean_and_robust(kind):
    freqs = [0.8, 0.9, 0.95, 1.2]
    fam = _sdof_family(freqs)
    mean = sh.design_from_family(fam, kind=kind)
    assert mean.frequency == pytest.approx(np.mean(freqs), rel=1e-12)
    robust = sh.design_from_family(fam, kind=kind, choice="robust")
    # undamped |cos^n(pi f / 2 f_d)| is symmetric in f / f_d about 1: minimax at (f_min + f_max) / 2
    assert robust.frequency == pytest.approx(0.5 * (0.8 + 1.2), rel=1e-7)
    assert np.max(robust.residual_vibration(freqs)) < np.max(mean.residual_vibration(freqs))


def test_design_from_family_along_the_travel(frame, ch6):
    basis = modal_basis(frame, 6)
    fam = plant_family(ReducedPlant(basis, ch6, planar=True, trolley="acceleration"), np.linspace(1.0, 11.0, 5))
    s, f, z = sh.family_modes(fam)
    # each member's swing pole, found independently: the eigenvalue nearest sqrt(g/(l + m_p g/k))
    w_ref = 2 * math.pi * sh.swing_frequency(ch6, "a_x", stretch=True)
    for i in range(len(fam)):
        lam = np.linalg.eigvals(fam.A[i])
        assert f[i] == pytest.approx(abs(lam[np.argmin(np.abs(lam - 1j * w_ref))]) / (2 * math.pi), rel=1e-12)
    assert np.ptp(f) / np.mean(f) < 1e-5  # the stiff thesis frame barely moves the swing along the travel
    sh_mean = sh.design_from_family(fam)
    assert sh_mean.frequency == pytest.approx(np.mean(f), rel=1e-12)
    assert np.max(sh_mean.residual_vibration(f, z)) < 1e-4  # percent, worst over the travel
