"""Parameter sweeps: many runs of one base model, on local processes or on Dask.

A sweep file (TOML, format in ``docs/sweeps.md``) names a **run kind** and a **base**
document, and the parameters to vary, each addressed by its dotted key path in that
document (``"crane.m_p"``, ``"initial.theta0_deg"``, ``"model.sections.top.A"``):

* ``[sweep.grid]``: the cartesian product of value lists (``[1.0, 2.0]``) and linspace or
  geomspace specs (``{ linspace = [start, stop, num] }``);
* ``[sweep.random]``: ``n`` seeded samples (``seed``) of uniform
  (``{ uniform = [lo, hi] }``) or log-uniform (``{ loguniform = [lo, hi] }``) ranges;
  with a grid too, every grid point is combined with every sample.

Run kinds live in a registry (:func:`register_kind`): ``"transfer"`` (a built-in
closed-loop or free trolley transfer on :class:`~gantryctl.simulators.RigidCrane` or
:class:`~gantryctl.simulators.ReducedCrane`, PD control, metrics of
:func:`~gantryctl.analysis.transfer_metrics`) and ``"scenario"`` (a case I/III scenario
file of ``models/`` through :func:`~gantryctl.cases.run_crane`, metrics of
:func:`~gantryctl.cases.crane_summary`). Another module (a design file runner) adds its
kind with :func:`register_kind`; a worker re-imports the run function by its module and
name, so a kind works in spawned processes and on Dask workers alike.

Each run is keyed by a hash of its resolved document. When a run finishes, the driver
writes ``DIR/runs/<key>.json`` atomically (temporary file, fsync, rename), so an interrupted
sweep resumes where it stopped: a re-run executes only the runs without a file. A failing
run is recorded with its error message. The table ``DIR/results.csv`` (and
``DIR/results.parquet`` when pyarrow is importable) is rebuilt from those files, in the
order of the plan, and the plots of the metrics against the parameters go to
``DIR/plots/*.png``. SI units throughout.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import difflib
import hashlib
import importlib
import json
import math
import os
import socket
import sys
import tempfile
import time as _time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import GantryError


__all__ = ["RunKind", "KINDS", "LOCAL_CLUSTER_CONFIG", "register_kind", "Parameter", "Run", "Sweep", "SweepResult",
           "load_sweep", "parse_sweep", "plan_runs", "run_key", "execute_run", "run_sweep", "read_records",
           "build_table", "write_table", "plot_sweep", "check_output_dir", "parquet_available", "transfer_run",
           "scenario_run"]

#: Format tag of the per-run JSON files.
RUN_FORMAT = "gantryctl-sweep-run/1"

_SWEEP_KEYS = {"name", "description", "kind", "base", "plots", "grid", "random", "notes"}
_NOT_SWEPT = {"name", "description", "notes", "case"}


# ----------------------------------------------------------------------------------------
# the registry of run kinds
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RunKind:
    """A kind of run a sweep can vary.

    Parameters
    ----------
    name : str
        Name used in sweep files (``kind = "transfer"``).
    run : str
        ``"module:function"`` of the run function ``run(doc) -> dict`` of metrics
        (numbers, bools, strings or None); imported again in every worker.
    load : callable
        ``load(sweep_table, base_table, folder) -> (doc, source)``: the base document
        (plain JSON-ready dict, self-contained: files it needs are embedded) and a
        description of where it came from.
    validate : callable
        ``validate(doc)``: raises :class:`~gantryctl.errors.GantryError` for a document
        that cannot run (unphysical values); cheap, called for every run before any work.
    optional_keys : tuple of str
        Dotted keys a run may set although the base document lacks them.
    plots : tuple of str
        Metrics plotted by default.
    fixed_keys : tuple of str
        Keys of the base document that cannot be swept (file references whose content
        is embedded), and key prefixes ending in ``"."``.
    """

    name: str
    run: str
    load: object
    validate: object
    optional_keys: tuple = ()
    plots: tuple = ()
    fixed_keys: tuple = ()


#: Registered run kinds by name (see :func:`register_kind`).
KINDS: dict = {}


def register_kind(name, run, *, load, validate, optional_keys=(), plots=(), fixed_keys=()):
    """Add a run kind to :data:`KINDS` (replacing one of the same name).

    Parameters
    ----------
    name : str
        Name used in sweep files.
    run : callable or str
        Module-level function ``run(doc) -> dict`` of metrics, or its ``"module:name"``.
    load : callable
        ``load(sweep_table, base_table, folder) -> (doc, source)``, see :class:`RunKind`.
    validate : callable
        ``validate(doc)`` raising GantryError, see :class:`RunKind`.
    optional_keys : sequence of str, optional
        Keys a run may set that the base document may lack.
    plots : sequence of str, optional
        Metrics plotted by default.
    fixed_keys : sequence of str, optional
        Keys (or prefixes ending in ``"."``) that cannot be swept.

    Returns
    -------
    RunKind
    """
    ref = run if isinstance(run, str) else f"{run.__module__}:{run.__qualname__}"
    kind = RunKind(str(name), ref, load, validate, tuple(optional_keys), tuple(plots), tuple(fixed_keys))
    KINDS[kind.name] = kind
    return kind


def _resolve(ref):
    mod, _, name = ref.partition(":")
    obj = importlib.import_module(mod)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


# ----------------------------------------------------------------------------------------
# documents and dotted keys
# ----------------------------------------------------------------------------------------
def _leaf_keys(doc, prefix=""):
    out = []
    for k, v in doc.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(_leaf_keys(v, path + "."))
        elif isinstance(v, (bool, int, float, str)) and k not in _NOT_SWEPT:
            out.append(path)
    return out


def _set_key(doc, key, value):
    parts = key.split(".")
    d = doc
    for p in parts[:-1]:
        nxt = d.get(p)
        if nxt is None:
            nxt = d[p] = {}
        d = nxt
    d[parts[-1]] = value


def _get_key(doc, key, default=None):
    d = doc
    for p in key.split("."):
        if not isinstance(d, dict) or p not in d:
            return default
        d = d[p]
    return d


def _merge(dst, src):
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _merge(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)
    return dst


def _canonical(obj):
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def run_key(kind, doc):
    """The key of a run: a hash of its kind and resolved document.

    Parameters
    ----------
    kind : str
        Run kind name.
    doc : dict
        The run's document (base with the swept values set).

    Returns
    -------
    str
        16 hexadecimal digits (SHA-256 prefix).
    """
    return hashlib.sha256(_canonical({"kind": kind, "doc": doc}).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------------------
# the sweep file
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Parameter:
    """One swept parameter.

    Parameters
    ----------
    key : str
        Dotted key path in the run document.
    mode : {"grid", "random"}
        Grid axis or random variable.
    values : tuple
        Grid values, or the ``n`` random samples.
    spec : object
        What the file said (a list, ``{"linspace": [...]}``, ``{"uniform": [...]}``).
    """

    key: str
    mode: str
    values: tuple
    spec: object


@dataclasses.dataclass(frozen=True)
class Run:
    """One planned run.

    Parameters
    ----------
    index : int
        Position in the plan (the table's order).
    key : str
        Hash of the resolved document (:func:`run_key`).
    params : dict
        Swept key -> value of this run.
    doc : dict
        The resolved document the run function receives.
    """

    index: int
    key: str
    params: dict
    doc: dict


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A loaded sweep file.

    Parameters
    ----------
    name : str
        Sweep name (``[sweep] name`` or the file stem).
    description : str
        Free text.
    kind : str
        Run kind (a key of :data:`KINDS`).
    source : str
        The sweep file.
    base_source : str
        Where the base document came from.
    base : dict
        The base document.
    parameters : tuple of Parameter
        Swept parameters, grid axes first.
    runs : tuple of Run
        The plan.
    plots : tuple of str
        Metrics to plot against each parameter.
    """

    name: str
    description: str
    kind: str
    source: str
    base_source: str
    base: dict
    parameters: tuple
    runs: tuple
    plots: tuple

    @property
    def keys(self):
        """The swept keys, in column order."""
        return tuple(p.key for p in self.parameters)


def _number(v, field):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise GantryError("must be a finite number", field=field, value=v, expected="a finite number")
    return v


def _grid_values(key, spec):
    field = f"sweep.grid.{key}"
    if isinstance(spec, list):
        if not spec:
            raise GantryError("empty value list", field=field, value=spec, expected="at least one value")
        for i, v in enumerate(spec):
            if not isinstance(v, (bool, int, float, str)):
                raise GantryError("grid values must be numbers, strings or booleans", field=f"{field}[{i}]",
                                  value=v, expected="a scalar")
            if isinstance(v, float) and not math.isfinite(v):
                raise GantryError("must be finite", field=f"{field}[{i}]", value=v, expected="a finite number")
        if len({_canonical(v) for v in spec}) != len(spec):
            raise GantryError("repeated values (a run would be done twice)", field=field, value=spec,
                              expected="distinct values")
        return tuple(spec)
    if isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("linspace", "geomspace"):
        how, args = next(iter(spec.items()))
        if not (isinstance(args, list) and len(args) == 3):
            raise GantryError(f"{how} takes [start, stop, num]", field=field, value=args,
                              expected="[start, stop, num]")
        a, b = _number(args[0], f"{field}.{how}[0]"), _number(args[1], f"{field}.{how}[1]")
        n = args[2]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise GantryError("the number of points must be a positive integer", field=f"{field}.{how}[2]",
                              value=n, expected=">= 1")
        if n > 1 and a == b:
            raise GantryError("empty range (start == stop)", field=f"{field}.{how}", value=args,
                              expected="start != stop")
        if how == "geomspace":
            if not (a > 0 and b > 0):
                raise GantryError("geomspace needs positive bounds", field=f"{field}.{how}", value=args,
                                  expected="0 < start, 0 < stop")
            return tuple(float(v) for v in np.geomspace(a, b, n))
        return tuple(float(v) for v in np.linspace(a, b, n))
    raise GantryError("a grid parameter is a value list or a linspace / geomspace spec", field=field, value=spec,
                      expected="[v1, v2, ...], { linspace = [start, stop, num] } or { geomspace = [...] }")


def _random_values(key, spec, rng, n):
    field = f"sweep.random.{key}"
    if not (isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("uniform", "loguniform")):
        raise GantryError("a random parameter is a uniform or log-uniform range", field=field, value=spec,
                          expected="{ uniform = [lo, hi] } or { loguniform = [lo, hi] }")
    how, args = next(iter(spec.items()))
    if not (isinstance(args, list) and len(args) == 2):
        raise GantryError(f"{how} takes [lo, hi]", field=f"{field}.{how}", value=args, expected="[lo, hi]")
    lo, hi = _number(args[0], f"{field}.{how}[0]"), _number(args[1], f"{field}.{how}[1]")
    if not lo < hi:
        raise GantryError("empty range", field=f"{field}.{how}", value=args, expected="lo < hi")
    if how == "loguniform":
        if lo <= 0:
            raise GantryError("a log-uniform range must be positive", field=f"{field}.{how}", value=args,
                              expected="0 < lo < hi")
        return tuple(float(v) for v in np.exp(rng.uniform(math.log(lo), math.log(hi), n)))
    return tuple(float(v) for v in rng.uniform(lo, hi, n))


def _valid_keys(kind, base):
    fixed = kind.fixed_keys
    keys = [k for k in _leaf_keys(base)
            if k not in fixed and not any(f.endswith(".") and k.startswith(f) for f in fixed)]
    keys += [k for k in kind.optional_keys if k not in keys]
    return keys


def _check_key(key, valid, field):
    if key in valid:
        return key
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise GantryError(f"no such parameter{hint}", field=field, value=key,
                      expected="one of " + ", ".join(sorted(valid)))


def load_sweep(path):
    """Read and plan a sweep file.

    Parameters
    ----------
    path : str or pathlib.Path
        The sweep file (``sweeps/*.toml``); a bare name is looked up in the shipped
        ``sweeps/`` folder.

    Returns
    -------
    Sweep

    Raises
    ------
    GantryError
        Naming the file and the field: unknown kind, unknown parameter (with the closest
        valid name and the list of valid keys), empty or unphysical ranges.
    """
    p = Path(path)
    if not p.exists() and not p.suffix:
        cand = Path(__file__).resolve().parent.parent / "sweeps" / f"{p.name}.toml"
        if cand.exists():
            p = cand
    if not p.is_file():
        raise GantryError("sweep file not found", field="sweep", value=str(path), expected="an existing .toml file")
    from .io import read_toml  # all input files are read (and size/encoding-checked) in io

    data = read_toml(p, kind="sweep")[0]
    try:
        return parse_sweep(data, source=str(p), folder=p.parent)
    except GantryError as exc:
        raise exc.with_source(str(p)) from None


def parse_sweep(data, *, source="<dict>", folder="."):
    """Build a :class:`Sweep` from parsed TOML (see :func:`load_sweep`).

    Parameters
    ----------
    data : dict
        The parsed file: ``[sweep]`` and, by kind, ``[base]``.
    source : str, optional
        Where it came from, for messages.
    folder : str or pathlib.Path, optional
        Folder against which relative file references are resolved first.

    Returns
    -------
    Sweep
    """
    extra = sorted(set(data) - {"sweep", "base"})
    if extra:
        raise GantryError("unknown top-level table(s): " + ", ".join(extra), field=extra[0],
                          expected="[sweep] and [base]")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise GantryError("missing [sweep] table", field="sweep", expected="a [sweep] table")
    bad = sorted(set(sw) - _SWEEP_KEYS)
    if bad:
        raise GantryError("unknown key(s): " + ", ".join(bad), field=f"sweep.{bad[0]}", value=bad[0],
                          expected="one of " + ", ".join(sorted(_SWEEP_KEYS)))
    kname = sw.get("kind", "scenario" if "base" in sw else None)
    if kname not in KINDS:
        raise GantryError("unknown run kind", field="sweep.kind", value=kname, expected=", ".join(sorted(KINDS)))
    kind = KINDS[kname]
    base, base_source = kind.load(sw, data.get("base", {}), Path(folder))
    valid = _valid_keys(kind, base)
    grid = sw.get("grid", {})
    rnd = sw.get("random", {})
    if not isinstance(grid, dict) or not isinstance(rnd, dict):
        raise GantryError("grid and random are tables", field="sweep.grid", value=type(grid).__name__,
                          expected="[sweep.grid] and [sweep.random] tables")
    params = []
    for key, spec in grid.items():
        k = _check_key(key, valid, f"sweep.grid.{key}")
        params.append(Parameter(k, "grid", _grid_values(k, spec), spec))
    if rnd:
        rk = {k: v for k, v in rnd.items() if k not in ("n", "seed")}
        n, seed = rnd.get("n"), rnd.get("seed")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise GantryError("the number of samples must be a positive integer", field="sweep.random.n", value=n,
                              expected=">= 1")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise GantryError("random sampling needs a seed", field="sweep.random.seed", value=seed,
                              expected="an integer >= 0 (the same seed gives the same samples)")
        if not rk:
            raise GantryError("no random parameters", field="sweep.random", value=sorted(rnd),
                              expected='n, seed and at least one "key" = { uniform = [lo, hi] }')
        rng = np.random.default_rng(seed)
        for key, spec in rk.items():
            k = _check_key(key, valid, f"sweep.random.{key}")
            if k in grid:
                raise GantryError("a parameter is either on the grid or random", field=f"sweep.random.{key}",
                                  value=key, expected="one of the two tables")
            params.append(Parameter(k, "random", _random_values(k, spec, rng, n), spec))
    if not params:
        raise GantryError("nothing to sweep", field="sweep.grid", value=None,
                          expected="[sweep.grid] and/or [sweep.random] with at least one parameter")
    runs = plan_runs(kind, base, params)
    plots = sw.get("plots", list(kind.plots))
    if not isinstance(plots, list) or not all(isinstance(m, str) for m in plots):
        raise GantryError("plots is a list of metric names", field="sweep.plots", value=plots,
                          expected='["residual_swing_deg", ...]')
    return Sweep(name=str(sw.get("name") or Path(source).stem), description=str(sw.get("description", "")),
                 kind=kname, source=str(source), base_source=base_source, base=base, parameters=tuple(params),
                 runs=tuple(runs), plots=tuple(plots))


def plan_runs(kind, base, parameters):
    """The runs of a sweep: the grid's cartesian product times the random samples.

    Every run's document is validated (``kind.validate``) here, before any run starts.

    Parameters
    ----------
    kind : RunKind
        The run kind.
    base : dict
        Base document.
    parameters : sequence of Parameter
        Grid axes and random variables (the last grid axis varies fastest).

    Returns
    -------
    list of Run
    """
    grid = [p for p in parameters if p.mode == "grid"]
    rnd = [p for p in parameters if p.mode == "random"]
    n_rand = len(rnd[0].values) if rnd else 1
    combos = [[]]
    for p in grid:
        combos = [c + [(p.key, v)] for c in combos for v in p.values]
    runs = []
    seen = {}
    for c in combos:
        for j in range(n_rand):
            vals = dict(c + [(p.key, p.values[j]) for p in rnd])
            doc = copy.deepcopy(base)
            for k, v in vals.items():
                _set_key(doc, k, v)
            try:
                kind.validate(doc)
            except GantryError as exc:
                what = ", ".join(f"{k} = {v!r}" for k, v in vals.items())
                err = GantryError(f"run {len(runs)} ({what}) cannot run: {exc}")
                err.field, err.value, err.expected = exc.field, exc.value, exc.expected
                raise err from None
            key = run_key(kind.name, doc)
            if key in seen:
                raise GantryError("two runs have the same parameters", field="sweep", value=vals,
                                  expected=f"distinct runs (same as run {seen[key]})")
            seen[key] = len(runs)
            runs.append(Run(len(runs), key, vals, doc))
    return runs


# ----------------------------------------------------------------------------------------
# executing one run (in a worker)
# ----------------------------------------------------------------------------------------
def _clean(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, str):
        return v
    return str(v)


_BLAS = {}  # run function -> threadpoolctl controller of this process's BLAS / OpenMP libraries


@contextlib.contextmanager
def _one_blas_thread(run):
    """One BLAS / OpenMP thread during a run, whatever the worker's environment.

    ``threadpool_limits`` scans every loaded library each time (2.5 ms, 2 % of a reduced
    transfer run). The first run of a kind in a process scans; the controller made after
    it (with every library the run loaded) serves the next runs (0.1 ms).
    """
    ctl = _BLAS.get(run)
    if ctl is not None:
        with ctl.limit(limits=1):
            yield
        return
    from threadpoolctl import ThreadpoolController, threadpool_limits

    with threadpool_limits(1):
        yield
    _BLAS[run] = ThreadpoolController()


def execute_run(job):
    """Run one job and return its record; an exception becomes a recorded error.

    Module-level so that ``concurrent.futures`` (spawn) and Dask workers can import it.

    Parameters
    ----------
    job : dict
        ``{"kind", "run" ("module:function"), "index", "key", "params", "doc"}``.

    Returns
    -------
    dict
        The record written to ``runs/<key>.json``: ``format``, ``key``, ``index``,
        ``params``, ``status`` (``"ok"`` or ``"error"``), ``error`` (message or None),
        ``error_type``, ``metrics`` (NaN and inf as None), ``seconds`` (wall time of the
        run in the worker [s]), ``cpu_seconds`` (CPU time of the worker thread during the
        run [s]), ``host``, ``pid``, ``gantryctl``.
    """
    t0, c0 = _time.perf_counter(), _time.thread_time()
    rec = {"format": RUN_FORMAT, "key": job["key"], "index": job["index"], "kind": job["kind"],
           "params": job["params"], "status": "ok", "error": None, "error_type": None, "metrics": {}}
    try:
        fn = _resolve(job["run"])
        with _one_blas_thread(job["run"]):
            out = fn(job["doc"])
        rec["metrics"] = {str(k): _clean(v) for k, v in dict(out).items()}
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded, the sweep goes on
        rec["status"] = "error"
        rec["error"] = str(exc) or type(exc).__name__
        rec["error_type"] = type(exc).__name__
    rec["seconds"] = _time.perf_counter() - t0
    rec["cpu_seconds"] = _time.thread_time() - c0
    rec["host"] = socket.gethostname()
    rec["pid"] = os.getpid()
    rec["gantryctl"] = __version__
    return rec


# ----------------------------------------------------------------------------------------
# files
# ----------------------------------------------------------------------------------------
def check_output_dir(out):
    """Create the output directory (and ``runs/``) or fail before any work.

    Parameters
    ----------
    out : str or pathlib.Path
        Output directory.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    GantryError
        The path is a file, cannot be created, or a probe file cannot be written in it.
    """
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise GantryError("the output path is a file", field="out", value=str(out), expected="a directory")
    try:
        (d / "runs").mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe.", dir=d / "runs")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise GantryError(f"output directory is not writable ({exc.strerror or exc})", field="out",
                          value=str(out), expected="a directory that can be created and written") from None
    return d


def _start_method():
    """Start method of the local worker processes: ``fork`` where the platform has it.

    Forked after the first run, the workers start from this process's imports and caches
    (the model, the modal basis, the loaded compiled libraries) instead of rebuilding them:
    a spawned worker took ~1.5 s before its first run, a tenth of a 1000-run sweep of 16 ms
    runs on 2 workers. ``spawn`` elsewhere (``GANTRYCTL_SWEEP_START=spawn`` forces it).
    """
    import multiprocessing as mp

    want = os.environ.get("GANTRYCTL_SWEEP_START", "fork")
    if want not in ("fork", "spawn"):
        raise GantryError("unknown start method", field="GANTRYCTL_SWEEP_START", value=want,
                          expected="fork or spawn")
    return want if want in mp.get_all_start_methods() else "spawn"


def _write_json_atomic(path, obj, *, sync=False):
    """Write ``obj`` as JSON to a temporary file beside ``path`` and rename it over ``path``.

    The rename makes an interrupted write leave the old file or none, never half a file.
    ``sync`` also flushes it to the disk first (power loss). A run record is not synced:
    that took 2 ms of every run, and a record a power loss leaves unreadable is skipped by
    :func:`read_records`, so the run is simply done again.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1, sort_keys=True)
            if sync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def read_records(out):
    """The run records in ``DIR/runs/*.json`` by key (unreadable files are skipped).

    Parameters
    ----------
    out : str or pathlib.Path
        Output directory of a sweep.

    Returns
    -------
    dict
        ``key -> record``.
    """
    recs = {}
    for f in sorted((Path(out) / "runs").glob("*.json")):
        try:
            r = json.loads(f.read_text())
        except (OSError, ValueError):
            continue  # a file damaged from outside: the run counts as missing
        if isinstance(r, dict) and r.get("format") == RUN_FORMAT and r.get("key") == f.stem:
            recs[f.stem] = r
    return recs


def build_table(sweep, records):
    """The results table of a sweep: one row per planned run that has a record.

    Columns: ``run`` (plan index), ``key``, the swept keys, ``status``, ``error``, then
    the metrics in the order they first appear in the plan. Wall times stay in the run
    files, so the table of a sweep is the same whichever executor ran it.

    Parameters
    ----------
    sweep : Sweep
        The sweep.
    records : dict
        ``key -> record`` (:func:`read_records`).

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    rows, metric_cols = [], []
    for r in sweep.runs:
        rec = records.get(r.key)
        if rec is None:
            continue
        row = {"run": r.index, "key": r.key}
        row.update(r.params)
        row["status"] = rec["status"]
        row["error"] = rec["error"]
        for m, v in rec["metrics"].items():
            if m not in metric_cols:
                metric_cols.append(m)
            row[f"m:{m}"] = v
        rows.append(row)
    cols = ["run", "key", *sweep.keys, "status", "error"]
    clash = [m for m in metric_cols if m in cols]
    names = {f"m:{m}": (f"metric.{m}" if m in clash else m) for m in metric_cols}
    df = pd.DataFrame(rows, columns=cols + [f"m:{m}" for m in metric_cols])
    return df.rename(columns=names)


def parquet_available():
    """True if pandas can write Parquet here (pyarrow importable).

    Returns
    -------
    bool
    """
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_table(df, out):
    """Write the table as ``results.csv`` (always) and ``results.parquet`` (with pyarrow), atomically.

    Parameters
    ----------
    df : pandas.DataFrame
        From :func:`build_table`.
    out : str or pathlib.Path
        Output directory.

    Returns
    -------
    dict
        ``{"csv": path, "parquet": path or None}``.
    """
    from .result import atomic_write

    out = Path(out)
    files = {"csv": out / "results.csv", "parquet": None}
    with atomic_write(files["csv"]) as tmp:
        df.to_csv(tmp, index=False)
    if parquet_available():
        files["parquet"] = out / "results.parquet"
        with atomic_write(files["parquet"]) as tmp:
            df.to_parquet(tmp, index=False)
    return files


def plot_sweep(sweep, df, out, metrics=None):
    """PNG plots of each metric against each numeric swept parameter (matplotlib Agg).

    On a grid, the runs that share the other parameters are joined by a line (one line
    per combination, up to 8, else points); random samples are drawn as points. Failed
    runs are left out.

    Parameters
    ----------
    sweep : Sweep
        The sweep.
    df : pandas.DataFrame
        Its table.
    out : str or pathlib.Path
        Output directory (plots go to ``out/plots``).
    metrics : sequence of str, optional
        Metrics to plot; default ``sweep.plots`` (those in the table).

    Returns
    -------
    list of pathlib.Path
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    import pandas as pd

    from .result import atomic_write

    metrics = [m for m in (sweep.plots if metrics is None else metrics) if m in df.columns]
    ok = df[df["status"] == "ok"]
    pdir = Path(out) / "plots"
    pdir.mkdir(exist_ok=True)
    files = []
    numeric = [p for p in sweep.parameters
               if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p.values)]
    for m in metrics:
        y_all = pd.to_numeric(ok[m], errors="coerce")
        if y_all.notna().sum() == 0:
            continue
        for p in numeric:
            fig = Figure(figsize=(6.0, 4.0))
            FigureCanvasAgg(fig)
            ax = fig.add_subplot()
            others = [q.key for q in sweep.parameters if q.key != p.key]
            groups = list(ok.groupby(others, sort=False)) if others else [((), ok)]
            line = p.mode == "grid" and len(groups) <= 8
            for label, g in groups:
                g = g.sort_values(p.key)
                y = pd.to_numeric(g[m], errors="coerce")
                lab = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in zip(others, label if isinstance(label, tuple) else (label,)))
                if line:
                    ax.plot(g[p.key], y, "o-", label=lab or None, ms=4)
                else:
                    ax.plot(g[p.key], y, "o", ms=3, color="C0")
            if line and others:
                ax.legend(fontsize=7)
            ax.set_xlabel(p.key)
            ax.set_ylabel(m)
            ax.set_title(f"{sweep.name}: {m} vs {p.key}", fontsize=9)
            ax.grid(True, alpha=0.3)
            fig.tight_layout()
            f = pdir / f"{m}__{p.key}.png"
            with atomic_write(f) as tmp:
                fig.savefig(tmp, dpi=90, format="png")
            files.append(f)
    return files


# ----------------------------------------------------------------------------------------
# running a sweep
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Parameters
    ----------
    sweep : Sweep
        The sweep.
    out : pathlib.Path
        Output directory.
    table : pandas.DataFrame
        The results table (every planned run with a record).
    executed : int
        Runs done by this call.
    skipped : int
        Runs already recorded (resumed over).
    failed : int
        Failed runs in the table.
    missing : int
        Planned runs still without a record (a ``limit`` or an interruption).
    files : dict
        ``csv``, ``parquet`` (None without pyarrow) and ``plots`` (list).
    seconds : float
        Wall time of the call [s].
    run_seconds : list of float
        Wall time [s] of each run executed by this call (measured in the worker).
    executor : str
        ``"serial"``, ``"processes"`` or ``"dask"``.
    workers : int
        Workers used.
    run_cpu_seconds : list of float
        CPU time [s] of the worker thread during each of those runs (insensitive to
        other processes sharing the cores).
    """

    sweep: Sweep
    out: Path
    table: object
    executed: int
    skipped: int
    failed: int
    missing: int
    files: dict
    seconds: float
    run_seconds: list
    executor: str
    workers: int
    run_cpu_seconds: list = dataclasses.field(default_factory=list)


def _progress(progress, total, desc):
    from tqdm import tqdm

    show = sys.stderr.isatty() if progress is None else bool(progress)
    return tqdm(total=total, desc=desc, unit="run", disable=not show, file=sys.stderr, leave=False)


#: Dask settings of the LocalCluster that ``dask="local"`` starts (measured in docs/sweeps.md,
#: "Dask per-run cost"). With Dask's defaults a run took 10-20 % longer in a worker than in
#: a local process: the worker's event loop, which shares the GIL with the run, wakes up
#: ~160 times a second, and the worker's malloc settings double the page faults of a run.
LOCAL_CLUSTER_CONFIG = {
    # the statistical profiler walks every thread's stack on the event loop every 10 ms (the
    # largest share); it feeds the dashboard, which this cluster does not start
    "distributed.worker.profile.enabled": False,
    # Dask sets MALLOC_TRIM_THRESHOLD_=65536 in every worker, which also turns off glibc's
    # adaptive mmap threshold: each run's arrays are then unmapped and faulted in again
    # (2x the minor page faults of a local process, +8 % CPU a run)
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # event-loop tick monitor (20 ms), memory monitor (100 ms), system monitor (500 ms)
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}


def _dask_client(dask, workers, timeout, config=None):
    """``(client, cluster)``: a LocalCluster started with ``config`` (default
    :data:`LOCAL_CLUSTER_CONFIG`) for ``dask="local"``, else a client of the scheduler at
    ``dask`` (its workers keep their own settings) and None."""
    try:
        from dask import config as dask_config
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise GantryError("Dask distributed is not installed", field="dask", value=dask,
                          expected="pip install 'gantryctl[dask]'") from None
    if dask == "local":
        # A nanny writes its pre-spawn variables (MALLOC_TRIM_THRESHOLD_, PYTHONHASHSEED, ...)
        # into this process's os.environ before it spawns its worker, and leaves them there:
        # every process started later from here would inherit them. Put the environment back.
        saved = dict(os.environ)
        try:
            # the nannies hand the configuration in force here to the workers they spawn
            with dask_config.set(LOCAL_CLUSTER_CONFIG if config is None else config):
                cluster = LocalCluster(n_workers=int(workers or 2), threads_per_worker=1, processes=True,
                                       dashboard_address=None)
        finally:
            for k in set(os.environ) - set(saved):
                del os.environ[k]
            os.environ.update({k: v for k, v in saved.items() if os.environ.get(k) != v})
        return Client(cluster), cluster
    try:
        return Client(dask, timeout=f"{float(timeout)}s"), None
    except (OSError, TimeoutError) as exc:
        raise GantryError(f"cannot reach the Dask scheduler ({exc})", field="dask", value=dask,
                          expected="the address of a running scheduler (tcp://host:8786) or 'local'") from None


def run_sweep(sweep, out, *, workers=None, dask=None, limit=None, retry_failed=False, progress=None, plots=True,
              dask_timeout=5.0):
    """Run the runs of ``sweep`` that ``out`` has no record of; rebuild the table and plots.

    Parameters
    ----------
    sweep : Sweep or str or pathlib.Path
        A loaded sweep or a sweep file.
    out : str or pathlib.Path
        Output directory (created; checked writable before any run).
    workers : int, optional
        Local processes (``concurrent.futures.ProcessPoolExecutor``; forked after the
        first run where the platform allows, see :func:`_start_method`, else spawned);
        1 runs in this process. Default: the CPU count. With ``dask="local"``: the number
        of Dask worker processes (default 2); ignored for a remote scheduler.
    dask : str, optional
        ``"local"`` (a :class:`distributed.LocalCluster` started and closed here) or the
        address of a Dask scheduler: the same runs through ``Client.submit`` and
        ``as_completed``.
    limit : int, optional
        Execute at most this many new runs, then stop (the rest stays missing).
    retry_failed : bool, optional
        Run again the runs recorded as failed.
    progress : bool, optional
        Progress bar on stderr; default only when stderr is a terminal.
    plots : bool, optional
        Write the PNG plots.
    dask_timeout : float, optional
        Seconds to wait for a Dask scheduler before giving up [s].

    Returns
    -------
    SweepResult

    Raises
    ------
    GantryError
        Output directory not writable, bad ``workers`` / ``limit``, unreachable scheduler.
    """
    t_start = _time.perf_counter()
    sweep = sweep if isinstance(sweep, Sweep) else load_sweep(sweep)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise GantryError("must be a positive integer", field="workers", value=workers, expected=">= 1")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise GantryError("must be an integer >= 0", field="limit", value=limit, expected=">= 0")
    out = check_output_dir(out)
    records, jobs, skipped = _plan(sweep, out, limit, retry_failed)
    run_seconds, run_cpu_seconds = [], []
    executor, n_workers = "serial", 1
    bar = _progress(progress, len(jobs), sweep.name)

    def finish(rec):
        _write_json_atomic(out / "runs" / f"{rec['key']}.json", rec)
        records[rec["key"]] = rec
        run_seconds.append(rec["seconds"])
        run_cpu_seconds.append(rec.get("cpu_seconds"))
        bar.update(1)

    try:
        if dask is not None:
            executor, n_workers = "dask", _run_on_dask(jobs, finish, dask, workers, dask_timeout)
        else:
            n_workers = int(workers or os.cpu_count() or 1)
            if n_workers == 1 or len(jobs) <= 1:
                n_workers = 1
                for j in jobs:
                    finish(execute_run(j))
            else:
                executor = "processes"
                _run_on_processes(jobs, finish, n_workers)
    finally:
        bar.close()
        # the table always reflects what is on disk, also after an interruption
        table = build_table(sweep, records)
        files = write_table(table, out)
    files["plots"] = plot_sweep(sweep, table, out) if plots else []
    failed = int((table["status"] == "error").sum()) if len(table) else 0
    return SweepResult(sweep=sweep, out=out, table=table, executed=len(run_seconds), skipped=skipped, failed=failed,
                       missing=len(sweep.runs) - len(table), files=files, seconds=_time.perf_counter() - t_start,
                       run_seconds=run_seconds, executor=executor, workers=n_workers,
                       run_cpu_seconds=run_cpu_seconds)


def _plan(sweep, out, limit, retry_failed):
    """Write ``sweep.json``; the records on disk, the jobs still to run and how many are skipped."""
    kind = KINDS[sweep.kind]
    _write_json_atomic(out / "sweep.json", sync=True, obj={
        "name": sweep.name, "description": sweep.description, "kind": sweep.kind, "source": sweep.source,
        "base_source": sweep.base_source, "parameters": [dataclasses.asdict(p) for p in sweep.parameters],
        "n_runs": len(sweep.runs), "keys": [r.key for r in sweep.runs], "gantryctl": __version__})
    records = read_records(out)
    done = {k for k, r in records.items() if r["status"] == "ok" or not retry_failed}
    todo = [r for r in sweep.runs if r.key not in done]
    skipped = len(sweep.runs) - len(todo)
    if limit is not None:
        todo = todo[:limit]
    jobs = [{"kind": sweep.kind, "run": kind.run, "index": r.index, "key": r.key, "params": r.params, "doc": r.doc}
            for r in todo]
    return records, jobs, skipped


def _run_on_dask(jobs, finish, dask, workers, timeout):
    """The jobs on a Dask cluster (``"local"`` or an address), each result to ``finish``;
    returns the number of workers."""
    client, cluster = _dask_client(dask, workers, timeout)
    try:
        from dask.distributed import as_completed

        n_workers = len(client.scheduler_info().get("workers", {})) or 1
        futs = [client.submit(execute_run, j, key=f"gantryctl-sweep-{j['key']}-{os.getpid()}", pure=False)
                for j in jobs]
        try:
            for f in as_completed(futs):
                finish(f.result())
        finally:
            client.cancel(futs)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return n_workers


def _run_on_processes(jobs, finish, n_workers):
    """The jobs on ``n_workers`` local processes (:func:`_start_method`), each result to ``finish``."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed
    from concurrent.futures.process import BrokenProcessPool

    method = _start_method()
    if method == "fork":  # the first run warms this process; the workers inherit it
        finish(execute_run(jobs[0]))
        jobs = jobs[1:]
    with ProcessPoolExecutor(max_workers=min(n_workers, max(len(jobs), 1)),
                             mp_context=mp.get_context(method)) as pool:
        futs = [pool.submit(execute_run, j) for j in jobs]
        try:
            for f in cf_completed(futs):
                finish(f.result())
        except BrokenProcessPool as exc:
            raise GantryError(f"a worker process died ({exc}); the finished runs are recorded, run the "
                              "sweep again to resume", field="workers", value=n_workers) from None
        except BaseException:
            for f in futs:
                f.cancel()
            raise


# ----------------------------------------------------------------------------------------
# built-in kind "transfer": a trolley transfer on the rigid or reduced simulator
# ----------------------------------------------------------------------------------------
_TRANSFER_KEYS = {"simulator", "dt", "t_end", "planar", "rigid_cable", "crane", "frame", "initial", "move",
                  "controller", "model"}
_TRANSFER_OPTIONAL = ("crane.c_theta", "crane.c_phi", "crane.c_delta", "initial.theta0_deg", "initial.x_T_dot0",
                      "move.pos_tol", "move.swing_tol_deg", "controller.Kp", "controller.Kd", "controller.K_theta",
                      "controller.K_theta_dot", "controller.f_max", "controller.sample_time", "frame.n_modes",
                      "frame.static_correction", "planar", "rigid_cable")
_CACHE = {}


def _load_frame_model_dict(ref, folder):
    from .io import read_toml

    p = Path(ref)
    if not p.is_absolute():
        for q in (Path(folder) / ref, Path(folder) / f"{ref}.toml"):
            if q.exists():
                p = q
                break
    data, path = read_toml(p, kind="frame")
    return data, str(path)


def _transfer_load(sw, base, folder):
    if "base" in sw:
        raise GantryError("the transfer kind takes its base from the [base] table", field="sweep.base",
                          value=sw["base"], expected="no sweep.base (write the run in [base])")
    if not isinstance(base, dict) or not base:
        raise GantryError("missing [base] table", field="base", expected="simulator, dt, t_end, crane, initial, ...")
    bad = sorted(set(base) - _TRANSFER_KEYS)
    if bad:
        raise GantryError("unknown key(s): " + ", ".join(bad), field=f"base.{bad[0]}", value=bad[0],
                          expected="one of " + ", ".join(sorted(_TRANSFER_KEYS - {"model"})))
    doc = copy.deepcopy(base)
    src = "[base]"
    if doc.get("simulator") == "reduced":
        ref = _get_key(doc, "frame.model")
        if not isinstance(ref, str):
            raise GantryError("the reduced simulator needs a frame model", field="base.frame.model", value=ref,
                              expected='a model file or shipped name, e.g. "thesis_frame"')
        doc["model"], path = _load_frame_model_dict(ref, folder)
        src = f"[base] on {path}"
    _transfer_validate(doc)
    return doc, src


def _req(doc, key, *, positive=False, nonneg=False, integer=False):
    v = _get_key(doc, key)
    if v is None:
        raise GantryError("missing required key", field=f"base.{key}", expected="a number")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise GantryError("must be a finite number", field=f"base.{key}", value=v, expected="a number")
    if integer and (not float(v).is_integer()):
        raise GantryError("must be an integer", field=f"base.{key}", value=v, expected="0, 1, 2, ...")
    if positive and not v > 0:
        raise GantryError("must be > 0", field=f"base.{key}", value=v, expected="> 0")
    if nonneg and v < 0:
        raise GantryError("must be >= 0", field=f"base.{key}", value=v, expected=">= 0")
    return int(v) if integer else float(v)


def _opt(doc, key, default, **kw):
    return default if _get_key(doc, key) is None else _req(doc, key, **kw)


def _transfer_crane(doc):
    from .params import CraneParams

    c = doc.get("crane")
    if not isinstance(c, dict):
        raise GantryError("missing crane table", field="base.crane", expected="m_T, m_p, l_p, k, g")
    bad = sorted(set(c) - {"m_T", "m_p", "l_p", "k", "g", "c_theta", "c_phi", "c_delta"})
    if bad:
        raise GantryError("unknown key(s): " + ", ".join(bad), field=f"base.crane.{bad[0]}", value=bad[0],
                          expected="m_T, m_p, l_p, k, g, c_theta, c_phi, c_delta")
    kw = {k: _req(doc, f"crane.{k}", positive=True) for k in ("m_T", "m_p", "l_p", "k", "g")}
    for k in ("c_theta", "c_phi", "c_delta"):
        kw[k] = _opt(doc, f"crane.{k}", 0.0, nonneg=True)
    try:
        return CraneParams(**kw)
    except GantryError as exc:
        raise GantryError(str(exc), field=f"base.crane.{exc.field}", value=exc.value, expected=exc.expected) from None


def _transfer_validate(doc):
    sim = doc.get("simulator")
    if sim not in ("rigid", "reduced"):
        raise GantryError("unknown simulator", field="base.simulator", value=sim, expected="'rigid' or 'reduced'")
    _req(doc, "dt", positive=True)
    t_end = _req(doc, "t_end", positive=True)
    for k in ("planar", "rigid_cable"):
        if not isinstance(doc.get(k, False), bool):
            raise GantryError("must be true or false", field=f"base.{k}", value=doc.get(k), expected="a boolean")
    _transfer_crane(doc)
    _req(doc, "initial.x0")
    th = _opt(doc, "initial.theta0_deg", 0.0)
    if not abs(th) < 90.0:
        raise GantryError("initial swing out of range", field="base.initial.theta0_deg", value=th,
                          expected="|theta0| < 90 deg")
    _opt(doc, "initial.x_T_dot0", 0.0)
    _req(doc, "move.target")
    _opt(doc, "move.pos_tol", 0.01, positive=True)
    _opt(doc, "move.swing_tol_deg", 0.1, positive=True)
    if sim == "reduced":
        _req(doc, "frame.n_modes", nonneg=True, integer=True)
        _opt(doc, "frame.static_correction", 0, nonneg=True, integer=True)
    ck = _get_key(doc, "controller.kind")
    if ck not in ("none", "pd"):
        raise GantryError("unknown controller", field="base.controller.kind", value=ck,
                          expected="'none' (free response) or 'pd'")
    if ck == "pd":
        Ts = _req(doc, "controller.sample_time", positive=True)
        if Ts > t_end:
            raise GantryError("sample time longer than the run", field="base.controller.sample_time", value=Ts,
                              expected=f"<= t_end = {t_end} s")
        for k in ("Kp", "Kd"):
            _req(doc, f"controller.{k}")
        for k in ("K_theta", "K_theta_dot"):
            _opt(doc, f"controller.{k}", 0.0)
        _opt(doc, "controller.f_max", math.inf, positive=True)


class _PD:
    """u = Kp (target - x_T) - Kd x_T_dot + K_theta theta + K_theta_dot theta_dot, clipped."""

    inputs = ("f_x",)
    sensors = ("x_T", "x_T_dot", "theta", "theta_dot")

    def __init__(self, target, Kp, Kd, Kt, Ktd, f_max, Ts):
        self.target, self.Kp, self.Kd, self.Kt, self.Ktd, self.f_max = target, Kp, Kd, Kt, Ktd, f_max
        self.sample_time = Ts

    def __call__(self, t, y):
        u = self.Kp * (self.target - y[0]) - self.Kd * y[1] + self.Kt * y[2] + self.Ktd * y[3]
        return min(max(u, -self.f_max), self.f_max)


def _cached(key, make):
    if key not in _CACHE:
        if len(_CACHE) > 32:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = make()
    return _CACHE[key]


def _frame_of(model_dict):
    from .io import parse_model

    h = hashlib.sha256(_canonical(model_dict).encode()).hexdigest()
    return h, _cached(("model", h), lambda: parse_model(model_dict).frame)


def transfer_run(doc):
    """Run kind ``"transfer"``: a trolley move (or a free swing) on the rigid or reduced crane.

    The force-driven trolley starts at ``initial.x0`` with the payload at
    ``initial.theta0_deg``; with ``controller.kind = "pd"`` the drive force is
    ``Kp (target - x_T) - Kd x_T_dot + K_theta theta + K_theta_dot theta_dot`` (clipped to
    ``f_max``) under zero-order hold at ``sample_time``; ``"none"`` leaves the crane free.

    Parameters
    ----------
    doc : dict
        The run document (keys in ``docs/sweeps.md``).

    Returns
    -------
    dict
        The fields of :class:`~gantryctl.analysis.TransferMetrics` (``omega``: the held
        pendulum ``sqrt(g / l)`` under PD, the free-trolley pendulum
        ``sqrt(g / l (1 + m_p / m_T))`` without control), ``f_theta_hz`` (dominant swing
        frequency of the run [Hz], None for a swing below 1e-6 deg), ``f_free_hz``
        (``sqrt(g / l (1 + m_p / m_T)) / 2 pi`` [Hz]), ``x_T_final_m`` [m],
        ``peak_cp_y_m`` [m] (reduced), ``truncated``.
    """
    from .analysis import peak_frequency, transfer_metrics
    from .params import Initial
    from .simulators import ReducedCrane, RigidCrane

    _transfer_validate(doc)
    crane = _transfer_crane(doc)
    dt, t_end = float(doc["dt"]), float(doc["t_end"])
    planar, rigid_cable = bool(doc.get("planar", False)), bool(doc.get("rigid_cable", False))
    x0 = float(_get_key(doc, "initial.x0"))
    ini = Initial(x_T=x0, theta=math.radians(_opt(doc, "initial.theta0_deg", 0.0)),
                  x_T_dot=_opt(doc, "initial.x_T_dot0", 0.0), frame="static_vertical")
    if doc["simulator"] == "rigid":
        sim = RigidCrane(crane, dt, planar=planar, rigid_cable=rigid_cable)
    else:
        from .reduce import ReducedPlant, modal_basis

        h, frame = _frame_of(doc["model"])
        n, sc = _req(doc, "frame.n_modes", integer=True), _opt(doc, "frame.static_correction", 0, integer=True)
        basis = _cached(("basis", h, n, sc), lambda: modal_basis(frame, n, static_correction=sc)) if n or sc else None
        sim = ReducedCrane(ReducedPlant(basis, crane, planar=planar, rigid_cable=rigid_cable), dt)
    target = float(_get_key(doc, "move.target"))
    c = doc["controller"]
    if c["kind"] == "pd":
        ctl = _PD(target, float(c["Kp"]), float(c["Kd"]), float(c.get("K_theta", 0.0)),
                  float(c.get("K_theta_dot", 0.0)), float(c.get("f_max", math.inf)), float(c["sample_time"]))
        res = sim.run(ini, t_end, controller=ctl)
        omega = math.sqrt(crane.g / crane.l_p)
    else:
        res = sim.run(ini, t_end)
        omega = math.sqrt(crane.g / crane.l_p * (1.0 + crane.m_p / crane.m_T))
    kw = {}
    if "cp_y" in res.output_names and doc["simulator"] == "reduced":
        kw["cp"] = res["cp_y"]
    m = transfer_metrics(res.time, res["x_T"], res["theta"], target=target, x_start=x0, theta_dot=res["theta_dot"],
                         x_T_dot=res["x_T_dot"], x_T_ddot=res["x_T_ddot"], force=res["f_drive"], u=res.inputs[0],
                         omega=omega, pos_tol=_opt(doc, "move.pos_tol", 0.01),
                         swing_tol_deg=_opt(doc, "move.swing_tol_deg", 0.1), **kw).to_dict()
    th = res["theta"]
    swing = math.degrees(float(np.ptp(th))) > 1e-6 and th.size >= 8
    m["f_theta_hz"] = float(peak_frequency(th, res.dt())) if swing else None
    m["f_free_hz"] = math.sqrt(crane.g / crane.l_p * (1.0 + crane.m_p / crane.m_T)) / (2 * math.pi)
    m["x_T_final_m"] = float(res["x_T"][-1])
    m["peak_cp_y_m"] = m.pop("peak_cp_m")
    m.pop("cp_daf", None)
    m["truncated"] = res.truncated
    return m


register_kind("transfer", transfer_run, load=_transfer_load, validate=_transfer_validate,
              optional_keys=_TRANSFER_OPTIONAL, fixed_keys=("frame.model", "simulator", "model.model."),
              plots=("residual_swing_deg", "transfer_time_s", "peak_swing_deg", "f_theta_hz"))


# ----------------------------------------------------------------------------------------
# built-in kind "scenario": a case I / III scenario file (models/case1_*, case3_*)
# ----------------------------------------------------------------------------------------
_SCENARIO_OPTIONAL = ("damping", "dt", "t_end", "coupling", "planar", "flexibility", "crane.g", "crane.c_theta",
                      "crane.c_phi", "crane.c_delta", "initial.x0", "initial.theta0_deg", "initial.phi0_deg",
                      "initial.delta0")


def _scenario_load(sw, base, folder):
    from .io import read_toml

    ref = sw.get("base")
    if not isinstance(ref, str):
        raise GantryError("the scenario kind needs a base scenario", field="sweep.base", value=ref,
                          expected='a scenario file or shipped name, e.g. "case1_payload_mass"')
    p = Path(ref)
    if not p.is_absolute():
        for q in (Path(folder) / ref, Path(folder) / f"{ref}.toml"):
            if q.exists():
                p = q
                break
    data, path = read_toml(p, kind="scenario")
    sc = data.get("scenario")
    if not isinstance(sc, dict) or sc.get("case") not in ("I", "III"):
        raise GantryError("the base must be a case I or III scenario", field="sweep.base", value=str(path),
                          expected="a [scenario] with case = 'I' or 'III' (models/case1_*, case3_*)")
    doc = copy.deepcopy(sc)
    doc.pop("sweep", None)  # the sweep file says what varies
    if base:
        _merge(doc, base)
    fref = doc.get("frame")
    if not isinstance(fref, str):
        raise GantryError("the scenario must name its frame model", field="scenario.frame", value=fref,
                          expected='a model name, e.g. "thesis_frame"')
    doc["model"], _ = _load_frame_model_dict(fref, path.parent)
    _scenario_validate(doc)
    return doc, str(path)


def _scenario_specs(doc):
    from .cases import parse_crane_scenario
    from .io import parse_model

    sc = {k: v for k, v in doc.items() if k != "model"}
    h = hashlib.sha256(_canonical(doc["model"]).encode()).hexdigest()
    model = _cached(("model-full", h), lambda: parse_model(doc["model"]))
    specs = parse_crane_scenario(sc, model)
    if len(specs) != 1:
        raise GantryError("a sweep run is one run: the scenario lists several flexibilities", field="flexibility",
                          value=sc.get("flexibility"), expected='one flexibility (sweep "flexibility" to vary it)')
    return specs[0], h


def _scenario_validate(doc):
    _scenario_specs(doc)


def scenario_run(doc):
    """Run kind ``"scenario"``: one case I / III run of a scenario file (:func:`~gantryctl.cases.run_crane`).

    Parameters
    ----------
    doc : dict
        The ``[scenario]`` table with the swept values set, the frame model embedded
        under ``model``.

    Returns
    -------
    dict
        :func:`~gantryctl.cases.crane_summary` figures (swing frequencies [Hz], maxima
        [deg] and [m], DAF at c_p for a flexible frame).
    """
    from .cases import crane_summary, run_crane
    from .fe.assemble import assemble

    spec, h = _scenario_specs(doc)
    fem = assemble(spec.frame)
    run = run_crane(fem, spec.crane, progress=False, **spec.kwargs)
    return crane_summary(run, frame=fem)


register_kind("scenario", scenario_run, load=_scenario_load, validate=_scenario_validate,
              optional_keys=_SCENARIO_OPTIONAL, fixed_keys=("frame", "model.model."), plots=("f_theta_hz", "max_abs_theta_deg", "max_abs_cp_uy_m"))
