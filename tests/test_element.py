"""Beam element against closed-form results: cantilever, axial, torsion, and the
consistent mass against numerical integration of the Table 2.4 shape functions."""

import numpy as np
import pytest

from gantryctl.errors import GantryError
from gantryctl.fe.element import local_mass, local_stiffness, rotation_matrix, shape_functions, transformation

E, G, A, Iy, Iz, J, L = 2.1e11, 8.1e10, 1.2e-2, 3.0e-5, 7.0e-5, 1.1e-5, 2.5
P = 1.0e4


def cantilever(n, load_dof):
    """n equal elements along x, node 0 clamped; returns tip displacement vector (6,)."""
    le = L / n
    k = local_stiffness(E, G, A, Iy, Iz, J, le)
    K = np.zeros((6 * (n + 1),) * 2)
    for e in range(n):
        s = slice(6 * e, 6 * e + 12)
        K[s, s] += k
    F = np.zeros(6 * (n + 1))
    F[6 * n + load_dof] = P
    u = np.linalg.solve(K[6:, 6:], F[6:])
    return u[-6:]


@pytest.mark.parametrize("n", [1, 4])
def test_cantilever_tip_deflection_and_rotation_exact(n):
    # vertical load (uy): v = PL^3/3EIz, rz = PL^2/2EIz; lateral (uz): w = PL^3/3EIy, ry = -PL^2/2EIy
    tip = cantilever(n, 1)
    assert tip[1] == pytest.approx(P * L**3 / (3 * E * Iz), rel=1e-10)
    assert tip[5] == pytest.approx(P * L**2 / (2 * E * Iz), rel=1e-10)
    tip = cantilever(n, 2)
    assert tip[2] == pytest.approx(P * L**3 / (3 * E * Iy), rel=1e-10)
    assert tip[4] == pytest.approx(-P * L**2 / (2 * E * Iy), rel=1e-10)


def test_axial_and_torsion_exact():
    assert cantilever(3, 0)[0] == pytest.approx(P * L / (E * A), rel=1e-12)
    assert cantilever(3, 3)[3] == pytest.approx(P * L / (G * J), rel=1e-12)


def test_stiffness_symmetric_with_six_rigid_modes():
    k = local_stiffness(E, G, A, Iy, Iz, J, L)
    assert np.abs(k - k.T).max() == 0.0
    w = np.linalg.eigvalsh(k)
    assert np.sum(np.abs(w) < 1e-8 * w.max()) == 6


def test_shape_functions_interpolate_nodes_and_derivatives():
    z = np.linspace(0.0, 1.0, 7)
    N, dN, ddN = shape_functions(z, L)
    # at the ends the translation rows pick exactly their nodal DOF
    assert np.allclose(N[0, 0, 0], 1) and np.allclose(N[0, 1, 1], 1) and np.allclose(N[0, 2, 2], 1)
    assert np.allclose(N[-1, 0, 6], 1) and np.allclose(N[-1, 1, 7], 1) and np.allclose(N[-1, 2, 8], 1)
    # slopes at the ends equal the rotations: v' = rz, w' = -ry
    assert dN[0, 1, 5] == pytest.approx(1.0) and dN[0, 2, 4] == pytest.approx(-1.0)
    assert dN[-1, 1, 11] == pytest.approx(1.0) and dN[-1, 2, 10] == pytest.approx(-1.0)
    # N' and N'' are the x-derivatives of N (central differences, h^2 accurate)
    h = 1e-5
    zz = np.array([0.13, 0.5, 0.87])
    Np, _, _ = shape_functions(zz + h, L)
    Nm, _, _ = shape_functions(zz - h, L)
    N0, d0, dd0 = shape_functions(zz, L)
    assert np.allclose((Np - Nm) / (2 * h * L), d0, atol=1e-8)
    dp = shape_functions(zz + h, L)[1]
    dm = shape_functions(zz - h, L)[1]
    assert np.allclose((dp - dm) / (2 * h * L), dd0, atol=1e-6)


def test_rigid_body_motion_interpolated_exactly():
    # a rigid rotation about z by a small angle a: v = a x, rz = a at both nodes
    a = 1e-3
    d = np.zeros(12)
    d[5] = d[11] = a
    d[7] = a * L
    N, dN, _ = shape_functions(np.linspace(0, 1, 5), L)
    assert np.allclose(N[:, 1] @ d, a * L * np.linspace(0, 1, 5), atol=1e-15)
    assert np.allclose(dN[:, 1] @ d, a, atol=1e-15)


def test_consistent_mass_equals_integral_of_shape_functions():
    rho = 7850.0
    Ip = Iy + Iz
    m = local_mass(rho, A, L, Ip)
    xg, wg = np.polynomial.legendre.leggauss(6)
    z = 0.5 * (xg + 1.0)
    N, _, _ = shape_functions(z, L)
    Mq = np.einsum("g,gri,grj->ij", 0.5 * wg * rho * A * L, N, N)
    # torsion: linear interpolation of rx with inertia rho*Ip
    Nt = np.zeros((z.size, 12))
    Nt[:, 3], Nt[:, 9] = 1 - z, z
    Mq += np.einsum("g,gi,gj->ij", 0.5 * wg * rho * Ip * L, Nt, Nt)
    assert np.allclose(m, Mq, rtol=0, atol=1e-12 * m.max())
    assert m.sum() == pytest.approx(m.sum())  # finite
    # total translational mass in each direction is rho A L
    r = np.zeros(12)
    r[[1, 7]] = 1.0
    assert r @ m @ r == pytest.approx(rho * A * L, rel=1e-13)


def test_rotation_matrix_orthonormal_and_vecxz_rules():
    R = rotation_matrix([0, 0, 0], [1, 2, 3], [0, 0, 1])
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.allclose(R[0], np.array([1, 2, 3]) / np.sqrt(14))
    # vecxz lies in the local x-z plane: orthogonal to local y
    assert abs(R[1] @ [0, 0, 1]) < 1e-15
    T = transformation(R)
    assert np.allclose(T @ T.T, np.eye(12), atol=1e-15)
    with pytest.raises(GantryError, match="parallel"):
        rotation_matrix([0, 0, 0], [0, 0, 2], [0, 0, 1])
    with pytest.raises(GantryError, match="zero length"):
        rotation_matrix([1, 1, 1], [1, 1, 1], [0, 0, 1])


def test_rotated_element_gives_same_tip_deflection():
    # a cantilever along an arbitrary direction, loaded along its local y: same PL^3/3EIz
    xi, xj = np.zeros(3), np.array([1.0, -2.0, 0.5])
    Le = np.linalg.norm(xj)
    R = rotation_matrix(xi, xj, [0.3, 0.2, 1.0])
    T = transformation(R)
    kg = T.T @ local_stiffness(E, G, A, Iy, Iz, J, Le) @ T
    F = np.zeros(6)
    F[:3] = P * R[1]
    u = np.linalg.solve(kg[6:, 6:], F)
    assert u[:3] @ R[1] == pytest.approx(P * Le**3 / (3 * E * Iz), rel=1e-10)
