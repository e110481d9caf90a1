"""Coupled crane benchmarks (load case III): gantryctl's Newmark-RK4 vs OpenSeesPy.

Case III on ``models/thesis_frame.toml``: 40 s at dt = 0.005 s (8000 steps), full FE frame,
the Table 5.3 trolley and elastic-cable payload (1200 kg) driven by a bang-bang force over
10 m, with the moving-mass effective mass, Coriolis and centrifugal terms and the swinging
payload. Baseline: OpenSeesPy's *moving-force-only* transient on the same mesh and steps
(one ``Path`` series per loaded DOF, ``-factorOnce``): the cheapest thing OpenSees can do
for a trolley crossing the frame, with none of the crane dynamics.

Also timed: the same crane on a rigid frame (monolithic RK4 rolled inside CasADi) and the
thesis' single-pass coupling.
"""

from __future__ import annotations

import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

from gantryctl.cases import BangBang, run_crane  # noqa: E402
from gantryctl.eom import CraneParams  # noqa: E402
from gantryctl.fe.assemble import assemble  # noqa: E402
from gantryctl.loads import TopBeam, equivalent_nodal_forces, weight_force  # noqa: E402

from .moving_loads import _opensees, thesis_frame  # noqa: E402
from .run import median_time, register  # noqa: E402

DT = 0.005
STEPS = 8000
CRANE = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5)  # thesis Table 5.3
DRIVE = BangBang.for_distance(10.0, CRANE.m_T + CRANE.m_p, 13.0)
X0 = 1.0


def _opensees_moving_force(fr, fem, x_path, steps):
    """OpenSeesPy moving-force transient along the trolley path of the crane run [s]."""
    osr = _opensees()
    top = TopBeam(fr, fem.R)
    t = DT * np.arange(steps + 1)
    x = np.clip(x_path[: steps + 1], 0.0, top.length)
    k, f = equivalent_nodal_forces(top, x, weight_force(CRANE.m_T + CRANE.m_p, CRANE.g), t)
    F = np.zeros((t.size, fem.n_dofs))
    np.add.at(F, (np.arange(t.size)[:, None], fem.element_dofs[top.elements[k]]), f)
    acc0 = fem.expand(spla.splu(fem.Mff.tocsc()).solve(F[0, fem.free]))
    t0 = time.perf_counter()
    osr.moving_force(fr, F, DT, acc0=acc0, out_node=fr.cp_node, system="BandGeneral")
    return time.perf_counter() - t0


@register("crane_case3", "case III on the thesis frame, 40 s: coupled crane vs OpenSeesPy moving force")
def crane_case3(settings):
    """Rows: corrected and thesis couplings, rigid frame; each against OpenSeesPy."""
    steps = 1000 if settings.quick else STEPS
    t_end = steps * DT
    osr = _opensees()
    fr = osr.opensees_compatible(thesis_frame(1))
    fem = assemble(fr)
    reps = max(1, min(settings.repeats, 5))
    rows = []
    runs = {}

    def make(coupling, flexibility="full"):
        def fn():
            runs[(coupling, flexibility)] = run_crane(fem, CRANE, drive=DRIVE, x0=X0, t_end=t_end, dt=DT,
                                                      coupling=coupling, flexibility=flexibility, progress=False)
        return fn

    times = {key: median_time(make(*key), reps) for key in (("corrected", "full"), ("thesis", "full"),
                                                             ("corrected", "rigid"))}
    x_path = runs[("corrected", "full")]["x_T"]
    t_os = _opensees_moving_force(fr, fem, x_path, steps)
    for (coupling, flex), t in times.items():
        r = runs[(coupling, flex)]
        rows.append({
            "case": f"case III {flex} FE, {coupling}" if flex == "full" else "case III rigid frame (CasADi RK4)",
            "dofs": fem.n_free, "steps": steps, "time_s": t, "baseline": "OpenSeesPy moving force",
            "baseline_time_s": t_os,
            "notes": f"{1e6 * t / steps:.0f} us/step; max |theta| {np.degrees(np.abs(r['theta']).max()):.2f} deg; "
                     f"x_T end {r['x_T'][-1]:.2f} m",
        })
    return rows
