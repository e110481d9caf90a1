"""Equations of motion of a trolley with a swinging payload on a moving support.

This module is the *one symbolic source* of the crane dynamics (DESIGN.md, physics
decision 1). Nothing here is transcribed from the printed Lagrange equations of the
thesis (Eqs. 46a, 48a-g, 50, 52, 55 contain typos, see ``docs/derivation.md``). The
ground truth is

* the position vectors (Eq. 44a-b) of the trolley and the payload,
  ``r_T = (x_T + u_T, v_T, w_T)`` and
  ``r_p = r_T + (l_p + delta) (sin(theta) cos(phi), -cos(theta) cos(phi), -sin(phi))``,
* the kinetic energy of the two point masses,
  ``T = 1/2 m_T |d r_T/dt|^2 + 1/2 m_p |d r_p/dt|^2``,
* the potential ``V = g (m_T y_T + m_p y_p) + 1/2 k delta^2`` (Eqs. 45c, 46b),
* Rayleigh dissipation ``R = 1/2 (c_theta theta_dot^2 + c_phi phi_dot^2 + c_delta delta_dot^2)``,
* the virtual work of the inputs ``dW = f_x dx_T + f_z dz_T - f_h d delta``.

CasADi (SX) differentiates the Lagrangian. The support displacement at the trolley,
``(u_T, v_T, w_T) = field(x_T, s, p)``, is a caller-supplied field, linear in the
support coordinates ``s`` and smooth in ``x_T``; because it is evaluated at the moving
point ``x_T(t)`` the total time derivatives produce the convective terms
``u'' x_dot^2 + 2 u_dot' x_dot + u' x_ddot`` and, in the rows of ``s``, the moving-mass,
Coriolis and centrifugal matrices of the moving finite element (Eqs. 12-16).

Axes: x along the top beam, y vertical up, z lateral; gravity acts along -y.
SI units throughout: [m], [kg], [N], [rad], [s].

The equations are produced in the form ``M(q) q_ddot + h(q, q_dot) = B(q) u`` with
``q = (s, x_T, theta, phi, delta)`` (``phi`` dropped when planar, ``delta`` dropped when
the cable is rigid, ``s`` empty when the frame is rigid) and
``u = (f_x | a_x, f_z, f_h)``. The frame's own mass, damping and stiffness are *not*
in ``M`` and ``h``: the simulator adds them. The rows of ``s`` hold what the crane
adds to the frame (moving mass ``(m_T + m_p) N^T N``, Coriolis, centrifugal terms and
the reaction ``-N^T F``).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Callable

import casadi as ca
import numpy as np

from .errors import GantryError, check_nonnegative, check_positive
from .integrate import rk_step, tableau
from .params import CRANE_PARAM_NAMES, G_STANDARD, CraneParams, static_stretch

__all__ = [
    "G_STANDARD",
    "CRANE_PARAM_NAMES",
    "CraneParams",
    "CraneOptions",
    "SupportField",
    "CraneSymbols",
    "CraneModel",
    "build_crane_model",
    "hermite_shape_functions_sym",
    "rigid_field",
    "direct_field",
    "element_field",
    "modal_element_field",
    "modal_beam_field",
    "point_field",
    "static_stretch",
    "check_swing_angles",
]

# The crane parameters live with the other parameter dataclasses (params.py); re-exported
# here because the equations are written in their order.
def check_swing_angles(phi, *, limit=math.radians(85.0)):
    """Raise if the out-of-plane angle is near the spherical-coordinate singularity.

    At ``|phi| = 90 deg`` the cable lies along z, ``theta`` is undefined and the
    ``theta`` row of the mass matrix (``m_p rho^2 cos^2(phi)``) vanishes.

    Parameters
    ----------
    phi : float or array_like
        Out-of-plane swing angle(s) [rad].
    limit : float, optional
        Largest admissible ``|phi|`` [rad]; default 85 deg.

    Returns
    -------
    numpy.ndarray
        ``phi`` as a float array, if admissible.

    Raises
    ------
    GantryError
        ``field="phi"``, if any ``|phi| >= limit`` or a value is not finite.
    """
    arr = np.asarray(phi, dtype=float)
    bad = ~np.isfinite(arr) | (np.abs(arr) >= limit)
    if np.any(bad):
        worst = float(arr.ravel()[bad.ravel()][0])
        raise GantryError(
            "out-of-plane swing angle too close to the spherical-coordinate singularity at +-90 deg",
            field="phi", value=worst, expected=f"|phi| < {limit:.6g} rad ({math.degrees(limit):.4g} deg)")
    return arr


@dataclasses.dataclass(frozen=True)
class CraneOptions:
    """Which reduction of the crane model to build.

    Parameters
    ----------
    rigid_cable : bool
        Remove the cable stretch ``delta`` (inextensible cable of length ``l_p``).
    planar : bool
        Remove the out-of-plane angle ``phi`` (swing in the x-y plane only).
    trolley : {"force", "acceleration"}
        ``"force"``: ``u[0]`` is the drive force ``f_x`` [N], the generalized force
        conjugate to ``x_T``. ``"acceleration"``: ``u[0]`` is the prescribed trolley
        acceleration ``a_x = x_T_ddot`` [m/s^2]; the ``x_T`` row then gives the drive
        force needed (output ``f_drive``). A trolley held fixed is ``a_x = 0`` with zero
        initial speed.
    jit : bool
        Compile the Functions with CasADi's JIT (``compiler="shell"``, gcc). Off by
        default; clang is not supported here.
    """

    rigid_cable: bool = False
    planar: bool = False
    trolley: str = "force"
    jit: bool = False

    def __post_init__(self):
        if self.trolley not in ("force", "acceleration"):
            raise GantryError("unknown trolley mode", field="trolley", value=self.trolley,
                              expected="'force' or 'acceleration'")
        for name in ("rigid_cable", "planar", "jit"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise GantryError("must be a bool", field=name, value=getattr(self, name), expected="True or False")


# ----------------------------------------------------------------------------------------
# support fields
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SupportField:
    """Displacement of the trolley's contact point as a linear field of support coordinates.

    Parameters
    ----------
    name : str
        Human-readable name.
    n_s : int
        Number of support coordinates ``s``.
    param_names : tuple of str
        Names of the field parameters (appended to the crane parameters in ``p``).
    func : callable
        ``func(x_T, s, p_field) -> (u_T, v_T, w_T)``: CasADi expressions [m] of the
        trolley position ``x_T`` [m], the support coordinates ``s`` (``n_s x 1``) and
        the field parameters (``len(param_names) x 1``). Must be linear in ``s``.
    key : tuple, optional
        Identity for caching compiled models; built-in factories set it. Custom fields
        leave it empty and are cached by the identity of ``func``.
    """

    name: str
    n_s: int
    param_names: tuple
    func: Callable = dataclasses.field(compare=False, repr=False)
    key: tuple = ()

    def __post_init__(self):
        if not isinstance(self.n_s, (int, np.integer)) or self.n_s < 0:
            raise GantryError("must be a non-negative integer", field="n_s", value=self.n_s, expected="integer >= 0")
        if not callable(self.func):
            raise GantryError("must be callable", field="func", value=type(self.func).__name__,
                              expected="func(x_T, s, p) -> (u, v, w)")

    @property
    def n_params(self):
        """Number of field parameters."""
        return len(self.param_names)

    def shapes(self):
        """``(x, p_field) -> (N, N', N'')``: the field's shape functions at ``x`` [m] and their
        first two x-derivatives, each ``3 x n_s`` (the field is linear in ``s``: ``(u, v, w) = N s``).

        Returns
        -------
        casadi.Function
        """
        zs, xs, pf = ca.SX.sym("zs", self.n_s), ca.SX.sym("xs"), ca.SX.sym("pf", self.n_params)
        N = ca.jacobian(ca.vertcat(*self(xs, zs, pf)), zs)
        dN = ca.reshape(ca.jacobian(ca.vec(N), xs), 3, self.n_s)
        ddN = ca.reshape(ca.jacobian(ca.vec(dN), xs), 3, self.n_s)
        return ca.Function("shapes", [xs, pf], [N, dN, ddN])

    @property
    def cache_key(self):
        """Hashable identity used by ``build_crane_model``'s cache."""
        return self.key if self.key else ("custom", self.name, self.n_s, tuple(self.param_names), id(self.func))

    def __call__(self, x_T, s, p):
        out = self.func(x_T, s, p)
        if isinstance(out, (ca.SX, ca.MX, ca.DM)):
            if out.numel() != 3:
                raise GantryError("field must return 3 components", field=f"{self.name}.func",
                                  value=out.shape, expected="(u, v, w)")
            return out[0], out[1], out[2]
        out = tuple(out)
        if len(out) != 3:
            raise GantryError("field must return 3 components", field=f"{self.name}.func",
                              value=len(out), expected="(u, v, w)")
        return out


def hermite_shape_functions_sym(zeta, L):
    """Translation shape functions of the 12-DOF 3D Euler-Bernoulli beam element.

    Table 2.4 of the thesis, DOF order per node ``ux, uy, uz, rx, ry, rz``; node i
    holds DOFs 1-6, node j DOFs 7-12 (1-based as in the thesis). The contact-point
    displacement is ``(u, v, w) = N(zeta, L) @ d``::

        u = N1 d1 + N7 d7                         (axial, linear)
        v = N2 d2 + N6 d6 + N8 d8 + N12 d12       (vertical, Hermite; rz = +dv/dx)
        w = N3 d3 + N5 d5 + N9 d9 + N11 d11       (lateral, Hermite; ry = -dw/dx)

    with ``N1 = 1 - zeta``, ``N7 = zeta``, ``N2 = N3 = 1 - 3 zeta^2 + 2 zeta^3``,
    ``N8 = N9 = 3 zeta^2 - 2 zeta^3``, ``N6 = -N5 = L (zeta - 2 zeta^2 + zeta^3)``,
    ``N12 = -N11 = L (-zeta^2 + zeta^3)``. Torsion (d4, d10) does not move the point.

    Parameters
    ----------
    zeta : casadi.SX or casadi.MX or float
        Local coordinate ``(x - x0) / L`` [-], 0 at node i, 1 at node j.
    L : casadi.SX or casadi.MX or float
        Element length [m].

    Returns
    -------
    casadi.SX or casadi.MX or casadi.DM
        The ``3 x 12`` matrix ``N``; derivatives with respect to ``x`` follow from
        ``casadi.jacobian`` (``d/dx = (1/L) d/dzeta``).
    """
    z = zeta
    n1 = 1 - z
    n7 = z
    h1 = 1 - 3 * z**2 + 2 * z**3
    h3 = 3 * z**2 - 2 * z**3
    h2 = L * (z - 2 * z**2 + z**3)
    h4 = L * (-z**2 + z**3)
    zero = 0
    row_u = ca.horzcat(n1, zero, zero, zero, zero, zero, n7, zero, zero, zero, zero, zero)
    row_v = ca.horzcat(zero, h1, zero, zero, zero, h2, zero, h3, zero, zero, zero, h4)
    row_w = ca.horzcat(zero, zero, h1, zero, -h2, zero, zero, zero, h3, zero, -h4, zero)
    return ca.vertcat(row_u, row_v, row_w)


def _zero_field(x_T, s, p):
    return 0, 0, 0


def rigid_field():
    """A rigid frame: no support coordinates (``n_s = 0``).

    Returns
    -------
    SupportField
    """
    return SupportField("rigid", 0, (), _zero_field, key=("rigid",))


def direct_field(axes="xyz"):
    """Support coordinates that are the contact-point displacements themselves.

    The trolley rides on a lumped support (e.g. the mass-spring-damper of thesis
    Sec. 5.3): ``u_T = s[i]`` for each requested axis, independent of ``x_T``.

    Parameters
    ----------
    axes : str
        Any ordered subset of ``"xyz"``; ``s`` holds the displacements [m] along these
        axes in this order. ``"y"`` is a vertical MSD.

    Returns
    -------
    SupportField
    """
    if not isinstance(axes, str) or not axes or any(a not in "xyz" for a in axes) or len(set(axes)) != len(axes):
        raise GantryError("bad axes", field="axes", value=axes, expected="distinct letters from 'xyz'")

    def func(x_T, s, p):
        comp = [0, 0, 0]
        for i, a in enumerate(axes):
            comp["xyz".index(a)] = s[i]
        return tuple(comp)

    return SupportField(f"direct[{axes}]", len(axes), (), func, key=("direct", axes))


def _element_uvw(x_T, d, x0, L):
    N = hermite_shape_functions_sym((x_T - x0) / L, L)
    uvw = ca.mtimes(N, d)
    return uvw[0], uvw[1], uvw[2]


def element_field():
    """The 12 nodal DOFs of the beam element under the trolley (Eqs. 7-8).

    ``s = d`` (order ``ux, uy, uz, rx, ry, rz`` at node i then node j, in the global
    axes, i.e. for a top-beam element along +x), parameters ``x0`` (global x of
    node i [m]) and ``L`` (element length [m]); ``zeta = (x_T - x0) / L``.

    Returns
    -------
    SupportField
    """

    def func(x_T, s, p):
        return _element_uvw(x_T, s, p[0], p[1])

    return SupportField("element", 12, ("x0", "L"), func, key=("element",))


def point_field():
    """The support motion at the contact point itself: a local quadratic in ``x_T``.

    ``(u, v, w) = a + b (x_T - x_bar) + c (x_T - x_bar)^2 / 2`` with ``s = (a, b, c)``
    (3 + 3 + 3 values [m, -, 1/m]) and the parameter ``x_bar`` [m]. Evaluated at
    ``x_bar = x_T`` the crane's equations see exactly the displacement ``a``, slope ``b``
    and curvature ``c`` of the support under the trolley and their time derivatives
    (Lagrange's equations need no higher x-derivative), so any smooth field gives the
    same equations through ``a = N s_e, b = N' s_e, c = N'' s_e`` (and likewise for the
    rates): the coupled pass evaluates the shape functions once per stage instead of
    differentiating the crane through the 12 element DOFs. The generalized force on
    ``a`` is then the point force ``F`` on the support (``f_s = N^T F``).

    Returns
    -------
    SupportField
    """

    def func(x_T, s, p):
        d = x_T - p[0]
        U = s[0:3] + s[3:6] * d + 0.5 * d * d * s[6:9]
        return U[0], U[1], U[2]

    return SupportField("point", 9, ("x_bar",), func, key=("point",))


def modal_element_field(n_modes):
    """Modal coordinates through the element under the trolley: ``d = Phi_e eta``.

    Parameters
    ----------
    n_modes : int
        Number of modal coordinates ``eta`` (``s = eta``).

    Returns
    -------
    SupportField
        Parameters ``x0`` [m], ``L`` [m] and the ``12 x n_modes`` matrix ``Phi_e``
        (the mode shapes at the element's 12 DOFs) flattened column-major
        (``Phi_e.flatten(order="F")``).
    """
    n = _check_count("n_modes", n_modes)
    names = ("x0", "L") + tuple(f"Phi_e[{i},{j}]" for j in range(n) for i in range(12))

    def func(x_T, s, p):
        phi = ca.reshape(p[2:], 12, n)
        return _element_uvw(x_T, ca.mtimes(phi, s), p[0], p[1])

    return SupportField(f"modal_element[{n}]", n, names, func, key=("modal_element", n))


def modal_beam_field(n_modes, n_elements):
    """Modal coordinates along a whole top beam of ``n_elements`` elements.

    The element under the trolley is selected inside the expression (piecewise in
    ``x_T``), so a multi-step integration may cross element boundaries. ``x_T`` left of
    the first node or right of the last extrapolates the end elements.

    Parameters
    ----------
    n_modes : int
        Number of modal coordinates ``eta`` (``s = eta``).
    n_elements : int
        Number of top-beam elements (``n_elements + 1`` nodes, in order of x).

    Returns
    -------
    SupportField
        Parameters: the node x-coordinates [m] (``n_elements + 1``), then the
        ``6 (n_elements + 1) x n_modes`` nodal mode-shape matrix of the top-beam nodes
        (DOFs ``ux, uy, uz, rx, ry, rz`` per node, in global axes) flattened
        column-major.
    """
    n = _check_count("n_modes", n_modes)
    ne = _check_count("n_elements", n_elements)
    nn = ne + 1
    names = tuple(f"x_node[{i}]" for i in range(nn)) + tuple(
        f"Phi[{i},{j}]" for j in range(n) for i in range(6 * nn))

    def func(x_T, s, p):
        xn = p[:nn]
        phi = ca.reshape(p[nn:], 6 * nn, n)
        total = ca.SX.zeros(3, 1) if isinstance(x_T, ca.SX) else ca.MX.zeros(3, 1)
        for e in range(ne):
            left = 1 if e == 0 else (x_T >= xn[e])
            right = 1 if e == ne - 1 else (x_T < xn[e + 1])
            L = xn[e + 1] - xn[e]
            d = ca.mtimes(phi[6 * e:6 * e + 12, :], s)
            N = hermite_shape_functions_sym((x_T - xn[e]) / L, L)
            total = total + left * right * ca.mtimes(N, d)
        return total[0], total[1], total[2]

    return SupportField(f"modal_beam[{n},{ne}]", n, names, func, key=("modal_beam", n, ne))


def _check_count(name, value):
    if not isinstance(value, (int, np.integer)) or value < 1:
        raise GantryError("must be a positive integer", field=name, value=value, expected="integer >= 1")
    return int(value)


# ----------------------------------------------------------------------------------------
# the symbolic model
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CraneSymbols:
    """The symbolic (CasADi SX) expressions behind a ``CraneModel``.

    For exact Jacobians (linearization, MPC): every expression is built from the
    primitive symbols listed first.

    Parameters
    ----------
    s, sd, sdd : casadi.SX
        Support coordinates, velocities, accelerations (``n_s x 1``).
    c, cd, cdd : casadi.SX
        Crane coordinates ``(x_T, theta[, phi][, delta])`` and their derivatives.
    q, qd, qdd : casadi.SX
        ``vertcat(s, c)`` and derivatives.
    u : casadi.SX
        Inputs ``(f_x | a_x, f_z, f_h)``.
    p : casadi.SX
        Crane then field parameters.
    ps : casadi.SX
        Support parameters ``vec(M_s), vec(C_s), vec(K_s), f_s0`` (monolithic model).
    x : casadi.SX
        Monolithic state ``vertcat(q, qd)``.
    xc : casadi.SX
        Crane state ``vertcat(c, cd)``.
    r_T, r_p : casadi.SX
        Positions of trolley and payload [m] (``3 x 1``).
    v_T, v_p : casadi.SX
        Their velocities [m/s].
    T, V, R : casadi.SX
        Kinetic, potential energy [J] and Rayleigh dissipation [W].
    M, h, B : casadi.SX
        ``M qdd + h = B u`` (``B`` holds the force columns; in acceleration mode its
        first column is zero and ``x_T_ddot = u[0]`` instead).
    residual : casadi.SX
        ``M qdd + h - B u`` (before imposing the trolley acceleration).
    cdd_free : casadi.SX
        Crane accelerations solved with ``sdd`` prescribed (staggered scheme).
    f_s : casadi.SX
        Generalized force of the crane on the support, with ``cdd_free``.
    f_drive : casadi.SX
        Generalized force on ``x_T`` (the drive force) with ``cdd_free``.
    xdot : casadi.SX
        Monolithic state derivative (support with its own ``M_s, C_s, K_s``).
    xc_dot : casadi.SX
        Crane state derivative with prescribed support motion.
    mono_drive : casadi.SX
        Generalized force on ``x_T`` (the drive force) in the monolithic solution.
    """

    s: ca.SX
    sd: ca.SX
    sdd: ca.SX
    c: ca.SX
    cd: ca.SX
    cdd: ca.SX
    q: ca.SX
    qd: ca.SX
    qdd: ca.SX
    u: ca.SX
    p: ca.SX
    ps: ca.SX
    x: ca.SX
    xc: ca.SX
    r_T: ca.SX
    r_p: ca.SX
    v_T: ca.SX
    v_p: ca.SX
    T: ca.SX
    V: ca.SX
    R: ca.SX
    M: ca.SX
    h: ca.SX
    B: ca.SX
    residual: ca.SX
    cdd_free: ca.SX
    f_s: ca.SX
    f_drive: ca.SX
    xdot: ca.SX
    xc_dot: ca.SX
    mono_drive: ca.SX


def _sub(mat, rows, cols=None):
    """Rows/cols of an SX matrix by python index lists (empty lists allowed)."""
    nr = len(rows)
    nc = mat.size2() if cols is None else len(cols)
    if nr == 0 or nc == 0:
        return ca.SX(nr, nc)
    if cols is None:
        return mat[rows, :]
    return mat[rows, cols]


def _solve(A, b):
    if A.size1() == 0:
        return ca.SX(0, b.size2())
    return ca.solve(A, b)


class CraneModel:
    """Compiled crane dynamics for one support field and one set of options.

    Build it with ``build_crane_model`` (cached). Numbers go in and out as
    ``casadi.DM``; wrap them with ``numpy.asarray``. All Functions are SX Functions
    built once; call them positionally (named inputs are listed by ``.name_in()``).

    Parameters
    ----------
    field : SupportField
        Support displacement field at the trolley.
    options : CraneOptions
        Reductions and the meaning of ``u[0]``.

    Attributes
    ----------
    mass : casadi.Function
        ``(q, p) -> M``: crane mass matrix ``n_q x n_q`` (singular in the s-block when
        ``n_s > 0``: the frame's mass is not in it).
    bias : casadi.Function
        ``(q, qd, p) -> h``: Coriolis, centrifugal, gravity, cable-spring, damping terms.
    input_map : casadi.Function
        ``(q, p) -> B``: generalized-force columns of ``u`` (first column zero in
        acceleration mode).
    positions : casadi.Function
        ``(q, p) -> (r_T, r_p)``: trolley and payload positions [m].
    energy : casadi.Function
        ``(q, qd, p) -> (T, V)``: kinetic and potential energy of trolley and payload [J].
    crane_rhs : casadi.Function
        ``(xc, s, sd, sdd, u, p) -> (xc_dot, f_s, f_drive)``: crane ODE with prescribed
        support motion (staggered scheme), the generalized force the crane then exerts
        on the support [N] and the drive force [N].
    crane_step : casadi.Function
        ``(xc, s, sd, sdd, u, p, dt) -> xc_next``: one RK4 step of ``crane_rhs`` with the
        support extrapolated at constant acceleration from the start of the step.
    support_force : casadi.Function
        ``(q, qd, qdd, u, p) -> f_s``: force on the support for given accelerations.
    support_force_split : casadi.Function
        ``(q, qd, cdd, u, p) -> (M_ss, f_s_bar)``: ``f_s = f_s_bar - M_ss sdd`` for given crane
        accelerations ``cdd``; ``M_ss = (m_T + m_p) N^T N`` (moving mass, implicit in
        Newmark).
    support_force_condensed : casadi.Function
        ``(q, qd, u, p) -> (M_eff, f_eff)``: ``f_s = f_eff - M_eff sdd`` with the crane
        accelerations eliminated exactly (``M_eff`` is the Schur complement).
    rhs : casadi.Function
        ``(x, u, p, ps) -> (xdot, f_drive)``: monolithic ODE of crane plus a support
        with its own ``M_s, C_s, K_s`` and a constant generalized load ``f_s0``.
    rk4_step : casadi.Function
        ``(x, u, p, ps, dt) -> x_next``: one RK4 step of ``rhs`` with ``u`` held.
    total_energy : casadi.Function
        ``(x, p, ps) -> E``: crane energy plus ``1/2 sd^T M_s sd + 1/2 s^T K_s s -
        f_s0^T s`` [J].
    symbols : CraneSymbols
        The SX expressions behind all Functions (exact Jacobians).
    q_names, crane_names, state_names, crane_state_names, input_names, param_names : tuple of str
        Labels of ``q``, ``c``, ``x = (q, qd)``, ``xc = (c, cd)``, ``u`` and ``p``.
    n_s, n_c, n_q, n_x, n_xc, n_p, n_ps : int
        Sizes of ``s``, ``c``, ``q``, ``x``, ``xc``, ``p``, ``ps``.

    Notes
    -----
    ``q = (s, x_T, theta[, phi][, delta])`` [m, m, rad, rad, m]; ``c`` is the crane part;
    ``u = (f_x [N] | a_x [m/s^2], f_z [N], f_h [N])``; ``p = (CRANE_PARAM_NAMES...,
    field params...)``; ``ps = (vec M_s [kg], vec C_s [N s/m], vec K_s [N/m], f_s0 [N])``
    (column-major, generalized units of ``s``).
    """

    def __init__(self, field, options):
        self.field = field
        self.options = options
        self._build()

    # -- construction -------------------------------------------------------------------
    def _build(self):
        opt = self.options
        fld = self.field
        n_s = fld.n_s
        SX = ca.SX

        s = SX.sym("s", n_s)
        sd = SX.sym("sd", n_s)
        sdd = SX.sym("sdd", n_s)
        x_T = SX.sym("x_T")
        theta = SX.sym("theta")
        c_list = [x_T, theta]
        names = ["x_T", "theta"]
        phi = 0
        delta = 0
        if not opt.planar:
            phi = SX.sym("phi")
            c_list.append(phi)
            names.append("phi")
        if not opt.rigid_cable:
            delta = SX.sym("delta")
            c_list.append(delta)
            names.append("delta")
        c = ca.vertcat(*c_list)
        n_c = c.numel()
        cd = SX.sym("cd", n_c)
        cdd = SX.sym("cdd", n_c)
        q = ca.vertcat(s, c)
        qd = ca.vertcat(sd, cd)
        qdd = ca.vertcat(sdd, cdd)
        n_q = n_s + n_c

        pc = SX.sym("p_crane", len(CRANE_PARAM_NAMES))
        m_T, m_p, l_p, k, g, c_th, c_ph, c_de = ca.vertsplit(pc)
        pf = SX.sym("p_field", fld.n_params)
        p = ca.vertcat(pc, pf)
        u = SX.sym("u", 3)

        u_T, v_T, w_T = fld(x_T, s, pf)
        r_T = ca.vertcat(x_T + u_T, v_T, w_T)
        if n_s:
            lin = ca.jacobian(r_T, s)
            if ca.depends_on(lin, s):
                raise GantryError("support field must be linear in the support coordinates s",
                                  field=f"{fld.name}.func", expected="(u, v, w) linear in s")
        rho = l_p + delta
        e_hat = ca.vertcat(ca.sin(theta) * ca.cos(phi), -ca.cos(theta) * ca.cos(phi), -ca.sin(phi))
        r_p = r_T + rho * e_hat

        # Lagrange: T from the velocities of the two point masses (total time derivatives).
        v_Tv = ca.jtimes(r_T, q, qd)
        v_pv = ca.jtimes(r_p, q, qd)
        T = 0.5 * m_T * ca.dot(v_Tv, v_Tv) + 0.5 * m_p * ca.dot(v_pv, v_pv)
        V = g * (m_T * r_T[1] + m_p * r_p[1]) + 0.5 * k * delta**2
        R = 0.5 * c_th * cd[1] ** 2
        if not opt.planar:
            R = R + 0.5 * c_ph * cd[2] ** 2
        if not opt.rigid_cable:
            R = R + 0.5 * c_de * cd[n_c - 1] ** 2
        Lag = T - V
        mom = ca.gradient(T, qd)
        M = ca.jacobian(mom, qd)
        M = 0.5 * (M + M.T)  # exact already (T is a quadratic form); enforce bitwise symmetry
        h = ca.mtimes(ca.jacobian(mom, q), qd) - ca.gradient(Lag, q) + ca.gradient(R, qd)

        i_s = list(range(n_s))
        i_x = n_s
        i_pend = list(range(n_s + 1, n_q))
        # virtual work: f_x on x_T (drive, internal between trolley and rail), f_z on the
        # trolley along global z, f_h an extra cable tension (shortens rho).
        f_x, f_z, f_h = ca.vertsplit(u)
        Q = ca.gradient(r_T[2], q) * f_z
        if opt.trolley == "force":
            Q = Q + ca.vertcat(SX(n_s, 1), f_x, SX(n_c - 1, 1))
        if not opt.rigid_cable:
            Q = Q - ca.vertcat(SX(n_q - 1, 1), f_h)
        B = ca.jacobian(Q, u)
        residual = ca.mtimes(M, qdd) + h - Q

        # partition: free crane coordinates F, known accelerations K
        accel = opt.trolley == "acceleration"
        i_free = i_pend if accel else [i_x] + i_pend
        if accel:
            qdd_known = ca.vertcat(sdd, u[0], SX(n_c - 1, 1))
        else:
            qdd_known = ca.vertcat(sdd, SX(n_c, 1))
        # staggered: sdd prescribed
        A = _sub(M, i_free, i_free)
        rhs_free = _sub(Q - h - ca.mtimes(M, qdd_known), i_free)
        acc_free = _solve(A, rhs_free)
        qdd_stag = qdd_known
        for j, i in enumerate(i_free):
            qdd_stag = _set(qdd_stag, i, acc_free[j])
        cdd_free = qdd_stag[n_s:]
        force_side = h - Q + ca.mtimes(M, qdd_stag)
        f_s = -_sub(force_side, i_s)
        # generalized force on x_T needed besides the other inputs (f_x itself in force mode)
        Q_nofx = Q if accel else ca.substitute(Q, f_x, 0)
        f_drive = (h - Q_nofx + ca.mtimes(M, qdd_stag))[i_x]
        xc = ca.vertcat(c, cd)
        xc_dot = ca.vertcat(cd, cdd_free)

        # given all crane accelerations: moving mass split for Newmark
        M_ss = _sub(M, i_s, i_s)
        qdd_c_only = ca.vertcat(SX(n_s, 1), cdd)
        f_s_bar = -_sub(h - Q + ca.mtimes(M, qdd_c_only), i_s)
        f_s_given = -_sub(residual, i_s)

        # condensed: eliminate the free crane accelerations, linear in sdd
        M_FS = _sub(M, i_free, i_s)
        base_known = ca.vertcat(SX(n_s, 1), u[0], SX(n_c - 1, 1)) if accel else SX(n_q, 1)
        rhs0 = _sub(Q - h - ca.mtimes(M, base_known), i_free)
        sol = _solve(A, ca.horzcat(M_FS, rhs0)) if n_s else _solve(A, rhs0)
        M_SF = _sub(M, i_s, i_free)
        if n_s:
            M_eff = M_ss - ca.mtimes(M_SF, sol[:, :n_s])
            cdd_0 = sol[:, n_s]
            f_eff = _sub(Q - h - ca.mtimes(M, base_known), i_s) - ca.mtimes(M_SF, cdd_0)
        else:
            M_eff = SX(0, 0)
            f_eff = SX(0, 1)

        # monolithic: support with its own mass, damping, stiffness and a constant load
        nss = n_s * n_s
        ps = SX.sym("ps", 3 * nss + n_s)
        M_s = ca.reshape(ps[:nss], n_s, n_s)
        C_s = ca.reshape(ps[nss:2 * nss], n_s, n_s)
        K_s = ca.reshape(ps[2 * nss:3 * nss], n_s, n_s)
        f_s0 = ps[3 * nss:]
        M_tot = M + ca.diagcat(M_s, SX(n_c, n_c))
        h_tot = h + ca.vertcat(ca.mtimes(C_s, sd) + ca.mtimes(K_s, s) - f_s0, SX(n_c, 1))
        i_mono = i_s + i_free
        base_mono = ca.vertcat(SX(n_s, 1), u[0], SX(n_c - 1, 1)) if accel else SX(n_q, 1)
        acc_mono = _solve(_sub(M_tot, i_mono, i_mono),
                          _sub(Q - h_tot - ca.mtimes(M_tot, base_mono), i_mono))
        qdd_mono = base_mono
        for j, i in enumerate(i_mono):
            qdd_mono = _set(qdd_mono, i, acc_mono[j])
        x = ca.vertcat(q, qd)
        xdot = ca.vertcat(qd, qdd_mono)
        mono_drive = (h - Q_nofx + ca.mtimes(M, qdd_mono))[i_x]
        E_support = 0.5 * ca.dot(sd, ca.mtimes(M_s, sd)) + 0.5 * ca.dot(s, ca.mtimes(K_s, s)) - ca.dot(f_s0, s)

        self.symbols = CraneSymbols(
            s=s, sd=sd, sdd=sdd, c=c, cd=cd, cdd=cdd, q=q, qd=qd, qdd=qdd, u=u, p=p, ps=ps, x=x, xc=xc,
            r_T=r_T, r_p=r_p, v_T=v_Tv, v_p=v_pv, T=T, V=V, R=R, M=M, h=h, B=B, residual=residual,
            cdd_free=cdd_free, f_s=f_s, f_drive=f_drive, xdot=xdot, xc_dot=xc_dot, mono_drive=mono_drive)

        self.n_s, self.n_c, self.n_q = n_s, n_c, n_q
        self.n_x = 2 * n_q
        self.n_xc = 2 * n_c
        self.n_p = p.numel()
        self.n_ps = ps.numel()
        s_names = [f"s[{i}]" for i in range(n_s)]
        self.crane_names = tuple(names)
        self.q_names = tuple(s_names + names)
        self.state_names = self.q_names + tuple(n + "_dot" for n in self.q_names)
        self.crane_state_names = self.crane_names + tuple(n + "_dot" for n in self.crane_names)
        self.input_names = ("a_x" if accel else "f_x", "f_z", "f_h")
        self.param_names = CRANE_PARAM_NAMES + tuple(fld.param_names)
        self.index = {n: i for i, n in enumerate(self.q_names)}

        fo = self._fun_opts()
        F = ca.Function

        def rk4_step():
            # RK4 of the monolithic model (u held over the step)
            dt = SX.sym("dt")
            f_mono = ca.Function("f_mono", [x, u, p, ps], [xdot])
            x_next = rk_step(lambda xi, i: f_mono(xi, u, p, ps), x, dt)
            return F("rk4_step", [x, u, p, ps, dt], [x_next], ["x", "u", "p", "ps", "dt"], ["x_next"], fo)

        def crane_step():
            # RK4 of the crane with the support extrapolated at constant acceleration
            dt = SX.sym("dt")
            f_cr = ca.Function("f_cr", [xc, s, sd, sdd, u, p], [xc_dot])
            c_rk = tableau("rk4")[2]

            def stage(xs, i):
                tau = c_rk[i] * dt
                return f_cr(xs, s + sd * tau + 0.5 * sdd * tau**2, sd + sdd * tau, sdd, u, p)

            xc_next = rk_step(stage, xc, dt)
            return F("crane_step", [xc, s, sd, sdd, u, p, dt], [xc_next],
                     ["xc", "s", "sd", "sdd", "u", "p", "dt"], ["xc_next"], fo)

        # The Functions are built at their first use: a simulator needs two or three of the
        # thirteen (a warm full-FE simulator none but crane_rhs), and building them all,
        # the RK4 expansions most, cost ~60 % of a model's construction. The same SX
        # expressions either way, so the same Functions.
        self._lazy = {
            "mass": lambda: F("mass", [q, p], [M], ["q", "p"], ["M"], fo),
            "bias": lambda: F("bias", [q, qd, p], [h], ["q", "qd", "p"], ["h"], fo),
            "input_map": lambda: F("input_map", [q, p], [B], ["q", "p"], ["B"], fo),
            "positions": lambda: F("positions", [q, p], [r_T, r_p], ["q", "p"], ["r_T", "r_p"], fo),
            "energy": lambda: F("energy", [q, qd, p], [T, V], ["q", "qd", "p"], ["T", "V"], fo),
            "crane_rhs": lambda: F("crane_rhs", [xc, s, sd, sdd, u, p], [xc_dot, f_s, f_drive],
                                   ["xc", "s", "sd", "sdd", "u", "p"], ["xc_dot", "f_s", "f_drive"], fo),
            "support_force": lambda: F("support_force", [q, qd, qdd, u, p], [f_s_given],
                                       ["q", "qd", "qdd", "u", "p"], ["f_s"], fo),
            "support_force_split": lambda: F("support_force_split", [q, qd, cdd, u, p], [M_ss, f_s_bar],
                                             ["q", "qd", "cdd", "u", "p"], ["M_ss", "f_s_bar"], fo),
            "support_force_condensed": lambda: F("support_force_condensed", [q, qd, u, p], [M_eff, f_eff],
                                                 ["q", "qd", "u", "p"], ["M_eff", "f_eff"], fo),
            "rhs": lambda: F("rhs", [x, u, p, ps], [xdot, mono_drive], ["x", "u", "p", "ps"], ["xdot", "f_drive"],
                             fo),
            "total_energy": lambda: F("total_energy", [x, p, ps], [T + V + E_support], ["x", "p", "ps"], ["E"], fo),
            "rk4_step": rk4_step,
            "crane_step": crane_step,
        }

    def __getattr__(self, name):
        """Build a Function of the model at its first use (see ``_build``)."""
        lazy = self.__dict__.get("_lazy")
        if lazy is None or name not in lazy:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        with _LAZY_LOCK:
            if name not in self.__dict__:
                self.__dict__[name] = lazy[name]()
            return self.__dict__[name]

    def _fun_opts(self):
        if not self.options.jit:
            return {}
        return {"jit": True, "compiler": "shell", "jit_options": {"compiler": "gcc", "flags": ["-O2", "-w"]}}

    # -- numeric helpers ----------------------------------------------------------------
    def pack_params(self, params, field_params=None):
        """The parameter vector ``p`` for this model's Functions.

        Parameters
        ----------
        params : CraneParams
            Crane parameters.
        field_params : array_like, optional
            Field parameters in the order of ``self.field.param_names``.

        Returns
        -------
        numpy.ndarray
            ``p`` of length ``n_p``.

        Raises
        ------
        GantryError
            If ``field_params`` has the wrong length or non-finite entries, or a rigid
            cable (``k = inf``) is used with an elastic-cable model.
        """
        if not isinstance(params, CraneParams):
            raise GantryError("must be a CraneParams", field="params", value=type(params).__name__,
                              expected="CraneParams")
        if not self.options.rigid_cable and not math.isfinite(float(params.k)):
            raise GantryError("an elastic-cable model needs a finite cable stiffness", field="k",
                              value=params.k, expected="finite > 0 N/m, or build with rigid_cable=True")
        fp = np.zeros(0) if field_params is None else np.asarray(field_params, dtype=float).ravel()
        if fp.size != self.field.n_params:
            raise GantryError(f"wrong number of field parameters for field {self.field.name!r}",
                              field="field_params", value=fp.size,
                              expected=f"{self.field.n_params} ({', '.join(self.field.param_names[:4])}"
                                       f"{', ...' if self.field.n_params > 4 else ''})")
        if not np.all(np.isfinite(fp)):
            raise GantryError("contains non-finite values", field="field_params", value=fp.tolist()[:4],
                              expected="finite numbers")
        pv = params.as_vector()
        if not math.isfinite(pv[3]):
            pv[3] = 0.0  # unused by a rigid-cable model; keeps the vector finite
        return np.concatenate([pv, fp])

    def pack_support(self, M_s=None, C_s=None, K_s=None, f_s0=None):
        """The support parameter vector ``ps`` for ``rhs``, ``rk4_step``, ``integrator``.

        Parameters
        ----------
        M_s, C_s, K_s : array_like, optional
            ``n_s x n_s`` mass [kg], damping [N s/m], stiffness [N/m] of the support
            coordinates (generalized units for modal or nodal coordinates); zero if
            omitted.
        f_s0 : array_like, optional
            Constant generalized load on the support [N] (e.g. the frame's self-weight).

        Returns
        -------
        numpy.ndarray
            ``ps`` of length ``n_ps``.
        """
        n = self.n_s
        parts = []
        for name, mat in (("M_s", M_s), ("C_s", C_s), ("K_s", K_s)):
            a = np.zeros((n, n)) if mat is None else np.atleast_2d(np.asarray(mat, dtype=float))
            if a.shape != (n, n):
                raise GantryError("wrong shape", field=name, value=a.shape, expected=f"({n}, {n})")
            if not np.all(np.isfinite(a)):
                raise GantryError("contains non-finite values", field=name, expected="finite numbers")
            if name != "C_s" and not np.allclose(a, a.T, rtol=1e-12, atol=1e-12 * (np.max(np.abs(a), initial=0.0) + 1.0)):
                raise GantryError("must be symmetric", field=name, expected="a symmetric matrix")
            parts.append(a.flatten(order="F"))
        f = np.zeros(n) if f_s0 is None else np.asarray(f_s0, dtype=float).ravel()
        if f.size != n:
            raise GantryError("wrong length", field="f_s0", value=f.size, expected=str(n))
        parts.append(f)
        return np.concatenate(parts)

    def rest_q(self, params, x_T=0.0, s=None):
        """Generalized coordinates of the hanging payload at rest.

        Parameters
        ----------
        params : CraneParams
            Gives the static stretch ``m_p g / k`` (elastic cable).
        x_T : float, optional
            Trolley position [m].
        s : array_like, optional
            Support coordinates (zero if omitted).

        Returns
        -------
        numpy.ndarray
            ``q`` with zero swing.
        """
        q = np.zeros(self.n_q)
        if s is not None:
            q[:self.n_s] = np.asarray(s, dtype=float).ravel()
        q[self.index["x_T"]] = float(x_T)
        if "delta" in self.index:
            q[self.index["delta"]] = static_stretch(params)
        return q

    def __repr__(self):
        o = self.options
        return (f"CraneModel(field={self.field.name!r}, n_s={self.n_s}, crane={self.crane_names}, "
                f"rigid_cable={o.rigid_cable}, planar={o.planar}, trolley={o.trolley!r})")


def _set(vec, i, val):
    """Return a copy of an SX column with entry i replaced."""
    out = ca.SX(vec)
    out[i] = val
    return out


_CACHE = {}
_CACHE_LOCK = threading.Lock()
_LAZY_LOCK = threading.RLock()  # one build of each lazy Function of a model


def build_crane_model(field=None, *, rigid_cable=False, planar=False, trolley="force", jit=False, options=None):
    """Build (or fetch from the cache) the compiled crane model.

    Parameters
    ----------
    field : SupportField, optional
        Support displacement field at the trolley; ``None`` means a rigid frame
        (``rigid_field()``, ``n_s = 0``).
    rigid_cable : bool, optional
        Remove the cable stretch ``delta``.
    planar : bool, optional
        Remove the out-of-plane swing ``phi``.
    trolley : {"force", "acceleration"}, optional
        Meaning of ``u[0]``: drive force ``f_x`` [N] or prescribed ``x_T_ddot`` [m/s^2].
    jit : bool, optional
        CasADi JIT with gcc (``compiler="shell"``); default off.
    options : CraneOptions, optional
        Overrides the four keyword flags when given.

    Returns
    -------
    CraneModel
        The same object for the same field and options (built once per process).
    """
    if field is None:
        field = rigid_field()
    if not isinstance(field, SupportField):
        raise GantryError("must be a SupportField", field="field", value=type(field).__name__,
                          expected="SupportField (rigid_field, direct_field, element_field, ...)")
    if options is None:
        options = CraneOptions(rigid_cable=bool(rigid_cable), planar=bool(planar), trolley=trolley, jit=bool(jit))
    elif not isinstance(options, CraneOptions):
        raise GantryError("must be a CraneOptions", field="options", value=type(options).__name__,
                          expected="CraneOptions")
    key = (field.cache_key, options)
    with _CACHE_LOCK:
        model = _CACHE.get(key)
        if model is None:
            model = CraneModel(field, options)
            _CACHE[key] = model
        return model
