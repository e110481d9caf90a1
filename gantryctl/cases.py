"""Load cases I and III: a trolley with a swinging payload on the flexible framework.

``run_crane`` runs the thesis' four flexibility settings (Table 5.5) through the
simulators (:class:`~gantryctl.simulators.FECrane` for an elastic frame,
:class:`~gantryctl.simulators.RigidCrane` for a rigid one) and returns their
:class:`~gantryctl.result.SimulationResult`; this module also reads the case I/III
``[scenario]`` tables (:func:`parse_crane_scenario`) and summarises runs
(:func:`crane_summary`):

============  ===========  ============
flexibility   frame        hoist cable
============  ===========  ============
``rigid``     rigid        rigid
``cable``     rigid        elastic
``frame``     elastic      rigid
``full``      elastic      elastic
============  ===========  ============

Case I is a trolley held at c_p with an initial swing (:class:`FixedTrolley`); case III
a trolley driven along the top beam by a force (:class:`BangBang`, :class:`Harmonic`,
:class:`SampledForce`) or by a prescribed trajectory (:class:`Prescribed`). The drives
live in :mod:`gantryctl.drives`, the scenario tables in :mod:`gantryctl.crane_scenarios`
(both re-exported here). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from .coupled import CoupledSimulator, TopBeamSupport, rk4_dt_limit
from .crane_scenarios import FLEXIBILITIES, SWEEPABLE, CraneRunSpec, parse_crane_scenario
from .drives import BangBang, FixedTrolley, Harmonic, Prescribed, SampledForce
from .eom import CraneParams, check_swing_angles, static_stretch
from .errors import GantryError, check_nonnegative, check_positive
from .guards import check_run_size, check_swing_step
from .fe.assemble import FEModel, assemble, modal_analysis, rayleigh_coefficients
from .fe.element import shape_functions
from .params import FRAME_STARTS, Drive, Initial
from .result import SimulationResult
from .simulators import FECrane, RigidCrane, crane_state

__all__ = [
    "FLEXIBILITIES",
    "SWEEPABLE",
    "CraneRunSpec",
    "parse_crane_scenario",
    "run_crane_specs",
    "FixedTrolley",
    "BangBang",
    "Harmonic",
    "SampledForce",
    "Prescribed",
    "run_crane",
    "frame_damping",
    "MSDPendulum",
    "static_cp_path",
    "crane_summary",
]

#: Float64 values recorded or held per time step by a crane run (histories, stage inputs).
_CRANE_SIGNALS = 40

#: Fewest time steps per period of the frame's first mode [-] (see gantryctl.simulate).
MIN_STEPS_PER_PERIOD = 4


# ----------------------------------------------------------------------------------------
def frame_damping(model: FEModel, zeta):
    """Rayleigh damping matrix on the free DOFs from the two lowest modes (Eq. 53-54).

    Parameters
    ----------
    model : FEModel
        Assembled frame.
    zeta : float
        Damping ratio [-] at both modes; 0 returns a zero matrix.
    """
    z = check_nonnegative("damping", zeta)
    if z == 0.0:
        return 0.0 * model.Mff
    w = modal_analysis(model, 2).omega
    a, b = rayleigh_coefficients(w[0], w[1], z)
    return (a * model.Mff + b * model.Kff).tocsr()


def run_crane(frame, crane: CraneParams, *, drive=None, x0=None, theta0=0.0, phi0=0.0, delta0="static",
              t_end, dt=0.005, flexibility="full", damping=0.0, coupling="corrected", planar=False,
              nodes=(), progress=None, compile=True, frame_start="static", solver="banded"):
    """Simulate a trolley with a swinging payload on the frame (cases I and III).

    Parameters
    ----------
    frame : Frame or FEModel
        The crane framework (top beam along +x).
    crane : CraneParams
        Trolley, payload and cable.
    drive : FixedTrolley, BangBang, Harmonic, SampledForce or Prescribed, optional
        What moves the trolley; default :class:`FixedTrolley` (case I).
    x0 : float, optional
        Initial trolley position along the top beam [m]; default c_p (its centre), or
        the trajectory's start for :class:`Prescribed`.
    theta0, phi0 : float
        Initial swing angles [rad] (at rest).
    delta0 : float or "static"
        Initial cable stretch [m]; "static" is ``m_p g / k``.
    t_end : float
        Duration [s].
    dt : float
        Time step [s] (thesis: 0.005).
    flexibility : {"rigid", "cable", "frame", "full"}
        Which parts are elastic (Table 5.5).
    damping : float
        Rayleigh damping ratio of the frame at its two lowest modes [-].
    coupling : {"corrected", "thesis", "iterated"}
        Frame-crane coupling (see :mod:`gantryctl.coupled`).
    planar : bool
        Planar swing (phi = 0), as chapter 6's controllers assume.
    nodes : sequence of str
        Extra frame nodes (labels) whose displacements to record.
    progress : bool, optional
        Progress bar; default on for long runs.
    compile : bool
        Natively compile the crane step (see :mod:`gantryctl.compiled`).
    frame_start : {"static", "static_vertical", "rest"}
        Initial frame state: deflected under the swung payload at rest (the thesis'),
        under the hanging payload only, or undeformed.
    solver : {"banded", "auto", "dense"}
        Newmark's solver (see :class:`~gantryctl.coupled.CoupledSimulator`): the native
        banded loop (default) or the legacy dense NumPy loop.

    Returns
    -------
    SimulationResult
        The simulator's result (signal names of :mod:`gantryctl.simulators`: the crane
        states, ``x_T_ddot``, ``f_drive``, ``cp_x, cp_y, cp_z`` and ``<node>_x, _y, _z``,
        ``contact_fx, _fy, _fz`` on an elastic frame); ``info`` adds the flexibility, the
        drive, the static deflection at c_p under the crane at its initial position
        (``static_cp``, elastic frame) and the RK4 step limit.

    Notes
    -----
    A drive that switches (:class:`BangBang`, :class:`Harmonic` with ``t_off``) applies
    its new value from the switch on: a step that ends at a switch on the time grid
    integrates the old value to its end, the next step starts with the new one, and a
    switch between grid points splits the step. The frame starts (``"static"``,
    ``"static_vertical"``) deflected under the crane with the drive's value at t = 0.
    """
    if flexibility not in FLEXIBILITIES:
        raise GantryError("unknown flexibility", field="flexibility", value=flexibility,
                          expected=", ".join(FLEXIBILITIES))
    if not isinstance(crane, CraneParams):
        raise GantryError("crane parameters must be CraneParams", field="crane", value=type(crane).__name__)
    t_end = check_positive("t_end", t_end, unit="s")
    dt = check_positive("dt", dt, unit="s")
    if dt > t_end:
        raise GantryError("time step longer than the run", field="dt", value=dt, expected=f"dt <= t_end = {t_end:g} s")
    check_run_size(t_end, dt, _CRANE_SIGNALS + 3 * len(tuple(nodes)))
    fr = frame.frame if isinstance(frame, FEModel) else frame
    drive = FixedTrolley() if drive is None else drive
    rigid_cable = flexibility in ("rigid", "frame")
    if flexibility in ("frame", "full"):  # the frame is assembled only when it is elastic
        fem = frame if isinstance(frame, FEModel) else assemble(frame)
        f1 = float(modal_analysis(fem, 1, check=False).frequencies_hz[0])
        if f1 > 0 and dt > 1.0 / (MIN_STEPS_PER_PERIOD * f1):
            raise GantryError(f"time step too coarse for the frame's first mode ({f1:.4g} Hz, period {1 / f1:.4g} s)",
                              field="dt", value=dt, expected=f"dt <= {1 / (MIN_STEPS_PER_PERIOD * f1):.4g} s "
                                                              f"(>= {MIN_STEPS_PER_PERIOD} steps per period)")
    if delta0 != "static" and not rigid_cable:
        if isinstance(delta0, bool) or not isinstance(delta0, (int, float)) or not math.isfinite(delta0):
            raise GantryError("must be a stretch [m] or \"static\"", field="delta0", value=delta0,
                              expected='a finite number [m] or "static"')
        if delta0 < 0:
            raise GantryError("a compressed cable: the elastic cable cannot push", field="delta0", value=delta0,
                              expected=f'delta0 >= 0 m (static: {static_stretch(crane):.4g} m, or "static")')
    if rigid_cable:
        crane = CraneParams(crane.m_T, crane.m_p, crane.l_p, math.inf, crane.g, crane.c_theta, crane.c_phi,
                            crane.c_delta)
    L = fr.top_beam_length
    if isinstance(drive, Prescribed):
        xs, vs = drive.initial()
    else:
        xs = 0.5 * L if x0 is None else float(x0)
        vs = 0.0
    if not 0.0 <= xs <= L:
        raise GantryError("initial trolley position off the top beam", field="x0", value=xs,
                          expected=f"0 <= x0 <= {L:g} m")
    if planar and phi0:
        raise GantryError("a planar model has no out-of-plane swing", field="phi0", value=phi0, expected="0")
    check_swing_angles(phi0)
    if not abs(theta0) < math.pi / 2:
        raise GantryError("initial in-plane swing out of range", field="theta0", value=theta0,
                          expected="|theta0| < pi/2 rad")
    d0 = static_stretch(crane) if (delta0 == "static" and not rigid_cable) else (0.0 if rigid_cable else float(delta0))
    if not rigid_cable and d0 <= -crane.l_p:
        raise GantryError("initial stretch makes the cable length non-positive", field="delta0", value=d0,
                          expected=f"> {-crane.l_p} m")
    if drive.mode == "force":
        check_swing_step(crane, dt, theta0, phi0)
    info = {"flexibility": flexibility, "drive": type(drive).__name__, "m_T+m_p": crane.m_T + crane.m_p,
            "g": crane.g, "rk4_dt_limit": rk4_dt_limit(crane, rigid_cable, drive.mode)}
    if frame_start not in FRAME_STARTS:
        raise GantryError("unknown initial frame state", field="initial.frame", value=frame_start,
                          expected=", ".join(FRAME_STARTS))
    initial = Initial(x_T=xs, theta=theta0, phi=phi0, delta="static" if rigid_cable else d0, x_T_dot=vs,
                      frame=frame_start)
    law = Drive(kind=drive.mode)
    if flexibility in ("rigid", "cable"):
        sim = RigidCrane(crane, dt, drive=law, planar=planar, rigid_cable=rigid_cable, length=L, compile=compile)
        res = sim.run(initial, t_end, inputs=drive)
    else:
        sim = FECrane(fem, crane, dt, drive=law, flexibility=flexibility, damping=damping, coupling=coupling,
                      planar=planar, nodes=nodes, compile=compile, solver=solver)
        # the frame in equilibrium with the crane and the drive's value at t = 0
        start = sim.initial_state(initial, u0=drive(0.0))
        if initial.frame == "static":
            q_st = start.frame.X[0, :sim.sim.n].copy()
        else:  # the static deflection behind the DAF: under the crane at rest in its initial state
            q_st = sim.sim.static_state(xs, crane_state(sim.state_names, crane, initial, rigid_cable),
                                        np.array([drive(0.0), 0.0, 0.0]))
        res = sim.run(start, t_end, inputs=drive)
        cp_free = fem.free_index([fem.dof(fr.cp_node, d) for d in ("ux", "uy", "uz")])
        info["static_cp"] = [float(q_st[i]) if i >= 0 else 0.0 for i in cp_free]
    res.info.update(info)
    return res


def run_crane_specs(specs, *, progress=None):
    """Run every :class:`CraneRunSpec`; returns ``{label: SimulationResult}`` in order.

    Parameters
    ----------
    specs : sequence of CraneRunSpec
        From :func:`parse_crane_scenario`.
    progress : bool, optional
        Progress bars of the individual runs.
    """
    out = {}
    for sp_ in specs:
        out[sp_.label] = run_crane(sp_.frame, sp_.crane, progress=progress, **sp_.kwargs)
    return out


def static_cp_path(model, x_T, weight):
    """Quasi-static displacement of c_p under a vertical weight at positions ``x_T``.

    The weight acts downward (-y) at ``x_T`` on the top beam, distributed to the nodes
    by the element's shape functions (the same interpolation the coupled model uses).
    By Maxwell's reciprocity the c_p displacement for a load at ``x`` is the response
    at ``x`` to unit loads at c_p, so three solves cover any number of positions.

    Parameters
    ----------
    model : FEModel or Frame
        The framework.
    x_T : array_like, shape (n,)
        Trolley positions along the top beam [m].
    weight : float
        Load magnitude [N] (e.g. ``(m_T + m_p) g``).

    Returns
    -------
    ndarray, shape (n, 3)
        ``ux, uy, uz`` of c_p [m].
    """
    fem = model if isinstance(model, FEModel) else assemble(model)
    fr = fem.frame
    sup = TopBeamSupport(fem)
    cp_free = fem.free_index([fem.dof(fr.cp_node, d) for d in ("ux", "uy", "uz")])
    E = np.zeros((fem.n_free, 3))
    for j, i in enumerate(cp_free):
        if i >= 0:
            E[i, j] = 1.0
    lu = spla.splu(fem.Kff.tocsc())
    W = np.vstack([lu.solve(E), np.zeros((1, 3))])  # last row: restrained DOFs read zero
    x = np.atleast_1d(np.asarray(x_T, dtype=float))
    e = np.clip(np.searchsorted(sup.x_nodes, x, side="right") - 1, 0, sup.n_elements - 1)
    out = np.zeros((x.size, 3))
    for el in np.unique(e):
        m = e == el
        L = sup.lengths[el]
        N, _, _ = shape_functions((x[m] - sup.x_nodes[el]) / L, L)
        idx = np.where(sup.dofs[el] >= 0, sup.dofs[el], fem.n_free)
        out[m] = -float(weight) * np.einsum("nj,jd->nd", N.reshape(-1, 3, 12)[:, 1, :], W[idx])
    return out



#: Swing amplitudes below this are round-off, not motion [deg].
_NOISE_DEG = 1e-6


def crane_summary(run: SimulationResult, *, rigid: SimulationResult | None = None, fmax=5.0, frame=None):
    """JSON-ready figures of a case I/III run.

    Dominant swing frequencies (sub-bin FFT peak, :func:`gantryctl.analysis.peak_frequency`;
    omitted for a swing below 1e-6 deg), maxima of the swing angles and of the c_p
    displacements, the thesis' DAF at c_p (largest dynamic over largest static displacement,
    the static one under the weight ``(m_T + m_p) g`` at the trolley's positions of the run;
    None where the static one vanishes, e.g. axial and lateral at c_p for a trolley at the
    centre of a symmetric frame) when ``frame`` is given, and the largest deviation from a
    rigid reference run when given.

    Parameters
    ----------
    run : SimulationResult
        The run (:func:`run_crane`, a simulator's ``run``).
    rigid : SimulationResult, optional
        Rigid-model run on the same time grid, for Delta theta and Delta phi.
    fmax : float
        Upper frequency bound of the swing-frequency search [Hz].
    frame : Frame or FEModel, optional
        The framework the run used, for the static displacements behind the DAF.
    """
    from .analysis import daf, peak_frequency

    dt = float(run.time[1] - run.time[0])
    out = {"flexibility": run.info.get("flexibility"), "t_end": float(run.time[-1]), "dt": dt}
    zero = np.zeros(run.time.size)
    for ang in ("theta", "phi"):
        x = run[ang] if ang in run else zero  # a planar model has no phi
        if np.degrees(np.ptp(x)) > _NOISE_DEG:
            out[f"f_{ang}_hz"] = float(peak_frequency(x, dt, fmax=fmax))
        out[f"max_abs_{ang}_deg"] = float(np.degrees(np.abs(x).max()))
        if rigid is not None:
            xr = rigid[ang] if ang in rigid else np.zeros(rigid.time.size)
            n = min(x.size, xr.size)
            out[f"max_abs_delta_{ang}_deg"] = float(np.degrees(np.abs(x[:n] - xr[:n]).max()))
    if "delta" in run and np.ptp(run["delta"]) > 0:
        out["max_delta_m"] = float(run["delta"].max())
    flexible_frame = run.info.get("flexibility") in ("frame", "full")
    static = None
    if frame is not None and flexible_frame and "m_T+m_p" in run.info:
        static = static_cp_path(frame, run["x_T"], run.info["m_T+m_p"] * run.info["g"])
    start = run.info.get("static_cp")
    if start is not None:
        # the deflection under the crane at rest in its initial state (swung cable included)
        for i, d in enumerate(("ux", "uy", "uz")):
            out[f"static_start_cp_{d}_m"] = float(start[i])
    names = [f"cp_{d}" for d in "xyz"]
    if all(nm in run for nm in names):
        Y = np.column_stack([run[nm] for nm in names])
        dafs = daf(Y, static) if static is not None else None  # rtol against the largest (vertical)
        for i, d in enumerate(("ux", "uy", "uz")):
            out[f"max_abs_cp_{d}_m"] = float(np.abs(Y[:, i]).max())
            if static is not None:
                out[f"max_abs_static_cp_{d}_m"] = float(np.abs(static[:, i]).max())
                out[f"daf_cp_{d}"] = float(dafs[i]) if math.isfinite(dafs[i]) else None
    out["x_T_final_m"] = float(run["x_T"][-1])
    return out


# ----------------------------------------------------------------------------------------
# Sec. 5.3: a pendulum hanging from a vertical mass-spring-damper
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MSDPendulum:
    """The coupled verification system of thesis Sec. 5.3 (Fig. 5.2, Table 5.2).

    A mass-spring-damper moving vertically (y) carries the pivot of a rigid pendulum.
    It runs through the same staggered Newmark-RK4 machinery as the crane on the frame:
    the MSD is the "structure" (Newmark), the pendulum the "crane" (RK4).

    Parameters
    ----------
    M, C, K : float
        MSD mass [kg], damping [N s/m], stiffness [N/m].
    m, l : float
        Pendulum mass [kg] and length [m].
    g : float
        Gravity [m/s^2].
    """

    M: float
    C: float
    K: float
    m: float
    l: float
    g: float = 9.81

    def __post_init__(self):
        for name in ("M", "K", "m", "l", "g"):
            check_positive(f"msd.{name}", getattr(self, name))
        check_nonnegative("msd.C", self.C)

    @property
    def static_y(self):
        """Static MSD displacement under the weights [m]."""
        return -(self.M + self.m) * self.g / self.K

    @property
    def frequencies_hz(self):
        """Pendulum sqrt(g/l)/2pi and MSD sqrt(K/(M+m))/2pi [Hz] (the linear, decoupled modes)."""
        return (math.sqrt(self.g / self.l) / (2 * math.pi), math.sqrt(self.K / (self.M + self.m)) / (2 * math.pi))

    def run(self, *, theta0, y0=0.0, t_end, dt, force=None, coupling="corrected", compile=True):
        """Integrate; returns a :class:`~gantryctl.result.SimulationResult` with the MSD
        displacement as output ``y`` [m] (see :meth:`CoupledSimulator.run`).

        Parameters
        ----------
        theta0 : float
            Initial swing [rad].
        y0 : float
            Initial MSD displacement from its static position [m].
        t_end, dt : float
            Duration and time step [s].
        force : callable, optional
            Vertical force on the MSD ``force(t)`` [N] (Sec. 5.3.2).
        coupling : str
            See :mod:`gantryctl.coupled`.
        compile : bool
            Natively compile the pendulum step.
        """
        import scipy.sparse as sp_

        from .coupled import DirectSupport

        t_end = check_positive("t_end", t_end, unit="s")
        dt = check_positive("dt", dt, unit="s")
        if dt > t_end:
            raise GantryError("time step longer than the run", field="dt", value=dt,
                              expected=f"dt <= t_end = {t_end:g} s")
        check_run_size(t_end, dt, _CRANE_SIGNALS)
        crane = CraneParams(m_T=1e-9, m_p=self.m, l_p=self.l, k=math.inf, g=self.g)  # massless pivot
        F_ext = np.array([-self.M * self.g])
        sim = CoupledSimulator(sp_.csr_matrix([[self.M]]), sp_.csr_matrix([[self.C]]), sp_.csr_matrix([[self.K]]),
                               DirectSupport([0], "y"), crane, dt, rigid_cable=True, planar=True,
                               trolley="acceleration", coupling=coupling, output_dofs=[0], output_names=["y"],
                               F_ext=F_ext, compile=compile)
        load = None if force is None else (lambda t: np.array([float(force(t))]))  # noqa: E731
        return sim.run([0.0, float(theta0), 0.0, 0.0], t_end, lambda t: (0.0, 0.0, 0.0),
                       q0=np.array([self.static_y + y0]), v0=np.zeros(1), progress=False, structure_load=load)
