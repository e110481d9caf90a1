"""One compiled step per structure: parameters are inputs, not constants (issues 10, 11).

A sweep over the payload, the cable or a drive limit must not compile (or even build) a
new library per run: the rigid and reduced simulators' compiled steps and their
post-processing take the parameters as an input. Checked here:

* a second simulator with other crane parameters and drive limits shares the first one's
  compiled roll and makes no compiler call;
* its trajectory equals CasADi's interpreted step with those parameters (to 1e-12);
* the compiled post-processing (``x_T_ddot``, ``f_drive``, energy, contact point) equals
  an independent evaluation: the interpreted right-hand side per row, central
  differences of the recorded velocity, and energy conservation of a free swing.
"""

import numpy as np
import pytest

from gantryctl import compiled
from gantryctl.coupled import _kernel
from gantryctl.drives import BangBang
from gantryctl.eom import CraneParams
from gantryctl.params import Drive, Initial
from gantryctl.simulators import ReducedCrane, RigidCrane

pytestmark = pytest.mark.skipif(_kernel() is None, reason="needs a C compiler")

DT = 0.005
PULSE = BangBang(100.0, 1.0)  # +100 N over [0, 1) s, -100 N over [1, 2) s


class _Accel:
    """A 2 m/s^2 acceleration command over [0, 1) s, then -2 m/s^2 over [1, 2) s."""

    switch_times = (1.0, 2.0)

    def __call__(self, t):
        return 2.0 if t < 1.0 else (-2.0 if t < 2.0 else 0.0)


def _rigid(m_p, drive=None, compile=True):
    return RigidCrane(CraneParams(m_T=50.0, m_p=m_p, l_p=1.0, k=2.5e5), DT, drive=drive, compile=compile)


def test_rigid_parameters_share_one_library():
    a = _rigid(200.0)
    ra = a.run(Initial(x_T=2.0), 3.0, inputs=PULSE)
    n = compiled.compile_count()
    b = _rigid(800.0)
    rb = b.run(Initial(x_T=2.0), 3.0, inputs=PULSE)
    assert compiled.compile_count() == n  # nothing new compiled for another payload
    assert b._native_roll() is a._native_roll()
    # the parameters reached the compiled step: the heavier payload swings the trolley less
    assert np.max(np.abs(rb["theta"])) < 0.5 * np.max(np.abs(ra["theta"]))
    ref = _rigid(800.0, compile=False).run(Initial(x_T=2.0), 3.0, inputs=PULSE)
    for name in ("x_T", "theta", "x_T_ddot", "f_drive"):
        scale = np.max(np.abs(ref[name]))
        assert np.max(np.abs(rb[name] - ref[name])) <= 1e-12 * scale, name


def test_drive_limits_are_inputs():
    pulse = _Accel()  # clipped by a_max
    runs = {}
    n = None
    for a_max in (0.5, 1.0):
        sim = _rigid(200.0, drive=Drive(kind="acceleration", a_max=a_max))
        runs[a_max] = sim.run(Initial(x_T=2.0), 2.5, inputs=pulse)
        if n is None:
            n = compiled.compile_count()
    assert compiled.compile_count() == n
    for a_max, r in runs.items():
        xdd = r["x_T_ddot"]
        assert np.max(np.abs(xdd)) == pytest.approx(a_max, rel=1e-12)
        ref = _rigid(200.0, drive=Drive(kind="acceleration", a_max=a_max), compile=False)
        ref = ref.run(Initial(x_T=2.0), 2.5, inputs=pulse)
        assert np.max(np.abs(r["x_T"] - ref["x_T"])) < 1e-12 * 10.0


def test_rigid_post_processing_is_physical():
    """x_T_ddot against central differences of x_T_dot; energy of a free swing constant."""
    sim = _rigid(200.0)
    r = sim.run(Initial(x_T=2.0, theta=np.radians(5.0)), 4.0, inputs=PULSE, energy=True)
    v, a = r["x_T_dot"], r["x_T_ddot"]
    t = r.time
    fd = (v[2:] - v[:-2]) / (t[2:] - t[:-2])
    smooth = np.ones(len(t) - 2, dtype=bool)  # away from the force's jumps at 1 s and 2 s
    for ts in (1.0, 2.0):
        smooth &= np.abs(t[1:-1] - ts) > 2 * DT
    err = np.max(np.abs(fd[smooth] - a[1:-1][smooth]))
    assert err < 1e-3 * np.max(np.abs(a))  # O(dt^2) central differences
    # the drive force of a force drive is the command
    assert np.max(np.abs(r["f_drive"][1:] - np.array([PULSE(tk - 1e-9) for tk in t[1:]]))) < 1e-9
    E = r["energy"]
    free = t > 2.0 + DT  # no force after the pulse: energy conserved to RK4's accuracy
    work = abs(E[free][0] - E[0])  # what the pulse put in (and took out)
    assert work > 1.0
    assert np.ptp(E[free]) < 1e-5 * work


def test_reduced_parameters_share_one_library(reduced_plant_factory):
    make = reduced_plant_factory
    a = ReducedCrane(make(200.0), DT)
    ra = a.run(Initial(x_T=2.0), 2.0, inputs=PULSE)
    n = compiled.compile_count()
    plant = make(400.0)
    b = ReducedCrane(plant, DT)
    rb = b.run(Initial(x_T=2.0), 2.0, inputs=PULSE)
    assert compiled.compile_count() == n
    assert b._native_roll() is a._native_roll()
    assert not np.allclose(ra["theta"], rb["theta"])
    ref = ReducedCrane(plant, DT, compile=False).run(Initial(x_T=2.0), 2.0, inputs=PULSE)
    for name in ("x_T", "theta", "cp_y", "x_T_ddot", "x_p", "y_p"):
        scale = np.max(np.abs(ref[name]))
        assert np.max(np.abs(rb[name] - ref[name])) <= 1e-12 * scale, name
    # x_T_ddot against the interpreted right-hand side at recorded states: row k holds
    # the state at t_k and the command held over the step before it
    for k in (10, 150, 300):
        u3 = np.array([rb.inputs[0, k - 1], 0.0, 0.0])
        assert rb["x_T_ddot"][k] == pytest.approx(plant.xdot(rb.states[:, k], u3)[plant.n_q], rel=1e-12, abs=1e-12)


@pytest.fixture(scope="module")
def reduced_plant_factory():
    from gantryctl import ReducedPlant, load_model, modal_basis

    basis = modal_basis(load_model("thesis_frame").frame, 3)

    def make(m_p):
        return ReducedPlant(basis, CraneParams(m_T=50.0, m_p=m_p, l_p=1.0, k=2.5e5))

    return make


def test_a_tiered_process_interprets_the_rigid_step_bit_for_bit(tmp_path, monkeypatch):
    """A fresh cache in a tiered process (``gantryctl demo``): the rigid crane interprets
    instead of waiting for gcc, with the compiled roll's numbers bit for bit; its libraries
    are compiled after the process."""
    from gantryctl import coupled

    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    monkeypatch.delenv("GANTRYCTL_NO_TIER", raising=False)
    monkeypatch.setattr(coupled, "_SHARED", {})
    monkeypatch.setitem(compiled._TIER, "on", False)
    monkeypatch.setitem(compiled._TIER, "wait_pid", None)
    compiled.tiered(True, wait=False)
    drive = Drive(kind="acceleration", a_max=1.0)
    ini = Initial(x_T=2.0, theta=np.radians(3.0))
    sim = _rigid(300.0, drive=drive)
    interp = sim.run(ini, 2.5, inputs=_Accel(), energy=True)
    assert sim._native_roll() is None
    assert not list((tmp_path / "casadi").glob("gantry_rigid*.so"))  # nothing compiled in this process
    from test_compiled import _wait_for_upgrades

    _wait_for_upgrades(tmp_path / "casadi")
    compiled.tiered(False)
    monkeypatch.setattr(coupled, "_SHARED", {})  # as in the next process
    sim = _rigid(300.0, drive=drive)
    native = sim.run(ini, 2.5, inputs=_Accel(), energy=True)
    assert sim._native_roll() is not None and sim._native_roll().native
    for name in ("x_T", "theta", "phi", "x_T_ddot", "f_drive", "energy"):
        assert np.array_equal(interp[name], native[name]), name
