"""Parametric studies of load cases I and III (thesis Sec. 5.4 and 5.6).

A study is a case I/III scenario file (``models/case1_*.toml``, ``models/case3_*.toml``;
format in ``docs/scenarios.md``), usually with a ``[scenario.sweep]``. :func:`run_study`
runs every spec of it, adds the **rigid reference run** each flexible run is compared
with (same crane, drive and initial swing; rigid frame and cable), and returns a tidy
table: one row (a dict) per run, holding the figures of
:func:`gantryctl.cases.crane_summary` plus

``parameter``, ``value``
    The swept parameter and its value in this row (None without a sweep).
``f_theta_rigid_hz``, ``f_phi_rigid_hz``
    Dominant swing frequencies of the rigid reference [Hz].
``static_max_cp_{ux,uy,uz}_m``
    Largest quasi-static displacement of c_p [m] under the weight ``(m_T + m_p) g`` at
    the trolley's position ``x_T(t)`` (payload hanging straight down), over the run.
``daf_thesis_cp_{ux,uy,uz}``
    The thesis' DAF (Sec. 5.6, ref. [44]): largest ``|u_cp|`` of the run over that largest
    static displacement (``inf`` when the static one is zero, e.g. axial and lateral at
    c_p for a trolley at the centre of the symmetric frame). ``crane_summary``'s own
    ``daf_cp_*`` divide by the static deflection under the crane *at its start*
    (including the initial swing's horizontal pull), which is a different figure.
``seconds``, ``note``
    Wall time of the run [s]; remarks (e.g. a run truncated when the trolley left
    the beam; the free, force-driven trolley has no brake and rolls on the sagging
    top beam after the drive stops).

Runs can be spread over processes (``workers``); each process builds its own CasADi
models. SI units throughout.
"""

from __future__ import annotations

import math
import re
import sys
import time as _time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from .cases import crane_summary, run_crane, static_cp_path
from .crane_scenarios import parse_crane_scenario
from .coupled import TopBeamSupport
from .errors import GantryError, SimulationError
from .fe.assemble import FEModel, assemble
from .fe.element import shape_functions
from .io import load_model, models_dir, read_toml


__all__ = [
    "Study",
    "StudyTable",
    "load_study",
    "shipped_studies",
    "run_study",
    "static_cp_path",
    "format_table",
    "DEFAULT_COLUMNS",
]

#: Columns :func:`format_table` shows by default (those present in the rows).
DEFAULT_COLUMNS = ("label", "flexibility", "f_theta_hz", "f_phi_hz", "f_theta_rigid_hz", "max_abs_theta_deg",
                   "max_abs_delta_theta_deg", "max_abs_delta_phi_deg", "max_delta_m", "max_abs_cp_ux_m",
                   "max_abs_cp_uy_m", "max_abs_cp_uz_m", "daf_thesis_cp_ux", "daf_thesis_cp_uy",
                   "daf_thesis_cp_uz", "x_T_final_m", "note")


# ----------------------------------------------------------------------------------------
# loading
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Study:
    """A loaded case I/III study.

    Attributes
    ----------
    name : str
        Study name (``[scenario] name`` or the file stem).
    description : str
        Free text from the file.
    case : str
        ``"I"`` or ``"III"``.
    source : str
        File it came from.
    parameter : str or None
        The swept parameter (``[scenario.sweep] parameter``).
    specs : tuple of CraneRunSpec
        The runs, in the file's order.
    values : tuple
        ``(flexibility, sweep value)`` of each spec.
    """

    name: str
    description: str
    case: str
    source: str
    parameter: object
    specs: tuple
    values: tuple


def shipped_studies():
    """Names of the shipped case I/III study files (``models/case1_*``, ``models/case3_*``).

    Returns
    -------
    list of str
    """
    return sorted(p.stem for p in models_dir().glob("case[13]_*.toml"))


def _read_toml(path):
    return read_toml(path, kind="scenario")


def load_study(path_or_name):
    """Read a case I/III scenario file into a :class:`Study`.

    Parameters
    ----------
    path_or_name : str or Path
        The file, or the name of a shipped study (``"case1_damping"``).

    Returns
    -------
    Study

    Raises
    ------
    GantryError
        Naming the file and the field.
    """
    data, p = _read_toml(path_or_name)
    try:
        sc = data.get("scenario")
        if not isinstance(sc, dict):
            raise GantryError("missing [scenario] table", field="scenario", expected="a [scenario] table")
        extra = sorted(set(data) - {"scenario"})
        if extra:
            raise GantryError("unknown top-level table(s): " + ", ".join(extra), field=extra[0],
                              expected="only [scenario] (the frame is named by scenario.frame)")
        ref = sc.get("frame")
        if not isinstance(ref, str):
            raise GantryError("the scenario must name its frame model", field="scenario.frame", value=ref,
                              expected='a model file or shipped model name, e.g. "thesis_frame"')
        cand = Path(ref)
        if not cand.is_absolute():
            for q in (p.parent / ref, p.parent / f"{ref}.toml"):
                if q.exists():
                    cand = q
                    break
        frame_model = load_model(cand)
        specs = parse_crane_scenario(sc, frame_model, source=str(p))
        flex = sc.get("flexibility", "full")
        flex_list = [flex] if isinstance(flex, str) else list(flex)
        sweep = sc.get("sweep")
        par = sweep.get("parameter") if sweep else None
        vals = list(sweep.get("values")) if sweep else [None]
        pairs = [(fl, v) for fl in flex_list for v in vals]
        if len(pairs) != len(specs):  # pragma: no cover - parse_crane_scenario's order changed
            raise GantryError("cannot match runs to sweep values", field="scenario.sweep",
                              value=len(specs), expected=f"{len(pairs)} runs")
        pairs = tuple((v if par == "flexibility" else fl, v) for fl, v in pairs)
        return Study(name=sc.get("name") or p.stem, description=sc.get("description", ""), case=sc["case"],
                     source=str(p), parameter=par, specs=specs, values=pairs)
    except GantryError as exc:
        raise exc.with_source(str(p)) from None


# ----------------------------------------------------------------------------------------
# static reference along the trolley's path
# ----------------------------------------------------------------------------------------
# ----------------------------------------------------------------------------------------
# running
# ----------------------------------------------------------------------------------------
class StudyTable(list):
    """The rows (dicts) of a study, with the study and optionally the runs attached.

    Parameters
    ----------
    rows : iterable of dict
        One dict per run.
    study : Study, optional
        The study the rows came from.
    runs : dict, optional
        ``label -> SimulationResult`` (when ``run_study(..., keep_runs=True)``).
    rigid_runs : dict, optional
        The rigid reference runs, by the label of the row they serve.
    """

    def __init__(self, rows=(), study=None, runs=None, rigid_runs=None):
        super().__init__(rows)
        self.study = study
        self.runs = runs or {}
        self.rigid_runs = rigid_runs or {}

    def to_pandas(self):
        """The rows as a DataFrame (pandas imported on demand).

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        return pd.DataFrame(list(self))

    def row(self, label):
        """The row with this label.

        Parameters
        ----------
        label : str
            Row label (``"k=25000.0"``, ``"full"``, ...).

        Returns
        -------
        dict
        """
        for r in self:
            if r["label"] == label:
                return r
        raise GantryError("no such row", field="label", value=label,
                          expected=", ".join(str(r["label"]) for r in self))

    def column(self, key):
        """One figure over the rows, in order, as a float array (NaN where missing).

        Parameters
        ----------
        key : str
            Column name.

        Returns
        -------
        ndarray
        """
        return np.array([np.nan if r.get(key) is None else float(r[key]) for r in self])


#: Swing amplitudes below this [deg] count as numerical noise (no frequency reported).
_NOISE_DEG = 1e-6

_EXIT = re.compile(r"left the top beam at t = ([-+0-9.eE]+) s")


def _execute(job):
    """Run one job ``(frame_or_fem, crane, kwargs)``; retry up to the exit if the trolley leaves."""
    frame, crane, kw = job
    t0 = _time.perf_counter()
    note = ""
    try:
        run = run_crane(frame, crane, progress=False, **kw)
    except SimulationError as exc:
        m = _EXIT.search(str(exc))
        if exc.field != "x_T" or m is None:
            raise
        t_exit = float(m.group(1))
        dt = kw["dt"]
        t_new = math.floor(t_exit / dt - 1.0) * dt
        if t_new < 10 * dt:
            raise
        run = run_crane(frame, crane, progress=False, **{**kw, "t_end": t_new})
        note = (f"trolley left the beam at t = {t_exit:.4g} s (x_T = {float(exc.value):.4g} m); "
                f"run truncated to {t_new:.4g} s")
    if run.info.get("truncated"):
        note = f"trolley left the beam ({run.info['message']}); run truncated to {run.time[-1]:.4g} s"
    return run, _time.perf_counter() - t0, note


def _rigid_key(spec, L):
    c, kw = spec.crane, spec.kwargs
    x0 = kw.get("x0")
    return (c.m_T, c.m_p, c.l_p, c.g, c.c_theta, c.c_phi, repr(kw["drive"]), 0.5 * L if x0 is None else x0,
            kw.get("theta0"), kw.get("phi0"), kw["t_end"], kw["dt"], kw.get("planar"), L)


def _progress_fn(progress, total):
    if progress is None or progress is False:
        return lambda done, row: None
    if callable(progress):
        return lambda done, row: progress(done, total, row)

    def show(done, row):
        print(f"[{done}/{total}] {row.get('study')}: {row['label']} ({row.get('seconds', 0):.2f} s)",
              file=sys.stderr, flush=True)

    return show


def run_study(path_or_name, *, t_end=None, progress=None, workers=None, keep_runs=False):
    """Run a case I/III study with its rigid references; one summary row per run.

    Parameters
    ----------
    path_or_name : str, Path or Study
        Study file, shipped study name (``"case1_cable_stiffness"``) or a loaded study.
    t_end : float, optional
        Override the file's duration [s] (shortened runs for tests).
    progress : bool or callable, optional
        True: one line per finished run on stderr; a callable is called as
        ``progress(done, total, row)``. Default: silent.
    workers : int, optional
        Processes to spread the runs over (``concurrent.futures``, spawn start method;
        each process builds its own CasADi models). Default: serial.
    keep_runs : bool
        Attach the :class:`~gantryctl.result.SimulationResult` histories to the table
        (``.runs``, ``.rigid_runs``).

    Returns
    -------
    StudyTable
        A list of dicts (see the module docstring for the columns), in the file's order.
    """
    study = path_or_name if isinstance(path_or_name, Study) else load_study(path_or_name)
    specs = list(study.specs)
    if t_end is not None:
        specs = [replace(s, kwargs={**s.kwargs, "t_end": float(t_end)}) for s in specs]
    fems = {}

    def fem_of(frame):
        # keyed by id: the frame is kept alive in the value so the id is not reused
        if id(frame) not in fems:
            fems[id(frame)] = (frame, assemble(frame))
        return fems[id(frame)][1]

    jobs, spec_job, rigid_job = _plan_jobs(specs, fem_of, workers)
    show = _progress_fn(progress, len(jobs))
    if workers and workers > 1:
        results = _run_jobs_parallel(jobs, workers, show, study.name)
    else:
        labels = [specs[spec_job.index(i)].label if i in spec_job else "rigid reference" for i in range(len(jobs))]
        results = _run_jobs_serial(jobs, labels, show, study.name)

    rows, runs, rigid_runs = [], {}, {}
    for n, s in enumerate(specs):
        run, secs, note = results[spec_job[n]]
        ref, _, ref_note = results[rigid_job[n]]
        rows.append(_study_row(study, n, s, run, ref, fem_of(s.frame), secs, note, ref_note))
        if keep_runs:
            runs[s.label] = run
            rigid_runs[s.label] = ref
    return StudyTable(rows, study=study, runs=runs, rigid_runs=rigid_runs)


def _plan_jobs(specs, fem_of, workers):
    """The jobs of a study: the specs themselves, then one rigid reference per distinct
    crane / drive / start that no rigid spec already covers.

    Parameters
    ----------
    specs : list of CraneRunSpec
        The study's runs.
    fem_of : callable
        ``frame -> FEModel``, assembled once per frame.
    workers : int or None
        As in :func:`run_study`: with more than one, jobs carry the frame (each process
        assembles its own) instead of the assembled model.

    Returns
    -------
    jobs : list of tuple
        ``(frame_or_fem, crane, kwargs)`` for :func:`_execute`.
    spec_job, rigid_job : list of int
        Index into ``jobs`` of each spec's run and of its rigid reference.
    """
    jobs, spec_job, rigid_job = [], [], []
    keys = {}
    for s in specs:
        L = s.frame.top_beam_length
        key = _rigid_key(s, L)
        kw = dict(s.kwargs)
        frame_arg = s.frame if workers and workers > 1 else fem_of(s.frame)
        jobs.append((frame_arg, s.crane, kw))
        spec_job.append(len(jobs) - 1)
        if kw["flexibility"] == "rigid" and key not in keys:
            keys[key] = len(jobs) - 1
    for s in specs:
        key = _rigid_key(s, s.frame.top_beam_length)
        if key not in keys:
            kw = dict(s.kwargs, flexibility="rigid", damping=0.0)
            frame_arg = s.frame if workers and workers > 1 else fem_of(s.frame)
            jobs.append((frame_arg, s.crane, kw))
            keys[key] = len(jobs) - 1
        rigid_job.append(keys[key])
    return jobs, spec_job, rigid_job


def _run_jobs_parallel(jobs, workers, show, study_name):
    """Run the jobs on ``workers`` spawned processes, in whatever order they finish.

    Parameters
    ----------
    jobs : list of tuple
        From :func:`_plan_jobs`.
    workers : int
        Number of processes.
    show : callable
        ``show(done, row)`` after each finished job (see :func:`_progress_fn`).
    study_name : str
        For the progress rows.

    Returns
    -------
    list of tuple
        ``(run, seconds, note)`` of each job, in the order of ``jobs``.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results = [None] * len(jobs)
    done = 0
    with ProcessPoolExecutor(max_workers=int(workers), mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(_execute, j): i for i, j in enumerate(jobs)}
        for f in as_completed(futs):
            i = futs[f]
            results[i] = f.result()
            done += 1
            show(done, {"study": study_name, "label": f"job {i}", "seconds": results[i][1]})
    return results


def _run_jobs_serial(jobs, labels, show, study_name):
    """Run the jobs one after the other in this process.

    Parameters
    ----------
    jobs : list of tuple
        From :func:`_plan_jobs`.
    labels : list of str
        Progress label of each job.
    show : callable
        ``show(done, row)`` after each finished job (see :func:`_progress_fn`).
    study_name : str
        For the progress rows.

    Returns
    -------
    list of tuple
        ``(run, seconds, note)`` of each job, in the order of ``jobs``.
    """
    results = [None] * len(jobs)
    for i, j in enumerate(jobs):
        results[i] = _execute(j)
        show(i + 1, {"study": study_name, "label": labels[i], "seconds": results[i][1]})
    return results


def _study_row(study, n, spec, run, ref, fem, secs, note, ref_note):
    """The table row of one run: its summary against its rigid reference.

    Parameters
    ----------
    study : Study
        The study (name, case, swept parameter and values).
    n : int
        Index of the run in ``study.specs``.
    spec : CraneRunSpec
        The run's spec (its label).
    run, ref : SimulationResult
        The run and its rigid reference.
    fem : FEModel
        The assembled frame of the run (for the static reference along the path).
    secs : float
        Wall time of the run [s].
    note, ref_note : str
        Remarks on the run and on its reference (e.g. truncated), possibly empty.

    Returns
    -------
    dict
        The columns described in the module docstring.
    """
    row = {"study": study.name, "case": study.case, "label": spec.label, "parameter": study.parameter,
           "value": study.values[n][1]}
    row.update(crane_summary(run, rigid=ref, frame=fem))
    for ang in ("theta", "phi"):
        # a swing at round-off level (phi under an x-drive on the symmetric frame) has
        # no meaningful dominant frequency
        if row.get(f"max_abs_{ang}_deg", 0.0) < _NOISE_DEG and f"f_{ang}_hz" in row:
            row[f"f_{ang}_hz"] = None
    ref_sum = crane_summary(ref)
    for ang in ("theta", "phi"):
        ok = ref_sum.get(f"max_abs_{ang}_deg", 0.0) >= _NOISE_DEG
        row[f"f_{ang}_rigid_hz"] = ref_sum.get(f"f_{ang}_hz") if ok else None
    for d in ("ux", "uy", "uz"):
        if f"max_abs_static_cp_{d}_m" in row:
            row[f"static_max_cp_{d}_m"] = row.pop(f"max_abs_static_cp_{d}_m")
            daf_d = row.get(f"daf_cp_{d}")
            row[f"daf_thesis_cp_{d}"] = math.inf if daf_d is None else daf_d
    row["seconds"] = secs
    row["note"] = "; ".join(x for x in (note, ("rigid reference: " + ref_note) if ref_note else "") if x)
    return row


# ----------------------------------------------------------------------------------------
# text output
# ----------------------------------------------------------------------------------------
def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf"
        if v == 0.0:
            return "0"
        a = abs(v)
        return f"{v:.4f}" if 1e-2 <= a < 1e4 else f"{v:.4g}"
    return str(v)


def format_table(rows, columns=None, *, markdown=False):
    """Rows of figures as an aligned text (or Markdown) table.

    Parameters
    ----------
    rows : sequence of dict
        E.g. a :class:`StudyTable`.
    columns : sequence of str, optional
        Columns to show; default :data:`DEFAULT_COLUMNS` that any row has.
    markdown : bool
        Markdown pipe table instead of aligned columns.

    Returns
    -------
    str
    """
    rows = list(rows)
    if columns is None:
        columns = [c for c in DEFAULT_COLUMNS if any(c in r and r[c] not in (None, "") for r in rows)]
    cells = [[_fmt(r.get(c)) for c in columns] for r in rows]
    if markdown:
        lines = ["| " + " | ".join(columns) + " |", "|" + "|".join(" --- " for _ in columns) + "|"]
        lines += ["| " + " | ".join(c) + " |" for c in cells]
        return "\n".join(lines)
    width = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]

    def line(vals):
        return "  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(vals, width)))

    return "\n".join([line(list(columns)), line(["-" * w for w in width])] + [line(c) for c in cells])
