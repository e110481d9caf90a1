"""The main job on the shipped default model (the thesis frame), end to end.

1. modal analysis of the framework (thesis Table 5.1);
2. load case II: 1200 kg crossing the top beam at 1 m/s, moving mass vs moving force;
3. load case I: the Table 5.3 crane at c_p, rigid / cable / frame / full flexibility (Table 5.5);
4. load case III: a bang-bang move of 6 m with the flexible frame and cable;
5. the linear plant at c_p: poles, swing and frame frequencies (chapter 6 crane).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..cases import BangBang, crane_summary, run_crane
from ..eom import CraneParams
from ..fe.assemble import assemble, modal_analysis
from ..io import load_model
from ..loads import ConstantVelocity
from ..simulate import simulate_moving_load
from .modal import modal_table

DEFAULT_MODEL = "thesis_frame"
THESIS_CRANE = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5)  # Table 5.3


def add_arguments(p):
    """Arguments of ``gantryctl demo``."""
    p.add_argument("--model", default=DEFAULT_MODEL, help="frame model to run (default: thesis_frame)")
    p.add_argument("--modes", type=int, default=10, help="number of modes in the table (default 10)")
    p.add_argument("--quick", action="store_true", help="shorter simulations")


def _section(title):
    print(f"\n== {title}")


def run(args):
    """Run ``gantryctl demo``."""
    t_start = time.perf_counter()
    model = load_model(args.model)
    fem = assemble(model.frame)
    _section("1. Modal analysis of the framework")
    print(modal_table(model.name, modal_analysis(fem, args.modes)))
    print("Thesis Table 5.1 (first three): 6.56 Hz axial, 6.65 Hz lateral, 6.78 Hz vertical")

    _section("2. Load case II: 1200 kg at 1 m/s across the top beam (undamped)")
    L = model.frame.top_beam_length
    traj = ConstantVelocity(0.0, 1.0)
    for kind, kw in (("moving force", {"force": (0.0, -1200.0 * 9.81, 0.0)}), ("moving mass", {"mass": 1200.0})):
        r = simulate_moving_load(fem, traj, dt=0.005, t_end=L - 1e-6, progress=False, **kw)
        dy = np.abs(r.cp[:, 1]).max()
        sy = np.abs(r.cp_static[:, 1]).max()
        print(f"  {kind:<13} c_p vertical: peak {1e3 * dy:7.3f} mm, static {1e3 * sy:7.3f} mm, DAF {dy / sy:6.3f}")

    t1 = 10.0 if args.quick else 20.0
    _section(f"3. Load case I: trolley at c_p, theta0 = phi0 = 5 deg, {t1:g} s (Table 5.5)")
    runs = {f: run_crane(fem, THESIS_CRANE, theta0=math.radians(5), phi0=math.radians(5), t_end=t1,
                         flexibility=f, progress=False) for f in ("rigid", "cable", "frame", "full")}
    print(f"  {'model':<8} {'f_theta [Hz]':>12} {'f_phi [Hz]':>11} {'max |dtheta| [deg]':>19} {'max |uy(c_p)| [mm]':>19}")
    for f, r in runs.items():
        s = crane_summary(r, rigid=runs["rigid"] if f != "rigid" else None)
        print(f"  {f:<8} {s.get('f_theta_hz', float('nan')):12.4f} {s.get('f_phi_hz', float('nan')):11.4f} "
              f"{s.get('max_abs_delta_theta_deg', 0.0):19.4f} {1e3 * s.get('max_abs_cp_uy_m', 0.0):19.4f}")
    print("  thesis: rigid 0.4985, cable 0.49, frame 0.495, cable+frame 0.485 Hz (20-s FFT)")

    t3 = 16.0 if args.quick else 30.0
    _section(f"4. Load case III: bang-bang drive over 6 m in 13 s, full flexibility, {t3:g} s")
    drive = BangBang.for_distance(6.0, THESIS_CRANE.m_T + THESIS_CRANE.m_p, 13.0)
    r3 = run_crane(fem, THESIS_CRANE, drive=drive, x0=1.0, t_end=t3, progress=False)
    rr = run_crane(fem, THESIS_CRANE, drive=drive, x0=1.0, t_end=t3, flexibility="rigid", progress=False)
    s3 = crane_summary(r3, rigid=rr, frame=fem)
    print(f"  drive force {drive.force:.1f} N; trolley ends at x_T = {r3['x_T'][-1]:.3f} m "
          f"(rigid model {rr['x_T'][-1]:.3f} m)")
    print(f"  max |theta| {s3['max_abs_theta_deg']:.3f} deg (rigid {np.degrees(np.abs(rr['theta']).max()):.3f}), "
          f"max |dtheta| {s3['max_abs_delta_theta_deg']:.4f} deg")
    print(f"  c_p: max |ux| {1e3 * s3['max_abs_cp_ux_m']:.3f} mm, max |uy| {1e3 * s3['max_abs_cp_uy_m']:.3f} mm"
          f" (thesis DAF vertical {s3.get('daf_cp_uy') or float('nan'):.3f})")

    _section("5. Linear plant at c_p (chapter 6 crane: m_p = 200 kg), 10 frame modes")
    try:
        from ..linearize import linear_plant, modal_summary
    except ImportError:  # pragma: no cover - the linearization module is optional here
        print("  (gantryctl.linearize not available)")
    else:
        crane6 = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)
        sys = linear_plant(fem, 0.5 * L, n_modes=10, crane=crane6, planar=True)
        poles, wn, zeta = modal_summary(sys)
        print(f"  states {sys.nstates}, inputs {list(sys.input_labels)}, outputs {list(sys.output_labels)}")
        freqs = sorted({round(float(w) / (2 * math.pi), 4) for w in wn if w > 1e-6})
        print(f"  natural frequencies [Hz]: {', '.join(f'{f:.4f}' for f in freqs[:8])}")
        print("  (the slowest is the free trolley rocking in the dip its own weight makes at c_p)")
        print(f"  rigid-crane reference: sqrt(g/l (1 + m_p/m_T))/2pi = "
              f"{math.sqrt(9.81 / 1.0 * (1 + 200 / 50)) / (2 * math.pi):.4f} Hz")
    print(f"\n(done in {time.perf_counter() - t_start:.1f} s)")
    return 0
