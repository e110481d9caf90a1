"""The one explicit Runge-Kutta step of every simulator (symbolic, CasADi or NumPy).

The crane's equations are integrated by fixed-step explicit Runge-Kutta methods: classical
RK4 (the thesis' scheme, Sec. 4.5) everywhere, and the 8th-order Dormand-Prince solution for
the reduced plant's stiff frame modes. :func:`rk_step` builds one step from a right-hand
side that knows its stage (so inputs sampled at the stage times, or a support path moving
during the step, enter where the method evaluates them). It works on CasADi expressions
and on NumPy arrays alike.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .errors import GantryError, check_positive

__all__ = ["METHODS", "tableau", "rk_step", "RK4_STAGE_SAMPLE", "zoh"]

#: Fixed-step methods.
METHODS = ("rk4", "dop853")

#: RK4 stage -> which of three samples (step start, midpoint, step end) it uses.
RK4_STAGE_SAMPLE = (0, 1, 1, 2)


def tableau(method):
    """Butcher tableau ``(A, b, c)`` of a fixed-step method.

    Parameters
    ----------
    method : {"rk4", "dop853"}
        Classical RK4 or the 8th-order solution of Dormand-Prince 8(5,3) (scipy's DOP853).

    Returns
    -------
    A : list of list of float
    b : list of float
    c : list of float
    """
    if method == "rk4":
        A = [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1.0, 0]]
        return A, [1 / 6, 1 / 3, 1 / 3, 1 / 6], [0, 0.5, 0.5, 1.0]
    if method == "dop853":
        from scipy.integrate._ivp import dop853_coefficients as dc

        s = dc.N_STAGES
        return dc.A[:s, :s].tolist(), dc.B.tolist(), dc.C[:s].tolist()
    raise GantryError("unknown integration method", field="method", value=method, expected=" or ".join(METHODS))


def rk_step(f, x, h, method="rk4", k1=None):
    """One explicit Runge-Kutta step ``x(t) -> x(t + h)``.

    Parameters
    ----------
    f : callable
        ``f(x_i, i) -> dx/dt`` at stage ``i`` (whose time is ``t + c_i h``, see
        :func:`tableau`).
    x : casadi.SX, casadi.MX or numpy.ndarray
        State at the step start.
    h : float or casadi symbol
        Step length [s].
    method : {"rk4", "dop853"}, optional
        The method.
    k1 : optional
        The first stage's derivative if already known.

    Returns
    -------
    Same type as ``x``.
    """
    A, b, _ = tableau(method)
    ks = [f(x, 0) if k1 is None else k1]
    for i in range(1, len(b)):
        xi = x
        for j in range(i):
            if A[i][j] != 0.0:
                xi = xi + (h * A[i][j]) * ks[j]
        ks.append(f(xi, i))
    return x + h * sum(bi * ki for bi, ki in zip(b, ks) if bi != 0.0)


def zoh(A, B, sample_time):
    """Zero-order-hold discretisation (exact for inputs held over each sample).

    One block matrix exponential, ``expm([[A, B], [0, 0]] Ts)``; the discretisation of every
    sampled-data design (LQR, Kalman filter, MPC).

    Parameters
    ----------
    A : array_like
        Continuous state matrix ``(n, n)`` [1/s].
    B : array_like
        Continuous input matrix ``(n, m)``.
    sample_time : float
        Sample time [s], > 0.

    Returns
    -------
    Ad, Bd : numpy.ndarray
        ``expm(A Ts)`` and ``int_0^Ts expm(A t) dt B``.
    """
    Ts = check_positive("sample_time", sample_time, unit="s")
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    E = sla.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * Ts)
    return E[:n, :n], E[:n, n:]
