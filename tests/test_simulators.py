"""The simulation layer: one interface, a controller in the loop, exact switches.

References: an open-loop run (a replayed input must reproduce it to 1e-12), python-control's
``feedback`` of the linear plant (small-signal closed loops), the full-FE simulator (the
20-mode reduced plant must agree with it), momentum conservation (a rigid bang-bang move
stops its centre of mass at the designed distance).
"""

import math

import control
import numpy as np
import pytest

from gantryctl.cases import BangBang
from gantryctl.errors import GantryError
from gantryctl.linearize import linearize, load_crane_params
from gantryctl.params import Drive, Initial
from gantryctl.reduce import ReducedPlant, modal_basis
from gantryctl.result import SimulationResult
from gantryctl.simulators import FECrane, ReducedCrane, RigidCrane

DT = 0.005


@pytest.fixture(scope="module")
def crane():
    return load_crane_params(variant="chapter6")


@pytest.fixture(scope="module")
def plant20(frame, crane):
    return ReducedPlant(modal_basis(frame, 20, static_correction=2), crane)


@pytest.fixture(scope="module")
def sims(frame, crane, plant20):
    L = frame.top_beam_length
    return {"rigid": RigidCrane(crane, DT, length=L), "reduced": ReducedCrane(plant20, DT),
            "full-fe": FECrane(frame, crane, DT)}


class Pulse:
    """A bang-bang force with its switches declared (piecewise constant)."""

    def __init__(self, force, t1):
        self.bb = BangBang(force=force, t1=t1)
        self.switch_times = (t1, 2 * t1)

    def __call__(self, t):
        return self.bb(t)


class Replay:
    """A 'controller' that ignores the measurements and replays an open-loop input."""

    inputs = ("f_x",)
    sensors = ("x_T", "theta")

    def __init__(self, fn, Ts):
        self.fn, self.sample_time = fn, Ts

    def __call__(self, t, y):
        return self.fn(t + 1e-12)


@pytest.mark.parametrize("kind", ["rigid", "reduced", "full-fe"])
def test_replayed_input_as_feedback_reproduces_open_loop(sims, kind):
    sim = sims[kind]
    inp = Pulse(400.0, 1.0)
    ini = Initial(x_T=3.0, theta=math.radians(2.0))
    ol = sim.run(ini, 2.5, inputs=inp)
    cl = sim.run(ini, 2.5, controller=Replay(inp, 0.05))
    assert cl.output_names == ol.output_names
    scale = np.max(np.abs(ol.outputs), axis=1, keepdims=True) + 1e-30
    assert np.max(np.abs(cl.outputs - ol.outputs) / scale) <= 1e-12
    assert np.max(np.abs(cl.states - ol.states)) <= 1e-12 * np.max(np.abs(ol.states))


def test_same_names_from_every_simulator(sims):
    common = ("x_T", "theta", "phi", "delta", "x_T_dot", "theta_dot", "x_T_ddot", "f_drive", "cp_x", "cp_y", "cp_z")
    for sim in sims.values():
        assert set(common) <= set(sim.output_names)
        assert sim.input_names == ("f_x",)


def test_reduced_20_modes_agrees_with_full_fe_case_iii(sims):
    """Case III bang-bang from the frame's static state: theta to 1e-3 and cp_y to 5 % of
    their peaks (the FE frame carries higher modes that 20 modes + 2 static corrections
    leave out; observed 1.4e-4 and 3.1 %)."""
    inp = Pulse(500.0, 1.0)
    ini = Initial(x_T=2.0)
    fe = sims["full-fe"].run(ini, 3.0, inputs=inp)
    red = sims["reduced"].run(ini, 3.0, inputs=inp)
    for name, tol in (("theta", 1e-3), ("cp_y", 0.05), ("x_T", 1e-3)):
        err = np.max(np.abs(fe[name] - red[name])) / np.max(np.abs(fe[name]))
        assert err < tol, (name, err)


def test_rigid_bang_bang_off_grid_stops_centre_of_mass(crane):
    """Switches at 2.8085 s and 5.617 s (off the 5 ms grid) split the steps: the centre of
    mass stops at the design distance to 1e-6 m (it drifted 0.065 m before the fix)."""
    D, T = 5.749, 5.617
    M = crane.m_T + crane.m_p
    inp = Pulse(4.0 * M * D / T**2, T / 2)
    sim = RigidCrane(crane, DT, planar=True, rigid_cable=True)
    res = sim.run(Initial(x_T=0.0), 8.0, inputs=inp)
    x_p = res["x_T"] + crane.l_p * np.sin(res["theta"])
    x_cm = (crane.m_T * res["x_T"] + crane.m_p * x_p) / M
    after = res.time >= T
    assert np.max(np.abs(x_cm[after] - D)) < 1e-6  # observed 9.5e-11 m
    assert res.info["switch_times"] == pytest.approx([T / 2, T])


def _pd_linear_response(sys, Kp, Kd, r, Ts, t_end):
    """x_T and theta of the discrete closed loop u = Kp (r - x_T) - Kd x_T_dot (python-control)."""
    sysd = control.c2d(sys, Ts, "zoh")
    outs = list(sys.output_labels)
    K = np.zeros((1, len(outs)))
    K[0, outs.index("x_T")], K[0, outs.index("x_T_dot")] = Kp, Kd
    cl = control.feedback(sysd, K)  # u = v - K y, with the reference entering as v = Kp r
    n = int(round(t_end / Ts)) + 1
    t = np.arange(n) * Ts
    resp = control.forced_response(cl, t, np.full((1, n), Kp * r), X0=np.zeros(sys.nstates))
    y = resp.outputs
    return t, y[outs.index("x_T")], y[outs.index("theta")]


class PD:
    inputs = ("f_x",)
    sensors = ("x_T", "x_T_dot")

    def __init__(self, Kp, Kd, r, x0, Ts):
        self.Kp, self.Kd, self.r, self.x0, self.sample_time = Kp, Kd, r, x0, Ts

    def __call__(self, t, y):
        return self.Kp * (self.x0 + self.r - y[0]) - self.Kd * y[1]


@pytest.mark.parametrize("kind,tol", [("rigid", 1e-4), ("reduced", 1e-4), ("full-fe", 1e-3)])
def test_pd_loop_matches_python_control_feedback(sims, frame, crane, kind, tol):
    """A 2 cm PD move at s = 6 m: x_T within ``tol`` and theta within 5 ``tol`` of their
    peaks of python-control's discrete closed loop of the linear plant (rigid: the rigid
    linear plant; reduced and full FE: the 20-mode linear plant). Observed: rigid 1.5e-6 /
    1.3e-5, reduced 1.6e-6 / 1.2e-5 (RK4 and the 2 cm nonlinearity), full FE 1.2e-4 /
    3.1e-4 (the frame modes the 20-mode plant leaves out)."""
    s, r, Ts, t_end = 6.0, 0.02, 0.02, 4.0
    Kp, Kd = 2000.0, 1500.0
    sim = sims[kind]
    if kind == "rigid":
        lin = linearize(ReducedPlant(None, crane, outputs=("x_T", "theta", "x_T_dot")), s)
    else:
        lin = linearize(sim.plant.with_outputs(("x_T", "theta", "x_T_dot")) if kind == "reduced"
                        else sims["reduced"].plant.with_outputs(("x_T", "theta", "x_T_dot")), s)
    t, xl, thl = _pd_linear_response(lin, Kp, Kd, r, Ts, t_end)
    res = sim.run(Initial(x_T=s), t_end, controller=PD(Kp, Kd, r, s, Ts))
    k = np.round(t / DT).astype(int)
    dx = res["x_T"][k] - s
    assert np.max(np.abs(dx - xl)) < tol * np.max(np.abs(xl))
    assert np.max(np.abs(res["theta"][k] - thl)) < 5 * tol * np.max(np.abs(thl))


def test_velocity_drive_limits(crane):
    """A velocity command of 2 m/s through a drive limited to 1 m/s^2 and 0.5 m/s."""
    drive = Drive("velocity", a_max=1.0, v_max=0.5, tau=0.2)
    sim = RigidCrane(crane, DT, drive=drive, planar=True)
    res = sim.run(Initial(x_T=0.0), 3.0, inputs=lambda t: 2.0)
    assert sim.input_names == ("v_x",)
    assert np.max(np.abs(res["x_T_ddot"])) <= 1.0 + 1e-9
    assert np.max(res["x_T_dot"]) == pytest.approx(0.5, abs=1e-9)
    # ramp at a_max from rest: v(0.5 s) = 0.5 m/s exactly (the limit is reached at 0.5 s)
    assert res["x_T_dot"][int(round(0.25 / DT))] == pytest.approx(0.25, abs=1e-9)


def test_initial_frame_states(frame, crane):
    """'rest' starts undeformed; 'static_vertical' sags under the hanging weight; 'static'
    under the swung payload at rest, whose cable (at the static stretch, tension m_p g) pulls
    down m_p g cos(theta): the frame is linear, so the sags are in the ratio
    (m_T + m_p cos theta) / (m_T + m_p) (to 1e-12)."""
    sim = FECrane(frame, crane, DT)
    y = {}
    for start in ("rest", "static", "static_vertical"):
        st = sim.initial_state(Initial(x_T=6.0, theta=math.radians(5.0), frame=start))
        y[start] = sim.measure(st, ["cp_y", "cp_x"])
    assert y["rest"][0] == 0.0 and y["rest"][1] == 0.0
    assert y["static_vertical"][0] < -1e-4
    ratio = (crane.m_T + crane.m_p * math.cos(math.radians(5.0))) / (crane.m_T + crane.m_p)
    assert y["static"][0] / y["static_vertical"][0] == pytest.approx(ratio, rel=1e-12)


def test_truncated_run_returns_what_it_computed(crane):
    sim = RigidCrane(crane, DT, length=12.0)
    res = sim.run(Initial(x_T=10.0), 5.0, inputs=lambda t: 300.0)
    assert res.truncated and "end of the top beam" in res.info["message"]
    assert 0 < res.time[-1] < 5.0 and res["x_T"][-1] <= 12.0


def test_result_save_load_atomic(tmp_path, crane):
    sim = RigidCrane(crane, DT)
    res = sim.run(Initial(x_T=1.0, theta=0.1), 0.5)
    p = res.save(tmp_path / "r.npz")
    back = SimulationResult.load(p)
    np.testing.assert_array_equal(back.outputs, res.outputs)
    assert back.info["gantryctl"] and back.output_names == res.output_names
    df = res.to_pandas()
    assert list(df.columns[:2]) == ["x_T", "theta"] and len(df) == res.time.size
    # an interrupted write leaves the previous file intact and no temporary file
    from gantryctl.result import atomic_write

    with pytest.raises(KeyboardInterrupt):
        with atomic_write(p) as tmp:
            tmp.write_bytes(b"half")
            raise KeyboardInterrupt
    assert SimulationResult.load(p).time.size == res.time.size
    assert [q.name for q in tmp_path.iterdir()] == ["r.npz"]


def test_bad_input(crane, frame, sims):
    sim = RigidCrane(crane, DT)
    ini = Initial(x_T=1.0)
    with pytest.raises(GantryError, match="wrong number of inputs"):
        sim.run(ini, 0.1, controller=lambda t, y: [1.0, 2.0], sample_time=DT, sensors=("x_T",))
    with pytest.raises(GantryError, match="non-finite.*t = 0.05"):
        sim.run(ini, 0.1, controller=lambda t, y: np.nan if t > 0.04 else 0.0, sample_time=0.01, sensors=("x_T",))
    with pytest.raises(GantryError, match="sample_time"):
        sim.run(ini, 0.1, controller=lambda t, y: 0.0, sample_time=0.0, sensors=("x_T",))
    with pytest.raises(GantryError, match="unknown sensor.*x_T"):
        sim.run(ini, 0.1, controller=lambda t, y: 0.0, sample_time=DT, sensors=("x_t",))
    with pytest.raises(GantryError, match="drive.a_max"):
        Drive("acceleration", a_max=0.0)
    with pytest.raises(GantryError, match="record_every"):
        sim.run(ini, 1e6)
    with pytest.raises(GantryError, match="multiple of dt"):
        sims["full-fe"].run(ini, 0.1, controller=lambda t, y: 0.0, sample_time=0.0075, sensors=("x_T",))


def test_noise_is_seeded(crane):
    sim = RigidCrane(crane, DT, planar=True)
    pd = PD(500.0, 800.0, 0.1, 1.0, 0.01)
    a = sim.run(Initial(x_T=1.0), 1.0, controller=pd, noise={"x_T": 1e-3}, seed=3)
    b = sim.run(Initial(x_T=1.0), 1.0, controller=pd, noise={"x_T": 1e-3}, seed=3)
    c = sim.run(Initial(x_T=1.0), 1.0, controller=pd, noise={"x_T": 1e-3}, seed=4)
    np.testing.assert_array_equal(a.outputs, b.outputs)
    assert np.max(np.abs(a["f_drive"] - c["f_drive"])) > 0.1


def test_results_carry_version_parameters_and_frame_hash(frame, crane, sims):
    """Every result names its gantryctl version, crane, drive, dt and (frame simulators) the
    frame with a hash of its parameters: equal frames hash equal, a changed section does not."""
    from gantryctl.result import params_hash

    res = sims["full-fe"].run(Initial(x_T=2.0), 0.02)
    assert res.info["gantryctl"] and res.info["crane"]["m_p"] == crane.m_p and res.info["dt"] == DT
    assert res.info["frame_hash"] == params_hash(frame)
    stiffer = frame.replace(sections=tuple(s.scaled(2.0) for s in frame.sections))
    assert params_hash(stiffer) != params_hash(frame)
    assert sims["reduced"].run(Initial(x_T=2.0), 0.02).info["frame_hash"] == params_hash(frame)
