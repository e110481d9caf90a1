"""Newmark-beta with a moving element (gantryctl.newmark)."""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from gantryctl.errors import GantryError, SimulationError
from gantryctl.fe.assemble import assemble, modal_analysis
from gantryctl.io import load_model
from gantryctl.newmark import MovingChunk, NewmarkConstants, NewmarkSolver, rayleigh_damping

NO_MOVING = -np.ones((1, 12), dtype=int)


def _sdof(k=4.0 * np.pi**2, m=1.0, c=0.0, dt=0.01, **kw):
    return NewmarkSolver(sp.csr_matrix([[m]]), sp.csr_matrix([[c]]), sp.csr_matrix([[k]]),
                         NewmarkConstants(dt, **kw), NO_MOVING)


def _no_load(k0, k1):
    return MovingChunk(elem=np.zeros(k1 - k0, dtype=int), f=np.zeros((k1 - k0, 12)))


def test_table_4_1_constants():
    c = NewmarkConstants(0.01)
    a0, a1, a2, a3, a4, a5, a6, a7 = c.a
    assert (a0, a1, a2) == pytest.approx((1 / (0.25 * 1e-4), 0.5 / (0.25 * 0.01), 1 / (0.25 * 0.01)))
    assert (a3, a4, a5, a6, a7) == pytest.approx((1.0, 1.0, 0.0, 0.005, 0.005))
    assert c.unconditionally_stable
    assert not NewmarkConstants(0.01, beta=0.1, gamma=0.5).unconditionally_stable
    g = NewmarkConstants(0.02, beta=0.3025, gamma=0.6)
    assert g.a[5] == pytest.approx(0.01 * (0.6 / 0.3025 - 2.0))


@pytest.mark.parametrize("kw, field", [(dict(dt=0.0), "dt"), (dict(dt=-1e-3), "dt"), (dict(dt=np.nan), "dt"),
                                       (dict(dt=0.01, beta=0.0), "beta"), (dict(dt=0.01, gamma=-0.1), "gamma")])
def test_bad_newmark_parameters(kw, field):
    with pytest.raises(GantryError) as exc:
        NewmarkConstants(**kw)
    assert exc.value.field == field


def test_average_acceleration_free_vibration_is_the_known_discrete_solution():
    """Trapezoidal rule: q_n = cos(w_h n dt) with tan(w_h dt / 2) = w dt / 2, to round-off."""
    w, dt, ns = 2.0 * np.pi, 0.05, 400
    s = _sdof(k=w**2, dt=dt)
    run = s.run(ns, _no_load, q0=np.array([1.0]), out_dofs=[0])
    wh = 2.0 / dt * math.atan(w * dt / 2.0)
    assert np.allclose(run.out[:, 0], np.cos(wh * dt * np.arange(ns + 1)), atol=1e-12)


def _damped_forced_error(dt, t_end=2.0):
    """SDOF, 5 % damping, constant force from rest: max error vs the analytic solution."""
    w, z, F = 2.0 * np.pi, 0.05, 3.0
    s = _sdof(k=w**2, c=2 * z * w, dt=dt)
    ns = int(round(t_end / dt))

    def sched(k0, k1):
        f = np.zeros((k1 - k0, 12))
        f[:, 0] = F
        return MovingChunk(elem=np.zeros(k1 - k0, dtype=int), f=f)

    solver = NewmarkSolver(s.M, s.C, s.K, s.constants, np.r_[0, -np.ones(11, int)][None, :])
    run = solver.run(ns, sched, out_dofs=[0])
    t = dt * np.arange(ns + 1)
    wd = w * math.sqrt(1 - z * z)
    exact = F / w**2 * (1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t)))
    return np.abs(run.out[:, 0] - exact).max()


def test_second_order_in_dt_with_damping_in_the_effective_load():
    """Standard form (damping term kept in the effective load, unlike the printed Eq. 64)."""
    errs = [_damped_forced_error(dt) for dt in (0.02, 0.01, 0.005)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((rates > 1.9) & (rates < 2.1)), rates


def test_woodbury_equals_refactor_for_general_rank_updates():
    """A random non-symmetric rank-r moving block on the thesis frame: both paths agree."""
    fem = assemble(load_model("thesis_frame").frame)
    fr = fem.frame
    md = fem.free_index(fem.element_dofs[fr.top_beam])
    a, b, _ = rayleigh_damping(fem, 0.02)
    consts = NewmarkConstants(0.005)
    s = NewmarkSolver(fem.Mff, a * fem.Mff + b * fem.Kff, fem.Kff, consts, md)
    rng = np.random.default_rng(7)
    ns, r = 120, 4
    elem = rng.integers(0, md.shape[0], size=ns + 1)
    U = rng.normal(size=(ns + 1, 12, r))
    Vm = 20.0 * rng.normal(size=(ns + 1, r, 12))
    Vc = 5e2 * rng.normal(size=(ns + 1, r, 12))
    Vk = 1e5 * rng.normal(size=(ns + 1, r, 12))
    f = 1e3 * rng.normal(size=(ns + 1, 12))

    def sched(k0, k1):
        return MovingChunk(elem=elem[k0:k1], f=f[k0:k1], U=U[k0:k1], Vm=Vm[k0:k1], Vc=Vc[k0:k1], Vk=Vk[k0:k1])

    out = np.arange(fem.n_free)
    w = s.run(ns, sched, out_dofs=out, chunk=37)
    x = s.run(ns, sched, out_dofs=out, method="refactor")
    assert np.abs(w.out - x.out).max() <= 1e-10 * np.abs(x.out).max()
    assert np.allclose(w.a, x.a, rtol=0, atol=1e-9 * np.abs(x.a).max())


def test_banded_dense_and_sparse_factorizations_agree():
    fem = assemble(load_model("portal_frame").frame)
    md = fem.free_index(fem.element_dofs[fem.frame.top_beam])
    rng = np.random.default_rng(1)
    ns = 200
    elem = rng.integers(0, md.shape[0], size=ns + 1)
    f = rng.normal(size=(ns + 1, 12))

    def sched(k0, k1):
        return MovingChunk(elem=elem[k0:k1], f=f[k0:k1])

    solvers = [NewmarkSolver(fem.Mff, 0 * fem.Mff, fem.Kff, NewmarkConstants(0.002), md, solver=sv)
               for sv in ("banded", "dense", "splu", "auto")]
    assert [s.solver for s in solvers] == ["banded", "dense", "splu", "banded"]
    runs = [s.run(ns, sched, out_dofs=np.arange(fem.n_free)) for s in solvers]
    for r in runs[:2]:
        assert np.abs(r.out - runs[2].out).max() <= 1e-11 * np.abs(runs[2].out).max()
    # outputs come back in the caller's numbering, whatever the internal renumbering
    assert not np.array_equal(solvers[0].perm, np.arange(fem.n_free))
    assert np.allclose(runs[0].q, runs[0].out[-1], rtol=0, atol=0)


def test_rayleigh_damping_gives_the_ratio_at_the_two_lowest_modes():
    fem = assemble(load_model("portal_frame").frame)
    a, b, (w1, w2) = rayleigh_damping(fem, 0.005)
    md = modal_analysis(fem, 4)
    assert (w1, w2) == pytest.approx(tuple(md.omega[:2]))
    for i in (0, 1):
        phi = md.shapes[fem.free, i]
        c = phi @ ((a * fem.Mff + b * fem.Kff) @ phi)
        assert c / (2 * md.omega[i]) == pytest.approx(0.005, rel=1e-9)
    assert rayleigh_damping(fem, 0.0) == (0.0, 0.0, ())
    with pytest.raises(GantryError) as exc:
        rayleigh_damping(fem, 1.5)
    assert exc.value.field == "damping"


def test_blow_up_stops_with_the_time_and_the_state():
    """An unstable beta (conditionally stable, w dt far beyond the limit) overflows."""
    s = _sdof(k=(2 * np.pi * 50.0) ** 2, dt=0.01, beta=0.01, gamma=0.5)
    with pytest.raises(SimulationError) as exc:
        s.run(5000, _no_load, q0=np.array([1e-3]), out_dofs=[0])
    msg = str(exc.value)
    assert exc.value.field == "state" and "t = " in msg and "free DOF 0" in msg


def test_bad_run_inputs():
    s = _sdof()
    with pytest.raises(GantryError) as exc:
        s.run(0, _no_load)
    assert exc.value.field == "n_steps"
    with pytest.raises(GantryError) as exc:
        s.run(3, _no_load, q0=np.array([np.nan]))
    assert exc.value.field == "q0"
    with pytest.raises(GantryError) as exc:
        s.run(3, _no_load, method="explicit")
    assert exc.value.field == "method"
    with pytest.raises(GantryError) as exc:
        NewmarkSolver(sp.eye(2), sp.eye(2), sp.eye(3), NewmarkConstants(0.1), NO_MOVING)
    assert exc.value.field == "M"


def test_native_schedule_loop_equals_the_numpy_loop():
    """gk_newmark (C) and MovingNewmark's NumPy loop: one arithmetic, to round-off (1e-12 of the peak)."""
    fem = assemble(load_model("thesis_frame").frame)
    md = fem.free_index(fem.element_dofs[fem.frame.top_beam])
    a, b, _ = rayleigh_damping(fem, 0.02)
    s = NewmarkSolver(fem.Mff, a * fem.Mff + b * fem.Kff, fem.Kff, NewmarkConstants(0.005), md)
    # the native loop is what runs: without a C compiler there is nothing to compare, and
    # that is a failure of the set-up (the tests need gcc, as the simulators do), not a skip
    assert s.nm._native_tables() is not None, "the native Newmark loop was not built: is gcc on the PATH?"
    rng = np.random.default_rng(3)
    ns, r = 80, 3
    elem = rng.integers(0, md.shape[0], size=ns + 1)
    U = rng.normal(size=(ns + 1, 12, r))
    Vm, Vc, Vk = (sc * rng.normal(size=(ns + 1, r, 12)) for sc in (20.0, 5e2, 1e5))
    f = 1e3 * rng.normal(size=(ns + 1, 12))

    def sched(k0, k1):
        return MovingChunk(elem=elem[k0:k1], f=f[k0:k1], U=U[k0:k1], Vm=Vm[k0:k1], Vc=Vc[k0:k1], Vk=Vk[k0:k1])

    out = np.arange(fem.n_free)
    native = s.run(ns, sched, out_dofs=out)
    s.nm._nt = None  # the NumPy loop
    numpy_ = s.run(ns, sched, out_dofs=out)
    assert np.abs(native.out - numpy_.out).max() <= 1e-12 * np.abs(numpy_.out).max()
