"""Sweep executors: per-run cost on Dask vs local processes, scheduling overhead, 2 workers vs 1.

The sweep is ``sweeps/pd_transfer_reduced.toml`` (PD transfer 2 -> 8 m on the 3-mode
reduced thesis frame) with its runs made cheaper (6 s at dt = 0.01 s, 50 ms sample time)
and its plan widened: 4 payload masses on the grid times ``n / 4`` seeded random PD gains.
Four measurements, reported as harness rows:

0. **One run in a loop** in a 1-worker executor of each kind (local process, LocalCluster
   as gantryctl starts it, LocalCluster with Dask's defaults; alternated): wall and CPU
   time, system time and minor page faults per run, and the CPU of the worker's other
   threads (its event loop) per second; what a run costs where, and why.
1. **Per-run compute, Dask vs local** (alternated). A 2-process ``ProcessPoolExecutor``
   (spawn), a 2-worker Dask ``LocalCluster`` as ``gantryctl sweep --dask local`` starts it
   (:data:`gantryctl.sweep.LOCAL_CLUSTER_CONFIG`) and one with Dask's default settings
   stay up side by side, warmed up, and get the same blocks of runs in turn (the order
   rotates block by block), so a load change from another process hits every side. Each
   run is timed inside the worker (:func:`gantryctl.sweep.execute_run`: wall ``seconds``
   and the worker thread's ``cpu_seconds``); runs are paired by run key. The CPU time is
   what is left when other processes share the cores.
2. **Scheduling overhead per task**: the round trip of a no-op task (one in flight; both
   executors up side by side, round trips alternated) and the cost per task of 400 no-op
   tasks submitted at once, on both executors; and, from the full sweeps of 3, wall time
   x workers / runs minus the compute time per run.
3. **2 workers vs 1**: the whole sweep (``n_runs``, 1000 by default) through
   :func:`gantryctl.sweep.run_sweep` on 2 local processes, on the 2-worker LocalCluster
   (start-up included) and serially in this process, in turn for 3 rounds, each into a
   fresh output directory; the speed-ups are the per-round ratios, and every table must
   agree with the first serial one (checked).

``python -m benchmarks --only sweep`` runs it through the harness (``--quick``: 40 runs
and shorter alternation); ``python -m benchmarks.sweep [N]`` runs it alone and prints
every figure as JSON.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from .run import Paired, paired_many, paired_times, register  # noqa: E402

SWEEP_FILE = Path(__file__).resolve().parent.parent / "sweeps" / "pd_transfer_reduced.toml"


def _sweep(n_runs, seed=None):
    from gantryctl.sweep import parse_sweep

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    data = tomllib.loads(SWEEP_FILE.read_text())
    data["sweep"]["grid"] = {"crane.m_p": [100.0, 200.0, 400.0, 800.0]}
    data["sweep"]["random"]["n"] = max(1, n_runs // 4)
    if seed is not None:
        data["sweep"]["random"]["seed"] = seed
    data["base"].update(t_end=6.0, dt=0.01)
    data["base"]["controller"]["sample_time"] = 0.05
    return parse_sweep(data, source=str(SWEEP_FILE), folder=SWEEP_FILE.parent)


def _jobs(sweep):
    from gantryctl.sweep import KINDS

    run = KINDS[sweep.kind].run
    return [{"kind": sweep.kind, "run": run, "index": r.index, "key": r.key, "params": r.params, "doc": r.doc}
            for r in sweep.runs]


class _Pool:
    """The local executor of :func:`gantryctl.sweep.run_sweep`: spawned processes."""

    name = "processes"

    def __init__(self, workers):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def map(self, fn, args):
        from concurrent.futures import as_completed

        return [f.result() for f in as_completed([self.pool.submit(fn, a) for a in args])]

    def close(self):
        self.pool.shutdown()


class _Dask:
    """A 2-worker LocalCluster: the one ``--dask local`` starts, or one with Dask's defaults."""

    def __init__(self, workers, defaults=False):
        from gantryctl.sweep import _dask_client

        self.name = "dask_defaults" if defaults else "dask"
        self.client, self.cluster = _dask_client("local", workers, 10.0, config={} if defaults else None)

    def map(self, fn, args):
        from dask.distributed import as_completed

        futs = [self.client.submit(fn, a, pure=False) for a in args]
        return [f.result() for f in as_completed(futs)]

    def close(self):
        self.client.close()
        self.cluster.close()


def per_run_alternated(n_blocks=8, block=8, workers=2, defaults=True):
    """Per-run compute of the same runs on each executor, blocks alternated.

    Parameters
    ----------
    n_blocks : int
        Blocks of runs; each executor gets every block, the order rotating.
    block : int
        Runs per block (all submitted at once: every worker busy).
    workers : int
        Processes / Dask workers per executor.
    defaults : bool
        Also a LocalCluster with Dask's default settings (the cost before the fix).

    Returns
    -------
    dict
        Per executor: ``seconds_median`` and ``cpu_median`` [s] of the runs; per Dask
        executor against ``processes``: ``seconds`` and ``cpu`` as :class:`Paired`
        (a = Dask, b = local, paired by run) and ``n``.
    """
    from gantryctl.sweep import execute_run

    jobs = _jobs(_sweep(4 * (n_blocks * block // 4 + 1), seed=29))
    warm, jobs = jobs[:2 * workers], jobs[2 * workers:2 * workers + n_blocks * block]
    sides = [_Pool(workers), _Dask(workers)] + ([_Dask(workers, defaults=True)] if defaults else [])
    recs = {s.name: {} for s in sides}
    try:
        for s in sides:  # each process builds its models, modal basis and loads its libraries once
            s.map(execute_run, warm)
        for b in range(n_blocks):
            chunk = jobs[b * block:(b + 1) * block]
            for s in sides[b % len(sides):] + sides[:b % len(sides)]:
                for r in s.map(execute_run, chunk):
                    recs[s.name][r["key"]] = r
    finally:
        for s in sides:
            s.close()
    out = {}
    loc = recs["processes"]
    for name, rs in recs.items():
        out[name] = {"seconds_median": statistics.median(r["seconds"] for r in rs.values()),
                     "cpu_median": statistics.median(r["cpu_seconds"] for r in rs.values()),
                     "failed": sum(r["status"] != "ok" for r in rs.values())}
        if name != "processes":
            keys = sorted(rs)
            out[name]["seconds"] = Paired([rs[k]["seconds"] for k in keys], [loc[k]["seconds"] for k in keys])
            out[name]["cpu"] = Paired([rs[k]["cpu_seconds"] for k in keys], [loc[k]["cpu_seconds"] for k in keys])
            out[name]["n"] = len(keys)
    return out


def _thread_stats():
    """CPU seconds of each thread of this process, by thread name (Linux /proc)."""
    import threading

    names = {t.native_id: t.name for t in threading.enumerate()}
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            f = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[names.get(int(tid), tid)] = (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    return out


def loop_in_worker(job, seconds=4.0):
    """Run ``job`` again and again for ``seconds`` in this worker; what each run cost.

    Returns
    -------
    dict
        ``runs``; per run: ``wall_s``, ``cpu_s`` (this thread), ``sys_s``, ``minflt``
        (minor page faults); ``other_threads_core`` (CPU of the process's other threads
        per second of wall time: the worker's event loop).
    """
    import resource
    import threading

    from gantryctl.sweep import execute_run

    execute_run(job)
    me = threading.current_thread().name
    th0, ru0 = _thread_stats(), resource.getrusage(resource.RUSAGE_THREAD)
    w0, c0, n = time.perf_counter(), time.thread_time(), 0
    while time.perf_counter() - w0 < seconds:
        execute_run(job)
        n += 1
    wall, cpu = time.perf_counter() - w0, time.thread_time() - c0
    th1, ru1 = _thread_stats(), resource.getrusage(resource.RUSAGE_THREAD)
    other = sum(v - th0.get(k, 0.0) for k, v in th1.items() if k != me)
    return {"runs": n, "wall_s": wall / n, "cpu_s": cpu / n, "sys_s": (ru1.ru_stime - ru0.ru_stime) / n,
            "minflt": (ru1.ru_minflt - ru0.ru_minflt) / n, "other_threads_core": other / wall}


def per_run_loop(repeats=3, seconds=4.0):
    """One worker of each executor runs the same run in a loop; executors alternated.

    The local process pool, the LocalCluster as gantryctl starts it and one with Dask's
    defaults, each with 1 worker, started afresh for every repetition (order rotating).

    Parameters
    ----------
    repeats : int
        Repetitions per executor.
    seconds : float
        Wall time of each loop [s].

    Returns
    -------
    dict
        Per executor: the list of :func:`loop_in_worker` results.
    """
    job = _jobs(_sweep(4))[0]
    makers = [lambda: _Pool(1), lambda: _Dask(1), lambda: _Dask(1, defaults=True)]
    out = {}
    for r in range(repeats):
        for make in makers[r % 3:] + makers[:r % 3]:
            s = make()
            try:
                res = s.map(_loop_args, [(job, seconds)])[0]
            finally:
                s.close()
            out.setdefault(s.name, []).append(res)
    return out


def _loop_args(a):
    return loop_in_worker(*a)


def scheduling_overhead(workers=2, n_latency=60, n_burst=400):
    """No-op tasks (``int``) on the local process pool and on the LocalCluster.

    Both executors stay up side by side; the round trips alternate (Dask, local, Dask,
    local, ...: :func:`paired_times`), then each runs the burst.

    Parameters
    ----------
    workers : int
        Processes / Dask workers.
    n_latency : int
        Round-trip pairs (one task in flight).
    n_burst : int
        No-op tasks submitted at once.

    Returns
    -------
    dict
        Per executor: ``round_trip_s`` (median), ``per_task_burst_s`` (wall / tasks) [s];
        ``round_trip``: :class:`Paired` (a = Dask, b = local).
    """
    sides = []
    try:
        sides.append(_Pool(workers))
        sides.append(_Dask(workers))
        for s in sides:
            s.map(int, range(4 * workers))  # workers up and connected
        pool, dask = sides
        pt = paired_times(lambda: dask.map(int, [1]), lambda: pool.map(int, [1]), n_latency, warmup=2)
        out = {"round_trip": pt}
        for s in sides:
            t0 = time.perf_counter()
            s.map(int, range(n_burst))
            out[s.name] = {"per_task_burst_s": (time.perf_counter() - t0) / n_burst}
    finally:
        for s in sides:
            s.close()
    out["dask"]["round_trip_s"], out["processes"]["round_trip_s"] = pt
    return out


def run(n_runs=1000, workers=2, rounds=3):
    """Time the whole sweep on the three executors (serial, processes, Dask), alternated.

    Each round runs the sweep on 2 local processes, on the 2-worker LocalCluster and
    serially in this process (:func:`paired_many`), each into a fresh output directory,
    after an untimed 4-run serial sweep (compiled code and caches built before round 1).

    Parameters
    ----------
    n_runs : int
        Runs in the sweep (a multiple of 4).
    workers : int
        Local processes and Dask workers.
    rounds : int
        Rounds (each executor runs the whole sweep once per round).

    Returns
    -------
    dict
        ``n_runs``, ``workers``, ``rounds``, and per executor (``serial``, ``processes``,
        ``dask``), medians over the rounds: ``wall_s`` [s], ``runs_per_s``,
        ``compute_per_run_s`` (mean in-worker wall time [s]), ``compute_median_s``,
        ``cpu_median_s`` (worker-thread CPU [s]), ``wall_per_run_s`` (wall time x workers
        / runs [s]), ``overhead_per_run_s`` (``wall_per_run_s - compute_per_run_s``),
        ``failed`` (the most in a round), ``load`` (1-min load average before the first
        and after the last round); ``paired``: per parallel executor a :class:`Paired`
        against serial (a = it, b = serial); ``speedup_processes`` and ``speedup_dask``
        (medians of the per-round ratios serial / it); ``tables_identical`` (every
        round's table against the first serial one, to 1e-6 relative) and
        ``tables_max_rel_diff``.
    """
    from gantryctl.sweep import run_sweep

    sweep = _sweep(n_runs)
    out = {"n_runs": len(sweep.runs), "workers": workers, "rounds": rounds}
    figs = {"serial": [], "processes": [], "dask": []}
    tables = {k: [] for k in figs}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        def side(name, kw):
            nw = 1 if name == "serial" else workers

            def go():
                t0 = time.perf_counter()
                res = run_sweep(sweep, Path(tmp) / f"{name}_{len(figs[name])}", progress=False, plots=False, **kw)
                wall = time.perf_counter() - t0
                n = max(res.executed, 1)
                compute = sum(res.run_seconds) / n
                figs[name].append({"wall_s": wall, "runs_per_s": res.executed / wall, "compute_per_run_s": compute,
                                   "compute_median_s": statistics.median(res.run_seconds),
                                   "cpu_median_s": statistics.median(res.run_cpu_seconds),
                                   "wall_per_run_s": wall * nw / n, "overhead_per_run_s": wall * nw / n - compute,
                                   "failed": res.failed})
                tables[name].append(res.table)
            return go

        # untimed: a 4-run serial sweep builds the compiled code and caches the first round would pay
        run_sweep(_sweep(4), Path(tmp) / "warm", progress=False, plots=False, workers=1)
        pt = paired_many({"processes": side("processes", {"workers": workers}),
                          "dask": side("dask", {"dask": "local", "workers": workers})},
                         side("serial", {"workers": 1}), rounds, warmup=0)
    for name, fs in figs.items():
        out[name] = {k: (max(f[k] for f in fs) if k == "failed" else statistics.median(f[k] for f in fs))
                     for k in fs[0]}
        out[name]["load"] = [load0, os.getloadavg()[0]]
    out["paired"] = pt
    out["speedup_processes"] = pt["processes"].speedup_median
    out["speedup_dask"] = pt["dask"].speedup_median
    ref = tables["serial"][0]
    others = [t for k in tables for t in tables[k]][1:]
    out["tables_identical"] = all(_same(ref, t) for t in others)
    out["tables_max_rel_diff"] = max((_rel_diff(ref, t) for t in others), default=0.0)
    return out


def _rel_diff(a, b):
    import numpy as np
    import pandas as pd

    worst = 0.0
    for c in a.columns:
        x, y = pd.to_numeric(a[c], errors="coerce").to_numpy(float), pd.to_numeric(b[c], errors="coerce").to_numpy(float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            worst = max(worst, float(np.max(np.abs(x[ok] - y[ok]) / np.maximum(np.abs(x[ok]), 1e-300))))
    return worst


def _same(a, b, rtol=1e-6):
    """Same rows, same non-numeric cells, numbers to ``rtol`` (each process computes its own
    modal basis, and ARPACK's random start vector makes bases differ at round-off)."""
    import pandas as pd

    if list(a.columns) != list(b.columns) or len(a) != len(b):
        return False
    for c in a.columns:
        x, y = pd.to_numeric(a[c], errors="coerce"), pd.to_numeric(b[c], errors="coerce")
        if x.isna().all():
            if not a[c].astype(str).equals(b[c].astype(str)):
                return False
        elif (x.isna() != y.isna()).any() or _rel_diff(a[[c]], b[[c]]) > rtol:
            return False
    return True


def measure(quick=False):
    """All three measurements: ``{"per_run": ..., "overhead": ..., "sweep": ...}``.

    Parameters
    ----------
    quick : bool
        40-run sweep, 4 blocks of 4 runs, fewer no-op tasks.

    Returns
    -------
    dict
    """
    loop = per_run_loop(repeats=1, seconds=2.0) if quick else per_run_loop()
    per_run = per_run_alternated(n_blocks=4, block=4) if quick else per_run_alternated(n_blocks=12, block=8)
    overhead = scheduling_overhead(n_latency=20, n_burst=100) if quick else scheduling_overhead()
    return {"loop": loop, "per_run": per_run, "overhead": overhead, "sweep": run(40 if quick else 1000)}


@register("sweep", "reduced-plant PD sweep: per-run cost Dask vs local (alternated), no-op task overhead, "
                   "1000 runs on 2 workers vs 1")
def sweep_executors(settings):
    """Rows: per-run compute Dask vs local, no-op overhead, whole sweeps against serial."""
    m = measure(settings.quick)
    rows = []
    lp = m["loop"]
    for name in ("dask", "dask_defaults"):
        p = Paired([x["wall_s"] for x in lp[name]], [x["wall_s"] for x in lp["processes"]])
        med = {k: statistics.median(x[k] for x in lp[name]) for k in ("cpu_s", "sys_s", "minflt", "other_threads_core")}
        ref = {k: statistics.median(x[k] for x in lp["processes"]) for k in ("cpu_s", "sys_s", "minflt")}
        label = "as gantryctl starts it" if name == "dask" else "Dask defaults"
        rows.append({"case": f"one run in a loop, 1 Dask worker ({label})", **p.row(),
                     "baseline": "1 local process, alternated", **{f"{k}": v for k, v in med.items()},
                     "notes": f"CPU {med['cpu_s'] * 1e3:.0f} vs {ref['cpu_s'] * 1e3:.0f} ms, sys "
                              f"{med['sys_s'] * 1e3:.1f} vs {ref['sys_s'] * 1e3:.1f} ms, page faults "
                              f"{med['minflt']:.0f} vs {ref['minflt']:.0f} per run; event loop "
                              f"{100 * med['other_threads_core']:.1f} % of a core"})
    pr = m["per_run"]
    for name in ("dask", "dask_defaults"):
        if name not in pr:
            continue
        p, c = pr[name]["seconds"], pr[name]["cpu"]
        label = "Dask LocalCluster as gantryctl starts it" if name == "dask" else "Dask LocalCluster, Dask defaults"
        rows.append({"case": f"per-run compute, {label} (2 workers)", **p.row(),
                     "baseline": "2 local processes, same runs, alternated blocks",
                     "cpu_time_s": c[0], "baseline_cpu_time_s": c[1], "cpu_ratio_median": 1.0 / c.speedup_median,
                     "notes": f"median per run {p[0] * 1e3:.0f} vs {p[1] * 1e3:.0f} ms wall, "
                              f"{c[0] * 1e3:.0f} vs {c[1] * 1e3:.0f} ms CPU; per-run ratio Dask/local "
                              f"{1.0 / p.speedup_median:.3f} wall, {1.0 / c.speedup_median:.3f} CPU "
                              f"({len(p.ratios)} runs)"})
    ov = m["overhead"]
    rows.append({"case": "no-op task, Dask LocalCluster (2 workers)", **ov["round_trip"].row(),
                 "baseline": "no-op task, 2 local processes",
                 "per_task_burst_s": ov["dask"]["per_task_burst_s"],
                 "baseline_per_task_burst_s": ov["processes"]["per_task_burst_s"],
                 "notes": f"round trip {ov['dask']['round_trip_s'] * 1e3:.2f} vs "
                          f"{ov['processes']['round_trip_s'] * 1e3:.2f} ms; burst "
                          f"{ov['dask']['per_task_burst_s'] * 1e3:.2f} vs "
                          f"{ov['processes']['per_task_burst_s'] * 1e3:.2f} ms/task"})
    r = m["sweep"]
    for name in ("processes", "dask"):
        rows.append({"case": f"sweep {r['n_runs']} runs, {name} x{r['workers']}", **r["paired"][name].row(),
                     "baseline": "serial (1 worker)",
                     "compute_per_run_s": r[name]["compute_per_run_s"], "wall_per_run_s": r[name]["wall_per_run_s"],
                     "cpu_median_s": r[name]["cpu_median_s"], "overhead_per_run_s": r[name]["overhead_per_run_s"],
                     "notes": f"{r[name]['wall_per_run_s'] * 1e3:.0f} ms/run x worker (serial "
                              f"{r['serial']['wall_per_run_s'] * 1e3:.0f}), compute "
                              f"{r[name]['compute_per_run_s'] * 1e3:.0f} ms, overhead "
                              f"{r[name]['overhead_per_run_s'] * 1e3:.1f} ms/run; tables equal: "
                              f"{r['tables_identical']}"})
    return rows


def _jsonable(obj):
    if isinstance(obj, Paired):
        return obj.row()
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_jsonable(v) for v in obj]
    return obj


if __name__ == "__main__":  # pragma: no cover
    import json

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    per_run = per_run_alternated(n_blocks=4, block=4) if n < 200 else per_run_alternated(n_blocks=12, block=8)
    res = {"loop": per_run_loop(), "per_run": per_run, "overhead": scheduling_overhead(), "sweep": run(n)}
    print(json.dumps(_jsonable(res), indent=2))
