"""Time simulation of load case II and the scenario files of every case.

Case II (thesis Sec. 4.4 and 5.5): a trolley with a stationary payload crosses the top
beam along a prescribed trajectory, either as a **moving force** (its weight, no inertia)
or as a **moving mass** (the moving finite element of Sec. 2.3.2, derived in
:mod:`gantryctl.loads`). The frame is integrated by Newmark-beta with the constant part
factored once and the moving element applied as a low-rank update
(:mod:`gantryctl.newmark`).

The case-II code is kept in its own functions (``_case2_*`` and
:func:`simulate_moving_load`); it returns the one result type
:class:`~gantryctl.result.SimulationResult` with the signal names of
:func:`moving_load_output_names` (``cp_x, cp_y, cp_z`` as from every simulator). Scenario files (``models/case2_*.toml``) are read by :func:`load_scenario` and run by
:func:`run_scenario`.
"""

from __future__ import annotations

import math
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from .errors import GantryError, check_nonnegative, check_positive
from .guards import check_run_size, check_static_sag
from .fe.assemble import FEModel, assemble
from .io import Model, load_model, models_dir, read_toml
from .loads import (STANDARD_GRAVITY, TopBeam, Trajectory, moving_mass_factors,
                    trajectory_from_dict, weight_force)
from .newmark import MovingChunk, NewmarkConstants, NewmarkSolver, rayleigh_damping
from .params import DOF_NAMES, Frame
from .result import SimulationResult


__all__ = [
    "moving_load_output_names",
    "simulate_moving_load",
    "Case2Spec",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "run_scenario",
    "save_results",
]

_XYZ = ("x", "y", "z")


# --------------------------------------------------------------------------------------
# result: case II in the one result type
# --------------------------------------------------------------------------------------
def moving_load_output_names(node_labels=()):
    """The output names of a case-II result (:func:`simulate_moving_load`).

    ``x_T, x_T_dot, x_T_ddot`` [m, m/s, m/s^2] (the prescribed trolley motion);
    ``cp_x, cp_y, cp_z`` [m] (c_p's displacement, as every simulator names it) and
    ``cp_static_x, cp_static_y, cp_static_z`` [m] (its static displacement under the load at
    the same place); ``<label>_x, _y, _z`` and ``<label>_static_x, ...`` of each further
    node; ``element`` (top-beam element under the load) and ``on_beam`` (1 while the load
    is on the beam, 0 after it has left).

    Parameters
    ----------
    node_labels : sequence of str, optional
        Further output nodes.

    Returns
    -------
    tuple of str
    """
    names = ["x_T", "x_T_dot", "x_T_ddot"]
    for lab in ("cp",) + tuple(str(n) for n in node_labels):
        names += [f"{lab}_{d}" for d in _XYZ] + [f"{lab}_static_{d}" for d in _XYZ]
    return tuple(names + ["element", "on_beam"])


def save_results(path, results, info=None):
    """Save several results in one ``.npz``: :func:`gantryctl.result.save_runs` (read back
    with :func:`gantryctl.result.load_runs`, or one run with
    ``SimulationResult.load(path, prefix="label/")``).

    Parameters
    ----------
    path : str or Path
        Output file, ending in ``.npz``.
    results : dict of str -> SimulationResult
        The runs, by label.
    info : dict, optional
        File-level provenance (JSON-ready).

    Returns
    -------
    Path
    """
    from .result import save_runs

    return save_runs(path, results, info)  # atomic: an interrupted write keeps the previous file


# --------------------------------------------------------------------------------------
# case II: moving force / moving mass
# --------------------------------------------------------------------------------------
def _frame_of(frame_or_model):
    if isinstance(frame_or_model, Model):
        return frame_or_model.frame
    if isinstance(frame_or_model, Frame):
        return frame_or_model
    if isinstance(frame_or_model, FEModel):
        return frame_or_model.frame
    if isinstance(frame_or_model, (str, Path)):
        return load_model(frame_or_model).frame
    raise GantryError("need a frame", field="frame", value=type(frame_or_model).__name__,
                      expected="a Frame, a Model, an FEModel or a model file name")


def _case2_load(mass, force, g):
    """Validate the load: returns (kind, mass or None, static force [N] (3,))."""
    if (mass is None) == (force is None):
        raise GantryError("give exactly one of mass (moving mass) or force (moving force)", field="load",
                          value={"mass": mass, "force": force}, expected="mass=... [kg] or force=[Fx, Fy, Fz] [N]")
    if mass is not None:
        m = check_positive("mass", mass, unit="kg")
        return "mass", m, weight_force(m, g)
    P = np.asarray(force, dtype=float)
    if P.shape != (3,) or not np.all(np.isfinite(P)):
        raise GantryError("force must be 3 finite components", field="force", value=np.asarray(force).tolist(),
                          expected="[Fx, Fy, Fz] in N (global axes, gravity is -y)")
    return "force", None, P


def _case2_outputs(model: FEModel, nodes):
    """Output DOFs: c_p x, y, z, then 3 translations per requested node (free indices)."""
    fr = model.frame
    labels = tuple(str(n) for n in nodes)
    idx = [fr.cp_node] + [fr.node_index(lab) for lab in labels]
    gdofs = np.array([6 * i + d for i in idx for d in range(3)])
    return labels, model.free_index(gdofs)


def _case2_moving_dofs(model: FEModel, top: TopBeam):
    return model.free_index(model.element_dofs[top.elements])


def _case2_schedule(top: TopBeam, trajectory: Trajectory, dt, t0, kind, mass, P_static, g, t_off=math.inf):
    """``schedule(k0, k1)`` for the Newmark solver: loads and blocks at levels k0..k1-1.

    From ``t_off`` on (the load has left the beam) the frame vibrates freely: no load, no
    moving mass (the blocks sit, zero, on the end element)."""
    e_y = np.array([0.0, 1.0, 0.0])

    def schedule(k0, k1):
        t = t0 + dt * np.arange(k0, k1)
        x, xd, xdd = trajectory(t)
        on = (t < t_off).astype(float)
        x = np.where(on > 0, x, np.clip(x, 0.0, top.length))
        k, Ng, dNg, ddNg = top.shape_functions(x, t)
        if kind == "force":
            f = np.einsum("nij,i->nj", Ng, P_static) * on[:, None]
            return MovingChunk(elem=k, f=f)
        # external load of the moving mass: weight and the trolley's own acceleration
        # along the beam (Eq. 57a): P = -m g e_y - m x_ddot e
        P = -mass * g * e_y[None, :] - mass * xdd[:, None] * top.direction[None, :]
        f = np.einsum("nij,ni->nj", Ng, P) * on[:, None]
        U, Vm, Vc, Vk = moving_mass_factors(Ng, dNg, ddNg, mass, xd, xdd)
        return MovingChunk(elem=k, f=f, U=U, Vm=Vm * on[:, None, None], Vc=Vc * on[:, None, None],
                           Vk=Vk * on[:, None, None])

    return schedule


def _case2_static(model: FEModel, top: TopBeam, lu, x, t, P, out_free, chunk=4096):
    """Static displacement at the output DOFs for the force ``P`` at each position."""
    n = model.n_free
    nout = out_free.size
    E = np.zeros((n, nout))
    ok = out_free >= 0
    E[out_free[ok], np.flatnonzero(ok)] = 1.0
    Gs = np.zeros((n + 1, nout))
    Gs[:n] = lu.solve(E)  # K symmetric: columns are the influence rows of the outputs
    md = _case2_moving_dofs(model, top)
    gidx = np.where(md >= 0, md, n)
    res = np.empty((x.size, nout))
    for s in range(0, x.size, chunk):
        k, Ng, _, _ = top.shape_functions(x[s:s + chunk], t[s:s + chunk])
        f = np.einsum("nij,i->nj", Ng, P)
        res[s:s + chunk] = np.einsum("nj,njo->no", f, Gs[gidx[k]])
    return res


def _progress_bar(progress, n_steps, n_free, label):
    """A tqdm updater, or None. ``progress=None`` shows it only for long runs on a TTY."""
    if progress is False:
        return None, None
    long_run = n_steps * max(n_free, 1) > 2.0e7
    if progress is None and not long_run:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=n_steps, unit="step", desc=label or "simulate", disable=None if progress is None else False,
               file=sys.stderr, leave=False)
    state = {"done": 0}

    def update(k):
        bar.update(k - state["done"])
        state["done"] = k

    return update, bar


def simulate_moving_load(frame_or_model, trajectory: Trajectory, *, mass=None, force=None, dt, t_end=None,
                         damping=0.0, rayleigh=None, method="woodbury", beta=0.25, gamma=0.5, nodes=(),
                         g=STANDARD_GRAVITY, initial="rest", solver="auto", progress=None, store_states=False,
                         label=""):
    """Load case II: a moving force or a moving mass crossing the top beam.

    Parameters
    ----------
    frame_or_model : Frame, Model, FEModel or str
        The frame (a model file name is loaded).
    trajectory : Trajectory
        Trolley motion ``x_T(t)`` along the top beam [m] from its left end.
    mass : float, optional
        Moving mass [kg] (moving finite element, inertia included).
    force : array_like, shape (3,), optional
        Moving force [N] in global x, y, z (no inertia; the thesis' moving force is the
        weight ``[0, -m g, 0]``, see :func:`gantryctl.loads.weight_force`).
    dt : float
        Time step [s].
    t_end : float, optional
        End time [s] (>= dt); by default the time the trolley reaches the far beam end
        (constant-velocity trajectories only).
    damping : float
        Rayleigh damping ratio [-] at the frame's two lowest modes (0: undamped).
    rayleigh : (float, float), optional
        Explicit Rayleigh coefficients ``(alpha [1/s], beta [s])``, overriding ``damping``.
    method : {"woodbury", "refactor"}
        Low-rank update of the once-factored matrix (fast), or assemble and factor every
        step (reference). Identical for a moving force up to round-off.
    beta, gamma : float
        Newmark parameters [-].
    nodes : sequence of str
        Labels of further nodes to record (x, y, z translations).
    g : float
        Gravitational acceleration [m/s^2] (acts along -y).
    initial : {"rest", "static"}
        Start undeformed at rest, or at rest in the static deflection under the load at
        ``x_T(0)``; the initial acceleration follows from equilibrium (Eq. 61).
    solver : {"auto", "dense", "splu"}
        Factorization of the constant effective matrix (see :class:`NewmarkSolver`).
    progress : bool, optional
        Show a tqdm progress bar; by default only for long runs.
    store_states : bool
        Keep every free-DOF displacement vector in ``result.states``.
    label : str
        Name of the run.

    Returns
    -------
    SimulationResult
        No crane states (``states`` holds the free-DOF displacements ``<node>_<dof>``
        [m, rad] only with ``store_states``), no inputs (the load is prescribed), the
        outputs of :func:`moving_load_output_names`; ``info`` holds ``case``
        (``"II-force"`` / ``"II-mass"``), ``label`` and the run's settings.

    Raises
    ------
    GantryError
        Bad input: naming the field (trajectory leaving the beam: where and when).
    SimulationError
        A non-finite state, naming the time and the DOFs.
    """
    frame = _frame_of(frame_or_model)
    if not isinstance(trajectory, Trajectory):
        raise GantryError("need a trajectory", field="trajectory", value=type(trajectory).__name__,
                          expected="ConstantVelocity, Trapezoidal or Sampled")
    g = check_positive("g", g, unit="m/s^2")
    kind, m, P = _case2_load(mass, force, g)
    dt = check_positive("dt", dt, unit="s")
    model = frame_or_model if isinstance(frame_or_model, FEModel) else assemble(frame)
    top = TopBeam(frame, model.R)
    x_start = float(np.asarray(trajectory.position(np.array([0.0])))[0])
    if not (math.isfinite(x_start) and -1e-9 * top.length <= x_start <= top.length * (1 + 1e-9)):
        raise GantryError("the trolley starts off the top beam", field="trajectory.x0", value=x_start,
                          expected=f"0 <= x0 <= {top.length:g} m along the top beam")
    t_end = _case2_end_time(trajectory, top, t_end, dt)
    _check_dt_resolves_frame(model, dt)
    if t_end < dt * (1.0 - 1e-12):
        raise GantryError("end time shorter than one step", field="t_end", value=t_end,
                          expected=f">= dt = {dt:g} s")
    if method not in ("woodbury", "refactor"):
        raise GantryError("unknown integration method", field="method", value=method, expected="woodbury or refactor")
    check_run_size(t_end, dt, 6 * (len(tuple(nodes)) + 1) + 12 + (model.n_free if store_states else 0))
    if initial not in ("rest", "static"):
        raise GantryError("unknown initial condition", field="initial", value=initial, expected="rest or static")
    ns = int(math.floor(t_end / dt + 1e-9))
    t = dt * np.arange(ns + 1)
    x, xd, xdd, t_off, on, x_on, kel = _case2_path(trajectory, top, t)
    alpha, bcoef, omegas, zeta = _case2_damping(model, damping, rayleigh)
    consts = NewmarkConstants(dt, beta, gamma)
    M, K = model.Mff, model.Kff
    C = alpha * M + bcoef * K
    names = [f"{frame.node_labels[d // 6]} {DOF_NAMES[d % 6]}" for d in model.free]
    t_wall = _time.perf_counter()
    nsolver = NewmarkSolver(M, C, K, consts, _case2_moving_dofs(model, top), solver=solver, dof_names=names)
    labels, out_free = _case2_outputs(model, nodes)
    lu_K = spla.splu(K.tocsc())
    q0 = None
    if initial == "static":
        q0 = _static_vector(model, top, lu_K, x[0], t[0], P)
    schedule = _case2_schedule(top, trajectory, dt, 0.0, kind, m, P, g, t_off)
    update, bar = _progress_bar(progress, ns, model.n_free, label)
    try:
        run = nsolver.run(ns, schedule, q0=q0, out_dofs=out_free, method=method, progress=update,
                          store_states=store_states)
    finally:
        if bar is not None:
            bar.close()
    seconds = _time.perf_counter() - t_wall
    static = _case2_static(model, top, lu_K, x_on, t, P, out_free) * on[:, None]
    k = len(labels)
    out = run.out.reshape(ns + 1, k + 1, 3)
    st = static.reshape(ns + 1, k + 1, 3)
    meta = {
        "frame": frame.name, "n_free": int(model.n_free), "load": kind, "mass": m,
        "force": P.tolist() if kind == "force" else None, "static_force": P.tolist(), "g": g,
        "trajectory": trajectory.to_dict(), "dt": dt, "t_end": float(t[-1]), "n_steps": ns,
        "beta": consts.beta, "gamma": consts.gamma, "damping_ratio": zeta, "rayleigh_alpha": alpha,
        "rayleigh_beta": bcoef, "rayleigh_omegas": list(omegas), "method": method, "solver": nsolver.solver,
        "initial": initial, "seconds": seconds, "cp_node": frame.node_labels[frame.cp_node],
        "exit_time": None if math.isinf(t_off) else t_off,
    }
    cols = [x, xd, xdd]
    for j in range(k + 1):
        cols += [out[:, j, i] for i in range(3)] + [st[:, j, i] for i in range(3)]
    cols += [kel.astype(float), on.astype(float)]
    info = {"simulator": "moving-load", "case": f"II-{kind}", "label": label or kind, "nodes": list(labels), **meta}
    if store_states:
        snames = tuple(f"{frame.node_labels[d // 6]}_{DOF_NAMES[d % 6]}" for d in model.free)
        states = np.asarray(run.states).T
    else:
        snames, states = (), np.zeros((0, t.size))
    return SimulationResult(t, states, np.array(cols), np.zeros((0, t.size)), snames,
                            moving_load_output_names(labels), (), info)


def _case2_end_time(trajectory, top, t_end, dt):
    """The run's end [s]: given, or the beam exit of a constant-velocity trajectory."""
    if t_end is None:
        te = trajectory.exit_time(top.length)
        if te is None:
            raise GantryError("t_end is needed for this trajectory", field="t_end",
                              expected="an end time [s] (only constant-velocity runs default to the beam exit)")
        if te <= 0.0:
            v = getattr(trajectory, "v", None)
            raise GantryError("the trolley starts at a beam end moving off the beam: it leaves at once",
                              field="trajectory.v", value=v,
                              expected="a speed towards the beam (v > 0 from the left end, v < 0 from the right)")
        t_end = te
    try:
        t_end = float(t_end)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field="t_end", value=t_end, expected=f">= dt = {dt:g} s") from None
    if not math.isfinite(t_end) or t_end <= 0.0:
        raise GantryError("end time must be finite and > 0", field="t_end", value=t_end, expected="> 0 s")
    return t_end


def _case2_path(trajectory, top, t):
    """The trolley path on the time grid, checked finite, and where the load is on the beam.

    Returns ``x, xd, xdd`` [m, m/s, m/s^2], the exit time ``t_off`` [s] (inf: never), the
    mask ``on`` of steps with the load on the beam, the positions clipped to the beam and
    the element under the load at each step.
    """
    # the whole trajectory is checked before integrating: fail early, say where and when
    x, xd, xdd = trajectory(t)
    for name, arr in (("x_T", x), ("x_T_dot", xd), ("x_T_ddot", xdd)):
        if not np.all(np.isfinite(arr)):
            i = int(np.argmax(~np.isfinite(arr)))
            raise GantryError(f"trajectory gives a non-finite {name} at t = {t[i]:.6g} s", field="trajectory",
                              value=float(arr[i]), expected="finite values")
    # a load that leaves the beam before t_end: the frame's free vibration is recorded after
    tol = 1e-9 * top.length
    off = np.flatnonzero((x < -tol) | (x > top.length + tol))
    t_off = math.inf
    if off.size:
        i_off = int(off[0])
        t_off = float(t[i_off])
        if not np.all(np.isfinite(t)) or i_off == 0:
            raise GantryError("the trolley starts off the top beam", field="trajectory.x0", value=float(x[0]),
                              expected=f"0 <= x0 <= {top.length:g} m along the top beam")
    on = t < t_off
    x_on = np.where(on, x, np.clip(x, 0.0, top.length))
    kel, _ = top.locate(x_on, t)
    return x, xd, xdd, t_off, on, x_on, kel


def _case2_damping(model, damping, rayleigh):
    """Rayleigh coefficients ``(alpha [1/s], beta [s])``, the fitted modes' omegas and zeta."""
    if rayleigh is not None:
        try:
            alpha, bcoef = (float(v) for v in rayleigh)
        except (TypeError, ValueError):
            raise GantryError("Rayleigh coefficients are two numbers", field="rayleigh", value=rayleigh,
                              expected="(alpha [1/s], beta [s])") from None
        if not (math.isfinite(alpha) and math.isfinite(bcoef)) or alpha < 0 or bcoef < 0:
            raise GantryError("Rayleigh coefficients must be finite and >= 0", field="rayleigh",
                              value=rayleigh, expected="(alpha >= 0 [1/s], beta >= 0 [s])")
        omegas, zeta = (), None
    else:
        alpha, bcoef, omegas = rayleigh_damping(model, damping)
        zeta = float(damping)
    return alpha, bcoef, omegas, zeta


#: Fewest time steps per period of the frame's first mode [-]: a coarser step does not
#: resolve the response (Newmark stays stable, the answer is wrong).
MIN_STEPS_PER_PERIOD = 4


def _check_dt_resolves_frame(model, dt, field="dt"):
    """Refuse a time step that does not resolve the frame's first mode."""
    from .fe.assemble import modal_analysis

    f1 = float(modal_analysis(model, 1, check=False).frequencies_hz[0])
    if f1 > 0 and dt > 1.0 / (MIN_STEPS_PER_PERIOD * f1):
        raise GantryError(f"time step too coarse for the frame's first mode ({f1:.4g} Hz, period "
                          f"{1 / f1:.4g} s)", field=field, value=dt,
                          expected=f"dt <= {1 / (MIN_STEPS_PER_PERIOD * f1):.4g} s (>= {MIN_STEPS_PER_PERIOD} "
                                   "steps per period; 20 or more for accuracy)")


def _static_vector(model, top, lu_K, x0, t0, P):
    k, Ng, _, _ = top.shape_functions(np.array([x0]), np.array([t0]))
    f = Ng[0].T @ P
    F = np.zeros(model.n_dofs)
    F[model.element_dofs[top.elements[k[0]]]] += f
    return lu_K.solve(F[model.free])


# --------------------------------------------------------------------------------------
# scenarios
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case2Spec:
    """One run of a case-II scenario.

    Attributes
    ----------
    label : str
        Name of the run.
    load : str
        ``"force"`` or ``"mass"``.
    mass : float
        Trolley mass [kg] (the force model uses its weight unless ``force`` is given).
    force : tuple of float or None
        Explicit moving force [N] (global x, y, z).
    trajectory : Trajectory
        Trolley motion.
    """

    label: str
    load: str
    mass: float
    force: tuple | None
    trajectory: Trajectory


@dataclass(frozen=True, eq=False)
class Scenario:
    """A case-II scenario file: a frame reference and the runs to do on it.

    Attributes
    ----------
    name, description, source : str
        From the file.
    frame_model : Model
        The referenced frame model.
    runs : tuple of Case2Spec
        Every combination of load model, mass and trajectory.
    dt : float
        Time step [s].
    t_end : float or None
        End time [s] (None: the beam exit of a constant-velocity run).
    damping : float
        Rayleigh damping ratio [-].
    settings : dict
        method, beta, gamma, nodes, g, initial, solver.
    """

    name: str
    description: str
    source: str
    frame_model: Model
    runs: tuple
    dt: float
    t_end: float | None
    damping: float
    settings: dict


_SCENARIO_KEYS = {"name", "description", "case", "frame", "loads", "mass", "force", "dt", "t_end", "damping",
                  "method", "beta", "gamma", "nodes", "g", "initial", "solver", "trajectory", "trajectories",
                  "notes"}


def _read_toml(path):
    return read_toml(path, kind="scenario")


def _frame_model(s, base):
    """The frame model a ``[scenario]`` table names (relative to the scenario's folder first)."""
    ref = s.get("frame")
    if not isinstance(ref, str):
        raise GantryError("the scenario must name its frame model", field="scenario.frame", value=ref,
                          expected='a model file or shipped model name, e.g. "thesis_frame"')
    cand = Path(ref)
    if base is not None and not cand.is_absolute():
        for q in (Path(base) / ref, Path(base) / f"{ref}.toml"):
            if q.exists():
                cand = q
                break
    return load_model(cand)


@dataclass(frozen=True)
class CraneScenario:
    """A case I or III scenario file: the frame and the crane runs to do on it.

    Attributes
    ----------
    name, description, source, case : str
        From the file.
    frame_model : Model
        The referenced frame model.
    specs : tuple of CraneRunSpec
        One per flexibility / swept value (see :func:`gantryctl.cases.parse_crane_scenario`).
    """

    name: str
    description: str
    source: str
    case: str
    frame_model: Model
    specs: tuple


#: The load cases a scenario file can declare.
SCENARIO_CASES = ("I", "II", "III", "MSD")


def scenario_case(path):
    """The load case ("I", "II", "III" or "MSD") a scenario file declares (default II).

    Parameters
    ----------
    path : str or Path
        Scenario file or shipped name.

    Returns
    -------
    str

    Raises
    ------
    GantryError
        For a missing ``[scenario]`` table, an unknown case, or a missing case in a file
        that has case I/III/MSD keys.
    """
    data, p = _read_toml(path)
    s = data.get("scenario")
    if not isinstance(s, dict):
        raise GantryError("missing [scenario] table", field="scenario", expected="a [scenario] table",
                          source=str(p))
    if "case" not in s:
        crane_keys = sorted(set(s) & {"crane", "initial", "drive", "flexibility", "coupling", "sweep", "msd"})
        if crane_keys:  # a case I/III or MSD file without its case: do not read it as case II
            raise GantryError("missing required key (this file has " + ", ".join(crane_keys) + ", so it is not "
                              "a case II scenario, the default)", field="scenario.case", source=str(p),
                              expected='case = "I", "III" or "MSD"')
        return "II"
    case = s["case"]
    if case not in SCENARIO_CASES:
        raise GantryError("unknown load case", field="scenario.case", value=case, source=str(p),
                          expected=", ".join(f'"{c}"' for c in SCENARIO_CASES))
    return case


def load_crane_scenario(path) -> CraneScenario:
    """Read a case I / III scenario file (see ``docs/scenarios.md``).

    Parameters
    ----------
    path : str or Path
        The file, or the name of a shipped scenario (``"case1_flexibility"``).

    Returns
    -------
    CraneScenario
    """
    from .crane_scenarios import parse_crane_scenario

    data, p = _read_toml(path)
    try:
        if "scenario" not in data:
            raise GantryError("missing [scenario] table", field="scenario", expected="a [scenario] table")
        s = data["scenario"]
        specs = parse_crane_scenario(s, _frame_model(s, p.parent), source=str(p))
        return CraneScenario(s.get("name") or p.stem, s.get("description", ""), str(p), s.get("case"),
                             _frame_model(s, p.parent), tuple(specs))
    except GantryError as exc:
        raise exc.with_source(str(p)) from None


def run_crane_scenario(scn: CraneScenario, *, progress=None, dt=None, t_end=None, only=None):
    """Run a case I / III scenario; returns ``{label: SimulationResult}`` in file order.

    Parameters
    ----------
    scn : CraneScenario
        From :func:`load_crane_scenario`.
    progress : bool, optional
        Progress bars of the runs.
    dt, t_end : float, optional
        Override the file's time step and duration [s].
    only : sequence of str, optional
        Labels of the runs to do.
    """
    from .cases import run_crane

    labels = [sp_.label for sp_ in scn.specs]
    if only:
        bad = [o for o in only if o not in labels]
        if bad:
            raise GantryError("unknown run label", field="only", value=bad[0], expected=", ".join(labels))
    out = {}
    for sp_ in scn.specs:
        if only and sp_.label not in only:
            continue
        kw = dict(sp_.kwargs)
        if dt is not None:
            kw["dt"] = dt
        if t_end is not None:
            kw["t_end"] = t_end
        try:
            out[sp_.label] = run_crane(sp_.frame, sp_.crane, progress=progress, **kw)
        except GantryError as exc:
            raise _in_scenario(exc, scn, sp_.label, dt=dt, t_end=t_end) from None
    return out


def _number(name, v):
    """A finite number from a scenario file (bools and strings refused)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise GantryError("must be a finite number", field=name, value=v, expected="a number")
    return float(v)


def load_msd_scenario(path):
    """Read a Sec. 5.3 MSD-pendulum scenario (``case = "MSD"``).

    Parameters
    ----------
    path : str or Path
        The file or a shipped name (``"msd_pendulum"``).

    Returns
    -------
    tuple
        ``(name, source, MSDPendulum, run keyword arguments)``.
    """
    from .cases import MSDPendulum

    data, p = _read_toml(path)
    try:
        s = data.get("scenario", {})
        if not isinstance(s, dict):
            raise GantryError("missing [scenario] table", field="scenario", value=s, expected="a [scenario] table")
        allowed = {"name", "description", "case", "dt", "t_end", "theta0_deg", "y0", "msd", "force", "coupling", "notes"}
        bad = sorted(set(s) - allowed)
        if bad:
            raise GantryError("unknown key(s): " + ", ".join(bad), field=f"scenario.{bad[0]}",
                              expected="one of " + ", ".join(sorted(allowed)))
        m = s.get("msd")
        if not isinstance(m, dict):
            raise GantryError("missing MSD table", field="scenario.msd", expected="M, C, K, m, l")
        bad = sorted(set(m) - {"M", "C", "K", "m", "l", "g"})
        if bad:
            raise GantryError("unknown key(s): " + ", ".join(bad), field=f"scenario.msd.{bad[0]}",
                              expected="M, C, K, m, l, g")
        for key in ("M", "C", "K", "m", "l"):
            if key not in m:
                raise GantryError("missing required key", field=f"scenario.msd.{key}", expected="a number")
        sys_ = MSDPendulum(**{k: _number(f"scenario.msd.{k}", v) for k, v in m.items()})
        theta0 = _number("scenario.theta0_deg", s.get("theta0_deg", 0.0))
        if not abs(theta0) < 90.0:
            raise GantryError("initial swing out of range", field="scenario.theta0_deg", value=theta0,
                              expected="|theta0_deg| < 90")
        kw = {"theta0": math.radians(theta0), "y0": _number("scenario.y0", s.get("y0", 0.0)),
              "t_end": check_positive("scenario.t_end", s.get("t_end"), unit="s"),
              "dt": check_positive("scenario.dt", s.get("dt", 0.001), unit="s"),
              "coupling": s.get("coupling", "corrected")}
        f = s.get("force")
        if f is not None:
            if not isinstance(f, dict):
                raise GantryError("must be a table", field="scenario.force", value=f,
                                  expected="[scenario.force] with amplitude [N] and frequency_hz [Hz]")
            bad = sorted(set(f) - {"amplitude", "frequency_hz"})
            if bad:
                raise GantryError("unknown key(s): " + ", ".join(bad), field=f"scenario.force.{bad[0]}",
                                  expected="amplitude, frequency_hz")
            amp = _number("scenario.force.amplitude", f.get("amplitude", 0.0))
            w = 2 * math.pi * check_positive("scenario.force.frequency_hz", f.get("frequency_hz"), unit="Hz")
            kw["force"] = lambda t, a=amp, w=w: a * math.sin(w * t)  # noqa: E731
        return s.get("name", p.stem), str(p), sys_, kw
    except GantryError as exc:
        raise exc.with_source(str(p)) from None


def load_scenario(path) -> Scenario:
    """Read a case-II scenario file (``[scenario]`` with ``frame = "<model>"``).

    Parameters
    ----------
    path : str or Path
        The file, or the name of a shipped scenario (``"case2_beam"``).

    Returns
    -------
    Scenario

    Raises
    ------
    GantryError
        Naming the file and the field.
    """
    data, p = _read_toml(path)
    try:
        return parse_scenario(data, source=str(p), base=p.parent)
    except GantryError as exc:
        raise exc.with_source(str(p)) from None


def parse_scenario(data, source="<dict>", base=None) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML (see :func:`load_scenario`).

    Parameters
    ----------
    data : dict
        Parsed file with a ``[scenario]`` table.
    source : str
        Where it came from, for messages.
    base : str or Path, optional
        Folder against which a relative ``frame`` reference is resolved first.

    Returns
    -------
    Scenario
    """
    # each step raises on its own fields; their order is the order the errors are reported in
    s = _scenario_table(data)
    name = s.get("name") or Path(source).stem
    frame_model = _frame_model(s, base)
    loads = _scenario_loads(s)
    masses = _scenario_masses(s)
    force = _scenario_force(s)
    trajs = _scenario_trajectories(s)
    dt, t_end, damping = _scenario_timing(s)
    runs = _scenario_runs(loads, masses, force, trajs)
    g = check_positive("scenario.g", s.get("g", STANDARD_GRAVITY), unit="m/s^2")
    heaviest = max(max(masses) * g, float(np.linalg.norm(force)) if force is not None else 0.0)
    check_static_sag(frame_model.frame, heaviest, field="scenario.mass" if force is None else "scenario.force")
    settings = _scenario_settings(s, frame_model.frame)
    return Scenario(name=name, description=s.get("description", ""), source=source, frame_model=frame_model,
                    runs=tuple(runs), dt=dt, t_end=t_end, damping=damping, settings=settings)


def _scenario_table(data):
    """The ``[scenario]`` table of a case-II file, with its keys and case checked.

    Parameters
    ----------
    data : dict
        Parsed file.

    Returns
    -------
    dict
        ``data["scenario"]``.
    """
    if not isinstance(data, dict) or not isinstance(data.get("scenario"), dict):
        raise GantryError("missing [scenario] table", field="scenario", expected="a [scenario] table")
    s = data["scenario"]
    unknown = sorted(set(s) - _SCENARIO_KEYS)
    if unknown:
        raise GantryError("unknown key(s): " + ", ".join(unknown), field=f"scenario.{unknown[0]}", value=unknown[0],
                          expected="one of " + ", ".join(sorted(_SCENARIO_KEYS)))
    case = s.get("case", "II")
    if case != "II":
        raise GantryError("only load case II scenarios are handled here", field="scenario.case", value=case,
                          expected="II")
    return s


def _scenario_loads(s):
    """The load models ``scenario.loads`` names (default ``["mass"]``).

    Parameters
    ----------
    s : dict
        The ``[scenario]`` table.

    Returns
    -------
    list of str
        Each ``"force"`` or ``"mass"``.
    """
    loads = s.get("loads", ["mass"])
    loads = [loads] if isinstance(loads, str) else loads
    if not isinstance(loads, list) or not loads:
        raise GantryError("must name at least one load model", field="scenario.loads", value=loads,
                          expected='"force", "mass" or a non-empty list of them')
    for ld in loads:
        if ld not in ("force", "mass"):
            raise GantryError("unknown load model", field="scenario.loads", value=ld, expected='"force" or "mass"')
    return loads


def _scenario_masses(s):
    """The trolley masses ``scenario.mass`` gives (one number or a list).

    Parameters
    ----------
    s : dict
        The ``[scenario]`` table.

    Returns
    -------
    list of float
        Masses [kg], each > 0.
    """
    masses = s.get("mass")
    if masses is None:
        raise GantryError("missing required key", field="scenario.mass", expected="trolley mass [kg] (or a list)")
    masses = list(masses) if isinstance(masses, list) else [masses]
    if not masses:
        raise GantryError("must give at least one mass", field="scenario.mass", value=[],
                          expected="trolley mass [kg] (or a non-empty list)")
    for mv in masses:
        if isinstance(mv, (bool, str)):
            raise GantryError("must be a number", field="scenario.mass", value=mv, expected="> 0 kg")
    return [check_positive("scenario.mass", mv, unit="kg") for mv in masses]


def _scenario_force(s):
    """The explicit moving force ``scenario.force``, if given.

    Parameters
    ----------
    s : dict
        The ``[scenario]`` table.

    Returns
    -------
    tuple of 3 float or None
        ``(Fx, Fy, Fz)`` [N] in global axes.
    """
    force = s.get("force")
    if force is None:
        return None
    try:
        fa = np.asarray(force, dtype=float) if not isinstance(force, (str, bool, dict)) else np.zeros(0)
    except (TypeError, ValueError):
        fa = np.zeros(0)
    if fa.shape != (3,) or not np.all(np.isfinite(fa)):
        raise GantryError("force must be 3 finite components", field="scenario.force", value=force,
                          expected="[Fx, Fy, Fz] in N")
    return tuple(float(v) for v in fa)


def _scenario_trajectories(s):
    """The trolley trajectories: ``[scenario.trajectory]`` or ``[[scenario.trajectories]]``.

    Parameters
    ----------
    s : dict
        The ``[scenario]`` table.

    Returns
    -------
    list of (str, Trajectory)
        Label and trajectory of each, in the file's order.
    """
    if ("trajectory" in s) == ("trajectories" in s):
        raise GantryError("give [scenario.trajectory] or [[scenario.trajectories]]", field="scenario.trajectory",
                          expected="exactly one of the two")
    if "trajectory" in s:
        tr = trajectory_from_dict(s["trajectory"], field="scenario.trajectory")
        return [(str(s["trajectory"].get("label", "")), tr)]
    trajs = []
    if not isinstance(s["trajectories"], list) or not s["trajectories"]:
        raise GantryError("must list at least one trajectory", field="scenario.trajectories",
                          value=s["trajectories"] if not isinstance(s["trajectories"], dict) else "a table",
                          expected="[[scenario.trajectories]] tables")
    for i, td in enumerate(s["trajectories"]):
        tr = trajectory_from_dict(td, field=f"scenario.trajectories[{i}]")
        trajs.append((str(td.get("label", f"T{i + 1}")), tr))
    return trajs


def _scenario_timing(s):
    """Time step, end time and damping ratio of a scenario.

    Parameters
    ----------
    s : dict
        The ``[scenario]`` table.

    Returns
    -------
    dt : float
        Time step [s].
    t_end : float or None
        End time [s], >= dt (None: the beam exit of a constant-velocity run).
    damping : float
        Rayleigh damping ratio [-], 0 <= damping < 1.
    """
    dt = check_positive("scenario.dt", s.get("dt"), unit="s")
    t_end = s.get("t_end")
    if t_end is not None:
        t_end = check_positive("scenario.t_end", t_end, unit="s")
        if t_end < dt:
            raise GantryError("end time shorter than one step", field="scenario.t_end", value=t_end,
                              expected=f">= dt = {dt:g} s")
    damping = check_nonnegative("scenario.damping", s.get("damping", 0.0))
    if damping >= 1.0:
        raise GantryError("damping ratio out of range", field="scenario.damping", value=damping,
                          expected="0 <= damping < 1")
    return dt, t_end, damping


def _scenario_runs(loads, masses, force, trajs):
    """Every combination of load model, mass and trajectory, as :class:`Case2Spec`.

    Parameters
    ----------
    loads : list of str
        Load models.
    masses : list of float
        Trolley masses [kg].
    force : tuple of float or None
        Explicit moving force [N]; used by the force runs only.
    trajs : list of (str, Trajectory)
        Labelled trajectories.

    Returns
    -------
    list of Case2Spec
        Labelled ``load[/mass][/trajectory]``, naming only what varies.
    """
    runs = []
    for ld in loads:
        for mv in masses:
            for tl, tr in trajs:
                parts = [ld] + ([f"{mv:g}kg"] if len(masses) > 1 else []) + ([tl] if len(trajs) > 1 and tl else [])
                runs.append(Case2Spec("/".join(parts), ld, float(mv), force if ld == "force" else None, tr))
    return runs


def _scenario_settings(s, frame):
    """The integrator and output settings of a scenario, with its output nodes checked.

    Parameters
    ----------
    s : dict
        The ``[scenario]`` table.
    frame : Frame
        The scenario's frame (the output nodes must be among its labels).

    Returns
    -------
    dict
        method, beta, gamma, g, initial, solver as given, and ``nodes`` (tuple of str).
    """
    settings = {k: s[k] for k in ("method", "beta", "gamma", "g", "initial", "solver") if k in s}
    nodes = s.get("nodes", [])
    if not isinstance(nodes, list) or not all(isinstance(n, str) for n in nodes):
        raise GantryError("must be a list of node labels", field="scenario.nodes", value=nodes,
                          expected='["label", ...]')
    settings["nodes"] = tuple(nodes)
    for lab in settings["nodes"]:
        frame.node_index(lab)
    return settings


def run_scenario(scenario, *, progress=None, dt=None, t_end=None, only=None):
    """Run every case of a scenario.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A loaded scenario or a scenario file / shipped name.
    progress : bool, optional
        Progress bars (see :func:`simulate_moving_load`).
    dt, t_end : float, optional
        Override the file's time step and end time [s] (e.g. for quick checks).
    only : sequence of str, optional
        Run only the cases with these labels.

    Returns
    -------
    dict of str -> SimulationResult
        In the file's order.
    """
    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if only is not None:
        labels = [spec.label for spec in scn.runs]
        bad = [o for o in only if o not in labels]
        if bad:
            raise GantryError("unknown run label", field="only", value=bad[0], expected=", ".join(labels))
    fem = assemble(scn.frame_model.frame)
    out = {}
    st = dict(scn.settings)
    for spec in scn.runs:
        if only is not None and spec.label not in only:
            continue
        kw = {}
        if spec.load == "mass":
            kw["mass"] = spec.mass
        else:
            kw["force"] = spec.force if spec.force is not None else weight_force(spec.mass, st.get("g", STANDARD_GRAVITY))
        try:
            out[spec.label] = simulate_moving_load(
                fem, spec.trajectory, dt=dt or scn.dt, t_end=t_end or scn.t_end, damping=scn.damping,
                progress=progress, label=spec.label, **kw, **st)
        except GantryError as exc:
            raise _in_scenario(exc, scn, spec.label, dt=dt, t_end=t_end) from None
    return out


def _in_scenario(exc, scn, label, *, dt=None, t_end=None):
    """``exc`` naming the scenario file, the run and the setting as written there."""
    f = exc.field or ""
    f_dt = "--dt" if dt is not None else "scenario.dt"
    f_te = "--t-end" if t_end is not None else "scenario.t_end"
    if f == "t_end / dt":
        f = f"{f_te} / {f_dt}"
    elif f == "dt":
        f = f_dt
    elif f == "t_end":
        f = f_te
    elif f in ("x0", "delta0", "theta0", "phi0"):
        f = "scenario.initial." + f
    elif f.startswith("trajectory") or f in ("mass", "force", "damping", "nodes", "g", "method", "initial",
                                             "solver", "beta", "gamma", "coupling", "flexibility"):
        f = "scenario." + f
    new = type(exc)(f"{exc.message} (run {label!r})", field=f or None, value=exc.value, expected=exc.expected,
                    source=exc.source or scn.source)
    return new

