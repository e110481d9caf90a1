"""Modal bases of the frame for the reduced plants (thesis Sec. 4.3; DESIGN.md decision 5).

The frame is reduced to its first ``n`` mass-normalised modes, optionally augmented with
static correction vectors for the load under the trolley (mass-orthonormalised against the
modes). A :class:`ModalBasis` carries the mode shapes of the top-beam nodes, which the
reduced plant (:mod:`gantryctl.reduce`) interpolates at the trolley with the element shape
functions, plus the modal frequencies and damping.

SI units: [m], [rad], [kg], [N], [s]; modal coordinates in [m kg^0.5].
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .errors import GantryError, check_nonnegative
from .fe.assemble import FEModel, assemble, modal_analysis, rayleigh_coefficients, static_solve
from .fe.element import shape_functions
from .params import Frame

__all__ = ["ModalBasis", "modal_basis"]

_XYZ = "xyz"


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def _fe_of(frame_or_fe):
    if isinstance(frame_or_fe, FEModel):
        return frame_or_fe
    if isinstance(frame_or_fe, Frame):
        return assemble(frame_or_fe)
    frame = getattr(frame_or_fe, "frame", None)  # an io.Model
    if isinstance(frame, Frame):
        return assemble(frame)
    raise GantryError("need a Frame, an FEModel or a loaded Model", field="frame",
                      value=type(frame_or_fe).__name__, expected="gantryctl Frame / FEModel / Model")


def _top_nodes(frame):
    """Node indices of the top beam in travel order; checks the beam runs along +x."""
    tb = np.asarray(frame.top_beam, dtype=int)
    el = frame.elements
    nodes = np.r_[el[tb[0], 0], el[tb, 1]]
    d = frame.nodes[el[tb[0], 1]] - frame.nodes[el[tb[0], 0]]
    ex = d / np.linalg.norm(d)
    if not np.allclose(ex, (1.0, 0.0, 0.0), atol=1e-9):
        raise GantryError("the top beam must run along +x (the shape functions use global DOFs)",
                          field="top_beam", value=ex.round(6).tolist(), expected="direction [1, 0, 0]")
    return nodes


def _count(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise GantryError("out of range", field=name, value=value, expected=f"an integer {lo}..{hi}")
    return int(value)


# ----------------------------------------------------------------------------------------
# modal basis
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class ModalBasis:
    """A reduced basis of the frame: mass-normalised modes and static correction vectors.

    Build it with :func:`modal_basis`. All vectors are M-orthonormal
    (``shapes^T M shapes = I``) and K-orthogonal (``shapes^T K shapes = diag(omega^2)``),
    so the reduced frame is ``eta_ddot + diag(damping) eta_dot + diag(omega^2) eta = f``.

    Parameters
    ----------
    frame : Frame
        The frame.
    omega : numpy.ndarray
        Circular frequencies [rad/s], shape ``(n,)``; Ritz frequencies for the static
        correction vectors.
    shapes : numpy.ndarray
        Basis vectors over all DOFs, shape ``(n_dofs, n)`` [m kg^-0.5, rad kg^-0.5].
    kinds : tuple of str
        ``"mode"`` or ``"static"`` per vector (modes first).
    types : tuple of str
        Dominant motion of the top beam per vector (``modal_analysis`` classes, or
        ``"static-correction"``).
    damping : numpy.ndarray
        Modal damping coefficients ``c_i`` [1/s] (``2 zeta_i omega_i`` or
        ``a + b omega_i^2``), shape ``(n,)``.
    n_free : int
        Unrestrained DOFs of the frame (the largest possible basis size).
    """

    frame: Frame
    omega: np.ndarray
    shapes: np.ndarray
    kinds: tuple
    types: tuple
    damping: np.ndarray
    n_free: int

    def __post_init__(self):
        for name in ("omega", "shapes", "damping"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        n = self.omega.size
        if self.shapes.shape != (self.frame.n_dofs, n) or self.damping.shape != (n,) or len(self.kinds) != n:
            raise GantryError("inconsistent basis arrays", field="shapes", value=self.shapes.shape,
                              expected=f"({self.frame.n_dofs}, {n})")
        object.__setattr__(self, "_top", _top_nodes(self.frame))

    # -- sizes --------------------------------------------------------------------------
    @property
    def n(self):
        """Number of basis vectors (modal coordinates)."""
        return int(self.omega.size)

    @property
    def n_modes(self):
        """Number of eigenmodes in the basis."""
        return sum(k == "mode" for k in self.kinds)

    @property
    def n_static(self):
        """Number of static correction vectors in the basis."""
        return sum(k == "static" for k in self.kinds)

    @property
    def frequencies_hz(self):
        """Frequencies [Hz] of the basis vectors."""
        return self.omega / (2.0 * math.pi)

    @property
    def top_nodes(self):
        """Node indices of the top beam in travel order."""
        return self._top

    @property
    def top_x(self):
        """Positions of the top-beam nodes along the beam [m]."""
        return np.asarray(self.frame.top_beam_x, dtype=float)

    @property
    def length(self):
        """Length of the top beam [m]."""
        return float(self.frame.top_beam_length)

    @property
    def top_shapes(self):
        """Rows of the top-beam nodes, shape ``(6 (n_el + 1), n)``, DOFs ux..rz per node."""
        idx = (6 * self._top[:, None] + np.arange(6)[None, :]).ravel()
        return self.shapes[idx]

    # -- evaluation ---------------------------------------------------------------------
    def locate(self, x, *, extrapolate=False):
        """Top-beam element and local coordinate at positions ``x``.

        At a node shared by two elements the element to the right is used, at the right
        end the last element (the convention of ``eom.modal_beam_field``).

        Parameters
        ----------
        x : float or array_like
            Positions along the top beam [m].
        extrapolate : bool, optional
            Accept positions off the beam (the end elements are extrapolated).

        Returns
        -------
        e : numpy.ndarray of int
            Element index along the top beam (0-based).
        zeta : numpy.ndarray
            Local coordinate ``(x - x_e) / L_e``.
        L : numpy.ndarray
            Element length [m].

        Raises
        ------
        GantryError
            ``field="s"`` if a position is off the beam and ``extrapolate`` is False.
        """
        xa = np.atleast_1d(np.asarray(x, dtype=float))
        xn = self.top_x
        if not np.all(np.isfinite(xa)):
            raise GantryError("position must be finite", field="s", value=xa[~np.isfinite(xa)][0],
                              expected=f"0..{xn[-1]:g} m")
        tol = 1e-9 * xn[-1]
        if not extrapolate and (np.any(xa < -tol) or np.any(xa > xn[-1] + tol)):
            bad = xa[(xa < -tol) | (xa > xn[-1] + tol)][0]
            raise GantryError("trolley position outside the top beam", field="s", value=float(bad),
                              expected=f"0 <= s <= {xn[-1]:g} m (the top-beam length)")
        e = np.clip(np.searchsorted(xn, xa, side="right") - 1, 0, xn.size - 2)
        L = xn[e + 1] - xn[e]
        return e, (xa - xn[e]) / L, L

    def element_shapes(self, e):
        """Basis rows of the 12 DOFs of top-beam element ``e``, shape ``(12, n)``.

        Parameters
        ----------
        e : int
            Element index along the top beam (0-based).

        Returns
        -------
        numpy.ndarray
        """
        nodes = self._top[[int(e), int(e) + 1]]
        idx = (6 * nodes[:, None] + np.arange(6)[None, :]).ravel()
        return self.shapes[idx]

    def shapes_at(self, x, deriv=0, *, extrapolate=False):
        """Translations of the basis vectors at positions along the top beam.

        Parameters
        ----------
        x : float or array_like
            Positions along the top beam [m].
        deriv : {0, 1, 2}, optional
            Derivative order along x (0: value, 1: slope [1/m], 2: curvature [1/m^2]).
        extrapolate : bool, optional
            Accept positions off the beam.

        Returns
        -------
        numpy.ndarray
            Shape ``(len(x), 3, n)`` (or ``(3, n)`` for scalar ``x``): rows u, v, w.
        """
        if deriv not in (0, 1, 2):
            raise GantryError("derivative order must be 0, 1 or 2", field="deriv", value=deriv, expected="0, 1, 2")
        scalar = np.ndim(x) == 0
        e, zeta, L = self.locate(x, extrapolate=extrapolate)
        out = np.empty((e.size, 3, self.n))
        for k in range(e.size):
            Nk = shape_functions(zeta[k], L[k])[deriv]
            out[k] = Nk @ self.element_shapes(e[k])
        return out[0] if scalar else out

    def node_translations(self, node):
        """Translations ``ux, uy, uz`` of the basis vectors at a node, shape ``(3, n)``.

        Parameters
        ----------
        node : int or str
            Node index or node label of the frame.

        Returns
        -------
        numpy.ndarray
        """
        i = self.frame.node_index(node) if isinstance(node, str) else int(node)
        if not 0 <= i < self.frame.n_nodes:
            raise GantryError("unknown node", field="nodes", value=node, expected=f"0..{self.frame.n_nodes - 1}")
        return self.shapes[6 * i:6 * i + 3]

    def static_deflection(self, s, force):
        """Modal coordinates of the static deflection under a point force at ``s``.

        Parameters
        ----------
        s : float
            Position along the top beam [m].
        force : array_like
            Force on the beam ``(F_x, F_y, F_z)`` [N] (a hanging load is
            ``(0, -(m_T + m_p) g, 0)``).

        Returns
        -------
        numpy.ndarray
            ``eta`` with ``omega^2 eta = G(s)^T F`` [m kg^0.5].
        """
        G = self.shapes_at(float(s))
        f = np.asarray(force, dtype=float).ravel()
        if f.size != 3:
            raise GantryError("force has 3 components", field="force", value=f.size, expected="(F_x, F_y, F_z)")
        return (G.T @ f) / self.omega**2

    def expand(self, eta):
        """Displacements over all DOFs from modal coordinates.

        Parameters
        ----------
        eta : array_like
            Modal coordinates, shape ``(n,)`` or ``(n, k)``.

        Returns
        -------
        numpy.ndarray
            ``shapes @ eta`` [m, rad].
        """
        return self.shapes @ np.asarray(eta, dtype=float)

    def truncate(self, n):
        """The first ``n`` eigenmodes of a basis without static corrections.

        Parameters
        ----------
        n : int
            Number of modes to keep, ``1 <= n <= self.n``.

        Returns
        -------
        ModalBasis
        """
        if self.n_static:
            raise GantryError("truncate a basis without static corrections (build a new one instead)",
                              field="n_static", value=self.n_static, expected="0")
        n = _count("n_modes", n, 1, self.n)
        return ModalBasis(self.frame, self.omega[:n], self.shapes[:, :n], self.kinds[:n], self.types[:n],
                          self.damping[:n], self.n_free)

    def with_damping(self, *, zeta=None, rayleigh=None):
        """The same basis with other modal damping.

        Parameters
        ----------
        zeta : float or array_like, optional
            Modal damping ratio(s) [-]: ``c_i = 2 zeta_i omega_i``.
        rayleigh : (float, float), optional
            Rayleigh coefficients ``(a [1/s], b [s])`` of ``C = a M + b K``:
            ``c_i = a + b omega_i^2``. Give at most one of ``zeta`` and ``rayleigh``.

        Returns
        -------
        ModalBasis
        """
        c = _modal_damping(self.omega, zeta, rayleigh)
        return dataclasses.replace(self, damping=c)

    def to_dict(self):
        """JSON-ready summary (frequencies, kinds, types, damping).

        Returns
        -------
        dict
        """
        return {"n": self.n, "n_modes": self.n_modes, "n_static": self.n_static,
                "frequencies_hz": self.frequencies_hz.tolist(), "kinds": list(self.kinds),
                "types": list(self.types), "damping_per_s": self.damping.tolist()}


def _modal_damping(omega, zeta, rayleigh):
    if zeta is not None and rayleigh is not None:
        raise GantryError("give either zeta or rayleigh, not both", field="damping", value=(zeta, rayleigh),
                          expected="one of them")
    n = omega.size
    if rayleigh is not None:
        try:
            a, b = (float(v) for v in rayleigh)
        except (TypeError, ValueError):
            raise GantryError("Rayleigh damping is a pair (a, b)", field="rayleigh", value=rayleigh,
                              expected="(a [1/s], b [s]), both >= 0") from None
        check_nonnegative("rayleigh.a", a, unit="1/s")
        check_nonnegative("rayleigh.b", b, unit="s")
        return a + b * omega**2
    if zeta is None:
        return np.zeros(n)
    z = np.broadcast_to(np.asarray(zeta, dtype=float), (n,)).copy() if np.ndim(zeta) == 0 else np.asarray(zeta, float)
    if z.shape != (n,) or not np.all(np.isfinite(z)) or np.any(z < 0) or np.any(z >= 1):
        raise GantryError("modal damping ratios out of range", field="zeta", value=np.ravel(z)[:4].tolist(),
                          expected=f"a number or {n} numbers, 0 <= zeta < 1")
    return 2.0 * z * omega


def modal_basis(frame, n_modes, *, static_correction=0, directions="y", zeta=None, rayleigh=None,
                rayleigh_zeta=None):
    """Reduce the frame to its first ``n_modes`` mass-normalised modes.

    Parameters
    ----------
    frame : Frame or FEModel or Model
        The frame (assembled if needed).
    n_modes : int
        Number of eigenmodes, ``1 <= n_modes <= n_free``.
    static_correction : int, optional
        Number of static correction vectors to add for the load under the trolley. They
        are the static deflections under unit loads (forces and the matching moments, so
        that a load anywhere between nodes is spanned) at all top-beam nodes in
        ``directions``, with their modal part removed (M-orthogonal to the modes),
        compressed to the ``static_correction`` dominant ones (M-weighted principal
        components) and Ritz-diagonalised. Default 0.
    directions : str, optional
        Load directions of the correction vectors, a subset of ``"xyz"``; default ``"y"``
        (the weight).
    zeta : float or array_like, optional
        Modal damping ratio(s) [-] (``c_i = 2 zeta_i omega_i``).
    rayleigh : (float, float), optional
        Rayleigh coefficients ``(a, b)`` of ``C = a M + b K`` [1/s, s].
    rayleigh_zeta : float, optional
        Rayleigh damping with ratio ``rayleigh_zeta`` at the first two frame modes (the
        thesis' Eq. 53-54).

    Returns
    -------
    ModalBasis

    Raises
    ------
    GantryError
        ``field="n_modes"`` if ``n_modes`` is 0 or larger than the free DOFs (with the
        correction vectors: their sum).
    """
    fe = _fe_of(frame)
    nf = fe.n_free
    n_modes = _count("n_modes", n_modes, 1, nf)
    n_st = _count("static_correction", static_correction, 0, nf - n_modes)
    _top_nodes(fe.frame)
    md = modal_analysis(fe, n_modes)
    omega = np.asarray(md.omega, dtype=float)
    shapes = np.asarray(md.shapes, dtype=float)
    kinds = ("mode",) * n_modes
    types = tuple(md.types)
    if n_st:
        X = _static_corrections(fe, shapes, n_st, directions)
        w2 = np.einsum("ij,ij->j", X, fe.K @ X)
        omega = np.r_[omega, np.sqrt(np.maximum(w2, 0.0))]
        shapes = np.c_[shapes, X]
        kinds += ("static",) * X.shape[1]
        types += ("static-correction",) * X.shape[1]
    given = [v is not None for v in (zeta, rayleigh, rayleigh_zeta)]
    if sum(given) > 1:
        raise GantryError("give one of zeta, rayleigh, rayleigh_zeta", field="damping",
                          value=(zeta, rayleigh, rayleigh_zeta), expected="at most one")
    if rayleigh_zeta is not None:
        w = omega[:2] if n_modes >= 2 else np.asarray(modal_analysis(fe, 2).omega)
        rayleigh = rayleigh_coefficients(float(w[0]), float(w[1]), float(rayleigh_zeta))
    c = _modal_damping(omega, zeta, rayleigh)
    return ModalBasis(fe.frame, omega, shapes, kinds, types, c, nf)


def _static_corrections(fe, Phi, n_st, directions):
    if not isinstance(directions, str) or not directions or any(d not in _XYZ for d in directions):
        raise GantryError("bad load directions", field="directions", value=directions, expected="letters of 'xyz'")
    top = _top_nodes(fe.frame)
    names = {"x": ("ux",), "y": ("uy", "rz"), "z": ("uz", "ry")}
    dofs = [fe.dof(nd, nm) for nd in top for d in dict.fromkeys(directions) for nm in names[d]]
    loc = fe.free_index(dofs)
    loc = loc[loc >= 0]
    if loc.size == 0:
        raise GantryError("no free top-beam DOFs to load", field="directions", value=directions)
    F = np.zeros((fe.n_dofs, loc.size))
    F[fe.free[loc], np.arange(loc.size)] = 1.0
    X = static_solve(fe, F)
    M = fe.M
    X = X - Phi @ (Phi.T @ (M @ X))  # remove the modal part (M-orthogonal to the modes)
    X = X - Phi @ (Phi.T @ (M @ X))  # twice: classical Gram-Schmidt re-orthogonalisation
    Gm = X.T @ (M @ X)
    lam, V = np.linalg.eigh(0.5 * (Gm + Gm.T))
    keep = np.argsort(lam)[::-1]
    lam, V = lam[keep], V[:, keep]
    ok = lam > 1e-12 * max(lam[0], 1e-300)
    if ok.sum() < n_st:
        raise GantryError("not enough independent static correction vectors", field="static_correction",
                          value=n_st, expected=f"<= {int(ok.sum())} for directions {directions!r}")
    Y = X @ (V[:, :n_st] / np.sqrt(lam[:n_st]))  # M-orthonormal
    Kr = Y.T @ (fe.K @ Y)
    w2, Q = np.linalg.eigh(0.5 * (Kr + Kr.T))  # Ritz: K-orthogonal too
    Y = Y @ Q
    Y = Y / np.sqrt(np.einsum("ij,ij->j", Y, M @ Y))
    return Y
