"""Trolley drives: what the controller's command becomes at the trolley.

The thesis drives the trolley by a force ``f_x`` [N]. Industrial trolley drives are
speed-controlled, so a controller may instead command an acceleration ``a_x`` [m/s^2] or
a velocity ``v_x`` [m/s]; the drive turns the command into the trolley acceleration with
its limits ``|x_T''| <= a_max`` and ``|x_T'| <= v_max`` and, for a velocity command, a
first-order speed loop of time constant ``tau``.

The drive law is written once (:func:`drive_law`) over an array module, so the same
expression runs inside the compiled CasADi steps of the rigid and reduced simulators and
in NumPy in the full-FE simulator. It is evaluated at the start of each integration step
from the trolley velocity there and held over the step.

The open-loop drives of load cases I and III are functions of time here too:
:class:`FixedTrolley` (case I), :class:`BangBang`, :class:`Harmonic`, :class:`SampledForce`
and :class:`Prescribed` (a trajectory); ``mode`` says whether they give the drive force
or the trolley acceleration. Piecewise-constant ones declare their ``switch_times``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .errors import GantryError, check_positive
from .params import Drive

__all__ = ["Drive", "drive_law", "drive_parameters", "symbolic_drive", "plant_mode", "FixedTrolley", "BangBang", "Harmonic", "SampledForce", "Prescribed"]


def plant_mode(drive: Drive):
    """The equations' input on ``x_T``: ``"force"`` for a force drive, else ``"acceleration"``.

    Parameters
    ----------
    drive : Drive
        The drive.

    Returns
    -------
    str
    """
    return "force" if drive.kind == "force" else "acceleration"


def drive_law(drive: Drive, command, v, h, *, fmin=np.fmin, fmax=np.fmax):
    """The plant input (``f_x`` [N] or ``a_x`` [m/s^2]) over one step of length ``h``.

    Parameters
    ----------
    drive : Drive
        Drive kind and limits.
    command : float or casadi.SX
        The controller's command (``f_x`` [N], ``a_x`` [m/s^2] or ``v_x`` [m/s]).
    v : float or casadi.SX
        Trolley velocity at the start of the step [m/s].
    h : float or casadi.SX
        Step length [s], > 0.
    fmin, fmax : callable, optional
        Element-wise min and max of the array module (``casadi.fmin``/``fmax`` inside
        CasADi).

    Returns
    -------
    float or casadi.SX
        The drive force [N] (force drive, clipped to ``f_max``) or the trolley
        acceleration [m/s^2] (clipped to ``a_max`` and to what keeps ``|v| <= v_max`` at
        the end of the step).
    """
    def clip(x, lim):
        return x if _is_inf(lim) else fmin(fmax(x, -lim), lim)

    if drive.kind == "force":
        return clip(command, drive.f_max)
    if drive.kind == "acceleration":
        a = command
    else:  # velocity: first-order speed loop; tau = 0 reaches the command within one step
        tau0 = isinstance(drive.tau, (int, float)) and drive.tau == 0.0
        a = (command - v) / (h if tau0 else fmax(drive.tau, h))
    a = clip(a, drive.a_max)
    if not _is_inf(drive.v_max):
        a = fmin(fmax(a, (-drive.v_max - v) / h), (drive.v_max - v) / h)
    return a


def _is_inf(lim):
    """True for a numeric infinite limit (a symbolic limit is finite by construction)."""
    return isinstance(lim, (int, float)) and math.isinf(lim)


def drive_parameters(drive: Drive):
    """The drive's finite limits, as the parameters of a compiled step.

    A compiled step takes these as inputs rather than constants, so one library serves
    every limit value (a sweep over ``a_max`` compiles nothing new); which limits are
    finite is structure and is in the names.

    Parameters
    ----------
    drive : Drive
        The drive.

    Returns
    -------
    names : tuple of str
        The finite limits, of ``("f_max", "a_max", "v_max", "tau")`` in that order
        (``tau`` when a velocity drive has a speed loop).
    values : numpy.ndarray
        Their values [N, m/s^2, m/s, s].
    """
    names = tuple(n for n in ("f_max", "a_max", "v_max") if not math.isinf(getattr(drive, n)))
    if drive.kind == "velocity" and drive.tau != 0.0:
        names += ("tau",)
    return names, np.array([getattr(drive, n) for n in names], dtype=float)


def symbolic_drive(drive: Drive, values):
    """A stand-in of ``drive`` for :func:`drive_law` whose finite limits are ``values``.

    Parameters
    ----------
    drive : Drive
        The drive (kind, and which limits are finite).
    values : casadi.SX or casadi.MX
        One entry per name of :func:`drive_parameters`, in its order.

    Returns
    -------
    types.SimpleNamespace
        ``kind``, ``f_max``, ``a_max``, ``v_max``, ``tau``.
    """
    names, _ = drive_parameters(drive)
    sym = SimpleNamespace(kind=drive.kind, f_max=math.inf, a_max=math.inf, v_max=math.inf, tau=0.0)
    for i, n in enumerate(names):
        setattr(sym, n, values[i])
    return sym


# ----------------------------------------------------------------------------------------
# open-loop drives of load cases I and III: what moves the trolley, as functions of time
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FixedTrolley:
    """The trolley held in place (case I): prescribed zero acceleration."""

    mode = "acceleration"

    def __call__(self, t):
        """Drive input at time ``t`` [s]: 0 m/s^2."""
        return 0.0

    def values(self, t):
        """The input at many times at once (``t`` an array [s]): zeros [m/s^2]."""
        return np.zeros(np.shape(t))

    def initial(self, x0):
        """Initial position [m] and speed [m/s]."""
        return x0, 0.0


@dataclass(frozen=True)
class BangBang:
    """Bang-bang drive force: +F over [0, t1), -F over [t1, 2 t1), then 0.

    Parameters
    ----------
    force : float
        Magnitude F [N].
    t1 : float
        Switching time [s]; the force ends at ``2 t1``.
    """

    force: float
    t1: float
    mode = "force"

    def __post_init__(self):
        check_positive("BangBang.force", self.force, unit="N")
        check_positive("BangBang.t1", self.t1, unit="s")

    @property
    def switch_times(self):
        """The switches ``t1, 2 t1`` [s]: the simulators split a step there (the new value
        applies from the switch on)."""
        return (self.t1, 2.0 * self.t1)

    @classmethod
    def for_distance(cls, distance, total_mass, duration):
        """The pulse that moves a rigid ``total_mass`` [kg] by ``distance`` [m] in ``duration`` [s].

        Parameters
        ----------
        distance : float
            Travel [m].
        total_mass : float
            Trolley plus payload [kg].
        duration : float
            Length of the whole pulse 2 t1 [s] (the thesis removes the force at 13 s).
        """
        d = check_positive("distance", distance, unit="m")
        T = check_positive("duration", duration, unit="s")
        return cls(force=check_positive("total_mass", total_mass, unit="kg") * 4.0 * d / T**2, t1=0.5 * T)

    def __call__(self, t):
        """Drive force at time ``t`` [s] in [N]."""
        if t < self.t1:
            return self.force
        if t < 2.0 * self.t1:
            return -self.force
        return 0.0

    def values(self, t):
        """The force at many times at once (``t`` an array [s]) [N]; equal to calling it at each."""
        t = np.asarray(t, float)
        return np.where(t < self.t1, self.force, np.where(t < 2.0 * self.t1, -self.force, 0.0))

    def initial(self, x0):
        """Initial position [m] and speed [m/s]."""
        return x0, 0.0


@dataclass(frozen=True)
class Harmonic:
    """Harmonic drive force ``F sin(omega t)`` for ``t < t_off``.

    Parameters
    ----------
    force : float
        Amplitude [N].
    omega : float
        Circular frequency [rad/s].
    t_off : float
        Time the force stops [s] (inf: never).
    """

    force: float
    omega: float
    t_off: float = math.inf
    mode = "force"

    def __post_init__(self):
        check_positive("Harmonic.force", self.force, unit="N")
        check_positive("Harmonic.omega", self.omega, unit="rad/s")

    @property
    def switch_times(self):
        """Where the force stops (a jump unless ``omega t_off`` is a multiple of pi) [s]."""
        return (self.t_off,) if math.isfinite(self.t_off) else ()

    def __call__(self, t):
        """Drive force at time ``t`` [s] in [N]."""
        return self.force * math.sin(self.omega * t) if t < self.t_off else 0.0

    def values(self, t):
        """The force at many times at once (``t`` an array [s]) [N]; equal to calling it at each
        (``math.sin`` per value: NumPy's vector sine may differ in the last bit)."""
        t = np.asarray(t, float)
        w, F, off = self.omega, self.force, self.t_off
        return np.array([F * math.sin(w * x) if x < off else 0.0 for x in t.ravel().tolist()]).reshape(t.shape)

    def initial(self, x0):
        """Initial position [m] and speed [m/s]."""
        return x0, 0.0


@dataclass(frozen=True)
class SampledForce:
    """Drive force sampled at times ``t``, linearly interpolated, 0 outside.

    Parameters
    ----------
    t : array_like
        Increasing sample times [s].
    f : array_like
        Forces [N].
    """

    t: tuple
    f: tuple
    mode = "force"

    def __post_init__(self):
        t, f = np.asarray(self.t, float), np.asarray(self.f, float)
        if t.ndim != 1 or t.shape != f.shape or t.size < 2 or np.any(np.diff(t) <= 0):
            raise GantryError("sampled force needs matching increasing times and values", field="drive.t",
                              value=(t.shape, f.shape), expected="1-D arrays of one length >= 2, t increasing")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
            raise GantryError("sampled force contains non-finite values", field="drive.f")
        object.__setattr__(self, "t", tuple(t))
        object.__setattr__(self, "f", tuple(f))

    def __call__(self, t):
        """Drive force at time ``t`` [s] in [N]."""
        return float(np.interp(t, self.t, self.f, left=0.0, right=0.0))

    def values(self, t):
        """The force at many times at once (``t`` an array [s]) [N]."""
        return np.interp(np.asarray(t, float), self.t, self.f, left=0.0, right=0.0)

    def initial(self, x0):
        """Initial position [m] and speed [m/s]."""
        return x0, 0.0


@dataclass(frozen=True)
class Prescribed:
    """A prescribed trolley trajectory (its acceleration drives the crane).

    Parameters
    ----------
    trajectory : object
        A :mod:`gantryctl.loads` trajectory (``position``, ``velocity``,
        ``acceleration`` of t) [m, m/s, m/s^2], or any object with ``x``, ``xdot``,
        ``xddot``.
    """

    trajectory: object
    mode = "acceleration"

    def _f(self, name, alt, t):
        tr = self.trajectory
        fn = getattr(tr, name, None) or getattr(tr, alt, None)
        if fn is None:
            raise GantryError("a prescribed trajectory needs position/velocity/acceleration(t)",
                              field="drive.trajectory", value=type(tr).__name__,
                              expected="a gantryctl.loads trajectory")
        return float(np.asarray(fn(t)).ravel()[0])

    def __call__(self, t):
        """Trolley acceleration at ``t`` [m/s^2]."""
        return self._f("acceleration", "xddot", t)

    def initial(self, x0=None):
        """Initial position [m] and speed [m/s] of the trajectory."""
        return self._f("position", "x", 0.0), self._f("velocity", "xdot", 0.0)
