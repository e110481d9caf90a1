"""The main job on the shipped default model (the thesis frame), end to end, with an HTML report.

1. modal analysis of the framework (thesis Table 5.1), the mode shapes on the 3D frame;
2. load case II: the Table 5.3 payload mass crossing the top beam at 1 m/s, moving mass vs
   moving force;
3. load case I: the Table 5.3 crane at c_p, rigid / cable / frame / full flexibility
   (Table 5.5), through the simulators;
4. load case III: a bang-bang move of 6 m with the flexible frame and cable vs the rigid crane;
5. the linear plant along the travel (chapter 6 crane): Bode and step responses, poles
   along the travel and over payload mass and cable length;
6. the chapter 6 controller benchmark, when ``gantryctl.design`` is installed.

Writes ``gantryctl-report/index.html`` (``--out DIR``; self-contained, figures embedded)
with PNG and SVG figures and the runs as ``results/*.npz`` (for ``gantryctl report``), and
prints the one-screen summary (``--json``: the summary numbers as JSON, the numbers the
report shows). ``--short`` runs short simulations, the benchmark on the rigid crane only, and writes
PNG figures only (no SVG). Every number comes from a result object; the crane parameters from
``models/cranes/crane_thesis.toml`` (``load_crane_params``).
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import dataclasses
import importlib
import importlib.util
import json
import math
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_MODEL = "thesis_frame"
DEFAULT_OUT = "gantryctl-report"


def add_arguments(p):
    """Arguments of ``gantryctl demo``."""
    p.add_argument("--model", default=DEFAULT_MODEL, help="frame model to run (default: thesis_frame)")
    p.add_argument("--modes", type=int, default=10, help="number of modes in the table (default 10)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"report directory (default ./{DEFAULT_OUT}; created if needed)")
    p.add_argument("--short", "--quick", dest="short", action="store_true",
                   help="short simulations, the benchmark on the rigid crane only (tests, a first look)")
    p.add_argument("--svg", action="store_true",
                   help="also write every figure as SVG beside its PNG (vector copies; about 60 %% more "
                        "rendering). gantryctl report writes both")
    p.add_argument("--json", action="store_true", help="print the summary numbers as JSON instead of the text")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes working side by side (default: the available cores, at most 4; "
                        "1: everything in this process, one stage after another)")


class _Progress:
    """A tqdm bar over the demo's stages, on a terminal only."""

    def __init__(self, total, enabled):
        self.bar = None
        self.seconds = {}
        self._t = None
        self._name = None
        if enabled and sys.stdout.isatty() and sys.stderr.isatty():
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm is a dependency
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, file=sys.stderr, leave=False, unit="stage",
                                bar_format="{desc:<44} {bar} {n_fmt}/{total_fmt} [{elapsed}]")

    def stage(self, text):
        now = time.perf_counter()
        if self._name is not None:
            self.seconds[self._name] = round(now - self._t, 2)
        self._name, self._t = text, now
        if self.bar is not None and text is not None:
            if self.bar.n or self.bar.desc:
                self.bar.update(1)
            self.bar.set_description_str(text)

    def close(self):
        self.stage(None)
        if self.bar is not None:
            self.bar.update(self.bar.total - self.bar.n)
            self.bar.close()


class _Pulse:
    """The case III bang-bang force with its switch times declared (split exactly)."""

    def __init__(self, bb):
        self.bb = bb
        self.switch_times = (bb.t1, 2 * bb.t1)

    def __call__(self, t):
        return self.bb(t)


def _r(x, nd=6):
    """A float rounded to ``nd`` significant digits (the precision the report prints)."""
    if x is None:
        return None
    x = float(x)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{nd}g}")


def _peak_hz(res, name, fmax=3.0):
    from ..analysis import dominant_frequencies

    y = res[name]
    if not np.any(y):
        return None
    p = dominant_frequencies(y, res.dt(), n=1, fmax=fmax)
    return p[0].frequency if p else None


def _tagged(res, label, model):
    """The result with its label and the model file's name and hash in ``info``."""
    from ..result import file_hash

    info = dict(res.info, label=label, model=model.name)
    src = getattr(model, "source", None)
    if src and Path(str(src)).is_file():
        info.update(model_file=str(src), model_hash=file_hash(src))
    return dataclasses.replace(res, info=info)


# ----------------------------------------------------------------------------------------
# where the work runs: this process and a pool of forked workers on the other core(s)
# ----------------------------------------------------------------------------------------
def _cores():
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def _workers_default():
    return max(1, min(_cores(), 4))


def _render(fn_name, args, kwargs, formats, dpi):
    """Draw ``report.<fn_name>(*args, **kwargs)`` and render it (in a worker or here)."""
    from .. import report as rp

    return rp.figure_images(getattr(rp, fn_name)(*args, **kwargs), formats, dpi=dpi)


def _bench_run(pairs):
    """Designs on plants (benchmark rows), one after another in one worker.

    One task holds every plant of one design: what a design builds once per process
    (the fuzzy controllers' lookup tables, ~2.8 s) is then built once, not once per
    worker that happens to take one of its runs.
    """
    design = importlib.import_module("gantryctl.design")
    return [design.run_one(spec, plant) for spec, plant in pairs]


class _Jobs:
    """The demo's work beside its own stages: benchmark runs first, then the figures.

    With ``workers > 1`` a pool of that many forked processes takes the benchmark runs
    at once and each figure as soon as its results exist and a worker is free; this
    process runs the other studies meanwhile and renders the figures no worker has taken
    (so neither core waits while there is work). With one worker everything runs here,
    in order.

    Parameters
    ----------
    workers : int
        Worker processes (1: none, all in this process).
    formats : sequence of str
        Figure formats rendered ("png", "svg").
    dpi : int
        PNG resolution.
    """

    def __init__(self, workers, formats, dpi=100):
        self.formats, self.dpi = tuple(formats), int(dpi)
        self.n = int(workers)
        self.cores = _cores()
        self.pool = None
        if self.n > 1 and "fork" in mp.get_all_start_methods():
            # forked after the heavy imports: the workers share them instead of repeating them
            self.pool = cf.ProcessPoolExecutor(max_workers=self.n, mp_context=mp.get_context("fork"))
        self._pending = collections.deque()
        self._busy = []
        self.images = {}

    def task(self, fn, *args):
        """A future of ``fn(*args)``, started at once (in a worker when there is a pool)."""
        if self.pool is not None:
            f = self.pool.submit(fn, *args)
            self._busy.append(f)
            return f
        f = cf.Future()
        f.set_result(fn(*args))
        return f

    def figures(self, specs):
        """Queue figures ``(name, report function name, args, kwargs)``, rendered to bytes."""
        for name, fn_name, args, kwargs in specs:
            self._pending.append((name, (fn_name, args, kwargs, self.formats, self.dpi)))
        self._pump()

    def _pump(self):
        if self.pool is None:
            return
        self._busy = [f for f in self._busy if not f.done()]
        while self._pending and len(self._busy) < self.n:
            name, job = self._pending.popleft()
            f = self.pool.submit(_render, *job)
            self.images[name] = f
            self._busy.append(f)

    def _render_one_here(self):
        name, job = self._pending.pop()  # the last queued: the workers take the first ones
        self.images[name] = _render(*job)

    def work_until(self, futures):
        """Wait until every one of ``futures`` is done, rendering queued figures here
        only on a core that no worker uses.

        The numbers wait for ``futures`` (the benchmark runs): a figure drawn here while
        every core already has a worker's task would take CPU from them and delay the
        numbers, so this process then just waits.

        Parameters
        ----------
        futures : sequence of Future
            Futures of :meth:`task`.
        """
        futures = list(futures)
        while not all(f.done() for f in futures):
            self._pump()
            if self._pending and sum(not f.done() for f in self._busy) < self.cores - 1:
                self._render_one_here()
            else:
                cf.wait([f for f in futures if not f.done()] + [f for f in self._busy if not f.done()],
                        return_when=cf.FIRST_COMPLETED)

    def finish(self):
        """Render every queued figure (here and on the workers) and return them.

        Returns
        -------
        dict of str to dict
            Rendered images by figure name (format -> bytes).
        """
        while True:
            self._pump()
            if self._pending:
                self._render_one_here()
                continue
            left = [f for f in self.images.values() if isinstance(f, cf.Future) and not f.done()]
            if not left:
                break
            cf.wait(left, return_when=cf.FIRST_COMPLETED)
        return {k: (v.result() if isinstance(v, cf.Future) else v) for k, v in self.images.items()}

    def close(self):
        """Stop the workers (cancelling what has not started)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


# ----------------------------------------------------------------------------------------
# the computations: numbers into ``data``, result objects into ``art`` (for the figures)
# ----------------------------------------------------------------------------------------
def compute(args, progress, jobs=None):
    """Run every stage; return the summary numbers and the result objects.

    The benchmark runs are started first (on ``jobs``' workers, beside the other
    studies), then the frame is assembled and the crane simulators of cases I and III
    are built at once, so their compiled passes (a fresh cache: gcc) compile in the
    background from the start, the largest first, while the modal analysis and case II
    run. Each study queues its figures on ``jobs`` as soon as its results exist
    (rendered by :meth:`_Jobs.finish`). Returns when every number is known, with the
    benchmark's closed-loop figure queued too.
    """
    jobs = jobs if jobs is not None else _Jobs(1, ("png",))
    from .. import __version__
    from ..io import load_crane_params, load_model

    short = bool(args.short)
    data = {"gantryctl": __version__, "model": None, "short": short}
    art = {}
    bench = _benchmark_start(jobs, short)

    progress.stage("1/6 modal analysis")
    model = load_model(args.model)
    geo = _frame(model, art)
    crane = load_crane_params()                      # thesis Table 5.3
    crane6 = load_crane_params(variant="chapter6")   # chapter 6: m_p = 200 kg
    sims = _simulators(art["fem"], crane, geo)       # starts the compiles (cache miss)
    _modal(data, art, model, geo, args.modes)
    jobs.figures(_figures_of("modes", art))
    data["crane"] = {k: _r(v) for k, v in dataclasses.asdict(crane).items()}
    data["crane_chapter6"] = {k: _r(v) for k, v in dataclasses.asdict(crane6).items()}

    progress.stage("2/6 case II: moving force and moving mass")
    _case2(data, art, crane, geo, short)
    jobs.figures(_figures_of("case2", art))

    t1 = 4.0 if short else 20.0
    progress.stage(f"3/6 case I: 4 models, {t1:g} s each")
    _case1(data, art, sims["case1"], geo, t1, model)
    jobs.figures(_figures_of("case1", art))

    t3 = 14.0 if short else 30.0
    progress.stage(f"4/6 case III: bang-bang move, {t3:g} s")
    _case3(data, art, sims["case3"], crane, geo, t3, model)
    jobs.figures(_figures_of("case3", art))

    progress.stage("5/6 linear plant along the travel")
    _linear(data, art, art["fem"], crane6, geo["s_cp"], geo["L"], short)
    jobs.figures(_figures_of("linear", art))

    progress.stage("6/6 chapter 6 controller benchmark")
    jobs.work_until(bench.get("futures", ()))  # render figures here while the last runs end
    data["benchmark"] = _benchmark_collect(bench, art)
    jobs.figures(_figures_of("benchmark", art))
    return data, art


#: Time step of the crane simulations of cases I and III [s].
_DT = 0.005


def _frame(model, art):
    """Assemble the frame (into ``art``); its top-beam geometry."""
    from ..fe.assemble import assemble

    fr = model.frame
    art.update(model=model, fem=assemble(fr))
    x0_beam = float(fr.top_beam_x[0])
    return {"L": float(fr.top_beam_length), "s_cp": float(fr.nodes[fr.cp_node][0]) - x0_beam}


def _simulators(fem, crane, geo):
    """The crane simulators of cases I and III, built before they run.

    Building a flexible simulator starts the compilation of its coupling passes on
    :mod:`gantryctl.compiled`'s threads when the cache misses them, and the first step
    waits for them. Built here, before the modal analysis and case II, they compile
    while those run; case III's full model first (its fused pass is the largest library
    the demo compiles), then case I's full and frame models. A warm cache only loads.
    """
    from ..params import Drive
    from ..simulators import FECrane, RigidCrane

    hold = Drive("acceleration")  # a_x = 0: the trolley stays at c_p (case I)
    full3 = FECrane(fem, crane, _DT, flexibility="full")
    case1 = {"rigid": RigidCrane(crane, _DT, drive=hold, rigid_cable=True),
             "cable": RigidCrane(crane, _DT, drive=hold),
             "full": FECrane(fem, crane, _DT, drive=hold, flexibility="full"),
             "frame": FECrane(fem, crane, _DT, drive=hold, flexibility="frame")}
    case1 = {lab: case1[lab] for lab in ("rigid", "cable", "frame", "full")}  # the table's order
    return {"case1": case1, "case3": {"full": full3,
                                      "rigid": RigidCrane(crane, _DT, rigid_cable=True, length=geo["L"])}}


def _modal(data, art, model, geo, n_modes):
    """Modal analysis of the frame (thesis Table 5.1)."""
    from ..fe.assemble import modal_analysis

    modes = modal_analysis(art["fem"], n_modes)
    data["model"] = model.name
    data["top_beam_length_m"] = _r(geo["L"])
    data["cp_position_m"] = _r(geo["s_cp"])
    data["modes"] = {"frequency_hz": [_r(f) for f in modes.frequencies_hz], "type": list(modes.types),
                     "m_eff_x": [_r(v) for v in modes.mass_shares[:, 0]],
                     "m_eff_y": [_r(v) for v in modes.mass_shares[:, 1]],
                     "m_eff_z": [_r(v) for v in modes.mass_shares[:, 2]]}
    art["modes"] = modes


def _case2(data, art, crane, geo, short):
    """Load case II: the payload mass crossing the top beam, as a force and as a mass."""
    from ..loads import ConstantVelocity
    from ..simulate import simulate_moving_load

    speed = 1.0
    w = crane.m_p * crane.g
    traj = ConstantVelocity(0.0, speed)
    dt2 = 0.01 if short else 0.005
    case2, runs2 = {}, {}
    for kind, kw in (("moving force", {"force": (0.0, -w, 0.0)}), ("moving mass", {"mass": crane.m_p})):
        r = simulate_moving_load(art["fem"], traj, dt=dt2, t_end=geo["L"] / speed - 1e-6, progress=False, **kw)
        dy = float(np.abs(r["cp_y"]).max())
        sy = float(np.abs(r["cp_static_y"]).max())
        case2[kind] = {"peak_cp_y_mm": _r(1e3 * dy), "static_cp_y_mm": _r(1e3 * sy), "daf": _r(dy / sy)}
        runs2[kind] = r
    data["case2"] = {"mass_kg": _r(crane.m_p), "speed_m_s": _r(speed), "dt_s": dt2, "runs": case2}
    art["case2"] = runs2


def _case1(data, art, sims1, geo, t1, model):
    """Load case I: the crane at c_p, 5 deg initial swing, the four models (Table 5.5)."""
    from ..params import Initial

    ini1 = Initial(x_T=geo["s_cp"], theta=math.radians(5.0), phi=math.radians(5.0))
    runs1 = {lab: _tagged(sim.run(ini1, t1, inputs=lambda t: 0.0), f"case1_{lab}", model)
             for lab, sim in sims1.items()}
    rig = runs1["rigid"]
    case1 = {}
    for lab, r in runs1.items():
        case1[lab] = {"f_theta_hz": _r(_peak_hz(r, "theta")), "f_phi_hz": _r(_peak_hz(r, "phi")),
                      "max_abs_dtheta_deg": _r(np.degrees(np.max(np.abs(r["theta"] - rig["theta"])))),
                      "max_abs_cp_y_mm": _r(1e3 * np.max(np.abs(r["cp_y"])))}
    data["case1"] = {"t_end_s": t1, "dt_s": _DT, "theta0_deg": 5.0, "phi0_deg": 5.0, "runs": case1}
    art["case1"] = runs1


def _case3(data, art, sims3, crane, geo, t3, model):
    """Load case III: a bang-bang move of 6 m in 13 s, full flexibility against the rigid crane."""
    from ..cases import BangBang
    from ..params import Initial

    bb = BangBang.for_distance(6.0, crane.m_T + crane.m_p, 13.0)
    x0 = 1.0
    ini3 = Initial(x_T=x0)
    full = sims3["full"]
    r3 = _tagged(full.run(ini3, t3, inputs=_Pulse(bb)), "case3_full", model)
    rr = _tagged(sims3["rigid"].run(ini3, t3, inputs=_Pulse(bb)), "case3_rigid", model)
    # static c_p sag under the hanging crane along the travel, for the DAF
    xs = np.linspace(float(np.min(r3["x_T"])), float(np.max(r3["x_T"])), 25)
    st = np.array([full.measure(full.initial_state(Initial(x_T=float(x), frame="static_vertical")), ["cp_y"])[0]
                   for x in xs])
    static_peak = float(np.max(np.abs(st)))

    def row(r, daf):
        return {"final_x_T_m": _r(r["x_T"][-1]), "max_abs_theta_deg": _r(np.degrees(np.abs(r["theta"]).max())),
                "max_abs_cp_x_mm": _r(1e3 * np.abs(r["cp_x"]).max()),
                "max_abs_cp_y_mm": _r(1e3 * np.abs(r["cp_y"]).max()), "daf_cp_y": daf}

    data["case3"] = {
        "distance_m": 6.0, "duration_s": 13.0, "t_end_s": t3, "x0_m": x0, "drive_force_N": _r(bb.force),
        "runs": {"full": row(r3, _r(np.abs(r3["cp_y"]).max() / static_peak)), "rigid": row(rr, None)},
        "max_abs_dtheta_deg": _r(np.degrees(np.max(np.abs(r3["theta"] - rr["theta"])))),
        "static_cp_y_mm": _r(1e3 * static_peak),
    }
    art["case3"] = {"rigid": rr, "full": r3}


def _figures_of(stage, art):
    """The figures of one stage: ``(name, report function, args, kwargs)`` from ``art``."""
    if stage == "modes":
        return [("mode_shapes", "mode_shapes_figure", (art["fem"], art["modes"]),
                 {"n": min(6, len(art["modes"].omega))})]
    if stage == "case2":
        return [("case2_cp", "moving_load_figure", (art["case2"],), {})]
    if stage == "case1":
        return [("case1_histories", "time_histories_figure", (art["case1"], ("theta", "phi", "cp_y")), {}),
                ("case1_spectrum", "spectra_figure", (art["case1"], "theta"), {"fmax": 1.5})]
    if stage == "case3":
        return [("case3_histories", "time_histories_figure",
                 (art["case3"], ("x_T", "theta", "f_drive", "x_T_ddot", "cp_x", "cp_y")), {}),
                ("case3_spectrum", "spectra_figure", (art["case3"], "theta"), {"fmax": 1.5})]
    if stage == "linear":
        return [("bode_family", "bode_family_figure", (art["family"],), {"outputs": ("theta", "cp_x", "cp_y")}),
                ("step_family", "step_family_figure", (art["family"],), {"outputs": ("x_T", "theta", "cp_y")}),
                ("pole_migration", "pole_migration_figure", (art["migrations"],), {"swing_hz": art["swing_hz"]})]
    if stage == "benchmark":
        bm = art.get("benchmark")
        if not bm or not bm["results"]:
            return []
        return [("benchmark_closed_loop", "closed_loop_figure", (bm["results"],),
                 {"target": bm["target"], "styles": bm["styles"], "signals": ("x_T", "theta", "x_T_ddot", "cp_y")})]
    raise ValueError(stage)


#: Stages with figures, in report order.
_FIGURE_STAGES = ("modes", "case2", "case1", "case3", "linear", "benchmark")


def _linear(data, art, fem, crane6, s_cp, L, short):
    from ..controllers.shaping import select_mode
    from ..linearize import linearize, modal_summary, plant_family, pole_migration
    from ..reduce import ReducedPlant, modal_basis

    n_modes = 10
    plant = ReducedPlant(modal_basis(fem, n_modes), crane6, planar=True)
    grid = np.linspace(0.1 * L, 0.9 * L, 9)
    fam = plant_family(plant, grid)
    swing = [select_mode(fam.system(i), "swing") for i in range(len(fam))]
    sys_cp = linearize(plant, s_cp)
    _, wn, _ = modal_summary(sys_cp)
    freqs = sorted({round(float(w) / (2 * math.pi), 6) for w in wn if w > 1e-9})
    mig = [pole_migration(plant, "s", np.linspace(0.05 * L, 0.95 * L, 10 if short else 19)),
           pole_migration(plant, "m_p", np.linspace(50.0, 1200.0, 12)),
           pole_migration(plant, "l_p", np.linspace(0.5, 4.0, 12))]
    sw_cp = select_mode(sys_cp, "swing")
    data["linear"] = {
        "n_modes": n_modes, "n_states": int(sys_cp.nstates), "inputs": list(sys_cp.input_labels),
        "outputs": list(sys_cp.output_labels),
        "at_cp": {"s_m": _r(s_cp), "swing_hz": _r(sw_cp.f_hz), "natural_frequencies_hz": [_r(f) for f in freqs[:8]]},
        "rigid_swing_hz": _r(math.sqrt(crane6.g / crane6.l_p * (1 + crane6.m_p / crane6.m_T)) / (2 * math.pi)),
        "family": {"s_m": [_r(s) for s in grid], "swing_hz": [_r(m.f_hz) for m in swing]},
        "migration": {m.parameter: {"values": [_r(v) for v in m.values],
                                    "swing_hz": [_r(f) for f in _swing_branch(m, sw_cp.f_hz)]} for m in mig},
    }
    art.update(family=fam, migrations=mig, swing_hz=sw_cp.f_hz)


def _swing_branch(m, f0):
    """Frequencies [Hz] of the tracked pole that starts nearest ``f0``."""
    fhz = np.abs(m.poles) / (2 * np.pi)
    up = np.flatnonzero(m.poles[0].imag > 1e-9)
    j = up[np.argmin(np.abs(fhz[0, up] - f0))]
    return fhz[:, j]


def _benchmark_start(jobs, short):
    """Start the chapter 6 benchmark runs on ``jobs`` (if ``gantryctl.design`` is installed).

    One task per design and plant, the flexible runs first (they take longest).
    """
    if importlib.util.find_spec("gantryctl.design") is None:
        return {"skipped": "gantryctl.design is not installed yet: the chapter 6 controller benchmark is left out"}
    design = importlib.import_module("gantryctl.design")
    if not all(hasattr(design, n) for n in ("load_benchmark", "run_benchmark", "with_overrides")):
        return {"skipped": "gantryctl.design has no load_benchmark / run_benchmark: the benchmark is left out"}
    full = design.load_benchmark("benchmark")
    # the thesis' comparison (Table 6.4): ZVDD, PID and FLC with the thesis' own settings, on
    # the rigid and the flexible crane; every transfer has ended by ~12 s, so 15 s runs. The
    # whole benchmark (tuned designs, LQR/LQG, MPC, time-optimal; 30 s) is
    # `gantryctl design benchmark`. --short: the rigid crane only, 12 s.
    keep = tuple(d for d in full.designs if d.basis == "thesis" and d.kind in _THESIS_KINDS) or full.designs[:3]
    bench = design.with_overrides(dataclasses.replace(full, designs=keep), {"t_end": 12.0 if short else 15.0})
    plants = ("rigid",) if short else None
    out = {"full": full, "keep": keep, "bench": bench}
    if not hasattr(design, "run_one"):
        out["rows"] = design.run_benchmark(bench, plants=plants)
        return out
    # one task per design, its flexible run first; the fuzzy design first (its lookup
    # tables make it the longest task), then the others in the file's order
    tasks = [[(d, p) for p in sorted(plants or d.scenario.plants, key=lambda p: p == "rigid")]
             for d in bench.designs]
    tasks.sort(key=lambda t: t[0][0].kind != "fuzzy")
    futures = [jobs.task(_bench_run, t) for t in tasks]
    order = {(d.name, p): i for i, (d, p) in enumerate((d, p) for d in bench.designs
                                                        for p in (plants or d.scenario.plants))}
    out["tasks"] = [[order[(d.name, p)] for d, p in t] for t in tasks]
    out["futures"] = futures
    return out


def _benchmark_collect(started, art):
    """The benchmark's numbers (and its results into ``art``) once its runs are done."""
    if "skipped" in started:
        return {"skipped": started["skipped"]}
    full, keep, bench = started["full"], started["keep"], started["bench"]
    rows = started.get("rows")
    if rows is None:  # back in the benchmark's order (design by design, its plants in order)
        rows = [None] * sum(len(t) for t in started["tasks"])
        for idx, f in zip(started["tasks"], started["futures"]):
            for i, row in zip(idx, f.result()):
                rows[i] = row
    scn = bench.scenario
    results = {r.label: r.result for r in rows if r.result is not None}
    metrics = {r.label: r.metrics for r in rows if r.metrics is not None}
    colors = rp_colors(list(dict.fromkeys(r.design for r in rows)))
    styles = {r.label: (colors[r.design], {"rigid": "--", "flexible": "-"}.get(r.plant, ":")) for r in rows}
    art["benchmark"] = {"results": results, "metrics": metrics, "target": scn.target, "styles": styles}
    return {"name": bench.name, "designs_left_out": [d.name for d in full.designs if d not in keep],
            "target_m": _r(scn.target), "x_start_m": _r(scn.x_start), "t_end_s": _r(scn.t_end),
            "runs": {r.label: {"design": r.design, "plant": r.plant, "failed": bool(r.failed),
                               "metrics": None if r.metrics is None else
                               {k: (_r(v) if isinstance(v, float) else v) for k, v in r.metrics.to_dict().items()}}
                     for r in rows}}


#: Controller kinds of the thesis' chapter 6 comparison (ZVDD, PID, FLC).
_THESIS_KINDS = ("shaper", "pid", "fuzzy")

#: Metrics shown in the benchmark table (keys of ``TransferMetrics.to_dict()``) and units.
_BENCH_COLUMNS = (("transfer_time_s", "s"), ("position_time_s", "s"), ("peak_swing_deg", "deg"),
                  ("residual_swing_deg", "deg"), ("overshoot_m", "m"), ("final_position_error_m", "m"),
                  ("peak_accel_ms2", "m/s^2"), ("peak_force_N", "N"), ("peak_cp_m", "m"), ("cp_daf", "-"))


def rp_colors(labels):
    """One colour per design (the report's palette)."""
    from ..report import model_colors

    return model_colors(labels)


# ----------------------------------------------------------------------------------------
# text and HTML from ``data`` (and the figures from ``art``)
# ----------------------------------------------------------------------------------------
def _f(v, fmt):
    return "-" if v is None else format(v, fmt)


def text_summary(data):
    """The one-screen text summary of ``data``."""
    out = []
    m = data["modes"]
    out.append(f"== 1. Modal analysis of {data['model']}: first modes (thesis Table 5.1: 6.56 axial, "
               f"6.65 lateral, 6.78 Hz vertical)")
    out.append("  " + ", ".join(f"{f:.4f} Hz {t}" for f, t in list(zip(m["frequency_hz"], m["type"]))[:5]))
    c2 = data["case2"]
    out.append(f"== 2. Case II: {c2['mass_kg']:g} kg at {c2['speed_m_s']:g} m/s across the top beam (undamped)")
    for k, v in c2["runs"].items():
        out.append(f"  {k:<13} c_p vertical: peak {v['peak_cp_y_mm']:7.3f} mm, static {v['static_cp_y_mm']:7.3f} mm, "
                   f"DAF {v['daf']:6.3f}")
    c1 = data["case1"]
    out.append(f"== 3. Case I: trolley at c_p, theta0 = phi0 = 5 deg, {c1['t_end_s']:g} s (Table 5.5)")
    out.append(f"  {'model':<7} {'f_theta [Hz]':>12} {'f_phi [Hz]':>11} {'max|dtheta| [deg]':>18} {'max|uy(c_p)| [mm]':>18}")
    for k, v in c1["runs"].items():
        out.append(f"  {k:<7} {_f(v['f_theta_hz'], '12.4f')} {_f(v['f_phi_hz'], '11.4f')} "
                   f"{v['max_abs_dtheta_deg']:18.4f} {v['max_abs_cp_y_mm']:18.4f}")
    out.append("  thesis: rigid 0.4985, cable 0.49, frame 0.495, cable+frame 0.485 Hz (20-s FFT)")
    c3 = data["case3"]
    f3, r3 = c3["runs"]["full"], c3["runs"]["rigid"]
    out.append(f"== 4. Case III: bang-bang {c3['distance_m']:g} m in {c3['duration_s']:g} s "
               f"({c3['drive_force_N']:.1f} N), full flexibility, {c3['t_end_s']:g} s")
    out.append(f"  x_T end {f3['final_x_T_m']:.3f} m (rigid {r3['final_x_T_m']:.3f}); max|theta| "
               f"{f3['max_abs_theta_deg']:.3f} deg (rigid {r3['max_abs_theta_deg']:.3f}); max|dtheta| "
               f"{c3['max_abs_dtheta_deg']:.4f} deg")
    out.append(f"  c_p: max|ux| {f3['max_abs_cp_x_mm']:.3f} mm, max|uy| {f3['max_abs_cp_y_mm']:.3f} mm, "
               f"DAF uy {_f(f3['daf_cp_y'], '.3f')} (static {c3['static_cp_y_mm']:.3f} mm)")
    li = data["linear"]
    out.append(f"== 5. Linear plant (chapter 6 crane, m_p = {data['crane_chapter6']['m_p']:g} kg), "
               f"{li['n_modes']} modes, {li['n_states']} states")
    out.append(f"  at c_p: swing {li['at_cp']['swing_hz']:.4f} Hz (rigid sqrt(g/l (1+m_p/m_T))/2pi = "
               f"{li['rigid_swing_hz']:.4f}); frequencies [Hz] "
               + ", ".join(f"{f:.4f}" for f in li["at_cp"]["natural_frequencies_hz"][:6]))
    sw = li["family"]["swing_hz"]
    out.append(f"  swing along the travel {li['family']['s_m'][0]:g}..{li['family']['s_m'][-1]:g} m: "
               f"{min(sw):.5f}..{max(sw):.5f} Hz")
    b = data["benchmark"]
    if "skipped" in b:
        out.append(f"== 6. Chapter 6 benchmark: skipped ({b['skipped']})")
    else:
        out.append(f"== 6. Chapter 6 benchmark ({b['name']}): {b['x_start_m']:g} -> {b['target_m']:g} m, "
                   f"{b['t_end_s']:g} s")
        for lab, run in b["runs"].items():
            mt = run["metrics"] or {}
            state = "FAILED" if run["failed"] else ("arrived" if mt.get("arrived") else "not arrived")
            out.append(f"  {lab:<24} {state:<11} transfer {_f(mt.get('transfer_time_s'), '6.2f')} s, residual swing "
                       f"{_f(mt.get('residual_swing_deg'), '.3g')} deg, peak swing {_f(mt.get('peak_swing_deg'), '.3f')} deg")
        if b.get("designs_left_out"):
            # the thesis' printed settings do not reach the target (docs/control_benchmark.md):
            # say where the tuned designs, which do, are
            out.append(f"  (the thesis' printed settings; the other designs, {', '.join(b['designs_left_out'])}: "
                       f"gantryctl design benchmark, docs/control_benchmark.md)")
    return "\n".join(out)


def build_report(data, art, out_dir, images=None, *, svg=False):
    """The HTML report of the demo: the tables from ``data``, the figures from ``art``.

    ``images`` (figure name -> format -> bytes, from :meth:`_Jobs.finish`) holds the
    figures already rendered; by default they are drawn here from ``art``. ``svg``: the
    page links an SVG copy of each figure (``--svg``).
    """
    from .. import report as rp

    if images is None:
        images = _render_figures(art, svg)
    rep = rp.HTMLReport(f"gantryctl demo: {data['model']}", svg=svg,
                        subtitle=f"gantryctl {data['gantryctl']}; "
                                 + ("short run (--short)" if data["short"] else "thesis durations")
                                 + "; SI units, x along the top beam, y up, z lateral")
    _report_modal(rep, data, images)
    _report_case2(rep, data, images)
    _report_case1(rep, data, images)
    _report_case3(rep, data, images)
    _report_linear(rep, data, images)
    _report_benchmark(rep, data, art, images)
    rep.data(data)
    page = rep.write(out_dir)
    _save_runs(art, out_dir)
    return page


def _render_figures(art, svg):
    """Draw every figure of the report here, in this process.

    For callers without the demo's job queue (a report rebuilt from saved ``art``);
    :func:`run` renders them on its workers instead.

    Parameters
    ----------
    art : dict
        The result objects of :func:`compute`.
    svg : bool
        PNG and SVG (``--svg``), else PNG only.

    Returns
    -------
    dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    jobs = _Jobs(1, ("png", "svg") if svg else ("png",))
    for stage in _FIGURE_STAGES:
        jobs.figures(_figures_of(stage, art))
    return jobs.finish()


def _figure(rep, images, name, caption):
    """Put one rendered figure on the page (its SVG too when it was rendered).

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    name : str
        The figure's name (key of ``images`` and its file name).
    caption : str
        The caption under the figure.
    """
    img = images[name]
    rep.image(name, img["png"], img.get("svg"), caption=caption)


def _report_modal(rep, data, images):
    """Section 1: the modal analysis of the framework (thesis Table 5.1).

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    data : dict
        The summary numbers of :func:`compute`; reads ``data["modes"]``.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    m = data["modes"]
    rep.section("1. Modal analysis of the framework",
                "Thesis Table 5.1 (first three): 6.56 Hz axial, 6.65 Hz lateral, 6.78 Hz vertical.")
    rep.table(["mode", "f [Hz]", "type", "m_eff x [-]", "m_eff y [-]", "m_eff z [-]"],
              [[i + 1, f, t, a, b, c] for i, (f, t, a, b, c) in
               enumerate(zip(m["frequency_hz"], m["type"], m["m_eff_x"], m["m_eff_y"], m["m_eff_z"]))],
              caption="Natural frequencies, mode types, effective-mass shares", table_id="modes")
    _figure(rep, images, "mode_shapes", "The first mode shapes on the 3D frame")


def _report_case2(rep, data, images):
    """Section 2: load case II, the payload mass crossing the top beam.

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    data : dict
        The summary numbers of :func:`compute`; reads ``data["case2"]``.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    c2 = data["case2"]
    rep.section("2. Load case II: moving loads",
                f"{c2['mass_kg']:g} kg crossing the top beam at {c2['speed_m_s']:g} m/s, undamped frame.")
    rep.table(["load", "peak |uy(c_p)| [mm]", "static peak [mm]", "DAF [-]"],
              [[k, v["peak_cp_y_mm"], v["static_cp_y_mm"], v["daf"]] for k, v in c2["runs"].items()],
              table_id="case2")
    _figure(rep, images, "case2_cp", "c_p vertical displacement, dynamic and static")


def _report_case1(rep, data, images):
    """Section 3: load case I, the crane at c_p, rigid against flexible (thesis Table 5.5).

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    data : dict
        The summary numbers of :func:`compute`; reads ``data["case1"]``.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    c1 = data["case1"]
    rep.section("3. Load case I: the crane at c_p, rigid vs flexible",
                f"theta0 = phi0 = {c1['theta0_deg']:g} deg, {c1['t_end_s']:g} s; thesis Table 5.5: rigid 0.4985, "
                "cable 0.49, frame 0.495, cable+frame 0.485 Hz.")
    rep.table(["model", "f_theta [Hz]", "f_phi [Hz]", "max |theta - theta_rigid| [deg]", "max |uy(c_p)| [mm]"],
              [[k, v["f_theta_hz"], v["f_phi_hz"], v["max_abs_dtheta_deg"], v["max_abs_cp_y_mm"]]
               for k, v in c1["runs"].items()], table_id="case1")
    _figure(rep, images, "case1_histories", "Swing angles and the c_p deflection (rigid model dashed)")
    _figure(rep, images, "case1_spectrum", "Spectrum of the in-plane swing, peaks labelled")


def _report_case3(rep, data, images):
    """Section 4: load case III, a bang-bang move, full flexibility against the rigid crane.

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    data : dict
        The summary numbers of :func:`compute`; reads ``data["case3"]``.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    c3 = data["case3"]
    rep.section("4. Load case III: a bang-bang move",
                f"{c3['drive_force_N']:.1f} N bang-bang over {c3['distance_m']:g} m in {c3['duration_s']:g} s "
                f"from x_T = {c3['x0_m']:g} m; {c3['t_end_s']:g} s.")
    rep.table(["model", "final x_T [m]", "max |theta| [deg]", "max |ux(c_p)| [mm]", "max |uy(c_p)| [mm]", "DAF uy [-]"],
              [[k, v["final_x_T_m"], v["max_abs_theta_deg"], v["max_abs_cp_x_mm"], v["max_abs_cp_y_mm"], v["daf_cp_y"]]
               for k, v in c3["runs"].items()], table_id="case3")
    _figure(rep, images, "case3_histories", "Trolley, swing, drive force and c_p (rigid model dashed)")
    _figure(rep, images, "case3_spectrum", "Spectrum of the swing during and after the move")


def _report_linear(rep, data, images):
    """Section 5: the linear plant of the chapter 6 crane along the travel.

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    data : dict
        The summary numbers of :func:`compute`; reads ``data["linear"]`` and
        ``data["crane_chapter6"]``.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    li = data["linear"]
    rep.section("5. The linear plant along the travel",
                f"Chapter 6 crane (m_p = {data['crane_chapter6']['m_p']:g} kg), planar swing, "
                f"{li['n_modes']} frame modes, {li['n_states']} states; input {', '.join(li['inputs'])}.")
    rep.table(["trolley position s [m]", "swing frequency [Hz]"],
              [[s, f] for s, f in zip(li["family"]["s_m"], li["family"]["swing_hz"])],
              caption=f"Swing pole along the travel (rigid crane: {li['rigid_swing_hz']} Hz)", table_id="linear")
    rep.table(["parameter", "values", "swing frequency [Hz]"],
              [[p, f"{v['values'][0]:g}..{v['values'][-1]:g}", f"{min(v['swing_hz']):.6g}..{max(v['swing_hz']):.6g}"]
               for p, v in li["migration"].items()], caption="Swing pole over the sweeps", table_id="migration")
    _figure(rep, images, "bode_family", "Bode diagrams, colour = trolley position")
    _figure(rep, images, "step_family", "Step responses, colour = trolley position")
    _figure(rep, images, "pole_migration", "Poles along the travel, over payload mass and cable length")


def _report_benchmark(rep, data, art, images):
    """Section 6: the chapter 6 controller benchmark (or why it was skipped).

    Parameters
    ----------
    rep : gantryctl.report.HTMLReport
        The page being written.
    data : dict
        The summary numbers of :func:`compute`; reads ``data["benchmark"]``.
    art : dict
        The result objects of :func:`compute`; reads ``art["benchmark"]`` unless the
        benchmark was skipped.
    images : dict of str to dict
        Rendered images by figure name (format -> bytes).
    """
    b = data["benchmark"]
    rep.section("6. Chapter 6 controller benchmark")
    if "skipped" in b:
        rep.paragraph(f"Skipped: {b['skipped']}.", note=True)
        return
    bm = art["benchmark"]
    rep.paragraph(f"Benchmark {b['name']!r} (designs/benchmark.toml), the thesis' designs (Table 6.4): transfer "
                  f"from {b['x_start_m']:g} m to {b['target_m']:g} m, {b['t_end_s']:g} s; metrics as defined in "
                  "docs/metrics.md. The other designs (" + (", ".join(b["designs_left_out"]) or "none")
                  + ") run with `gantryctl design benchmark`.")
    rep.table(["run", "status"] + [f"{k} [{u}]" for k, u in _BENCH_COLUMNS],
              [[lab, "FAILED" if run["failed"] else ("arrived" if (run["metrics"] or {}).get("arrived")
                                                     else "not arrived")]
               + [(run["metrics"] or {}).get(k) for k, _ in _BENCH_COLUMNS] for lab, run in b["runs"].items()],
              caption="Transfer metrics of every design on every plant", table_id="benchmark")
    # no run left a result: _figures_of queued no figure, so ``images`` has none to show
    if bm["results"]:
        _figure(rep, images, "benchmark_closed_loop",
                "Closed-loop transfers: one colour per design; rigid crane dashed, flexible solid")


def _save_runs(art, out_dir):
    """Save the runs of cases I and III beside the page, under ``results/``.

    Saved as ``.npz`` so that ``gantryctl report`` can redraw them without rerunning the demo.

    Parameters
    ----------
    art : dict
        The result objects of :func:`compute`; reads ``art["case1"]`` and ``art["case3"]``.
    out_dir : str or pathlib.Path
        The report directory (already written by :meth:`HTMLReport.write`).
    """
    rdir = Path(out_dir) / "results"
    rdir.mkdir(exist_ok=True)
    for case in ("case1", "case3"):
        for lab, r in art[case].items():
            r.save(rdir / f"{case}_{lab}.npz")


def _preload(short):
    """Import what every process needs before the workers are forked (they share it)."""
    import matplotlib.figure  # noqa: F401
    from matplotlib.backends import backend_agg, backend_svg  # noqa: F401
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401

    from .. import report, simulate, simulators  # noqa: F401
    if importlib.util.find_spec("gantryctl.design") is not None:
        importlib.import_module("gantryctl.design")
    # the linear plants are control.StateSpace objects and the PID designs use it: one import
    # here instead of one in every process that needs it
    import control  # noqa: F401


def run(args):
    """Run ``gantryctl demo``."""
    from ..report import check_output_dir

    t0 = time.perf_counter()
    out = check_output_dir(args.out, field="--out")
    prog = _Progress(8, enabled=not args.no_progress)
    workers = _workers_default() if args.workers is None else args.workers
    if workers < 1:
        from ..errors import GantryError

        raise GantryError("need at least one worker", field="--workers", value=workers, expected=">= 1")
    jobs = None
    from .. import compiled

    tier = dict(compiled._TIER)
    # a fresh cache: -O0 libraries now (~4x less gcc time), the -O1 ones after the demo
    compiled.tiered(True)
    try:
        prog.stage("0/6 loading")
        _preload(args.short)
        jobs = _Jobs(workers if workers > 1 else 1, ("png", "svg") if args.svg else ("png",))
        data, art = compute(args, prog, jobs)
        summary_s = round(time.perf_counter() - t0, 2)
        if not args.json:
            prog.stage("figures")
            if prog.bar is not None:
                prog.bar.clear()
            print(text_summary(data), flush=True)
            if "skipped" in data["benchmark"]:
                print(f"note: {data['benchmark']['skipped']}", flush=True)
        prog.stage("rendering the figures")
        images = jobs.finish()
        prog.stage("writing the report")
        page = build_report(data, art, out, images, svg=args.svg)
    finally:
        if jobs is not None:
            jobs.close()
        prog.close()
        compiled._TIER.update(tier)
    data["report"] = str(page)
    data["summary_s"] = summary_s
    data["runtime_s"] = round(time.perf_counter() - t0, 2)
    data["stage_seconds"] = {k: v for k, v in prog.seconds.items() if k is not None}
    if args.json:
        print(json.dumps(data, indent=1))
        if "skipped" in data["benchmark"]:
            print(f"note: {data['benchmark']['skipped']}", file=sys.stderr)
        return 0
    print(f"\nreport: {page}  (numbers in {summary_s:.1f} s, report done in {data['runtime_s']:.1f} s)")
    return 0
