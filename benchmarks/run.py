"""Benchmark harness: a registry of entries, timing helpers, a table and a JSON record.

An entry is a function ``f(settings) -> list[dict]`` registered with :func:`register`
in any module of the ``benchmarks`` package (modules are discovered, so a new file is
all it takes). Each returned row is a flat dict; the harness knows these keys:

``case``            what was measured (str, required)
``dofs``            problem size, e.g. free DOFs (int), used for the scaling fit
``time_s``          gantryctl time [s], the median of ``settings.repeats`` runs
``baseline``        name of the reference implementation (str)
``baseline_time_s`` reference time [s], measured in the same run on the same problem
``notes``           one line for the table (str)

A baseline is timed **alternately** with gantryctl (A B A B ..., :func:`paired_times`,
:func:`paired_many`), and the row's speed-up is the median (and the min) of the
per-repeat ratios ``B_i / A_i``: a load spike from another process hits one pair, not
one side. ``Paired.row()`` gives the keys ``time_s``, ``baseline_time_s``,
``speedup_median``, ``speedup_min``, ``speedup_max``, ``time_min_s``,
``baseline_time_min_s`` and ``pairs``. A row with a baseline but no pairs is marked
unpaired. ``us_per_dof`` is added by the harness; any other keys go to the JSON as they
are. Timings are single-threaded: the BLAS and OpenMP pools are pinned to one thread
by the package (``benchmarks/__init__.py``), before numpy is imported, and again with
threadpoolctl while the entries run.

A module of the package that registers nothing but defines ``run()`` is registered
under its own name: ``run(settings)`` (or ``run(repeats=..., quick=...)``, whichever
its signature takes) returning a row dict, a list of rows, or a dict with ``rows``.
"""

from __future__ import annotations

import os

# before numpy is imported anywhere in this process
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import importlib  # noqa: E402
import importlib.metadata as _md  # noqa: E402
import json  # noqa: E402
import pkgutil  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import asdict, dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_info, threadpool_limits  # noqa: E402

__all__ = ["Settings", "Benchmark", "REGISTRY", "register", "discover", "median_time", "paired_times",
           "paired_many", "Paired", "run", "main", "markdown", "machine_info"]

RESULTS_DIR = Path(__file__).resolve().parent / "results"
_SKIP_MODULES = {"run", "__main__"}


@dataclass(frozen=True)
class Settings:
    """Options passed to every entry (no global configuration).

    Attributes
    ----------
    repeats : int
        Timed repetitions per measurement; the median is reported.
    quick : bool
        Smaller problems and fewer repetitions, for a smoke run.
    """

    repeats: int = 7
    quick: bool = False


@dataclass(frozen=True)
class Benchmark:
    """A registered entry: ``func(settings)`` returns a list of row dicts."""

    name: str
    func: Callable[[Settings], list]
    description: str = ""


#: Registered entries, in registration order.
REGISTRY: list[Benchmark] = []


def register(name, description=""):
    """Decorator adding ``func(settings) -> list[dict]`` to :data:`REGISTRY` as ``name``."""

    def deco(func):
        if any(b.name == name for b in REGISTRY):
            raise ValueError(f"benchmark {name!r} is registered twice")
        REGISTRY.append(Benchmark(name, func, description or (func.__doc__ or "").strip().split("\n")[0]))
        return func

    return deco


def _rows_of(out):
    """Rows from what a module's ``run()`` returned (a row, a list of rows, ``{"rows": ...}``)."""
    if isinstance(out, dict):
        if isinstance(out.get("rows"), list):
            return list(out["rows"])
        if "case" in out:
            return [out]
        return [{"case": str(k), **v} if isinstance(v, dict) else {"case": str(k), "value": v}
                for k, v in out.items()]
    return list(out or [])


def _module_entry(mod, name):
    """An entry calling ``mod.run`` with the settings its signature accepts."""
    import inspect

    fn = mod.run
    params = inspect.signature(fn).parameters

    def entry(settings):
        if "settings" in params or (len(params) == 1 and "repeats" not in params and "quick" not in params):
            out = fn(settings)
        else:
            kw = {k: getattr(settings, k) for k in ("repeats", "quick") if k in params}
            out = fn(**kw)
        return _rows_of(out)

    doc = (mod.__doc__ or fn.__doc__ or name).strip().split("\n")[0]
    return entry, doc


def discover():
    """Import every module of the ``benchmarks`` package.

    Modules register their entries with :func:`register`; one that registers nothing
    but has a ``run()`` function is registered under its module name.

    Returns
    -------
    list of Benchmark
    """
    pkg = importlib.import_module(__package__ or "benchmarks")
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name in _SKIP_MODULES or info.name.startswith("_"):
            continue
        before = len(REGISTRY)
        mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
        if len(REGISTRY) == before and callable(getattr(mod, "run", None)) \
                and not any(b.name == info.name for b in REGISTRY):
            entry, doc = _module_entry(mod, info.name)
            REGISTRY.append(Benchmark(info.name, entry, doc))
    return REGISTRY


def median_time(fn, repeats, *, warmup=1):
    """Median wall time [s] of ``fn()`` over ``repeats`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(max(int(repeats), 1)):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


class Paired(tuple):
    """Alternated timings of gantryctl (``a``) and a baseline (``b``).

    Unpacks as ``(median a, median b)``; ``ratios`` are the per-repeat ``b_i / a_i``.

    Parameters
    ----------
    a, b : sequence of float
        Wall times [s] of the two sides, repeat by repeat (same length).
    """

    def __new__(cls, a, b):
        self = super().__new__(cls, (statistics.median(a), statistics.median(b)))
        self.a, self.b = list(a), list(b)
        self.ratios = [tb / ta for ta, tb in zip(self.a, self.b)]
        return self

    @property
    def speedup_median(self):
        """Median of the per-repeat ratios ``b_i / a_i``."""
        return statistics.median(self.ratios)

    @property
    def speedup_min(self):
        """Smallest per-repeat ratio."""
        return min(self.ratios)

    def row(self):
        """The row keys of this measurement (times, ratios, number of pairs).

        Returns
        -------
        dict
        """
        return {"time_s": self[0], "baseline_time_s": self[1], "time_min_s": min(self.a),
                "baseline_time_min_s": min(self.b), "speedup_median": self.speedup_median,
                "speedup_min": self.speedup_min, "speedup_max": max(self.ratios), "pairs": len(self.ratios)}


def paired_times(fn, ref, repeats, *, warmup=1):
    """Time ``fn`` and ``ref`` alternately (A B A B ...) so that load drifts hit both.

    Parameters
    ----------
    fn, ref : callable
        gantryctl's side and the baseline (no arguments).
    repeats : int
        Timed pairs.
    warmup : int
        Untimed pairs first.

    Returns
    -------
    Paired
        Unpacks as (median of fn, median of ref); per-repeat ratios in ``.ratios``.
    """
    return paired_many({"a": fn}, ref, repeats, warmup=warmup)["a"]


def paired_many(fns, ref, repeats, *, warmup=1):
    """Several gantryctl variants against one (slow) baseline, in turn: A1 A2 .. B, A1 A2 .. B, ...

    Parameters
    ----------
    fns : dict
        Name -> callable (gantryctl variants).
    ref : callable
        The baseline, run once per round.
    repeats : int
        Timed rounds.
    warmup : int
        Untimed rounds first.

    Returns
    -------
    dict
        Name -> :class:`Paired` against the same round's baseline time.
    """
    for _ in range(warmup):
        for f in fns.values():
            f()
        ref()
    ts = {k: [] for k in fns}
    tb = []
    for _ in range(max(int(repeats), 1)):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            ts[k].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref()
        tb.append(time.perf_counter() - t0)
    return {k: Paired(v, tb) for k, v in ts.items()}


def _version(dist):
    try:
        return _md.version(dist)
    except _md.PackageNotFoundError:
        return None


def _gcc_version():
    import shutil
    import subprocess

    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=10).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError):
        return None


def machine_info():
    """Where the numbers came from: CPU model, core counts, library versions, BLAS threads.

    Returns
    -------
    dict
    """
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count()
    try:
        load = os.getloadavg()
    except (AttributeError, OSError):
        load = None
    pools = [{"api": p.get("internal_api"), "version": p.get("version"), "threads": p.get("num_threads")}
             for p in threadpool_info()]
    return {
        "cpu": cpu, "nproc": os.cpu_count(), "cores_available": cores, "platform": platform.platform(),
        "python": platform.python_version(), "load_average_at_start": load, "compiler": _gcc_version(),
        "versions": {d: _version(d) for d in ("gantryctl", "numpy", "scipy", "casadi", "control", "openseespy",
                                              "scikit-fuzzy", "dask")},
        "thread_pools": pools,
    }


def _finish_row(name, row):
    row = {"benchmark": name, **row}
    t, tb, n = row.get("time_s"), row.get("baseline_time_s"), row.get("dofs")
    if t and tb:
        if row.get("speedup_median") is None:
            row["speedup_median"] = tb / t
            row.setdefault("pairs", 0)  # not alternated: the two sides saw different loads
        row["speedup"] = row["speedup_median"]
    if t and n:
        row["us_per_dof"] = 1e6 * t / n
    if tb and n:
        row["baseline_us_per_dof"] = 1e6 * tb / n
    return row


def scaling(rows):
    """Fitted exponent p of time ~ dofs^p per benchmark (gantryctl and baseline).

    Parameters
    ----------
    rows : list of dict

    Returns
    -------
    dict
    """
    out = {}
    for name in dict.fromkeys(r["benchmark"] for r in rows):
        rs = [r for r in rows if r["benchmark"] == name and r.get("dofs")]
        fit = {}
        for key, label in (("time_s", "exponent"), ("baseline_time_s", "baseline_exponent")):
            pts = [(r["dofs"], r[key]) for r in rs if r.get(key)]
            if len({p[0] for p in pts}) >= 2:
                x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
                fit[label] = float(np.polyfit(x, y, 1)[0])
        if fit:
            out[name] = fit
    return out


def _fmt_t(t):
    if not t:
        return "-"
    return f"{1e3 * t:.3g}" if t < 1 else f"{1e3 * t:.0f}"


def _cells(r):
    sp = r.get("speedup_median")
    if sp:
        med = f"{sp:.3g}x"
        mn = f"{r['speedup_min']:.3g}x" if r.get("speedup_min") else "-"
        if not r.get("pairs"):
            med += " (unpaired)"
    else:
        med = mn = "-"
    return (r["benchmark"], r["case"], str(r.get("dofs", "-")), _fmt_t(r.get("time_s")),
            _fmt_t(r.get("baseline_time_s")), med, mn, str(r.get("pairs", "-")) if sp else "-",
            r.get("notes", ""))


_HEAD = ("benchmark", "case", "DOFs", "gantryctl [ms]", "baseline [ms]", "speed-up (median)", "min", "pairs",
         "notes")


def table(rows):
    """Plain-text table of the rows (times are medians; speed-ups per-pair ratios).

    Parameters
    ----------
    rows : list of dict

    Returns
    -------
    str
    """
    body = [_cells(r) for r in rows]
    w = [max([len(h)] + [len(b[i]) for b in body]) for i, h in enumerate(_HEAD)]

    def line(cells):
        return "  ".join(c.ljust(w[i]) if i in (0, 1, 8) else c.rjust(w[i]) for i, c in enumerate(cells))

    return "\n".join([line(_HEAD), line(["-" * k for k in w])] + [line(b) for b in body])


def machine_line(m):
    """One sentence naming the machine and the library versions of a result.

    Parameters
    ----------
    m : dict
        :func:`machine_info`.

    Returns
    -------
    str
    """
    v = m.get("versions", {})
    load = m.get("load_average_at_start")
    parts = [f"{m.get('cpu')}, nproc {m.get('nproc')} ({m.get('cores_available')} available)",
             f"Python {m.get('python')}"] + [f"{k} {v[k]}" for k in ("numpy", "scipy", "casadi", "control",
                                                                     "openseespy") if v.get(k)]
    if m.get("compiler"):
        parts.append(m["compiler"])
    text = ", ".join(parts) + "; BLAS/OpenMP 1 thread"
    if load:
        text += f"; load average at start {load[0]:.1f}"
    return text


def markdown(result):
    """The result as a Markdown section: the machine, the settings and the table.

    Parameters
    ----------
    result : dict
        What :func:`run` returns.

    Returns
    -------
    str
    """
    st = result["settings"]
    lines = [f"Generated {result['generated']} by `python -m benchmarks"
             + (" --quick" if st.get("quick") else "") + f" --repeats {st.get('repeats')}`"
             + (f" --only {' --only '.join(result['only'])}" if result.get("only") else "") + ".",
             "", f"Machine: {machine_line(result['machine'])}.", "",
             "| " + " | ".join(_HEAD) + " |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in result["rows"]:
        c = list(_cells(r))
        c[8] = c[8].replace("|", "\\|")
        lines.append("| " + " | ".join(c) + " |")
    for name, fit in result["scaling"].items():
        lines.append("")
        lines.append(f"Scaling {name}: time ~ DOFs^p, " + ", ".join(f"{k} {v:.2f}" for k, v in fit.items()) + ".")
    return "\n".join(lines) + "\n"


README_BEGIN = "<!-- results: begin (written by python -m benchmarks --readme) -->"
README_END = "<!-- results: end -->"


def update_readme(result, path=None):
    """Replace the results section of ``benchmarks/README.md`` with :func:`markdown`.

    Parameters
    ----------
    result : dict
        What :func:`run` returns.
    path : Path, optional
        The README (default ``benchmarks/README.md``).
    """
    path = Path(path) if path is not None else Path(__file__).resolve().parent / "README.md"
    text = path.read_text()
    block = f"{README_BEGIN}\n{markdown(result)}{README_END}"
    if README_BEGIN in text and README_END in text:
        pre, rest = text.split(README_BEGIN, 1)
        text = pre + block + rest.split(README_END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n## Latest results\n\n" + block + "\n"
    path.write_text(text)


def run(settings: Settings, only=()):
    """Run the registered entries (those whose name contains one of ``only``, if given)."""
    discover()
    chosen = [b for b in REGISTRY if not only or any(s in b.name for s in only)]
    rows = []
    machine = machine_info()  # the load average before the entries add theirs
    with threadpool_limits(limits=1):
        for b in chosen:
            print(f"running {b.name}: {b.description}", file=sys.stderr, flush=True)
            try:
                rows.extend(_finish_row(b.name, r) for r in b.func(settings))
            except Exception as exc:  # one broken entry must not lose the others' figures
                import traceback

                traceback.print_exc()
                rows.append({"benchmark": b.name, "case": "FAILED", "notes": f"{type(exc).__name__}: {exc}"})
    return {
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine,
        "settings": asdict(settings),
        "benchmarks": {b.name: b.description for b in chosen},
        "only": list(only),
        "rows": rows,
        "scaling": scaling(rows),
    }


def main(argv=None):
    """Command line: ``python -m benchmarks [--quick] [--repeats N] [--only NAME] [--out FILE]``."""
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=None, help="timed repetitions (median reported; default 7, quick 3)")
    p.add_argument("--quick", action="store_true", help="small problems only (smoke run)")
    p.add_argument("--only", action="append", default=[], help="run entries whose name contains this (repeatable)")
    p.add_argument("--list", action="store_true", help="list the registered entries and exit")
    p.add_argument("--out", type=Path, default=RESULTS_DIR / "latest.json", help="JSON output file")
    p.add_argument("--readme", action="store_true",
                   help="write the table and the machine into benchmarks/README.md's results section")
    args = p.parse_args(argv)
    if args.list:
        for b in discover():
            print(f"{b.name:<24} {b.description}")
        return 0
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 7)
    if repeats < 1:
        p.error("--repeats must be >= 1")
    result = run(Settings(repeats=repeats, quick=args.quick), only=tuple(args.only))
    print(table(result["rows"]))
    for name, fit in result["scaling"].items():
        parts = [f"{k} {v:.2f}" for k, v in fit.items()]
        print(f"scaling {name}: time ~ DOFs^p, " + ", ".join(parts))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(markdown(result))
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")
    if args.readme:
        update_readme(result)
        print("updated benchmarks/README.md")
    return 0
