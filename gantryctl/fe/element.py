"""The 12-DOF 3D Euler-Bernoulli beam element.

Pure functions of the section and material properties: nothing here needs a model.
Local axes: x from node i to node j; local y and z are fixed by an explicit orientation
vector ``vecxz`` lying in the local x-z plane (the OpenSees ``geomTransf`` convention).
DOF order per node: ux, uy, uz, rx, ry, rz; element vector [node i (6), node j (6)].

The matrices are written term by term so they can be checked against a textbook
(Przemieniecki, *Theory of Matrix Structural Analysis*, 1968, Sec. 5.6 and 11.3).
"""

from __future__ import annotations

import numpy as np

from ..errors import GantryError

__all__ = [
    "local_stiffness",
    "local_mass",
    "rotation_matrix",
    "transformation",
    "shape_functions",
]


def local_stiffness(E, G, A, Iy, Iz, J, L):
    """Local stiffness matrix of a 3D Euler-Bernoulli beam element.

    Parameters
    ----------
    E : float
        Young's modulus [N/m^2].
    G : float
        Shear modulus [N/m^2].
    A : float
        Cross-section area [m^2].
    Iy, Iz : float
        Second moments of area about the local y and z axes [m^4]. ``Iz`` governs
        bending in the local x-y plane, ``Iy`` bending in the local x-z plane.
    J : float
        Saint-Venant torsion constant [m^4].
    L : float
        Element length [m].

    Returns
    -------
    ndarray, shape (12, 12)
        Symmetric stiffness matrix [N/m, N, N m] in local coordinates.
    """
    E, G, A, Iy, Iz, J, L = np.broadcast_arrays(*map(np.asarray, (E, G, A, Iy, Iz, J, L)))
    k = np.zeros(L.shape + (12, 12))
    ea, gj = E * A / L, G * J / L
    # axial (ux) and torsion (rx)
    k[..., 0, 0] = k[..., 6, 6] = ea
    k[..., 0, 6] = k[..., 6, 0] = -ea
    k[..., 3, 3] = k[..., 9, 9] = gj
    k[..., 3, 9] = k[..., 9, 3] = -gj
    # bending in the x-y plane: uy (1, 7), rz (5, 11), uses Iz
    b = E * Iz / L**3
    _bend(k, (1, 5, 7, 11), b, L, +1.0)
    # bending in the x-z plane: uz (2, 8), ry (4, 10), uses Iy; ry = -dw/dx flips signs
    b = E * Iy / L**3
    _bend(k, (2, 4, 8, 10), b, L, -1.0)
    return k


def _bend(k, idx, b, L, s):
    """Write the 4x4 Hermite bending block ``b * [...]`` at ``idx``; ``s`` is the
    sign of the rotation DOF relative to the slope (+1 for rz, -1 for ry)."""
    one = np.ones_like(L)
    blk = [
        [12.0 * one, 6 * L * s, -12.0 * one, 6 * L * s],
        [6 * L * s, 4 * L**2, -6 * L * s, 2 * L**2],
        [-12.0 * one, -6 * L * s, 12.0 * one, -6 * L * s],
        [6 * L * s, 2 * L**2, -6 * L * s, 4 * L**2],
    ]
    _put(k, idx, b, blk)


def local_mass(rho, A, L, Ip, *, rotary=False, Iy=0.0, Iz=0.0):
    """Consistent local mass matrix of a 3D beam element.

    Parameters
    ----------
    rho : float
        Density [kg/m^3].
    A : float
        Cross-section area [m^2].
    L : float
        Element length [m].
    Ip : float
        Polar moment of area used for the torsional inertia rho*Ip [m^4]. Zero
        drops the torsional inertia (as some codes do).
    rotary : bool, optional
        Add the rotary inertia of bending (Rayleigh beam terms). Off by default:
        Euler-Bernoulli theory, as in the thesis.
    Iy, Iz : float, optional
        Second moments of area [m^4]; only used when ``rotary`` is True.

    Returns
    -------
    ndarray, shape (12, 12)
        Symmetric positive definite mass matrix [kg, kg m, kg m^2] (local axes).
    """
    rho, A, L, Ip, Iy, Iz = np.broadcast_arrays(*map(np.asarray, (rho, A, L, Ip, Iy, Iz)))
    m = np.zeros(L.shape + (12, 12))
    mt = rho * A * L
    # axial: linear shape functions
    m[..., 0, 0] = m[..., 6, 6] = mt / 3.0
    m[..., 0, 6] = m[..., 6, 0] = mt / 6.0
    # torsion: linear shape functions on rx
    mr = rho * Ip * L
    m[..., 3, 3] = m[..., 9, 9] = mr / 3.0
    m[..., 3, 9] = m[..., 9, 3] = mr / 6.0
    # bending: cubic Hermite, translational inertia
    c = mt / 420.0
    _bend_mass(m, (1, 5, 7, 11), c, L, +1.0)
    _bend_mass(m, (2, 4, 8, 10), c, L, -1.0)
    if np.any(rotary):
        _rot_mass(m, (1, 5, 7, 11), rho * Iz / (30.0 * L), L, +1.0)
        _rot_mass(m, (2, 4, 8, 10), rho * Iy / (30.0 * L), L, -1.0)
    return m


def _bend_mass(m, idx, c, L, s):
    one = np.ones_like(L)
    blk = [
        [156.0 * one, 22 * L * s, 54.0 * one, -13 * L * s],
        [22 * L * s, 4 * L**2, 13 * L * s, -3 * L**2],
        [54.0 * one, 13 * L * s, 156.0 * one, -22 * L * s],
        [-13 * L * s, -3 * L**2, -22 * L * s, 4 * L**2],
    ]
    _put(m, idx, c, blk)


def _rot_mass(m, idx, c, L, s):
    one = np.ones_like(L)
    blk = [
        [36.0 * one, 3 * L * s, -36.0 * one, 3 * L * s],
        [3 * L * s, 4 * L**2, -3 * L * s, -(L**2)],
        [-36.0 * one, -3 * L * s, 36.0 * one, -3 * L * s],
        [3 * L * s, -(L**2), -3 * L * s, 4 * L**2],
    ]
    _put(m, idx, c, blk)


def _put(a, idx, scale, blk):
    """Add ``scale * blk`` (a 4x4 nested list of arrays) at rows/cols ``idx``."""
    for r, ir in enumerate(idx):
        for c, ic in enumerate(idx):
            a[..., ir, ic] += scale * blk[r][c]


def rotation_matrix(xi, xj, vecxz):
    """Direction cosines of the local axes (rows: local x, y, z in global coordinates).

    Parameters
    ----------
    xi, xj : array_like, shape (3,)
        Global coordinates of nodes i and j [m].
    vecxz : array_like, shape (3,)
        Any vector in the local x-z plane, not parallel to the element.

    Returns
    -------
    ndarray, shape (3, 3)
        Orthonormal matrix ``R`` with ``v_local = R @ v_global``.

    Raises
    ------
    GantryError
        If the element has zero length or ``vecxz`` is parallel to it.
    """
    d = np.asarray(xj, float) - np.asarray(xi, float)
    L = np.linalg.norm(d)
    if not L > 0.0:
        raise GantryError("element has zero length", field="element", value=float(L), expected="> 0 m")
    ex = d / L
    v = np.asarray(vecxz, float)
    ey = np.cross(v, ex)
    ny = np.linalg.norm(ey)
    if ny < 1e-8 * max(np.linalg.norm(v), 1e-300):
        raise GantryError(
            "orientation vector is parallel to the element axis",
            field="vecxz", value=v.tolist(), expected=f"a vector not parallel to {ex.round(6).tolist()}",
        )
    ey /= ny
    ez = np.cross(ex, ey)
    return np.vstack([ex, ey, ez])


def transformation(R):
    """12x12 block-diagonal transformation ``T`` (``d_local = T @ d_global``).

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        Element rotation matrix from :func:`rotation_matrix`.
    """
    T = np.zeros((12, 12))
    for b in range(4):
        T[3 * b:3 * b + 3, 3 * b:3 * b + 3] = R
    return T


def shape_functions(zeta, L):
    """Table 2.4 shape functions of the 12-DOF element and their x-derivatives.

    The field at local coordinate ``x = zeta * L`` is ``u = N[0::6 ...] @ d`` with
    ``u = N_u @ d``, ``v = N_v @ d``, ``w = N_w @ d`` where each row of the returned
    arrays picks the DOFs that move that component (others zero). Works for scalar
    or array ``zeta``.

    Parameters
    ----------
    zeta : float or array_like
        Local coordinate in [0, 1] (dimensionless).
    L : float
        Element length [m].

    Returns
    -------
    N, dN, ddN : ndarray, shape (3, 12) or (len(zeta), 3, 12)
        Rows u, v, w of the interpolation matrices for the value, the first and the
        second x-derivative [1, 1/m, 1/m^2 for translations; m, 1, 1/m for rotations].
    """
    z = np.asarray(zeta, dtype=float)
    scalar = z.ndim == 0
    z = np.atleast_1d(z)
    n = z.size
    N = np.zeros((n, 3, 12))
    dN = np.zeros((n, 3, 12))
    ddN = np.zeros((n, 3, 12))
    # axial u: N1, N7 (linear)
    N[:, 0, 0], N[:, 0, 6] = 1 - z, z
    dN[:, 0, 0], dN[:, 0, 6] = -1 / L, 1 / L
    # Hermite cubics
    h1 = 1 - 3 * z**2 + 2 * z**3
    h2 = (z - 2 * z**2 + z**3) * L
    h3 = 3 * z**2 - 2 * z**3
    h4 = (-(z**2) + z**3) * L
    d1 = (-6 * z + 6 * z**2) / L
    d2 = 1 - 4 * z + 3 * z**2
    d3 = (6 * z - 6 * z**2) / L
    d4 = -2 * z + 3 * z**2
    s1 = (-6 + 12 * z) / L**2
    s2 = (-4 + 6 * z) / L
    s3 = (6 - 12 * z) / L**2
    s4 = (-2 + 6 * z) / L
    # vertical v (local y): uy_i, rz_i, uy_j, rz_j  (N2, N6, N8, N12)
    for arr, (a, b, c, d) in ((N, (h1, h2, h3, h4)), (dN, (d1, d2, d3, d4)), (ddN, (s1, s2, s3, s4))):
        arr[:, 1, 1], arr[:, 1, 5], arr[:, 1, 7], arr[:, 1, 11] = a, b, c, d
        # lateral w (local z): uz, ry with ry = -dw/dx  (N3, N5, N9, N11)
        arr[:, 2, 2], arr[:, 2, 4], arr[:, 2, 8], arr[:, 2, 10] = a, -b, c, -d
    if scalar:
        return N[0], dN[0], ddN[0]
    return N, dN, ddN
