"""Sweep executors: a 1000-run closed-loop sweep on 1 and 2 local processes and on Dask.

The sweep is ``sweeps/pd_transfer_reduced.toml`` (PD transfer 2 -> 8 m on the 3-mode
reduced thesis frame) with its runs made cheaper (6 s at dt = 0.01 s, 50 ms sample time)
and its plan widened to ``n_runs``: 4 payload masses on the grid times ``n_runs / 4``
seeded random PD gains. Timed, each into a fresh output directory:

* ``serial``: one worker, in this process (the baseline);
* ``processes``: 2 spawned local processes (``ProcessPoolExecutor``);
* ``dask``: a ``distributed.LocalCluster`` of 2 worker processes (start-up included).

The three tables must be identical (checked). Per-run figures: the compute time measured
inside the worker (mean) and the wall time per run times the number of workers (which
adds the scheduling, transfer, file-writing and start-up overhead).

``python -m benchmarks --only sweep`` runs it through the harness (``--quick``: 40 runs);
``python -m benchmarks.sweep [N]`` runs it alone and prints the timings.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from .run import register  # noqa: E402

SWEEP_FILE = Path(__file__).resolve().parent.parent / "sweeps" / "pd_transfer_reduced.toml"


def _sweep(n_runs):
    from gantryctl.sweep import parse_sweep

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    data = tomllib.loads(SWEEP_FILE.read_text())
    data["sweep"]["grid"] = {"crane.m_p": [100.0, 200.0, 400.0, 800.0]}
    data["sweep"]["random"]["n"] = max(1, n_runs // 4)
    data["base"].update(t_end=6.0, dt=0.01)
    data["base"]["controller"]["sample_time"] = 0.05
    return parse_sweep(data, source=str(SWEEP_FILE), folder=SWEEP_FILE.parent)


def run(n_runs=1000, workers=2):
    """Time the sweep on the three executors.

    Parameters
    ----------
    n_runs : int
        Runs in the sweep (a multiple of 4).
    workers : int
        Local processes and Dask workers.

    Returns
    -------
    dict
        ``n_runs``, ``workers``, and per executor (``serial``, ``processes``, ``dask``):
        ``wall_s`` [s], ``runs_per_s``, ``compute_per_run_s`` (mean in-worker time [s]),
        ``wall_per_run_s`` (wall time x workers / runs [s]); ``speedup_processes`` and
        ``speedup_dask`` against serial; ``tables_identical`` (to 1e-6 relative) and
        ``tables_max_rel_diff``.
    """
    from gantryctl.sweep import run_sweep

    sweep = _sweep(n_runs)
    out = {"n_runs": len(sweep.runs), "workers": workers}
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in (("serial", {"workers": 1}), ("processes", {"workers": workers}),
                         ("dask", {"dask": "local", "workers": workers})):
            t0 = time.perf_counter()
            res = run_sweep(sweep, Path(tmp) / name, progress=False, plots=False, **kw)
            wall = time.perf_counter() - t0
            nw = 1 if name == "serial" else workers
            out[name] = {"wall_s": wall, "runs_per_s": res.executed / wall,
                         "compute_per_run_s": sum(res.run_seconds) / max(res.executed, 1),
                         "wall_per_run_s": wall * nw / max(res.executed, 1), "failed": res.failed}
            tables[name] = res.table
    out["speedup_processes"] = out["serial"]["wall_s"] / out["processes"]["wall_s"]
    out["speedup_dask"] = out["serial"]["wall_s"] / out["dask"]["wall_s"]
    out["tables_identical"] = all(_same(tables["serial"], tables[k]) for k in ("processes", "dask"))
    out["tables_max_rel_diff"] = max(_rel_diff(tables["serial"], tables[k]) for k in ("processes", "dask"))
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


@register("sweep", "1000-run reduced-plant PD sweep: 1 vs 2 local processes vs Dask LocalCluster")
def sweep_executors(settings):
    """Rows: 2 local processes and Dask (2 workers), each against the serial run."""
    r = run(40 if settings.quick else 1000)
    rows = []
    for name in ("processes", "dask"):
        rows.append({"case": f"sweep {r['n_runs']} runs, {name} x{r['workers']}", "time_s": r[name]["wall_s"],
                     "baseline": "serial (1 worker)", "baseline_time_s": r["serial"]["wall_s"],
                     "compute_per_run_s": r[name]["compute_per_run_s"], "wall_per_run_s": r[name]["wall_per_run_s"],
                     "notes": f"{r[name]['wall_per_run_s'] * 1e3:.0f} ms/run x worker (serial "
                              f"{r['serial']['wall_per_run_s'] * 1e3:.0f}); tables equal: {r['tables_identical']}"})
    return rows


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(int(sys.argv[1]) if len(sys.argv) > 1 else 1000), indent=2))
