"""Fuzzy controllers: one controller call vs scikit-fuzzy's ``compute()`` on the same system.

Both sides evaluate the same Mamdani inference (Table 6.2 corrected, min/max, centroid on a
201-point universe). The gantryctl side is a controller call ``u = c(t, y)`` (clip, table
lookup, scale, saturate); the baseline is one ``ControlSystemSimulation.compute()`` per
fuzzy controller with a new input (cache off), i.e. two for the combined controller.
Also reported: the vectorised exact inference per point and the table build time. Each
round runs the three gantryctl sides and then scikit-fuzzy (``paired_many``).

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

from .run import Paired, paired_many, register  # noqa: E402


def _loop(fn, args):
    """A zero-argument callable running ``fn(*a)`` over the argument list."""

    def go():
        for a in args:
            fn(*a)

    return go


def _scaled(pt, ka, kb):
    """``pt`` with its two sides' times multiplied by ``ka`` and ``kb`` (per call, x2, ...)."""
    return Paired([ka * t for t in pt.a], [kb * t for t in pt.b])


def run(repeats=5, quick=False):
    """Timings [s] of the fuzzy controllers and of scikit-fuzzy on the same inference.

    Parameters
    ----------
    repeats : int, optional
        Timed rounds (controllers, exact inference, then scikit-fuzzy, alternated);
        medians and per-round ratios are reported.
    quick : bool, optional
        Fewer scikit-fuzzy calls.

    Returns
    -------
    dict
        ``position_call_s``, ``crane_call_s``, ``exact_infer_per_point_s``,
        ``table_build_s``, ``skfuzzy_compute_s`` (one call), the speed-ups (medians of
        the per-round ratios) and ``paired``: per side, the harness row keys of
        :meth:`Paired.row` (per-call times).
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
    pos = FuzzyPositionController(1.0, 0.005)
    crane = FuzzyCraneController(1.0, 0.005, u_max=400.0)
    ys = [(0.0, np.array([x, v, th, om])) for x, v, th, om in rng.uniform([-1, -2, -0.2, -1], [2, 2, 0.2, 1], (2000, 4))]
    ys2 = [(t, y[:2]) for t, y in ys]
    E = rng.uniform(-1, 1, 20000)
    D = rng.uniform(-1, 1, 20000)
    # each round: the two controllers over 2000 states, the exact inference over 20k points,
    # then scikit-fuzzy over its points (A1 A2 A3 B, ...); per-call times, ratios per round
    fns = {"position": _loop(pos, ys2), "crane": _loop(crane, ys), "infer": lambda: eng.infer(E, D)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FuzzyInputClipped)
        for f in fns.values():  # warm (untimed)
            f()
        _loop(sk, pts[:5])()
        pt = paired_many(fns, _loop(sk, pts), max(int(repeats), 1), warmup=0)
    pairs = {"position": _scaled(pt["position"], 1.0 / len(ys2), 1.0 / n_sk),
             "crane": _scaled(pt["crane"], 1.0 / len(ys), 2.0 / n_sk),  # two compute() per crane call
             "infer": _scaled(pt["infer"], 1.0 / E.size, 1.0 / n_sk)}
    return {
        "skfuzzy_compute_s": pairs["position"][1], "position_call_s": pairs["position"][0],
        "crane_call_s": pairs["crane"][0], "exact_infer_per_point_s": pairs["infer"][0],
        "table_build_s": table_build, "position_speedup": pairs["position"].speedup_median,
        "crane_speedup": pairs["crane"].speedup_median, "infer_speedup": pairs["infer"].speedup_median,
        "paired": {k: v.row() for k, v in pairs.items()},
    }


@register("fuzzy", "fuzzy controller call vs scikit-fuzzy compute() on the same Mamdani system")
def fuzzy_bench(settings):
    """Rows: position and combined controller calls, vectorised exact inference per point."""
    r = run(repeats=settings.repeats, quick=settings.quick)
    base = "scikit-fuzzy compute()"
    p = r["paired"]
    return [
        {"case": "position controller call", **p["position"], "baseline": base, "notes": "table lookup, 201x201"},
        {"case": "crane controller call (2 FLCs)", **p["crane"], "baseline": base + " x2",
         "notes": "position + anti-sway, saturated"},
        {"case": "exact inference per point", **p["infer"], "baseline": base,
         "notes": f"vectorised, 20k points; table build {r['table_build_s']:.2f} s"},
    ]


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
