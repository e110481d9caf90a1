"""Design a controller on its plant and validate it in closed loop (thesis chapter 6 benchmark).

``gantryctl design DESIGN [--json] [--plot FILE.png] [--plants rigid,flexible] [--set KEY=VALUE]``
where DESIGN is a design file or a shipped name (``zvdd_thesis``, ``pid_tuned``, ...);
``benchmark`` runs every design the benchmark file lists. Prints the metrics table
(``--json``: the metrics, ``TransferMetrics.to_dict()`` keys, per design and plant).

Exit status: 0 when every row ran, 1 when a row FAILED (left the beam, diverged: the
shipped benchmark's thesis-faithful PID and FLC rows do, see docs/control_benchmark.md),
2 for bad input.
"""

from __future__ import annotations

import json
import time

from ..errors import GantryError


def add_arguments(p):
    """Arguments of ``gantryctl design``."""
    p.add_argument("design", help="design file (.toml) or shipped design name; 'benchmark' runs them all")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="write x_T, theta, x_T'' and drive force vs time")
    p.add_argument("--plants", help="comma-separated plants to run (rigid, flexible, reduced); default the file's")
    p.add_argument("--workers", type=int, help="worker processes for a benchmark (default the file's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a [scenario] key (TOML value), e.g. --set theta0_deg=0 (repeatable)")


def _overrides(items):
    from ..io import parse_toml_value

    out = {}
    for it in items:
        if "=" not in it:
            raise GantryError("expected KEY=VALUE", field="--set", value=it, expected="e.g. theta0_deg=0")
        k, v = it.split("=", 1)
        out[k.strip()] = parse_toml_value(v)
    return out


def run(args):
    """Run ``gantryctl design``."""
    from .. import design as dz
    from ..result import check_writable

    if args.plot:
        check_writable(args.plot, field="--plot", suffixes=(".png",))
    spec = dz.with_overrides(dz.load(args.design), _overrides(args.set))
    plants = None
    if args.plants:
        plants = tuple(p.strip() for p in args.plants.split(",") if p.strip())
    t0 = time.perf_counter()
    if isinstance(spec, dz.BenchmarkSpec):
        rows = dz.run_benchmark(spec, workers=args.workers, plants=plants)
        scn = spec.scenario
    else:
        rows = dz.run_design(spec, plants)
        scn = spec.scenario
    wall = time.perf_counter() - t0
    if args.plot:
        dz.save_figure(rows, args.plot, title=f"{spec.name}: {scn.distance:g} m transfer, "
                                              f"theta0 = {scn.theta0_deg:g} deg")
    if args.json:
        print(json.dumps({"design": spec.name, "source": spec.source, "scenario": scn.to_dict(),
                          "seconds": wall, "runs": [dz.metrics_dict(r) for r in rows]}, indent=2))
    else:
        print(f"{spec.name}: {scn.distance:g} m transfer {scn.x_start:g} -> {scn.target:g} m on a "
              f"{scn.length:g} m top beam, theta0 = {scn.theta0_deg:g} deg, |x_T''| <= {scn.a_max:g} m/s^2, "
              f"dt = {scn.dt:g} s ({wall:.1f} s)")
        if isinstance(spec, dz.BenchmarkSpec) or len(rows) > 3:
            print(dz.rows_table(rows))
        else:
            from ..analysis import format_metrics_table

            ok = {r.label: r.metrics for r in rows if r.metrics is not None}
            if ok:
                print(format_metrics_table(ok))
        for r in rows:
            if r.failed:
                print(f"FAILED {r.label}: {r.message}")
    return 1 if any(r.failed for r in rows) else 0
