"""Moving-load benchmarks (load case II): gantryctl's Newmark vs OpenSeesPy.

The problem is the mass-study run of thesis Sec. 5.5.3.1 on ``models/thesis_frame.toml``:
8000 steps of 0.005 s (40 s), trolley 1200 kg on the trapezoidal profile that stops at
midspan. Both sides run the same mesh, the same Newmark (beta = 1/4, gamma = 1/2) and the
same steps, recording c_p every step.

* **moving force**: gantryctl :func:`~gantryctl.simulate.simulate_moving_load` with
  ``force=`` (constant matrices factored once) vs OpenSeesPy with one ``Path`` series +
  ``Plain`` pattern per loaded DOF, ``algorithm Linear -factorOnce``, ``analyze(1, dt)``
  per step (nodal loads precomputed, not timed).
* **moving mass**: gantryctl's consistent moving mass (mass, Coriolis, centrifugal and
  acceleration blocks, Woodbury update of the once-factored matrix) vs the usual OpenSees
  moving lumped mass (lever-rule nodal masses reset each step with ``mass``, weights by
  ``Path`` series, re-factored every step). The OpenSees model carries less physics; it is
  the practical baseline, as in the issue.
* **scaling**: per-step cost against DOFs with the top beam refined 1x / 4x / 16x, for the
  force and the mass; baseline the plain re-factor-every-step path of gantryctl itself
  (the reference the low-rank path is tested against), timed on fewer steps and scaled.

``BENCHMARKS`` lists zero-argument functions returning rows
``{name, dofs, steps, seconds, baseline_seconds, ratio, note}``. When the harness
``benchmarks/run.py`` is importable the same functions are registered with it (its rows use
``case, time_s, baseline, baseline_time_s, notes``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

if sys.version_info >= (3, 11):  # noqa: E402
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from gantryctl.fe.assemble import assemble  # noqa: E402
from gantryctl.io import models_dir, parse_model  # noqa: E402
from gantryctl.loads import TopBeam, Trapezoidal, equivalent_nodal_forces, weight_force  # noqa: E402
from gantryctl.simulate import simulate_moving_load  # noqa: E402

from .run import paired_times  # noqa: E402

__all__ = ["BENCHMARKS", "thesis_frame", "vs_opensees", "scaling"]

DT = 0.005
STEPS = 8000
MASS = 1200.0
G = 9.81
TRAJECTORY = Trapezoidal(0.0, 1.0, 1.0, 5.0, 1.0)  # Fig. 5.45: 6 m in 7 s, then rest


def thesis_frame(refine=1):
    """The shipped thesis frame with its top beam's element count times ``refine``.

    Parameters
    ----------
    refine : int
        Factor on ``n_top`` (the file's refinement knob).

    Returns
    -------
    Frame
    """
    data = tomllib.loads((models_dir() / "thesis_frame.toml").read_text())
    fr = dict(data["frame"])
    fr["n_top"] = int(fr.get("n_top", 10)) * int(refine)
    data["frame"] = fr
    return parse_model(data, source=f"thesis_frame x{refine}").frame


def _opensees():
    here = Path(__file__).resolve().parent.parent / "tests"
    if str(here) not in sys.path:
        sys.path.insert(0, str(here))
    import opensees_ref  # noqa: E402

    return opensees_ref


def _loads(fem, top, steps):
    t = DT * np.arange(steps + 1)
    x = TRAJECTORY.position(t)
    k, f = equivalent_nodal_forces(top, x, weight_force(MASS, G), t)
    F = np.zeros((t.size, fem.n_dofs))
    np.add.at(F, (np.arange(t.size)[:, None], fem.element_dofs[top.elements[k]]), f)
    kk, zeta = top.locate(x, t)
    return F, kk, zeta


def vs_opensees(repeats=5, steps=STEPS, refine=1, os_repeats=2):
    """Thesis frame, 8000 steps: moving force and moving mass, gantryctl vs OpenSeesPy.

    The two sides run alternately (gantryctl, OpenSees, gantryctl, ...); times are
    medians, the ratio the median of the per-pair ratios (minimum in the notes).

    Parameters
    ----------
    repeats : int
        Unused (kept for callers); the pairs are ``os_repeats``.
    steps : int
        Time steps of 0.005 s.
    refine : int
        Top-beam refinement factor.
    os_repeats : int
        Timed pairs (each OpenSees run takes seconds).

    Returns
    -------
    list of dict
    """
    osr = _opensees()
    fr = osr.opensees_compatible(thesis_frame(refine))  # same K and M on both sides
    fem = assemble(fr)
    top = TopBeam(fr, fem.R)
    t_end = steps * DT
    F, kk, zeta = _loads(fem, top, steps)
    nodes = np.r_[fr.elements[top.elements, 0], fr.elements[top.elements[-1], 1]]
    # OpenSees starts from zero acceleration: give it Eq. 61's (the load at x = 0 is on a free node)
    acc0 = fem.expand(spla.splu(fem.Mff.tocsc()).solve(F[0, fem.free]))
    rows = []

    def ours_force():
        return simulate_moving_load(fem, TRAJECTORY, force=weight_force(MASS, G), dt=DT, t_end=t_end,
                                    progress=False)

    def ours_mass():
        return simulate_moving_load(fem, TRAJECTORY, mass=MASS, dt=DT, t_end=t_end, progress=False)

    def os_force():
        return osr.moving_force(fr, F, DT, acc0=acc0, out_node=fr.cp_node, system="BandGeneral")

    def os_mass():
        return osr.moving_lumped_mass(fr, nodes, kk, zeta, MASS, G, DT, out_node=fr.cp_node, system="BandGeneral")

    for label, ours, theirs, base, extra in (
            ("moving force", ours_force, os_force, "OpenSeesPy Path loads, factorOnce", None),
            ("moving mass", ours_mass, os_mass, "OpenSeesPy lumped moving mass, re-factored each step",
             "consistent moving mass (Woodbury) vs lumped (OpenSees)")):
        ref = theirs()  # warm-up of both sides, and the c_p history to compare with
        pt = paired_times(ours, theirs, max(1, os_repeats), warmup=0)
        note = (f"min {min(pt.a):.3f} s vs {min(pt.b):.2f} s; ratio min {pt.speedup_min:.1f}x over {len(pt.ratios)} "
                f"pairs; solver {ours().info['solver']}")
        if extra is None:
            r = ours()
            cp = r.stack(["cp_x", "cp_y", "cp_z"])
            note += f"; max |c_p diff| / peak = {np.abs(cp - ref).max() / np.abs(ref).max():.1e}"
        else:
            note += f"; {extra}"
        rows.append({"name": f"{label} x{refine}", "dofs": fem.n_free, "steps": steps, "seconds": pt[0],
                     "baseline_seconds": pt[1], "ratio": pt.speedup_median, "paired": pt.row(), "baseline": base,
                     "note": note})
    return rows


def scaling(repeats=5, steps=STEPS, ref_steps=400, refines=(1, 4, 16)):
    """Per-step cost against DOFs at 1x / 4x / 16x top-beam refinement.

    Parameters
    ----------
    repeats : int
        Timed pairs of the fast path and the reference (medians reported).
    steps : int
        Steps of the fast path.
    ref_steps : int
        Steps of the re-factor reference (scaled to ``steps`` for the ratio).
    refines : sequence of int
        Refinement factors.

    Returns
    -------
    list of dict
    """
    rows = []
    for k in refines:
        fem = assemble(thesis_frame(k))
        for load, kw in (("force", {"force": weight_force(MASS, G)}), ("mass", {"mass": MASS})):
            def fast():
                return simulate_moving_load(fem, TRAJECTORY, dt=DT, t_end=steps * DT, progress=False, **kw)

            def slow():
                return simulate_moving_load(fem, TRAJECTORY, dt=DT, t_end=ref_steps * DT, progress=False,
                                            method="refactor", **kw)

            solver = fast().info["solver"]
            # the reference per step, scaled to the fast path's steps, alternated with it
            pt = paired_times(fast, slow, repeats, warmup=0)
            scale = steps / ref_steps
            t_fast, t_ref = pt[0], pt[1] * scale
            rows.append({"name": f"scaling {load} x{k}", "dofs": fem.n_free, "steps": steps, "seconds": t_fast,
                         "baseline_seconds": t_ref, "ratio": pt.speedup_median * scale,
                         "paired": {**pt.row(), "baseline_time_s": t_ref, "speedup_median": pt.speedup_median * scale,
                                    "speedup_min": pt.speedup_min * scale,
                                    "speedup_max": max(pt.ratios) * scale,
                                    "baseline_time_min_s": min(pt.b) * scale},
                         "baseline": "gantryctl re-factor each step",
                         "note": f"{1e6 * t_fast / steps:.1f} us/step ({1e9 * t_fast / steps / fem.n_free:.0f} ns/step/DOF), "
                                 f"solver {solver}; baseline from {ref_steps} steps, scaled"})
    return rows


#: Zero-argument benchmark functions (each returns a list of row dicts).
BENCHMARKS = [vs_opensees, scaling]


# registration with the harness (benchmarks/run.py), when it is there ------------------
def _harness_rows(rows):
    return [{"case": r["name"], "dofs": r["dofs"], "time_s": r["seconds"], "baseline": r.get("baseline", ""),
             "baseline_time_s": r["baseline_seconds"], **r.get("paired", {}), "steps": r["steps"],
             "ratio": r["ratio"], "notes": r["note"]} for r in rows]


from .run import register as _register  # noqa: E402

if _register is not None:  # pragma: no cover
    @_register("moving_loads_vs_opensees", "case II on the thesis frame, 8000 steps: gantryctl vs OpenSeesPy")
    def _h_vs_opensees(settings):
        steps = 1000 if settings.quick else STEPS
        return _harness_rows(vs_opensees(repeats=min(settings.repeats, 3 if settings.quick else 7), steps=steps,
                                         os_repeats=1 if settings.quick else 3))

    @_register("moving_loads_scaling", "case II per-step cost vs DOFs (1x/4x/16x top beam)")
    def _h_scaling(settings):
        steps = 1000 if settings.quick else STEPS
        return _harness_rows(scaling(repeats=min(settings.repeats, 3 if settings.quick else 5), steps=steps,
                                     ref_steps=100 if settings.quick else 400))


if __name__ == "__main__":  # pragma: no cover
    for fn in BENCHMARKS:
        for row in fn():
            print(f"{row['name']:<22} {row['dofs']:>6} DOFs {row['steps']:>6} steps  {row['seconds']:8.3f} s  "
                  f"baseline {row['baseline_seconds']:8.3f} s  x{row['ratio']:6.1f}  {row['note']}")
