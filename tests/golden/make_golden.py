"""Record the golden trajectories: ``python tests/golden/make_golden.py [NAME ...]``.

``CASES`` (name -> :class:`Case`) is the one place that says how each golden run is made.
``tests/test_golden.py`` imports it, re-runs every case with the parameters stored in its
``.npz`` and compares. Each case function takes its parameters as keyword arguments and
returns a flat ``{signal_name: ndarray}`` (float64; a signal may have several columns of
one unit, e.g. ``cp`` = c_p's x, y, z displacement; the tolerance is relative to the
max-abs of the whole signal).

After a redesign of the simulation layer, update the case functions (and the small
``*_signals`` adapters) to the new API so that they return the same signals. Never
regenerate the ``.npz`` files to make the test pass (see README.md).

Files: ``tests/golden/<name>.npz`` with one array per signal, ``_names`` (string array of
the signal names) and ``_meta`` (a one-element string array holding JSON: case name,
parameters, decimation, columns, provenance). No pickles.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


# ----------------------------------------------------------------------------------------
# registry
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One golden run: ``fn(**params)`` returns ``{signal: array}``; time axis decimated by
    ``every`` (axis 0 of every signal whose length equals that of ``time``)."""

    name: str
    fn: object
    params: dict
    every: int = 1
    doc: str = ""


CASES: dict[str, Case] = {}

#: Signals compared on a common scale (the max-abs over the group within one run), so that a
#: signal that is round-off noise (phi under a purely in-plane drive) is judged against its
#: physical companion rather than against itself.
SCALE_GROUPS = (("theta", "phi"), ("theta_dot", "phi_dot"))

#: Relative tolerance on max|new - old| over the max-abs of the signal (or of its group), and
#: the absolute floor of that scale (SI units) for signals that are exactly zero.
RTOL = 1e-9
SCALE_FLOOR = 1e-12


def case(name, *, every=1, **params):
    """Register ``fn`` as golden case ``name`` called with ``params``."""

    def deco(fn):
        if name in CASES:
            raise ValueError(f"duplicate golden case {name!r}")
        CASES[name] = Case(name, fn, dict(params), int(every), (fn.__doc__ or "").strip().splitlines()[0]
                           if fn.__doc__ else "")
        return fn

    return deco


def decimate(signals, every):
    """Keep every ``every``-th sample along the time axis: axis 0 of each array as long as
    its run's ``time`` (``"<run>/time"`` for the signals ``"<run>/..."``, else ``"time"``)."""
    out = {}
    for k, v in signals.items():
        a = np.asarray(v, dtype=np.float64)
        run = k.rsplit("/", 1)[0] + "/" if "/" in k else ""
        t = signals.get(f"{run}time")
        if every > 1 and t is not None and a.ndim >= 1 and a.shape[0] == np.asarray(t).shape[0]:
            a = a[::every]
        out[k] = np.ascontiguousarray(a)
    return out


def evaluate(c: Case, params=None):
    """Run case ``c`` (with ``params``, default its registered ones) and decimate."""
    return decimate(c.fn(**(c.params if params is None else params)), c.every)


# ----------------------------------------------------------------------------------------
# adapters: result objects -> flat signals (update these after an API change)
# ----------------------------------------------------------------------------------------
_CRANE_NAMES = ("x_T", "theta", "phi", "delta", "x_T_dot", "theta_dot", "phi_dot", "delta_dot")


def _frame_outputs(res):
    """The frame outputs of a crane result: the outputs after ``f_drive`` up to the contact
    force (``cp_x, cp_y, cp_z``, ``<node>_x ...``, the MSD's ``y``)."""
    on = list(res.output_names)
    i0 = on.index("f_drive") + 1
    i1 = next((i for i, n in enumerate(on) if n in ("contact_fx", "energy")), len(on))
    return on[i0:i1]


def crane_run_signals(run, prefix="", nodes=()):
    """A coupled / rigid crane run (a ``SimulationResult``) as flat signals (the names of
    the retired ``CraneRun``: a state the model leaves out, e.g. ``delta`` of a rigid cable,
    reads zero; a rigid frame's node displacements and contact force read zero)."""
    nt = run.time.size
    zero = np.zeros(nt)
    s = {f"{prefix}time": run.time}
    for nm in _CRANE_NAMES:
        s[f"{prefix}{nm}"] = run[nm] if nm in run.state_names else zero
    s[f"{prefix}x_ddot"] = run["x_T_ddot"]
    s[f"{prefix}drive"] = run["f_drive"]
    # frame outputs "<node>_x/_y/_z" -> one signal "frame.<node>" of shape (nt, 3); others
    # (the MSD's "y") -> "frame.<name>"
    names = _frame_outputs(run)
    done = set()
    for nm in names:
        node, _, d = nm.rpartition("_")
        if node and d in ("x", "y", "z") and all(f"{node}_{a}" in names for a in "xyz"):
            if node not in done:
                done.add(node)
                s[f"{prefix}frame.{node}"] = np.column_stack([run[f"{node}_{a}"] for a in "xyz"])
        else:
            s[f"{prefix}frame.{nm}"] = run[nm]
    for node in ("cp",) + tuple(nodes):
        s.setdefault(f"{prefix}frame.{node}", np.zeros((nt, 3)))
    s[f"{prefix}contact_force"] = (np.column_stack([run[f"contact_f{a}"] for a in "xyz"])
                                   if "contact_fx" in run.output_names else np.zeros((nt, 3)))
    if "static_cp" in run.info:
        s[f"{prefix}static_cp"] = np.asarray(run.info["static_cp"], dtype=float)
    return s


def sim_result_signals(res, prefix=""):
    """A case-II moving-load result (a ``SimulationResult``) as flat signals."""
    xyz = lambda lab: np.column_stack([res[f"{lab}_{a}"] for a in "xyz"])  # noqa: E731
    s = {f"{prefix}time": res.time, f"{prefix}x_T": res["x_T"], f"{prefix}cp": xyz("cp"),
         f"{prefix}cp_static": xyz("cp_static")}
    for lab in res.info.get("nodes", ()):
        s[f"{prefix}node.{lab}"] = xyz(lab)
        s[f"{prefix}node_static.{lab}"] = xyz(f"{lab}_static")
    for k in ("x_T_dot", "x_T_ddot", "element", "on_beam"):
        s[f"{prefix}{k}"] = res[k]
    return s


def mode_signs(shapes):
    """+-1 per mode shape (column) that fixes its arbitrary eigensolver sign: the sign of its
    projection on a fixed generic vector over the DOFs. Modal coordinates are stored times
    this sign, so they do not depend on the sign the eigensolver happened to return."""
    shapes = np.asarray(shapes, dtype=float)
    w = np.random.default_rng(20240611).standard_normal(shapes.shape[0])
    return np.where(w @ shapes >= 0.0, 1.0, -1.0)


def plant_result_signals(plant, res, prefix=""):
    """A reduced-plant run (a ``SimulationResult`` of ``ReducedPlant.simulate``) as flat signals."""
    s = {f"{prefix}time": res.time, f"{prefix}inputs": res.inputs.T}
    X = res.states.T
    names = list(res.state_names)
    for nm in plant.crane_names:
        s[f"{prefix}{nm}"] = X[:, names.index(nm)]
        s[f"{prefix}{nm}_dot"] = X[:, names.index(nm + "_dot")]
    n = plant.n_modes
    if n:
        sign = mode_signs(plant.basis.shapes)
        s[f"{prefix}eta"] = X[:, [names.index(f"eta_{i + 1}") for i in range(n)]] * sign
        s[f"{prefix}eta_dot"] = X[:, [names.index(f"eta_{i + 1}_dot") for i in range(n)]] * sign
    on = list(res.output_names)
    for sig, grp in (("out.cp", ("cp_x", "cp_y", "cp_z")), ("out.trolley", ("u_T", "v_T", "w_T")),
                     ("out.payload", ("x_p", "y_p", "z_p"))):
        if all(g in on for g in grp):
            s[prefix + sig] = res.outputs.T[:, [on.index(g) for g in grp]]
    return s


# ----------------------------------------------------------------------------------------
# 1. shipped scenarios (short windows)
# ----------------------------------------------------------------------------------------
#: Scenarios recorded from the payload at rest, whose shipped files now start with the
#: Table 5.3 swing (issue 8, fidelity fix: the thesis' case III uses it): the golden run keeps
#: the recorded at-rest start, so the physics of the code stays checked.
AT_REST = ("case3_bangbang",)


def _crane_scenario(scenario, t_end, dt=None):
    import dataclasses

    from gantryctl.simulate import load_crane_scenario, run_crane_scenario

    scn = load_crane_scenario(scenario)
    if scenario in AT_REST:
        specs = tuple(dataclasses.replace(s_, kwargs={**s_.kwargs, "theta0": 0.0, "phi0": 0.0}) for s_ in scn.specs)
        scn = dataclasses.replace(scn, specs=specs)
    runs = run_crane_scenario(scn, t_end=t_end, dt=dt, progress=False)
    out = {}
    specs = {s_.label: s_ for s_ in scn.specs}
    for lab, run in runs.items():
        out.update(crane_run_signals(run, prefix=f"{lab}/", nodes=specs[lab].kwargs.get("nodes", ())))
    return out


def _case2_scenario(scenario, t_end, dt=None):
    from gantryctl.simulate import run_scenario

    runs = run_scenario(scenario, t_end=t_end, dt=dt, progress=False)
    out = {}
    for lab, res in runs.items():
        out.update(sim_result_signals(res, prefix=f"{lab}/"))
    return out


def _msd_scenario(scenario, t_end):
    from gantryctl.simulate import load_msd_scenario

    _, _, msd, kw = load_msd_scenario(scenario)
    kw["t_end"] = t_end
    return crane_run_signals(msd.run(**kw))


_CASE_I_III = ["case1_flexibility", "case1_cable_length", "case1_cable_stiffness", "case1_cross_section",
               "case1_damping", "case1_initial_swing", "case1_payload_mass",
               "case3_bangbang", "case3_harmonic", "case3_harmonic_coupled", "case3_flexibility",
               "case3_cable_length", "case3_cable_stiffness", "case3_cross_section", "case3_payload_mass"]
for _name in _CASE_I_III:
    # every run of the scenario (flexibility list or sweep), 1 s at the file's dt = 5 ms,
    # stored every 5th step (25 ms; sweeps every 10th, 50 ms)
    _every = 5 if _name in ("case1_flexibility", "case3_flexibility", "case3_bangbang", "case3_harmonic") else 10
    case(f"scenario_{_name}", every=_every, scenario=_name, t_end=1.0)(_crane_scenario)

# case II: the load must still be on the beam (ss_beam: L = 1 m at 0.75 m/s -> 1.33 s)
case("scenario_case2_beam", every=10, scenario="case2_beam", t_end=0.5)(_case2_scenario)
case("scenario_case2_frame", every=2, scenario="case2_frame", t_end=1.0)(_case2_scenario)
case("scenario_case2_portal", every=5, scenario="case2_portal", t_end=1.0)(_case2_scenario)
case("scenario_case2_mass_study", every=4, scenario="case2_mass_study", t_end=1.5)(_case2_scenario)
case("scenario_case2_velocity_study", every=4, scenario="case2_velocity_study", t_end=1.5)(_case2_scenario)

case("scenario_msd_pendulum", every=10, scenario="msd_pendulum", t_end=2.0)(_msd_scenario)
case("scenario_msd_pendulum_forced", every=10, scenario="msd_pendulum_forced", t_end=2.0)(_msd_scenario)


# ----------------------------------------------------------------------------------------
# 2. reduced nonlinear plant (modal basis of the thesis frame)
# ----------------------------------------------------------------------------------------
_PLANT_OUTPUTS = ("cp_x", "cp_y", "cp_z", "u_T", "v_T", "w_T", "x_p", "y_p", "z_p")


def _pulse(n, dt, force, t1):
    """Drive-force samples: +force over [0, t1), -force over [t1, 2 t1), then 0."""
    t = np.arange(n) * dt
    return np.where(t < t1, force, np.where(t < 2 * t1, -force, 0.0))


def _reduced(variant, n_modes, x_T, theta0_deg, phi0_deg, force, t1, t_end, dt):
    from gantryctl.io import load_model
    from gantryctl.linearize import load_crane_params
    from gantryctl.reduce import ReducedPlant, modal_basis

    crane = load_crane_params(variant=variant)
    basis = None if n_modes == 0 else modal_basis(load_model("thesis_frame").frame, n_modes)
    outputs = _PLANT_OUTPUTS if basis is not None else ("u_T", "v_T", "w_T", "x_p", "y_p", "z_p")
    plant = ReducedPlant(basis, crane, outputs=outputs)
    x0 = plant.rest_state(x_T)
    x0[plant.index("theta")] = math.radians(theta0_deg)
    x0[plant.index("phi")] = math.radians(phi0_deg)
    n = int(round(t_end / dt))
    U = _pulse(n, dt, force, t1)[None, :]  # input f_x [N]
    s = plant_result_signals(plant, plant.simulate(x0, U, dt=dt))
    if basis is not None:
        s["frequencies_hz"] = np.asarray(basis.frequencies_hz, dtype=float)
    return s


_RP = dict(x_T=6.0, theta0_deg=3.0, phi0_deg=2.0, force=400.0, t1=0.25, t_end=1.0, dt=0.005)
case("reduced_thesis_10modes", every=4, variant=None, n_modes=10, **_RP)(_reduced)
case("reduced_chapter6_10modes", every=4, variant="chapter6", n_modes=10, **_RP)(_reduced)
case("reduced_rigid_frame", every=4, variant=None, n_modes=0, **_RP)(_reduced)


# ----------------------------------------------------------------------------------------
# 3. case II on the simply supported beam, direct call
# ----------------------------------------------------------------------------------------
def _moving_load(load, mass, v, t_end, dt, damping):
    from gantryctl.io import load_model
    from gantryctl.loads import ConstantVelocity, weight_force
    from gantryctl.simulate import simulate_moving_load

    frame = load_model("ss_beam").frame
    kw = {"mass": mass} if load == "mass" else {"force": weight_force(mass)}
    res = simulate_moving_load(frame, ConstantVelocity(0.0, v), dt=dt, t_end=t_end, damping=damping,
                               progress=False, **kw)
    return sim_result_signals(res)


case("moving_force_ss_beam", every=10, load="force", mass=10.0, v=0.75, t_end=1.2, dt=2e-4, damping=0.0)(_moving_load)
case("moving_mass_ss_beam", every=10, load="mass", mass=10.0, v=0.75, t_end=1.2, dt=2e-4, damping=0.0)(_moving_load)
case("moving_mass_ss_beam_damped", every=10, load="mass", mass=20.0, v=1.5, t_end=0.6, dt=2e-4,
     damping=0.02)(_moving_load)


# ----------------------------------------------------------------------------------------
# 4. full-FE coupled and rigid runs, direct call of run_crane
# ----------------------------------------------------------------------------------------
def _run_crane(flexibility, coupling, force, t1, x0, theta0_deg, phi0_deg, t_end, dt, damping):
    from gantryctl.cases import run_crane
    from gantryctl.drives import BangBang
    from gantryctl.io import load_model
    from gantryctl.linearize import load_crane_params

    frame = load_model("thesis_frame").frame
    crane = load_crane_params()
    run = run_crane(frame, crane, drive=BangBang(force=force, t1=t1), x0=x0, theta0=math.radians(theta0_deg),
                    phi0=math.radians(phi0_deg), t_end=t_end, dt=dt, flexibility=flexibility, damping=damping,
                    coupling=coupling, progress=False)
    return crane_run_signals(run)


_RC = dict(force=500.0, t1=0.4, x0=4.0, theta0_deg=2.0, phi0_deg=1.0, t_end=1.0, dt=0.005, damping=0.0)
case("run_crane_full_bangbang", every=4, flexibility="full", coupling="corrected", **_RC)(_run_crane)
case("run_crane_rigid_bangbang", every=4, flexibility="rigid", coupling="corrected", **_RC)(_run_crane)
case("run_crane_full_thesis_coupling", every=4, flexibility="full", coupling="thesis", **_RC)(_run_crane)
case("run_crane_full_iterated_damped", every=4, flexibility="full", coupling="iterated",
     **{**_RC, "damping": 0.005})(_run_crane)


# ----------------------------------------------------------------------------------------
# writing
# ----------------------------------------------------------------------------------------
def _git_commit():
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except Exception:  # noqa: BLE001
        return "unknown"


def write(c: Case):
    """Run ``c`` and write ``tests/golden/<name>.npz``."""
    sig = evaluate(c)
    bad = [k for k in sig if k.startswith("_")]
    if bad:
        raise ValueError(f"signal names may not start with '_': {bad}")
    meta = {"case": c.name, "params": c.params, "every": c.every, "doc": c.doc,
            "shapes": {k: list(v.shape) for k, v in sig.items()},
            "git_commit": _git_commit(), "numpy": np.__version__}
    path = HERE / f"{c.name}.npz"
    np.savez_compressed(path, _names=np.array(list(sig), dtype=str),
                        _meta=np.array([json.dumps(meta, sort_keys=True)], dtype=str), **sig)
    return path


def read(path):
    """``(meta, {signal: array})`` of a golden file."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["_meta"][0]))
        names = [str(n) for n in z["_names"]]
        return meta, {n: z[n] for n in names}


def main(argv=None):
    import time

    names = list(argv if argv is not None else sys.argv[1:]) or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise SystemExit(f"unknown case(s): {unknown}; known: {list(CASES)}")
    total = 0
    for n in names:
        t0 = time.perf_counter()
        p = write(CASES[n])
        total += p.stat().st_size
        print(f"{n:40s} {p.stat().st_size / 1024:7.1f} KB  {time.perf_counter() - t0:6.2f} s")
    print(f"total {total / 1024:.1f} KB")


if __name__ == "__main__":
    main()
