"""The numerical guards' cost against the case III run they guard (issue 13: < 2 %).

One 40 s case III run on the thesis frame (full FE, corrected coupling, 8000 steps) through
``FECrane.run`` with the guards in place, against the guards alone on the same inputs and
result: the run-size check, the frame-conditioning check, the static-sag check over the
travel, the swing-step check, and the result check (finite values, cable tension).
``python -m benchmarks --only guards``.
"""

from __future__ import annotations

from .run import paired_times, register


@register("guards", "numerical guards vs the case III run they guard")
def guards(settings):
    """One row: ``time_s`` the guards, ``baseline_time_s`` the guarded case III run."""
    from gantryctl import FECrane, Initial, load_crane_params, load_model
    from gantryctl.cases import BangBang
    from gantryctl.fe.assemble import assemble
    from gantryctl.guards import (check_frame_conditioning, check_result, check_run_size, check_static_sag,
                                  check_swing_step)

    crane = load_crane_params()
    frame = load_model("thesis_frame").frame
    fem = assemble(frame)
    t_end = 8.0 if settings.quick else 40.0
    sim = FECrane(fem, crane, 0.005)
    drive = BangBang.for_distance(6.0, crane.m_T + crane.m_p, 13.0)
    ini = Initial(x_T=0.0)
    res = sim.run(ini, t_end, inputs=drive)

    def guards_only():
        check_run_size(t_end, 0.005, len(res.state_names) + len(res.output_names))
        check_frame_conditioning(frame)
        check_static_sag(fem, (crane.m_T + crane.m_p) * crane.g)
        check_swing_step(crane, 0.005, ini.theta, ini.phi)
        check_result(res)

    pt = paired_times(guards_only, lambda: sim.run(ini, t_end, inputs=drive), settings.repeats)
    return [{"case": f"guards vs case III full FE, {t_end:g} s", **pt.row(), "baseline": "the guarded run",
             "notes": f"guards = {100 / pt.speedup_median:.2f} % of the run"}]
