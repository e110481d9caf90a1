"""The one explicit Runge-Kutta step of every simulator (symbolic, CasADi or NumPy).

The crane's equations are integrated by fixed-step explicit Runge-Kutta methods: classical
RK4 (the thesis' scheme, Sec. 4.5) everywhere, and the 8th-order Dormand-Prince solution for
the reduced plant's stiff frame modes. :func:`rk_step` builds one step from a right-hand
side that knows its stage (so inputs sampled at the stage times, or a support path moving
during the step, enter where the method evaluates them). It works on CasADi expressions
and on NumPy arrays alike.
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.linalg as sla

from .errors import GantryError, check_positive

__all__ = ["METHODS", "tableau", "rk_step", "RK4_STAGE_SAMPLE", "zoh", "held_integrator", "simulate_held"]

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


#: Multi-step Functions built by :func:`held_integrator`, per (step Function, n, substeps).
_HELD = {}
_HELD_LOCK = threading.Lock()


def _count(name, value):
    if not isinstance(value, (int, np.integer)) or value < 1:
        raise GantryError("must be a positive integer", field=name, value=value, expected="integer >= 1")
    return int(value)


def held_integrator(step, n_steps, substeps=1, opts=None):
    """A CasADi Function rolling ``n_steps`` samples of a one-step Function (``mapaccum``).

    The time loop stays inside CasADi: one call from Python integrates every sample
    (a call costs ~15 us, so a per-step loop in Python would dominate).

    Parameters
    ----------
    step : casadi.Function
        ``(x, u, p, ps, dt) -> x_next``: one step with ``u`` held, e.g.
        :attr:`gantryctl.eom.CraneModel.rk4_step`.
    n_steps : int
        Number of output samples.
    substeps : int, optional
        Steps per sample (each of length ``dt / substeps``); ``u`` is held over a sample.
    opts : dict, optional
        CasADi Function options (e.g. the model's JIT options).

    Returns
    -------
    casadi.Function
        ``(x0, U, p, ps, dt) -> X`` with ``U`` of shape ``n_u x n_steps`` (input held over
        sample k), ``dt`` the sample time [s] and ``X`` of shape ``n_x x n_steps`` (the
        states at ``t = dt, 2 dt, ..., n_steps dt``). Built once per ``(step, n_steps,
        substeps)`` and cached.
    """
    import casadi as ca

    n = _count("n_steps", n_steps)
    m = _count("substeps", substeps)
    key = (id(step), n, m, repr(sorted((opts or {}).items())))
    with _HELD_LOCK:
        hit = _HELD.get(key)
        if hit is not None and hit[0] is step:
            return hit[1]
        n_x, n_u, n_p, n_ps = (step.size1_in(i) for i in range(4))
        x = ca.SX.sym("x", n_x)
        u = ca.SX.sym("u", n_u)
        p = ca.SX.sym("p", n_p)
        ps = ca.SX.sym("ps", n_ps)
        dt = ca.SX.sym("dt")
        xk = x
        for _ in range(m):
            xk = step(xk, u, p, ps, dt / m)
        sample = ca.Function("sample", [x, u, p, ps, dt], [xk])
        acc = sample.mapaccum("acc", n)
        X0 = ca.MX.sym("x0", n_x)
        U = ca.MX.sym("U", n_u, n)
        P = ca.MX.sym("p", n_p)
        PS = ca.MX.sym("ps", n_ps)
        DT = ca.MX.sym("dt")
        X = acc(X0, U, ca.repmat(P, 1, n), ca.repmat(PS, 1, n), ca.repmat(DT, 1, n))
        fun = ca.Function(f"integrate_{n}x{m}", [X0, U, P, PS, DT], [X], ["x0", "U", "p", "ps", "dt"], ["X"],
                          dict(opts or {}))
        _HELD[key] = (step, fun)  # the step is kept alive, so its id stays unique
        return fun


def simulate_held(step, x0, U, p, ps, *, dt, substeps=1, chunk=1000):
    """Integrate a one-step Function with held inputs, in chunks inside CasADi.

    CasADi's construction time of a ``mapaccum`` grows with its length, so long runs call a
    cached :func:`held_integrator` of ``chunk`` samples repeatedly (one Python call per
    ``chunk`` samples).

    Parameters
    ----------
    step : casadi.Function
        ``(x, u, p, ps, dt) -> x_next``, e.g. :attr:`gantryctl.eom.CraneModel.rk4_step`.
    x0 : array_like
        Initial state, length ``n_x``.
    U : array_like
        Inputs, shape ``(n_u, N)``: sample k holds ``U[:, k]`` over ``[k dt, (k+1) dt)``.
    p, ps : array_like
        Parameter vectors of ``step`` (for the crane: ``pack_params`` and ``pack_support``).
    dt : float
        Sample time [s], > 0.
    substeps : int, optional
        Steps per sample.
    chunk : int, optional
        Samples per CasADi call.

    Returns
    -------
    numpy.ndarray
        States, shape ``(n_x, N + 1)``, column 0 is ``x0``.
    """
    dt = check_positive("dt", dt, unit="s")
    n_x, n_u = step.size1_in(0), step.size1_in(1)
    U = np.atleast_2d(np.asarray(U, dtype=float))
    if U.shape[0] != n_u:
        raise GantryError(f"inputs must have {n_u} rows", field="U", value=U.shape, expected=f"({n_u}, N)")
    x0 = np.asarray(x0, dtype=float).ravel()
    if x0.size != n_x:
        raise GantryError("wrong state length", field="x0", value=x0.size, expected=str(n_x))
    n_total = U.shape[1]
    chunk = _count("chunk", chunk)
    out = np.empty((n_x, n_total + 1))
    out[:, 0] = x0
    k = 0
    xk = x0
    while k < n_total:
        n = min(chunk, n_total - k)
        X = np.asarray(held_integrator(step, n, substeps)(xk, U[:, k:k + n], p, ps, dt))
        out[:, k + 1:k + 1 + n] = X
        xk = X[:, -1]
        k += n
    return out
