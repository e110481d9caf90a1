"""Case I/III scenario tables: a ``[scenario]`` table (already read from its TOML file by
:mod:`gantryctl.io`) turned into one :class:`CraneRunSpec` per run (crane, drive, initial
state, flexibility, swept value), validated with the field named. The runs themselves are
made by :func:`gantryctl.cases.run_crane`. See ``docs/scenarios.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .drives import BangBang, FixedTrolley, Harmonic, Prescribed, SampledForce
from .eom import CraneParams
from .errors import GantryError, check_positive
from .guards import check_static_sag
from .params import Frame

__all__ = ["FLEXIBILITIES", "SWEEPABLE", "CraneRunSpec", "parse_crane_scenario"]

#: The thesis' flexibility settings (Table 5.5): which parts are elastic.
FLEXIBILITIES = ("rigid", "cable", "frame", "full")


#: Parameters a case I/III scenario can sweep (``[scenario.sweep] parameter``).
SWEEPABLE = ("damping", "theta0_deg", "phi0_deg", "m_p", "m_T", "l_p", "k", "section_scale", "distance",
             "omega_factor", "flexibility")

_CRANE_KEYS = {"name", "description", "case", "frame", "dt", "t_end", "damping", "coupling", "planar",
               "flexibility", "nodes", "notes", "crane", "initial", "drive", "sweep"}


@dataclass(frozen=True)
class CraneRunSpec:
    """One run of a case I/III scenario.

    Attributes
    ----------
    label : str
        Short name ("full", "damping=0.003", ...).
    frame : Frame
        The framework (possibly with scaled sections).
    crane : CraneParams
        Crane parameters.
    kwargs : dict
        Keyword arguments of :func:`run_crane`.
    """

    label: str
    frame: Frame
    crane: CraneParams
    kwargs: dict


def _num(t, key, default=None, *, path, positive=False, nonneg=False):
    v = t.get(key, default)
    if v is None:
        raise GantryError("missing required key", field=f"{path}.{key}", expected="a number")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise GantryError("must be a finite number", field=f"{path}.{key}", value=v, expected="a number")
    if positive and v <= 0:
        raise GantryError("must be > 0", field=f"{path}.{key}", value=v, expected="> 0")
    if nonneg and v < 0:
        raise GantryError("must be >= 0", field=f"{path}.{key}", value=v, expected=">= 0")
    return float(v)


def _check_table(t, path):
    if not isinstance(t, dict):
        raise GantryError("must be a table", field=path, value=t, expected=f"a [{path}] table")


def _check_keys(t, allowed, path):
    bad = sorted(set(t) - set(allowed))
    if bad:
        raise GantryError("unknown key(s): " + ", ".join(bad), field=f"{path}.{bad[0]}", value=bad[0],
                          expected="one of " + ", ".join(sorted(allowed)))


def _crane_table(ct):
    """The ``[scenario.crane]`` values (m_T, m_p, l_p, k required; g, c_theta, ... optional)."""
    if not isinstance(ct, dict):
        raise GantryError("missing crane table", field="scenario.crane", expected="m_T, m_p, l_p, k [, g, c_theta...]")
    _check_keys(ct, {"m_T", "m_p", "l_p", "k", "g", "c_theta", "c_phi", "c_delta"}, "scenario.crane")
    base_crane = dict(m_T=_num(ct, "m_T", path="scenario.crane", positive=True),
                      m_p=_num(ct, "m_p", path="scenario.crane", positive=True),
                      l_p=_num(ct, "l_p", path="scenario.crane", positive=True),
                      k=_num(ct, "k", path="scenario.crane", positive=True))
    for opt in ("g", "c_theta", "c_phi", "c_delta"):
        if opt in ct:
            base_crane[opt] = _num(ct, opt, path="scenario.crane", nonneg=True)
    return base_crane


def _initial_table(it):
    """``[scenario.initial]``: swing angles [deg], trolley position, cable stretch, frame start."""
    _check_table(it, "scenario.initial")
    _check_keys(it, {"x0", "theta0_deg", "phi0_deg", "delta0", "frame"}, "scenario.initial")
    init = {"theta0_deg": _num(it, "theta0_deg", 0.0, path="scenario.initial"),
            "phi0_deg": _num(it, "phi0_deg", 0.0, path="scenario.initial")}
    x0 = it.get("x0")
    if x0 is not None:
        x0 = _num(it, "x0", path="scenario.initial")
    delta0 = it.get("delta0", "static")
    if delta0 != "static" and (isinstance(delta0, bool) or not isinstance(delta0, (int, float))):
        raise GantryError("must be a stretch [m] or \"static\"", field="scenario.initial.delta0", value=delta0,
                          expected='a number [m] or "static"')
    frame_start = it.get("frame", "static")
    return init, x0, delta0, frame_start


def _sweep_table(sweep):
    """``[scenario.sweep]``: the swept parameter and its values (``(None, [None])``: no sweep)."""
    if sweep is not None:
        _check_table(sweep, "scenario.sweep")
        _check_keys(sweep, {"parameter", "values"}, "scenario.sweep")
        par = sweep.get("parameter")
        if par not in SWEEPABLE:
            raise GantryError("cannot sweep this parameter", field="scenario.sweep.parameter", value=par,
                              expected=", ".join(SWEEPABLE))
        vals = sweep.get("values")
        if not isinstance(vals, list) or not vals:
            raise GantryError("sweep values must be a non-empty list", field="scenario.sweep.values", value=vals)
        for v in vals:
            if par == "flexibility":
                if not isinstance(v, str) or v not in FLEXIBILITIES:
                    raise GantryError("unknown flexibility", field="scenario.sweep.values", value=v,
                                      expected=", ".join(FLEXIBILITIES))
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise GantryError("sweep values must be finite numbers", field="scenario.sweep.values", value=v,
                                  expected=f"numbers for {par}")
    else:
        par, vals = None, [None]
    return par, vals


def parse_crane_scenario(sc, frame_model, *, source="<dict>"):
    """Runs of a case I/III scenario table (``[scenario]`` with ``case = "I"`` or ``"III"``).

    Parameters
    ----------
    sc : dict
        The ``[scenario]`` table (with its ``crane``, ``initial``, ``drive``, ``sweep``
        sub-tables); see ``docs/scenarios.md``.
    frame_model : Model
        The framework model the scenario names.
    source : str
        File name for messages.

    Returns
    -------
    list of CraneRunSpec
    """
    _check_table(sc, "scenario")
    _check_keys(sc, _CRANE_KEYS, "scenario")
    case = sc.get("case")
    if case not in ("I", "III"):
        raise GantryError("a crane scenario is case I or III", field="scenario.case", value=case, expected="I or III")
    base_crane = _crane_table(sc.get("crane"))
    init, x0, delta0, frame_start = _initial_table(sc.get("initial", {}))
    dr = sc.get("drive", {"kind": "fixed"})
    _check_table(dr, "scenario.drive")
    kind = dr.get("kind", "fixed")
    if case == "I" and kind != "fixed":
        raise GantryError("case I holds the trolley still", field="scenario.drive.kind", value=kind, expected="fixed")
    nodes = sc.get("nodes", [])
    if not isinstance(nodes, list) or not all(isinstance(n, str) for n in nodes):
        raise GantryError("must be a list of node labels", field="scenario.nodes", value=nodes,
                          expected='["label", ...]')
    for n in nodes:
        frame_model.frame.node_index(n)
    common = dict(dt=_num(sc, "dt", 0.005, path="scenario", positive=True),
                  t_end=_num(sc, "t_end", path="scenario", positive=True),
                  coupling=sc.get("coupling", "corrected"), planar=bool(sc.get("planar", False)),
                  nodes=tuple(nodes))
    base = {"damping": _num(sc, "damping", 0.0, path="scenario", nonneg=True), **init, **base_crane,
            "section_scale": 1.0, "distance": dr.get("distance"), "omega_factor": dr.get("omega_factor")}
    flex = sc.get("flexibility", "full")
    flex_list = [flex] if isinstance(flex, str) else flex
    if not isinstance(flex_list, list) or not flex_list:
        raise GantryError("must name at least one flexibility", field="scenario.flexibility", value=flex,
                          expected=", ".join(FLEXIBILITIES) + " or a non-empty list of them")
    for fl in flex_list:
        if not isinstance(fl, str) or fl not in FLEXIBILITIES:
            raise GantryError("unknown flexibility", field="scenario.flexibility", value=fl,
                              expected=", ".join(FLEXIBILITIES))
    for key in ("coupling",):
        if key in sc and not isinstance(sc[key], str):
            raise GantryError("must be a string", field=f"scenario.{key}", value=sc[key],
                              expected="corrected, thesis or iterated")
    if "planar" in sc and not isinstance(sc["planar"], bool):
        raise GantryError("must be true or false", field="scenario.planar", value=sc["planar"], expected="a boolean")
    par, vals = _sweep_table(sc.get("sweep"))
    specs = []
    for fl in flex_list:
        if fl not in FLEXIBILITIES:
            raise GantryError("unknown flexibility", field="scenario.flexibility", value=fl,
                              expected=", ".join(FLEXIBILITIES))
        for v in vals:
            p = dict(base)
            flx = fl
            if par == "flexibility":
                flx = v
            elif par is not None:
                p[par] = v
            frame = frame_model.frame
            if p["section_scale"] != 1.0:
                s = check_positive("section_scale", p["section_scale"])
                frame = frame.replace(sections=tuple(sec.scaled(s) for sec in frame.sections))
            crane = CraneParams(**{k: p[k] for k in ("m_T", "m_p", "l_p", "k")},
                                **{k: base_crane[k] for k in ("g", "c_theta", "c_phi", "c_delta") if k in base_crane})
            drive = _drive_from(dr, kind, crane, p)
            kw = dict(common, drive=drive, x0=x0, theta0=math.radians(p["theta0_deg"]),
                      phi0=math.radians(p["phi0_deg"]), delta0=delta0, flexibility=flx, damping=p["damping"],
                      frame_start=frame_start)
            label = flx if par is None else (f"{par}={v}" if len(flex_list) == 1 else f"{flx}, {par}={v}")
            specs.append(CraneRunSpec(label, frame, crane, kw))
    # a crane far too heavy for its frame: the small-displacement frame model does not hold
    checked = {}
    for sp_ in specs:
        if sp_.kwargs["flexibility"] in ("frame", "full"):
            key = (id(sp_.frame), sp_.crane.m_T + sp_.crane.m_p, sp_.crane.g)
            if key not in checked:
                checked[key] = check_static_sag(sp_.frame, (sp_.crane.m_T + sp_.crane.m_p) * sp_.crane.g,
                                                field="scenario.crane" if par not in ("m_p", "m_T", "section_scale")
                                                else f"scenario.sweep ({sp_.label})")
    return specs


def _drive_from(dr, kind, crane, p):
    path = "scenario.drive"
    if kind == "fixed":
        _check_keys(dr, {"kind"}, path)
        return FixedTrolley()
    if kind == "bangbang":
        _check_keys(dr, {"kind", "force", "t1", "distance", "duration"}, path)
        by_distance = p.get("distance") is not None or "duration" in dr
        by_force = "force" in dr or "t1" in dr
        if by_distance and by_force:
            given = [k for k in ("distance", "duration", "force", "t1") if k in dr or (k == "distance" and
                                                                                     p.get(k) is not None)]
            raise GantryError("give distance and duration, or force and t1, not both", field=f"{path}.force",
                              value=", ".join(given), expected="distance [m] + duration [s], or force [N] + t1 [s]")
        if by_distance and p.get("distance") is None:
            raise GantryError("missing required key", field=f"{path}.distance",
                              expected="the travel [m] (with duration), or a sweep over distance")
        if p.get("distance") is not None:
            return BangBang.for_distance(_num(p, "distance", path=path, positive=True), crane.m_T + crane.m_p,
                                         _num(dr, "duration", path=path, positive=True))
        return BangBang(_num(dr, "force", path=path, positive=True), _num(dr, "t1", path=path, positive=True))
    if kind == "harmonic":
        _check_keys(dr, {"kind", "force", "omega", "omega_factor", "t_off"}, path)
        if p.get("omega_factor") is not None:
            # relative to the payload's natural frequency sqrt(g / l_p) (thesis Sec. 5.6.1.2)
            omega = _num(p, "omega_factor", path=path, positive=True) * math.sqrt(crane.g / crane.l_p)
        else:
            omega = _num(dr, "omega", path=path, positive=True)
        return Harmonic(_num(dr, "force", path=path, positive=True), omega,
                        _num(dr, "t_off", math.inf, path=path, positive=True) if "t_off" in dr else math.inf)
    if kind == "sampled":
        _check_keys(dr, {"kind", "t", "f"}, path)
        return SampledForce(tuple(dr.get("t", ())), tuple(dr.get("f", ())))
    if kind == "prescribed":
        _check_keys(dr, {"kind", "trajectory"}, path)
        from .loads import trajectory_from_dict

        return Prescribed(trajectory_from_dict(dr.get("trajectory", {}), field=f"{path}.trajectory"))
    raise GantryError("unknown drive", field=f"{path}.kind", value=kind,
                      expected="fixed, bangbang, harmonic, sampled or prescribed")
