"""Run a load-case scenario: moving force / moving mass on the frame (case II).

``gantryctl simulate SCENARIO [--json] [--out FILE.npz]`` where SCENARIO is a scenario
file or a shipped name (``case2_beam``, ``case2_portal``, ``case2_frame``,
``case2_mass_study``, ``case2_velocity_study``).
"""

from __future__ import annotations

import json

from ..analysis import summarize
from ..simulate import load_scenario, run_scenario, save_results


def add_arguments(p):
    """Arguments of ``gantryctl simulate``."""
    p.add_argument("scenario", help="scenario file (.toml) or shipped scenario name, e.g. case2_frame")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (peaks, static, DAF, frequencies)")
    p.add_argument("--out", metavar="FILE.npz", help="save every run's histories to a .npz file")
    p.add_argument("--only", action="append", metavar="LABEL", help="run only this case (repeatable)")
    p.add_argument("--dt", type=float, help="override the time step [s]")
    p.add_argument("--t-end", type=float, dest="t_end", help="override the end time [s]")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")


def _table(name, summaries):
    lines = [f"{name}: {len(summaries)} run(s); c_p displacements [mm], DAF = max|dyn| / max|static|"]
    head = (f"{'run':<18} {'dir':>3} {'peak':>11} {'static':>11} {'final':>11} {'DAF':>9}  dominant f [Hz]")
    lines.append(head)
    for s in summaries:
        for d in "xyz":
            daf = s["daf"][d]
            dafs = f"{daf:9.3f}" if daf is not None else f"{'-':>9}"
            fs = ", ".join(f"{f:.3f}" for f in s["dominant_hz"][d][:3])
            lines.append(f"{s['label']:<18} {d:>3} {1e3 * s['peak'][d]['value']:11.5f} "
                         f"{1e3 * s['static_peak'][d]:11.5f} {1e3 * s['final'][d]:11.5f} {dafs}  {fs}")
    return "\n".join(lines)


def run(args):
    """Run ``gantryctl simulate``."""
    scn = load_scenario(args.scenario)
    results = run_scenario(scn, progress=False if args.no_progress else None, dt=args.dt, t_end=args.t_end,
                           only=args.only)
    summaries = [summarize(r) for r in results.values()]
    if args.out:
        save_results(args.out, results)
    if args.json:
        print(json.dumps({"scenario": scn.name, "source": scn.source, "frame": scn.frame_model.name,
                          "runs": summaries, "out": args.out}, indent=2))
    else:
        print(_table(scn.name, summaries))
        if args.out:
            print(f"saved {len(results)} run(s) to {args.out}")
    return 0
