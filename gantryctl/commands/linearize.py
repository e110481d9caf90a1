"""Linear state-space plant of the crane on the flexible frame at a trolley position.

``gantryctl linearize MODEL --at S [--modes N] [--mp KG] [--lp M] [--json] [--out plant.npz]``
prints the poles, natural frequencies, damping ratios and DC gains of the plant
linearized about the static equilibrium at ``x_T = S`` (trim force applied).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import GantryError
from ..guards import check_output, check_static_sag
from ..result import file_hash, save_arrays
from ..io import load_model
from ..linearize import load_crane_params, modal_summary, static_equilibrium, linearize_at
from ..reduce import ReducedPlant, modal_basis


def add_arguments(p):
    """Arguments of ``gantryctl linearize``."""
    p.add_argument("model", help="model file (.toml) or shipped model name, e.g. thesis_frame")
    p.add_argument("--at", type=float, required=True, metavar="S",
                   help="trolley position along the top beam [m]")
    p.add_argument("--modes", type=int, default=10, help="number of frame modes (default 10)")
    p.add_argument("--static-correction", type=int, default=0, metavar="K",
                   help="static correction vectors for the load under the trolley (default 0)")
    p.add_argument("--crane", default=None,
                   help="crane parameter file (default: the model's [crane] table, else crane_thesis = Table 5.3)")
    p.add_argument("--variant", default=None, help="crane variant, e.g. chapter6 (m_p = 200 kg)")
    p.add_argument("--mp", type=float, default=None, help="payload mass m_p [kg] (overrides the crane file)")
    p.add_argument("--lp", type=float, default=None, help="cable length l_p [m] (overrides the crane file)")
    p.add_argument("--planar", action="store_true", help="planar swing (phi = 0), as in thesis chapter 6")
    p.add_argument("--rigid-cable", action="store_true", help="inextensible cable (no delta)")
    p.add_argument("--zeta", type=float, default=None,
                   help="Rayleigh damping ratio of the frame at its first two modes (default undamped)")
    p.add_argument("--outputs", default=None,
                   help="comma-separated outputs (default x_T,theta[,phi][,delta],cp_x,cp_y,cp_z)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--out", default=None, metavar="FILE.npz", help="save A, B, C, D, names and the operating point")


def _crane(args, model):
    if args.crane is not None:
        cr = load_crane_params(args.crane, args.variant)
    elif "crane" in model.extra:
        cr = load_crane_params(model.extra["crane"], args.variant)
    else:
        cr = load_crane_params("crane_thesis", args.variant)
    changes = {}
    if args.mp is not None:
        changes["m_p"] = args.mp
    if args.lp is not None:
        changes["l_p"] = args.lp
    return dataclasses.replace(cr, **changes) if changes else cr


def dc_gains(sys):
    """DC gains ``-C A^-1 B + D`` by input and output (``inf`` where A is singular).

    Parameters
    ----------
    sys : control.StateSpace
        The plant.

    Returns
    -------
    dict
        ``{input: {output: gain}}``.
    """
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    try:
        if np.linalg.cond(A) > 1e14:
            raise np.linalg.LinAlgError
        G = -C @ np.linalg.solve(A, B) + D
    except np.linalg.LinAlgError:
        G = np.full(D.shape, np.inf)
    return {u: {y: float(G[i, j]) for i, y in enumerate(sys.output_labels)} for j, u in enumerate(sys.input_labels)}


def run(args):
    """Run ``gantryctl linearize``."""
    if args.out:  # a bad output path fails now, not after the work
        check_output(args.out, field="--out", suffixes=(".npz",))
    if not math.isfinite(args.at):
        raise GantryError("must be a finite position", field="--at", value=args.at, expected="a position [m]")
    if args.modes < 1:
        raise GantryError("must be >= 1", field="--modes", value=args.modes, expected="an integer >= 1")
    model = load_model(args.model)
    crane = _crane(args, model)
    outputs = None if args.outputs is None else tuple(o.strip() for o in args.outputs.split(",") if o.strip())
    try:
        # a crane far too heavy for the frame: the linearization about its sag is meaningless
        check_static_sag(model.frame, (crane.m_T + crane.m_p) * crane.g,
                         field="crane (--crane / --variant / --mp)")
        basis = modal_basis(model.frame, args.modes, static_correction=args.static_correction,
                            rayleigh_zeta=args.zeta)
        plant = ReducedPlant(basis, crane, planar=args.planar, rigid_cable=args.rigid_cable, outputs=outputs)
        op = static_equilibrium(plant, args.at)
        sys = linearize_at(plant, op.x, op.u, name=f"{model.name}@s={args.at:g}m".replace(".", "_"))
    except GantryError as exc:
        raise exc.with_source(model.source) from None
    poles, wn, zeta = modal_summary(sys)
    gains = dc_gains(sys)
    if args.out:
        info = {"gantryctl": __version__, "model": model.name, "model_file": str(model.source), "s": args.at,
                "crane": dataclasses.asdict(crane), "n_modes": int(basis.n), "planar": bool(args.planar),
                "rigid_cable": bool(args.rigid_cable), "zeta": args.zeta, "static_correction": args.static_correction}
        if Path(str(model.source)).is_file():
            info["model_hash"] = file_hash(model.source)
        save_arrays(args.out, dict(
            A=np.asarray(sys.A), B=np.asarray(sys.B), C=np.asarray(sys.C), D=np.asarray(sys.D),
            state_names=np.array(sys.state_labels), input_names=np.array(sys.input_labels),
            output_names=np.array(sys.output_labels), s=args.at, x0=op.x, u0=op.u,
            trim_force=op.trim_force, poles=poles, frequencies_hz=basis.frequencies_hz,
            info=np.array(json.dumps(info, default=str))))
    if args.json:
        out = {
            "model": model.name, "source": model.source, "s": args.at, "n_modes": basis.n,
            "crane": dataclasses.asdict(crane), "planar": args.planar, "rigid_cable": args.rigid_cable,
            "trim_force_N": op.trim_force,
            "operating_point_outputs": dict(zip(plant.output_names, plant.outputs_of(op.x).tolist())),
            "shapes": {k: list(np.asarray(getattr(sys, k)).shape) for k in "ABCD"},
            "states": list(sys.state_labels), "inputs": list(sys.input_labels), "outputs": list(sys.output_labels),
            "poles": [[float(p.real), float(p.imag)] for p in poles],
            "natural_frequencies_hz": (wn / (2 * np.pi)).tolist(), "damping": zeta.tolist(),
            "frame_frequencies_hz": basis.frequencies_hz.tolist(),
            "dc_gain": gains, "out": args.out,
        }
        print(json.dumps(out, indent=2, allow_nan=True))
        return 0
    lines = [f"{model.name}: linear plant at s = {args.at:g} m, {basis.n} frame vectors "
             f"({basis.n_modes} modes{', %d static' % basis.n_static if basis.n_static else ''}), "
             f"{'planar' if args.planar else 'spatial'} swing, {'rigid' if args.rigid_cable else 'elastic'} cable",
             f"crane: m_T = {crane.m_T:g} kg, m_p = {crane.m_p:g} kg, l_p = {crane.l_p:g} m, k = {crane.k:g} N/m",
             f"trim force f_x0 = {op.trim_force:.6g} N (gravity along the deflected slope)",
             f"states {len(sys.state_labels)}, inputs {', '.join(sys.input_labels)}, "
             f"outputs {', '.join(sys.output_labels)}",
             "",
             f"{'pole [1/s]':>30}  {'wn [rad/s]':>11}  {'f [Hz]':>9}  {'zeta':>9}"]
    for p, w, z in zip(poles, wn, zeta):
        if p.imag < -1e-12 * max(w, 1.0):
            continue  # show each complex pair once
        lines.append(f"{p.real:>14.6g} {p.imag:+14.6g}j  {w:>11.5g}  {w / (2 * np.pi):>9.5g}  {z:>9.3g}")
    lines.append("")
    lines.append("DC gains:")
    for u, row in gains.items():
        lines.append("  " + u + " -> " + ", ".join(f"{y}: {g:.4g}" for y, g in row.items()))
    if args.out:
        lines.append(f"wrote {args.out}")
    print("\n".join(lines))
    return 0
