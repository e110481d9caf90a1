"""Linear plants of the crane on the flexible frame, about trolley positions.

The reduced nonlinear plant (:class:`gantryctl.reduce.ReducedPlant`) is linearized with
exact CasADi Jacobians of eom's equations about the static equilibrium at a trolley
position ``s`` (DESIGN.md, physics decision 6):

* trolley at rest at ``x_T = s``, no swing (``theta = phi = 0``), cable at the static
  stretch ``m_p g / k``;
* the frame at its static deflection under the crane's weight at ``s``
  (``omega^2 eta_0 = G(s)^T (0, -(m_T + m_p) g, 0)``), so the trolley sits in the dip it
  makes. The static-sag terms are kept: gravity along the deflected slope,
  ``(m_T + m_p) g v_T'(s)``, pushes the trolley along the beam, so ``x_T = s`` is an
  equilibrium only with a holding (trim) force ``f_x0`` equal to that term. It is
  computed and applied (``OperatingPoint.trim_force``); the linear plant describes
  deviations from ``(x_0, u_0 = (f_x0, 0, 0))``.

At rest the linearization is a second-order system ``M dq'' + C dq' + K dq = B du``
with ``M = P^T M_el P + diag(0, I)``, ``K = P^T K_el P + diag(0, omega^2)`` and
``C = P^T C_el P + diag(0, c)``, where ``M_el, K_el, C_el`` are CasADi's exact Jacobians
of eom's element-field model and ``P`` maps ``(crane, eta)`` to the element DOFs
``d = Phi_e eta`` (piecewise constant in ``x_T``, so the chain rule is exact). This
costs ``O(n^2)`` numerically for any basis size, including all free DOFs;
``tests/test_linearize.py`` checks it against CasADi's Jacobian of the explicit plant.

Results are ``control.StateSpace`` objects with named states, inputs and outputs.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from .eom import CraneParams, static_stretch
from .errors import GantryError
from .fe.assemble import static_solve
from .fe.element import shape_functions
from .io import crane_file, load_crane_params, models_dir, read_toml  # noqa: F401 (re-exported)
from .basis import _fe_of, _top_nodes, modal_basis
from .reduce import ReducedPlant


__all__ = [
    "OperatingPoint",
    "SecondOrder",
    "static_equilibrium",
    "second_order",
    "linearize_at",
    "linearize",
    "linear_plant",
    "PlantFamily",
    "plant_family",
    "PoleMigration",
    "pole_migration",
    "modal_summary",
    "transfer",
    "TruncationReport",
    "truncation_report",
    "full_fe_second_order",
    "load_crane_params",
    "crane_file",
]


# ----------------------------------------------------------------------------------------
# operating point and second-order linearization
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class OperatingPoint:
    """A static equilibrium of the reduced plant.

    Parameters
    ----------
    s : float
        Trolley position along the top beam [m].
    x : numpy.ndarray
        Plant state (rest: all rates zero).
    u : numpy.ndarray
        eom's three inputs ``(f_x | a_x, f_z, f_h)`` at the equilibrium; ``u[0]`` is the
        trim force ``f_x0`` [N] in force mode.
    trim_force : float
        Force on ``x_T`` that holds the trolley in place [N]: the slope-gravity term
        ``(m_T + m_p) g v_T'(s)`` (plus the much smaller axial-slope terms). In force mode
        it is ``u[0]``; in acceleration mode the drive supplies it.
    eta : numpy.ndarray
        Modal coordinates of the static deflection [m kg^0.5].
    residual : float
        Largest generalized-force residual at the point divided by the weight
        ``(m_T + m_p) g`` [-].
    crane : CraneParams
        Parameters at which it was computed.
    """

    s: float
    x: np.ndarray
    u: np.ndarray
    trim_force: float
    eta: np.ndarray
    residual: float
    crane: CraneParams


@dataclasses.dataclass(frozen=True, eq=False)
class SecondOrder:
    """Linearization at rest as ``M q'' + C q' + K q = B u`` (exact Jacobians).

    Parameters
    ----------
    M, C, K : numpy.ndarray
        Mass, damping and stiffness matrices in the plant's ``q`` order, ``(n_q, n_q)``.
    B : numpy.ndarray
        Generalized-force columns of eom's three inputs, ``(n_q, 3)``.
    q_names : tuple of str
        Coordinate names.
    prescribed : tuple of int
        Coordinates whose acceleration is an input (``(0,)`` for ``x_T`` in
        acceleration mode, else empty).
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    B: np.ndarray
    q_names: tuple
    prescribed: tuple = ()

    def free_frequencies(self):
        """Undamped natural frequencies of the free coordinates [rad/s].

        A negative ``omega^2`` (an unstable static equilibrium, e.g. the trolley near the
        ends of a sagging beam) is returned as a negative number ``-sqrt(-omega^2)``.

        Returns
        -------
        numpy.ndarray
            Ascending by ``omega^2``.
        """
        r = [i for i in range(len(self.q_names)) if i not in self.prescribed]
        w2 = sla.eigh(self.K[np.ix_(r, r)], self.M[np.ix_(r, r)], eigvals_only=True)
        return np.sign(w2) * np.sqrt(np.abs(w2))


def _weight(crane):
    return (crane.m_T + crane.m_p) * crane.g if crane.g > 0 else (crane.m_T + crane.m_p)


def _static_residual(plant, x, u3, crane):
    return plant.static_residual(x, u3, crane=crane)


def second_order(plant, x, u3=None, *, crane=None):
    """Exact linearization at a state of rest as ``M q'' + C q' + K q = B u``.

    Parameters
    ----------
    plant : ReducedPlant
        The plant.
    x : array_like
        State at rest (rates are ignored: the linearization assumes ``q_dot = 0``).
    u3 : array_like, optional
        eom's three inputs at the point (``K`` includes ``-d(B u)/dq``); zero if omitted.
    crane : CraneParams, optional
        Override the plant's crane parameters.

    Returns
    -------
    SecondOrder
    """
    M, C, K, B = plant.linear_matrices(x, u3, crane=crane)
    return SecondOrder(M, C, K, B, plant.q_names, (0,) if plant.trolley == "acceleration" else ())


def static_equilibrium(plant, s, *, crane=None, trim=True, tol=1e-9, max_iter=20):
    """The static equilibrium of the plant with the trolley at ``s``.

    Newton iterations on the modal coordinates and the cable stretch (the residual is
    linear in ``eta``: one step converges) with ``theta = phi = 0``.

    Parameters
    ----------
    plant : ReducedPlant
        The plant.
    s : float
        Trolley position along the top beam [m].
    crane : CraneParams, optional
        Override the plant's crane parameters (payload mass, cable length, ...).
    trim : bool, optional
        Apply the holding force ``f_x0`` on ``x_T`` (force mode). With ``trim=False``
        the point is an equilibrium only where the deflected beam is level, and a
        ``GantryError`` reports the residual otherwise.
    tol : float, optional
        Admissible residual generalized force relative to the weight ``(m_T + m_p) g``.
    max_iter : int, optional
        Newton iterations.

    Returns
    -------
    OperatingPoint

    Raises
    ------
    GantryError
        ``field="s"`` if ``s`` is off the top beam; ``field="operating_point.x_T"`` for
        ``trim=False`` when the slope-gravity force is not zero (the message gives the
        residual and the trim force needed).
    """
    crane = plant.crane if crane is None else crane
    try:
        s = float(s)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field="s", value=s, expected="a position along the top beam [m]") from None
    if plant.basis is not None:
        plant.basis.locate(s)
    elif not math.isfinite(s):
        raise GantryError("must be finite", field="s", value=s, expected="a finite position [m]")
    x = np.zeros(plant.n_x)
    x[0] = s
    names = plant.crane_names
    if "delta" in names:
        x[names.index("delta")] = static_stretch(crane)
    unknown = list(range(plant.n_c, plant.n_q))
    if "delta" in names:
        unknown.append(names.index("delta"))
    u3 = np.zeros(3)
    W = _weight(crane)
    for _ in range(max_iter):
        R = _static_residual(plant, x, u3, crane)
        if not unknown or np.max(np.abs(R[unknown])) <= 1e-14 * W:
            break
        K = second_order(plant, x, u3, crane=crane).K
        x[unknown] -= np.linalg.solve(K[np.ix_(unknown, unknown)], R[unknown])
    R = _static_residual(plant, x, u3, crane)
    hold = float(R[0])
    if plant.trolley == "force" and trim:
        u3[0] = hold
        R = _static_residual(plant, x, u3, crane)
    elif plant.trolley == "acceleration":
        R[0] = 0.0  # the drive holds the trolley: x_T is prescribed
    res = float(np.max(np.abs(R)) / W)
    if res > tol:
        i = int(np.argmax(np.abs(R)))
        name = plant.q_names[i]
        extra = ""
        if i == 0:
            extra = (f"; gravity along the deflected slope pushes the trolley: hold it with f_x0 = {hold:.6g} N "
                     "(trim=True) or linearize where the beam is level")
        raise GantryError(f"the operating point is not an equilibrium: residual generalized force "
                          f"{R[i]:.6g} on {name}{extra}", field=f"operating_point.{name}",
                          value=float(R[i]), expected=f"|residual| <= {tol:g} (m_T + m_p) g")
    return OperatingPoint(s, x, u3, hold, x[plant.n_c:plant.n_q].copy(), res, crane)


def _check_mass(so):
    r = [i for i in range(len(so.q_names)) if i not in so.prescribed]
    Mr = so.M[np.ix_(r, r)]
    if not np.all(np.isfinite(Mr)):
        raise GantryError("non-finite mass matrix", field="operating_point", value="nan/inf")
    lam, V = np.linalg.eigh(Mr)
    if lam[0] <= 1e-12 * max(lam[-1], 1e-300):
        j = r[int(np.argmax(np.abs(V[:, 0])))]
        raise GantryError(f"singular linearization: the mass matrix is singular in coordinate {so.q_names[j]!r} "
                          f"(smallest eigenvalue {lam[0]:.3g}, largest {lam[-1]:.3g})",
                          field=so.q_names[j], value=float(lam[0]), expected="a positive definite mass matrix")


def _first_order(plant, so, input_names):
    nq = len(so.q_names)
    M, C, K, B = so.M, so.C, so.K, so.B
    cols = [plant.all_input_names.index(nm) for nm in input_names]
    Bu = B[:, cols].copy()
    acc = np.zeros((nq, nq * 2))
    accB = np.zeros((nq, len(cols)))
    if so.prescribed:
        r = [i for i in range(nq) if i not in so.prescribed]
        Mr = M[np.ix_(r, r)]
        rhs = np.hstack([-K[r], -C[r], Bu[r]])
        # the prescribed acceleration a_x enters as -M_rx a_x
        if 0 in cols:
            rhs[:, 2 * nq + cols.index(0)] -= M[r, 0]
        sol = np.linalg.solve(Mr, rhs)
        acc[r] = sol[:, :2 * nq]
        accB[r] = sol[:, 2 * nq:]
        if 0 in cols:
            accB[0, cols.index(0)] = 1.0
    else:
        sol = np.linalg.solve(M, np.hstack([-K, -C, Bu]))
        acc[:] = sol[:, :2 * nq]
        accB[:] = sol[:, 2 * nq:]
    A = np.zeros((2 * nq, 2 * nq))
    A[:nq, nq:] = np.eye(nq)
    A[nq:] = acc
    Bm = np.zeros((2 * nq, len(cols)))
    Bm[nq:] = accB
    return A, Bm


def _sys_name(s, sep="="):
    """System name for position s (python-control forbids '.' in names)."""
    return f"crane@s{sep}{float(s):g}m".replace(".", "_")


def _ss(A, B, C, D, plant, outputs, inputs, name):
    import control

    return control.ss(A, B, C, D, states=list(plant.state_names), inputs=list(inputs),
                      outputs=list(outputs), name=name)


def linearize_at(plant, x0, u0=None, *, crane=None, tol=1e-9, name=None):
    """Linearize the plant at a given equilibrium (checked).

    Parameters
    ----------
    plant : ReducedPlant
        The plant; its ``input_names`` and ``output_names`` label the result.
    x0 : array_like
        State at rest.
    u0 : array_like, optional
        eom's three inputs at the point; zero if omitted.
    crane : CraneParams, optional
        Override the plant's crane parameters.
    tol : float, optional
        Admissible rates [SI] and residual generalized force relative to the weight.
    name : str, optional
        System name.

    Returns
    -------
    control.StateSpace

    Raises
    ------
    GantryError
        If the point is not an equilibrium (names the coordinate and gives the
        residual), or the mass matrix is singular there (names the coordinate).
    """
    crane = plant.crane if crane is None else crane
    x0 = np.asarray(x0, dtype=float).ravel()
    if x0.size != plant.n_x:
        raise GantryError("wrong state length", field="x0", value=x0.size, expected=str(plant.n_x))
    u3 = np.zeros(3) if u0 is None else np.asarray(u0, dtype=float).ravel()
    if u3.size != 3:
        raise GantryError("give eom's three inputs (f_x | a_x, f_z, f_h)", field="u0", value=u3.size, expected="3")
    nq = plant.n_q
    rates = np.abs(x0[nq:])
    if np.max(rates, initial=0.0) > tol:
        i = int(np.argmax(rates))
        raise GantryError(f"the operating point is not an equilibrium: {plant.state_names[nq + i]} = "
                          f"{x0[nq + i]:.6g} (the trolley, payload and frame must be at rest)",
                          field=f"operating_point.{plant.state_names[nq + i]}", value=float(x0[nq + i]),
                          expected="0")
    if plant.trolley == "acceleration" and abs(u3[0]) > tol:
        raise GantryError("the prescribed trolley acceleration must be zero at rest", field="operating_point.a_x",
                          value=float(u3[0]), expected="0")
    R = _static_residual(plant, x0, u3, crane)
    if plant.trolley == "acceleration":
        R[0] = 0.0
    W = _weight(crane)
    if np.max(np.abs(R)) > tol * W:
        i = int(np.argmax(np.abs(R)))
        raise GantryError(f"the operating point is not an equilibrium: residual generalized force {R[i]:.6g} "
                          f"on {plant.q_names[i]} (static_equilibrium finds one; x_T needs the trim force)",
                          field=f"operating_point.{plant.q_names[i]}", value=float(R[i]),
                          expected=f"|residual| <= {tol:g} (m_T + m_p) g = {tol * W:.3g}")
    so = second_order(plant, x0, u3, crane=crane)
    _check_mass(so)
    A, B = _first_order(plant, so, plant.input_names)
    C = plant.output_jacobian(x0)
    D = np.zeros((C.shape[0], B.shape[1]))
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise GantryError("singular linearization: non-finite state matrix", field="operating_point")
    return _ss(A, B, C, D, plant, plant.output_names, plant.input_names, name)


def linearize(plant, s, *, crane=None, trim=True, name=None):
    """Linear plant about the static equilibrium at trolley position ``s``.

    Parameters
    ----------
    plant : ReducedPlant
        The reduced nonlinear plant (planar or spatial, force or acceleration input).
    s : float
        Trolley position along the top beam [m].
    crane : CraneParams, optional
        Override the crane parameters (e.g. ``dataclasses.replace(plant.crane,
        m_p=200.0)``) without rebuilding the plant.
    trim : bool, optional
        Apply the holding force that makes ``x_T = s`` an equilibrium (see
        :func:`static_equilibrium`).
    name : str, optional
        System name; default ``"crane@s=<s>"``.

    Returns
    -------
    control.StateSpace
        States ``plant.state_names``, inputs ``plant.input_names``, outputs
        ``plant.output_names``; deviations from the operating point.
    """
    op = static_equilibrium(plant, s, crane=crane, trim=trim)
    return linearize_at(plant, op.x, op.u, crane=op.crane, name=name or _sys_name(op.s))


def linear_plant(frame, s, *, n_modes=10, crane=None, planar=False, rigid_cable=False, trolley="force",
                 inputs=None, outputs=None, nodes=(), static_correction=0, zeta=None, rayleigh=None,
                 rayleigh_zeta=None):
    """One call from a frame to a linear plant at ``s`` (builds the basis and the plant).

    Parameters
    ----------
    frame : Frame or FEModel or Model
        The frame.
    s : float
        Trolley position along the top beam [m].
    n_modes : int, optional
        Number of frame modes.
    crane : CraneParams, optional
        Crane parameters; default thesis Table 5.3 (``load_crane_params()``).
    planar : bool, optional
        Planar swing (``phi = 0``).
    rigid_cable : bool, optional
        Inextensible cable.
    trolley : {"force", "acceleration"}, optional
        Input on ``x_T``.
    inputs, outputs : sequence of str, optional
        See :class:`~gantryctl.reduce.ReducedPlant`.
    nodes : sequence of str or int, optional
        Extra output nodes.
    static_correction : int, optional
        Static correction vectors (see :func:`~gantryctl.reduce.modal_basis`).
    zeta, rayleigh, rayleigh_zeta : optional
        Frame damping (see :func:`~gantryctl.reduce.modal_basis`).

    Returns
    -------
    control.StateSpace
    """
    crane = load_crane_params() if crane is None else crane
    basis = modal_basis(frame, n_modes, static_correction=static_correction, zeta=zeta, rayleigh=rayleigh,
                        rayleigh_zeta=rayleigh_zeta)
    plant = ReducedPlant(basis, crane, planar=planar, rigid_cable=rigid_cable, trolley=trolley, inputs=inputs,
                         outputs=outputs, nodes=nodes)
    return linearize(plant, s)


# ----------------------------------------------------------------------------------------
# families over the travel
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class PlantFamily:
    """Linear plants on a grid of trolley positions, with an interpolating evaluator.

    All members share the state basis (the same modal coordinates), so the matrices can
    be interpolated entry by entry for gain scheduling.

    Parameters
    ----------
    s : numpy.ndarray
        Grid of trolley positions [m], ascending, shape ``(N,)``.
    A, B, C, D : numpy.ndarray
        Stacked matrices, shapes ``(N, n_x, n_x)``, ``(N, n_x, n_u)``, ``(N, n_y, n_x)``,
        ``(N, n_y, n_u)``.
    operating_points : tuple of OperatingPoint
        The equilibria.
    state_names, input_names, output_names : tuple of str
        Labels.
    """

    s: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    operating_points: tuple
    state_names: tuple
    input_names: tuple
    output_names: tuple

    def __len__(self):
        return self.s.size

    def system(self, i):
        """Member ``i`` as a ``control.StateSpace``.

        Parameters
        ----------
        i : int
            Index into :attr:`s`.

        Returns
        -------
        control.StateSpace
        """
        return self._ss(self.A[i], self.B[i], self.C[i], self.D[i], _sys_name(self.s[i]))

    @property
    def systems(self):
        """All members as ``control.StateSpace`` (a list)."""
        return [self.system(i) for i in range(self.s.size)]

    def _ss(self, A, B, C, D, name):
        import control

        return control.ss(A, B, C, D, states=list(self.state_names), inputs=list(self.input_names),
                          outputs=list(self.output_names), name=name)

    def matrices_at(self, s, method="linear"):
        """Interpolated ``(A, B, C, D)`` at position ``s``.

        Parameters
        ----------
        s : float
            Trolley position [m], inside the grid.
        method : {"linear", "pchip"}, optional
            Piecewise-linear (default; exact at grid points, and the matrices have kinks
            at the element nodes where the shape functions' curvature jumps) or
            shape-preserving cubic.

        Returns
        -------
        tuple of numpy.ndarray
        """
        s = float(s)
        if not self.s[0] - 1e-12 <= s <= self.s[-1] + 1e-12:
            raise GantryError("position outside the family's grid", field="s", value=s,
                              expected=f"{self.s[0]:g}..{self.s[-1]:g} m")
        if method == "linear":
            j = int(np.clip(np.searchsorted(self.s, s) - 1, 0, self.s.size - 2)) if self.s.size > 1 else 0
            if self.s.size == 1:
                return self.A[0], self.B[0], self.C[0], self.D[0]
            w = (s - self.s[j]) / (self.s[j + 1] - self.s[j])
            return tuple((1 - w) * X[j] + w * X[j + 1] for X in (self.A, self.B, self.C, self.D))
        if method == "pchip":
            from scipy.interpolate import PchipInterpolator

            return tuple(PchipInterpolator(self.s, X, axis=0)(s) for X in (self.A, self.B, self.C, self.D))
        raise GantryError("unknown interpolation", field="method", value=method, expected="'linear' or 'pchip'")

    def at(self, s, method="linear"):
        """The interpolated plant at ``s`` as a ``control.StateSpace`` (gain scheduling).

        Parameters
        ----------
        s : float
            Trolley position [m].
        method : {"linear", "pchip"}, optional
            See :meth:`matrices_at`.

        Returns
        -------
        control.StateSpace
        """
        A, B, C, D = self.matrices_at(s, method)
        return self._ss(A, B, C, D, _sys_name(s, "~"))

    def poles(self):
        """Eigenvalues of every member, shape ``(N, n_x)``, sorted by imaginary part.

        Returns
        -------
        numpy.ndarray
        """
        out = np.empty((self.s.size, self.A.shape[1]), dtype=complex)
        for i in range(self.s.size):
            ev = np.linalg.eigvals(self.A[i])
            out[i] = ev[np.lexsort((ev.real, ev.imag))]
        return out

    def save(self, path):
        """Save the family as ``.npz`` (matrices, grid, names, trim forces).

        Parameters
        ----------
        path : str or pathlib.Path
            File name ending in ``.npz`` (written atomically).
        """
        from .result import check_writable, save_arrays

        p = check_writable(path, field="path", suffixes=(".npz",))
        save_arrays(p, dict(s=self.s, A=self.A, B=self.B, C=self.C, D=self.D,
                            x0=np.array([op.x for op in self.operating_points]),
                            u0=np.array([op.u for op in self.operating_points]),
                            trim_force=np.array([op.trim_force for op in self.operating_points]),
                            state_names=np.array(self.state_names), input_names=np.array(self.input_names),
                            output_names=np.array(self.output_names)))


def plant_family(plant, s_grid, *, crane=None, trim=True):
    """Linear plants at every position of a grid along the top beam.

    Parameters
    ----------
    plant : ReducedPlant
        The plant.
    s_grid : array_like or int
        Positions [m] (ascending), or a number of equally spaced positions over the
        whole top beam.
    crane : CraneParams, optional
        Override the crane parameters.
    trim : bool, optional
        Apply the holding force (see :func:`static_equilibrium`).

    Returns
    -------
    PlantFamily
    """
    if isinstance(s_grid, (int, np.integer)) and not isinstance(s_grid, bool):
        if plant.basis is None:
            raise GantryError("a rigid frame has no top beam: give the positions", field="s_grid", value=s_grid)
        if s_grid < 1:
            raise GantryError("need at least one position", field="s_grid", value=s_grid, expected=">= 1")
        s_grid = np.linspace(0.0, plant.basis.length, int(s_grid))
    s = np.asarray(s_grid, dtype=float).ravel()
    if s.size == 0 or np.any(np.diff(s) <= 0):
        raise GantryError("positions must be strictly ascending", field="s_grid", value=s[:5].tolist(),
                          expected="an ascending grid")
    crane = plant.crane if crane is None else crane
    As, Bs, Cs, ops = [], [], [], []
    for si in s:
        op = static_equilibrium(plant, si, crane=crane, trim=trim)
        so = second_order(plant, op.x, op.u, crane=crane)
        _check_mass(so)
        A, B = _first_order(plant, so, plant.input_names)
        As.append(A)
        Bs.append(B)
        Cs.append(plant.output_jacobian(op.x))
        ops.append(op)
    A, B, C = np.array(As), np.array(Bs), np.array(Cs)
    D = np.zeros((s.size, C.shape[1], B.shape[2]))
    return PlantFamily(s, A, B, C, D, tuple(ops), plant.state_names, plant.input_names, plant.output_names)


# ----------------------------------------------------------------------------------------
# poles, frequencies, damping; migration with s, m_p, l_p
# ----------------------------------------------------------------------------------------
def modal_summary(sys_or_A):
    """Poles, natural frequencies and damping ratios of a linear system.

    Parameters
    ----------
    sys_or_A : control.StateSpace or array_like
        The system or its state matrix.

    Returns
    -------
    poles : numpy.ndarray
        Eigenvalues (complex), sorted by natural frequency then imaginary part.
    wn : numpy.ndarray
        Natural frequencies ``|p|`` [rad/s].
    zeta : numpy.ndarray
        Damping ratios ``-Re(p) / |p|`` (1 for a stable real pole, -1 for an unstable
        one, 0 for a pole at the origin).
    """
    A = getattr(sys_or_A, "A", sys_or_A)
    p = np.linalg.eigvals(np.asarray(A, dtype=float))
    wn = np.abs(p)
    order = np.lexsort((p.imag, wn))
    p, wn = p[order], wn[order]
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(wn > 0, -p.real / np.where(wn > 0, wn, 1.0), 0.0)
    return p, wn, zeta


@dataclasses.dataclass(frozen=True, eq=False)
class PoleMigration:
    """Poles of the linear plant along a parameter sweep, tracked by continuity.

    Parameters
    ----------
    parameter : str
        Swept quantity: ``"s"`` [m], ``"m_p"`` [kg], ``"l_p"`` [m], ``"k"`` [N/m] or
        ``"m_T"`` [kg].
    values : numpy.ndarray
        Its values, shape ``(N,)``.
    poles : numpy.ndarray
        Complex poles, shape ``(N, n_x)``; column ``j`` follows one pole.
    s : float or None
        The fixed trolley position of an ``m_p``/``l_p``/``k``/``m_T`` sweep.
    """

    parameter: str
    values: np.ndarray
    poles: np.ndarray
    s: float | None = None

    @property
    def wn(self):
        """Natural frequencies ``|p|`` [rad/s], shape ``(N, n_x)``."""
        return np.abs(self.poles)

    @property
    def zeta(self):
        """Damping ratios ``-Re(p)/|p|``, shape ``(N, n_x)``."""
        wn = self.wn
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(wn > 0, -self.poles.real / np.where(wn > 0, wn, 1.0), 0.0)

    def branch(self, near):
        """Index of the tracked pole closest to ``near`` at the first value.

        Parameters
        ----------
        near : complex
            A pole location [rad/s] at ``values[0]``.

        Returns
        -------
        int
        """
        return int(np.argmin(np.abs(self.poles[0] - complex(near))))

    def to_dict(self):
        """JSON-ready summary (upper-half-plane poles).

        Returns
        -------
        dict
        """
        keep = self.poles[0].imag >= 0
        return {"parameter": self.parameter, "values": self.values.tolist(), "s": self.s,
                "wn_rad_s": self.wn[:, keep].tolist(), "zeta": self.zeta[:, keep].tolist()}


def _track(P):
    from scipy.optimize import linear_sum_assignment

    out = np.empty_like(P)
    out[0] = P[0]
    for i in range(1, P.shape[0]):
        cost = np.abs(out[i - 1][:, None] - P[i][None, :])
        _, col = linear_sum_assignment(cost)
        out[i] = P[i][col]
    return out


_SWEEPABLE = ("s", "m_p", "l_p", "k", "m_T")


def pole_migration(plant, parameter, values, *, s=None):
    """Poles of the linear plant as a parameter varies (others fixed).

    Parameters
    ----------
    plant : ReducedPlant
        The plant (its crane parameters are the base values).
    parameter : {"s", "m_p", "l_p", "k", "m_T"}
        What to sweep.
    values : array_like
        The values [SI].
    s : float, optional
        Trolley position for the parameter sweeps other than ``"s"`` [m]; default the
        measurement point c_p's position (the top-beam centre), 0 for a rigid frame.

    Returns
    -------
    PoleMigration
    """
    if parameter not in _SWEEPABLE:
        raise GantryError("unknown sweep parameter", field="parameter", value=parameter,
                          expected="one of " + ", ".join(_SWEEPABLE))
    vals = np.asarray(values, dtype=float).ravel()
    if vals.size == 0:
        raise GantryError("no values", field="values", value=[], expected="at least one value")
    P = []
    if parameter == "s":
        for v in vals:
            P.append(np.linalg.eigvals(linearize(plant, v).A))
        s_fixed = None
    else:
        if s is None:
            s = 0.0 if plant.basis is None else float(plant.basis.frame.nodes[plant.basis.frame.cp_node][0]
                                                      - plant.basis.frame.nodes[plant.basis.top_nodes[0]][0])
        s_fixed = float(s)
        for v in vals:
            cr = dataclasses.replace(plant.crane, **{parameter: float(v)})
            P.append(np.linalg.eigvals(linearize(plant, s_fixed, crane=cr).A))
    P = _track(np.array(P))
    return PoleMigration(parameter, vals, P, s_fixed)


# ----------------------------------------------------------------------------------------
# frequency responses and the modal-truncation report
# ----------------------------------------------------------------------------------------
def _frf(A, B, C, f_hz):
    """C (j w I - A)^-1 B for the columns of B and rows of C, shape (nf, ny, nu)."""
    w = 2.0 * np.pi * np.asarray(f_hz, dtype=float)
    n = A.shape[0]
    lam, V = np.linalg.eig(A)
    cond = np.linalg.cond(V)
    if n > 60 and cond < 1e8:
        CV = C @ V
        ViB = np.linalg.solve(V, B)
        H = np.einsum("yk,fk,ku->fyu", CV, 1.0 / (1j * w[:, None] - lam[None, :]), ViB)
        return H
    H = np.empty((w.size, C.shape[0], B.shape[1]), dtype=complex)
    I = np.eye(n)
    for i, wi in enumerate(w):
        H[i] = C @ np.linalg.solve(1j * wi * I - A, B)
    return H


def transfer(sys, source, target, f_hz):
    """Frequency response from ``source`` to ``target`` of a linear plant.

    Parameters
    ----------
    sys : control.StateSpace
        A plant with named inputs and outputs.
    source : str
        An input name (``"f_x"``), or an output name (``"x_T"``): then the response is
        the ratio ``G_target,u / G_source,u`` for the first input ``u``, i.e. the response
        of ``target`` to a motion of ``source`` (``x_T -> theta``: swing per metre of
        trolley travel, independent of how the motion is produced).
    target : str
        An output name.
    f_hz : array_like
        Frequencies [Hz].

    Returns
    -------
    numpy.ndarray
        Complex response at each frequency.
    """
    outs = list(sys.output_labels)
    ins = list(sys.input_labels)
    if target not in outs:
        raise GantryError("unknown output", field="target", value=target, expected="one of " + ", ".join(outs))
    A, B, C = np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)
    if source in ins:
        H = _frf(A, B[:, [ins.index(source)]], C[[outs.index(target)]], f_hz)
        return H[:, 0, 0]
    if source in outs:
        H = _frf(A, B[:, [0]], C[[outs.index(target), outs.index(source)]], f_hz)
        return H[:, 0, 0] / H[:, 1, 0]
    raise GantryError("unknown source", field="source", value=source,
                      expected="an input (" + ", ".join(ins) + ") or an output (" + ", ".join(outs) + ")")


@dataclasses.dataclass(frozen=True, eq=False)
class TruncationReport:
    """How many frame modes the linear plant needs for given transfer functions.

    Parameters
    ----------
    s : float
        Trolley position [m].
    n_values : numpy.ndarray
        Basis sizes tried.
    n_ref : int
        Basis size of the reference (``n_free``: the full FE model, exactly).
    band_hz : tuple of float
        Frequency band [Hz].
    tol : float
        Relative error bound.
    pairs : tuple of (str, str)
        ``(source, target)`` pairs (see :func:`transfer`).
    errors : numpy.ndarray
        Largest error over the band (see ``metric``), shape ``(len(n_values), len(pairs))``.
    n_needed : tuple
        Smallest ``n`` in ``n_values`` from which on the error stays below ``tol``, per
        pair (``None`` if none does).
    metric : str
        ``"peak"`` (relative to the largest reference response in the band) or
        ``"pointwise"``.
    static_correction : int
        Static correction vectors added to each truncated basis.
    """

    s: float
    n_values: np.ndarray
    n_ref: int
    band_hz: tuple
    tol: float
    pairs: tuple
    errors: np.ndarray
    n_needed: tuple
    metric: str = "peak"
    static_correction: int = 0

    def table(self):
        """Plain-text table of the errors.

        Returns
        -------
        str
        """
        extra = f" + {self.static_correction} static" if self.static_correction else ""
        head = f"{'n' + extra:>5}  " + "  ".join(f"{a + '->' + b:>16}" for a, b in self.pairs)
        rows = [head]
        for i, n in enumerate(self.n_values):
            rows.append(f"{int(n):>5}  " + "  ".join(f"{e:>16.3e}" for e in self.errors[i]))
        rows.append("needed " + ", ".join(f"{a}->{b}: {m}" for (a, b), m in zip(self.pairs, self.n_needed))
                    + f" ({self.metric} error < {self.tol:g} over {self.band_hz[0]:g}..{self.band_hz[1]:g} Hz, "
                      f"reference n = {self.n_ref})")
        return "\n".join(rows)

    def to_dict(self):
        """JSON-ready summary.

        Returns
        -------
        dict
        """
        return {"s": self.s, "n_values": self.n_values.tolist(), "n_ref": self.n_ref, "band_hz": list(self.band_hz),
                "tol": self.tol, "pairs": [list(p) for p in self.pairs], "errors": self.errors.tolist(),
                "n_needed": list(self.n_needed), "metric": self.metric, "static_correction": self.static_correction}


def truncation_report(frame, s, n_values, *, crane=None, n_ref=None, band_hz=(0.3, 12.0), n_freq=300,
                      tol=0.01, pairs=(("x_T", "theta"), ("f_x", "cp_y")), metric="peak", static_correction=0,
                      planar=True, rigid_cable=False, zeta=None, rayleigh=None, rayleigh_zeta=0.02):
    """Modal-truncation error of the linear plant's transfer functions over a band.

    Parameters
    ----------
    frame : Frame or FEModel or Model
        The frame.
    s : float
        Trolley position [m].
    n_values : sequence of int
        Numbers of modes to try (ascending).
    crane : CraneParams, optional
        Crane parameters; default thesis chapter 6 (``load_crane_params(variant="chapter6")``).
    n_ref : int, optional
        Basis size of the reference; default all free DOFs (then the reference *is* the
        full FE model's linearization).
    band_hz : (float, float), optional
        Frequency band [Hz].
    n_freq : int, optional
        Log-spaced frequencies in the band.
    tol : float, optional
        Error bound for ``n_needed``.
    pairs : sequence of (str, str), optional
        ``(source, target)`` transfer functions (see :func:`transfer`).
    metric : {"peak", "pointwise"}, optional
        ``"peak"``: ``max |G_n - G_ref| / max |G_ref|`` over the band (the error relative to
        the largest response, robust near the zeros of ``G``); ``"pointwise"``:
        ``max |G_n - G_ref| / |G_ref|``.
    static_correction : int, optional
        Static correction vectors added to every truncated basis (see
        :func:`~gantryctl.reduce.modal_basis`). The quasi-static part of ``f_x -> c_p``
        (the load moving along the influence line) converges slowly with modes alone.
    planar, rigid_cable : bool, optional
        Crane model options.
    zeta, rayleigh, rayleigh_zeta : optional
        Frame damping (see :func:`~gantryctl.reduce.modal_basis`); default Rayleigh with
        2 % at the first two modes. Undamped resonances make a pointwise relative error
        near a peak meaningless (it measures the frequency shift times the peak height).

    Returns
    -------
    TruncationReport
    """
    if metric not in ("peak", "pointwise"):
        raise GantryError("unknown error metric", field="metric", value=metric, expected="'peak' or 'pointwise'")
    fe = _fe_of(frame)
    crane = load_crane_params(variant="chapter6") if crane is None else crane
    n_ref = fe.n_free if n_ref is None else int(n_ref)
    n_values = np.asarray(sorted(int(n) for n in n_values))
    if n_values.size == 0 or n_values[-1] + static_correction > n_ref:
        raise GantryError("basis sizes must be <= the reference size", field="n_values",
                          value=n_values.tolist(), expected=f"1..{n_ref} (with the static corrections)")
    f = np.geomspace(band_hz[0], band_hz[1], int(n_freq))
    damping = dict(zeta=zeta, rayleigh=rayleigh, rayleigh_zeta=rayleigh_zeta)
    if rayleigh_zeta is not None and rayleigh is None and zeta is None:
        w = modal_basis(fe, 2).omega  # the same Rayleigh coefficients for every basis
        from .fe.assemble import rayleigh_coefficients

        damping = dict(rayleigh=rayleigh_coefficients(float(w[0]), float(w[1]), float(rayleigh_zeta)))
    full = modal_basis(fe, n_ref, **damping)
    outs = tuple(dict.fromkeys([t for _, t in pairs] + [a for a, _ in pairs if a not in ("f_x", "a_x", "f_z", "f_h")]))

    def resp(basis):
        pl = ReducedPlant(basis, crane, planar=planar, rigid_cable=rigid_cable, outputs=outs)
        sys = linearize(pl, s)
        return [transfer(sys, a, b, f) for a, b in pairs]

    ref = resp(full)
    errs = np.empty((n_values.size, len(pairs)))
    for i, n in enumerate(n_values):
        if static_correction:
            basis = modal_basis(fe, int(n), static_correction=static_correction, **damping)
        else:
            basis = full.truncate(int(n)) if n < n_ref else full
        got = resp(basis)
        for j in range(len(pairs)):
            d = np.abs(got[j] - ref[j])
            errs[i, j] = np.max(d / np.abs(ref[j])) if metric == "pointwise" else np.max(d) / np.max(np.abs(ref[j]))
    needed = []
    for j in range(len(pairs)):
        ok = errs[:, j] < tol
        k = None
        for i in range(n_values.size):
            if ok[i:].all():
                k = int(n_values[i])
                break
        needed.append(k)
    return TruncationReport(float(s), n_values, n_ref, tuple(float(b) for b in band_hz), float(tol),
                            tuple(tuple(p) for p in pairs), errs, tuple(needed), metric, int(static_correction))


# ----------------------------------------------------------------------------------------
# the full-FE linearization, written independently (the reference for convergence)
# ----------------------------------------------------------------------------------------
def full_fe_second_order(frame, s, crane, *, planar=False, rigid_cable=False, trolley="force", rayleigh=None):
    """Linearization of the crane on the *full* FE frame (all free DOFs), by hand.

    Independent of CasADi and of the modal reduction: the Hessian of the potential and
    the mass matrix ``sum m J^T J`` at the static equilibrium, with the frame's own
    ``K`` and ``M``. Coordinates ``q = (x_T, theta[, phi][, delta], d_free)``:

    * ``M = blockdiag(0, M_frame) + m_T J_T^T J_T + m_p J_p^T J_p`` with
      ``J_T = [t, 0, 0, 0, N(s)]``, ``t = (1 + u', v', w')`` at the static deflection,
      and ``J_p = J_T + [0, rho e_x, -rho e_z, -e_y, 0]``;
    * ``K = blockdiag(0, K_frame)`` plus ``(m_T + m_p) g N_v'(s)`` coupling ``x_T`` and
      ``d``, ``(m_T + m_p) g v''(s)`` on ``x_T``, ``m_p g rho`` on the swing angles and
      ``k`` on the cable (``rho = l_p + m_p g / k``);
    * ``C = blockdiag(0, a M + b K)`` plus the swing and cable dampers.

    Parameters
    ----------
    frame : Frame or FEModel or Model
        The frame.
    s : float
        Trolley position [m].
    crane : CraneParams
        Crane parameters.
    planar, rigid_cable : bool, optional
        Crane model options.
    trolley : {"force", "acceleration"}, optional
        ``"acceleration"`` marks ``x_T`` as prescribed.
    rayleigh : (float, float), optional
        Rayleigh coefficients ``(a, b)`` of the frame [1/s, s].

    Returns
    -------
    SecondOrder
        Over ``(crane coordinates, free frame DOFs)``; ``B`` holds ``(f_x, f_z, f_h)``.
    """
    fe = _fe_of(frame)
    fr = fe.frame
    top = _top_nodes(fr)
    xn = np.asarray(fr.top_beam_x, dtype=float)
    s = float(s)
    if not -1e-9 * xn[-1] <= s <= xn[-1] * (1 + 1e-9):
        raise GantryError("trolley position outside the top beam", field="s", value=s, expected=f"0..{xn[-1]:g} m")
    e = int(np.clip(np.searchsorted(xn, s, side="right") - 1, 0, xn.size - 2))
    L = xn[e + 1] - xn[e]
    Nn, dN, ddN = shape_functions((s - xn[e]) / L, L)
    gdofs = (6 * top[[e, e + 1]][:, None] + np.arange(6)[None, :]).ravel()
    loc = fe.free_index(gdofs)
    nf = fe.n_free
    Ng, dNg, ddNg = (np.zeros((3, nf)) for _ in range(3))
    ok = loc >= 0
    Ng[:, loc[ok]] = Nn[:, ok]
    dNg[:, loc[ok]] = dN[:, ok]
    ddNg[:, loc[ok]] = ddN[:, ok]
    m_T, m_p, g = crane.m_T, crane.m_p, crane.g
    W = (m_T + m_p) * g
    d0 = static_solve(fe, fe.expand(-W * Ng[1]))[fe.free]
    names = ["x_T", "theta"] + ([] if planar else ["phi"]) + ([] if rigid_cable else ["delta"])
    nc = len(names)
    rho = crane.l_p + (0.0 if rigid_cable else static_stretch(crane))
    nq = nc + nf
    JT = np.zeros((3, nq))
    JT[:, 0] = np.array([1.0, 0.0, 0.0]) + dNg @ d0
    JT[:, nc:] = Ng
    Jp = JT.copy()
    Jp[0, 1] += rho
    if not planar:
        Jp[2, names.index("phi")] -= rho
    if not rigid_cable:
        Jp[1, names.index("delta")] -= 1.0
    Mf, Kf = fe.Mff.toarray(), fe.Kff.toarray()
    M = m_T * JT.T @ JT + m_p * Jp.T @ Jp
    M[nc:, nc:] += Mf
    K = np.zeros((nq, nq))
    K[nc:, nc:] = Kf
    K[0, nc:] = K[nc:, 0] = W * dNg[1]
    K[0, 0] = W * (ddNg[1] @ d0)
    K[1, 1] = m_p * g * rho
    if not planar:
        K[names.index("phi")] = 0.0
        K[names.index("phi"), names.index("phi")] = m_p * g * rho
    if not rigid_cable:
        K[names.index("delta"), names.index("delta")] = crane.k
    C = np.zeros((nq, nq))
    if rayleigh is not None:
        a, b = rayleigh
        C[nc:, nc:] = a * Mf + b * Kf
    C[1, 1] += crane.c_theta
    if not planar:
        C[names.index("phi"), names.index("phi")] += crane.c_phi
    if not rigid_cable:
        C[names.index("delta"), names.index("delta")] += crane.c_delta
    B = np.zeros((nq, 3))
    if trolley == "force":
        B[0, 0] = 1.0
    B[:, 1] = JT[2]
    if not rigid_cable:
        B[names.index("delta"), 2] = -1.0
    qn = tuple(names) + tuple(f"d[{i}]" for i in range(nf))
    return SecondOrder(0.5 * (M + M.T), C, 0.5 * (K + K.T), B, qn, (0,) if trolley == "acceleration" else ())
