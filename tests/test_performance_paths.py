"""The fast paths give the numbers of the reference paths (issue 10).

* the banded Cholesky factor and its selected inverse against dense linear algebra;
* the native coupled step loop (banded Cholesky + Newmark update + compiled crane pass in
  C) against the NumPy loop on the legacy dense inverse, across node crossings, for the
  corrected and the thesis couplings and on a mesh above the dense limit without the
  per-element ``Z_e`` blocks;
* the full-FE simulator's native steps, open loop and with a controller in the loop;
* the compiled rolled steps of the rigid and reduced simulators against their
  interpreted CasADi Functions.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp

import gantryctl.coupled as cpl
from gantryctl.cases import BangBang, run_crane
from gantryctl.coupled import BandedCholesky, CoupledSimulator, TopBeamSupport
from gantryctl.eom import CraneParams, static_stretch
from gantryctl.fe.assemble import assemble
from gantryctl.params import Initial

CRANE = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5)  # thesis Table 5.3

pytestmark = pytest.mark.skipif(cpl._kernel() is None, reason="needs a C compiler")


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_banded_cholesky_solves_and_selected_inverse(fe):
    A = (fe.Kff + 1.6e5 * fe.Mff).tocsr()
    ch = BandedCholesky(A)
    assert ch.kd < 80 and ch.n == fe.n_free
    Ad = A.toarray()
    rng = np.random.default_rng(1)
    b = rng.standard_normal(ch.n)
    x_ref = np.linalg.solve(Ad, b)
    assert _rel(ch.solve(b), x_ref) < 1e-11
    B = rng.standard_normal((ch.n, 5))
    assert _rel(ch.solve(B), np.linalg.solve(Ad, B)) < 1e-11
    # every entry of A^-1 coupling two DOFs of one element lies in the band
    Ainv = np.linalg.inv(Ad)
    Zb = ch.inverse_band()
    i, j = np.nonzero(np.abs(Ad) > 0)
    got = ch.inverse_entries(i, j, Zb)
    assert np.max(np.abs(got - Ainv[i, j])) < 1e-11 * np.max(np.abs(Ainv))
    with pytest.raises(ValueError):
        ch.inverse_entries(np.array([int(ch.perm[0])]), np.array([int(ch.perm[-1])]), Zb)


def _coupled(fem, coupling, solver, **kw):
    return CoupledSimulator(fem.Mff, sp.csr_matrix(fem.Mff.shape), fem.Kff, TopBeamSupport(fem), CRANE, 0.005,
                            coupling=coupling, solver=solver, output_dofs=np.arange(0, fem.n_free, 37), **kw)


@pytest.mark.parametrize("coupling", ["corrected", "thesis"])
def test_native_loop_equals_the_numpy_loop(fe, coupling):
    # 6 s of the bang-bang move from x_T = 1 m: the trolley crosses several nodes of the
    # top beam (the per-pass path with the split crane step, inside C)
    drive = BangBang.for_distance(6.0, CRANE.m_T + CRANE.m_p, 13.0)
    xc0 = [1.0, math.radians(5), math.radians(5), static_stretch(CRANE), 0, 0, 0, 0]
    nat = _coupled(fe, coupling, "banded")
    ref = _coupled(fe, coupling, "dense")
    inputs = lambda t: (drive(t), 0.0, 0.0)  # noqa: E731
    r_nat = nat.run(xc0, 6.0, inputs, progress=False)
    r_ref = ref.run(xc0, 6.0, inputs, progress=False)
    assert nat.start(xc0, np.zeros(3)).native() is not None
    assert ref.start(xc0, np.zeros(3)).native() is None
    assert r_nat["x_T"][-1] > 3.0  # several elements of 1.2 m crossed
    for name in ("x_T", "theta", "phi", "delta", "theta_dot"):
        assert _rel(r_nat[name], r_ref[name]) < 1e-9, name
    frame = [n for n in r_nat.output_names if n not in r_nat.state_names]  # x_T_ddot, f_drive, nodes, contact
    for name in frame:
        assert _rel(r_nat[name], r_ref[name]) < (1e-8 if name == "x_T_ddot" else 1e-9), name
    assert r_nat.info["iterations"] == r_ref.info["iterations"]


def test_native_loop_without_element_blocks_on_a_refined_mesh(monkeypatch):
    # 4x refined top beam (486 DOFs): with Z_e dropped (the large-mesh layout) the moving
    # element enters by a second banded solve and G_e comes from the selected inverse
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from benchmarks.moving_loads import thesis_frame

    fem = assemble(thesis_frame(4))
    drive = BangBang.for_distance(3.0, CRANE.m_T + CRANE.m_p, 13.0)
    xc0 = [1.0, math.radians(3), 0.0, static_stretch(CRANE), 0, 0, 0, 0]
    inputs = lambda t: (drive(t), 0.0, 0.0)  # noqa: E731
    ref = _coupled(fem, "corrected", "dense").run(xc0, 4.0, inputs, progress=False)
    monkeypatch.setattr(cpl, "Z_MAX_BYTES", 0)
    sim = _coupled(fem, "corrected", "banded")
    assert sim.nm.Z is None
    ref_G = _coupled(fem, "corrected", "dense").nm.G
    assert np.max(np.abs(sim.nm.G - ref_G)) < 1e-10 * np.max(np.abs(ref_G))
    got = sim.run(xc0, 4.0, inputs, progress=False)
    assert got["x_T"][-1] > 1.5  # two nodes of the 0.3 m elements crossed
    for name in ("x_T", "theta", "delta"):
        assert _rel(got[name], ref[name]) < 1e-8, name
    dofs = [n for n in got.output_names if n.startswith("dof")]  # the frame outputs (output_dofs)
    assert dofs and _rel(got.stack(dofs), ref.stack(dofs)) < 1e-8


def test_native_run_reports_the_beam_end_and_blow_up_like_the_numpy_loop(fe):
    # the trolley leaving the beam: the same truncated record from both loops
    drive = BangBang(force=2000.0, t1=100.0)
    xc0 = [9.0, 0.0, 0.0, static_stretch(CRANE), 0, 0, 0, 0]
    inputs = lambda t: (drive(t), 0.0, 0.0)  # noqa: E731
    a = _coupled(fe, "corrected", "banded").run(xc0, 10.0, inputs, progress=False)
    b = _coupled(fe, "corrected", "dense").run(xc0, 10.0, inputs, progress=False)
    assert a.info["truncated"] and b.info["truncated"]
    assert a.time.size == b.time.size
    assert _rel(a["x_T"], b["x_T"]) < 1e-10
    # the thesis' literal moving mass with an elastic cable diverges: stopped with the time
    sim = CoupledSimulator(fe.Mff, 0 * fe.Mff, fe.Kff, TopBeamSupport(fe), CRANE, 0.005, trolley="acceleration",
                           coupling="thesis", moving_mass="total", solver="banded")
    xc0 = [6.0, math.radians(5), math.radians(5), static_stretch(CRANE), 0, 0, 0, 0]
    from gantryctl.errors import SimulationError

    with pytest.raises(SimulationError, match=r"(diverged|non-finite).*t = \d"):
        sim.run(xc0, 5.0, lambda t: (0, 0, 0))


def test_fe_simulator_native_steps_open_and_closed_loop(frame):
    from gantryctl import FECrane

    class Pulse:
        switch_times = (1.0, 2.0)

        def __call__(self, t):
            return 400.0 if t < 1.0 else (-400.0 if t < 2.0 else 0.0)

    class Replay:
        inputs = ("f_x",)
        sensors = ("x_T", "theta")

        def __init__(self, fn, Ts):
            self.fn, self.sample_time = fn, Ts

        def __call__(self, t, y):
            return self.fn(t + 1e-12)

    crane = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)
    p = Pulse()
    ini = Initial(x_T=2.0, theta=math.radians(2))
    nat = FECrane(frame, crane, 0.005)
    ref = FECrane(frame, crane, 0.005, solver="dense")
    open_nat = nat.run(ini, 4.0, inputs=p)
    open_ref = ref.run(ini, 4.0, inputs=p)
    assert open_nat.outputs.shape == open_ref.outputs.shape
    assert _rel(open_nat.outputs[:8], open_ref.outputs[:8]) < 1e-9
    for k in (1, 10):
        cl = nat.run(ini, 4.0, controller=Replay(p, k * 0.005))
        # the replayed command is the open-loop input: the same run to round-off
        assert np.max(np.abs(cl.outputs - open_nat.outputs)) == 0.0
        assert np.array_equal(cl.inputs, open_nat.inputs)


def test_rolled_simulators_compiled_equal_interpreted(frame):
    from gantryctl import ReducedCrane, ReducedPlant, RigidCrane, modal_basis

    crane = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)

    class Pulse:
        switch_times = (0.5, 1.0)

        def __call__(self, t):
            return 300.0 if t < 0.5 else (-300.0 if t < 1.0 else 0.0)

    class Feedback:
        inputs = ("f_x",)
        sensors = ("x_T", "theta", "x_T_dot")
        sample_time = 0.01

        def __call__(self, t, y):
            return float(-200.0 * (y[0] - 3.0) - 400.0 * y[2] + 50.0 * y[1])

    ini = Initial(x_T=2.0, theta=math.radians(3))
    plant = ReducedPlant(modal_basis(frame, 6), crane)
    pairs = [(RigidCrane(crane, 0.005, length=12.0), RigidCrane(crane, 0.005, length=12.0, compile=False)),
             (ReducedCrane(plant, 0.002), ReducedCrane(plant, 0.002, compile=False))]
    for fast, ref in pairs:
        assert fast._native_roll() is not None and ref._native_roll() is None
        a, b = fast.run(ini, 1.5, inputs=Pulse()), ref.run(ini, 1.5, inputs=Pulse())
        assert _rel(a.states, b.states) < 1e-12
        a, b = fast.run(ini, 1.5, controller=Feedback()), ref.run(ini, 1.5, controller=Feedback())
        assert _rel(a.states, b.states) < 1e-12
        assert _rel(a.inputs, b.inputs) < 1e-12
    # the reduced simulator reads state sensors from the state: the plant's outputs agree
    red = pairs[1][0]
    st = red.advance(red.initial_state(ini), 0.2, 100.0)
    names = ("x_T", "theta", "x_T_dot", "theta_dot")
    full = dict(zip(red._meas.output_names, red._meas.outputs_of(st.x)))
    assert np.allclose(red.measure(st, names), [full[n] for n in names], rtol=0, atol=1e-15)
