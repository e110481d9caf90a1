"""The one result type of every simulator: named time histories, saved atomically.

Modelled on python-control's ``TimeResponseData``: ``time`` and 2-D arrays of signals
with one row per signal (``outputs[i, k]`` is output ``i`` at ``time[k]``), the same
signal names from the rigid, the reduced and the full-FE simulator (see
:mod:`gantryctl.controllers.base` for the list), ``to_pandas()``, and ``.npz`` files that
carry the gantryctl version, the parameters of the run and a hash of the model file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import GantryError

__all__ = ["SimulationResult", "atomic_write", "check_writable", "file_hash", "load_runs", "params_hash", "save_arrays",
           "save_runs"]


def file_hash(path):
    """SHA-256 of a file's bytes (the model-file hash stored with results).

    Parameters
    ----------
    path : str or pathlib.Path
        File to hash.

    Returns
    -------
    str
        Hex digest.
    """
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def params_hash(obj):
    """SHA-256 of a parameter dataclass (a ``Frame``, ``CraneParams``, ...), arrays by value.

    Results carry it beside the parameters, so a report can tell whether two results come
    from the same model even when no model file was involved.

    Parameters
    ----------
    obj : dataclass instance
        Frozen parameter object (nested dataclasses, tuples and arrays allowed).

    Returns
    -------
    str
        Hex digest.
    """
    h = hashlib.sha256()

    def feed(o):
        if dataclasses.is_dataclass(o) and not isinstance(o, type):
            h.update(type(o).__name__.encode())
            for f in dataclasses.fields(o):
                h.update(f.name.encode())
                feed(getattr(o, f.name))
        elif isinstance(o, np.ndarray):
            h.update(str(o.dtype).encode() + str(o.shape).encode())
            h.update(np.ascontiguousarray(o).tobytes())
        elif isinstance(o, (tuple, list)):
            h.update(b"[")
            for v in o:
                feed(v)
            h.update(b"]")
        elif isinstance(o, dict):
            for k in sorted(o, key=str):
                h.update(str(k).encode())
                feed(o[k])
        else:
            h.update(repr(o).encode())

    feed(obj)
    return h.hexdigest()


def check_writable(path, *, field="out", suffixes=None):
    """Check, before any long work, that a result file can be written at ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
        Output file.
    field : str, optional
        Name of the option, for the error message.
    suffixes : sequence of str, optional
        Allowed file suffixes (``(".npz",)``).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    GantryError
        If the directory is missing or not writable, the path is a directory, or the
        suffix is not allowed.
    """
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise GantryError("unsupported file type", field=field, value=str(path),
                          expected="a file name ending in " + " or ".join(suffixes))
    if p.is_dir():
        raise GantryError("is a directory", field=field, value=str(path), expected="a file name")
    d = p.parent if str(p.parent) else Path(".")
    if not d.is_dir():
        raise GantryError("directory does not exist", field=field, value=str(path),
                          expected=f"an existing directory ({d})")
    if not os.access(d, os.W_OK | os.X_OK):
        raise GantryError("directory is not writable", field=field, value=str(path),
                          expected="a writable directory")
    return p


@contextlib.contextmanager
def atomic_write(path, suffix=None):
    """Write a file atomically: yield a temporary path beside ``path``, rename on success.

    An interrupted write (an exception, Ctrl-C, SIGTERM) leaves the previous file intact
    and removes the temporary one.

    Parameters
    ----------
    path : str or pathlib.Path
        Final file name.
    suffix : str, optional
        Suffix of the temporary file (default that of ``path``; numpy appends ``.npz`` to
        names without it).

    Yields
    ------
    pathlib.Path
        The temporary file to write.
    """
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix if suffix is not None else p.suffix,
                               dir=p.parent if str(p.parent) else ".")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _names(x):
    return tuple(str(s) for s in x)


@dataclasses.dataclass(frozen=True, eq=False)
class SimulationResult:
    """Time histories of one simulation with named signals.

    Parameters
    ----------
    time : numpy.ndarray
        Recorded time levels [s], shape ``(nt,)``.
    states : numpy.ndarray
        States, shape ``(n_x, nt)`` (the crane's generalised coordinates and rates; the
        full-FE simulator records the crane states only, its frame coordinates are in
        ``info["n_frame_dofs"]`` and not stored).
    outputs : numpy.ndarray
        Measurements, shape ``(n_y, nt)``: the crane states, ``x_T_ddot`` [m/s^2],
        ``f_drive`` [N] (drive force on the trolley), ``cp_x, cp_y, cp_z`` [m] and any
        further node displacements, ``energy`` [J] when recorded.
    inputs : numpy.ndarray
        Commanded inputs held over each step, shape ``(n_u, nt)`` (the last column
        repeats the last input).
    state_names, output_names, input_names : tuple of str
        Row labels.
    info : dict
        JSON-ready description: simulator, parameters, dt, sample time, gantryctl
        version, model hash; ``truncated`` (bool) and ``message`` if the run stopped
        early.
    """

    time: np.ndarray
    states: np.ndarray
    outputs: np.ndarray
    inputs: np.ndarray
    state_names: tuple
    output_names: tuple
    input_names: tuple
    info: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        nt = np.asarray(self.time).size
        for nm, arr, names in (("states", self.states, self.state_names), ("outputs", self.outputs, self.output_names),
                               ("inputs", self.inputs, self.input_names)):
            a = np.asarray(arr, dtype=float)
            if a.ndim != 2 or a.shape != (len(names), nt):
                raise GantryError(f"{nm} has the wrong shape", field=nm, value=a.shape,
                                  expected=f"({len(names)}, {nt})")
            object.__setattr__(self, nm, a)
        object.__setattr__(self, "time", np.asarray(self.time, dtype=float))
        for nm in ("state_names", "output_names", "input_names"):
            object.__setattr__(self, nm, _names(getattr(self, nm)))

    # -- access ---------------------------------------------------------------------------
    @property
    def truncated(self):
        """True if the run stopped before its end time (see ``info["message"]``)."""
        return bool(self.info.get("truncated", False))

    @property
    def names(self):
        """Every signal name: outputs, then states and inputs not among them."""
        out = list(self.output_names)
        out += [n for n in self.state_names if n not in out]
        out += [n for n in self.input_names if n not in out]
        return tuple(out)

    def __getitem__(self, name):
        """A history by name (outputs first, then states, inputs, ``"time"``).

        Parameters
        ----------
        name : str
            Signal name.

        Returns
        -------
        numpy.ndarray
        """
        if name == "time":
            return self.time
        for names, arr in ((self.output_names, self.outputs), (self.state_names, self.states),
                           (self.input_names, self.inputs)):
            if name in names:
                return arr[names.index(name)]
        raise GantryError("unknown signal", field="name", value=name, expected="one of " + ", ".join(self.names))

    def __contains__(self, name):
        return name == "time" or name in self.names

    def stack(self, names):
        """Several histories side by side, shape ``(nt, len(names))`` (``cp_x, cp_y, cp_z``
        as one array, as :func:`~gantryctl.analysis.daf` takes them).

        Parameters
        ----------
        names : sequence of str
            Signal names.

        Returns
        -------
        numpy.ndarray
        """
        return np.column_stack([self[n] for n in names]) if len(names) else np.zeros((self.time.size, 0))

    def head(self, n, info=None):
        """The first ``n`` samples (a run cut short after the fact, e.g. at a slack cable).

        Parameters
        ----------
        n : int
            Number of samples kept, ``1 <= n``.
        info : dict, optional
            The new ``info`` (default a copy of this one).

        Returns
        -------
        SimulationResult
        """
        n = int(n)
        if n < 1:
            raise GantryError("a result keeps at least one sample", field="n", value=n, expected=">= 1")
        return SimulationResult(self.time[:n], self.states[:, :n], self.outputs[:, :n], self.inputs[:, :n],
                                self.state_names, self.output_names, self.input_names,
                                dict(self.info) if info is None else info)

    def dt(self):
        """The recording interval [s] (time between two stored samples)."""
        return float(self.time[1] - self.time[0]) if self.time.size > 1 else float(self.info.get("dt", 0.0))

    def to_pandas(self):
        """The histories as a :class:`pandas.DataFrame` indexed by time [s].

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        cols = {n: self[n] for n in self.names}
        return pd.DataFrame(cols, index=pd.Index(self.time, name="time"))

    # -- files ----------------------------------------------------------------------------
    def to_arrays(self, prefix=""):
        """Flat dict of arrays for :func:`numpy.savez` (``info`` as a JSON string).

        Parameters
        ----------
        prefix : str, optional
            Key prefix (several results in one file).

        Returns
        -------
        dict
        """
        return {f"{prefix}time": self.time, f"{prefix}states": self.states, f"{prefix}outputs": self.outputs,
                f"{prefix}inputs": self.inputs, f"{prefix}state_names": np.array(self.state_names, dtype=str),
                f"{prefix}output_names": np.array(self.output_names, dtype=str),
                f"{prefix}input_names": np.array(self.input_names, dtype=str),
                f"{prefix}info": np.array(json.dumps(self.info, default=_json_default))}

    def save(self, path):
        """Write to a ``.npz`` file atomically (no pickle); read back with :meth:`load`.

        Parameters
        ----------
        path : str or pathlib.Path
            File name ending in ``.npz``.

        Returns
        -------
        pathlib.Path
        """
        p = check_writable(path, field="path", suffixes=(".npz",))
        save_arrays(p, self.to_arrays())
        return p

    @classmethod
    def from_arrays(cls, z, prefix=""):
        """Rebuild a result from :meth:`to_arrays` output (or an open ``.npz``).

        Parameters
        ----------
        z : mapping
            Arrays by key.
        prefix : str, optional
            Key prefix.

        Returns
        -------
        SimulationResult
        """
        return cls(time=z[f"{prefix}time"], states=z[f"{prefix}states"], outputs=z[f"{prefix}outputs"],
                   inputs=z[f"{prefix}inputs"], state_names=_names(z[f"{prefix}state_names"]),
                   output_names=_names(z[f"{prefix}output_names"]), input_names=_names(z[f"{prefix}input_names"]),
                   info=json.loads(str(z[f"{prefix}info"])))

    @classmethod
    def load(cls, path, prefix=""):
        """Read a result written by :meth:`save`.

        Parameters
        ----------
        path : str or pathlib.Path
            ``.npz`` file.
        prefix : str, optional
            Key prefix (one of several results in a file).

        Returns
        -------
        SimulationResult
        """
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls.from_arrays(z, prefix)
        except (OSError, KeyError, ValueError) as exc:
            raise GantryError(f"not a gantryctl result file ({exc})", field="path", value=str(path),
                              expected="a .npz written by SimulationResult.save") from None


#: Per-result keys of a file (``<prefix>time``, ...), as :meth:`SimulationResult.to_arrays` writes them.
RESULT_KEYS = ("time", "states", "outputs", "inputs", "state_names", "output_names", "input_names", "info")


def save_runs(path, runs, info=None):
    """Write several results to one ``.npz`` atomically (the ``gantryctl simulate --out`` layout).

    The file holds ``labels`` (the run labels in order), each run's arrays under
    ``<label>/`` (:meth:`SimulationResult.to_arrays`) and, if given, a file-level
    ``info`` (JSON: the provenance of the whole file, e.g. the scenario and model files
    and their hashes). :func:`load_runs` reads it back.

    Parameters
    ----------
    path : str or pathlib.Path
        File name ending in ``.npz``.
    runs : dict of str to SimulationResult
        The runs by label (non-empty strings).
    info : dict, optional
        File-level provenance (JSON-ready).

    Returns
    -------
    pathlib.Path
    """
    p = check_writable(path, field="path", suffixes=(".npz",))
    for lab in runs:
        if not isinstance(lab, str) or not lab:
            raise GantryError("bad run label", field="runs", value=lab, expected="a non-empty string")
    arrays = {"labels": np.array(list(runs), dtype=str)}
    for lab, r in runs.items():
        arrays.update(r.to_arrays(prefix=f"{lab}/"))
    if info is not None:
        arrays["info"] = np.array(json.dumps(info, default=_json_default))
    save_arrays(p, arrays)
    return p


def _file_info(z, path):
    """The file-level ``info`` of a several-runs file as a dict (``{}`` if there is none).

    Parameters
    ----------
    z : numpy.lib.npyio.NpzFile
        The open file.
    path : pathlib.Path
        Its name, for the error message.

    Returns
    -------
    dict
    """
    if "info" not in z:
        return {}
    try:
        info = json.loads(str(z["info"]))
    except ValueError as exc:
        raise GantryError(f"the file's info is not JSON ({exc})", field="info", value=str(path),
                          expected="the JSON provenance gantryctl writes") from None
    if not isinstance(info, dict):
        raise GantryError("the file's info is not a JSON object", field="info", value=type(info).__name__,
                          expected="a JSON object")
    return info


def load_runs(path):
    """Every result in a ``.npz`` file, by label.

    Reads both layouts gantryctl writes: one result (:meth:`SimulationResult.save`,
    labelled by ``info["label"]`` or the file stem) and several (:func:`save_runs`:
    ``gantryctl simulate --out``, :func:`gantryctl.simulate.save_results`). The
    file-level provenance of a several-runs file (gantryctl version, scenario and model
    files and their hashes) is copied into each run's ``info`` where the run does not
    set the key itself, so that each run says where it came from.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    dict of str to SimulationResult
        In file order.

    Raises
    ------
    GantryError
        If the file is missing, not a ``.npz``, or lacks an array a result needs (the
        message names the key, the file and what was expected).
    """
    import zipfile

    p = Path(path)
    if not p.is_file():
        raise GantryError("result file not found", field="results", value=str(p), expected="an existing .npz file")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "labels" not in z:
                missing = [k for k in RESULT_KEYS if k not in z]
                if missing:
                    # the MSD layout of an earlier `simulate --out` (time, theta, y): histories only
                    hint = (" (an MSD file written by an earlier gantryctl simulate --out: run the scenario again)"
                            if {"time", "theta", "y"} <= set(z.files) else "")
                    raise GantryError(f"not a gantryctl result file: no '{missing[0]}' array", field=missing[0],
                                      value=f"{p.name} holds " + ", ".join(sorted(z.files)[:12]),
                                      expected="a .npz written by gantryctl simulate --out or SimulationResult.save"
                                               + hint)
                res = SimulationResult.from_arrays(z)
                return {str(res.info.get("label") or p.stem): res}
            labels = [str(s) for s in np.atleast_1d(z["labels"])]
            if not labels or len(set(labels)) != len(labels):
                raise GantryError("the run labels must be distinct and at least one", field="labels", value=labels,
                                  expected="distinct labels")
            prov = _file_info(z, p)
            out = {}
            for lab in labels:
                missing = [k for k in RESULT_KEYS if f"{lab}/{k}" not in z]
                if missing:
                    raise GantryError(f"run '{lab}' is incomplete", field=f"{lab}/{missing[0]}", value=p.name,
                                      expected="every array of a result: " + ", ".join(RESULT_KEYS))
                res = SimulationResult.from_arrays(z, prefix=f"{lab}/")
                # the run's own info wins: only keys it lacks come from the file
                out[lab] = dataclasses.replace(res, info={**prov, **res.info})
            return out
    except GantryError as exc:
        raise exc.with_source(str(p)) if not exc.source else exc
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise GantryError(f"not a gantryctl result file ({exc})", field="results", value=str(p),
                          expected="a .npz written by gantryctl simulate --out or SimulationResult.save") from None


def save_arrays(path, arrays):
    """Write a dict of arrays to ``path`` (``.npz``, compressed) atomically.

    Parameters
    ----------
    path : str or pathlib.Path
        File name ending in ``.npz``.
    arrays : dict
        Arrays by key.
    """
    with atomic_write(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def derived_data_file(kind, name, key, sources):
    """Cache file of data derived from ``key`` by the code in ``sources`` (a lookup table, a bound).

    ``$GANTRYCTL_CACHE/<kind>/<name>_<hash>.npz`` beside the compiled libraries
    (:func:`gantryctl.compiled.cache_dir`); the hash covers ``key`` and the bytes of every
    file in ``sources``, so a change of the code that derives the data gives a new file.

    Parameters
    ----------
    kind : str
        Folder of this kind of data.
    name : str
        File name prefix.
    key : str
        Everything besides the code that decides the data (parameter hashes, sizes, versions).
    sources : sequence of str or pathlib.Path
        Source files of the code that computes it.

    Returns
    -------
    pathlib.Path
    """
    from .compiled import cache_dir

    h = hashlib.sha256(str(key).encode())
    for src in sources:
        h.update(Path(src).read_bytes())
    return cache_dir().parent / kind / f"{name}_{h.hexdigest()[:20]}.npz"


def save_derived_data(path, arrays):
    """Write derived data atomically into its cache file (a failure to write only costs the next build).

    Parameters
    ----------
    path : pathlib.Path
        From :func:`derived_data_file`.
    arrays : dict
        Arrays by key.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_arrays(path, arrays)
    except OSError:
        pass


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    return str(o)
