"""`gantryctl simulate` on case I/III scenarios; every shipped scenario file parses."""

import json
import subprocess
import sys

import numpy as np
import pytest

from gantryctl.errors import GantryError
from gantryctl.io import shipped_models
from gantryctl.result import SimulationResult
from gantryctl.simulate import load_crane_scenario, load_msd_scenario, load_scenario, scenario_case


def cli(*argv):
    p = subprocess.run([sys.executable, "-m", "gantryctl.cli", *argv], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


@pytest.mark.parametrize("path", shipped_models("scenario"), ids=lambda p: p.stem)
def test_every_shipped_scenario_parses(path):
    case = scenario_case(path)
    if case in ("I", "III"):
        scn = load_crane_scenario(path)
        assert len(scn.specs) >= 1 and all(s.kwargs["t_end"] > 0 for s in scn.specs)
    elif case == "MSD":
        name, _, sys_, kw = load_msd_scenario(path)
        assert sys_.frequencies_hz[1] == pytest.approx(5.084, abs=1e-3) and kw["t_end"] > 0
    else:
        scn = load_scenario(path)
        assert len(scn.runs) >= 1


def test_case_one_from_the_cli_json(tmp_path):
    out = tmp_path / "c1.npz"
    code, stdout, err = cli("simulate", "case1_flexibility", "--json", "--t-end", "8", "--no-progress",
                            "--out", str(out))
    assert code == 0, err
    res = json.loads(stdout)
    runs = {r["label"]: r for r in res["runs"]}
    assert set(runs) == {"rigid", "cable", "frame", "full"}
    # 8 s window: the sub-bin peak still orders the models (thesis Table 5.5)
    f = {k: v["f_theta_hz"] for k, v in runs.items()}
    assert f["full"] < f["cable"] < f["rigid"] and f["frame"] < f["rigid"]
    assert runs["full"]["daf_cp_uy"] > 1.0 and runs["rigid"]["max_abs_cp_uy_m"] == 0.0
    data = np.load(out)
    assert list(data["labels"]) == ["rigid", "cable", "frame", "full"]
    full = SimulationResult.load(out, prefix="full/")
    assert full.states.shape == (8, 1601) and full["cp_y"].shape == (1601,)
    assert SimulationResult.load(out, prefix="rigid/").state_names == ("x_T", "theta", "phi", "x_T_dot",
                                                                       "theta_dot", "phi_dot")


def test_case_three_table_output():
    code, stdout, err = cli("simulate", "case3_bangbang", "--t-end", "3", "--no-progress", "--only", "distance=3.0")
    assert code == 0, err
    assert "case3_bangbang" in stdout and "distance=3.0" in stdout and "distance=6.0" not in stdout


def test_bad_crane_scenario_names_file_and_field(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[scenario]\ncase = "I"\nframe = "thesis_frame"\nt_end = 1.0\n'
                 '[scenario.crane]\nm_T = 50.0\nm_p = -3.0\nl_p = 1.0\nk = 2.5e5\n')
    code, _, err = cli("simulate", str(f))
    assert code == 2 and "Traceback" not in err
    assert "bad.toml" in err and "scenario.crane.m_p" in err and "> 0" in err
    f.write_text('[scenario]\ncase = "III"\nframe = "thesis_frame"\nt_end = 1.0\nwobble = 1\n'
                 '[scenario.crane]\nm_T = 50.0\nm_p = 3.0\nl_p = 1.0\nk = 2.5e5\n')
    with pytest.raises(GantryError, match="scenario.wobble"):
        load_crane_scenario(f)


def test_msd_scenario_from_the_cli():
    code, stdout, err = cli("simulate", "msd_pendulum", "--json", "--t-end", "20")
    assert code == 0, err
    r = json.loads(stdout)
    # 20-s window, sub-bin FFT: theta at sqrt(g/l)/2pi; y after the 5 Hz transient at 2x that
    assert r["f_theta_hz"] == pytest.approx(r["pendulum_hz_analytic"], rel=1e-3)
    assert r["f_y_hz"] == pytest.approx(2 * r["pendulum_hz_analytic"], rel=2e-3)


def _main(*argv):
    from gantryctl.cli import main

    return main(list(argv))


@pytest.mark.parametrize("path", shipped_models("scenario"), ids=lambda p: p.stem)
def test_every_shipped_scenario_runs_from_the_cli(path, capsys):
    """Every shipped scenario exits 0 (a short window: the physics is in the other tests)."""
    assert _main("simulate", str(path), "--t-end", "0.2", "--no-progress", "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] if "runs" in out else out["max_abs_theta_deg"] >= 0


def test_case3_bangbang_12m_run_is_truncated_not_lost(capsys):
    """The 12 m bang-bang run reaches the beam end at ~12.5 s: it is reported truncated, the
    two finished runs and the truncated one are all kept, exit 0 (it exited 2 before)."""
    assert _main("simulate", "case3_bangbang", "--no-progress", "--json") == 0
    runs = {r["label"]: r for r in json.loads(capsys.readouterr().out)["runs"]}
    assert not runs["distance=3.0"]["truncated"] and runs["distance=3.0"]["t_end_s"] == pytest.approx(40.0)
    assert runs["distance=12.0"]["truncated"] and 11.0 < runs["distance=12.0"]["t_end_s"] < 14.0
    # Table 5.3's initial out-of-plane swing now drives the lateral response (Figs. 5.64-5.66)
    assert runs["distance=6.0"]["max_abs_cp_uz_m"] > 1e-4


def test_bad_output_paths_fail_before_the_run(tmp_path, capsys):
    assert _main("simulate", "case1_flexibility", "--out", str(tmp_path / "missing" / "r.npz")) == 2
    assert "directory does not exist" in capsys.readouterr().err
    assert _main("simulate", "case1_flexibility", "--plot", str(tmp_path / "fig.xyz")) == 2
    assert "--plot" in capsys.readouterr().err
    assert _main("simulate", "case2_beam", "--plot", str(tmp_path / "fig.png")) == 2
    assert "case I or III" in capsys.readouterr().err
    assert _main("simulate", "case1_flexibility", "--dt", "0") == 2
