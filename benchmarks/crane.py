"""Coupled crane benchmarks (load case III): gantryctl's Newmark-RK4 vs OpenSeesPy.

Case III on ``models/thesis_frame.toml``: 40 s at dt = 0.005 s (8000 steps), full FE frame,
the Table 5.3 trolley and elastic-cable payload (1200 kg) driven by a bang-bang force over
10 m, with the moving-mass effective mass, Coriolis and centrifugal terms and the swinging
payload. Baseline: OpenSeesPy's *moving-force-only* transient on the same mesh and steps
(one ``Path`` series per loaded DOF, ``-factorOnce``): the cheapest thing OpenSees can do
for a trolley crossing the frame, with none of the crane dynamics.

Also timed: the same crane on a rigid frame (monolithic RK4 rolled inside CasADi) and the
thesis' single-pass coupling; ``run_crane`` (``CoupledSimulator.run``) and ``FECrane.run``
both step in the native loop (banded Cholesky). ``crane_step_breakdown`` splits one step
into its parts. Each round runs the three gantryctl variants and then
OpenSees (A1 A2 A3 B, A1 A2 A3 B, ...); the speed-ups are the per-round ratios.
"""

from __future__ import annotations

import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

from gantryctl.cases import BangBang, run_crane  # noqa: E402
from gantryctl.eom import CraneParams  # noqa: E402
from gantryctl.fe.assemble import assemble  # noqa: E402
from gantryctl.loads import TopBeam, equivalent_nodal_forces, weight_force  # noqa: E402

from .moving_loads import _opensees, thesis_frame  # noqa: E402
from .run import median_time, paired_many, paired_times, register  # noqa: E402

DT = 0.005
STEPS = 8000
CRANE = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5)  # thesis Table 5.3
DRIVE = BangBang.for_distance(10.0, CRANE.m_T + CRANE.m_p, 13.0)
X0 = 1.0


def _opensees_moving_force(fr, fem, x_path, steps):
    """A zero-argument OpenSeesPy moving-force transient along the trolley path of the crane run."""
    osr = _opensees()
    top = TopBeam(fr, fem.R)
    t = DT * np.arange(steps + 1)
    x = np.clip(x_path[: steps + 1], 0.0, top.length)
    k, f = equivalent_nodal_forces(top, x, weight_force(CRANE.m_T + CRANE.m_p, CRANE.g), t)
    F = np.zeros((t.size, fem.n_dofs))
    np.add.at(F, (np.arange(t.size)[:, None], fem.element_dofs[top.elements[k]]), f)
    acc0 = fem.expand(spla.splu(fem.Mff.tocsc()).solve(F[0, fem.free]))
    return lambda: osr.moving_force(fr, F, DT, acc0=acc0, out_node=fr.cp_node, system="BandGeneral")


@register("crane_case3", "case III on the thesis frame, 40 s: coupled crane vs OpenSeesPy moving force")
def crane_case3(settings):
    """Rows: corrected and thesis couplings, rigid frame; each against OpenSeesPy."""
    steps = 1000 if settings.quick else STEPS
    t_end = steps * DT
    osr = _opensees()
    fr = osr.opensees_compatible(thesis_frame(1))
    fem = assemble(fr)
    reps = max(1, min(settings.repeats, 5))
    rows = []
    runs = {}

    def make(coupling, flexibility="full"):
        def fn():
            runs[(coupling, flexibility)] = run_crane(fem, CRANE, drive=DRIVE, x0=X0, t_end=t_end, dt=DT,
                                                      coupling=coupling, flexibility=flexibility, progress=False)
        return fn

    def make_native(coupling):
        from gantryctl import FECrane, Initial

        def fn():
            # FECrane's native step loop (solver="banded"); built inside the timing like run_crane
            sim = FECrane(fem, CRANE, DT, coupling=coupling)
            res = sim.run(Initial(x_T=X0), t_end, inputs=DRIVE)
            runs[(coupling, "native")] = {"theta": res.outputs[res.output_names.index("theta")],
                                          "x_T": res.outputs[res.output_names.index("x_T")]}
        return fn

    keys = (("corrected", "full"), ("thesis", "full"), ("corrected", "rigid"))
    make(*keys[0])()  # the trolley path for the baseline (and the compile, untimed)
    ops = _opensees_moving_force(fr, fem, runs[keys[0]]["x_T"], steps)
    # each round: the gantryctl runs, then OpenSees; ratios pair by pair
    fns = {key: make(*key) for key in keys}
    fns.update({(c, "native"): make_native(c) for c in ("corrected", "thesis")})
    times = paired_many(fns, ops, reps)
    labels = {"full": "case III full FE, {c} (run_crane: FECrane, native banded loop)",
              "rigid": "case III rigid frame (run_crane: RigidCrane, native RK4)",
              "native": "case III full FE, {c} (native step loop, banded Cholesky)"}
    for (coupling, flex), pt in times.items():
        r = runs[(coupling, flex)]
        rows.append({
            "case": labels[flex].format(c=coupling),
            "dofs": fem.n_free, "steps": steps, **pt.row(), "baseline": "OpenSeesPy moving force",
            "notes": f"{1e6 * pt[0] / steps:.0f} us/step; max |theta| {np.degrees(np.abs(r['theta']).max()):.2f} deg; "
                     f"x_T end {r['x_T'][-1]:.2f} m",
        })
    return rows


@register("crane_step_breakdown", "case III native coupled step split into its parts (thread CPU, back to back)")
def crane_step_breakdown(settings):
    """Rows: microseconds of each part of one native case-III step, 306 DOFs, corrected coupling.

    Thread CPU time (steadier than wall time on a shared machine), parts timed back to back
    in this process: the compiled crane call (both passes fused) and one banded solve,
    each called 20 000 times through ctypes (one ctypes call, ~0.6 us, included); the
    native C loop alone (``_NativeLoop.run``) and the whole ``FECrane.run`` (the C loop
    plus the Python that samples the drive and streams the record), per step of the
    8000-step bang-bang run. The remainder of the C loop is the O(n) vector work (history
    terms, ``[M C]`` product, ``q1 = y0 + Z_e c``, commit, record, guards).
    """
    import gantryctl.coupled as cpl
    from gantryctl import FECrane, Initial

    fem = assemble(thesis_frame(1))
    sim = FECrane(fem, CRANE, DT, coupling="corrected")
    steps = 1000 if settings.quick else STEPS
    reps = max(1, min(settings.repeats, 5))
    acc = [0.0]
    orig = cpl._NativeLoop.run

    def timed(self, m, mode, j0=0):
        t0 = time.thread_time()
        r = orig(self, m, mode, j0)
        acc[0] += time.thread_time() - t0
        return r

    def best(fn, n):
        out = []
        for _ in range(reps):
            t0 = time.thread_time()
            fn()
            out.append((time.thread_time() - t0) / n)
        return min(out)

    sim.run(Initial(x_T=X0), steps * DT, inputs=DRIVE)  # compile, warm
    cpl._NativeLoop.run = timed
    try:
        loop, whole = [], []
        for _ in range(reps):
            acc[0] = 0.0
            t0 = time.thread_time()
            sim.run(Initial(x_T=X0), steps * DT, inputs=DRIVE)
            whole.append((time.thread_time() - t0) / steps)
            loop.append(acc[0] / steps)
    finally:
        cpl._NativeLoop.run = orig
    st = sim.initial_state(Initial(x_T=X0)).frame
    st.step(1, np.zeros(9), np.zeros(3))  # fills the pass's input buffer with a real state
    fused, n_calls = st.fused, 20000
    ch = sim.sim.nm.chol
    lib = cpl._kernel()
    b = np.random.default_rng(0).normal(size=ch.n)
    x = np.empty(ch.n)
    args = (ch.n, ch.Le.ctypes.data, ch.rp.ctypes.data, ch.first.ctypes.data, ch.perm.ctypes.data,
            ch._work.ctypes.data, b.ctypes.data, x.ctypes.data)

    def calls():
        v = fused.inbuf
        for _ in range(n_calls):
            fused(v)

    def solves():
        for _ in range(n_calls):
            lib.gk_solve(*args)

    t_pass, t_solve = best(calls, n_calls), best(solves, n_calls)
    t_loop, t_whole = min(loop), min(whole)
    n_ins = sim.sim._pass_funs[1].n_instructions()
    rows = [
        {"case": "compiled crane call (2 passes fused)", "dofs": fem.n_free, "time_s": t_pass,
         "notes": f"{1e6 * t_pass:.2f} us/call; {n_ins} CasADi instructions; flags {' '.join(cpl.PASS_FLAGS)}"},
        {"case": "banded solve", "dofs": fem.n_free, "time_s": t_solve,
         "notes": f"{1e6 * t_solve:.2f} us/solve; {ch.Le.size} factor entries, kd {ch.kd}"},
        {"case": "rest of the C loop (vector work)", "dofs": fem.n_free, "time_s": t_loop - t_pass - t_solve,
         "notes": f"{1e6 * (t_loop - t_pass - t_solve):.2f} us/step"},
        {"case": "native C loop (one step)", "dofs": fem.n_free, "time_s": t_loop,
         "notes": f"{1e6 * t_loop:.2f} us/step (thread CPU, min of {reps})"},
        {"case": "FECrane.run (one step, C loop + Python)", "dofs": fem.n_free, "time_s": t_whole,
         "notes": f"{1e6 * t_whole:.2f} us/step; Python {1e6 * (t_whole - t_loop):.2f} us/step"},
    ]
    return rows


@register("crane_native_scaling", "case III native coupled step (banded Cholesky in C) against the DOFs, 306..5526")
def crane_native_scaling(settings):
    """Rows: per-step cost of the native full-FE step loop on the refined thesis frame.

    The top beam is refined 1x, 4x, 16x and 88x (306 to 5526 free DOFs); the trolley runs
    the bang-bang move of ``crane_case3`` (corrected coupling, every node crossing split
    in C). Timed: the stepping only (``FECrane.run`` from a prepared initial state); the
    set-up (factor, selected inverse, static state) is in the notes. The baseline column
    is the legacy NumPy loop on the same mesh where it is affordable (dense inverse up
    to 600 DOFs, SuperLU above), timed alternately.
    """
    from gantryctl import FECrane, Initial

    steps = 400 if settings.quick else 2000
    t_end = steps * DT
    reps = max(1, min(settings.repeats, 5))
    rows = []
    for refine in ((1, 4) if settings.quick else (1, 4, 16, 88)):
        fem = assemble(thesis_frame(refine))
        t0 = time.perf_counter()
        sim = FECrane(fem, CRANE, DT)
        st0 = sim.initial_state(Initial(x_T=X0))
        t_setup = time.perf_counter() - t0
        nat = st0.frame.native() is not None

        def run_native(sim=sim):
            sim.run(Initial(x_T=X0), t_end, inputs=DRIVE)

        row = {"case": f"native coupled step, thesis frame x{refine}", "dofs": fem.n_free, "steps": steps}
        if fem.n_free <= 1300:
            ref = FECrane(fem, CRANE, DT, solver="auto" if fem.n_free <= 600 else "dense")
            pt = paired_times(run_native, lambda: ref.run(Initial(x_T=X0), t_end, inputs=DRIVE), reps)
            row.update(**pt.row(), baseline="legacy NumPy loop (dense inverse / SuperLU)")
        else:
            row.update(time_s=median_time(run_native, reps))
        z = "Z_e kept" if sim.sim.nm.Z is not None else "no Z_e (second solve, selected inverse)"
        row["notes"] = (f"{1e6 * row['time_s'] / steps:.1f} us/step, native={nat}, kd={sim.sim.nm.chol.kd}, {z}; "
                        f"set-up {t_setup:.2f} s")
        rows.append(row)
    return rows


@register("reduced_vs_scipy_compiled", "reduced 20-mode plant, 40 s, at equal accuracy: fixed-step native roll vs "
                                       "solve_ivp on the same compiled equations")
def reduced_vs_scipy_compiled(settings):
    """Rows: the time to reach an accuracy, gantryctl's reduced plant (compiled step looped
    in C) against the best SciPy run on the *same* compiled right-hand side (a native
    ctypes call with the parameters built in), timed alternately.

    Case III driven by a force (``benchmarks.linearize._scenario("force")``): 20 modes,
    Rayleigh 0.5 %, Table 5.3 crane, 40 s. Accuracy: max relative error of theta and c_p
    vertical on a 0.04 s grid against DOP853 at rtol 1e-12 on the compiled equations.

    A work-precision comparison: for each target accuracy, gantryctl's fastest setting
    that reaches it (DOP853 or RK4 over a grid of steps) against SciPy's fastest
    (``solve_ivp`` DOP853 or RK45 over rtol 1e-4 .. 1e-10, atol = 1e-3 rtol). The free
    trolley and swing make the 40 s trajectory sensitive: a change at round-off moves it
    by ~1e-6 (measured as the floor: the native roll against CasADi's JIT integrator of
    the same step, another operation order, and SciPy rtol 1e-11 against the
    reference). Targets are kept at 3x that floor or above, where an error is the
    method's and not the round-off's.
    """
    import casadi as ca
    from scipy.integrate import solve_ivp

    from gantryctl.compiled import native_vector
    from gantryctl.io import load_model
    from gantryctl.linearize import load_crane_params
    from gantryctl.reduce import ReducedPlant, modal_basis

    from .linearize import N_MODES, _errors, _roundoff_floor, _sampled_inputs, _scenario

    crane = load_crane_params()
    frame = load_model("thesis_frame").frame
    plant = ReducedPlant(modal_basis(frame, N_MODES, rayleigh_zeta=0.005), crane, trolley="force")
    x0, u0 = _scenario("force", plant)
    T = 10.0 if settings.quick else 40.0
    grid = 0.04
    t_eval = np.arange(0.0, T + 1e-9, grid)
    nx = plant.n_x
    v = ca.SX.sym("v", nx + 1)
    rhs = native_vector(ca.Function("reduced_rhs_p", [v], [plant.core.rhs(v[:nx], ca.vertcat(v[nx], 0, 0),
                                                                        ca.DM(plant.p))]))
    buf = np.zeros(nx + 1)

    def f(t, x):
        buf[:nx] = x
        buf[nx] = u0(t)
        return rhs(buf).copy()

    def scipy_run(method, rtol):
        t0 = time.perf_counter()
        sol = solve_ivp(f, (0.0, T), x0, method=method, rtol=rtol, atol=rtol * 1e-3, t_eval=t_eval)
        return sol.y.T, time.perf_counter() - t0, int(sol.nfev)

    f(0.0, x0)
    ref, _, _ = scipy_run("DOP853", 1e-12)
    # the floor: two orders of the same arithmetic, and SciPy one decade off the reference
    floor = max(*_roundoff_floor(plant, x0, u0, T, grid), *_errors(plant, scipy_run("DOP853", 1e-11)[0], ref))
    scipy = []
    for method in ("DOP853", "RK45"):
        for rtol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            X, t, nfev = scipy_run(method, rtol)
            scipy.append({"error": max(_errors(plant, X, ref)), "time": t, "method": method, "rtol": rtol,
                          "label": f"{method} rtol {rtol:g} ({nfev} evals)"})
    ours = []
    for method, dts in (("dop853", (0.04, 0.02, grid / 3, 0.01, 0.008, 0.005, 0.004, 0.0025)),
                        ("rk4", (0.004, 0.002, 0.001))):
        for dt in dts:
            U = _sampled_inputs(u0, T, dt)
            plant.simulate(x0, U[:, :10], dt=dt, method=method)  # compile (cached on disk)
            t0 = time.perf_counter()
            X = plant.simulate(x0, U, dt=dt, method=method).states.T[::int(round(grid / dt))]
            t = time.perf_counter() - t0
            err = max(_errors(plant, X, ref))
            ours.append({"error": err if np.isfinite(err) else np.inf, "time": t, "method": method, "dt": dt,
                         "U": U, "label": f"{method} dt={dt * 1e3:.3g} ms"})
    rows = []
    for target in (t for t in (1e-3, 1e-4, 1e-5, 1e-6) if t >= 3 * floor):
        mine = [o for o in ours if o["error"] <= target]
        theirs = [s for s in scipy if s["error"] <= target]
        row = {"case": f"error <= {target:.0e}, reduced {N_MODES} modes, {T:g} s", "dofs": nx, "target": target,
               "roundoff_floor": floor}
        if not mine or not theirs:
            row["notes"] = (f"{'gantryctl' if not mine else 'SciPy'} reaches no error <= {target:.0e} "
                            f"(floor {floor:.1e})")
            rows.append(row)
            continue
        a, b = min(mine, key=lambda o: o["time"]), min(theirs, key=lambda s: s["time"])
        pt = paired_times(lambda a=a: plant.simulate(x0, a["U"], dt=a["dt"], method=a["method"]),
                          lambda b=b: scipy_run(b["method"], b["rtol"]), settings.repeats, warmup=0)
        row.update(**pt.row(), steps=a["U"].shape[1], error=a["error"], baseline_error=b["error"],
                   baseline=f"solve_ivp {b['label']}, same compiled rhs",
                   notes=f"{a['label']} (native roll), error {a['error']:.1e} vs SciPy {b['error']:.1e}; "
                         f"floor {floor:.1e}")
        rows.append(row)
    return rows
