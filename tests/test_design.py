"""Design files and the chapter 6 benchmark (gantryctl/design.py, gantryctl design).

References: the drive limit |x_T''| <= a_max and the target (exact for an open-loop
shaped bang-bang through an acceleration drive); the closed-form residual swing of a
shaped command on the linear pendulum, (a/g) |1 - 2 e^{-i w t_a} + e^{-2 i w t_a}| V(w)/100
with the shaper's Singer-Seering residual V (an independent reference: no simulation);
the schemas (every key documented in docs/designs.md); error messages naming the field.
"""

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from gantryctl import design as dz
from gantryctl.cli import main
from gantryctl.errors import GantryError

SHAPERS = ("zvdd_thesis", "zvdd_tuned")
DOCS = Path(__file__).resolve().parent.parent / "docs" / "designs.md"


@pytest.fixture(scope="module")
def shaper_flexible_rows():
    return {name: dz.run_design(dz.load(name), ["flexible"])[0] for name in SHAPERS}


@pytest.mark.parametrize("name", SHAPERS)
def test_shaped_transfer_on_the_flexible_nonlinear_plant_keeps_the_limit_and_arrives(shaper_flexible_rows, name):
    """Full nonlinear FE crane: |x_T''| <= 1 m/s^2 (to 1e-9: the drive clips the shaped
    staircase, whose levels are convex combinations of +-1), the trolley ends at the target
    to 1e-9 m with no overshoot, and the run stays on the beam."""
    row = shaper_flexible_rows[name]
    scn = row.info["scenario"]
    res, m = row.result, row.metrics
    assert not row.failed and not res.truncated
    assert scn["x_start"] == 0.5 and scn["target"] == 11.5 and scn["top_beam_length"] == 12.0
    assert np.max(np.abs(res["x_T_ddot"])) <= 1.0 + 1e-9
    assert m.peak_accel_ms2 == pytest.approx(1.0, abs=1e-9)
    assert abs(res["x_T"][-1] - 11.5) < 1e-9 and m.overshoot_m < 1e-9
    assert math.isfinite(m.position_time_s)
    # the flexible frame: c_p sags under the crane, DAF against the static influence line
    assert m.peak_cp_m > 5e-4 and 1.0 <= m.cp_daf < 1.2


def _closed_form_residual_deg(row, scn):
    """(a/g) |sum_k s_k e^{-i w t_k}| V / 100 of the bang-bang and the shaper [deg], with
    w = sqrt(g / rho), rho = l_p (+ m_p g / k for the elastic cable)."""
    d = row.info["design"]
    from gantryctl.controllers.shaping import Shaper

    sh = Shaper(d["times_s"], d["amplitudes"], d["frequency_hz"], d["damping"])
    crane = dz._frame_and_crane(scn.values)[1]
    rho = crane.l_p + (0.0 if scn.values["cable"] == "rigid" else crane.m_p * crane.g / crane.k)
    w = math.sqrt(crane.g / rho)
    t_sw = np.asarray(d["reference_switch_times_s"])  # +a at 0, -a at t_a, 0 at 2 t_a
    jumps = np.array([1.0, -2.0, 1.0]) * d["reference_a_max"]
    unshaped = abs(np.sum(jumps * np.exp(-1j * w * t_sw))) / crane.g
    return math.degrees(unshaped * sh.residual_vibration(w / (2 * math.pi)) / 100.0), math.degrees(unshaped)


def test_zvdd_residual_swing_on_the_rigid_crane_matches_the_closed_form():
    """Rigid crane, no initial swing. The printed Table 6.1 ZVDD (0.8634 Hz) leaves
    V = 23.7 % of the unshaped bang-bang's swing at the pendulum frequency (0.4965 Hz with
    the stretched cable). The simulated free swing after the command has ended (energy
    amplitude; nonlinear pendulum, elastic cable) equals the closed form to 4 % (observed
    4.389 vs 4.442 deg, 1.2 %: the swing reaches 10 deg during the move, the nonlinear
    terms are O(theta^2)). The ZVDD designed from the plant cancels the linear residual
    (closed form 8e-11 deg); the simulated one, 0.0135 deg, is the nonlinear remainder,
    below 1e-3 of the unshaped 18.7 deg (observed 7.2e-4)."""
    out = {}
    for name in SHAPERS:
        spec = dz.with_overrides(dz.load(name), {"theta0_deg": 0.0, "plants": ["rigid"]})
        row = dz.run_design(spec)[0]
        ref, unshaped = _closed_form_residual_deg(row, spec.scenario)
        res, w = row.result, dz.swing_omega(spec.scenario, dz._frame_and_crane(spec.scenario.values)[1])
        after = res.time > res.info["switch_times"][-1]  # the command has ended: free swing
        amp = np.degrees(np.max(np.hypot(res["theta"][after], res["theta_dot"][after] / w)))
        # the metric's window opens inside the 1 cm band, before the last step of the command
        assert row.metrics.residual_swing_deg >= amp * (1 - 1e-9)
        out[name] = (amp, ref, unshaped)
    sim, ref, unshaped = out["zvdd_thesis"]
    assert unshaped > 5.0  # the unshaped 11 m bang-bang leaves several degrees
    assert ref == pytest.approx(0.237 * unshaped, rel=0.01)  # V at the stretched-cable 0.4965 Hz
    assert sim == pytest.approx(ref, rel=0.04)
    sim, ref, unshaped = out["zvdd_tuned"]
    assert ref < 1e-6 * unshaped
    assert sim < 1e-3 * unshaped


def test_the_initial_swing_stays_under_open_loop_shaping():
    """With the benchmark's theta0 = 5 deg the plant-designed ZVDD leaves the free swing of
    the initial condition: 5 deg (to 1 %) after arrival, whatever the transfer did."""
    row = dz.run_design(dz.load("zvdd_tuned"), ["rigid"])[0]
    assert row.metrics.residual_swing_deg == pytest.approx(5.0, rel=0.01)


TUNED = ("zvdd_pid_tuned", "pid_tuned", "fuzzy_corrected", "lqr_lqg", "mpc_linear")


@pytest.fixture(scope="module")
def tuned_flexible_rows():
    """Every tuned closed loop (and the open-loop plant ZVDD and time-optimal transfer) once on
    the full nonlinear FE crane, two worker processes."""
    bench = dz.load("benchmark")
    keep = TUNED + ("zvdd_tuned", "time_optimal")
    bench = dataclasses.replace(bench, designs=tuple(d for d in bench.designs if d.name in keep))
    rows = dz.run_benchmark(bench, workers=2, plants=["flexible"])
    return {r.design: r for r in rows}


@pytest.mark.parametrize("name", TUNED)
def test_every_tuned_closed_loop_arrives_within_the_drive_limit_on_the_flexible_plant(tuned_flexible_rows, name):
    """Issue 9: full nonlinear FE crane, 5 deg initial swing, 11 m. Each tuned feedback design
    keeps |x_T''| <= 1 m/s^2 (to 1e-9: acceleration / velocity drives clip at a_max), arrives
    (x_T within 1 cm and swing amplitude below 0.1 deg from then on, inside the 30 s run),
    overshoots less than 1 cm, and its command stays within its own limit."""
    row = tuned_flexible_rows[name]
    res, m = row.result, row.metrics
    assert row.basis == "tuned" and row.plant == "flexible"
    assert not row.failed and not res.truncated
    assert np.max(np.abs(res["x_T_ddot"])) <= 1.0 + 1e-9
    assert m.arrived and m.transfer_time_s < 30.0
    after = res.time >= m.transfer_time_s
    assert np.max(np.abs(res["x_T"][after] - 11.5)) < 0.01
    assert np.degrees(np.max(np.abs(res["theta"][after]))) < 0.1
    assert m.overshoot_m < 0.01
    lim = 3.0 if row.info["drive"]["kind"] == "velocity" else 1.0  # v_x [m/s] (u_max) or a_x [m/s^2]
    assert row.extra["peak_abs_u"] <= lim + 1e-9


def test_best_of_lqr_and_mpc_is_within_ten_percent_of_the_time_optimal_bound(tuned_flexible_rows):
    """Issue 12: on the flexible nonlinear benchmark the better of LQG and MPC settles (1 cm,
    and the stricter 0.05 deg swing band) within 1.1 T_opt, T_opt the time-optimal bound from
    the benchmark's initial state (6.758 s: rigid pendulum l_p + m_p g / k, |a| <= 1,
    theta0 = 5 deg; independent of the runs), and its swing over the last 5 s is below
    0.05 deg. Observed: both 1.045 (7.06 s)."""
    rows = [tuned_flexible_rows[n] for n in ("lqr_lqg", "mpc_linear")]
    t_opt = rows[0].extra["time_optimal_s"]
    assert t_opt == pytest.approx(6.7577, abs=2e-3)
    best = min(rows, key=lambda r: r.extra["transfer_time_005_s"])
    assert best.extra["transfer_time_005_s"] <= 1.1 * t_opt
    assert best.extra["ratio"] <= 1.1
    assert best.extra["final_swing_deg"] < 0.05
    for r in rows:  # both, not only the best, are within 10 % here
        assert r.extra["ratio"] <= 1.1


def test_mpc_median_solve_time_is_below_5_ms(tuned_flexible_rows):
    """Issue 12: the QP time per step of the MPC in the flexible benchmark run (median)."""
    assert tuned_flexible_rows["mpc_linear"].extra["solve_ms_median"] < 5.0


def test_open_loop_zvdd_leaves_the_initial_swing_on_the_flexible_plant(tuned_flexible_rows):
    """The plant ZVDD cancels its own excitation (closed form 8e-11 deg); the free swing of the
    5 deg initial condition superposes linearly, so the swing after the command is the initial
    amplitude: sqrt(theta0^2 + (theta_dot0 / w)^2) = 5 deg at rest, to 1 % (nonlinear pendulum,
    elastic cable, flexible frame)."""
    row = tuned_flexible_rows["zvdd_tuned"]
    res = row.result
    w = dz.swing_omega(dz.load("zvdd_tuned").scenario, dz._frame_and_crane(dz.load("zvdd_tuned").scenario.values)[1])
    after = res.time > res.info["switch_times"][-1]
    amp = np.degrees(np.max(np.hypot(res["theta"][after], res["theta_dot"][after] / w)))
    assert amp == pytest.approx(5.0, rel=0.01)
    assert row.extra["final_swing_deg"] == pytest.approx(5.0, rel=0.01)
    assert not row.metrics.arrived


def test_time_optimal_open_loop_on_the_flexible_plant_needs_feedback_to_arrive(tuned_flexible_rows):
    """The bang-bang of the bound itself, open loop on the FE crane: the trolley ends exactly at
    the target (a prescribed acceleration, to 1e-9 m) before T_opt with no overshoot, but the
    elastic cable and the frame, absent from its rigid-pendulum model, leave a swing of about
    0.1 deg (observed 0.113 deg over the last 5 s): it does not arrive within the 0.1 deg band.
    That is why LQG and MPC track it with feedback (and from 0.9 m/s^2)."""
    row = tuned_flexible_rows["time_optimal"]
    m = row.metrics
    assert abs(row.result["x_T"][-1] - 11.5) < 1e-9 and m.overshoot_m < 1e-9
    assert m.position_time_s < row.extra["time_optimal_s"]
    assert 0.05 < row.extra["final_swing_deg"] < 0.2
    assert not m.arrived


def test_time_optimal_thesis_design_reports_the_bound(capsys):
    """designs/time_optimal_thesis.toml: the thesis' 12 m rigid transfer from rest; the JSON
    output carries the bound under controller.time_optimal (6.9945 s; the analytic bang-bang
    of the linear pendulum gives 6.9945 s as well, test_optimal.py)."""
    rc = main(["design", "time_optimal_thesis", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    (run,) = out["runs"]
    to = run["controller"]["time_optimal"]
    assert to["T_min_s"] == pytest.approx(6.9945, abs=5e-4)
    assert to["distance_m"] == 12.0 and to["pendulum_length_m"] == 1.0
    assert run["benchmark"]["ratio"] == pytest.approx(1.0, abs=2e-3)


def test_tuned_pid_reaches_the_target_within_the_drive_limits_on_the_flexible_plant(tuned_flexible_rows):
    """pid_tuned (acceleration command, |a_x| <= 1 m/s^2) on the full nonlinear FE crane with
    the 5 deg initial swing: arrives (1 cm, 0.1 deg), overshoot < 1 mm, |x_T''| <= 1 m/s^2."""
    row = tuned_flexible_rows["pid_tuned"]
    m = row.metrics
    assert not row.failed and m.arrived
    assert m.overshoot_m < 1e-3
    assert np.max(np.abs(row.result["x_T_ddot"])) <= 1.0 + 1e-9
    assert m.transfer_time_s < 12.0


def test_thesis_pid_gains_run_off_the_beam_and_are_a_failed_row():
    """Thesis Table 6.4 gains read as a velocity command: the 11 m step overshoots past
    the beam end; the simulator truncates the run and the row is FAILED."""
    row = dz.run_design(dz.load("pid_thesis"), ["rigid"])[0]
    assert row.failed and "end of the top beam" in row.message
    assert row.result.time[-1] < 30.0


def test_cli_json_keys_and_plot(tmp_path, capsys):
    png = tmp_path / "z.png"
    rc = main(["design", "zvdd_thesis", "--json", "--plants", "rigid", "--set", "t_end=12", "--plot", str(png)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"] == "zvdd_thesis" and out["scenario"]["t_end"] == 12.0
    (run,) = out["runs"]
    assert run["plant"] == "rigid" and run["basis"] == "thesis" and run["failed"] is False
    for key in ("transfer_time_s", "residual_swing_deg", "overshoot_m", "peak_accel_ms2", "peak_force_N",
                "control_effort", "peak_cp_m", "cp_daf", "arrived"):
        assert key in run["metrics"]
    assert run["metrics"]["peak_accel_ms2"] == pytest.approx(1.0, abs=1e-9)
    assert png.stat().st_size > 10_000


def test_cli_checks_the_plot_path_before_running(tmp_path, capsys):
    rc = main(["design", "zvdd_thesis", "--plot", str(tmp_path / "missing" / "z.png")])
    assert rc == 2
    assert "--plot" in capsys.readouterr().err


def _write(tmp_path, text, name="d.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """
[design]
kind = "shaper"
basis = "tuned"
[controller]
method = "frequency"
f_hz = 0.5
[drive]
kind = "acceleration"
"""


@pytest.mark.parametrize("patch,field,words", [
    (("[controller]", "[controller]\nshapr = 'zv'"), "controller.shapr", "did you mean 'shaper'"),
    (("[design]", "[design]\nbasiss = 'x'"), "design.basiss", "did you mean 'basis'"),
    (("[drive]", "[scenario]\ntheta_deg = 1.0\n[drive]"), "scenario.theta_deg", "did you mean 'theta0_deg'"),
    (("[drive]", "[scenario]\ndt = -0.1\n[drive]"), "scenario.dt", "(0, 0.02]"),
    (("[drive]", "[scenario]\nmargin = 7.0\n[drive]"), "scenario.margin", "half the top beam"),
    (("[drive]", "[scenario]\nplants = ['rigid', 'flexibel']\n[drive]"), "scenario.plants", "did you mean 'flexible'"),
    (("[drive]", "[scenario]\nsample_time = 0.0123\n[drive]"), "scenario.sample_time", "multiple of dt"),
    (("f_hz = 0.5", "f_hz = 0.5\nreading = 'printed'"), "controller.reading", "method = 'thesis'"),
    (("f_hz = 0.5", "f_hz = -1.0"), "controller.f_hz", "(0, 100]"),
    (("kind = \"acceleration\"", "kind = \"force\""), "drive.kind", "'acceleration'"),
    (("kind = \"shaper\"", "kind = \"shapr\""), "design.kind", "did you mean 'shaper'"),
    (("[drive]", "[drive]\nf_max = 100.0"), "drive.f_max", "force drive only"),
])
def test_bad_design_files_name_the_field(tmp_path, patch, field, words):
    p = _write(tmp_path, GOOD.replace(*patch, 1))
    with pytest.raises(GantryError) as ei:
        dz.load(p)
    msg = str(ei.value)
    assert ei.value.field == field, msg
    assert str(p) in msg and words in msg


def test_good_file_loads_and_unknown_design_names_suggest(tmp_path):
    spec = dz.load(_write(tmp_path, GOOD))
    assert spec.kind == "shaper" and spec.scenario.distance == 11.0 and spec.drive.a_max == 1.0
    with pytest.raises(GantryError, match="did you mean 'zvdd_thesis'"):
        dz.load("zvdd_thesys")


def test_every_shipped_design_loads_and_the_benchmark_lists_them():
    bench = dz.load("benchmark")
    names = [d.name for d in bench.designs]
    assert set(names) <= set(dz.shipped_designs())
    for n in dz.shipped_designs():
        if n != "benchmark":
            spec = dz.load(n)
            assert spec.basis in ("thesis", "tuned")
            assert n in names
    assert bench.scenario.values["theta0_deg"] == 5.0 and bench.scenario.target == 11.5


def test_every_key_is_documented_with_its_unit_and_range():
    text = DOCS.read_text()
    schemas = [dz.DESIGN_KEYS, dz.SCENARIO_KEYS, dz.DRIVE_KEYS, dz.BENCHMARK_KEYS]
    schemas += [k.keys for k in dz.KINDS.values()]
    for schema in schemas:
        for key, spec in schema.items():
            rows = [ln for ln in text.splitlines() if re.match(rf"\| `{re.escape(key)}` \|", ln)]
            assert rows, key
            assert any(spec.range_text() in ln for ln in rows), (key, spec.range_text())


def test_time_optimal_bound_cached_on_disk_equals_the_solve(tmp_path, monkeypatch):
    """The disk cache of a bound returns the IPOPT solve's own arrays, bit for bit, and a
    damaged file is solved again (and rewritten), never used."""
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(dz, "_BOUNDS", {})
    from gantryctl.io import load_crane_params

    scn, crane = dz.load_benchmark("benchmark").scenario, load_crane_params(variant="chapter6")
    solved = dz.time_optimal_bound(scn, crane, theta0=False)
    files = list((tmp_path / "cache" / "optimal").glob("bound_*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(dz, "_BOUNDS", {})
    loaded = dz.time_optimal_bound(scn, crane, theta0=False)
    assert loaded is not solved
    for f in dataclasses.fields(solved):
        a, b = getattr(solved, f.name), getattr(loaded, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        else:
            assert a == b and type(a) is type(b), f.name
    assert 2.0 < solved.T_min < 30.0  # an 11 m transfer at the chapter 6 limits
    files[0].write_bytes(b"not an npz")
    monkeypatch.setattr(dz, "_BOUNDS", {})
    again = dz.time_optimal_bound(scn, crane, theta0=False)
    assert again.T_min == solved.T_min and np.array_equal(again.states, solved.states)
    with np.load(files[0]) as z:  # rewritten by the new solve
        assert float(z["T_min"]) == solved.T_min
