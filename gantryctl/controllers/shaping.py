"""Input shapers: ZV, ZVD, ZVDD, EI and multi-mode shapers, designed from the linear plant.

An input shaper is a sequence of impulses ``(t_i, A_i)`` with ``sum A_i = 1``. Convolving a
reference command ``u(t)`` (a drive force [N], a trolley acceleration [m/s^2] or velocity
[m/s]) with it gives the shaped command

    u_s(t) = sum_i A_i u(t - t_i),

which moves a linear mode of natural frequency ``omega`` [rad/s] and damping ratio
``zeta`` as the reference does, but leaves the residual vibration (Singer & Seering 1990)

    V(omega, zeta) = exp(-zeta omega t_N) sqrt(C^2 + S^2),
    C = sum_i A_i exp(zeta omega t_i) cos(omega_d t_i),
    S = sum_i A_i exp(zeta omega t_i) sin(omega_d t_i),   omega_d = omega sqrt(1 - zeta^2),

relative to a single unit impulse (``V`` is returned in percent). The ZV family (thesis
Sec. 2.5.1, Eqs. 22-23 for ZVDD) puts ``n + 1`` impulses at multiples of the half damped
period ``pi / omega_d`` with binomial amplitudes ``C(n, j) K^j / (1 + K)^n``,
``K = exp(-zeta pi / sqrt(1 - zeta^2))``: ZV (``n = 1``), ZVD (2), ZVDD (3, thesis Table 6.1).
EI (extra-insensitive, Singhose) allows ``V = vtol`` at the design frequency and is
solved exactly here (see :func:`ei`).

Shaping is exact for impulse times off any simulation grid: a piecewise-constant reference
(:class:`PiecewiseConstant`, e.g. :func:`step` or :func:`bang_bang`) shapes into a
piecewise-constant staircase with its breakpoints in ``switch_times`` [s], so a simulator
can split its steps there; any other callable reference shapes into a :class:`ShapedCommand`.

Design from the plant, not from typed-in numbers: :func:`design_from_plant` reads the
frequency and damping of a chosen oscillatory pole pair of a ``control.StateSpace``
(``gantryctl.linearize.linear_plant`` / ``linearize``), :func:`design_from_family` does
the same over a :class:`~gantryctl.linearize.PlantFamily` along the travel (mean or robust
choice). ``docs/control_shaping.md`` explains the thesis' design frequency and Table 6.1.
"""

from __future__ import annotations

import dataclasses
import math
from math import comb

import numpy as np

from ..errors import GantryError

__all__ = [
    "Shaper",
    "PiecewiseConstant",
    "ShapedCommand",
    "OscillatoryMode",
    "zv",
    "zvd",
    "zvdd",
    "ei",
    "design_shaper",
    "multi_mode",
    "step",
    "bang_bang",
    "oscillatory_modes",
    "select_mode",
    "design_from_plant",
    "family_modes",
    "design_from_family",
    "swing_frequency",
    "thesis_zvdd",
    "implied_design",
    "implied_mass_ratio",
    "SHAPER_KINDS",
    "THESIS_TABLE_6_1",
]

#: Shaper kinds known to :func:`design_shaper` and the ZV-family order ``n`` (None: EI).
SHAPER_KINDS = {"zv": 1, "zvd": 2, "zvdd": 3, "ei": None}

#: Thesis Table 6.1 as printed: impulse times [s] and amplitudes [-].
THESIS_TABLE_6_1 = {"times": (0.0, 0.5791, 1.1582, 1.7373), "amplitudes": (0.1250, 0.3750, 0.3750, 0.1250)}

# impulse times closer than this are merged [s]
_MERGE_TOL = 1e-12


# ----------------------------------------------------------------------------------------
# checks
# ----------------------------------------------------------------------------------------
def _check_frequency(f_hz, field="f_hz"):
    try:
        f = float(f_hz)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field=field, value=f_hz, expected="a frequency > 0 Hz") from None
    if not math.isfinite(f) or f <= 0.0:
        raise GantryError("the design frequency must be finite and positive", field=field, value=f_hz,
                          expected="a frequency > 0 Hz")
    return f


def _check_zeta(zeta, field="zeta"):
    try:
        z = float(zeta)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field=field, value=zeta, expected="0 <= zeta < 1") from None
    if not math.isfinite(z) or not 0.0 <= z < 1.0:
        raise GantryError("the damping ratio must be in [0, 1) (an underdamped or undamped mode)", field=field,
                          value=zeta, expected="0 <= zeta < 1")
    return z


def _check_vtol(vtol):
    try:
        v = float(vtol)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field="vtol", value=vtol, expected="0 < vtol < 1 (0.05 = 5 %)") from None
    if not math.isfinite(v) or not 0.0 < v < 1.0:
        raise GantryError("the tolerable vibration is a fraction of the unshaped one", field="vtol", value=vtol,
                          expected="0 < vtol < 1 (0.05 = 5 %)")
    return v


def _as_float_array(name, value, ndim=1):
    try:
        arr = np.array(value, dtype=float, ndmin=ndim)
    except (TypeError, ValueError):
        raise GantryError("must be numbers", field=name, value=value, expected="an array of floats") from None
    if not np.all(np.isfinite(arr)):
        raise GantryError("contains non-finite values", field=name, value=arr.ravel()[:5].tolist(),
                          expected="finite numbers")
    return arr


# ----------------------------------------------------------------------------------------
# the shaper
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Shaper:
    """A sequence of impulses ``(t_i, A_i)`` convolved with a reference command.

    Build one with :func:`zv`, :func:`zvd`, :func:`zvdd`, :func:`ei`, :func:`design_shaper`,
    :func:`multi_mode`, :func:`design_from_plant` or :func:`thesis_zvdd`.

    Parameters
    ----------
    times : array_like
        Impulse times [s], ascending, the first 0.
    amplitudes : array_like
        Impulse amplitudes [-], summing to 1 (unit static gain: the shaped command reaches
        the reference's final value).
    frequency : float
        Design (natural, undamped) frequency of the first mode [Hz], > 0.
    damping : float
        Design damping ratio of the first mode [-], ``0 <= damping < 1``.
    name : str, optional
        Label (``"zvdd"``, ``"zvdd*zv"`` for a convolution).
    modes : tuple of (float, float), optional
        All design modes ``(f [Hz], zeta)`` (a multi-mode shaper has several); default
        ``((frequency, damping),)``.

    Raises
    ------
    GantryError
        For unsorted or negative times, a first time other than 0, mismatched lengths,
        amplitudes not summing to 1, or a bad frequency or damping.
    """

    times: np.ndarray
    amplitudes: np.ndarray
    frequency: float
    damping: float
    name: str = "shaper"
    modes: tuple = ()

    def __post_init__(self):
        t = _as_float_array("times", self.times)
        a = _as_float_array("amplitudes", self.amplitudes)
        if t.ndim != 1 or t.size == 0:
            raise GantryError("need a 1-D array of impulse times", field="times", value=t.shape, expected="(n,), n >= 1")
        if a.shape != t.shape:
            raise GantryError("one amplitude per impulse time", field="amplitudes", value=a.size,
                              expected=f"{t.size} amplitudes")
        if abs(t[0]) > _MERGE_TOL:
            raise GantryError("the first impulse is at t = 0 (shift the command instead)", field="times",
                              value=float(t[0]), expected="times[0] = 0 s")
        if np.any(np.diff(t) < 0.0):
            raise GantryError("impulse times must be ascending", field="times", value=t.tolist(),
                              expected="ascending times [s]")
        if abs(a.sum() - 1.0) > 1e-9:
            raise GantryError("the amplitudes must sum to 1 (unit static gain)", field="amplitudes",
                              value=float(a.sum()), expected="sum = 1 (within 1e-9)")
        t[0] = 0.0
        f = _check_frequency(self.frequency, "frequency")
        z = _check_zeta(self.damping, "damping")
        modes = tuple(self.modes) if self.modes else ((f, z),)
        modes = tuple((_check_frequency(m[0], "modes.f_hz"), _check_zeta(m[1], "modes.zeta")) for m in modes)
        for arr in (t, a):
            arr.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "frequency", f)
        object.__setattr__(self, "damping", z)
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "name", str(self.name))

    def __len__(self):
        return self.times.size

    def __repr__(self):
        imp = ", ".join(f"({t:.6g} s, {a:.6g})" for t, a in zip(self.times, self.amplitudes))
        return f"Shaper({self.name!r}, f={self.frequency:.6g} Hz, zeta={self.damping:.4g}, [{imp}])"

    @property
    def duration(self):
        """Time of the last impulse [s]: the delay the shaper adds to the command."""
        return float(self.times[-1])

    def convolve(self, other):
        """The convolution of two shapers (a multi-mode shaper).

        Impulse ``(t_i + t_j, A_i A_j)`` for every pair; coincident times are merged. The
        result cancels the design modes of both.

        Parameters
        ----------
        other : Shaper
            The second shaper.

        Returns
        -------
        Shaper
            Design frequency and damping of ``self`` first; ``modes`` of both.
        """
        if not isinstance(other, Shaper):
            raise GantryError("can only convolve with another Shaper", field="other", value=type(other).__name__,
                              expected="Shaper")
        t = (self.times[:, None] + other.times[None, :]).ravel()
        a = (self.amplitudes[:, None] * other.amplitudes[None, :]).ravel()
        t, a = _merge(t, a)
        return Shaper(t, a, self.frequency, self.damping, f"{self.name}*{other.name}", self.modes + other.modes)

    def residual_vibration(self, f_hz, zeta=None):
        """Percentage residual vibration ``V(omega, zeta)`` of a mode (Singer & Seering).

        ``100 exp(-zeta omega t_N) sqrt(C^2 + S^2)``: the vibration amplitude the shaped
        command leaves in a mode of natural frequency ``f_hz`` and damping ``zeta``
        after the last impulse ``t_N``, relative to the amplitude a single unit impulse (or
        step) applied at ``t_N`` leaves. 100 for a single impulse; 0 at a ZV-family design
        point.

        Parameters
        ----------
        f_hz : float or array_like
            Natural (undamped) frequencies of the mode [Hz], >= 0; vectorised.
        zeta : float or array_like, optional
            Damping ratio(s) of the mode, ``0 <= zeta < 1``, broadcast against ``f_hz``;
            default the design damping.

        Returns
        -------
        float or numpy.ndarray
            ``V`` [%], the broadcast shape of the inputs (a float for scalars).
        """
        f = _as_float_array("f_hz", f_hz, ndim=0)
        if np.any(f < 0.0):
            raise GantryError("frequencies must be >= 0", field="f_hz", value=float(f.min()), expected=">= 0 Hz")
        z = np.asarray(self.damping if zeta is None else zeta, dtype=float)
        if not np.all(np.isfinite(z)) or np.any(z < 0.0) or np.any(z >= 1.0):
            raise GantryError("damping ratio out of range", field="zeta", value=np.ravel(z)[:5].tolist(),
                              expected="0 <= zeta < 1")
        f, z = np.broadcast_arrays(f, z)
        w = 2.0 * np.pi * f[..., None]
        zz = z[..., None]
        wd = w * np.sqrt(1.0 - zz * zz)
        ti, ai = self.times, self.amplitudes
        decay = np.exp(-zz * w * (ti[-1] - ti))  # exp(-zeta w t_N) exp(zeta w t_i), kept <= 1
        C = np.sum(ai * decay * np.cos(wd * ti), axis=-1)
        S = np.sum(ai * decay * np.sin(wd * ti), axis=-1)
        V = 100.0 * np.hypot(C, S)
        return float(V) if V.ndim == 0 else V

    def sensitivity(self, f_grid, zeta=None):
        """The sensitivity curve: ``V`` [%] over a frequency grid.

        Parameters
        ----------
        f_grid : array_like
            Frequencies [Hz], >= 0.
        zeta : float, optional
            Damping ratio of the mode; default the design damping.

        Returns
        -------
        numpy.ndarray
            ``V`` [%] at each frequency, the shape of ``f_grid``.
        """
        return np.asarray(self.residual_vibration(np.asarray(f_grid, dtype=float), zeta))

    def insensitivity(self, vtol=0.05, zeta=None, mode=0):
        """The frequency band around a design mode where ``V <= 100 vtol``.

        Parameters
        ----------
        vtol : float, optional
            Tolerable vibration as a fraction, ``0 < vtol < 1`` (0.05 = 5 %).
        zeta : float, optional
            Damping ratio of the mode; default that design mode's damping.
        mode : int, optional
            Which design mode (index into :attr:`modes`).

        Returns
        -------
        tuple of float
            ``(f_lo, f_hi)`` [Hz]; ``(f_hi - f_lo) / f_design`` is the usual normalised
            insensitivity (about 0.064 for ZV, 0.29 for ZVD, 0.40 for EI at 5 %).

        Raises
        ------
        GantryError
            If ``V`` exceeds ``vtol`` at the design frequency itself, or the band is not
            closed below twice the design frequency.
        """
        from scipy.optimize import brentq

        vtol = _check_vtol(vtol)
        if not 0 <= int(mode) < len(self.modes):
            raise GantryError("no such design mode", field="mode", value=mode, expected=f"0..{len(self.modes) - 1}")
        f0, z0 = self.modes[int(mode)]
        z = z0 if zeta is None else _check_zeta(zeta)
        g = lambda f: self.residual_vibration(f, z) - 100.0 * vtol  # noqa: E731
        if g(f0) > 1e-9:
            raise GantryError("the residual vibration at the design frequency exceeds the tolerance", field="vtol",
                              value=vtol, expected=f">= {self.residual_vibration(f0, z) / 100:.3g}")
        grid = f0 * np.linspace(1.0, 0.0, 2001)
        lo = _first_crossing(g, grid, brentq)
        grid = f0 * np.linspace(1.0, 2.0, 2001)
        hi = _first_crossing(g, grid, brentq)
        if hi is None:
            raise GantryError("the band where V <= vtol does not close below 2 f_design", field="vtol", value=vtol,
                              expected="a smaller tolerance")
        return (0.0 if lo is None else lo, hi)

    def shape(self, reference, *, rest=0.0, hold="zoh"):
        """Shape a reference command: ``u_s(t) = sum_i A_i u(t - t_i)``, exactly.

        Parameters
        ----------
        reference : PiecewiseConstant or callable or (array_like, array_like)
            The reference (force [N], acceleration [m/s^2] or velocity [m/s]): a
            :class:`PiecewiseConstant` (:func:`step`, :func:`bang_bang`), a callable of
            time ``u(t)`` [s] (vectorised or not; if it has a ``switch_times`` attribute
            those breakpoints are carried over), or samples ``(t_k, u_k)``.
        rest : float, optional
            Value of the reference before ``t = 0`` (and before the first sample), the
            value the shaped command starts from. A :class:`PiecewiseConstant` carries
            its own and ignores this.
        hold : {"zoh", "linear"}, optional
            How samples ``(t_k, u_k)`` are read: held until the next sample (the result is
            again piecewise constant), or interpolated linearly (held after the last).

        Returns
        -------
        PiecewiseConstant or ShapedCommand
            A callable of ``t`` [s] (vectorised) with ``switch_times`` [s]: for a
            piecewise-constant reference the shaped staircase, whose breakpoints are the
            reference's breakpoints shifted by every ``t_i`` (for a step: the ``t_i``).
        """
        if isinstance(reference, PiecewiseConstant):
            return _shape_piecewise_constant(self, reference)
        if isinstance(reference, tuple) and len(reference) == 2 and not callable(reference[0]):
            tk = _as_float_array("reference.t", reference[0])
            uk = _as_float_array("reference.u", reference[1])
            if tk.ndim != 1 or uk.shape != tk.shape or tk.size == 0:
                raise GantryError("samples must be two 1-D arrays of the same length", field="reference",
                                  value=(tk.shape, uk.shape), expected="(t_k, u_k) with t_k ascending")
            if np.any(np.diff(tk) <= 0):
                raise GantryError("sample times must be strictly ascending", field="reference.t",
                                  value=tk[:5].tolist(), expected="strictly ascending times [s]")
            if hold == "zoh":
                return _shape_piecewise_constant(self, PiecewiseConstant(tk, uk, rest=rest))
            if hold == "linear":
                return ShapedCommand(self, _LinearSamples(tk, uk, float(rest)), rest=rest)
            raise GantryError("unknown sample hold", field="hold", value=hold, expected="'zoh' or 'linear'")
        if callable(reference):
            return ShapedCommand(self, reference, rest=rest)
        raise GantryError("cannot shape this reference", field="reference", value=type(reference).__name__,
                          expected="a PiecewiseConstant, a callable u(t) or samples (t_k, u_k)")


def _merge(t, a):
    order = np.argsort(t, kind="stable")
    t, a = t[order], a[order]
    keep_t, keep_a = [t[0]], [a[0]]
    for ti, ai in zip(t[1:], a[1:]):
        if ti - keep_t[-1] <= _MERGE_TOL:
            keep_a[-1] += ai
        else:
            keep_t.append(ti)
            keep_a.append(ai)
    return np.array(keep_t), np.array(keep_a)


def _first_crossing(g, grid, brentq):
    vals = np.array(g(grid), dtype=float)  # g is vectorised
    vals[0] = min(vals[0], 0.0)  # the design point (EI: V = vtol there exactly)
    idx = np.nonzero(vals > 0)[0]
    if idx.size == 0:
        return None
    j = idx[0]
    return float(brentq(g, min(grid[j - 1], grid[j]), max(grid[j - 1], grid[j]), xtol=1e-14 * grid[0], rtol=1e-14))


# ----------------------------------------------------------------------------------------
# references and shaped commands
# ----------------------------------------------------------------------------------------
class _Switching:
    """``switches_in`` for inputs that declare ``switch_times`` (piecewise-constant parts)."""

    def switches_in(self, t0, t1):
        """Switch times strictly inside ``(t0, t1)`` [s], for a simulator that splits a step.

        Parameters
        ----------
        t0, t1 : float
            Interval ends [s].

        Returns
        -------
        numpy.ndarray
        """
        s = np.asarray(self.switch_times, dtype=float)
        return s[(s > t0) & (s < t1)]


@dataclasses.dataclass(frozen=True, eq=False)
class PiecewiseConstant(_Switching):
    """A right-continuous piecewise-constant signal of time.

    ``u(t) = rest`` for ``t < breaks[0]``, ``values[k]`` for
    ``breaks[k] <= t < breaks[k + 1]``, ``values[-1]`` after the last break.

    Parameters
    ----------
    breaks : array_like
        Breakpoints [s], strictly ascending.
    values : array_like
        Value on each interval (the unit of the command: [N], [m/s^2] or [m/s]).
    rest : float, optional
        Value before the first breakpoint.
    """

    breaks: np.ndarray
    values: np.ndarray
    rest: float = 0.0

    def __post_init__(self):
        b = _as_float_array("breaks", self.breaks)
        v = _as_float_array("values", self.values)
        if b.ndim != 1 or v.shape != b.shape or b.size == 0:
            raise GantryError("one value per breakpoint", field="values", value=(b.shape, v.shape),
                              expected="two 1-D arrays of the same length >= 1")
        if np.any(np.diff(b) <= 0):
            raise GantryError("breakpoints must be strictly ascending", field="breaks", value=b[:6].tolist(),
                              expected="strictly ascending times [s]")
        r = float(self.rest)
        if not math.isfinite(r):
            raise GantryError("must be finite", field="rest", value=self.rest, expected="a finite number")
        for arr in (b, v):
            arr.setflags(write=False)
        object.__setattr__(self, "breaks", b)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "rest", r)

    @property
    def switch_times(self):
        """Times where the signal jumps [s] (the breakpoints)."""
        return self.breaks

    def __call__(self, t):
        """The value at time(s) ``t`` [s] (right-continuous; vectorised)."""
        t = np.asarray(t, dtype=float)
        k = np.searchsorted(self.breaks, t, side="right") - 1
        out = np.where(k >= 0, self.values[np.clip(k, 0, None)], self.rest)
        return float(out) if out.ndim == 0 else out

    def value_after(self, t):
        """The value held on ``[t, next switch)`` (robust at a switch time itself).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
        """
        return self(t)


class _LinearSamples:
    """Linear interpolation of samples, ``rest`` before the first, held after the last."""

    def __init__(self, tk, uk, rest):
        self.tk, self.uk, self.rest = tk, uk, rest
        self.switch_times = tk

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return np.where(t < self.tk[0], self.rest, np.interp(t, self.tk, self.uk))


@dataclasses.dataclass(frozen=True, eq=False)
class ShapedCommand(_Switching):
    """A shaped command ``u_s(t) = sum_i A_i u(t - t_i)`` of an arbitrary reference.

    Returned by :meth:`Shaper.shape` for a callable reference. Before its start
    (``t - t_i < 0``) the reference is taken as ``rest``.

    Parameters
    ----------
    shaper : Shaper
        The shaper.
    reference : callable
        ``u(t)`` [s] -> the command; called with arrays when it accepts them.
    rest : float, optional
        Value of the reference for negative time.
    """

    shaper: Shaper
    reference: object
    rest: float = 0.0

    def __post_init__(self):
        if not callable(self.reference):
            raise GantryError("the reference must be a callable of time", field="reference",
                              value=type(self.reference).__name__, expected="u(t)")
        object.__setattr__(self, "rest", float(self.rest))
        own = getattr(self.reference, "switch_times", None)
        own = np.zeros(0) if own is None else np.asarray(own, dtype=float).ravel()
        sw = (self.shaper.times[:, None] + np.r_[0.0, own][None, :]).ravel()
        sw = np.unique(sw)
        sw.setflags(write=False)
        object.__setattr__(self, "_switch", sw)

    @property
    def switch_times(self):
        """Times where the shaped command may jump or kink [s]: the impulse times, plus the
        reference's own ``switch_times`` shifted by every impulse time."""
        return self._switch

    def _ref(self, tau):
        try:
            out = np.asarray(self.reference(tau), dtype=float)
            if out.shape == tau.shape:
                return out
        except (TypeError, ValueError):
            pass
        return np.array([float(self.reference(x)) for x in tau.ravel()]).reshape(tau.shape)

    def __call__(self, t):
        """The shaped command at time(s) ``t`` [s] (vectorised)."""
        t = np.asarray(t, dtype=float)
        tau = t[..., None] - self.shaper.times
        on = tau >= 0.0
        vals = np.where(on, self._ref(np.where(on, tau, 0.0)), self.rest)
        out = vals @ self.shaper.amplitudes
        return float(out) if out.ndim == 0 else out


def _shape_piecewise_constant(shaper, ref):
    b = (shaper.times[:, None] + ref.breaks[None, :]).ravel()
    b = np.unique(b)
    # merge breakpoints closer than the merge tolerance (round-off of t_i + b_k)
    keep = np.r_[True, np.diff(b) > _MERGE_TOL]
    b = b[keep]
    # the value on [b_k, b_k+1) is read at the interval midpoints: no ambiguity at a switch
    probe = np.r_[0.5 * (b[:-1] + b[1:]), b[-1] + 1.0]
    tau = probe[:, None] - shaper.times[None, :]
    vals = ref(tau) @ shaper.amplitudes
    return PiecewiseConstant(b, vals, rest=ref.rest)


def step(amplitude=1.0, t0=0.0):
    """A step reference: ``0`` before ``t0``, ``amplitude`` after.

    Parameters
    ----------
    amplitude : float, optional
        Step height (the command's unit: [N], [m/s^2] or [m/s]).
    t0 : float, optional
        Step time [s].

    Returns
    -------
    PiecewiseConstant
    """
    return PiecewiseConstant([float(t0)], [float(amplitude)])


def bang_bang(distance, a_max, v_max=None, t0=0.0):
    """A rest-to-rest trolley acceleration reference (bang-bang, or bang-coast-bang).

    ``+a_max`` until the trolley reaches ``v_max`` (or half the distance), coast at
    ``v_max`` if needed, then ``-a_max`` to rest after ``distance``.

    Parameters
    ----------
    distance : float
        Travel [m], > 0 (thesis chapter 6: 12 m).
    a_max : float
        Acceleration magnitude [m/s^2], > 0 (thesis: 1 m/s^2).
    v_max : float, optional
        Velocity limit [m/s], > 0; none by default.
    t0 : float, optional
        Start time [s].

    Returns
    -------
    PiecewiseConstant
        The acceleration [m/s^2].
    """
    from ..errors import check_positive

    d = check_positive("distance", distance, unit="m")
    a = check_positive("a_max", a_max, unit="m/s^2")
    ta = math.sqrt(d / a)
    tc = 0.0
    if v_max is not None:
        v = check_positive("v_max", v_max, unit="m/s")
        if a * ta > v:
            ta = v / a
            tc = (d - a * ta * ta) / v
    t0 = float(t0)
    if tc > 0.0:
        return PiecewiseConstant([t0, t0 + ta, t0 + ta + tc, t0 + 2 * ta + tc], [a, 0.0, -a, 0.0])
    return PiecewiseConstant([t0, t0 + ta, t0 + 2 * ta], [a, -a, 0.0])


# ----------------------------------------------------------------------------------------
# shaper designs
# ----------------------------------------------------------------------------------------
def _zv_family(f_hz, zeta, n, name):
    f = _check_frequency(f_hz)
    z = _check_zeta(zeta)
    K = math.exp(-z * math.pi / math.sqrt(1.0 - z * z))
    half = 0.5 / (f * math.sqrt(1.0 - z * z))  # pi / omega_d [s]
    j = np.arange(n + 1)
    amps = np.array([comb(n, int(k)) * K ** int(k) for k in j]) / (1.0 + K) ** n
    amps /= amps.sum()  # exact unit sum (the binomial sum is (1 + K)^n up to round-off)
    return Shaper(j * half, amps, f, z, name)


def zv(f_hz, zeta=0.0):
    """Zero-vibration shaper: two impulses half a damped period apart.

    Parameters
    ----------
    f_hz : float
        Natural (undamped) frequency of the mode [Hz], > 0.
    zeta : float, optional
        Damping ratio, ``0 <= zeta < 1``.

    Returns
    -------
    Shaper
        Amplitudes ``[1, K] / (1 + K)`` at ``[0, pi/omega_d]``.
    """
    return _zv_family(f_hz, zeta, 1, "zv")


def zvd(f_hz, zeta=0.0):
    """Zero-vibration-derivative shaper: three impulses, ``[1, 2K, K^2] / (1 + K)^2``.

    Parameters
    ----------
    f_hz : float
        Natural (undamped) frequency of the mode [Hz], > 0.
    zeta : float, optional
        Damping ratio, ``0 <= zeta < 1``.

    Returns
    -------
    Shaper
    """
    return _zv_family(f_hz, zeta, 2, "zvd")


def zvdd(f_hz, zeta=0.0):
    """ZVDD shaper of thesis Eqs. 22-23: ``[1, 3K, 3K^2, K^3] / (1 + K)^3``.

    Impulses at ``0, 1, 2, 3`` half damped periods ``pi / (omega_n sqrt(1 - zeta^2))``,
    ``K = exp(-zeta pi / sqrt(1 - zeta^2))``.

    Parameters
    ----------
    f_hz : float
        Natural (undamped) frequency of the mode [Hz], > 0.
    zeta : float, optional
        Damping ratio, ``0 <= zeta < 1``.

    Returns
    -------
    Shaper
    """
    return _zv_family(f_hz, zeta, 3, "zvdd")


def _ei_equations(x, zeta, vtol):
    """EI constraints in units omega_0 = 1 (times in [rad / omega_0])."""
    a1, a2, a3, t2, t3, r_lo, r_hi = x
    A = np.array([a1, a2, a3])
    T = np.array([0.0, t2, t3])
    s = math.sqrt(1.0 - zeta * zeta)

    def Z(r):
        return np.sum(A * np.exp(-zeta * r * (t3 - T) + 1j * r * s * T))

    def dZ(r):
        return np.sum(A * (-zeta * (t3 - T) + 1j * s * T) * np.exp(-zeta * r * (t3 - T) + 1j * r * s * T))

    z0, zl, zh = Z(1.0), Z(r_lo), Z(r_hi)
    return [a1 + a2 + a3 - 1.0, zl.real, zl.imag, zh.real, zh.imag, abs(z0) - vtol,
            2.0 * (np.conj(z0) * dZ(1.0)).real]


def _ei_solve(zeta, vtol):
    from scipy.optimize import fsolve

    x = np.array([(1 + vtol) / 4, (1 - vtol) / 2, (1 + vtol) / 4, math.pi, 2 * math.pi,
                  math.acos(-(1 - vtol) / (1 + vtol)) / math.pi, 2 - math.acos(-(1 - vtol) / (1 + vtol)) / math.pi])
    # continuation in zeta from the undamped closed form
    n_steps = max(1, int(math.ceil(zeta / 0.02)))
    for z in np.linspace(0.0, zeta, n_steps + 1)[1:] if zeta > 0 else [0.0]:
        x, info, ier, msg = fsolve(_ei_equations, x, args=(float(z), vtol), full_output=True, xtol=1e-14)
    res = np.max(np.abs(_ei_equations(x, zeta, vtol)))
    a, t2, t3 = x[:3], x[3], x[4]
    if not (res < 1e-10 and np.all(a > 0) and 0 < t2 < t3):
        raise GantryError("the EI design equations did not converge for this damping and tolerance",
                          field="zeta", value=zeta, expected=f"a smaller damping (residual {res:.2g})")
    return a, np.array([0.0, t2, t3]), (x[5], x[6])


def ei(f_hz, zeta=0.0, vtol=0.05):
    """Extra-insensitive (EI) shaper: three impulses, vibration ``vtol`` at the design point.

    Solved exactly (not the published curve fits): amplitudes ``A_1..A_3`` and times
    ``0, t_2, t_3`` such that ``sum A = 1``, ``V(omega_0) = vtol`` with ``dV/domega = 0``
    there (the hump of the curve sits on the design frequency), and ``V = 0`` at two
    frequencies on either side. Undamped, this is the closed form
    ``A = [(1 + V)/4, (1 - V)/2, (1 + V)/4]`` at ``[0, T/2, T]``; damped, Newton
    continuation in ``zeta`` from it.

    Parameters
    ----------
    f_hz : float
        Natural (undamped) frequency of the mode [Hz], > 0.
    zeta : float, optional
        Damping ratio, ``0 <= zeta < 1`` (convergence is checked; the design is meant for
        lightly damped modes).
    vtol : float, optional
        Tolerable vibration as a fraction of the unshaped one, ``0 < vtol < 1``
        (default 0.05 = 5 %).

    Returns
    -------
    Shaper

    Raises
    ------
    GantryError
        For a bad frequency, damping or tolerance, or if the equations do not converge.
    """
    f = _check_frequency(f_hz)
    z = _check_zeta(zeta)
    v = _check_vtol(vtol)
    a, tau, _ = _ei_solve(z, v)
    w = 2.0 * math.pi * f
    return Shaper(tau / w, a / a.sum(), f, z, "ei")


def design_shaper(kind, f_hz, zeta=0.0, *, vtol=0.05):
    """A shaper of a named kind.

    Parameters
    ----------
    kind : {"zv", "zvd", "zvdd", "ei"}
        The design.
    f_hz : float
        Natural (undamped) frequency of the mode [Hz], > 0.
    zeta : float, optional
        Damping ratio, ``0 <= zeta < 1``.
    vtol : float, optional
        EI's tolerable vibration fraction, ``0 < vtol < 1``.

    Returns
    -------
    Shaper
    """
    k = str(kind).lower()
    if k not in SHAPER_KINDS:
        raise GantryError("unknown shaper kind", field="kind", value=kind, expected="one of " + ", ".join(SHAPER_KINDS))
    if k == "ei":
        return ei(f_hz, zeta, vtol)
    return _zv_family(f_hz, zeta, SHAPER_KINDS[k], k)


def multi_mode(modes, kind="zvdd", *, vtol=0.05):
    """A multi-mode shaper: the convolution of one shaper per mode.

    Parameters
    ----------
    modes : sequence
        Each entry a :class:`Shaper`, an :class:`OscillatoryMode` or ``(f_hz, zeta)``
        (frequency [Hz], damping ratio).
    kind : str or sequence of str, optional
        Shaper kind per mode (one for all, or one per mode) for the entries that are not
        already shapers.
    vtol : float, optional
        EI's tolerable vibration fraction.

    Returns
    -------
    Shaper
        Duration the sum of the single-mode durations.
    """
    modes = list(modes)
    if not modes:
        raise GantryError("need at least one mode", field="modes", value=[], expected="one or more modes")
    kinds = [kind] * len(modes) if isinstance(kind, str) else list(kind)
    if len(kinds) != len(modes):
        raise GantryError("one kind per mode", field="kind", value=len(kinds), expected=f"{len(modes)} kinds")
    out = None
    for m, k in zip(modes, kinds):
        if isinstance(m, Shaper):
            sh = m
        elif isinstance(m, OscillatoryMode):
            sh = design_shaper(k, m.f_hz, m.zeta, vtol=vtol)
        else:
            try:
                f, z = m
            except (TypeError, ValueError):
                raise GantryError("a mode is a Shaper, an OscillatoryMode or (f_hz, zeta)", field="modes",
                                  value=m, expected="(f_hz, zeta)") from None
            sh = design_shaper(k, f, z, vtol=vtol)
        out = sh if out is None else out.convolve(sh)
    return out


# ----------------------------------------------------------------------------------------
# modes of a linear plant
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class OscillatoryMode:
    """An oscillatory pole pair of a linear plant.

    Parameters
    ----------
    f_hz : float
        Natural frequency ``|p| / 2 pi`` [Hz].
    zeta : float
        Damping ratio ``-Re(p) / |p|`` (round-off below 1e-9 in magnitude is set to 0).
    pole : complex
        The pole with positive imaginary part [rad/s].
    residue : float
        ``|r|`` of the pole in the impulse response from the input to the ranking output
        (``y(t) = sum 2 Re(r e^{p t})``), [output unit / (input unit s)]; NaN without
        an output.
    index : int
        Position among the plant's oscillatory pairs, ascending in frequency.
    """

    f_hz: float
    zeta: float
    pole: complex
    residue: float
    index: int


def _index(labels, which, given):
    """Index of a named (or numbered) input/output; None for ``given=None``."""
    names = list(labels)
    if given is None:
        return None
    if isinstance(given, (int, np.integer)) and not isinstance(given, bool):
        if not 0 <= given < len(names):
            raise GantryError(f"no such {which}", field=which, value=int(given), expected=f"0..{len(names) - 1}")
        return int(given)
    if given not in names:
        raise GantryError(f"unknown {which}", field=which, value=given, expected="one of " + ", ".join(names))
    return names.index(given)


def _modes_of(A, B, C, iu, iy):
    import scipy.linalg as sla

    lam, W, V = sla.eig(np.asarray(A, dtype=float), left=True, right=True)
    wn = np.abs(lam)
    scale = max(float(np.max(wn, initial=0.0)), 1e-300)
    out = []
    for k in np.nonzero(lam.imag > 1e-9 * scale)[0]:
        p = lam[k]
        z = -p.real / abs(p)
        if abs(z) < 1e-9:
            z = 0.0
        if z >= 1.0:
            continue
        if iy is None:
            r = float("nan")
        else:
            den = np.conj(W[:, k]) @ V[:, k]
            r = abs((C[iy] @ V[:, k]) * (np.conj(W[:, k]) @ B[:, iu]) / den) if abs(den) > 1e-14 else float("nan")
        out.append((float(abs(p) / (2 * math.pi)), float(z), complex(p), float(r)))
    out.sort(key=lambda m: m[0])
    return [OscillatoryMode(f, z, p, r, i) for i, (f, z, p, r) in enumerate(out)]


def oscillatory_modes(sys, *, output="theta", input=None):
    """The oscillatory pole pairs of a linear plant, ascending in frequency.

    Parameters
    ----------
    sys : control.StateSpace
        A linear plant (``gantryctl.linearize.linear_plant`` / ``linearize``).
    output : str or int or None, optional
        Output whose impulse-response residues are reported (default ``"theta"``, skipped
        if the plant has no such output).
    input : str or int, optional
        Input (default the first: ``f_x`` or ``a_x``).

    Returns
    -------
    list of OscillatoryMode
    """
    iu = _index(sys.input_labels, "input", input) or 0
    if output == "theta" and "theta" not in list(sys.output_labels):
        output = None
    iy = _index(sys.output_labels, "output", output)
    return _modes_of(sys.A, sys.B, sys.C, iu, iy)


def _select(A, B, C, in_names, out_names, mode, output, input):
    iu = _index(in_names, "input", input) or 0
    if isinstance(mode, str) and mode == "swing":
        out = "theta" if output is None else output
        if out == "theta" and "theta" not in list(out_names):
            raise GantryError("the swing mode is found from the theta output, which this plant lacks",
                              field="output", value=list(out_names), expected="a plant with a 'theta' output")
        modes = _modes_of(A, B, C, iu, _index(out_names, "output", out))
        if not modes:
            raise GantryError("the plant has no oscillatory pole pair", field="mode", value=mode,
                              expected="a plant with a swing mode")
        return max(modes, key=lambda m: -1.0 if math.isnan(m.residue) else m.residue)
    iy = _index(out_names, "output", output)
    modes = _modes_of(A, B, C, iu, iy)
    if not modes:
        raise GantryError("the plant has no oscillatory pole pair", field="mode", value=mode,
                          expected="a plant with oscillatory modes")
    if isinstance(mode, (int, np.integer)) and not isinstance(mode, bool):
        if not 0 <= mode < len(modes):
            raise GantryError("no such oscillatory mode", field="mode", value=int(mode),
                              expected=f"0..{len(modes) - 1} (ascending in frequency: "
                                       + ", ".join(f"{m.f_hz:.4g}" for m in modes[:8]) + " Hz ...)")
        return modes[int(mode)]
    try:
        lo, hi = (float(v) for v in mode)
    except (TypeError, ValueError):
        raise GantryError("unknown mode selector", field="mode", value=mode,
                          expected="'swing', an index, or a band (f_lo, f_hi) [Hz]") from None
    inband = [m for m in modes if lo <= m.f_hz <= hi]
    if not inband:
        raise GantryError("no oscillatory mode in the band", field="mode", value=(lo, hi),
                          expected="a band containing one of " + ", ".join(f"{m.f_hz:.4g}" for m in modes[:10]) + " Hz")
    if iy is None:
        return inband[0]
    return max(inband, key=lambda m: -1.0 if math.isnan(m.residue) else m.residue)


def select_mode(sys, mode="swing", *, output=None, input=None):
    """Pick one oscillatory pole pair of a linear plant.

    Parameters
    ----------
    sys : control.StateSpace
        A linear plant.
    mode : "swing" or int or (float, float), optional
        ``"swing"``: the pair with the largest residue in the ``theta`` impulse response
        from the input (the mode that dominates the swing; on the rigid crane it is the
        lowest oscillatory pair, but on the sagging flexible frame in force mode the
        lowest pair is the trolley rolling in its own dip, about 0.002 Hz); an ``int``:
        that index among the oscillatory pairs, ascending in frequency; a band
        ``(f_lo, f_hi)`` [Hz]: the pair in the band with the largest residue in
        ``output``, or the lowest in the band without an output.
    output : str or int, optional
        Output ranking the candidates (``"theta"`` for ``"swing"``; e.g. ``"cp_x"`` for the
        frame's axial mode).
    input : str or int, optional
        Input (default the first).

    Returns
    -------
    OscillatoryMode

    Raises
    ------
    GantryError
        If no pair matches (the message lists the frequencies).
    """
    return _select(sys.A, sys.B, sys.C, sys.input_labels, sys.output_labels, mode, output, input)


def _mode_list(mode):
    if isinstance(mode, list) or (isinstance(mode, tuple) and mode and any(
            isinstance(m, (str, tuple, list)) for m in mode)):
        return list(mode)
    return [mode]


def design_from_plant(sys, mode="swing", kind="zvdd", *, output=None, input=None, vtol=0.05):
    """Design a shaper from the frequency and damping of a linear plant's pole pair(s).

    Parameters
    ----------
    sys : control.StateSpace
        A linear plant (``linear_plant`` / ``linearize``). With ``trolley="force"`` the
        swing pole is the coupled one, ``sqrt(g/l (1 + m_p/m_T))``; with
        ``trolley="acceleration"`` the pendulum's ``sqrt(g/l)``.
    mode : selector or list of selectors, optional
        See :func:`select_mode`; a list (e.g. ``["swing", (6.0, 7.0)]``) designs one
        shaper per mode and convolves them (multi-mode).
    kind : str or sequence of str, optional
        ``"zv"``, ``"zvd"``, ``"zvdd"`` or ``"ei"`` (one per mode for a list).
    output : str or int or sequence, optional
        Output ranking the candidates (per mode for a list).
    input : str or int, optional
        Input the shaped command drives (default the first).
    vtol : float, optional
        EI's tolerable vibration fraction.

    Returns
    -------
    Shaper
        Designed at the pole's natural frequency ``|p| / 2 pi`` [Hz] and damping
        ``-Re p / |p|``.
    """
    sels = _mode_list(mode)
    outs = list(output) if isinstance(output, (list, tuple)) else [output] * len(sels)
    if len(outs) != len(sels):
        raise GantryError("one output per mode", field="output", value=len(outs), expected=f"{len(sels)}")
    modes = [select_mode(sys, m, output=o, input=input) for m, o in zip(sels, outs)]
    _check_stable(modes)
    return multi_mode(modes, kind, vtol=vtol)


def _check_stable(modes):
    for m in modes:
        if m.zeta < 0:
            raise GantryError("the selected mode is unstable (negative damping): a shaper cannot cancel it",
                              field="mode", value=f"{m.f_hz:.6g} Hz, zeta = {m.zeta:.3g}", expected="zeta >= 0")


def family_modes(family, mode="swing", *, output=None, input=None):
    """The selected mode's frequency and damping at every member of a plant family.

    Parameters
    ----------
    family : PlantFamily
        Linear plants along the travel (``gantryctl.linearize.plant_family``).
    mode : selector, optional
        See :func:`select_mode`.
    output : str or int, optional
        Output ranking the candidates.
    input : str or int, optional
        Input (default the first).

    Returns
    -------
    s : numpy.ndarray
        Trolley positions [m].
    f_hz : numpy.ndarray
        Natural frequencies [Hz].
    zeta : numpy.ndarray
        Damping ratios.
    """
    f, z = [], []
    for i in range(len(family)):
        m = _select(family.A[i], family.B[i], family.C[i], family.input_names, family.output_names, mode, output,
                    input)
        f.append(m.f_hz)
        z.append(m.zeta)
    return np.asarray(family.s, dtype=float).copy(), np.array(f), np.array(z)


def design_from_family(family, mode="swing", kind="zvdd", *, choice="mean", output=None, input=None, vtol=0.05):
    """Design one shaper for a plant family along the travel.

    Parameters
    ----------
    family : PlantFamily
        Linear plants at trolley positions ``family.s`` [m].
    mode : selector or list of selectors, optional
        See :func:`select_mode` (a list: multi-mode, one design per mode).
    kind : str or sequence of str, optional
        Shaper kind(s).
    choice : {"mean", "robust"}, optional
        ``"mean"``: the mean frequency and mean damping over the family's positions.
        ``"robust"``: the design frequency in ``[min f, max f]`` that minimises the
        worst residual vibration over the members (each with its own damping), with the
        mean damping; for a single mode.
    output : str or int or sequence, optional
        Output ranking the candidates (per mode for a list).
    input : str or int, optional
        Input (default the first).
    vtol : float, optional
        EI's tolerable vibration fraction.

    Returns
    -------
    Shaper
    """
    if choice not in ("mean", "robust"):
        raise GantryError("unknown design choice", field="choice", value=choice, expected="'mean' or 'robust'")
    sels = _mode_list(mode)
    outs = list(output) if isinstance(output, (list, tuple)) else [output] * len(sels)
    kinds = [kind] * len(sels) if isinstance(kind, str) else list(kind)
    if len(outs) != len(sels) or len(kinds) != len(sels):
        raise GantryError("one output and one kind per mode", field="mode", value=len(sels),
                          expected=f"{len(outs)} outputs, {len(kinds)} kinds")
    shapers = []
    for sel, out, k in zip(sels, outs, kinds):
        _, f, z = family_modes(family, sel, output=out, input=input)
        if np.any(z < 0):
            raise GantryError("the selected mode is unstable somewhere along the travel", field="mode", value=sel,
                              expected="zeta >= 0 at every position")
        zm = float(np.mean(z))
        if choice == "mean" or f.min() == f.max():
            shapers.append(design_shaper(k, float(np.mean(f)), zm, vtol=vtol))
            continue
        from scipy.optimize import minimize_scalar

        def worst(fd):
            return float(np.max(design_shaper(k, fd, zm, vtol=vtol).residual_vibration(f, z)))

        grid = np.linspace(f.min(), f.max(), 41)
        j = int(np.argmin([worst(g) for g in grid]))
        lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
        res = minimize_scalar(worst, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * f.max()})
        fd = float(res.x) if res.fun <= worst(grid[j]) else float(grid[j])
        shapers.append(design_shaper(k, fd, zm, vtol=vtol))
    return multi_mode(shapers)


# ----------------------------------------------------------------------------------------
# the thesis' design (chapter 6, Table 6.1)
# ----------------------------------------------------------------------------------------
def swing_frequency(crane, input="f_x", *, stretch=False):
    """Linear swing frequency of the rigid crane [Hz], for the given trolley input.

    With the drive force ``f_x`` as input the trolley is free and the swing pole is the
    coupled one ``sqrt(g/l (1 + m_p/m_T)) / 2 pi``; with a trolley acceleration ``a_x`` or
    velocity ``v_x`` command the trolley motion is prescribed and the pole is the
    pendulum's ``sqrt(g/l) / 2 pi`` (the coupled value is then a zero, not a pole).

    Parameters
    ----------
    crane : CraneParams
        Crane parameters (``m_T``, ``m_p`` [kg], ``l_p`` [m], ``g`` [m/s^2], ``k`` [N/m]).
    input : {"f_x", "a_x", "v_x"}, optional
        The trolley input.
    stretch : bool, optional
        Use the statically stretched cable ``l = l_p + m_p g / k`` (what the linear plant
        with a flexible cable has) instead of ``l_p``.

    Returns
    -------
    float
        Frequency [Hz].
    """
    if input not in ("f_x", "a_x", "v_x"):
        raise GantryError("unknown trolley input", field="input", value=input, expected="'f_x', 'a_x' or 'v_x'")
    l = crane.l_p + (crane.m_p * crane.g / crane.k if stretch else 0.0)
    w2 = crane.g / l * ((1.0 + crane.m_p / crane.m_T) if input == "f_x" else 1.0)
    return math.sqrt(w2) / (2.0 * math.pi)


def implied_design(times, amplitudes):
    """The design frequency and damping a printed ZV-family table implies.

    Inverts the ZV-family design: ``K = A_2 / (n A_1)`` (``n + 1`` impulses),
    ``zeta = -ln K / sqrt(pi^2 + ln^2 K)``, the damped frequency from the impulse spacing
    ``f_d = 1 / (2 dt)``, and ``f_n = f_d / sqrt(1 - zeta^2)``.

    Parameters
    ----------
    times : array_like
        Printed impulse times [s] (equally spaced, at least two).
    amplitudes : array_like
        Printed amplitudes [-].

    Returns
    -------
    f_hz : float
        Natural frequency [Hz].
    zeta : float
        Damping ratio.
    """
    t = _as_float_array("times", times)
    a = _as_float_array("amplitudes", amplitudes)
    if t.size < 2 or a.shape != t.shape:
        raise GantryError("need at least two impulses, one amplitude each", field="times", value=t.size,
                          expected=">= 2 times and as many amplitudes")
    n = t.size - 1
    dt = float(np.mean(np.diff(t)))
    if dt <= 0:
        raise GantryError("times must be ascending", field="times", value=t.tolist(), expected="ascending")
    K = a[1] / (n * a[0])
    if not 0 < K <= 1:
        raise GantryError("amplitudes are not of the ZV family", field="amplitudes", value=a.tolist(),
                          expected="A_2 / (n A_1) in (0, 1]")
    lk = math.log(K)
    zeta = -lk / math.sqrt(math.pi ** 2 + lk * lk) + 0.0  # no -0.0
    fd = 1.0 / (2.0 * dt)
    return fd / math.sqrt(1.0 - zeta * zeta), zeta


def implied_mass_ratio(f_hz, l_p, g=9.81):
    """The ``1 + m_p/m_T`` a coupled swing frequency implies: ``(2 pi f)^2 l / g``.

    Parameters
    ----------
    f_hz : float
        Coupled swing frequency [Hz].
    l_p : float
        Cable length [m].
    g : float, optional
        Gravity [m/s^2] (the thesis' 9.81).

    Returns
    -------
    float
        ``1 + m_p / m_T`` [-].
    """
    f = _check_frequency(f_hz)
    return (2.0 * math.pi * f) ** 2 * float(l_p) / float(g)


def thesis_zvdd(which="printed", crane=None):
    """The thesis' chapter 6 ZVDD shaper (Table 6.1), in one of three readings.

    Parameters
    ----------
    which : {"printed", "stated", "acceleration"}, optional
        ``"printed"``: Table 6.1 as printed, times ``0 / 0.5791 / 1.1582 / 1.7373 s`` and
        amplitudes ``[1, 3, 3, 1] / 8`` (zero damping; the spacing implies
        ``1 + m_p/m_T = 3``, i.e. 0.8634 Hz). ``"stated"``: ZVDD at the frequency the text
        states, ``sqrt(g/l (1 + m_p/m_T)) / 2 pi = 1.1147 Hz`` for ``m_p = 200``,
        ``m_T = 50 kg``, ``l = 1 m`` (times ``0 / 0.4486 / 0.8971 / 1.3457 s``): right for
        the drive force as input. ``"acceleration"``: ZVDD at ``sqrt(g/l) / 2 pi =
        0.4985 Hz``, right for a trolley acceleration or velocity command.
    crane : CraneParams, optional
        Crane parameters for ``"stated"`` and ``"acceleration"``; default
        ``load_crane_params(variant="chapter6")``.

    Returns
    -------
    Shaper
    """
    if which == "printed":
        f, z = implied_design(THESIS_TABLE_6_1["times"], THESIS_TABLE_6_1["amplitudes"])
        return Shaper(THESIS_TABLE_6_1["times"], THESIS_TABLE_6_1["amplitudes"], f, z, "zvdd (thesis Table 6.1)")
    if which not in ("stated", "acceleration"):
        raise GantryError("unknown reading of Table 6.1", field="which", value=which,
                          expected="'printed', 'stated' or 'acceleration'")
    if crane is None:
        from ..linearize import load_crane_params

        crane = load_crane_params(variant="chapter6")
    sh = zvdd(swing_frequency(crane, "f_x" if which == "stated" else "a_x"), 0.0)
    return dataclasses.replace(sh, name=f"zvdd ({which})")
