"""Frame FE: assembly + the first 10 modes of the thesis frame, against OpenSeesPy.

The thesis frame is refined along its top beam (1x, 4x, 16x the model file's element
count). gantryctl times ``modal_analysis(assemble(frame), 10, check=False)``; OpenSeesPy
times building the same mesh and ``eigen -genBandArpack 10`` (via
:func:`gantryctl.opensees.opensees_modes`, with ``torsional_inertia="section"`` so both
solve the very same K and M). The mechanism check that ``modal_analysis`` runs by
default is timed on its own (see the notes column and benchmarks/README.md).
"""

from __future__ import annotations

import copy
import inspect
import re
import sys

import numpy as np

from gantryctl.errors import GantryError
from gantryctl.fe import builders
from gantryctl.fe.assemble import assemble, check_mechanism, modal_analysis
from gantryctl.io import models_dir, parse_model
from gantryctl.params import Frame

from .run import Settings, median_time, paired_times, register

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

N_MODES = 10
FACTORS = (1, 4, 16)
QUICK_FACTORS = (1, 4)
# the element-count key of each parametric builder, and its default if the file omits it
_COUNT_KEY = {"gantry": "n_top", "portal": "n_top", "beam": "n_elements"}


def _builder_default(builder, key):
    fn = getattr(builders, builder)
    par = inspect.signature(fn).parameters.get(key)
    return None if par is None or par.default is inspect.Parameter.empty else par.default


def refined_thesis_frame(factor, model="thesis_frame"):
    """The model's frame with ``factor`` times as many top-beam elements.

    Rebuilt through the model file's parametric builder with its element count
    multiplied when that is safe; otherwise (an explicit frame, or node-label keyed point
    masses or loads that would move when the builder renumbers) every top-beam element
    is split in place by :func:`split_top_beam`.

    Returns
    -------
    frame : Frame
    how : str
        Which refinement was used.
    """
    path = models_dir() / f"{model}.toml"
    data = tomllib.loads(path.read_text())
    ft = data.get("frame", {})
    builder = ft.get("builder")
    key = _COUNT_KEY.get(builder)
    labelled = [lab for sub in ("point_masses", "loads") for lab in ft.get(sub, {}) if re.fullmatch(r"n\d+", lab)]
    if key is not None and not labelled:
        n0 = ft.get(key, _builder_default(builder, key))
        if n0 is not None:
            d = copy.deepcopy(data)
            d["frame"][key] = int(n0) * int(factor)
            try:
                frame = parse_model(d, source=f"{path} ({key} x{factor})").frame
                return frame, f"{builder} builder, {key} = {int(n0) * int(factor)}"
            except GantryError:
                pass  # fall back to splitting the elements
    frame = parse_model(data, source=str(path)).frame
    return split_top_beam(frame, factor), f"top-beam elements split {factor}x"


def split_top_beam(frame: Frame, factor) -> Frame:
    """Split every top-beam element into ``factor`` equal elements (same properties).

    New nodes are appended (existing node indices, supports, point masses and loads stay
    where they are) and the top-beam element list stays chained along the beam.
    """
    r = int(factor)
    if r < 1:
        raise GantryError("refinement factor must be >= 1", field="factor", value=factor, expected=">= 1")
    if r == 1:
        return frame
    nodes, labels = list(frame.nodes), list(frame.node_labels)
    el = [list(e) for e in frame.elements]
    mats, secs, vec, groups = list(frame.materials), list(frame.sections), list(frame.vecxz), list(frame.element_groups)
    n_new = len(frame.top_beam) * (r - 1)
    top = []
    for e in frame.top_beam:
        i, j = el[e]
        xi, xj = frame.nodes[i], frame.nodes[j]
        chain = [i]
        for k in range(1, r):
            nodes.append(xi + (xj - xi) * k / r)
            labels.append(f"{frame.node_labels[i]}+{k}/{r}")
            chain.append(len(nodes) - 1)
        chain.append(j)
        el[e] = [chain[0], chain[1]]
        top.append(int(e))
        for a, b in zip(chain[1:-1], chain[2:]):
            el.append([a, b])
            mats.append(frame.materials[e])
            secs.append(frame.sections[e])
            vec.append(frame.vecxz[e])
            groups.append(frame.element_groups[e])
            top.append(len(el) - 1)
    return frame.replace(
        nodes=np.array(nodes), node_labels=tuple(labels), elements=np.array(el, dtype=int),
        materials=tuple(mats), sections=tuple(secs), vecxz=np.array(vec), element_groups=tuple(groups),
        restraints=np.vstack([frame.restraints, np.zeros((n_new, 6), dtype=bool)]),
        point_masses=np.concatenate([frame.point_masses, np.zeros(n_new)]),
        nodal_loads=np.vstack([frame.nodal_loads, np.zeros((n_new, 6))]),
        top_beam=np.array(top, dtype=int),
    )


def _check_status(model, f1=None):
    """'ok', or what ``check_mechanism`` raised; a raise with a clearly non-zero first
    frequency ``f1`` [Hz] is a false positive (``modal_analysis(check=True)`` fails)."""
    try:
        check_mechanism(model)
        return "ok"
    except GantryError:
        if f1 is not None and f1 > 1e-2:
            return f"FALSE POSITIVE (f1 = {f1:.2f} Hz)"
        return "raises SingularFrameError"


@register("fe_modal", "assembly + first 10 modes of the thesis frame (top beam 1x/4x/16x) vs OpenSeesPy")
def fe_modal(settings: Settings):
    """Assembly + first 10 modes, thesis frame refined along the top beam, vs OpenSeesPy."""
    from gantryctl.opensees import opensees_modes, require_opensees

    try:
        require_opensees()
        have_ops = True
    except GantryError as exc:  # optional dependency: time gantryctl alone
        print(f"fe_modal: no baseline ({exc})", file=sys.stderr)
        have_ops = False
    rows = []
    for factor in QUICK_FACTORS if settings.quick else FACTORS:
        frame, how = refined_thesis_frame(factor)
        model = assemble(frame)
        nf = model.n_free

        def ours():
            return modal_analysis(assemble(frame), N_MODES, check=False).frequencies_hz

        def theirs():
            return opensees_modes(frame, N_MODES, torsional_inertia="section")

        if have_ops:
            pt = paired_times(ours, theirs, settings.repeats)
            t_ours, t_ops = pt
            paired = pt.row()
        else:
            t_ours, t_ops = median_time(ours, settings.repeats), None
            paired = {"time_s": t_ours}
        # where gantryctl's time goes (fewer repeats: these are for the notes)
        reps = max(settings.repeats // 2, 1)
        t_asm = median_time(lambda: assemble(frame), reps)
        t_modes = median_time(lambda: modal_analysis(model, N_MODES, check=False), reps)
        t_check = median_time(lambda: _check_status(model), reps)
        status = _check_status(model, f1=float(ours()[0]))
        diff = float(np.max(np.abs(ours() / theirs() - 1.0))) if have_ops else None
        rows.append({
            "case": f"thesis x{factor} (top beam {len(frame.top_beam)} el.)",
            "dofs": nf,
            **paired,
            "baseline": "OpenSeesPy build + eigen -genBandArpack 10" if have_ops else None,
            "refinement": how,
            "n_elements": frame.n_elements,
            "assemble_s": t_asm,
            "modes_s": t_modes,
            "check_mechanism_s": t_check,
            "check_mechanism": status,
            "speedup_incl_check": t_ops / (t_ours + t_check) if have_ops else None,
            "max_rel_freq_diff": diff,
            "notes": (f"asm {1e3 * t_asm:.1f} + modes {1e3 * t_modes:.1f} ms; "
                      f"check {1e3 * t_check:.1f} ms {status}"
                      + (f"; max|df/f| {diff:.0e}" if diff is not None else "")),
        })
    return rows
