"""Load case II: moving force and moving mass on beam, portal and crane frame.

Tolerances are stated per test; the observed figures are in docs/verification.md.
"""

import json
import math

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from gantryctl.analysis import daf, dominant_frequencies, summarize
from gantryctl.cli import main
from gantryctl.errors import GantryError, SimulationError
from gantryctl.fe import builders
from gantryctl.fe.assemble import assemble, modal_analysis
from gantryctl.io import load_model
from gantryctl.loads import (PRINTED_EQ14_PATTERN, ConstantVelocity, Sampled, TopBeam, Trapezoidal,
                             equivalent_nodal_forces, printed_moving_mass_blocks, weight_force)
from gantryctl.newmark import MovingChunk, NewmarkConstants, NewmarkSolver
from gantryctl.result import SimulationResult
from gantryctl.simulate import load_scenario, run_scenario, simulate_moving_load


def cp(r):
    """c_p's displacement (nt, 3) [m] of a case-II result."""
    return r.stack(["cp_x", "cp_y", "cp_z"])


def cps(r):
    """c_p's static displacement (nt, 3) [m]."""
    return r.stack(["cp_static_x", "cp_static_y", "cp_static_z"])


def nodes(r):
    """The further nodes' displacements (nt, 3 n_nodes) [m]."""
    return r.stack([f"{lab}_{d}" for lab in r.info["nodes"] for d in "xyz"])

G = 9.81


@pytest.fixture(scope="module")
def beam():
    return load_model("ss_beam").frame


@pytest.fixture(scope="module")
def thesis():
    return assemble(load_model("thesis_frame").frame)


def fryba_midspan(t, V, frame, P, n_modes=1000):
    """Fryba's modal series for a constant force P crossing a simply supported beam (undamped)."""
    mat, sec = frame.materials[0], frame.sections[0]
    L = frame.top_beam_length
    mu = mat.rho * sec.A
    w = np.zeros_like(t)
    for j in range(1, n_modes + 1):
        wj = (j * np.pi / L) ** 2 * math.sqrt(mat.E * sec.Iz / mu)
        Om = j * np.pi * V / L
        w += 2 * P / (mu * L) / (wj**2 - Om**2) * (np.sin(Om * t) - Om / wj * np.sin(wj * t)) * math.sin(j * np.pi / 2)
    return -w


# ---------------------------------------------------------------------------------------
# moving force vs the analytical solution, convergence
# ---------------------------------------------------------------------------------------
def test_moving_force_matches_fryba_series_on_the_thesis_beam(beam):
    """Sec. 5.5.1 data (m = 10 kg -> P = 98.1 N, V = 0.75 m/s): midspan within 1 % of the peak."""
    r = simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), force=weight_force(10.0, G), dt=1e-4)
    w = fryba_midspan(r.time, 0.75, beam, 10.0 * G)
    err = np.abs(cp(r)[:, 1] - w).max() / np.abs(w).max()
    assert err < 0.01  # observed 2.0e-4
    assert r.time[-1] == pytest.approx(1.0 / 0.75, abs=1e-4)


def test_time_step_convergence_is_second_order(beam):
    """Successive differences (RMS over the crossing) at dt = 0.8, 0.4, 0.2, 0.1 ms on the
    same mesh shrink 4x per halving (Newmark, order 2): observed rates 1.98, 1.93.

    Below ~0.1 ms the high FE modes, kicked by the jumps of the nodal loads' second time
    derivative at every node crossing, start to be resolved and the convergence becomes
    irregular at the 4e-5 (of the peak) level before settling back to order 2.
    """
    runs = [simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), force=[0, -98.1, 0], dt=dt, t_end=1.2)
            for dt in (8e-4, 4e-4, 2e-4, 1e-4)]
    common = [cp(r)[:: 2**i, 1] for i, r in enumerate(runs)]
    n = min(c.size for c in common)
    d = [np.sqrt(np.mean((common[i][:n] - common[i + 1][:n]) ** 2)) for i in range(3)]
    rates = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    assert np.all((rates > 1.85) & (rates < 2.15)), rates


def test_mesh_convergence_against_fryba(beam):
    """Faster load (V = 7 m/s, speed parameter 0.1) to make the dynamic part matter.

    RMS error over the crossing vs the series; asserted rate >= 3 over 4 -> 8 -> 16
    elements (observed 3.7 and 3.4; the frequencies of the cubic Hermite element
    converge as h^4).
    """
    mat, sec = beam.materials[0], beam.sections[0]
    errs = []
    for ne in (4, 8, 16):
        fr = builders.beam("b", 1.0, ne, mat, sec)
        r = simulate_moving_load(fr, ConstantVelocity(0.0, 7.0), force=[0, -98.1, 0], dt=1e-5)
        w = fryba_midspan(r.time, 7.0, fr, 98.1)
        errs.append(np.sqrt(np.mean((cp(r)[:, 1] - w) ** 2)) / np.abs(w).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates >= 3.0), (errs, rates)


# ---------------------------------------------------------------------------------------
# moving mass
# ---------------------------------------------------------------------------------------
def test_moving_mass_tends_to_the_moving_force_linearly_in_m(beam):
    tr = ConstantVelocity(0.0, 0.75)
    rel = []
    for m in (1e-2, 1e-3):
        a = simulate_moving_load(beam, tr, mass=m, dt=2e-4)
        b = simulate_moving_load(beam, tr, force=weight_force(m, G), dt=2e-4)
        rel.append(np.abs(cp(a) - cp(b)).max() / np.abs(cp(b)).max())
    # observed 8.4e-3 and 8.9e-4: about 1.6 x the mass ratio m / (rho A L)
    assert rel[1] < 2e-3
    assert rel[0] / rel[1] == pytest.approx(10.0, rel=0.1)  # difference ~ m


def _lsq_sine(t, y, f0):
    """Fit y ~ c + a cos + b sin at the best frequency near f0: (c, amplitude, f)."""
    best = None
    for f in np.linspace(0.9 * f0, 1.1 * f0, 401):
        A = np.column_stack([np.ones_like(t), np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)])
        coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = float(np.sum((A @ coef - y) ** 2))
        if best is None or r < best[0]:
            best = (r, coef, f)
    _, (c, a, b), f = best
    return c, math.hypot(a, b), f


def test_moving_mass_vs_moving_force_on_the_thesis_beam(beam):
    """10 kg on the 1.77 kg bar (Sec. 5.5.1): what the physics predicts, and by how much.

    Near midspan (0.4 < x_T < 0.6):
    * the mass oscillates at the frequency of the bar with 10 kg fixed at midspan
      (eigenanalysis), the force at the bar's own f1;
    * the oscillation left from the entry transient shrinks adiabatically: amplitude ratio
      sqrt(f_loaded / f1) (WKB, action conserved as the mass slowly lowers the frequency);
    * the mean deflection grows by the centrifugal load m V^2 kappa of the path, kappa =
      P L / (3 E I) at midspan (the curvature of the line the mass follows).
    The peak is therefore *lower* for the moving mass at this slow speed.
    """
    tr = ConstantVelocity(0.0, 0.75)
    m = 10.0
    rf = simulate_moving_load(beam, tr, force=weight_force(m, G), dt=1e-4)
    rm = simulate_moving_load(beam, tr, mass=m, dt=1e-4)
    pm = beam.point_masses.copy()
    pm[beam.cp_node] += m
    f_loaded = modal_analysis(assemble(beam.replace(point_masses=pm)), 1).frequencies_hz[0]
    f1 = modal_analysis(assemble(beam), 1).frequencies_hz[0]
    win = (rm["x_T"] > 0.4) & (rm["x_T"] < 0.6)
    t = rm.time[win]
    cf, af, ff = _lsq_sine(t, (cp(rf)[:, 1] - cps(rf)[:, 1])[win], f1)
    cm, am, fm = _lsq_sine(t, (cp(rm)[:, 1] - cps(rm)[:, 1])[win], f_loaded)
    assert ff == pytest.approx(f1, rel=0.01)
    assert fm == pytest.approx(f_loaded, rel=0.02)  # observed 9.99 vs 9.96 Hz
    assert am / af == pytest.approx(math.sqrt(f_loaded / f1), rel=0.10)  # observed 0.56 vs 0.53
    mat, sec = beam.materials[0], beam.sections[0]
    P, L = m * G, beam.top_beam_length
    static_mid = P * L**3 / (48 * mat.E * sec.Iz)
    offset = m * 0.75**2 * (P * L / (3 * mat.E * sec.Iz)) / P * static_mid
    assert -(cm - cf) == pytest.approx(offset, rel=0.2)  # observed 4.3e-6 vs 4.9e-6 m
    dm, df_ = daf(cp(rm), cps(rm))[1], daf(cp(rf), cps(rf))[1]
    assert 1.0 < dm < df_  # observed 1.0061 < 1.0104


def test_woodbury_equals_refactor_to_1e_10(beam, thesis):
    r1 = simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), mass=10.0, dt=1e-4, t_end=0.25)
    r2 = simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), mass=10.0, dt=1e-4, t_end=0.25, method="refactor")
    assert np.abs(cp(r1) - cp(r2)).max() <= 1e-10 * np.abs(cp(r2)).max()
    # the thesis frame, accelerating mass, damping, extra output nodes
    tr = Trapezoidal(0.0, 1.5, 0.5, 1.0, 0.5)
    kw = dict(mass=1200.0, dt=0.005, t_end=2.5, damping=0.005, nodes=(thesis.frame.node_labels[0],))
    r1 = simulate_moving_load(thesis, tr, **kw)
    r2 = simulate_moving_load(thesis, tr, method="refactor", **kw)
    for a, b in ((cp(r1), cp(r2)), (nodes(r1), nodes(r2))):
        assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()


# ---------------------------------------------------------------------------------------
# OpenSeesPy cross-check
# ---------------------------------------------------------------------------------------
def test_moving_force_on_the_thesis_frame_equals_opensees(thesis):
    """Same mesh, consistent mass, Newmark 1/4-1/2, Rayleigh 2 %, a 3-component force as
    time-varying nodal loads (one Path series per DOF): c_p within 1e-6 relative per
    direction (observed ~5e-13)."""
    pytest.importorskip("openseespy.opensees")
    import opensees_ref as osr

    fr = osr.opensees_compatible(thesis.frame)  # Ip = J: OpenSees' torsional inertia
    fem = assemble(fr)
    top = TopBeam(fr, fem.R)
    m = 1200.0
    P = np.array([-0.1 * m * G, -m * G, 0.05 * m * G])
    r = simulate_moving_load(fem, ConstantVelocity(0.0, 1.0), force=P, dt=0.005, damping=0.02)
    k, f = equivalent_nodal_forces(top, r["x_T"], P, r.time)
    F = np.zeros((r.time.size, fem.n_dofs))
    np.add.at(F, (np.arange(r.time.size)[:, None], fem.element_dofs[top.elements[k]]), f)
    acc0 = fem.expand(spla.splu(fem.Mff.tocsc()).solve(F[0, fem.free]))  # Eq. 61 (OpenSees starts at 0)
    ref = osr.moving_force(fr, F, 0.005, rayleigh=(r.info["rayleigh_alpha"], r.info["rayleigh_beta"]),
                           acc0=acc0, out_node=fr.cp_node)
    rel = np.abs(cp(r) - ref).max(axis=0) / np.abs(ref).max(axis=0)
    assert np.all(rel < 1e-6), rel


# ---------------------------------------------------------------------------------------
# thesis Sec. 5.5.3 trends
# ---------------------------------------------------------------------------------------
def _symmetric_about_z(frame):
    pts = frame.nodes.copy()
    mirror = pts * [1, 1, -1]
    d = np.linalg.norm(pts[:, None, :] - mirror[None, :, :], axis=2)
    return bool(np.all(d.min(axis=1) < 1e-9)) and np.allclose(frame.nodes[frame.elements[frame.top_beam]][..., 2], 0)


@pytest.fixture(scope="module")
def mass_study():
    return run_scenario("case2_mass_study", progress=False)


@pytest.fixture(scope="module")
def velocity_study():
    return run_scenario("case2_velocity_study", progress=False)


def test_mass_study_amplitudes_grow_with_mass_frequency_is_the_loaded_frames(mass_study, thesis):
    """Sec. 5.5.3.1: amplitude grows with the mass; the dominant axial frequency is the
    frame's with the mass parked at midspan (within 1 %), so it shifts only a little
    (< 10 % from 600 to 1200 kg; the thesis reads 'no change')."""
    fr = thesis.frame
    peaks, freqs = [], []
    for lab, r in mass_study.items():
        m = r.info["mass"]
        inc = cp(r)[:, 0] - cps(r)[:, 0]
        peaks.append(np.abs(inc).max())
        f = dominant_frequencies(inc, r.info["dt"], n=1)[0].frequency
        pm = fr.point_masses.copy()
        pm[fr.cp_node] += m
        md = modal_analysis(assemble(fr.replace(point_masses=pm)), 8)
        f_axial = md.frequencies_hz[list(md.types).index("axial")]
        assert f == pytest.approx(f_axial, rel=0.01), (lab, f, f_axial)
        freqs.append(f)
    assert peaks[0] < peaks[1] < peaks[2]
    assert peaks[2] / peaks[0] == pytest.approx(2.0, rel=0.25)  # ~ proportional to m
    assert abs(freqs[2] / freqs[0] - 1.0) < 0.10


def test_axial_response_is_driven_in_the_acceleration_and_deceleration_phases(mass_study, thesis):
    """Inertial force -m x_ddot acts only while accelerating or braking: during 0-1 s the
    axial response is offset by the quasi-static response to that force (within 20 %;
    observed 1-3 %), and the peaks of both phases exceed the coasting phase's for every
    mass (Fig. 5.47)."""
    for lab, r in mass_study.items():
        m, t = r.info["mass"], r.time
        inc = cp(r)[:, 0] - cps(r)[:, 0]
        acc, coast, dec = (t >= 0) & (t < 1.0), (t >= 1.0) & (t < 6.0), (t >= 6.0) & (t < 7.0)
        assert np.abs(inc[acc]).max() > np.abs(inc[coast]).max(), lab
        assert np.abs(inc[dec]).max() > np.abs(inc[coast]).max(), lab
        # quasi-static axial response to the inertial force over the acceleration phase
        qs = simulate_moving_load(thesis, Trapezoidal(0.0, 1.0, 1.0, 5.0, 1.0), force=[-m * 1.0, 0.0, 0.0],
                                  dt=r.info["dt"], t_end=0.995)["cp_static_x"]
        assert inc[acc].mean() == pytest.approx(qs.mean(), rel=0.2), lab


def test_faster_profiles_give_larger_axial_amplitudes(velocity_study):
    """Sec. 5.5.3.2, Table 5.10 (all stopping at midspan): V1 < V2 < V3 in axial amplitude,
    while the vertical peak changes much less ('slighter' vertical effect): its relative
    change V1 -> V3 is under a quarter of the axial one."""
    ax, ve = [], []
    for lab in ("mass/V1", "mass/V2", "mass/V3"):
        r = velocity_study[lab]
        ax.append(np.abs(cp(r)[:, 0] - cps(r)[:, 0]).max())
        ve.append(np.abs(cp(r)[:, 1]).max())
        assert r["x_T"][-1] == pytest.approx(6.0)
    assert ax[0] < ax[1] < ax[2]
    assert abs(ve[2] / ve[0] - 1.0) < 0.25 * (ax[2] / ax[0] - 1.0)
    v = [velocity_study[k].info["trajectory"]["v_max"] for k in ("mass/V1", "mass/V2", "mass/V3")]
    assert v == pytest.approx([0.75, 1.0, 1.5])


def test_lateral_response_is_zero_for_the_symmetric_frame_but_not_with_the_printed_eq_14(thesis):
    """A load in the symmetry plane cannot excite lateral motion: the derived blocks give
    round-off. The printed Eq. 14-16 give a lateral response the static load has none of
    (the thesis' 'very large lateral DAF'), and it is entry (5, 1): moved to (5, 3), the
    lateral response is round-off again. Checked over the first 3 s (on the re-tuned
    frame the printed (7, 6) entry makes the run grow exponentially later; see the docs)."""
    fr = thesis.frame
    # preconditions of the symmetry argument (the shipped thesis frame satisfies both)
    assert _symmetric_about_z(fr), "thesis frame is not symmetric about z = 0"
    top = TopBeam(fr, thesis.R)
    assert np.allclose(top.R, np.eye(3)), "top beam local axes are not the global ones"
    m, dt, tr, ns = 1200.0, 0.005, ConstantVelocity(0.0, 1.0), 600
    r = simulate_moving_load(thesis, tr, mass=m, dt=dt, t_end=ns * dt)
    assert np.abs(cp(r)[:, 2]).max() < 1e-12 * np.abs(cp(r)[:, 1]).max()
    s = NewmarkSolver(thesis.Mff, 0 * thesis.Mff, thesis.Kff, NewmarkConstants(dt),
                      thesis.free_index(thesis.element_dofs[top.elements]))

    def printed(pattern):
        def schedule(k0, k1):
            t = dt * np.arange(k0, k1)
            x, xd, xdd = tr(t)
            k, zeta = top.locate(x, t)
            _, Ng, _, _ = top.shape_functions(x, t)
            blocks = np.array([printed_moving_mass_blocks(z, top.lengths[e], m, v, pattern=pattern)
                               for z, e, v in zip(zeta, k, xd)])
            f = np.einsum("nij,i->nj", Ng, [0.0, -m * G, 0.0])
            eye = np.broadcast_to(np.eye(12), (k.size, 12, 12))
            return MovingChunk(elem=k, f=f, U=eye, Vm=blocks[:, 0], Vc=blocks[:, 1], Vk=blocks[:, 2])
        return s.run(ns, schedule, out_dofs=thesis.free_index(6 * fr.cp_node + np.arange(3))).out

    out = printed(None)
    assert np.abs(out[:, 2]).max() > 1e-4 * np.abs(out[:, 1]).max()  # observed 5e-4 (4.3 um)
    assert np.isinf(daf(out, cps(r))[2])
    fixed = dict(PRINTED_EQ14_PATTERN)
    del fixed[(5, 1)]
    fixed[(5, 3)] = (5, 3)
    out = printed(fixed)
    assert np.abs(out[:, 2]).max() < 1e-12 * np.abs(out[:, 1]).max()


def test_daf_on_the_thesis_frame_at_1_m_per_s(thesis):
    """Sec. 5.5.3 / Sec. 7 (thesis: DAF ~1.25 vertical, ~22.3 axial at V = 1 m/s).

    The vertical DAF has two parts. Moving at speed parameter V / (2 f L) ~ 0.006, the
    quasi-steady amplification is 1 + O(1e-2): started from static equilibrium the DAF is
    below 1.02. Started at rest (the thesis' Eq. 60 and the scenario file), the weight is
    applied suddenly where the frame is already flexible at c_p: the extra dynamic
    increment is a free vibration bounded by about twice that initial static deflection.
    """
    tr = ConstantVelocity(0.0, 1.0)
    for kw in (dict(force=weight_force(1200.0, G)), dict(mass=1200.0)):
        rest = simulate_moving_load(thesis, tr, dt=0.005, **kw)
        stat = simulate_moving_load(thesis, tr, dt=0.005, initial="static", **kw)
        d_rest, d_stat = daf(cp(rest), cps(rest))[1], daf(cp(stat), cps(stat))[1]
        assert 1.0 <= d_stat < 1.02, kw
        assert d_rest >= d_stat
        inc_rest = np.abs(cp(rest)[:, 1] - cps(rest)[:, 1]).max()
        inc_stat = np.abs(cp(stat)[:, 1] - cps(stat)[:, 1]).max()
        assert inc_rest <= 2.2 * abs(cps(rest)[0, 1]) + inc_stat, kw
        s = summarize(rest)
        assert s["daf"]["x"] is not None and s["daf"]["x"] >= 1.0


# ---------------------------------------------------------------------------------------
# results, scenarios, CLI
# ---------------------------------------------------------------------------------------
def test_result_pandas_and_npz_roundtrip(beam, tmp_path):
    r = simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), mass=10.0, dt=1e-3, nodes=("n3",), label="demo")
    df = r.to_pandas()
    assert df.index.name == "time" and len(df) == r.time.size
    for col in ("x_T", "cp_y", "cp_static_y", "n3_y", "n3_static_y", "x_T_dot", "element"):
        assert col in df.columns
    p = r.save(tmp_path / "r.npz")
    back = SimulationResult.load(p)
    assert back.info["label"] == "demo" and back.info["case"] == "II-mass" and back.info["nodes"] == ["n3"]
    assert "n3_y" in back.output_names and "n3_static_y" in back.output_names
    assert np.array_equal(cp(back), cp(r)) and back.info["mass"] == 10.0
    with pytest.raises(GantryError, match="npz"):
        r.save(tmp_path / "r.pkl")


def test_static_initial_condition_and_sampled_trajectory(beam):
    t = np.linspace(0.0, 1.0, 21)
    tr = Sampled(t, 0.3 + 0.4 * t)
    r = simulate_moving_load(beam, tr, force=[0.0, -98.1, 0.0], dt=1e-3, t_end=1.0, initial="static")
    assert cp(r)[0] == pytest.approx(cps(r)[0], abs=1e-15)
    assert r["x_T"][-1] == pytest.approx(0.7)


def test_progress_bar_on_request(beam, capsys):
    r = simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), mass=10.0, dt=1e-3, progress=True, label="bar")
    assert r.time.size == 1334
    assert "bar" in capsys.readouterr().err  # tqdm writes to stderr


def test_every_shipped_scenario_loads():
    for name in ("case2_beam", "case2_portal", "case2_frame", "case2_mass_study", "case2_velocity_study"):
        scn = load_scenario(name)
        assert scn.runs and scn.dt > 0
    assert [r.label for r in load_scenario("case2_mass_study").runs] == ["mass/600kg", "mass/900kg", "mass/1200kg"]


def test_cli_simulate_json_and_out(tmp_path, capsys):
    out = tmp_path / "beam.npz"
    assert main(["simulate", "case2_beam", "--json", "--out", str(out), "--no-progress"]) == 0
    js = json.loads(capsys.readouterr().out)
    labels = [r["label"] for r in js["runs"]]
    assert labels == ["force", "mass"]
    mass = js["runs"][1]
    assert mass["daf"]["y"] == pytest.approx(1.006, abs=2e-3) and mass["daf"]["x"] is None
    assert mass["dominant_hz"]["y"] and mass["static_peak"]["y"] < 0
    assert SimulationResult.load(out, prefix="mass/").info["case"] == "II-mass"
    assert main(["simulate", "no_such_scenario"]) == 2
    assert "not found" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, field", [
    (dict(mass=0.0), "mass"),
    (dict(mass=-5.0), "mass"),
    (dict(mass=np.nan), "mass"),
    (dict(force=[0.0, np.inf, 0.0]), "force"),
    (dict(force=[0.0, -1.0]), "force"),
    (dict(mass=1.0, force=[0, -1, 0]), "load"),
    (dict(), "load"),
    (dict(mass=1.0, dt=0.0), "dt"),
    (dict(mass=1.0, dt=-1e-3), "dt"),
    (dict(mass=1.0, dt=1e-3, t_end=5e-4), "t_end"),
    (dict(mass=1.0, dt=1e-3, t_end=np.nan), "t_end"),
    (dict(mass=1.0, damping=1.2), "damping"),
    (dict(mass=1.0, method="magic"), "method"),
    (dict(mass=1.0, nodes=("nope",)), "node"),
])
def test_bad_inputs_name_the_field(beam, kw, field):
    kw = {"dt": 1e-3, "t_end": 0.01, **kw}
    with pytest.raises(GantryError) as exc:
        simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), **kw)
    assert exc.value.field == field


def test_trajectory_leaving_the_beam_says_where_and_when(beam):
    # past the exit the load is off and the beam's free vibration is recorded (issue 8: it
    # used to be an error); the result says when the load left
    r = simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), mass=10.0, dt=1e-3, t_end=2.0)
    assert r.info["exit_time"] == pytest.approx(1.334, abs=1e-9) and r.time[-1] == pytest.approx(2.0)
    with pytest.raises(GantryError, match="t_end is needed"):
        simulate_moving_load(beam, Trapezoidal(0.0, 0.1, 1.0, 1.0, 1.0), mass=1.0, dt=1e-3)


def test_scenario_errors_name_the_field(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[scenario]\nframe = "ss_beam"\nmass = 10.0\ndt = 1e-3\nspeed = 3\n'
                 '[scenario.trajectory]\nkind = "constant"\nx0 = 0.0\nv = 0.75\n')
    with pytest.raises(GantryError, match="unknown key") as exc:
        load_scenario(p)
    assert exc.value.field == "scenario.speed"
    p.write_text('[scenario]\nframe = "ss_beam"\nmass = 10.0\ndt = 1e-3\n'
                 '[scenario.trajectory]\nkind = "trapezoidal"\nx0 = 0.0\nv_max = 1.0\nt_acc = 1.0\n'
                 't_coast = 7.0\nt_dec = 1.0\nx_end = 0.5\n')
    with pytest.raises(GantryError, match="phases do not add up") as exc:
        load_scenario(p)
    assert exc.value.field == "scenario.trajectory.x_end"
    p.write_text('[scenario]\nframe = "ss_beam"\nmass = -1.0\ndt = 1e-3\n'
                 '[scenario.trajectory]\nkind = "constant"\nx0 = 0.0\nv = 0.75\n')
    with pytest.raises(GantryError) as exc:
        load_scenario(p)
    assert exc.value.field == "scenario.mass"


def test_non_finite_state_stops_with_time_and_dofs(beam):
    """A conditionally stable beta at a step far beyond its limit overflows."""
    with pytest.raises(SimulationError) as exc:
        simulate_moving_load(beam, ConstantVelocity(0.0, 0.75), mass=10.0, dt=5e-3, t_end=1.3, beta=0.01)
    assert exc.value.field == "state" and "blew up at t = " in str(exc.value)


def fryba_midspan_with_free_vibration(t, V, frame, P, n_modes=400):
    """Fryba's series while the force crosses (t <= L/V), then each mode's free vibration
    from its state at the exit (undamped): the beam's response after the load has left."""
    mat, sec = frame.materials[0], frame.sections[0]
    L = frame.top_beam_length
    mu = mat.rho * sec.A
    t1 = L / V
    w = np.zeros_like(t)
    for j in range(1, n_modes + 1):
        wj = (j * np.pi / L) ** 2 * math.sqrt(mat.E * sec.Iz / mu)
        Om = j * np.pi * V / L
        c = 2 * P / (mu * L) / (wj**2 - Om**2)
        q = lambda tt: c * (np.sin(Om * tt) - Om / wj * np.sin(wj * tt))  # noqa: E731
        q1, qd1 = q(t1), c * (Om * math.cos(Om * t1) - Om * math.cos(wj * t1))
        qj = np.where(t <= t1, q(np.minimum(t, t1)), q1 * np.cos(wj * (t - t1)) + qd1 / wj * np.sin(wj * (t - t1)))
        w += qj * math.sin(j * np.pi / 2)
    return -w


def test_free_vibration_after_the_load_leaves_the_beam(beam):
    """t_end past the exit (issue 8): the load is removed at L/V and the frame's free vibration
    is recorded; midspan within 1 % of the peak of Fryba's series continued mode by mode in
    free vibration, the part on the beam identical to a run that stops at the exit."""
    V, P = 0.75, weight_force(10.0, G)
    t1 = 1.0 / V
    r = simulate_moving_load(beam, ConstantVelocity(0.0, V), force=P, dt=1e-4, t_end=2 * t1)
    w = fryba_midspan_with_free_vibration(r.time, V, beam, 10.0 * G)
    assert np.abs(cp(r)[:, 1] - w).max() / np.abs(w).max() < 0.01
    assert r.info["exit_time"] == pytest.approx(t1, abs=2e-4)
    on = r["on_beam"].astype(bool)
    assert on[r.time < t1 - 2e-4].all() and not on[r.time > t1 + 2e-4].any()
    assert np.all(cps(r)[~on] == 0.0)
    short = simulate_moving_load(beam, ConstantVelocity(0.0, V), force=P, dt=1e-4)
    n = short.time.size
    np.testing.assert_array_equal(cp(r)[:n - 1], cp(short)[:n - 1])
