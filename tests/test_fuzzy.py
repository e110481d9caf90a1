"""Mamdani fuzzy controllers (gantryctl.controllers.fuzzy) against scikit-fuzzy and by hand.

References: scikit-fuzzy's ``ControlSystemSimulation.compute()`` (array inputs) on the same
sets, rules and operators; hand evaluations of Eq. 25, Eq. 27a and Eq. 39; brute-force
integration of the aggregated set; a linear PD loop on a rigid cart; a linear
cart-pendulum written here (independent of the gantryctl simulators).
"""

import warnings

import numpy as np
import pytest
from scipy.signal import cont2discrete
from skfuzzy import control as ctrl
from skfuzzy import interp_membership, trapmf

from gantryctl.controllers.base import Controller
from gantryctl.controllers.fuzzy import (
    CORRECTED_POSITION_RULES, SET_NAMES, THESIS_GAINS, THESIS_POSITION_RULES, FuzzyAntiSwayController,
    FuzzyCraneController, FuzzyDesign, FuzzyGains, FuzzyInputClipped, FuzzyPartition, FuzzyPositionController,
    MamdaniPD, antisway_design, position_design)
from gantryctl.errors import GantryError

pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")

#: a dense grid, off the lookup-table nodes except at 0 (so the table is tested between nodes)
GRID = np.linspace(-1.0, 1.0, 101) * 0.9993


def _engine(design):
    """The controllers' shared (cached) engine of a design: one table build per design."""
    return FuzzyPositionController(0.0, 0.005, design=design).engine


def _skfuzzy(engine, e, de):
    sim = ctrl.ControlSystemSimulation(engine.to_skfuzzy())
    sim.input["e"] = np.asarray(e, dtype=float)
    sim.input["de"] = np.asarray(de, dtype=float)
    sim.compute()
    return sim.output["u"]


@pytest.fixture(scope="module", params=[
    ("position", "thesis"), ("position", "corrected"), ("antisway", "corrected")])
def dense_reference(request):
    kind, rules = request.param
    design = (position_design if kind == "position" else antisway_design)(rules)
    eng = _engine(design)
    E, D = np.meshgrid(GRID, GRID, indexing="ij")
    return eng, E, D, _skfuzzy(eng, E, D)


def test_exact_inference_equals_skfuzzy_compute_on_dense_grid(dense_reference):
    eng, E, D, ref = dense_reference
    ours = eng.infer(E, D)
    # same universe, same cut points, same piecewise-linear centroid: round-off only
    assert np.abs(ours - ref).max() < 1e-9


def test_table_lookup_within_half_percent_of_skfuzzy(dense_reference):
    eng, E, D, ref = dense_reference
    span = ref.max() - ref.min()
    fast = np.array([[eng.lookup(a, b) for a, b in zip(re, rd)] for re, rd in zip(E, D)])
    err = np.abs(fast - ref).max()
    assert err <= 0.005 * span
    assert err <= eng.table_error_bound + 1e-12


def test_table_error_bound_holds_at_random_points():
    eng = _engine(position_design("thesis"))
    rng = np.random.default_rng(7)
    p = rng.uniform(-1.0, 1.0, (20000, 2))
    exact = eng.infer(p[:, 0], p[:, 1])
    fast = np.array([eng.lookup(a, b) for a, b in p])
    assert np.abs(fast - exact).max() <= eng.table_error_bound
    assert eng.table_error_bound <= 0.005 * (exact.max() - exact.min())


@pytest.mark.parametrize("options", [dict(and_method="product"), dict(aggregation="probor"),
                                     dict(aggregation="bounded_sum", and_method="product"),
                                     dict(aggregation="sum")])
def test_operator_options_equal_skfuzzy(options):
    eng = MamdaniPD(position_design("thesis", **options))
    g = np.linspace(-1.0, 1.0, 21) * 0.997
    E, D = np.meshgrid(g, g, indexing="ij")
    assert np.abs(eng.infer(E, D) - _skfuzzy(eng, E, D)).max() < 1e-9


def test_product_implication_against_brute_force_integration():
    design = position_design("corrected", implication="product")
    eng = MamdaniPD(design)
    y = np.linspace(-1.0, 1.0, 40001)
    mfs = np.stack([trapmf(y, list(bp)) for bp in design.output_sets.breakpoints])
    rng = np.random.default_rng(3)
    for e, de in rng.uniform(-1, 1, (15, 2)):
        me = [interp_membership(y, trapmf(y, list(bp)), e) for bp in design.error_sets.breakpoints]
        md = [interp_membership(y, trapmf(y, list(bp)), de) for bp in design.rate_sets.breakpoints]
        agg = np.zeros_like(y)
        for i in range(5):
            for j in range(5):
                k = SET_NAMES.index(design.rules[i][j])
                agg = np.maximum(agg, min(me[i], md[j]) * mfs[k])
        ref = np.trapezoid(agg * y, y) / np.trapezoid(agg, y)
        assert eng.infer(e, de) == pytest.approx(ref, abs=1e-4)


def test_weighted_peaks_is_eq39_by_hand():
    # e = 0.15: ZE 0.5, PS 0.5; de = 0.1: ZE 2/3, PS 1/3. Corrected table rules:
    # (ZE,ZE)->ZE 0.5, (ZE,PS)->PS 1/3, (PS,ZE)->PS 0.5, (PS,PS)->PS 1/3; peaks ZE 0, PS 0.3
    summed = MamdaniPD(position_design("corrected", defuzz="weighted_peaks", aggregation="sum"))
    assert summed.infer(0.15, 0.1) == pytest.approx(0.3 * (7 / 6) / (0.5 + 7 / 6), rel=1e-12)
    maxed = MamdaniPD(position_design("corrected", defuzz="weighted_peaks"))
    assert maxed.infer(0.15, 0.1) == pytest.approx(0.3 * 0.5 / (0.5 + 0.5), rel=1e-12)


def test_fired_rules_names_and_strengths():
    eng = MamdaniPD(position_design("corrected"))
    fired = eng.fired_rules(0.15, 0.1)
    got = {(r.error_set, r.rate_set, r.output_set): r.strength for r in fired}
    assert got == pytest.approx({("ZE", "ZE", "ZE"): 0.5, ("ZE", "PS", "PS"): 1 / 3,
                                 ("PS", "ZE", "PS"): 0.5, ("PS", "PS", "PS"): 1 / 3})
    assert fired[0].strength == 0.5 and fired[0].name.startswith("IF e is ")
    only = eng.fired_rules(0.0, 0.0)
    assert len(only) == 1 and only[0].name == "IF e is ZE AND de is ZE THEN u is ZE" and only[0].strength == 1.0
    pc = FuzzyPositionController(2.0, 0.005)
    # e = 1 m -> 0.9 (PS 1/3, PB 2/3 with shoulder from 0.6); de = 0
    phys = {(r.error_set, r.output_set): r.strength for r in pc.fired_rules(1.0, 0.0)}
    assert phys == pytest.approx({("PB", "PB"): 1.0})
    phys = {(r.error_set, r.output_set): r.strength for r in pc.fired_rules(0.5, 0.0)}
    assert phys == pytest.approx({("PS", "PS"): 0.5, ("PB", "PB"): 0.5})


def test_every_input_combination_fires_a_rule():
    u = np.linspace(-1.0, 1.0, 2001)
    for design in (position_design("thesis"), antisway_design("thesis"), antisway_design("corrected")):
        for part in (design.error_sets, design.rate_sets):
            assert part.gaps() == []
            mu = np.stack([interp_membership(u, trapmf(u, list(bp)), u) for bp in part.breakpoints])
            assert mu.max(axis=0).min() >= 0.5  # Ruspini partition: the best set is >= 1/2
        eng = MamdaniPD(design)
        E, D = np.meshgrid(u[::10], u[::10], indexing="ij")
        w = eng._strengths(E.ravel(), D.ravel())
        assert w.max(axis=1).min() > 0.0
        assert np.all(np.isfinite(eng.infer(E, D)))


def test_gap_in_input_sets_raises_and_says_where():
    bp = list(FuzzyPartition().breakpoints)
    bp[0] = (-1.0, -1.0, -0.8, -0.6)
    bp[1] = (-0.5, -0.3, -0.3, 0.0)
    with pytest.raises(GantryError, match=r"-0\.6 < x < -0\.5") as exc:
        position_design(error_sets=FuzzyPartition(tuple(bp)))
    assert exc.value.field == "error_sets"
    bp = list(FuzzyPartition().breakpoints)
    bp[1] = (-0.3, -0.15, -0.15, 0.0)  # NB ends at -0.3 where NS starts: a point gap
    with pytest.raises(GantryError, match=r"x = -0\.3") as exc:
        position_design(rate_sets=FuzzyPartition(tuple(bp)))
    assert exc.value.field == "rate_sets"
    # output sets need not cover the universe
    position_design(output_sets=FuzzyPartition(tuple(bp)))


def test_bad_designs_raise():
    with pytest.raises(GantryError, match="unknown option"):
        position_design(defuzz="bisector")
    with pytest.raises(GantryError, match="unknown output set"):
        FuzzyDesign(tuple(("NB", "NX", "ZE", "PS", "PB") for _ in range(5)))
    with pytest.raises(GantryError, match="5 x 5"):
        FuzzyDesign((("NB",) * 5,) * 4)
    with pytest.raises(GantryError, match="out of order"):
        FuzzyPartition(((-1, -1, -0.6, -0.3), (-0.3, -0.6, -0.3, 0), (-0.3, 0, 0, 0.3),
                        (0, 0.3, 0.3, 0.6), (0.3, 0.6, 1, 1)))
    with pytest.raises(GantryError, match="leaves the universe"):
        FuzzyPartition(((-1.2, -1, -0.6, -0.3), (-0.6, -0.3, -0.3, 0), (-0.3, 0, 0, 0.3),
                        (0, 0.3, 0.3, 0.6), (0.3, 0.6, 1, 1)))
    with pytest.raises(GantryError, match="give FuzzyGains for a_x"):
        FuzzyPositionController(1.0, 0.005, input_name="a_x")
    with pytest.raises(GantryError, match="unknown input"):
        FuzzyPositionController(1.0, 0.005, input_name="torque")
    with pytest.raises(GantryError):
        FuzzyPositionController(1.0, 0.0)
    with pytest.raises(GantryError):
        FuzzyGains(0.9, -0.07, 300.0)
    with pytest.raises(GantryError, match="scikit-fuzzy"):
        MamdaniPD(position_design(defuzz="weighted_peaks")).to_skfuzzy()


def test_corrected_rule_bases_are_antisymmetric_thesis_table_is_not():
    rng = np.random.default_rng(11)
    p = rng.uniform(-1, 1, (2000, 2))
    for design in (position_design("corrected"), antisway_design("corrected"), antisway_design("thesis")):
        assert design.is_antisymmetric()
        eng = _engine(design)
        assert np.abs(eng.infer(-p[:, 0], -p[:, 1]) + eng.infer(p[:, 0], p[:, 1])).max() < 1e-12
        fast = np.array([eng.lookup(a, b) + eng.lookup(-a, -b) for a, b in p])
        assert np.abs(fast).max() < 1e-9
    thesis = position_design("thesis")
    assert not thesis.is_antisymmetric()
    eng = MamdaniPD(thesis)
    # row NB of Table 6.2 keeps pushing (NB) where the mirror of row PB would brake (PB)
    assert eng.infer(-0.9, 0.9) < -0.5 and eng.infer(0.9, -0.9) < -0.5
    assert CORRECTED_POSITION_RULES[1:] == THESIS_POSITION_RULES[1:]


def test_zero_output_at_zero_error():
    for design in (position_design("thesis"), position_design("corrected"), antisway_design("corrected"),
                   antisway_design("thesis")):
        assert abs(MamdaniPD(design).infer(0.0, 0.0)) < 1e-12
    assert abs(FuzzyPositionController(3.0, 0.005)(0.0, np.array([3.0, 0.0]))[0]) < 1e-9
    assert abs(FuzzyAntiSwayController(0.005)(0.0, np.array([0.0, 0.0]))[0]) < 1e-9
    assert abs(FuzzyCraneController(3.0, 0.005)(0.0, np.array([3.0, 0.0, 0.0, 0.0]))[0]) < 1e-9


@pytest.mark.parametrize("rules", ["thesis", "corrected"])
def test_position_output_monotonic_in_error_at_zero_rate(rules):
    eng = _engine(position_design(rules))
    e = np.linspace(-1.0, 1.0, 801)
    u = eng.infer(e, 0.0)
    assert np.all(np.diff(u) >= -1e-12)
    inner = np.abs(e) < 0.6  # beyond, only the shoulder set fires: flat
    assert np.all(np.diff(u[inner]) > 0.0)
    fast = np.array([eng.lookup(x, 0.0) for x in e])
    assert np.all(np.diff(fast) >= -1e-12)
    c = FuzzyPositionController(0.0, 0.005, design=position_design(rules))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FuzzyInputClipped)
        ux = [c(0.0, np.array([-x, 0.0]))[0] for x in np.linspace(-2.0, 2.0, 401)]
    assert np.all(np.diff(ux) >= -1e-9)


def test_clipping_warns_once_until_reset_and_never_crashes():
    c = FuzzyPositionController(12.0, 0.005)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        u = [c(0.005 * k, np.array([0.0, -30.0 + k]))[0] for k in range(10)]
        clipped = [w for w in rec if issubclass(w.category, FuzzyInputClipped)]
        assert len(clipped) == 1 and "clipped" in str(clipped[0].message)
        # clipped inputs give the value at the universe edge
        assert u[0] == pytest.approx(THESIS_GAINS.output * c.engine.lookup(1.0, 1.0))
        c.reset()
        c(0.0, np.array([0.0, 0.0]))
        assert len([w for w in rec if issubclass(w.category, FuzzyInputClipped)]) == 2
    with pytest.raises(GantryError, match="non-finite"):
        c(0.0, np.array([np.nan, 0.0]))


def test_controllers_follow_the_protocol_and_sum():
    pos = FuzzyPositionController(5.0, 0.005)
    sway = FuzzyAntiSwayController(0.005)
    both = FuzzyCraneController(5.0, 0.005, u_max=250.0)
    for c in (pos, sway, both):
        assert isinstance(c, Controller) and c.inputs == ("f_x",) and c.sample_time == 0.005
    assert pos.sensors == ("x_T", "x_T_dot") and sway.sensors == ("theta", "theta_dot")
    assert both.sensors == ("x_T", "x_T_dot", "theta", "theta_dot")
    y = np.array([4.6, 0.4, -0.05, 0.8])
    u = pos(0.0, y[:2])[0] + sway(0.0, y[2:])[0]
    assert both(0.0, y)[0] == pytest.approx(min(u, 250.0), abs=1e-12)
    # the fast path equals the exact inference within the table bound (in newtons)
    assert pos(0.0, y[:2])[0] == pytest.approx(pos.exact(0.4, -0.4), abs=300.0 * pos.engine.table_error_bound)
    sat = FuzzyCraneController(5.0, 0.005, u_max=50.0)
    with pytest.warns(FuzzyInputClipped):
        assert sat(0.0, np.array([0.0, 0.0, 0.0, 0.0]))[0] == 50.0
    acc = FuzzyPositionController(5.0, 0.005, input_name="a_x", gains=FuzzyGains(0.9, 0.07, 1.2))
    assert acc.inputs == ("a_x",)
    assert acc(0.0, y[:2])[0] == pytest.approx(pos(0.0, y[:2])[0] * 1.2 / 300.0, rel=1e-12)
    assert both.fired_rules(0.4, -0.4, -0.05, 0.8)["antisway"]


def _closed_loop(controller, A, B, x0, sensors, t_end, dt):
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], 1))), dt)
    x = np.array(x0, dtype=float)
    out = np.empty((int(round(t_end / dt)) + 1, x.size))
    out[0] = x
    for k in range(out.shape[0] - 1):  # zero-order hold: exact discretisation of the linear plant
        x = Ad @ x + Bd[:, 0] * controller(k * dt, x[sensors])[0]
        out[k + 1] = x
    return out


CART = (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0 / 250.0]]))


def test_closed_loop_moves_a_250kg_cart_1m():
    c = FuzzyPositionController(1.0, 0.005, gains=FuzzyGains(0.9, 1.5, 300.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FuzzyInputClipped)
        x = _closed_loop(c, *CART, [0.0, 0.0], [0, 1], 25.0, 0.005)
    assert x[:, 0].max() < 1.0 + 1e-3         # no overshoot
    assert abs(x[-1, 0] - 1.0) < 1e-3 and abs(x[-1, 1]) < 1e-3
    assert np.abs(x[:, 1]).max() < 1.0      # the shoulder sets cap the speed


def test_small_signal_closed_loop_equals_hand_derived_cone():
    # Near e = de = 0 only ZE, PS, NS fire. With min-AND and max aggregation the PS cut is
    # max(e, de) / 0.3 when both are positive (rules (PS,ZE), (ZE,PS), (PS,PS) -> PS), and
    # PS and NS add when the signs differ ((PS,NS) -> NS is dominated by (ZE,NS)). So the
    # surface is a cone, not a plane: u = G3 k (max(e, de, 0) + min(e, de, 0)), with the
    # slope k of the centroid at 0 taken from skfuzzy. A linear PD is wrong here: it puts
    # damping in the quadrant where the fuzzy controller has none.
    r = 0.001  # the slope drops with amplitude (1.51 at 0.001, 1.38 at 0.02)
    c = FuzzyPositionController(r, 0.005, inference="exact")
    h = 1e-4
    k = float(np.diff(_skfuzzy(c.engine, np.array([-h, h]), np.array([0.0, 0.0])))[0] / (2 * h))
    g = THESIS_GAINS

    def cone(t, y):
        en, dn = g.error * (r - y[0]), -g.rate * y[1]
        return np.array([g.output * k * (max(en, dn, 0.0) + min(en, dn, 0.0))])

    def linear(t, y):
        return np.array([g.output * k * (g.error * (r - y[0]) - g.rate * y[1])])

    fz = _closed_loop(c, *CART, [0.0, 0.0], [0, 1], 10.0, 0.005)
    ref = _closed_loop(cone, *CART, [0.0, 0.0], [0, 1], 10.0, 0.005)
    lin = _closed_loop(linear, *CART, [0.0, 0.0], [0, 1], 10.0, 0.005)
    assert np.abs(fz[:, 0] - ref[:, 0]).max() < 0.03 * r
    assert np.abs(fz[:, 0] - lin[:, 0]).max() > 0.1 * r
    # the table path: its secant over the first cell (h = 0.01) lowers the gain ~5 %
    tab = _closed_loop(FuzzyPositionController(r, 0.005), *CART, [0.0, 0.0], [0, 1], 10.0, 0.005)
    assert np.abs(tab[:, 0] - ref[:, 0]).max() < 0.3 * r
    # the thesis gains leave the loop lightly damped: zeta = G2 / (2 sqrt(G1 m / (G3 k))) < 0.1
    assert g.output * k * g.rate / (2.0 * np.sqrt(g.output * k * g.error * 250.0)) < 0.1


def test_antisway_removes_swing_of_a_cart_pendulum():
    # linear cart-pendulum, theta > 0 with the payload on the +x side:
    # (M + m) x'' + m l th'' = u;  x'' + l th'' + g th = 0
    M, m, l, g = 50.0, 200.0, 1.0, 9.81
    Minv = np.linalg.inv(np.array([[M + m, m * l], [1.0, l]]))
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[[1, 3], 2] = Minv @ np.array([0.0, -g])
    B = np.zeros((4, 1))
    B[[1, 3], 0] = Minv @ np.array([1.0, 0.0])
    gains = FuzzyGains(2.0, 0.5, 300.0)

    free = _closed_loop(lambda t, y: np.array([0.0]), A, B, [0, 0, 0.1, 0], [2, 3], 10.0, 0.005)
    c = FuzzyAntiSwayController(0.005, gains=gains)
    damped = _closed_loop(c, A, B, [0, 0, 0.1, 0], [2, 3], 10.0, 0.005)
    last = slice(-200, None)  # the last second
    assert np.abs(free[last, 2]).max() == pytest.approx(0.1, rel=1e-3)
    assert np.abs(damped[last, 2]).max() < 0.05 * 0.1
    # the opposite sign pumps energy in: the sign convention matters
    with pytest.warns(FuzzyInputClipped):  # the growing swing leaves the rate universe
        flipped = _closed_loop(lambda t, y: -c(t, y), A, B, [0, 0, 0.1, 0], [2, 3], 3.0, 0.005)
    assert np.abs(flipped[last, 2]).max() > 0.1


def test_lookup_table_is_cached_on_disk_and_checked(tmp_path, monkeypatch):
    """A second engine of the same design reads the table from the cache (bit-identical);
    an unreadable or mis-sized cache file is ignored and the table rebuilt; another design
    or size is another file; nothing is written to the working directory."""
    import gantryctl.controllers.fuzzy as fz

    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    design = position_design("corrected")
    first = MamdaniPD(design, table_points=41)
    tab = first.table.copy()
    path = fz._table_file(first)
    assert path.exists() and path.parent.parent == tmp_path / "cache"
    built = []
    real = fz.MamdaniPD._compute_table
    monkeypatch.setattr(fz.MamdaniPD, "_compute_table", lambda self: built.append(1) or real(self))
    second = MamdaniPD(design, table_points=41)
    assert np.array_equal(second.table, tab) and not built  # read, not rebuilt
    e, de = np.linspace(-0.9, 0.9, 7), np.linspace(0.8, -0.8, 7)
    assert [second.lookup(a, b) for a, b in zip(e, de)] == [first.lookup(a, b) for a, b in zip(e, de)]
    assert second._bound == first._bound and second._lipschitz == first._lipschitz
    path.write_bytes(b"not an npz")
    third = MamdaniPD(design, table_points=41)
    assert np.array_equal(third.table, tab) and len(built) == 1  # rebuilt
    assert fz._table_file(MamdaniPD(design, table_points=43)) != path
    assert fz._table_file(MamdaniPD(position_design("thesis"), table_points=41)) != path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]
