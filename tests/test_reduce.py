"""Modal reduction of the frame and the reduced nonlinear plant (gantryctl.reduce).

References:
* the frame's full FE model (static_solve, the assembled K and M) for the basis and the
  modal truncation of static deflections;
* eom's monolithic model with ``modal_beam_field`` (the one symbolic source, solved by a
  dense symbolic solve) and an independent Newton-d'Alembert implementation in NumPy
  (``reference_rhs``) for the plant's right-hand side;
* a reduced plant with many modes for the convergence of the nonlinear simulation (the
  full-FE coupled simulator is not available yet; see docs/linear_plants.md).
"""

import math

import numpy as np
import pytest

from gantryctl import eom
from gantryctl.eom import CraneParams
from gantryctl.errors import GantryError
from gantryctl.fe.assemble import assemble, static_solve
from gantryctl.fe.element import shape_functions
from gantryctl.io import load_model
from gantryctl.reduce import ModalBasis, ReducedPlant, modal_basis, reference_rhs
from gantryctl.result import SimulationResult

CRANE = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5, c_theta=1.5, c_phi=2.0, c_delta=30.0)


@pytest.fixture(scope="module")
def basis5(fe):
    return modal_basis(fe, 5, rayleigh_zeta=0.01)


def _centre(frame):
    return float(frame.nodes[frame.cp_node][0] - frame.nodes[frame.elements[frame.top_beam[0], 0]][0])


# ----------------------------------------------------------------------------------------
# the basis
# ----------------------------------------------------------------------------------------
def test_basis_is_mass_normalised_and_k_orthogonal_with_static_corrections(fe):
    b = modal_basis(fe, 6, static_correction=4)
    S = b.shapes[fe.free]
    Mr = S.T @ (fe.Mff @ S)
    Kr = S.T @ (fe.Kff @ S)
    np.testing.assert_allclose(Mr, np.eye(b.n), rtol=0, atol=1e-10)
    np.testing.assert_allclose(Kr, np.diag(b.omega**2), rtol=0, atol=1e-9 * b.omega.max() ** 2)
    assert b.kinds == ("mode",) * 6 + ("static",) * 4 and b.n_modes == 6 and b.n_static == 4
    # the modes are the frame's; the corrections lie above them (Ritz frequencies)
    assert np.all(b.omega[6:] > b.omega[5])


def test_rayleigh_and_modal_damping(fe):
    b = modal_basis(fe, 4, rayleigh=(0.3, 2e-4))
    np.testing.assert_allclose(b.damping, 0.3 + 2e-4 * b.omega**2, rtol=1e-14)
    b2 = b.with_damping(zeta=0.02)
    np.testing.assert_allclose(b2.damping, 0.04 * b.omega, rtol=1e-14)
    b3 = modal_basis(fe, 4, rayleigh_zeta=0.005)  # thesis Eq. 53-54: 0.5 % at modes 1 and 2
    z = b3.damping / (2 * b3.omega)
    np.testing.assert_allclose(z[:2], 0.005, rtol=1e-12)


def test_shapes_along_the_beam_interpolate_with_the_element_shape_functions(frame, basis5):
    b = basis5
    xn = b.top_x
    # at nodes: the nodal DOFs themselves (v = uy, v' = rz, w' = -ry)
    for i in (0, 3, xn.size - 1):
        rows = b.shapes[6 * b.top_nodes[i]:6 * b.top_nodes[i] + 6]
        np.testing.assert_allclose(b.shapes_at(xn[i]), rows[:3], rtol=0, atol=1e-14)
        d1 = b.shapes_at(xn[i], deriv=1)
        np.testing.assert_allclose(d1[1], rows[5], rtol=0, atol=1e-12)
        np.testing.assert_allclose(d1[2], -rows[4], rtol=0, atol=1e-12)
    # derivatives are the x-derivatives of the values (central differences inside an element)
    x, h = 0.37 * xn[1] + 0.63 * xn[2], 1e-5
    fd1 = (b.shapes_at(x + h) - b.shapes_at(x - h)) / (2 * h)
    fd2 = (b.shapes_at(x + h) - 2 * b.shapes_at(x) + b.shapes_at(x - h)) / h**2
    np.testing.assert_allclose(b.shapes_at(x, deriv=1), fd1, rtol=0, atol=1e-8 * np.abs(fd1).max())
    np.testing.assert_allclose(b.shapes_at(x, deriv=2), fd2, rtol=0, atol=1e-4 * np.abs(fd2).max())
    # vertical and lateral shapes are C1 across a node, the axial one only C0
    xm = xn[2]
    left, right = b.shapes_at(xm - 1e-9, deriv=1), b.shapes_at(xm + 1e-9, deriv=1)
    np.testing.assert_allclose(left[1:], right[1:], rtol=0, atol=1e-6 * np.abs(left).max())
    # the same as the symbolic field of eom (modal_beam_field)
    field = eom.modal_beam_field(b.n, xn.size - 1)
    model = eom.build_crane_model(field, rigid_cable=True, planar=True)
    p = model.pack_params(CRANE, np.r_[xn, b.top_shapes.flatten(order="F")])
    eta = np.linspace(0.1, -0.2, b.n)
    rT = np.asarray(model.positions(np.r_[eta, x, 0.0], p)[0]).ravel()
    np.testing.assert_allclose(rT - [x, 0, 0], b.shapes_at(x) @ eta, rtol=0, atol=1e-15)


def test_static_deflection_converges_to_full_fe_with_n_and_is_exact_with_corrections(fe, frame):
    """Reference (a): frame-only modal truncation against the full FE static solution."""
    s = 0.5 * (frame.top_beam_x[3] + frame.top_beam_x[4])  # between nodes
    W = (CRANE.m_T + CRANE.m_p) * CRANE.g
    b_all = modal_basis(fe, 80)
    e, zeta, L = b_all.locate(s)
    N = shape_functions(zeta[0], L[0])[0]
    F = np.zeros(fe.n_dofs)
    dofs = (6 * b_all.top_nodes[[e[0], e[0] + 1]][:, None] + np.arange(6)).ravel()
    F[dofs] = -W * N[1]
    ref = static_solve(fe, F)
    cp = 6 * frame.cp_node + 1
    errs = {}
    for n in (5, 10, 20, 40, 80):
        eta = b_all.truncate(n).static_deflection(s, (0.0, -W, 0.0))
        errs[n] = abs(b_all.shapes[cp, :n] @ eta - ref[cp]) / abs(ref[cp])
    ns = sorted(errs)
    assert all(errs[a] >= errs[b] * 0.999 for a, b in zip(ns, ns[1:]))  # falls with n
    assert errs[80] < 0.01 and errs[5] > 0.01
    # static corrections for every top-beam load (forces + moments at all nodes): exact
    nst = 2 * b_all.top_x.size
    bc = modal_basis(fe, 5, static_correction=nst)
    eta = bc.static_deflection(s, (0.0, -W, 0.0))
    np.testing.assert_allclose(bc.expand(eta)[fe.free], ref[fe.free], rtol=0, atol=1e-9 * np.abs(ref).max())
    # and a few of them already beat many modes at c_p
    b8 = modal_basis(fe, 5, static_correction=3)
    e8 = abs(b8.shapes[cp] @ b8.static_deflection(s, (0.0, -W, 0.0)) - ref[cp]) / abs(ref[cp])
    assert e8 < errs[40]


# ----------------------------------------------------------------------------------------
# the plant's equations: one symbolic source, and an independent check
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("planar,rigid_cable,trolley", [(False, False, "force"), (True, False, "acceleration"),
                                                        (False, True, "acceleration"), (True, True, "force")])
def test_plant_equals_eom_monolithic_modal_beam_model_and_numpy(basis5, planar, rigid_cable, trolley):
    b = basis5
    pl = ReducedPlant(b, CRANE, planar=planar, rigid_cable=rigid_cable, trolley=trolley)
    em = eom.build_crane_model(eom.modal_beam_field(b.n, b.top_x.size - 1), planar=planar,
                               rigid_cable=rigid_cable, trolley=trolley)
    pm = em.pack_params(CRANE, np.r_[b.top_x, b.top_shapes.flatten(order="F")])
    ps = em.pack_support(np.eye(b.n), np.diag(b.damping), np.diag(b.omega**2))
    nc, nq = pl.n_c, pl.n_q
    perm = np.r_[np.arange(nc, nq), np.arange(nc), nq + np.arange(nc, nq), nq + np.arange(nc)]
    r = np.random.default_rng(3)
    for x_T in (0.2, 3.7, b.top_x[5], 11.9):
        x = r.normal(size=pl.n_x) * 0.2
        x[0] = x_T
        x[nc:nq] *= 0.05
        u = r.normal(size=3) * [300.0, 50.0, 100.0]
        got = pl.xdot(x, u)
        ref = np.asarray(em.rhs(x[perm], u, pm, ps)[0]).ravel()[np.argsort(perm)]
        ind = reference_rhs(pl, x, u)
        scale = np.max(np.abs(ref))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(ind, ref, rtol=0, atol=1e-11 * scale)


def test_rigid_frame_plant_is_eoms_rigid_model():
    pl = ReducedPlant(None, CRANE, planar=False)
    em = eom.build_crane_model(None)
    x = np.array([1.0, 0.1, -0.2, 0.01, 0.3, -0.4, 0.2, 0.1])
    u = np.array([10.0, 0.0, 5.0])
    np.testing.assert_allclose(pl.xdot(x, u), np.asarray(em.rhs(x, u, em.pack_params(CRANE), [])[0]).ravel(),
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(reference_rhs(pl, x, u), pl.xdot(x, u), rtol=0, atol=1e-12)
    assert pl.output_names == ("x_T", "theta", "phi", "delta")


# ----------------------------------------------------------------------------------------
# simulation
# ----------------------------------------------------------------------------------------
def test_simulate_matches_stepwise_rk4_and_dop853_is_eighth_order(basis5, tmp_path):
    pl = ReducedPlant(basis5, CRANE, planar=True, outputs=("x_T", "theta", "cp_y", "v_T", "y_p"))
    x0 = pl.rest_state(4.0)
    x0[1] = 0.1
    dt, N = 0.004, 60
    U = np.zeros((1, N))
    U[0, :20] = 200.0
    res = pl.simulate(x0, U, dt=dt, chunk=25)  # several chunks
    xk = x0.copy()
    u3 = pl.full_input(U)
    for k in range(N):
        k1 = pl.xdot(xk, u3[:, k])
        k2 = pl.xdot(xk + dt / 2 * k1, u3[:, k])
        k3 = pl.xdot(xk + dt / 2 * k2, u3[:, k])
        k4 = pl.xdot(xk + dt * k3, u3[:, k])
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert isinstance(res, SimulationResult)
    np.testing.assert_allclose(res.states[:, -1], xk, rtol=0, atol=1e-12)
    assert res.states.shape == (pl.n_x, N + 1) and res.outputs.shape == (5, N + 1)
    # outputs: c_p vertical is the mode shapes there; v_T the field under the trolley
    cp = pl.basis.node_translations(pl.basis.frame.cp_node)[1]
    np.testing.assert_allclose(res["cp_y"], res.states[pl.n_c:pl.n_q].T @ cp, rtol=0, atol=1e-15)
    vT = [pl.basis.shapes_at(x[0])[1] @ x[pl.n_c:pl.n_q] for x in res.states.T]
    np.testing.assert_allclose(res["v_T"], vT, rtol=0, atol=1e-15)
    # fixed-step DOP853: order 8 on a smooth stretch (no element boundary crossed)
    ref = pl.simulate(x0, np.repeat(U[:, :1], 10, axis=1), dt=0.02, substeps=8, method="dop853").states[:, -1]
    errs = [np.max(np.abs(pl.simulate(x0, np.repeat(U[:, :1], 10, axis=1), dt=0.02, substeps=m,
                                      method="dop853").states[:, -1] - ref)) for m in (1, 2)]
    assert 2**6.5 < errs[0] / errs[1] < 2**9.5
    df = res.to_pandas()
    assert list(df.columns[:5]) == ["x_T", "theta", "cp_y", "v_T", "y_p"] and df.index.name == "time"
    res.save(tmp_path / "r.npz")
    z = np.load(tmp_path / "r.npz")
    assert tuple(z["output_names"]) == res.output_names and z["states"].shape == res.states.shape


@pytest.mark.parametrize("trolley", ["acceleration", "force"])
def test_fixed_step_keeps_its_order_across_element_nodes(basis5, trolley):
    """The step is split where the trolley crosses a node (u', v'', w'' jump there).

    The trolley runs from 3.3 m at 1 m/s over the nodes at 3.6 and 4.8 m in 1.6 s; the
    fixed-step DOP853 error falls by ~2^8-2^9 per halving of dt (observed 420-650).
    """
    pl = ReducedPlant(basis5, CRANE, planar=True, trolley=trolley)
    x0 = pl.rest_state(3.3)
    x0[1], x0[pl.n_q] = 0.1, 1.0

    def run(dt, sub=1):
        return pl.simulate(x0, np.zeros((3, int(round(1.6 / dt)))), dt=dt, substeps=sub, method="dop853").states[:, -1]

    ref = run(0.01, 16)
    assert ref[0] > 4.85  # both nodes crossed
    e = [np.max(np.abs(run(dt) - ref)) for dt in (0.04, 0.02, 0.01)]
    assert e[0] / e[1] > 2**6.5 and e[1] / e[2] > 2**6.5


def test_nonlinear_io_system_wraps_the_same_dynamics(basis5):
    pl = ReducedPlant(basis5, CRANE, inputs=("f_x", "f_z"))
    sysn = pl.to_nlsys()
    assert sysn.ninputs == 2 and sysn.nstates == pl.n_x and list(sysn.output_labels) == list(pl.output_names)
    x = pl.rest_state(5.0)
    x[1] = 0.05
    np.testing.assert_allclose(sysn._rhs(0.0, x, np.array([10.0, 3.0])), pl.xdot(x, [10.0, 3.0, 0.0]),
                               rtol=1e-14)
    np.testing.assert_allclose(sysn._out(0.0, x, np.zeros(2)), pl.outputs_of(x), rtol=1e-14)


@pytest.mark.slow
def test_reduced_plant_converges_to_the_full_fe_coupled_simulation_case_I_and_III(fe, frame):
    """The reduced nonlinear plant against the full-FE coupled simulator (all 306 DOFs).

    Reference: ``gantryctl.coupled.CoupledSimulator`` (Newmark on the full frame, RK4 on
    the crane, "corrected" coupling, dt = 1 ms: time-converged to 1e-5 here), started
    from the same static deflection under the hanging payload (its API as of this
    commit: ``run(xc0, t_end, inputs(t), q0=)``). Case I: trolley held at
    c_p, initial swing 5 deg / 5 deg (Table 5.3, m_p = 1200 kg); case III: drive
    +-1250 N for 1 s each way from s = 3 m. 3 s, Rayleigh damping 0.5 %.
    Observed errors (theta, phi, c_p vertical): case I n = 8: 6e-4, 1.2e-2, 9.4e-2;
    n = 32: 7e-5, 5.7e-4, 8.1e-3; case III n = 8: 1.7e-2, 1.8e-3, 5.4e-2; n = 32:
    7.1e-3, 7.9e-4, 6.5e-3. Below 1 % from n = 32: the 23.4 Hz vertical mode (27) moves
    c_p as much as the first vertical mode, the 31.3 Hz axial mode (30) carries the
    trolley. Static corrections (8 modes + 4) bring c_p to 1.2-1.3 %.
    """
    from gantryctl.coupled import CoupledSimulator, TopBeamSupport
    from gantryctl.fe.assemble import rayleigh_coefficients
    from gantryctl.linearize import static_equilibrium

    cr = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5)
    w = modal_basis(fe, 2).omega
    a, bb = rayleigh_coefficients(w[0], w[1], 0.005)
    cp = fe.free_index([6 * frame.cp_node + 1])[0]
    T, dt = 3.0, 0.002
    N = int(round(T / dt))
    for case in ("I", "III"):
        tr = "acceleration" if case == "I" else "force"
        s = _centre(frame) if case == "I" else 3.0
        U = np.zeros((3, N))
        if case == "III":
            U[0, :500] += 1250.0
            U[0, 500:1000] -= 1250.0
        err = {}
        for n, k in ((8, 0), (32, 0), (8, 4)):
            b = modal_basis(fe, n, static_correction=k, directions="xyz", rayleigh=(a, bb))
            pl = ReducedPlant(b, cr, trolley=tr, outputs=("theta", "phi", "cp_y"))
            op = static_equilibrium(pl, s)
            x0 = op.x.copy()
            x0[1] = x0[2] = math.radians(5.0)
            Y = pl.simulate(x0, U + op.u[:, None], dt=dt).outputs.T
            if n == 8 and k == 0:
                sim = CoupledSimulator(fe.Mff, a * fe.Mff + bb * fe.Kff, fe.Kff, TopBeamSupport(fe), cr, dt / 2,
                                       trolley=tr, coupling="corrected", output_dofs=[cp], output_names=["cp_y"],
                                       compile=False)
                xr = np.zeros(8)
                xr[0], xr[3] = s, cr.m_p * cr.g / cr.k
                xc0 = xr.copy()
                xc0[1] = xc0[2] = math.radians(5.0)
                u_fx = op.u[0]

                def inputs(t, u_fx=u_fx, case=case):
                    bang = 0.0 if case == "I" else (1250.0 if t < 1.0 else (-1250.0 if t < 2.0 else 0.0))
                    return (u_fx + bang, 0.0, 0.0)

                run = sim.run(xc0, T, inputs, q0=sim.static_state(s, xr), progress=False)
                ref = np.column_stack([run["theta"][::2], run["phi"][::2], run["cp_y"][::2]])
            err[(n, k)] = np.max(np.abs(Y - ref), axis=0) / np.max(np.abs(ref), axis=0)
        assert np.all(err[(32, 0)] < err[(8, 0)])
        assert np.all(err[(32, 0)] < 0.01), (case, err)
        assert err[(8, 0)][2] > 0.05 > err[(8, 4)][2]  # c_p: static corrections recover most


# ----------------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------------
def test_bad_inputs_raise_naming_the_field(fe, basis5):
    with pytest.raises(GantryError) as e:
        modal_basis(fe, 0)
    assert e.value.field == "n_modes"
    with pytest.raises(GantryError) as e:
        modal_basis(fe, fe.n_free + 1)
    assert e.value.field == "n_modes" and str(fe.n_free) in str(e.value)
    with pytest.raises(GantryError) as e:
        modal_basis(fe, fe.n_free - 1, static_correction=5)
    assert e.value.field == "static_correction"
    with pytest.raises(GantryError) as e:
        basis5.locate(12.5)
    assert e.value.field == "s"
    with pytest.raises(GantryError) as e:
        ReducedPlant(basis5, CRANE, outputs=("theta", "cp_q"))
    assert e.value.field == "outputs" and "cp_q" in str(e.value)
    with pytest.raises(GantryError) as e:
        ReducedPlant(basis5, CRANE, inputs=("f_y",))
    assert e.value.field == "inputs"
    with pytest.raises(GantryError) as e:
        ReducedPlant(basis5, CRANE, rigid_cable=True, inputs=("f_x", "f_h"))
    assert e.value.field == "inputs"
    with pytest.raises(GantryError) as e:
        ReducedPlant(basis5, CRANE, nodes=("nope",))
    assert e.value.field == "node"
    with pytest.raises(GantryError) as e:
        ReducedPlant("modes", CRANE)
    assert e.value.field == "basis"
    with pytest.raises(GantryError) as e:
        modal_basis(fe, 3, zeta=0.01, rayleigh=(0.1, 0.0))
    assert e.value.field == "damping"
    pl = ReducedPlant(basis5, CRANE, planar=True)
    x0 = pl.rest_state(11.5)
    with pytest.raises(GantryError, match="leaves the top beam") as e:
        pl.simulate(x0, np.full((1, 400), 2000.0), dt=0.005)
    assert e.value.field == "x_T"
    with pytest.raises(GantryError) as e:
        pl.simulate(x0[:-1], np.zeros((1, 3)), dt=0.01)
    assert e.value.field == "x0"
    with pytest.raises(GantryError) as e:
        pl.simulate(x0, np.zeros((2, 3)), dt=0.01)
    assert e.value.field == "u"
    assert isinstance(basis5, ModalBasis)
