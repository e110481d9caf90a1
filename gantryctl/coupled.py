"""Coupled frame-crane integration: load cases I and III (thesis Sec. 4.5).

The frame ``M q'' + C q' + K q = P_e f_s + F_ext`` is advanced by Newmark-beta, the crane
(trolley position, swing angles, cable stretch) by RK4 of the CasADi-derived equations
(:mod:`gantryctl.eom`). They meet through the support coordinates ``s = P_e^T q``, the
DOFs of the top-beam element under the trolley, and the generalized force ``f_s`` the
crane puts on them.

Three couplings (DESIGN.md, physics decision 3):

``"thesis"``
    The staggered scheme of Sec. 4.5: RK4 advances the crane with the frame motion of
    the last step (its acceleration held over the step), then Newmark advances the frame
    with the new reaction forces and the moving-mass matrices at the new trolley
    position. First order in the coupling; slowly unstable for the undamped thesis
    crane at dt = 0.005 s (see docs/coupled.md).
``"corrected"`` (default)
    The stagger done twice per step: the second pass gives the crane exactly the frame
    motion Newmark assumes (constant average acceleration over the step) and
    re-evaluates the force. Second order; agrees with the converged iteration.
``"iterated"``
    The stagger repeated to a fixed point within each step (reference).

The moving mass ``(m_T + m_p)`` is kept implicit in Newmark (its Coriolis and
centrifugal matrices too, Eq. 12-16) so the stagger stays stable for a heavy payload on
a light frame (no added-mass instability); the rest of the crane force is explicit.
The constant effective matrix is factored once and the moving element enters by a
rank-3 Woodbury update (physics decision 4).

Axes and units: x along the top beam, y up, z lateral; SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .eom import CraneParams, build_crane_model, direct_field, element_field
from .compiled import native_vector
from .integrate import RK4_STAGE_SAMPLE, rk_step, tableau
from .errors import GantryError, SimulationError, check_positive
from .fe.assemble import FEModel, element_rotations, static_solve
from .fe.element import shape_functions

__all__ = [
    "TopBeamSupport",
    "DirectSupport",
    "MovingNewmark",
    "CoupledSimulator",
    "CraneRun",
    "rk4_dt_limit",
    "stage_inputs",
]

#: Coupling schemes: passes of the crane-frame stagger per step.
COUPLINGS = ("thesis", "corrected", "iterated")

#: Compiled coupling passes, per crane model and moving mass (one process).
_PASS_CACHE = {}

#: Inner loops use dense inverses up to this many free DOFs (a BLAS matvec beats a
#: sparse triangular solve on small frames).
DENSE_MAX = 600


# ----------------------------------------------------------------------------------------
# support maps: where the crane touches the structure
# ----------------------------------------------------------------------------------------
class TopBeamSupport:
    """The top-beam element under the trolley as the crane's support.

    Parameters
    ----------
    model : FEModel
        Assembled frame whose top beam runs along +x with local y vertical
        (``vecxz = z``), as :func:`gantryctl.eom.element_field` assumes.

    Attributes
    ----------
    n_s : int
        Support coordinates per position (12 element DOFs).
    dofs : ndarray of int, shape (n_top, 12)
        Free-DOF index of each element DOF (-1 where restrained).
    x_nodes : ndarray
        Top-beam node positions along it [m].
    """

    def __init__(self, model: FEModel):
        fr = model.frame
        R = element_rotations(fr)[fr.top_beam]
        if not np.allclose(R, np.eye(3)[None], atol=1e-9):
            raise GantryError("the crane model needs a top beam along +x with local y up (vecxz along z)",
                              field="frame.top_beam", value="rotated top-beam elements",
                              expected="top-beam local axes equal to the global x, y, z")
        self.model = model
        self.n_s = 12
        self.field = element_field()
        self.x_nodes = np.asarray(fr.top_beam_x, dtype=float)
        self.length = float(self.x_nodes[-1])
        self.lengths = np.diff(self.x_nodes)
        self.dofs = model.free_index(model.element_dofs[fr.top_beam])
        self.n_elements = len(fr.top_beam)
        # element e holds x in [lo, hi); the last one holds the right end too, and
        # anything outside [lo[0], hi[-1]) goes to locate(), which reports it
        self.x_nodes_lo = self.x_nodes[:-1].copy()
        self.x_nodes_hi = self.x_nodes[1:].copy()
        self.x_nodes_hi[-1] = self.length * (1 + 1e-9)

    def locate(self, x, t=None):
        """Index of the top-beam element holding position ``x`` [m] (right-continuous)."""
        if not math.isfinite(x):
            when = "" if t is None else f" at t = {t:.4g} s"
            raise SimulationError(f"the state became non-finite{when}", field="x_T", value=float(x),
                                  expected="finite values (reduce dt?)")
        if not (-1e-9 * self.length <= x <= self.length * (1 + 1e-9)):
            when = "" if t is None else f" at t = {t:.4g} s"
            raise SimulationError(f"the trolley left the top beam{when}", field="x_T", value=float(x),
                                  expected=f"0 <= x_T <= {self.length:g} m")
        e = int(np.searchsorted(self.x_nodes, x, side="right")) - 1
        return min(max(e, 0), self.n_elements - 1)

    def params(self, e):
        """Field parameters ``(x0, L)`` of element ``e`` [m]."""
        return np.array([self.x_nodes[e], self.lengths[e]])

    def shapes(self, e, x):
        """``N, N', N''`` (3, 12) at position ``x`` on element ``e`` (global = local axes)."""
        L = self.lengths[e]
        return shape_functions((x - self.x_nodes[e]) / L, L)


class DirectSupport:
    """A support whose coordinates are structure DOFs themselves (e.g. a mass-spring).

    Parameters
    ----------
    dofs : sequence of int
        Structure DOF moved by each support axis.
    axes : str
        The global directions those DOFs move the trolley along ('x', 'y', 'z' subset).
    """

    def __init__(self, dofs, axes="y"):
        self.n_s = len(axes)
        if len(dofs) != self.n_s:
            raise GantryError("one structure DOF per support axis", field="dofs", value=list(dofs),
                              expected=f"{self.n_s} indices for axes {axes!r}")
        self.field = direct_field(axes)
        self.dofs = np.asarray([list(dofs)], dtype=int)
        self.n_elements = 1
        self.length = math.inf
        self.x_nodes_lo = np.array([-np.inf])
        self.x_nodes_hi = np.array([np.inf])
        N = np.zeros((3, self.n_s))
        for j, a in enumerate(axes):
            N["xyz".index(a), j] = 1.0
        self._N = N

    def locate(self, x, t=None):
        """Always 0: one support for every trolley position."""
        return 0

    def params(self, e):
        """No field parameters."""
        return np.zeros(0)

    def shapes(self, e, x):
        """Constant interpolation (the support translates rigidly)."""
        z = np.zeros_like(self._N)
        return self._N, z, z


# ----------------------------------------------------------------------------------------
# Newmark with a moving rank-3 block
# ----------------------------------------------------------------------------------------
class MovingNewmark:
    """Newmark-beta for ``(M + U Vm) q'' + (C + U Vc) q' + (K + U Vk) q = F``.

    ``U Vm`` etc. act on the DOFs of one support element at a time (``U = N^T``,
    12 x 3). ``A0 = K + a0 M + a1 C`` is factored once; ``Z_e = A0^{-1} P_e`` is kept
    for every element, and each step applies the Woodbury identity.

    Parameters
    ----------
    M, C, K : sparse matrix, shape (n, n)
        Constant mass [kg], damping [N s/m], stiffness [N/m] on the free DOFs.
    dt : float
        Time step [s].
    dof_table : ndarray of int, shape (n_e, n_s)
        Free DOF of each support coordinate of each element (-1 restrained).
    beta, gamma : float
        Newmark parameters (1/4, 1/2: constant average acceleration).
    """

    def __init__(self, M, C, K, dt, dof_table, beta=0.25, gamma=0.5):
        dt = check_positive("dt", dt, unit="s")
        self.M, self.C, self.K = (sp.csr_matrix(X, dtype=float) for X in (M, C, K))
        n = self.K.shape[0]
        self.n = n
        b, g = float(beta), float(gamma)
        self.beta, self.gamma = b, g
        self.a = (1 / (b * dt * dt), g / (b * dt), 1 / (b * dt), 1 / (2 * b) - 1, g / b - 1,
                  0.5 * dt * (g / b - 2), dt * (1 - g), g * dt)
        a0, a1 = self.a[:2]
        A0 = (self.K + a0 * self.M + a1 * self.C).tocsc()
        tab = np.asarray(dof_table, dtype=int)
        self.idx = np.where(tab >= 0, tab, n)  # padded: restrained -> dummy slot n
        self.mask = (tab >= 0).astype(float)
        if n <= DENSE_MAX:
            self._Ainv = np.linalg.inv(A0.toarray())
            solve = self._Ainv.__matmul__
        else:
            self._lu = spla.splu(A0)
            solve = self._lu.solve
        self._solve = solve
        n_e, n_s = tab.shape
        Z = np.zeros((n_e, n + 1, n_s))
        for e in range(n_e):
            cols = np.zeros((n, n_s))
            for j in range(n_s):
                if tab[e, j] >= 0:
                    cols[tab[e, j], j] = 1.0
            Z[e, :n] = solve(cols)
        self.Z = Z
        self.G = np.stack([Z[e][self.idx[e]] * self.mask[e][:, None] for e in range(n_e)])
        # padded operators for the coupled loop: vectors carry a dummy slot n (always 0)
        # that restrained support DOFs map to, so gathers and scatters need no masks
        pad = lambda X: sp.csr_matrix((X.tocoo().data, (X.tocoo().row, X.tocoo().col)), shape=(n + 1, n + 1))
        # [M C] acting on the stacked (hm, hc); just M when there is no damping
        self.undamped = self.C.nnz == 0 or not np.any(self.C.data)
        self.S = pad(self.M) if self.undamped else sp.hstack([pad(self.M), pad(self.C)]).tocsr()
        if n <= DENSE_MAX:
            Ap = np.zeros((n + 1, n + 1))
            Ap[:n, :n] = self._Ainv
            self.solve_padded = Ap.__matmul__
            # A0^{-1} [M C] once: the effective load's constant part is then one dense
            # matvec per step instead of a sparse one followed by a dense one
            self.AS = np.ascontiguousarray((self.S.T @ Ap.T).T)
        else:
            self.AS = None

            def solve_padded(b, _lu=self._lu, _n=n):
                y = np.zeros(_n + 1)
                y[:_n] = _lu.solve(b[:_n])
                return y

            self.solve_padded = solve_padded

    def pad(self, v):
        """``v`` (n,) with the dummy slot appended (a new array)."""
        out = np.zeros(self.n + 1)
        out[:self.n] = v
        return out

    def gather(self, v, e):
        """Values of ``v`` (n,) at element ``e``'s support coordinates (0 at restrained)."""
        return np.append(v, 0.0)[self.idx[e]]

    def initial_acceleration(self, q, v, F, e, U, Vm, Vc, Vk):
        """``q''_0`` from the equation of motion at t = 0 (thesis Eq. 61)."""
        r = F - self.C @ v - self.K @ q
        P = self._embed(e)
        Mt = self.M + P @ sp.csr_matrix((U * self.mask[e][:, None]) @ Vm) @ P.T
        r -= P @ ((U * self.mask[e][:, None]) @ (Vc @ self.gather(v, e) + Vk @ self.gather(q, e)))
        return spla.spsolve(Mt.tocsc(), r)

    def _embed(self, e):
        rows = self.idx[e]
        keep = rows < self.n
        return sp.csr_matrix((np.ones(int(keep.sum())), (rows[keep], np.flatnonzero(keep))),
                             shape=(self.n, self.idx.shape[1]))

    def step(self, q, v, a, F, e, U, Vm, Vc, Vk):
        """One step: returns ``(q, v, a)`` at t + dt.

        Parameters
        ----------
        q, v, a : ndarray, shape (n,)
            State at t [m, m/s, m/s^2].
        F : ndarray, shape (n,)
            Load at t + dt [N].
        e : int
            Support element at t + dt.
        U : ndarray, shape (n_s, r)
            Left factor of the moving blocks.
        Vm, Vc, Vk : ndarray, shape (r, n_s)
            Right factors: the element adds ``U Vm`` to M, ``U Vc`` to C, ``U Vk`` to K.
        """
        a0, a1, a2, a3, a4, a5, a6, a7 = self.a
        hm = a0 * q + a2 * v + a3 * a
        hc = a1 * q + a4 * v + a5 * a
        b = F + self.M @ hm + self.C @ hc
        idx, msk = self.idx[e], self.mask[e]
        Um = U * msk[:, None]
        bb = np.zeros(self.n + 1)
        bb[:self.n] = b
        np.add.at(bb, idx, Um @ (Vm @ np.append(hm, 0.0)[idx] + Vc @ np.append(hc, 0.0)[idx]))
        y = self._solve(bb[:self.n])
        B = Vk + a0 * Vm + a1 * Vc
        ye = np.append(y, 0.0)[idx]
        Ge = self.G[e]
        cap = np.eye(B.shape[0]) + B @ (Ge @ Um)
        corr = self.Z[e][:self.n] @ (Um @ np.linalg.solve(cap, B @ ye))
        q1 = y - corr
        a1_ = a0 * (q1 - q) - a2 * v - a3 * a
        v1 = v + a6 * a + a7 * a1_
        return q1, v1, a1_


def stage_inputs(inputs, n_steps, dt):
    """Drive values at the RK4 stage times of every step, shape (n_steps, 3, 3).

    Stage 1 takes the right limit at the step's start, stages 2-3 the midpoint, stage 4
    the left limit at its end (``t + dt - eps``): a drive that jumps on the time grid is
    then integrated as the piecewise-smooth function it is, while a smooth drive is
    sampled where RK4 wants it.

    Parameters
    ----------
    inputs : callable
        ``inputs(t) -> (u0, f_z, f_h)``.
    n_steps : int
        Number of steps.
    dt : float
        Time step [s].
    """
    eps = 1e-9 * dt
    t = np.arange(n_steps) * dt
    times = np.stack([t + eps, t + 0.5 * dt, t + dt - eps], axis=1).ravel()
    return np.array([inputs(tt) for tt in times.tolist()], dtype=float).reshape(n_steps, 3, 3)


def rk4_dt_limit(params: CraneParams, rigid_cable=False, trolley="force"):
    """Largest stable RK4 step for the crane's fastest mode [s].

    RK4's stability region reaches 2.78 on the imaginary axis. In the staggered scheme
    the support is prescribed during the crane step, so the crane's modes are the
    pendulum, ``sqrt(g/l (1 + m_p/m_T))`` with a free trolley or ``sqrt(g/l)`` with a
    prescribed one, and the cable's axial mode ``sqrt(k / m_p)``.

    Parameters
    ----------
    params : CraneParams
        Crane parameters.
    rigid_cable : bool
        True: no cable mode.
    trolley : {"force", "acceleration"}
        Free (force-driven) or prescribed trolley.
    """
    w = math.sqrt(params.g / params.l_p * ((1 + params.m_p / params.m_T) if trolley == "force" else 1.0))
    if not rigid_cable and math.isfinite(params.k):
        w = max(w, math.sqrt(params.k / params.m_p))
    return 2.78 / w


# ----------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------
@dataclass
class CraneRun:
    """Time histories of a coupled run (preallocated arrays).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Time [s].
    crane : ndarray, shape (n, 8)
        ``x_T, theta, phi, delta`` [m, rad, rad, m] and their rates; entries a reduced
        model does not have stay zero.
    x_ddot : ndarray, shape (n,)
        Trolley acceleration [m/s^2].
    drive : ndarray, shape (n,)
        Drive force on the trolley [N] (given in force mode, required in acceleration mode).
    frame : ndarray, shape (n, n_out)
        Frame displacements at the output DOFs [m, rad].
    frame_names : tuple of str
        Labels of the frame outputs ("cp.ux", ...).
    contact_force : ndarray, shape (n, 3)
        Force the crane exerts on the top beam at the trolley (x, y, z) [N].
    iterations : ndarray of int, shape (n,)
        Coupling iterations per step (1 for the thesis scheme).
    info : dict
        Settings and diagnostics.
    """

    time: np.ndarray
    crane: np.ndarray
    x_ddot: np.ndarray
    drive: np.ndarray
    frame: np.ndarray
    frame_names: tuple
    contact_force: np.ndarray
    iterations: np.ndarray
    info: dict = field(default_factory=dict)

    CRANE_NAMES = ("x_T", "theta", "phi", "delta", "x_T_dot", "theta_dot", "phi_dot", "delta_dot")

    def __getitem__(self, name):
        """A history by name: crane state names, frame output names, 'time', 'x_ddot', 'drive'."""
        if name in self.CRANE_NAMES:
            return self.crane[:, self.CRANE_NAMES.index(name)]
        if name in self.frame_names:
            return self.frame[:, self.frame_names.index(name)]
        if name in ("time", "x_ddot", "drive"):
            return getattr(self, name)
        raise GantryError("unknown output", field="name", value=name,
                          expected=", ".join(self.CRANE_NAMES + tuple(self.frame_names)))

    def to_pandas(self):
        """A DataFrame indexed by time (pandas is imported on demand)."""
        import pandas as pd

        cols = {n: self.crane[:, i] for i, n in enumerate(self.CRANE_NAMES)}
        cols["x_ddot"] = self.x_ddot
        cols["drive"] = self.drive
        cols.update({n: self.frame[:, i] for i, n in enumerate(self.frame_names)})
        for i, d in enumerate("xyz"):
            cols[f"contact_f{d}"] = self.contact_force[:, i]
        return pd.DataFrame(cols, index=pd.Index(self.time, name="time"))

    def save(self, path):
        """Write the arrays to a ``.npz`` file (no pickle)."""
        np.savez_compressed(path, time=self.time, crane=self.crane, crane_names=np.array(self.CRANE_NAMES),
                            x_ddot=self.x_ddot, drive=self.drive, frame=self.frame,
                            frame_names=np.array(self.frame_names), contact_force=self.contact_force,
                            iterations=self.iterations)


# ----------------------------------------------------------------------------------------
# the coupled simulator
# ----------------------------------------------------------------------------------------
class CoupledSimulator:
    """Trolley with a (rigid or elastic) pendulum on a linear structure.

    Parameters
    ----------
    M, C, K : sparse matrix, shape (n, n)
        Structure mass [kg], damping [N s/m] and stiffness [N/m] on its free DOFs.
    support : TopBeamSupport or DirectSupport
        Where the trolley touches the structure.
    params : CraneParams
        Trolley, payload and cable.
    dt : float
        Time step [s] (Newmark and RK4 alike).
    rigid_cable, planar : bool
        Crane model reductions.
    trolley : {"force", "acceleration"}
        Whether the first input is the drive force f_x [N] or a prescribed trolley
        acceleration a_x [m/s^2] (a stationary trolley is ``a_x = 0``).
    coupling : {"corrected", "thesis", "iterated"}
        Passes of the stagger per step: one (the thesis scheme of Sec. 4.5, first
        order), two (predictor-corrector, second order; default) or to a fixed point.
    beta, gamma : float
        Newmark parameters.
    tol : float
        Iterated coupling: relative change of the crane state that ends the iteration.
    max_iter : int
        Iterated coupling: iteration cap per step (a :class:`SimulationError` if reached).
    output_dofs : sequence of int, optional
        Free-DOF indices to record.
    output_names : sequence of str, optional
        Their labels.
    F_ext : ndarray, shape (n,), optional
        Constant external load on the structure (e.g. its own weight) [N].
    compile : bool
        Compile the crane's step Function to native code (cached; see
        :mod:`gantryctl.compiled`). False keeps CasADi's interpreter.
    moving_mass : {"effective", "total"}
        What Newmark treats implicitly: the exact linearisation of the crane force in the
        support motion ("effective", whose mass part is the crane's instantaneous
        effective mass), or the thesis' moving mass ``(m_T + m_p) N^T N`` with its
        Coriolis and centrifugal blocks ("total"; the staggered scheme is then unstable
        for an elastic cable, see docs/coupled.md).
    implicit : {"mass", "full"}
        With ``moving_mass="effective"``: keep only the effective mass implicit ("mass",
        half the work per pass) or also the force's velocity and displacement Jacobians
        ("full").
    """

    def __init__(self, M, C, K, support, params: CraneParams, dt, *, rigid_cable=False, planar=False,
                 trolley="force", coupling="corrected", beta=0.25, gamma=0.5, tol=1e-10, max_iter=20,
                 output_dofs=(), output_names=(), F_ext=None, compile=True, moving_mass="effective",
                 implicit="mass"):
        if coupling not in COUPLINGS:
            raise GantryError("unknown coupling", field="coupling", value=coupling,
                              expected=", ".join(COUPLINGS))
        self.dt = check_positive("dt", dt, unit="s")
        lim = rk4_dt_limit(params, rigid_cable, trolley)
        if self.dt > lim:
            raise GantryError("time step too large for RK4 on the crane's fastest mode", field="dt",
                              value=self.dt, expected=f"dt <= {lim:.4g} s for these crane parameters")
        self.params = params
        self.support = support
        self.coupling = coupling
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.crane_model = build_crane_model(support.field, rigid_cable=rigid_cable, planar=planar,
                                             trolley=trolley)
        cm = self.crane_model
        self.nm = MovingNewmark(M, C, K, self.dt, support.dofs, beta, gamma)
        self.n = self.nm.n
        self.F_ext = np.zeros(self.n) if F_ext is None else np.asarray(F_ext, dtype=float)
        self.p_crane = cm.pack_params(params, np.zeros(cm.field.n_params))[:len(params.as_vector())]
        self.m_move = params.m_T + params.m_p
        self.out_dofs = np.asarray(output_dofs, dtype=int)
        self.out_names = tuple(output_names) if output_names else tuple(f"dof{d}" for d in self.out_dofs)
        self.trolley = trolley
        self.compile = compile
        if moving_mass not in ("effective", "total"):
            raise GantryError("unknown implicit moving-mass model", field="moving_mass", value=moving_mass,
                              expected="effective or total")
        self.moving_mass = moving_mass
        if implicit not in ("mass", "full"):
            raise GantryError("unknown implicit treatment", field="implicit", value=implicit, expected="mass or full")
        self.implicit = implicit
        self._build_step()

    def _build_step(self):
        """Build (or fetch from the process cache) the compiled coupling pass."""
        cm = self.crane_model
        key = (cm.field.cache_key, cm.options,
               self.p_crane.size, self.moving_mass, self.m_move if self.moving_mass == "total" else None,
               self.implicit, self.compile, self.coupling == "corrected")
        hit = _PASS_CACHE.get(key)
        if hit is None:
            hit = self._build_pass()
            _PASS_CACHE[key] = hit
        self._pass_fn, self._in_sizes, self._out_sizes, self._fused_fn = hit
        self._rhs_fn = cm.crane_rhs

    def _build_pass(self):
        """Compile the crane half of one coupling pass into a single native call.

        One call does the RK4 crane step over ``[t + t0, t + t0 + h]`` (the whole step, or
        one side of a node crossing) on the element it is given, evaluates the crane at
        the new time on the force element, and returns what Newmark needs there: the
        Woodbury-corrected load ``c_e`` of the moving element, so that
        ``q1 = y0 + Z_e c_e`` (see :class:`MovingNewmark`), and the contact force.

        Input vector: ``xc, G4 (4 x n_s), y0_e (n_s), u0 (3 x 3), u1, pf0, pf1,
        Ge (n_s x n_s), p_crane, P (8 x 4), t0, h, dt, a0, a1`` (matrices column-major).
        ``G4`` holds the element's rows of (q, v, a, a_new); ``P`` maps them to the support
        path at t (``s, sd, sdd_step``) and to ``s1, sd1, sdd1`` predicted at t + dt and
        ``hm, hc`` (Newmark's history terms) for the effective load (see :meth:`run`).
        """
        cm = self.crane_model
        nxc, ns, npf = cm.n_xc, cm.n_s, cm.field.n_params
        SX = ca.SX
        xc = SX.sym("xc", nxc)
        G4 = SX.sym("G4", 4, ns)
        y0e = SX.sym("y0e", ns)
        u0, u1 = SX.sym("u0", 3, 3), SX.sym("u1", 3)  # u0 columns: inputs at the RK4 stages
        pf0, pf1 = SX.sym("pf0", npf), SX.sym("pf1", npf)
        Ge = SX.sym("Ge", ns, ns)
        pc = SX.sym("pc", self.p_crane.size)
        Pm = SX.sym("P", 8, 4)
        t0, h, dt, a0, a1c = SX.sym("t0"), SX.sym("h"), SX.sym("dt"), SX.sym("a0"), SX.sym("a1")
        m = self.m_move
        G = ca.mtimes(Pm, G4)
        # RK4 with the support on the step's constant-acceleration path and the inputs
        # sampled at the stage times (a zero-order hold would make smooth drives first order)
        s0, sd0, sdd0 = G[0, :].T, G[1, :].T, G[2, :].T
        p0 = ca.vertcat(pc, pf0)

        c_rk = tableau("rk4")[2]

        def f(x, i):
            tt = t0 + c_rk[i] * h
            u = u0[:, RK4_STAGE_SAMPLE[i]]
            return cm.crane_rhs(x, s0 + tt * sd0 + 0.5 * tt**2 * sdd0, sd0 + tt * sdd0, sdd0, u, p0)[0]

        xc1 = rk_step(f, xc, h)
        # the force half is built on symbols (Jacobians need them) and then applied to
        # the predicted motion
        xcs = SX.sym("xc1", nxc)
        s1, sd1, sdd1, hm, hc = (SX.sym(nm_, ns) for nm_ in ("s1", "sd1", "sdd1", "hm", "hc"))
        xcd1, f_s, drive = cm.crane_rhs(xcs, s1, sd1, sdd1, u1, ca.vertcat(pc, pf1))
        names = cm.crane_state_names
        x1, xd1 = xcs[names.index("x_T")], xcs[names.index("x_T_dot")]
        xdd1 = xcd1[names.index("x_T_dot")]
        # interpolation at the contact point and its x-derivatives, from the field itself
        zs, xs = SX.sym("zs", ns), SX.sym("xs")
        Ns = ca.jacobian(ca.vertcat(*cm.field(xs, zs, pf1)), zs)
        dNs = ca.reshape(ca.jacobian(ca.vec(Ns), xs), 3, ns)
        ddNs = ca.reshape(ca.jacobian(ca.vec(dNs), xs), 3, ns)
        N, dN, ddN = (ca.substitute(E, xs, x1) for E in (Ns, dNs, ddNs))
        if self.moving_mass == "total":
            # the thesis' arrangement: (m_T + m_p) rides on the frame as a moving mass
            # (Eq. 12-16); unstable with an elastic cable (the payload is not rigidly there)
            Vm, Vc, Vk = m * N, (2 * m * xd1) * dN, m * (xd1**2 * ddN + xdd1 * dN)
        else:
            # exact linearisation of the crane force in the support motion: -J_a is the
            # crane's instantaneous effective mass (Schur complement: m_T + m_p for a rigid
            # cable, about m_T for an elastic one, ~0 along x for a free-rolling trolley)
            Vm = -ca.jacobian(f_s, sdd1)
            if self.implicit == "full":
                Vc, Vk = -ca.jacobian(f_s, sd1), -ca.jacobian(f_s, s1)
            else:  # velocity and displacement dependence of the crane force stay explicit
                Vc, Vk = SX.zeros(Vm.size1(), ns), SX.zeros(Vm.size1(), ns)
        if ns > 3:
            # f_s = N^T F (the crane touches at a point): factor every block as N^T V
            Proj = ca.solve(ca.mtimes(N, N.T), N)
            if self.moving_mass != "total":
                Vm, Vc, Vk = (ca.mtimes(Proj, X) for X in (Vm, Vc, Vk))
            U = N.T
            F_pt = ca.mtimes(Proj, f_s)
        else:
            if self.moving_mass == "total":
                Vm, Vc, Vk = (ca.mtimes(N.T, X) for X in (Vm, Vc, Vk))
            U = SX.eye(ns)
            F_pt = ca.mtimes(N, f_s)
        r = U.size2()
        # f_s holds the moving terms at the predicted motion; Newmark keeps them
        # implicit, so add them back here and put U V on the left-hand side
        b_e = f_s + ca.mtimes(U, ca.mtimes(Vm, sdd1 + hm) + ca.mtimes(Vc, sd1 + hc) + ca.mtimes(Vk, s1))
        B = Vk + a0 * Vm + a1c * Vc
        W = ca.mtimes(U, ca.solve(SX.eye(r) + ca.mtimes(B, ca.mtimes(Ge, U)), B))
        # Woodbury: q1 = y - Z_e W y_e, y = y0 + Z_e b_e, y_e = y0_e + G_e b_e
        c_e = b_e - ca.mtimes(W, y0e + ca.mtimes(Ge, b_e))
        force = ca.Function("force_part", [xcs, s1, sd1, sdd1, hm, hc, y0e, u1, pf1, Ge, pc, a0, a1c],
                            [xcd1, drive, c_e, F_pt])
        xcd1, drive, c_e, F_pt = force(xc1, *(G[i, :].T for i in range(3, 8)), y0e, u1, pf1, Ge, pc, a0, a1c)
        ins = [xc, G4, y0e, u0, u1, pf0, pf1, Ge, pc, Pm, t0, h, dt, a0, a1c]
        outs = [xc1, xcd1, drive, c_e, F_pt]
        fn = ca.Function("gantry_pass", ins, [ca.vertcat(*[ca.vec(o) for o in outs])])
        # one packed input, one dense packed output: each argument would cost a conversion
        n_in = sum(i.numel() for i in ins)
        vin = SX.sym("vin", n_in)
        parts, k0 = [], 0
        for i in ins:
            parts.append(ca.reshape(vin[k0:k0 + i.numel()], i.size1(), i.size2()))
            k0 += i.numel()
        tag = "".join(ch if ch.isalnum() else "x" for ch in cm.field.name)
        # common-subexpression elimination: ~12 % fewer instructions in the compiled pass
        flat = ca.Function(f"gantry_pass_{tag}_{nxc}", [vin], [ca.cse(ca.densify(fn(*parts)))])
        # both passes of the corrected scheme in one call: the second pass needs only the
        # moving element's rows of the first pass's Newmark solution,
        # q1_e = y0_e + G_e c_e, a_new_e = a0 q1_e - hm_e (hm = a0 q + a2 v + a3 a)
        pr = dict(zip(("xc", "G4", "y0e", "u0", "u1", "pf0", "pf1", "Ge", "pc", "P", "t0", "h", "dt", "a0", "a1"),
                      parts))
        out1 = fn(*parts)
        c1 = out1[2 * nxc + 1:2 * nxc + 1 + ns]
        G4p = pr["G4"]
        hm_e = ca.mtimes(pr["P"][6, :], G4p).T
        a_new = pr["a0"] * (pr["y0e"] + ca.mtimes(pr["Ge"], c1)) - hm_e
        G4b = ca.vertcat(G4p[0:3, :], a_new.T)
        parts2 = list(parts)
        parts2[1] = G4b
        flat2 = ca.Function(f"gantry_fused_{tag}_{nxc}", [vin], [ca.cse(ca.densify(fn(*parts2)))])
        fused = native_vector(flat2, enabled=self.compile) if self.coupling == "corrected" else None
        return native_vector(flat, enabled=self.compile), [i.numel() for i in ins], [nxc, nxc, 1, ns, 3], fused

    def static_state(self, x_T, xc0, u0=None):
        """Frame deflection under the crane at rest at ``x_T`` (fixed-point passes).

        Parameters
        ----------
        x_T : float
            Trolley position [m].
        xc0 : array_like
            Crane state at rest.
        u0 : array_like, optional
            Inputs at t = 0.
        """
        q = np.zeros(self.n + 1)
        e = self.support.locate(x_T)
        pf = np.concatenate([self.p_crane, self.support.params(e)])
        u0 = np.zeros(3) if u0 is None else u0
        Kl = spla.splu(self.nm.K.tocsc()[:self.n, :self.n])
        idx = self.nm.idx[e]
        for _ in range(3):
            s = q[idx]
            _, f_s, _ = self._rhs_fn(xc0, s, np.zeros_like(s), np.zeros_like(s), u0, pf)
            F = self.nm.pad(self.F_ext)
            F[idx] += np.asarray(f_s).ravel()
            q[:self.n] = Kl.solve(F[:self.n])
        return q[:self.n]

    # -- the run --------------------------------------------------------------------------
    def run(self, xc0, t_end, inputs, *, q0=None, v0=None, progress=None, energy=False, structure_load=None):
        """Integrate from t = 0 to ``t_end``.

        Parameters
        ----------
        xc0 : array_like
            Initial crane state ``(c, c_dot)`` in the crane model's order
            (``crane_model.crane_state_names``).
        t_end : float
            End time [s].
        inputs : callable
            ``inputs(t) -> (u0, f_z, f_h)``: drive force [N] or acceleration [m/s^2],
            lateral force [N], hoist force [N]. RK4 samples it at its stage times, taking
            the right limit at the start of a step and the left limit at its end, so
            smooth drives keep the scheme's order and drives that jump on the time grid
            (bang-bang, trapezoidal accelerations) are integrated exactly.
        q0, v0 : ndarray, optional
            Initial frame displacement and velocity on the free DOFs; default: static
            deflection under the crane at rest, zero velocity.
        progress : bool, optional
            Show a progress bar (default: when the run has more than 4000 steps).
        structure_load : callable, optional
            ``structure_load(t) -> (n,)``: a time-varying load on the structure's free DOFs
            [N], added to the constant ``F_ext``.
        energy : bool
            Record the total mechanical energy (frame strain + kinetic, crane kinetic +
            potential) in ``info["energy"]`` [J] (one extra call per step).

        Returns
        -------
        CraneRun
        """
        t_end = check_positive("t_end", t_end, unit="s")
        if t_end < self.dt:
            raise GantryError("end time shorter than one step", field="t_end", value=t_end,
                              expected=f">= dt = {self.dt}")
        nst = int(round(t_end / self.dt))
        dt = self.dt
        time = np.arange(nst + 1) * dt
        # inputs at the RK4 stage times (one-sided at the step ends) and at the time levels
        if not callable(inputs):
            raise GantryError("inputs must be a function of time", field="inputs", value=type(inputs).__name__,
                              expected="inputs(t) -> (u0, f_z, f_h)")
        Ustage = stage_inputs(inputs, nst, dt)
        Uin = np.array([inputs(t) for t in time.tolist()], dtype=float)
        if not (np.all(np.isfinite(Ustage)) and np.all(np.isfinite(Uin))):
            raise GantryError("the inputs are not finite", field="inputs", value="non-finite",
                              expected="finite drive values")
        st = self.start(xc0, Uin[0], q0=q0, v0=v0, structure_load=structure_load)
        rec = _CraneRecord(self, st, nst, energy)
        Ust9 = np.ascontiguousarray(Ustage.reshape(nst, 9))
        bar = _progress(progress, nst)
        try:
            for k in range(1, nst + 1):
                st.step(k, Ust9[k - 1], Uin[k])
                rec.add(k, st)
                if k % st.check_every == 0 or k == nst:
                    st.check(k, rec.crane)
                    if bar is not None:
                        bar.update(st.check_every)
        except SimulationError as exc:
            if exc.field != "x_T" or "left the top beam" not in str(exc):
                raise
            # the trolley reached the end of the beam: return what was computed, marked
            return rec.run(time, upto=k, message=str(exc))
        finally:
            if bar is not None:
                bar.close()
        return rec.run(time)

    def start(self, xc0, u0, *, q0=None, v0=None, structure_load=None):
        """The coupled state at t = 0, ready to step (see :class:`CoupledStepper`).

        Parameters
        ----------
        xc0 : array_like
            Initial crane state in ``crane_model.crane_state_names`` order.
        u0 : array_like
            The three inputs at t = 0 (for the initial acceleration).
        q0, v0 : ndarray, optional
            Frame displacement and velocity on the free DOFs; default the static
            deflection under the crane at rest, zero velocity.
        structure_load : callable, optional
            ``structure_load(t) -> (n,)``, added to ``F_ext`` [N].

        Returns
        -------
        CoupledStepper
        """
        return CoupledStepper(self, xc0, u0, q0=q0, v0=v0, structure_load=structure_load)

    def _energy(self, X, xc, e):
        """Frame strain + kinetic energy plus the crane's kinetic + potential energy [J]."""
        n = self.n
        q, v = X[0, :n], X[1, :n]
        Ef = 0.5 * v @ (self.nm.M @ v) + 0.5 * q @ (self.nm.K @ q) - self.F_ext @ q
        cm = self.crane_model
        nc = cm.n_c
        idx = self.nm.idx[e]
        qq = np.concatenate([X[0, idx], xc[:nc]])
        qd = np.concatenate([X[1, idx], xc[nc:]])
        T, V = cm.energy(qq, qd, np.concatenate([self.p_crane, self.support.params(e)]))
        return float(Ef + float(T) + float(V))

    @staticmethod
    def _check_state(xc, X, names, iphi, k, dt, crane, every):
        """Stop on a non-finite state or a swing near the spherical singularity."""
        if not (np.isfinite(xc).all() and np.isfinite(X[0]).all()):
            bad = np.flatnonzero(~np.isfinite(crane[max(k - every, 0):k + 1]).all(axis=1))
            k0 = max(k - every, 0) + (int(bad[0]) if bad.size else every)
            raise SimulationError("the state became non-finite", field="state",
                                  value=f"at t = {k0 * dt:.4g} s, crane {dict(zip(names, np.round(xc, 6)))}",
                                  expected="finite values (reduce dt?)")
        if iphi is not None and abs(xc[iphi]) >= math.pi / 2:
            raise SimulationError("the run diverged: the out-of-plane swing passed 90 deg, which a continuous "
                                  "motion cannot do (unstable time step or coupling?)", field="phi",
                                  value=f"{math.degrees(xc[iphi]):.4g} deg at t = {k * dt:.4g} s",
                                  expected="|phi| < 85 deg")
        if iphi is not None and abs(xc[iphi]) > math.radians(85.0):
            raise SimulationError("the out-of-plane swing angle approaches the spherical-coordinate singularity",
                                  field="phi", value=f"{math.degrees(xc[iphi]):.2f} deg at t = {k * dt:.4g} s",
                                  expected="|phi| < 85 deg")

    def _scatter_full(self, e, f):
        F = np.zeros(self.n + 1)
        F[self.nm.idx[e]] += f
        return F[:self.n]

    @staticmethod
    def _check_phi(phi, t):
        if abs(phi) > math.radians(85.0):
            raise SimulationError("the out-of-plane swing angle approaches the spherical-coordinate singularity",
                                  field="phi", value=f"{math.degrees(phi):.2f} deg at t = {t:.4g} s",
                                  expected="|phi| < 85 deg")


class CoupledStepper:
    """The state of a coupled run and its one-step update (the loop body of the scheme).

    Built by :meth:`CoupledSimulator.start`. ``step(k, u_stages, u_end)`` advances from
    ``t_(k-1)`` to ``t_k``; ``xc`` (crane state), ``X`` (frame rows ``q, v, a, a_new`` on
    the padded free DOFs) and ``e`` (element under the trolley) hold the new state, and
    ``last`` the step's outputs (``x_T_ddot``, drive force, contact force, passes).

    Parameters
    ----------
    sim : CoupledSimulator
        The simulator.
    xc0 : array_like
        Initial crane state.
    u0 : array_like
        The three inputs at t = 0.
    q0, v0 : ndarray, optional
        Initial frame displacement and velocity (default static deflection, at rest).
    structure_load : callable, optional
        Time-varying load on the free DOFs [N].
    """

    check_every = 50

    def __init__(self, sim, xc0, u0, *, q0=None, v0=None, structure_load=None):
        self.sim = sim
        self.k = 0  # time level of the state
        cm, nm, sup = sim.crane_model, sim.nm, sim.support
        dt = sim.dt
        u0 = np.asarray(u0, dtype=float)
        xc = np.asarray(xc0, dtype=float).ravel().copy()
        if xc.size != cm.n_xc or not np.all(np.isfinite(xc)):
            raise GantryError("wrong or non-finite crane state", field="xc0", value=xc.size,
                              expected=f"{cm.n_xc} finite values: {', '.join(cm.crane_state_names)}")
        names = cm.crane_state_names
        self.names = names
        self.ix = ix = names.index("x_T")
        self.iphi = names.index("phi") if "phi" in names else None
        if self.iphi is not None:
            sim._check_phi(xc[self.iphi], 0.0)
        e = sup.locate(xc[ix], 0.0)
        n = sim.n
        self.n = n
        X = np.zeros((4, n + 1))  # rows q, v, a, a_new; entry n is the dummy slot (always 0)
        X[0, :n] = sim.static_state(xc[ix], xc, u0) if q0 is None else np.asarray(q0, float)
        if v0 is not None:
            X[1, :n] = np.asarray(v0, float)
        pc = sim.p_crane
        a0c, a1c, a2, a3, a4, a5, a6, a7 = nm.a
        beta = nm.beta
        # Gathered element rows X[:, idx] = (q, v, a, a_new) map to the pass inputs by P:
        # (s, sd, sdd_step) at t: sdd_step = a (thesis) or the step's mean acceleration
        # (iterated, exact for beta = 1/4); (s1, sd1, sdd1) Newmark-predicted at t1;
        # (hm, hc) = (a0 q + a2 v + a3 a, a1 q + a4 v + a5 a) at t for the effective load
        self.iterated = sim.coupling != "thesis"
        self.fixed = sim.coupling == "corrected"
        P = np.array([[1, 0, 0, 0], [0, 1, 0, 0],
                      [0, 0, 0.5, 0.5] if self.iterated else [0, 0, 1, 0],
                      [1, dt, dt * dt * (0.5 - beta), dt * dt * beta],
                      [0, 1, a6, a7],
                      [0, 0, 0, 1],
                      [a0c, a2, a3, 0],
                      [a1c, a4, a5, 0]], float)
        self.ixd = ixd = names.index("x_T_dot")
        # initial acceleration (Eq. 61) from the equations of motion at t = 0
        idx = nm.idx[e]
        G = X[:, idx]
        pf = sup.params(e)
        xcd0, f_s0, drive0 = (np.asarray(o).ravel() for o in
                              sim._rhs_fn(xc, G[0], G[1], G[2], u0, np.concatenate([pc, pf])))
        N, dN, ddN = sup.shapes(e, xc[ix])
        m = sim.m_move
        Vm, Vc, Vk = m * N, 2 * m * xc[ixd] * dN, m * (xc[ixd] ** 2 * ddN + xcd0[ixd] * dN)
        F0 = nm.pad(sim.F_ext if structure_load is None
                    else sim.F_ext + np.asarray(structure_load(0.0), dtype=float))
        F0[idx] += f_s0 + N.T @ (Vc @ G[1] + Vk @ G[0])
        X[2, :n] = nm.initial_acceleration(X[0, :n], X[1, :n], F0[:n], e, N.T, Vm, Vc, Vk)
        self.X, self.xc, self.e = X, xc, e
        self.structure_load = structure_load
        # step outputs: x_T_ddot, drive force, contact force (x, y, z), passes
        self.last = (float(xcd0[ixd]), float(drive0[0]), np.linalg.lstsq(N.T, f_s0, rcond=None)[0], 1)

        # views into the native call's input buffer, filled in place
        fn = sim._pass_fn
        fused = sim._fused_fn if sim.coupling == "corrected" else None
        if fused is not None and hasattr(fused, "share_input") and hasattr(fn, "inbuf"):
            fused.share_input(fn)
        self.fn, self.fused = fn, fused
        vin = getattr(fn, "inbuf", None)
        if vin is None:
            vin = np.zeros(sum(sim._in_sizes))
        self.vin = vin
        cuts = np.cumsum([0] + sim._in_sizes)
        (self.v_xc, v_G4, self.v_y0e, self.v_u0, self.v_u1, self.v_pf0, self.v_pf1, self.v_Ge, v_pc, v_P,
         self.v_t0, self.v_h, v_dt, v_a0, v_a1) = (vin[cuts[i]:cuts[i + 1]] for i in range(15))
        ns = sup.n_s
        v_pc[:] = pc
        v_P[:] = P.ravel(order="F")
        self.v_t0[0], self.v_h[0], v_dt[0], v_a0[0], v_a1[0] = 0.0, dt, dt, a0c, a1c
        self.G4 = v_G4.reshape(ns, 4).T  # column-major (4 x ns) view: G4[r] is row r
        self.oc = np.cumsum([0] + sim._out_sizes)
        self.Hm = np.array([[a0c, a2, a3], [a1c, a4, a5]])
        self.F_base = nm.pad(sim.F_ext)
        self.yF = nm.solve_padded(self.F_base)
        self.lo = [float(v) for v in sup.x_nodes_lo]
        self.hi = [float(v) for v in sup.x_nodes_hi]
        self.max_it = {"thesis": 1, "corrected": 2}.get(sim.coupling, sim.max_iter)
        self.tol = sim.tol if not self.fixed else -1.0
        self.loaded = -1  # element whose parameters and Woodbury block sit in the input buffer

    def _load_element(self, el):
        sup, nm = self.sim.support, self.sim.nm
        self.v_pf0[:] = sup.params(el)
        self.v_pf1[:] = self.v_pf0
        self.v_Ge[:] = nm.G[el].ravel(order="F")

    def _crane_part(self, idx, y0, e, split):
        """One crane pass over the step on element ``e`` with its node crossing; ``split``
        (tau, stage inputs after tau) splits the crane step at an input switch first."""
        fn, vin, oc, ix = self.fn, self.vin, self.oc, self.ix
        nm, sup = self.sim.nm, self.sim.support
        lo, hi, dt = self.lo, self.hi, self.sim.dt
        X, xc = self.X, self.xc
        if split is not None:
            tau, u_b = split
            u_a = self.v_u0.copy()
            self.v_h[0] = tau
            o = fn(vin)
            if not lo[e] <= o[ix] < hi[e]:
                raise SimulationError("an input switch and a node crossing fall in the same step",
                                      field="dt", value=f"{dt} s at t = {self.k * dt:.6g} s",
                                      expected="a time step that separates them (or the reduced simulator)")
            self.v_xc[:] = o[oc[0]:oc[1]]
            self.v_u0[:] = u_b
            self.v_t0[0], self.v_h[0] = tau, dt - tau
            o = fn(vin)
            self.v_t0[0], self.v_h[0] = 0.0, dt
            self.v_xc[:] = xc
            self.v_u0[:] = u_a
            e1 = e
            if not lo[e] <= o[ix] < hi[e]:
                raise SimulationError("an input switch and a node crossing fall in the same step",
                                      field="dt", value=f"{dt} s at t = {self.k * dt:.6g} s",
                                      expected="a time step that separates them (or the reduced simulator)")
            return o, e1
        o = fn(vin)
        e1 = e
        if not lo[e] <= o[ix] < hi[e]:  # crossed into another element during the step
            e1 = sup.locate(o[ix], self.k * dt)
            idx1 = nm.idx[e1]
            # split the crane step at the node: the FE curvature (u'', in the
            # centrifugal term u'' x_dot^2) jumps there; one step across it
            # would cost an O(dt) error per crossing
            xb = hi[e] if o[ix] >= hi[e] else lo[e]
            tau = dt * min(max((xb - xc[ix]) / (o[ix] - xc[ix]), 0.0), 1.0)
            self.v_h[0] = tau
            o = fn(vin)  # first part on element e (only the crane state is used)
            self.v_xc[:] = o[oc[0]:oc[1]]
            self.G4[:] = X[:, idx1]
            self.v_y0e[:] = y0[idx1]
            self._load_element(e1)
            self.v_t0[0], self.v_h[0] = tau, dt - tau
            o = fn(vin)
            # restore the buffer for a further pass, which starts again on e
            self.v_t0[0], self.v_h[0] = 0.0, dt
            self.v_xc[:] = xc
            self._load_element(e)
            self.v_y0e[:] = y0[idx]
        return o, e1

    def step(self, k, u_stages, u_end, split=None):
        """Advance from ``t_(k-1)`` to ``t_k``.

        Parameters
        ----------
        k : int
            Index of the new time level.
        u_stages : array_like
            The three inputs at the RK4 stages (9 values, stage-major).
        u_end : array_like
            The three inputs at ``t_k``.
        split : tuple, optional
            ``(tau, u_stages_after)``: the inputs switch at ``t_(k-1) + tau``; the crane
            step is split there (exact for piecewise-constant inputs).
        """
        sim, nm = self.sim, self.sim.nm
        dt, n = sim.dt, self.n
        X, e = self.X, self.e
        oc, ix = self.oc, self.ix
        a0c = nm.a[0]
        a6, a7 = nm.a[6], nm.a[7]
        self.k = k
        self.v_u0[:] = u_stages  # column-major (3 x 3): stage-major rows
        self.v_u1[:] = u_end
        X[3] = X[2]  # first guess of a_new (the thesis scheme keeps it)
        idx = nm.idx[e]
        if self.loaded != e:
            self._load_element(e)
            self.loaded = e
        self.v_xc[:] = self.xc
        # the constant-matrix part of the effective load and its solution, once a
        # step; each pass adds the moving element through Z_e = A0^{-1} P_e only
        if self.structure_load is not None:
            self.F_base[:n] = sim.F_ext + np.asarray(self.structure_load(k * dt), dtype=float)
            self.yF = nm.solve_padded(self.F_base)
        H = self.Hm @ X[:3]
        if nm.AS is not None:
            y0 = self.yF + nm.AS @ H.ravel()[:nm.AS.shape[1]]
        else:
            y0 = nm.solve_padded(self.F_base + nm.S @ H.ravel()[:nm.S.shape[1]])
        r_a = -H[0]  # a_new = a0 q1 - (a0 q + a2 v + a3 a)
        self.v_y0e[:] = y0[idx]
        xc_prev = q_prev = None
        done = False
        if self.fused is not None and split is None:
            # both passes in one call; a node crossing falls back to the per-pass path
            self.G4[:] = X[:, idx]
            o = self.fused(self.vin)
            if self.lo[e] <= o[ix] < self.hi[e]:
                xc1 = o[oc[0]:oc[1]].copy()
                q1 = y0 + nm.Z[e] @ o[oc[3]:oc[4]]
                a_1 = a0c * q1 + r_a
                e1, it, done = e, 1, True
        if not done:
            for it in range(self.max_it):
                self.G4[:] = X[:, idx]
                o, e1 = self._crane_part(idx, y0, e, split)
                xc1 = o[oc[0]:oc[1]].copy()
                q1 = y0 + nm.Z[e1] @ o[oc[3]:oc[4]]
                a_1 = a0c * q1 + r_a
                if not self.iterated:
                    break
                if not self.fixed:
                    # converged when neither the crane state nor the frame displacement
                    # moves (accelerations carry a0 ~ 1/dt^2 times the round-off of q)
                    tol = self.tol
                    if xc_prev is not None and np.max(np.abs(xc1 - xc_prev)) <= tol * (1.0 + np.max(np.abs(xc1))) \
                            and np.max(np.abs(q1 - q_prev)) <= tol * (1e-12 + np.max(np.abs(q1))):
                        break
                    xc_prev, q_prev = xc1, q1
                X[3] = a_1
            else:
                if not self.fixed:
                    raise SimulationError("the iterated coupling did not converge", field="coupling",
                                          value=f"{sim.max_iter} iterations at t = {k * dt:.4g} s",
                                          expected="a smaller dt, or coupling='corrected'")
        X[1] += a6 * X[2]
        X[1] += a7 * a_1
        X[0] = q1
        X[2] = a_1
        X[:, n] = 0.0
        self.xc, self.e = xc1, e1
        self.last = (o[oc[1] + self.ixd], o[oc[2]], o[oc[4]:oc[5]], it + 1)

    def check(self, k, crane_hist=None):
        """Stop on a non-finite state or a swing near the spherical singularity.

        Parameters
        ----------
        k : int
            Current time level.
        crane_hist : ndarray, optional
            Recorded crane history (locates the first non-finite sample).
        """
        hist = crane_hist if crane_hist is not None else self.xc[None, :]
        self.sim._check_state(self.xc, self.X, self.names, self.iphi, k, self.sim.dt, hist, self.check_every)

    def energy(self):
        """Total mechanical energy of frame and crane now [J]."""
        return self.sim._energy(self.X, self.xc, self.e)


class _CraneRecord:
    """Preallocated histories of a coupled run (the :class:`CraneRun` arrays)."""

    def __init__(self, sim, st, nst, energy):
        self.sim = sim
        names = st.names
        self.col = [CraneRun.CRANE_NAMES.index(nm_) for nm_ in names]
        self.col_sl = slice(0, 8) if list(self.col) == list(range(8)) else self.col
        self.crane = np.zeros((nst + 1, 8))
        self.xdd = np.zeros(nst + 1)
        self.drv = np.zeros(nst + 1)
        self.outs = np.zeros((nst + 1, len(sim.out_dofs)))
        self.cf = np.zeros((nst + 1, 3))
        self.its = np.ones(nst + 1, dtype=int)
        self.E = np.zeros(nst + 1) if energy else None
        self.names = names
        self.nst = nst
        self.crane[0, self.col] = st.xc
        self.add(0, st)

    def add(self, k, st):
        """Record time level ``k`` from the stepper's state and last step outputs."""
        self.crane[k, self.col_sl] = st.xc
        self.xdd[k], self.drv[k], self.cf[k], self.its[k] = st.last
        self.outs[k] = st.X[0, self.sim.out_dofs]
        if self.E is not None:
            self.E[k] = st.energy()

    def run(self, time, upto=None, message=None):
        """The :class:`CraneRun` of the recorded histories (the first ``upto`` levels of a
        run that stopped early, marked ``info["truncated"]``)."""
        sim = self.sim
        n = len(time) if upto is None else int(upto)
        info = {"coupling": sim.coupling, "dt": sim.dt, "n_steps": n - 1, "n_free": sim.n,
                "crane_state_names": self.names, "trolley": sim.trolley, "truncated": upto is not None}
        if message is not None:
            info["message"] = message
        if self.E is not None:
            info["energy"] = self.E[:n]
        return CraneRun(time[:n], self.crane[:n], self.xdd[:n], self.drv[:n], self.outs[:n], sim.out_names,
                        self.cf[:n], self.its[:n], info)


def _progress(progress, n):
    if progress is None:
        progress = n > 4000
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=n, unit="step", desc="coupled", leave=False)
