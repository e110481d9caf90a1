"""Model predictive control of the crane: linear (condensed QP) and nonlinear (multiple shooting).

:class:`LinearMPC` works on a linear plant from :mod:`gantryctl.linearize` (the reduced
plant's exact linearization about the static equilibrium at ``s``), discretised with a
zero-order hold at the sample time ``Ts``. The prediction over ``N`` steps is condensed
(``e_k = A^k e_0 + sum_j A^(k-1-j) B v_j``), so each sample solves one dense QP in the
``N n_u`` inputs,

``min 1/2 v^T H v + g(e_0)^T v``  s.t. ``lba(e_0) <= G v <= uba(e_0)``, ``lbv <= v <= ubv``,

with ``H`` and ``G`` constant (built once) and ``g``, ``lba``, ``uba`` affine in the state.
The cost is ``sum_{k<N} e_k^T Q e_k + v_k^T R v_k + e_N^T P e_N`` with ``P`` from the
discrete Riccati equation (the LQR cost-to-go: the closed loop is stable where the
constraints are inactive), ``e = x - x_ss`` and ``v = u - u_ss`` the deviations from the
steady state that puts the trolley at the target. The QP is solved by a solver CasADi
ships (DAQP by default, warm-started with the shifted previous solution and its active
set; ``ipqp``, ``qpoases``, ``osqp``, ``highs`` also work; ``qrqp`` fails on it when
input and state bounds are active together). ``LinearMPC.casadi_step``
returns the whole step as one CasADi Function; with :func:`ipm_qp_function` (a
fixed-iteration Mehrotra interior point written in CasADi) it generates as plain C (see
:mod:`gantryctl.controllers.codegen`).

Constraints: the absolute input ``|u| <= u_max`` (``a_x`` [m/s^2] or ``f_x`` [N]); at the
predicted steps ``1..N`` bounds on states (``|x_T_dot| <= v_max`` [m/s], ``|theta| <=
theta_max`` [rad], any state by name) and on outputs of the linear plant (e.g. the
dynamic deflection ``cp_y`` [m] at c_p), all as deviations from the operating point
(whose rates and swing are zero, so for these they are absolute values).

:class:`NonlinearMPC` is the same problem on the reduced nonlinear plant's CasADi model
(one symbolic source): direct multiple shooting with RK4 over each sample, IPOPT or
``sqpmethod`` with ``ipqp`` for its QPs, warm-started.

Both follow :class:`~gantryctl.controllers.base.Controller`.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..errors import GantryError, check_finite, check_positive
from ..integrate import zoh  # noqa: F401 (re-exported: the one ZOH)

__all__ = ["MPCSolution", "LinearMPC", "NonlinearMPC", "zoh", "ipm_qp_function"]

_QP_OPTS = {
    "daqp": {"error_on_fail": False},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False,
             "max_iter": 1000, "constr_viol_tol": 1e-10, "dual_inf_tol": 1e-10},
    "ipqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False,
             "max_iter": 1000, "constr_viol_tol": 1e-12, "dual_inf_tol": 1e-12},
    "qpoases": {"printLevel": "none", "error_on_fail": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000, "polishing": True},
             "error_on_fail": False},
    "highs": {"highs": {"output_flag": False}, "error_on_fail": False},
}


@dataclasses.dataclass(frozen=True, eq=False)
class MPCSolution:
    """One solved MPC problem.

    Parameters
    ----------
    u : numpy.ndarray
        First input to apply (absolute, ``controller.inputs`` order).
    inputs : numpy.ndarray
        Predicted absolute inputs ``(N, n_u)``.
    states : numpy.ndarray
        Predicted states ``(N + 1, n_x)`` as deviations from the operating point.
    cost : float
        Optimal cost (without the constant term of ``e_0``).
    status : str
        Solver status.
    solve_time : float
        Wall time of the solver call [s].
    """

    u: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    cost: float
    status: str
    solve_time: float


def _names_of(sys, attr, n, prefix):
    names = getattr(sys, attr, None)
    if names is None or len(names) != n:
        return tuple(f"{prefix}[{i}]" for i in range(n))
    return tuple(str(s) for s in names)


def _weight_matrix(name, W, n, default):
    if W is None:
        return default
    W = np.asarray(W, dtype=float)
    if W.ndim == 1:
        W = np.diag(W)
    if W.shape != (n, n) or not np.all(np.isfinite(W)):
        raise GantryError("wrong shape or non-finite entries", field=name, value=W.shape, expected=f"({n}, {n}) or ({n},)")
    W = 0.5 * (W + W.T)
    if np.min(np.linalg.eigvalsh(W)) < -1e-12 * max(1.0, np.abs(W).max()):
        raise GantryError("must be positive semidefinite", field=name, value=float(np.min(np.linalg.eigvalsh(W))),
                          expected="eigenvalues >= 0")
    return W


class LinearMPC:
    """Linear MPC with a condensed QP on a ZOH-discretised linear crane plant.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous linear plant (deviations from an operating point), e.g. from
        :func:`~gantryctl.linearize.linearize` or ``linear_plant(..., trolley="acceleration")``;
        its state, input and output names are used. A discrete system with
        ``dt == sample_time`` is used as it is.
    sample_time : float
        Sample time ``Ts`` [s], > 0.
    horizon : float
        Prediction horizon [s], at least one sample; ``N = round(horizon / Ts)`` steps.
        Use at least two swing periods (``2 * 2 pi sqrt(l_p / g)``, ~4 s for 1 m).
    target : float, optional
        Target trolley position [m] (absolute, like ``x_op``).
    Q : array_like, optional
        State weight ``(n_x, n_x)`` or its diagonal; default 1 on ``x_T`` [1/m^2] and
        ``theta`` [1/rad^2], 0.1 on their rates, 1 on the remaining states.
    R : array_like, optional
        Input weight ``(n_u, n_u)`` or its diagonal; default ``0.01 / b^2`` with ``b``
        the largest entry of the continuous ``B`` in the ``x_T_dot`` row (0.01 s^4/m^2
        for an acceleration input).
    u_max : float or array_like, optional
        Bound on ``|u|`` (absolute input: [m/s^2] for ``a_x``, [N] for ``f_x``).
    v_max : float, optional
        Bound on ``|x_T_dot|`` [m/s] at the predicted steps.
    theta_max : float, optional
        Bound on ``|theta|`` [rad] at the predicted steps.
    state_limits : dict, optional
        Further ``{state name: bound}`` on the state deviations [SI].
    output_limits : dict, optional
        ``{output name: bound}`` on ``|C x|`` (deviations from the operating point; e.g.
        ``{"cp_y": 2e-4}`` for the dynamic vertical deflection at c_p [m]).
    x_op : array_like, optional
        Absolute state of the operating point (``OperatingPoint.x``); default zeros
        (then measurements are deviations).
    u_op : array_like, optional
        Absolute input at the operating point (the trim force in force mode); default zeros.
    sensors : sequence of str, optional
        Names of the measurements; default the plant's state names (full state).
    state_estimate : callable, optional
        ``(t, y) -> x_hat`` mapping the measurements to the absolute state estimate
        (an observer). Without it the measurements must be the state (``sensors``
        equal to the state names).
    solver : str, optional
        QP solver CasADi ships: ``"daqp"`` (default), ``"ipqp"``, ``"qpoases"``,
        ``"osqp"``, ``"highs"`` (``"qrqp"`` is accepted but fails when input and
        state bounds are active together).
    warm_start : bool, optional
        Start each QP from the shifted previous solution and multipliers.
    terminal : {"riccati", "Q"}, optional
        Terminal weight: the discrete Riccati solution (default) or ``Q``.
    trajectory : ReferenceTrajectory, optional
        A state reference with its acceleration feedforward
        (:class:`~gantryctl.controllers.optimal.ReferenceTrajectory`, e.g. a time-optimal
        transfer): the stage costs penalise ``x_k - x_ref(t + k Ts)`` on the states it
        names (the others against the target's steady state) and ``u_k - a_ff,k`` with
        ``a_ff,k`` the mean feedforward over sample ``k``; the target becomes the
        trajectory's final ``x_T``. Acceleration input (``a_x``) only.

    Raises
    ------
    GantryError
        For a horizon shorter than one sample, bad weights or limits, unknown names, an
        unknown solver.
    """

    def __init__(self, sys, sample_time, horizon, *, target=0.0, Q=None, R=None, u_max=None, v_max=None,
                 theta_max=None, state_limits=None, output_limits=None, x_op=None, u_op=None, sensors=None,
                 state_estimate=None, solver="daqp", warm_start=True, terminal="riccati", trajectory=None):
        Ts = check_positive("sample_time", sample_time, unit="s")
        N = _horizon_steps(horizon, Ts)
        A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
        nx, nu = B.shape
        dt = getattr(sys, "dt", 0)
        if dt in (0, None):
            Ad, Bd = zoh(A, B, Ts)
        elif dt is True or abs(float(dt) - Ts) > 1e-12 * Ts:
            raise GantryError("a discrete plant must have dt == sample_time", field="sys.dt", value=dt,
                              expected=f"{Ts:g} s (or give the continuous plant)")
        else:
            Ad, Bd = A, B
        self.state_names = _names_of(sys, "state_labels", nx, "x")
        self.inputs = _names_of(sys, "input_labels", nu, "u")
        self.output_names = _names_of(sys, "output_labels", C.shape[0], "y")
        self.sample_time, self.horizon_steps = Ts, N
        self.Ad, self.Bd, self.C = Ad, Bd, C
        self._B = B  # continuous input matrix: scales the default input weight
        self.nx, self.nu = nx, nu
        if solver not in _QP_OPTS or not ca.has_conic(solver):
            raise GantryError("unknown or unavailable QP solver", field="solver", value=solver,
                              expected="one of " + ", ".join(s for s in _QP_OPTS if ca.has_conic(s)))
        self.solver_name = solver
        self.warm_start = bool(warm_start)
        self._ix = self._state_index("x_T") if "x_T" in self.state_names else 0
        self._set_weights(Q, R, terminal)
        self._set_measurement(x_op, u_op, sensors, state_estimate)
        self._set_constraints(u_max, v_max, theta_max, state_limits, output_limits)
        self._condense()
        self._build_solver()
        target = self._set_trajectory(trajectory, target)
        self.set_target(target)
        self.reset()

    # -- setup --------------------------------------------------------------------------
    def _set_weights(self, Q, R, terminal):
        """State and input weights (defaults scaled to the plant) and the terminal weight."""
        Ad, Bd, B, nx, nu = self.Ad, self.Bd, self._B, self.nx, self.nu
        qd = np.ones(nx)
        for nm, w in (("x_T", 1.0), ("theta", 1.0), ("x_T_dot", 0.1), ("theta_dot", 0.1)):
            if nm in self.state_names:
                qd[self.state_names.index(nm)] = w
        self.Q = _weight_matrix("Q", Q, nx, np.diag(qd))
        iv = self.state_names.index("x_T_dot") if "x_T_dot" in self.state_names else None
        b = np.max(np.abs(B[iv])) if iv is not None and np.max(np.abs(B[iv])) > 0 else 1.0
        self.R = _weight_matrix("R", R, nu, 0.01 / b**2 * np.eye(nu))
        if np.min(np.linalg.eigvalsh(self.R)) <= 0:
            raise GantryError("must be positive definite", field="R", value=self.R.tolist(), expected="R > 0")
        if terminal == "riccati":
            try:
                self.P = sla.solve_discrete_are(Ad, Bd, self.Q, self.R)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise GantryError(f"no stabilizing Riccati solution ({exc})", field="Q",
                                  expected="(A, B) stabilizable and (Q, A) detectable, or terminal='Q'") from None
        elif terminal == "Q":
            self.P = self.Q.copy()
        else:
            raise GantryError("unknown terminal weight", field="terminal", value=terminal, expected="'riccati' or 'Q'")

    def _set_measurement(self, x_op, u_op, sensors, state_estimate):
        """Operating point, and what the controller measures (the state, or an estimator's input)."""
        nx, nu = self.nx, self.nu
        self.x_op = np.zeros(nx) if x_op is None else self._vec("x_op", x_op, nx)
        self.u_op = np.zeros(nu) if u_op is None else self._vec("u_op", u_op, nu)
        if state_estimate is None:
            sensors = self.state_names if sensors is None else tuple(sensors)
            if tuple(sensors) != self.state_names:
                raise GantryError("without a state estimate the sensors must be the full state",
                                  field="sensors", value=list(sensors), expected=str(list(self.state_names)))
        else:
            if not callable(state_estimate):
                raise GantryError("must be callable (t, y) -> x_hat", field="state_estimate",
                                  value=type(state_estimate).__name__)
            if sensors is None:
                raise GantryError("name the measurements the estimator takes", field="sensors", value=None,
                                  expected="a sequence of signal names")
            sensors = tuple(sensors)
        self.sensors = tuple(sensors)
        self.state_estimate = state_estimate

    def _set_constraints(self, u_max, v_max, theta_max, state_limits, output_limits):
        """Input bounds and the state / output rows bounded in the QP."""
        C, nx, nu = self.C, self.nx, self.nu
        self.u_max = None if u_max is None else np.broadcast_to(np.asarray(u_max, dtype=float), (nu,)).copy()
        if self.u_max is not None and (np.any(~np.isfinite(self.u_max)) or np.any(self.u_max <= 0)):
            raise GantryError("must be finite and > 0", field="u_max", value=u_max, expected="> 0")
        rows, names, bounds = [], [], []
        lim = dict(state_limits or {})
        if v_max is not None:
            lim["x_T_dot"] = check_positive("v_max", v_max, unit="m/s")
        if theta_max is not None:
            lim["theta"] = check_positive("theta_max", theta_max, unit="rad")
        for nm, bnd in lim.items():
            i = self._state_index(nm)
            e = np.zeros(nx)
            e[i] = 1.0
            rows.append(e)
            names.append(nm)
            bounds.append(check_positive(f"state_limits.{nm}", bnd))
        for nm, bnd in dict(output_limits or {}).items():
            if nm not in self.output_names:
                raise GantryError("unknown output", field="output_limits", value=nm,
                                  expected="one of " + ", ".join(self.output_names))
            rows.append(C[self.output_names.index(nm)])
            names.append(nm)
            bounds.append(check_positive(f"output_limits.{nm}", bnd))
        self.constraint_names = tuple(names)
        self.constraint_bounds = np.array(bounds, dtype=float)
        self._Crows = np.array(rows, dtype=float).reshape(len(rows), nx)

    def _set_trajectory(self, trajectory, target):
        """A reference trajectory's feedforward terms; returns the target position [m]."""
        self.trajectory = trajectory
        if trajectory is not None:
            if self.inputs[:1] != ("a_x",):
                raise GantryError("a trajectory feedforward is an acceleration", field="trajectory",
                                  value=self.inputs, expected="a plant with the input a_x")
            missing = [nm for nm in ("state", "mean_acceleration", "state_names") if not hasattr(trajectory, nm)]
            if missing:
                raise GantryError("not a reference trajectory", field="trajectory", value=type(trajectory).__name__,
                                  expected="a ReferenceTrajectory (state, mean_acceleration, state_names)")
            self._traj_idx = [(self.state_names.index(nm), j) for j, nm in enumerate(trajectory.state_names)
                              if nm in self.state_names]
            if not any(i == self._ix for i, _ in self._traj_idx):
                raise GantryError("the trajectory must give x_T", field="trajectory", value=trajectory.state_names,
                                  expected="names including 'x_T'")
            target = float(trajectory.state(float("inf"))[[j for i, j in self._traj_idx if i == self._ix][0]])
            Qb = sla.block_diag(*([self.Q] * self.horizon_steps + [self.P]))
            self._Fd = 2.0 * self._Gam.T @ Qb
            self._Rw = 2.0 * np.kron(np.eye(self.horizon_steps), self.R)
        return target

    def _vec(self, name, v, n):
        v = np.asarray(v, dtype=float).ravel()
        if v.size != n or not np.all(np.isfinite(v)):
            raise GantryError("wrong length or non-finite", field=name, value=v.size, expected=str(n))
        return v

    def _state_index(self, name):
        if name not in self.state_names:
            raise GantryError("unknown state", field="state_limits", value=name,
                              expected="one of " + ", ".join(self.state_names))
        return self.state_names.index(name)

    def _condense(self):
        A, B, N, nx, nu = self.Ad, self.Bd, self.horizon_steps, self.nx, self.nu
        Phi = np.zeros(((N + 1) * nx, nx))
        Gam = np.zeros(((N + 1) * nx, N * nu))
        Phi[:nx] = np.eye(nx)
        for k in range(1, N + 1):
            Phi[k * nx:(k + 1) * nx] = A @ Phi[(k - 1) * nx:k * nx]
            Gam[k * nx:(k + 1) * nx] = A @ Gam[(k - 1) * nx:k * nx]
            Gam[k * nx:(k + 1) * nx, (k - 1) * nu:k * nu] = B
        Qb = sla.block_diag(*([self.Q] * N + [self.P]))
        Rb = sla.block_diag(*([self.R] * N))
        self._Phi, self._Gam = Phi, Gam
        H = 2.0 * (Gam.T @ Qb @ Gam + Rb)
        self.H = 0.5 * (H + H.T)
        self._F = 2.0 * Gam.T @ Qb @ Phi  # g = F e0
        nc = self._Crows.shape[0]
        if nc:
            Cb = np.kron(np.eye(N), self._Crows)  # rows for steps 1..N
            self.G = Cb @ Gam[nx:]
            self._GPhi = Cb @ Phi[nx:]
        else:
            self.G = np.zeros((0, N * nu))
            self._GPhi = np.zeros((0, nx))
        self._cb = np.tile(self.constraint_bounds, N)
        # steady state for a target: (A - I) x + B u = 0, x_T = r
        M = np.zeros((nx + 1, nx + nu))
        M[:nx, :nx] = A - np.eye(nx)
        M[:nx, nx:] = B
        M[nx, self._ix] = 1.0
        rhs = np.zeros(nx + 1)
        rhs[nx] = 1.0
        sol, *_ = np.linalg.lstsq(M, rhs, rcond=None)
        if np.linalg.norm(M @ sol - rhs) > 1e-8:
            raise GantryError("no steady state puts the trolley at the target", field="sys",
                              expected="a plant whose x_T can rest anywhere (an integrator on x_T)")
        self._xs1, self._us1 = sol[:nx], sol[nx:]

    def _build_solver(self, G=None, name=None):
        G = self.G if G is None else G
        nv = self.horizon_steps * self.nu
        Hs = ca.DM(self.H).sparsity()
        As = ca.DM(np.ones(G.shape)).sparsity() if G.size else ca.Sparsity(0, nv)
        solver = ca.conic(name or "mpc_qp", self.solver_name, {"h": Hs, "a": As}, _QP_OPTS[self.solver_name])
        if name is None:
            self._qp = solver
            self._Hdm = ca.DM(self.H)
            self._Gdm = ca.DM(G) if G.size else ca.DM(0, nv)
        return solver

    # -- protocol -----------------------------------------------------------------------
    def set_target(self, target):
        """Set the target trolley position.

        Parameters
        ----------
        target : float
            Absolute trolley position [m].
        """
        r = self.target = check_finite("target", target, unit="m")
        dr = r - self.x_op[self._ix]
        self.x_ss = self._xs1 * dr
        self.u_ss = self._us1 * dr

    def reset(self):
        """Forget the warm start."""
        self._v0 = None
        self._lam_x = None
        self._lam_a = None
        self.last_solution = None

    def __call__(self, t, y):
        """The input at sample time ``t`` [s] from the measurements ``y``.

        Parameters
        ----------
        t : float
            Time [s].
        y : array_like
            Measurements in ``sensors`` order.

        Returns
        -------
        numpy.ndarray
            Absolute inputs in ``inputs`` order.
        """
        y = np.asarray(y, dtype=float).ravel()
        x = np.asarray(self.state_estimate(t, y), dtype=float).ravel() if self.state_estimate else y
        return self.solve(x, t=t).u

    def unconstrained_gain(self):
        """The linear feedback the MPC is where no bound is active: ``v_0 = -K e_0``.

        ``K`` is the first ``n_u`` rows of ``H^-1 F`` (the condensed QP's minimiser, without
        the reference terms, which enter as a feedforward).

        Returns
        -------
        numpy.ndarray
            ``(n_u, n_x)`` over :attr:`state_names`.
        """
        return np.linalg.solve(self.H, self._F)[:self.nu]

    def _trajectory_terms(self, t):
        """Stacked reference deviations ``D`` (steps 0..N) and input references ``W``."""
        N, nx, Ts = self.horizon_steps, self.nx, self.sample_time
        tr = self.trajectory
        D = np.zeros((N + 1, nx))
        X = tr.states(t + Ts * np.arange(N + 1))
        for i, j in self._traj_idx:
            D[:, i] = X[:, j] - self.x_op[i] - self.x_ss[i]
        W = tr.mean_accelerations(t, Ts, N)[:, None] - (self.u_op + self.u_ss)[None, :]
        return D.ravel(), W.ravel()

    # -- the QP -------------------------------------------------------------------------
    def _bounds(self, e0):
        nv = self.horizon_steps * self.nu
        if self.u_max is None:
            lbv, ubv = -np.inf * np.ones(nv), np.inf * np.ones(nv)
        else:
            base = self.u_op + self.u_ss
            lbv = np.tile(-self.u_max - base, self.horizon_steps)
            ubv = np.tile(self.u_max - base, self.horizon_steps)
        if self.G.size:
            off = self._GPhi @ e0 + np.tile(self._Crows @ self.x_ss, self.horizon_steps)
            return lbv, ubv, -self._cb - off, self._cb - off
        return lbv, ubv, np.zeros(0), np.zeros(0)

    def _check_initial(self, x_dev):
        if not self.constraint_names:
            return
        val = self._Crows @ x_dev
        bad = np.abs(val) > self.constraint_bounds * (1 + 1e-9) + 1e-12
        if np.any(bad):
            i = int(np.argmax(bad))
            nm = self.constraint_names[i]
            raise GantryError(f"infeasible MPC constraints: the initial state violates the bound on {nm!r}",
                              field=nm, value=float(val[i]), expected=f"|{nm}| <= {self.constraint_bounds[i]:g}")

    def solve(self, x, target=None, t=0.0):
        """Solve the MPC problem at a state.

        Parameters
        ----------
        x : array_like
            Absolute state (``state_names`` order).
        target : float, optional
            New target trolley position [m] (kept for the next calls).
        t : float, optional
            Time [s] on the reference trajectory (used with ``trajectory`` only).

        Returns
        -------
        MPCSolution

        Raises
        ------
        GantryError
            If the initial state violates a state or output bound, or the QP is
            infeasible (names the constraint that makes it so).
        """
        import time

        if target is not None:
            self.set_target(target)
        x_dev = np.asarray(x, dtype=float).ravel() - self.x_op
        if x_dev.size != self.nx:
            raise GantryError("wrong state length", field="x", value=x_dev.size, expected=str(self.nx))
        self._check_initial(x_dev)
        e0 = x_dev - self.x_ss
        g = self._F @ e0
        if self.trajectory is not None:
            D, W = self._trajectory_terms(float(t))
            g = g - self._Fd @ D - self._Rw @ W
        lbv, ubv, lba, uba = self._bounds(e0)
        args = dict(h=self._Hdm, g=g, a=self._Gdm, lbx=lbv, ubx=ubv, lba=lba, uba=uba)
        if self.warm_start and self._v0 is not None:
            args.update(x0=self._v0, lam_x0=self._lam_x, lam_a0=self._lam_a)
        t0 = time.perf_counter()
        sol = self._qp(**args)
        dt = time.perf_counter() - t0
        st = self._qp.stats()
        if not st.get("success", False):
            self._diagnose(e0, g, lbv, ubv, lba, uba, st)
        v = np.asarray(sol["x"]).ravel()
        if self.warm_start:
            nu = self.nu
            self._v0 = np.r_[v[nu:], v[-nu:]]
            lx = np.asarray(sol["lam_x"]).ravel()
            self._lam_x = np.r_[lx[nu:], lx[-nu:]]
            la = np.asarray(sol["lam_a"]).ravel()
            nc = len(self.constraint_names)
            self._lam_a = np.r_[la[nc:], la[-nc:]] if nc else la
        U = v.reshape(self.horizon_steps, self.nu) + self.u_ss + self.u_op
        X = (self._Phi @ e0 + self._Gam @ v).reshape(-1, self.nx) + self.x_ss
        out = MPCSolution(U[0].copy(), U, X, float(sol["cost"]), str(st.get("return_status", "")), dt)
        self.last_solution = out
        return out

    def _diagnose(self, e0, g, lbv, ubv, lba, uba, st):
        """Find which constraint group makes the QP infeasible (error path only)."""
        nc = len(self.constraint_names)
        N = self.horizon_steps
        culprit = None
        for i, nm in enumerate(self.constraint_names):
            keep = np.array([j for j in range(nc * N) if j % nc != i], dtype=int)
            G = self.G[keep]
            qp = self._build_solver(G, name="mpc_qp_diag")
            qp(h=self._Hdm, g=g, a=ca.DM(G) if G.size else ca.DM(0, G.shape[1]), lbx=lbv, ubx=ubv,
               lba=lba[keep], uba=uba[keep])
            if qp.stats().get("success", False):
                culprit = i
                break
        if culprit is None:
            raise GantryError(f"infeasible MPC problem ({st.get('return_status', 'failed')}): the input bound "
                              "cannot hold the state within its limits", field="u_max",
                              value=None if self.u_max is None else self.u_max.tolist(),
                              expected="a larger input bound or looser state limits")
        nm = self.constraint_names[culprit]
        raise GantryError(f"infeasible MPC constraints: |{nm}| <= {self.constraint_bounds[culprit]:g} cannot be met "
                          f"with |u| <= {self.u_max.tolist() if self.u_max is not None else 'inf'} from this state",
                          field=nm, value=self.constraint_bounds[culprit].item(),
                          expected="a looser bound, a larger input bound or a state further inside the limits")

    # -- a CasADi step (for code generation) --------------------------------------------
    def casadi_step(self, solver="ipm", name="mpc_step", n_iter=30):
        """The whole MPC step as one CasADi Function ``(x, r) -> (u, U)`` (no warm start).

        Parameters
        ----------
        solver : str, optional
            ``"ipm"`` (default): :func:`ipm_qp_function`, which CasADi generates as plain
            self-contained C; or a CasADi conic (``"daqp"``, ``"ipqp"``, ...) for use
            from Python. (CasADi's ``ipqp`` cannot be generated; ``qrqp`` generates but
            fails on this QP when input and state bounds are active together.)
        name : str, optional
            Function name.
        n_iter : int, optional
            Iterations of ``"ipm"``.

        Returns
        -------
        casadi.Function
            ``x`` absolute state ``(n_x,)``, ``r`` target position [m]; ``u`` the first
            absolute input ``(n_u,)``, ``U`` all predicted absolute inputs ``(N n_u,)``.
        """
        if solver != "ipm" and (solver not in _QP_OPTS or not ca.has_conic(solver)):
            raise GantryError("unknown or unavailable QP solver", field="solver", value=solver,
                              expected="'ipm' or one of " + ", ".join(s for s in _QP_OPTS if ca.has_conic(s)))
        nv = self.horizon_steps * self.nu
        N = self.horizon_steps
        x = ca.MX.sym("x", self.nx)
        r = ca.MX.sym("r")
        dr = r - float(self.x_op[self._ix])
        xs = ca.DM(self._xs1) * dr
        us = ca.DM(self._us1) * dr
        e0 = x - ca.DM(self.x_op) - xs
        g = ca.mtimes(ca.DM(self._F), e0)
        if self.u_max is None:
            lbv, ubv = -np.inf * ca.DM.ones(nv), np.inf * ca.DM.ones(nv)
        else:
            base = ca.DM(self.u_op) + us
            lbv = ca.repmat(-ca.DM(self.u_max) - base, N, 1)
            ubv = ca.repmat(ca.DM(self.u_max) - base, N, 1)
        if self.G.size:
            off = ca.mtimes(ca.DM(self._GPhi), e0) + ca.repmat(ca.mtimes(ca.DM(self._Crows), xs), N, 1)
            lba, uba = -ca.DM(self._cb) - off, ca.DM(self._cb) - off
        else:
            lba, uba = ca.DM(0, 1), ca.DM(0, 1)
        if solver == "ipm":
            rows, d = [], []
            if self.u_max is not None:
                rows += [np.eye(nv), -np.eye(nv)]
                d += [ubv, -lbv]
            if self.G.size:
                rows += [self.G, -self.G]
                d += [uba, -lba]
            if rows:
                qp = ipm_qp_function(self.H, np.vstack(rows), n_iter, name=f"{name}_qp")
                v = qp(g, ca.vertcat(*d))
            else:
                v = -ca.solve(ca.DM(self.H), g)
        else:
            Hs = ca.DM(self.H).sparsity()
            As = ca.DM(np.ones(self.G.shape)).sparsity() if self.G.size else ca.Sparsity(0, nv)
            qp = ca.conic(f"{name}_qp", solver, {"h": Hs, "a": As}, _QP_OPTS[solver])
            a = ca.DM(self.G) if self.G.size else ca.DM(0, nv)
            v = qp(h=ca.DM(self.H), g=g, a=a, lbx=lbv, ubx=ubv, lba=lba, uba=uba)["x"]
        U = ca.vec(ca.reshape(v, self.nu, N)) + ca.repmat(us + ca.DM(self.u_op), N, 1)
        return ca.Function(name, [x, r], [U[:self.nu], U], ["x", "r"], ["u", "U"])


# ----------------------------------------------------------------------------------------
# a generatable QP solver
# ----------------------------------------------------------------------------------------

def ipm_qp_function(H, C, n_iter=30, name="ipm_qp"):
    """A dense QP solver as a CasADi Function: Mehrotra's predictor-corrector interior point.

    Solves ``min 1/2 v^T H v + g^T v`` s.t. ``C v <= d`` with a fixed number of
    iterations (no branches on convergence: the steps become zero once the mean
    complementarity ``s^T z / m`` is below 1e-15), each one QR solve of the condensed
    system ``(H + C^T diag(z/s) C) dv = r``. CasADi generates it as plain C (its ``ipqp``
    cannot be generated, ``qrqp`` fails on MPC problems with input and state bounds).

    Parameters
    ----------
    H : array_like
        Positive definite Hessian ``(n, n)``.
    C : array_like
        Inequality rows ``(m, n)``.
    n_iter : int, optional
        Iterations (30 reach round-off on the crane MPC problems).
    name : str, optional
        Function name.

    Returns
    -------
    casadi.Function
        ``(g, d) -> v``.
    """
    H = np.asarray(H, float); C = np.asarray(C, float)
    n, m = H.shape[0], C.shape[0]
    Hd, Cd = ca.DM(H), ca.DM(C)
    v = ca.MX.sym("v", n); s = ca.MX.sym("s", m); z = ca.MX.sym("z", m)
    g = ca.MX.sym("g", n); d = ca.MX.sym("d", m)
    rd = ca.mtimes(Hd, v) + g + ca.mtimes(Cd.T, z)
    rp = ca.mtimes(Cd, v) + s - d
    mu = ca.dot(s, z) / m
    w = z / s
    K = Hd + ca.mtimes([Cd.T, ca.diag(w), Cd])
    def direction(rc):
        rhs = -rd - ca.mtimes(Cd.T, (-rc + z * rp) / s)
        dv = ca.solve(K, rhs, "qr")
        ds = -rp - ca.mtimes(Cd, dv)
        dz = (-rc - z * ds) / s
        return dv, ds, dz
    def max_step(x, dx):
        r = ca.if_else(dx < 0, -x / dx, 1e30)
        return ca.fmin(1.0, ca.mmin(r))
    dv_a, ds_a, dz_a = direction(s * z)
    a_a = ca.fmin(max_step(s, ds_a), max_step(z, dz_a))
    mu_a = ca.dot(s + a_a * ds_a, z + a_a * dz_a) / m
    sig = (mu_a / mu) ** 3
    dv, ds, dz = direction(s * z + ds_a * dz_a - sig * mu)
    a = 0.995 * ca.fmin(max_step(s, ds), max_step(z, dz))
    a = ca.if_else(mu < 1e-15, 0.0, a)
    it = ca.Function(f"{name}_iter", [v, s, z, g, d], [v + a * dv, s + a * ds, z + a * dz])
    vv, ss, zz = ca.MX.zeros(n), ca.fmax(d, 1.0), ca.MX.ones(m)
    for _ in range(n_iter):
        vv, ss, zz = it(vv, ss, zz, g, d)
    return ca.Function(name, [g, d], [vv], ["g", "d"], ["v"])


def _horizon_steps(horizon, Ts):
    """Samples in a prediction horizon of ``horizon`` [s] at sample time ``Ts`` [s] (>= 1).

    Parameters
    ----------
    horizon : float
        Horizon [s], at least one sample.
    Ts : float
        Sample time [s].

    Returns
    -------
    int
    """
    try:
        hor = float(horizon)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field="horizon", value=horizon, expected=">= sample_time [s]") from None
    if not math.isfinite(hor) or hor < Ts * (1 - 1e-9):
        raise GantryError("the horizon is shorter than one sample", field="horizon", value=horizon,
                          expected=f">= sample_time = {Ts:g} s")
    return max(1, int(round(hor / Ts)))


def _nlp_options(solver):
    """Quiet, tight options of the NLP solver.

    Parameters
    ----------
    solver : {"ipopt", "sqpmethod"}
        The solver (``sqpmethod`` solves its QPs with ``ipqp``).

    Returns
    -------
    dict
    """
    if solver == "ipopt":
        return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                "ipopt.warm_start_init_point": "yes"}
    return {"qpsol": "ipqp", "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                               "error_on_fail": False},
            "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
            "max_iter": 100, "tol_pr": 1e-10, "tol_du": 1e-10, "hessian_approximation": "exact"}


# ----------------------------------------------------------------------------------------
# nonlinear MPC
# ----------------------------------------------------------------------------------------
class NonlinearMPC:
    """Nonlinear MPC on the reduced plant's CasADi model (multiple shooting, RK4).

    Parameters
    ----------
    plant : ReducedPlant
        The nonlinear plant (rigid or flexible frame; acceleration or force input).
    sample_time : float
        Sample time [s], > 0.
    horizon : float
        Prediction horizon [s], at least one sample.
    target : float
        Target trolley position [m]; the target state is the static equilibrium there.
    Q : array_like, optional
        State weight (matrix or diagonal) on the deviation from the target state; default
        as :class:`LinearMPC`.
    R : array_like, optional
        Input weight (deviation from the target's holding input); default as
        :class:`LinearMPC`.
    P : array_like, optional
        Terminal weight; default ``Q`` times ``terminal_factor``.
    terminal_factor : float, optional
        Scale of the default terminal weight.
    u_max : float, optional
        Bound on ``|u|`` [m/s^2] or [N].
    v_max : float, optional
        Bound on ``|x_T_dot|`` [m/s] at the shooting nodes.
    theta_max : float, optional
        Bound on ``|theta|`` [rad] at the shooting nodes.
    substeps : int, optional
        RK4 steps per sample.
    solver : {"ipopt", "sqpmethod"}, optional
        NLP solver (``sqpmethod`` uses ``ipqp`` for its QPs).
    sensors : sequence of str, optional
        Measurement names; default the plant's state names (full state).
    state_estimate : callable, optional
        ``(t, y) -> x_hat`` (absolute state); required when the sensors are not the state.

    Raises
    ------
    GantryError
        For a horizon shorter than one sample, bad weights or an unknown solver.
    """

    def __init__(self, plant, sample_time, horizon, *, target, Q=None, R=None, P=None, terminal_factor=10.0,
                 u_max=None, v_max=None, theta_max=None, substeps=2, solver="ipopt", sensors=None,
                 state_estimate=None):
        from ..linearize import static_equilibrium
        from ..reduce import ReducedPlant

        if not isinstance(plant, ReducedPlant):
            raise GantryError("must be a ReducedPlant", field="plant", value=type(plant).__name__,
                              expected="gantryctl.reduce.ReducedPlant")
        Ts = check_positive("sample_time", sample_time, unit="s")
        N = _horizon_steps(horizon, Ts)
        if solver not in ("ipopt", "sqpmethod"):
            raise GantryError("unknown NLP solver", field="solver", value=solver, expected="'ipopt' or 'sqpmethod'")
        self.plant = plant
        self.sample_time, self.horizon_steps = Ts, N
        self.inputs = tuple(plant.input_names[:1])
        self.state_names = plant.state_names
        self._set_measurement(sensors, state_estimate)
        self._set_weights(Q, R, P, terminal_factor)
        self.u_max = None if u_max is None else check_positive("u_max", u_max)
        self._static_equilibrium = static_equilibrium
        self.step = self._rk4_step(int(substeps))
        self._build_nlp(v_max, theta_max, solver)
        self.set_target(target)
        self.reset()

    def _set_measurement(self, sensors, state_estimate):
        """Set the sensors and the state estimator (the full state when there is no estimator).

        Parameters
        ----------
        sensors : sequence of str or None
            Measurement names.
        state_estimate : callable or None
            ``(t, y) -> x_hat``.
        """
        if state_estimate is None:
            sensors = self.state_names if sensors is None else tuple(sensors)
            if tuple(sensors) != self.state_names:
                raise GantryError("without a state estimate the sensors must be the full state",
                                  field="sensors", value=list(sensors), expected=str(list(self.state_names)))
        elif sensors is None:
            raise GantryError("name the measurements the estimator takes", field="sensors", value=None,
                              expected="a sequence of signal names")
        self.sensors = tuple(sensors)
        self.state_estimate = state_estimate

    def _set_weights(self, Q, R, P, terminal_factor):
        """Set ``Q``, ``R``, ``P`` with the defaults of :class:`LinearMPC`.

        Parameters
        ----------
        Q, R, P : array_like or None
            State, input and terminal weights (matrix or diagonal).
        terminal_factor : float
            Scale of the default terminal weight ``P = terminal_factor Q``.
        """
        plant, nx = self.plant, self.plant.n_x
        qd = np.ones(nx)
        for nm, w in (("x_T", 1.0), ("theta", 1.0), ("x_T_dot", 0.1), ("theta_dot", 0.1)):
            if nm in self.state_names:
                qd[self.state_names.index(nm)] = w
        self.Q = _weight_matrix("Q", Q, nx, np.diag(qd))
        # a force input acts through 1 / m_T: the default R then weighs the same acceleration
        b = 1.0 / (plant.crane.m_T) if plant.trolley == "force" else 1.0
        self.R = _weight_matrix("R", R, 1, np.array([[0.01 / b**2]]))
        self.P = _weight_matrix("P", P, nx, check_positive("terminal_factor", terminal_factor) * self.Q)

    def _rk4_step(self, substeps):
        """One sample of the plant's CasADi right-hand side by ``substeps`` RK4 steps.

        Parameters
        ----------
        substeps : int
            RK4 steps per sample.

        Returns
        -------
        casadi.Function
            ``nmpc_step(x, u) -> x_next``.
        """
        plant = self.plant
        x = ca.SX.sym("x", plant.n_x)
        u = ca.SX.sym("u")
        p = ca.DM(plant.p)
        h = self.sample_time / substeps
        xk = x
        for _ in range(substeps):
            f = lambda z: plant.core.rhs(z, ca.vertcat(u, 0, 0), p)  # noqa: E731
            k1 = f(xk)
            k2 = f(xk + h / 2 * k1)
            k3 = f(xk + h / 2 * k2)
            k4 = f(xk + h * k3)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("nmpc_step", [x, u], [xk], ["x", "u"], ["x_next"])

    def _build_nlp(self, v_max, theta_max, solver):
        """The multiple-shooting NLP over the horizon and its variable bounds.

        Variables ``w = (vec X, vec U)`` with ``X`` the states at the ``N + 1`` shooting
        nodes and ``U`` the ``N`` held inputs; parameters ``(x0, x_ref, u_ref)``.

        Parameters
        ----------
        v_max, theta_max : float or None
            Bounds on ``|x_T_dot|`` [m/s] and ``|theta|`` [rad] at the nodes after the first.
        solver : {"ipopt", "sqpmethod"}
            NLP solver.
        """
        nx, N = self.plant.n_x, self.horizon_steps
        F = self.step.map(N)
        X = ca.MX.sym("X", nx, N + 1)
        U = ca.MX.sym("U", 1, N)
        x0 = ca.MX.sym("x0", nx)
        xr = ca.MX.sym("xr", nx)
        ur = ca.MX.sym("ur")
        E = X - ca.repmat(xr, 1, N + 1)
        Qd, Rd, Pd = ca.DM(self.Q), ca.DM(self.R), ca.DM(self.P)
        J = ca.sum2(ca.sum1(E[:, :N] * ca.mtimes(Qd, E[:, :N]))) + Rd[0, 0] * ca.sumsqr(U - ur)
        J = J + ca.mtimes([E[:, N].T, Pd, E[:, N]])
        g = [X[:, 0] - x0, ca.vec(F(X[:, :N], U) - X[:, 1:])]
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        lbx = -np.inf * np.ones((N + 1, nx))
        ubx = np.inf * np.ones((N + 1, nx))
        # the first node is fixed by the equality x_0 = x0: bounding it could make the NLP infeasible
        if v_max is not None:
            iv = self.plant.n_q
            lbx[1:, iv], ubx[1:, iv] = -check_positive("v_max", v_max), v_max
        if theta_max is not None:
            it = self.state_names.index("theta")
            lbx[1:, it], ubx[1:, it] = -check_positive("theta_max", theta_max), theta_max
        um = np.inf if self.u_max is None else self.u_max
        self._lbw = np.r_[lbx.ravel(), -um * np.ones(N)]
        self._ubw = np.r_[ubx.ravel(), um * np.ones(N)]
        self._nlp = ca.nlpsol("nmpc", solver, {"x": w, "f": J, "g": ca.vertcat(*g), "p": ca.vertcat(x0, xr, ur)},
                              _nlp_options(solver))
        self._ng = nx * (N + 1)

    def set_target(self, target):
        """Set the target trolley position (the target state is the static equilibrium there).

        Parameters
        ----------
        target : float
            Absolute trolley position [m].
        """
        # checked here so that a bad target is named "target", not static_equilibrium's "s"
        target = check_finite("target", target, unit="m")
        op = self._static_equilibrium(self.plant, target)
        self.target = target
        self.x_ref = op.x.copy()
        self.u_ref = float(op.u[0]) if self.plant.trolley == "force" else 0.0

    def reset(self):
        """Forget the warm start."""
        self._w0 = None
        self._lam_g = None
        self._lam_x = None
        self.last_solution = None

    def __call__(self, t, y):
        """The input at sample time ``t`` [s] from the measurements ``y``.

        Parameters
        ----------
        t : float
            Time [s].
        y : array_like
            Measurements in ``sensors`` order.

        Returns
        -------
        numpy.ndarray
        """
        y = np.asarray(y, dtype=float).ravel()
        x = np.asarray(self.state_estimate(t, y), dtype=float).ravel() if self.state_estimate else y
        return self.solve(x).u

    def solve(self, x):
        """Solve the nonlinear MPC problem at an absolute state.

        Parameters
        ----------
        x : array_like
            Absolute state (``state_names`` order).

        Returns
        -------
        MPCSolution
            ``states`` are absolute here.

        Raises
        ------
        GantryError
            If the NLP solver fails (e.g. infeasible bounds from this state).
        """
        import time

        x = np.asarray(x, dtype=float).ravel()
        nx, N = self.plant.n_x, self.horizon_steps
        if x.size != nx:
            raise GantryError("wrong state length", field="x", value=x.size, expected=str(nx))
        if self._w0 is None:
            Xg = np.tile(x, (N + 1, 1))
            w0 = np.r_[Xg.ravel(), np.zeros(N)]
            args = {}
        else:
            w0 = self._w0
            args = dict(lam_g0=self._lam_g, lam_x0=self._lam_x)
        t0 = time.perf_counter()
        sol = self._nlp(x0=w0, lbx=self._lbw, ubx=self._ubw, lbg=0.0, ubg=0.0,
                        p=np.r_[x, self.x_ref, self.u_ref], **args)
        dt = time.perf_counter() - t0
        st = self._nlp.stats()
        if not st["success"]:
            raise GantryError(f"nonlinear MPC failed ({st['return_status']})", field="NonlinearMPC",
                              value=st["return_status"], expected="a feasible problem from this state")
        w = np.asarray(sol["x"]).ravel()
        X = w[:self._ng].reshape(N + 1, nx)
        U = w[self._ng:]
        # shift for the warm start
        Xs = np.vstack([X[1:], X[-1:]])
        Us = np.r_[U[1:], U[-1]]
        self._w0 = np.r_[Xs.ravel(), Us]
        self._lam_g = np.asarray(sol["lam_g"]).ravel()
        self._lam_x = np.asarray(sol["lam_x"]).ravel()
        out = MPCSolution(np.array([U[0]]), U[:, None].copy(), X, float(sol["f"]), st["return_status"], dt)
        self.last_solution = out
        return out
