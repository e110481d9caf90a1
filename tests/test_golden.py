"""Golden trajectories: today's physics, kept through refactors of the simulation layer.

Each ``tests/golden/<name>.npz`` was recorded by ``python tests/golden/make_golden.py``. How a
run is made lives in ONE place, ``CASES`` in that script; this test re-runs each case with
the parameters stored in its file and compares every signal.

Tolerance: for each signal ``s`` (an array over time, possibly several columns of one unit)

    max|s_new - s_old| <= 1e-9 * max(scale, 1e-12),

where ``scale`` is the max-abs of ``s_old`` over the whole signal, or over its group in
``SCALE_GROUPS`` (theta with phi, theta_dot with phi_dot) within the same run; the floor
1e-12 (SI units) only matters for signals that are exactly zero. Shapes must match exactly.

After a redesign, update the case functions in ``make_golden.py`` to the new API; never
regenerate the ``.npz`` files to make this test pass. A deliberate physics change is listed
in ``DELIBERATE_CHANGES`` below with its reason (see tests/golden/README.md).
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"


def _load_make_golden():
    name = "gantryctl_tests_make_golden"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, GOLDEN / "make_golden.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


mg = _load_make_golden()

#: Deliberate changes: {case name: {signal name: "reason"}}; such signals are not
#: compared here (see the test below for the one listed).
DELIBERATE_CHANGES: dict = {
    "scenario_case3_harmonic": {
        "omega_factor=0.1/delta_dot": (
            "issue 10: run_crane solves Newmark with the native banded Cholesky instead of the dense "
            "inverse of A0. This signal (the cable-stretch rate of the slowest harmonic run, 7.3e-6 m/s "
            "peak) sits at the round-off floor of the frame-coupled cable mode: one ulp in one product of "
            "the old dense code already moved it by 1.5e-9 of its scale; the banded solve moves it by "
            "1.1e-8 (8e-14 m/s). Every other signal of every case stays within 1e-9."),
    },
}

#: issue 8 item 5: ``run_crane`` runs through the simulators (FECrane / RigidCrane). A drive
#: that switches exactly on a grid point (these cases' BangBang at t1 = 0.4 s and 0.8 s, dt =
#: 5 ms) is now taken as the physics says: the new value applies from the switch on, so the
#: step that ends at t_s integrates the old force to its end (the end-of-step crane pass that
#: loads Newmark uses the left limit; the old path used the right limit, the new force, one
#: step early) and the next step starts with the new one; the recorded ``x_ddot``/``drive``/
#: ``contact_force`` at t_s are the left limits (docs/architecture.md). Checked before the
#: change: the old code with the drive evaluated as its left limit at the switch reproduced
#: the new results bit for bit (every signal, max|diff| = 0). Measured max|diff| / scale:
#: full FE x_T 1.0e-5 (4.2e-5 m), x_T_dot 2.0e-3, theta 1.2e-6, delta 9.6e-6, delta_dot
#: 1.3e-3, frame.cp 7.3e-3 (4.0e-5 m), contact_force 7.1e-2; the rigid frame only x_ddot and
#: drive at the two switch samples (its states are unchanged to 1e-9); x_ddot 1.1 and drive
#: 2.0 (one sample: the jump 2 F itself). Each bound below is twice the measured change.
_SWITCH_REASON = ("issue 8: an on-grid bang-bang switch now applies its new value from the switch on "
                  "(left limit at the end of the step before it), as the simulators do; see the comment above")
SWITCH_CONVENTION_BOUND = {
    ("run_crane_full_bangbang", "x_T"): 2e-5, ("run_crane_full_bangbang", "theta"): 2.2e-6,
    ("run_crane_full_bangbang", "phi"): 1.1e-7, ("run_crane_full_bangbang", "delta"): 1.7e-5,
    ("run_crane_full_bangbang", "x_T_dot"): 4e-3, ("run_crane_full_bangbang", "theta_dot"): 1.1e-5,
    ("run_crane_full_bangbang", "phi_dot"): 3.2e-6, ("run_crane_full_bangbang", "delta_dot"): 2.2e-3,
    ("run_crane_full_bangbang", "frame.cp"): 1.5e-2, ("run_crane_full_bangbang", "contact_force"): 0.14,
    ("run_crane_full_bangbang", "x_ddot"): 2.2, ("run_crane_full_bangbang", "drive"): 4.0,
    ("run_crane_full_iterated_damped", "x_T"): 1.6e-5, ("run_crane_full_iterated_damped", "theta"): 2.2e-6,
    ("run_crane_full_iterated_damped", "phi"): 6e-8, ("run_crane_full_iterated_damped", "delta"): 8.4e-6,
    ("run_crane_full_iterated_damped", "x_T_dot"): 2.8e-3, ("run_crane_full_iterated_damped", "theta_dot"): 7.2e-6,
    ("run_crane_full_iterated_damped", "phi_dot"): 1e-6, ("run_crane_full_iterated_damped", "delta_dot"): 1.3e-3,
    ("run_crane_full_iterated_damped", "frame.cp"): 1.2e-2,
    ("run_crane_full_iterated_damped", "contact_force"): 0.14,
    ("run_crane_full_iterated_damped", "x_ddot"): 2.2, ("run_crane_full_iterated_damped", "drive"): 4.0,
    ("run_crane_full_thesis_coupling", "x_T"): 2e-5, ("run_crane_full_thesis_coupling", "theta"): 2.4e-6,
    ("run_crane_full_thesis_coupling", "phi"): 1.4e-7, ("run_crane_full_thesis_coupling", "delta"): 2e-5,
    ("run_crane_full_thesis_coupling", "x_T_dot"): 3.8e-3, ("run_crane_full_thesis_coupling", "theta_dot"): 1.1e-5,
    ("run_crane_full_thesis_coupling", "phi_dot"): 4.2e-6, ("run_crane_full_thesis_coupling", "delta_dot"): 2.6e-3,
    ("run_crane_full_thesis_coupling", "frame.cp"): 1.5e-2,
    ("run_crane_full_thesis_coupling", "contact_force"): 0.142,
    ("run_crane_full_thesis_coupling", "x_ddot"): 2.2, ("run_crane_full_thesis_coupling", "drive"): 4.0,
    ("run_crane_rigid_bangbang", "x_ddot"): 2.2, ("run_crane_rigid_bangbang", "drive"): 4.0,
}
for (_case, _sig) in SWITCH_CONVENTION_BOUND:
    DELIBERATE_CHANGES.setdefault(_case, {})[_sig] = _SWITCH_REASON

#: issue 8 item 5, same convention at the window's end: these scenarios' prescribed trapezoid
#: ends its 1 m/s^2 acceleration at t_acc = 1.0 s, exactly the golden window's end and a grid
#: point. Only the last recorded sample moves (checked: every earlier sample of every signal
#: is within 1e-9): the new run integrates the last step with the acceleration of [0.5, 1) s
#: to its end (the left limit, as the simulators), the old one loaded Newmark at t = 1 s with
#: the coast value 0. Measured on that sample, max|diff| / scale over the runs: x_ddot 1.0
#: (the jump itself), drive 5e-2, contact_force 7e-3, theta 2.3e-6, theta_dot 4.6e-4,
#: delta_dot 5.8e-3, frame.cp 4.1e-4 (cross_section, the weakest frame). Here every signal is
#: compared to 1e-9 on all samples but the last.
LAST_SAMPLE_SWITCH = {
    name: ("issue 8: the trapezoid's acceleration switch at t_acc = 1.0 s is the window's last sample; "
           "the new run takes its left limit there (see the comment above)")
    for name in ("scenario_case3_cable_length", "scenario_case3_cable_stiffness", "scenario_case3_cross_section",
                 "scenario_case3_flexibility", "scenario_case3_payload_mass")}

#: Bound kept on each signal of DELIBERATE_CHANGES (relative to its scale), with the reason.
ROUND_OFF_BOUND = {("scenario_case3_harmonic", "omega_factor=0.1/delta_dot"): 1e-7, **SWITCH_CONVENTION_BOUND}

_CROSSING = ("issue 8/10: one node-crossing rule (gantryctl.coupled.crossing_time: quadratic prediction + one Newton "
            "step on the integrated path) replaces the coupled pass's linear interpolation between the step's ends. "
            "This case's trolley crosses nodes at speed under a harmonic drive; the split time moves, the signals by "
            "at most 8e-8 of their scale (theta 7.0e-8, x_ddot 4.5e-8, delta_dot 8.3e-8 at omega_factor=7.5), "
            "three orders below the scheme's own dt error (2e-4 on theta at dt = 5 ms, docs/coupled.md).")
DELIBERATE_CHANGES["scenario_case3_harmonic_coupled"] = {
    "omega_factor=4.75/theta": _CROSSING,
    "omega_factor=4.75/x_T_dot": _CROSSING,
    "omega_factor=4.75/theta_dot": _CROSSING,
    "omega_factor=4.75/delta_dot": _CROSSING,
    "omega_factor=4.75/x_ddot": _CROSSING,
    "omega_factor=7.5/theta": _CROSSING,
    "omega_factor=7.5/x_T_dot": _CROSSING,
    "omega_factor=7.5/theta_dot": _CROSSING,
    "omega_factor=7.5/delta_dot": _CROSSING,
    "omega_factor=7.5/x_ddot": _CROSSING,
}

#: the crossing rule's change stays this small (observed <= 8.3e-8 of the scale)
ROUND_OFF_BOUND.update({("scenario_case3_harmonic_coupled", sg): 2e-7 for sg in DELIBERATE_CHANGES[
    "scenario_case3_harmonic_coupled"]})

FILES = sorted(p.stem for p in GOLDEN.glob("*.npz"))


def test_every_case_has_a_file_and_back():
    assert sorted(mg.CASES) == FILES, "golden files and make_golden.CASES differ"


def _scales(old):
    """The tolerance scale of each signal: its max-abs, or its group's within the run."""
    mx = {k: float(np.max(np.abs(v))) if v.size else 0.0 for k, v in old.items()}
    sc = dict(mx)
    for k in old:
        run, _, base = k.rpartition("/")
        pre = f"{run}/" if run else ""
        for grp in mg.SCALE_GROUPS:
            if base in grp:
                sc[k] = max(mx.get(pre + g, 0.0) for g in grp)
    return {k: max(v, mg.SCALE_FLOOR) for k, v in sc.items()}


@pytest.mark.parametrize("name", FILES)
def test_golden(name):
    meta, old = mg.read(GOLDEN / f"{name}.npz")
    assert meta["case"] == name
    c = mg.CASES[name]
    assert meta["params"] == c.params, "CASES parameters differ from the recorded ones"
    assert meta["every"] == c.every
    new = mg.evaluate(c, meta["params"])
    skip = DELIBERATE_CHANGES.get(name, {})
    missing = sorted(set(old) - set(new) - set(skip))
    assert not missing, f"signals no longer produced: {missing}"
    scales = _scales(old)
    bad = []
    for k, a in old.items():
        if k in skip:
            continue
        b = np.asarray(new[k], dtype=np.float64)
        if b.shape != a.shape:
            bad.append(f"{k}: shape {b.shape} != {a.shape}")
            continue
        run = k.rpartition("/")[0]
        t_old = old.get(f"{run}/time" if run else "time")
        if name in LAST_SAMPLE_SWITCH and t_old is not None and a.ndim and a.shape[0] == t_old.shape[0]:
            a, b = a[:-1], b[:-1]  # the deliberate change sits on the last sample only
        err = float(np.max(np.abs(b - a))) if a.size else 0.0
        tol = mg.RTOL * scales[k]
        if not err <= tol:  # also catches NaN
            bad.append(f"{k}: max|diff| = {err:.3e} > {tol:.3e} (scale {scales[k]:.3e})")
    assert not bad, f"{name}: {len(bad)} signal(s) differ:\n  " + "\n  ".join(bad)


@pytest.mark.parametrize("name,signal", sorted(ROUND_OFF_BOUND))
def test_round_off_floor_signals_stay_close(name, signal):
    """The signals excused above (a change of linear-algebra order, the on-grid switch
    convention) still agree to the bound in ``ROUND_OFF_BOUND`` (relative to the scale)."""
    meta, old = mg.read(GOLDEN / f"{name}.npz")
    new = mg.evaluate(mg.CASES[name], meta["params"])
    scale = _scales(old)[signal]
    assert np.max(np.abs(np.asarray(new[signal]) - old[signal])) <= ROUND_OFF_BOUND[(name, signal)] * scale


@pytest.mark.parametrize("name", sorted(LAST_SAMPLE_SWITCH))
def test_last_sample_switch_stays_close(name):
    """The last sample of the cases in ``LAST_SAMPLE_SWITCH`` moves by the switch convention
    only: x_ddot by the acceleration jump (<= 1.05 of its scale), the drive force by the
    force that jump needs (<= 0.1, observed 5e-2), every other signal by less than 1e-2 of
    its scale (observed <= 5.8e-3)."""
    meta, old = mg.read(GOLDEN / f"{name}.npz")
    new = mg.evaluate(mg.CASES[name], meta["params"])
    scales = _scales(old)
    for k, a in old.items():
        run = k.rpartition("/")[0]
        t_old = old.get(f"{run}/time" if run else "time")
        if t_old is None or not a.ndim or a.shape[0] != t_old.shape[0]:
            continue
        err = float(np.max(np.abs(np.asarray(new[k])[-1] - a[-1])))
        bound = 1.05 if k.endswith("x_ddot") else 0.1 if k.endswith("/drive") else 1e-2
        assert err <= bound * scales[k], (k, err / scales[k])
