"""Run a load-case scenario: swinging payload (case I), moving load (case II), moving crane (case III).

``gantryctl simulate SCENARIO [--json] [--out FILE.npz]`` where SCENARIO is a scenario
file or a shipped name (``case1_flexibility``, ``case2_frame``, ``case3_bangbang``, ...).
The file's ``[scenario] case`` picks the load case.
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..analysis import summarize
from ..errors import GantryError
from ..guards import check_output, slack_index
from ..result import save_runs
from ..cases import crane_summary
from ..simulate import load_crane_scenario, load_scenario, run_crane_scenario, run_scenario, scenario_case


def add_arguments(p):
    """Arguments of ``gantryctl simulate``."""
    p.add_argument("scenario", help="scenario file (.toml) or shipped scenario name, e.g. case2_frame")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (peaks, static, DAF, frequencies)")
    p.add_argument("--out", metavar="FILE.npz", help="save every run's histories to a .npz file")
    p.add_argument("--only", action="append", metavar="LABEL", help="run only this case (repeatable)")
    p.add_argument("--dt", type=float, help="override the time step [s]")
    p.add_argument("--t-end", type=float, dest="t_end", help="override the end time [s]")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    p.add_argument("--plot", metavar="FILE.png", help="case I/III: write the thesis-style figure (swing, deviation, "
                                                      "c_p displacements, spectrum, phase portrait)")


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


def _crane_table(name, summaries):
    lines = [f"{name}: {len(summaries)} run(s); swing frequencies by sub-bin FFT, c_p displacements [mm]",
             f"{'run':<24} {'f_theta':>8} {'f_phi':>8} {'max th':>7} {'max ph':>7} {'max dth':>8} "
             f"{'ux':>8} {'uy':>8} {'uz':>8} {'DAF x':>7} {'DAF y':>7} {'DAF z':>7}"]

    def g(s, k, scale=1.0, fmt="8.4f"):
        v = s.get(k)
        return format(v * scale, fmt) if v is not None else format("-", ">" + fmt.split(".")[0])

    for s in summaries:
        lines.append(f"{s['label']:<24} {g(s, 'f_theta_hz')} {g(s, 'f_phi_hz')} {g(s, 'max_abs_theta_deg', 1, '7.3f')} "
                     f"{g(s, 'max_abs_phi_deg', 1, '7.3f')} {g(s, 'max_abs_delta_theta_deg', 1, '8.4f')} "
                     f"{g(s, 'max_abs_cp_ux_m', 1e3, '8.4f')} {g(s, 'max_abs_cp_uy_m', 1e3, '8.4f')} "
                     f"{g(s, 'max_abs_cp_uz_m', 1e3, '8.4f')} {g(s, 'daf_cp_ux', 1, '7.3f')} "
                     f"{g(s, 'daf_cp_uy', 1, '7.3f')} {g(s, 'daf_cp_uz', 1, '7.3f')}")
    return "\n".join(lines)


def _truncation_lines(runs):
    return [f"  {lab}: truncated at t = {r.time[-1]:.4g} s: {r.info['message']}"
            for lab, r in runs.items() if r.info.get("truncated")]


def _slack_truncated(run, crane):
    """The run up to the cable going slack (tension k delta <= 0), marked truncated; or the run."""
    if run.info.get("flexibility") not in ("cable", "full"):
        return run
    # an unstretched start (delta0 = 0, tension 0) is allowed: the weight stretches it at once
    skip = 1 if run["delta"][0] == 0.0 else 0
    i = slack_index(run["delta"][skip:], crane.k, run["delta_dot"][skip:], crane.c_delta)
    if i is None:
        return run
    i += skip
    msg = (f"the cable went slack at t = {run.time[i]:.4g} s (delta = {run['delta'][i]:.3g} m, tension <= 0): the "
           "elastic-cable model no longer holds after it")
    n = max(i, 1)
    info = dict(run.info, truncated=True, message=msg, slack_time=float(run.time[i]))
    if "iterations" in info:
        info["iterations"] = info["iterations"][:n]
    return run.head(n, info)


def _provenance(source, frame_model, args, **extra):
    """The file-level ``info`` of a saved file: version, inputs and their hashes, overrides."""
    from pathlib import Path

    from .. import __version__
    from ..result import file_hash

    info = {"gantryctl": __version__, "scenario_file": str(source), "dt_override": args.dt,
            "t_end_override": args.t_end, "only": args.only}
    if Path(str(source)).is_file():
        info["scenario_hash"] = file_hash(source)
    if frame_model is not None:
        info["frame"] = frame_model.name
        if Path(str(frame_model.source)).is_file():
            info.update(model_file=str(frame_model.source), model_hash=file_hash(frame_model.source))
    info.update(extra)
    return info


def _run_crane(args):
    scn = load_crane_scenario(args.scenario)
    runs = run_crane_scenario(scn, progress=False if args.no_progress else None, dt=args.dt, t_end=args.t_end,
                              only=args.only)
    cranes = {sp_.label: sp_.crane for sp_ in scn.specs}
    runs = {lab: _slack_truncated(r, cranes[lab]) for lab, r in runs.items()}
    rigid = next((r for lab, r in runs.items() if r.info.get("flexibility") == "rigid"), None)
    summaries = []
    for lab, r in runs.items():
        ref = rigid if (rigid is not None and rigid is not r and rigid.time.size == r.time.size) else None
        spec = next(s_ for s_ in scn.specs if s_.label == lab)
        summaries.append({"label": lab, **crane_summary(r, rigid=ref, frame=spec.frame),
                          "truncated": bool(r.info.get("truncated")), "t_end_s": float(r.time[-1])})
    if args.out:  # read back by result.load_runs (gantryctl report)
        save_runs(args.out, runs, _provenance(scn.source, scn.frame_model, args))
    if args.plot:
        from ..report import save_crane_figure

        save_crane_figure(runs, args.plot, title=f"{scn.name}: {scn.description}")
    if args.json:
        print(json.dumps({"scenario": scn.name, "case": scn.case, "source": scn.source,
                          "frame": scn.frame_model.name, "runs": summaries, "out": args.out}, indent=2))
    else:
        print(_crane_table(scn.name, summaries))
        for line in _truncation_lines(runs):
            print(line)
        if args.out:
            print(f"saved {len(runs)} run(s) to {args.out}")
    return 0


def _run_msd(args):
    from ..analysis import peak_frequency
    from ..simulate import load_msd_scenario

    name, source, sys_, kw = load_msd_scenario(args.scenario)
    if args.only:
        raise GantryError("an MSD scenario has one run: --only does not apply", field="--only", value=args.only[0],
                          expected="no --only")
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.t_end is not None:
        kw["t_end"] = args.t_end
    r = sys_.run(**kw)
    dt = kw["dt"]
    y = r["y"] - sys_.static_y
    fp, fm = sys_.frequencies_hz
    out = {"scenario": name, "case": "MSD", "source": source, "dt": dt, "t_end": kw["t_end"],
           "pendulum_hz_analytic": fp, "msd_hz_analytic": fm,
           "f_theta_hz": float(peak_frequency(r["theta"], dt, fmax=3.0)),
           "f_y_hz": float(peak_frequency(y, dt, fmax=20.0)),
           "max_abs_theta_deg": float(np.degrees(np.abs(r["theta"]).max())), "max_abs_y_m": float(np.abs(y).max())}
    if args.out:  # the layout of every simulate --out file: one run, labelled by the scenario
        save_runs(args.out, {name: r}, _provenance(source, None, args, summary=out))
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{name}: pendulum on a vertical MSD (Sec. 5.3)")
        print(f"  theta: dominant {out['f_theta_hz']:.4f} Hz (sqrt(g/l)/2pi = {fp:.4f} Hz), max {out['max_abs_theta_deg']:.3f} deg")
        print(f"  y:     dominant {out['f_y_hz']:.4f} Hz (MSD {fm:.4f} Hz; 2 x pendulum {2 * fp:.4f} Hz), "
              f"max {1e3 * out['max_abs_y_m']:.6f} mm")
    return 0


def run(args):
    """Run ``gantryctl simulate``."""
    case = scenario_case(args.scenario)
    # bad output paths fail now, not after the run
    if args.out:
        check_output(args.out, field="--out", suffixes=(".npz",))
    if args.plot:
        if case not in ("I", "III"):
            raise GantryError("--plot draws the case I/III figure; this scenario is case " + str(case),
                              field="--plot", value=args.plot, expected="a case I or III scenario (or no --plot)")
        check_output(args.plot, field="--plot", suffixes=(".png", ".svg", ".pdf"))
    for opt, v in (("--dt", args.dt), ("--t-end", args.t_end)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise GantryError("must be finite and > 0", field=opt, value=v, expected="> 0 s")
    if case in ("I", "III"):
        return _run_crane(args)
    if case == "MSD":
        return _run_msd(args)
    scn = load_scenario(args.scenario)
    results = run_scenario(scn, progress=False if args.no_progress else None, dt=args.dt, t_end=args.t_end,
                           only=args.only)
    summaries = [summarize(r) for r in results.values()]
    if args.out:
        save_runs(args.out, results, _provenance(scn.source, scn.frame_model, args))
    if args.json:
        print(json.dumps({"scenario": scn.name, "source": scn.source, "frame": scn.frame_model.name,
                          "runs": summaries, "out": args.out}, indent=2))
    else:
        print(_table(scn.name, summaries))
        if args.out:
            print(f"saved {len(results)} run(s) to {args.out}")
    return 0
