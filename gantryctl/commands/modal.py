"""Natural frequencies, mode types and effective-mass shares of a frame model."""

from __future__ import annotations

import json

from ..errors import GantryError
from ..fe.assemble import assemble, modal_analysis
from ..io import load_model


def add_arguments(p):
    """Arguments of ``gantryctl modal``."""
    p.add_argument("model", help="model file (.toml) or shipped model name, e.g. thesis_frame")
    p.add_argument("--modes", type=int, default=10, help="number of modes (default 10)")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def modal_table(model_name, modes):
    """Text table of a :class:`~gantryctl.fe.assemble.Modes` result."""
    lines = [f"{model_name}: {len(modes.omega)} modes",
             f"{'mode':>4}  {'f [Hz]':>10}  {'type':<9}  {'m_eff x':>7}  {'m_eff y':>7}  {'m_eff z':>7}"]
    for i, (f, t) in enumerate(zip(modes.frequencies_hz, modes.types)):
        sx, sy, sz = modes.mass_shares[i]
        lines.append(f"{i + 1:>4}  {f:>10.4f}  {t:<9}  {sx:>7.1%}  {sy:>7.1%}  {sz:>7.1%}")
    return "\n".join(lines)


def run(args):
    """Run ``gantryctl modal``."""
    model = load_model(args.model)
    try:
        fem = assemble(model.frame)
        modes = modal_analysis(fem, args.modes)
    except GantryError as exc:
        raise exc.with_source(model.source) from None
    if args.json:
        out = {"model": model.name, "source": model.source, "n_dofs": fem.n_dofs, "n_free": fem.n_free,
               **modes.to_dict()}
        print(json.dumps(out, indent=2))
    else:
        print(modal_table(model.name, modes))
    return 0
