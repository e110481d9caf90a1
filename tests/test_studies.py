"""Thesis trends of the case I/III parametric studies, on shortened runs.

Every claim of thesis Sec. 5.4 and 5.6 that the studies can check is tested here
against the physics, with the tolerance stated: where the thesis' text and the physics
disagree the test asserts the physics and says so (docs/thesis_reproduction.md has the
full-length figures and the reasons). Runs are shortened (case I 10 s instead of 20 s,
case III 12-16 s instead of 40 s); the figures used are those that do not depend on
the window beyond the stated tolerance.
"""

import math

import numpy as np
import pytest

from gantryctl.cases import Prescribed, run_crane
from gantryctl.eom import CraneParams
from gantryctl.errors import GantryError
from gantryctl.fe.assemble import assemble, static_solve
from gantryctl.io import load_model
from gantryctl.loads import Trapezoidal, equivalent_nodal_forces, TopBeam
from gantryctl.studies import format_table, load_study, run_study, shipped_studies, static_cp_path

G = 9.81
T1 = 10.0  # [s] shortened case I window (thesis 20 s)


@pytest.fixture(scope="module")
def fem():
    return assemble(load_model("thesis_frame").frame)


def study(name, t_end, **kw):
    return run_study(name, t_end=t_end, **kw)


@pytest.fixture(scope="module")
def flex1():
    return study("case1_flexibility", T1)


@pytest.fixture(scope="module")
def k1():
    return study("case1_cable_stiffness", T1)


@pytest.fixture(scope="module")
def sec1():
    return study("case1_cross_section", T1)


def _col(table, key):
    return table.column(key)


def _decreasing(a, rtol=0.0):
    a = np.asarray(a, float)
    return bool(np.all(a[1:] < a[:-1] * (1 + rtol)))


# ----------------------------------------------------------------------------------------
# case I: Table 5.5
# ----------------------------------------------------------------------------------------
def test_case1_flexible_models_swing_lower_than_rigid_cable_and_frame_lowest(flex1, cp_compliance):
    f = {r["label"]: (r["f_theta_hz"], r["f_phi_hz"]) for r in flex1}
    for i in (0, 1):  # theta and phi
        assert f["rigid"][i] > f["frame"][i] > f["cable"][i] > f["full"][i]
    # margins resolved by the sub-bin FFT (observed: theta 0.4980 / 0.4976 / 0.4864 /
    # 0.4861 Hz, phi 0.4980 / 0.4968 / 0.4864 / 0.4852 Hz)
    assert f["cable"][0] - f["full"][0] > 1e-4 and f["cable"][1] - f["full"][1] > 5e-4
    # quasi-static pendulum lengthening: the cable's static stretch m_p g / k and the
    # support's horizontal give m_p g / k_s (frame modes >= 6.5 Hz, 13x the swing)
    crane = load_study("case1_flexibility").specs[0].crane
    stretch = crane.m_p * G / crane.k
    lx = crane.m_p * G * cp_compliance["ux"]
    lz = crane.m_p * G * cp_compliance["uz"]
    # (the cable: 1e-3, as the swing's centrifugal pull stretches it a further ~7e-4 m on
    # average at this amplitude; observed -5e-4)
    fr = f["rigid"][0]
    assert f["cable"][0] == pytest.approx(fr / math.sqrt(1 + stretch), rel=1e-3)
    assert f["frame"][0] == pytest.approx(fr / math.sqrt(1 + lx), rel=2e-4)
    assert f["full"][0] == pytest.approx(fr / math.sqrt(1 + stretch + lx), rel=1e-3)
    # laterally the top beam's own inertia adds to the compliance: a bound within 1e-3
    assert f["frame"][1] == pytest.approx(fr / math.sqrt(1 + lz), rel=1e-3)
    # the rigid 5 deg + 5 deg swing: 0.4985 Hz less the finite-amplitude correction
    assert fr == pytest.approx(math.sqrt(G) / (2 * math.pi), rel=2e-3) and fr < math.sqrt(G) / (2 * math.pi)


def test_case1_frame_maxima_are_the_quasi_static_pull_of_the_swung_payload(flex1):
    full = flex1.row("full")
    # the static deflection under the crane at rest at its start includes the swung
    # cable's horizontal pull; the swing adds at most a few percent (frame far stiffer
    # than the pendulum: DAF vs that state observed 1.011 / 1.036 / 1.012 over 20 s)
    for d in ("ux", "uy", "uz"):
        start = full[f"static_start_cp_{d}_m"]
        assert 1.0 <= full[f"max_abs_cp_{d}_m"] / abs(start) < 1.06
    # the thesis DAF (static = the weight at c_p, straight down): finite vertically, infinite
    # axially and laterally (no static x / z displacement at the centre of a symmetric frame)
    assert 1.0 < full["daf_thesis_cp_uy"] < 1.06
    assert math.isinf(full["daf_thesis_cp_ux"]) and math.isinf(full["daf_thesis_cp_uz"])
    assert full["daf_cp_ux"] is None and full["daf_cp_uy"] == full["daf_thesis_cp_uy"]


# ----------------------------------------------------------------------------------------
# case I: Tables 5.6-5.9 and the damping / initial-swing studies
# ----------------------------------------------------------------------------------------
def test_case1_stiffer_cable_smaller_deviation_and_higher_frequency(k1, flex1, cp_compliance):
    k = _col(k1, "value")
    f = _col(k1, "f_theta_hz")
    assert np.all(np.diff(f) > 0) and np.all(np.diff(_col(k1, "f_phi_hz")) > 0)
    assert _decreasing(_col(k1, "max_abs_delta_theta_deg")) and _decreasing(_col(k1, "max_abs_delta_phi_deg"))
    # the stiffest cable approaches the frame-only model (thesis Sec. 5.4.6)
    f_frame = flex1.row("frame")["f_theta_hz"]
    assert abs(f[2] - f_frame) < 2e-3 < abs(f[1] - f_frame)
    # the elastic pendulum swings at sqrt(g / (l + m_p g / k + m_p g / k_x)): 2e-3 for the
    # two stiff cables; the soft one (stretch 0.47 m, bounce/swing ratio 1.77, near the
    # 2:1 internal resonance of the elastic pendulum) within 2 % (observed +1.1 %)
    fr = _col(k1, "f_theta_rigid_hz")[0]
    lx = 1200.0 * G * cp_compliance["ux"]
    pred = fr / np.sqrt(1.0 + 1200.0 * G / k + lx)
    assert f[1:] == pytest.approx(pred[1:], rel=2e-3)
    assert f[0] == pytest.approx(pred[0], rel=2e-2)
    # stiffer cable, smaller vertical frame and cable response (thesis Fig. 5.34)
    assert _decreasing(_col(k1, "max_abs_cp_uy_m")) and _decreasing(_col(k1, "max_delta_m"))
    assert _col(k1, "max_delta_m") == pytest.approx(1200.0 * G / k, rel=0.1)


def test_case1_larger_sections_smaller_deviation_and_response(sec1):
    assert np.all(np.diff(_col(sec1, "f_theta_hz")) > 0) and np.all(np.diff(_col(sec1, "f_phi_hz")) > 0)
    for c in ("max_abs_delta_theta_deg", "max_abs_delta_phi_deg", "max_abs_cp_ux_m", "max_abs_cp_uy_m",
              "max_abs_cp_uz_m", "max_delta_m"):
        assert _decreasing(_col(sec1, c)), c
    # the vertical deflection is bending-dominated: member dimensions x 3 give I x 81,
    # A x 9; observed ratio 79.8
    uy = _col(sec1, "max_abs_cp_uy_m")
    assert 70.0 < uy[1] / uy[2] <= 81.0
    # sections x 3 leave only the cable: Table 5.9's 0.495 Hz for cross-section 3 exceeds the
    # thesis' own cable-only 0.49 Hz, which a stiffer frame cannot do
    assert sec1[2]["f_theta_hz"] < sec1[2]["f_theta_rigid_hz"] / math.sqrt(1 + 1200 * G / 2.5e5) * (1 + 1e-4)


def test_case1_payload_mass_lowers_the_frequency_and_scales_the_frame_response():
    t = study("case1_payload_mass", T1)
    m = _col(t, "value")
    # Table 5.6: the flexible frequency falls with m_p (the text says "increase")
    assert np.all(np.diff(_col(t, "f_theta_hz")) < 0) and np.all(np.diff(_col(t, "f_phi_hz")) < 0)
    # swing amplitudes are set by theta0 = 5 deg, whatever m_p (the text: "amplitudes increase")
    assert _col(t, "max_abs_theta_deg") == pytest.approx(5.0, rel=1e-6)
    # frame maxima grow with m_p: vertical ~ (m_T + m_p) g, horizontal ~ m_p g sin(5 deg)
    uy, ux, uz = (_col(t, f"max_abs_cp_{d}_m") for d in ("uy", "ux", "uz"))
    assert uy / uy[-1] == pytest.approx((50 + m) / 1250.0, rel=2e-2)
    assert ux / ux[-1] == pytest.approx(m / 1200.0, rel=3e-2)
    assert uz / uz[-1] == pytest.approx(m / 1200.0, rel=3e-2)


def test_case1_cable_length_shift_is_a_fixed_length_and_frame_maxima_barely_change():
    t = study("case1_cable_length", 15.0)  # 3 cycles of the 6-m pendulum
    l = _col(t, "value")
    f, fr = _col(t, "f_theta_hz"), _col(t, "f_theta_rigid_hz")
    # Table 5.7 rigid column: sqrt(g / l) / 2 pi less the 5 deg amplitude correction
    assert fr == pytest.approx(np.sqrt(G / l) / (2 * np.pi), rel=2e-3)
    # the flexibilities add a fixed length (stretch + support give), so the relative shift
    # falls like 1 / l: l (1 - (f / f_rigid)^2) constant within 5 %
    dl = l * (1 - (f / fr) ** 2)
    assert dl == pytest.approx(np.full(3, dl[0]), rel=5e-2)
    assert dl[0] == pytest.approx(1200 * G / 2.5e5, rel=0.1)
    # the frame maxima do decrease with l_p (thesis Fig. 5.31) but by under 2 %: the
    # horizontal pull m_p g sin(theta0) is independent of l_p (the swing angles are set by
    # theta0, not by the cable length as the thesis explains); only the small dynamic excess
    # over the static pull falls as the swing slows
    for d in ("ux", "uy", "uz"):
        u = _col(t, f"max_abs_cp_{d}_m")
        assert _decreasing(u, rtol=1e-9)
        assert (u[0] - u[2]) / u[0] < 2e-2
        assert np.all(_col(t, f"max_abs_cp_{d}_m") / np.abs(_col(t, f"static_start_cp_{d}_m")) < 1.05)


def test_case1_structural_damping_does_not_move_the_swing():
    t = study("case1_damping", T1, keep_runs=True)
    # the thesis: "differences decrease with the increase of structural damping". The
    # frame follows the 0.49 Hz swing quasi-statically (modes >= 6.5 Hz): xi <= 0.005
    # changes the swing frequency by < 1e-5 Hz and max |Delta theta| by < 1e-3 relative
    f = _col(t, "f_theta_hz")
    assert np.ptp(f) < 1e-5
    dth = _col(t, "max_abs_delta_theta_deg")
    assert np.ptp(dth) / dth[0] < 1e-3
    # what damping does damp: the frame's own vibration (> 5 Hz) at c_p, late in the run
    hf = []
    for r in t.runs.values():
        y = r["cp_y"][r.time >= 5.0]
        spec = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(y.size)))
        fq = np.fft.rfftfreq(y.size, r.time[1] - r.time[0])
        hf.append(spec[(fq > 5.0) & (fq < 12.0)].max())
    hf = np.array(hf)
    assert _decreasing(hf)
    assert hf[-1] < 0.5 * hf[0]
    # and the frame maxima fall, slightly (they are reached in the first cycles)
    assert _decreasing(_col(t, "max_abs_cp_ux_m"))


def test_case1_initial_swing_scales_the_horizontal_frame_response():
    t = study("case1_initial_swing", T1)
    th0 = np.radians(_col(t, "value"))
    ux = _col(t, "max_abs_cp_ux_m")
    # Fig. 5.25: all maxima grow with theta0; the axial one ~ m_p g sin(theta0) ("slightly linear")
    assert ux / ux[0] == pytest.approx(np.sin(th0) / np.sin(th0[0]), rel=2e-2)
    for d in ("uy", "uz"):
        assert np.all(np.diff(_col(t, f"max_abs_cp_{d}_m")) > 0)
    # a larger swing swings slower, rigid or flexible (pendulum amplitude dependence)
    assert np.all(np.diff(_col(t, "f_theta_hz")) < 0) and np.all(np.diff(_col(t, "f_theta_rigid_hz")) < 0)
    assert np.all(np.diff(_col(t, "max_abs_delta_theta_deg")) > 0)


# ----------------------------------------------------------------------------------------
# case III
# ----------------------------------------------------------------------------------------
def test_case3_cable_stiffness_trends_under_the_prescribed_trajectory():
    t = study("case3_cable_stiffness", 12.0)
    f, fr = _col(t, "f_theta_hz"), _col(t, "f_theta_rigid_hz")
    assert np.all(np.diff(f) > 0) and np.all(f < fr)
    assert _decreasing(_col(t, "max_abs_delta_theta_deg")) and _decreasing(_col(t, "max_abs_delta_phi_deg"))
    # Fig. 5.75: the stiffer cable, the smaller frame (axial, vertical) and cable response
    for c in ("max_abs_cp_ux_m", "max_abs_cp_uy_m", "max_delta_m"):
        assert _decreasing(_col(t, c)), c
    # the thesis: "amplitudes of theta_flexible increase with stiffness approaching theta_rigid".
    # Here the elastic cable's bounce feeds the swing: the amplitude *falls* towards the rigid one
    th = _col(t, "max_abs_theta_deg")
    r = run_study("case3_flexibility", t_end=12.0).row("rigid")["max_abs_theta_deg"]
    assert _decreasing(th) and th[-1] > r and th[-1] == pytest.approx(r, rel=0.02)


def test_case3_larger_sections_bring_the_crane_to_the_rigid_model():
    t = study("case3_cross_section", 12.0)
    f, fr = _col(t, "f_theta_hz"), _col(t, "f_theta_rigid_hz")
    assert np.all(np.diff(f) > 0) and np.all(f < fr)
    for c in ("max_abs_delta_theta_deg", "max_abs_delta_phi_deg", "max_abs_cp_ux_m", "max_abs_cp_uy_m",
              "max_abs_cp_uz_m"):
        assert _decreasing(_col(t, c)), c
    # the trolley follows the prescribed 6 m in 7 s exactly, whatever the frame
    assert _col(t, "x_T_final_m") == pytest.approx(6.0, abs=1e-9)


def test_case3_bangbang_rigid_reference_and_free_trolley_physics():
    # from rest (case3_bangbang itself starts with Table 5.3's swing)
    t = study("case3_bangbang_rest", 16.0, keep_runs=True)
    M, t1 = 1250.0, 6.5
    # a drive force on the free 50-kg trolley meets the coupled swing mode
    # theta'' + omega_c^2 theta = -f_x / (m_T l), omega_c = sqrt(g / l (1 + m_p / m_T))
    w_c = math.sqrt(G * (1 + 1200.0 / 50.0))
    for r in t:
        d = r["value"]
        ref = t.rigid_runs[r["label"]]
        a = 4 * d / 13.0**2
        # the rigid centre of mass of trolley + payload travels d in 13 s exactly
        xcm = ref["x_T"] + 1200.0 / M * np.sin(ref["theta"]) * np.cos(ref["phi"])
        k = min(int(round(13.0 / 0.005)), ref.time.size - 1)
        exact = d - 0.5 * a * (13.0 - ref.time[k]) ** 2  # just before 13 s if the run was truncated
        assert xcm[k] == pytest.approx(exact, rel=1e-6)
        # the payload swings behind the trolley while it accelerates, ahead while it brakes
        th = ref["theta"]
        assert th[ref.time < t1].mean() < 0 < th[(ref.time > t1) & (ref.time < 13.0)].mean()
        # the force step at t = 0 swings the payload to twice the quasi-static angle a / g
        # (the step response of the coupled mode), within 1e-3; the later steps (-2F at t1,
        # +F at 2 t1) leave at most 4 a / g. The phase at t1 is not tested: with
        # m_T << m_p the mode's frequency, sqrt(g / l M / (m_T + m_p sin^2 theta)), moves by
        # 1e-3 at this 0.8 deg swing, which over 16 cycles shifts it visibly
        th_st = a / G
        assert np.abs(th[ref.time < t1]).max() == pytest.approx(2 * th_st, rel=1e-3)
        assert 2 * th_st < np.abs(th).max() < 4 * th_st
        # an x-drive on the z-symmetric frame excites no out-of-plane swing and no lateral
        # frame motion (so the thesis' "very large" lateral DAF cannot arise here)
        assert r["max_abs_delta_phi_deg"] < 1e-10 and r["max_abs_cp_uz_m"] < 1e-12
        assert r.get("f_phi_hz") is None
        # the flexible model: the trolley does not stop where the rigid one does (no brake;
        # the sag of the top beam pulls it by a few N), and the payload still swings
        # behind, then ahead
        flex = t.runs[r["label"]]["theta"]
        tt = t.runs[r["label"]].time
        assert flex[tt < t1].mean() < 0 < flex[(tt > t1) & (tt < 13.0)].mean()
    # the free trolley has no brake: swinging against 1200 kg it overshoots the centre of
    # mass by (m_p / M) l theta, so the 12-m run reaches the beam end and is truncated
    assert "left the beam" in t.row("distance=12.0")["note"]
    assert t.row("distance=3.0")["note"] == ""


def test_harmonic_force_resonates_at_the_coupled_not_the_pendulum_frequency():
    # the thesis: swing amplitudes grow ~10x as the force frequency nears omega_n = sqrt(g/l).
    # A force on a free 50-kg trolley meets the swing at omega_c = omega_n sqrt(1 + m_p/m_T)
    # = 5 omega_n: at 0.1 / 0.95 / 1.5 omega_n the response is quasi-static,
    # max |theta| = F / (M g) / (1 - omega/omega_c) (forced + free part in phase), within 3 %
    t = study("case3_harmonic", 15.0)
    th = _col(t, "max_abs_theta_deg")
    r = _col(t, "value") / 5.0
    quasi = np.degrees(60.0 / (1250.0 * G)) / (1 - r)
    assert th == pytest.approx(quasi, rel=3e-2)
    assert th.max() / th.min() < 1.6
    # at 0.1 / 0.95 / 1.5 omega_c the 0.95 run stands out by more than 10x
    c = study("case3_harmonic_coupled", 15.0)
    thc = _col(c, "max_abs_theta_deg")
    assert thc[1] > 10 * thc[0] and thc[1] > 10 * thc[2]


# ----------------------------------------------------------------------------------------
# the runner itself
# ----------------------------------------------------------------------------------------
def test_static_path_matches_a_direct_static_solve(fem):
    fr = fem.frame
    top = TopBeam(fr)
    W = 1250.0 * G
    xs = np.array([0.0, 1.7, 3.0, 6.0, 8.25, 12.0])
    got = static_cp_path(fem, xs, W)
    for x, g in zip(xs, got):
        k, f = equivalent_nodal_forces(top, x, np.array([0.0, -W, 0.0]))
        F = np.zeros(fem.n_dofs)
        F[fem.element_dofs[top.elements[int(k)]]] += f
        u = static_solve(fem, F)
        ref = np.array([u[fem.dof(fr.cp_node, d)] for d in ("ux", "uy", "uz")])
        assert g == pytest.approx(ref, rel=1e-9, abs=1e-15)


def test_parallel_runs_give_the_serial_numbers():
    serial = run_study("case1_flexibility", t_end=5.0)
    par = run_study("case1_flexibility", t_end=5.0, workers=2)
    assert [r["label"] for r in par] == ["rigid", "cable", "frame", "full"]
    for a, b in zip(serial, par):
        for key in ("f_theta_hz", "max_abs_delta_theta_deg", "max_abs_cp_uy_m"):
            assert b[key] == pytest.approx(a[key], rel=1e-12, abs=1e-15)


def test_study_files_load_and_name_their_runs():
    names = shipped_studies()
    assert {"case1_flexibility", "case1_damping", "case1_initial_swing", "case1_payload_mass", "case1_cable_length",
            "case1_cable_stiffness", "case1_cross_section", "case3_bangbang", "case3_harmonic",
            "case3_cable_stiffness", "case3_cross_section"} <= set(names)
    s = load_study("case1_cable_stiffness")
    assert s.case == "I" and s.parameter == "k" and [v for _, v in s.values] == [2.5e4, 2.5e5, 2.5e6]
    assert [sp.crane.k for sp in s.specs] == [2.5e4, 2.5e5, 2.5e6]
    s3 = load_study("case3_bangbang")
    # F = 4 M d / T^2 (the rigid centre of mass travels d in T = 13 s)
    assert [sp.kwargs["drive"].force for sp in s3.specs] == pytest.approx([4 * 1250 * d / 169 for d in (3, 6, 12)])


def test_bad_study_files_name_the_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[scenario]\ncase = "I"\nt_end = 1.0\n[scenario.crane]\nm_T = 50.0\nm_p = 1.0\nl_p = 1.0\nk = 1e5\n')
    with pytest.raises(GantryError, match="scenario.frame"):
        load_study(p)
    p.write_text('[scenario]\ncase = "I"\nframe = "thesis_frame"\nt_end = 1.0\n[scenario.crane]\nm_T = 50.0\n'
                 'm_p = 1.0\nl_p = -1.0\nk = 1e5\n')
    with pytest.raises(GantryError, match="scenario.crane.l_p"):
        load_study(p)
    with pytest.raises(GantryError, match="not found"):
        load_study(tmp_path / "missing.toml")


def test_format_table_text_and_markdown():
    rows = [{"label": "a", "f_theta_hz": 0.48612, "max_abs_cp_uy_m": 5.065e-3, "daf_thesis_cp_ux": math.inf},
            {"label": "bb", "f_theta_hz": None, "max_abs_cp_uy_m": 0.0, "daf_thesis_cp_ux": 1.0}]
    txt = format_table(rows)
    lines = txt.splitlines()
    assert lines[0].split() == ["label", "f_theta_hz", "max_abs_cp_uy_m", "daf_thesis_cp_ux"]
    assert lines[2].split() == ["a", "0.4861", "0.005065", "inf"] and lines[3].split() == ["bb", "-", "0", "1.0000"]
    md = format_table(rows, ["label", "f_theta_hz"], markdown=True).splitlines()
    assert md[0] == "| label | f_theta_hz |" and md[2] == "| a | 0.4861 |"


# ----------------------------------------------------------------------------------------
# prescribed trajectories
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("flexibility", ["rigid", "full"])
def test_prescribed_takes_a_loads_trajectory_exactly(flexibility):
    # the trapezoid's acceleration jumps on the time grid: RK4's one-sided stage sampling
    # integrates it exactly (a right-continuous sample cost dt/6 of speed per jump)
    r = run_crane(load_model("thesis_frame").frame, CraneParams(50.0, 1200.0, 1.0, 2.5e5),
                  drive=Prescribed(Trapezoidal(0.0, 1.0, 1.0, 5.0, 1.0)), t_end=9.0, flexibility=flexibility)
    assert r["x_T"][-1] == pytest.approx(6.0, abs=1e-9)
    assert abs(r["x_T_dot"][-1]) < 1e-10
