"""A controller in the loop: closed-loop cost against the open-loop run, every simulator.

Each simulator runs the same 10 s bang-bang move open loop and with a controller that
returns the same force (``Ts = dt`` and ``Ts = 10 dt``), alternated in one process. The
ratio closed / open is the price of the controller interface (issues 8 and 10: at most 2x
at ``Ts = dt`` and 1.2x at ``Ts = 10 dt`` on every simulator). Between samples every
simulator steps natively: the full-FE crane in its C step loop (``solver="banded"``), the
rigid and reduced ones through their compiled one-step Function looped in C
(``coupled.NativeRoll``).

``python -m benchmarks --only closed_loop``.
"""

from __future__ import annotations

from .run import paired_times, register

DT = 0.005


class _Replay:
    inputs = ("f_x",)
    sensors = ("x_T", "theta")

    def __init__(self, fn, Ts):
        self.fn, self.sample_time = fn, Ts

    def __call__(self, t, y):
        return self.fn(t + 1e-12)


class _Pulse:
    switch_times = (2.0, 4.0)

    def __call__(self, t):
        return 200.0 if t < 2.0 else (-200.0 if t < 4.0 else 0.0)


@register("closed_loop", "controller in the loop vs open loop (rigid, reduced 20 modes, full FE)")
def closed_loop(settings):
    """Rows: simulator x sample time, ``time_s`` closed loop, ``baseline_time_s`` open loop."""
    from gantryctl import FECrane, Initial, ReducedCrane, ReducedPlant, RigidCrane, load_crane_params, load_model, \
        modal_basis

    crane = load_crane_params(variant="chapter6")
    frame = load_model("thesis_frame").frame
    t_end = 2.0 if settings.quick else 10.0
    sims = {"rigid": RigidCrane(crane, DT, length=frame.top_beam_length),
            "reduced (20 modes)": ReducedCrane(ReducedPlant(modal_basis(frame, 20), crane), DT),
            "full FE (306 DOFs)": FECrane(frame, crane, DT)}
    pulse = _Pulse()
    ini = Initial(x_T=2.0)
    rows = []
    for name, sim in sims.items():
        for k in (1, 10):
            ctrl = _Replay(pulse, k * DT)
            pt = paired_times(lambda: sim.run(ini, t_end, controller=ctrl),
                              lambda: sim.run(ini, t_end, inputs=pulse), settings.repeats)
            t_cl, t_ol = pt
            rows.append({"case": f"{name}, Ts = {k} dt, {t_end:g} s", **pt.row(), "baseline": "open loop",
                         "notes": f"closed/open = {t_cl / t_ol:.2f} (a speed-up below 1 is the controller's cost)"})
    return rows
