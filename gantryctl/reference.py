"""The reduced plant's equations written independently in NumPy (verification only).

:func:`reference_rhs` shares nothing with the CasADi model of :mod:`gantryctl.reduce` but
the physics (Newton-d'Alembert instead of Lagrange, the NumPy shape functions of
:mod:`gantryctl.fe.element`), so it checks the compiled plant in ``tests/test_reduce.py``
and is the right-hand side of the ``scipy.integrate.solve_ivp`` baseline in the benchmarks.
"""

from __future__ import annotations

import math

import numpy as np

from .fe.element import shape_functions

__all__ = ["reference_rhs"]


# ----------------------------------------------------------------------------------------
# independent NumPy implementation (verification and the solve_ivp baseline)
# ----------------------------------------------------------------------------------------
def reference_rhs(plant, x, u3=None):
    """State derivative of the reduced plant written independently in NumPy.

    Newton-d'Alembert, not Lagrange: ``sum_m m J_m^T (J_m q_ddot + Jdot_m q_dot + g j) +
    (frame, cable, damping terms) = Q`` with ``J_m = d r_m / d q`` of the trolley and the
    payload, using the numpy shape functions of ``fe.element``. It shares nothing with
    the CasADi model but the physics, so it checks the compiled plant and serves as the
    ``scipy.integrate.solve_ivp`` baseline of the benchmark.

    Parameters
    ----------
    plant : ReducedPlant
        The plant (its basis, crane parameters and options).
    x : array_like
        State, length ``n_x``.
    u3 : array_like, optional
        eom's three inputs; zero if omitted.

    Returns
    -------
    numpy.ndarray
        ``x_dot``.
    """
    cr = plant.crane
    m_T, m_p, l_p, k, g = cr.m_T, cr.m_p, cr.l_p, cr.k, cr.g
    x = np.asarray(x, dtype=float)
    u = np.zeros(3) if u3 is None else np.asarray(u3, dtype=float)
    names = plant.crane_names
    nc, nq, n = plant.n_c, plant.n_q, plant.n_modes
    q, qd = x[:nq], x[nq:]
    x_T, th = q[0], q[1]
    ph = q[names.index("phi")] if "phi" in names else 0.0
    de = q[names.index("delta")] if "delta" in names else 0.0
    rho = l_p + de
    if n:
        b = plant.basis
        e, zeta, L = b.locate(x_T, extrapolate=True)
        Nn, dN, ddN = shape_functions(zeta[0], L[0])
        Pe = b.element_shapes(e[0])
        G, G1, G2 = Nn @ Pe, dN @ Pe, ddN @ Pe
        eta, etad = q[nc:], qd[nc:]
    else:
        G = G1 = G2 = np.zeros((3, 0))
        eta = etad = np.zeros(0)
    xd = qd[0]
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
    e_hat = np.array([st * cp, -ct * cp, -sp])
    e_t = np.array([ct * cp, st * cp, 0.0])
    e_p = np.array([-st * sp, ct * sp, -cp])
    e_tt = np.array([-st * cp, ct * cp, 0.0])
    e_tp = np.array([-ct * sp, -st * sp, 0.0])
    e_pp = np.array([-st * cp, ct * cp, sp])
    JT = np.zeros((3, nq))
    JT[:, 0] = np.array([1.0, 0.0, 0.0]) + G1 @ eta
    JT[:, nc:] = G
    aT = G2 @ eta * xd**2 + 2.0 * (G1 @ etad) * xd
    Jp = JT.copy()
    Jp[:, 1] += rho * e_t
    thd = qd[1]
    phd = qd[names.index("phi")] if "phi" in names else 0.0
    ded = qd[names.index("delta")] if "delta" in names else 0.0
    if "phi" in names:
        Jp[:, names.index("phi")] += rho * e_p
    if "delta" in names:
        Jp[:, names.index("delta")] += e_hat
    ap = aT + rho * (e_tt * thd**2 + 2.0 * e_tp * thd * phd + e_pp * phd**2) + 2.0 * ded * (e_t * thd + e_p * phd)
    gj = np.array([0.0, g, 0.0])
    M = m_T * JT.T @ JT + m_p * Jp.T @ Jp
    rhs = -m_T * JT.T @ (aT + gj) - m_p * Jp.T @ (ap + gj)
    # generalized forces of the inputs (virtual work f_x dx_T + f_z dz_T - f_h d delta)
    accel = plant.trolley == "acceleration"
    if not accel:
        rhs[0] += u[0]
    rhs += JT[2] * u[1]
    if "delta" in names:
        i = names.index("delta")
        rhs[i] += -u[2] - k * de - cr.c_delta * ded
    rhs[1] -= cr.c_theta * thd
    if "phi" in names:
        rhs[names.index("phi")] -= cr.c_phi * phd
    if n:
        M[nc:, nc:] += np.eye(n)
        rhs[nc:] -= plant.basis.damping * etad + plant.basis.omega**2 * eta
    qdd = np.empty(nq)
    if accel:
        qdd[0] = u[0]
        r = slice(1, nq)
        qdd[1:] = np.linalg.solve(M[r, r], rhs[1:] - M[1:, 0] * u[0])
    else:
        qdd[:] = np.linalg.solve(M, rhs)
    return np.concatenate([qd, qdd])
