"""Linear plants and the reduced nonlinear plant: linearization speed, simulation speed.

``linearize_100``: the thesis frame reduced to 20 modes, spatial crane (thesis chapter 6,
m_p = 200 kg): exact linear plants at 100 trolley positions along the top beam, as a
:class:`~gantryctl.linearize.PlantFamily` (matrices) and as 100 ``control.StateSpace``
objects. Baseline: python-control's ``linearize`` (finite differences) on the plant's
``NonlinearIOSystem`` at the same equilibria; its error against the exact Jacobian is in
the notes.

``reduced_case3``: 40 s of load case III on the thesis frame (Table 5.3, m_p = 1200 kg,
20 modes, Rayleigh 0.5 %, 5 deg / 5 deg of initial swing), twice: with the thesis'
prescribed trolley motion (1 m -> 11 m at +-1 m/s^2, then at rest) and driven by a force
(+-1250 N for 2 s each way from s = 3 m, then free). gantryctl: the compiled reduced plant
(``ReducedPlant.simulate``, JIT, fixed-step DOP853 with the element switch at the
crossings). Baseline: ``scipy.integrate.solve_ivp(DOP853, rtol=1e-9)`` on the same
equations written in NumPy (``reduce.reference_rhs``). Accuracy is measured against
DOP853 at rtol 1e-12 (max relative error of theta and c_p vertical on a 0.04 s grid), and
gantryctl's step is the largest of a list whose error is at or below the baseline's or the
round-off floor (the compiled vs the interpreted plant), whichever is larger: equal
accuracy. Over 40 s this run amplifies last-bit differences (another operation order,
the eigenvectors of another process) to 1e-9 .. a few 1e-7, and gantryctl's error against
the NumPy reference stops falling with the step at a level of that kind; when no step
reaches the target, the row is compared at gantryctl's own floor (the smallest error any
step reaches, plus 25 %) and says so (``accuracy_matched_to``). The two sides are timed
alternately; JIT compile time is reported, not timed.
"""

from __future__ import annotations

import math
import time

import numpy as np

from gantryctl.io import load_model
from gantryctl.linearize import linearize, load_crane_params, plant_family, static_equilibrium
from gantryctl.reduce import ReducedPlant, modal_basis, reference_rhs

from .run import Settings, paired_many, paired_times, register

N_MODES = 20


def _thesis_plant(crane, **kw):
    frame = load_model("thesis_frame").frame
    return ReducedPlant(modal_basis(frame, N_MODES, **kw.pop("basis", {})), crane, **kw)


@register("linearize_100", "exact linear plants at 100 trolley positions (20 modes) vs finite differences")
def bench_linearize(settings: Settings):
    """Exact linear plants at 100 positions vs python-control's finite-difference linearize."""
    import control

    plant = _thesis_plant(load_crane_params(variant="chapter6"))
    n_pos = 20 if settings.quick else 100
    s = np.linspace(0.0, plant.basis.length, n_pos)
    nl = plant.to_nlsys()
    ops = [static_equilibrium(plant, si) for si in s]
    fd = []

    def finite_differences():
        fd[:] = [control.linearize(nl, op.x, op.u[:1]) for op in ops]

    # each round: the family, the 100 StateSpace objects, then the finite differences
    pts = paired_many({"family": lambda: plant_family(plant, s), "ss": lambda: [linearize(plant, si) for si in s]},
                      finite_differences, max(1, min(settings.repeats, 3)))
    fam = plant_family(plant, s)
    err = max(np.max(np.abs(np.asarray(f.A) - fam.A[i])) / np.max(np.abs(fam.A[i])) for i, f in enumerate(fd))
    note = (f"{n_pos} positions, n_x = {plant.n_x}; finite differences differ from the exact Jacobian by "
            f"{err:.1e} (relative)")
    return [
        {"case": f"plant_family, {n_pos} positions", "dofs": plant.n_x, **pts["family"].row(),
         "baseline": "control.linearize (finite differences)", "notes": note},
        {"case": f"{n_pos} x linearize -> StateSpace", "dofs": plant.n_x, **pts["ss"].row(),
         "baseline": "control.linearize (finite differences)",
         "notes": "each call: static equilibrium + trim force + exact Jacobians + control.ss"},
    ]


def _scenario(kind, plant):
    """Initial state and input function of the two case-III runs."""
    if kind == "trajectory":
        # thesis case III: prescribed trolley motion, 1 m -> 11 m, +-1 m/s^2 (chapter 6's limit)
        op = static_equilibrium(plant, 1.0)

        def u0(t):
            return 1.0 if t < 1.0 else (0.0 if t < 10.0 else (-1.0 if t < 11.0 else 0.0))
    else:
        # drive force: +-1250 N (1 m/s^2 on trolley + payload) for 2 s each way from s = 3 m
        op = static_equilibrium(plant, 3.0)

        def u0(t):
            return op.u[0] + (1250.0 if t < 2.0 else (-1250.0 if t < 4.0 else 0.0))
    x0 = op.x.copy()
    x0[1] = x0[2] = math.radians(5.0)
    return x0, u0


def _sampled_inputs(u0, T, dt):
    """The inputs ``(3, N)`` of a run of ``T`` s at step ``dt``: ``u0`` held over each step."""
    N = int(round(T / dt))
    U = np.zeros((3, N))
    U[0] = [u0(k * dt) for k in range(N)]
    return U


def _roundoff_floor(plant, x0, u0, T, grid, dt=0.0025):
    """Errors ``(theta, c_p)`` between two operation orders of one DOP853 run: the native
    roll against CasADi's JIT-compiled integrator of the same step (the round-off floor)."""
    U = _sampled_inputs(u0, T, dt)
    k = int(round(grid / dt))
    Xa = plant.simulate(x0, U, dt=dt, method="dop853").states.T[::k]
    Xb = plant.simulate(x0, U, dt=dt, method="dop853", jit=True, native=False).states.T[::k]
    return _errors(plant, Xa, Xb)


def _errors(plant, X, ref):
    """Max relative error of theta and c_p vertical against the reference states."""
    iy = plant.output_names.index("cp_y")
    cp, cpr = plant.outputs_of(X)[:, iy], plant.outputs_of(ref)[:, iy]
    e_th = np.max(np.abs(X[:, 1] - ref[:, 1])) / np.max(np.abs(ref[:, 1]))
    return float(e_th), float(np.max(np.abs(cp - cpr)) / np.max(np.abs(cpr)))


@register("reduced_case3", "40 s of case III, 20 modes: compiled reduced plant vs solve_ivp DOP853 (NumPy)")
def bench_case3(settings: Settings):
    """Case III, 40 s: the JIT-compiled reduced plant vs solve_ivp(DOP853) at equal accuracy."""
    from scipy.integrate import solve_ivp

    crane = load_crane_params()  # Table 5.3
    frame = load_model("thesis_frame").frame
    basis = modal_basis(frame, N_MODES, rayleigh_zeta=0.005)
    T = 10.0 if settings.quick else 40.0
    grid = 0.04  # compare on this time grid (a multiple of every step below)
    t_eval = np.arange(0.0, T + 1e-9, grid)
    rows = []
    for kind in ("trajectory", "force"):
        plant = ReducedPlant(basis, crane, trolley="acceleration" if kind == "trajectory" else "force")
        x0, u0 = _scenario(kind, plant)

        def f(t, x):
            return reference_rhs(plant, x, (u0(t), 0.0, 0.0))

        def dop(rtol):
            t0 = time.perf_counter()
            sol = solve_ivp(f, (0.0, T), x0, method="DOP853", rtol=rtol, atol=rtol * 1e-3, t_eval=t_eval)
            return sol.y.T, time.perf_counter() - t0, int(sol.nfev)

        ref, t_ref, nfev_ref = dop(1e-12)
        base, t_base, nfev = dop(1e-9)
        e_base = _errors(plant, base, ref)
        floor = _roundoff_floor(plant, x0, u0, T, grid)
        target = (max(e_base[0], floor[0]), max(e_base[1], floor[1]))
        for method, dts in (("dop853", (0.02, grid / 3, 0.01, 0.008, 0.005, 0.004, 0.0025)),
                            ("rk4", (0.002, 0.001, 0.0005, 0.00025))):
            t0 = time.perf_counter()
            plant.simulate(x0, _sampled_inputs(u0, T, dts[0])[:, :10], dt=dts[0], method=method, jit=True)
            t_compile = time.perf_counter() - t0
            chosen, tried, how = None, [], "the baseline's error or the round-off floor"
            for dt in dts:
                U = _sampled_inputs(u0, T, dt)
                X = plant.simulate(x0, U, dt=dt, method=method, jit=True).states.T
                e = _errors(plant, X[::int(round(grid / dt))], ref)
                tried.append((dt, U, e))
                if e[0] <= target[0] and e[1] <= target[1]:
                    chosen = (dt, U, e)
                    break
            if chosen is None:
                # gantryctl's own error stops falling with dt at a level set by round-off
                # amplified over the run (its operation order is not NumPy's): compare at
                # that floor, the smallest error any step reaches, with a 25 % margin
                best = (min(t[2][0] for t in tried), min(t[2][1] for t in tried))
                sat = (1.25 * best[0], 1.25 * best[1])
                near = [t for t in tried if t[2][0] <= max(target[0], sat[0]) and t[2][1] <= max(target[1], sat[1])]
                # the two errors may reach their floors at different steps: then the step
                # nearest both floors
                chosen = near[0] if near else min(tried, key=lambda t: max(t[2][0] / best[0], t[2][1] / best[1]))
                how = f"gantryctl's own floor {max(best):.1e} (no step reached {max(target):.1e})"
            dt, U, e = chosen
            label = f"case III ({kind}) {T:g} s, {method}"

            def ours():
                plant.simulate(x0, U, dt=dt, method=method, jit=True)

            def theirs():
                dop(1e-9)

            pt = paired_times(ours, theirs, max(1, min(settings.repeats, 3)), warmup=0)
            rows.append({
                "case": f"{label} dt={dt * 1e3:g} ms", "dofs": plant.n_x, **pt.row(),
                "baseline": "solve_ivp DOP853 rtol 1e-9 on NumPy equations",
                "error_theta": e[0], "error_cp_y": e[1], "baseline_error_theta": e_base[0],
                "baseline_error_cp_y": e_base[1], "roundoff_floor_theta": floor[0],
                "roundoff_floor_cp_y": floor[1], "accuracy_matched_to": how, "baseline_nfev": nfev,
                "reference_nfev": nfev_ref, "reference_time_s": t_ref, "jit_compile_s": t_compile,
                "steps": U.shape[1], "steps_tried_ms": [1e3 * t[0] for t in tried],
                "notes": (f"errors theta {e[0]:.1e}, c_p {e[1]:.1e}; DOP853 {e_base[0]:.1e}, {e_base[1]:.1e} "
                          f"({nfev} evals); round-off floor {max(floor):.1e}; matched to {how}"),
            })
    return rows
