"""Parameter sweeps: the table is right (closed-form swing frequencies), the same from local
processes and a Dask LocalCluster, resumable after a kill, failing runs recorded, bad input
refused before any work.
"""

import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gantryctl.cli import main as cli_main
from gantryctl.errors import GantryError
from gantryctl.sweep import build_table, load_sweep, parquet_available, parse_sweep, read_records, run_sweep

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"


def _data(name):
    return tomllib.loads((SWEEPS / f"{name}.toml").read_text())


def _sweep(name, base=None, grid=None, random=None, **sweep_keys):
    """A shipped sweep file with changes (``base`` merged into ``[base]``)."""
    d = _data(name)
    for k, v in (base or {}).items():
        if isinstance(v, dict):
            d["base"].setdefault(k, {}).update(v)
        else:
            d["base"][k] = v
    if grid is not None:
        d["sweep"]["grid"] = grid
    if random is not None:
        d["sweep"]["random"] = random
    d["sweep"].update(sweep_keys)
    return parse_sweep(d, source=f"{name}.toml", folder=SWEEPS)


def _free_swing(base=None, **kw):
    # 0.1 deg: the coupled pendulum's amplitude dependence (1.8e-3 at 1 deg for m_p = 24 m_T,
    # quadratic in the amplitude) falls to 2e-5, below the frequency estimate's resolution
    return _sweep("free_swing_payload_cable", base={"initial": {"theta0_deg": 0.1}, **(base or {})}, **kw)


@pytest.fixture(scope="module")
def local_and_dask(tmp_path_factory):
    """The 24-run m_p x l_p sweep on 2 local processes and on a 2-worker Dask LocalCluster."""
    from dask.distributed import Client, LocalCluster

    sw = _free_swing()
    d_local, d_dask = tmp_path_factory.mktemp("local"), tmp_path_factory.mktemp("dask")
    local = run_sweep(sw, d_local, workers=2, progress=False)
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        dask = run_sweep(sw, d_dask, dask=cluster.scheduler_address, progress=False)
    finally:
        cluster.close()
    return sw, local, dask


def test_local_and_dask_give_identical_tables(local_and_dask):
    sw, local, dask = local_and_dask
    assert len(sw.runs) == 24 and sw.keys == ("crane.m_p", "crane.l_p")
    assert (local.executor, local.workers, local.executed) == ("processes", 2, 24)
    assert (dask.executor, dask.workers, dask.executed) == ("dask", 2, 24)
    assert local.files["csv"].read_bytes() == dask.files["csv"].read_bytes()
    pd.testing.assert_frame_equal(local.table, dask.table)
    assert (local.table["status"] == "ok").all() and local.failed == 0 and local.missing == 0
    # the runs really happened in other processes
    pids = {r["pid"] for r in read_records(dask.out).values()}
    assert os.getpid() not in pids and len(pids) == 2



def test_forked_and_spawned_workers_give_identical_tables(tmp_path, monkeypatch):
    """Forked workers (after a first run in this process) and spawned ones: same table."""
    sw = _free_swing(base={"t_end": 2.0}, grid={"crane.m_p": [100.0, 400.0], "crane.l_p": [1.0, 2.0, 3.0]})
    forked = run_sweep(sw, tmp_path / "fork", workers=2, progress=False, plots=False)
    monkeypatch.setenv("GANTRYCTL_SWEEP_START", "spawn")
    spawned = run_sweep(sw, tmp_path / "spawn", workers=2, progress=False, plots=False)
    assert forked.executed == spawned.executed == 6
    assert forked.files["csv"].read_bytes() == spawned.files["csv"].read_bytes()
    pf = [r["pid"] for r in read_records(forked.out).values()]
    ps = [r["pid"] for r in read_records(spawned.out).values()]
    assert pf.count(os.getpid()) == 1 and len(set(pf)) >= 2  # the warm-up run here, the rest in workers
    assert os.getpid() not in ps
    monkeypatch.setenv("GANTRYCTL_SWEEP_START", "vfork")
    with pytest.raises(GantryError, match="GANTRYCTL_SWEEP_START"):
        run_sweep(sw, tmp_path / "bad", workers=2, progress=False, plots=False)


def test_records_carry_wall_and_cpu_time_of_each_run(local_and_dask):
    for res in local_and_dask[1:]:
        assert len(res.run_seconds) == len(res.run_cpu_seconds) == 24
        # the worker thread's CPU time of a run is positive and cannot exceed its wall time
        assert all(0.0 < c <= w + 1e-3 for w, c in zip(res.run_seconds, res.run_cpu_seconds))


def test_local_cluster_workers_are_set_up_for_runs():
    """``dask="local"`` starts its workers without Dask's profiler, without the fixed
    MALLOC_TRIM_THRESHOLD_ and with slow monitors (the per-run gap of docs/sweeps.md), and
    leaves the caller's environment as it was."""
    from gantryctl.sweep import LOCAL_CLUSTER_CONFIG, _dask_client

    before = dict(os.environ)
    client, cluster = _dask_client("local", 1, 5.0)
    # the nanny's pre-spawn variables do not stay behind in this process's environment
    assert dict(os.environ) == before
    try:
        (got,) = client.run(lambda: (__import__("dask").config.get("distributed.worker.profile.enabled"),
                                     __import__("dask").config.get("distributed.admin.tick.interval"),
                                     __import__("os").environ.get("MALLOC_TRIM_THRESHOLD_"),
                                     __import__("os").environ.get("OPENBLAS_NUM_THREADS"))).values()
    finally:
        client.close()
        cluster.close()
    assert got == (False, LOCAL_CLUSTER_CONFIG["distributed.admin.tick.interval"],
                   os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OPENBLAS_NUM_THREADS", "1"))

def test_table_rows_follow_the_grid_and_the_closed_form(local_and_dask):
    """Each row is the run of its (m_p, l_p): the free trolley's swing frequency is
    sqrt(g / l_p (1 + m_p / m_T)) / 2 pi (m_T = 50 kg, g = 9.81) to 3e-4 (observed < 1.2e-4),
    and the trolley's speed peaks at m_p l_p theta0 omega / (m_T + m_p) (momentum)."""
    _, local, _ = local_and_dask
    t = local.table
    mp_grid = [50.0, 100.0, 200.0, 400.0, 800.0, 1200.0]
    l_grid = [0.5, 1.0, 1.5, 2.0]
    assert t["crane.m_p"].tolist() == [m for m in mp_grid for _ in l_grid]
    assert t["crane.l_p"].tolist() == pytest.approx(l_grid * 6, abs=1e-15)
    m_T, g = 50.0, 9.81
    f = np.sqrt(g / t["crane.l_p"] * (1 + t["crane.m_p"] / m_T)) / (2 * math.pi)
    rel = np.abs(t["f_theta_hz"] - f) / f
    assert rel.max() < 3e-4, rel.max()
    assert f.min() == pytest.approx(0.4985, abs=1e-4) and f.max() == pytest.approx(3.5248, abs=1e-4)
    th0 = math.radians(0.1)
    v_peak = t["crane.m_p"] * t["crane.l_p"] * th0 * 2 * math.pi * f / (m_T + t["crane.m_p"])
    assert np.max(np.abs(t["peak_speed_ms"] / v_peak - 1)) < 0.02
    assert (t["peak_force_N"] < 1e-9).all() and t["peak_swing_deg"].to_numpy() == pytest.approx(0.1, rel=1e-9)


def test_outputs_plots_and_parquet(local_and_dask):
    _, local, _ = local_and_dask
    names = sorted(p.name for p in local.files["plots"])
    assert names == ["f_theta_hz__crane.l_p.png", "f_theta_hz__crane.m_p.png", "peak_speed_ms__crane.l_p.png",
                     "peak_speed_ms__crane.m_p.png"]
    for p in local.files["plots"]:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (local.files["parquet"] is None) == (not parquet_available())
    back = pd.read_csv(local.files["csv"])
    assert back["f_theta_hz"].to_numpy() == pytest.approx(local.table["f_theta_hz"].to_numpy(), rel=0, abs=0)


def test_limit_then_resume_runs_only_the_missing(tmp_path):
    sw = _free_swing(base={"t_end": 2.0})
    first = run_sweep(sw, tmp_path, workers=1, limit=10, progress=False, plots=False)
    assert (first.executed, first.skipped, first.missing, len(first.table)) == (10, 0, 14, 10)
    assert len(list((tmp_path / "runs").glob("*.json"))) == 10
    second = run_sweep(sw, tmp_path, workers=1, progress=False, plots=False)
    assert (second.executed, second.skipped, second.missing, len(second.table)) == (14, 10, 0, 24)
    assert run_sweep(sw, tmp_path, workers=1, progress=False, plots=False).executed == 0
    # lose three run files (and damage a fourth): exactly those four run again
    files = sorted((tmp_path / "runs").glob("*.json"))
    for f in files[:3]:
        f.unlink()
    files[3].write_text('{"format": "gantryctl-sweep-run/1", "key"')
    again = run_sweep(sw, tmp_path, workers=1, progress=False, plots=False)
    assert (again.executed, again.skipped) == (4, 20)
    pd.testing.assert_frame_equal(again.table, second.table)


def test_killed_sweep_resumes_where_it_stopped(tmp_path):
    """A sweep process killed (SIGKILL) after some runs: the re-run does exactly the rest."""
    f = tmp_path / "s.toml"
    f.write_text((SWEEPS / "free_swing_payload_cable.toml").read_text())  # ~0.1 s per run
    out = tmp_path / "out"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "gantryctl.cli", "sweep", str(f), "-o", str(out), "--workers",
                             "1", "--no-plots"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 45.0
        while len(list((out / "runs").glob("*.json"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = len(list((out / "runs").glob("*.json")))
    assert 3 <= done < 24
    res = run_sweep(load_sweep(f), out, workers=1, progress=False, plots=False)
    assert (res.executed, res.skipped, len(res.table)) == (24 - done, done, 24)
    assert not [p for p in (out / "runs").iterdir() if not p.name.endswith(".json")]  # no temporaries left


def test_failing_run_is_recorded_and_the_others_kept(tmp_path):
    """dt = 0.8 s is beyond RK4's limit 2.78 / omega = 0.51 s of this crane: that run fails."""
    sw = _free_swing(grid={"dt": [0.005, 0.8], "crane.m_p": [100.0]}, base={"t_end": 3.0})
    res = run_sweep(sw, tmp_path, workers=1, progress=False, plots=False)
    t = res.table
    assert res.failed == 1 and t["status"].tolist() == ["ok", "error"]
    assert "time step too large" in t["error"][1] and "dt" in t["error"][1]
    assert t["f_theta_hz"][0] == pytest.approx(math.sqrt(9.81 * 3) / (2 * math.pi), rel=2e-3)
    assert math.isnan(t["f_theta_hz"][1])
    assert run_sweep(sw, tmp_path, workers=1, progress=False, plots=False).executed == 0
    retry = run_sweep(sw, tmp_path, workers=1, progress=False, plots=False, retry_failed=True)
    assert retry.executed == 1 and retry.failed == 1


def test_random_sampling_is_seeded_and_in_range():
    rnd = {"n": 5, "seed": 3, "crane.k": {"loguniform": [1e5, 1e6]}, "controller.Kp": {"uniform": [150.0, 600.0]}}
    a = _sweep("pd_transfer_reduced", random=rnd)
    b = _sweep("pd_transfer_reduced", random=rnd)
    c = _sweep("pd_transfer_reduced", random={**rnd, "seed": 4})
    assert len(a.runs) == 3 * 5 and [r.key for r in a.runs] == [r.key for r in b.runs]
    assert [r.key for r in a.runs] != [r.key for r in c.runs]
    k = np.array([r.params["crane.k"] for r in a.runs[:5]])
    assert np.all((k >= 1e5) & (k <= 1e6))
    rng = np.random.default_rng(3)
    assert k == pytest.approx(np.exp(rng.uniform(math.log(1e5), math.log(1e6), 5)), rel=1e-15)
    # every grid point (m_p) is combined with the same five samples
    assert [r.params["crane.k"] for r in a.runs[5:10]] == k.tolist()
    assert [r.params["crane.m_p"] for r in a.runs] == [100.0] * 5 + [200.0] * 5 + [400.0] * 5


def test_reduced_pd_transfer_and_scenario_kinds(tmp_path):
    """A PD transfer on the 3-mode reduced frame saturates its drive (200 N) and bends c_p
    (vertical mode in the basis); a case I scenario swings at sqrt(g / l_p) / 2 pi (held
    trolley, 5 deg: the amplitude shift theta0^2 / 16 = 4.8e-4) whatever the payload."""
    red = _sweep("pd_transfer_reduced", grid={"crane.m_p": [200.0]}, random={}, base={"t_end": 3.0})
    r = run_sweep(red, tmp_path / "red", workers=1, progress=False, plots=False).table
    assert r["status"].tolist() == ["ok"]
    assert r["peak_force_N"][0] == pytest.approx(200.0, rel=1e-12)
    assert 1e-5 < r["peak_cp_y_m"][0] < 1e-2
    assert 2.0 < r["x_T_final_m"][0] < 8.0
    d = _data("case1_payload_cable")
    d["base"]["t_end"] = 6.0
    sc = parse_sweep(d, source="case1_payload_cable.toml", folder=SWEEPS)
    t = run_sweep(sc, tmp_path / "sc", workers=1, progress=False, plots=False).table
    f = np.sqrt(9.81 / t["crane.l_p"]) / (2 * math.pi)
    assert t["crane.m_p"].tolist() == [700.0, 700.0, 1200.0, 1200.0]
    assert np.max(np.abs(t["f_theta_hz"] / f - 1)) < 2e-3
    assert t["f_theta_hz"][0] == t["f_theta_hz"][2]  # the rigid held pendulum ignores m_p


@pytest.mark.parametrize("grid,random,match", [
    ({"crane.mp": [1.0]}, None, r"crane\.mp.*did you mean 'crane\.m_p'.*crane\.l_p"),
    ({"crane.m_p": []}, None, "empty value list"),
    ({"crane.m_p": [100.0, 100.0]}, None, "repeated values"),
    ({"crane.l_p": {"linspace": [1.0, 2.0, 0]}}, None, "positive integer"),
    ({"crane.l_p": {"linspace": [1.0, 1.0, 3]}}, None, "empty range"),
    ({"crane.l_p": {"range": [1.0, 2.0]}}, None, "linspace"),
    ({"crane.m_p": [-100.0, 100.0]}, None, r"run 0 \(crane\.m_p = -100\.0.*m_p.*> 0"),
    ({"crane.l_p": {"linspace": [0.0, 2.0, 3]}}, None, r"l_p.*> 0"),
    ({}, {"n": 4, "seed": 1, "crane.k": {"uniform": [2.0, 1.0]}}, "empty range"),
    ({}, {"n": 4, "seed": 1, "crane.k": {"loguniform": [0.0, 1.0]}}, "log-uniform range must be positive"),
    ({}, {"n": 4, "crane.k": {"uniform": [1.0, 2.0]}}, "needs a seed"),
    ({}, {"n": 0, "seed": 1, "crane.k": {"uniform": [1.0, 2.0]}}, "positive integer"),
    ({}, None, "nothing to sweep"),
])
def test_bad_sweep_definitions(grid, random, match):
    with pytest.raises(GantryError, match=match):
        _free_swing(grid=grid, random=random if random is not None else {})


def test_bad_files_kinds_and_destinations(tmp_path):
    with pytest.raises(GantryError, match="unknown run kind"):
        _free_swing(kind="nope")
    with pytest.raises(GantryError, match="sweep file not found"):
        load_sweep(tmp_path / "missing.toml")
    with pytest.raises(GantryError, match="unknown key"):
        _sweep("free_swing_payload_cable", base={"crane": {"mass": 1.0}})
    d = _data("case1_payload_cable")
    d["sweep"]["grid"] = {"crane.lp": [1.0]}
    with pytest.raises(GantryError, match="did you mean 'crane.l_p'"):
        parse_sweep(d, folder=SWEEPS)
    # an output directory that cannot be created: refused before any run
    blocker = tmp_path / "file"
    blocker.write_text("x")
    sw = _free_swing(base={"t_end": 1.0})
    t0 = time.perf_counter()
    with pytest.raises(GantryError, match="out.*not writable"):
        run_sweep(sw, blocker / "out", workers=1, progress=False)
    with pytest.raises(GantryError, match="output path is a file"):
        run_sweep(sw, blocker, workers=1, progress=False)
    assert time.perf_counter() - t0 < 1.0
    # an unreachable scheduler: said so within 10 s, nothing run
    t0 = time.perf_counter()
    with pytest.raises(GantryError, match="cannot reach the Dask scheduler"):
        run_sweep(sw, tmp_path / "d", dask="tcp://127.0.0.1:9", dask_timeout=2.0, progress=False)
    assert time.perf_counter() - t0 < 10.0
    assert not list((tmp_path / "d" / "runs").glob("*.json"))


def test_cli(tmp_path, capsys):
    f = tmp_path / "s.toml"
    text = (SWEEPS / "free_swing_payload_cable.toml").read_text().replace("t_end = 8.0", "t_end = 2.0")
    f.write_text(text.replace("[50.0, 100.0, 200.0, 400.0, 800.0, 1200.0]", "[100.0]"))
    assert cli_main(["sweep", str(f), "-o", str(tmp_path / "o"), "--workers", "1", "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "4 run(s) of kind 'transfer' over crane.m_p, crane.l_p; executed 4" in out
    assert ("Parquet not written" in out) == (not parquet_available())
    assert cli_main(["sweep", str(f), "-o", str(tmp_path / "o"), "--workers", "1", "--no-plots"]) == 0
    assert "executed 0" in capsys.readouterr().out
    assert cli_main(["sweep", str(f), "--list-keys"]) == 0
    keys = capsys.readouterr().out.split()
    assert {"crane.m_p", "crane.l_p", "initial.theta0_deg", "dt", "controller.Kp"} <= set(keys)
    t0 = time.perf_counter()
    assert cli_main(["sweep", str(f), "-o", str(tmp_path / "p"), "--dask", "tcp://127.0.0.1:9",
                     "--dask-timeout", "2"]) == 2
    assert time.perf_counter() - t0 < 10.0
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
    assert cli_main(["sweep", str(f), "-o", str(tmp_path / "q"), "--workers", "0"]) == 2


def test_table_is_rebuilt_from_the_run_files_in_plan_order(tmp_path):
    sw = _free_swing(base={"t_end": 1.0}, grid={"crane.m_p": [100.0, 200.0, 300.0]})
    run_sweep(sw, tmp_path, workers=1, progress=False, plots=False)
    recs = read_records(tmp_path)
    assert len(recs) == 3
    t = build_table(sw, dict(reversed(list(recs.items()))))
    assert t["run"].tolist() == [0, 1, 2] and t["crane.m_p"].tolist() == [100.0, 200.0, 300.0]
    assert list(t.columns[:5]) == ["run", "key", "crane.m_p", "status", "error"]
    # another base: other keys, nothing reused
    sw2 = _free_swing(base={"t_end": 1.0, "crane": {"m_T": 60.0}}, grid={"crane.m_p": [100.0, 200.0, 300.0]})
    assert not {r.key for r in sw2.runs} & set(recs)
