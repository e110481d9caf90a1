"""Linear plants (gantryctl.linearize) and the ``gantryctl linearize`` command.

References: the classical rigid pendulum on a free trolley (poles and zeros), CasADi's
Jacobian of the explicit plant, an independent linearization of the crane on the *full*
FE frame (``full_fe_second_order``: every free DOF, no modal reduction, no CasADi), the
frame's own modal frequencies, the nonlinear reduced simulation (small-signal scaling and
FFT-based frequency responses).
"""

import dataclasses
import json
import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from gantryctl.cli import main
from gantryctl.eom import CraneParams
from gantryctl.errors import GantryError
from gantryctl.fe.assemble import assemble
from gantryctl.io import load_model
from gantryctl.linearize import (PlantFamily, full_fe_second_order, linear_plant, linearize, linearize_at,
                                 load_crane_params, modal_summary, plant_family, pole_migration, second_order,
                                 static_equilibrium, transfer, truncation_report)
from gantryctl.reduce import ReducedPlant, modal_basis

G = 9.81


@pytest.fixture(scope="module")
def ch6():
    return load_crane_params(variant="chapter6")


def _centre(frame):
    return float(frame.nodes[frame.cp_node][0] - frame.nodes[frame.elements[frame.top_beam[0], 0]][0])


# ----------------------------------------------------------------------------------------
# crane parameter file
# ----------------------------------------------------------------------------------------
def test_crane_file_table_5_3_and_chapter6_variant(tmp_path):
    t53 = load_crane_params()
    assert (t53.m_T, t53.m_p, t53.l_p, t53.k, t53.g) == (50.0, 1200.0, 1.0, 2.5e5, 9.81)
    assert load_crane_params(variant="chapter6").m_p == 200.0
    with pytest.raises(GantryError) as e:
        load_crane_params(variant="chapter7")
    assert e.value.field == "crane.variants"
    bad = tmp_path / "c.toml"
    bad.write_text("[crane]\nm_T = 50.0\nm_p = 200.0\nl_p = 1.0\nk = 1e5\nmass = 3.0\n")
    with pytest.raises(GantryError) as e:
        load_crane_params(bad)
    assert e.value.field == "crane.mass"
    bad.write_text("[crane]\nm_T = 50.0\nm_p = -2.0\nl_p = 1.0\nk = 1e5\n")
    with pytest.raises(GantryError) as e:
        load_crane_params(bad)
    assert e.value.field == "m_p"


# ----------------------------------------------------------------------------------------
# rigid limit: poles and zeros to 1e-9
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("m_p", [200.0, 1200.0])
def test_rigid_limit_swing_poles_and_zeros(m_p):
    cr = CraneParams(m_T=50.0, m_p=m_p, l_p=1.3, k=2.5e5)
    w_coupled = math.sqrt(G / cr.l_p * (1 + cr.m_p / cr.m_T))
    w_pend = math.sqrt(G / cr.l_p)
    pl = ReducedPlant(None, cr, rigid_cable=True, planar=True)
    sys = linearize(pl, 0.0)
    p = np.sort_complex(sys.poles())
    swing = p[np.abs(p) > 1e-6]
    np.testing.assert_allclose(np.abs(swing), w_coupled, rtol=1e-9)
    np.testing.assert_allclose(swing.real, 0.0, atol=1e-12)
    assert np.sum(np.abs(p) < 1e-9) == 2  # the free trolley: a double integrator
    z = sys["x_T", "f_x"].zeros()
    np.testing.assert_allclose(np.abs(z), w_pend, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(z).real, 0.0, atol=1e-12)
    # spatial: the out-of-plane swing has no input, it stays at sqrt(g/l)
    sp = linearize(ReducedPlant(None, cr, rigid_cable=True), 0.0)
    w = np.abs(sp.poles())
    assert np.sum(np.isclose(w, w_coupled, rtol=1e-9)) == 2 and np.sum(np.isclose(w, w_pend, rtol=1e-9)) == 2
    # elastic cable: the same with the statically stretched length rho = l + m_p g / k
    el = linearize(ReducedPlant(None, cr, planar=True), 0.0)
    rho = cr.l_p + cr.m_p * G / cr.k
    w = np.abs(el.poles())
    assert np.sum(np.isclose(w, math.sqrt(G / rho * (1 + cr.m_p / cr.m_T)), rtol=1e-9)) == 2
    assert np.sum(np.isclose(w, math.sqrt(cr.k / cr.m_p), rtol=1e-9)) == 2  # the rigid beam holds the trolley
    # acceleration input (trolley motion prescribed): the pendulum alone
    ac = linearize(ReducedPlant(None, cr, rigid_cable=True, planar=True, trolley="acceleration"), 0.0)
    w = np.abs(ac.poles())
    assert np.sum(np.isclose(w, w_pend, rtol=1e-9)) == 2


def test_stiff_frame_tends_to_the_rigid_limit(frame, ch6):
    """Stiffer sections drive the swing pole to the rigid value, the error ~ 1/stiffness."""
    from gantryctl.params import Section

    w_rigid = math.sqrt(G / ch6.l_p * (1 + ch6.m_p / ch6.m_T))
    errs = []
    for scale in (1.0, 10.0, 100.0):
        # every stiffness times scale, the same mass (A up, density down)
        secs = tuple(Section(c.name, c.A * scale, c.Iy * scale, c.Iz * scale, c.J * scale, c.Ip * scale)
                     for c in frame.sections)
        mats = tuple(dataclasses.replace(m, rho=m.rho / scale) for m in frame.materials)
        fr = frame.replace(sections=secs, materials=mats) if scale > 1 else frame
        pl = ReducedPlant(modal_basis(fr, 10), ch6, rigid_cable=True, planar=True)
        w = np.abs(linearize(pl, 3.0).poles())
        errs.append(np.min(np.abs(w - w_rigid)) / w_rigid)
    assert errs[0] > errs[1] > errs[2]
    np.testing.assert_allclose([errs[0] / errs[1], errs[1] / errs[2]], 10.0, rtol=0.15)  # observed 11.3, 10.1


# ----------------------------------------------------------------------------------------
# exactness and the full-FE reference
# ----------------------------------------------------------------------------------------
def test_linearization_equals_casadi_jacobian_of_the_explicit_plant(frame, ch6):
    b = modal_basis(frame, 5, rayleigh_zeta=0.01)
    for trolley, planar in (("force", False), ("acceleration", True)):
        cr = dataclasses.replace(ch6, c_theta=3.0, c_phi=2.0, c_delta=40.0)
        pl = ReducedPlant(b, cr, planar=planar, trolley=trolley, inputs=("f_x" if trolley == "force" else "a_x",
                                                                           "f_z", "f_h"))
        op = static_equilibrium(pl, 3.3)
        sys = linearize_at(pl, op.x, op.u)
        x, u = ca.SX.sym("x", pl.n_x), ca.SX.sym("u", 3)
        f = pl.core.rhs(x, u, pl.p)
        J = ca.Function("J", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)])
        A, B = (np.asarray(m) for m in J(op.x, op.u))
        np.testing.assert_allclose(sys.A, A, rtol=0, atol=1e-10 * np.abs(A).max())
        np.testing.assert_allclose(sys.B, B, rtol=0, atol=1e-10 * np.abs(B).max())
        assert np.max(np.abs(pl.xdot(op.x, op.u))) < 1e-10


@pytest.mark.parametrize("trolley", ["force", "acceleration"])
def test_all_free_dofs_equals_the_full_fe_linearization(fe, ch6, trolley):
    """n = n_free: the reduced linear plant *is* the full-FE one (congruent matrices)."""
    b = modal_basis(fe, fe.n_free)
    cr = dataclasses.replace(ch6, c_theta=2.0)
    pl = ReducedPlant(b, cr, trolley=trolley)
    for s in (0.0, 3.0, 7.7):
        op = static_equilibrium(pl, s)
        red = second_order(pl, op.x, op.u)
        ref = full_fe_second_order(fe, s, cr, trolley=trolley)
        nc = pl.n_c
        T = sla.block_diag(np.eye(nc), b.shapes[fe.free])
        for name in ("M", "K", "C"):
            R = T.T @ getattr(ref, name) @ T
            got = getattr(red, name)
            np.testing.assert_allclose(got, R, rtol=0, atol=1e-9 * np.abs(R).max(), err_msg=name)
        np.testing.assert_allclose(red.B, T.T @ ref.B, rtol=0, atol=1e-12)
        w_red, w_ref = red.free_frequencies(), ref.free_frequencies()
        sel = np.abs(w_ref) > 1.0  # swing, cable and frame modes (the x_T sag mode is ~0.01 rad/s)
        # eigenvalues of the 300-DOF pencils: round-off ~ eps ||K|| / w^2 (observed 2e-8)
        np.testing.assert_allclose(w_red[sel][:20], w_ref[sel][:20], rtol=1e-7)


def test_truncated_plant_converges_to_full_fe(fe, frame, ch6):
    """Poles of the n-mode plant against the full FE model; n where they are within 1 %."""
    full = modal_basis(fe, fe.n_free)
    s = 3.0
    ref = full_fe_second_order(fe, s, ch6, trolley="acceleration").free_frequencies()
    errs = {}
    for n in (4, 10, 20, 40, 80):
        pl = ReducedPlant(full.truncate(n), ch6, trolley="acceleration")
        op = static_equilibrium(pl, s)
        w = second_order(pl, op.x, op.u).free_frequencies()
        errs[n] = np.max(np.abs(w[:6] - ref[:6]) / ref[:6])  # swing (2), cable, first frame poles
    assert errs[80] < errs[20] < errs[4]
    assert errs[4] < 0.01  # observed 8e-3 with 4 modes, 1.5e-3 (10), 7e-4 (40), 3e-5 (80)
    # the trolley's sag mode (force input) converges slowly: it is the curvature of the
    # static compliance under the moving load; static corrections fix it
    def sag_mode(basis):
        pl = ReducedPlant(basis, ch6)
        op = static_equilibrium(pl, s)
        return second_order(pl, op.x, op.u).free_frequencies()[0]

    w_ref = full_fe_second_order(fe, s, ch6).free_frequencies()[0]
    w10 = sag_mode(full.truncate(10))
    wc = sag_mode(modal_basis(fe, 10, static_correction=2 * frame.top_beam_x.size))
    assert abs(wc - w_ref) < 0.1 * abs(w10 - w_ref)


def test_frame_poles_at_the_support_equal_the_modal_frequencies():
    """Simply supported beam, trolley at the pinned end s = 0 (the mode shapes vanish)."""
    fe = assemble(load_model("ss_beam").frame)
    cr = CraneParams(m_T=5.0, m_p=20.0, l_p=1.0, k=2e5)
    b = modal_basis(fe, 10)
    held = ReducedPlant(b, cr, trolley="acceleration")
    sys = linearize(held, 0.0)
    p, wn, _ = modal_summary(sys)
    for w in b.omega:
        assert np.min(np.abs(wn - w)) / w < 1e-9
    # with the trolley free the slope-gravity term (m_T + m_p) g v'(0) couples x_T to the
    # frame (the trolley rolls into the dip): the same as the full FE model predicts
    full = modal_basis(fe, fe.n_free)
    free = ReducedPlant(full, cr)
    op = static_equilibrium(free, 0.0)
    red = second_order(free, op.x, op.u)
    ref = full_fe_second_order(fe, 0.0, cr)
    T = sla.block_diag(np.eye(free.n_c), full.shapes[fe.free])
    for name in ("M", "K"):
        R = T.T @ getattr(ref, name) @ T
        np.testing.assert_allclose(getattr(red, name), R, rtol=0, atol=1e-9 * np.abs(R).max())
    w_red, w_ref = red.free_frequencies(), ref.free_frequencies()
    np.testing.assert_allclose(w_red, w_ref, rtol=1e-5)  # eigen round-off: the bar's top mode is ~1e6 rad/s
    assert w_ref[0] < 0  # an unstable sag mode at the support
    i = np.argmin(np.abs(w_ref - b.omega[0]))
    assert 0 < abs(w_ref[i] - b.omega[0]) / b.omega[0] < 1e-3  # shifted by the slope coupling


def test_trolley_mass_lowers_frame_poles_as_the_full_fe_eigenproblem(fe, frame):
    """Trolley at s, (almost) no payload: frame poles = FE eigenproblem with m_T N^T N added.

    The moving-mass matrix of Eq. 14 at rest: ``(K, M + m_T N(s)^T N(s))`` over all free
    DOFs, N the element shape functions at s (at a node: the three translations).
    """
    from gantryctl.fe.element import shape_functions

    cr = CraneParams(m_T=500.0, m_p=1e-3, l_p=1.0, k=2.5e5)  # payload -> 0 (must be > 0)
    bare = modal_basis(fe, 10)
    full = modal_basis(fe, fe.n_free)
    for s in (_centre(frame), 0.37 * frame.top_beam_length):
        e, zeta, L = bare.locate(s)
        N = shape_functions(zeta[0], L[0])[0]
        dofs = (6 * bare.top_nodes[[e[0], e[0] + 1]][:, None] + np.arange(6)).ravel()
        Nf = np.zeros((3, fe.n_free))
        loc = fe.free_index(dofs)
        Nf[:, loc[loc >= 0]] = N[:, loc >= 0]
        w_fe = np.sqrt(sla.eigh(fe.Kff.toarray(), fe.Mff.toarray() + cr.m_T * Nf.T @ Nf, eigvals_only=True,
                                subset_by_index=[0, 9]))
        for basis, tol in ((full, 1e-6), (full.truncate(60), 5e-3)):  # observed 2e-12, 2.2e-3
            pl = ReducedPlant(basis, cr, trolley="acceleration")
            op = static_equilibrium(pl, s)
            w = second_order(pl, op.x, op.u).free_frequencies()
            frame_w = np.sort(w[np.abs(w - math.sqrt(G / cr.l_p)) > 1e-3 * w])  # drop the swing pair
            frame_w = frame_w[frame_w < 0.9 * math.sqrt(cr.k / cr.m_p)][:10]  # and the cable mode
            np.testing.assert_allclose(frame_w, w_fe, rtol=tol)
        # the drop: every frame frequency at or below the bare frame's
        assert np.all(w_fe <= bare.omega * (1 + 1e-9))  # (modes with no motion at s stay)
        i_v = bare.types.index("vertical")
        assert np.min(w_fe / bare.omega[i_v]) < 0.97


# ----------------------------------------------------------------------------------------
# operating point
# ----------------------------------------------------------------------------------------
def test_trim_force_is_the_slope_gravity_term(frame, ch6):
    b = modal_basis(frame, 8)
    pl = ReducedPlant(b, ch6, planar=True)
    for s in (1.0, 3.0, 9.5):
        op = static_equilibrium(pl, s)
        W = (ch6.m_T + ch6.m_p) * G
        slope = b.shapes_at(s, deriv=1) @ op.eta
        # x_T row: (1 + u') F_x + v' F_y + w' F_z = f_x at rest, F = (0, W, 0)
        assert op.trim_force == pytest.approx(W * slope[1], rel=1e-9)
        np.testing.assert_allclose(op.eta, b.static_deflection(s, (0.0, -W, 0.0)), rtol=1e-10)
        assert op.residual < 1e-12 and np.max(np.abs(pl.xdot(op.x, op.u))) < 1e-10
    # symmetric frame: level at the centre, no trim needed
    sc = _centre(frame)
    assert abs(static_equilibrium(pl, sc, trim=False).trim_force) < 1e-9 * W
    with pytest.raises(GantryError, match="f_x0") as e:
        static_equilibrium(pl, 3.0, trim=False)
    assert e.value.field == "operating_point.x_T"


def test_linear_vs_nonlinear_small_signal_error_scales_with_amplitude_squared(frame, ch6):
    """A force pulse about the equilibrium: nonlinear minus linear is O(A^2).

    The quadratic terms (centrifugal load, load moving on the influence line) show in the
    cable stretch and c_p (error ratio 4 for twice the amplitude); theta and x_T are odd in
    the swing, so their error is O(A^3) (ratio 8).
    """
    b = modal_basis(frame, 6, rayleigh_zeta=0.02)
    pl = ReducedPlant(b, ch6, planar=True, outputs=("x_T", "theta", "delta", "cp_y"))
    s = 4.0
    op = static_equilibrium(pl, s)
    sys = linearize(pl, s)
    dt, N = 0.002, 1500
    Ad = sla.expm(np.block([[sys.A, sys.B], [np.zeros((1, pl.n_x + 1))]]) * dt)
    Phi, Gam = Ad[:pl.n_x, :pl.n_x], Ad[:pl.n_x, pl.n_x]
    err = []
    for A in (20.0, 40.0):
        du = np.zeros(N)
        du[:250] = A
        U = np.zeros((3, N))
        U[0] = op.u[0] + du
        y_nl = pl.simulate(op.x, U, dt=dt).outputs.T - pl.outputs_of(op.x)
        X = np.zeros((N + 1, pl.n_x))
        for k in range(N):
            X[k + 1] = Phi @ X[k] + Gam * du[k]
        y_l = X @ np.asarray(sys.C).T
        err.append(np.max(np.abs(y_nl - y_l), axis=0))
        rel = err[-1] / np.max(np.abs(y_l), axis=0)
        assert rel[0] < 0.01 and rel[1] < 0.05  # x_T and theta: small-signal regime
    ratio = err[1] / err[0]
    np.testing.assert_allclose(ratio[2:], 4.0, rtol=0.03)  # delta, c_p vertical: O(A^2)
    np.testing.assert_allclose(ratio[:2], 8.0, rtol=0.03)  # x_T, theta: O(A^3)


def test_bode_matches_fft_of_the_nonlinear_simulation_near_resonances(frame, ch6):
    """x_T -> theta and f_x -> c_p vertical within 2 % near the resonances.

    Odd-harmonic multisine (0.2..12 Hz on a 20 s period, 0.25 N per line rms-scaled),
    started in the linear periodic steady state, one period discarded, the next
    analysed with a rectangular window (exact bins; second-order distortion falls on the
    even bins only). ZOH: the simulation holds the input over dt, so the f_x -> c_p
    reference carries the hold's frequency response.
    """
    cr = dataclasses.replace(ch6, c_theta=28.0)  # ~5 % on the swing so transients decay
    b = modal_basis(frame, 4, rayleigh_zeta=0.02)
    pl = ReducedPlant(b, cr, planar=True, outputs=("x_T", "theta", "cp_y"))
    s = 4.0
    op = static_equilibrium(pl, s)
    sys = linearize(pl, s)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    T0, dt = 20.0, 0.002
    k = np.arange(1, int(12 * T0), 2)
    k = k[k / T0 >= 0.2]
    ph = np.random.default_rng(1).uniform(0, 2 * np.pi, k.size)
    amp = 0.25 / math.sqrt(k.size)
    n1 = int(round(T0 / dt))
    t = np.arange(n1) * dt
    f = amp * np.cos(2 * np.pi * np.outer(t, k / T0) + ph).sum(axis=1)
    xs = np.zeros(pl.n_x)
    for kk, pk in zip(k, ph):
        xs += np.real(amp * np.exp(1j * pk) * np.linalg.solve(2j * np.pi * kk / T0 * np.eye(pl.n_x) - A, B[:, 0]))
    U = np.zeros((3, 2 * n1))
    U[0] = op.u[0] + np.tile(f, 2)
    Y = pl.simulate(op.x + xs, U, dt=dt).outputs.T[n1:-1] - pl.outputs_of(op.x)
    Yf, Uf = np.fft.rfft(Y, axis=0)[k], np.fft.rfft(f)[k]
    fb = k / T0
    zoh = np.exp(-1j * np.pi * fb * dt) * np.sinc(fb * dt)
    e_th = np.abs(Yf[:, 1] / Yf[:, 0] - transfer(sys, "x_T", "theta", fb)) / np.abs(transfer(sys, "x_T", "theta", fb))
    L_cp = transfer(sys, "f_x", "cp_y", fb) * zoh
    e_cp = np.abs(Yf[:, 2] / Uf - L_cp) / np.abs(L_cp)
    _, wn, zeta = modal_summary(sys)
    res = np.unique(np.round(wn[(zeta < 0.3) & (wn > 2.0)] / (2 * np.pi), 3))
    assert res.size >= 4  # swing plus frame resonances in the band
    for fr in res:
        near = np.abs(fb - fr) < 0.1 * fr
        assert near.sum() >= 2
        assert e_th[near].max() < 0.02 and e_cp[near].max() < 0.02, (fr, e_th[near].max(), e_cp[near].max())


# ----------------------------------------------------------------------------------------
# families, migration, truncation report
# ----------------------------------------------------------------------------------------
def test_family_over_the_travel_and_gain_scheduling_evaluator(frame, ch6, tmp_path):
    pl = ReducedPlant(modal_basis(frame, 6), ch6, planar=True)
    fam = plant_family(pl, np.linspace(0.5, 11.5, 12))
    assert isinstance(fam, PlantFamily) and len(fam) == 12 and fam.A.shape == (12, pl.n_x, pl.n_x)
    direct = linearize(pl, fam.s[4])
    np.testing.assert_allclose(fam.at(fam.s[4]).A, direct.A, rtol=0, atol=1e-12 * np.abs(direct.A).max())
    sm = 0.5 * (fam.s[4] + fam.s[5])
    mid = linearize(pl, sm)
    for method in ("linear", "pchip"):
        Ai = fam.at(sm, method).A
        assert np.max(np.abs(Ai - mid.A)) < 0.02 * np.abs(mid.A).max()
    # swing frequency varies little along the travel, the vertical frame pole most
    P = fam.poles()
    assert P.shape == (12, pl.n_x)
    fam.save(tmp_path / "fam.npz")
    z = np.load(tmp_path / "fam.npz")
    assert z["A"].shape == fam.A.shape and tuple(z["state_names"]) == pl.state_names
    with pytest.raises(GantryError) as e:
        fam.at(11.9)
    assert e.value.field == "s"


def test_pole_migration_with_s_mp_lp(frame, ch6):
    pl = ReducedPlant(modal_basis(frame, 4), ch6, planar=True, rigid_cable=True)
    lp = pole_migration(pl, "l_p", [0.5, 1.0, 3.0, 6.0])
    j = lp.branch(1j * math.sqrt(G / 0.5 * (1 + ch6.m_p / ch6.m_T)))
    w = lp.wn[:, j]
    expect = np.sqrt(G / lp.values * (1 + ch6.m_p / ch6.m_T))
    np.testing.assert_allclose(w, expect, rtol=1e-3)  # the flexible frame shifts it slightly
    mp = pole_migration(pl, "m_p", [100.0, 200.0, 700.0, 1200.0])
    j = mp.branch(1j * math.sqrt(G * (1 + 100.0 / ch6.m_T)))
    assert np.all(np.diff(mp.wn[:, j]) > 0)
    sm = pole_migration(pl, "s", np.linspace(0.0, frame.top_beam_length, 7))
    assert sm.poles.shape == (7, pl.n_x) and json.dumps(sm.to_dict())
    with pytest.raises(GantryError) as e:
        pole_migration(pl, "g", [9.81])
    assert e.value.field == "parameter"


def test_truncation_report_states_the_modes_needed(fe, ch6):
    """Modes needed for x_T -> theta and f_x -> c_p vertical within 1 % over 0.3..12 Hz.

    Reference: all 306 free DOFs (the full FE linearization), s = 3 m, chapter-6 crane,
    Rayleigh 2 %, error relative to the band's peak response. Observed: x_T -> theta
    3.4e-3 from n = 2; f_x -> c_p 38 % up to n = 24 and 2.7 % at n = 32..48 without static
    corrections (the load moving along the influence line is quasi-static and needs the
    frame's residual flexibility), 0.2-0.4 % from n = 2 with 8 static corrections.
    """
    rep = truncation_report(fe, 3.0, (2, 8, 32), band_hz=(0.3, 12.0), n_freq=120)
    assert rep.errors.shape == (3, 2) and rep.n_ref == fe.n_free and rep.metric == "peak"
    assert rep.n_needed[0] == 2 and rep.errors[0, 0] < 0.01
    assert rep.n_needed[1] is None and rep.errors[-1, 1] < rep.errors[0, 1]
    sc = truncation_report(fe, 3.0, (2, 8), band_hz=(0.3, 12.0), n_freq=120, static_correction=8)
    assert sc.n_needed == (2, 2) and np.all(sc.errors[:, 1] < 0.01)
    assert "needed" in sc.table() and json.dumps(sc.to_dict())
    with pytest.raises(GantryError) as e:
        truncation_report(fe, 3.0, (4,), metric="rms")
    assert e.value.field == "metric"


# ----------------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------------
def test_bad_inputs_raise_naming_the_field(frame, ch6):
    pl = ReducedPlant(modal_basis(frame, 4), ch6)
    with pytest.raises(GantryError) as e:
        linearize(pl, 12.5)
    assert e.value.field == "s"
    with pytest.raises(GantryError) as e:
        linearize(pl, -0.1)
    assert e.value.field == "s"
    op = static_equilibrium(pl, 3.0)
    x = op.x.copy()
    x[1] = 0.1  # a swing angle is not an equilibrium: report the residual on theta
    with pytest.raises(GantryError, match="not an equilibrium") as e:
        linearize_at(pl, x, op.u)
    assert e.value.field == "operating_point.theta" and abs(e.value.value) > 1.0
    x = op.x.copy()
    x[pl.n_q + 1] = 0.2
    with pytest.raises(GantryError) as e:
        linearize_at(pl, x, op.u)
    assert e.value.field == "operating_point.theta_dot"
    with pytest.raises(GantryError) as e:
        linearize_at(pl, op.x, np.zeros(3))  # without the trim force
    assert e.value.field == "operating_point.x_T"
    x = op.x.copy()
    x[2] = math.pi / 2  # phi = 90 deg: theta's inertia vanishes (spherical coordinates)
    with pytest.raises(GantryError, match="singular") as e:
        linearize_at(pl, x, op.u, tol=1e9)
    assert e.value.field == "theta"
    with pytest.raises(GantryError) as e:
        ReducedPlant(pl.basis, ch6, outputs=("cp_w",))
    assert e.value.field == "outputs"
    with pytest.raises(GantryError) as e:
        linear_plant(frame, 3.0, n_modes=0, crane=ch6)
    assert e.value.field == "n_modes"
    with pytest.raises(GantryError) as e:
        plant_family(pl, [3.0, 2.0])
    assert e.value.field == "s_grid"
    with pytest.raises(GantryError) as e:
        transfer(linearize(pl, 3.0), "f_x", "omega", [1.0])
    assert e.value.field == "target"


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
def test_cli_text_json_and_npz(capsys, tmp_path):
    assert main(["linearize", "thesis_frame", "--at", "4", "--modes", "4", "--planar", "--variant", "chapter6"]) == 0
    out = capsys.readouterr().out
    assert "pole" in out and "DC gains" in out and "trim force" in out and "1.11" in out
    path = tmp_path / "plant.npz"
    assert main(["linearize", "thesis_frame", "--at", "3", "--modes", "5", "--json", "--out", str(path)]) == 0
    js = json.loads(capsys.readouterr().out)
    nx = 2 * (4 + 5)
    assert js["shapes"]["A"] == [nx, nx] and js["inputs"] == ["f_x"] and len(js["states"]) == nx
    assert js["outputs"][:4] == ["x_T", "theta", "phi", "delta"] and len(js["poles"]) == nx
    assert js["crane"]["m_p"] == 1200.0  # Table 5.3 by default
    z = np.load(path)
    assert z["A"].shape == (nx, nx) and tuple(z["output_names"]) == tuple(js["outputs"])
    assert main(["linearize", "thesis_frame", "--at", "3", "--mp", "700", "--lp", "3", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["crane"]["m_p"] == 700.0 and js["crane"]["l_p"] == 3.0
    for argv, field in ((["--at", "13"], "s"), (["--at", "3", "--modes", "0"], "--modes"),
                        (["--at", "3", "--outputs", "x_T,bogus"], "outputs")):
        assert main(["linearize", "thesis_frame", *argv]) == 2
        assert field in capsys.readouterr().err
