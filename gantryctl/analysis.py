"""Post-processing of responses: spectra, dominant frequencies, DAF (no plotting).

Spectra use a Hann window. Peak frequencies are refined below the bin spacing with
**Grandke's two-bin interpolation for the Hann window** (Grandke, IEEE Trans. Instrum.
Meas. 32 (1983) 350): with ``k`` the peak bin and ``alpha = |X_{k+-1}| / |X_k|`` for the
larger neighbour, the offset is ``delta = +-(2 alpha - 1) / (alpha + 1)`` bins. It is exact
for an isolated complex tone; for real signals the bias comes only from the other
components' leakage (Hann sidelobes fall as 1/k^3), below 1e-3 bin for a tone 10 bins
from DC in a record of a few hundred samples or more. The amplitude is corrected for the
window's scalloping loss at that offset.

DAF follows the thesis (Sec. 5.6, after ref. [44]): the absolute maximum dynamic
displacement over the absolute maximum static displacement, per direction.

Transfer metrics (:func:`transfer_metrics`, :class:`TransferMetrics`) summarise a
closed-loop trolley transfer from plain arrays; their exact definitions, including the
thesis' "steady-state swing error" (the residual swing amplitude from the pendulum's
energy after the trolley has arrived), are in ``docs/metrics.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import GantryError, check_finite, check_positive

__all__ = ["Peak", "spectrum", "dominant_frequencies", "peak_frequency", "daf", "summarize",
           "TransferMetrics", "transfer_metrics", "format_metrics_table"]


@dataclass(frozen=True)
class Peak:
    """A spectral peak.

    Attributes
    ----------
    frequency : float
        Interpolated frequency [Hz].
    amplitude : float
        Amplitude of the sinusoid (same unit as the signal), scalloping-corrected.
    bin : int
        Index of the peak bin.
    """

    frequency: float
    amplitude: float
    bin: int


def _signal(y, dt, detrend):
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or y.size < 8:
        raise GantryError("need a 1-D signal of at least 8 samples", field="signal", value=y.shape,
                          expected="(n,), n >= 8")
    if not np.all(np.isfinite(y)):
        raise GantryError("signal contains non-finite values", field="signal", value="non-finite",
                          expected="finite samples")
    dt = check_positive("dt", dt, unit="s")
    if detrend == "mean":
        y = y - y.mean()
    elif detrend == "linear":
        t = np.arange(y.size)
        y = y - np.polyval(np.polyfit(t, y, 1), t)
    elif detrend not in (None, "none"):
        raise GantryError("unknown detrend", field="detrend", value=detrend, expected="mean, linear or none")
    return y, dt


def spectrum(y, dt, *, detrend="mean"):
    """Single-sided amplitude spectrum with a Hann window.

    Parameters
    ----------
    y : array_like, shape (n,)
        Uniformly sampled signal.
    dt : float
        Sample spacing [s].
    detrend : {"mean", "linear", "none"}
        Trend removed before windowing.

    Returns
    -------
    f : ndarray
        Frequencies [Hz] (bin spacing ``1 / (n dt)``).
    amp : ndarray
        Amplitude of a sinusoid centred on each bin (signal units).
    X : ndarray (complex)
        The windowed DFT (``numpy.fft.rfft``), for interpolation.
    """
    y, dt = _signal(y, dt, detrend)
    n = y.size
    # periodic Hann: its DFT is exactly three bins (-1/4, 1/2, -1/4), which Grandke's
    # interpolation assumes
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    X = np.fft.rfft(y * w)
    amp = 4.0 * np.abs(X) / n  # coherent gain of Hann is 1/2; single-sided x2
    return np.fft.rfftfreq(n, dt), amp, X


def _hann_gain(delta):
    """Hann window response at ``delta`` bins off centre, normalised to 1 at 0."""
    d = abs(float(delta))
    if d < 1e-12:
        return 1.0
    if abs(d - 1.0) < 1e-12:
        return 0.5
    return abs(math.sin(math.pi * d) / (math.pi * d) / (1.0 - d * d))


def dominant_frequencies(y, dt, *, n=3, fmin=None, fmax=None, rel_height=0.05, detrend="mean"):
    """The strongest spectral peaks of a signal, refined below the bin spacing.

    Parameters
    ----------
    y : array_like, shape (n,)
        Uniformly sampled signal.
    dt : float
        Sample spacing [s].
    n : int
        Maximum number of peaks returned.
    fmin, fmax : float, optional
        Frequency band searched [Hz]; by default from 2 bins (clear of the DC lobe of
        the window) to Nyquist.
    rel_height : float
        Peaks lower than this fraction of the highest peak in the band are ignored.
    detrend : {"mean", "linear", "none"}
        Trend removed before windowing.

    Returns
    -------
    list of Peak
        Strongest first; empty for a constant signal.
    """
    f, amp, X = spectrum(y, dt, detrend=detrend)
    N = np.asarray(y).size
    df = 1.0 / (N * dt)
    lo = 2 if fmin is None else max(1, int(math.ceil(fmin / df)))
    hi = amp.size - 2 if fmax is None else min(amp.size - 2, int(math.floor(fmax / df)))
    if hi <= lo or not np.any(amp[lo:hi + 1] > 0):
        return []
    mag = np.abs(X)
    k = np.arange(lo, hi + 1)
    is_peak = (mag[k] >= mag[k - 1]) & (mag[k] > mag[k + 1])
    ks = k[is_peak]
    if ks.size == 0:
        return []
    top = mag[ks].max()
    if top <= 0.0:
        return []
    ks = ks[mag[ks] >= rel_height * top]
    ks = ks[np.argsort(-mag[ks])][: int(n)]
    peaks = []
    for kb in ks:
        left, right = mag[kb - 1], mag[kb + 1]
        if right >= left:
            al = right / mag[kb]
            delta = (2.0 * al - 1.0) / (al + 1.0)
        else:
            al = left / mag[kb]
            delta = -(2.0 * al - 1.0) / (al + 1.0)
        peaks.append(Peak(frequency=(kb + delta) * df, amplitude=float(amp[kb] / _hann_gain(delta)), bin=int(kb)))
    return peaks


def peak_frequency(y, dt, **kw):
    """Frequency [Hz] of the strongest peak; NaN if there is none.

    Parameters
    ----------
    y : array_like, shape (n,)
        Uniformly sampled signal.
    dt : float
        Sample spacing [s].
    **kw
        ``fmin``, ``fmax``, ``rel_height``, ``detrend`` of :func:`dominant_frequencies`.

    Returns
    -------
    float
    """
    p = dominant_frequencies(y, dt, n=1, **kw)
    return p[0].frequency if p else float("nan")


def daf(dynamic, static, *, axis=0, rtol=1e-9):
    """Dynamic amplification factor ``max|dynamic| / max|static|`` per column.

    Parameters
    ----------
    dynamic, static : array_like
        Histories with time along ``axis`` (e.g. shape (nt, 3) for x, y, z).
    axis : int
        Time axis.
    rtol : float
        A static maximum below ``rtol`` times the largest one over all columns counts as
        zero: the DAF is then ``inf`` (a response the static load does not produce) or
        ``nan`` (no response either).

    Returns
    -------
    ndarray
        DAF [-] per column.
    """
    d = np.max(np.abs(np.asarray(dynamic, dtype=float)), axis=axis)
    s = np.max(np.abs(np.asarray(static, dtype=float)), axis=axis)
    ref = float(np.max(s)) if np.size(s) else 0.0
    tiny = rtol * max(ref, float(np.max(d)) if np.size(d) else 0.0, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(s > tiny, d / np.where(s > tiny, s, 1.0), np.where(d > tiny, np.inf, np.nan))
    return out


def _json_number(v):
    v = float(v)
    return v if math.isfinite(v) else None


def summarize(result, *, n_freq=3, fmax=None):
    """JSON-ready summary of a case-II result (:func:`~gantryctl.simulate.simulate_moving_load`) at c_p.

    Peak and static displacements [m], DAF per direction (None when not defined:
    ``inf``/``nan`` are reported as None with a note), final displacement, and the dominant
    frequencies [Hz] of the dynamic increment ``u - u_static`` per direction.

    Parameters
    ----------
    result : SimulationResult
        A case-II result: outputs ``cp_x, cp_y, cp_z`` and ``cp_static_x, ...`` [m];
        ``info`` with ``label``, ``case``, ``load``, ``mass``, ``cp_node``.
    n_freq : int
        Peaks reported per direction.
    fmax : float, optional
        Upper end of the frequency search [Hz].

    Returns
    -------
    dict
    """
    dt = float(result.time[1] - result.time[0])
    dyn, st = result.stack(["cp_x", "cp_y", "cp_z"]), result.stack(["cp_static_x", "cp_static_y", "cp_static_z"])
    meta = result.info
    dafs = daf(dyn, st)
    peak_i = np.argmax(np.abs(dyn), axis=0)
    out = {
        "label": meta.get("label"), "case": meta.get("case"), "load": meta.get("load"), "mass": meta.get("mass"),
        "cp_node": meta.get("cp_node"), "t_end": float(result.time[-1]), "dt": dt,
        "peak": {}, "static_peak": {}, "daf": {}, "final": {}, "dominant_hz": {}, "notes": [],
    }
    scale = float(np.max(np.abs(dyn))) if dyn.size else 0.0
    for i, d in enumerate("xyz"):
        out["peak"][d] = {"value": float(dyn[peak_i[i], i]), "time": float(result.time[peak_i[i]])}
        out["static_peak"][d] = float(st[np.argmax(np.abs(st[:, i])), i])
        out["daf"][d] = _json_number(dafs[i])
        if not math.isfinite(dafs[i]):
            out["notes"].append(f"DAF {d}: static response is zero ({'dynamic too' if np.isnan(dafs[i]) else 'dynamic is not'})")
        out["final"][d] = float(dyn[-1, i])
        inc = dyn[:, i] - st[:, i]
        if scale > 0 and np.max(np.abs(inc)) > 1e-9 * scale:
            pk = dominant_frequencies(inc, dt, n=n_freq, fmax=fmax)
            out["dominant_hz"][d] = [round(p.frequency, 6) for p in pk]
        else:
            out["dominant_hz"][d] = []
    out["seconds"] = meta.get("seconds")
    return out


# --------------------------------------------------------------------------------------
# Transfer metrics of a closed-loop run
# --------------------------------------------------------------------------------------

#: Order, label and unit of the fields shown by :func:`format_metrics_table`.
_TABLE_ROWS = (
    ("arrived", "arrived", ""),
    ("transfer_time_s", "transfer time", "s"),
    ("position_time_s", "position settling time", "s"),
    ("peak_swing_deg", "peak swing", "deg"),
    ("residual_swing_deg", "steady-state swing error", "deg"),
    ("overshoot_m", "position overshoot", "m"),
    ("final_position_error_m", "final position error", "m"),
    ("peak_speed_ms", "peak trolley speed", "m/s"),
    ("peak_accel_ms2", "peak trolley acceleration", "m/s^2"),
    ("peak_force_N", "peak drive force", "N"),
    ("control_effort", "control effort int u^2 dt", "u^2 s"),
    ("peak_cp_m", "peak c_p displacement", "m"),
    ("cp_daf", "c_p DAF", "-"),
)


@dataclass(frozen=True)
class TransferMetrics:
    """Metrics of one trolley transfer, as defined in ``docs/metrics.md``.

    A metric whose input signal was not given is NaN (``None`` in :meth:`to_dict`).

    Attributes
    ----------
    arrived : bool
        True if, from some time on to the end of the record, ``|x_T - target| <= pos_tol``
        and the swing amplitude (``sqrt(theta^2 + (theta_dot / omega)^2)``, or ``|theta|``
        without omega) ``< swing_tol`` both hold.
    transfer_time_s : float
        The first such time [s], measured from the first sample and interpolated linearly
        between samples; NaN if not ``arrived``.
    position_time_s : float
        The first time [s] (from the first sample, interpolated) after which
        ``|x_T - target| <= pos_tol`` to the end of the record, whatever the swing; NaN
        if the trolley is outside the band at the end. It opens the residual window.
    peak_swing_deg : float
        ``max |theta|`` over the record [deg].
    residual_swing_deg : float
        The thesis' "steady-state swing error" [deg]: the largest free-oscillation
        amplitude ``sqrt(theta^2 + (theta_dot / omega)^2)`` over the samples at or after
        ``position_time_s``; NaN if the trolley never settles in position.
    residual_method : str
        How ``residual_swing_deg`` was obtained: ``"energy"`` (theta_dot given),
        ``"energy-gradient"`` (theta_dot from second-order differences of theta) or
        ``"peak"`` (no omega: ``max |theta|`` over the window, a sampled lower bound).
    overshoot_m : float
        ``max(0, max d (x_T - target))`` [m] with ``d`` the direction of travel
        ``sign(target - x_start)``; ``max |x_T - target|`` for a zero-length move.
    final_position_error_m : float
        ``x_T[-1] - target`` [m] (signed).
    peak_speed_ms : float
        ``max |x_T_dot|`` [m/s].
    peak_accel_ms2 : float
        ``max |x_T_ddot|`` [m/s^2] (from second-order differences of x_T_dot when
        x_T_ddot is not given).
    peak_force_N : float
        ``max |f|`` [N] of the drive force.
    control_effort : float
        ``int u^2 dt`` by the trapezoidal rule, summed over the inputs [u^2 s, e.g.
        N^2 s for ``f_x``].
    peak_cp_m : float
        ``max |cp|`` [m] of the dynamic c_p displacement (one direction).
    cp_daf : float
        :func:`daf` of ``cp`` against ``cp_static`` [-]: ``max |cp| / max |cp_static|``
        (``inf`` if the static one is zero and the dynamic is not).
    target_m : float
        Target trolley position [m].
    pos_tol_m : float
        Position tolerance used [m].
    swing_tol_deg : float
        Swing tolerance used [deg].
    """

    arrived: bool
    transfer_time_s: float
    position_time_s: float
    peak_swing_deg: float
    residual_swing_deg: float
    residual_method: str
    overshoot_m: float
    final_position_error_m: float
    peak_speed_ms: float
    peak_accel_ms2: float
    peak_force_N: float
    control_effort: float
    peak_cp_m: float
    cp_daf: float
    target_m: float
    pos_tol_m: float
    swing_tol_deg: float

    def to_dict(self):
        """JSON-ready dict: floats, with NaN and inf as ``None``; ``arrived`` a bool.

        Returns
        -------
        dict
            One key per attribute (``transfer_time_s``, ``residual_swing_deg``, ...).
        """
        out = {}
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)):
                out[name] = bool(v)
            elif isinstance(v, str):
                out[name] = v
            else:
                out[name] = _json_number(v)
        return out


def _series(name, value, n=None):
    arr = np.asarray(value, dtype=float) if value is not None else None
    if arr is None or arr.ndim != 1:
        raise GantryError("must be a 1-D array", field=name, value=None if arr is None else arr.shape,
                          expected="shape (n,)" if n is None else f"shape ({n},)")
    if n is not None and arr.size != n:
        raise GantryError("has the wrong length", field=name, value=arr.size, expected=f"{n} samples, like time")
    if not np.all(np.isfinite(arr)):
        i = int(np.argmax(~np.isfinite(arr)))
        raise GantryError("contains non-finite values", field=name, value=float(arr[i]),
                          expected=f"finite numbers (first bad index {i})")
    return arr


def _settling_time(t, e, tol, strict):
    """First time from which ``|e| <= tol`` (``< tol`` if strict) holds to the end.

    Linear interpolation of ``e`` between the last failing sample and the next one;
    ``t[0]`` if no sample fails, NaN if the last one does.
    """
    bad = np.abs(e) >= tol if strict else np.abs(e) > tol
    if bad[-1]:
        return float("nan")
    if not bad.any():
        return float(t[0])
    j = int(np.flatnonzero(bad)[-1])
    s = math.copysign(tol, e[j])
    # |e_j| > tol >= |e_{j+1}|, so e crosses s*tol once between the two samples
    frac = (e[j] - s) / (e[j] - e[j + 1])
    return float(t[j] + min(max(frac, 0.0), 1.0) * (t[j + 1] - t[j]))


def transfer_metrics(time, x_T, theta, *, target=None, x_start=None, theta_dot=None, x_T_dot=None,
                     x_T_ddot=None, force=None, u=None, cp=None, cp_static=None, omega=None,
                     pos_tol=0.01, swing_tol_deg=0.1):
    """Transfer metrics of a trolley move from plain arrays (any simulator's result).

    Definitions in ``docs/metrics.md`` and :class:`TransferMetrics`. Every array has
    one sample per entry of ``time``.

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times [s], strictly increasing, n >= 2 (need not be uniform).
    x_T : array_like, shape (n,)
        Trolley position [m].
    theta : array_like, shape (n,)
        In-plane swing angle [rad].
    target : float
        Target trolley position [m] (required).
    x_start : float, optional
        Start position [m] fixing the direction of travel; ``x_T[0]`` by default.
    theta_dot : array_like, shape (n,), optional
        Swing rate [rad/s]; without it the residual amplitude uses second-order
        differences of ``theta``.
    x_T_dot : array_like, shape (n,), optional
        Trolley velocity [m/s].
    x_T_ddot : array_like, shape (n,), optional
        Trolley acceleration [m/s^2].
    force : array_like, shape (n,), optional
        Drive force on the trolley [N].
    u : array_like, shape (n,) or (n, m), optional
        Controller input(s) for the control effort (held values as logged).
    cp : array_like, shape (n,), optional
        Dynamic displacement of c_p in one direction [m].
    cp_static : float or array_like, shape (n,), optional
        Static displacement of c_p in the same direction [m] (its history along the
        travel, or its peak) for the DAF; needs ``cp``.
    omega : float, optional
        Free swing frequency [rad/s] of the arrived crane, e.g. ``sqrt(g / l)`` for a
        trolley held in place, ``sqrt(g / l (1 + m_p / m_T))`` for a free one. Without
        it the residual swing is ``max |theta|`` over the window (``"peak"``).
    pos_tol : float
        Position tolerance [m] (> 0).
    swing_tol_deg : float
        Swing tolerance [deg] (> 0) on the swing amplitude (on ``|theta|`` without
        ``omega``).

    Returns
    -------
    TransferMetrics

    Raises
    ------
    GantryError
        Missing target, arrays of the wrong shape or length, non-finite samples, time
        not strictly increasing, non-positive tolerances or omega.
    """
    t = _check_time(time)
    n = t.size
    x = _series("x_T", x_T, n)
    th = _series("theta", theta, n)
    if target is None:
        raise GantryError("target position is required", field="target", value=None,
                          expected="a finite number [m]")
    target = check_finite("target", target, unit="m")
    x0 = float(x[0]) if x_start is None else check_finite("x_start", x_start, unit="m")
    pos_tol = check_positive("pos_tol", pos_tol, unit="m")
    swing_tol_deg = check_positive("swing_tol_deg", swing_tol_deg, unit="deg")
    if omega is not None:
        omega = check_positive("omega", omega, unit="rad/s")
    thd, v, a, f = (_optional_series(nm, val, n) for nm, val in
                    (("theta_dot", theta_dot), ("x_T_dot", x_T_dot), ("x_T_ddot", x_T_ddot), ("force", force)))
    uu = None if u is None else _input_series(u, n)
    c, cs = _cp_series(cp, cp_static, n)

    nan = float("nan")
    amp, method = _swing_amplitude(t, th, thd, omega)
    t_pos, t_swing, residual = _settling(t, x - target, amp, pos_tol, math.radians(swing_tol_deg))
    arrived = bool(math.isfinite(t_pos) and math.isfinite(t_swing))
    if a is None and v is not None:
        a = np.gradient(v, t, edge_order=2) if n >= 3 else np.gradient(v, t)
    return TransferMetrics(
        arrived=arrived,
        transfer_time_s=float(max(t_pos, t_swing) - t[0] if arrived else nan),
        position_time_s=float(t_pos - t[0]) if math.isfinite(t_pos) else nan,
        peak_swing_deg=math.degrees(float(np.max(np.abs(th)))),
        residual_swing_deg=residual,
        residual_method=method,
        overshoot_m=_overshoot(x, x0, target),
        final_position_error_m=float(x[-1] - target),
        peak_speed_ms=_peak(v),
        peak_accel_ms2=_peak(a),
        peak_force_N=_peak(f),
        control_effort=nan if uu is None else _control_effort(uu, np.diff(t)),
        peak_cp_m=_peak(c),
        cp_daf=nan if cs is None else float(daf(c, cs)),
        target_m=target,
        pos_tol_m=pos_tol,
        swing_tol_deg=swing_tol_deg,
    )


# -- the steps of transfer_metrics ---------------------------------------------------------
def _check_time(time):
    """The sample times as a float array: 1-D, finite, at least 2, strictly increasing.

    Parameters
    ----------
    time : array_like
        Sample times [s].

    Returns
    -------
    numpy.ndarray
    """
    t = _series("time", time)
    n = t.size
    if n < 2:
        raise GantryError("need at least 2 samples", field="time", value=n, expected=">= 2 samples")
    dt = np.diff(t)
    if not np.all(dt > 0):
        i = int(np.argmax(~(dt > 0)))
        raise GantryError("must be strictly increasing", field="time", value=(float(t[i]), float(t[i + 1])),
                          expected=f"time[{i + 1}] > time[{i}]")
    return t


def _optional_series(name, value, n):
    """``None``, or ``value`` checked by :func:`_series` to ``n`` finite samples.

    Parameters
    ----------
    name : str
        Field name for the error message.
    value : array_like or None
        The signal.
    n : int
        Number of samples.

    Returns
    -------
    numpy.ndarray or None
    """
    return None if value is None else _series(name, value, n)


def _input_series(u, n):
    """The controller input(s) as ``(n,)`` or ``(n, m)``, each column checked like a signal.

    Parameters
    ----------
    u : array_like, shape (n,) or (n, m)
        Input(s) as logged.
    n : int
        Number of samples.

    Returns
    -------
    numpy.ndarray
    """
    uu = np.asarray(u, dtype=float)
    if uu.ndim != 2:
        return _series("u", uu, n)
    cols = [_series(f"u[:, {k}]", uu[:, k], n) for k in range(uu.shape[1])]
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def _cp_series(cp, cp_static, n):
    """The dynamic c_p displacement and its static reference (a history or one peak value).

    Parameters
    ----------
    cp : array_like or None
        Dynamic displacement [m], shape ``(n,)``.
    cp_static : float or array_like or None
        Static displacement [m]: one number or shape ``(n,)``; needs ``cp``.
    n : int
        Number of samples.

    Returns
    -------
    tuple of (numpy.ndarray or None, numpy.ndarray or None)
    """
    if cp_static is not None and cp is None:
        raise GantryError("cp_static needs the dynamic cp", field="cp", value=None,
                          expected="an array of shape (n,) when cp_static is given")
    c = _optional_series("cp", cp, n)
    if cp_static is None:
        return c, None
    cs = np.asarray(cp_static, dtype=float)
    return c, (np.array([check_finite("cp_static", cs, unit="m")]) if cs.ndim == 0 else _series("cp_static", cs, n))


def _swing_amplitude(t, th, thd, omega):
    """The swing amplitude history the arrival test uses, and the name of its method.

    Parameters
    ----------
    t, th : numpy.ndarray
        Time [s] and swing angle [rad].
    thd : numpy.ndarray or None
        Swing rate [rad/s]; differentiated from ``th`` if missing.
    omega : float or None
        Free swing frequency [rad/s]; ``None`` gives ``|theta|`` (``"peak"``).

    Returns
    -------
    tuple of (numpy.ndarray, str)
        ``sqrt(theta^2 + (theta_dot / omega)^2)`` [rad] (or ``|theta|``) and
        ``"peak"``, ``"energy"`` or ``"energy-gradient"``.
    """
    if omega is None:
        return np.abs(th), "peak"
    if thd is None:
        rate = np.gradient(th, t, edge_order=2) if th.size >= 3 else np.gradient(th, t)
        return np.hypot(th, rate / omega), "energy-gradient"
    return np.hypot(th, thd / omega), "energy"


def _settling(t, e, amp, pos_tol, swing_tol):
    """Position and swing settling times, and the residual swing after the position settled.

    Parameters
    ----------
    t : numpy.ndarray
        Time [s].
    e : numpy.ndarray
        Position error ``x_T - target`` [m].
    amp : numpy.ndarray
        Swing amplitude [rad] (:func:`_swing_amplitude`).
    pos_tol, swing_tol : float
        Tolerances [m], [rad].

    Returns
    -------
    tuple of float
        ``(t_pos, t_swing, residual_deg)``: absolute times [s] (NaN if never settled)
        and the largest amplitude [deg] from ``t_pos`` on (NaN without ``t_pos``).
    """
    t_pos = _settling_time(t, e, pos_tol, strict=False)
    # the swing test uses the amplitude, not |theta|: with |theta| a record that happens to
    # end near a zero crossing of an undamped swing would count as arrived
    t_swing = _settling_time(t, amp, swing_tol, strict=True)
    if not math.isfinite(t_pos):
        return t_pos, t_swing, float("nan")
    window = t >= t_pos - 1e-12 * max(1.0, abs(t_pos))
    return t_pos, t_swing, math.degrees(float(np.max(amp[window])))


def _overshoot(x, x0, target):
    """Largest travel past the target [m] in the direction of the move.

    Parameters
    ----------
    x : numpy.ndarray
        Trolley position [m].
    x0, target : float
        Start and target positions [m]; for ``x0 == target`` (no direction) the result is
        ``max |x - target|``.

    Returns
    -------
    float
    """
    direction = np.sign(target - x0)
    if direction == 0:
        return float(np.max(np.abs(x - target)))
    return max(0.0, float(np.max(direction * (x - target))))


def _control_effort(uu, dt):
    """``int u^2 dt`` by the trapezoidal rule, summed over the inputs [u^2 s].

    Parameters
    ----------
    uu : numpy.ndarray
        Inputs, shape ``(n,)`` or ``(n, m)``.
    dt : numpy.ndarray
        Sample intervals [s], shape ``(n - 1,)``.

    Returns
    -------
    float
    """
    u2 = uu ** 2 if uu.ndim == 1 else np.sum(uu ** 2, axis=1)
    return float(np.sum(0.5 * (u2[1:] + u2[:-1]) * dt))


def _peak(y):
    """``max |y|``, NaN for a signal not given.

    Parameters
    ----------
    y : numpy.ndarray or None
        The signal.

    Returns
    -------
    float
    """
    return float("nan") if y is None else float(np.max(np.abs(y)))


def _cell(v):
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    v = float(v)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.4g}"


def format_metrics_table(rows, markdown=False):
    """A text table comparing runs, laid out like the thesis' Table 6.4.

    One line per metric (with its unit), one column per run; NaN (a metric whose signal
    was not given, or a run that never arrived) is shown as ``-``.

    Parameters
    ----------
    rows : dict of str to TransferMetrics
        Runs by label (e.g. ``{"ZVDD": m1, "FLC": m2, "PID": m3}``), in column order.
    markdown : bool
        A Markdown pipe table instead of aligned plain text.

    Returns
    -------
    str
        The table, lines separated by ``"\\n"``, no trailing newline.

    Raises
    ------
    GantryError
        ``rows`` is empty or holds something else than TransferMetrics.
    """
    if not isinstance(rows, dict) or not rows:
        raise GantryError("need at least one run", field="rows", value=type(rows).__name__ if not isinstance(rows, dict) else 0,
                          expected="a non-empty dict label -> TransferMetrics")
    for label, m in rows.items():
        if not isinstance(m, TransferMetrics):
            raise GantryError("is not a TransferMetrics", field=f"rows[{label!r}]", value=type(m).__name__,
                              expected="TransferMetrics (from transfer_metrics)")
    header = ["metric"] + [str(k) for k in rows]
    body = []
    for name, text, unit in _TABLE_ROWS:
        body.append([f"{text} [{unit}]" if unit else text] + [_cell(getattr(m, name)) for m in rows.values()])
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] * len(header)) + " |"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(r[k]) for r in [header] + body) for k in range(len(header))]

    def fmt(r):
        return "  ".join([r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]).rstrip()

    lines = [fmt(header), "  ".join("-" * w for w in widths)] + [fmt(r) for r in body]
    return "\n".join(lines)
