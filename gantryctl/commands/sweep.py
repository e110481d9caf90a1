"""Run a parameter sweep: ``gantryctl sweep SWEEP.toml [--dask ADDRESS|local] [--workers N] [-o DIR]``.

SWEEP is a sweep file (format in ``docs/sweeps.md``) or the name of a shipped one in
``sweeps/``. Runs go to local processes by default, or to Dask distributed with
``--dask`` (``local`` starts a LocalCluster). Each finished run is written to
``DIR/runs/<key>.json`` at once, so running the same command again after an interruption
does only the missing runs. The table is ``DIR/results.csv`` (and ``results.parquet``
with pyarrow), the plots ``DIR/plots/*.png``. Exit status: 0 when every run succeeded,
1 when some failed (their errors are in the table), 2 on bad input.
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_arguments(p):
    """Arguments of ``gantryctl sweep``."""
    p.add_argument("sweep", help="sweep file (.toml) or shipped sweep name, e.g. free_swing_payload_cable")
    p.add_argument("--dask", metavar="ADDRESS", help="run on Dask distributed: a scheduler address "
                                                     "(tcp://host:8786) or 'local' for a LocalCluster")
    p.add_argument("--workers", type=int, metavar="N", help="local processes (default: the CPU count; 1 runs in "
                                                            "this process) or LocalCluster workers (default 2)")
    p.add_argument("-o", "--out", metavar="DIR", help="output directory (default: sweep_<name> here)")
    p.add_argument("--limit", type=int, metavar="N", help="run at most N missing runs, then stop")
    p.add_argument("--retry-failed", action="store_true", help="run the runs recorded as failed again")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    p.add_argument("--dask-timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for the Dask scheduler (default 5)")
    p.add_argument("--list-keys", action="store_true", help="print the keys the sweep can vary and exit")


def run(args):
    """Run ``gantryctl sweep``."""
    from ..sweep import KINDS, _valid_keys, load_sweep, run_sweep

    sw = load_sweep(args.sweep)
    if args.list_keys:
        for k in sorted(_valid_keys(KINDS[sw.kind], sw.base)):
            print(k)
        return 0
    out = Path(args.out) if args.out else Path(f"sweep_{sw.name}")
    res = run_sweep(sw, out, workers=args.workers, dask=args.dask, limit=args.limit, retry_failed=args.retry_failed,
                    progress=False if args.no_progress else None, plots=not args.no_plots,
                    dask_timeout=args.dask_timeout)
    n = len(sw.runs)
    print(f"{sw.name}: {n} run(s) of kind {sw.kind!r} over {', '.join(sw.keys)}; executed {res.executed} "
          f"({res.executor}, {res.workers} worker(s)) in {res.seconds:.1f} s, already recorded {res.skipped}, "
          f"failed {res.failed}, missing {res.missing}")
    print(f"table: {res.files['csv']}")
    if res.files["parquet"] is not None:
        print(f"table: {res.files['parquet']}")
    else:
        print("Parquet not written: pyarrow is not installed (pip install pyarrow)")
    if res.files["plots"]:
        print(f"plots: {len(res.files['plots'])} in {out / 'plots'}")
    if res.failed:
        bad = res.table[res.table["status"] == "error"]
        for _, r in bad.head(5).iterrows():
            print(f"  run {r['run']} failed: {r['error']}", file=sys.stderr)
        return 1
    return 0
