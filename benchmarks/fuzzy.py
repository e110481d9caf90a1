"""Fuzzy controllers: one controller call vs scikit-fuzzy's ``compute()`` on the same system.

Both sides evaluate the same Mamdani inference (Table 6.2 corrected, min/max, centroid on a
201-point universe). The gantryctl side is a controller call ``u = c(t, y)`` (clip, table
lookup, scale, saturate); the baseline is one ``ControlSystemSimulation.compute()`` per
fuzzy controller with a new input (cache off), i.e. two for the combined controller.
Also reported: the vectorised exact inference per point and the table build time.

``python -m benchmarks --only fuzzy`` (registered below; nothing else to edit) or
``python -m benchmarks.fuzzy`` for the dict of :func:`run`.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from gantryctl.controllers.fuzzy import (FuzzyCraneController, FuzzyInputClipped,  # noqa: E402
                                         FuzzyPositionController, MamdaniPD, antisway_design,
                                         position_design)

from .run import register  # noqa: E402


def _per_call(fn, args, repeats):
    """Median over ``repeats`` of the mean time [s] of ``fn(*a)`` over the argument list."""
    samples = []
    for _ in range(max(int(repeats), 1)):
        t0 = time.perf_counter()
        for a in args:
            fn(*a)
        samples.append((time.perf_counter() - t0) / len(args))
    return float(np.median(samples))


def run(repeats=5, quick=False):
    """Timings [s] of the fuzzy controllers and of scikit-fuzzy on the same inference.

    Parameters
    ----------
    repeats : int, optional
        Timed repetitions; medians are reported.
    quick : bool, optional
        Fewer scikit-fuzzy calls.

    Returns
    -------
    dict
        ``position_call_s``, ``crane_call_s``, ``exact_infer_per_point_s``,
        ``table_build_s``, ``skfuzzy_compute_s`` (one call) and the speed-ups.
    """
    from skfuzzy import control as ctrl

    rng = np.random.default_rng(0)
    n_sk = 20 if quick else 100
    t0 = time.perf_counter()
    eng = MamdaniPD(position_design())
    eng.table
    table_build = time.perf_counter() - t0
    MamdaniPD(antisway_design()).table

    sim = ctrl.ControlSystemSimulation(eng.to_skfuzzy(), cache=False)

    def sk(e, de):
        sim.input["e"] = e
        sim.input["de"] = de
        sim.compute()
        return sim.output["u"]

    pts = [tuple(p) for p in rng.uniform(-1.0, 1.0, (n_sk, 2))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        t_sk = _per_call(sk, pts, max(1, repeats // 2))

    pos = FuzzyPositionController(1.0, 0.005)
    crane = FuzzyCraneController(1.0, 0.005, u_max=400.0)
    ys = [(0.0, np.array([x, v, th, om])) for x, v, th, om in rng.uniform([-1, -2, -0.2, -1], [2, 2, 0.2, 1], (2000, 4))]
    ys2 = [(t, y[:2]) for t, y in ys]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FuzzyInputClipped)
        t_pos = _per_call(pos, ys2, repeats)
        t_crane = _per_call(crane, ys, repeats)
    E = rng.uniform(-1, 1, 20000)
    D = rng.uniform(-1, 1, 20000)
    eng.infer(E[:100], D[:100])
    t1 = time.perf_counter()
    eng.infer(E, D)
    t_inf = (time.perf_counter() - t1) / E.size
    return {
        "skfuzzy_compute_s": t_sk, "position_call_s": t_pos, "crane_call_s": t_crane,
        "exact_infer_per_point_s": t_inf, "table_build_s": table_build,
        "position_speedup": t_sk / t_pos, "crane_speedup": 2.0 * t_sk / t_crane,
        "infer_speedup": t_sk / t_inf,
    }


@register("fuzzy", "fuzzy controller call vs scikit-fuzzy compute() on the same Mamdani system")
def fuzzy_bench(settings):
    """Rows: position and combined controller calls, vectorised exact inference per point."""
    r = run(repeats=settings.repeats, quick=settings.quick)
    base = "scikit-fuzzy compute()"
    return [
        {"case": "position controller call", "time_s": r["position_call_s"], "baseline": base,
         "baseline_time_s": r["skfuzzy_compute_s"], "notes": "table lookup, 201x201"},
        {"case": "crane controller call (2 FLCs)", "time_s": r["crane_call_s"], "baseline": base + " x2",
         "baseline_time_s": 2.0 * r["skfuzzy_compute_s"], "notes": "position + anti-sway, saturated"},
        {"case": "exact inference per point", "time_s": r["exact_infer_per_point_s"], "baseline": base,
         "baseline_time_s": r["skfuzzy_compute_s"],
         "notes": f"vectorised, 20k points; table build {r['table_build_s']:.2f} s"},
    ]


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
