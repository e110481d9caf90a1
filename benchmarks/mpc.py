"""MPC and generated C: solve time per step, and the generated state-feedback step.

``mpc_step``: the linear MPC of :class:`gantryctl.controllers.mpc.LinearMPC` on the thesis
frame reduced to 2 modes (chapter 6 crane, planar, rigid cable, acceleration input: 8
states), ``Ts = 0.1 s``, horizon 20 steps, ``|a_x| <= 1 m/s^2``, ``|x_T_dot| <= 0.5
m/s``. gantryctl: the median DAQP solve per step along a closed-loop 2 m transfer (the
full ``solve`` call from Python, warm-started). Baseline: ``control.optimal.solve_ocp`` on
the same discrete problem (same cost, terminal weight and constraints, SLSQP) from the
same states; its first input is checked against ours. The two alternate (``paired_times``):
one closed-loop pass of ours (its median per-step solve is that pair's figure), then one
``solve_ocp`` from a state along the transfer; ~0.5 s a call, so 3 pairs (quick 2). Also
reported: the production setting (horizon 40 = two swing periods) and the generated-C MPC
step (fixed-iteration interior point, ctypes call).

``c_lqr_step``: the generated C of ``u = -K (x - x_ref)`` for the 8-state plant, timed in
a C loop (``clock_gettime``, 10^6 calls) compiled with ``gcc -O2`` in a temporary
directory, alternated with the NumPy expression (one program run, then 20 000 NumPy
evaluations; 5 pairs, quick 3), and through ctypes. Target < 10 us.
"""

from __future__ import annotations

import ctypes
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from .run import Paired, Settings, paired_times, register

_N_MODES = 2


def _plant():
    from gantryctl.io import load_model
    from gantryctl.linearize import linearize, load_crane_params, static_equilibrium
    from gantryctl.reduce import ReducedPlant, modal_basis

    crane = load_crane_params(variant="chapter6")
    basis = modal_basis(load_model("thesis_frame").frame, _N_MODES)
    plant = ReducedPlant(basis, crane, planar=True, rigid_cable=True, trolley="acceleration")
    op = static_equilibrium(plant, 5.0)
    return linearize(plant, 5.0), op


def _closed_loop_states(m, x0, steps):
    xs, x = [], np.array(x0, dtype=float)
    for _ in range(steps):
        xs.append(x.copy())
        x = m.Ad @ x + m.Bd @ m.solve(x).u
    return xs


def _mpc_rows(settings):
    import control
    import control.optimal as opt

    from gantryctl.controllers.mpc import LinearMPC

    sys, op = _plant()
    Ts, N = 0.1, 20
    m = LinearMPC(sys, Ts, N * Ts, target=2.0, u_max=1.0, v_max=0.5)  # deviations from op: target 2 m away
    xs = _closed_loop_states(m, np.zeros(sys.nstates), 60)
    per_step = []  # per pass: the median solve time per step along the closed-loop transfer

    def ours():
        m.reset()
        times = []
        for x in xs:
            t0 = time.perf_counter()
            m.solve(x)
            times.append(time.perf_counter() - t0)
        per_step.append(statistics.median(times))

    # baseline: python-control on the same discrete problem
    sysd = control.ss(m.Ad, m.Bd, np.eye(m.nx), np.zeros((m.nx, 1)), dt=Ts)
    cost = opt.quadratic_cost(sysd, m.Q, m.R, x0=m.x_ss, u0=m.u_ss)
    term = opt.quadratic_cost(sysd, m.P, 0 * m.R, x0=m.x_ss)
    iv = list(sys.state_labels).index("x_T_dot")
    lo, hi = -np.inf * np.ones(m.nx), np.inf * np.ones(m.nx)
    lo[iv], hi[iv] = -0.5, 0.5
    cons = [opt.input_range_constraint(sysd, [-1.0], [1.0]), opt.state_range_constraint(sysd, lo, hi)]
    n_ref = 2 if settings.quick else 3  # solve_ocp takes ~0.5 s: few pairs
    ref_states = xs[::max(1, len(xs) // n_ref)][:n_ref]
    firsts = []  # (state, first input of solve_ocp)

    def ref():
        x = ref_states[len(firsts) % len(ref_states)]
        res = opt.solve_ocp(sysd, np.arange(N + 1) * Ts, x, cost, cons, terminal_cost=term, print_summary=False)
        firsts.append((x, res.inputs[0, 0]))

    # one closed-loop pass, then one solve_ocp from a state along it (A B A B ...);
    # gantryctl's side of each pair is that pass's median per-step solve time
    pt = paired_times(ours, ref, n_ref, warmup=1)
    pt = Paired(per_step[-len(pt.b):], pt.b)
    errs = [abs(u - m.solve(x).u[0]) for x, u in firsts]
    rows = [{"case": f"linear MPC step, {m.nx} states, N={N} (DAQP)", "dofs": m.nx, **pt.row(),
             "baseline": "control.optimal.solve_ocp (SLSQP)",
             "notes": f"first input agrees to {max(errs):.1e} m/s^2"}]
    # production setting: two swing periods
    m40 = LinearMPC(sys, Ts, 4.0, target=2.0, u_max=1.0, v_max=0.5)
    xs40 = _closed_loop_states(m40, np.zeros(sys.nstates), 60)
    m40.reset()
    t40 = []
    for x in xs40:
        t0 = time.perf_counter()
        m40.solve(x)
        t40.append(time.perf_counter() - t0)
    rows.append({"case": f"linear MPC step, {m.nx} states, N=40 (DAQP)", "dofs": m.nx,
                 "time_s": statistics.median(t40), "notes": "horizon = two swing periods"})
    # the generated C MPC step (interior point), through ctypes
    from gantryctl.controllers import codegen as cg

    with tempfile.TemporaryDirectory() as d:
        code = cg.generate_mpc(m, Path(d) / "src", name="mpcb")
        so = cg.compile_shared(code, Path(d) / "build", flags=("-O2",))
        f = cg.CFunction(so, "mpcb_step", [m.nx, 1], [1, N])
        tc = []
        for x in xs:
            t0 = time.perf_counter()
            f(x, [2.0])
            tc.append(time.perf_counter() - t0)
        err = max(abs(f(x, [2.0])[0][0] - m.solve(x).u[0]) for x in xs[::10])
        rows.append({"case": f"generated C MPC step, {m.nx} states, N={N} (30 IPM iterations)", "dofs": m.nx,
                     "time_s": statistics.median(tc), "notes": f"ctypes call; agrees with DAQP to {err:.1e}"})
    return rows


_MAIN = r"""
#include <stdio.h>
#include <time.h>
#include "lqrb.h"
int main(void) {
  double x[NX], xr[NX], u[1];
  const double* arg[2] = {x, xr};
  double* res[1] = {u};
  long long iw[1]; double w[1 + NX * 2];
  for (int i = 0; i < NX; ++i) { x[i] = 0.1 * i; xr[i] = 0.0; }
  struct timespec t0, t1;
  double acc = 0.0;
  const long n = 1000000;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (long k = 0; k < n; ++k) { x[0] = 1e-9 * k; lqrb_step(arg, res, iw, w, 0); acc += u[0]; }
  clock_gettime(CLOCK_MONOTONIC, &t1);
  printf("%.9e %.3e\n", ((t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec)) / n, acc);
  return 0;
}
"""


def _c_lqr_rows(settings):
    import scipy.linalg as sla

    from gantryctl.controllers import codegen as cg
    from gantryctl.controllers.mpc import zoh

    sys, _ = _plant()
    Ad, Bd = zoh(sys.A, sys.B, 0.01)
    nx = Ad.shape[0]
    P = sla.solve_discrete_are(Ad, Bd, np.eye(nx), 0.01 * np.eye(1))
    K = np.linalg.solve(0.01 * np.eye(1) + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        code = cg.generate_state_feedback(K, d, name="lqrb")
        main = d / "main.c"
        main.write_text(_MAIN.replace("NX", str(nx)))
        exe = d / "bench"
        subprocess.run(["gcc", "-O2", "-o", str(exe), str(main), str(code.c_file), "-lm"], check=True,
                       capture_output=True)
        so = cg.compile_shared(code, d / "so")
        f = cg.CFunction(so, "lqrb_step", [nx, nx], [1])
        x, xr = np.linspace(0, 1, nx), np.zeros(nx)
        n = 2000 if settings.quick else 20000
        per_call = []  # the C loop's own clock, per call

        def c_loop():
            per_call.append(float(subprocess.run([str(exe)], check=True, capture_output=True,
                                                 text=True).stdout.split()[0]))

        def numpy_loop():
            for _ in range(n):
                -K @ (x - xr)

        # the C loop (one run of the program, 1e6 calls) and n numpy evaluations, alternated
        pt = paired_times(c_loop, numpy_loop, 3 if settings.quick else 5, warmup=1)
        pt = Paired(per_call[-len(pt.b):], [t / n for t in pt.b])
        t0 = time.perf_counter()
        for _ in range(n):
            f(x, xr)
        t_ctypes = (time.perf_counter() - t0) / n
    return [{"case": f"generated C LQR step, {nx} states (C loop)", "dofs": nx, **pt.row(),
             "baseline": "numpy -K @ (x - x_ref)", "notes": "gcc -O2, 1e6 calls"},
            {"case": f"generated C LQR step, {nx} states (ctypes)", "dofs": nx, "time_s": t_ctypes,
             "notes": "includes the ctypes call and copies"}]


@register("mpc_step", "linear MPC solve per step (DAQP) vs control.optimal.solve_ocp; generated C MPC")
def bench_mpc(settings: Settings):
    """Linear MPC step time vs python-control's solve_ocp on the same problem."""
    return _mpc_rows(settings)


@register("c_lqr_step", "generated C state-feedback step (8 states) in a C loop and via ctypes")
def bench_c_lqr(settings: Settings):
    """The generated C LQR step."""
    return _c_lqr_rows(settings)


def run(settings=None):
    """Both entries' rows (for a direct call without the harness).

    Parameters
    ----------
    settings : Settings, optional
        Default ``Settings()``.

    Returns
    -------
    list of dict
    """
    settings = Settings() if settings is None else settings
    return _mpc_rows(settings) + _c_lqr_rows(settings)
