"""Long runs and reproducibility.

* One simulated hour of load case I (undamped, trolley held at c_p, Table 5.3 crane, theta0
  = phi0 = 5 deg, elastic cable, dt = 0.005 s: 720 000 RK4 steps) on the rigid-frame crane
  with ``record_every=200``: the energy stays within 1e-3 J of its start (observed 5.2e-5 J
  against a swing energy of 89 J), the record holds 3601 samples, memory stays flat.
* The same inputs give bit-identical results (rigid, full-FE, case II, the CLI's files).
* Saved files carry the gantryctl version, the parameters and the model file's hash.
"""

from __future__ import annotations

import json
import math
import tracemalloc

import numpy as np
import pytest

from gantryctl import __version__
from gantryctl.io import load_crane_params, load_model
from gantryctl.params import Drive, Initial
from gantryctl.result import SimulationResult, file_hash
from gantryctl.simulators import FECrane, RigidCrane, SimState

HOUR = 3600.0
#: Largest energy drift over the hour [J] (0.001 % of the 89 J swing energy).
DRIFT_BOUND_J = 1e-3


def test_one_hour_of_case1_conserves_energy_with_flat_memory():
    """One hour in 60 one-minute segments, each continuing from the last state: memory stays
    flat (the record is decimated by ``record_every``; ``Simulator.run`` keeps every step of a
    segment until it decimates, 175 MB for one 1-hour segment, hence the segments) and the
    segmented run equals the one-segment run bit for bit."""
    crane = load_crane_params()
    sim = RigidCrane(crane, 0.005, drive=Drive("acceleration"))  # a_x = 0: the trolley held (case I)
    ini = Initial(x_T=6.0, theta=math.radians(5.0), phi=math.radians(5.0))
    tracemalloc.start()
    state, X, E = ini, [], []
    for minute in range(60):
        res = sim.run(state, 60.0, record_every=200, energy=True)
        assert not res.truncated and np.all(np.isfinite(res.states)) and np.all(np.isfinite(res.outputs))
        X.append(res.states[:, (1 if minute else 0):])
        E.append(res["energy"][(1 if minute else 0):])
        state = SimState(0.0, res.states[:, -1].copy())
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    X, E = np.hstack(X), np.concatenate(E)
    assert X.shape[1] == 3601
    swing = crane.m_p * crane.g * crane.l_p * (1 - math.cos(math.radians(5.0)) ** 2)
    assert swing == pytest.approx(89.42, rel=1e-3)
    assert np.max(np.abs(E - E[0])) < DRIFT_BOUND_J
    names = sim.state_names
    theta, x_T = X[names.index("theta")], X[names.index("x_T")]
    # the payload still swings with its start amplitude (no numerical damping), the trolley at c_p
    assert np.degrees(np.max(np.abs(theta[-600:]))) == pytest.approx(5.0, abs=0.05)
    assert np.max(np.abs(x_T - 6.0)) < 1e-12
    assert peak < 32 * 2**20  # flat: 720 000 recorded steps would be ~115 MB
    one = sim.run(ini, HOUR, record_every=200, energy=True)
    assert one.states.tobytes() == X.tobytes()


def _run_rigid():
    crane = load_crane_params()
    sim = RigidCrane(crane, 0.005, length=12.0)
    return sim.run(Initial(x_T=3.0, theta=0.1, phi=0.05), 20.0, inputs=lambda t: 100.0 * math.sin(t), energy=True)


def test_the_same_inputs_give_bit_identical_rigid_results():
    a, b = _run_rigid(), _run_rigid()
    assert a.states.tobytes() == b.states.tobytes() and a.outputs.tobytes() == b.outputs.tobytes()
    assert a.inputs.tobytes() == b.inputs.tobytes() and a.time.tobytes() == b.time.tobytes()
    assert a.info == b.info


def test_the_same_inputs_give_bit_identical_full_fe_results():
    model = load_model("portal_frame")
    crane = load_crane_params()

    def run():
        sim = FECrane(model.frame, crane, 0.005, flexibility="full")
        return sim.run(Initial(x_T=6.0, theta=0.05), 1.0)

    a, b = run(), run()
    assert a.states.tobytes() == b.states.tobytes() and a.outputs.tobytes() == b.outputs.tobytes()


def test_the_same_inputs_give_bit_identical_case2_results():
    from gantryctl.loads import ConstantVelocity
    from gantryctl.simulate import simulate_moving_load

    fem = load_model("ss_beam")
    a, b = (simulate_moving_load(fem, ConstantVelocity(0.0, 0.75), mass=10.0, dt=1e-4, progress=False)
            for _ in range(2))
    assert a.outputs.tobytes() == b.outputs.tobytes() and a.output_names == b.output_names


def test_results_carry_version_parameters_and_hash(tmp_path):
    res = _run_rigid()
    assert res.info["gantryctl"] == __version__ and res.info["crane"]["m_p"] == 1200.0 and res.info["dt"] == 0.005
    p = res.save(tmp_path / "r.npz")
    back = SimulationResult.load(p)
    assert back.info["gantryctl"] == __version__ and back.info["crane"] == res.info["crane"]
    assert back.states.tobytes() == res.states.tobytes()


@pytest.mark.parametrize("scenario", ["case1_flexibility", "case2_beam", "msd_pendulum"])
def test_cli_result_files_carry_provenance_and_repeat_bit_identically(tmp_path, capsys, scenario):
    from gantryctl.cli import main
    from gantryctl.io import models_dir

    files = []
    for i in range(2):
        out = tmp_path / f"r{i}.npz"
        assert main(["simulate", scenario, "--t-end", "0.2", "--no-progress", "--out", str(out)]) == 0
        files.append(out)
    capsys.readouterr()
    with np.load(files[0]) as z0, np.load(files[1]) as z1:
        assert sorted(z0.files) == sorted(z1.files)
        info = json.loads(str(z0["info"]))
        for k in z0.files:
            if k.endswith("info"):
                continue  # wall-clock seconds in the case II runs' info (and the provenance)
            assert z0[k].tobytes() == z1[k].tobytes(), k
    assert info["gantryctl"] == __version__ and info["t_end_override"] == 0.2
    assert info["scenario_hash"] == file_hash(models_dir() / f"{scenario}.toml")
    if scenario != "msd_pendulum":
        assert len(info["model_hash"]) == 64


def test_one_hour_closed_loop_duty_cycle_does_not_drift():
    """One hour of back-and-forth 8 m transfers (60 cycles, 30 s each way) under a PD + swing
    feedback (Ts = 0.1 s) through an acceleration drive (|a| <= 1 m/s^2, |v| <= 1 m/s), recorded
    every 20th step: each arrival is as accurate as the first (no drift: spread < 1e-8 m), the
    limits hold; and memory is flat: a traced 10-minute run allocates at most its recorded
    result plus a constant (the history is streamed into the decimated record)."""
    import tracemalloc

    from gantryctl import Drive, Initial, RigidCrane, load_crane_params

    class Duty:
        inputs = ("a_x",)
        sensors = ("x_T", "x_T_dot", "theta", "theta_dot")
        sample_time = 0.1

        def __call__(self, t, y):
            r = 10.0 if int(t // 30.0) % 2 == 0 else 2.0
            return 0.6 * (r - y[0]) - 1.6 * y[1] + 4.0 * y[3]

    crane = load_crane_params(variant="chapter6")
    sim = RigidCrane(crane, 0.005, drive=Drive("acceleration", a_max=1.0, v_max=1.0), planar=True, length=12.0)
    res = sim.run(Initial(x_T=2.0), 3600.0, controller=Duty(), record_every=20)
    ends = np.arange(1, 121) * 30.0 - 0.1
    idx = np.searchsorted(res.time, ends) - 1
    target = np.where(np.arange(120) % 2 == 0, 10.0, 2.0)
    err = np.abs(res["x_T"][idx] - target)
    assert err.max() < 1e-4  # observed 2.3e-5 m before each reversal
    assert err.max() - err.min() < 1e-8  # the same every cycle
    assert np.degrees(np.abs(res["theta"][idx])).max() < 1e-3
    assert np.abs(res["x_T_ddot"]).max() <= 1.0 + 1e-9 and np.abs(res["x_T_dot"]).max() <= 1.0 + 1e-9
    tracemalloc.start()
    short = sim.run(Initial(x_T=2.0), 600.0, controller=Duty(), record_every=20)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    recorded = (short.states.nbytes + short.outputs.nbytes + short.inputs.nbytes)
    unrecorded = 120_000 * (short.states.shape[0] + short.outputs.shape[0]) * 8
    assert peak < 3 * recorded + 4 * 2**20 < unrecorded, (peak, recorded, unrecorded)
