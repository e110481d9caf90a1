"""Trolley trajectories and moving loads on the top beam (thesis Sec. 2.3, Eq. 2-16).

Three pieces, each a plain function or a small object:

* **Trajectories** give the trolley position ``x_T`` along the top beam [m], its speed
  and acceleration at any time: :class:`ConstantVelocity`, :class:`Trapezoidal`
  (rest / accelerate / coast / decelerate / rest, Fig. 5.45 and Table 5.10) and
  :class:`Sampled`.
* **Locating the load** (Eq. 5-6): :class:`TopBeam` finds the element ``s`` and the local
  coordinate ``zeta`` under ``x_T`` for top beams of unequal element lengths, robustly at
  element boundaries and at the beam ends, and evaluates the Table 2.4 shape functions
  rotated into **global** axes.
* **Moving force and moving mass**: :func:`equivalent_nodal_forces` is ``N^T P`` (Eq. 2)
  for a point force with three global components; :func:`moving_mass_factors` and
  :func:`moving_mass_blocks` give the moving finite element (mass, Coriolis,
  centrifugal and acceleration terms of Eq. 12) *derived* from the point mass's kinetic
  energy, not copied from the printed Eq. 14-16 (see ``docs/moving_loads.md`` for the
  entries that differ from the print and why).

Derivation (global axes, element DOFs ``d``, ``Ng = R^T N T`` the 3x12 interpolation of
the displacement at the load point): the mass sits at ``r = x_T e + Ng d`` with ``e`` the
beam direction, so ``r_dot = x_dot e + Ng d_dot + x_dot Ng' d`` and the Lagrange equations
of ``T = m |r_dot|^2 / 2`` and ``V = m g r . e_y`` give the element contribution::

    m Ng^T Ng d_ddot + 2 m x_dot Ng^T Ng' d_dot + (m x_dot^2 Ng^T Ng'' + m x_ddot Ng^T Ng') d
        = Ng^T (-m g e_y - m x_ddot e)

Every block is ``Ng^T (...)``: rank 3, which the Newmark solver exploits.
"""

from __future__ import annotations

import abc

import math

import numpy as np

from .errors import GantryError
from .fe.assemble import element_rotations
from .fe.element import shape_functions
from .params import Frame

__all__ = [
    "STANDARD_GRAVITY",
    "Trajectory",
    "ConstantVelocity",
    "Trapezoidal",
    "Sampled",
    "trajectory_from_dict",
    "TopBeam",
    "equivalent_nodal_forces",
    "weight_force",
    "moving_mass_factors",
    "moving_mass_blocks",
    "PRINTED_EQ14_PATTERN",
    "printed_moving_mass_blocks",
]

#: Standard gravity [m/s^2] used when a caller does not pass ``g`` (thesis value).
STANDARD_GRAVITY = 9.81

# Relative slack [-] of the beam-end checks: a trajectory that ends exactly on a beam end
# lands a few ulps outside it in floating point; that is still "on the beam".
_END_TOL = 1e-9


def _finite_scalar(name, value, unit=""):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GantryError("must be a number", field=name, value=value, expected=f"a finite number {unit}".strip()) from None
    if not math.isfinite(v):
        raise GantryError("must be finite", field=name, value=value, expected=f"a finite number {unit}".strip())
    return v


def _times(t, name="t"):
    arr = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise GantryError("time contains non-finite values", field=name, value="non-finite",
                          expected="finite times [s]")
    return arr


# --------------------------------------------------------------------------------------
# trajectories
# --------------------------------------------------------------------------------------
class Trajectory(abc.ABC):
    """A prescribed trolley motion along the top beam.

    Subclasses implement :meth:`evaluate`. Calling a trajectory returns the position
    ``x_T`` [m] (measured along the top beam from its left end), the speed [m/s] and the
    acceleration [m/s^2] at the given times [s], vectorised.
    """

    #: short name used in scenario files and result metadata
    kind = "trajectory"

    @abc.abstractmethod
    def evaluate(self, t):
        """Position [m], speed [m/s], acceleration [m/s^2] at times ``t`` [s]."""

    def __call__(self, t):
        """Same as :meth:`evaluate`."""
        return self.evaluate(t)

    def position(self, t):
        """Position ``x_T`` [m] at times ``t`` [s]."""
        return self.evaluate(t)[0]

    def velocity(self, t):
        """Speed ``x_T_dot`` [m/s] at times ``t`` [s]."""
        return self.evaluate(t)[1]

    def acceleration(self, t):
        """Acceleration ``x_T_ddot`` [m/s^2] at times ``t`` [s]."""
        return self.evaluate(t)[2]

    def exit_time(self, length):
        """First time [s] at which the load reaches a beam end moving outward, or None."""
        return None

    @abc.abstractmethod
    def to_dict(self):
        """Parameters as a JSON/TOML-ready dict (inverse of :func:`trajectory_from_dict`)."""


class ConstantVelocity(Trajectory):
    """Uniform motion ``x_T = x0 + v t`` (Eq. 4 with ``a0 = 0``).

    Parameters
    ----------
    x0 : float
        Position at t = 0 [m].
    v : float
        Speed [m/s]; negative moves towards the left end.
    """

    kind = "constant"

    def __init__(self, x0, v):
        self.x0 = _finite_scalar("trajectory.x0", x0, "m")
        self.v = _finite_scalar("trajectory.v", v, "m/s")

    def evaluate(self, t):
        """Position [m], speed [m/s], acceleration [m/s^2] at times ``t`` [s]."""
        t = _times(t)
        return self.x0 + self.v * t, np.full_like(t, self.v), np.zeros_like(t)

    def exit_time(self, length):
        """Time [s] at which the load reaches the far beam end."""
        if self.v > 0:
            return (length - self.x0) / self.v
        if self.v < 0:
            return -self.x0 / self.v
        return None

    def to_dict(self):
        """Parameters as a dict."""
        return {"kind": self.kind, "x0": self.x0, "v": self.v}

    def __repr__(self):
        return f"ConstantVelocity(x0={self.x0!r}, v={self.v!r})"


class Trapezoidal(Trajectory):
    """Rest, accelerate, coast, decelerate, rest (Fig. 5.45, Table 5.10).

    The speed ramps linearly from 0 to ``v_max`` in ``t_acc``, holds for ``t_coast`` and
    ramps back to 0 in ``t_dec``; the motion starts at ``t_start``. The distance travelled
    is ``v_max (t_acc / 2 + t_coast + t_dec / 2)``.

    Parameters
    ----------
    x0 : float
        Start position [m].
    v_max : float
        Coasting speed [m/s] (negative moves left).
    t_acc, t_coast, t_dec : float
        Phase durations [s]; ``t_acc, t_dec > 0``, ``t_coast >= 0``.
    t_start : float, optional
        Initial rest [s] before the motion starts (default 0).
    distance, x_end, accel, decel : float, optional
        Redundant figures as printed in a profile table: the travelled distance [m], the
        end position [m], the acceleration and deceleration magnitudes [m/s^2]. Each
        one given is checked against the phases; a mismatch raises
        :class:`~gantryctl.errors.GantryError` ("the phases do not add up").
    """

    kind = "trapezoidal"

    def __init__(self, x0, v_max, t_acc, t_coast, t_dec, *, t_start=0.0, distance=None, x_end=None,
                 accel=None, decel=None):
        f = "trajectory"
        self.x0 = _finite_scalar(f"{f}.x0", x0, "m")
        self.v_max = _finite_scalar(f"{f}.v_max", v_max, "m/s")
        if self.v_max == 0.0:
            raise GantryError("coasting speed must be non-zero", field=f"{f}.v_max", value=v_max,
                              expected="!= 0 m/s")
        self.t_acc = _finite_scalar(f"{f}.t_acc", t_acc, "s")
        self.t_coast = _finite_scalar(f"{f}.t_coast", t_coast, "s")
        self.t_dec = _finite_scalar(f"{f}.t_dec", t_dec, "s")
        self.t_start = _finite_scalar(f"{f}.t_start", t_start, "s")
        for name, val, lo in (("t_acc", self.t_acc, 0.0), ("t_dec", self.t_dec, 0.0)):
            if not val > lo:
                raise GantryError("phase duration must be > 0", field=f"{f}.{name}", value=val, expected="> 0 s")
        if self.t_coast < 0:
            raise GantryError("phase duration must be >= 0", field=f"{f}.t_coast", value=t_coast, expected=">= 0 s")
        if self.t_start < 0:
            raise GantryError("initial rest must be >= 0", field=f"{f}.t_start", value=t_start, expected=">= 0 s")
        D = self.distance
        checks = []
        if distance is not None:
            checks.append(("distance", _finite_scalar(f"{f}.distance", distance, "m"), D, "m"))
        if x_end is not None:
            checks.append(("x_end", _finite_scalar(f"{f}.x_end", x_end, "m"), self.x0 + D, "m"))
        if accel is not None:
            checks.append(("accel", abs(_finite_scalar(f"{f}.accel", accel, "m/s^2")), abs(self.v_max) / self.t_acc,
                           "m/s^2"))
        if decel is not None:
            checks.append(("decel", abs(_finite_scalar(f"{f}.decel", decel, "m/s^2")), abs(self.v_max) / self.t_dec,
                           "m/s^2"))
        for name, given, implied, unit in checks:
            if abs(given - implied) > 1e-9 * max(abs(given), abs(implied), 1.0):
                raise GantryError(
                    f"the phases do not add up: v_max = {self.v_max:g} m/s with t_acc = {self.t_acc:g} s, "
                    f"t_coast = {self.t_coast:g} s, t_dec = {self.t_dec:g} s gives {name} = {implied:.6g} {unit}",
                    field=f"{f}.{name}", value=given, expected=f"{implied:.6g} {unit} (or change the phases)")
        self._a = self.v_max / self.t_acc
        self._d = self.v_max / self.t_dec
        self._t1 = self.t_start + self.t_acc
        self._t2 = self._t1 + self.t_coast
        self._t3 = self._t2 + self.t_dec

    @classmethod
    def from_distance(cls, x0, distance, t_acc, t_coast, t_dec, *, t_start=0.0):
        """The profile that covers ``distance`` [m] with the given phase durations [s]."""
        D = _finite_scalar("trajectory.distance", distance, "m")
        ta = _finite_scalar("trajectory.t_acc", t_acc, "s")
        tc = _finite_scalar("trajectory.t_coast", t_coast, "s")
        td = _finite_scalar("trajectory.t_dec", t_dec, "s")
        denom = 0.5 * ta + tc + 0.5 * td
        if not denom > 0:
            raise GantryError("phase durations must add up to > 0", field="trajectory.t_acc",
                              value=(ta, tc, td), expected="t_acc, t_dec > 0, t_coast >= 0 s")
        return cls(x0, D / denom, ta, tc, td, t_start=t_start)

    @property
    def distance(self):
        """Signed distance travelled [m]."""
        return self.v_max * (0.5 * self.t_acc + self.t_coast + 0.5 * self.t_dec)

    @property
    def x_end(self):
        """Rest position after the motion [m]."""
        return self.x0 + self.distance

    @property
    def t_stop(self):
        """Time at which the motion ends [s]."""
        return self.t_start + self.t_acc + self.t_coast + self.t_dec

    def evaluate(self, t):
        """Position [m], speed [m/s], acceleration [m/s^2] at times ``t`` [s]."""
        t = _times(t)
        a, d, v = self._a, self._d, self.v_max
        t0, t1, t2, t3 = self.t_start, self._t1, self._t2, self._t3
        x1 = 0.5 * a * self.t_acc**2
        x2 = x1 + v * self.t_coast
        ph = np.searchsorted(np.array([t0, t1, t2, t3]), t, side="right")  # 0 rest,1 acc,2 coast,3 dec,4 rest
        s1 = t - t0
        s2 = t - t1
        s3 = t - t2
        x = np.select([ph == 0, ph == 1, ph == 2, ph == 3],
                      [0.0, 0.5 * a * s1**2, x1 + v * s2, x2 + v * s3 - 0.5 * d * s3**2], self.distance)
        xd = np.select([ph == 1, ph == 2, ph == 3], [a * s1, v + 0.0 * s2, v - d * s3], 0.0)
        xdd = np.select([ph == 1, ph == 2, ph == 3], [a + 0.0 * s1, 0.0 * s2, -d + 0.0 * s3], 0.0)
        return self.x0 + x, xd, xdd

    def to_dict(self):
        """Parameters as a dict."""
        return {"kind": self.kind, "x0": self.x0, "v_max": self.v_max, "t_acc": self.t_acc,
                "t_coast": self.t_coast, "t_dec": self.t_dec, "t_start": self.t_start}

    def __repr__(self):
        return (f"Trapezoidal(x0={self.x0!r}, v_max={self.v_max!r}, t_acc={self.t_acc!r}, "
                f"t_coast={self.t_coast!r}, t_dec={self.t_dec!r}, t_start={self.t_start!r})")


class Sampled(Trajectory):
    """A measured or designed profile given at sample times.

    Positions are interpolated by a cubic spline (natural ends), or by a cubic Hermite
    spline when the speeds are given too; speed and acceleration are its derivatives.

    Parameters
    ----------
    t : array_like
        Strictly increasing sample times [s], at least 2 (4 without speeds).
    x : array_like
        Positions along the top beam [m].
    v : array_like, optional
        Speeds [m/s] at the samples.
    """

    kind = "sampled"

    def __init__(self, t, x, v=None):
        from scipy.interpolate import CubicHermiteSpline, CubicSpline

        t = np.asarray(t, dtype=float).ravel()
        x = np.asarray(x, dtype=float).ravel()
        for name, arr in (("trajectory.t", t), ("trajectory.x", x)):
            if not np.all(np.isfinite(arr)):
                k = int(np.argmax(~np.isfinite(arr)))
                raise GantryError("contains non-finite values", field=f"{name}[{k}]", value=float(arr[k]),
                                  expected="finite numbers")
        if t.size != x.size:
            raise GantryError("one position per sample time", field="trajectory.x", value=x.size,
                              expected=f"{t.size} values")
        need = 2 if v is not None else 4
        if t.size < need:
            raise GantryError("too few samples", field="trajectory.t", value=t.size, expected=f">= {need}")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise GantryError("sample times must increase strictly", field=f"trajectory.t[{k + 1}]",
                              value=float(t[k + 1]), expected=f"> {t[k]:g} s")
        self.t = t
        self.x = x
        if v is not None:
            v = np.asarray(v, dtype=float).ravel()
            if v.size != t.size or not np.all(np.isfinite(v)):
                raise GantryError("speeds must be finite, one per sample", field="trajectory.v", value=v.size,
                                  expected=f"{t.size} finite values [m/s]")
            self.v = v
            self._spl = CubicHermiteSpline(t, x, v)
        else:
            self.v = None
            self._spl = CubicSpline(t, x, bc_type="natural")
        self._d1 = self._spl.derivative(1)
        self._d2 = self._spl.derivative(2)

    def evaluate(self, t):
        """Position [m], speed [m/s], acceleration [m/s^2] at times ``t`` [s]."""
        t = _times(t)
        lo, hi = self.t[0], self.t[-1]
        slack = 1e-9 * max(hi - lo, 1.0)
        bad = (t < lo - slack) | (t > hi + slack)
        if np.any(bad):
            tb = float(np.asarray(t)[bad].ravel()[0])
            raise GantryError("time outside the sampled profile", field="trajectory.t", value=tb,
                              expected=f"{lo:g} <= t <= {hi:g} s")
        tc = np.clip(t, lo, hi)
        return self._spl(tc), self._d1(tc), self._d2(tc)

    def to_dict(self):
        """Parameters as a dict."""
        d = {"kind": self.kind, "t": self.t.tolist(), "x": self.x.tolist()}
        if self.v is not None:
            d["v"] = self.v.tolist()
        return d

    def __repr__(self):
        return f"Sampled(n={self.t.size}, t=[{self.t[0]:g}..{self.t[-1]:g}] s)"


def trajectory_from_dict(d, *, field="trajectory"):
    """Build a trajectory from a scenario-file table.

    Parameters
    ----------
    d : dict
        ``kind = "constant"`` with ``x0, v``; ``kind = "trapezoidal"`` with ``x0``, the
        phases ``t_acc, t_coast, t_dec`` (optional ``t_start``) and ``v_max`` and/or
        ``distance`` / ``x_end`` (all that are given must agree), optional ``accel``,
        ``decel``; ``kind = "sampled"`` with lists ``t, x`` (optional ``v``).
    field : str
        Name of the table, for error messages.

    Returns
    -------
    Trajectory
    """
    if not isinstance(d, dict):
        raise GantryError("must be a table", field=field, value=type(d).__name__, expected="a TOML table")
    d = dict(d)
    d.pop("label", None)
    kind = d.pop("kind", None)
    allowed = {
        "constant": {"x0", "v"},
        "trapezoidal": {"x0", "v_max", "t_acc", "t_coast", "t_dec", "t_start", "distance", "x_end", "accel",
                        "decel"},
        "sampled": {"t", "x", "v"},
    }
    if not isinstance(kind, str) or kind not in allowed:
        raise GantryError("unknown trajectory kind", field=f"{field}.kind", value=kind,
                          expected="constant, trapezoidal or sampled")
    unknown = sorted(set(d) - allowed[kind])
    if unknown:
        raise GantryError("unknown key(s): " + ", ".join(unknown), field=f"{field}.{unknown[0]}",
                          value=unknown[0], expected="one of " + ", ".join(sorted(allowed[kind])))

    def req(key):
        if key not in d:
            raise GantryError("missing required key", field=f"{field}.{key}", expected=f"a value for a {kind} profile")
        return d[key]

    try:
        if kind == "constant":
            return ConstantVelocity(req("x0"), req("v"))
        if kind == "sampled":
            return Sampled(req("t"), req("x"), d.get("v"))
        x0 = req("x0")
        phases = (req("t_acc"), req("t_coast"), req("t_dec"))
        extra = {k: d[k] for k in ("distance", "x_end", "accel", "decel") if k in d}
        if "v_max" in d:
            return Trapezoidal(x0, d["v_max"], *phases, t_start=d.get("t_start", 0.0), **extra)
        if "distance" in d or "x_end" in d:
            D = d["distance"] if "distance" in d else _finite_scalar(f"{field}.x_end", d["x_end"]) - \
                _finite_scalar(f"{field}.x0", x0)
            tr = Trapezoidal.from_distance(x0, D, *phases, t_start=d.get("t_start", 0.0))
            # re-check every redundant figure against the derived speed
            return Trapezoidal(x0, tr.v_max, *phases, t_start=d.get("t_start", 0.0), **extra)
        raise GantryError("give v_max or distance / x_end", field=f"{field}.v_max",
                          expected="the coasting speed [m/s] or the travelled distance [m]")
    except GantryError as exc:
        if exc.field and exc.field.startswith("trajectory") and field != "trajectory":
            raise GantryError(str(exc).split(": ", 1)[-1], field=field + exc.field[len("trajectory"):],
                              value=exc.value, expected=exc.expected) from None
        raise


# --------------------------------------------------------------------------------------
# locating the load on the top beam
# --------------------------------------------------------------------------------------
class TopBeam:
    """The top beam of a frame as a path for the trolley.

    Parameters
    ----------
    frame : Frame
        A frame whose ``top_beam`` elements are chained in order (Frame guarantees it).

    Attributes
    ----------
    elements : ndarray of int
        Global element indices of the top beam, in travel order.
    x_nodes : ndarray
        Positions of the top-beam nodes along it [m], from 0 to :attr:`length`.
    lengths : ndarray
        Element lengths [m].
    R : ndarray, shape (n_top, 3, 3)
        Element rotation matrices (rows: local x, y, z in global axes).
    direction : ndarray, shape (3,)
        Unit vector of the travel direction (global).
    """

    def __init__(self, frame: Frame, R=None):
        if not isinstance(frame, Frame):
            raise GantryError("need a Frame", field="frame", value=type(frame).__name__, expected="gantryctl Frame")
        self.frame = frame
        self.elements = np.asarray(frame.top_beam, dtype=int)
        self.x_nodes = np.asarray(frame.top_beam_x, dtype=float)
        self.lengths = np.diff(self.x_nodes)
        self.length = float(self.x_nodes[-1])
        R = element_rotations(frame) if R is None else np.asarray(R)
        self.R = R[self.elements] if R.shape[0] == frame.n_elements else R
        self.direction = self.R[0, 0].copy()

    @property
    def n_elements(self):
        """Number of top-beam elements."""
        return self.elements.size

    def locate(self, x, t=None):
        """Element and local coordinate under the load (Eq. 5-6, any element lengths).

        At a node shared by two elements the element to the right is used (``zeta = 0``),
        at the right end the last element (``zeta = 1``); positions within a relative
        1e-9 of an end are taken as on it.

        Parameters
        ----------
        x : float or array_like
            Positions along the top beam [m].
        t : float or array_like, optional
            The times [s] of those positions, only for the error message.

        Returns
        -------
        k : ndarray of int
            Index into :attr:`elements` (0-based; Eq. 6's ``s`` is ``k + 1``).
        zeta : ndarray
            Local coordinate in [0, 1] (Eq. 5).

        Raises
        ------
        GantryError
            If a position is non-finite or off the beam, naming where and when.
        """
        xa = np.asarray(x, dtype=float)
        L = self.length
        finite = np.isfinite(xa)
        off = ~finite | (xa < -_END_TOL * L) | (xa > L * (1.0 + _END_TOL))
        if np.any(off):
            i = int(np.argmax(off.ravel()))
            xb = float(xa.ravel()[i])
            when = ""
            if t is not None:
                tb = np.broadcast_to(np.asarray(t, dtype=float), xa.shape).ravel()[i]
                when = f" at t = {tb:.6g} s"
            if not math.isfinite(xb):
                raise GantryError(f"trolley position is not finite{when}", field="trajectory", value=xb,
                                  expected="a finite position [m]")
            side = "left" if xb < 0 else "right"
            raise GantryError(
                f"the trolley leaves the top beam past its {side} end{when} (x_T = {xb:.6g} m)",
                field="trajectory", value=xb, expected=f"0 <= x_T <= {L:g} m along the top beam")
        xc = np.clip(xa, 0.0, L)
        k = np.searchsorted(self.x_nodes, xc, side="right") - 1
        k = np.clip(k, 0, self.n_elements - 1)
        zeta = np.clip((xc - self.x_nodes[k]) / self.lengths[k], 0.0, 1.0)
        return k, zeta

    def shape_functions(self, x, t=None):
        """Table 2.4 interpolation at ``x`` rotated into global axes.

        Parameters
        ----------
        x : float or array_like
            Positions along the top beam [m].
        t : float or array_like, optional
            Times [s], for error messages only.

        Returns
        -------
        k : ndarray of int
            Top-beam element index of each position.
        Ng, dNg, ddNg : ndarray, shape (..., 3, 12)
            Rows: global x, y, z displacement of the load point in terms of the element's
            12 global DOFs; value [1, m], first [1/m, 1] and second [1/m^2, 1/m]
            derivative along the beam.
        """
        k, zeta = self.locate(x, t)
        shp = np.shape(k)
        kf = np.atleast_1d(k).ravel()
        zf = np.atleast_1d(zeta).ravel()
        N, dN, ddN = shape_functions(zf, self.lengths[kf])
        R = self.R[kf]
        out = [_to_global(A, R).reshape(shp + (3, 12)) for A in (N, dN, ddN)]
        return (k, *out)


def _to_global(A, R):
    """``R^T A T`` for (n, 3, 12) local interpolations and (n, 3, 3) rotations."""
    A4 = A.reshape(-1, 3, 4, 3)
    return np.einsum("nji,njbk,nkl->nibl", R, A4, R, optimize=True).reshape(-1, 3, 12)


def equivalent_nodal_forces(top: TopBeam, x, P, t=None):
    """Equivalent nodal forces ``Ng^T P`` of a moving point force (Eq. 2).

    Parameters
    ----------
    top : TopBeam
        The path.
    x : float or array_like
        Load positions along the top beam [m].
    P : array_like, shape (3,) or (..., 3)
        Force components in global x, y, z [N] (gravity is -y).
    t : float or array_like, optional
        Times [s], for error messages only.

    Returns
    -------
    k : ndarray of int
        Top-beam element index under each load position.
    f : ndarray, shape (..., 12)
        Element nodal forces and moments in global axes [N, N m], statically equivalent
        to ``P`` (they sum to ``P``; their moment about node i is ``(x_s e) x P``).
    """
    P = np.asarray(P, dtype=float)
    if P.shape[-1:] != (3,) or not np.all(np.isfinite(P)):
        raise GantryError("force must be finite with 3 components", field="force", value=P.tolist(),
                          expected="[Fx, Fy, Fz] in N (global axes)")
    k, Ng, _, _ = top.shape_functions(x, t)
    return k, np.einsum("...ij,...i->...j", Ng, np.broadcast_to(P, Ng.shape[:-2] + (3,)))


def weight_force(mass, g=STANDARD_GRAVITY):
    """The weight of a mass as a global force vector (gravity along -y).

    Parameters
    ----------
    mass : float
        Mass [kg], > 0.
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    ndarray, shape (3,)
        ``[0, -m g, 0]`` [N].
    """
    from .errors import check_positive

    m = check_positive("mass", mass, unit="kg")
    g = check_positive("g", g, unit="m/s^2")
    return np.array([0.0, -m * g, 0.0])


def moving_mass_factors(Ng, dNg, ddNg, mass, xd, xdd):
    """Low-rank factors of the moving-mass element (derived, global axes).

    The element blocks are ``m_e = U Vm``, ``c_e = U Vc``, ``k_e = U Vk`` with
    ``U = Ng^T`` (12x3) and::

        Vm = m Ng,   Vc = 2 m x_dot Ng',   Vk = m x_dot^2 Ng'' + m x_ddot Ng'

    Parameters
    ----------
    Ng, dNg, ddNg : ndarray, shape (..., 3, 12)
        Global interpolation and its derivatives along the beam (:meth:`TopBeam.shape_functions`).
    mass : float
        Moving mass [kg].
    xd, xdd : float or array_like
        Trolley speed [m/s] and acceleration [m/s^2] (broadcast over the leading axes).

    Returns
    -------
    U : ndarray, shape (..., 12, 3)
    Vm, Vc, Vk : ndarray, shape (..., 3, 12)
        [kg], [kg/s], [kg/s^2 = N/m] per unit of U.
    """
    m = float(mass)
    xd = np.asarray(xd, dtype=float)[..., None, None]
    xdd = np.asarray(xdd, dtype=float)[..., None, None]
    U = np.swapaxes(Ng, -1, -2)
    Vm = m * Ng
    Vc = (2.0 * m) * xd * dNg
    Vk = m * (xd**2 * ddNg + xdd * dNg)
    return U, Vm, Vc, Vk


def moving_mass_blocks(Ng, dNg, ddNg, mass, xd, xdd):
    """Moving-mass element matrices in global axes.

    ``m_e = m Ng^T Ng`` (mass, Eq. 14 corrected), ``c_e = 2 m x_dot Ng^T Ng'`` (Coriolis,
    Eq. 15 corrected), ``k_e = m x_dot^2 Ng^T Ng'' + m x_ddot Ng^T Ng'`` (centrifugal,
    Eq. 16 corrected, plus the acceleration term of Eq. 12). ``c_e`` and ``k_e`` are not
    symmetric.

    Parameters
    ----------
    Ng, dNg, ddNg : ndarray, shape (..., 3, 12)
        Global interpolation and its derivatives along the beam.
    mass : float
        Moving mass [kg].
    xd, xdd : float or array_like
        Trolley speed [m/s] and acceleration [m/s^2].

    Returns
    -------
    m_e, c_e, k_e : ndarray, shape (..., 12, 12)
        [kg], [kg/s], [N/m].
    """
    U, Vm, Vc, Vk = moving_mass_factors(Ng, dNg, ddNg, mass, xd, xdd)
    return U @ Vm, U @ Vc, U @ Vk


# --------------------------------------------------------------------------------------
# the printed Eq. 14-16, for documentation and the tests that list what differs
# --------------------------------------------------------------------------------------
#: Non-zero entries of the printed Eq. 14 (1-based row, col) -> (k, l): entry m N_k N_l.
#: Eq. 15 and 16 print the same pattern with N_l' and N_l''.
PRINTED_EQ14_PATTERN = {
    (1, 1): (1, 1), (1, 7): (1, 7),
    (2, 2): (2, 2), (2, 6): (2, 6), (2, 8): (2, 8), (2, 12): (2, 12),
    (3, 3): (3, 3), (3, 5): (3, 5), (3, 9): (3, 9), (3, 11): (3, 11),
    (4, 4): (4, 4),
    (5, 1): (5, 3), (5, 5): (5, 5), (5, 9): (5, 9), (5, 11): (5, 11),
    (6, 6): (6, 6), (6, 8): (6, 8), (6, 12): (6, 12),
    (7, 1): (7, 1), (7, 6): (8, 6), (7, 7): (7, 7),
    (8, 2): (8, 2), (8, 8): (8, 8), (8, 12): (8, 12),
    (9, 3): (9, 3), (9, 5): (9, 5), (9, 9): (9, 9), (9, 11): (9, 11),
    (10, 10): (10, 10),
    (11, 3): (11, 3), (11, 5): (11, 5), (11, 9): (11, 9), (11, 11): (11, 11),
    (12, 2): (12, 2), (12, 6): (12, 6), (12, 8): (12, 8), (12, 12): (12, 12),
}
# Eq. 15 and 16 print N5 N1' and N5 N1'' at (5, 1) where Eq. 14 has N5 N3: the same
# misplaced entry with a different (also wrong) pair of functions.
_PRINTED_EQ15_OVERRIDES = {(5, 1): (5, 1)}


def printed_moving_mass_blocks(zeta, L, mass, V, *, pattern=None):
    """The moving-finite-element matrices exactly as printed in Eq. 14-16 (local axes).

    Only for comparison with the derived blocks (tests and ``docs/moving_loads.md``);
    do not simulate with these. Table 2.4 gives one function per DOF, ``N_k``; for the
    torsional DOFs 4 and 10 the print uses the linear functions ``1 - zeta`` and
    ``zeta``; the derivatives are along the element.

    Parameters
    ----------
    zeta : float
        Local coordinate [0..1].
    L : float
        Element length [m].
    mass : float
        Moving mass [kg].
    V : float
        Speed [m/s].
    pattern : dict, optional
        ``{(row, col): (k, l)}`` (1-based) entries ``N_k N_l``; the printed
        :data:`PRINTED_EQ14_PATTERN` by default. Pass a corrected copy to see the effect of
        one correction at a time (Eq. 15 and 16's own (5, 1) entry is used only with the
        printed pattern).

    Returns
    -------
    m, c, k : ndarray, shape (12, 12)
        Eq. 14, 15 and 16 (``m N^T N``, ``2 m V N^T N'``, ``m V^2 N^T N''`` as printed).
    """
    N, dN, ddN = shape_functions(float(zeta), float(L))
    # one function per DOF (Table 2.4), torsion linear
    fn = [np.zeros(12) for _ in range(3)]
    for A, out in zip((N, dN, ddN), fn):
        for row, dofs in ((0, (0, 6)), (1, (1, 5, 7, 11)), (2, (2, 4, 8, 10))):
            out[list(dofs)] = A[row, list(dofs)]
    z = float(zeta)
    fn[0][3], fn[0][9] = 1.0 - z, z
    fn[1][3], fn[1][9] = -1.0 / L, 1.0 / L
    fn[2][3] = fn[2][9] = 0.0
    mats = []
    for d, scale in ((0, mass), (1, 2.0 * mass * V), (2, mass * V**2)):
        M = np.zeros((12, 12))
        pat = PRINTED_EQ14_PATTERN if pattern is None else pattern
        for (r, c), (kk, ll) in pat.items():
            if d >= 1 and pattern is None and (r, c) in _PRINTED_EQ15_OVERRIDES:
                kk, ll = _PRINTED_EQ15_OVERRIDES[(r, c)]
            M[r - 1, c - 1] = fn[0][kk - 1] * fn[d][ll - 1]
        mats.append(scale * M)
    return tuple(mats)
