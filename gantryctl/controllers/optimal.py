"""Time-optimal rest-to-rest transfers: the lower bound on the transfer time of a crane.

The minimum time ``T_min`` [s] to move the trolley a distance ``D`` [m] from rest to rest
with zero residual swing (and zero residual frame vibration on a flexible frame) under
the drive limits ``|x_T''| <= a_max`` [m/s^2] and optionally ``|x_T'| <= v_max`` [m/s] is
the benchmark every feedforward and feedback controller is measured against.

Method (direct multiple shooting with a free final time, CasADi + IPOPT):

1. *Uniform grid.* ``N`` intervals of length ``T / N``, the control held on each, the
   state integrated over each interval by ``substeps`` RK4 steps of the plant's CasADi
   right-hand side; minimise ``T`` subject to continuity, the initial and final rest
   states and the bounds. A piecewise-constant control on a uniform grid cannot switch
   between grid points, so this ``T_N`` is an upper bound that converges like ``1/N^2``.
2. *Refinement (acceleration input).* The optimum is bang-bang (on the bounds, or
   coasting at ``v_max``). The arcs of step 1 (value ``+a_max``, ``-a_max`` or ``0``)
   become phases with free durations and the control fixed on each phase; minimising the
   sum of the durations puts the switches exactly where they belong (a switching-time
   optimisation). ``T_min`` is then exact up to the RK4 error and the solver tolerance.

Models: the rigid crane with acceleration input, ``theta'' = -(g sin(theta) + a cos(theta))
/ l_p`` (or its linearisation ``theta'' = -(g theta + a) / l_p``), and any
:class:`~gantryctl.reduce.ReducedPlant` (rigid or on the modally reduced frame, with
acceleration or force input; with a force input ``|x_T''| <= a_max`` is a path
constraint at the grid points and the refinement is skipped).

Independent check (:func:`bang_bang_reference`): for the linearised pendulum the
time-optimal rest-to-rest zero-residual-swing control is bang-bang with three switches,
antisymmetric about ``T/2``: ``+a`` on ``[0, t_1)``, ``-a`` on ``[t_1, T/2)``, ``+a`` on
``[T/2, T - t_1)``, ``-a`` on ``[T - t_1, T]``. With ``h = T/2`` and ``tau = h - t_1``, the
zero-residual-swing condition (``int a(t) exp(i omega t) dt = 0``, ``omega = sqrt(g/l_p)``;
the real part vanishes by the antisymmetry) and the distance give

``1 - 2 cos(omega tau) + cos(omega h) = 0`` and ``D = a_max (h^2 - 2 tau^2)``,

solved for the smallest ``h >= sqrt(D / a_max)`` (docs/control_mpc.md derives them).
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from ..errors import GantryError, check_positive

__all__ = [
    "TimeOptimalResult",
    "BangBang",
    "pendulum_rhs",
    "bang_bang_reference",
    "time_optimal_rigid",
    "time_optimal_plant",
    "thesis_time_optimal",
    "ReferenceTrajectory",
]

_IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-11,
          "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 1000}


@dataclasses.dataclass(frozen=True, eq=False)
class TimeOptimalResult:
    """A time-optimal rest-to-rest transfer.

    Parameters
    ----------
    T_min : float
        Minimum transfer time [s].
    time : numpy.ndarray
        Grid points ``(n + 1,)`` [s], from 0 to ``T_min``.
    control : numpy.ndarray
        The optimal input held on ``[time[k], time[k + 1])``, ``(n,)``: the trolley
        acceleration [m/s^2] (acceleration input) or the drive force [N] (force input).
    acceleration : numpy.ndarray
        Trolley acceleration at the start of each interval ``(n,)`` [m/s^2] (equal to
        ``control`` for an acceleration input).
    states : numpy.ndarray
        States at the grid points ``(n + 1, n_x)`` (SI units of ``state_names``).
    state_names : tuple of str
        Names of the state columns.
    switch_times : numpy.ndarray
        Times where the control changes by more than half its bound [s].
    T_uniform : float
        The uniform-grid bound of step 1 [s] (``>= T_min``).
    n_intervals : int
        Intervals of the uniform grid.
    refined : bool
        Whether the switching-time refinement was applied.
    model : str
        Which model (``"pendulum"``, ``"linear pendulum"`` or the plant's description).
    distance : float
        Transfer distance [m].
    a_max : float
        Acceleration bound [m/s^2].
    v_max : float or None
        Velocity bound [m/s].
    """

    T_min: float
    time: np.ndarray
    control: np.ndarray
    acceleration: np.ndarray
    states: np.ndarray
    state_names: tuple
    switch_times: np.ndarray
    T_uniform: float
    n_intervals: int
    refined: bool
    model: str
    distance: float
    a_max: float
    v_max: float | None

    def state(self, name):
        """One state column by name.

        Parameters
        ----------
        name : str
            A name from ``state_names``.

        Returns
        -------
        numpy.ndarray
        """
        if name not in self.state_names:
            raise GantryError("unknown state", field="name", value=name, expected="one of " + ", ".join(self.state_names))
        return self.states[:, self.state_names.index(name)]


@dataclasses.dataclass(frozen=True)
class BangBang:
    """The analytic time-optimal three-switch bang-bang transfer of the linear pendulum.

    Parameters
    ----------
    T : float
        Transfer time [s].
    switch_times : tuple of float
        ``(t_1, T/2, T - t_1)`` [s].
    signs : tuple of int
        Sign of the acceleration on the four arcs, ``(+1, -1, +1, -1)``.
    a_max : float
        Acceleration magnitude [m/s^2].
    omega : float
        Pendulum frequency ``sqrt(g / l_p)`` [rad/s].
    """

    T: float
    switch_times: tuple
    signs: tuple
    a_max: float
    omega: float

    def acceleration(self, t):
        """The acceleration profile [m/s^2] at times ``t`` [s] (zero outside ``[0, T]``).

        Parameters
        ----------
        t : array_like
            Times [s].

        Returns
        -------
        numpy.ndarray
        """
        t = np.asarray(t, dtype=float)
        edges = np.r_[0.0, self.switch_times, self.T]
        k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(self.signs) - 1)
        out = self.a_max * np.asarray(self.signs, dtype=float)[k]
        return np.where((t >= 0.0) & (t <= self.T), out, 0.0)


# ----------------------------------------------------------------------------------------
# models
# ----------------------------------------------------------------------------------------
def pendulum_rhs(l_p, g=9.81, *, linear=False):
    """Rigid crane with acceleration input: ``x = (x_T, theta, x_T_dot, theta_dot)``.

    Parameters
    ----------
    l_p : float
        Pendulum length [m].
    g : float, optional
        Gravitational acceleration [m/s^2].
    linear : bool, optional
        The linearisation ``theta'' = -(g theta + a) / l_p`` instead of
        ``theta'' = -(g sin(theta) + a cos(theta)) / l_p``.

    Returns
    -------
    casadi.Function
        ``(x, a) -> xdot``, ``a`` the trolley acceleration [m/s^2].
    """
    l_p = check_positive("l_p", l_p, unit="m")
    g = check_positive("g", g, unit="m/s^2")
    x = ca.SX.sym("x", 4)
    a = ca.SX.sym("a")
    th = x[1]
    if linear:
        thdd = -(g * th + a) / l_p
    else:
        thdd = -(g * ca.sin(th) + a * ca.cos(th)) / l_p
    return ca.Function("pendulum", [x, a], [ca.vertcat(x[2], x[3], a, thdd)], ["x", "a"], ["xdot"])


def bang_bang_reference(distance, a_max, omega):
    """Switching times of the time-optimal transfer of the linear pendulum (analytic).

    Solves ``1 - 2 cos(omega tau) + cos(omega h) = 0`` with
    ``tau = sqrt((h^2 - D / a_max) / 2)`` for the smallest ``h >= sqrt(D / a_max)`` (a
    scan for the first sign change, then Brent's method to round-off).

    Parameters
    ----------
    distance : float
        Transfer distance ``D`` [m], > 0.
    a_max : float
        Acceleration bound [m/s^2], > 0.
    omega : float
        Pendulum frequency ``sqrt(g / l_p)`` [rad/s], > 0.

    Returns
    -------
    BangBang
    """
    from scipy.optimize import brentq

    D = check_positive("distance", distance, unit="m")
    a = check_positive("a_max", a_max, unit="m/s^2")
    w = check_positive("omega", omega, unit="rad/s")
    h0 = math.sqrt(D / a)

    def tau(h):
        return math.sqrt(max(h * h - h0 * h0, 0.0) / 2.0)

    def res(h):
        return 1.0 - 2.0 * math.cos(w * tau(h)) + math.cos(w * h)

    if abs(res(h0)) < 1e-14:  # the plain bang-bang already leaves no swing
        return BangBang(2 * h0, (h0, h0, h0), (1, -1, 1, -1), a, w)
    step = 0.01 * 2 * math.pi / w
    lo, flo = h0, res(h0)
    for _ in range(100000):
        hi = lo + step
        fhi = res(hi)
        if flo * fhi <= 0.0:
            break
        lo, flo = hi, fhi
    else:  # pragma: no cover - res changes sign within a swing period
        raise GantryError("no bang-bang solution found", field="distance", value=D)
    h = brentq(res, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    t1 = h - tau(h)
    return BangBang(2 * h, (t1, h, 2 * h - t1), (1, -1, 1, -1), a, w)


# ----------------------------------------------------------------------------------------
# the direct method
# ----------------------------------------------------------------------------------------
def _rk4_step(rhs, nx, nu, substeps):
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    dt = ca.SX.sym("dt")
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = rhs(xk, u)
        k2 = rhs(xk + h / 2 * k1, u)
        k3 = rhs(xk + h / 2 * k2, u)
        k4 = rhs(xk + h * k3, u)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4", [x, u, dt], [xk])


class _Problem:
    """What the transcriptions need: dynamics, end states, bounds (one input on x_T)."""

    def __init__(self, rhs, nx, x_start, x_end, *, u_max, v_index, v_max, acc=None, a_max=None, scale=None,
                 names=(), model=""):
        self.rhs, self.nx = rhs, nx
        self.x_start, self.x_end = np.asarray(x_start, float), np.asarray(x_end, float)
        self.u_max, self.v_index, self.v_max = u_max, v_index, v_max
        self.acc, self.a_max = acc, a_max  # acc: (x, u) -> x_T'' for a force input (path constraint)
        self.scale = np.ones(nx) if scale is None else np.asarray(scale, float)
        self.names, self.model = tuple(names), model

    def x_bounds(self):
        lb, ub = -np.inf * np.ones(self.nx), np.inf * np.ones(self.nx)
        if self.v_max is not None:
            lb[self.v_index], ub[self.v_index] = -self.v_max, self.v_max
        return lb, ub


def _guess_time(D, a, v_max):
    if v_max is not None and v_max * v_max / a < D:
        return D / v_max + v_max / a
    return 2.0 * math.sqrt(D / a)


def _solve_uniform(pb, N, substeps, T_guess, D):
    step = _rk4_step(pb.rhs, pb.nx, 1, substeps).map(N)
    nx = pb.nx
    S = pb.scale
    T = ca.MX.sym("T")
    U = ca.MX.sym("U", 1, N)
    Z = ca.MX.sym("Z", nx, N + 1)  # scaled states X = diag(S) Z
    X = ca.mtimes(ca.diag(ca.DM(S)), Z)
    Xn = step(X[:, :N], U, ca.repmat(T / N, 1, N))
    g = [ca.vec(ca.mtimes(ca.diag(ca.DM(1.0 / S)), Xn - X[:, 1:]))]
    lbg, ubg = [np.zeros(nx * N)], [np.zeros(nx * N)]
    if pb.acc is not None:
        accs = pb.acc.map(N)(X[:, :N], U)
        g.append(ca.vec(accs))
        lbg.append(-pb.a_max * np.ones(N))
        ubg.append(pb.a_max * np.ones(N))
    w = ca.vertcat(T, ca.vec(U), ca.vec(Z))
    xlb, xub = pb.x_bounds()
    lbz = np.tile(xlb / S, (N + 1, 1))
    ubz = np.tile(xub / S, (N + 1, 1))
    lbz[0] = ubz[0] = pb.x_start / S
    lbz[-1] = ubz[-1] = pb.x_end / S
    lbw = np.r_[1e-3 * T_guess, -pb.u_max * np.ones(N), lbz.ravel()]
    ubw = np.r_[20.0 * T_guess + 10.0, pb.u_max * np.ones(N), ubz.ravel()]
    # initial guess: the trolley on a bang-bang parabola, the rest interpolated
    s = np.linspace(0.0, 1.0, N + 1)
    Xg = pb.x_start[None, :] + s[:, None] * (pb.x_end - pb.x_start)[None, :]
    prof = np.where(s < 0.5, 2 * s * s, 1 - 2 * (1 - s) ** 2)
    Xg[:, 0] = pb.x_start[0] + D * prof
    if pb.v_index is not None:
        Xg[:, pb.v_index] = D / T_guess * 4 * np.minimum(s, 1 - s)
    Ug = np.where(np.arange(N) < N / 2, 0.9, -0.9) * pb.u_max
    w0 = np.r_[T_guess, Ug, (Xg / S).ravel()]
    solver = ca.nlpsol("to_uniform", "ipopt", {"x": w, "f": T, "g": ca.vertcat(*g)}, _IPOPT)
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    st = solver.stats()
    if not st["success"]:
        raise GantryError(f"the time-optimal problem did not converge ({st['return_status']})",
                          field="time_optimal", value=st["return_status"],
                          expected="a feasible transfer (check the bounds, the distance and n_intervals)")
    wv = np.asarray(sol["x"]).ravel()
    Topt = float(wv[0])
    Uo = wv[1:1 + N]
    Xo = wv[1 + N:].reshape(N + 1, nx) * S
    return Topt, Uo, Xo


def _arcs(U, a_max, h):
    """Arcs (value in {-1, 0, 1}, duration guess) from a uniform-grid control."""
    arcs = []

    def add(c, d):
        if d <= 0.0:
            return
        if arcs and arcs[-1][0] == c:
            arcs[-1][1] += d
        else:
            arcs.append([c, d])

    v = np.asarray(U) / a_max
    cls = [int(round(x)) if abs(x - round(x)) < 0.02 else None for x in v]
    for k, (x, c) in enumerate(zip(v, cls)):
        if c is not None:
            add(c, h)
            continue
        p = arcs[-1][0] if arcs else (1 if x > 0 else -1)
        q = next((cc for cc in cls[k + 1:] if cc is not None), -p if p else (1 if x < 0 else -1))
        if p != q:
            al = min(max((x - q) / (p - q), 0.0), 1.0)
            add(p, al * h)
            add(q, (1 - al) * h)
        else:
            opp = -p if p else (1 if x > 0 else -1)
            be = min(max((p - x) / (p - opp), 0.0), 1.0)
            add(p, (1 - be) * h / 2)
            add(opp, be * h)
            add(p, (1 - be) * h / 2)
    return [(c, d) for c, d in arcs]


def _solve_phases(pb, arcs, M, substeps, t_uni, X_uni):
    """Switching-time optimisation: the control fixed on each arc, the durations free."""
    P = len(arcs)
    nx = pb.nx
    S = pb.scale
    step = _rk4_step(pb.rhs, nx, 1, substeps).map(P * M)
    tau = ca.MX.sym("tau", P)
    Z = ca.MX.sym("Z", nx, P * M + 1)
    X = ca.mtimes(ca.diag(ca.DM(S)), Z)
    uval = np.repeat([c * pb.u_max for c, _ in arcs], M)[None, :]
    dts = ca.repmat(tau.T / M, M, 1)
    dts = ca.reshape(dts, 1, P * M)
    Xn = step(X[:, :-1], ca.DM(uval), dts)
    g = ca.vec(ca.mtimes(ca.diag(ca.DM(1.0 / S)), Xn - X[:, 1:]))
    xlb, xub = pb.x_bounds()
    lbz = np.tile(xlb / S, (P * M + 1, 1))
    ubz = np.tile(xub / S, (P * M + 1, 1))
    lbz[0] = ubz[0] = pb.x_start / S
    lbz[-1] = ubz[-1] = pb.x_end / S
    # initial guess: the uniform solution interpolated at the arc nodes
    durs = np.array([d for _, d in arcs])
    tg = np.r_[0.0, np.cumsum(np.repeat(durs / M, M))]
    tg *= t_uni[-1] / tg[-1]
    Xg = np.column_stack([np.interp(tg, t_uni, X_uni[:, i]) for i in range(nx)])
    w = ca.vertcat(tau, ca.vec(Z))
    solver = ca.nlpsol("to_phases", "ipopt", {"x": w, "f": ca.sum1(tau), "g": g}, _IPOPT)
    sol = solver(x0=np.r_[durs, (Xg / S).ravel()], lbx=np.r_[np.zeros(P), lbz.ravel()],
                 ubx=np.r_[np.full(P, np.inf), ubz.ravel()], lbg=0.0, ubg=0.0)
    if not solver.stats()["success"]:
        return None
    wv = np.asarray(sol["x"]).ravel()
    durs = wv[:P]
    Xo = wv[P:].reshape(P * M + 1, nx) * S
    t = np.r_[0.0, np.cumsum(np.repeat(durs / M, M))]
    return float(durs.sum()), t, uval.ravel(), Xo


def _switches(t, u, u_max):
    jumps = np.nonzero(np.abs(np.diff(u)) > 0.5 * u_max)[0]
    return t[jumps + 1].copy()


def _solve(pb, D, a_max, v_max, n_intervals, substeps, refine, phase_nodes):
    N = int(n_intervals)
    if N < 4:
        raise GantryError("too few intervals", field="n_intervals", value=n_intervals, expected=">= 4")
    # the free final time makes the problem nonconvex: start from three guesses, keep the best
    best, err = None, None
    for fac in (1.15, 1.0, 1.4):
        try:
            cand = _solve_uniform(pb, N, substeps, fac * _guess_time(D, a_max, v_max), D)
        except GantryError as exc:
            err = exc
            continue
        if best is None or cand[0] < best[0] - 1e-12:
            best = cand
    if best is None:
        raise err
    TN, U, X = best
    t = np.linspace(0.0, TN, N + 1)
    refined = False
    T_min, u_out, X_out, t_out = TN, U, X, t
    if refine and pb.acc is None:
        arcs = _arcs(U, pb.u_max, TN / N)
        M = max(int(phase_nodes), int(math.ceil(max(d for _, d in arcs) / 0.04)))
        res = _solve_phases(pb, arcs, M, substeps, t, X)
        if res is not None and res[0] <= TN + 1e-9:
            T_min, t_out, u_out, X_out = res
            refined = True
    if pb.acc is None:
        acc = np.asarray(u_out, float).copy()
    else:
        acc = np.asarray(pb.acc.map(len(u_out))(X_out[:-1].T, np.asarray(u_out)[None, :])).ravel()
    return TimeOptimalResult(float(T_min), t_out, np.asarray(u_out, float), acc, X_out, pb.names,
                             _switches(t_out, np.asarray(u_out), pb.u_max), float(TN), N, refined, pb.model,
                             D, a_max, v_max)


def _check_limits(distance, a_max, v_max):
    D = check_positive("distance", distance, unit="m")
    a = check_positive("a_max", a_max, unit="m/s^2")
    v = None if v_max is None else check_positive("v_max", v_max, unit="m/s")
    return D, a, v


def time_optimal_rigid(distance, a_max, *, l_p=1.0, g=9.81, v_max=None, linear=False, n_intervals=60,
                       substeps=4, refine=True, phase_nodes=16):
    """Minimum-time rest-to-rest transfer of the rigid crane with acceleration input.

    Parameters
    ----------
    distance : float
        Transfer distance [m], > 0 (from ``x_T = 0``).
    a_max : float
        Bound on ``|x_T''|`` [m/s^2], > 0.
    l_p : float, optional
        Pendulum length [m]. With an acceleration input the masses do not enter.
    g : float, optional
        Gravitational acceleration [m/s^2].
    v_max : float, optional
        Bound on ``|x_T'|`` [m/s]; none by default.
    linear : bool, optional
        Use the linearised pendulum (the model of :func:`bang_bang_reference`).
    n_intervals : int, optional
        Intervals of the uniform grid (step 1).
    substeps : int, optional
        RK4 steps per interval.
    refine : bool, optional
        Apply the switching-time refinement (step 2).
    phase_nodes : int, optional
        Shooting nodes per arc in the refinement.

    Returns
    -------
    TimeOptimalResult
        States ``(x_T, theta, x_T_dot, theta_dot)``.

    Raises
    ------
    GantryError
        For a bound or distance out of range, or a problem IPOPT cannot solve.
    """
    D, a, v = _check_limits(distance, a_max, v_max)
    rhs = pendulum_rhs(l_p, g, linear=linear)
    pb = _Problem(rhs, 4, np.zeros(4), np.array([D, 0.0, 0.0, 0.0]), u_max=a, v_index=2, v_max=v,
                  scale=np.array([max(D, 1.0), 0.1, 1.0, 0.3]), names=("x_T", "theta", "x_T_dot", "theta_dot"),
                  model="linear pendulum" if linear else "pendulum")
    return _solve(pb, D, a, v, n_intervals, substeps, refine, phase_nodes)


def time_optimal_plant(plant, distance, a_max, *, s0, v_max=None, f_max=None, linear=False, n_intervals=80,
                       substeps=None, refine=None, phase_nodes=16, theta0=0.0, theta_dot0=0.0):
    """Minimum-time rest-to-rest transfer of a reduced plant (rigid or flexible frame).

    The transfer starts and ends at the static equilibria
    (:func:`~gantryctl.linearize.static_equilibrium`) at ``s0`` and ``s0 + distance``:
    no residual swing, no residual frame vibration, the frame at its static deflection.

    Parameters
    ----------
    plant : ReducedPlant
        The plant; ``trolley="acceleration"`` (input ``a_x``) or ``"force"`` (input
        ``f_x``, then ``f_max`` is required).
    distance : float
        Transfer distance [m], > 0.
    a_max : float
        Bound on ``|x_T''|`` [m/s^2] (the input bound, or a path constraint at the grid
        points for a force input).
    s0 : float
        Start position of the trolley [m].
    v_max : float, optional
        Bound on ``|x_T'|`` [m/s].
    f_max : float, optional
        Bound on the drive force [N] (force input only).
    linear : bool, optional
        Use the plant's exact linearization (:func:`~gantryctl.linearize.linearize`) about
        the static equilibrium at the midpoint ``s0 + distance / 2``, with the end states
        on its line of equilibria. Seconds instead of a minute or more: IPOPT's exact
        Hessian of the nonlinear flexible plant through RK4 is expensive (about 60 s for one
        mode and 30 intervals on two shared cores).
    n_intervals : int, optional
        Intervals of the uniform grid.
    substeps : int, optional
        RK4 steps per interval; default: steps no longer than ``1.2 / omega_max`` for the
        fastest frequency of the plant (the RK4 error stays below ~1e-4 per period).
    refine : bool, optional
        Switching-time refinement; default only for a rigid frame with acceleration input
        (a flexible frame's optimum switches many times, the uniform grid then gives the
        bound ``T_uniform``).
    phase_nodes : int, optional
        Shooting nodes per arc in the refinement.
    theta0 : float, optional
        Initial in-plane swing angle [rad] (the chapter 6 benchmark starts with 5 deg):
        the transfer starts from the static equilibrium at ``s0`` with this swing added
        (trolley at rest) and must still end at rest with no swing. Finite, ``|theta0| <
        pi / 2``.
    theta_dot0 : float, optional
        Initial swing rate [rad/s] (finite).

    Returns
    -------
    TimeOptimalResult

    Raises
    ------
    GantryError
        For bad bounds, a force input without ``f_max``, a target off the beam, an
        initial swing out of range, or a problem IPOPT cannot solve.
    """
    from ..linearize import static_equilibrium
    from ..reduce import ReducedPlant

    if not isinstance(plant, ReducedPlant):
        raise GantryError("must be a ReducedPlant", field="plant", value=type(plant).__name__,
                          expected="gantryctl.reduce.ReducedPlant")
    D, a, v = _check_limits(distance, a_max, v_max)
    force = plant.trolley == "force"
    u_max = _input_bound(force, a, f_max)
    swing0 = _initial_swing(plant, theta0, theta_dot0)
    op0 = static_equilibrium(plant, s0)
    op1 = static_equilibrium(plant, float(s0) + D)
    x = ca.SX.sym("x", plant.n_x)
    u = ca.SX.sym("u")
    if linear:
        op0, op1, xdot = _linearized_rhs(plant, op0, op1, float(s0) + D / 2, x, u)
    else:
        u3 = ca.vertcat(u + (op0.u[0] if force else 0.0), 0, 0)
        xdot = plant.core.rhs(x, u3, ca.DM(plant.p))
    rhs = ca.Function("plant_rhs", [x, u], [xdot])
    acc = ca.Function("acc", [x, u], [xdot[plant.n_q]]) if force else None
    if substeps is None:
        # RK4 steps no longer than 1.2 / omega_max over the guessed interval length
        w = plant.fastest_frequency(op0.x)
        h = _guess_time(D, a, v) * 1.15 / int(n_intervals)
        substeps = max(1, int(math.ceil(h * w / 1.2)))
    if refine is None:
        refine = plant.basis is None and not force
    x_start = np.array(op0.x, dtype=float)
    if any(swing0):
        it = plant.crane_names.index("theta")
        x_start[it] += swing0[0]
        x_start[plant.n_q + it] += swing0[1]
    pb = _Problem(rhs, plant.n_x, x_start, op1.x, u_max=u_max, v_index=plant.n_q, v_max=v, acc=acc, a_max=a,
                  scale=_plant_scale(plant, op0, op1, D), names=plant.state_names,
                  model=f"ReducedPlant({plant.n_modes} modes, {plant.trolley}{', linearized' if linear else ''})")
    return _solve(pb, D, a, v, n_intervals, substeps, refine, phase_nodes)


# -- the steps of time_optimal_plant -------------------------------------------------------
def _input_bound(force, a, f_max):
    """The bound on the plant input: ``f_max`` [N] for a force input, else ``a`` [m/s^2].

    Parameters
    ----------
    force : bool
        The plant's input is the drive force.
    a : float
        Acceleration bound [m/s^2].
    f_max : float or None
        Force bound [N] (required with, refused without a force input).

    Returns
    -------
    float
    """
    if force:
        if f_max is None:
            raise GantryError("a force input needs a force bound", field="f_max", value=None, expected="> 0 N")
        return check_positive("f_max", f_max, unit="N")
    if f_max is not None:
        raise GantryError("f_max applies to a force input only", field="f_max", value=f_max,
                          expected="None with trolley='acceleration'")
    return a


def _initial_swing(plant, theta0, theta_dot0):
    """The initial swing ``[theta0, theta_dot0]`` [rad, rad/s], checked against the plant.

    Parameters
    ----------
    plant : ReducedPlant
        The plant (a non-zero swing needs its ``theta``).
    theta0 : float
        Swing angle [rad], ``|theta0| < pi / 2``.
    theta_dot0 : float
        Swing rate [rad/s], finite.

    Returns
    -------
    list of float
    """
    swing0 = []
    for nm, val, lim in (("theta0", theta0, math.pi / 2), ("theta_dot0", theta_dot0, math.inf)):
        try:
            fv = float(val)
        except (TypeError, ValueError):
            raise GantryError("must be a number", field=nm, value=val, expected="a finite number") from None
        if not math.isfinite(fv) or abs(fv) >= lim:
            raise GantryError("out of range", field=nm, value=val,
                              expected="|theta0| < pi/2 rad" if nm == "theta0" else "a finite rate [rad/s]")
        swing0.append(fv)
    if any(swing0) and "theta" not in plant.crane_names:
        raise GantryError("the plant has no swing angle", field="theta0", value=theta0, expected="0")
    return swing0


def _linearized_rhs(plant, op0, op1, s_mid, x, u):
    """The plant linearized at the equilibrium at ``s_mid``, with end states on its line of equilibria.

    The exact linearization does not hold the nonlinear equilibria ``op0``, ``op1`` at
    rest; its own equilibria at the same trolley positions do, so the transfer is posed
    between those.

    Parameters
    ----------
    plant : ReducedPlant
        The plant.
    op0, op1 : OperatingPoint
        Static equilibria at the start and the end.
    s_mid : float
        Trolley position of the linearization [m].
    x, u : casadi.SX
        State and input symbols.

    Returns
    -------
    tuple
        ``(op0, op1, xdot)``: the end points moved onto the linear model's equilibria
        (``op0.u`` the holding input at the start) and its right-hand side.
    """
    from ..linearize import linearize, static_equilibrium

    nx, force = plant.n_x, plant.trolley == "force"
    opm = static_equilibrium(plant, s_mid)
    sysm = linearize(plant.with_outputs(inputs=plant.input_names[:1]), opm.s)
    A, B = np.asarray(sysm.A), np.asarray(sysm.B)[:, :1]
    # the line of equilibria of the linear model: A dx + B du = 0 with dx_T = ds
    Ms = np.zeros((nx + 1, nx + 1))
    Ms[:nx, :nx], Ms[:nx, nx:] = A, B
    Ms[nx, 0] = 1.0
    eq = np.linalg.lstsq(Ms, np.r_[np.zeros(nx), 1.0], rcond=None)[0]
    u_mid = opm.u[0] if force else 0.0
    ends = [opm.x + eq[:nx] * (op.s - opm.s) for op in (op0, op1)]
    op0 = dataclasses.replace(op0, x=ends[0], u=np.r_[u_mid + eq[nx] * (op0.s - opm.s), 0.0, 0.0])
    op1 = dataclasses.replace(op1, x=ends[1])
    xdot = ca.mtimes(ca.DM(A), x - ca.DM(opm.x)) + ca.DM(B) * (u + op0.u[0] - u_mid if force else u)
    return op0, op1, xdot


def _plant_scale(plant, op0, op1, D):
    """Typical magnitude of every state over the transfer: the NLP variables are divided by it.

    Parameters
    ----------
    plant : ReducedPlant
        The plant.
    op0, op1 : OperatingPoint
        Start and end equilibria.
    D : float
        Transfer distance [m].

    Returns
    -------
    numpy.ndarray
        One positive scale per state (modal coordinates by their static values, rates by
        the value times the mode's or the swing's frequency).
    """
    nq, nc = plant.n_q, plant.n_c
    scale = np.ones(plant.n_x)
    scale[0] = max(D, 1.0)
    for j in range(plant.n_modes):
        sj = max(abs(op0.x[nc + j]), abs(op1.x[nc + j]), 1e-6)
        scale[nc + j] = sj
        scale[nq + nc + j] = sj * float(plant.basis.omega[j])
    for nm, sc in (("theta", 0.1), ("phi", 0.1)):
        if nm in plant.crane_names:
            i = plant.crane_names.index(nm)
            scale[i] = sc
            scale[nq + i] = sc * math.sqrt(plant.crane.g / plant.crane.l_p)
    if "delta" in plant.crane_names:
        i = plant.crane_names.index("delta")
        scale[i] = max(abs(op0.x[i]), 1e-6)
        scale[nq + i] = scale[i] * math.sqrt(plant.crane.k / plant.crane.m_p)
    return scale


def thesis_time_optimal(*, v_max=None, n_intervals=80):
    """The thesis' full transfer: 12 m, rigid crane, ``|x_T''| <= 1 m/s^2``.

    Chapter 6 crane (``m_p = 200 kg``, ``m_T = 50 kg``, ``l_p = 1 m``, rigid cable, planar
    swing) on the rigid frame, acceleration input, the nonlinear pendulum from eom
    (:class:`~gantryctl.reduce.ReducedPlant` with ``basis=None``), from ``x_T = 0``.

    Parameters
    ----------
    v_max : float, optional
        Bound on ``|x_T'|`` [m/s]; none by default.
    n_intervals : int, optional
        Intervals of the uniform grid.

    Returns
    -------
    TimeOptimalResult
    """
    from ..linearize import load_crane_params
    from ..reduce import ReducedPlant

    crane = load_crane_params(variant="chapter6")
    plant = ReducedPlant(None, crane, planar=True, rigid_cable=True, trolley="acceleration")
    return time_optimal_plant(plant, 12.0, 1.0, s0=0.0, v_max=v_max, n_intervals=n_intervals)


# ----------------------------------------------------------------------------------------
# the time-optimal transfer as a reference for feedback controllers
# ----------------------------------------------------------------------------------------
class ReferenceTrajectory:
    """A rigid-crane state reference and its acceleration feedforward, e.g. a time-optimal transfer.

    The acceleration ``a(t)`` is piecewise constant on ``breaks`` (zero after the last
    one); the states ``(x_T, theta, x_T_dot, theta_dot)`` are the nonlinear pendulum
    ``theta'' = -(g sin(theta) + a cos(theta)) / l`` driven by it from ``x0``, integrated
    per piece with SciPy's DOP853 to ``rtol = 1e-11`` and tabulated every ``1 ms`` with
    the derivatives (cubic Hermite interpolation between: error ``O(h^4)``, below 1e-9 for
    the benchmark's swings, except in the one 1 ms cell holding a switch, where the
    interpolated rates are off by ``O(jump h)``, below 5e-4 m/s for a 2 m/s^2 jump). Before 0 and after the end the first and last states are held.

    Parameters
    ----------
    breaks : array_like
        Piece start times ``(n + 1,)`` [s], increasing, from 0; the last is the end.
    values : array_like
        Acceleration on each piece ``(n,)`` [m/s^2].
    x0 : array_like
        Initial state ``(x_T [m], theta [rad], x_T_dot [m/s], theta_dot [rad/s])``.
    l : float
        Pendulum length [m] (> 0), e.g. ``l_p + m_p g / k`` for the statically
        stretched cable.
    g : float, optional
        Gravitational acceleration [m/s^2].
    t_end : float, optional
        Tabulate up to this time [s] (default the last break).

    Attributes
    ----------
    state_names : tuple of str
        ``("x_T", "theta", "x_T_dot", "theta_dot")``.
    """

    state_names = ("x_T", "theta", "x_T_dot", "theta_dot")

    def __init__(self, breaks, values, x0, l, *, g=9.81, t_end=None):
        from scipy.integrate import solve_ivp

        b = np.asarray(breaks, dtype=float).ravel()
        v = np.asarray(values, dtype=float).ravel()
        if b.size != v.size + 1 or b.size < 2 or not np.all(np.diff(b) >= 0) or not np.all(np.isfinite(b)):
            raise GantryError("breaks must be n + 1 increasing times for n values", field="breaks",
                              value=b.size, expected=f"{v.size + 1} increasing finite times")
        if not np.all(np.isfinite(v)):
            raise GantryError("non-finite accelerations", field="values", value="nan/inf", expected="finite")
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.size != 4 or not np.all(np.isfinite(x0)):
            raise GantryError("need 4 finite initial states", field="x0", value=x0.size,
                              expected="(x_T, theta, x_T_dot, theta_dot)")
        l = check_positive("l", l, unit="m")
        g = check_positive("g", g, unit="m/s^2")
        # merge equal neighbouring pieces (fewer integrations, same profile)
        keep = np.r_[True, np.diff(v) != 0.0]
        self.breaks = np.r_[b[:-1][keep], b[-1]]
        self.values = v[keep]
        self.duration = float(self.breaks[-1])
        t_tab_end = self.duration if t_end is None else max(float(t_end), self.duration)
        grid = np.arange(0.0, t_tab_end + 1e-3, 1e-3)
        out = np.empty((grid.size, 4))
        x = x0.copy()

        def rhs(_, z, a):
            th = z[1]
            return [z[2], z[3], a, -(g * math.sin(th) + a * math.cos(th)) / l]

        edges = np.r_[self.breaks, max(t_tab_end, self.duration) + 1e-3]
        accs = np.r_[self.values, 0.0]
        for k in range(edges.size - 1):
            t0, t1 = float(edges[k]), float(edges[k + 1])
            sel = (grid >= t0) & (grid < t1) if k < edges.size - 2 else (grid >= t0)
            if t1 <= t0:
                continue
            sol = solve_ivp(rhs, (t0, t1), x, method="DOP853", rtol=1e-11, atol=1e-13, dense_output=True,
                            args=(float(accs[k]),))
            if np.any(sel):
                out[sel] = sol.sol(grid[sel]).T
            x = sol.y[:, -1]
        acc = self.acceleration(grid)
        th = out[:, 1]
        self._deriv = np.column_stack([out[:, 2], out[:, 3], acc, -(g * np.sin(th) + acc * np.cos(th)) / l])
        self.time, self.table = grid, out
        self._cum = np.r_[0.0, np.cumsum(self.values * np.diff(self.breaks))]  # int a dt at the breaks
        self.x0 = x0
        self.l, self.g = l, g

    @classmethod
    def from_time_optimal(cls, result, *, l, g=9.81, t_end=None):
        """The reference of a :class:`TimeOptimalResult` of the rigid crane (acceleration input).

        Parameters
        ----------
        result : TimeOptimalResult
            States ``(x_T, theta, x_T_dot, theta_dot)``, control the acceleration.
        l : float
            Pendulum length of its model [m].
        g : float, optional
            Gravitational acceleration [m/s^2].
        t_end : float, optional
            Tabulate up to this time [s].

        Returns
        -------
        ReferenceTrajectory
        """
        if not isinstance(result, TimeOptimalResult):
            raise GantryError("must be a TimeOptimalResult", field="result", value=type(result).__name__)
        if tuple(result.state_names) != cls.state_names:
            raise GantryError("need the rigid crane's four states", field="result.state_names",
                              value=result.state_names, expected=str(cls.state_names))
        return cls(result.time, result.acceleration, result.states[0], l, g=g, t_end=t_end)

    def state(self, t):
        """The reference state at ``t`` [s] (held outside the table).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        numpy.ndarray
            ``(4,)`` in :attr:`state_names` order.
        """
        t = float(t)
        if t <= 0.0:
            return self.table[0].copy()
        if t >= self.time[-1]:
            return self.table[-1].copy()
        j = int(t / 1e-3)
        j = min(max(j, 0), self.time.size - 2)
        return self._hermite(np.array([t]), np.array([j]))[0]

    def _hermite(self, t, j):
        h = self.time[j + 1] - self.time[j]
        w = ((t - self.time[j]) / h)[:, None]
        h = h[:, None]
        h00, h10 = 2 * w**3 - 3 * w**2 + 1, w**3 - 2 * w**2 + w
        h01, h11 = -2 * w**3 + 3 * w**2, w**3 - w**2
        return (h00 * self.table[j] + h10 * h * self._deriv[j] + h01 * self.table[j + 1]
                + h11 * h * self._deriv[j + 1])

    def states(self, t):
        """The reference states at times ``t`` [s] (vectorised :meth:`state`).

        Parameters
        ----------
        t : array_like
            Times [s], shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``(n, 4)``.
        """
        t = np.clip(np.asarray(t, dtype=float).ravel(), 0.0, self.time[-1])
        j = np.clip((t / 1e-3).astype(int), 0, self.time.size - 2)
        return self._hermite(t, j)

    def mean_accelerations(self, t0, sample_time, n):
        """Means of the feedforward over ``n`` consecutive samples from ``t0`` [m/s^2].

        Parameters
        ----------
        t0 : float
            Start of the first sample [s].
        sample_time : float
            Sample length [s], > 0.
        n : int
            Number of samples.

        Returns
        -------
        numpy.ndarray
            ``(n,)``: the mean over ``[t0 + k Ts, t0 + (k + 1) Ts]``.
        """
        Ts = check_positive("sample_time", sample_time, unit="s")
        edges = float(t0) + Ts * np.arange(int(n) + 1)
        cum = np.interp(edges, self.breaks, self._cum)  # int_0^t a dt (piecewise linear, constant after)
        return np.diff(cum) / Ts

    def acceleration(self, t):
        """The feedforward acceleration [m/s^2] at times ``t`` [s] (0 outside the profile).

        Parameters
        ----------
        t : array_like
            Times [s].

        Returns
        -------
        numpy.ndarray
        """
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, self.values.size - 1)
        return np.where((t >= 0.0) & (t < self.duration), self.values[k], 0.0)

    def mean_acceleration(self, t0, t1):
        """The exact mean of the feedforward over ``[t0, t1]`` [m/s^2] (the held input that
        gives the same velocity change over a sample).

        Parameters
        ----------
        t0, t1 : float
            Interval [s], ``t1 > t0``.

        Returns
        -------
        float
        """
        t0, t1 = float(t0), float(t1)
        if not t1 > t0:
            raise GantryError("need t1 > t0", field="t1", value=t1, expected=f"> {t0}")
        return float(self.mean_accelerations(t0, t1 - t0, 1)[0])
