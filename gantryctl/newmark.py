"""Newmark-beta integration of ``M q'' + C q' + K q = F`` with a moving element.

Standard Newmark (Bathe, *Finite Element Procedures*, Table 9.3; thesis Sec. 2.4.1 and
4.5 with Table 4.1's constants ``a0..a7``), evaluated at ``t_{n+1}``::

    A_{n+1} = K_{n+1} + a0 M_{n+1} + a1 C_{n+1}
    b_{n+1} = F_{n+1} + M_{n+1} (a0 q + a2 q' + a3 q'') + C_{n+1} (a1 q + a4 q' + a5 q'')
    q_{n+1} = A_{n+1}^{-1} b_{n+1}
    q''_{n+1} = a0 (q_{n+1} - q) - a2 q' - a3 q'';   q'_{n+1} = q' + a6 q'' + a7 q''_{n+1}

The thesis' Eq. 64 drops the damping term of ``b`` and Eq. 17 prints ``dt^3/2`` for
``dt^3/6``; both are corrected here (standard form).

The solver works with the increment ``D = q_{n+1} - q``, which is the same equation with
``A q`` moved to the right-hand side::

    A_{n+1} D = F_{n+1} - K_{n+1} q + M_{n+1} (a2 q' + a3 q'') + C_{n+1} (a4 q' + a5 q'')

It avoids the cancellation between ``a0 M q`` and ``A q_{n+1}`` (``a0 = 1/(beta dt^2)``
is large), so round-off stays relative to the step's change, not to the displacement.

**Time-varying matrices cheaply.** ``M, C, K`` are constant except on the element under
the trolley, where a moving mass adds ``U Vm``, ``U Vc`` and ``U Vk`` with ``U = Ng^T``
(12 x r, r = 3, see :func:`gantryctl.loads.moving_mass_factors`). The effective matrix
changes by ``P_e U B P_e^T`` with ``B = Vk + a0 Vm + a1 Vc``. ``A0 = K + a0 M + a1 C``
is factored **once**; ``Z_e = A0^{-1} P_e`` is precomputed for each element the trolley
may visit; each step then applies the Woodbury identity::

    A^{-1} b = y - Z_e U (I_r + B G_e U)^{-1} B y_e,   y = A0^{-1} b,  G_e = P_e^T Z_e

The r x r capacitance solves do not depend on the state, so for a prescribed trajectory
they are done vectorised over blocks of steps before the time loop, leaving two 12-sized
products per step. ``method="refactor"`` assembles and factors the full effective matrix
every step: the plain reference the low-rank path is tested against.

All state vectors carry one trailing dummy entry that stays zero: restrained DOFs of a
moving element map to it, so gathers and scatters need no masks in the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg.lapack import dpbtrs
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .errors import GantryError, SimulationError, check_positive

try:  # direct CSR kernel: y += A x without the operator overhead (~2 us instead of ~5 us)
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec_kernel
except ImportError:  # pragma: no cover
    _csr_matvec_kernel = None

__all__ = [
    "NewmarkConstants",
    "MovingChunk",
    "NewmarkRun",
    "NewmarkSolver",
    "rayleigh_damping",
]

@dataclass(frozen=True)
class NewmarkConstants:
    """Newmark parameters and the integration constants of Table 4.1.

    Parameters
    ----------
    dt : float
        Time step [s].
    beta, gamma : float
        Newmark parameters [-]; 1/4 and 1/2 (constant average acceleration,
        unconditionally stable, no numerical damping) by default. Unconditional
        stability needs ``gamma >= 1/2`` and ``beta >= (gamma + 1/2)^2 / 4``.
    """

    dt: float
    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "dt", check_positive("dt", self.dt, unit="s"))
        object.__setattr__(self, "beta", check_positive("beta", self.beta))
        g = float(self.gamma)
        if not math.isfinite(g) or g < 0:
            raise GantryError("must be finite and >= 0", field="gamma", value=self.gamma, expected=">= 0 (1/2 standard)")
        object.__setattr__(self, "gamma", g)

    @property
    def a(self):
        """The constants ``(a0, ..., a7)`` of Table 4.1 as a tuple."""
        dt, b, g = self.dt, self.beta, self.gamma
        return (1.0 / (b * dt * dt), g / (b * dt), 1.0 / (b * dt), 1.0 / (2.0 * b) - 1.0,
                g / b - 1.0, 0.5 * dt * (g / b - 2.0), dt * (1.0 - g), g * dt)

    @property
    def unconditionally_stable(self):
        """True when the parameters give an unconditionally stable scheme."""
        return self.gamma >= 0.5 and self.beta >= 0.25 * (self.gamma + 0.5) ** 2 - 1e-15


def rayleigh_damping(model, zeta, *, modes=(0, 1)):
    """Rayleigh coefficients from the frame's two lowest modes (Eq. 53-54).

    Parameters
    ----------
    model : FEModel
        The assembled frame (without any moving mass).
    zeta : float
        Damping ratio [-] at both control modes; 0 gives no damping.
    modes : (int, int)
        Indices of the two control modes (0-based, ascending frequency).

    Returns
    -------
    alpha : float
        Mass-proportional coefficient [1/s] (``C = alpha M + beta K``).
    beta : float
        Stiffness-proportional coefficient [s].
    omegas : tuple of float
        The two control circular frequencies [rad/s] (empty when ``zeta == 0``).
    """
    from .fe.assemble import modal_analysis, rayleigh_coefficients

    z = float(zeta)
    if not math.isfinite(z) or not 0.0 <= z < 1.0:
        raise GantryError("damping ratio out of range", field="damping", value=zeta, expected="0 <= zeta < 1")
    if z == 0.0:
        return 0.0, 0.0, ()
    i, j = (int(m) for m in modes)
    md = modal_analysis(model, max(i, j) + 1)
    w1, w2 = float(md.omega[i]), float(md.omega[j])
    a, b = rayleigh_coefficients(w1, w2, z)
    return a, b, (w1, w2)


@dataclass
class MovingChunk:
    """Per-step inputs of the moving element for a block of consecutive time levels.

    Attributes
    ----------
    elem : ndarray of int, shape (n,)
        Index into the solver's moving-element table at each time level.
    f : ndarray, shape (n, 12)
        Element nodal loads in global axes [N, N m] at each time level.
    U : ndarray, shape (n, 12, r), optional
        Left factor of the moving blocks (``Ng^T`` for a moving mass); None for a moving force.
    Vm, Vc, Vk : ndarray, shape (n, r, 12), optional
        Right factors: the element adds ``U Vm`` to M, ``U Vc`` to C and ``U Vk`` to K.
    """

    elem: np.ndarray
    f: np.ndarray
    U: np.ndarray | None = None
    Vm: np.ndarray | None = None
    Vc: np.ndarray | None = None
    Vk: np.ndarray | None = None

    @property
    def n(self):
        """Number of time levels in the chunk."""
        return int(np.shape(self.elem)[0])

    @property
    def has_blocks(self):
        """True when the element changes the matrices (moving mass)."""
        return self.U is not None


@dataclass
class NewmarkRun:
    """Output of :meth:`NewmarkSolver.run`.

    Attributes
    ----------
    out : ndarray, shape (n_steps + 1, n_out)
        Displacements at the requested DOFs at every time level [m, rad].
    q, v, a : ndarray, shape (n_free,)
        Final displacement, velocity and acceleration on the free DOFs.
    states : ndarray, shape (n_steps + 1, n_free), optional
        Every displacement vector, when asked for.
    """

    out: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    states: np.ndarray | None = None


def _pad(A, n1):
    """Sparse ``A`` (n x m) in the top-left corner of an n1 x m1 zero matrix (csr)."""
    A = sp.coo_matrix(A)
    return sp.csr_matrix((A.data, (A.row, A.col)), shape=(n1, n1))


class NewmarkSolver:
    """Newmark-beta on the free DOFs with a constant part factored once.

    Internally the DOFs are renumbered by reverse Cuthill-McKee, so the constant effective
    matrix of a frame is narrowly banded; all inputs and outputs use the caller's
    numbering.

    Parameters
    ----------
    M, C, K : sparse matrix, shape (n, n)
        Constant mass [kg], damping [N s/m] and stiffness [N/m] on the free DOFs.
    constants : NewmarkConstants
        Time step and Newmark parameters.
    moving_dofs : array_like of int, shape (n_el, 12)
        Free-DOF index of each DOF of each element the moving load may visit (-1 where
        the DOF is restrained), in element DOF order.
    solver : {"auto", "banded", "dense", "splu"}
        How the constant effective matrix ``A0 = K + a0 M + a1 C`` is factored: banded
        Cholesky (LAPACK ``dpbtrf``/``dpbtrs`` after the renumbering; needs a symmetric
        positive definite ``A0``), an explicit dense inverse, or a sparse LU (SuperLU).
        ``"auto"`` takes the banded Cholesky when ``A0`` is symmetric positive definite
        and narrowly banded, SuperLU otherwise.
    dof_names : sequence of str, optional
        Names of the free DOFs, for error messages ("node 12 uy").
    """

    def __init__(self, M, C, K, constants: NewmarkConstants, moving_dofs, *, solver="auto", dof_names=None):
        if not isinstance(constants, NewmarkConstants):
            raise GantryError("need NewmarkConstants", field="constants", value=type(constants).__name__,
                              expected="NewmarkConstants(dt, beta, gamma)")
        M, C, K = (sp.csr_matrix(X, dtype=float) for X in (M, C, K))
        n = K.shape[0]
        for name, X in (("M", M), ("C", C), ("K", K)):
            if X.shape != (n, n):
                raise GantryError("matrices must be square and of one size", field=name, value=X.shape,
                                  expected=f"({n}, {n})")
            if not np.all(np.isfinite(X.data)):
                raise GantryError("matrix contains non-finite entries", field=name, value="non-finite",
                                  expected="finite numbers")
        md = np.asarray(moving_dofs, dtype=int)
        if md.ndim != 2 or md.shape[1] != 12 or md.min(initial=0) < -1 or md.max(initial=0) >= n:
            raise GantryError("moving-element DOF table must be (n_el, 12) free indices or -1",
                              field="moving_dofs", value=md.shape, expected=f"(n_el, 12) in -1..{n - 1}")
        if solver not in ("auto", "banded", "dense", "splu"):
            raise GantryError("unknown linear solver", field="solver", value=solver,
                              expected="auto, banded, dense or splu")
        self.constants = constants
        self.n = n
        a0, a1 = constants.a[:2]
        A = (K + a0 * M + a1 * C).tocsr()
        perm = reverse_cuthill_mckee(A, symmetric_mode=False).astype(int) if n > 1 else np.arange(n)
        iperm = np.empty(n, dtype=int)
        iperm[perm] = np.arange(n)
        self.perm, self.iperm = perm, iperm
        # internal (renumbered) matrices: x_int[i] = x[perm[i]]
        self.M, self.C, self.K = (X[perm][:, perm].tocsr() for X in (M, C, K))
        self.A = A[perm][:, perm].tocsc()
        self.dof_names = [list(dof_names)[i] for i in perm] if dof_names is not None else None
        md = np.where(md >= 0, iperm[np.clip(md, 0, None)], -1)
        n1 = n + 1
        self.gidx = np.where(md >= 0, md, n)  # padded indices
        self.emask = md >= 0
        self._Ainv = self._lu = self._cb = None
        self.solver = self._factor(solver)
        cols = np.unique(md[md >= 0])
        E = np.zeros((n, cols.size))
        E[cols, np.arange(cols.size)] = 1.0
        W = np.zeros((n1, cols.size + 1))
        W[:n, :cols.size] = self._solve_matrix(E)
        pos = np.full(n1, cols.size)
        pos[cols] = np.arange(cols.size)
        self.Z = np.ascontiguousarray(W[:, pos[self.gidx]].transpose(1, 0, 2))  # (n_el, n1, 12)
        self.Z *= self.emask[:, None, :]
        # G_e = P_e^T Z_e: the 12x12 block of A0^{-1} on the element (row n of Z is zero)
        self.G = np.take_along_axis(self.Z, self.gidx[:, :, None], axis=1)
        S = sp.hstack([_pad(self.M, n1), _pad(self.C, n1), -_pad(self.K, n1)]).tocsr()
        S.sort_indices()
        self._S = S

    def _factor(self, solver):
        """Factor the (renumbered) constant effective matrix; returns the solver used."""
        A, n = self.A, self.n
        if solver in ("auto", "banded"):
            coo = A.tocoo()
            scale = float(np.abs(coo.data).max(initial=0.0))
            sym = abs(A - A.T).max() <= 1e-13 * scale if n else True
            bw = int(np.abs(coo.row - coo.col).max(initial=0))
            if sym and (solver == "banded" or bw <= max(64, n // 4)):
                up = coo.row <= coo.col
                ab = np.zeros((bw + 1, n))
                ab[bw + coo.row[up] - coo.col[up], coo.col[up]] = coo.data[up]
                try:
                    self._cb = sla.cholesky_banded(ab, lower=False)
                    return "banded"
                except np.linalg.LinAlgError:
                    if solver == "banded":
                        raise SimulationError("the effective matrix K + a0 M + a1 C is not positive definite",
                                              field="solver", value="banded",
                                              expected="a supported frame, or solver='splu'") from None
            elif solver == "banded":
                raise GantryError("banded Cholesky needs a symmetric effective matrix", field="solver",
                                  value="banded", expected="symmetric M, C, K, or solver='splu'")
        if solver == "dense":
            try:
                Ainv = np.zeros((n + 1, n + 1))
                Ainv[:n, :n] = np.linalg.inv(A.toarray())
            except np.linalg.LinAlgError:
                raise SimulationError("the effective stiffness K + a0 M + a1 C is singular", field="frame",
                                      expected="a supported frame (see gantryctl modal)") from None
            self._Ainv = Ainv
            return "dense"
        try:
            self._lu = spla.splu(A)
        except RuntimeError as exc:
            raise SimulationError(f"the effective stiffness cannot be factored ({exc})", field="frame",
                                  expected="a supported frame (see gantryctl modal)") from None
        return "splu"

    def _solve_matrix(self, E):
        """``A0^{-1} E`` for a dense (n, k) right-hand side (internal numbering)."""
        if self._cb is not None:
            return sla.cho_solve_banded((self._cb, False), E)
        if self._Ainv is not None:
            return self._Ainv[:self.n, :self.n] @ E
        return self._lu.solve(E)

    def to_internal(self, x):
        """A free-DOF vector (or (..., n) array) in the solver's internal numbering."""
        return np.asarray(x)[..., self.perm]

    def to_external(self, x):
        """Back from the internal numbering to the caller's."""
        return np.asarray(x)[..., self.iperm]

    # ----------------------------------------------------------------------------------
    def _check_chunk(self, ch: MovingChunk):
        elem = np.asarray(ch.elem, dtype=int)
        if elem.min(initial=0) < 0 or elem.max(initial=0) >= self.Z.shape[0]:
            raise GantryError("moving element index out of range", field="elem", value=int(elem.max()),
                              expected=f"0..{self.Z.shape[0] - 1}")
        return elem

    def _prepare(self, ch: MovingChunk):
        """Mask restrained DOFs and precompute each step's combined low-rank operator.

        With ``y0 = A0^{-1} b0`` (``b0`` the constant-matrix part of the right-hand side),
        the element part ``w1 = f + U W r_e`` (``W = [Vm | Vc | -Vk]``, ``r_e`` the element
        entries of the three right-hand-side vectors) and the capacitance
        ``S = I + B G_e U``, the Woodbury solution is ``D = y0 + Z_e w`` with::

            w = (I - U S^-1 B G_e) w1 - U S^-1 B y0_e = f - U S^-1 B G_e f + U S^-1 [W | -B] [r_e; y0_e]

        (using ``I - S^-1 B G_e U = S^-1``). Returned per step: ``fk`` (12) and
        ``M48 = U S^-1 [W | -B]`` (12 x 48).
        """
        elem = self._check_chunk(ch)
        mask = self.emask[elem]
        f = np.asarray(ch.f, dtype=float) * mask
        if not ch.has_blocks:
            return elem, np.ascontiguousarray(f), None
        a0, a1 = self.constants.a[:2]
        U = np.asarray(ch.U, dtype=float) * mask[:, :, None]
        Vm = np.asarray(ch.Vm, dtype=float) * mask[:, None, :]
        Vc = np.asarray(ch.Vc, dtype=float) * mask[:, None, :]
        Vk = np.asarray(ch.Vk, dtype=float) * mask[:, None, :]
        B = Vk + a0 * Vm + a1 * Vc
        r = U.shape[-1]
        BG = B @ self.G[elem]
        Scap = BG @ U
        Scap[:, np.arange(r), np.arange(r)] += 1.0
        try:
            Sinv = np.linalg.inv(Scap)
        except np.linalg.LinAlgError:
            raise SimulationError("the moving-element update makes the effective matrix singular",
                                  field="moving mass", expected="a mass and speed the frame can carry") from None
        US = U @ Sinv  # (n, 12, r)
        M48 = US @ np.concatenate([Vm, Vc, -Vk, -B], axis=2)  # (n, 12, 48), contiguous
        fk = f - (US @ (BG @ f[:, :, None]))[:, :, 0]
        return elem, fk, M48

    def _blocks_full(self, ch: MovingChunk, j, which):
        """Element blocks (12x12) of chunk row j: 'M', 'C', 'K' or 'A' (effective)."""
        m = self.emask[int(ch.elem[j])]
        U = ch.U[j] * m[:, None]
        V = {"M": ch.Vm[j], "C": ch.Vc[j], "K": ch.Vk[j]}
        if which == "A":
            a0, a1 = self.constants.a[:2]
            Vx = ch.Vk[j] + a0 * ch.Vm[j] + a1 * ch.Vc[j]
        else:
            Vx = V[which]
        return U @ (Vx * m[None, :])

    def _scatter(self, blk, e):
        """12x12 block at the free DOFs of moving element e as a sparse (n, n) matrix."""
        g = self.gidx[e]
        keep = self.emask[e]
        rows = np.repeat(g[keep], keep.sum())
        cols = np.tile(g[keep], keep.sum())
        return sp.csr_matrix((blk[np.ix_(keep, keep)].ravel(), (rows, cols)), shape=(self.n, self.n))

    # ----------------------------------------------------------------------------------
    def initial_acceleration(self, ch0: MovingChunk, q0, v0, F_const=None):
        """Acceleration from equilibrium at t0 (Eq. 61) with the moving element in place.

        Parameters
        ----------
        ch0 : MovingChunk
            Inputs at the initial time level (first row used).
        q0, v0 : ndarray, shape (n,)
            Initial displacement [m] and velocity [m/s].
        F_const : ndarray, shape (n,), optional
            Constant external load [N].

        Returns
        -------
        ndarray, shape (n,)
            ``M(t0)^{-1} (F(t0) - C(t0) v0 - K(t0) q0)`` [m/s^2].
        """
        Fi = None if F_const is None else self.to_internal(F_const)
        return self.to_external(self._initial_acceleration(ch0, self.to_internal(q0), self.to_internal(v0), Fi))

    def _initial_acceleration(self, ch0, q0, v0, F_const):
        e = int(self._check_chunk(ch0)[0])
        M, C, K = self.M, self.C, self.K
        if ch0.has_blocks:
            M = M + self._scatter(self._blocks_full(ch0, 0, "M"), e)
            C = C + self._scatter(self._blocks_full(ch0, 0, "C"), e)
            K = K + self._scatter(self._blocks_full(ch0, 0, "K"), e)
        F = np.zeros(self.n + 1)
        np.add.at(F, self.gidx[e], np.asarray(ch0.f[0], float) * self.emask[e])
        F = F[:self.n]
        if F_const is not None:
            F = F + F_const
        rhs = F - C @ v0 - K @ q0
        if not np.any(rhs):
            return np.zeros(self.n)
        try:
            return spla.splu(sp.csc_matrix(M)).solve(rhs)
        except RuntimeError:
            raise SimulationError("the mass matrix is singular: cannot start from equilibrium", field="initial",
                                  expected="give every free DOF mass, or start with zero acceleration") from None

    def run(self, n_steps, schedule, *, q0=None, v0=None, acc0="equilibrium", out_dofs=(), F_const=None,
            method="woodbury", chunk=1024, progress=None, t0=0.0, store_states=False):
        """Integrate ``n_steps`` steps.

        Parameters
        ----------
        n_steps : int
            Number of time steps (``n_steps + 1`` time levels including t0).
        schedule : callable
            ``schedule(k0, k1) -> MovingChunk`` with the moving-element inputs at time
            levels ``k0 .. k1 - 1`` (level k is ``t0 + k dt``).
        q0, v0 : array_like, shape (n,), optional
            Initial displacement [m] and velocity [m/s]; zero by default (at rest).
        acc0 : {"equilibrium", "zero"} or array_like
            Initial acceleration: from Eq. 61, zero, or given [m/s^2].
        out_dofs : array_like of int
            Free-DOF indices to record at every level (-1 records zero).
        F_const : array_like, shape (n,), optional
            A constant external load [N] on the free DOFs.
        method : {"woodbury", "refactor"}
            Low-rank update of the once-factored matrix, or assemble and factor the full
            effective matrix every step (reference).
        chunk : int
            Time levels whose Woodbury operators are precomputed together (memory ~
            1.4 kB per level).
        progress : callable, optional
            Called with the number of steps done after every chunk.
        t0 : float
            Initial time [s], for error messages.
        store_states : bool
            Also return every displacement vector.

        Returns
        -------
        NewmarkRun

        Raises
        ------
        SimulationError
            When the state stops being finite, naming the time and the DOFs.
        """
        ns = int(n_steps)
        if ns < 1:
            raise GantryError("need at least one step", field="n_steps", value=n_steps, expected=">= 1")
        if method not in ("woodbury", "refactor"):
            raise GantryError("unknown integration method", field="method", value=method,
                              expected="woodbury or refactor")
        n, n1 = self.n, self.n + 1
        zeros = np.zeros(n)
        q0 = zeros if q0 is None else np.asarray(q0, dtype=float)
        v0 = zeros if v0 is None else np.asarray(v0, dtype=float)
        Fc = None if F_const is None else np.asarray(F_const, dtype=float)
        for name, x in (("q0", q0), ("v0", v0)) + ((("F_const", Fc),) if Fc is not None else ()):
            if x.shape != (n,) or not np.all(np.isfinite(x)):
                raise GantryError("initial vector must be finite, one value per free DOF", field=name,
                                  value=x.shape, expected=f"({n},) finite")
        # to the internal (banded) numbering
        q0, v0 = self.to_internal(q0), self.to_internal(v0)
        Fc = None if Fc is None else self.to_internal(Fc)
        ch0 = schedule(0, 1)
        if isinstance(acc0, str):
            if acc0 == "equilibrium":
                acc = self._initial_acceleration(ch0, q0, v0, Fc)
            elif acc0 == "zero":
                acc = zeros.copy()
            else:
                raise GantryError("unknown initial acceleration", field="acc0", value=acc0,
                                  expected="equilibrium, zero or an array")
        else:
            acc = np.asarray(acc0, dtype=float)
            if acc.shape != (n,) or not np.all(np.isfinite(acc)):
                raise GantryError("initial acceleration must be finite, one per free DOF", field="acc0",
                                  value=acc.shape, expected=f"({n},)")
            acc = self.to_internal(acc)
        od = np.asarray(out_dofs, dtype=int).ravel()
        if od.size and (od.min() < -1 or od.max() >= n):
            raise GantryError("output DOF out of range", field="out_dofs", value=int(od.max()),
                              expected=f"free-DOF indices 0..{n - 1} or -1")
        out_idx = np.where(od >= 0, self.iperm[np.clip(od, 0, None)], n)
        X = np.zeros((3, n1))
        X[0, :n], X[1, :n], X[2, :n] = q0, v0, acc
        out = np.empty((ns + 1, od.size))
        out[0] = X[0, out_idx]
        states = None
        if store_states:
            states = np.empty((ns + 1, n))
            states[0] = q0
        Fpad = np.zeros(n1)
        if Fc is not None:
            Fpad[:n] = Fc
        c = self.constants.a
        # rows: M-, C- and K-multipliers of the increment form's right-hand side
        coef = np.array([[0.0, c[2], c[3]], [0.0, c[4], c[5]], [1.0, 0.0, 0.0]])
        chunk = max(1, int(chunk))
        k = 0
        from threadpoolctl import threadpool_limits

        # the per-step work is a few small BLAS calls: threads only add overhead; an
        # overflowing state is reported by _blow_up, not as a numpy warning
        with threadpool_limits(limits=1), np.errstate(over="ignore", invalid="ignore"):
            while k < ns:
                k1 = min(ns, k + chunk)
                ch = schedule(k + 1, k1 + 1)
                if method == "woodbury":
                    self._run_chunk(X, ch, k, out, out_idx, coef, Fpad, states, t0)
                else:
                    self._run_chunk_refactor(X, ch, k, out, out_idx, coef, Fpad, states, t0)
                k = k1
                if progress is not None:
                    progress(k)
        if states is not None:
            states = np.ascontiguousarray(self.to_external(states))
        return NewmarkRun(out=out, q=self.to_external(X[0, :n]), v=self.to_external(X[1, :n]),
                          a=self.to_external(X[2, :n]), states=states)

    def _run_chunk(self, X, ch, k0, out, out_idx, coef, Fpad, states, t0):
        """Advance over one chunk with the low-rank update (the fast path).

        Per step: the three right-hand-side vectors, one sparse product with
        ``[M C -K]``, one solve with the constant matrix, the element correction
        ``D = y0 + Z_e w`` (see :meth:`_prepare`) and the Newmark updates as one 3x4
        product -- with the increment D, ``q' = q + D``, ``a' = a0 D - a2 v - a3 a`` and
        ``v' = (1 - a7 a2) v + (a6 - a7 a3) a + a7 a0 D``. Two buffers alternate so the
        product never writes over its input.
        """
        elem, fk, M48 = self._prepare(ch)
        a0, _, a2, a3, _, _, a6, a7 = self.constants.a
        T = np.array([[1.0, 0.0, 0.0, 1.0],
                      [0.0, 1.0 - a7 * a2, a6 - a7 * a3, a7 * a0],
                      [0.0, -a2, -a3, a0]])
        gidx, Z = self.gidx, self.Z
        Ainv, lu, cb = self._Ainv, self._lu, self._cb
        S = self._S
        kern = _csr_matvec_kernel
        n = self.n
        n1 = n + 1
        Ys = (np.zeros((4, n1)), np.zeros((4, n1)))
        Ys[0][:3] = X
        R4 = np.zeros((4, n1))  # rows: a2 v + a3 a, a4 v + a5 a, q, y0
        r3 = R4[:3]
        rflat = r3.reshape(-1)
        y0 = R4[3]
        # the banded solve works in place: the right-hand side becomes y0 itself
        b = y0 if cb is not None else np.empty(n1)
        bn = b[:n]
        blocks = M48 is not None
        cur = 0
        for j in range(elem.size):
            e = elem[j]
            Y = Ys[cur]
            np.dot(coef, Y[:3], out=r3)
            b[:] = Fpad
            if kern is not None:
                kern(n1, 3 * n1, S.indptr, S.indices, S.data, rflat, b)  # b += [M C -K] r
            else:  # pragma: no cover
                b += S @ rflat
            if cb is not None:
                dpbtrs(cb, bn, lower=0, overwrite_b=1)  # b (= y0) <- A0^{-1} b
            elif Ainv is not None:
                np.dot(Ainv, b, out=y0)
            else:
                y0[:n] = lu.solve(bn)
            d = Y[3]
            if blocks:
                w = fk[j] + M48[j] @ R4[:, gidx[e]].ravel()
                np.dot(Z[e], w, out=d)
            else:
                np.dot(Z[e], fk[j], out=d)
            d += y0
            nxt = Ys[1 - cur]
            np.dot(T, Y, out=nxt[:3])
            cur = 1 - cur
            q = nxt[0]
            kk = k0 + j + 1
            out[kk] = q[out_idx]
            if states is not None:
                states[kk] = q[:n]
            if not math.isfinite(q.dot(q)):
                X[:] = nxt[:3]
                self._blow_up(q, kk, t0)
        X[:] = Ys[cur][:3]

    def _run_chunk_refactor(self, X, ch, k0, out, out_idx, coef, Fpad, states, t0):
        """Advance over one chunk assembling and factoring the full matrix each step."""
        elem = self._check_chunk(ch)
        a0, _, a2, a3, _, _, a6, a7 = self.constants.a
        q, v, a = X[0], X[1], X[2]
        n = self.n
        for j in range(elem.size):
            e = int(elem[j])
            g, m = self.gidx[e], self.emask[e]
            r = coef @ X
            b = Fpad.copy()
            b += self._S @ r.ravel()
            np.add.at(b, g, np.asarray(ch.f[j], float) * m)
            A = self.A
            if ch.has_blocks:
                Mb = self._blocks_full(ch, j, "M")
                Cb = self._blocks_full(ch, j, "C")
                Kb = self._blocks_full(ch, j, "K")
                be = Mb @ r[0, g] + Cb @ r[1, g] - Kb @ r[2, g]
                np.add.at(b, g, be * m)
                A = (A + self._scatter(self._blocks_full(ch, j, "A"), e)).tocsc()
            d = np.zeros(n + 1)
            try:
                d[:n] = spla.splu(A).solve(b[:n])
            except RuntimeError:
                raise SimulationError("the effective matrix became singular", field="state",
                                      value=f"t = {t0 + (k0 + j + 1) * self.constants.dt:.6g} s") from None
            anew = a0 * d - a2 * v - a3 * a
            v += a6 * a + a7 * anew
            a[:] = anew
            q += d
            kk = k0 + j + 1
            out[kk] = q[out_idx]
            if states is not None:
                states[kk] = q[:n]
            if not math.isfinite(q.dot(q)):
                self._blow_up(q, kk, t0)

    def _blow_up(self, y, k, t0):
        t = t0 + k * self.constants.dt
        bad = np.flatnonzero(~np.isfinite(y[:self.n]))
        big = np.argsort(-np.abs(np.nan_to_num(y[:self.n], nan=np.inf)))[:3]
        pick = bad if bad.size else big
        names = [self.dof_names[i] if self.dof_names else f"free DOF {self.perm[i]}" for i in pick[:3]]
        what = f"{bad.size} non-finite entries" if bad.size else "entries beyond 1e154 (overflow)"
        raise SimulationError(
            f"the state blew up at t = {t:.6g} s (step {k}): displacement has {what}, first at "
            + ", ".join(names), field="state", value=f"t = {t:.6g} s",
            expected="finite displacements (smaller dt, check the load and the frame)")
