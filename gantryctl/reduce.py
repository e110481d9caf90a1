"""The reduced nonlinear crane plant on a modal basis of the frame.

The frame is reduced to its first ``n`` mass-normalised modes, optionally augmented with
static correction vectors for the load under the trolley (:mod:`gantryctl.basis`, DESIGN.md
physics decision 5); the NumPy reference equations are in :mod:`gantryctl.reference`.
The trolley couples to the modal coordinates ``eta`` through the mode shapes interpolated
at ``x_T`` with the element shape functions (Table 2.4), so the support displacement is a
smooth function of ``x_T`` inside each element that CasADi differentiates exactly.

The reduced nonlinear plant (:class:`ReducedPlant`) takes its equations from the one
symbolic source, :mod:`gantryctl.eom`: the crane model on the 12 DOFs of the element under
the trolley (``element_field``), with ``d = Phi_e eta``. The frame rows of eom's equations
are the element shape functions transposed times the contact force (``N^T F``,
docs/derivation.md Sec. 2-3), so the mass matrix of the modal system,
``[[I + Phi_e^T M_dd Phi_e, Phi_e^T M_dc], [M_cd Phi_e, M_cc]]``, is solved exactly by
a Woodbury elimination of size ``3 + n_c`` (contact acceleration plus crane coordinates)
instead of ``n + n_c``: an evaluation costs ``O(n)``, not ``O(n^3)``. ``tests/test_reduce.py``
checks the result against eom's monolithic model with ``modal_beam_field`` to round-off.

State order of the plant: ``q = (x_T, theta[, phi][, delta], eta_1..eta_n)`` and
``x = (q, q_dot)``. SI units: [m], [rad], [kg], [N], [s]; the modal coordinates are in
[m kg^0.5] (mass-normalised shapes).
"""

from __future__ import annotations

import dataclasses
import math
import threading

import casadi as ca
import numpy as np

from .eom import CRANE_PARAM_NAMES, CraneParams, build_crane_model, element_field, point_field, static_stretch
from .basis import ModalBasis, _count, modal_basis  # noqa: F401 (modal_basis re-exported)
from .coupled import crossing_time as one_crossing_rule, first_root
from .errors import GantryError, SimulationError, check_positive
from .integrate import rk_step, tableau

__all__ = [
    "ModalBasis",
    "modal_basis",
    "ReducedPlant",
    "reference_rhs",
    "INTEGRATION_METHODS",
]


def __getattr__(name):
    # the NumPy reference equations live in their own module (verification only)
    if name == "reference_rhs":
        from .reference import reference_rhs
        return reference_rhs
    raise AttributeError(name)

_XYZ = "xyz"
# element DOFs that move the contact point (torsion rx, local 3 and 9, does not)
_MOVING = (0, 1, 2, 4, 5, 6, 7, 8, 10, 11)


# ----------------------------------------------------------------------------------------
# compiled core of the reduced plant (cached per size and options)
# ----------------------------------------------------------------------------------------
class _Core:
    """CasADi Functions of the reduced plant for (n, n_el, options); parameters in ``p``.

    ``p = (crane params (8), x_node (nn), vec Phi_top (6 nn x n), omega^2 (n), c (n))``.
    """

    def __init__(self, n, ne, rigid_cable, planar, trolley):
        self.n, self.ne = n, ne
        self.rigid = n == 0
        self.em = build_crane_model(None if self.rigid else element_field(), rigid_cable=rigid_cable,
                                    planar=planar, trolley=trolley)
        self.accel = trolley == "acceleration"
        self.n_c = self.em.n_c
        self.n_q = self.n_c + n
        self.n_x = 2 * self.n_q
        nn = ne + 1
        self.n_p = len(CRANE_PARAM_NAMES) + (0 if self.rigid else nn + 6 * nn * n + 2 * n)
        self._lock = threading.RLock()
        self._integrators = {}
        self._funs = None
        self._build_element_functions()
        if not self.rigid:
            self._build_element_shapes()

    def _get(self, name):
        with self._lock:
            if self._funs is None:
                self._funs = self._build()
            return self._funs[name]

    @property
    def rhs(self):
        """``(x, u, p) -> xdot`` of the nonlinear plant (built on first use)."""
        return self._get("rhs")

    @property
    def contact(self):
        """``(x, p) -> (u_T, v_T, w_T, x_p, y_p, z_p)``: support displacement and payload position."""
        return self._get("contact")

    @property
    def contact_jac(self):
        """``(x, p) -> (contact, d contact / dx)``."""
        return self._get("contact_jac")

    # -- symbolic pieces ----------------------------------------------------------------
    def _unpack(self, p):
        n, ne = self.n, self.ne
        nn = ne + 1
        k = len(CRANE_PARAM_NAMES)
        pc = p[:k]
        if self.rigid:
            return pc, None, None, None, None
        xn = p[k:k + nn]
        k += nn
        Phi = ca.reshape(p[k:k + 6 * nn * n], 6 * nn, n)
        k += 6 * nn * n
        return pc, xn, Phi, p[k:k + n], p[k + n:k + 2 * n]

    def _gather_expr(self, x_T, p):
        """Element data at ``x_T``: ``g = (x0, L, vec Pe[moving rows])`` by exact 0/1 indicator sums."""
        ne, n = self.ne, self.n
        _, xn, Phi, _, _ = self._unpack(p)
        inds = []
        for e in range(ne):
            left = 1 if e == 0 else (x_T >= xn[e])
            right = 1 if e == ne - 1 else (x_T < xn[e + 1])
            inds.append(left * right)
        rows = []
        for r in _MOVING:  # torsion rows stay structurally zero
            row = 0
            for e in range(ne):
                row = row + inds[e] * Phi[6 * e + r, :]
            rows.append(row)
        x0 = sum(inds[e] * xn[e] for e in range(ne))
        L = sum(inds[e] * (xn[e + 1] - xn[e]) for e in range(ne))
        return ca.vertcat(x0, L, ca.vec(ca.vertcat(*rows)))

    @property
    def n_g(self):
        """Length of the element data vector ``g``."""
        return 2 + len(_MOVING) * self.n

    def _rhs_elem_expr(self, x, u, p, g):
        """``xdot`` and the contact outputs with the element under the trolley given by ``g``.

        The crane is evaluated on the contact point's motion (:func:`gantryctl.eom.point_field`):
        displacement, slope and curvature of the support under the trolley and their rates,
        ``(N, N', N'') Phi_e eta``. Its first three rows are then the contact force itself,
        so the contact mass is the crane's own 3 x 3 block (``(m_T + m_p) I_3``) instead of
        the element form's ``N^+ M N^+T`` with ``N^+ = (N N^T)^-1 N``: the same equations
        (``tests/test_reduce.py`` checks them against eom's monolithic model to round-off)
        in fewer than half the instructions.
        """
        SX = ca.SX
        n, n_c, n_q = self.n, self.n_c, self.n_q
        c, cd = x[:n_c], x[n_q:n_q + n_c]
        eta, etad = x[n_c:n_q], x[n_q + n_c:]
        pc, _, _, w2, cm = self._unpack(p)
        x0, L = g[0], g[1]
        Pm = ca.reshape(g[2:], len(_MOVING), n)
        Pe = SX.zeros(12, n)
        for i, r in enumerate(_MOVING):
            Pe[r, :] = Pm[i, :]
        z_m = cm * etad + w2 * eta
        d, dd = ca.mtimes(Pe, eta), ca.mtimes(Pe, etad)
        x_T = c[0]
        Ns = self._shapes(x_T, ca.vertcat(x0, L))  # N, N', N'' (3 x 12 each) at x_T

        def point(v):
            return ca.vertcat(*(ca.mtimes(D, v) for D in Ns))

        pm = self.pm
        qp, qdp = ca.vertcat(point(d), c), ca.vertcat(point(dd), cd)
        pe = ca.vertcat(pc, x_T)  # x_bar = x_T: the crane sees the point's own motion
        M = pm.mass(qp, pe)
        h = pm.bias(qp, qdp, pe)
        Q = ca.mtimes(pm.input_map(qp, pe), u)
        # rows and columns 3..8 (slope, curvature) carry (x_T - x_bar) = 0: only the
        # contact point's translation (rows 0..2) and the crane coordinates remain
        F0 = Q[:3] - h[:3]  # contact force on the frame, accelerations excluded
        Mb = M[:3, :3]
        X = M[:3, 9:]
        G = ca.mtimes(Ns[0], Pe)  # 3 x n: mode translations at the trolley
        W = ca.mtimes(G, G.T)
        Gz = ca.mtimes(G, z_m)
        r_c = Q[9:] - h[9:]
        Mcc = M[9:, 9:]
        if self.accel:
            free = list(range(1, n_c))
            a_x = u[0]
            Xf, Xk = X[:, free], X[:, 0]
            A = ca.blockcat([[SX.eye(3) + ca.mtimes(W, Mb), ca.mtimes(W, Xf)], [Xf.T, Mcc[free, free]]])
            b = ca.vertcat(ca.mtimes(W, F0 - Xk * a_x) - Gz, r_c[free] - Mcc[free, 0] * a_x)
            sol = ca.solve(A, b)
            bT = sol[:3]
            cdd = ca.vertcat(a_x, sol[3:])
        else:
            A = ca.blockcat([[SX.eye(3) + ca.mtimes(W, Mb), ca.mtimes(W, X)], [X.T, Mcc]])
            b = ca.vertcat(ca.mtimes(W, F0) - Gz, r_c)
            sol = ca.solve(A, b)
            bT, cdd = sol[:3], sol[3:]
        F = F0 - ca.mtimes(Mb, bT) - ca.mtimes(X, cdd)  # contact force incl. the inertia of the contact point
        etadd = ca.mtimes(G.T, F) - z_m
        xdot = ca.vertcat(cd, etad, cdd, etadd)
        rT, rp = self.em.positions(ca.vertcat(d, c), ca.vertcat(pc, x0, L))
        return xdot, ca.vertcat(rT - ca.vertcat(c[0], 0, 0), rp)

    def _build_element_shapes(self):
        """``pm`` (the crane on the point field) and ``_shapes(x_T, (x0, L)) -> (N, N', N'')``."""
        self.pm = build_crane_model(point_field(), options=self.em.options)
        self._shapes = self.em.field.shapes()

    def _build(self):
        SX = ca.SX
        em = self.em
        x = SX.sym("x", self.n_x)
        u = SX.sym("u", 3)
        p = SX.sym("p", self.n_p)
        if self.rigid:
            c = x[:self.n_c]
            xdot, _ = em.rhs(x, u, p, SX(0, 1))
            rT, rp = em.positions(c, p)
            funs = self._pack_functions(x, u, p, xdot, ca.vertcat(rT - ca.vertcat(c[0], 0, 0), rp))
            funs["gather"] = funs["rhs_elem"] = None
            return funs
        g = self._gather_expr(x[0], p)
        xdot, contact = self._rhs_elem_expr(x, u, p, g)
        funs = self._pack_functions(x, u, p, ca.cse(xdot), contact)
        gs = SX.sym("g", self.n_g)
        xdot_e, _ = self._rhs_elem_expr(x, u, p, gs)
        xT = SX.sym("x_T")
        funs["gather"] = ca.Function("gather", [xT, p], [self._gather_expr(xT, p)], ["x_T", "p"], ["g"])
        funs["rhs_elem"] = ca.Function("reduced_rhs_elem", [x, u, p, gs], [ca.cse(xdot_e)],
                                       ["x", "u", "p", "g"], ["xdot"])
        return funs

    @staticmethod
    def _pack_functions(x, u, p, xdot, contact):
        return {"rhs": ca.Function("reduced_rhs", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"]),
                "contact": ca.Function("contact", [x, p], [contact], ["x", "p"], ["uvw_T_r_p"]),
                "contact_jac": ca.Function("contact_jac", [x, p], [contact, ca.jacobian(contact, x)],
                                           ["x", "p"], ["contact", "jac"])}

    def _build_element_functions(self):
        """Exact Jacobians of eom's equations on the element (or rigid) model at rest."""
        em = self.em
        with _CORES_LOCK:
            funs = _ELEM_FUNS.get(id(em))
            if funs is None or funs[0] is not em:
                sy = em.symbols
                qd0 = ca.SX.zeros(sy.qd.numel())
                h0 = ca.substitute(sy.h, sy.qd, qd0)
                gen = h0 - ca.mtimes(sy.B, sy.u)  # static generalized residual (force units)
                K = ca.substitute(ca.jacobian(sy.h - ca.mtimes(sy.B, sy.u), sy.q), sy.qd, qd0)
                C = ca.substitute(ca.jacobian(sy.h, sy.qd), sy.qd, qd0)
                funs = (em, ca.Function("elem_static", [sy.q, sy.u, sy.p], [gen]),
                        ca.Function("elem_lin", [sy.q, sy.u, sy.p], [sy.M, K, C, sy.B, gen]))
                _ELEM_FUNS[id(em)] = funs
        self.elem_static, self.elem_lin = funs[1], funs[2]

    # -- integration --------------------------------------------------------------------
    #: compiler flags of the reduced plant's native copies (part of their cache key)
    JIT_FLAGS = ("-O3", "-march=native")

    def compiled(self, name, jit):
        """Function ``name`` ("rhs", "gather", "rhs_elem"), or its natively compiled copy.

        The copy comes from :func:`gantryctl.compiled.native`: C generated once into a
        temporary folder, compiled with gcc ``JIT_FLAGS`` and kept in the on-disk cache
        (:func:`gantryctl.compiled.cache_dir`), so later processes load it without
        generating C or running the compiler, and nothing is written to the working
        directory. It evaluates (also inside the MX step Functions) but has no
        derivatives; differentiate the interpreted Function (``jit=False``).

        Parameters
        ----------
        name : str
            Which Function.
        jit : bool
            False returns the interpreted Function.

        Returns
        -------
        casadi.Function or None
            None when the plant has no such Function (``gather`` of a rigid frame).
        """
        f = self._get(name)
        if not jit or f is None:
            return f
        with self._lock:
            fun = self._integrators.get(("jit", name))
            if fun is None:
                from .compiled import native

                fun = native(f, flags=self.JIT_FLAGS)
                self._integrators[("jit", name)] = fun
            return fun

    def _mx_gather(self, x_T, p):
        """Element data ``g`` at ``x_T`` by symbolic indexing into ``p`` (MX; copies, no sums)."""
        ne, n = self.ne, self.n
        nn = ne + 1
        k = len(CRANE_PARAM_NAMES)
        e = 0
        for j in range(1, ne):
            e = e + (x_T >= p[k + j])
        base = np.array([k + nn + 6 * 0 + r + 6 * nn * j for j in range(n) for r in _MOVING], dtype=float)
        idx = ca.DM(base) + 6 * e
        x0 = p[k + e]
        L = p[k + e + 1] - x0
        return ca.vertcat(x0, L, p[idx])

    def step(self, method, jit=False):
        """One fixed step ``(x, u, p, dt) -> x_next`` (cached).

        The element under the trolley is taken at the start of the step and held over
        its stages, so each step integrates a smooth right-hand side. If the trolley is
        predicted (quadratic in time from ``x_T``, its rate and its acceleration) to cross
        a node of the top beam within the step, the step is split at the crossing (the
        predicted time refined by one Newton step on the integrated trajectory) and
        finished on the next element (a short-circuit ``if_else``: only such steps cost
        three sub-steps). This keeps the method's order where the FE field's derivatives jump at
        the nodes (``u'`` of the linear axial interpolation, ``v''``, ``w''``).
        """
        key = ("step", method, bool(jit))
        with self._lock:
            fun = self._integrators.get(key)
            if fun is not None:
                return fun
            MX = ca.MX
            x = MX.sym("x", self.n_x)
            u = MX.sym("u", 3)
            p = MX.sym("p", self.n_p)
            h = MX.sym("dt")
            _tableau(method)

            def rk(x0, hh, f, k1=None):
                return rk_step(lambda xi, i: f(xi), x0, hh, method, k1)

            if self.rigid:
                rhs = self.compiled("rhs", jit)
                x_next = rk(x, h, lambda xi: rhs(xi, u, p))
            else:
                fe = self.compiled("rhs_elem", jit)
                gat = self._mx_gather
                nn = self.ne + 1
                k = len(CRANE_PARAM_NAMES)
                xa0, xb1 = p[k], p[k + nn - 1]  # the beam ends: no crossing there (extrapolate)
                # a trolley sitting on a node (a round-number trajectory lands on them at
                # step boundaries) takes the element it is moving into
                nudge = 1e-12 * (xb1 - xa0) * ca.if_else(x[self.n_q] >= 0, 1.0, -1.0)
                g0 = gat(x[0] + nudge, p)
                k1 = fe(x, u, p, g0)
                # the two branches as Functions of (x, u, p, dt, k1, g0): a short-circuit
                # ``ca.if_else`` on expressions would rebuild them from the symbolic
                # primitives and evaluate the gather and the first stage again in the branch
                k1s = MX.sym("k1", self.n_x)
                g0s = MX.sym("g0", self.n_g)
                full = ca.Function("full_step", [x, u, p, h, k1s, g0s],
                                   [rk(x, h, lambda xi: fe(xi, u, p, g0s), k1s)])
                xl, L = g0s[0], g0s[1]
                xr = xl + L
                xT, v, acc = x[0], x[self.n_q], k1s[self.n_q]
                thr = 1e-9 * h

                def crossing_time(xl, xr, L, acc):
                    tr = ca.if_else(xr < xb1 - 1e-9 * L, first_root(0.5 * acc, v, xT - xr, thr), ca.inf)
                    tl = ca.if_else(xl > xa0 + 1e-9 * L, first_root(0.5 * acc, v, xT - xl, thr), ca.inf)
                    return tr, tl

                tr, tl = crossing_time(xl, xr, L, acc)
                node = ca.if_else(tr <= tl, xr, xl)
                pos = ca.if_else(tr <= tl, xr + 1e-9 * L, xl - 1e-9 * L)
                # the one crossing rule (coupled.crossing_time): the quadratic prediction
                # refined by one Newton step on the integrated trajectory
                ta = one_crossing_rule(node, h, xT, v, acc, lambda tau: (lambda xa: (xa[0], xa[self.n_q]))(
                    rk(x, tau, lambda xi: fe(xi, u, p, g0s), k1s)), L)
                xa = rk(x, ta, lambda xi: fe(xi, u, p, g0s), k1s)
                g1 = gat(pos, p)
                xb = rk(xa, h - ta, lambda xi: fe(xi, u, p, g1))
                split = ca.Function("split_step", [x, u, p, h, k1s, g0s], [xb])
                switch = ca.Function.if_else("crossing_switch", split, full)
                tr0, tl0 = crossing_time(g0[0], g0[0] + g0[1], g0[1], k1[self.n_q])
                x_next = switch(ca.fmin(tr0, tl0) < h, x, u, p, h, k1, g0)
            fun = ca.Function(f"{method}_step", [x, u, p, h], [x_next], ["x", "u", "p", "dt"], ["x_next"])
            self._integrators[key] = fun
            return fun

    def integrator(self, n_steps, substeps, jit, method="rk4"):
        """``(x0, U, p, dt) -> X``: ``n_steps`` samples of ``substeps`` fixed steps (mapaccum)."""
        key = (int(n_steps), int(substeps), bool(jit), method)
        step = self.step(method, jit)
        with self._lock:
            fun = self._integrators.get(key)
            if fun is not None:
                return fun
            if substeps > 1:
                x = ca.MX.sym("x", self.n_x)
                u = ca.MX.sym("u", 3)
                p = ca.MX.sym("p", self.n_p)
                dt = ca.MX.sym("dt")
                xk = x
                for _ in range(substeps):
                    xk = step(xk, u, p, dt / substeps)
                sample = ca.Function("sample", [x, u, p, dt], [xk])
            else:
                sample = step
            acc = sample.mapaccum("acc", key[0])
            X0 = ca.MX.sym("x0", self.n_x)
            U = ca.MX.sym("U", 3, key[0])
            P = ca.MX.sym("p", self.n_p)
            DT = ca.MX.sym("dt")
            Xs = acc(X0, U, ca.repmat(P, 1, key[0]), ca.repmat(DT, 1, key[0]))
            fun = ca.Function(f"reduced_integrate_{key[0]}x{key[1]}_{method}", [X0, U, P, DT], [Xs],
                              ["x0", "U", "p", "dt"], ["X"])
            self._integrators[key] = fun
            return fun

    def native_roll(self, method, substeps=1):
        """The step ``(x, u, dt, p) -> x_next`` compiled and looped natively
        (:class:`~gantryctl.coupled.NativeRoll`), or None without a compiler.

        The parameters are an input (one library for every parameter value); one roll
        per method, substeps and thread. The library itself is cached on disk.
        """
        from .coupled import NativeRoll, shared

        def build():
            step = self.step(method, False)
            x, u, h, pv = ca.MX.sym("x", self.n_x), ca.MX.sym("u", 3), ca.MX.sym("dt"), ca.MX.sym("p", self.n_p)
            xk = x
            for _ in range(int(substeps)):
                xk = step(xk, u, pv, h / substeps)
            roll = NativeRoll(ca.Function("reduced_step_p", [x, u, h, pv], [xk]),
                              f"gantry_reduced_{self.n}_{self.ne}_{method}")
            return roll if roll.native else False

        return shared(("reduced_roll", self, method, int(substeps)), build) or None

    def contact_map(self):
        """Compiled ``contact`` over the rows of a state matrix (:class:`~gantryctl.coupled.NativeMap`)."""
        from .coupled import NativeMap, shared

        def build():
            x, p, h = ca.MX.sym("x", self.n_x), ca.MX.sym("p", self.n_p), ca.MX.sym("h")
            return NativeMap(ca.Function("reduced_contact", [x, p, h], [self.contact(x, p)]),
                             f"gantry_reduced_contact_{self.n}_{self.ne}")

        return shared(("reduced_contact", self), build)

    def integrator_fixed_p(self, n_steps, substeps, jit, method, p):
        """``(x0, U, dt) -> X`` like :meth:`integrator` with the parameters ``p`` built in.

        ``mapaccum`` maps every input, so :meth:`integrator` copies ``p`` (about 1.4k
        numbers for 20 modes) into a matrix of ``n_steps`` columns on each call and each
        step reads its own column; a constant stays in cache. Cached for the last few ``p``.
        """
        n = int(n_steps)
        step = self.step(method, jit)
        pv = np.ascontiguousarray(p, dtype=float).ravel()
        key = (n, int(substeps), bool(jit), method, pv.tobytes())
        with self._lock:
            cache = self._integrators.setdefault("fixed_p", {})
            fun = cache.get(key)
            if fun is not None:
                return fun
            x = ca.MX.sym("x", self.n_x)
            u = ca.MX.sym("u", 3)
            dt = ca.MX.sym("dt")
            pc = ca.DM(pv)
            xk = x
            for _ in range(int(substeps)):
                xk = step(xk, u, pc, dt / substeps)
            acc = ca.Function("sample", [x, u, dt], [xk]).mapaccum("acc", n)
            X0 = ca.MX.sym("x0", self.n_x)
            U = ca.MX.sym("U", 3, n)
            DT = ca.MX.sym("dt")
            fun = ca.Function(f"reduced_integrate_{n}x{int(substeps)}_{method}_p", [X0, U, DT],
                              [acc(X0, U, ca.repmat(DT, 1, n))], ["x0", "U", "dt"], ["X"])
            if len(cache) >= 8:
                cache.pop(next(iter(cache)))
            cache[key] = fun
            return fun


#: Fixed-step explicit Runge-Kutta methods of the simulator.
INTEGRATION_METHODS = ("rk4", "dop853")
# stability limits on the imaginary axis, |R(i y)| <= 1 for y below (computed from the tableaus)
_STABILITY = {"rk4": 2.82, "dop853": 5.95}


def _tableau(method):
    """Butcher tableau ``(A, b, c)`` of a fixed-step method (see :func:`gantryctl.integrate.tableau`)."""
    return tableau(method)


_CORES = {}
_ELEM_FUNS = {}
_CORES_LOCK = threading.RLock()


def _core(n, ne, rigid_cable, planar, trolley):
    key = (n, ne, bool(rigid_cable), bool(planar), trolley)
    with _CORES_LOCK:
        core = _CORES.get(key)
        if core is None:
            core = _Core(n, ne, rigid_cable, planar, trolley)
            _CORES[key] = core
        return core


# ----------------------------------------------------------------------------------------
# the reduced nonlinear plant
# ----------------------------------------------------------------------------------------
class ReducedPlant:
    """Trolley with a swinging payload on the modally reduced frame (nonlinear plant).

    Parameters
    ----------
    basis : ModalBasis or None
        Reduced frame; ``None`` means a rigid frame (no modal coordinates).
    crane : CraneParams
        Trolley, cable and payload parameters.
    planar : bool, optional
        Swing in the x-y plane only (``phi`` removed), as in thesis chapter 6.
    rigid_cable : bool, optional
        Inextensible cable (``delta`` removed).
    trolley : {"force", "acceleration"}, optional
        ``u[0]`` is the drive force ``f_x`` [N] or the prescribed trolley acceleration
        ``a_x`` [m/s^2].
    inputs : sequence of str, optional
        Control inputs exposed by :meth:`to_nlsys` and the linearization, from
        ``("f_x" | "a_x", "f_z", "f_h")``; default the first only.
    outputs : sequence of str, optional
        Output names (see :attr:`available_outputs`); default
        ``x_T, theta[, phi][, delta], cp_x, cp_y, cp_z`` (crane only for a rigid frame).
    nodes : sequence of str or int, optional
        Further frame nodes whose displacements are available as outputs
        ``<label>_x``, ``<label>_y``, ``<label>_z`` [m].

    Notes
    -----
    States ``x = (x_T, theta[, phi][, delta], eta_1..eta_n, x_T_dot, ..., eta_n_dot)``.
    The equations are eom's (the element-field model with ``d = Phi_e(x_T) eta``) plus
    the reduced frame ``eta_ddot + c eta_dot + omega^2 eta``. The frame's own weight is
    not applied: displacements are measured from the unloaded frame, as in thesis
    Eq. 42.
    """

    def __init__(self, basis, crane, *, planar=False, rigid_cable=False, trolley="force", inputs=None,
                 outputs=None, nodes=()):
        if basis is not None and not isinstance(basis, ModalBasis):
            raise GantryError("must be a ModalBasis or None (rigid frame)", field="basis",
                              value=type(basis).__name__, expected="ModalBasis from modal_basis()")
        if not isinstance(crane, CraneParams):
            raise GantryError("must be a CraneParams", field="crane", value=type(crane).__name__,
                              expected="CraneParams")
        if trolley not in ("force", "acceleration"):
            raise GantryError("unknown trolley mode", field="trolley", value=trolley,
                              expected="'force' or 'acceleration'")
        self.basis = basis
        self.crane = crane
        self.planar = bool(planar)
        self.rigid_cable = bool(rigid_cable)
        self.trolley = trolley
        n = 0 if basis is None else basis.n
        ne = 0 if basis is None else basis.top_x.size - 1
        self.core = _core(n, ne, self.rigid_cable, self.planar, trolley)
        em = self.core.em
        self.n_modes = n
        self.crane_names = tuple(em.crane_names)
        self.n_c = len(self.crane_names)
        self.q_names = self.crane_names + tuple(f"eta_{i + 1}" for i in range(n))
        self.state_names = self.q_names + tuple(f"{nm}_dot" for nm in self.q_names)
        self.n_q, self.n_x = len(self.q_names), 2 * len(self.q_names)
        self.all_input_names = tuple(em.input_names)
        self.input_names = self._pick_inputs(inputs)
        self._node_labels, self._node_rows = self._nodes(nodes)
        self.available_outputs = self._available_outputs()
        self.output_names = self._pick_outputs(outputs)
        self.p = self.pack(crane)

    # -- setup --------------------------------------------------------------------------
    def _pick_inputs(self, inputs):
        allowed = self.all_input_names
        if inputs is None:
            return allowed[:1]
        names = (inputs,) if isinstance(inputs, str) else tuple(inputs)
        for nm in names:
            if nm not in allowed:
                raise GantryError("unknown input", field="inputs", value=nm, expected="one of " + ", ".join(allowed))
            if nm == "f_h" and self.rigid_cable:
                raise GantryError("a hoist force needs an elastic cable", field="inputs", value=nm,
                                  expected="rigid_cable=False")
        if len(set(names)) != len(names) or not names:
            raise GantryError("inputs must be distinct and not empty", field="inputs", value=names)
        return names

    def _nodes(self, nodes):
        if self.basis is None:
            if nodes:
                raise GantryError("a rigid frame has no node displacements", field="nodes", value=list(nodes))
            return (), np.zeros((0, 0))
        fr = self.basis.frame
        labels, rows = ["cp"], [self.basis.node_translations(fr.cp_node)]
        for nd in (nodes,) if isinstance(nodes, (str, int)) else tuple(nodes):
            if isinstance(nd, str):
                idx = fr.node_index(nd)
                lab = nd
            else:
                idx = int(nd)
                if not 0 <= idx < fr.n_nodes:
                    raise GantryError("unknown node", field="nodes", value=nd, expected=f"0..{fr.n_nodes - 1}")
                lab = fr.node_labels[idx]
            if lab in labels:
                continue
            labels.append(lab)
            rows.append(self.basis.node_translations(idx))
        return tuple(labels), np.concatenate(rows, axis=0)

    def _available_outputs(self):
        out = list(self.q_names) + [f"{nm}_dot" for nm in self.q_names]
        out += ["u_T", "v_T", "w_T", "x_p", "y_p", "z_p"]
        for lab in self._node_labels:
            out += [f"{lab}_{a}" for a in _XYZ]
        return tuple(out)

    def _pick_outputs(self, outputs):
        if outputs is None:
            names = self.crane_names + (("cp_x", "cp_y", "cp_z") if self.basis is not None else ())
        else:
            names = (outputs,) if isinstance(outputs, str) else tuple(outputs)
        for nm in names:
            if nm not in self.available_outputs:
                raise GantryError("unknown output", field="outputs", value=nm,
                                  expected="one of " + ", ".join(self.available_outputs[:12])
                                           + (", ..." if len(self.available_outputs) > 12 else ""))
        if not names:
            raise GantryError("no outputs", field="outputs", value=names, expected="at least one name")
        return names

    def pack(self, crane=None):
        """The parameter vector of the compiled functions.

        Parameters
        ----------
        crane : CraneParams, optional
            Crane parameters (default: the plant's).

        Returns
        -------
        numpy.ndarray
        """
        crane = self.crane if crane is None else crane
        if not isinstance(crane, CraneParams):
            raise GantryError("must be a CraneParams", field="crane", value=type(crane).__name__,
                              expected="CraneParams")
        pc = self.core.em.pack_params(crane, np.zeros(self.core.em.field.n_params)
                                      if self.basis is None else [0.0, 1.0])[:len(CRANE_PARAM_NAMES)]
        if self.basis is None:
            return pc
        b = self.basis
        return np.concatenate([pc, b.top_x, b.top_shapes.flatten(order="F"), b.omega**2, b.damping])

    def with_crane(self, crane=None, **changes):
        """The same plant with other crane parameters (shares the compiled functions).

        Parameters
        ----------
        crane : CraneParams, optional
            New parameters; default the plant's.
        **changes
            Fields of ``CraneParams`` to replace (``m_p=200.0``, ``l_p=3.0``, ...).

        Returns
        -------
        ReducedPlant
        """
        crane = self.crane if crane is None else crane
        if changes:
            crane = dataclasses.replace(crane, **changes)
        new = object.__new__(ReducedPlant)
        new.__dict__.update(self.__dict__)
        new.crane = crane
        new.p = new.pack(crane)
        return new

    def with_outputs(self, outputs=None, inputs=None):
        """The same plant with other outputs and/or inputs.

        Parameters
        ----------
        outputs : sequence of str, optional
            New output names (default: keep).
        inputs : sequence of str, optional
            New input names (default: keep).

        Returns
        -------
        ReducedPlant
        """
        new = object.__new__(ReducedPlant)
        new.__dict__.update(self.__dict__)
        if inputs is not None:
            new.input_names = new._pick_inputs(inputs)
        if outputs is not None:
            new.output_names = new._pick_outputs(outputs)
        return new

    # -- evaluation ---------------------------------------------------------------------
    def index(self, name):
        """Position of a state by name.

        Parameters
        ----------
        name : str
            State name, e.g. ``"theta"`` or ``"eta_3_dot"``.

        Returns
        -------
        int
        """
        try:
            return self.state_names.index(name)
        except ValueError:
            raise GantryError("unknown state", field="state", value=name,
                              expected="one of " + ", ".join(self.state_names[:8]) + ", ...") from None

    def full_input(self, u):
        """Expand control inputs (in ``input_names`` order) to eom's three inputs.

        Parameters
        ----------
        u : array_like
            Shape ``(n_u,)`` or ``(n_u, N)``.

        Returns
        -------
        numpy.ndarray
            Shape ``(3,)`` or ``(3, N)``.
        """
        u = np.asarray(u, dtype=float)
        lead = u.shape[0] if u.ndim else 1
        if lead != len(self.input_names):
            raise GantryError("wrong number of inputs", field="u", value=lead,
                              expected=f"{len(self.input_names)} ({', '.join(self.input_names)})")
        out = np.zeros((3,) + u.shape[1:])
        for j, nm in enumerate(self.input_names):
            out[self.all_input_names.index(nm)] = u[j] if u.ndim else u
        return out

    def xdot(self, x, u3=None, crane=None):
        """State derivative at one state.

        Parameters
        ----------
        x : array_like
            State, length ``n_x``.
        u3 : array_like, optional
            eom's three inputs ``(f_x | a_x, f_z, f_h)``; zero if omitted.
        crane : CraneParams, optional
            Override the crane parameters.

        Returns
        -------
        numpy.ndarray
        """
        u3 = np.zeros(3) if u3 is None else np.asarray(u3, dtype=float)
        p = self.p if crane is None else self.pack(crane)
        return np.asarray(self.core.rhs(np.asarray(x, dtype=float), u3, p)).ravel()

    def rest_state(self, x_T, *, eta=None):
        """State of the hanging payload at rest at ``x_T`` (static stretch, no swing).

        Parameters
        ----------
        x_T : float
            Trolley position [m].
        eta : array_like, optional
            Modal coordinates (default zero: the undeformed frame; see
            ``linearize.static_equilibrium`` for the deflected one).

        Returns
        -------
        numpy.ndarray
        """
        x = np.zeros(self.n_x)
        x[0] = float(x_T)
        if "delta" in self.crane_names:
            x[self.crane_names.index("delta")] = static_stretch(self.crane)
        if eta is not None:
            x[self.n_c:self.n_q] = np.asarray(eta, dtype=float).ravel()
        return x

    def outputs_of(self, X, U3=None):
        """Outputs for states (and inputs).

        Parameters
        ----------
        X : array_like
            States, shape ``(n_x,)`` or ``(N, n_x)``.
        U3 : array_like, optional
            Inputs; unused (the outputs do not depend on them), kept for symmetry.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_y,)`` or ``(N, n_y)``.
        """
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X2 = np.atleast_2d(X)
        cols = {}
        nq = self.n_q
        for j, nm in enumerate(self.q_names):
            cols[nm] = X2[:, j]
            cols[f"{nm}_dot"] = X2[:, nq + j]
        need_contact = any(nm in ("u_T", "v_T", "w_T", "x_p", "y_p", "z_p") for nm in self.output_names)
        if need_contact:
            if X2.shape[0] > 1:
                Cv = self.core.contact_map()(X2, np.ascontiguousarray(self.p, dtype=float)).T
            else:
                Cv = np.asarray(self.core.contact(X2.T, self.p)).reshape(6, -1)
            for k, nm in enumerate(("u_T", "v_T", "w_T", "x_p", "y_p", "z_p")):
                cols[nm] = Cv[k]
        if self._node_labels:
            Y = X2[:, self.n_c:nq] @ self._node_rows.T
            for i, lab in enumerate(self._node_labels):
                for a in range(3):
                    cols[f"{lab}_{_XYZ[a]}"] = Y[:, 3 * i + a]
        out = np.column_stack([cols[nm] for nm in self.output_names])
        return out[0] if single else out

    def output_jacobian(self, x):
        """Exact output Jacobian ``C = dy/dx`` at a state (``D = 0``).

        Parameters
        ----------
        x : array_like
            State, length ``n_x``.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_y, n_x)``.
        """
        x = np.asarray(x, dtype=float)
        rows = []
        need_contact = any(nm in ("u_T", "v_T", "w_T", "x_p", "y_p", "z_p") for nm in self.output_names)
        Jc = np.asarray(self.core.contact_jac(x, self.p)[1]) if need_contact else None
        for nm in self.output_names:
            r = np.zeros(self.n_x)
            if nm in self.state_names:
                r[self.state_names.index(nm)] = 1.0
            elif nm in ("u_T", "v_T", "w_T", "x_p", "y_p", "z_p"):
                r = Jc[("u_T", "v_T", "w_T", "x_p", "y_p", "z_p").index(nm)]
            else:
                lab, ax = nm.rsplit("_", 1)
                i = self._node_labels.index(lab)
                r[self.n_c:self.n_q] = self._node_rows[3 * i + _XYZ.index(ax)]
            rows.append(r)
        return np.array(rows)

    # -- linearization at rest ------------------------------------------------------------
    def _element_maps(self, x):
        """(P, q_el, (x0, L)) for the element under the trolley at state x."""
        n, nc = self.n_modes, self.n_c
        q = np.asarray(x, dtype=float)[:self.n_q]
        if n == 0:
            return np.eye(nc), q.copy(), None
        b = self.basis
        e, _, L = b.locate(q[0], extrapolate=True)
        Pe = b.element_shapes(int(e[0]))
        P = np.zeros((12 + nc, nc + n))
        P[:12, nc:] = Pe
        P[12:, :nc] = np.eye(nc)
        return P, np.r_[Pe @ q[nc:], q[:nc]], (float(b.top_x[int(e[0])]), float(L[0]))

    def _p_el(self, crane, geom):
        pc = self.pack(crane)[:len(CRANE_PARAM_NAMES)]
        return pc if geom is None else np.r_[pc, geom[0], geom[1]]

    def static_residual(self, x, u3=None, *, crane=None):
        """Generalized-force residual at rest, ``h(q, 0) - B(q) u + (frame terms)``.

        Parameters
        ----------
        x : array_like
            State (the rates are ignored).
        u3 : array_like, optional
            eom's three inputs; zero if omitted.
        crane : CraneParams, optional
            Override the crane parameters.

        Returns
        -------
        numpy.ndarray
            One entry per coordinate of ``q`` [N, N m, N kg^-0.5]; zero at an equilibrium.
        """
        crane = self.crane if crane is None else crane
        x = np.asarray(x, dtype=float)
        u3 = np.zeros(3) if u3 is None else np.asarray(u3, dtype=float)
        P, q_el, geom = self._element_maps(x)
        R = P.T @ np.asarray(self.core.elem_static(q_el, u3, self._p_el(crane, geom))).ravel()
        if self.n_modes:
            R[self.n_c:] += self.basis.omega**2 * x[self.n_c:self.n_q]
        return R

    def linear_matrices(self, x, u3=None, *, crane=None):
        """Exact linearization at rest: ``M q'' + C q' + K q = B u`` about ``(x, u3)``.

        CasADi's Jacobians of eom's element-field model (``M_el``, ``K_el = d(h - B u)/dq``,
        ``C_el = dh/dq_dot`` at ``q_dot = 0``) mapped to ``(crane, eta)`` by the constant
        (within the element) ``P``: ``M = P^T M_el P + diag(0, I)``, ``K = P^T K_el P +
        diag(0, omega^2)``, ``C = P^T C_el P + diag(0, c)``, ``B = P^T B_el``.

        Parameters
        ----------
        x : array_like
            State at rest (rates ignored).
        u3 : array_like, optional
            eom's three inputs at the point (``K`` includes ``-d(B u)/dq``).
        crane : CraneParams, optional
            Override the crane parameters.

        Returns
        -------
        M, C, K, B : numpy.ndarray
            ``(n_q, n_q)`` and ``(n_q, 3)``.
        """
        crane = self.crane if crane is None else crane
        x = np.asarray(x, dtype=float)
        u3 = np.zeros(3) if u3 is None else np.asarray(u3, dtype=float)
        P, q_el, geom = self._element_maps(x)
        Me, Ke, Ce, Be, _ = (np.asarray(a) for a in self.core.elem_lin(q_el, u3, self._p_el(crane, geom)))
        M, K, C, B = P.T @ Me @ P, P.T @ Ke @ P, P.T @ Ce @ P, P.T @ Be
        n, nc = self.n_modes, self.n_c
        if n:
            i = np.arange(nc, nc + n)
            M[i, i] += 1.0
            K[i, i] += self.basis.omega**2
            C[i, i] += self.basis.damping
        return 0.5 * (M + M.T), C, K, B

    def fastest_frequency(self, x=None, *, crane=None):
        """Largest natural frequency of the plant linearized at rest at ``x`` [rad/s].

        Parameters
        ----------
        x : array_like, optional
            State (default: at rest at the centre of the top beam, or 0 for a rigid frame).
        crane : CraneParams, optional
            Override the crane parameters.

        Returns
        -------
        float
        """
        if x is None:
            x = self.rest_state(0.5 * self.basis.length if self.basis is not None else 0.0)
        M, C, K, _ = self.linear_matrices(x, crane=crane)
        r = list(range(1, self.n_q)) if self.trolley == "acceleration" else list(range(self.n_q))
        import scipy.linalg as sla

        w2 = sla.eigh(K[np.ix_(r, r)], M[np.ix_(r, r)], eigvals_only=True)
        return float(math.sqrt(max(abs(w2[-1]), abs(w2[0]))))

    # -- simulation ---------------------------------------------------------------------
    def integrator(self, n_steps, substeps=1, *, jit=False, method="rk4"):
        """A CasADi Function integrating ``n_steps`` fixed-step samples (``mapaccum``).

        Parameters
        ----------
        n_steps : int
            Number of samples.
        substeps : int, optional
            RK4 steps per sample.
        jit : bool, optional
            Use a JIT-compiled right-hand side (gcc, a few seconds once per plant size;
            then several times faster).
        method : {"rk4", "dop853"}, optional
            Classical RK4 or the 8th-order Dormand-Prince solution with a fixed step
            (12 stages): far fewer steps for the same accuracy on the stiff frame modes.

        Returns
        -------
        casadi.Function
            ``(x0, U (3 x n_steps), p, dt) -> X (n_x x n_steps)``; cached.
        """
        n = _count("n_steps", n_steps, 1, 10**9)
        m = _count("substeps", substeps, 1, 10**6)
        if method not in INTEGRATION_METHODS:
            _tableau(method)
        return self.core.integrator(n, m, jit, method)

    def simulate(self, x0, U, *, dt, substeps=1, chunk=1000, jit=False, method="rk4", check_beam=True,
                 check_dt=True, crane=None, native=True):
        """Integrate the nonlinear plant with inputs held over each sample (fixed step).

        Parameters
        ----------
        x0 : array_like
            Initial state, length ``n_x``.
        U : array_like
            Inputs: shape ``(3, N)`` for eom's three inputs, or ``(n_u, N)`` in
            ``input_names`` order; sample k is held over ``[k dt, (k+1) dt)``.
        dt : float
            Sample time [s].
        substeps : int, optional
            RK4 steps per sample.
        chunk : int, optional
            Samples per compiled call (the ``mapaccum`` length).
        jit : bool, optional
            JIT-compile the integrator.
        method : {"rk4", "dop853"}, optional
            Fixed-step method (see :meth:`integrator`).
        check_beam : bool, optional
            Raise if the trolley leaves the top beam.
        check_dt : bool, optional
            Raise if ``dt / substeps`` exceeds the method's stability limit on the
            imaginary axis (RK4 2.83, DOP853 5.96) over the fastest frequency of the plant
            linearized at ``x0`` (frame modes, static correction vectors, cable).
        crane : CraneParams, optional
            Override the crane parameters.
        native : bool, optional
            Run the steps in compiled code: the step (parameters as an input, so one
            library serves every parameter value), compiled once (cached on disk) and
            looped in C, one call per chunk
            (:class:`~gantryctl.coupled.NativeRoll`); False, or no C compiler, runs the
            ``mapaccum`` integrator in CasADi's virtual machine (``jit`` then compiles its
            right-hand side).

        Returns
        -------
        SimulationResult
            States ``(n_x, nt)``, the plant's outputs, and all three eom inputs
            ``(f_x | a_x, f_z, f_h)`` held from each sample to the next (the last column
            repeats the last input).

        Raises
        ------
        GantryError
            ``field="x_T"`` if the trolley leaves the top beam (with the time).
        SimulationError
            If the state becomes non-finite (with the time).
        """
        dt = check_positive("dt", dt, unit="s")
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if U.shape[0] != 3:
            U = self.full_input(U)
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.size != self.n_x:
            raise GantryError("wrong state length", field="x0", value=x0.size, expected=str(self.n_x))
        p = self.p if crane is None else self.pack(crane)
        if method not in INTEGRATION_METHODS:
            _tableau(method)
        if check_dt:
            w = self.fastest_frequency(x0, crane=crane)
            lim = _STABILITY[method] / w * substeps
            if dt > lim:
                raise GantryError(f"time step too large for {method} on the plant's fastest mode "
                                  f"({w / (2 * math.pi):.4g} Hz)", field="dt", value=dt,
                                  expected=f"dt <= {lim:.4g} s with substeps={substeps} (or more substeps)")
        N = U.shape[1]
        chunk = _count("chunk", chunk, 1, 10**7)
        substeps = _count("substeps", substeps, 1, 10**6)
        X = np.empty((N + 1, self.n_x))
        X[0] = x0
        k = 0
        xk = x0
        roll = self.core.native_roll(method, substeps) if native else None
        pc = np.ascontiguousarray(p, dtype=float)
        while k < N:
            m = min(chunk, N - k)
            if roll is not None:
                Xc = roll(xk, U[:, k:k + m], dt, pc).T.copy()
            else:
                Xc = np.asarray(self.core.integrator_fixed_p(m, substeps, jit, method, p)(xk, U[:, k:k + m], dt))
            X[k + 1:k + 1 + m] = Xc.T
            xk = Xc[:, -1]
            if not np.all(np.isfinite(xk)):
                bad = int(np.argmax(~np.all(np.isfinite(Xc), axis=0)))
                raise SimulationError("the state became non-finite", field="state",
                                      value=f"t = {(k + bad + 1) * dt:.6g} s", expected="finite states")
            k += m
        t = np.arange(N + 1) * dt
        if check_beam and self.basis is not None:
            L = self.basis.length
            off = (X[:, 0] < -1e-9 * L) | (X[:, 0] > L * (1 + 1e-9))
            if off.any():
                i = int(np.argmax(off))
                raise GantryError(f"the trolley leaves the top beam at t = {t[i]:.6g} s", field="x_T",
                                  value=float(X[i, 0]), expected=f"0..{L:g} m")
        Uf = np.concatenate([U.T, U.T[-1:]], axis=0) if N else np.zeros((1, 3))
        from .result import SimulationResult

        info = {"simulator": "reduced-plant", "dt": dt, "method": method, "substeps": substeps,
                "n_modes": self.n_modes, "trolley": self.trolley}
        return SimulationResult(t, X.T, self.outputs_of(X).T, Uf.T, self.state_names, self.output_names,
                                self.all_input_names, info)

    def to_nlsys(self, name=None):
        """The plant as a python-control ``NonlinearIOSystem``.

        Parameters
        ----------
        name : str, optional
            System name.

        Returns
        -------
        control.NonlinearIOSystem
            Callbacks ``(t, x, u, params)``; ``params`` may hold ``"crane"``
            (a ``CraneParams``) to override the parameters.
        """
        import control

        def upd(t, x, u, params):
            cr = (params or {}).get("crane")
            return self.xdot(x, self.full_input(np.atleast_1d(u)), crane=cr)

        def out(t, x, u, params):
            return self.outputs_of(np.asarray(x, dtype=float))

        return control.nlsys(upd, out, inputs=list(self.input_names), outputs=list(self.output_names),
                             states=list(self.state_names), name=name or "reduced_crane")

    def __repr__(self):
        return (f"ReducedPlant(n_modes={self.n_modes}, crane={self.crane_names}, trolley={self.trolley!r}, "
                f"inputs={self.input_names}, outputs={self.output_names})")
