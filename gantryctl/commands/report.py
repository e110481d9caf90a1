"""Build the HTML report from saved simulation results.

``gantryctl report RESULT.npz [RESULT.npz ...] -o DIR [--target X] [--title T]`` loads
each file, one result (:meth:`gantryctl.result.SimulationResult.save`; ``gantryctl demo``
writes its runs to ``<report>/results/``) or several (``gantryctl simulate SCENARIO
--out F.npz``, every scenario kind: each run becomes its own labelled result), notes any
file written by another gantryctl version or for another model (hash), and writes
``DIR/index.html`` (self-contained, figures embedded) with ``DIR/figures/*.png`` and
``*.svg``. The output directory is checked before any work.
"""

from __future__ import annotations

import sys


def add_arguments(p):
    """Arguments of ``gantryctl report``."""
    p.add_argument("results", nargs="+", metavar="RESULT.npz", help="saved results (.npz): SimulationResult.save or gantryctl simulate --out (several runs)")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output directory (created if needed)")
    p.add_argument("--target", type=float, metavar="X",
                   help="target trolley position [m] of closed-loop transfers: adds the transfer-metrics table")
    p.add_argument("--title", default="gantryctl report", help="page title")
    p.add_argument("--no-progress", action="store_true", help="never show progress")


def run(args):
    """Run ``gantryctl report``."""
    from ..report import check_output_dir, results_report

    out = check_output_dir(args.out, field="--out")
    show = not args.no_progress and sys.stderr.isatty() and sys.stdout.isatty()
    say = (lambda text: print(f"  {text} ...", file=sys.stderr)) if show else None
    page, notes = results_report(args.results, out, title=args.title, target=args.target, progress=say)
    for n in notes:
        print(f"note: {n}")
    print(f"report: {page} ({len(args.results)} result file(s))")
    return 0
