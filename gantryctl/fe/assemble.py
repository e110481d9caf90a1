"""Global matrices and the frame analyses: static, modal, Rayleigh damping.

Assembly is vectorised over elements (one einsum for all rotations, one COO build).
Supports remove restrained DOFs; the solver works on the free set, results are
expanded back to all ``6 * n_nodes`` DOFs.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import GantryError, SingularFrameError
from ..params import DOF_NAMES, Frame
from .element import local_mass, local_stiffness

__all__ = [
    "FEModel",
    "assemble",
    "element_rotations",
    "static_solve",
    "Modes",
    "modal_analysis",
    "rayleigh_coefficients",
    "check_mechanism",
]


def element_rotations(frame: Frame):
    """Rotation matrices of all elements, shape (ne, 3, 3), rows = local x, y, z.

    Parameters
    ----------
    frame : Frame
        The frame (its ``vecxz`` fix each element's local axes).
    """
    xi = frame.nodes[frame.elements[:, 0]]
    xj = frame.nodes[frame.elements[:, 1]]
    d = xj - xi
    ex = d / np.linalg.norm(d, axis=1)[:, None]
    ey = np.cross(frame.vecxz, ex)
    ey /= np.linalg.norm(ey, axis=1)[:, None]
    ez = np.cross(ex, ey)
    return np.stack([ex, ey, ez], axis=1)


@dataclass(frozen=True, eq=False)
class FEModel:
    """Assembled frame: sparse global K and M and the DOF bookkeeping.

    Attributes
    ----------
    frame : Frame
        The frame this was assembled from.
    K, M : scipy.sparse.csc_matrix
        Global stiffness [N/m] and mass [kg] over all ``6 n_nodes`` DOFs.
    free : ndarray of int
        Indices of unrestrained DOFs.
    element_dofs : ndarray of int, shape (ne, 12)
        Global DOF indices of each element.
    R : ndarray, shape (ne, 3, 3)
        Element rotation matrices.
    """

    frame: Frame
    K: sp.csc_matrix
    M: sp.csc_matrix
    free: np.ndarray
    element_dofs: np.ndarray
    R: np.ndarray

    @property
    def n_dofs(self):
        """All DOFs, restrained included."""
        return self.K.shape[0]

    @property
    def n_free(self):
        """Number of unrestrained DOFs."""
        return self.free.size

    @cached_property
    def Kff(self):
        """Stiffness on the free DOFs (csc)."""
        return self.K[self.free][:, self.free].tocsc()

    @cached_property
    def Mff(self):
        """Mass on the free DOFs (csc)."""
        return self.M[self.free][:, self.free].tocsc()

    def expand(self, x_free):
        """Put free-DOF vectors (n_free,) or (n_free, k) back into all DOFs (zeros at supports)."""
        x_free = np.asarray(x_free)
        out = np.zeros((self.n_dofs,) + x_free.shape[1:], dtype=x_free.dtype)
        out[self.free] = x_free
        return out

    def dof(self, node, name):
        """Global index of DOF ``name`` ('ux'..'rz') at node index ``node``."""
        return 6 * int(node) + DOF_NAMES.index(name)

    def free_index(self, global_dofs):
        """Positions of global DOFs within the free set (-1 where restrained)."""
        lookup = -np.ones(self.n_dofs, dtype=int)
        lookup[self.free] = np.arange(self.free.size)
        return lookup[np.asarray(global_dofs)]

    def load_vector(self):
        """Static nodal loads from the model file, over all DOFs [N, N m]."""
        return self.frame.nodal_loads.reshape(-1).copy()


def assemble(frame: Frame) -> FEModel:
    """Assemble the global stiffness and consistent mass matrices of ``frame``.

    Parameters
    ----------
    frame : Frame
        Validated frame.

    Returns
    -------
    FEModel
        Sparse K and M (all DOFs), free DOF list and element bookkeeping. A frame is
        immutable, so it is assembled once: later calls with the same ``Frame`` object
        return the same (read-only) ``FEModel``.
    """
    hit = frame.__dict__.get("_assembled")
    if hit is not None:
        return hit
    fem = _assemble(frame)
    object.__setattr__(frame, "_assembled", fem)  # a cache on the frozen frame, not a field
    return fem


def _assemble(frame):
    p = frame.element_props()
    L = frame.lengths
    kl = local_stiffness(p["E"], p["G"], p["A"], p["Iy"], p["Iz"], p["J"], L)
    ml = local_mass(p["rho"], p["A"], L, p["Ip"])
    R = element_rotations(frame)
    T = np.zeros((frame.n_elements, 12, 12))
    for b in range(4):
        T[:, 3 * b:3 * b + 3, 3 * b:3 * b + 3] = R
    kg = np.einsum("nji,njk,nkl->nil", T, kl, T, optimize=True)
    mg = np.einsum("nji,njk,nkl->nil", T, ml, T, optimize=True)
    edofs = (6 * frame.elements[:, :, None] + np.arange(6)[None, None, :]).reshape(-1, 12)
    rows = np.repeat(edofs, 12, axis=1).ravel()
    cols = np.tile(edofs, (1, 12)).ravel()
    n = frame.n_dofs
    K = sp.coo_matrix((kg.ravel(), (rows, cols)), shape=(n, n)).tocsc()
    M = sp.coo_matrix((mg.ravel(), (rows, cols)), shape=(n, n)).tocsc()
    if np.any(frame.point_masses > 0):
        pm = np.zeros(n)
        for d in range(3):
            pm[d::6] = frame.point_masses
        M = (M + sp.diags(pm)).tocsc()
    # symmetrise exactly: einsum round-off leaves ~1e-16 asymmetry
    K = ((K + K.T) * 0.5).tocsc()
    M = ((M + M.T) * 0.5).tocsc()
    free = np.flatnonzero(~frame.restraints.reshape(-1))
    for A in (K, M):  # shared by every caller of assemble(frame): nobody may change it in place
        for arr in (A.data, A.indices, A.indptr):
            arr.setflags(write=False)
    for arr in (free, edofs, R):
        arr.setflags(write=False)
    return FEModel(frame, K, M, free, edofs, R)


def _mechanism_scale(model):
    """Largest diag(K)/diag(M) ratio: the stiffest 'element frequency squared'."""
    dk, dm = model.Kff.diagonal(), model.Mff.diagonal()
    ok = dm > 0
    return float(np.max(np.abs(dk[ok]) / dm[ok])) if ok.any() else float(np.abs(dk).max())


def check_mechanism(model: FEModel, *, tol=1e-15, eig=None):
    """Raise :class:`SingularFrameError` if K on the free DOFs is singular.

    A zero-energy mode is an eigenvalue omega^2 of (K, M) below ``tol`` times the
    stiffest diag(K)/diag(M) ratio. Judging K against M, rather than K alone, keeps
    the test mesh-independent: the lowest omega^2 of a supported frame falls only as
    h^4 relative to that ratio (7e-14 at 64x top-beam refinement), while a true
    mechanism sits at round-off (~1e-18). The message lists the DOFs (node label and
    name) that move in the zero-energy mode, so the user sees which supports or
    connections are missing.

    Parameters
    ----------
    model : FEModel
        Assembled frame.
    tol : float
        Relative threshold on omega^2 (see above).
    eig : tuple of ndarray, optional
        ``(omega2, shapes_free)`` of the lowest modes if already computed.
    """
    if eig is None:
        eig = _eig(model.Kff, model.Mff, min(6, model.n_free))
    w2, V = eig
    bad = w2 <= tol * _mechanism_scale(model)
    if not bad.any():
        return
    v = np.abs(V[:, bad]).max(axis=1)
    moving = model.free[v > 0.1 * v.max()]
    labels = model.frame.node_labels
    names = [f"{labels[d // 6]}.{DOF_NAMES[d % 6]}" for d in moving[:12]]
    more = "" if moving.size <= 12 else f" and {moving.size - 12} more"
    raise SingularFrameError(
        f"the stiffness matrix is singular ({int(bad.sum())} zero-energy mode(s)): a mechanism or "
        f"missing supports; unrestrained DOFs that move freely: {', '.join(names)}{more}",
        field="supports", value=f"{int(bad.sum())} mechanism mode(s)",
        expected="a frame restrained against all rigid-body motion",
    )


def static_solve(model: FEModel, F=None):
    """Static displacements under nodal loads.

    Parameters
    ----------
    model : FEModel
        Assembled frame.
    F : array_like, shape (n_dofs,) or (n_dofs, k), optional
        Load vector(s) over all DOFs [N, N m]; defaults to the model file's loads.

    Returns
    -------
    ndarray
        Displacements over all DOFs [m, rad], zero at restrained DOFs.
    """
    F = model.load_vector() if F is None else np.asarray(F, dtype=float)
    if F.shape[0] != model.n_dofs:
        raise GantryError("load vector has the wrong length", field="F", value=F.shape[0],
                          expected=f"{model.n_dofs} (6 per node)")
    try:
        lu = spla.splu(model.Kff)
    except RuntimeError:
        check_mechanism(model)
        raise
    # a mechanism shows up as a pivot at round-off level, whatever the load
    piv = np.abs(lu.U.diagonal())
    if piv.min() <= 1e-11 * piv.max():
        check_mechanism(model)
    x = lu.solve(F[model.free])
    if not np.all(np.isfinite(x)):
        check_mechanism(model)
        raise SingularFrameError("static solve produced non-finite displacements", field="supports")
    # a nearly singular K solves "fine" but gives huge displacements: check the residual
    r = model.Kff @ x - F[model.free]
    if np.linalg.norm(r) > 1e-6 * max(np.linalg.norm(F[model.free]), 1e-300):
        check_mechanism(model)
    return model.expand(x)


@dataclass(frozen=True, eq=False)
class Modes:
    """Result of a modal analysis.

    Attributes
    ----------
    omega : ndarray, shape (n,)
        Circular frequencies [rad/s], ascending.
    shapes : ndarray, shape (n_dofs, n)
        Mass-normalised mode shapes over all DOFs (zero at supports).
    types : tuple of str
        Dominant motion of the top beam: 'axial' (x), 'vertical' (y), 'lateral' (z),
        'torsion' (twist about x) or 'support' (top beam at rest).
    mass_shares : ndarray, shape (n, 3)
        Effective modal mass in x, y, z as a fraction of the frame's mass.
    """

    omega: np.ndarray
    shapes: np.ndarray
    types: tuple
    mass_shares: np.ndarray

    @property
    def frequencies_hz(self):
        """Natural frequencies [Hz]."""
        return self.omega / (2.0 * np.pi)

    def to_dict(self):
        """JSON-ready summary."""
        return {
            "frequencies_hz": self.frequencies_hz.tolist(),
            "mode_types": list(self.types),
            "effective_mass_shares": {d: self.mass_shares[:, i].tolist() for i, d in enumerate("xyz")},
        }


def _eig(Kff, Mff, n):
    """Lowest ``n`` eigenpairs of (K, M), mass-normalised, ascending.

    Small problems use a dense solve of the shifted pencil (M, K + M): it tolerates a
    singular M (zero torsional inertia) and a free-floating K, and stays accurate on
    fine meshes. Larger ones use sparse shift-invert (ARPACK) about sigma = -1, which
    keeps K - sigma M definite for free frames too; measured break-even ~250 DOFs.
    """
    nf = Kff.shape[0]
    if nf <= 250 or n >= nf // 2:
        Md = Mff.toarray()
        mu, V = sla.eigh(Md, (Kff + Mff).toarray(), subset_by_index=[nf - n, nf - 1])
        w = 1.0 / mu[::-1] - 1.0
        V = V[:, ::-1]
        V = V / np.sqrt(np.einsum("ij,ij->j", V, Md @ V))
        return w, V
    # a fixed start vector: ARPACK's default is random, so mode shapes (their signs, and
    # the last digits of everything built on them) would differ from process to process
    v0 = np.random.default_rng(0).standard_normal(nf)
    w, V = spla.eigsh(Kff, k=n, M=Mff, sigma=-1.0, which="LM", v0=v0)
    order = np.argsort(w)
    return w[order], V[:, order]


def modal_analysis(model: FEModel, n_modes=10, *, check=True) -> Modes:
    """Lowest ``n_modes`` natural frequencies and mass-normalised mode shapes.

    Parameters
    ----------
    model : FEModel
        Assembled frame.
    n_modes : int
        Number of modes, 1 <= n_modes <= free DOFs.
    check : bool
        Raise :class:`SingularFrameError` for a mechanism (zero-frequency modes of a
        supported frame). Turn off to study free-floating frames.

    Returns
    -------
    Modes
    """
    nf = model.n_free
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or not 1 <= n_modes <= nf:
        raise GantryError("number of modes out of range", field="n_modes", value=n_modes,
                          expected=f"an integer 1..{nf} (the free DOFs)")
    n = int(n_modes)
    w2, V = _eig(model.Kff, model.Mff, n)
    if check:
        check_mechanism(model, eig=(w2, V))
    w2 = np.where(np.abs(w2) < 1e-9 * max(abs(w2).max(), 1.0), 0.0, w2)
    omega = np.sqrt(np.maximum(w2, 0.0))
    shapes = model.expand(V)
    # effective mass: Gamma = phi^T M r for unit rigid translations r
    Mfull = model.M
    total = np.empty(3)
    gam = np.empty((n, 3))
    for d in range(3):
        r = np.zeros(model.n_dofs)
        r[d::6] = 1.0
        r[~np.isin(np.arange(model.n_dofs), model.free)] = 0.0
        Mr = Mfull @ r
        total[d] = r @ Mr
        gam[:, d] = shapes.T @ Mr
    shares = gam**2 / np.where(total > 0, total, 1.0)
    types = tuple(_classify(model, shapes[:, i]) for i in range(n))
    return Modes(omega, shapes, types, shares)


def _classify(model, phi):
    """Dominant motion of the top beam in a mode, by kinetic-energy share.

    Translations x, y, z of the top-beam nodes are compared with their twist rx
    weighted by the section's polar radius of gyration (rx^2 Ip/A is the twist's
    kinetic energy per unit mass). Using the whole top beam rather than c_p alone
    also classifies antisymmetric modes, whose node sits at c_p.
    """
    fr = model.frame
    tb = np.unique(fr.elements[fr.top_beam])
    sec = fr.sections[int(fr.top_beam[0])]
    p = phi.reshape(-1, 6)[tb]
    e = np.array([np.sum(p[:, 0] ** 2), np.sum(p[:, 1] ** 2), np.sum(p[:, 2] ** 2),
                  np.sum(p[:, 3] ** 2) * sec.Ip / sec.A])
    if e.max() <= 0.0:
        return "support"  # the top beam does not move: a leg or brace mode
    return ("axial", "vertical", "lateral", "torsion")[int(np.argmax(e))]


def rayleigh_coefficients(omega1, omega2, zeta):
    """Rayleigh damping C = a M + b K with damping ratio ``zeta`` at two frequencies (Eq. 54).

    Parameters
    ----------
    omega1, omega2 : float
        Circular frequencies [rad/s] of the two control modes.
    zeta : float
        Damping ratio [-] applied at both.

    Returns
    -------
    a : float
        Mass-proportional coefficient [1/s].
    b : float
        Stiffness-proportional coefficient [s].
    """
    if not (omega1 > 0 and omega2 > 0):
        raise GantryError("control frequencies must be > 0", field="omega", value=(omega1, omega2),
                          expected="> 0 rad/s")
    if not 0.0 <= zeta < 1.0:
        raise GantryError("damping ratio out of range", field="zeta", value=zeta, expected="0 <= zeta < 1")
    f = 2.0 * zeta / (omega1 + omega2)
    return f * omega1 * omega2, f
