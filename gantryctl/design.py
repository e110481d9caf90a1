"""Controller design files -> controller + plant + scenario; the chapter 6 benchmark runner.

A design file (``designs/<name>.toml``) names one controller, how it is designed
(``[controller]``), the drive it commands (``[drive]``) and the scenario it is validated in
(``[scenario]``, overriding the keys of the benchmark scenario ``designs/benchmark.toml``).
``designs/benchmark.toml`` holds the chapter 6 benchmark scenario (``[scenario]``) and the
list of designs it runs (``[benchmark] designs``). Every key, its unit and range is in
``docs/designs.md`` (generated from the schemas here: :func:`schema_markdown`).

The benchmark (thesis Sec. 6.2): the thesis frame, the chapter 6 crane (``m_p = 200 kg``),
planar swing (the thesis sets ``phi = 0`` in chapter 6), an initial in-plane swing
``theta0 = 5 deg`` (Table 5.3; "the disturbance is the initial condition of the payload
swing angle"), a transfer from ``x_start = margin`` to ``target = L - margin`` along the
top beam of length ``L`` with ``|x_T''| <= a_max = 1 m/s^2``. The margin keeps an
overshoot on the beam; a run whose trolley leaves the beam anyway is truncated by the
simulator and reported as a failed row.

Each controller kind plugs in through :data:`KINDS` (a :class:`ControllerKind` with the
schema of its ``[controller]`` table, the drives it may command and a builder). A kind
whose module is not importable is listed but refused with a clear error.

Runs are scored by :func:`gantryctl.analysis.transfer_metrics`; on the flexible plants the
c_p DAF is taken against the static vertical c_p deflection under the hanging crane at the
trolley's current position (an influence line of the FE frame, interpolated along the path).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import time as _time
from pathlib import Path

import numpy as np

from .errors import GantryError, SimulationError

__all__ = ["Key", "ControllerKind", "KINDS", "SCENARIO_KEYS", "DRIVE_KEYS", "DESIGN_KEYS", "BENCHMARK_KEYS",
           "Scenario", "DesignSpec", "BenchmarkSpec", "Plan", "Row", "designs_dir", "shipped_designs",
           "resolve_design", "load_design", "load_benchmark", "load", "parse_design", "resolve_scenario",
           "with_overrides", "run_one", "run_design", "run_benchmark", "static_cp", "swing_omega", "time_optimal_bound",
           "mpc_controller", "rows_table", "metrics_dict", "save_figure", "schema_markdown"]

_PLANTS = ("rigid", "flexible", "reduced")
_SENSOR_NAMES = ("x_T", "x_T_dot", "theta", "theta_dot", "phi", "phi_dot", "delta", "delta_dot", "x_T_ddot",
                 "f_drive", "cp_x", "cp_y", "cp_z")


# ----------------------------------------------------------------------------------------
# schemas
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Key:
    """One key of a design-file table: type, default, unit, range and meaning.

    Parameters
    ----------
    kind : {"number", "int", "bool", "str", "strings", "numbers", "table"}
        TOML type (``"strings"``, ``"numbers"``: lists; ``"table"``: a table of numbers).
    default : object
        Value when the key is absent (``None``: absent means "derived", see ``doc``).
    unit : str, optional
        SI unit of the value (``""`` for none).
    lo, hi : float, optional
        Closed range of a number; ``lo_open``/``hi_open`` make an end open.
    lo_open, hi_open : bool, optional
        Open range ends.
    choices : tuple of str, optional
        Allowed strings (for ``"str"`` and each item of ``"strings"``).
    doc : str, optional
        Meaning of the key.
    size : int, optional
        Length of a ``"numbers"`` list.
    """

    kind: str
    default: object = None
    unit: str = ""
    lo: float = None
    hi: float = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = None
    doc: str = ""
    size: int = None

    def range_text(self):
        """The allowed values as text (for messages and docs)."""
        if self.choices is not None:
            one = " | ".join(repr(c) for c in self.choices)
            return f"list of {one}" if self.kind == "strings" else one
        if self.kind == "bool":
            return "true | false"
        if self.kind in ("number", "int"):
            if self.lo is None and self.hi is None:
                return "any"
            a = "-inf" if self.lo is None else f"{self.lo:g}"
            b = "inf" if self.hi is None else f"{self.hi:g}"
            return ("(" if self.lo_open or self.lo is None else "[") + f"{a}, {b}" + (
                ")" if self.hi_open or self.hi is None else "]")
        if self.kind == "table":
            return "table of numbers >= 0"
        if self.kind == "numbers":
            return f"{self.size} numbers" if self.lo is None else f"{self.size} numbers >= {self.lo:g}"
        return "text"

    def check(self, value, field):
        """The value converted and checked, or a :class:`GantryError` naming ``field``.

        Parameters
        ----------
        value : object
            The TOML value.
        field : str
            Dotted key name for the message.

        Returns
        -------
        object
        """
        exp = self.range_text() + (f" [{self.unit}]" if self.unit else "")
        k = self.kind
        if k in ("number", "int"):
            ok_type = (isinstance(value, int) if k == "int" else isinstance(value, (int, float)))
            if isinstance(value, bool) or not ok_type:
                raise GantryError("must be " + ("an integer" if k == "int" else "a number"), field=field,
                                  value=value, expected=exp)
            v = int(value) if k == "int" else float(value)
            if not math.isfinite(v):
                raise GantryError("must be finite", field=field, value=value, expected=exp)
            if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
                raise GantryError("out of range", field=field, value=value, expected=exp)
            if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
                raise GantryError("out of range", field=field, value=value, expected=exp)
            return v
        if k == "bool":
            if not isinstance(value, bool):
                raise GantryError("must be true or false", field=field, value=value, expected=exp)
            return value
        if k == "str":
            if not isinstance(value, str):
                raise GantryError("must be a string", field=field, value=value, expected=exp)
            if self.choices is not None and value not in self.choices:
                raise GantryError("unknown value" + _suggest(value, self.choices), field=field, value=value,
                                  expected=exp)
            return value
        if k == "strings":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
                raise GantryError("must be a non-empty list of strings", field=field, value=value, expected=exp)
            for v in value:
                if self.choices is not None and v not in self.choices:
                    raise GantryError("unknown value" + _suggest(v, self.choices), field=field, value=v, expected=exp)
            if len(set(value)) != len(value):
                raise GantryError("repeated entries", field=field, value=value, expected="each entry once")
            return tuple(value)
        if k == "numbers":
            if (not isinstance(value, list) or len(value) != self.size
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
                raise GantryError(f"must be a list of {self.size} numbers", field=field, value=value, expected=exp)
            vals = tuple(float(v) for v in value)
            if not all(math.isfinite(v) for v in vals) or (self.lo is not None and min(vals) < self.lo):
                raise GantryError("out of range", field=field, value=value, expected=exp)
            return vals
        if k == "table":
            if not isinstance(value, dict):
                raise GantryError("must be a table", field=field, value=value, expected=exp)
            out = {}
            for kk, vv in value.items():
                if isinstance(vv, bool) or not isinstance(vv, (int, float)) or not math.isfinite(vv) or vv < 0:
                    raise GantryError("must be a number >= 0", field=f"{field}.{kk}", value=vv, expected=">= 0")
                out[str(kk)] = float(vv)
            return out
        raise AssertionError(k)  # pragma: no cover


def _suggest(word, pool):
    m = difflib.get_close_matches(str(word), [str(p) for p in pool], n=1, cutoff=0.5)
    return f" (did you mean {m[0]!r}?)" if m else ""


def _read_table(data, schema, path, *, required=()):
    """Checked values of one TOML table against ``schema`` (defaults filled in)."""
    if not isinstance(data, dict):
        raise GantryError("must be a table", field=path, value=type(data).__name__, expected="a TOML table")
    unknown = [k for k in data if k not in schema]
    if unknown:
        k = unknown[0]
        raise GantryError("unknown key" + _suggest(k, schema), field=f"{path}.{k}", value=k,
                          expected="one of " + ", ".join(schema))
    for k in required:
        if k not in data:
            raise GantryError("missing required key", field=f"{path}.{k}", expected=schema[k].range_text())
    return {k: (schema[k].check(data[k], f"{path}.{k}") if k in data else schema[k].default) for k in schema}


#: Keys of ``[scenario]`` (benchmark.toml; overridden per design file).
SCENARIO_KEYS = {
    "frame": Key("str", "thesis_frame", doc="frame model: a shipped name (models/) or a .toml path"),
    "crane": Key("str", "crane_thesis", doc="crane parameter file: shipped name (models/cranes/) or path"),
    "crane_variant": Key("str", "chapter6", doc="variant of the crane file ('' for none); chapter6: m_p = 200 kg"),
    "dt": Key("number", 0.005, "s", 0.0, 0.02, lo_open=True, doc="time step of every simulator"),
    "t_end": Key("number", 30.0, "s", 0.0, 600.0, lo_open=True, doc="simulated time per run"),
    "margin": Key("number", 0.5, "m", 0.0, None, doc="distance of start and target from the beam ends "
                                                      "(< half the top-beam length)"),
    "x_start": Key("number", None, "m", 0.0, None, doc="start position; default margin"),
    "target": Key("number", None, "m", 0.0, None, doc="target position; default L - margin"),
    "a_max": Key("number", 1.0, "m/s^2", 0.0, 20.0, lo_open=True, doc="trolley acceleration limit |x_T''|"),
    "v_max": Key("number", None, "m/s", 0.0, 20.0, lo_open=True, doc="trolley speed limit (none by default)"),
    "theta0_deg": Key("number", 5.0, "deg", -60.0, 60.0, doc="initial in-plane swing (Table 5.3: 5 deg)"),
    "phi0_deg": Key("number", 0.0, "deg", -60.0, 60.0, doc="initial out-of-plane swing (planar = false only)"),
    "planar": Key("bool", True, doc="planar swing (chapter 6 sets phi = 0)"),
    "plants": Key("strings", ("rigid", "flexible"), choices=_PLANTS,
                  doc="plants each design runs on: rigid (RigidCrane), flexible (FECrane, full nonlinear FE), "
                      "reduced (ReducedCrane)"),
    "cable": Key("str", "flexible", choices=("flexible", "rigid"), doc="elastic (k) or inextensible hoist cable"),
    "frame_damping": Key("number", 0.0, "-", 0.0, 0.2, doc="Rayleigh damping ratio of the frame's two lowest modes"),
    "coupling": Key("str", "corrected", choices=("corrected", "thesis", "iterated"),
                    doc="frame-crane coupling of the FE simulator"),
    "frame_start": Key("str", "static", choices=("static", "static_vertical", "rest"),
                       doc="initial frame state of the flexible plants"),
    "n_modes": Key("int", 20, "-", 1, 200, doc="frame modes of the reduced plant"),
    "sample_time": Key("number", 0.01, "s", 0.0, 1.0, lo_open=True,
                       doc="controller sample time (a multiple of dt on the flexible plant)"),
    "sensors": Key("strings", ("x_T", "x_T_dot", "theta", "theta_dot"), choices=_SENSOR_NAMES,
                   doc="measurements fed to a feedback controller, in order"),
    "noise": Key("table", {}, "sensor unit", doc="white measurement noise: sensor = standard deviation (SI)"),
    "seed": Key("int", 0, "-", 0, None, doc="seed of the noise generator"),
    "pos_tol": Key("number", 0.01, "m", 0.0, 1.0, lo_open=True, doc="arrival band of the position"),
    "swing_tol_deg": Key("number", 0.1, "deg", 0.0, 10.0, lo_open=True, doc="arrival band of the swing amplitude"),
    "record_every": Key("int", 1, "-", 1, 1000, doc="record every n-th step"),
}

#: Keys of ``[drive]`` (default kind and limits depend on the controller kind).
DRIVE_KEYS = {
    "kind": Key("str", None, choices=("force", "acceleration", "velocity"),
                doc="what the controller commands: drive force f_x, acceleration a_x or velocity v_x"),
    "a_max": Key("number", None, "m/s^2", 0.0, None, lo_open=True,
                 doc="acceleration limit of an acceleration / velocity drive; default scenario a_max"),
    "v_max": Key("number", None, "m/s", 0.0, None, lo_open=True, doc="speed limit (default scenario v_max)"),
    "f_max": Key("number", None, "N", 0.0, None, lo_open=True, doc="force limit of a force drive (none by default)"),
    "tau": Key("number", 0.0, "s", 0.0, 10.0, doc="speed-loop time constant of a velocity drive"),
}

#: Keys of ``[design]``.
DESIGN_KEYS = {
    "name": Key("str", None, doc="label of the design (default: the file name)"),
    "description": Key("str", "", doc="one line on what it is"),
    "kind": Key("str", None, doc="controller kind: " + ", ".join(("shaper", "pid", "fuzzy", "lqr", "mpc"))),
    "basis": Key("str", None, choices=("thesis", "tuned"),
                 doc="thesis: as printed in the thesis (read as faithfully as the text allows); tuned: designed here"),
    "scenario": Key("str", "benchmark", doc="benchmark file whose [scenario] is the base (shipped name or path)"),
}

#: Keys of ``[benchmark]`` in benchmark.toml.
BENCHMARK_KEYS = {
    "name": Key("str", None, doc="label"),
    "description": Key("str", "", doc="one line"),
    "designs": Key("strings", None, doc="design files run by the benchmark (shipped names or paths)"),
    "workers": Key("int", 2, "-", 1, 64, doc="worker processes (one design per task)"),
}


# ----------------------------------------------------------------------------------------
# controller kinds
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Plan:
    """What a controller builder returns for one plant: an open-loop input or a controller.

    Parameters
    ----------
    inputs : callable, optional
        Open-loop command ``u(t)`` (with ``switch_times`` if piecewise constant).
    controller : callable, optional
        Feedback ``controller(t, y) -> u`` (the protocol of
        :mod:`gantryctl.controllers.base`).
    info : dict, optional
        JSON-ready description of the designed controller (shaper impulses, gains).
    """

    inputs: object = None
    controller: object = None
    info: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ControllerKind:
    """A controller kind the design files can name.

    Parameters
    ----------
    name : str
        ``[design] kind``.
    module : str
        Module it needs (``gantryctl.controllers.shaping``); the kind is unavailable if it
        cannot be imported.
    keys : dict of str to Key
        Schema of the ``[controller]`` table.
    drives : tuple of str
        Drive kinds it may command (the first is the default).
    build : callable
        ``build(spec, ctx) -> Plan`` with the :class:`DesignSpec` and a :class:`_Context`
        (plant name, scenario, crane, frame, simulator, a per-design cache).
    """

    name: str
    module: str
    keys: dict
    drives: tuple
    build: object

    def available(self):
        """True if the kind's module imports."""
        import importlib

        try:
            importlib.import_module(self.module)
        except ImportError:
            return False
        return True


# -- input shaping ------------------------------------------------------------------------
_SHAPER_KEYS = {
    "method": Key("str", "plant", choices=("thesis", "plant", "frequency"),
                  doc="thesis: a reading of Table 6.1; plant: design_from_plant on a linear plant; "
                      "frequency: at f_hz, zeta"),
    "reading": Key("str", None, choices=("printed", "stated", "acceleration"),
                   doc="method = thesis: Table 6.1 as printed (0.8634 Hz), at the stated 1.1147 Hz, or at "
                       "sqrt(g/l)/2pi (acceleration input)"),
    "shaper": Key("str", "zvdd", choices=("zv", "zvd", "zvdd", "ei"), doc="method = plant / frequency: shaper type"),
    "design_plant": Key("str", "flexible", choices=("rigid", "flexible"),
                        doc="method = plant: linear plant the swing pole is read from (flexible: the FE frame's "
                            "first n_modes modes)"),
    "design_position": Key("number", None, "m", 0.0, None,
                           doc="method = plant: trolley position of the linearisation; default mid-span"),
    "n_modes": Key("int", 6, "-", 1, 100, doc="method = plant, flexible: frame modes of the linear plant"),
    "f_hz": Key("number", None, "Hz", 0.0, 100.0, lo_open=True, doc="method = frequency: design frequency"),
    "zeta": Key("number", 0.0, "-", 0.0, 1.0, hi_open=True, doc="method = frequency: design damping ratio"),
    "vtol": Key("number", 0.05, "-", 0.0, 1.0, lo_open=True, hi_open=True, doc="shaper = ei: tolerable vibration"),
}

_SHAPER_ONLY = {"reading": ("thesis",), "design_plant": ("plant",), "design_position": ("plant",),
                "n_modes": ("plant",), "f_hz": ("frequency",)}


def _check_method_keys(raw, method, only, path):
    for k, methods in only.items():
        if k in raw and method not in methods:
            raise GantryError(f"applies only with method = {' or '.join(repr(m) for m in methods)}",
                              field=f"{path}.{k}", value=raw[k], expected=f"no {k} with method = {method!r}")


def _linear_plant_for(spec, ctx, trolley, which, s, n_modes):
    """A linear plant (cached per process) for a design: rigid or flexible frame."""
    from .linearize import linear_plant, linearize
    from .reduce import ReducedPlant

    scn = ctx.scenario
    key = (which, trolley, scn.frame, scn.crane, scn.crane_variant, scn.planar, scn.cable, float(s), int(n_modes))
    sys = _LINEAR_CACHE.get(key)
    if sys is None:
        rigid_cable = scn.cable == "rigid"
        if which == "rigid":
            sys = linearize(ReducedPlant(None, ctx.crane, planar=scn.planar, rigid_cable=rigid_cable,
                                         trolley=trolley), s)
        else:
            sys = linear_plant(ctx.frame, s, n_modes=n_modes, crane=ctx.crane, planar=scn.planar,
                               rigid_cable=rigid_cable, trolley=trolley)
        _LINEAR_CACHE[key] = sys
    return sys


_LINEAR_CACHE = {}


def _build_shaper(spec, ctx):
    from .controllers import shaping as sh

    c = spec.controller
    shaper = ctx.cache.get("shaper")
    if shaper is None:
        m = c["method"]
        if m == "thesis":
            shaper = sh.thesis_zvdd(c["reading"] or "printed", ctx.crane)
        elif m == "frequency":
            if c["f_hz"] is None:
                raise GantryError("method = 'frequency' needs f_hz", field="controller.f_hz",
                                  expected="a frequency (0, 100] Hz").with_source(spec.source)
            shaper = sh.design_shaper(c["shaper"], c["f_hz"], c["zeta"], vtol=c["vtol"])
        else:
            s = ctx.scenario.length / 2 if c["design_position"] is None else c["design_position"]
            if not 0.0 <= s <= ctx.scenario.length:
                raise GantryError("design position off the top beam", field="controller.design_position", value=s,
                                  expected=f"0 ... {ctx.scenario.length:g} m").with_source(spec.source)
            from .drives import plant_mode

            sys = _linear_plant_for(spec, ctx, plant_mode(spec.drive), c["design_plant"], s, c["n_modes"])
            shaper = sh.design_from_plant(sys, "swing", c["shaper"], vtol=c["vtol"])
        ctx.cache["shaper"] = shaper
    scn = ctx.scenario
    d = scn.target - scn.x_start
    ref = sh.bang_bang(abs(d), scn.a_max, scn.v_max)
    if d < 0:
        ref = sh.PiecewiseConstant(ref.breaks, -ref.values, rest=ref.rest)
    info = {"shaper": shaper.name, "frequency_hz": shaper.frequency, "damping": shaper.damping,
            "times_s": shaper.times.tolist(), "amplitudes": shaper.amplitudes.tolist(),
            "reference": "bang-bang acceleration", "reference_a_max": scn.a_max,
            "reference_switch_times_s": ref.breaks.tolist()}
    return Plan(inputs=shaper.shape(ref), info=info)


def _validate_shaper(spec_raw, values, path):
    _check_method_keys(spec_raw, values["method"], _SHAPER_ONLY, path)
    if values["method"] == "thesis" and "shaper" in spec_raw and spec_raw["shaper"] != "zvdd":
        raise GantryError("the thesis' shaper is a ZVDD", field=f"{path}.shaper", value=spec_raw["shaper"],
                          expected="'zvdd' (or method = 'plant' / 'frequency')")
    if values["method"] == "frequency" and values["f_hz"] is None:
        raise GantryError("method = 'frequency' needs f_hz", field=f"{path}.f_hz", expected="(0, 100] Hz")


# -- references for the feedback controllers ----------------------------------------------
class _SampledReference:
    """A trolley reference ``r(t)`` [m] tabulated on the controller's sample grid.

    The controllers ask for ``r`` at ``t_k = k Ts`` only; one vectorised evaluation of a
    :class:`~gantryctl.loads.Trajectory` up front replaces a per-sample call (about 1 ms
    each), exact at the sample times (linear in between).
    """

    def __init__(self, traj, t_end, Ts):
        t = np.arange(int(math.ceil(t_end / Ts)) + 2) * Ts
        self.t, self.x = t, np.asarray(traj.evaluate(t)[0], dtype=float)

    def __call__(self, t):
        return float(np.interp(t, self.t, self.x))


def _stretched_crane(scn, crane):
    """The crane with ``l_p`` replaced by the statically stretched cable length (rigid-cable models
    of the elastic-cable plant swing at the same ``sqrt(g / l)``)."""
    if scn.cable == "rigid":
        return crane
    return dataclasses.replace(crane, l_p=crane.l_p + crane.m_p * crane.g / crane.k)


_BOUNDS = {}


def time_optimal_bound(scn, crane, *, a_max=None, theta0=True):
    """The time-optimal rest-to-rest bound of the scenario's transfer (cached per process).

    The rigid planar crane with the pendulum length ``l_p + m_p g / k`` (``l_p`` for a rigid
    cable), acceleration input ``|x_T''| <= a_max`` (and ``|x_T'| <= v_max`` if set), from
    ``x_start`` to ``target``, ending at rest with no swing
    (:func:`gantryctl.controllers.optimal.time_optimal_plant`).

    Parameters
    ----------
    scn : Scenario
        The scenario (distance, limits, initial swing, cable).
    crane : CraneParams
        The crane.
    a_max : float, optional
        Acceleration bound [m/s^2]; default the scenario's.
    theta0 : bool, optional
        Start from the scenario's initial swing (True) or from rest (False).

    Returns
    -------
    TimeOptimalResult
    """
    from .controllers.optimal import time_optimal_plant
    from .reduce import ReducedPlant

    a = float(scn.a_max if a_max is None else a_max)
    th = math.radians(scn.theta0_deg) if theta0 else 0.0
    d = scn.target - scn.x_start
    cr = _stretched_crane(scn, crane)
    key = (cr, a, scn.v_max, th, scn.x_start, d)
    res = _BOUNDS.get(key)
    if res is None:
        path = _bound_file(key)
        res = _load_bound(path)
        if res is None:
            sign = 1.0 if d > 0 else -1.0
            plant = ReducedPlant(None, cr, planar=True, rigid_cable=True, trolley="acceleration")
            # a move to the left is the mirror image (x, theta -> -x, -theta) of one to the right
            res = time_optimal_plant(plant, abs(d), a, s0=scn.x_start if sign > 0 else -scn.x_start,
                                     v_max=scn.v_max, theta0=sign * th)
            if sign < 0:
                res = dataclasses.replace(res, states=-res.states, control=-res.control,
                                          acceleration=-res.acceleration)
            _save_bound(path, res)
        _BOUNDS[key] = res
    return res


#: Modules whose code decides a time-optimal bound (part of its cache key).
_BOUND_SOURCES = ("controllers/optimal.py", "reduce.py", "eom.py", "integrate.py", "design.py")


def _bound_file(key):
    """Cache file of one time-optimal bound (an IPOPT solve of ~0.5 s): keyed by the crane,
    the move and the bytes of the code that computes it, CasADi's and NumPy's versions."""
    import casadi

    from .result import derived_data_file, params_hash

    here = Path(__file__).parent
    return derived_data_file("optimal", "bound",
                             f"{params_hash(key[0])}:{key[1:]!r}:{casadi.__version__}:{np.__version__}",
                             [here / src for src in _BOUND_SOURCES])


def _load_bound(path):
    """The cached :class:`TimeOptimalResult` at ``path``, or None (missing or unreadable)."""
    from .controllers.optimal import TimeOptimalResult

    try:
        with np.load(path, allow_pickle=False) as z:
            f = {k: z[k] for k in z.files}
        v_max = float(f["v_max"]) if f["v_max"].size else None
        res = TimeOptimalResult(
            T_min=float(f["T_min"]), time=f["time"], control=f["control"], acceleration=f["acceleration"],
            states=f["states"], state_names=tuple(str(n) for n in f["state_names"]),
            switch_times=f["switch_times"], T_uniform=float(f["T_uniform"]), n_intervals=int(f["n_intervals"]),
            refined=bool(f["refined"]), model=str(f["model"]), distance=float(f["distance"]),
            a_max=float(f["a_max"]), v_max=v_max)
    except (OSError, KeyError, ValueError, TypeError):
        return None
    ok = (res.time.ndim == 1 and res.states.shape == (res.time.size, len(res.state_names))
          and res.control.shape == (res.time.size - 1,) and np.isfinite(res.states).all() and res.T_min > 0)
    return res if ok else None


def _save_bound(path, res):
    """Write a bound atomically into the cache."""
    from .result import save_derived_data

    arrays = {k: np.asarray(getattr(res, k)) for k in ("T_min", "time", "control", "acceleration", "states",
                                                        "switch_times", "T_uniform", "n_intervals", "refined",
                                                        "distance", "a_max")}
    arrays.update(state_names=np.array(res.state_names, dtype=str), model=np.array(res.model, dtype=str),
                  v_max=np.array([] if res.v_max is None else [res.v_max], dtype=float))
    save_derived_data(path, arrays)


def _trajectory(ctx, a_ref):
    """The time-optimal transfer from the scenario's initial state at ``a_ref`` as a reference."""
    from .controllers.optimal import ReferenceTrajectory

    scn = ctx.scenario
    to = time_optimal_bound(scn, ctx.crane, a_max=a_ref)
    traj = ReferenceTrajectory.from_time_optimal(to, l=_stretched_crane(scn, ctx.crane).l_p, g=ctx.crane.g,
                                                 t_end=scn.t_end + 1.0)
    return traj, {"reference": "time-optimal transfer from the initial state", "ref_a_max_ms2": a_ref,
                  "reference_duration_s": to.T_min, "reference_switch_times_s": to.switch_times.tolist()}


class _ShapedReference:
    """The trolley position of a shaped bang-bang acceleration (the open-loop ZVDD move) as a
    feedback reference ``r(t)`` [m]: the exact double integral, tabulated every 1 ms."""

    def __init__(self, cmd, x0, l, t_end):
        from .controllers.optimal import ReferenceTrajectory

        b, v = np.asarray(cmd.breaks, float), np.asarray(cmd.values, float)
        self.traj = ReferenceTrajectory(np.r_[0.0, b] if b[0] > 0 else b, (np.r_[0.0, v[:-1]] if b[0] > 0
                                        else v[:-1]), [x0, 0.0, 0.0, 0.0], l, t_end=t_end)

    def __call__(self, t):
        return float(self.traj.state(t)[0])


def _reference(c, ctx, field_path="controller.reference"):
    """The position reference of a feedback design: a step to the target or the trapezoid."""
    scn = ctx.scenario
    if c["reference"] == "step":
        return float(scn.target), {"reference": "step", "target_m": scn.target}
    if c["reference"] == "zvdd":
        from .controllers import shaping as sh
        from .drives import plant_mode

        sys = _linear_plant_for(None, ctx, "acceleration", "rigid", scn.length / 2, 0)
        shaper = sh.design_from_plant(sys, "swing", "zvdd")
        d = scn.target - scn.x_start
        ref = sh.bang_bang(abs(d), scn.a_max, scn.v_max)
        if d < 0:
            ref = sh.PiecewiseConstant(ref.breaks, -ref.values, rest=ref.rest)
        cmd = shaper.shape(ref)
        return _ShapedReference(cmd, scn.x_start, _stretched_crane(scn, ctx.crane).l_p, scn.t_end + 1.0), {
            "reference": "ZVDD-shaped bang-bang position (open-loop zvdd move)", "shaper_frequency_hz":
            shaper.frequency, "shaper_times_s": shaper.times.tolist()}
    from .controllers.pid import transfer_reference

    tr = transfer_reference(ctx.crane, x0=scn.x_start, distance=scn.distance, v_max=c["ref_v_max"])
    return _SampledReference(tr, scn.t_end, scn.sample_time), {
        "reference": "trapezoid timed to the swing period", "ref_v_max_ms": c["ref_v_max"]}


_REF_KEYS = {
    "reference": Key("str", None, choices=("step", "trapezoid", "zvdd"),
                     doc="position reference: a step to the target, a trapezoid from x_start with ramps of "
                         "one swing period (pid.transfer_reference), or the position of the ZVDD-shaped "
                         "bang-bang (the open-loop shaper move, ZVDD at the rigid plant's swing pole); default: "
                         "step for basis = thesis, trapezoid for tuned"),
    "ref_v_max": Key("number", 2.0, "m/s", 0.0, 20.0, lo_open=True, doc="reference = trapezoid: coasting speed"),
}


# -- PID ----------------------------------------------------------------------------------
_PID_KEYS = {
    "gains": Key("str", "tuned", choices=("thesis", "tuned", "explicit"),
                 doc="thesis: Table 6.4 (pid.thesis_gains); tuned: discrete pole placement (pid.tuned_pid); "
                     "explicit: position / sway below"),
    "scaled": Key("bool", True, doc="gains = thesis: apply the scaling G = {0.8, 0.05, 0.2}"),
    "position": Key("numbers", None, "SI", size=3, doc="gains = explicit: (kp, ki, kd) of the position loop"),
    "sway": Key("numbers", None, "SI", size=3, doc="gains = explicit: (kp, ki, kd) of the anti-sway loop"),
    "pole": Key("number", 3.0, "1/s", 0.0, 100.0, lo_open=True, doc="gains = tuned: trolley pole magnitude a"),
    "zeta": Key("number", 0.7, "-", 0.0, 1.0, lo_open=True, hi_open=True, doc="gains = tuned: swing damping ratio"),
    **_REF_KEYS,
    "setpoint_weights": Key("numbers", None, "-", 0.0, size=2,
                            doc="(b, c) in [0, 1]; default (1, 0) (Eq. 40), (0, 0) for gains = tuned (I-PD)"),
    "u_max": Key("number", None, "input unit", 0.0, None, lo_open=True,
                 doc="controller output limit; default: the drive's a_max for an acceleration command, none else"),
    "derivative": Key("str", "sensor", choices=("sensor", "difference"), doc="derivative from the rates or differences"),
    "filter_time": Key("number", None, "s", 0.0, 10.0, doc="derivative filter time constant (none by default)"),
    "anti_windup": Key("str", "back-calculation", choices=("back-calculation", "clamping", "none"),
                       doc="anti-windup scheme"),
}
_PID_ONLY = {"scaled": ("thesis",), "position": ("explicit",), "sway": ("explicit",), "pole": ("tuned",),
             "zeta": ("tuned",)}


def _validate_pid(raw, v, path):
    _check_method_keys(raw, v["gains"], _PID_ONLY, path)
    if v["gains"] == "explicit" and v["position"] is None:
        raise GantryError("gains = 'explicit' needs position = [kp, ki, kd]", field=f"{path}.position",
                          expected="3 numbers")
    if v["setpoint_weights"] is not None and max(v["setpoint_weights"]) > 1.0:
        raise GantryError("out of range", field=f"{path}.setpoint_weights", value=list(v["setpoint_weights"]),
                          expected="2 numbers in [0, 1]")


def _build_pid(spec, ctx):
    from .controllers import pid

    c = spec.controller
    scn = ctx.scenario
    inp = spec.drive.input_name
    ref, rinfo = _reference(dict(c, reference=c["reference"] or ("trapezoid" if c["gains"] == "tuned" else "step")),
                            ctx)
    u_max = c["u_max"]
    if u_max is None and inp == "a_x":
        u_max = spec.drive.a_max if math.isfinite(spec.drive.a_max) else None
    kw = dict(sample_time=scn.sample_time, reference=ref, sensors=scn.sensors, derivative=c["derivative"],
              filter_time=c["filter_time"], anti_windup=c["anti_windup"])
    if c["gains"] == "tuned":
        if inp != "a_x":
            raise GantryError("the tuned PID commands an acceleration", field="drive.kind", value=spec.drive.kind,
                              expected="'acceleration'").with_source(spec.source)
        ctl = ctx.cache.get("pid")
        if ctl is None:
            ctl = ctx.cache["pid"] = pid.tuned_pid(ctx.crane, a=c["pole"], zeta=c["zeta"], u_max=u_max,
                                                   setpoint_weights=c["setpoint_weights"] or (0.0, 0.0), **kw)
        pos, sway = ctl.position, ctl.sway
    else:
        if c["gains"] == "thesis":
            pos, sway = pid.thesis_gains(scaled=c["scaled"])
        else:
            pos, sway = c["position"], c["sway"]
        ctl = pid.PIDCraneController(pos, sway, input=inp, u_max=u_max,
                                     setpoint_weights=c["setpoint_weights"] or (1.0, 0.0), **kw)
        pos, sway = ctl.position, ctl.sway
    info = {"position_gains": dataclasses.asdict(pos), "sway_gains": dataclasses.asdict(sway), "input": inp,
            "u_max": u_max, **rinfo}
    return Plan(controller=ctl, info=info)


# -- LQR / LQG ----------------------------------------------------------------------------
_LQG_KEYS = {
    "modes": Key("numbers", (0.0, 2.0, 6.0), "-", 0.0, size=3,
                 doc="0-based frame modes of the design model (lqr.select_modes gives 0, 2, 6)"),
    "n_candidates": Key("int", 12, "-", 1, 100, doc="modal basis the indices refer to"),
    "rayleigh_zeta": Key("number", 0.005, "-", 0.0, 0.2, doc="Rayleigh damping of the design model's frame"),
    "grid_points": Key("int", 13, "-", 2, 200, doc="schedule positions over the top beam"),
    "q_x": Key("number", 400.0, "1/m^2", 0.0, None, doc="weight on x_T - r"),
    "q_theta": Key("number", 2500.0, "1/rad^2", 0.0, None, doc="weight on theta"),
    "q_x_dot": Key("number", 4.0, "s^2/m^2", 0.0, None, doc="weight on x_T_dot"),
    "q_theta_dot": Key("number", 25.0, "s^2/rad^2", 0.0, None, doc="weight on theta_dot"),
    "q_integral": Key("number", 100.0, "1/(m s)^2", 0.0, None, doc="weight on the position integral"),
    "r": Key("number", None, "1/N^2 or s^4/m^2", 0.0, None, lo_open=True,
             doc="input weight; default 1/250^2 1/N^2 (force drive), 1 s^4/m^2 (acceleration drive)"),
    "estimator": Key("str", "kalman", choices=("kalman",), doc="state estimate (LQG, steady-state Kalman filter)"),
    "measurement_noise": Key("table", {}, "sensor unit",
                             doc="assumed sensor standard deviations of the filter (default 1 mm, 1 mrad)"),
    "input_noise": Key("number", None, "N or m/s^2", 0.0, None, lo_open=True,
                       doc="assumed input disturbance of the filter; default 10 N (force), 0.05 m/s^2 (acceleration)"),
    "u_max": Key("number", None, "N or m/s^2", 0.0, None, lo_open=True,
                 doc="controller output limit (default the drive's f_max or a_max)"),
    "reference": Key("str", None, choices=("step", "trapezoid", "time_optimal"),
                     doc="step, trapezoid (pid.transfer_reference) or time_optimal: the time-optimal transfer "
                         "from the initial state at ref_a_max, tracked in all four crane states with its "
                         "acceleration as feedforward (acceleration drive); default trapezoid"),
    "ref_v_max": _REF_KEYS["ref_v_max"],
    "ref_a_max": Key("number", 0.9, "m/s^2", 0.0, None, lo_open=True,
                     doc="reference = time_optimal: acceleration bound of the reference (below the drive's a_max: "
                         "the rest is the feedback's authority)"),
}


def _lqg_design(spec, ctx):
    """The scheduled LQR of an lqr design (cached per design): design model, family, gains."""
    from .controllers import lqr
    from .linearize import plant_family

    c = spec.controller
    scn = ctx.scenario
    design = ctx.cache.get("lqr")
    if design is None:
        accel = spec.drive.input_name == "a_x"
        modes = [int(m) for m in c["modes"]]
        dp = lqr.design_plant(ctx.frame, _stretched_crane(scn, ctx.crane), modes, n_candidates=c["n_candidates"],
                              rayleigh_zeta=c["rayleigh_zeta"], trolley="acceleration" if accel else "force")
        fam = plant_family(dp, np.linspace(0.0, scn.length, c["grid_points"]))
        q = {"x_T": c["q_x"], "theta": c["q_theta"], "x_T_dot": c["q_x_dot"], "theta_dot": c["q_theta_dot"]}
        r = c["r"] if c["r"] is not None else (1.0 if accel else 1.6e-5)
        design = ctx.cache["lqr"] = lqr.ScheduledLQR(fam, sample_time=scn.sample_time, q=q, r=r,
                                                     q_integral=c["q_integral"], travel=(0.0, scn.length))
    return design


def _build_lqg(spec, ctx):
    from .controllers import lqr

    c = spec.controller
    scn = ctx.scenario
    inp = spec.drive.input_name
    sensors = tuple(s for s in scn.sensors if s in ("x_T", "theta", "cp_x"))
    if "x_T" not in sensors:
        raise GantryError("the LQG needs x_T among the sensors", field="scenario.sensors", value=list(scn.sensors),
                          expected="x_T, theta [, cp_x]").with_source(spec.source)
    if c["reference"] == "time_optimal" and inp != "a_x":
        raise GantryError("a time-optimal reference needs an acceleration drive", field="drive.kind",
                          value=spec.drive.kind, expected="'acceleration'").with_source(spec.source)
    design = _lqg_design(spec, ctx)
    traj = None
    if c["reference"] == "time_optimal":
        traj, rinfo = _trajectory(ctx, min(c["ref_a_max"], spec.drive.a_max))
        ref = 0.0
    else:
        ref, rinfo = _reference(dict(c, reference=c["reference"] or "trapezoid"), ctx)
    lim = spec.drive.f_max if inp == "f_x" else spec.drive.a_max
    u_max = c["u_max"] if c["u_max"] is not None else (lim if math.isfinite(lim) else None)
    noise = [c["measurement_noise"].get(s, {"x_T": 1e-3, "theta": 1e-3}.get(s, 1e-5)) for s in sensors]
    ctl = lqr.LQGController(design, sensors=sensors, measurement_noise=noise,
                            input_noise=c["input_noise"] if c["input_noise"] is not None else (10.0 if inp == "f_x"
                                                                                                else 0.05),
                            reference=ref, u_max=u_max, trajectory=traj)
    info = {"modes": [int(m) for m in c["modes"]], "grid_points": c["grid_points"], "sensors": list(sensors),
            "input": inp, "gain_mid_span": design.gain(scn.length / 2).tolist(), "u_max": u_max, **rinfo}
    return Plan(controller=_Sensors(ctl, sensors), info=info)


class _Sensors:
    """A controller run with its own sensor subset (the simulator passes ``sensors``)."""

    def __init__(self, ctl, sensors):
        self.ctl, self.sensors = ctl, tuple(sensors)
        self.inputs, self.sample_time = ctl.inputs, ctl.sample_time

    def reset(self):
        self.ctl.reset()

    def __call__(self, t, y):
        return self.ctl(t, y)


# -- fuzzy --------------------------------------------------------------------------------
_FUZZY_KEYS = {
    "position_rules": Key("str", "corrected", choices=("thesis", "corrected"),
                          doc="Table 6.2 as printed or made antisymmetric (fuzzy.position_design)"),
    "antisway_rules": Key("str", "corrected", choices=("thesis", "corrected"),
                          doc="Table 6.3 as printed (one row repeated) or the full diagonal table"),
    "position_gains": Key("numbers", (0.9, 0.07, 300.0), "1/m, s/m, input unit", 0.0, size=3,
                          doc="(G1, G2, G3) of the position FLC; thesis G = {0.9, 0.07, 300}"),
    "antisway_gains": Key("numbers", (0.9, 0.07, 300.0), "1/rad, s/rad, input unit", 0.0, size=3,
                          doc="(G1, G2, G3) of the anti-sway FLC (the thesis gives one set)"),
    "u_max": Key("number", None, "input unit", 0.0, None, lo_open=True,
                 doc="saturation of the summed command; default the drive's f_max (force), a_max "
                     "(acceleration) or v_max (velocity)"),
    "table_points": Key("int", 201, "-", 3, 2001, doc="lookup-table nodes per input (odd)"),
}


class _Quiet:
    """Run a controller with a warning category silenced (the fuzzy inputs' clipping
    warning is expected on an 11 m move: the error universe ends at 1/G1)."""

    def __init__(self, ctl, category):
        self.ctl, self.category = ctl, category
        self.inputs, self.sensors, self.sample_time = ctl.inputs, ctl.sensors, ctl.sample_time

    def reset(self):
        self.ctl.reset()

    def __call__(self, t, y):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", self.category)
            return self.ctl(t, y)


def _build_fuzzy(spec, ctx):
    from .controllers import fuzzy

    c = spec.controller
    scn = ctx.scenario
    inp = spec.drive.input_name
    if c["table_points"] % 2 == 0:
        raise GantryError("must be odd", field="controller.table_points", value=c["table_points"],
                          expected="an odd integer").with_source(spec.source)
    u_max = c["u_max"]
    if u_max is None:
        lim = {"f_x": spec.drive.f_max, "a_x": spec.drive.a_max, "v_x": spec.drive.v_max}[inp]
        u_max = lim if math.isfinite(lim) else None
    for k in ("position_gains", "antisway_gains"):
        if min(c[k]) <= 0:
            raise GantryError("gains must be > 0", field=f"controller.{k}", value=list(c[k]),
                              expected="3 numbers > 0").with_source(spec.source)
    ctl = fuzzy.FuzzyCraneController(scn.target, scn.sample_time,
                                     position_design=fuzzy.position_design(c["position_rules"]),
                                     antisway_design=fuzzy.antisway_design(c["antisway_rules"]),
                                     position_gains=fuzzy.FuzzyGains(*c["position_gains"]),
                                     antisway_gains=fuzzy.FuzzyGains(*c["antisway_gains"]), input_name=inp,
                                     u_max=u_max, table_points=c["table_points"])
    info = {"position_rules": c["position_rules"], "antisway_rules": c["antisway_rules"],
            "position_gains": list(c["position_gains"]), "antisway_gains": list(c["antisway_gains"]),
            "u_max": u_max, "input": inp, "reference": "constant target", "target_m": scn.target}
    return Plan(controller=_Quiet(ctl, fuzzy.FuzzyInputClipped), info=info)


# -- MPC -----------------------------------------------------------------------------------
_MPC_KEYS = {
    "horizon": Key("number", 2.0, "s", 0.0, 60.0, lo_open=True, doc="prediction horizon"),
    "q": Key("numbers", (1e4, 1e4, 10.0, 10.0), "1/m^2, 1/rad^2, s^2/m^2, s^2/rad^2", 0.0, size=4,
             doc="state weights on (x_T, theta, x_T_dot, theta_dot)"),
    "r": Key("number", 1.0, "s^4/m^2", 0.0, None, lo_open=True, doc="input weight"),
    "reference": Key("str", "time_optimal", choices=("time_optimal", "target"),
                     doc="time_optimal: track the time-optimal transfer from the initial state at ref_a_max "
                         "(with its acceleration as feedforward); target: regulate to the target"),
    "ref_a_max": Key("number", 0.9, "m/s^2", 0.0, None, lo_open=True,
                     doc="reference = time_optimal: acceleration bound of the reference"),
    "solver": Key("str", "daqp", choices=("daqp", "ipqp", "qpoases", "osqp", "highs"), doc="QP solver (CasADi)"),
    "design_position": Key("number", None, "m", 0.0, None,
                           doc="trolley position of the linearisation; default mid-span (the rigid-frame model does "
                               "not depend on it)"),
}


class _Timed:
    """A controller that keeps the solver time of each call (``solve_times`` [s])."""

    def __init__(self, ctl):
        self.ctl = ctl
        self.inputs, self.sensors, self.sample_time = ctl.inputs, ctl.sensors, ctl.sample_time
        self.solve_times = []

    def reset(self):
        self.ctl.reset()
        self.solve_times = []

    def __call__(self, t, y):
        u = self.ctl(t, y)
        self.solve_times.append(self.ctl.last_solution.solve_time)
        return u


def mpc_controller(spec, ctx):
    """The linear MPC of an mpc design: the rigid planar crane (pendulum length ``l_p + m_p g / k``,
    acceleration input) linearised at ``design_position``, ZOH at the scenario's sample time,
    ``|a_x| <= a_max``, tracking the time-optimal reference (or regulating to the target).

    Parameters
    ----------
    spec : DesignSpec
        An mpc design.
    ctx : object
        The run context (scenario, crane).

    Returns
    -------
    LinearMPC
    """
    from .controllers.mpc import LinearMPC
    from .linearize import linearize
    from .reduce import ReducedPlant

    c = spec.controller
    scn = ctx.scenario
    s = scn.length / 2 if c["design_position"] is None else c["design_position"]
    if not 0.0 <= s <= scn.length:
        raise GantryError("design position off the top beam", field="controller.design_position", value=s,
                          expected=f"0 ... {scn.length:g} m").with_source(spec.source)
    plant = ReducedPlant(None, _stretched_crane(scn, ctx.crane), planar=True, rigid_cable=True, trolley="acceleration")
    sys = linearize(plant, s)
    traj, rinfo = (None, {"reference": "target", "target_m": scn.target})
    if c["reference"] == "time_optimal":
        traj, rinfo = _trajectory(ctx, min(c["ref_a_max"], spec.drive.a_max))
    u_max = spec.drive.a_max if math.isfinite(spec.drive.a_max) else None
    ctl = LinearMPC(sys, scn.sample_time, c["horizon"], target=scn.target, Q=np.array(c["q"]), R=[c["r"]],
                    u_max=u_max, v_max=scn.v_max, x_op=np.zeros(4), solver=c["solver"], trajectory=traj)
    return ctl, rinfo


def _build_mpc(spec, ctx):
    ctl, rinfo = mpc_controller(spec, ctx)
    info = {"model": "rigid planar crane, l = l_p + m_p g / k, acceleration input", "states": list(ctl.state_names),
            "horizon_steps": ctl.horizon_steps, "sample_time_s": ctl.sample_time, "q": list(spec.controller["q"]),
            "r": spec.controller["r"], "u_max": None if ctl.u_max is None else float(ctl.u_max[0]),
            "solver": ctl.solver_name, **rinfo}
    return Plan(controller=_Timed(ctl), info=info)


# -- the time-optimal open loop -----------------------------------------------------------------
_TO_KEYS = {
    "initial_swing": Key("bool", True, doc="start the optimal transfer from the scenario's initial swing "
                                           "(false: from rest)"),
}


def _build_time_optimal(spec, ctx):
    from .controllers import shaping as sh

    scn = ctx.scenario
    to = time_optimal_bound(scn, ctx.crane, theta0=spec.controller["initial_swing"])
    keep = np.r_[True, np.diff(to.acceleration) != 0.0]
    b = np.r_[to.time[:-1][keep], to.time[-1]]
    v = np.r_[to.acceleration[keep], 0.0]
    info = {"time_optimal": {"T_min_s": to.T_min, "T_uniform_s": to.T_uniform, "switch_times_s":
                             to.switch_times.tolist(), "refined": to.refined, "model": to.model,
                             "distance_m": to.distance, "a_max_ms2": to.a_max,
                             "pendulum_length_m": _stretched_crane(scn, ctx.crane).l_p,
                             "theta0_deg": scn.theta0_deg if spec.controller["initial_swing"] else 0.0}}
    return Plan(inputs=sh.PiecewiseConstant(b, v), info=info)


#: Controller kinds by ``[design] kind``.
KINDS = {
    "shaper": ControllerKind("shaper", "gantryctl.controllers.shaping", _SHAPER_KEYS, ("acceleration",),
                             _build_shaper),
    "pid": ControllerKind("pid", "gantryctl.controllers.pid", _PID_KEYS, ("acceleration", "velocity", "force"),
                          _build_pid),
    "fuzzy": ControllerKind("fuzzy", "gantryctl.controllers.fuzzy", _FUZZY_KEYS,
                            ("force", "acceleration", "velocity"), _build_fuzzy),
    "lqr": ControllerKind("lqr", "gantryctl.controllers.lqr", _LQG_KEYS, ("force", "acceleration"), _build_lqg),
    "mpc": ControllerKind("mpc", "gantryctl.controllers.mpc", _MPC_KEYS, ("acceleration",), _build_mpc),
    "time_optimal": ControllerKind("time_optimal", "gantryctl.controllers.optimal", _TO_KEYS, ("acceleration",),
                                   _build_time_optimal),
}
_VALIDATORS = {"shaper": _validate_shaper, "pid": _validate_pid}


# ----------------------------------------------------------------------------------------
# specs
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Scenario:
    """A checked ``[scenario]`` table with the derived start, target and beam length.

    Parameters
    ----------
    values : dict
        The checked keys of :data:`SCENARIO_KEYS` (defaults filled in).
    length : float
        Top-beam length ``L`` [m] of the frame.
    x_start, target : float
        Start and target trolley positions [m].
    source : str
        File(s) the values came from.
    """

    values: dict
    length: float
    x_start: float
    target: float
    source: str = ""

    def __getattr__(self, name):
        v = self.__dict__.get("values")
        if v is not None and name in v:
            return v[name]
        raise AttributeError(name)

    @property
    def distance(self):
        """Transfer distance ``target - x_start`` [m]."""
        return self.target - self.x_start

    def to_dict(self):
        """JSON-ready values with the derived ones."""
        out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.values.items()}
        out.update(x_start=self.x_start, target=self.target, top_beam_length=self.length, distance=self.distance)
        return out


@dataclasses.dataclass(frozen=True)
class DesignSpec:
    """A checked design file.

    Parameters
    ----------
    name : str
        Label.
    description : str
        One line.
    kind : str
        Key of :data:`KINDS`.
    basis : {"thesis", "tuned"}
        Thesis-faithful or tuned here.
    controller : dict
        Checked ``[controller]`` table.
    drive : Drive
        The drive the controller commands.
    scenario : Scenario
        The validation scenario.
    source : str
        The file.
    """

    name: str
    description: str
    kind: str
    basis: str
    controller: dict
    drive: object
    scenario: Scenario
    source: str = ""


@dataclasses.dataclass(frozen=True)
class BenchmarkSpec:
    """A checked benchmark file: the scenario and the designs run in it.

    Parameters
    ----------
    name : str
        Label.
    description : str
        One line.
    designs : tuple of DesignSpec
        The designs (their scenarios are the benchmark's with their own overrides).
    workers : int
        Worker processes.
    scenario : Scenario
        The benchmark scenario.
    source : str
        The file.
    """

    name: str
    description: str
    designs: tuple
    workers: int
    scenario: Scenario
    source: str = ""


def designs_dir():
    """The ``designs/`` folder shipped with gantryctl (repository checkout)."""
    return Path(__file__).resolve().parent.parent / "designs"


def shipped_designs():
    """Names of the shipped design files (``designs/*.toml`` stems), sorted."""
    return sorted(p.stem for p in designs_dir().glob("*.toml"))


def resolve_design(name_or_path, *, base=None):
    """The path of a design file given as a path or a shipped name.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A ``.toml`` path, or a shipped name (``"zvdd_thesis"``).
    base : pathlib.Path, optional
        Directory relative paths and names are tried in first (the referencing file's).

    Returns
    -------
    pathlib.Path
    """
    p = Path(name_or_path)
    cands = [p] if p.is_absolute() else ([base / p] if base is not None else []) + [p]
    if p.suffix != ".toml":
        cands += ([base / f"{p.name}.toml"] if base is not None else []) + [designs_dir() / f"{p.name}.toml"]
    for c in cands:
        if c.is_file():
            return c
    names = shipped_designs()
    raise GantryError("no such design file" + _suggest(p.stem, names), field="design", value=str(name_or_path),
                      expected="a .toml path or a shipped design: " + ", ".join(names))


def _read(path):
    from .io import read_toml  # all input files are read (and size/encoding-checked) in io

    return read_toml(path, kind="design")[0]


def _frame_and_crane(values):
    from .io import load_model
    from .linearize import load_crane_params

    key = (values["frame"], values["crane"], values["crane_variant"])
    got = _MODEL_CACHE.get(key)
    if got is None:
        try:
            frame = load_model(values["frame"]).frame
        except GantryError as exc:
            raise GantryError(f"frame model: {exc}", field="scenario.frame", value=values["frame"],
                              expected="a shipped frame model name or a .toml path") from None
        try:
            crane = load_crane_params(values["crane"], variant=values["crane_variant"] or None)
        except GantryError as exc:
            raise GantryError(f"crane: {exc}", field="scenario.crane", value=values["crane"],
                              expected="a crane file and one of its variants") from None
        got = _MODEL_CACHE[key] = (frame, crane)
    return got


_MODEL_CACHE = {}


def resolve_scenario(values, source=""):
    """Check a scenario's cross-key conditions and derive start, target and beam length.

    Parameters
    ----------
    values : dict
        Checked :data:`SCENARIO_KEYS` values.
    source : str, optional
        File(s) for the messages.

    Returns
    -------
    Scenario
    """
    try:
        frame, crane = _frame_and_crane(values)
        L = float(frame.top_beam_length)
        mg = values["margin"]
        if not mg < L / 2:
            raise GantryError("margin leaves no room for a transfer", field="scenario.margin", value=mg,
                              expected=f"0 <= margin < {L / 2:g} m (half the top beam)")
        x0 = mg if values["x_start"] is None else values["x_start"]
        xt = L - mg if values["target"] is None else values["target"]
        for k, v in (("x_start", x0), ("target", xt)):
            if not 0.0 <= v <= L:
                raise GantryError("off the top beam", field=f"scenario.{k}", value=v, expected=f"0 ... {L:g} m")
        if abs(xt - x0) < 1e-6:
            raise GantryError("start and target coincide", field="scenario.target", value=xt,
                              expected=f"a target away from x_start = {x0:g} m")
        if values["planar"] and values["phi0_deg"] != 0.0:
            raise GantryError("a planar scenario has no out-of-plane swing", field="scenario.phi0_deg",
                              value=values["phi0_deg"], expected="0 (or planar = false)")
        r = values["sample_time"] / values["dt"]
        if "flexible" in values["plants"] and (abs(r - round(r)) > 1e-9 * r or round(r) < 1):
            raise GantryError("the flexible plant needs a sample time that is a multiple of dt",
                              field="scenario.sample_time", value=values["sample_time"],
                              expected=f"k * dt = k * {values['dt']:g} s")
        for k in values["noise"]:
            if k not in values["sensors"]:
                raise GantryError("noise on a signal that is not measured" + _suggest(k, values["sensors"]),
                                  field=f"scenario.noise.{k}", value=k, expected="one of " + ", ".join(values["sensors"]))
    except GantryError as exc:
        raise exc.with_source(source) if source else exc
    return Scenario(values, L, float(x0), float(xt), source)


def _scenario_values(base_raw, over_raw, source):
    merged = dict(base_raw)
    merged.update(over_raw)
    return _read_table(merged, SCENARIO_KEYS, "scenario")


def _drive_of(kind, raw, scn_values, path):
    from .params import Drive

    ck = KINDS[kind]
    d = _read_table(raw, DRIVE_KEYS, path)
    dk = d["kind"] or ck.drives[0]
    if dk not in ck.drives:
        raise GantryError(f"a {kind} controller commands another drive", field=f"{path}.kind", value=dk,
                          expected=" | ".join(repr(x) for x in ck.drives))
    if dk == "force":
        for k in ("a_max", "v_max", "tau"):
            if k in raw and (k != "tau" or raw[k] != 0):
                raise GantryError("a force drive has no acceleration / speed limit", field=f"{path}.{k}",
                                  value=raw[k], expected="f_max only (or an acceleration / velocity drive)")
        return Drive("force", f_max=d["f_max"] if d["f_max"] is not None else math.inf)
    if "f_max" in raw:
        raise GantryError("f_max limits a force drive only", field=f"{path}.f_max", value=raw["f_max"],
                          expected="a_max / v_max for an acceleration or velocity drive")
    if dk == "acceleration" and "tau" in raw and raw["tau"] != 0:
        raise GantryError("tau is the speed loop of a velocity drive", field=f"{path}.tau", value=raw["tau"],
                          expected="0 for an acceleration drive")
    a = d["a_max"] if d["a_max"] is not None else scn_values["a_max"]
    v = d["v_max"] if d["v_max"] is not None else scn_values["v_max"]
    return Drive(dk, a_max=a, v_max=math.inf if v is None else v, tau=d["tau"])


_DESIGN_TABLES = ("design", "controller", "drive", "scenario")


def parse_design(data, source="<dict>", *, base_scenario=None):
    """A :class:`DesignSpec` from a parsed design file.

    Parameters
    ----------
    data : dict
        The TOML document.
    source : str, optional
        The file (for messages and relative references).
    base_scenario : dict, optional
        Raw ``[scenario]`` table the design's own ``[scenario]`` overrides; default that of
        the file its ``[design] scenario`` names.

    Returns
    -------
    DesignSpec
    """
    try:
        unknown = [k for k in data if k not in _DESIGN_TABLES]
        if unknown:
            raise GantryError("unknown table" + _suggest(unknown[0], _DESIGN_TABLES), field=unknown[0],
                              value=unknown[0], expected="tables " + ", ".join(_DESIGN_TABLES))
        if "design" not in data:
            raise GantryError("missing [design] table", field="design", expected="[design] with kind and basis")
        d = _read_table(data["design"], DESIGN_KEYS, "design", required=("kind", "basis"))
        kind = d["kind"]
        if kind not in KINDS:
            raise GantryError("unknown controller kind" + _suggest(kind, KINDS), field="design.kind", value=kind,
                              expected=" | ".join(KINDS))
        ck = KINDS[kind]
        if not ck.available():
            raise GantryError(f"the {kind} controller module ({ck.module}) is not available", field="design.kind",
                              value=kind, expected="an installed controller kind: "
                              + ", ".join(k for k, v in KINDS.items() if v.available()))
        if base_scenario is None:
            bpath = resolve_design(d["scenario"], base=Path(source).parent if source != "<dict>" else None)
            base_scenario = _read(bpath).get("scenario", {})
            if not isinstance(base_scenario, dict):
                raise GantryError("[scenario] must be a table", field="scenario", value=base_scenario,
                                  source=str(bpath))
        over = data.get("scenario", {})
        if not isinstance(over, dict):
            raise GantryError("must be a table", field="scenario", value=type(over).__name__, expected="[scenario]")
        sv = _scenario_values(base_scenario, over, source)
        craw = data.get("controller", {})
        cv = _read_table(craw, ck.keys, "controller")
        if kind in _VALIDATORS:
            _VALIDATORS[kind](craw, cv, "controller")
        drive = _drive_of(kind, data.get("drive", {}), sv, "drive")
        scn = resolve_scenario(sv)
    except GantryError as exc:
        raise exc.with_source(source)
    name = d["name"] or (Path(source).stem if source != "<dict>" else kind)
    return DesignSpec(name, d["description"], kind, d["basis"], cv, drive, scn, source)


def load_design(path):
    """Read and check a design file.

    Parameters
    ----------
    path : str or pathlib.Path
        A design file or a shipped design name.

    Returns
    -------
    DesignSpec
    """
    p = resolve_design(path)
    return parse_design(_read(p), str(p))


_BENCH_TABLES = ("benchmark", "scenario")


def load_benchmark(path="benchmark"):
    """Read a benchmark file and every design it lists.

    Parameters
    ----------
    path : str or pathlib.Path, optional
        A benchmark file or a shipped name (default ``"benchmark"``).

    Returns
    -------
    BenchmarkSpec
    """
    p = resolve_design(path)
    data = _read(p)
    src = str(p)
    try:
        unknown = [k for k in data if k not in _BENCH_TABLES]
        if unknown:
            raise GantryError("unknown table" + _suggest(unknown[0], _BENCH_TABLES), field=unknown[0],
                              value=unknown[0], expected="tables " + ", ".join(_BENCH_TABLES))
        b = _read_table(data["benchmark"], BENCHMARK_KEYS, "benchmark", required=("designs",))
        raw = data.get("scenario", {})
        scn = resolve_scenario(_scenario_values(raw, {}, src))
    except GantryError as exc:
        raise exc.with_source(src)
    designs = []
    for nm in b["designs"]:
        dp = resolve_design(nm, base=p.parent)
        designs.append(parse_design(_read(dp), str(dp), base_scenario=raw))
    return BenchmarkSpec(b["name"] or p.stem, b["description"], tuple(designs), b["workers"], scn, src)


def load(path):
    """A design file or a benchmark file (a file with a ``[benchmark]`` table).

    Parameters
    ----------
    path : str or pathlib.Path
        File or shipped name.

    Returns
    -------
    DesignSpec or BenchmarkSpec
    """
    p = resolve_design(path)
    data = _read(p)
    if "benchmark" in data:
        return load_benchmark(p)
    return parse_design(data, str(p))


def with_overrides(spec, overrides):
    """The spec with scenario keys replaced (``{"theta0_deg": 0.0}``), checked again.

    Parameters
    ----------
    spec : DesignSpec or BenchmarkSpec
        A loaded spec.
    overrides : dict
        Scenario keys and values (TOML types).

    Returns
    -------
    DesignSpec or BenchmarkSpec
    """
    if not overrides:
        return spec
    if isinstance(spec, BenchmarkSpec):
        return dataclasses.replace(spec, scenario=_override_scenario(spec.scenario, overrides),
                                   designs=tuple(with_overrides(d, overrides) for d in spec.designs))
    return dataclasses.replace(spec, scenario=_override_scenario(spec.scenario, overrides))


def _override_scenario(scn, overrides):
    raw = {k: (list(v) if isinstance(v, tuple) else v) for k, v in scn.values.items() if v is not None}
    raw.update(overrides)
    return resolve_scenario(_read_table(raw, SCENARIO_KEYS, "scenario"), scn.source)


# ----------------------------------------------------------------------------------------
# running
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Context:
    """What a controller builder sees: the plant, the scenario, the models, a cache."""

    plant: str
    scenario: Scenario
    crane: object
    frame: object
    simulator: object
    cache: dict


@dataclasses.dataclass
class Row:
    """One run of one design on one plant.

    Parameters
    ----------
    design : str
        Design name.
    kind : str
        Controller kind.
    basis : str
        ``"thesis"`` or ``"tuned"``.
    plant : str
        ``"rigid"``, ``"flexible"`` or ``"reduced"``.
    metrics : TransferMetrics or None
        The transfer metrics (None for a run that failed before any output).
    result : SimulationResult or None
        The histories.
    seconds : float
        Wall time of the run [s].
    failed : bool
        True if the trolley left the beam or the simulation failed.
    message : str
        Why it failed ("" otherwise).
    info : dict
        Design description (:attr:`Plan.info`) and the scenario.
    extra : dict, optional
        Benchmark figures beyond the transfer metrics: ``time_optimal_s`` (the bound of
        :func:`time_optimal_bound` from the initial state), ``time_optimal_rest_s`` (from
        rest), ``ratio`` (``transfer_time_s / time_optimal_s``), ``transfer_time_005_s``
        (arrival with a 0.05 deg swing band), ``final_swing_deg`` (largest swing
        amplitude over the last 5 s), ``peak_abs_u`` (largest command), ``solve_ms_median``
        (MPC: median QP time per step [ms]).
    """

    design: str
    kind: str
    basis: str
    plant: str
    metrics: object
    result: object
    seconds: float
    failed: bool
    message: str
    info: dict
    extra: dict = dataclasses.field(default_factory=dict)

    @property
    def label(self):
        """``"<design> / <plant>"``."""
        return f"{self.design} / {self.plant}"


_SIMS = {}


def _simulator(scn, plant, drive, frame, crane):
    from .simulators import FECrane, ReducedCrane, RigidCrane

    key = (plant, drive, scn.frame, scn.crane, scn.crane_variant, scn.dt, scn.planar, scn.cable, scn.frame_damping,
           scn.coupling, scn.n_modes)
    sim = _SIMS.get(key)
    if sim is not None:
        return sim
    rigid_cable = scn.cable == "rigid"
    if plant == "rigid":
        sim = RigidCrane(crane, scn.dt, drive=drive, planar=scn.planar, rigid_cable=rigid_cable, length=scn.length)
    elif plant == "flexible":
        sim = FECrane(frame, crane, scn.dt, drive=drive, flexibility="frame" if rigid_cable else "full",
                      damping=scn.frame_damping, coupling=scn.coupling, planar=scn.planar)
    else:
        from .drives import plant_mode
        from .reduce import ReducedPlant, modal_basis

        plant_ = ReducedPlant(modal_basis(frame, scn.n_modes, static_correction=2, rayleigh_zeta=scn.frame_damping
                                          or None), crane, planar=scn.planar, rigid_cable=rigid_cable,
                              trolley=plant_mode(drive))
        sim = ReducedCrane(plant_, scn.dt, drive=drive)
    if len(_SIMS) > 8:
        _SIMS.pop(next(iter(_SIMS)))
    _SIMS[key] = sim
    return sim


_INFLUENCE = {}


def static_cp(scn, frame, crane, x):
    """Static vertical c_p deflection [m] under the hanging crane at trolley positions ``x``.

    The FE frame's static state under the trolley and the hanging payload
    (``Initial(frame="static_vertical")``) on 97 positions along the top beam, linearly
    interpolated (the influence line is smooth; 97 points resolve it to well below 1e-3 of
    its peak).

    Parameters
    ----------
    scn : Scenario
        The scenario (frame, crane, cable).
    frame : Frame
        The frame.
    crane : CraneParams
        The crane.
    x : array_like
        Trolley positions [m].

    Returns
    -------
    numpy.ndarray
        ``cp_y`` [m] (negative: downwards).
    """
    from .params import Drive, Initial

    key = (scn.frame, scn.crane, scn.crane_variant, scn.cable, scn.planar, scn.coupling)
    line = _INFLUENCE.get(key)
    if line is None:
        sim = _simulator(scn, "flexible", Drive("acceleration", a_max=scn.a_max), frame, crane)
        s = np.linspace(0.0, scn.length, 97)
        cp = np.array([sim.measure(sim.initial_state(Initial(x_T=v, frame="static_vertical")), ["cp_y"])[0]
                       for v in s])
        line = _INFLUENCE[key] = (s, cp)
    return np.interp(np.asarray(x, dtype=float), *line)


def swing_omega(scn, crane):
    """Free swing frequency [rad/s] after arrival: the pendulum ``sqrt(g / l)`` with the
    statically stretched cable ``l = l_p + m_p g / k`` (the trolley held in place).

    Parameters
    ----------
    scn : Scenario
        The scenario (cable model).
    crane : CraneParams
        The crane.

    Returns
    -------
    float
    """
    l = crane.l_p + (0.0 if scn.cable == "rigid" else crane.m_p * crane.g / crane.k)
    return math.sqrt(crane.g / l)


def _initial(scn):
    from .params import Initial

    return Initial(x_T=scn.x_start, theta=math.radians(scn.theta0_deg), phi=math.radians(scn.phi0_deg),
                   frame=scn.frame_start)


def run_one(spec, plant, *, cache=None):
    """Design ``spec`` on ``plant``, simulate the scenario and score it.

    Parameters
    ----------
    spec : DesignSpec
        The design.
    plant : {"rigid", "flexible", "reduced"}
        The plant.
    cache : dict, optional
        Per-design cache shared between its plants (a shaper designed once).

    Returns
    -------
    Row
    """
    from .analysis import transfer_metrics

    scn = spec.scenario
    frame, crane = _frame_and_crane(scn.values)
    t0 = _time.perf_counter()
    sim = _simulator(scn, plant, spec.drive, frame, crane)
    ctx = _Context(plant, scn, crane, frame, sim, {} if cache is None else cache)
    plan = KINDS[spec.kind].build(spec, ctx)
    info = {"design": plan.info, "scenario": scn.to_dict(), "drive": dataclasses.asdict(spec.drive),
            "source": spec.source}
    try:
        if plan.controller is not None:
            res = sim.run(_initial(scn), scn.t_end, controller=plan.controller, sample_time=scn.sample_time,
                          sensors=getattr(plan.controller, "sensors", None) or scn.sensors, noise=scn.noise or None, seed=scn.seed, record_every=scn.record_every)
        else:
            res = sim.run(_initial(scn), scn.t_end, inputs=plan.inputs, record_every=scn.record_every)
    except SimulationError as exc:
        return Row(spec.name, spec.kind, spec.basis, plant, None, None, _time.perf_counter() - t0, True, str(exc),
                   info)
    failed = res.truncated
    msg = res.info.get("message", "") if failed else ""
    cp = cp_st = None
    if plant != "rigid":
        cp = res["cp_y"]
        cp_st = static_cp(scn, frame, crane, res["x_T"])
    u = res[spec.drive.input_name]
    m = transfer_metrics(res.time, res["x_T"], res["theta"], target=scn.target, x_start=scn.x_start,
                         theta_dot=res["theta_dot"], x_T_dot=res["x_T_dot"], x_T_ddot=res["x_T_ddot"],
                         force=res["f_drive"], u=u, cp=cp, cp_static=cp_st, omega=swing_omega(scn, crane),
                         pos_tol=scn.pos_tol, swing_tol_deg=scn.swing_tol_deg)
    extra = _extra(scn, crane, res, m, u, plan)
    return Row(spec.name, spec.kind, spec.basis, plant, m, res, _time.perf_counter() - t0, failed, msg, info, extra)


def _extra(scn, crane, res, m, u, plan):
    from .analysis import transfer_metrics

    out = {}
    try:
        out["time_optimal_s"] = time_optimal_bound(scn, crane).T_min
        out["time_optimal_rest_s"] = time_optimal_bound(scn, crane, theta0=False).T_min
    except GantryError:  # pragma: no cover - a bound IPOPT cannot find leaves the ratio out
        out["time_optimal_s"] = out["time_optimal_rest_s"] = float("nan")
    tt = m.transfer_time_s
    out["ratio"] = tt / out["time_optimal_s"] if m.arrived and math.isfinite(tt) else float("nan")
    m5 = transfer_metrics(res.time, res["x_T"], res["theta"], target=scn.target, x_start=scn.x_start,
                          theta_dot=res["theta_dot"], omega=swing_omega(scn, crane), pos_tol=scn.pos_tol,
                          swing_tol_deg=min(0.05, scn.swing_tol_deg))
    out["transfer_time_005_s"] = m5.transfer_time_s if m5.arrived else float("nan")
    w = swing_omega(scn, crane)
    last = res.time >= res.time[-1] - 5.0
    out["final_swing_deg"] = float(np.degrees(np.max(np.hypot(res["theta"][last], res["theta_dot"][last] / w))))
    out["peak_abs_u"] = float(np.max(np.abs(u)))
    st = getattr(plan.controller, "solve_times", None)
    if st:
        out["solve_ms_median"] = 1e3 * float(np.median(st))
        out["solve_ms_max"] = 1e3 * float(np.max(st))
    return out


def _run_design_task(spec, plants):
    cache = {}
    return [run_one(spec, p, cache=cache) for p in plants]


def run_design(spec, plants=None):
    """Run one design on each plant of its scenario (or on ``plants``).

    Parameters
    ----------
    spec : DesignSpec
        The design.
    plants : sequence of str, optional
        Override of ``scenario.plants``.

    Returns
    -------
    list of Row
    """
    plants = tuple(plants) if plants is not None else spec.scenario.plants
    for p in plants:
        if p not in _PLANTS:
            raise GantryError("unknown plant" + _suggest(p, _PLANTS), field="plants", value=p,
                              expected=" | ".join(_PLANTS))
    return _run_design_task(spec, plants)


def run_benchmark(bench, *, workers=None, plants=None):
    """Run every design of a benchmark on its plants (a process pool, one design per task).

    Parameters
    ----------
    bench : BenchmarkSpec
        The benchmark.
    workers : int, optional
        Worker processes; default ``bench.workers``; 1 runs in this process.
    plants : sequence of str, optional
        Override of the scenario's plants.

    Returns
    -------
    list of Row
        In design order, then plant order.
    """
    n = bench.workers if workers is None else int(workers)
    if n < 1:
        raise GantryError("need at least one worker", field="workers", value=n, expected=">= 1")
    tasks = [(d, tuple(plants) if plants is not None else d.scenario.plants) for d in bench.designs]
    if n == 1 or len(tasks) == 1:
        return [r for d, p in tasks for r in run_design(d, p)]
    import concurrent.futures as cf
    import multiprocessing as mp

    # heaviest first (flexible runs dominate): keeps both workers busy to the end
    order = sorted(range(len(tasks)), key=lambda i: -sum(2.0 if p != "rigid" else 1.0 for p in tasks[i][1]))
    out = [None] * len(tasks)
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with cf.ProcessPoolExecutor(max_workers=min(n, len(tasks)), mp_context=ctx) as ex:
        futs = {ex.submit(_run_design_task, *tasks[i]): i for i in order}
        for f in cf.as_completed(futs):
            out[futs[f]] = f.result()
    return [r for rows in out for r in rows]


# ----------------------------------------------------------------------------------------
# output
# ----------------------------------------------------------------------------------------
_COLUMNS = (
    ("transfer_time_s", "T_tr [s]"),
    ("ratio", "T_tr / T_opt"),
    ("transfer_time_005_s", "T_tr(0.05 deg) [s]"),
    ("position_time_s", "T_pos [s]"),
    ("peak_swing_deg", "peak swing [deg]"),
    ("residual_swing_deg", "residual swing [deg]"),
    ("final_swing_deg", "final swing [deg]"),
    ("overshoot_m", "overshoot [m]"),
    ("final_position_error_m", "final error [m]"),
    ("peak_accel_ms2", "peak abs x'' [m/s^2]"),
    ("peak_force_N", "peak abs f [N]"),
    ("control_effort", "effort int u^2 dt"),
    ("peak_cp_m", "peak abs cp_y [mm]"),
    ("cp_daf", "c_p DAF [-]"),
)


def _fmt(v, key):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if key == "peak_cp_m":
        return f"{1e3 * v:.4f}"
    if key in ("overshoot_m", "final_position_error_m"):
        return f"{v:.2e}" if v != 0 and abs(v) < 1e-3 else f"{v:.4f}"
    if key == "ratio":
        return f"{v:.3f}"
    if key in ("residual_swing_deg", "final_swing_deg"):
        return f"{v:.3g}" if abs(v) < 0.01 else f"{v:.3f}"
    return f"{v:.4g}"


def metrics_dict(row):
    """JSON-ready record of one row: labels, metrics (``TransferMetrics.to_dict()``), timing.

    Parameters
    ----------
    row : Row
        A run.

    Returns
    -------
    dict
    """
    return {"design": row.design, "kind": row.kind, "basis": row.basis, "plant": row.plant, "failed": row.failed,
            "message": row.message, "seconds": row.seconds,
            "metrics": row.metrics.to_dict() if row.metrics is not None else None, "controller": row.info["design"],
            "benchmark": {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                          for k, v in row.extra.items()}}


def rows_table(rows, markdown=False):
    """A table with one line per run (design, basis, plant) and the main metrics.

    Parameters
    ----------
    rows : sequence of Row
        Runs.
    markdown : bool, optional
        Markdown pipe table instead of aligned text.

    Returns
    -------
    str
    """
    head = ["design", "basis", "plant", "status"] + [c[1] for c in _COLUMNS]
    body = []
    for r in rows:
        d = dict(r.metrics.to_dict()) if r.metrics is not None else {}
        d.update({k: v for k, v in r.extra.items() if k in ("ratio", "transfer_time_005_s", "final_swing_deg")})
        status = "FAILED" if r.failed else ("arrived" if d.get("arrived") else "not arrived")
        body.append([r.design, r.basis, r.plant, status] + [_fmt(d.get(k), k) for k, _ in _COLUMNS])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 4 + ["---:"] * len(_COLUMNS)) + "|"]
        return "\n".join(lines + ["| " + " | ".join(b) + " |" for b in body])
    w = [max(len(x[i]) for x in [head] + body) for i in range(len(head))]
    fmt = lambda x: "  ".join(c.ljust(w[i]) if i < 4 else c.rjust(w[i]) for i, c in enumerate(x)).rstrip()  # noqa
    return "\n".join([fmt(head), "  ".join("-" * v for v in w)] + [fmt(b) for b in body])


def save_figure(rows, path, *, title=None):
    """x_T, theta, x_T'' and the drive force against time: one colour per design,
    rigid dashed, flexible solid, reduced dotted (matplotlib, Agg).

    Parameters
    ----------
    rows : sequence of Row
        Runs with results.
    path : str or pathlib.Path
        PNG file.
    title : str, optional
        Figure title.

    Returns
    -------
    pathlib.Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .result import atomic_write

    names = list(dict.fromkeys(r.design for r in rows))
    colours = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    style = {"rigid": "--", "flexible": "-", "reduced": ":"}
    fig, axs = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    panels = (("x_T", 1.0, "x_T [m]"), ("theta", 180 / math.pi, "theta [deg]"),
              ("x_T_ddot", 1.0, "x_T'' [m/s^2]"), ("f_drive", 1.0, "drive force [N]"))
    for r in rows:
        if r.result is None:
            continue
        for ax, (sig, sc, _) in zip(axs, panels):
            ax.plot(r.result.time, sc * r.result[sig], style.get(r.plant, "-"), color=colours[r.design], lw=1.0,
                    label=f"{r.design} ({r.plant})" if ax is axs[0] else None)
    for ax, (_, _, lab) in zip(axs, panels):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time [s]")
    axs[0].legend(fontsize=7, ncol=2, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    p = Path(path)
    with atomic_write(p) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return p


def schema_markdown():
    """Markdown tables of every design-file key: type, default, unit, range, meaning.

    Returns
    -------
    str
    """
    def table(title, schema):
        lines = [f"### {title}", "", "| key | type | default | unit | range | meaning |",
                 "| --- | --- | --- | --- | --- | --- |"]
        for k, key in schema.items():
            dflt = "-" if key.default is None else (
                "[" + ", ".join(f'"{x}"' for x in key.default) + "]" if isinstance(key.default, tuple)
                else ("{}" if isinstance(key.default, dict) else
                      (str(key.default).lower() if isinstance(key.default, bool) else
                       (f'"{key.default}"' if isinstance(key.default, str) else f"{key.default:g}"))))
            lines.append(f"| `{k}` | {key.kind} | {dflt} | {key.unit or '-'} | {key.range_text()} | {key.doc} |")
        return "\n".join(lines)

    parts = [table("[design]", DESIGN_KEYS), table("[scenario]", SCENARIO_KEYS), table("[drive]", DRIVE_KEYS),
             table("[benchmark] (benchmark.toml only)", BENCHMARK_KEYS)]
    for name, ck in KINDS.items():
        parts.append(table(f"[controller], kind = \"{name}\" (drives: {', '.join(ck.drives)})", ck.keys))
    return "\n\n".join(parts)
