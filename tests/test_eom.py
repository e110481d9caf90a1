"""Tests of gantryctl.eom: the crane equations derived by CasADi.

Every reference below is derived independently of CasADi's Lagrange machinery:
Newton/d'Alembert by hand in numpy (accelerations of the two point masses from the
chain rule, projected on the hand-written partial velocities), the classical rigid
pendulum equations (thesis Eqs. 56, 58, 59a), analytic frequencies, and the thesis'
Table 2.4 shape functions typed in from the table. The printed Lagrange equations are
typed in as printed, and the tests pin down exactly which edits make them agree with
the derived model (the list in docs/derivation.md).
"""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gantryctl import eom
from gantryctl.integrate import held_integrator, simulate_held
from gantryctl.errors import GantryError

RTOL = 1e-12  # round-off level for identities evaluated at O(1) random states

P_STD = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.0e4, g=9.81)


def rng(seed=0):
    return np.random.default_rng(seed)


def num(f, *args):
    out = f(*args)
    if isinstance(out, (tuple, list)):
        return [np.asarray(o, dtype=float) for o in out]
    return np.asarray(out, dtype=float)


def residual(model, q, qd, qdd, u, p):
    """M qdd + h - B u of the model, numerically."""
    M = num(model.mass, q, p)
    h = num(model.bias, q, qd, p).ravel()
    B = num(model.input_map, q, p)
    return M @ qdd + h - B @ u


# ----------------------------------------------------------------------------------------
# independent references
# ----------------------------------------------------------------------------------------
def table24(zeta, L):
    """Table 2.4 of the thesis typed in: N, N', N'' (12 entries each, x-derivatives)."""
    z = zeta
    N = np.array([1 - z, 1 - 3 * z**2 + 2 * z**3, 1 - 3 * z**2 + 2 * z**3, 1 - z,
                  (-z + 2 * z**2 - z**3) * L, (z - 2 * z**2 + z**3) * L, z, 3 * z**2 - 2 * z**3,
                  3 * z**2 - 2 * z**3, z, (z**2 - z**3) * L, (-z**2 + z**3) * L])
    dN = np.array([-1 / L, (-6 * z + 6 * z**2) / L, (-6 * z + 6 * z**2) / L, -1 / L,
                   -1 + 4 * z - 3 * z**2, 1 - 4 * z + 3 * z**2, 1 / L, (6 * z - 6 * z**2) / L,
                   (6 * z - 6 * z**2) / L, 1 / L, 2 * z - 3 * z**2, -2 * z + 3 * z**2])
    ddN = np.array([0, (-6 + 12 * z) / L**2, (-6 + 12 * z) / L**2, 0, (4 - 6 * z) / L,
                    (-4 + 6 * z) / L, 0, (6 - 12 * z) / L**2, (6 - 12 * z) / L**2, 0,
                    (2 - 6 * z) / L, (-2 + 6 * z) / L])
    return N, dN, ddN


def translation_rows(vec12):
    """3 x 12 matrix: u uses N1, N7; v N2, N6, N8, N12; w N3, N5, N9, N11 (1-based)."""
    out = np.zeros((3, 12))
    for row, ks in enumerate(((1, 7), (2, 6, 8, 12), (3, 5, 9, 11))):
        for k in ks:
            out[row, k - 1] = vec12[k - 1]
    return out


def element_N(x_T, x0, L):
    N, dN, ddN = table24((x_T - x0) / L, L)
    return translation_rows(N), translation_rows(dN), translation_rows(ddN)


def e_hat_set(th, ph):
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
    e = np.array([st * cp, -ct * cp, -sp])
    e_t = np.array([ct * cp, st * cp, 0.0])
    e_p = np.array([-st * sp, ct * sp, -cp])
    e_tt = np.array([-st * cp, ct * cp, 0.0])
    e_tp = np.array([-ct * sp, -st * sp, 0.0])
    e_pp = np.array([-st * cp, ct * cp, sp])
    return e, e_t, e_p, e_tt, e_tp, e_pp


def newton_rows(P, Nm, dNm, ddNm, s, sd, sdd, c, cd, cdd, u, *, planar=False, rigid_cable=False):
    """d'Alembert by hand: residual rows (s..., x_T, theta[, phi][, delta]).

    r_T = (x_T + u, v, w) with (u, v, w) = Nm(x_T) s, r_p = r_T + rho e_hat.
    a_T = e_x x_dd + N sdd + 2 x_d N' sd + x_d^2 N'' s + x_dd N' s  (Eq. 9, by hand);
    a_p = a_T + e_dd with e_dd from the chain rule on rho e_hat(theta, phi).
    Row of coordinate q_i: sum over bodies of (m a + m g j) . d r / d q_i + spring + damper - Q_i.
    """
    c = list(c)
    cd = list(cd)
    cdd = list(cdd)
    xT, th = c[0], c[1]
    xd, thd = cd[0], cd[1]
    xdd, thdd = cdd[0], cdd[1]
    i = 2
    ph = phd = phdd = 0.0
    if not planar:
        ph, phd, phdd = c[i], cd[i], cdd[i]
        i += 1
    de = ded = dedd = 0.0
    if not rigid_cable:
        de, ded, dedd = c[i], cd[i], cdd[i]
    rho = P.l_p + de
    e, e_t, e_p, e_tt, e_tp, e_pp = e_hat_set(th, ph)
    ex = np.array([1.0, 0.0, 0.0])
    jy = np.array([0.0, 1.0, 0.0])
    a_T = ex * xdd + Nm @ sdd + 2 * xd * (dNm @ sd) + xd**2 * (ddNm @ s) + xdd * (dNm @ s)
    e_dd = (dedd * e + 2 * ded * (e_t * thd + e_p * phd)
            + rho * (e_t * thdd + e_p * phdd + e_tt * thd**2 + 2 * e_tp * thd * phd + e_pp * phd**2))
    a_p = a_T + e_dd
    F = P.m_T * (a_T + P.g * jy) + P.m_p * (a_p + P.g * jy)  # what trolley + payload demand
    G = P.m_p * (a_p + P.g * jy)
    f_x, f_z, f_h = u
    rows = list(Nm.T @ F - Nm[2] * f_z)
    rows.append((ex + dNm @ s) @ F - (dNm[2] @ s) * f_z - f_x)
    rows.append(G @ (rho * e_t) + P.c_theta * thd)
    if not planar:
        rows.append(G @ (rho * e_p) + P.c_phi * phd)
    if not rigid_cable:
        rows.append(G @ e + P.k * de + P.c_delta * ded + f_h)
    return np.array(rows), F, a_T


def random_state(model, r, scale_s=1e-2):
    n_s, n_c = model.n_s, model.n_c
    s, sd, sdd = (r.normal(size=n_s) * scale_s for _ in range(3))
    c = r.uniform(-0.6, 0.6, size=n_c)
    c[0] = r.uniform(0.2, 1.8)
    if "delta" in model.crane_names:
        c[-1] = r.uniform(-0.05, 0.05)
    cd = r.normal(size=n_c)
    cdd = r.normal(size=n_c)
    u = r.normal(size=3) * 100.0
    return s, sd, sdd, c, cd, cdd, u


# ----------------------------------------------------------------------------------------
# shape functions
# ----------------------------------------------------------------------------------------
def test_hermite_shape_functions_match_table_2_4_and_derivatives():
    z, Ls = ca.SX.sym("z"), ca.SX.sym("L")
    Nsym = eom.hermite_shape_functions_sym(z, Ls)
    f = ca.Function("f", [z, Ls], [Nsym, ca.jacobian(ca.vec(Nsym), z) / Ls,
                                    ca.jacobian(ca.jacobian(ca.vec(Nsym), z), z) / Ls**2])
    for zeta, L in ((0.0, 2.0), (0.37, 1.5), (1.0, 3.0)):
        N, dN, ddN = element_N(zeta * L, 0.0, L)
        got = [np.asarray(a) for a in f(zeta, L)]
        np.testing.assert_allclose(got[0], N, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got[1].reshape(12, 3).T, dN, rtol=0, atol=1e-14)
        np.testing.assert_allclose(got[2].reshape(12, 3).T, ddN, rtol=0, atol=1e-13)
    # 3D beam convention: rz = +dv/dx, ry = -dw/dx at the nodes; torsion moves nothing
    _, dN0, _ = element_N(0.0, 0.0, 2.0)
    _, dN1, _ = element_N(2.0, 0.0, 2.0)
    assert dN0[1, 5] == pytest.approx(1.0) and dN1[1, 11] == pytest.approx(1.0)
    assert dN0[2, 4] == pytest.approx(-1.0) and dN1[2, 10] == pytest.approx(-1.0)
    assert np.all(np.asarray(f(0.4, 2.0)[0])[:, [3, 9]] == 0)


# ----------------------------------------------------------------------------------------
# the general model against Newton by hand
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("rigid_cable", [False, True])
@pytest.mark.parametrize("kind", ["rigid", "direct", "element"])
def test_lagrange_rows_equal_newton_by_hand(kind, rigid_cable, planar):
    P = eom.CraneParams(m_T=37.0, m_p=113.0, l_p=1.7, k=3.1e4, g=9.81, c_theta=2.0, c_phi=3.0, c_delta=5.0)
    field = {"rigid": eom.rigid_field(), "direct": eom.direct_field("xyz"), "element": eom.element_field()}[kind]
    model = eom.build_crane_model(field, rigid_cable=rigid_cable, planar=planar)
    fp = [0.3, 2.2] if kind == "element" else None
    p = model.pack_params(P, fp)
    r = rng(1)
    for _ in range(5):
        s, sd, sdd, c, cd, cdd, u = random_state(model, r)
        if kind == "element":
            Nm, dNm, ddNm = element_N(c[0], 0.3, 2.2)
        elif kind == "direct":
            Nm, dNm, ddNm = np.eye(3), np.zeros((3, 3)), np.zeros((3, 3))
        else:
            Nm = dNm = ddNm = np.zeros((3, 0))
        ref, _, _ = newton_rows(P, Nm, dNm, ddNm, s, sd, sdd, c, cd, cdd, u, planar=planar, rigid_cable=rigid_cable)
        got = residual(model, np.r_[s, c], np.r_[sd, cd], np.r_[sdd, cdd], u, p)
        np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * np.max(np.abs(ref)) * 10)


def test_x_row_is_projection_of_support_force_on_deflected_tangent():
    """(1 + u') F_x + v' F_y + w' F_z = f_x  (what 48d should read)."""
    model = eom.build_crane_model(eom.element_field())
    p = model.pack_params(P_STD, [0.0, 2.0])
    r = rng(2)
    s, sd, sdd, c, cd, cdd, u = random_state(model, r, scale_s=0.05)
    u[1] = 0.0
    res = residual(model, np.r_[s, c], np.r_[sd, cd], np.r_[sdd, cdd], u, p)
    Nm, dNm, _ = element_N(c[0], 0.0, 2.0)
    # the support rows are N^T F: recover F (3 components) from the 12 rows
    F = np.linalg.lstsq(Nm.T, res[:12], rcond=None)[0]
    np.testing.assert_allclose(Nm.T @ F, res[:12], rtol=0, atol=1e-9)
    slope = dNm @ s
    lhs = (1 + slope[0]) * F[0] + slope[1] * F[1] + slope[2] * F[2]
    assert res[12] + u[0] == pytest.approx(lhs, rel=1e-12)
    # the gravity slope term (m_T + m_p) g v' is part of it: nonzero here
    assert abs(slope[1] * (P_STD.m_T + P_STD.m_p) * P_STD.g) > 1.0


# ----------------------------------------------------------------------------------------
# rigid reductions from the same code
# ----------------------------------------------------------------------------------------
def eq56(th, ph, thd, phd, thdd, phdd, g, l):
    a = thdd * math.cos(ph)**2 - 2 * thd * phd * math.sin(ph) * math.cos(ph) + g / l * math.sin(th) * math.cos(ph)
    b = phdd + math.cos(ph) * math.sin(ph) * thd**2 + g / l * math.cos(th) * math.sin(ph)
    return a, b


def test_fixed_pivot_gives_eq56_exactly():
    model = eom.build_crane_model(None, rigid_cable=True, trolley="acceleration")
    p = model.pack_params(P_STD)
    r = rng(3)
    mpl2 = P_STD.m_p * P_STD.l_p**2
    for _ in range(20):
        th, ph = r.uniform(-1.2, 1.2, 2)
        thd, phd, thdd, phdd = r.normal(size=4)
        res = residual(model, [0.4, th, ph], [0.0, thd, phd], [0.0, thdd, phdd], np.zeros(3), p)
        a, b = eq56(th, ph, thd, phd, thdd, phdd, P_STD.g, P_STD.l_p)
        assert res[1] / mpl2 == pytest.approx(a, abs=1e-13)
        assert res[2] / mpl2 == pytest.approx(b, abs=1e-13)
    # and the explicit ODE solves them
    xc = np.array([0.4, 0.5, -0.3, 0.0, 0.7, 0.2])
    xdot, _, _ = num(model.crane_rhs, xc, [], [], [], [0.0, 0, 0], p)
    a, b = eq56(0.5, -0.3, 0.7, 0.2, xdot[4, 0], xdot[5, 0], P_STD.g, P_STD.l_p)
    assert xdot[3, 0] == 0.0 and abs(a) < 1e-13 and abs(b) < 1e-13


def test_moving_pivot_gives_eq58_eq59a_and_the_phi_companion():
    """Eq. 58 as printed (its two theta_dot phi_dot terms sum to -2 theta_dot phi_dot cos(theta) sin(phi)),
    Eq. 59a, and the phi equation derived by hand:
    phi_dd + sin cos(phi) theta_d^2 + g/l cos(theta) sin(phi) - x_dd/l sin(theta) sin(phi) = 0."""
    model = eom.build_crane_model(None, rigid_cable=True, trolley="force")
    P = P_STD
    p = model.pack_params(P)
    r = rng(4)
    l, g = P.l_p, P.g
    for _ in range(20):
        th, ph = r.uniform(-1.2, 1.2, 2)
        xd, thd, phd, xdd, thdd, phdd, fx = r.normal(size=7)
        res = residual(model, [0.1, th, ph], [xd, thd, phd], [xdd, thdd, phdd], [fx, 0, 0], p)
        st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
        eq58 = ((P.m_T + P.m_p) * xdd + P.m_p * l * (
            thdd * ct * cp - thd**2 * st * cp - thd * phd * ct * sp
            - phdd * sp * st - phd**2 * cp * st - phd * thd * sp * ct) - fx)
        eq59a = xdd / l * ct * cp + thdd * cp**2 - 2 * thd * phd * sp * cp + g / l * st * cp
        eq59b = phdd + sp * cp * thd**2 + g / l * ct * sp - xdd / l * st * sp
        scale = P.m_p * l**2
        assert res[0] == pytest.approx(eq58, abs=1e-11)
        assert res[1] / scale == pytest.approx(eq59a, abs=1e-13)
        assert res[2] / scale == pytest.approx(eq59b, abs=1e-13)


def test_elastic_model_reduces_to_rigid_model_at_zero_support_and_stretch():
    full = eom.build_crane_model(eom.element_field())
    rigid = eom.build_crane_model(None, rigid_cable=True)
    pf = full.pack_params(P_STD, [0.0, 2.0])
    pr = rigid.pack_params(P_STD)
    r = rng(5)
    for _ in range(5):
        x, th, ph = r.uniform(0.2, 1.8), *r.uniform(-1, 1, 2)
        cd = r.normal(size=3)
        cdd = r.normal(size=3)
        u = np.array([r.normal() * 100, 0, 0])
        z12 = np.zeros(12)
        rf = residual(full, np.r_[z12, x, th, ph, 0.0], np.r_[z12, cd, 0.0], np.r_[z12, cdd, 0.0],
                      np.r_[u[0], 0, 0], pf)
        rr = residual(rigid, [x, th, ph], cd, cdd, u, pr)
        np.testing.assert_allclose(rf[12:15], rr, rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------------------
# printed equations: exactly which edits make them right
# ----------------------------------------------------------------------------------------
def printed_48(P, Nm, dNm, ddNm, s, sd, sdd, c, cd, cdd, corrected):
    """Eqs. 48a, 48b, 48c, 48e, 48f, 48g as printed (corrected=False) or with the
    documented edits (corrected=True); returned as (F_x, F_y, F_z, eq_theta, eq_phi, eq_delta)."""
    xT, th, ph, de = c
    xd, thd, phd, ded = cd
    xdd, thdd, phdd, dedd = cdd
    l, g, m, mp = P.l_p, P.g, P.m_T + P.m_p, P.m_p
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
    cv = lambda row: Nm[row] @ sdd + 2 * xd * (dNm[row] @ sd) + xd**2 * (ddNm[row] @ s) + xdd * (dNm[row] @ s)
    U, V, W = cv(0), cv(1), cv(2)  # (u_dd + 2 u_d' x_d + u'' x_d^2 + u' x_dd) etc.
    nd = lambda row: Nm[row] @ sd  # u_T_dot without prime (the printed "2 u_dot x_dot")
    k_ = P.k
    C = corrected
    # 48a
    Fx = m * (U + xdd + (0 if C else 2 * nd(0) * xd - 2 * xd * (dNm[0] @ sd))) + mp * l * (
        thdd * ct * cp - thd**2 * st * cp - thd * phd * ct * sp - phdd * sp * st - phd**2 * cp * st
        - phd * thd * sp * ct + (0 if C else dedd * ct * cp / l) - de * thd**2 * st * cp / l
        + 2 * ded * thd * ct * cp / l - phdd * de * st * sp / l - de * phd**2 * st * cp / l
        - 2 * ded * phd * st * sp / l + dedd * st * cp / l
        - 2 * (de if C else ded) * thd * phd * ct * sp / l + (de * thdd * ct * cp / l if C else 0))
    # 48b
    Fy = m * (V + (0 if C else 2 * nd(1) * xd - 2 * xd * (dNm[1] @ sd))) + mp * l * (
        thdd * st * cp + thd**2 * ct * cp - thd * phd * st * sp + phdd * ct * sp + phd**2 * ct * cp
        - phd * thd * st * sp + (0 if C else dedd * st * cp / l) + de * thd**2 * ct * cp / l
        + 2 * ded * thd * st * cp / l + phdd * de * ct * sp / l + de * phd**2 * ct * cp / l
        + 2 * ded * phd * ct * sp / l - dedd * ct * cp / l
        - 2 * (de if C else ded) * thd * phd * st * sp / l + (de * thdd * st * cp / l if C else 0)) + m * g
    # 48c
    brack = (phdd * cp - phd**2 * sp + dedd * sp / l + (0 if C else phd * ded * cp / l)
             - de * phd**2 * sp / l + 2 * ded * phd * cp / l + (de * phdd * cp / l if C else 0))
    Fz = m * W + (-1 if C else 1) * mp * l * brack
    # 48e
    eth = ((ct * cp / l + de * ct * cp / l**2) * xdd + (ct * cp / l + de * ct * cp / l**2) * U
           + (st * cp / l + de * st * cp / l**2) * V + (cp**2 + 2 * de * cp**2 / l + de**2 * cp**2 / l**2) * thdd
           - 2 * thd * phd * sp * cp + 2 * ded * thd * de * cp**2 / l**2 - 2 * phd * thd * de**2 * cp * sp / l**2
           + 2 * ded * thd * cp**2 / l + (-4 if C else 4) * de * phd * thd * sp * cp / l
           + g * st * cp / l + g * de * st * cp / l**2)
    # 48f
    eph = ((-st * sp / l - de * (st * sp if C else ct * cp) / l**2) * xdd - (st * sp / l + de * st * sp / l**2) * U
           + (ct * sp / l + de * ct * sp / l**2) * V - (cp / l + de * cp / l**2) * W
           + (1 + 2 * de / l + de**2 / l**2) * phdd + 2 * ded * phd / l * ((1 + de / l) if C else 1)
           + ((1 + de / l)**2 * sp * cp * thd**2 if C else 0)
           + g * ct * sp / l + g * de * ct * sp / l**2)
    # 48g
    ede = (st * cp * xdd / l + st * cp / l * U - ct * cp / l * V + (-1 if C else 1) * sp / l * W
           - phd**2 - cp**2 * thd**2 + dedd / l - (de if C else ded) * phd**2 / l
           - de * cp**2 * thd**2 / l - g * ct * cp / l + k_ * de / (mp * l))
    return np.array([Fx, Fy, Fz, eth, eph, ede])


def test_printed_eq48_differs_exactly_by_the_documented_terms():
    model = eom.build_crane_model(eom.element_field())
    P = P_STD
    p = model.pack_params(P, [0.0, 2.0])
    r = rng(6)
    for _ in range(5):
        s, sd, sdd, c, cd, cdd, _ = random_state(model, r, scale_s=0.05)
        res = residual(model, np.r_[s, c], np.r_[sd, cd], np.r_[sdd, cdd], np.zeros(3), p)
        Nm, dNm, ddNm = element_N(c[0], 0.0, 2.0)
        F = np.linalg.lstsq(Nm.T, res[:12], rcond=None)[0]
        derived = np.r_[F, res[13] / (P.m_p * P.l_p**2), res[14] / (P.m_p * P.l_p**2), res[15] / (P.m_p * P.l_p)]
        fixed = printed_48(P, Nm, dNm, ddNm, s, sd, sdd, c, cd, cdd, corrected=True)
        printed = printed_48(P, Nm, dNm, ddNm, s, sd, sdd, c, cd, cdd, corrected=False)
        np.testing.assert_allclose(fixed, derived, rtol=1e-12, atol=1e-9)
        # each printed row is wrong at a generic state
        assert np.all(np.abs(printed - derived) > 1e-6 * (1 + np.abs(derived)))


def test_printed_eq48d_is_the_u_row_not_the_x_row():
    """48d with its letter typos fixed is F_x (the u_T row, 48a); the x_T row is
    (1 + u') F_x + v' F_y + w' F_z (projection on the deflected beam tangent)."""
    model = eom.build_crane_model(eom.element_field())
    P = P_STD
    p = model.pack_params(P, [0.0, 2.0])
    l, m, mp = P.l_p, P.m_T + P.m_p, P.m_p
    r = rng(13)
    for _ in range(5):
        s, sd, sdd, c, cd, cdd, u = random_state(model, r, scale_s=0.05)
        u[1] = u[2] = 0.0
        res = residual(model, np.r_[s, c], np.r_[sd, cd], np.r_[sdd, cdd], u, p)
        Nm, dNm, ddNm = element_N(c[0], 0.0, 2.0)
        F = printed_48(P, Nm, dNm, ddNm, s, sd, sdd, c, cd, cdd, corrected=True)[:3]
        _, th, ph, de = c
        xd, thd, phd, ded = cd
        xdd, thdd, phdd, dedd = cdd
        st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
        U = Nm[0] @ sdd + 2 * xd * (dNm[0] @ sd) + xd**2 * (ddNm[0] @ s) + xdd * (dNm[0] @ s)
        out = {}
        for C in (False, True):
            out[C] = m * (U + xdd) + mp * l * (
                thdd * ct * cp - thd**2 * st * cp - thd * phd * ct * sp - (phdd if C else phd) * sp * st
                - phd**2 * cp * st - phd * thd * sp * ct + (0 if C else dedd * ct * cp / l)
                - de * thd**2 * st * cp / l + 2 * ded * thd * ct * cp / l
                - (phdd * de if C else phd * ded) * st * sp / l - de * phd**2 * st * cp / l
                - 2 * ded * phd * st * sp / l + dedd * st * cp / l - 2 * de * thd * phd * ct * sp / l
                + (de * thdd * ct * cp / l if C else 0))
        assert out[True] == pytest.approx(F[0], rel=1e-12)
        slope = dNm @ s
        assert res[12] + u[0] == pytest.approx((1 + slope[0]) * F[0] + slope[1] * F[1] + slope[2] * F[2], rel=1e-12)
        assert abs(out[False] - (res[12] + u[0])) > 1e-3


def test_printed_eq52_with_documented_edits_gives_the_support_force():
    """Eq. 52: f_s = -(M_bar sdd + C_bar sd + K_bar s) + F_bar with C_bar = 2 m x_dot N^T N',
    K_bar = m (x_dot^2 N^T N'' + x_ddot N^T N') (not (x_dot + x_ddot t)) and F_bar of 52c with
    phi_dot -> phi_ddot (rows u, w) and 2 delta_dot theta_dot sin(theta) sin(phi) -> 2 delta_dot phi_dot ..."""
    model = eom.build_crane_model(eom.element_field())
    P = P_STD
    p = model.pack_params(P, [0.0, 2.0])
    l, m, mp, g = P.l_p, P.m_T + P.m_p, P.m_p, P.g
    r = rng(14)
    for _ in range(5):
        s, sd, sdd, c, cd, cdd, _ = random_state(model, r, scale_s=0.05)
        q, qd, qdd = np.r_[s, c], np.r_[sd, cd], np.r_[sdd, cdd]
        f_s = num(model.support_force, q, qd, qdd, np.zeros(3), p).ravel()
        Nm, dNm, ddNm = element_N(c[0], 0.0, 2.0)
        _, th, ph, de = c
        xd, thd, phd, ded = cd
        xdd, thdd, phdd, dedd = cdd
        st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
        a = 1 + de / l
        F21 = -m * xdd + mp * l * (-thdd * ct * cp * a + thd**2 * st * cp * a + 2 * thd * phd * ct * sp * a
                                   + phdd * sp * st * a + phd**2 * cp * st * a - 2 * ded * thd * ct * cp / l
                                   + 2 * ded * phd * st * sp / l - dedd * st * cp / l)
        F31 = mp * l * (-thdd * st * cp * a - thd**2 * ct * cp * a + 2 * thd * phd * st * sp * a
                        - phdd * ct * sp * a - phd**2 * ct * cp * a - 2 * ded * thd * st * cp / l
                        - 2 * ded * phd * ct * sp / l + dedd * ct * cp / l) - m * g
        F41 = mp * l * (phdd * cp * a - phd**2 * sp * a + 2 * ded * phd * cp / l + dedd * sp / l)
        Fbar = Nm.T @ np.array([F21, F31, F41])
        Mbar = m * Nm.T @ Nm
        Cbar = 2 * m * xd * Nm.T @ dNm
        Kbar = m * (xd**2 * Nm.T @ ddNm + xdd * Nm.T @ dNm)
        np.testing.assert_allclose(f_s, Fbar - Mbar @ sdd - Cbar @ sd - Kbar @ s, rtol=0, atol=1e-9)


def test_printed_eq55_case_I_with_documented_edits():
    """Case I (trolley fixed at c_p, direct support): 55a = phi, 55b = delta, 55c = theta rows."""
    model = eom.build_crane_model(eom.direct_field("xyz"), trolley="acceleration")
    P = P_STD
    p = model.pack_params(P)
    l, g = P.l_p, P.g
    r = rng(7)
    for _ in range(5):
        s, sd, sdd, c, cd, cdd, _ = random_state(model, r)
        cd[0] = cdd[0] = 0.0
        res = residual(model, np.r_[s, c], np.r_[sd, cd], np.r_[sdd, cdd], np.zeros(3), p)
        _, th, ph, de = c
        _, thd, phd, ded = cd
        _, thdd, phdd, dedd = cdd
        ud, vd, wd = sdd
        st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
        rows = {}
        for C in (False, True):
            a55 = (-(st * sp / l + de * st * sp / l**2) * ud + (ct * sp / l + de * ct * sp / l**2) * vd
                   - (cp / l + de * cp / l**2) * wd + (1 + 2 * de / l + de**2 / l**2) * phdd
                   + 2 * (ded * phd * (1 + de / l) if C else de * phd) / l
                   + ((1 + de / l)**2 * sp * cp * thd**2 if C else 0)
                   + g * ct * sp / l + g * de * ct * sp / l**2)
            b55 = (st * cp / l * ud - ct * cp / l * vd + (-1 if C else 1) * sp / l * wd - phd**2 - cp**2 * thd**2
                   + dedd / l - de * phd**2 / l - de * cp**2 * thd**2 / l - g * ct * cp / l + P.k * de / (P.m_p * l))
            dd = ded if C else de
            c55 = ((ct * cp / l + de * ct * cp / l**2) * ud + (st * cp / l + de * st * cp / l**2) * vd
                   + (cp**2 + 2 * de * cp**2 / l + de**2 * cp**2 / l**2) * thdd
                   - 2 * thd * phd * sp * cp + 2 * dd * thd * de * cp**2 / l**2
                   - 2 * phd * thd * de**2 * cp * sp / l**2 + 2 * dd * thd * cp**2 / l
                   + (-4 if C else 2) * de * phd * thd * sp * cp / l
                   + g * st * cp / l + g * de * st * cp / l**2)
            rows[C] = np.array([a55, b55, c55])
        derived = np.array([res[5] / (P.m_p * l**2), res[6] / (P.m_p * l), res[4] / (P.m_p * l**2)])
        np.testing.assert_allclose(rows[True], derived, rtol=1e-12, atol=1e-11)
        assert np.all(np.abs(rows[False] - derived) > 1e-6)


def test_printed_eq46a_counts_the_payload_support_energy_twice():
    """46a with its three letter typos fixed equals T + 1/2 m_p |r_T_dot|^2."""
    model = eom.build_crane_model(eom.direct_field("xyz"))
    P = P_STD
    p = model.pack_params(P)
    r = rng(8)
    s, sd, _, c, cd, _, _ = random_state(model, r)
    T, _ = num(model.energy, np.r_[s, c], np.r_[sd, cd], p)
    _, th, ph, de = c
    xd, thd, phd, ded = cd
    ud, vd, wd = sd  # direct support: total derivatives
    l = P.l_p
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
    base = ud**2 + vd**2 + wd**2 + xd**2 + 2 * ud * xd
    ex = l * ct * cp * thd - l * st * sp * phd + st * cp * ded + de * ct * cp * thd - de * st * sp * phd
    ey = l * st * cp * thd + l * ct * sp * phd - ct * cp * ded + de * st * cp * thd + de * ct * sp * phd
    ez = l * cp * phd + sp * ded + de * cp * phd
    rel = (l**2 * phd**2 + l**2 * cp**2 * thd**2 + ded**2 + de**2 * cp**2 * thd**2 + de**2 * phd**2
           + 2 * l * de * cp**2 * thd**2 + 2 * l * de * phd**2)
    K46a = 0.5 * (P.m_T + P.m_p) * base + 0.5 * P.m_p * (base + 2 * ex * xd + 2 * ex * ud + 2 * ey * vd - 2 * ez * wd + rel)
    assert K46a == pytest.approx(T.item() + 0.5 * P.m_p * base, rel=1e-13)


# ----------------------------------------------------------------------------------------
# moving finite element (Eqs. 12-16) from the support rows
# ----------------------------------------------------------------------------------------
def test_element_field_support_rows_are_the_moving_finite_element():
    model = eom.build_crane_model(eom.element_field())
    S = model.symbols
    x0, L = 0.5, 2.0
    P = P_STD
    m = P.m_T + P.m_p
    p = model.pack_params(P, [x0, L])
    i_s = list(range(12))
    hs = S.h[i_s]
    xd = S.cd[0]
    C_expr = ca.jacobian(ca.jacobian(hs, xd), S.sd)                    # x_dot s_dot
    K_expr = 0.5 * ca.jacobian(ca.jacobian(ca.jacobian(hs, xd), xd), S.s)  # x_dot^2 s
    A_expr = ca.jacobian(S.M[i_s, 12], S.s)                             # x_ddot s
    f = ca.Function("f", [S.q, S.qd, S.p], [S.M[i_s, i_s], C_expr, K_expr, A_expr, S.M[i_s, 12]])
    r = rng(9)
    for x_T in (0.5, 1.13, 2.5):
        Nm, dNm, ddNm = element_N(x_T, x0, L)
        NN, NdN, NddN = Nm.T @ Nm, Nm.T @ dNm, Nm.T @ ddNm
        # zero swing (the moving-mass case) and a random swing: M_ss is the same
        for swing in (np.zeros(3), r.normal(size=3) * 0.5):
            s = r.normal(size=12) * 1e-2
            q = np.r_[s, x_T, swing[0], swing[1], 0.01]
            qd = np.r_[r.normal(size=12) * 1e-2, 0.8, 0, 0, 0]
            Mss, Cc, Kc, Ac, Msx = (np.asarray(a) for a in f(q, qd, p))
            np.testing.assert_allclose(Mss, m * NN, rtol=0, atol=1e-12 * m)
            if not swing.any():
                np.testing.assert_allclose(Cc, 2 * m * NdN, rtol=0, atol=1e-12 * m)
                np.testing.assert_allclose(Kc, m * NddN, rtol=0, atol=1e-11 * m)
                np.testing.assert_allclose(Ac, m * NdN, rtol=0, atol=1e-12 * m)
                np.testing.assert_allclose(Msx.ravel(), m * Nm.T @ (np.array([1.0, 0, 0]) + dNm @ s),
                                           rtol=0, atol=1e-12 * m)
        # the entry pattern: u-DOFs {1,7}, v-DOFs {2,6,8,12}, w-DOFs {3,5,9,11} never couple;
        # torsion 4, 10 carries no moving mass (Eq. 14 prints N4^2, N10^2, N5N3 at (5,1), N8N6 at (7,6))
        groups = [[0, 6], [1, 5, 7, 11], [2, 4, 8, 10]]
        mask = np.zeros((12, 12), bool)
        for gi in groups:
            mask[np.ix_(gi, gi)] = True
        for mat in (Mss, Cc, Kc, Ac):
            assert np.all(mat[~mask] == 0.0)
        assert Mss[4, 0] == 0 and Mss[6, 5] == 0 and Mss[3, 3] == 0 and Mss[9, 9] == 0


def test_gravity_load_on_support_is_N_v_transpose_weight():
    model = eom.build_crane_model(eom.element_field())
    p = model.pack_params(P_STD, [0.0, 2.0])
    q = model.rest_q(P_STD, x_T=0.7)
    z = np.zeros(model.n_q)
    f_s = num(model.support_force, q, z, z, np.zeros(3), p).ravel()
    Nm, _, _ = element_N(0.7, 0.0, 2.0)
    np.testing.assert_allclose(f_s, -(P_STD.m_T + P_STD.m_p) * P_STD.g * Nm[1], rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------------------
# mass matrix properties
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["rigid", "direct", "element", "modal"])
def test_mass_matrix_symmetric_and_positive(kind):
    r = rng(10)
    n_modes = 4
    field = {"rigid": eom.rigid_field(), "direct": eom.direct_field(), "element": eom.element_field(),
             "modal": eom.modal_element_field(n_modes)}[kind]
    fp = {"rigid": None, "direct": None, "element": [0.0, 2.0],
          "modal": np.r_[0.0, 2.0, r.normal(size=12 * n_modes).ravel()]}[kind]
    for rigid_cable in (False, True):
        model = eom.build_crane_model(field, rigid_cable=rigid_cable)
        p = model.pack_params(P_STD, fp)
        A = r.normal(size=(model.n_s, model.n_s))
        ps = model.pack_support(M_s=A @ A.T + model.n_s * np.eye(model.n_s))
        for _ in range(10):
            s, sd, _, c, cd, _, _ = random_state(model, r, scale_s=0.1)
            q = np.r_[s, c]
            M = num(model.mass, q, p)
            assert np.max(np.abs(M - M.T)) == 0.0
            ev = np.linalg.eigvalsh(M)
            # crane alone: PSD (x_T and axial support motion move the same masses); SPD with frame mass
            assert ev.min() > -1e-10 * ev.max()
            if kind == "rigid":
                assert ev.min() > 1e-3
            Mt = M.copy()
            Mt[:model.n_s, :model.n_s] += np.reshape(ps[:model.n_s**2], (model.n_s, model.n_s), order="F")
            assert np.linalg.eigvalsh(Mt).min() > 1e-6
            # M is exactly the Hessian of T in qd (T = 1/2 qd^T M qd)
            T, _ = num(model.energy, q, np.r_[sd, cd], p)
            qd = np.r_[sd, cd]
            assert T.item() == pytest.approx(0.5 * qd @ M @ qd, rel=1e-12)


# ----------------------------------------------------------------------------------------
# frequencies from the exact linearization
# ----------------------------------------------------------------------------------------
def crane_jacobian(model, xc, p, u=np.zeros(3)):
    S = model.symbols
    J = ca.Function("J", [S.xc, S.s, S.sd, S.sdd, S.u, S.p], [ca.jacobian(S.xc_dot, S.xc)])
    z = np.zeros(model.n_s)
    return np.asarray(J(xc, z, z, z, u, p))


def mono_jacobian(model, x, p, ps, u=np.zeros(3)):
    S = model.symbols
    J = ca.Function("J", [S.x, S.u, S.p, S.ps], [ca.jacobian(S.xdot, S.x)])
    return np.asarray(J(x, u, p, ps))


def freqs(J):
    """Distinct nonzero oscillation frequencies [Hz] of a real Jacobian (pairs merged)."""
    w = np.sort(np.abs(np.linalg.eigvals(J).imag))
    w = w[w > 1e-9]
    keep = [v for i, v in enumerate(w) if i == 0 or v - w[i - 1] > 1e-12 * v]
    return np.array(keep) / (2 * np.pi)


def test_fixed_pivot_small_angle_frequency():
    P = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=math.inf, g=9.81)
    model = eom.build_crane_model(None, rigid_cable=True, trolley="acceleration")
    f = freqs(crane_jacobian(model, np.zeros(6), model.pack_params(P)))
    expected = math.sqrt(9.81 / 1.0) / (2 * math.pi)
    assert expected == pytest.approx(0.4985, abs=1e-4)
    assert len(f) == 1 and f[0] == pytest.approx(expected, rel=1e-9)


def test_free_trolley_coupled_frequency():
    P = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=math.inf, g=9.81)
    model = eom.build_crane_model(None, rigid_cable=True, trolley="force")
    J = crane_jacobian(model, np.zeros(6), model.pack_params(P))
    w = np.sort(np.abs(np.linalg.eigvals(J).imag)) / (2 * np.pi)
    coupled = math.sqrt(9.81 / 1.0 * (1 + 200.0 / 50.0)) / (2 * math.pi)
    assert coupled == pytest.approx(1.1147, abs=1e-4)
    assert w[-1] == pytest.approx(coupled, rel=1e-9)          # theta with the trolley
    assert w[-3] == pytest.approx(math.sqrt(9.81) / (2 * math.pi), rel=1e-9)  # phi: trolley cannot move in z
    assert np.max(np.abs(w[:2])) < 1e-12                       # x_T rigid-body pair


def test_elastic_cable_static_stretch_equilibrium_and_frequencies():
    P = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.0e4, g=9.81)
    d_s = eom.static_stretch(P)
    assert d_s == pytest.approx(200.0 * 9.81 / 2.0e4, rel=1e-15)
    for trolley in ("acceleration", "force"):
        model = eom.build_crane_model(None, trolley=trolley)
        p = model.pack_params(P)
        xc = np.r_[model.rest_q(P, x_T=0.3), np.zeros(4)]
        xdot, _, _ = num(model.crane_rhs, xc, [], [], [], np.zeros(3), p)
        assert np.max(np.abs(xdot)) < 1e-13
        # off by 1 mm: not an equilibrium
        xc2 = xc.copy()
        xc2[3] += 1e-3
        assert abs(num(model.crane_rhs, xc2, [], [], [], np.zeros(3), p)[0][7, 0]) > 1e-2
        w = np.sort(np.abs(np.linalg.eigvals(crane_jacobian(model, xc, p)).imag))
        assert w[-1] == pytest.approx(math.sqrt(P.k / P.m_p), rel=1e-9)  # cable on a held trolley
        l_eff = P.l_p + d_s
        pend = math.sqrt(P.g / l_eff * ((1 + P.m_p / P.m_T) if trolley == "force" else 1.0))
        assert pend in [pytest.approx(v, rel=1e-9) for v in w]


def test_cable_on_free_floating_trolley_gives_reduced_mass_frequency():
    """Trolley free vertically (support without mass or stiffness, g = 0):
    omega = sqrt(k (m_T + m_p) / (m_T m_p))."""
    P = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.0e4, g=0.0)
    model = eom.build_crane_model(eom.direct_field("y"), trolley="acceleration")
    p = model.pack_params(P)
    ps = model.pack_support()
    w = np.sort(np.abs(np.linalg.eigvals(mono_jacobian(model, np.zeros(model.n_x), p, ps)).imag))
    assert w[-1] == pytest.approx(math.sqrt(P.k * (P.m_T + P.m_p) / (P.m_T * P.m_p)), rel=1e-9)


def test_pendulum_on_msd_sec_5_3_frequencies():
    """Sec. 5.3: M = 4 kg, K = 5000 N/m, m = 0.9 kg, l = 0.5 m -> 0.705 Hz and 5.084 Hz
    (printed 5.804). Trolley mass 1 kg of the MSD mass is carried by the crane model."""
    P = eom.CraneParams(m_T=1.0, m_p=0.9, l_p=0.5, k=math.inf, g=9.81)
    model = eom.build_crane_model(eom.direct_field("y"), rigid_cable=True, trolley="acceleration")
    p = model.pack_params(P)
    ps = model.pack_support(M_s=[[3.0]], C_s=[[0.0]], K_s=[[5000.0]], f_s0=[-3.0 * 9.81])
    v_eq = -(4.0 + 0.9) * 9.81 / 5000.0
    x_eq = np.r_[v_eq, 0.0, 0.0, 0.0, np.zeros(4)]
    xdot, _ = num(model.rhs, x_eq, np.zeros(3), p, ps)
    assert np.max(np.abs(xdot)) < 1e-12
    f = freqs(mono_jacobian(model, x_eq, p, ps))
    assert f[0] == pytest.approx(math.sqrt(9.81 / 0.5) / (2 * math.pi), rel=1e-9)
    assert f[0] == pytest.approx(0.705, abs=1e-3)
    assert f[1] == pytest.approx(math.sqrt(5000.0 / 4.9) / (2 * math.pi), rel=1e-9)
    assert f[1] == pytest.approx(5.084, abs=1e-3)


# ----------------------------------------------------------------------------------------
# energy
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("rigid_cable", [True, False])
def test_energy_conserved_free_trolley_spherical_pendulum_100s(rigid_cable):
    P = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=math.inf if rigid_cable else 2.0e4, g=9.81)
    model = eom.build_crane_model(None, rigid_cable=rigid_cable, trolley="force")
    p = model.pack_params(P)
    ps = model.pack_support()
    q = model.rest_q(P)
    q[1], q[2] = 0.4, -0.3
    if not rigid_cable:
        q[3] += 0.02
    qd = np.zeros(model.n_q)
    qd[:3] = 0.5, 0.2, 0.4
    x0 = np.r_[q, qd]
    E = lambda x: float(model.total_energy(x, p, ps))
    E_rest = E(np.r_[model.rest_q(P), np.zeros(model.n_q)])
    E0 = E(x0)
    scale = E0 - E_rest  # energy above the hanging rest state
    assert scale > 10.0
    dt, n = 1e-3, 100_000
    X = simulate_held(model.rk4_step, x0, np.zeros((3, n)), p, ps, dt=dt, chunk=2000)
    En = np.asarray(model.total_energy.map(n + 1)(X, p, ps)).ravel()
    drift_rk4 = np.max(np.abs(En - E0)) / scale
    assert drift_rk4 < 1e-8
    # cross-check over the first 10 s with an independent integrator (scipy DOP853, rtol 1e-11)
    f = model.rhs
    sol = solve_ivp(lambda t, x: np.asarray(f(x, np.zeros(3), p, ps)[0]).ravel(), (0.0, 10.0), x0,
                    method="DOP853", rtol=1e-11, atol=1e-12, t_eval=np.linspace(0.0, 10.0, 101))
    drift_dop = max(abs(E(x) - E0) for x in sol.y.T) / scale
    assert drift_dop < 1e-8
    np.testing.assert_allclose(X[:, :10001:100], sol.y, rtol=0, atol=1e-7)


def test_damping_dissipates_at_rate_of_rayleigh_function():
    P = eom.CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.0e4, g=9.81, c_theta=30.0, c_phi=20.0, c_delta=400.0)
    model = eom.build_crane_model(None)
    p = model.pack_params(P)
    ps = model.pack_support()
    S = model.symbols
    E = S.T + S.V
    dE = ca.Function("dE", [S.x, S.u, S.p, S.ps], [ca.jtimes(E, S.x, S.xdot), 2 * S.R])
    x = np.r_[0.2, 0.3, -0.2, 0.1, 0.4, 0.5, -0.3, 0.2]
    rate, twoR = (float(a) for a in dE(x, [10.0, 0, 0], p, ps))
    # dE/dt = f_x x_dot - 2R
    assert rate == pytest.approx(10.0 * 0.4 - twoR, rel=1e-12)


# ----------------------------------------------------------------------------------------
# staggered / monolithic consistency, integrators
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("trolley", ["force", "acceleration"])
def test_staggered_pieces_agree_with_monolithic_solve(trolley):
    model = eom.build_crane_model(eom.element_field(), trolley=trolley)
    r = rng(11)
    p = model.pack_params(P_STD, [0.0, 2.0])
    A = r.normal(size=(12, 12))
    Ms, Ks, Cs = A @ A.T + 12 * np.eye(12), 1e4 * np.eye(12), 5.0 * np.eye(12)
    ps = model.pack_support(Ms, Cs, Ks, f_s0=r.normal(size=12))
    s, sd, _, c, cd, _, u = random_state(model, r, scale_s=0.05)
    x = np.r_[s, c, sd, cd]
    xdot, fdrive = num(model.rhs, x, u, p, ps)
    xdot = xdot.ravel()
    sdd, cdd = xdot[16:28], xdot[28:]
    frame = Ms @ sdd + Cs @ sd + Ks @ s - ps[-12:]
    # crane ODE with the monolithic sdd prescribed gives the same crane accelerations
    xc_dot, f_s, fd2 = num(model.crane_rhs, np.r_[c, cd], s, sd, sdd, u, p)
    np.testing.assert_allclose(xc_dot.ravel()[4:], cdd, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(f_s.ravel(), frame, rtol=1e-9, atol=1e-8)
    assert fd2.item() == pytest.approx(fdrive.item(), rel=1e-9)
    if trolley == "force":
        assert fdrive.item() == pytest.approx(u[0], rel=1e-9)
    # the three support-force forms
    q, qd = np.r_[s, c], np.r_[sd, cd]
    np.testing.assert_allclose(num(model.support_force, q, qd, np.r_[sdd, cdd], u, p).ravel(), frame,
                               rtol=1e-9, atol=1e-8)
    Mss, f0 = num(model.support_force_split, q, qd, cdd, u, p)
    np.testing.assert_allclose(f0.ravel() - Mss @ sdd, frame, rtol=1e-9, atol=1e-8)
    Meff, feff = num(model.support_force_condensed, q, qd, u, p)
    np.testing.assert_allclose(feff.ravel() - Meff @ sdd, frame, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(Meff, Meff.T, rtol=0, atol=1e-9)


def test_integrator_equals_repeated_rk4_steps_and_is_fourth_order():
    P = eom.CraneParams(m_T=1.0, m_p=0.9, l_p=0.5, k=math.inf, g=9.81)
    model = eom.build_crane_model(eom.direct_field("y"), rigid_cable=True)
    p = model.pack_params(P)
    ps = model.pack_support([[3.0]], [[20.0]], [[5000.0]])
    x0 = np.array([1e-6, 0.0, math.radians(5), 0, 0, 0, 0, 0])
    U = np.vstack([np.sin(np.linspace(0, 3, 50)), np.zeros((2, 50))])
    X = np.asarray(held_integrator(model.rk4_step, 50)(x0, U, p, ps, 0.01))
    xk = x0
    for k in range(50):
        xk = np.asarray(model.rk4_step(xk, U[:, k], p, ps, 0.01)).ravel()
    np.testing.assert_allclose(X[:, -1], xk, rtol=0, atol=1e-14)
    # order: free response over 1 s with dt, dt/2, against dt/16
    ref = simulate_held(model.rk4_step, x0, np.zeros((3, 1600)), p, ps, dt=1 / 1600)[:, -1]
    errs = [np.max(np.abs(simulate_held(model.rk4_step, x0, np.zeros((3, n)), p, ps, dt=1 / n)[:, -1] - ref))
            for n in (100, 200)]
    assert math.log2(errs[0] / errs[1]) == pytest.approx(4.0, abs=0.3)


def test_crane_step_matches_crane_rhs_rk4_with_extrapolated_support():
    model = eom.build_crane_model(eom.direct_field("xyz"))
    p = model.pack_params(P_STD)
    xc = np.array([0.1, 0.2, -0.1, 0.01, 0.3, 0.1, 0.2, 0.0])
    s, sd, sdd = np.array([1e-3, -2e-3, 0.5e-3]), np.array([0.01, 0.02, -0.01]), np.array([0.5, -0.3, 0.2])
    u, dt = np.array([100.0, 0, 0]), 1e-3

    def f(x, tau):
        return np.asarray(model.crane_rhs(x, s + sd * tau + 0.5 * sdd * tau**2, sd + sdd * tau, sdd, u, p)[0]).ravel()

    k1 = f(xc, 0)
    k2 = f(xc + dt / 2 * k1, dt / 2)
    k3 = f(xc + dt / 2 * k2, dt / 2)
    k4 = f(xc + dt * k3, dt)
    ref = xc + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(np.asarray(model.crane_step(xc, s, sd, sdd, u, p, dt)).ravel(), ref, rtol=0, atol=1e-15)


def test_modal_fields_agree_with_element_field():
    r = rng(12)
    n, ne = 3, 4
    xn = np.linspace(0.0, 8.0, ne + 1)
    Phi = r.normal(size=(6 * (ne + 1), n))
    eta = r.normal(size=n) * 1e-2
    beam = eom.build_crane_model(eom.modal_beam_field(n, ne))
    elem_modal = eom.build_crane_model(eom.modal_element_field(n))
    elem = eom.build_crane_model(eom.element_field())
    pb = beam.pack_params(P_STD, np.r_[xn, Phi.flatten(order="F")])
    for x_T in (0.3, 2.0 + 1e-9, 5.1, 7.99):
        e = min(int(x_T // 2.0), ne - 1)
        Phi_e = Phi[6 * e:6 * e + 12]
        pe = elem_modal.pack_params(P_STD, np.r_[xn[e], 2.0, Phi_e.flatten(order="F")])
        pd = elem.pack_params(P_STD, [xn[e], 2.0])
        c = np.array([x_T, 0.1, 0.2, 0.01])
        rb = num(beam.positions, np.r_[eta, c], pb)
        re = num(elem_modal.positions, np.r_[eta, c], pe)
        rd = num(elem.positions, np.r_[Phi_e @ eta, c], pd)
        np.testing.assert_allclose(rb[0], re[0], rtol=0, atol=1e-15)
        np.testing.assert_allclose(rb[0], rd[0], rtol=0, atol=1e-15)
        Mb, Me = num(beam.mass, np.r_[eta, c], pb), num(elem_modal.mass, np.r_[eta, c], pe)
        np.testing.assert_allclose(Mb, Me, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------------------
# input checks
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [("l_p", 0.0), ("l_p", -1.0), ("m_T", -1.0), ("m_p", -5.0),
                                         ("m_p", 0.0), ("k", -1.0), ("k", 0.0), ("g", -9.81),
                                         ("c_theta", -0.1), ("c_delta", float("nan"))])
def test_bad_crane_params_raise_naming_the_field(field, value):
    kw = dict(m_T=50.0, m_p=200.0, l_p=1.0, k=1e5, g=9.81)
    kw[field] = value
    with pytest.raises(GantryError) as err:
        eom.CraneParams(**kw)
    assert err.value.field == field and field in str(err.value)


def test_other_bad_inputs_raise():
    with pytest.raises(GantryError, match="phi"):
        eom.check_swing_angles([0.1, math.radians(89.0)])
    eom.check_swing_angles(math.radians(60.0))
    with pytest.raises(GantryError, match="trolley"):
        eom.build_crane_model(None, trolley="teleport")
    model = eom.build_crane_model(eom.element_field())
    with pytest.raises(GantryError, match="field_params"):
        model.pack_params(P_STD, [0.0])
    with pytest.raises(GantryError, match="k"):
        model.pack_params(eom.CraneParams(50.0, 200.0, 1.0, math.inf))
    with pytest.raises(GantryError, match="M_s"):
        model.pack_support(M_s=np.ones((3, 3)))
    nonlinear = eom.SupportField("quadratic", 1, (), lambda x, s, p: (s[0] ** 2, 0, 0))
    with pytest.raises(GantryError, match="linear"):
        eom.build_crane_model(nonlinear)


def test_model_is_built_once():
    a = eom.build_crane_model(eom.element_field(), planar=True)
    b = eom.build_crane_model(eom.element_field(), planar=True)
    assert a is b and held_integrator(a.rk4_step, 10) is held_integrator(b.rk4_step, 10)
    assert a.crane_names == ("x_T", "theta", "delta") and a.n_q == 15
