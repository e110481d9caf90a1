"""Trajectories, locating the load, moving force and moving-mass blocks (gantryctl.loads)."""

import numpy as np
import pytest

from gantryctl.errors import GantryError
from gantryctl.fe import builders
from gantryctl.io import load_model
from gantryctl.loads import (PRINTED_EQ14_PATTERN, ConstantVelocity, Sampled, TopBeam, Trapezoidal, equivalent_nodal_forces,
                             moving_mass_blocks, moving_mass_factors, printed_moving_mass_blocks,
                             trajectory_from_dict, weight_force)
from gantryctl.params import Material, Section

STEEL = Material.from_poisson("steel", 2.1e11, 0.3, 7860.0)
BAR = Section("bar", 2.25e-4, 4.21875e-9, 4.21875e-9, 7.117875e-9)


def _beam(n=4, vecxz=(0.0, 0.0, 1.0), lengths=None):
    """A straight beam along +x; optional unequal element lengths and a rotated vecxz."""
    fb = builders.FrameBuilder()
    xs = np.concatenate([[0.0], np.cumsum(lengths)]) if lengths is not None else np.linspace(0.0, 1.0, n + 1)
    ids = []
    for a, b in zip(xs[:-1], xs[1:]):
        ids += fb.member((a, 0, 0), (b, 0, 0), 1, STEEL, BAR, vecxz, "beam")
    left, right = fb.el[ids[0]][0], fb.el[ids[-1]][1]
    cp = fb.el[ids[len(ids) // 2]][0]
    return fb.build("b", {left: "pinned_torsion", right: "roller_x"}, ids, cp)


# ---------------------------------------------------------------------------------------
# trajectories
# ---------------------------------------------------------------------------------------
def test_constant_velocity_and_exit_time():
    tr = ConstantVelocity(1.0, -0.5)
    x, xd, xdd = tr(np.array([0.0, 2.0]))
    assert np.allclose(x, [1.0, 0.0]) and np.allclose(xd, -0.5) and np.allclose(xdd, 0.0)
    assert tr.exit_time(12.0) == pytest.approx(2.0)
    assert ConstantVelocity(0.0, 0.75).exit_time(1.0) == pytest.approx(4.0 / 3.0)


def test_trapezoidal_fig_5_45_profile_adds_up_and_is_smooth():
    # Sec. 5.5.3.1: 1 m/s^2 to 1 m/s, coast 5 s, decelerate 1 s: 6 m in 7 s
    tr = Trapezoidal(0.0, 1.0, 1.0, 5.0, 1.0, distance=6.0, accel=1.0, decel=1.0)
    assert tr.x_end == pytest.approx(6.0) and tr.t_stop == pytest.approx(7.0)
    x, xd, xdd = tr(np.array([0.0, 0.5, 1.0, 3.5, 6.5, 7.0, 40.0]))
    assert np.allclose(x, [0.0, 0.125, 0.5, 3.0, 5.875, 6.0, 6.0])
    assert np.allclose(xd, [0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0])
    # position and speed continuous across every phase boundary
    for tb in (1.0, 6.0, 7.0):
        a, b = tr(np.array([tb - 1e-9, tb + 1e-9]))[:2]
        assert abs(a[1] - a[0]) < 1e-8 and abs(b[1] - b[0]) < 1e-8
    # speed is the derivative of position
    t = np.linspace(0.0, 8.0, 8001)
    x, xd, xdd = tr(t)
    assert np.allclose(np.gradient(x, t)[1:-1], xd[1:-1], atol=2e-3)


def test_trapezoidal_with_start_delay_and_from_distance():
    tr = Trapezoidal.from_distance(2.0, 4.0, 1.0, 3.0, 1.0, t_start=0.5)
    assert tr.v_max == pytest.approx(1.0)
    x = tr.position(np.array([0.0, 0.5, 5.5, 10.0]))
    assert np.allclose(x, [2.0, 2.0, 6.0, 6.0])


def test_table_5_10_v1_at_1_m_per_s_does_not_reach_midspan():
    """Table 5.10's V1 phases at 1 m/s travel 8 m, not the 6 m the text says."""
    with pytest.raises(GantryError, match="phases do not add up") as exc:
        Trapezoidal(0.0, 1.0, 1.0, 7.0, 1.0, x_end=6.0)
    assert exc.value.field == "trajectory.x_end" and "8 m" in str(exc.value)
    # the file's reading: keep the phase times, derive the speed (0.75 m/s)
    tr = trajectory_from_dict({"kind": "trapezoidal", "x0": 0.0, "x_end": 6.0, "t_acc": 1.0, "t_coast": 7.0,
                               "t_dec": 1.0})
    assert tr.v_max == pytest.approx(0.75)


@pytest.mark.parametrize("kw, field", [
    (dict(accel=2.0), "trajectory.accel"),
    (dict(distance=5.0), "trajectory.distance"),
])
def test_trapezoidal_redundant_figures_checked(kw, field):
    with pytest.raises(GantryError, match="phases do not add up") as exc:
        Trapezoidal(0.0, 1.0, 1.0, 5.0, 1.0, **kw)
    assert exc.value.field == field


@pytest.mark.parametrize("args, field", [
    ((0.0, 1.0, 0.0, 5.0, 1.0), "trajectory.t_acc"),
    ((0.0, 1.0, 1.0, -1.0, 1.0), "trajectory.t_coast"),
    ((0.0, 0.0, 1.0, 5.0, 1.0), "trajectory.v_max"),
    ((float("nan"), 1.0, 1.0, 5.0, 1.0), "trajectory.x0"),
    ((0.0, float("inf"), 1.0, 5.0, 1.0), "trajectory.v_max"),
])
def test_trapezoidal_bad_phases(args, field):
    with pytest.raises(GantryError) as exc:
        Trapezoidal(*args)
    assert exc.value.field == field


def test_sampled_reproduces_a_cubic_and_rejects_bad_samples():
    t = np.linspace(0.0, 2.0, 11)
    tr = Sampled(t, 0.3 * t**2, v=0.6 * t)
    x, xd, xdd = tr(np.array([0.55, 1.7]))
    assert np.allclose(x, 0.3 * np.array([0.55, 1.7]) ** 2) and np.allclose(xd, [0.33, 1.02])
    assert np.allclose(xdd, 0.6)
    with pytest.raises(GantryError, match="outside the sampled profile"):
        tr(np.array([2.5]))
    with pytest.raises(GantryError, match="increase strictly"):
        Sampled([0.0, 1.0, 1.0, 2.0], [0, 1, 2, 3])
    with pytest.raises(GantryError, match="non-finite") as exc:
        Sampled([0.0, 1.0, 2.0, 3.0], [0, np.nan, 2, 3])
    assert exc.value.field == "trajectory.x[1]"


def test_trajectory_from_dict_rejects_unknown_keys_and_kinds():
    with pytest.raises(GantryError, match="unknown key") as exc:
        trajectory_from_dict({"kind": "constant", "x0": 0, "v": 1, "speed": 2})
    assert exc.value.field == "trajectory.speed"
    with pytest.raises(GantryError, match="unknown trajectory kind"):
        trajectory_from_dict({"kind": "jerk-limited"})
    with pytest.raises(GantryError, match="missing required key") as exc:
        trajectory_from_dict({"kind": "constant", "x0": 0})
    assert exc.value.field == "trajectory.v"


# ---------------------------------------------------------------------------------------
# locating the load (Eq. 5-6)
# ---------------------------------------------------------------------------------------
def test_locate_at_boundaries_and_ends_with_unequal_elements():
    top = TopBeam(_beam(lengths=[0.2, 0.5, 0.3]))
    assert top.length == pytest.approx(1.0)
    k, z = top.locate(np.array([0.0, 0.1, 0.2, 0.2 - 1e-15, 0.7, 0.85, 1.0, 1.0 + 1e-12, -1e-12]))
    assert k.tolist() == [0, 0, 1, 0, 2, 2, 2, 2, 0]
    assert np.allclose(z, [0.0, 0.5, 0.0, 1.0, 0.0, 0.5, 1.0, 1.0, 0.0])


def test_shape_functions_continuous_across_element_boundary():
    top = TopBeam(_beam(lengths=[0.2, 0.5, 0.3]))
    fr = top.frame
    # interpolate a smooth nodal field: values must agree from both sides of a node
    rng = np.random.default_rng(0)
    d = rng.normal(size=fr.n_dofs)
    edofs = (6 * fr.elements[:, :, None] + np.arange(6)).reshape(-1, 12)
    for xb in (0.2, 0.7):
        vals = []
        for x in (xb - 1e-12, xb + 1e-12):
            k, Ng, dNg, _ = top.shape_functions(np.array([x]))
            vals.append((Ng[0] @ d[edofs[top.elements[k[0]]]], dNg[0][1:] @ d[edofs[top.elements[k[0]]]]))
        assert np.allclose(vals[0][0], vals[1][0], atol=1e-9)
        assert np.allclose(vals[0][1], vals[1][1], atol=1e-8)  # v', w' continuous (Hermite)


def test_leaving_the_beam_says_where_and_when():
    top = TopBeam(load_model("ss_beam").frame)
    with pytest.raises(GantryError) as exc:
        top.locate(np.array([0.5, 1.2]), t=np.array([0.1, 1.6]))
    msg = str(exc.value)
    assert exc.value.field == "trajectory" and "right end" in msg and "t = 1.6 s" in msg and "1.2 m" in msg
    with pytest.raises(GantryError, match="left end"):
        top.locate(-0.01)
    with pytest.raises(GantryError, match="not finite"):
        top.locate(np.nan)


# ---------------------------------------------------------------------------------------
# moving force: equivalent nodal forces (Eq. 2) in global axes
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("vecxz", [(0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (0.3, -1.0, 0.2)])
def test_equivalent_nodal_forces_are_statically_equivalent_for_any_orientation(vecxz):
    top = TopBeam(_beam(n=4, vecxz=vecxz))
    P = np.array([120.0, -981.0, 45.0])
    x = np.array([0.0, 0.1, 0.25, 0.61, 1.0])
    k, f = equivalent_nodal_forces(top, x, P)
    xi = top.x_nodes[k]
    Li = top.lengths[k]
    for row, kk in enumerate(k):
        F = f[row].reshape(4, 3)  # force i, moment i, force j, moment j
        assert np.allclose(F[0] + F[2], P, atol=1e-9)
        # moment about node i: r_j x F_j + M_i + M_j == (x - x_i) e x P
        arm = np.array([x[row] - xi[row], 0.0, 0.0])
        mom = F[1] + F[3] + np.cross([Li[row], 0.0, 0.0], F[2])
        assert np.allclose(mom, np.cross(arm, P), atol=1e-9)


def test_equivalent_nodal_forces_do_not_depend_on_vecxz():
    x = np.linspace(0.0, 1.0, 17)
    P = [10.0, -20.0, 30.0]
    f1 = equivalent_nodal_forces(TopBeam(_beam(vecxz=(0, 0, 1))), x, P)[1]
    f2 = equivalent_nodal_forces(TopBeam(_beam(vecxz=(0.3, -1.0, 0.2))), x, P)[1]
    assert np.allclose(f1, f2, atol=1e-10)


def test_global_interpolation_reproduces_rigid_body_motion():
    """Ng d is exact for rigid translations and rotations, whatever the local axes."""
    top = TopBeam(_beam(n=3, vecxz=(0.3, -1.0, 0.2)))
    fr = top.frame
    c = np.array([0.01, -0.02, 0.03])
    th = np.array([0.002, -0.003, 0.004])
    d = np.zeros(fr.n_dofs)
    for i, p in enumerate(fr.nodes):
        d[6 * i:6 * i + 3] = c + np.cross(th, p)
        d[6 * i + 3:6 * i + 6] = th
    edofs = (6 * fr.elements[:, :, None] + np.arange(6)).reshape(-1, 12)
    x = np.array([0.05, 0.4, 0.93])
    k, Ng, dNg, ddNg = top.shape_functions(x)
    for r in range(x.size):
        de = d[edofs[top.elements[k[r]]]]
        pos = np.array([x[r], 0.0, 0.0])
        assert np.allclose(Ng[r] @ de, c + np.cross(th, pos), atol=1e-12)
        assert np.allclose(dNg[r] @ de, np.cross(th, [1.0, 0.0, 0.0]), atol=1e-12)
        assert np.allclose(ddNg[r] @ de, 0.0, atol=1e-10)


def test_weight_force_and_bad_force():
    assert np.allclose(weight_force(10.0), [0.0, -98.1, 0.0])
    with pytest.raises(GantryError) as exc:
        weight_force(0.0)
    assert exc.value.field == "mass"
    with pytest.raises(GantryError) as exc:
        equivalent_nodal_forces(TopBeam(_beam()), 0.5, [0.0, np.inf, 0.0])
    assert exc.value.field == "force"


# ---------------------------------------------------------------------------------------
# moving mass: blocks derived from the kinetic energy
# ---------------------------------------------------------------------------------------
def test_moving_mass_blocks_give_the_total_acceleration_of_the_mass_point():
    """m_e d'' + c_e d' + k_e d == m Ng^T (d^2/dt^2)[Ng(x(t)) d(t)] (Eq. 9 convective terms).

    Checked by finite differences along a trajectory with speed and acceleration; the
    printed (x_dot + x_ddot t) of Eq. 11-12 would fail this.
    """
    top = TopBeam(_beam(n=2, vecxz=(0.3, -1.0, 0.2)))
    rng = np.random.default_rng(3)
    A, B, W = rng.normal(size=(3, 12))
    tr = Trapezoidal(0.1, 0.3, 1.0, 1.0, 1.0)

    def dvec(t):
        return A * 1e-3 + B * 1e-3 * np.sin(3.0 * t) + W * 1e-3 * t**2, \
            B * 3e-3 * np.cos(3.0 * t) + W * 2e-3 * t, -B * 9e-3 * np.sin(3.0 * t) + W * 2e-3

    def pos(t):
        x = tr.position(np.array([t]))
        _, Ng, _, _ = top.shape_functions(x)
        return Ng[0] @ dvec(t)[0]

    t0, h, m = 0.7, 1e-4, 7.0
    acc_fd = (pos(t0 + h) - 2 * pos(t0) + pos(t0 - h)) / h**2
    x, xd, xdd = tr(np.array([t0]))
    assert top.locate(x)[0][0] == 0 and xdd[0] != 0.0
    _, Ng, dNg, ddNg = top.shape_functions(x)
    me, ce, ke = moving_mass_blocks(Ng[0], dNg[0], ddNg[0], m, xd[0], xdd[0])
    d, dd, ddd = dvec(t0)
    lhs = me @ ddd + ce @ dd + ke @ d
    assert np.allclose(lhs, m * Ng[0].T @ acc_fd, rtol=1e-5, atol=1e-9 * np.abs(lhs).max())


def test_moving_mass_blocks_rank_three_and_symmetric_mass():
    top = TopBeam(_beam(n=2))
    _, Ng, dNg, ddNg = top.shape_functions(np.array([0.3]))
    U, Vm, Vc, Vk = moving_mass_factors(Ng, dNg, ddNg, 5.0, 0.8, 0.2)
    me, ce, ke = moving_mass_blocks(Ng, dNg, ddNg, 5.0, 0.8, 0.2)
    assert U.shape == (1, 12, 3) and Vm.shape == (1, 3, 12)
    assert np.allclose(me, me.swapaxes(-1, -2)) and np.linalg.matrix_rank(me[0]) == 3
    assert np.linalg.eigvalsh(me[0]).min() > -1e-12
    assert me[0].trace() == pytest.approx(5.0 * np.sum(Ng[0] ** 2))
    assert np.allclose(ce, U @ Vc) and np.allclose(ke, U @ Vk)


def test_printed_eq_14_16_differ_from_the_derived_blocks_exactly_where_documented():
    """The entries listed in docs/moving_loads.md, no more, no fewer."""
    L, m, V, zeta = 0.6, 3.0, 0.9, 0.37
    fr = _beam(n=1, lengths=[L])
    top = TopBeam(fr)
    _, Ng, dNg, ddNg = top.shape_functions(np.array([zeta * L]))
    derived = moving_mass_blocks(Ng[0], dNg[0], ddNg[0], m, V, 0.0)  # local == global here
    derived = (derived[0], derived[1], m * V**2 * Ng[0].T @ ddNg[0])
    printed = printed_moving_mass_blocks(zeta, L, m, V)
    groups = {1: "u", 7: "u", 2: "v", 6: "v", 8: "v", 12: "v", 3: "w", 5: "w", 9: "w", 11: "w"}
    struct = {(i, j) for i in groups for j in groups if groups[i] == groups[j]}  # derived pattern
    pset = set(PRINTED_EQ14_PATTERN)  # Eq. 14-16 share one printed pattern
    assert pset - struct == {(5, 1), (7, 6), (4, 4), (10, 10)}  # misplaced or spurious
    assert struct - pset == {(5, 3), (6, 2), (8, 6)}  # missing
    for name, D, P in zip("mck", derived, printed):
        outside = np.ones((12, 12), dtype=bool)
        for (r, c) in struct:
            outside[r - 1, c - 1] = False
        assert np.all(D[outside] == 0.0), name
        for (r, c) in pset & struct:
            assert P[r - 1, c - 1] == pytest.approx(D[r - 1, c - 1], rel=1e-12, abs=1e-12), (name, r, c)
