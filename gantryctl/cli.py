"""Command-line interface: ``gantryctl modal | simulate | linearize | demo ...``.

Each subcommand lives in ``gantryctl/commands/<name>.py`` and exposes
``add_arguments(parser)`` and ``run(args) -> int``. Errors the user can fix
(:class:`~gantryctl.errors.GantryError`) print one line on stderr and exit with 2,
never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from .errors import GantryError

#: subcommand -> one-line help; modules are imported only when used
COMMANDS = {
    "modal": "natural frequencies and mode types of a frame model",
    "simulate": "run a load-case scenario (moving force / moving mass / crane)",
    "linearize": "linear state-space plant of the crane on the flexible frame at a trolley position",
    "design": "design a controller on its plant and validate it in closed loop (designs/*.toml)",
    "report": "build the HTML report from saved results",
    "sweep": "parameter sweep over a model, scenario or design (local processes or Dask)",
    "demo": "the main job on the shipped default model",
}


def _exists(name):
    """Whether ``gantryctl.commands.<name>`` is installed (found without importing it)."""
    return importlib.util.find_spec(f"gantryctl.commands.{name}") is not None


def _available():
    """Installed subcommands, imported: ``{name: (module, one-line help)}``."""
    return {name: (importlib.import_module(f"gantryctl.commands.{name}"), help_)
            for name, help_ in COMMANDS.items() if _exists(name)}


def _command_in(argv):
    """The subcommand named on the command line (the first word that is one), or None."""
    for a in argv:
        if a in ("-h", "--help"):
            return None
        if not a.startswith("-"):
            return a if a in COMMANDS else None
    return None


def build_parser(only=...):
    """The argparse parser with all available subcommands.

    Parameters
    ----------
    only : str or None, optional
        Import and fully define only this subcommand; the others are listed with their
        one-line help from :data:`COMMANDS` but not imported (``None``: none is imported,
        enough for ``gantryctl --help``). By default every subcommand is imported.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = argparse.ArgumentParser(prog="gantryctl", description="Flexible gantry crane modelling and control.",
                                epilog="Exit codes: 0 success, 2 bad input (one line on stderr), 1 internal error, "
                                       "130 Ctrl-C, 143 SIGTERM, 141 closed output pipe.")
    # handled (and removed from the arguments) by errors.guarded_main; listed for --help
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = p.add_subparsers(dest="command", required=True)
    for name, help_ in COMMANDS.items():
        if only is not ... and name != only:
            if _exists(name):
                sub.add_parser(name, help=help_, description=help_)
            continue
        try:
            mod = importlib.import_module(f"gantryctl.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"gantryctl.commands.{name}":
                raise
            continue
        sp = sub.add_parser(name, help=help_, description=(mod.__doc__ or help_).strip().splitlines()[0])
        mod.add_arguments(sp)
        sp.set_defaults(_run=mod.run)
    return p


def _parse(argv):
    """Parse ``argv``, importing only the subcommand it names."""
    return build_parser(only=_command_in(argv)).parse_args(argv)


def main(argv=None):
    """Entry point of the ``gantryctl`` console script.

    Exit codes (:func:`gantryctl.errors.guarded_main`): 0 success, 2 a
    :class:`~gantryctl.errors.GantryError` (one line on stderr; ``--debug`` anywhere on
    the command line adds the traceback), 1 an internal error, 130 Ctrl-C, 141 a closed
    output pipe, 143 SIGTERM.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
    """
    from .errors import guarded_main

    # small dense factorizations are far slower with several BLAS threads on 2 cores
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return guarded_main(_parse, lambda args: args._run(args), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
