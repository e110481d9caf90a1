"""Issue 13: every mishandled bad input exits 2 with one line naming the file, field, value and range.

Each case runs the CLI in-process (``gantryctl.cli.main``) and checks the exit code, that
stderr is one message (no traceback) and the words that make it actionable. The signal
and pipe cases are in ``tests/test_signals.py``. The catalogue is ``docs/errors.md``.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from gantryctl.cli import main
from gantryctl.errors import GantryError, SimulationError
from gantryctl.io import models_dir

MODELS = models_dir()


def _text(name):
    return (MODELS / f"{name}.toml").read_text()


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _cli(capsys, *argv):
    """Run the CLI; return (exit code, stderr); stderr must be one message, no traceback."""
    rc = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def _sub(text, old, new):
    assert old in text, old
    return text.replace(old, new)


# ----------------------------------------------------------------------------------------
# tracebacks (exit 1) before the fix
# ----------------------------------------------------------------------------------------
def test_a_directory_as_the_model(tmp_path, capsys):
    rc, err = _cli(capsys, "modal", str(tmp_path))
    assert rc == 2 and "is a directory" in err and str(tmp_path) in err


def test_binary_garbage_as_the_model(tmp_path, capsys):
    p = tmp_path / "garbage.toml"
    p.write_bytes(bytes(range(128, 256)) * 4)
    rc, err = _cli(capsys, "modal", str(p))
    assert rc == 2 and "not a text file" in err and "garbage.toml" in err and "UTF-8" in err


def test_a_beam_with_one_support(tmp_path, capsys):
    f = _write(tmp_path, "one.toml", _sub(_text("ss_beam"), 'supports = ["pinned_torsion", "roller_x"]',
                                          'supports = ["fixed"]'))
    rc, err = _cli(capsys, "modal", f)
    assert rc == 2 and "one.toml" in err and "frame.supports" in err and "['fixed']" in err
    assert "two supports" in err


def test_delta0_as_a_word(tmp_path, capsys):
    f = _write(tmp_path, "d0.toml", _sub(_text("case1_flexibility"), 'delta0 = "static"', 'delta0 = "dynamic"'))
    rc, err = _cli(capsys, "simulate", f, "--t-end", "0.1")
    assert rc == 2 and "d0.toml" in err and "scenario.initial.delta0" in err and "'dynamic'" in err


@pytest.mark.parametrize("opt,suffix", [("--out", "r.npz"), ("--plot", "f.png")])
def test_output_into_a_missing_directory_fails_before_the_run(tmp_path, capsys, opt, suffix):
    t0 = time.perf_counter()
    rc, err = _cli(capsys, "simulate", "case1_flexibility", opt, str(tmp_path / "missing" / suffix))
    assert rc == 2 and opt in err and "directory does not exist" in err
    assert time.perf_counter() - t0 < 5.0  # not after the 4 x 20 s run


@pytest.mark.parametrize("opt,suffix", [("--out", "r.npz"), ("--plot", "f.png")])
def test_output_into_proc_fails_before_the_run(capsys, opt, suffix):
    rc, err = _cli(capsys, "simulate", "case1_flexibility", opt, f"/proc/{suffix}")
    assert rc == 2 and opt in err and "/proc" in err and ("cannot create files" in err or "not writable" in err)


@pytest.mark.parametrize("opt,name", [("--out", "d.npz"), ("--plot", "d.png")])
def test_output_onto_a_directory_fails_before_the_run(tmp_path, capsys, opt, name):
    d = tmp_path / name
    d.mkdir()
    rc, err = _cli(capsys, "simulate", "case1_flexibility", opt, str(d))
    assert rc == 2 and opt in err and "is a directory" in err


def test_plot_with_an_unknown_file_type(tmp_path, capsys):
    rc, err = _cli(capsys, "simulate", "case1_flexibility", "--plot", str(tmp_path / "fig.xyz"))
    assert rc == 2 and "--plot" in err and "fig.xyz" in err and ".png" in err


def test_dt_1e7_in_the_file_is_refused_with_the_memory_it_needs(tmp_path, capsys):
    f = _write(tmp_path, "dt.toml", _sub(_text("case1_flexibility"), "dt = 0.005 ", "dt = 1e-7 "))
    t0 = time.perf_counter()
    rc, err = _cli(capsys, "simulate", f, "--only", "rigid")
    assert rc == 2 and "dt.toml" in err and "scenario.t_end / scenario.dt" in err and "GiB" in err
    assert "59.6 GiB" in err  # 2e8 steps x 40 values x 8 B
    assert time.perf_counter() - t0 < 10.0


def test_t_end_1e7_is_refused(capsys):
    rc, err = _cli(capsys, "simulate", "case1_flexibility", "--t-end", "1e7", "--only", "rigid")
    assert rc == 2 and "--t-end / scenario.dt" in err and "596 GiB" in err and "t_end <= 6.711e+04 s" in err


def test_dt_1e9_is_refused(capsys):
    rc, err = _cli(capsys, "simulate", "case1_flexibility", "--dt", "1e-9", "--only", "rigid")
    assert rc == 2 and "scenario.t_end / --dt" in err and "GiB" in err and "dt >= 1.49e-06 s" in err


@pytest.mark.parametrize("case", ["case2_beam", "msd_pendulum"])
def test_tiny_dt_refused_on_case2_and_msd(capsys, case):
    rc, err = _cli(capsys, "simulate", case, "--dt", "1e-10")
    assert rc == 2 and "GiB" in err


# ----------------------------------------------------------------------------------------
# hangs before the fix
# ----------------------------------------------------------------------------------------
def test_t_end_1e6_is_refused_at_once(tmp_path, capsys):
    f = _write(tmp_path, "long.toml", _sub(_text("case1_flexibility"), "t_end = 20.0 ", "t_end = 1e6 "))
    t0 = time.perf_counter()
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "long.toml" in err and "scenario.t_end" in err and "GiB" in err
    assert time.perf_counter() - t0 < 10.0


def test_two_million_elements_refused_at_once(tmp_path, capsys):
    f = _write(tmp_path, "big.toml", _sub(_text("ss_beam"), "n_elements = 20", "n_elements = 2000000"))
    t0 = time.perf_counter()
    rc, err = _cli(capsys, "modal", f)
    assert rc == 2 and "big.toml" in err and "frame.n_elements" in err and "2000000" in err and "20000" in err
    assert time.perf_counter() - t0 < 5.0


def test_elements_far_shorter_than_their_section_are_refused(tmp_path, capsys):
    """20 000 elements on the 1 m bar (L_e / r = 0.012) made K look singular ("mechanism")."""
    f = _write(tmp_path, "fine.toml", _sub(_text("ss_beam"), "n_elements = 20", "n_elements = 20000"))
    rc, err = _cli(capsys, "modal", f)
    assert rc == 2 and "ill-conditioned" in err and "L_e / r = 0.0115" in err


# ----------------------------------------------------------------------------------------
# silent no-ops before the fix
# ----------------------------------------------------------------------------------------
def test_dt_zero_is_refused(capsys):
    rc, err = _cli(capsys, "simulate", "case1_flexibility", "--dt", "0")
    assert rc == 2 and "--dt" in err and "0.0" in err and "> 0 s" in err


@pytest.mark.parametrize("value", ["nan", "inf", "-1"])
def test_t_end_not_positive_finite_is_refused(capsys, value):
    rc, err = _cli(capsys, "simulate", "case2_beam", "--t-end", value)
    assert rc == 2 and "--t-end" in err


@pytest.mark.parametrize("case", ["case2_beam", "msd_pendulum"])
def test_plot_on_case2_or_msd_is_refused(tmp_path, capsys, case):
    rc, err = _cli(capsys, "simulate", case, "--plot", str(tmp_path / "f.png"))
    assert rc == 2 and "--plot" in err and "case I or III" in err


@pytest.mark.parametrize("case", ["case1_flexibility", "case2_beam", "msd_pendulum"])
def test_only_with_an_unknown_label_is_refused(capsys, case):
    rc, err = _cli(capsys, "simulate", case, "--only", "nope", "--t-end", "0.05")
    assert rc == 2 and "nope" in err and "only" in err


def test_an_empty_flexibility_list_is_refused(tmp_path, capsys):
    f = _write(tmp_path, "f0.toml", _sub(_text("case1_flexibility"), 'flexibility = ["rigid", "cable", "frame", "full"]',
                                         "flexibility = []"))
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "f0.toml" in err and "scenario.flexibility" in err and "at least one" in err


def test_bang_bang_with_distance_and_force_is_refused(tmp_path, capsys):
    f = _write(tmp_path, "bb.toml", _sub(_text("case3_bangbang"), "duration = 13.0 ",
                                         "force = 100.0\nt1 = 3.0\nduration = 13.0 "))
    rc, err = _cli(capsys, "simulate", f, "--t-end", "0.1")
    assert rc == 2 and "bb.toml" in err and "scenario.drive" in err and "not both" in err


# ----------------------------------------------------------------------------------------
# misleading messages before the fix
# ----------------------------------------------------------------------------------------
def test_an_unknown_case_is_named(tmp_path, capsys):
    f = _write(tmp_path, "c4.toml", _sub(_text("case1_flexibility"), 'case = "I"', 'case = "IV"'))
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "scenario.case" in err and "'IV'" in err and "unknown key" not in err


def test_a_missing_case_is_named(tmp_path, capsys):
    f = _write(tmp_path, "c0.toml", _sub(_text("case1_flexibility"), 'case = "I"\n', ""))
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "scenario.case" in err and "missing" in err and "unknown key" not in err


def test_case2_start_off_the_beam_is_blamed_on_x0(tmp_path, capsys):
    f = _write(tmp_path, "x0.toml", _sub(_text("case2_beam"), "x0 = 0.0 ", "x0 = 5.0 "))
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "x0.toml" in err and "scenario.trajectory.x0" in err and "5.0" in err and "0 <= x0 <= 1 m" in err
    assert "t_end" not in err


def test_case2_negative_speed_from_the_left_end_is_blamed_on_v(tmp_path, capsys):
    f = _write(tmp_path, "v.toml", _sub(_text("case2_beam"), "v = 0.75 ", "v = -0.75 "))
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "scenario.trajectory.v" in err and "-0.75" in err and "t_end" not in err


def test_case2_dt_5_is_blamed_on_dt(tmp_path, capsys):
    f = _write(tmp_path, "dt5.toml", _sub(_text("case2_beam"), "dt = 1.0e-4 ", "dt = 5.0 "))
    rc, err = _cli(capsys, "simulate", f)
    assert rc == 2 and "scenario.dt" in err and "35.16 Hz" in err and "dt <= 0.007111 s" in err
    assert "signal" not in err and "t_end" not in err


def test_a_nan_node_is_reported_by_its_label(tmp_path, capsys):
    text = """
[model]
name = "nan"
[materials.s]
E = 2.1e11
nu = 0.3
rho = 7850.0
[sections.b]
A = 1e-3
Iy = 1e-6
Iz = 1e-6
J = 1e-6
[frame]
builder = "explicit"
[frame.nodes]
a = [0, 0, 0]
b = [nan, 0, 0]
[[frame.elements]]
nodes = ["a", "b"]
material = "s"
section = "b"
vecxz = [0, 0, 1]
[frame.supports]
a = "fixed"
b = "fixed"
[frame.top_beam]
from = "a"
to = "b"
"""
    rc, err = _cli(capsys, "modal", _write(tmp_path, "nan.toml", text))
    assert rc == 2 and "frame.nodes.b" in err and "nan" in err and "_" + "9" not in err and "finite" in err


def test_linearize_out_a_directory_is_refused_and_writes_nothing(tmp_path, capsys):
    rc, err = _cli(capsys, "linearize", "thesis_frame", "--at", "6", "--out", str(tmp_path))
    assert rc == 2 and "--out" in err and ".npz" in err
    assert not Path(str(tmp_path) + ".npz").exists()


def test_linearize_out_writes_the_named_file_with_its_provenance(tmp_path, capsys):
    out = tmp_path / "plant.npz"
    assert main(["linearize", "portal_frame", "--at", "6", "--modes", "4", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"wrote {out}" in text
    with np.load(out, allow_pickle=False) as z:
        info = json.loads(str(z["info"]))
        assert z["A"].shape[0] == z["A"].shape[1] and float(z["s"]) == 6.0
    assert info["model"] == "portal_frame" and len(info["model_hash"]) == 64 and info["gantryctl"]
    assert [p.name for p in tmp_path.iterdir()] == ["plant.npz"]  # no temporary file left


def test_linearize_default_crane_on_the_1m_bar_is_refused(capsys):
    rc, err = _cli(capsys, "linearize", "ss_beam", "--at", "0.5")
    assert rc == 2 and "too heavy" in err and "288.4 mm" in err and "1/100" in err and "ss_beam.toml" in err


def test_linearize_sag_message_gives_the_weight_the_frame_takes(capsys):
    """m_T = 50 kg + m_p = 2 kg on the bar: P L^3 / (48 E I) = 510 N / 42 525 N/m = 12.0 mm > 10 mm."""
    import re

    rc, err = _cli(capsys, "linearize", "ss_beam", "--at", "0.5", "--mp", "2")
    assert rc == 2 and "too heavy" in err and "12" in err
    kg = float(re.search(r"m_T \+ m_p <= ([0-9.]+) kg", err).group(1))
    assert kg == pytest.approx(0.01 * 42525.0 / 9.81, rel=0.01)  # 43.3 kg: sag = span / 100


def test_case3_crane_too_heavy_for_a_scaled_frame_is_refused(tmp_path, capsys):
    f = _write(tmp_path, "soft.toml", _sub(_text("case3_bangbang"), "m_p = 1200.0", "m_p = 120000.0"))
    rc, err = _cli(capsys, "simulate", f, "--t-end", "0.1")
    assert rc == 2 and "soft.toml" in err and "too heavy" in err and "1/100" in err


# ----------------------------------------------------------------------------------------
# more inputs that used to escape as tracebacks
# ----------------------------------------------------------------------------------------
BAD_SCENARIO_EDITS = [
    ("case2_beam", "damping = 0.0 ", 'damping = "x" ', "scenario.damping"),
    ("case2_beam", "damping = 0.0 ", "damping = 1.5 ", "scenario.damping"),
    ("case2_beam", "mass = 10.0 ", "mass = [] ", "scenario.mass"),
    ("case2_beam", "mass = 10.0 ", 'mass = "10" ', "scenario.mass"),
    ("case2_beam", 'loads = ["force", "mass"]', "loads = []", "scenario.loads"),
    ("case2_beam", "[scenario.trajectory]", "nodes = 5\n[scenario.trajectory]", "scenario.nodes"),
    ("case1_flexibility", 'flexibility = ["rigid", "cable", "frame", "full"]', "flexibility = 3",
     "scenario.flexibility"),
    ("case1_flexibility", 'flexibility = ["rigid", "cable", "frame", "full"]', 'flexibility = ["stiff"]',
     "scenario.flexibility"),
    ("case1_flexibility", "[scenario.crane]", "nodes = 3\n[scenario.crane]", "scenario.nodes"),
    ("case1_flexibility", "theta0_deg = 5.0", "theta0_deg = 95.0", "theta0"),
    ("case1_flexibility", 'delta0 = "static"', "delta0 = -0.01", "scenario.initial.delta0"),
    ("case1_payload_mass", "values = [", 'values = ["heavy", ', "scenario.sweep.values"),
    ("case3_bangbang", "duration = 13.0 ", "duration = -13.0 ", "scenario.drive.duration"),
    ("msd_pendulum", "theta0_deg", "theta0_deg = \"x\"\nold_theta0_deg", "scenario"),
]


@pytest.mark.parametrize("name,old,new,field", BAD_SCENARIO_EDITS, ids=[f"{e[0]}:{e[3]}" for e in BAD_SCENARIO_EDITS])
def test_bad_scenario_values_exit_2_naming_the_field(tmp_path, capsys, name, old, new, field):
    text = _text(name)
    if old not in text:
        pytest.fail(f"{name}.toml no longer contains {old!r}: update the test")
    f = _write(tmp_path, "bad.toml", text.replace(old, new, 1))
    rc, err = _cli(capsys, "simulate", f, "--t-end", "0.05")
    assert rc == 2, err
    assert field in err and "bad.toml" in err


def test_an_internal_error_is_one_line_and_exit_1(capsys, monkeypatch):
    import gantryctl.commands.modal as modal

    def boom(args):
        raise ZeroDivisionError("x")

    monkeypatch.setattr(modal, "run", boom)
    rc, err = _cli(capsys, "modal", "thesis_frame")
    assert rc == 1 and "internal error: ZeroDivisionError" in err and "--debug" in err


def test_debug_shows_the_traceback(tmp_path, capsys):
    rc = main(["modal", str(tmp_path), "--debug"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" in err and "is a directory" in err


def test_errors_keep_their_parts():
    e = GantryError("must be > 0", field="m_p", value=-1.0, expected="> 0 kg", source="f.toml")
    assert str(e) == "f.toml: m_p: must be > 0 (got -1.0; expected > 0 kg)"
    assert (e.message, e.field, e.value, e.expected) == ("must be > 0", "m_p", -1.0, "> 0 kg")
    s = SimulationError("x", field="state").with_source("g.toml")
    assert isinstance(s, SimulationError) and str(s) == "g.toml: state: x" and s.message == "x"


def test_every_shipped_model_passes_the_guards():
    from gantryctl.guards import check_frame_conditioning
    from gantryctl.io import load_model, shipped_models

    ratios = {p.stem: check_frame_conditioning(load_model(p).frame) for p in shipped_models("frame")}
    assert min(ratios.values()) > 1.0  # far above SLENDERNESS_MIN = 0.05
    assert ratios["ss_beam"] == pytest.approx(0.05 / np.sqrt(4.21875e-9 / 2.25e-4), rel=1e-12)


def test_no_stray_files_after_refused_runs(tmp_path, capsys):
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["simulate", "case1_flexibility", "--t-end", "1e7", "--out", "r.npz"]) == 2
    finally:
        os.chdir(cwd)
    capsys.readouterr()
    assert list(tmp_path.iterdir()) == []


# -- one helper for "a finite real number" (errors.check_finite) ----------------------------
BAD_NUMBERS = [(float("nan"), "must be finite"), (float("inf"), "must be finite"), (-np.inf, "must be finite"),
               ("1.5", "must be a number"), ([1.0], "must be a number"), (np.array([2.0]), "must be a number"),
               (True, "must be a number"), (1 + 0j, "must be a number"), ((1.0, 2.0), "must be a number")]


@pytest.mark.parametrize("value,words", BAD_NUMBERS, ids=lambda v: repr(v)[:12])
def test_check_finite_names_field_value_and_range(value, words):
    from gantryctl.errors import check_finite

    with pytest.raises(GantryError) as ei:
        check_finite("target", value, unit="m")
    e = ei.value
    assert (e.field, e.message, e.expected) == ("target", words, "a finite number [m]")
    assert e.value is value and str(e).startswith(f"target: {words} (got {value!r}; expected a finite number [m])")


def test_check_finite_accepts_real_scalars_and_returns_floats():
    from gantryctl.errors import check_finite, check_nonnegative, check_positive

    for v in (3, -2.5, np.float32(0.25), np.int64(-7), np.array(1.5), 0.0):
        out = check_finite("x", v)
        assert type(out) is float and out == float(v)
    with pytest.raises(GantryError, match=r"x: must be a number \(expected a finite number\)"):
        check_finite("x", None)  # GantryError shows no value for None
    with pytest.raises(GantryError, match=r"x: must be finite \(got nan; expected a finite number\)"):
        check_finite("x", float("nan"))
    # the sign checks share the type rules and keep their messages
    with pytest.raises(GantryError, match=r"must be a number \(got '2'; expected > 0 s\)"):
        check_positive("dt", "2", unit="s")
    with pytest.raises(GantryError, match=r"must be finite and >= 0 \(got -1.0; expected >= 0\)"):
        check_nonnegative("c", -1.0)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "0.5", [0.5]], ids=repr)
def test_the_three_finite_number_checks_use_the_helper(value, frame):
    """FECrane.initial_state's u0, LinearMPC.set_target, NonlinearMPC.set_target and
    the simulators' noise check (check_nonnegative): the same message, naming field and value."""
    from gantryctl.controllers.mpc import LinearMPC, NonlinearMPC
    from gantryctl.linearize import linearize, load_crane_params
    from gantryctl.params import Initial
    from gantryctl.reduce import ReducedPlant
    from gantryctl.errors import check_nonnegative
    from gantryctl.simulators import FECrane

    crane = load_crane_params(variant="chapter6")
    plant = ReducedPlant(None, crane, planar=True, rigid_cable=True, trolley="acceleration")
    lin = LinearMPC(linearize(plant, 0.0), 0.1, 1.0, target=1.0)
    nl = NonlinearMPC(plant, 0.2, 0.4, target=1.0)
    fe = FECrane(frame, load_crane_params(), 0.005, flexibility="full")
    words = "must be finite" if isinstance(value, float) else "must be a number"
    for call, field in ((lambda: lin.set_target(value), "target"), (lambda: nl.set_target(value), "target"),
                        (lambda: fe.initial_state(Initial(x_T=6.0), u0=value), "u0")):
        with pytest.raises(GantryError) as ei:
            call()
        assert ei.value.field == field and ei.value.message == words and ei.value.value is value
    assert lin.target == 1.0 and nl.target == 1.0  # a refused target leaves the controller as it was
    with pytest.raises(GantryError) as ei:
        check_nonnegative("noise.x_T", value)
    assert ei.value.field == "noise.x_T" and ei.value.expected == ">= 0"
