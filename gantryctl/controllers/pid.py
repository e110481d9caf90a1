"""Discrete PID crane control: a position loop and an anti-sway loop, summed (thesis Fig. 6.9).

Thesis Eq. 40 is the textbook PID ``u = K_p e + K_i int e dt + K_d de/dt``; chapter 6 uses
two of them (Fig. 6.9): one on the trolley position error ``e_x = r - x_T`` and one on the
swing angle ``theta``; their outputs are added and sent to the plant. This module gives

* :class:`PIDCraneController`: the sampled controller (Controller protocol of
  :mod:`gantryctl.controllers.base`) with derivative on measurement through a first-order
  filter, back-calculation or clamping anti-windup, actuator saturation and a rate limit;
  :meth:`PIDCraneController.to_statespace` is its linear (unsaturated) discrete-time
  state-space form for closed-loop analysis with ``control.feedback``;
* the thesis gains (:func:`thesis_gains`, Table 6.4 with the scaling ``G``) and a design
  by discrete pole placement on the rigid planar crane (:func:`place_pid`,
  :func:`tuned_pid`);
* the analysis tools used to decide which reading of the thesis gains is stable:
  the closed-form characteristic polynomial of the rigid planar crane under the two loops
  (:func:`rigid_characteristic_polynomial`), the Routh array (:func:`routh_array`,
  :func:`routh_sign_changes`) and a velocity-servo drive model for the ``v_x`` input
  (:func:`velocity_servo`).

Sign convention of the anti-sway loop: the payload hangs at ``x_p = x_T + l sin(theta)``
(eom), so a force along ``+theta_dot`` damps the swing. The anti-sway loop's "error" is
therefore ``e_theta = theta - 0`` and its output is *added*: ``u = C_x(r - x_T) +
C_theta(theta)``. With ``e_theta = -theta`` the loop would pump the swing.

See ``docs/control_pid_lqr.md`` for the analysis of the thesis gains and the tuned design.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import GantryError, check_positive
from .base import DEFAULT_SENSORS, INPUT_NAMES

__all__ = [
    "PIDGains",
    "THESIS_GAINS",
    "THESIS_SCALING",
    "thesis_gains",
    "PIDCraneController",
    "rigid_characteristic_polynomial",
    "routh_array",
    "routh_sign_changes",
    "velocity_servo",
    "rigid_crane_plant",
    "place_pid",
    "transfer_reference",
    "tuned_pid",
]

_UNITS = {"f_x": "N", "a_x": "m/s^2", "v_x": "m/s"}


@dataclasses.dataclass(frozen=True)
class PIDGains:
    """Gains of one PID loop, ``u = kp e + ki int e dt + kd de/dt``.

    Units follow the loop and the plant input: for the position loop with a force input
    ``kp`` [N/m], ``ki`` [N/(m s)], ``kd`` [N s/m]; for the anti-sway loop [N/rad],
    [N/(rad s)], [N s/rad]; with ``a_x`` or ``v_x`` replace N by m/s^2 or m/s.

    Parameters
    ----------
    kp : float
        Proportional gain.
    ki : float
        Integral gain.
    kd : float
        Derivative gain.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0

    def __post_init__(self):
        for name in ("kp", "ki", "kd"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise GantryError("must be a number", field=name, value=v, expected="a finite gain") from None
            if not math.isfinite(v):
                raise GantryError("must be finite", field=name, value=v, expected="a finite gain")
            object.__setattr__(self, name, v)

    def scaled(self, factor):
        """All three gains times ``factor``.

        Parameters
        ----------
        factor : float
            Scale [-].

        Returns
        -------
        PIDGains
        """
        f = float(factor)
        return PIDGains(self.kp * f, self.ki * f, self.kd * f)


#: Thesis Table 6.4: the same PID gains for the position and the anti-sway loop.
THESIS_GAINS = PIDGains(320.0, 0.25, 0.05)
#: Thesis Sec. 6.2.2: scaling factors ``G = {G1, G2, G3}``.
THESIS_SCALING = (0.8, 0.05, 0.2)


def thesis_gains(scaled=True):
    """The thesis' PID gains (Table 6.4) for the position and the anti-sway loop.

    The thesis gives one gain set for both loops and three scaling factors
    ``G = {0.8, 0.05, 0.2}`` "for each controller"; its Fig. 6.9 is not in the text. Read
    like the PD-fuzzy structure of Fig. 6.3 (input scalings, then an output scaling),
    ``G1`` scales the position error, ``G2`` the swing angle and ``G3`` the summed
    output, so the effective gains are ``G1 G3 K`` and ``G2 G3 K``.

    Parameters
    ----------
    scaled : bool, optional
        Apply the scaling (default) or return Table 6.4 as printed for both loops.

    Returns
    -------
    position, sway : PIDGains
        Effective gains of the position loop and of the anti-sway loop.
    """
    if not scaled:
        return THESIS_GAINS, THESIS_GAINS
    g1, g2, g3 = THESIS_SCALING
    return THESIS_GAINS.scaled(g1 * g3), THESIS_GAINS.scaled(g2 * g3)


def _gains(x, field):
    if isinstance(x, PIDGains):
        return x
    if x is None:
        return PIDGains(0.0, 0.0, 0.0)
    try:
        vals = [float(v) for v in x]
    except (TypeError, ValueError):
        raise GantryError("give PIDGains or (kp, ki, kd)", field=field, value=x, expected="PIDGains or 3 numbers") from None
    if len(vals) != 3:
        raise GantryError("give three gains (kp, ki, kd)", field=field, value=x, expected="3 numbers")
    return PIDGains(*vals)


class PIDCraneController:
    """Sampled position + anti-sway PID with filtered derivative, anti-windup and saturation.

    At each sample ``t_k = k Ts`` with measurements ``y_k``:

    * errors ``e_x = r(t_k) - x_T`` and ``e_theta = theta`` (see the module notes for the
      sign);
    * proportional part ``kp e``;
    * integral part ``I_k`` (forward Euler: ``I_{k+1} = I_k + Ts ki e_k`` plus the
      anti-windup correction);
    * derivative on the measurement (no kick on reference steps), through the first-order
      filter ``1 / (1 + Tf s)`` discretised by backward Euler, ``a = Tf / (Tf + Ts)``:
      ``derivative="sensor"`` filters the measured rate,
      ``D_k = a D_{k-1} + (1 - a) kd sigma m_dot_k``; ``derivative="difference"`` filters
      the backward difference of the measurement,
      ``D_k = a D_{k-1} + kd sigma (m_k - m_{k-1}) / (Tf + Ts)`` (``sigma = -1`` for
      ``x_T``, ``+1`` for ``theta``);
    * ``v = u_offset + sum of both loops``; ``u`` is ``v`` limited to ``|u| <= u_max`` and
      to ``|u_k - u_{k-1}| <= rate_max Ts``.

    Anti-windup: ``"back-calculation"`` adds ``Ts (u_k - v_k) / Tt`` to each integrator
    (Astrom & Hagglund; default ``Tt = sqrt(Ti Td)`` with ``Ti = kp/ki``, ``Td = kd/kp``,
    or ``Ti`` if ``kd = 0``); ``"clamping"`` skips a loop's integration while the output is
    limited and that loop's increment would push further into the limit (conditional
    integration); ``"none"`` integrates always.

    Parameters
    ----------
    position : PIDGains or sequence of float
        Gains of the position loop ``(kp, ki, kd)`` (units: see :class:`PIDGains`).
    sway : PIDGains or sequence of float or None
        Gains of the anti-sway loop; ``None`` for no anti-sway loop.
    sample_time : float
        Sample time ``Ts`` [s], > 0.
    input : {"f_x", "a_x", "v_x"}, optional
        The plant input driven: force [N], acceleration command [m/s^2] or velocity
        command [m/s].
    reference : float or callable or loads.Trajectory, optional
        Trolley position reference ``r`` [m]: a number, ``r(t)``, or a
        :class:`~gantryctl.loads.Trajectory` (its position; its speed feeds the setpoint
        weight). Settable later via the ``reference`` attribute.
    setpoint_weights : (float, float), optional
        Weights ``(b, c)`` in [0, 1] of the reference in the position loop's proportional
        and derivative parts: ``kp (b r - x_T)`` and ``kd (c r_dot - x_T_dot)`` (2-DOF PID,
        Astrom & Hagglund); the integral always acts on ``r - x_T``. ``(1, 0)`` (default)
        is the PID with derivative on measurement; ``c > 0`` needs ``derivative="sensor"``
        and a constant or :class:`~gantryctl.loads.Trajectory` reference (for ``r_dot``).
    sensors : sequence of str, optional
        Measurement names, the order of ``y``; must contain ``x_T`` and ``theta`` (and
        ``x_T_dot``, ``theta_dot`` for ``derivative="sensor"``).
    derivative : {"sensor", "difference"}, optional
        Derivative from the measured rates (default) or from differences of the
        positions.
    filter_time : float, optional
        Derivative filter time constant ``Tf`` [s] (>= 0; 0: no filter).
    filter_n : float, optional
        Alternatively ``Tf = Td / N = kd / (kp N)`` per loop (> 0). Give at most one of
        ``filter_time`` and ``filter_n``; neither means no filter.
    u_max : float, optional
        Actuator limit ``|u| <= u_max`` in the input's unit (> 0); ``None``: unlimited.
    rate_max : float, optional
        Rate limit ``|u_k - u_{k-1}| <= rate_max Ts`` [input unit / s] (> 0).
    anti_windup : {"back-calculation", "clamping", "none"}, optional
        Anti-windup scheme.
    tracking_time : float, optional
        Back-calculation tracking time ``Tt`` [s] (> 0) for both loops; default per loop
        as above.
    u_offset : float, optional
        Constant added to the output before the limits (a trim input, e.g. the holding
        force ``f_x0`` [N]); not part of :meth:`to_statespace`.
    """

    def __init__(self, position, sway=None, *, sample_time, input="f_x", reference=0.0, sensors=DEFAULT_SENSORS,
                 derivative="sensor", filter_time=None, filter_n=None, u_max=None, rate_max=None,
                 anti_windup="back-calculation", tracking_time=None, u_offset=0.0, setpoint_weights=(1.0, 0.0)):
        self.position = _gains(position, "position")
        self.sway = _gains(sway, "sway")
        self.sample_time = check_positive("sample_time", sample_time, unit="s")
        if input not in INPUT_NAMES:
            raise GantryError("unknown input", field="input", value=input, expected="one of " + ", ".join(INPUT_NAMES))
        self.inputs = (input,)
        self.sensors = tuple(sensors) if not isinstance(sensors, str) else (sensors,)
        if derivative not in ("sensor", "difference"):
            raise GantryError("unknown derivative source", field="derivative", value=derivative,
                              expected="'sensor' or 'difference'")
        self.derivative = derivative
        need = ["x_T", "theta"] + (["x_T_dot", "theta_dot"] if derivative == "sensor" else [])
        for nm in need:
            if nm not in self.sensors:
                raise GantryError(f"sensor {nm!r} missing (needed by derivative={derivative!r})", field="sensors",
                                  value=self.sensors, expected="names including " + ", ".join(need))
        self._idx = {nm: self.sensors.index(nm) for nm in need}
        if filter_time is not None and filter_n is not None:
            raise GantryError("give filter_time or filter_n, not both", field="filter_n", value=filter_n,
                              expected="None when filter_time is given")
        self.filter_time = (0.0, 0.0)
        if filter_time is not None:
            tf = float(filter_time)
            if not math.isfinite(tf) or tf < 0:
                raise GantryError("must be >= 0", field="filter_time", value=filter_time, expected=">= 0 s")
            self.filter_time = (tf, tf)
        elif filter_n is not None:
            n = check_positive("filter_n", filter_n)
            self.filter_time = tuple((g.kd / (g.kp * n) if g.kp != 0 and g.kd != 0 else 0.0)
                                     for g in (self.position, self.sway))
            self.filter_time = tuple(abs(x) for x in self.filter_time)
        self.u_max = None if u_max is None else check_positive("u_max", u_max, unit=_UNITS[input])
        self.rate_max = None if rate_max is None else check_positive("rate_max", rate_max, unit=_UNITS[input] + "/s")
        if anti_windup not in ("back-calculation", "clamping", "none"):
            raise GantryError("unknown anti-windup scheme", field="anti_windup", value=anti_windup,
                              expected="'back-calculation', 'clamping' or 'none'")
        self.anti_windup = anti_windup
        self.tracking_time = tuple(self._tt(g, tracking_time) for g in (self.position, self.sway))
        self.u_offset = float(u_offset)
        try:
            b, c = (float(w) for w in setpoint_weights)
        except (TypeError, ValueError):
            raise GantryError("give two weights (b, c)", field="setpoint_weights", value=setpoint_weights,
                              expected="two numbers in [0, 1]") from None
        if not (0.0 <= b <= 1.0 and 0.0 <= c <= 1.0):
            raise GantryError("weights must be in [0, 1]", field="setpoint_weights", value=(b, c), expected="0..1")
        if c and derivative != "sensor":
            raise GantryError("a derivative setpoint weight needs the measured rates", field="setpoint_weights",
                              value=(b, c), expected="c = 0 with derivative='difference'")
        self.setpoint_weights = (b, c)
        self.reference = reference
        self.reset()

    @staticmethod
    def _tt(g, given):
        if given is not None:
            return check_positive("tracking_time", given, unit="s")
        if g.ki == 0 or g.kp == 0:
            return math.inf if g.ki == 0 else 1.0
        ti = abs(g.kp / g.ki)
        td = abs(g.kd / g.kp)
        return math.sqrt(ti * td) if td > 0 else ti

    # -- protocol -------------------------------------------------------------------------
    def reset(self):
        """Clear integrators, filter memories and the last output (before a run)."""
        self.integrators = np.zeros(2)
        self._dstate = np.zeros(2)
        self._mprev = None
        self.last_u = None

    def _r(self, t):
        """Reference position [m] and speed [m/s] at ``t``."""
        from ..loads import Trajectory

        r = self.reference
        if isinstance(r, Trajectory):
            x, v, _ = r.evaluate(np.array([float(t)]))
            return float(x[0]), float(v[0])
        if callable(r):
            if self.setpoint_weights[1]:
                raise GantryError("a setpoint weight needs the reference speed", field="reference",
                                  value=type(r).__name__, expected="a number or a loads.Trajectory")
            return float(r(t)), 0.0
        return float(r), 0.0

    def _alpha(self, j):
        tf = self.filter_time[j]
        return tf / (tf + self.sample_time)

    def __call__(self, t, y):
        """Input at sample time ``t`` [s] from measurements ``y`` (ordered as ``sensors``).

        Parameters
        ----------
        t : float
            Sample time [s].
        y : array_like
            Measurements [SI], ordered as :attr:`sensors`.

        Returns
        -------
        numpy.ndarray
            ``(u,)`` in the unit of :attr:`inputs` ``[0]``.
        """
        y = np.asarray(y, dtype=float).ravel()
        if y.size != len(self.sensors):
            raise GantryError("wrong number of measurements", field="y", value=y.size,
                              expected=f"{len(self.sensors)} ({', '.join(self.sensors)})")
        Ts = self.sample_time
        m = np.array([y[self._idx["x_T"]], y[self._idx["theta"]]])
        sigma = np.array([-1.0, 1.0])
        r, rdot = self._r(t)
        e = np.array([r - m[0], m[1]])
        gains = (self.position, self.sway)
        kp = np.array([g.kp for g in gains])
        ki = np.array([g.ki for g in gains])
        kd = np.array([g.kd for g in gains])
        a = np.array([self._alpha(0), self._alpha(1)])
        if self.derivative == "sensor":
            md = np.array([y[self._idx["x_T_dot"]] - self.setpoint_weights[1] * rdot, y[self._idx["theta_dot"]]])
            D = a * self._dstate + (1 - a) * kd * sigma * md
        else:
            mprev = m if self._mprev is None else self._mprev
            tf = np.array(self.filter_time)
            D = a * self._dstate + kd * sigma * (m - mprev) / (tf + Ts)
        ep = np.array([self.setpoint_weights[0] * r - m[0], m[1]])
        parts = kp * ep + self.integrators + D
        v = self.u_offset + float(parts.sum())
        u = v
        if self.rate_max is not None:
            prev = self.u_offset if self.last_u is None else self.last_u
            u = min(max(u, prev - self.rate_max * Ts), prev + self.rate_max * Ts)
        if self.u_max is not None:
            u = min(max(u, -self.u_max), self.u_max)
        inc = Ts * ki * e
        if self.anti_windup == "back-calculation":
            tt = np.array(self.tracking_time)
            corr = np.where(ki != 0, Ts * (u - v) / tt, 0.0)
            self.integrators = self.integrators + inc + corr
        elif self.anti_windup == "clamping":
            limited = u != v
            push = np.sign(inc) == np.sign(v - u)
            self.integrators = self.integrators + np.where(limited & push, 0.0, inc)
        else:
            self.integrators = self.integrators + inc
        self._dstate = D
        self._mprev = m
        self.last_u = u
        return np.array([u])

    # -- linear form ----------------------------------------------------------------------
    def to_statespace(self, reference=True):
        """The controller's linear discrete-time state-space form (no limits, no offset).

        Same recursions as :meth:`__call__` without saturation, rate limit, anti-windup
        and ``u_offset``. States: ``I_x, I_theta`` (integrators, if ``ki != 0``), the
        derivative filter memories ``D_x, D_theta`` (if filtered or differenced) and the
        previous measurements ``x_T_prev, theta_prev`` (``derivative="difference"``).

        Parameters
        ----------
        reference : bool, optional
            Include the reference ``r`` [m] as the first input (default; followed by its
            speed ``r_dot`` [m/s] when the derivative weight ``c > 0``). Without it the
            inputs are the sensors only, for ``control.feedback(plant, ctrl, sign=1)``
            (the controller carries its own signs: ``u = C(r - x_T) + C_theta theta``).

        Returns
        -------
        control.StateSpace
            ``dt = sample_time``; inputs ``("r",) + sensors`` (or ``sensors``), output
            ``inputs[0]``.
        """
        import control

        Ts = self.sample_time
        ny = len(self.sensors)
        nref = (2 if self.setpoint_weights[1] else 1) if reference else 0
        nin = ny + nref
        off = nref
        rows_A, rows_B, C, D = [], [], [], np.zeros(nin)
        names = []

        def col(name):
            v = np.zeros(nin)
            v[off + self.sensors.index(name)] = 1.0
            return v

        rvec = np.zeros(nin)
        if reference:
            rvec[0] = 1.0
        meas = {0: "x_T", 1: "theta"}
        rate = {0: "x_T_dot", 1: "theta_dot"}
        sigma = (-1.0, 1.0)
        # error vectors (row over the inputs)
        err = {0: rvec - col("x_T"), 1: col("theta")}
        states = []  # (name, kind, loop)
        for j, g in enumerate((self.position, self.sway)):
            if g.ki != 0:
                states.append((f"I_{meas[j]}", "I", j))
        for j, g in enumerate((self.position, self.sway)):
            if g.kd != 0 and (self.derivative == "difference" or self.filter_time[j] > 0):
                states.append((f"D_{meas[j]}", "D", j))
                if self.derivative == "difference":
                    states.append((f"{meas[j]}_prev", "M", j))
        n = len(states)
        A = np.zeros((n, n))
        B = np.zeros((n, nin))
        Cr = np.zeros(n)
        pos = {(k, j): i for i, (_, k, j) in enumerate(states)}
        perr = {0: self.setpoint_weights[0] * rvec - col("x_T"), 1: col("theta")}
        for j, g in enumerate((self.position, self.sway)):
            D += g.kp * perr[j]
            if ("I", j) in pos:
                i = pos[("I", j)]
                A[i, i] = 1.0
                B[i] += Ts * g.ki * err[j]
                Cr[i] += 1.0
            if g.kd == 0:
                continue
            a = self._alpha(j)
            # D_k = a z + (row) . inputs (+ w terms)
            zrow = np.zeros(n)
            urow = np.zeros(nin)
            if self.derivative == "sensor":
                urow = (1 - a) * g.kd * sigma[j] * col(rate[j])
                if j == 0 and nref == 2:
                    urow[1] += (1 - a) * g.kd * self.setpoint_weights[1]
                if ("D", j) in pos:
                    zrow[pos[("D", j)]] = a
            else:
                b = g.kd * sigma[j] / (self.filter_time[j] + Ts)
                zrow[pos[("D", j)]] = a
                zrow[pos[("M", j)]] = -b
                urow = b * col(meas[j])
                im = pos[("M", j)]
                B[im] = col(meas[j])
            if ("D", j) in pos:
                i = pos[("D", j)]
                A[i] = zrow
                B[i] = urow
            Cr += zrow
            D += urow
        sys = control.ss(A, B, Cr.reshape(1, -1), D.reshape(1, -1), dt=Ts,
                         inputs=["r", "r_dot"][:nref] + list(self.sensors),
                         outputs=[self.inputs[0]], states=[s[0] for s in states] or None,
                         name="pid")
        return sys


# ----------------------------------------------------------------------------------------
# analysis: closed-form characteristic polynomial, Routh
# ----------------------------------------------------------------------------------------
def rigid_characteristic_polynomial(position, sway, crane, input="f_x", tau_v=None):
    """Closed-loop characteristic polynomial of the rigid planar crane under the two loops.

    Continuous time, ideal PIDs (no filter, no sampling), derivative on measurement (the
    poles do not depend on where the derivative acts). Linearised rigid planar crane with
    cable length ``rho = l_p + m_p g / k`` (the static stretch) and ``M = m_T + m_p``:
    ``M x'' + m_p rho theta'' = f``, ``x'' + rho theta'' + g theta = 0``. With
    ``u = C_x (r - x) + C_theta theta``, ``C = kp + ki/s + kd s``:

    * ``f_x``: ``m_T rho s^5 + (kd rho + kd_t) s^4 + (M g + kp rho + kp_t) s^3
      + (kd g + ki rho + ki_t) s^2 + kp g s + ki g``;
    * ``a_x`` (``x'' = a``): the same with ``m_T = M = 1``;
    * ``v_x`` through the servo ``x'' = (v - x') / tau_v``: ``tau_v rho s^5
      + (rho (1 + kd) + kd_t) s^4 + (tau_v g + kp rho + kp_t) s^3
      + (g (1 + kd) + ki rho + ki_t) s^2 + kp g s + ki g``.

    An integral in the anti-sway loop (``ki_t != 0``) adds one more closed-loop
    eigenvalue, exactly at ``s = 0`` whatever the gains: the pendulum equation holds for
    any input, so ``x_T_dot + rho theta_dot + g int theta dt`` (the payload's horizontal
    speed plus ``g`` times the integrator's input) is conserved. That mode is neutral
    (bounded), it is not in the polynomial returned.

    Parameters
    ----------
    position, sway : PIDGains or sequence of float
        Loop gains (``_t``: anti-sway loop); ``sway=None`` for none.
    crane : CraneParams
        Crane parameters (``m_T`` [kg], ``m_p`` [kg], ``l_p`` [m], ``k`` [N/m], ``g``
        [m/s^2]).
    input : {"f_x", "a_x", "v_x"}, optional
        What the controller output drives.
    tau_v : float, optional
        Velocity-servo time constant [s] (``v_x`` only; > 0).

    Returns
    -------
    numpy.ndarray
        Coefficients, highest power first (degree 5).
    """
    P, S = _gains(position, "position"), _gains(sway, "sway")
    g = crane.g
    rho = crane.l_p + crane.m_p * g / crane.k
    if input in ("f_x", "a_x"):
        mT, M = (crane.m_T, crane.m_T + crane.m_p) if input == "f_x" else (1.0, 1.0)
        return np.array([mT * rho, P.kd * rho + S.kd, M * g + P.kp * rho + S.kp,
                         P.kd * g + P.ki * rho + S.ki, P.kp * g, P.ki * g])
    if input == "v_x":
        tau = check_positive("tau_v", tau_v, unit="s")
        return np.array([tau * rho, rho * (1 + P.kd) + S.kd, tau * g + P.kp * rho + S.kp,
                         g * (1 + P.kd) + P.ki * rho + S.ki, P.kp * g, P.ki * g])
    raise GantryError("unknown input", field="input", value=input, expected="one of " + ", ".join(INPUT_NAMES))


def routh_array(coeffs, eps=1e-12):
    """The Routh array of a real polynomial.

    A zero in the first column (with a non-zero row) is replaced by ``eps`` times the
    largest coefficient (the epsilon method); an all-zero row by the derivative of the
    auxiliary polynomial.

    Parameters
    ----------
    coeffs : array_like
        Coefficients, highest power first; the leading one non-zero.
    eps : float, optional
        Relative replacement of a zero pivot.

    Returns
    -------
    numpy.ndarray
        Shape ``(n + 1, ceil((n + 1) / 2))`` for degree ``n``.
    """
    c = np.trim_zeros(np.asarray(coeffs, dtype=float).ravel(), "f")
    if c.size < 2 or not np.all(np.isfinite(c)):
        raise GantryError("need a finite polynomial of degree >= 1", field="coeffs", value=list(c),
                          expected="at least two finite coefficients, the first non-zero")
    n = c.size - 1
    w = (n + 2) // 2
    R = np.zeros((n + 1, w))
    R[0, :len(c[0::2])] = c[0::2]
    R[1, :len(c[1::2])] = c[1::2]
    tiny = eps * np.max(np.abs(c))
    for i in range(2, n + 1):
        if np.all(np.abs(R[i - 1]) <= tiny):
            # auxiliary polynomial from row i-2: degree n - i + 2, powers step 2
            deg = n - i + 2
            powers = deg - 2 * np.arange(w)
            R[i - 1] = np.where(powers > 0, R[i - 2] * powers, 0.0)
        if abs(R[i - 1, 0]) <= tiny:
            R[i - 1, 0] = tiny
        for j in range(w - 1):
            R[i, j] = (R[i - 1, 0] * R[i - 2, j + 1] - R[i - 2, 0] * R[i - 1, j + 1]) / R[i - 1, 0]
    return R


def routh_sign_changes(coeffs, eps=1e-12):
    """Sign changes in the first column of the Routh array (roots in the right half-plane).

    Parameters
    ----------
    coeffs : array_like
        Polynomial coefficients, highest power first.
    eps : float, optional
        See :func:`routh_array`.

    Returns
    -------
    int
    """
    col = routh_array(coeffs, eps)[:, 0]
    s = np.sign(col)
    return int(np.sum(s[1:] != s[:-1]))


# ----------------------------------------------------------------------------------------
# plants for design and analysis
# ----------------------------------------------------------------------------------------
def velocity_servo(sys, tau_v):
    """An acceleration-input plant driven through a velocity servo (``v_x`` input).

    The drive is modelled as ``x_T'' = a_x = (v_x - x_T_dot) / tau_v`` (a first-order
    velocity loop of time constant ``tau_v``), the assumption under which the thesis gains
    are analysed as a velocity command.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous plant with input ``a_x`` and a state ``x_T_dot`` (from
        ``trolley="acceleration"``).
    tau_v : float
        Servo time constant [s] (> 0).

    Returns
    -------
    control.StateSpace
        Same states and outputs, input ``v_x`` [m/s].
    """
    import control

    tau = check_positive("tau_v", tau_v, unit="s")
    if list(sys.input_labels) != ["a_x"] or "x_T_dot" not in sys.state_labels:
        raise GantryError("need a plant with the single input a_x and a state x_T_dot", field="sys",
                          value=list(sys.input_labels), expected="trolley='acceleration', inputs ('a_x',)")
    i = list(sys.state_labels).index("x_T_dot")
    A, B = np.array(sys.A), np.array(sys.B)
    A = A - (B / tau) @ np.eye(A.shape[0])[[i]]
    return control.ss(A, B / tau, sys.C, sys.D, states=list(sys.state_labels), inputs=["v_x"],
                      outputs=list(sys.output_labels), name=f"{sys.name}_vservo")


def rigid_crane_plant(crane, input="a_x", outputs=DEFAULT_SENSORS):
    """The linear rigid planar crane (rigid frame, rigid cable) from the reduced plant.

    Parameters
    ----------
    crane : CraneParams
        Crane parameters.
    input : {"f_x", "a_x"}, optional
        Drive force [N] or acceleration command [m/s^2].
    outputs : sequence of str, optional
        Output names.

    Returns
    -------
    control.StateSpace
        States ``(x_T, theta, x_T_dot, theta_dot)``.
    """
    from ..linearize import linearize
    from ..reduce import ReducedPlant

    if input not in ("f_x", "a_x"):
        raise GantryError("the rigid linear plant takes a force or an acceleration", field="input", value=input,
                          expected="'f_x' or 'a_x'")
    plant = ReducedPlant(None, crane, planar=True, rigid_cable=True,
                         trolley="force" if input == "f_x" else "acceleration", outputs=outputs)
    return linearize(plant, 0.0)


def place_pid(sys, poles, sample_time):
    """Position + anti-sway PID gains by discrete pole placement on the rigid crane.

    The two loops with measured rates and no filter are the state feedback
    ``u = -K z`` of ``z = (x_T - r, theta, x_T_dot, theta_dot, xi)`` with the integrator
    ``xi_{k+1} = xi_k + Ts (x_T - r)``: ``kp = K[x_T]``, ``kd = K[x_T_dot]``,
    ``ki = K[xi]``, ``kp_theta = -K[theta]``, ``kd_theta = -K[theta_dot]``
    (``ki_theta = 0``). ``K`` places the closed-loop poles of the ZOH-discretised plant
    plus integrator at ``exp(p Ts)`` (``control.place``).

    Parameters
    ----------
    sys : control.StateSpace
        Continuous rigid planar plant with states ``(x_T, theta, x_T_dot, theta_dot)``
        and one input (see :func:`rigid_crane_plant`).
    poles : sequence of complex
        Five continuous-time closed-loop poles [1/s] (complex ones in conjugate pairs).
    sample_time : float
        ``Ts`` [s], > 0.

    Returns
    -------
    position, sway : PIDGains
    """
    import control

    Ts = check_positive("sample_time", sample_time, unit="s")
    names = list(sys.state_labels)
    if sorted(names) != sorted(["x_T", "theta", "x_T_dot", "theta_dot"]) or sys.ninputs != 1:
        raise GantryError("need the rigid planar crane (4 states, one input)", field="sys", value=names,
                          expected="states x_T, theta, x_T_dot, theta_dot (rigid_crane_plant)")
    p = np.asarray(poles, dtype=complex).ravel()
    if p.size != 5 or np.any(p.real >= 0):
        raise GantryError("need five stable continuous poles", field="poles", value=p.tolist(),
                          expected="5 poles with Re p < 0")
    d = control.c2d(sys, Ts, "zoh")
    Ad, Bd = np.array(d.A), np.array(d.B)
    ix = names.index("x_T")
    Aa = np.zeros((5, 5))
    Aa[:4, :4] = Ad
    Aa[4, :4] = Ts * np.eye(4)[ix]
    Aa[4, 4] = 1.0
    Ba = np.vstack([Bd, [[0.0]]])
    K = np.real(control.place(Aa, Ba, np.exp(p * Ts))).ravel()
    k = {nm: K[i] for i, nm in enumerate(names)}
    return (PIDGains(k["x_T"], K[4], k["x_T_dot"]), PIDGains(-k["theta"], 0.0, -k["theta_dot"]))


def _pendulum_period(crane):
    return 2.0 * math.pi / math.sqrt(crane.g / (crane.l_p + crane.m_p * crane.g / crane.k))


def _tuned_poles(crane, a, zeta):
    w = 2.0 * math.pi / _pendulum_period(crane)
    wd = w * math.sqrt(1 - zeta**2)
    return np.array([-a, -a * 1.1, -a * 1.2, -zeta * w + 1j * wd, -zeta * w - 1j * wd])


def transfer_reference(crane=None, *, x0=0.0, distance=12.0, v_max=2.0):
    """The reference trajectory of the tuned design: a trapezoid timed to the swing period.

    Accelerate and decelerate each over one pendulum period ``T_p = 2 pi sqrt(rho / g)``
    (``rho = l_p + m_p g / k``; the swing of a pendulum whose pivot follows the profile
    then ends each ramp at rest, like a two-impulse shaper), coasting at ``v_max``
    between.

    Parameters
    ----------
    crane : CraneParams, optional
        Default ``load_crane_params(variant="chapter6")`` (``T_p = 2.014 s``).
    x0 : float, optional
        Start position [m].
    distance : float, optional
        Travel [m] (signed).
    v_max : float, optional
        Coasting speed magnitude [m/s] (> 0); reduced if the ramps alone exceed the
        distance.

    Returns
    -------
    gantryctl.loads.Trapezoidal
    """
    from ..linearize import load_crane_params
    from ..loads import Trapezoidal

    crane = load_crane_params(variant="chapter6") if crane is None else crane
    v = check_positive("v_max", v_max, unit="m/s")
    d = float(distance)
    if not math.isfinite(d) or d == 0:
        raise GantryError("must be finite and non-zero", field="distance", value=distance, expected="!= 0 m")
    tp = _pendulum_period(crane)
    v = min(v, abs(d) / tp)
    return Trapezoidal(float(x0), math.copysign(v, d), tp, abs(d) / v - tp, tp)


def tuned_pid(crane=None, *, sample_time=0.01, a=3.0, zeta=0.7, u_max=1.0, setpoint_weights=(0.0, 0.0), **kwargs):
    """The PID tuned on the linear plant for the chapter 6 transfer (acceleration input).

    Discrete pole placement (:func:`place_pid`) on the rigid planar crane with input
    ``a_x``: trolley and integrator poles at ``-a, -1.1 a, -1.2 a`` [1/s] (real), the
    swing pair at ``omega_p = 2 pi / T_p`` (the pendulum with its pivot driven) with
    damping ``zeta``. The reference enters through the integral only (``I-PD``,
    ``setpoint_weights=(0, 0)``), which keeps the controller's zeros out of the response
    to the reference: tracking :func:`transfer_reference` it does not overshoot.
    ``|a_x| <= u_max`` is the thesis' ``|x_T''| <= 1 m/s^2``. ``a = 3 1/s`` came out of a
    search on the 12 m transfer with the flexible linear plant at mid-span
    (docs/control_pid_lqr.md).

    Parameters
    ----------
    crane : CraneParams, optional
        Default ``load_crane_params(variant="chapter6")``.
    sample_time : float, optional
        ``Ts`` [s].
    a : float, optional
        Trolley pole magnitude [1/s] (> 0).
    zeta : float, optional
        Swing damping ratio [-] in (0, 1).
    u_max : float, optional
        Acceleration limit [m/s^2].
    setpoint_weights : (float, float), optional
        See :class:`PIDCraneController`.
    **kwargs
        Further :class:`PIDCraneController` arguments (``reference``, ``anti_windup``, ...).

    Returns
    -------
    PIDCraneController
    """
    from ..linearize import load_crane_params

    crane = load_crane_params(variant="chapter6") if crane is None else crane
    a = check_positive("a", a, unit="1/s")
    if not 0 < float(zeta) < 1:
        raise GantryError("must be in (0, 1)", field="zeta", value=zeta, expected="0 < zeta < 1")
    pos, sway = place_pid(rigid_crane_plant(crane, "a_x"), _tuned_poles(crane, a, zeta), sample_time)
    kwargs.setdefault("anti_windup", "back-calculation")
    return PIDCraneController(pos, sway, sample_time=sample_time, input="a_x", u_max=u_max,
                              setpoint_weights=setpoint_weights, **kwargs)
