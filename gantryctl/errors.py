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
        return new


class SingularFrameError(GantryError):
    """The frame's stiffness matrix is singular (a mechanism or missing supports)."""


class SimulationError(GantryError):
    """A time integration produced a non-finite or non-physical state."""


def _check_number(name, value, *, unit, strict):
    import math

    op = ">" if strict else ">="
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field=name, value=value, expected=f"{op} 0 {unit}".strip()) from None
    if not math.isfinite(v) or (v <= 0.0 if strict else v < 0.0):
        raise GantryError(f"must be finite and {op} 0", field=name, value=value, expected=f"{op} 0 {unit}".strip())
    return v


def check_positive(name, value, *, unit=""):
    """Raise GantryError unless ``value`` is a finite number > 0; return it as float.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : object
        Value to check.
    unit : str, optional
        Unit shown in the expected range.
    """
    return _check_number(name, value, unit=unit, strict=True)


def check_nonnegative(name, value, *, unit=""):
    """Raise GantryError unless ``value`` is a finite number >= 0; return it as float.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : object
        Value to check.
    unit : str, optional
        Unit shown in the expected range.
    """
    return _check_number(name, value, unit=unit, strict=False)


def check_finite(name, value):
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
