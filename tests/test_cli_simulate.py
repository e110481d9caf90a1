"""`gantryctl simulate` on case I/III scenarios; every shipped scenario file parses."""

import json
import subprocess
import sys

import numpy as np
import pytest

from gantryctl.errors import GantryError
from gantryctl.io import shipped_models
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
    assert data["run3_crane"].shape == (1601, 8) and str(data["run0_label"]) == "rigid"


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
