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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import GantryError, check_positive

__all__ = ["Peak", "spectrum", "dominant_frequencies", "peak_frequency", "daf", "summarize"]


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
    """JSON-ready summary of a case-II :class:`~gantryctl.simulate.SimResult` at c_p.

    Peak and static displacements [m], DAF per direction (None when not defined:
    ``inf``/``nan`` are reported as None with a note), final displacement, and the dominant
    frequencies [Hz] of the dynamic increment ``u - u_static`` per direction.

    Parameters
    ----------
    result : SimResult
        A case-II result.
    n_freq : int
        Peaks reported per direction.
    fmax : float, optional
        Upper end of the frequency search [Hz].

    Returns
    -------
    dict
    """
    dt = float(result.time[1] - result.time[0])
    dyn, st = result.cp, result.cp_static
    dafs = daf(dyn, st)
    peak_i = np.argmax(np.abs(dyn), axis=0)
    out = {
        "label": result.label, "case": result.case, "load": result.meta.get("load"), "mass": result.meta.get("mass"),
        "cp_node": result.meta.get("cp_node"), "t_end": float(result.time[-1]), "dt": dt,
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
    out["seconds"] = result.meta.get("seconds")
    return out
