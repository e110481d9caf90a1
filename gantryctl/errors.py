"""Errors raised by gantryctl.

Every error names what is wrong (the field), the value found and what was expected,
so a user can fix a model file or a call without reading a traceback.
"""

from __future__ import annotations


class GantryError(ValueError):
    """Bad input or a numerical problem detected by gantryctl.

    Parameters
    ----------
    message : str
        Human-readable description.
    field : str, optional
        Dotted name of the offending field (``"sections.leg.A"``).
    value : object, optional
        The value that was found.
    expected : str, optional
        What was expected (a range, a type, a set of names).
    source : str, optional
        File the field came from, if any.
    """

    def __init__(self, message, *, field=None, value=None, expected=None, source=None):
        self.message = message
        self.field = field
        self.value = value
        self.expected = expected
        self.source = source
        parts = []
        if source:
            parts.append(f"{source}:")
        if field:
            parts.append(f"{field}:")
        parts.append(message)
        if value is not None:
            parts.append(f"(got {value!r}")
            parts[-1] += f"; expected {expected})" if expected else ")"
        elif expected:
            parts.append(f"(expected {expected})")
        super().__init__(" ".join(parts))

    def with_source(self, source):
        """Return the same error, now naming the file it came from."""
        if self.source:
            return self
        new = type(self).__new__(type(self))
        ValueError.__init__(new, f"{source}: {self}")
        new.field, new.value, new.expected, new.source = self.field, self.value, self.expected, source
        new.message = getattr(self, "message", str(self))
        return new


class SingularFrameError(GantryError):
    """The frame's stiffness matrix is singular (a mechanism or missing supports)."""


class SimulationError(GantryError):
    """A time integration produced a non-finite or non-physical state."""


def _real(name, value, expected):
    """``value`` as a float if it is one real scalar (possibly NaN or inf), else GantryError.

    ``float()`` alone would accept ``"1.5"``, ``True`` and one-entry arrays, and drop the
    imaginary part of a numpy complex: a wrong type in a call or a file is refused here
    instead of being silently converted.
    """
    kind = type(value).__name__
    if (isinstance(value, (str, bytes, bytearray, bool, complex, list, tuple, dict, set, frozenset))
            or kind.startswith(("bool", "complex")) or getattr(value, "ndim", 0) != 0):
        raise GantryError("must be a number", field=name, value=value, expected=expected)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field=name, value=value, expected=expected) from None


def _expected(op, unit):
    """The expected range of a message: ``"> 0 m"`` for ``op=">"``, ``"a finite number [m]"`` for none."""
    return f"{op} 0 {unit}".strip() if op else (f"a finite number [{unit}]" if unit else "a finite number")


def _check_number(name, value, *, unit, strict):
    import math

    op = ">" if strict else ">="
    v = _real(name, value, _expected(op, unit))
    if not math.isfinite(v) or (v <= 0.0 if strict else v < 0.0):
        raise GantryError(f"must be finite and {op} 0", field=name, value=value, expected=_expected(op, unit))
    return v


def check_finite(name, value, *, unit=""):
    """Raise GantryError unless ``value`` is a finite real number; return it as float.

    A real number is an ``int``, a ``float``, a numpy real scalar or 0-d array, or any
    object with ``__float__`` that is not a string, a bool, a complex number or a
    sequence (a one-entry list or array is refused too: it is a shape error in the
    caller).

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : object
        Value to check.
    unit : str, optional
        Unit shown in the expected range (``"m"`` gives ``a finite number [m]``).

    Returns
    -------
    float

    Raises
    ------
    GantryError
        ``must be a number`` (wrong type) or ``must be finite`` (NaN, +-inf), naming
        the field, the value and the expected range.
    """
    import math

    v = _real(name, value, _expected(None, unit))
    if not math.isfinite(v):
        raise GantryError("must be finite", field=name, value=value, expected=_expected(None, unit))
    return v


def check_positive(name, value, *, unit=""):
    """Raise GantryError unless ``value`` is a finite real number > 0; return it as float.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : object
        Value to check (the types :func:`check_finite` accepts).
    unit : str, optional
        Unit shown in the expected range.
    """
    return _check_number(name, value, unit=unit, strict=True)


def check_nonnegative(name, value, *, unit=""):
    """Raise GantryError unless ``value`` is a finite real number >= 0; return it as float.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : object
        Value to check (the types :func:`check_finite` accepts).
    unit : str, optional
        Unit shown in the expected range.
    """
    return _check_number(name, value, unit=unit, strict=False)


def check_all_finite(name, value):
    """Raise GantryError unless every entry of ``value`` is finite; return it as an array.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : array_like
        Numbers to check.
    """
    import numpy as np

    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        raise GantryError("contains non-finite values", field=name, value=arr.ravel()[~np.isfinite(arr.ravel())][:3].tolist(),
                          expected=f"finite numbers (first bad index {bad[0].tolist()})")
    return arr


# ----------------------------------------------------------------------------------------
# the command line's handling of errors and signals
# ----------------------------------------------------------------------------------------
class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: raised by the handler :func:`guarded_main` installs, so a run ends
    the way Ctrl-C ends it (atomic writes remove their temporary files, ``finally`` blocks
    close progress bars) and the command exits with 143."""


#: Exit codes of the ``gantryctl`` command.
EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_SIGINT, EXIT_PIPE, EXIT_SIGTERM = 0, 1, 2, 130, 141, 143


def _on_sigterm(signum, frame):
    raise Terminated()


def _quiet_stdout():
    """Point stdout at /dev/null after a closed pipe, so the interpreter's final flush is silent."""
    import os
    import sys

    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):  # not a real file (captured output): nothing to silence
        pass
    except Exception:  # io.UnsupportedOperation from a replaced stream
        pass


def guarded_main(parse, run, argv=None):
    """Parse and run one command, mapping every outcome to an exit code and one line on stderr.

    ``--debug`` anywhere on the command line is removed before parsing and makes the
    error paths print the traceback too. SIGTERM is turned into :class:`Terminated`
    while the command runs (the previous handler is restored after it).

    ============  =============================================================
    exit code     meaning
    ============  =============================================================
    0             success (or what the command returned)
    1             internal error (a bug: rerun with ``--debug`` and report it)
    2             bad input, an output that cannot be written, a numerical problem
                  gantryctl detected (:class:`GantryError`), an OS error
    130           interrupted by Ctrl-C (SIGINT)
    141           the reader of stdout went away (a closed pipe: ``| head``)
    143           terminated by SIGTERM
    ============  =============================================================

    Parameters
    ----------
    parse : callable
        ``parse(argv) -> args`` (argparse ``parse_args``; ``args.command`` names the
        subcommand in messages).
    run : callable
        ``run(args) -> int or None``.
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code.
    """
    import signal
    import sys
    import threading
    import traceback

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    prog = "gantryctl"
    installed, old = False, None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, _on_sigterm)
        installed = True

    def say(text):
        try:
            print(f"{prog}: {text}", file=sys.stderr)
        except (OSError, ValueError):  # stderr closed too: nothing more to say
            pass

    try:
        args = parse(argv)
        prog = f"gantryctl {getattr(args, 'command', '') or ''}".strip()
        return int(run(args) or 0)
    except GantryError as exc:
        if debug:
            traceback.print_exc()
        say(f"error: {exc}")
        return EXIT_USAGE
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_PIPE
    except Terminated:
        if debug:
            traceback.print_exc()
        say("terminated (SIGTERM); results not yet written were discarded, earlier files are intact")
        return EXIT_SIGTERM
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        say("interrupted (Ctrl-C); results not yet written were discarded, earlier files are intact")
        return EXIT_SIGINT
    except MemoryError as exc:
        if debug:
            traceback.print_exc()
        say(f"error: out of memory ({exc or 'MemoryError'}): a shorter run, a larger time step or fewer "
            "elements")
        return EXIT_USAGE
    except OSError as exc:
        if debug:
            traceback.print_exc()
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        say(f"error: cannot access{where}: {exc.strerror or exc}")
        return EXIT_USAGE
    except Exception as exc:  # a bug: one line by default, the traceback with --debug
        if debug:
            traceback.print_exc()
        say(f"internal error: {type(exc).__name__}: {exc} (a bug in gantryctl; rerun with --debug for the "
            "traceback and report it)")
        return EXIT_INTERNAL
    finally:
        if installed:
            signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)
