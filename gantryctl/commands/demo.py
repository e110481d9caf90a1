"""The main job on the shipped default model (the thesis frame): modal table."""

from __future__ import annotations

from ..fe.assemble import assemble, modal_analysis
from ..io import load_model
from .modal import modal_table

DEFAULT_MODEL = "thesis_frame"


def add_arguments(p):
    """Arguments of ``gantryctl demo``."""
    p.add_argument("--model", default=DEFAULT_MODEL, help="model to run (default: thesis_frame)")
    p.add_argument("--modes", type=int, default=10, help="number of modes (default 10)")


def run(args):
    """Run ``gantryctl demo``."""
    model = load_model(args.model)
    modes = modal_analysis(assemble(model.frame), args.modes)
    print(modal_table(model.name, modes))
    print("\nThesis Table 5.1 (first three): 6.56 Hz axial, 6.65 Hz lateral, 6.78 Hz vertical")
    return 0
