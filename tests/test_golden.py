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

#: Deliberate changes: {case name: {signal name (or "*"): "reason"}}; such signals are not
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

#: Bound kept on each signal of DELIBERATE_CHANGES (relative to its scale), with the reason.
ROUND_OFF_BOUND = {("scenario_case3_harmonic", "omega_factor=0.1/delta_dot"): 1e-7}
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
    if "*" in skip:
        pytest.skip(f"deliberate change: {skip['*']}")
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
        err = float(np.max(np.abs(b - a))) if a.size else 0.0
        tol = mg.RTOL * scales[k]
        if not err <= tol:  # also catches NaN
            bad.append(f"{k}: max|diff| = {err:.3e} > {tol:.3e} (scale {scales[k]:.3e})")
    assert not bad, f"{name}: {len(bad)} signal(s) differ:\n  " + "\n  ".join(bad)


@pytest.mark.parametrize("name,signal", sorted(ROUND_OFF_BOUND))
def test_round_off_floor_signals_stay_close(name, signal):
    """The signals excused above for a change of linear-algebra order still agree to the
    bound in ``ROUND_OFF_BOUND`` (observed 1.1e-8 of the scale)."""
    meta, old = mg.read(GOLDEN / f"{name}.npz")
    new = mg.evaluate(mg.CASES[name], meta["params"])
    scale = _scales(old)[signal]
    assert np.max(np.abs(np.asarray(new[signal]) - old[signal])) <= ROUND_OFF_BOUND[(name, signal)] * scale
