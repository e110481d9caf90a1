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

``speedup = baseline_time_s / time_s`` and ``us_per_dof`` are added by the harness;
any other keys go to the JSON as they are. Timings are single-threaded: the BLAS and
OpenMP pools are pinned to one thread here, before numpy is imported, and again with
threadpoolctl while the entries run.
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
           "run", "main"]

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


def discover():
    """Import every entry module of the ``benchmarks`` package (they register themselves)."""
    pkg = importlib.import_module(__package__ or "benchmarks")
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name not in _SKIP_MODULES and not info.name.startswith("_"):
            importlib.import_module(f"{pkg.__name__}.{info.name}")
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


def paired_times(fn, ref, repeats, *, warmup=1):
    """Median times [s] of ``fn`` and ``ref``, run alternately so load drifts hit both."""
    for _ in range(warmup):
        fn()
        ref()
    a, b = [], []
    for _ in range(max(int(repeats), 1)):
        t0 = time.perf_counter()
        fn()
        t1 = time.perf_counter()
        ref()
        t2 = time.perf_counter()
        a.append(t1 - t0)
        b.append(t2 - t1)
    return statistics.median(a), statistics.median(b)


def _version(dist):
    try:
        return _md.version(dist)
    except _md.PackageNotFoundError:
        return None


def machine_info():
    """Where the numbers came from: CPU, core count, library versions, BLAS threads."""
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
    pools = [{"api": p.get("internal_api"), "version": p.get("version"), "threads": p.get("num_threads")}
             for p in threadpool_info()]
    return {
        "cpu": cpu, "cores_available": cores, "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": {d: _version(d) for d in ("gantryctl", "numpy", "scipy", "openseespy")},
        "thread_pools": pools,
    }


def _finish_row(name, row):
    row = {"benchmark": name, **row}
    t, tb, n = row.get("time_s"), row.get("baseline_time_s"), row.get("dofs")
    if t and tb:
        row["speedup"] = tb / t
    if t and n:
        row["us_per_dof"] = 1e6 * t / n
    if tb and n:
        row["baseline_us_per_dof"] = 1e6 * tb / n
    return row


def scaling(rows):
    """Fitted exponent p of time ~ dofs^p per benchmark (gantryctl and baseline)."""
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


def _fmt_ms(t):
    return "-" if not t else f"{1e3 * t:.2f}"


def table(rows):
    """Plain-text table of the rows."""
    head = ("benchmark", "case", "DOFs", "gantryctl [ms]", "baseline [ms]", "speed-up", "us/DOF", "notes")
    body = []
    for r in rows:
        body.append((r["benchmark"], r["case"], str(r.get("dofs", "-")), _fmt_ms(r.get("time_s")),
                     _fmt_ms(r.get("baseline_time_s")),
                     f"{r['speedup']:.1f}x" if r.get("speedup") else "-",
                     f"{r['us_per_dof']:.1f}" if r.get("us_per_dof") else "-", r.get("notes", "")))
    w = [max([len(h)] + [len(b[i]) for b in body]) for i, h in enumerate(head)]

    def line(cells):
        return "  ".join(c.ljust(w[i]) if i in (0, 1, 7) else c.rjust(w[i]) for i, c in enumerate(cells))

    return "\n".join([line(head), line(["-" * k for k in w])] + [line(b) for b in body])


def run(settings: Settings, only=()):
    """Run the registered entries (those whose name contains one of ``only``, if given)."""
    discover()
    chosen = [b for b in REGISTRY if not only or any(s in b.name for s in only)]
    rows = []
    with threadpool_limits(limits=1):
        for b in chosen:
            print(f"running {b.name}: {b.description}", file=sys.stderr, flush=True)
            rows.extend(_finish_row(b.name, r) for r in b.func(settings))
    return {
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine_info(),
        "settings": asdict(settings),
        "benchmarks": {b.name: b.description for b in chosen},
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
    print(f"wrote {args.out}")
    return 0
