"""Property tests (hypothesis) over model, scenario and design parameters, in and beyond
physical ranges: every call either finishes with finite results that satisfy the
invariants below, or raises a :class:`~gantryctl.errors.GantryError`. Never a non-finite
result, never another exception.

Invariants (tolerances stated where they are asserted):

* energy balance: the undamped, unforced rigid-frame crane keeps its total energy to 1e-4
  of the energy scale m_p g l_p (RK4 at dt <= 1/20 of the stability limit and of the swing's
  crossing time, :func:`gantryctl.guards.swing_crossing_time`);
* static equilibrium: a payload hanging at rest at its static stretch stays there;
* symmetry: a symmetric portal frame sags equally under a load at s and at L - s, and a
  symmetric beam's modes are finite and positive;
* the TOML readers accept or refuse random documents and random mutations of the shipped
  files with a GantryError only.

Example counts keep the file under ~60 s (``OPENBLAS_NUM_THREADS=1``, 2 cores).
"""

from __future__ import annotations

import copy
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from gantryctl.errors import GantryError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
# The test suite (CI) draws the same examples every run, so a pass is reproducible;
# HYPOTHESIS_EXPLORE=1 draws new ones (how the ``@example`` cases below were found).
if not os.environ.get("HYPOTHESIS_EXPLORE"):
    SETTINGS["derandomize"] = True

#: Examples run per property (reported in docs/reliability.md).
N_FAST, N_MEDIUM, N_SLOW = 200, 60, 25


def _finite(*arrays):
    for a in arrays:
        assert np.all(np.isfinite(np.asarray(a, dtype=float)))


def wide(lo, hi):
    """Floats over [lo, hi] on a log scale, plus values far beyond and non-physical ones."""
    return st.one_of(
        st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e),
        st.sampled_from([0.0, -1.0, lo * 1e-6, hi * 1e6, math.inf, -math.inf, math.nan]),
    )


# ----------------------------------------------------------------------------------------
# the crane on a rigid frame: energy, static equilibrium
# ----------------------------------------------------------------------------------------
@settings(max_examples=N_MEDIUM, **SETTINGS)
@given(m_T=wide(1.0, 1e4), m_p=wide(1.0, 1e5), l_p=wide(0.1, 50.0), k=wide(1e3, 1e9),
       theta=st.floats(-80.0, 80.0), phi=st.floats(-80.0, 80.0), frac=st.floats(0.005, 0.05),
       rigid_cable=st.booleans())
@example(m_T=100.0, m_p=1.0, l_p=1.0, k=1000.0, theta=73.0, phi=80.0, frac=0.046875, rigid_cable=True)
@example(m_T=1.0, m_p=1e11, l_p=1.0, k=1000.0, theta=3.0, phi=3.0, frac=0.03125, rigid_cable=False)
def test_rigid_crane_conserves_energy_or_refuses(m_T, m_p, l_p, k, theta, phi, frac, rigid_cable):
    from gantryctl.coupled import rk4_dt_limit
    from gantryctl.guards import check_result, swing_crossing_time
    from gantryctl.params import CraneParams, Initial
    from gantryctl.simulators import RigidCrane

    try:
        crane = CraneParams(m_T, m_p, l_p, k)
        # within RK4's stability limit and the accuracy limit of the swing through the bottom
        th, ph = math.radians(theta), math.radians(phi)
        dt = min(frac * rk4_dt_limit(crane, rigid_cable, "force"), frac * swing_crossing_time(crane, th, ph))
        # ~2 swing periods, at most 4000 steps
        T = 2 * math.pi * math.sqrt(l_p / 9.81)
        t_end = min(2 * T, 4000 * dt)
        sim = RigidCrane(crane, dt, rigid_cable=rigid_cable)
        res = sim.run(Initial(x_T=0.0, theta=th, phi=ph), t_end, energy=True)
        res = check_result(res, on_slack="raise")
    except GantryError:
        return
    _finite(res.states, res.outputs)
    E = res["energy"]
    from gantryctl.params import static_stretch

    # the pendulum's length is the cable's stretched length: a soft cable under a huge
    # payload (k = 1e3 N/m, m_p = 1e11 kg) hangs 1e9 m below the trolley
    scale = m_p * 9.81 * (l_p + (0.0 if rigid_cable else static_stretch(crane)))
    err = np.max(np.abs(E - E[0])) / scale
    if err > 1e-4:
        # a large 3D swing passing near the pole of the spherical angles (theta0 = 73,
        # phi0 = 80 deg reaches phi = 81.4 deg) is faster than the crossing-time estimate:
        # 1.0e-4 at frac = 0.047 there. Then RK4 must converge at its order: half the step,
        # 1/16 the drift (at least 1/8 asserted)
        res2 = RigidCrane(crane, dt / 2, rigid_cable=rigid_cable).run(Initial(x_T=0.0, theta=th, phi=ph), t_end,
                                                                      energy=True)
        E2 = res2["energy"]
        err2 = np.max(np.abs(E2 - E2[0])) / scale
        assert err2 <= err / 8 and err <= 1e-3, (err, err2)


@settings(max_examples=N_SLOW, **SETTINGS)
@given(m_T=st.floats(1.0, 1e4), m_p=st.floats(1.0, 1e5), l_p=st.floats(0.1, 50.0), k=st.floats(1e3, 1e9),
       x0=st.floats(-100.0, 100.0))
def test_a_hanging_payload_at_its_static_stretch_stays_at_rest(m_T, m_p, l_p, k, x0):
    from gantryctl.coupled import rk4_dt_limit
    from gantryctl.params import CraneParams, Initial, static_stretch
    from gantryctl.simulators import RigidCrane

    crane = CraneParams(m_T, m_p, l_p, k)
    dt = 0.1 * rk4_dt_limit(crane, False, "force")
    res = RigidCrane(crane, dt).run(Initial(x_T=x0), 200 * dt)
    d0 = static_stretch(crane)
    # equilibrium to round-off: displacements below 1e-9 of the scale of each coordinate
    assert np.max(np.abs(res["x_T"] - x0)) <= 1e-9 * max(1.0, abs(x0))
    assert np.max(np.abs(res["theta"])) <= 1e-12 and np.max(np.abs(res["phi"])) <= 1e-12
    assert np.max(np.abs(res["delta"] - d0)) <= 1e-9 * d0


@settings(max_examples=N_FAST, **SETTINGS)
@given(dt=wide(1e-6, 1.0), t_end=wide(1e-3, 1e4), record_every=st.one_of(st.integers(-2, 5), st.just(2.5)))
def test_rigid_crane_time_settings_run_or_refuse(dt, t_end, record_every):
    from gantryctl.params import CraneParams, Initial
    from gantryctl.simulators import RigidCrane

    crane = CraneParams(50.0, 1200.0, 1.0, 2.5e5)
    try:
        sim = RigidCrane(crane, dt, rigid_cable=True)
        if t_end / sim.dt > 2e4:  # a valid but long run: the size check alone
            from gantryctl.guards import check_run_size

            check_run_size(t_end, sim.dt, 12)
            return
        res = sim.run(Initial(x_T=0.0, theta=0.1), t_end, record_every=record_every)
    except GantryError:
        return
    _finite(res.states, res.outputs, res.time)
    assert res.time[-1] <= t_end + sim.dt


# ----------------------------------------------------------------------------------------
# closed loop with random gains (design parameters)
# ----------------------------------------------------------------------------------------
@settings(max_examples=N_SLOW, **SETTINGS)
# Ts from a few grid values, off-grid ones and invalid ones: a sample time far below dt is not
# refused by the simulators yet (5 s at Ts = 1e-9 is 5e9 controller calls; reported, see
# docs/reliability.md), and each new off-grid Ts builds new compiled rollouts (slow)
@given(kp=wide(1.0, 1e5), kd=wide(1.0, 1e4), ks=st.floats(-1e5, 1e5),
       Ts=st.sampled_from([0.005, 0.01, 0.02, 0.0123, 0.1, 0.5, 5.0, 0.0, -1.0, math.inf, math.nan]))
def test_pd_loop_with_random_gains_is_finite_or_refused(kp, kd, ks, Ts):
    from gantryctl.params import CraneParams, Initial
    from gantryctl.simulators import RigidCrane

    crane = CraneParams(50.0, 1200.0, 1.0, 2.5e5)

    def ctrl(t, y):
        return kp * (2.0 - y[0]) - kd * y[1] + ks * y[2]

    try:
        sim = RigidCrane(crane, 0.005, rigid_cable=True, length=12.0)
        res = sim.run(Initial(x_T=1.0), 5.0, controller=ctrl, sample_time=Ts, sensors=("x_T", "x_T_dot", "theta"))
    except GantryError:
        return
    _finite(res.states, res.outputs, res.inputs)
    assert np.all((res["x_T"] >= -1e-6) & (res["x_T"] <= 12.0 + 1e-6))  # on the beam or truncated


# ----------------------------------------------------------------------------------------
# frames: sections, materials, lengths; symmetry
# ----------------------------------------------------------------------------------------
def _beam_doc(E, rho, nu, A, I, L, n, supports):
    return {"model": {"name": "b"}, "materials": {"m": {"E": E, "rho": rho, "nu": nu}},
            "sections": {"s": {"A": A, "Iy": I, "Iz": I, "J": 2 * I}},
            "frame": {"builder": "beam", "length": L, "n_elements": n, "material": "m", "section": "s",
                      "supports": supports}}


@settings(max_examples=N_MEDIUM, **SETTINGS)
@given(E=wide(1e9, 1e12), rho=wide(100.0, 2e4), nu=st.floats(-2.0, 2.0), A=wide(1e-6, 1.0), I=wide(1e-12, 1e-1),
       L=wide(0.1, 100.0), n=st.integers(-2, 60),
       supports=st.sampled_from([["pinned_torsion", "roller_x"], ["fixed", "fixed"], ["fixed", "free"],
                                 ["free", "free"], ["fixed"], "fixed", [1, 1, 1, 1, 1, 1]]))
def test_beam_models_give_finite_positive_modes_or_refuse(E, rho, nu, A, I, L, n, supports):
    from gantryctl.fe.assemble import assemble, modal_analysis
    from gantryctl.io import parse_model

    try:
        m = parse_model(_beam_doc(E, rho, nu, A, I, L, n, supports))
        modes = modal_analysis(assemble(m.frame), 4)
    except GantryError:
        return
    f = modes.frequencies_hz
    _finite(f)
    assert np.all(f > 0) and np.all(np.diff(f) >= -1e-9 * f.max())


@settings(max_examples=N_SLOW, **SETTINGS)
@given(span=wide(1.0, 60.0), height=wide(1.0, 40.0), n_top=st.integers(1, 24), n_leg=st.integers(0, 8),
       A=st.floats(1e-4, 0.1), I=st.floats(1e-8, 1e-2), W=wide(1.0, 1e6), s=st.floats(0.0, 0.5))
@example(span=1e-6, height=1.0, n_top=2, n_leg=1, A=0.0625, I=1e-4, W=1.0, s=0.0)
def test_symmetric_portal_sags_symmetrically_or_refuses(span, height, n_top, n_leg, A, I, W, s):
    from gantryctl.fe import builders
    from gantryctl.guards import check_static_sag, static_sag
    from gantryctl.params import Material, Section

    try:
        fr = builders.portal("p", span, height, n_top, n_leg, Material.from_poisson("st", 2.1e11, 0.3, 7850.0),
                             Section("l", A, I, I, 2 * I), Section("t", A, I, I, 2 * I))
        x, sag = static_sag(fr, W, [s * span, (1 - s) * span])
    except GantryError:
        return
    _finite(sag)
    # mirror symmetry to round-off: a backward-stable solve errs by ~eps cond(K) relative
    # (a 1 um span on 1 m legs has cond ~1e13: there the sags agree to ~1e-9 only)
    from gantryctl.fe.assemble import assemble

    cond = np.linalg.cond(assemble(fr).Kff.toarray())
    assert sag[0] == pytest.approx(sag[1], rel=max(1e-9, 1e-14 * cond), abs=1e-15 * span)
    try:
        ratio = check_static_sag(fr, W)
    except GantryError as exc:
        assert "too heavy" in str(exc)
        return
    assert ratio <= 0.01


# ----------------------------------------------------------------------------------------
# case II: trajectories, masses, dt
# ----------------------------------------------------------------------------------------
@settings(max_examples=N_SLOW, **SETTINGS)
@given(x0=st.floats(-0.5, 1.5), v=st.floats(-5.0, 5.0), mass=wide(0.1, 100.0), dt=wide(1e-5, 0.1),
       kind=st.sampled_from(["force", "mass"]), t_acc=st.floats(-0.1, 0.5))
def test_case2_runs_are_finite_or_refused(ss_fem, x0, v, mass, dt, kind, t_acc):
    from gantryctl.loads import ConstantVelocity, Trapezoidal
    from gantryctl.simulate import simulate_moving_load

    try:
        tr = (ConstantVelocity(x0, v) if t_acc <= 0 else
              Trapezoidal.from_distance(x0, 1.0 - x0, t_acc, 0.2, t_acc))
        kw = {"mass": mass} if kind == "mass" else {"force": (0.0, -9.81 * mass, 0.0)}
        te = tr.exit_time(1.0)
        t_end = None if te is not None and 0 < te < 3000 * abs(dt) else 3000 * abs(dt) if math.isfinite(dt) else 1.0
        r = simulate_moving_load(ss_fem, tr, dt=dt, t_end=t_end, progress=False, **kw)
    except GantryError:
        return
    _finite(r.stack(["cp_x", "cp_y", "cp_z"]), r.stack(["cp_static_x", "cp_static_y", "cp_static_z"]), r["x_T"])
    assert np.all((r["x_T"] >= -1e-9) & (r["x_T"] <= 1.0 + 1e-9))


@pytest.fixture(scope="module")
def ss_fem():
    from gantryctl.fe.assemble import assemble
    from gantryctl.io import load_model

    return assemble(load_model("ss_beam").frame)


# ----------------------------------------------------------------------------------------
# TOML readers: random documents, random mutations of the shipped files
# ----------------------------------------------------------------------------------------
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=8), st.sampled_from(["fixed", "beam", "explicit", "I", "III", "MSD", "static"]))
keys = st.one_of(st.sampled_from(["model", "name", "frame", "builder", "materials", "sections", "E", "rho", "nu", "A",
                                  "Iy", "Iz", "J", "length", "n_elements", "material", "section", "supports",
                                  "scenario", "case", "crane", "m_T", "m_p", "l_p", "k", "dt", "t_end",
                                  "trajectory", "kind", "x0", "v", "mass", "loads", "flexibility", "drive",
                                  "initial", "nodes", "elements", "top_beam", "sweep", "values"]),
                 st.text(min_size=1, max_size=6))
values = st.recursive(scalars, lambda ch: st.one_of(st.lists(ch, max_size=4), st.dictionaries(keys, ch, max_size=5)),
                      max_leaves=25)
documents = st.dictionaries(keys, values, max_size=6)


def _parse_all(doc, frame_model):
    from gantryctl.cases import parse_crane_scenario
    from gantryctl.io import parse_model
    from gantryctl.simulate import parse_scenario

    for fn in (lambda: parse_model(doc),
               lambda: parse_scenario(doc),
               lambda: parse_crane_scenario(doc.get("scenario", doc) if isinstance(doc.get("scenario", doc), dict)
                                            else {"case": doc["scenario"]}, frame_model)):
        try:
            fn()
        except GantryError:
            pass


@pytest.fixture(scope="module")
def portal_model():
    from gantryctl.io import load_model

    return load_model("portal_frame")


@settings(max_examples=N_FAST, **SETTINGS)
@given(doc=documents)
def test_random_toml_documents_parse_or_refuse(portal_model, doc):
    _parse_all(doc, portal_model)


def _shipped():
    from gantryctl.io import models_dir

    return {p.stem: tomllib.loads(p.read_text()) for p in sorted(models_dir().glob("*.toml"))}


SHIPPED = _shipped()


def _paths(d, prefix=()):
    out = []
    if isinstance(d, dict):
        for k, v in d.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


@settings(max_examples=N_FAST, **SETTINGS)
@given(name=st.sampled_from(sorted(SHIPPED)), data=st.data(), op=st.sampled_from(["replace", "delete", "add"]),
       new=values)
def test_mutated_shipped_files_parse_or_refuse(portal_model, name, data, op, new, tmp_path_factory):
    from gantryctl import simulate

    doc = copy.deepcopy(SHIPPED[name])
    paths = _paths(doc)
    path = data.draw(st.sampled_from(paths))
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    last = path[-1]
    if op == "replace":
        parent[last] = new
    elif op == "delete":
        del parent[last]
    elif isinstance(parent, dict):
        parent[f"zz_{last}"] = new
    else:
        parent.append(new)
    if "scenario" in SHIPPED[name] and SHIPPED[name]["scenario"].get("case") == "MSD":
        # the MSD reader takes a path: feed it the mutated document directly
        orig = simulate._read_toml
        simulate._read_toml = lambda p: (doc, Path("mutated.toml"))
        try:
            simulate.load_msd_scenario("mutated")
        except GantryError:
            pass
        finally:
            simulate._read_toml = orig
        return
    _parse_all(doc, portal_model)


@settings(max_examples=N_MEDIUM, **SETTINGS)
@given(blob=st.binary(max_size=300))
def test_random_bytes_as_a_model_file_are_refused(tmp_path_factory, blob):
    from gantryctl.io import load_model

    p = tmp_path_factory.mktemp("b") / "m.toml"
    p.write_bytes(blob)
    with pytest.raises(GantryError):
        load_model(p)
