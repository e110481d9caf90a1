"""Reading model files (TOML). The only module that touches the file system for input.

A model file has ``[model]``, ``[materials.NAME]``, ``[sections.NAME]`` and ``[frame]``.
The frame is either built by a parametric builder (``builder = "beam" | "portal" |
"gantry"``) or given explicitly (``builder = "explicit"`` with ``[frame.nodes]``,
``[[frame.elements]]``, ``[frame.supports]`` and ``[frame.top_beam]``). Every key is
checked: unknown keys are errors (a typo must not silently fall back to a default).
See ``docs/model_files.md``.
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import GantryError
from .fe.builders import build_frame
from .guards import check_frame_conditioning
from .params import MAX_ELEMENTS, CraneParams, Frame, FrameSpec, Material, Section, support_mask

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Model", "load_model", "parse_model", "parse_frame_spec", "parse_toml_value", "read_toml", "models_dir", "shipped_models", "crane_file",
           "load_crane_params"]


def models_dir():
    """The ``models/`` folder shipped with gantryctl (repository checkout)."""
    return Path(__file__).resolve().parent.parent / "models"


def shipped_models(kind="frame"):
    """Paths of the shipped model files of one kind.

    Parameters
    ----------
    kind : {"frame", "scenario", "all"}
        Frame models have a ``[frame]`` table, scenarios a ``[scenario]`` table.
    """
    files = sorted(models_dir().glob("*.toml"))
    if kind == "all":
        return files
    out = []
    for f in files:
        try:
            data = tomllib.loads(f.read_text())
        except tomllib.TOMLDecodeError:
            out.append(f)  # a broken file belongs to every kind: let the loader report it
            continue
        if kind in data:
            out.append(f)
    return out


@dataclass(frozen=True, eq=False)
class Model:
    """A loaded model file.

    Attributes
    ----------
    name : str
        Model name.
    frame : Frame
        The frame, validated.
    source : str
        File it came from.
    description : str
        Free text from ``[model]``.
    extra : dict
        Sections of the file other than model/materials/sections/frame (crane,
        scenario, ...), left for the modules that own them.
    """

    name: str
    frame: Frame
    source: str
    description: str = ""
    extra: dict = field(default_factory=dict)


class _Table:
    """Dict wrapper that tracks which keys were used, for unknown-key errors."""

    def __init__(self, data, path):
        if not isinstance(data, dict):
            raise GantryError("must be a table", field=path, value=type(data).__name__, expected="a TOML table")
        self.data, self.path, self.used = data, path, set()

    def req(self, key, kind=None):
        if key not in self.data:
            raise GantryError("missing required key", field=f"{self.path}.{key}", expected=kind or "a value")
        return self.get(key, kind=kind)

    def get(self, key, default=None, kind=None):
        self.used.add(key)
        v = self.data.get(key, default)
        if kind == "number" and v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise GantryError("must be a number", field=f"{self.path}.{key}", value=v, expected="a number")
        if kind == "int" and v is not None and (isinstance(v, bool) or not isinstance(v, int)):
            raise GantryError("must be an integer", field=f"{self.path}.{key}", value=v, expected="an integer")
        if kind == "str" and v is not None and not isinstance(v, str):
            raise GantryError("must be a string", field=f"{self.path}.{key}", value=v, expected="a string")
        return v

    def sub(self, key, required=True):
        if key not in self.data:
            if required:
                raise GantryError("missing required table", field=f"{self.path}.{key}", expected="a TOML table")
            return None
        self.used.add(key)
        return _Table(self.data[key], f"{self.path}.{key}" if self.path else key)

    def done(self):
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise GantryError("unknown key(s): " + ", ".join(unknown), field=f"{self.path}.{unknown[0]}",
                              value=unknown[0], expected="one of " + ", ".join(sorted(self.used)))


def read_toml(path, *, kind="frame"):
    """Read a TOML file, looking a bare name up in ``models/``.

    The one place gantryctl reads input files: frame models go through
    :func:`load_model`, scenario and study files through the modules that own them.

    Parameters
    ----------
    path : str or Path
        A file, or the name of a shipped file (``"thesis_frame"``, ``"case2_frame"``).
    kind : {"frame", "scenario"}
        What is expected, for the list of shipped names in the message.

    Returns
    -------
    data : dict
        The parsed document.
    path : Path
        The file read.
    """
    p = Path(path)
    if not p.exists() and not p.suffix:
        cand = models_dir() / f"{p.name}.toml"
        if cand.exists():
            p = cand
    what = "model" if kind == "frame" else kind
    fld = "path" if kind == "frame" else kind
    if not p.exists():
        raise GantryError(f"{what} file not found", field=fld, value=str(path),
                          expected=f"an existing .toml file or a shipped {what} name: "
                          + ", ".join(m.stem for m in shipped_models(kind)))
    if p.is_dir():
        raise GantryError(f"is a directory, not a {what} file", field=fld, value=str(path),
                          expected="a .toml file")
    try:
        st = p.stat()
    except OSError as exc:
        raise GantryError(f"cannot read the {what} file ({exc.strerror or exc})", field=fld, value=str(path),
                          expected="a readable .toml file") from None
    # one command asks for the same file from several modules (scenario, frame, crane):
    # the disk is read and the TOML parsed once; each caller gets its own copy
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    hit = _READ_CACHE.get(key)
    if hit is None:
        hit = _read_parse(p, st.st_size, what, fld, path)
        if len(_READ_CACHE) > 256:
            _READ_CACHE.clear()
        _READ_CACHE[key] = hit
    return copy.deepcopy(hit), p


def parse_toml_value(text):
    """One value written as in TOML (``0``, ``1.5``, ``true``, ``[1, 2]``, ``"a"``) from a
    command line's ``KEY=VALUE``; a bare word that is not TOML is taken as a string.

    Parameters
    ----------
    text : str
        The value's text.

    Returns
    -------
    object
    """
    text = str(text).strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


#: Parsed documents by (resolved path, mtime, size): a file changed on disk is read again.
_READ_CACHE = {}


def _read_parse(p, size, what, fld, path):
    try:
        if size > MAX_INPUT_BYTES:
            raise GantryError(f"too large for a {what} file ({size / 2**20:.1f} MiB)", field=fld, value=str(path),
                              expected=f"a TOML file under {MAX_INPUT_BYTES // 2**20} MiB")
        raw = p.read_bytes()
    except OSError as exc:
        raise GantryError(f"cannot read the {what} file ({exc.strerror or exc})", field=fld, value=str(path),
                          expected="a readable .toml file") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GantryError(f"not a text file (byte {exc.start} is not UTF-8)", field=fld, value=str(path),
                          expected=f"a UTF-8 TOML {what} file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GantryError(f"not valid TOML: {exc}", source=str(p)) from None
    except RecursionError:
        raise GantryError("not valid TOML: nested too deeply", source=str(p)) from None


def load_model(path) -> Model:
    """Load and validate a model file.

    Parameters
    ----------
    path : str or Path
        TOML file; a bare name like ``"thesis_frame"`` is looked up in ``models/``.

    Returns
    -------
    Model

    Raises
    ------
    GantryError
        Naming the file, the field, the value and the expected range.
    """
    data, p = read_toml(path, kind="frame")
    try:
        return parse_model(data, source=str(p))
    except GantryError as exc:
        raise exc.with_source(str(p)) from None


_FRAME_SECTIONS = ("model", "materials", "sections", "frame")

#: Largest input file read [bytes]; model and scenario files are a few kB.
MAX_INPUT_BYTES = 16 * 2**20


def parse_frame_spec(data: dict):
    """Validate a model document into a frame spec; nothing is built.

    Parameters
    ----------
    data : dict
        Parsed TOML document (``[model]``, ``[materials]``, ``[sections]``, ``[frame]``).

    Returns
    -------
    spec : FrameSpec
        The frame as described (builder and its arguments, point masses, loads).
    description : str
        ``[model].description``.
    extra : dict
        The document's other tables (crane, scenario, ...), for the modules that own them.
    """
    root = _Table(data, "")
    root.path = ""
    meta = _Table(data.get("model", {}), "model")
    root.used.add("model")
    name = meta.req("name", "str")
    desc = meta.get("description", "", kind="str")
    meta.get("notes")
    meta.done()
    mats = {}
    mt = root.sub("materials")
    for mname in mt.data:
        t = mt.sub(mname)
        E = t.req("E", "number")
        rho = t.req("rho", "number")
        if "G" in t.data and "nu" in t.data:
            raise GantryError("give either G or nu, not both", field=f"materials.{mname}")
        if "G" in t.data:
            mats[mname] = Material(mname, E, t.get("G", kind="number"), rho)
        else:
            mats[mname] = Material.from_poisson(mname, E, t.req("nu", "number"), rho)
        t.done()
    secs = {}
    st = root.sub("sections")
    for sname in st.data:
        t = st.sub(sname)
        secs[sname] = Section(sname, t.req("A", "number"), t.req("Iy", "number"), t.req("Iz", "number"),
                              t.req("J", "number"), t.get("Ip", kind="number"))
        t.done()
    ft = root.sub("frame")
    spec = _frame_spec(ft, name, mats, secs)
    ft.done()
    return spec, desc, {k: v for k, v in data.items() if k not in _FRAME_SECTIONS}


def parse_model(data: dict, source="<dict>") -> Model:
    """Build a :class:`Model` from already-parsed TOML data (see :func:`load_model`).

    The file is validated completely into a :class:`~gantryctl.params.FrameSpec` first
    (:func:`parse_frame_spec`); the FE layer then builds the frame from the spec
    (:func:`gantryctl.fe.builders.build_frame`), and the frame's conditioning is checked.

    Parameters
    ----------
    data : dict
        Parsed TOML document.
    source : str
        Name used for the file in messages.
    """
    spec, desc, extra = parse_frame_spec(data)
    frame = build_frame(spec)
    check_frame_conditioning(frame)
    return Model(name=spec.name, frame=frame, source=source, description=desc, extra=extra)


def _pick(table, key, pool, what):
    v = table.req(key, "str")
    if v not in pool:
        raise GantryError(f"unknown {what}", field=f"{table.path}.{key}", value=v,
                          expected="one of " + ", ".join(sorted(pool)) if pool else f"a defined {what}")
    return pool[v]


def _frame_spec(ft, name, mats, secs):
    """Validate a ``[frame]`` table into a :class:`FrameSpec` (nothing is built here)."""
    kind = ft.req("builder", "str")
    if kind == "beam":
        mat, sec = _pick(ft, "material", mats, "material"), _pick(ft, "section", secs, "section")
        sup = ft.get("supports", ["pinned_torsion", "roller_x"])
        if not isinstance(sup, list) or len(sup) != 2:
            raise GantryError("a beam has two supports: the left and the right end", field="frame.supports",
                              value=sup, expected='[left, right], e.g. ["pinned_torsion", "roller_x"] or ["fixed", '
                                                  '"fixed"]')
        for i, k in enumerate(sup):
            support_mask(k, f"frame.supports[{i}]")
        args = dict(length=_pos(ft, "length"), n_elements=_int(ft, "n_elements"), material=mat, section=sec,
                    supports=tuple(sup))
    elif kind == "portal":
        args = dict(span=_pos(ft, "span"), height=_pos(ft, "height"), n_top=_int(ft, "n_top"),
                    n_leg=_int(ft, "n_leg"), material=_pick(ft, "material", mats, "material"),
                    leg=_pick(ft, "leg_section", secs, "section"), top=_pick(ft, "top_section", secs, "section"),
                    supports=ft.get("supports", "fixed"))
    elif kind == "gantry":
        args = {}
        for key in ("leg_base_z", "leg_top_z", "leg_base_x", "leg_base_y", "plan_brace_x", "top_mass_per_length"):
            if key in ft.data:
                args[key] = ft.get(key, kind="number")
        for key in ("n_top", "n_leg", "n_end", "n_brace", "n_plan"):
            if key in ft.data:
                args[key] = _int(ft, key)
        if "brace_heights" in ft.data:
            hs = ft.get("brace_heights")
            if not isinstance(hs, list) or not all(isinstance(h, (int, float)) and not isinstance(h, bool)
                                                   for h in hs):
                raise GantryError("must be a list of heights", field="frame.brace_heights", value=hs,
                                  expected="[h1, h2, ...] in m")
            args["brace_heights"] = tuple(float(h) for h in hs)
        if "leg_vecxz" in ft.data:
            args["leg_vecxz"] = _vec3(ft, "leg_vecxz")
        for key in ("end_beam_section", "brace_section", "plan_brace_section"):
            if key in ft.data:
                args[key.replace("_section", "")] = _pick(ft, key, secs, "section")
        args.update(span=_pos(ft, "span"), height=_pos(ft, "height"),
                    material=_pick(ft, "material", mats, "material"),
                    leg=_pick(ft, "leg_section", secs, "section"), top=_pick(ft, "top_section", secs, "section"),
                    supports=ft.get("supports", "fixed"))
    elif kind == "explicit":
        args = _explicit(ft, mats, secs)
    else:
        raise GantryError("unknown frame builder", field="frame.builder", value=kind,
                          expected="beam, portal, gantry or explicit")
    # point masses and loads by node label, for any builder (labels are checked on the built frame)
    masses, loads = [], []
    pm = ft.sub("point_masses", required=False)
    if pm is not None:
        for lab in pm.data:
            m = pm.get(lab, kind="number")
            if m < 0:
                raise GantryError("point mass must be >= 0", field=f"frame.point_masses.{lab}", value=m,
                                  expected=">= 0 kg")
            masses.append((str(lab), float(m)))
        pm.done()
    ld = ft.sub("loads", required=False)
    if ld is not None:
        for lab in ld.data:
            v = ld.get(lab)
            if (not isinstance(v, list) or len(v) != 6
                    or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)):
                raise GantryError("a nodal load lists 6 components", field=f"frame.loads.{lab}", value=v,
                                  expected="[Fx, Fy, Fz, Mx, My, Mz] in N and N m")
            loads.append((str(lab), tuple(float(c) for c in v)))
        ld.done()
    return FrameSpec(name=name, builder=kind, args=tuple(args.items()), point_masses=tuple(masses),
                     loads=tuple(loads))


def _pos(t, key):
    v = t.req(key, "number")
    if not v > 0:
        raise GantryError("must be > 0", field=f"{t.path}.{key}", value=v, expected="> 0 m")
    return float(v)


def _int(t, key):
    v = t.req(key, "int")
    if v < 1:
        raise GantryError("must be >= 1", field=f"{t.path}.{key}", value=v, expected="an integer >= 1")
    if v > MAX_ELEMENTS:
        raise GantryError("too many elements", field=f"{t.path}.{key}", value=v,
                          expected=f"at most {MAX_ELEMENTS} elements in the whole frame")
    return v


def _vec3(t, key):
    v = t.get(key)
    if (not isinstance(v, list) or len(v) != 3
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)):
        raise GantryError("must be a list of 3 finite numbers", field=f"{t.path}.{key}", value=v, expected="[x, y, z]")
    return tuple(float(c) for c in v)


def _explicit(ft, mats, secs):
    """Validate an explicit frame: nodes, members, supports and the top beam, by label."""
    nt = ft.sub("nodes")
    labels, xyz = [], []
    for lab in nt.data:
        labels.append(str(lab))
        xyz.append(_vec3(nt, lab))
    nt.done()
    P = np.array(xyz)
    scale = max(float(np.ptp(P, axis=0).max()), 1e-300)
    for i in range(len(P)):
        dist = np.linalg.norm(P[i + 1:] - P[i], axis=1)
        if dist.size and dist.min() <= 1e-9 * scale:
            j = i + 1 + int(np.argmin(dist))
            raise GantryError(f"nodes {labels[i]} and {labels[j]} coincide", field=f"frame.nodes.{labels[j]}",
                              value=list(xyz[j]), expected="distinct node positions")
    index = set(labels)
    ft.used.add("elements")
    raw = ft.data.get("elements")
    if not isinstance(raw, list) or not raw:
        raise GantryError("missing or empty element list", field="frame.elements",
                          expected="[[frame.elements]] tables with nodes, material, section, vecxz")
    members, total = [], 0
    for k, e in enumerate(raw):
        et = _Table(e, f"frame.elements[{k}]")
        ends = et.req("nodes")
        if not isinstance(ends, list) or len(ends) != 2:
            raise GantryError("an element joins two nodes", field=f"{et.path}.nodes", value=ends,
                              expected='["a", "b"]')
        for lab in ends:
            if str(lab) not in index:
                raise GantryError("element references an unknown node", field=f"{et.path}.nodes", value=lab,
                                  expected="one of " + ", ".join(labels[:10]))
        n = et.get("n_elements", 1, kind="int")
        if n < 1:
            raise GantryError("must be >= 1", field=f"{et.path}.n_elements", value=n, expected="an integer >= 1")
        total += n
        if total > MAX_ELEMENTS:
            raise GantryError("too many elements", field=f"{et.path}.n_elements", value=n,
                              expected=f"at most {MAX_ELEMENTS} elements in the whole frame")
        members.append(dict(ends=(str(ends[0]), str(ends[1])), n=n,
                            material=_pick(et, "material", mats, "material"),
                            section=_pick(et, "section", secs, "section"),
                            vecxz=_vec3(et, "vecxz") if "vecxz" in et.data else _req_vec(et),
                            group=et.get("group", f"member{k}")))
        et.done()
    sup = ft.sub("supports")
    supports = []
    for lab in sup.data:
        if str(lab) not in index:
            raise GantryError("support on an unknown node", field=f"frame.supports.{lab}", value=lab,
                              expected="a node label")
        kind = sup.get(lab)
        support_mask(kind, f"frame.supports.{lab}")
        supports.append((str(lab), kind))
    sup.done()
    tbt = ft.sub("top_beam")
    a, b = str(tbt.req("from", "str")), str(tbt.req("to", "str"))
    for lab in (a, b):
        if lab not in index:
            raise GantryError("unknown node", field="frame.top_beam", value=lab, expected="a node label")
    cp_lab = tbt.get("cp", kind="str")
    tbt.done()
    if cp_lab is not None and cp_lab not in index:
        raise GantryError("unknown node", field="frame.top_beam.cp", value=cp_lab, expected="a node label")
    return dict(nodes=tuple(zip(labels, xyz)), members=tuple(members), supports=tuple(supports),
                top_beam=(a, b, cp_lab))


def _req_vec(et):
    raise GantryError("every element needs an orientation vector", field=f"{et.path}.vecxz",
                      expected="[x, y, z] in the element's local x-z plane")


# ----------------------------------------------------------------------------------------
# crane parameter file
# ----------------------------------------------------------------------------------------
def crane_file(name="crane_thesis"):
    """Path of a shipped crane parameter file (``models/cranes/<name>.toml``).

    Parameters
    ----------
    name : str or pathlib.Path
        A file path, or the name of a shipped file.

    Returns
    -------
    pathlib.Path
    """
    p = Path(name)
    if p.exists():
        return p
    cand = models_dir() / "cranes" / f"{p.stem}.toml"
    if cand.exists():
        return cand
    avail = sorted(q.stem for q in (models_dir() / "cranes").glob("*.toml"))
    raise GantryError("crane file not found", field="crane", value=str(name),
                      expected="a .toml file or one of " + ", ".join(avail))


_CRANE_KEYS = ("m_T", "m_p", "l_p", "k", "g", "c_theta", "c_phi", "c_delta")


def load_crane_params(source="crane_thesis", variant=None):
    """Crane parameters from a ``[crane]`` table.

    Parameters
    ----------
    source : str, pathlib.Path or dict, optional
        A crane file (path or shipped name, default ``"crane_thesis"``: thesis Table 5.3)
        or an already parsed ``[crane]`` table (e.g. ``Model.extra["crane"]``).
    variant : str, optional
        Name of a ``[crane.variants.<name>]`` table whose keys replace the base values
        (``"chapter6"``: ``m_p = 200 kg``).

    Returns
    -------
    CraneParams

    Raises
    ------
    GantryError
        For a missing file, an unknown key or variant, or a value out of range.
    """
    where = "crane"
    if isinstance(source, dict):
        table = source
    else:
        path = crane_file(source)
        where = str(path)
        table = read_toml(path, kind="crane")[0].get("crane")
        if table is None:
            raise GantryError("missing [crane] table", field="crane", source=where)
    variants = table.get("variants", {})
    base = {k: v for k, v in table.items() if k not in ("variants", "name", "description", "notes")}
    if variant is not None:
        if variant not in variants:
            raise GantryError("unknown crane variant", field="crane.variants", value=variant,
                              expected="one of " + ", ".join(sorted(variants)) if variants else "no variants defined",
                              source=where if where != "crane" else None)
        base.update({k: v for k, v in variants[variant].items() if k not in ("description", "notes")})
    unknown = sorted(set(base) - set(_CRANE_KEYS))
    if unknown:
        raise GantryError("unknown key(s): " + ", ".join(unknown), field=f"crane.{unknown[0]}",
                          expected="one of " + ", ".join(_CRANE_KEYS),
                          source=where if where != "crane" else None)
    missing = [k for k in ("m_T", "m_p", "l_p", "k") if k not in base]
    if missing:
        raise GantryError("missing required key", field=f"crane.{missing[0]}", expected="a number",
                          source=where if where != "crane" else None)
    try:
        return CraneParams(**{k: float(v) for k, v in base.items()})
    except GantryError as exc:
        raise (exc.with_source(where) if where != "crane" else exc) from None
    except (TypeError, ValueError):
        raise GantryError("crane values must be numbers", field="crane", value=base,
                          source=where if where != "crane" else None) from None
