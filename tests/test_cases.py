"""cases.run_crane is a thin adapter over the simulators and returns their one result type.

Tolerances: the adapter and the simulator called directly run the same code, so their
results agree bit for bit (compared with ``==``); the off-grid bang-bang move is exact up
to round-off (observed 4.5e-10 m on the centre of mass, bound 1e-6 m as issue
8 asks).
"""

import math

import numpy as np
import pytest

from gantryctl import cases, drives
from gantryctl.cases import BangBang, Harmonic, run_crane
from gantryctl.io import load_model
from gantryctl.linearize import load_crane_params
from gantryctl.params import Drive, Initial
from gantryctl.result import SimulationResult
from gantryctl.simulate import moving_load_output_names
from gantryctl.simulators import FECrane, RigidCrane

CRANE = load_crane_params()


@pytest.fixture(scope="module")
def frame():
    return load_model("thesis_frame").frame


def test_run_crane_on_an_elastic_frame_is_the_fe_simulator(frame):
    drive = Harmonic(400.0, 2.0)
    kw = dict(x0=4.0, theta0=math.radians(2.0), phi0=math.radians(1.0), t_end=0.5, dt=0.005)
    r = run_crane(frame, CRANE, drive=drive, flexibility="full", frame_start="rest", nodes=("n3",), progress=False,
                  **kw)
    sim = FECrane(frame, CRANE, 0.005, drive=Drive("force"), flexibility="full", nodes=("n3",))
    ref = sim.run(Initial(x_T=4.0, theta=math.radians(2.0), phi=math.radians(1.0), frame="rest"), 0.5, inputs=drive)
    assert isinstance(r, SimulationResult)
    assert r.output_names == ref.output_names and r.state_names == ref.state_names
    assert r.input_names == ("f_x",)
    assert {"cp_x", "cp_y", "cp_z", "n3_x", "contact_fy", "x_T_ddot", "f_drive"} <= set(r.output_names)
    assert np.array_equal(r.outputs, ref.outputs) and np.array_equal(r.inputs, ref.inputs)
    assert r.info["flexibility"] == "full" and r.info["simulator"] == "full-fe" and len(r.info["static_cp"]) == 3


def test_run_crane_on_a_rigid_frame_is_the_rigid_simulator(frame):
    drive = BangBang(500.0, 0.4)
    r = run_crane(frame, CRANE, drive=drive, x0=4.0, theta0=math.radians(2.0), t_end=1.0, flexibility="rigid",
                  progress=False)
    sim = RigidCrane(CRANE, 0.005, drive=Drive("force"), rigid_cable=True, length=frame.top_beam_length)
    ref = sim.run(Initial(x_T=4.0, theta=math.radians(2.0)), 1.0, inputs=drive)
    assert r.output_names == ref.output_names and "delta" not in r.state_names  # a rigid cable has no stretch
    assert np.array_equal(r.outputs, ref.outputs)
    assert np.all(r["cp_y"] == 0.0)  # the same names as on an elastic frame, zero on a rigid one


def test_case_one_holds_the_trolley_through_an_acceleration_drive(frame):
    r = run_crane(frame, CRANE, theta0=math.radians(3.0), t_end=0.2, flexibility="frame", progress=False)
    assert r.input_names == ("a_x",) and np.all(r["a_x"] == 0.0)
    assert np.abs(r["x_T"] - 0.5 * frame.top_beam_length).max() < 1e-12


def test_off_grid_bang_bang_stops_the_centre_of_mass_at_the_design_distance(frame):
    # switch times 5.6168 s and 11.2337 s are off the 5 ms grid: the simulators split the
    # step there (the old run_crane path sampled the switch into the step, off by O(dt))
    d, T, x0 = 6.0, 11.2337, 2.0
    drive = BangBang.for_distance(d, CRANE.m_T + CRANE.m_p, T)
    assert all(abs(t / 0.005 - round(t / 0.005)) > 0.1 for t in drive.switch_times)
    r = run_crane(frame, CRANE, drive=drive, x0=x0, theta0=0.0, t_end=14.0, dt=0.005, flexibility="rigid",
                  progress=False)
    xp = r["x_T"] + CRANE.l_p * np.sin(r["theta"]) * np.cos(r["phi"])
    xcm = (CRANE.m_T * r["x_T"] + CRANE.m_p * xp) / (CRANE.m_T + CRANE.m_p)
    assert np.abs(xcm[r.time >= T] - (x0 + d)).max() < 1e-6


def test_drives_live_in_drives_and_are_re_exported():
    for name in ("FixedTrolley", "BangBang", "Harmonic", "SampledForce", "Prescribed"):
        assert getattr(cases, name) is getattr(drives, name)
    assert BangBang(1.0, 2.0).switch_times == (2.0, 4.0)
    assert Harmonic(1.0, 1.0).switch_times == () and Harmonic(1.0, 1.0, t_off=3.0).switch_times == (3.0,)


def test_case_two_names():
    assert moving_load_output_names(("n3",)) == (
        "x_T", "x_T_dot", "x_T_ddot", "cp_x", "cp_y", "cp_z", "cp_static_x", "cp_static_y", "cp_static_z",
        "n3_x", "n3_y", "n3_z", "n3_static_x", "n3_static_y", "n3_static_z", "element", "on_beam")


def test_result_head_and_stack():
    t = np.arange(5) * 0.1
    r = SimulationResult(t, np.vstack([t, 2 * t]), np.vstack([t, 3 * t]), np.zeros((1, 5)), ("a", "b"),
                         ("a", "c"), ("u",), {"x": 1})
    assert r.stack(["a", "c"]).shape == (5, 2) and np.array_equal(r.stack(["c"])[:, 0], 3 * t)
    h = r.head(3)
    assert h.time.size == 3 and h.states.shape == (2, 3) and h.info == {"x": 1} and h.info is not r.info
    with pytest.raises(Exception, match="at least one"):
        r.head(0)
