"""Transfer metrics (gantryctl.analysis.transfer_metrics) against closed forms.

Each synthetic record has a known answer: the tolerance is stated at each assertion
(round-off unless a discretisation error is being bounded).
"""

import json
import math

import numpy as np
import pytest

from gantryctl.analysis import TransferMetrics, format_metrics_table, transfer_metrics
from gantryctl.errors import GantryError

G = 9.81
L_CABLE = 1.0
OMEGA = math.sqrt(G / L_CABLE)  # fixed-pivot pendulum [rad/s]


def ramp(t, x0, v, t_arrive):
    """x0 + v t until t_arrive, then held at the target x0 + v t_arrive."""
    return x0 + v * np.minimum(t, t_arrive)


# ---------------------------------------------------------------- transfer time / arrival


@pytest.mark.parametrize("dt", [1e-3, 7.3e-4, 2.1e-3])
def test_transfer_time_of_a_ramp_is_exact_whatever_the_sampling(dt):
    # 12 m at 1 m/s arriving at an off-grid 12.0 s; the band |x - 12| <= 1 cm is entered at
    # 12 - 0.01 / 1 = 11.99 s, on a linear stretch, so linear interpolation is exact
    t = np.arange(0.0, 20.0, dt)
    x = ramp(t, 0.0, 1.0, 12.0)
    A = math.radians(0.05)  # below the 0.1 deg swing tolerance throughout
    th = A * np.cos(OMEGA * t + 0.3)
    m = transfer_metrics(t, x, th, target=12.0, theta_dot=-A * OMEGA * np.sin(OMEGA * t + 0.3), omega=OMEGA)
    assert m.arrived
    assert m.transfer_time_s == pytest.approx(11.99, abs=1e-9)
    assert m.position_time_s == pytest.approx(11.99, abs=1e-9)
    # energy amplitude of A cos(w t + p) with its exact rate is A at every sample
    assert m.residual_swing_deg == pytest.approx(0.05, rel=1e-12)
    assert m.residual_method == "energy"
    assert m.peak_swing_deg <= 0.05 * (1 + 1e-12)
    assert m.final_position_error_m == pytest.approx(0.0, abs=1e-12)
    assert m.overshoot_m == pytest.approx(0.0, abs=1e-12)


def test_transfer_time_is_measured_from_the_first_sample():
    t = np.arange(0.0, 20.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 12.0)
    th = np.zeros_like(t)
    m0 = transfer_metrics(t, x, th, target=12.0)
    m5 = transfer_metrics(t + 5.0, x, th, target=12.0)
    assert m5.transfer_time_s == pytest.approx(m0.transfer_time_s, abs=1e-9)
    assert m0.transfer_time_s == pytest.approx(11.99, abs=1e-9)


@pytest.mark.parametrize("t_stop, expected", [
    (14.0, 14.0 * (1.0 - 0.1 / 0.8)),  # the swing settles last: 12.25 s
    (10.0, 11.99),                     # the position settles last
])
def test_transfer_time_is_the_later_of_position_and_swing_settling(t_stop, expected):
    # theta falls linearly from 0.8 deg to 0 at t_stop: |theta| < 0.1 deg from
    # t_stop (1 - 0.1 / 0.8) on, exactly (linear between samples)
    t = np.arange(0.0, 20.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 12.0)
    th = math.radians(0.8) * np.clip(1.0 - t / t_stop, 0.0, None)
    m = transfer_metrics(t, x, th, target=12.0)
    assert m.arrived
    assert m.transfer_time_s == pytest.approx(expected, abs=1e-9)
    assert m.position_time_s == pytest.approx(11.99, abs=1e-9)
    assert m.peak_swing_deg == pytest.approx(0.8, rel=1e-12)


def test_tolerances_are_parameters():
    t = np.arange(0.0, 20.0, 1e-3)
    x = ramp(t, 0.0, 0.5, 16.0)  # 8 m at 0.5 m/s
    m = transfer_metrics(t, x, np.zeros_like(t), target=8.0, pos_tol=0.05)
    assert m.transfer_time_s == pytest.approx(16.0 - 0.05 / 0.5, abs=1e-9)
    assert m.pos_tol_m == 0.05 and m.swing_tol_deg == 0.1 and m.target_m == 8.0


# ---------------------------------------------------------------- residual swing


@pytest.mark.parametrize("dt, phase", [(1e-3, 0.0), (0.05, 0.7), (0.1237, 1.9), (0.3, -2.2)])
def test_residual_swing_after_arrival_is_the_amplitude_whatever_the_sampling(dt, phase):
    # the ZVDD-like case: trolley arrives, 0.5 deg undamped residual swing, never within 0.1 deg
    A = math.radians(0.5)
    t = np.arange(0.0, 30.0, dt)
    x = ramp(t, 0.0, 1.0, 12.0)
    th = A * np.cos(OMEGA * t + phase)
    thd = -A * OMEGA * np.sin(OMEGA * t + phase)
    m = transfer_metrics(t, x, th, target=12.0, theta_dot=thd, omega=OMEGA)
    assert not m.arrived
    assert math.isnan(m.transfer_time_s)
    t_pos = 12.0 - 0.01
    # position settling is exact when a sample falls inside the ramp's last 1 cm; else it is
    # bracketed by the samples around the kink at 12 s
    if dt < 0.01:
        assert m.position_time_s == pytest.approx(t_pos, abs=1e-9)
    else:
        assert t_pos - dt <= m.position_time_s <= 12.0 + dt
    assert m.residual_swing_deg == pytest.approx(0.5, rel=1e-12)
    # the sampled peak is only a lower bound, within A (1 - cos(w dt / 2))
    mp = transfer_metrics(t, x, th, target=12.0)
    assert mp.residual_method == "peak"
    assert 0.5 * math.cos(OMEGA * dt / 2) * (1 - 1e-12) <= mp.residual_swing_deg <= 0.5 * (1 + 1e-12)


def test_a_record_ending_near_a_zero_crossing_does_not_arrive_by_accident():
    # 0.5 deg undamped swing; the record ends 0.02 s after a zero crossing, where
    # |theta| < 0.1 deg: the amplitude test (omega given) still sees 0.5 deg
    A = math.radians(0.5)
    t_end = 20 * math.pi / OMEGA + math.pi / (2 * OMEGA) + 0.02
    t = np.linspace(0.0, t_end, 20001)
    x = ramp(t, 0.0, 1.0, 12.0)
    th, thd = A * np.cos(OMEGA * t), -A * OMEGA * np.sin(OMEGA * t)
    assert abs(th[-1]) < math.radians(0.1)
    assert not transfer_metrics(t, x, th, target=12.0, theta_dot=thd, omega=OMEGA).arrived
    assert not transfer_metrics(t, x, th, target=12.0, omega=OMEGA).arrived
    # without omega only |theta| is known, and the tail looks settled (see docs/metrics.md)
    m = transfer_metrics(t, x, th, target=12.0)
    assert m.arrived and m.transfer_time_s > t_end - 0.1


def test_residual_swing_from_differences_when_theta_dot_is_missing():
    # np.gradient (second order) gives the rate with relative error (w dt)^2 / 6
    A = math.radians(0.5)
    for dt in (1e-3, 1e-2):
        t = np.arange(0.0, 30.0, dt)
        x = ramp(t, 0.0, 1.0, 12.0)
        th = A * np.cos(OMEGA * t + 0.4)
        m = transfer_metrics(t, x, th, target=12.0, omega=OMEGA)
        assert m.residual_method == "energy-gradient"
        assert m.residual_swing_deg == pytest.approx(0.5, rel=(OMEGA * dt) ** 2 / 6 * 1.1 + 1e-12)


def test_residual_swing_of_a_damped_pendulum_is_the_energy_amplitude_at_the_window_start():
    # theta'' + 2 s theta' + w0^2 theta = 0: E = theta^2 + (theta'/w0)^2 decreases
    # (dE/dt = -4 s theta'^2 / w0^2), so the window's maximum is at its first sample
    A, zeta = math.radians(0.5), 0.02
    s = zeta * OMEGA
    wd = OMEGA * math.sqrt(1 - zeta ** 2)
    t = np.arange(0.0, 30.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 12.0)
    th = A * np.exp(-s * t) * np.cos(wd * t)
    thd = -A * np.exp(-s * t) * (s * np.cos(wd * t) + wd * np.sin(wd * t))
    m = transfer_metrics(t, x, th, target=12.0, theta_dot=thd, omega=OMEGA)
    k = int(np.searchsorted(t, m.position_time_s - 1e-12))
    expected = math.degrees(math.hypot(th[k], thd[k] / OMEGA))
    assert m.residual_swing_deg == pytest.approx(expected, rel=1e-12)
    # which is A e^{-s t} times a factor between sqrt(1 - zeta) and sqrt(1 + zeta)
    env = 0.5 * math.exp(-s * t[k])
    assert env * math.sqrt(1 - zeta) <= m.residual_swing_deg <= env * math.sqrt(1 + zeta)


def test_residual_ignores_the_swing_before_arrival():
    A1, A2 = math.radians(3.0), math.radians(0.2)
    t = np.arange(0.0, 30.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 12.0)
    # 3 deg during the move, 0.2 deg after 11 s (before the band is entered at 11.99 s)
    amp = np.where(t < 11.0, A1, A2)
    th, thd = amp * np.cos(OMEGA * t), -amp * OMEGA * np.sin(OMEGA * t)
    m = transfer_metrics(t, x, th, target=12.0, theta_dot=thd, omega=OMEGA)
    assert m.residual_swing_deg == pytest.approx(0.2, rel=1e-12)
    assert m.peak_swing_deg == pytest.approx(3.0, rel=1e-6)


# ---------------------------------------------------------------- never arrived


def test_never_arrived_in_position():
    t = np.arange(0.0, 20.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 11.5)  # stops 0.5 m short
    m = transfer_metrics(t, x, np.zeros_like(t), target=12.0, omega=OMEGA, theta_dot=np.zeros_like(t))
    assert not m.arrived
    assert math.isnan(m.transfer_time_s) and math.isnan(m.position_time_s) and math.isnan(m.residual_swing_deg)
    assert m.final_position_error_m == pytest.approx(-0.5, abs=1e-12)
    assert m.overshoot_m == 0.0
    d = m.to_dict()
    assert d["transfer_time_s"] is None and d["residual_swing_deg"] is None and d["arrived"] is False
    json.dumps(d, allow_nan=False)


def test_leaving_the_band_at_the_end_means_not_arrived():
    t = np.arange(0.0, 20.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 12.0)
    x[-1] = 12.02
    m = transfer_metrics(t, x, np.zeros_like(t), target=12.0)
    assert not m.arrived and math.isnan(m.position_time_s)


# ---------------------------------------------------------------- overshoot


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_overshoot_of_an_underdamped_step_response(sign):
    # x = x0 + d L (1 - e^{-z w t}(cos wd t + z / sqrt(1 - z^2) sin wd t)): first peak at
    # t = pi / wd, overshoot L exp(-pi z / sqrt(1 - z^2)); the grid contains that time
    L, z, w = 12.0, 0.3, 1.5
    wd = w * math.sqrt(1 - z * z)
    tp = math.pi / wd
    t = np.linspace(0.0, 10 * tp, 10001)  # t[1000] == tp
    x0 = 1.0
    e = np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    x = x0 + sign * L * (1 - e)
    m = transfer_metrics(t, x, np.zeros_like(t), target=x0 + sign * L)
    assert m.overshoot_m == pytest.approx(L * math.exp(-math.pi * z / math.sqrt(1 - z * z)), rel=1e-12)


def test_overshoot_is_zero_for_a_monotone_approach_and_uses_x_start():
    t = np.linspace(0.0, 10.0, 1001)
    x = 12.0 * (1 - np.exp(-t))
    assert transfer_metrics(t, x, np.zeros_like(t), target=12.0).overshoot_m == 0.0
    # a move that starts at 12 and ends at 0: being above 12 is no overshoot, below 0 is
    y = 12.0 - 12.5 * (1 - np.exp(-t)) + 0.5 * (1 - np.exp(-t))
    y[:10] = 12.3
    m = transfer_metrics(t, y, np.zeros_like(t), target=0.0, x_start=12.0)
    assert m.overshoot_m == 0.0
    y2 = 12.0 * np.exp(-t) - 0.2 * np.sin(np.pi * t / 10.0)
    m2 = transfer_metrics(t, y2, np.zeros_like(t), target=0.0, x_start=12.0)
    assert m2.overshoot_m == pytest.approx(float(np.max(-y2)), rel=1e-12) and m2.overshoot_m > 0


def test_overshoot_of_a_zero_length_move_is_the_largest_departure():
    t = np.linspace(0.0, 1.0, 101)
    x = 3.0 + 0.02 * np.sin(2 * np.pi * t)
    m = transfer_metrics(t, x, np.zeros_like(t), target=3.0)
    assert m.overshoot_m == pytest.approx(0.02, rel=1e-12)


# ---------------------------------------------------------------- effort, peaks, DAF


def test_control_effort_of_constant_and_sinusoidal_inputs():
    T = 7.3
    t = np.linspace(0.0, T, 731)
    x = np.zeros_like(t)
    u = np.full_like(t, 250.0)
    m = transfer_metrics(t, x, x, target=0.0, u=u)
    assert m.control_effort == pytest.approx(250.0 ** 2 * T, rel=1e-12)
    # the trapezoidal rule is exact for sin^2 over whole periods on a uniform grid: T/2
    ts = np.linspace(0.0, 3.0, 301)
    us = 40.0 * np.sin(2 * np.pi * ts)
    ms = transfer_metrics(ts, np.zeros_like(ts), np.zeros_like(ts), target=0.0, u=us)
    assert ms.control_effort == pytest.approx(40.0 ** 2 * 1.5, rel=1e-12)
    # several inputs add up; non-uniform time steps are fine for a constant input
    tn = np.sort(np.r_[0.0, np.random.default_rng(0).uniform(0, T, 200), T])
    mn = transfer_metrics(tn, np.zeros_like(tn), np.zeros_like(tn), target=0.0,
                          u=np.column_stack([np.full_like(tn, 3.0), np.full_like(tn, -4.0)]))
    assert mn.control_effort == pytest.approx(25.0 * T, rel=1e-12)


def test_peak_speed_acceleration_and_force():
    t = np.linspace(0.0, 2.0, 201)
    v = 0.8 * t - 0.3 * t ** 2  # acceleration 0.8 - 0.6 t: peak |a| 0.8 at t = 0
    x = 0.4 * t ** 2 - 0.1 * t ** 3
    f = -1500.0 * np.cos(np.pi * t)
    m = transfer_metrics(t, x, np.zeros_like(t), target=float(x[-1]), x_T_dot=v, force=f)
    assert m.peak_speed_ms == pytest.approx(float(np.max(np.abs(v))), rel=1e-12)
    # second-order differences are exact for a quadratic velocity
    assert m.peak_accel_ms2 == pytest.approx(0.8, rel=1e-12)
    assert m.peak_force_N == pytest.approx(1500.0, rel=1e-12)
    ma = transfer_metrics(t, x, np.zeros_like(t), target=float(x[-1]), x_T_dot=v, x_T_ddot=-np.ones_like(t) * 0.9)
    assert ma.peak_accel_ms2 == pytest.approx(0.9, rel=1e-12)
    none = transfer_metrics(t, x, np.zeros_like(t), target=float(x[-1]))
    for name in ("peak_speed_ms", "peak_accel_ms2", "peak_force_N", "control_effort", "peak_cp_m", "cp_daf"):
        assert math.isnan(getattr(none, name)), name
        assert none.to_dict()[name] is None


def test_cp_peak_and_daf_of_a_known_pair():
    t = np.linspace(0.0, 12.0, 1201)
    s0 = -2.0e-3
    static = s0 * np.sin(np.pi * t / 12.0)  # static sag under the trolley along the travel
    dyn = static * (1 + 0.25 * np.sin(np.pi * t / 12.0) ** 8)  # peak 1.25 s0 at mid-span
    z = np.zeros_like(t)
    m = transfer_metrics(t, z, z, target=0.0, cp=dyn, cp_static=static)
    assert m.peak_cp_m == pytest.approx(2.5e-3, rel=1e-12)
    assert m.cp_daf == pytest.approx(1.25, rel=1e-12)
    # a scalar static peak gives the same DAF
    assert transfer_metrics(t, z, z, target=0.0, cp=dyn, cp_static=s0).cp_daf == pytest.approx(1.25, rel=1e-12)
    # no static response: inf, reported as None
    mi = transfer_metrics(t, z, z, target=0.0, cp=dyn, cp_static=0.0)
    assert math.isinf(mi.cp_daf) and mi.to_dict()["cp_daf"] is None
    # without a static value: the peak only
    mp = transfer_metrics(t, z, z, target=0.0, cp=dyn)
    assert mp.peak_cp_m == pytest.approx(2.5e-3, rel=1e-12) and math.isnan(mp.cp_daf)


# ---------------------------------------------------------------- output


def _three_runs():
    t = np.arange(0.0, 25.0, 1e-3)
    x = ramp(t, 0.0, 1.0, 12.0)
    runs = {}
    for label, amp_deg in (("ZVDD", 0.5), ("FLC", 0.05), ("PID", 0.1)):
        A = math.radians(amp_deg)
        runs[label] = transfer_metrics(t, x, A * np.cos(OMEGA * t), target=12.0, swing_tol_deg=0.08,
                                       theta_dot=-A * OMEGA * np.sin(OMEGA * t), omega=OMEGA,
                                       u=np.full_like(t, 10.0))
    return runs


def test_to_dict_is_json_ready():
    m = _three_runs()["FLC"]
    d = m.to_dict()
    assert set(d) == set(TransferMetrics.__dataclass_fields__)
    assert d["residual_swing_deg"] == pytest.approx(0.05, rel=1e-12)
    assert d["transfer_time_s"] == pytest.approx(11.99, abs=1e-9)
    assert d["arrived"] is True and d["residual_method"] == "energy"
    assert all(isinstance(v, (float, bool, str)) or v is None for v in d.values())
    back = json.loads(json.dumps(d, allow_nan=False))
    assert back == d


def test_metrics_are_frozen():
    m = _three_runs()["FLC"]
    with pytest.raises(Exception):
        m.overshoot_m = 1.0


def test_format_metrics_table():
    runs = _three_runs()
    text = format_metrics_table(runs)
    lines = text.split("\n")
    assert lines[0].split() == ["metric", "ZVDD", "FLC", "PID"]
    row = next(line for line in lines if line.startswith("steady-state swing error [deg]"))
    assert row.split()[-3:] == ["0.5", "0.05", "0.1"]
    arrived = next(line for line in lines if line.startswith("arrived"))
    # a residual amplitude of 0.1 deg or 0.5 deg never settles within 0.08 deg
    assert arrived.split()[1:] == ["no", "yes", "no"]
    assert next(line for line in lines if line.startswith("transfer time")).split()[-3:] == ["-", "11.99", "-"]
    md = format_metrics_table(runs, markdown=True).split("\n")
    assert md[0] == "| metric | ZVDD | FLC | PID |" and md[1] == "| --- | --- | --- | --- |"
    assert len(md) == len(lines) and all(r.startswith("| ") and r.endswith(" |") for r in md)
    assert "| peak drive force [N] | - | - | - |" in md


def test_format_metrics_table_rejects_bad_rows():
    with pytest.raises(GantryError) as e:
        format_metrics_table({})
    assert e.value.field == "rows"
    with pytest.raises(GantryError) as e:
        format_metrics_table({"a": {"transfer_time_s": 1.0}})
    assert e.value.field == "rows['a']"


# ---------------------------------------------------------------- bad input


def _good():
    t = np.linspace(0.0, 1.0, 11)
    return t, np.zeros_like(t), np.zeros_like(t)


@pytest.mark.parametrize("change, field", [
    (dict(target=None), "target"),
    (dict(target=float("nan")), "target"),
    (dict(target="twelve"), "target"),
    (dict(time=np.r_[np.linspace(0, 1, 10), 0.5]), "time"),
    (dict(time=np.r_[0.0, 0.0, np.linspace(0.1, 1, 9)]), "time"),
    (dict(time=np.array([0.0])), "time"),
    (dict(time=np.zeros((11, 1))), "time"),
    (dict(x_T=np.zeros(10)), "x_T"),
    (dict(theta=np.r_[np.zeros(10), np.nan]), "theta"),
    (dict(theta=np.zeros((11, 2))), "theta"),
    (dict(theta_dot=np.zeros(12)), "theta_dot"),
    (dict(x_T_dot=np.r_[np.zeros(10), np.inf]), "x_T_dot"),
    (dict(x_T_ddot=np.zeros(3)), "x_T_ddot"),
    (dict(force=np.zeros(3)), "force"),
    (dict(u=np.zeros(3)), "u"),
    (dict(u=np.r_[np.zeros((10, 2)), [[0.0, np.nan]]]), "u[:, 1]"),
    (dict(cp=np.zeros(3)), "cp"),
    (dict(cp_static=1e-3), "cp"),
    (dict(cp=np.zeros(11), cp_static=np.zeros(4)), "cp_static"),
    (dict(cp=np.zeros(11), cp_static=float("nan")), "cp_static"),
    (dict(omega=0.0), "omega"),
    (dict(omega=-3.0), "omega"),
    (dict(pos_tol=0.0), "pos_tol"),
    (dict(swing_tol_deg=-0.1), "swing_tol_deg"),
    (dict(x_start=float("inf")), "x_start"),
])
def test_bad_input_names_the_field(change, field):
    t, x, th = _good()
    args = dict(time=t, x_T=x, theta=th, target=0.0)
    args.update(change)
    pos = [args.pop(k) for k in ("time", "x_T", "theta")]
    with pytest.raises(GantryError) as e:
        transfer_metrics(*pos, **args)
    assert e.value.field == field
    assert e.value.expected


def test_single_sample_is_rejected():
    with pytest.raises(GantryError) as e:
        transfer_metrics([0.0], [0.0], [0.0], target=0.0)
    assert e.value.field == "time" and e.value.value == 1
