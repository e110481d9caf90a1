"""Figures and the self-contained HTML report, drawn from result objects only.

Nothing here simulates or linearizes: every function takes results (a
:class:`~gantryctl.result.SimulationResult` (of a simulator, of a case I/III run or of a
moving load), a
:class:`~gantryctl.fe.assemble.Modes`, a :class:`~gantryctl.linearize.PlantFamily`, a
:class:`~gantryctl.linearize.PoleMigration`, :class:`~gantryctl.analysis.TransferMetrics`)
and returns a :class:`matplotlib.figure.Figure`. Figures are built on
``matplotlib.figure.Figure`` directly, not on pyplot: the library never selects a
backend or touches pyplot's global state, a notebook shows a returned figure inline, and
:func:`save_figure` / :class:`HTMLReport` render PNG and SVG with matplotlib's Agg and SVG
canvases.

Conventions, as in the thesis plots: one colour per model, the same in every panel
(:func:`model_colors`); the rigid model dashed, flexible ones solid; axes labelled with
units (angles in deg, frame displacements in mm, forces in N).

:func:`results_report` builds the report of ``gantryctl report RESULT.npz ...`` from saved
results; the demo (``gantryctl demo``) assembles its own with :class:`HTMLReport`.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from .analysis import dominant_frequencies, format_metrics_table, spectrum
from .errors import GantryError

__all__ = [
    "SIGNALS",
    "MAX_POINTS",
    "model_colors",
    "phase_portrait",
    "crane_figure",
    "save_crane_figure",
    "mode_shapes_figure",
    "moving_load_figure",
    "time_histories_figure",
    "spectra_figure",
    "bode_family_figure",
    "step_family_figure",
    "pole_migration_figure",
    "closed_loop_figure",
    "save_figure",
    "figure_bytes",
    "figure_images",
    "metrics_table_rows",
    "format_number",
    "check_output_dir",
    "HTMLReport",
    "ResultFile",
    "load_results",
    "results_report",
]

#: How a named signal is drawn: (axis label, unit, scale from SI).
SIGNALS = {
    "x_T": ("trolley position x_T", "m", 1.0),
    "x_T_dot": ("trolley velocity", "m/s", 1.0),
    "x_T_ddot": ("trolley acceleration", "m/s$^2$", 1.0),
    "theta": ("in-plane swing theta", "deg", 180.0 / math.pi),
    "theta_dot": ("swing rate", "deg/s", 180.0 / math.pi),
    "phi": ("out-of-plane swing phi", "deg", 180.0 / math.pi),
    "phi_dot": ("out-of-plane rate", "deg/s", 180.0 / math.pi),
    "delta": ("cable stretch delta", "mm", 1e3),
    "f_drive": ("drive force", "N", 1.0),
    "f_x": ("drive force command", "N", 1.0),
    "a_x": ("acceleration command", "m/s$^2$", 1.0),
    "v_x": ("velocity command", "m/s", 1.0),
    "cp_x": ("c_p axial ux", "mm", 1e3),
    "cp_y": ("c_p vertical uy", "mm", 1e3),
    "cp_z": ("c_p lateral uz", "mm", 1e3),
}

# fixed colours of the models the demo and the thesis compare, so that "full" has the same
# colour in case I and case III; others take the tab10 cycle in order
_KNOWN_COLOURS = {"rigid": "#222222", "cable": "tab:orange", "frame": "tab:green", "full": "tab:blue",
                  "full-fe": "tab:blue", "reduced": "tab:purple", "moving force": "tab:gray",
                  "moving mass": "tab:red"}
_CYCLE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
          "tab:olive", "tab:cyan", "tab:gray")


#: Signals whose largest magnitude is below this (SI units) are taken as identically zero and
#: not drawn (the out-of-plane swing of a planar move is round-off, ~1e-17 rad).
_ZERO = 1e-12


def _figure(w, h):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _lean(fig):
    """Spare a finished 2D figure's layout and draw passes work that shows nothing.

    The constrained layout measures every axes' tight box twice and each measure
    locates and formats the ticks again (so does every draw); these settings leave what
    is drawn unchanged and skip the measures that cannot move anything:

    - spines out of the layout: a spine's extent adds only the tick marks, which lie
      inside the tick labels' extent (or inside the padding between panels where the
      labels are off), and measuring it locates the ticks once more;
    - titles fixed at the top of the axes where nothing can push them up (ticks and x
      label at the bottom, no offset text on the y axis, e.g. ``1e-8``): otherwise every
      layout measure and draw looks for such artists above the axes;
    - minor tick labels off on log axes spanning more than a decade, where the
      formatter labels the decades only (the minor labels are empty strings);
    - an axis that shows no text (tick labels off, no label: the x axes above the
      bottom row of a Bode diagram) out of the layout: it has nothing to make room for.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure, with its data and limits set.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``.
    """
    for ax in fig.axes:
        if ax.name == "3d":
            continue
        for sp in ax.spines.values():
            sp.set_in_layout(False)
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                lo, hi = sorted(axis.get_view_interval())
                if lo > 0 and math.log10(hi / lo) > 1.0:
                    axis.set_tick_params(which="minor", label1On=False, label2On=False)
            if not axis.label.get_text() and not _shows_tick_labels(axis):
                axis.set_in_layout(False)
        title = ax.title.get_text()
        if (title and ax.xaxis.get_ticks_position() == "bottom" and ax.xaxis.get_label_position() == "bottom"
                and not _offset_text(ax.yaxis)):
            ax.set_title(title, y=1.0, fontsize=ax.title.get_fontsize())
    return fig


def _shows_tick_labels(axis):
    """Whether any tick label of the axis is on (major or minor, either side)."""
    return any(v for which in ("major", "minor") for k, v in axis.get_tick_params(which=which).items()
               if k.startswith("label"))


def _offset_text(axis):
    """The offset / scale text the axis' major formatter shows for its current ticks."""
    fmt = axis.get_major_formatter()
    if not hasattr(fmt, "get_offset"):
        return ""
    fmt.set_locs(axis.get_majorticklocs())
    return fmt.get_offset()


def model_colors(labels):
    """One colour per model label, the same for a label in every figure of a report.

    Parameters
    ----------
    labels : iterable of str
        Model labels in drawing order.

    Returns
    -------
    dict of str to str
        Matplotlib colour per label: ``rigid`` dark grey, ``cable`` orange, ``frame``
        green, ``full`` blue; other labels take the tab10 cycle, skipping those used.
    """
    out = {}
    used = set()
    for lab in labels:
        c = _KNOWN_COLOURS.get(str(lab).lower())
        if c is not None:
            out[lab] = c
            used.add(c)
    free = [c for c in _CYCLE if c not in used]
    k = 0
    for lab in labels:
        if lab not in out:
            out[lab] = free[k % len(free)] if free else _CYCLE[k % len(_CYCLE)]
            k += 1
    return out


def _is_rigid(label, res):
    info = getattr(res, "info", {}) or {}
    if str(label).lower() == "rigid":
        return True
    return info.get("simulator") == "rigid" and bool(info.get("rigid_cable")) and "flexibility" not in info


def _signal(res, name):
    try:
        return np.asarray(res[name], dtype=float)
    except (GantryError, KeyError, IndexError):
        return None


#: Most samples drawn per curve: longer records are thinned by a stride (drawing and SVG
#: size scale with the points; 3000 over a 30 s record still resolve 20 Hz).
MAX_POINTS = 3000


def _thin(t, y):
    n = np.asarray(t).size
    k = int(math.ceil(n / MAX_POINTS))
    if k <= 1:
        return t, y
    return t[::k], y[::k]


def _check_results(results, what="results"):
    if not isinstance(results, dict) or not results:
        raise GantryError("nothing to plot", field=what, value=0 if isinstance(results, dict) else type(results).__name__,
                          expected="a non-empty dict label -> result")


# ----------------------------------------------------------------------------------------
# the case I/III figure of ``gantryctl simulate --plot``
# ----------------------------------------------------------------------------------------
def phase_portrait(run, angle="theta"):
    """The phase-plane trajectory of a swing angle.

    Parameters
    ----------
    run : SimulationResult
        A case I/III run.
    angle : {"theta", "phi"}
        Which swing angle.

    Returns
    -------
    tuple of ndarray
        The angle [rad] and its rate [rad/s].
    """
    if angle not in ("theta", "phi"):
        raise GantryError("phase portraits are for the swing angles", field="angle", value=angle,
                          expected="theta or phi")
    return run[angle], run[f"{angle}_dot"]


def crane_figure(runs, *, title=None):
    """A 2 x 3 panel figure of one or more case I/III runs (labels as in ``runs``).

    Parameters
    ----------
    runs : dict of str to SimulationResult
        Runs to draw; a run whose flexibility is "rigid" is the reference for the
        deviations (drawn dashed).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not runs:
        raise GantryError("nothing to plot", field="runs", value=0, expected="at least one run")
    rigid = next((r for r in runs.values() if r.info.get("flexibility") == "rigid"), None)
    colors = model_colors(list(runs))
    fig = _figure(15, 8)
    ax = fig.subplots(2, 3)
    deg = np.degrees
    for lab, r in runs.items():
        t = r.time
        c = colors[lab]
        ls = "--" if r is rigid else "-"
        ax[0, 0].plot(t, deg(r["theta"]), ls, color=c, label=lab, lw=1)
        if "phi" in r:  # a planar model has no phi
            ax[0, 1].plot(t, deg(r["phi"]), ls, color=c, label=lab, lw=1)
        if rigid is not None and r is not rigid and rigid.time.size == t.size:
            ax[0, 2].plot(t, deg(r["theta"] - rigid["theta"]), color=c, label=f"{lab}: dtheta", lw=1)
        if "cp_y" in r and np.ptp(r["cp_y"]) > 0:
            for d, lsd in (("x", ":"), ("y", "-"), ("z", "-.")):
                ax[1, 0].plot(t, 1e3 * r[f"cp_{d}"], lsd, color=c, lw=1, label=f"{lab} u{d}")
            st = r.info.get("static_cp")
            if st is not None:
                ax[1, 0].axhline(1e3 * st[1], color="k", lw=0.6, ls="--")
        dt = float(t[1] - t[0])
        f, S, _ = spectrum(r["theta"], dt)
        keep = f < 3.0
        ax[1, 1].semilogy(f[keep], deg(S[keep]) + 1e-300, ls, color=c, lw=1, label=lab)
        th, thd = phase_portrait(r, "theta")
        ax[1, 2].plot(deg(th), deg(thd), ls, color=c, lw=0.6, label=lab)
    ax[0, 0].set(xlabel="t [s]", ylabel="theta [deg]", title="in-plane swing")
    ax[0, 1].set(xlabel="t [s]", ylabel="phi [deg]", title="out-of-plane swing")
    ax[0, 2].set(xlabel="t [s]", ylabel="theta - theta_rigid [deg]", title="flexible minus rigid")
    ax[1, 0].set(xlabel="t [s]", ylabel="displacement [mm]", title="c_p displacement (dashed: static uy)")
    ax[1, 1].set(xlabel="f [Hz]", ylabel="|Theta(f)| [deg]", title="swing spectrum")
    ax[1, 2].set(xlabel="theta [deg]", ylabel="theta rate [deg/s]", title="phase portrait")
    for a in ax.ravel():
        if a.lines:
            a.legend(fontsize=7)
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _lean(fig)


def save_crane_figure(runs, path, *, title=None, dpi=110):
    """Draw :func:`crane_figure` and write it to ``path`` (PNG, PDF, SVG by suffix).

    Parameters
    ----------
    runs : dict of str to SimulationResult
        Runs to draw.
    path : str or Path
        Output file.
    title : str, optional
        Figure title.
    dpi : int
        Resolution of raster output.

    Returns
    -------
    pathlib.Path
    """
    return save_figure(crane_figure(runs, title=title), path, dpi=dpi)


# ----------------------------------------------------------------------------------------
# frame: mode shapes on the 3D frame
# ----------------------------------------------------------------------------------------
def mode_shapes_figure(fem, modes, *, n=None, scale=0.12, ncols=3):
    """Mode shapes drawn on the 3D frame (undeformed in grey, deformed in colour).

    The plot's vertical axis is the thesis' y (up), the depth axis its z (lateral).

    Parameters
    ----------
    fem : FEModel
        The assembled frame the modes belong to (node coordinates and elements).
    modes : Modes
        Result of :func:`~gantryctl.fe.assemble.modal_analysis`.
    n : int, optional
        Number of modes drawn (default all, at most 6).
    scale : float, optional
        Largest drawn translation as a fraction of the frame's largest dimension [-].
    ncols : int, optional
        Panels per row.

    Returns
    -------
    matplotlib.figure.Figure
    """
    nm = len(modes.omega)
    n = min(nm, 6) if n is None else int(n)
    if not 1 <= n <= nm:
        raise GantryError("number of modes to draw out of range", field="n", value=n, expected=f"1..{nm}")
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    fr = fem.frame
    X = np.asarray(fr.nodes, dtype=float)
    E = np.asarray(fr.elements, dtype=int)
    size = float(np.ptp(X, axis=0).max())
    ncols = max(1, min(int(ncols), n))
    nrows = int(math.ceil(n / ncols))
    w, h = 4.6 * ncols, 4.0 * nrows
    # fixed margins [in], not the constrained layout: a 3D axes draws its box, ticks and
    # titles inside its area (only the vertical axis label reaches ~0.26 in to the right),
    # so the layout does not depend on the data, and measuring 3D axes is costly
    fig = Figure(figsize=(w, h))
    side, gap_w, gap_h = 0.4, 0.82, 0.08
    ax_w, ax_h = (w - 2 * side - (ncols - 1) * gap_w) / ncols, (h - 0.34 - (nrows - 1) * gap_h) / nrows
    fig.subplots_adjust(left=side / w, right=1 - side / w, bottom=0.04 / h, top=1 - 0.3 / h, wspace=gap_w / ax_w,
                        hspace=gap_h / ax_h)
    top = set(int(e) for e in np.asarray(fr.top_beam).ravel())
    for i in range(n):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d")
        u = modes.shapes[:, i].reshape(-1, 6)[:, :3]
        amp = float(np.abs(u).max())
        D = X + (scale * size / amp) * u if amp > 0 else X
        # one line collection per style: hundreds of separate Line3D objects are slow to draw
        und = np.stack([X[E[:, 0]][:, [0, 2, 1]], X[E[:, 1]][:, [0, 2, 1]]], axis=1)
        dfm = np.stack([D[E[:, 0]][:, [0, 2, 1]], D[E[:, 1]][:, [0, 2, 1]]], axis=1)
        is_top = np.array([k in top for k in range(E.shape[0])])
        ax.add_collection3d(Line3DCollection(und, colors="0.75", linewidths=0.8))
        ax.add_collection3d(Line3DCollection(dfm[~is_top], colors="tab:blue", linewidths=1.3))
        ax.add_collection3d(Line3DCollection(dfm[is_top], colors="tab:red", linewidths=1.6))
        lo, hi = np.minimum(X, D).min(axis=0), np.maximum(X, D).max(axis=0)
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[2], hi[2]), zlim=(lo[1], hi[1]))
        cp = fr.cp_node
        ax.scatter([D[cp, 0]], [D[cp, 2]], [D[cp, 1]], color="k", s=12, depthshade=False)
        # the title fixed at the top of the axes: the 3D box is drawn inside them, and an
        # automatic title would measure the 3D axis in every draw
        ax.set_title(f"mode {i + 1}: {modes.frequencies_hz[i]:.3f} Hz, {modes.types[i]}", fontsize=10, y=1.0)
        ax.set_xlabel("x [m]", fontsize=8, labelpad=-2)
        ax.set_ylabel("z [m]", fontsize=8, labelpad=-2)
        ax.set_zlabel("y (up) [m]", fontsize=8, labelpad=-2)
        ax.tick_params(labelsize=7, pad=0)
        # three to five ticks per axis (steps of 1, 2, 4, 5): the default seven to nine
        # crowd a 7 pt axis of a small panel, and every tick is located, labelled and
        # gridded in each draw
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 4, 5, 10]))
        span = np.ptp(X, axis=0)
        ax.set_box_aspect((span[0], max(span[2], 0.25 * size), span[1]))
        ax.view_init(elev=22, azim=-58)
    fig.suptitle("Mode shapes of the framework (grey: undeformed; red: top beam; dot: c_p)", y=1 - 0.04 / h)
    return fig


# ----------------------------------------------------------------------------------------
# load case II
# ----------------------------------------------------------------------------------------
def moving_load_figure(results, *, component="y", zoom=2.0):
    """c_p displacement under moving loads (case II): the whole crossing and a zoom.

    Dynamic responses solid, static (quasi-static deflection under the load at its
    current place) dashed, one colour per load model; the right panel zooms on ``zoom``
    seconds around the middle of the record, where the responses differ most.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Moving-load results (:func:`~gantryctl.simulate.simulate_moving_load`) by label.
    component : {"x", "y", "z"}, optional
        Displacement component of c_p.
    zoom : float, optional
        Width of the zoomed window [s].

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_results(results)
    if component not in ("x", "y", "z"):
        raise GantryError("unknown component", field="component", value=component, expected="x, y or z")
    colors = model_colors(list(results))
    fig = _figure(11, 4.2)
    ax = fig.subplots(1, 2)
    name = {"x": "axial ux", "y": "vertical uy", "z": "lateral uz"}[component]
    t_mid = 0.5 * (min(r.time[0] for r in results.values()) + max(r.time[-1] for r in results.values()))
    for lab, r in results.items():
        c = colors[lab]
        win = np.abs(r.time - t_mid) <= 0.5 * zoom
        for a, sel, lw in ((ax[0], slice(None), 0.8), (ax[1], win, 1.3)):
            a.plot(r.time[sel], 1e3 * r[f"cp_{component}"][sel], color=c, lw=lw, label=f"{lab}: dynamic")
            a.plot(r.time[sel], 1e3 * r[f"cp_static_{component}"][sel], "--", color=c, lw=1.0,
                   label=f"{lab}: static")
    ax[0].set(xlabel="t [s]", ylabel=f"c_p {name} [mm]", title="the whole crossing")
    ax[1].set(xlabel="t [s]", ylabel=f"c_p {name} [mm]", title=f"zoom: {zoom:g} s around mid-span")
    for a in ax:
        a.grid(alpha=0.3)
    handles, labels = ax[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=9)
    fig.suptitle("Load case II: c_p displacement under the moving load")
    return _lean(fig)


# ----------------------------------------------------------------------------------------
# time histories and spectra of SimulationResults
# ----------------------------------------------------------------------------------------
def _label(name):
    text, unit, scale = SIGNALS.get(name, (name, "SI", 1.0))
    return text, unit, scale


def time_histories_figure(results, signals=("theta", "phi", "cp_y"), *, rigid=None, title=None, ncols=None,
                          styles=None, legend=None):
    """Time histories of named signals: rigid model dashed, flexible solid, one colour each.

    A signal a result does not carry, or that is identically zero in it (``cp_y`` of the
    rigid frame), is left out of that result's curves.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Results by model label.
    signals : sequence of str, optional
        Signal names (see :data:`SIGNALS` for the units drawn).
    rigid : sequence of str, optional
        Labels drawn dashed; default ``"rigid"`` and rigid-crane results with a rigid
        cable.
    title : str, optional
        Figure title.
    ncols : int, optional
        Panels per row (default up to 3).
    styles : dict of str to (str, str), optional
        ``label -> (colour, line style)`` overriding the defaults (e.g. one colour per
        controller and one line style per plant).
    legend : {"panel", "figure"}, optional
        A legend in every panel, or one below the panels (default for more than three
        results, where panel legends would hide the curves).

    Returns
    -------
    matplotlib.figure.Figure
    """
    return _lean(_time_histories(results, signals, rigid=rigid, title=title, ncols=ncols, styles=styles,
                                 legend=legend))


def _time_histories(results, signals, *, rigid, title, ncols, styles, legend):
    """:func:`time_histories_figure` before :func:`_lean` (callers add artists first)."""
    _check_results(results)
    signals = [signals] if isinstance(signals, str) else list(signals)
    if not signals:
        raise GantryError("no signals to plot", field="signals", value=signals, expected="at least one name")
    if legend is None:
        legend = "figure" if len(results) > 3 else "panel"
    if legend not in ("panel", "figure"):
        raise GantryError("unknown legend placement", field="legend", value=legend, expected="'panel' or 'figure'")
    dashed = set(rigid) if rigid is not None else {lab for lab, r in results.items() if _is_rigid(lab, r)}
    colors = model_colors(list(results))
    styles = {lab: styles.get(lab, (colors[lab], "--" if lab in dashed else "-")) for lab in results} \
        if styles is not None else {lab: (colors[lab], "--" if lab in dashed else "-") for lab in results}
    ncols = min(len(signals), 3) if ncols is None else max(1, int(ncols))
    nrows = int(math.ceil(len(signals) / ncols))
    fig = _figure(4.4 * ncols + 0.6, 3.2 * nrows)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, name in zip(axes, signals):
        text, unit, scale = _label(name)
        for lab, r in results.items():
            y = _signal(r, name)
            if y is None or not np.max(np.abs(y), initial=0.0) > _ZERO:
                continue
            c, ls = styles[lab]
            t, y = _thin(r.time, y)
            # rigid: wide, light dashes under the thin solid flexible curve of the same colour,
            # so both show where they agree (the stiff thesis frame barely changes a transfer)
            dash = ls == "--"
            ax.plot(t, scale * y, ls, color=c, lw=2.6 if dash else 1.1, alpha=0.45 if dash else 1.0, label=lab,
                    zorder=2 if dash else 3)
        ax.set(xlabel="t [s]", ylabel=f"{name} [{unit}]", title=text)
        ax.grid(alpha=0.3)
        if ax.lines and legend == "panel":
            ax.legend(fontsize=8)
        if not ax.lines:
            ax.text(0.5, 0.5, f"{name} is zero for every run here\n(e.g. c_p on a rigid frame)", ha="center",
                    va="center", transform=ax.transAxes, fontsize=9, color="0.4")
            ax.set_yticks([])
    for ax in axes[len(signals):]:
        ax.set_visible(False)
    if legend == "figure":
        seen = {}
        for ax in axes:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                seen.setdefault(lab, h)
        if seen:
            fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncols=min(len(seen), 4),
                       fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def _display_spectrum(y, dt, pad=8):
    """Hann-windowed amplitude spectrum zero-padded ``pad`` times (a smooth curve for the
    eye; the same amplitude scale as :func:`~gantryctl.analysis.spectrum`)."""
    y = np.asarray(y, dtype=float) - np.mean(y)
    n = y.size
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    X = np.fft.rfft(y * w, n=pad * n)
    return np.fft.rfftfreq(pad * n, dt), 4.0 * np.abs(X) / n


def spectra_figure(results, signal="theta", *, fmax=3.0, n_peaks=1, rigid=None, title=None, log=True):
    """Amplitude spectra (Hann window) of one signal per model, the peaks marked and labelled.

    Each model's peaks are refined below the bin spacing by
    :func:`~gantryctl.analysis.dominant_frequencies`, marked on the curve and labelled in
    a column of staggered labels (no two overlap) and in the legend. The curve is the
    windowed spectrum zero-padded eight times for display.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Results by model label.
    signal : str, optional
        Signal name.
    fmax : float, optional
        Upper end of the frequency axis and of the peak search [Hz].
    n_peaks : int, optional
        Peaks labelled per model.
    rigid : sequence of str, optional
        Labels drawn dashed (see :func:`time_histories_figure`).
    title : str, optional
        Panel title.
    log : bool, optional
        Logarithmic amplitude axis.

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_results(results)
    dashed = set(rigid) if rigid is not None else {lab for lab, r in results.items() if _is_rigid(lab, r)}
    colors = model_colors(list(results))
    text, unit, scale = _label(signal)
    fig = _figure(8.0, 4.2)
    ax = fig.subplots()
    marks = []
    for lab, r in results.items():
        y = _signal(r, signal)
        if y is None or not np.max(np.abs(y), initial=0.0) > _ZERO or y.size < 16:
            continue
        dt = r.dt() if callable(getattr(r, "dt", None)) else float(r.time[1] - r.time[0])
        f, A = _display_spectrum(scale * y, dt)
        keep = (f > 0) & (f <= fmax)
        peaks = dominant_frequencies(scale * y, dt, n=n_peaks, fmax=fmax)
        ptxt = ", ".join(f"{p.frequency:.4f} Hz" for p in peaks)
        c = colors[lab]
        ls = "--" if lab in dashed else "-"
        (ax.semilogy if log else ax.plot)(f[keep], A[keep] + 1e-300, ls, color=c, lw=1.1,
                                          label=f"{lab}: peak {ptxt}" if ptxt else lab)
        for p in peaks:
            ax.plot([p.frequency], [p.amplitude], "v", color=c, ms=6)
            marks.append((lab, p, c))
    # labels in a column beside the highest peak, one line each, joined to their marker
    if marks:
        x_text = min(max(p.frequency for _, p, _ in marks) + 0.12 * fmax, 0.8 * fmax)
        for k, (lab, p, c) in enumerate(sorted(marks, key=lambda m: -m[1].frequency)):
            ax.annotate(f"{lab}: {p.frequency:.4f} Hz", xy=(p.frequency, p.amplitude), xycoords="data",
                        xytext=(x_text, 0.93 - 0.075 * k), textcoords=("data", "axes fraction"), fontsize=8,
                        color=c, va="center", arrowprops={"arrowstyle": "-", "color": c, "lw": 0.6, "alpha": 0.7})
    ax.set(xlabel="f [Hz]", ylabel=f"amplitude of {signal} [{unit}]",
           title=title or f"spectrum of {text} (Hann window)")
    ax.set_xlim(0.0, fmax)
    ax.grid(alpha=0.3, which="both")
    if ax.lines:
        ax.legend(fontsize=8, loc="lower left")
    return _lean(fig)


# ----------------------------------------------------------------------------------------
# linear plants: Bode and step responses over the travel, pole migration
# ----------------------------------------------------------------------------------------
_PLANT_UNITS = {"x_T": ("m", 1.0), "theta": ("deg", 180.0 / math.pi), "phi": ("deg", 180.0 / math.pi),
                "delta": ("mm", 1e3), "cp_x": ("mm", 1e3), "cp_y": ("mm", 1e3), "cp_z": ("mm", 1e3),
                "x_T_dot": ("m/s", 1.0), "theta_dot": ("deg/s", 180.0 / math.pi)}
_INPUT_UNITS = {"f_x": "N", "a_x": "m/s$^2$", "v_x": "m/s"}


def _family_members(family):
    """(positions, members) of a PlantFamily or of a (positions, systems) pair.

    A member is ``(A, B, C, D, input_labels, output_labels)`` as numpy arrays and label
    lists: a :class:`~gantryctl.linearize.PlantFamily` gives its stacked matrices (no
    ``control.StateSpace`` is built), a ``control.StateSpace`` its ``A``..``D`` and labels.
    """
    if all(hasattr(family, k) for k in ("s", "A", "B", "C", "D", "input_names", "output_names")):
        s = np.asarray(family.s, dtype=float).ravel()
        ins, outs = list(family.input_names), list(family.output_names)
        return s, [(np.asarray(family.A[i]), np.asarray(family.B[i]), np.asarray(family.C[i]),
                    np.asarray(family.D[i]), ins, outs) for i in range(s.size)]
    if hasattr(family, "systems") and hasattr(family, "s"):
        s, systems = np.asarray(family.s, dtype=float), list(family.systems)
    else:
        try:
            s, systems = family
        except (TypeError, ValueError):
            raise GantryError("not a plant family", field="family", value=type(family).__name__,
                              expected="a PlantFamily or (positions, systems)") from None
    s = np.asarray(s, dtype=float).ravel()
    systems = list(systems)
    if s.size != len(systems) or s.size == 0:
        raise GantryError("one position per system", field="family", value=(s.size, len(systems)),
                          expected="equal, non-zero lengths")
    return s, [(np.asarray(g.A, dtype=float), np.asarray(g.B, dtype=float), np.asarray(g.C, dtype=float),
                np.asarray(g.D, dtype=float), list(g.input_labels), list(g.output_labels)) for g in systems]


def _channel(member, out, input):
    """``(A, b, c, d)`` of one input -> one output channel of a member, by labels."""
    A, B, C, D, ins, outs = member
    for name, labels, what in ((out, outs, "output"), (input, ins, "input")):
        if name not in labels:
            raise GantryError(f"the plant has no {what} of that name", field=what, value=name,
                              expected=" | ".join(map(str, labels)))
    i, j = outs.index(out), ins.index(input)
    return A, B[:, j], C[i], float(D[i, j])


def _frequency_responses(member, outputs, input, w):
    """Complex responses ``C (jw I - A)^-1 b + d`` of ``outputs`` to ``input`` at ``w`` [rad/s].

    One batched solve per member for all outputs (the same numbers as
    ``control.frequency_response`` on each channel, without building subsystems).
    """
    A, B, C, D, ins, outs = member
    _, b, _, _ = _channel(member, outputs[0], input)
    n = A.shape[0]
    M = (1j * np.asarray(w)[:, None, None]) * np.eye(n) - A
    X = np.linalg.solve(M, np.broadcast_to(b.astype(complex), (len(w), n))[..., None])[..., 0]  # (nw, n)
    rows = [_channel(member, o, input) for o in outputs]
    return {o: X @ c + d for o, (_, _, c, d) in zip(outputs, rows)}


def _step_responses(member, outputs, input, T):
    """Unit-step responses of ``outputs`` to ``input`` on the uniform grid ``T`` [s].

    Exact zero-order hold of the constant input (one matrix exponential per member), the
    same samples ``control.step_response`` gives.
    """
    from scipy.linalg import expm

    A, B, C, D, ins, outs = member
    _, b, _, _ = _channel(member, outputs[0], input)
    T = np.asarray(T, dtype=float)
    n = A.shape[0]
    dt = float(T[1] - T[0]) if T.size > 1 else 0.0
    if T.size > 1 and not np.allclose(np.diff(T), dt, rtol=1e-9, atol=0.0):
        raise GantryError("step responses need a uniform time grid", field="T", value="non-uniform",
                          expected="equally spaced samples")
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A * dt, b * dt
    E = expm(aug)
    Ad, bd = E[:n, :n], E[:n, n]
    X = np.zeros((T.size, n))
    for k in range(1, T.size):
        X[k] = Ad @ X[k - 1] + bd
    rows = [_channel(member, o, input) for o in outputs]
    return {o: X @ c + d for o, (_, _, c, d) in zip(outputs, rows)}


def _log_minor_locs(lo, hi, max_decades=8):
    """The minor ticks 2..9 x 10^k a log axis shows on ``[lo, hi]``, or None (let the
    locator thin them) beyond ``max_decades``.

    The default locator also returns the minor ticks of the decades around the view, and
    the axis builds a tick for each (a third more on a 0.1..20 Hz axis) to draw none.
    """
    if not (0 < lo < hi) or math.log10(hi / lo) > max_decades:
        return None
    k = np.arange(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
    locs = (np.arange(2, 10)[None, :] * 10.0 ** k[:, None]).ravel()
    return locs[(locs >= lo) & (locs <= hi)]


def _colour_scale(fig, axes, s, cmap, label="trolley position s [m]"):
    import matplotlib as mpl

    norm = mpl.colors.Normalize(vmin=float(np.min(s)), vmax=float(np.max(s)) if np.ptp(s) > 0 else float(s[0]) + 1.0)
    cm = mpl.colormaps[cmap]
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=cm)
    fig.colorbar(sm, ax=axes, label=label, shrink=0.9)
    return lambda v: cm(norm(v))


def bode_family_figure(family, outputs=("theta", "cp_y"), input="f_x", *, f_hz=None, cmap="viridis"):
    """Bode magnitude and phase of a plant family, the trolley position as a colour scale.

    The frequency responses are ``C (jw I - A)^-1 B + D`` evaluated directly (the numbers
    of :func:`control.frequency_response`; python-control is not imported).

    Parameters
    ----------
    family : PlantFamily or (array_like, list of control.StateSpace)
        The plants and their trolley positions [m].
    outputs : sequence of str, optional
        Output labels (one column each).
    input : str, optional
        Input label.
    f_hz : array_like, optional
        Frequencies [Hz] (default 400 from 0.1 to 20 Hz, log-spaced).
    cmap : str, optional
        Matplotlib colormap of the positions.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.ticker import FixedLocator, NullLocator

    s, members = _family_members(family)
    outputs = [outputs] if isinstance(outputs, str) else list(outputs)
    f = np.logspace(-1, math.log10(20.0), 400) if f_hz is None else np.asarray(f_hz, dtype=float).ravel()
    minor = _log_minor_locs(f[0], f[-1])
    w = 2 * np.pi * f
    fig = _figure(4.8 * len(outputs) + 1.2, 6.0)
    # the columns share f by setting the same limits: sharex makes every layout pass measure
    # the tick labels of all siblings (quadratic in the panels)
    ax = fig.subplots(2, len(outputs), squeeze=False)
    colour = _colour_scale(fig, ax.ravel().tolist(), s, cmap)
    iu = _INPUT_UNITS.get(input, "u")
    resps = [_frequency_responses(m, outputs, input, w) for m in members]
    for j, out in enumerate(outputs):
        unit, scale = _PLANT_UNITS.get(out, ("SI", 1.0))
        for si, resp in zip(s, resps):
            mag = scale * np.abs(resp[out])
            ph = np.degrees(np.unwrap(np.angle(resp[out])))
            ax[0, j].loglog(f, mag + 1e-300, color=colour(si), lw=1.0)
            ax[1, j].semilogx(f, ph, color=colour(si), lw=1.0)
        # an output that vanishes by symmetry at some position (vertical c_p under a horizontal
        # force at mid-span) would stretch the axis over round-off: keep 8 decades
        top = max((ln.get_ydata().max() for ln in ax[0, j].lines), default=1.0)
        ax[0, j].set_ylim(bottom=top * 1e-8)
        ax[0, j].set(ylabel=f"|{out} / {input}| [{unit}/{iu}]", title=f"{input} -> {out}")
        ax[1, j].set(xlabel="f [Hz]", ylabel="phase [deg]")
        ax[0, j].tick_params(labelbottom=False)
        # 8 decades of magnitude: decade ticks only (minor ticks there are clutter, and costly)
        ax[0, j].yaxis.set_minor_locator(NullLocator())
        for a in ax[:, j]:
            a.set_xlim(f[0], f[-1])
            if minor is not None:
                a.xaxis.set_minor_locator(FixedLocator(minor))
            a.grid(alpha=0.3, which="both", axis="x")
            a.grid(alpha=0.3, which="major", axis="y")
    fig.suptitle("Bode diagrams of the linear plant along the travel")
    return _lean(fig)


def step_family_figure(family, outputs=("theta", "cp_y"), input="f_x", *, t_end=6.0, amplitude=100.0, n=1200,
                       cmap="viridis"):
    """Step responses of a plant family, the trolley position as a colour scale.

    Exact zero-order-hold responses (the samples of :func:`control.step_response`;
    python-control is not imported), scaled to a step of ``amplitude``.

    Parameters
    ----------
    family : PlantFamily or (array_like, list of control.StateSpace)
        The plants and their trolley positions [m].
    outputs : sequence of str, optional
        Output labels (one panel each).
    input : str, optional
        Input label.
    t_end : float, optional
        Duration [s].
    amplitude : float, optional
        Step height in the input's unit (a 100 N force step by default).
    n : int, optional
        Number of time samples.
    cmap : str, optional
        Matplotlib colormap of the positions.

    Returns
    -------
    matplotlib.figure.Figure
    """
    s, members = _family_members(family)
    outputs = [outputs] if isinstance(outputs, str) else list(outputs)
    T = np.linspace(0.0, float(t_end), int(n))
    fig = _figure(4.8 * len(outputs) + 1.2, 3.6)
    ax = fig.subplots(1, len(outputs), squeeze=False)[0]
    colour = _colour_scale(fig, ax.tolist(), s, cmap)
    iu = _INPUT_UNITS.get(input, "u").replace("$^2$", "^2")
    resps = [_step_responses(m, outputs, input, T) for m in members]
    for j, out in enumerate(outputs):
        unit, scale = _PLANT_UNITS.get(out, ("SI", 1.0))
        for si, resp in zip(s, resps):
            ax[j].plot(T, scale * amplitude * resp[out], color=colour(si), lw=1.0)
        ax[j].set(xlabel="t [s]", ylabel=f"{out} [{unit}]", title=f"{out} after a {amplitude:g} {iu} step of {input}")
        ax[j].grid(alpha=0.3)
    fig.suptitle("Step responses of the linear plant along the travel")
    return _lean(fig)


_MIGRATION_AXES = {"s": ("trolley position s [m]", 1.0), "m_p": ("payload mass m_p [kg]", 1.0),
                   "l_p": ("cable length l_p [m]", 1.0), "k": ("cable stiffness k [N/m]", 1.0),
                   "m_T": ("trolley mass m_T [kg]", 1.0)}


def pole_migration_figure(migrations, *, fmin_hz=0.3, fmax_hz=12.0, swing_hz=None):
    """Natural frequencies of the plant's poles along parameter sweeps.

    One panel per sweep: ``|p| / 2 pi`` of every tracked pole with ``Im p > 0`` in
    ``[fmin_hz, fmax_hz]``; the swing pole (the branch nearest ``swing_hz`` at the first
    value, or the lowest above ``fmin_hz``) in red, frame modes in blue. The default
    ``fmin_hz`` leaves out the free trolley rolling in the dip its weight makes (~1 mHz).

    Parameters
    ----------
    migrations : sequence of PoleMigration
        Results of :func:`~gantryctl.linearize.pole_migration`.
    fmin_hz : float, optional
        Lowest frequency drawn [Hz].
    fmax_hz : float, optional
        Highest frequency drawn [Hz].
    swing_hz : float, optional
        Frequency [Hz] near which the swing branch starts, for every sweep.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    migrations = list(migrations)
    if not migrations:
        raise GantryError("nothing to plot", field="migrations", value=0, expected="at least one PoleMigration")
    fig = _figure(4.3 * len(migrations), 4.0)
    axes = fig.subplots(1, len(migrations), squeeze=False)[0]
    for ax, m in zip(axes, migrations):
        P = np.asarray(m.poles)
        fhz = np.abs(P) / (2 * np.pi)
        upper = P[0].imag > 1e-9
        cols = [j for j in np.flatnonzero(upper) if fhz[:, j].min() <= fmax_hz and fhz[:, j].max() >= fmin_hz]
        if swing_hz is not None:
            sw = min(cols, key=lambda j: abs(fhz[0, j] - swing_hz)) if cols else None
        else:
            cand = [j for j in cols if fhz[0, j] >= fmin_hz]
            sw = min(cand, key=lambda j: fhz[0, j]) if cand else None
        for j in cols:
            if j != sw:
                ax.plot(m.values, fhz[:, j], color="tab:blue", lw=0.9, alpha=0.8)
        if sw is not None:
            ax.plot(m.values, fhz[:, sw], color="tab:red", lw=2.0, marker="o", ms=3)
        xl, _ = _MIGRATION_AXES.get(m.parameter, (m.parameter, 1.0))
        where = f" (s = {m.s:g} m)" if m.s is not None else ""
        ax.set(xlabel=xl, ylabel="natural frequency |p|/2pi [Hz]", title=f"poles over {m.parameter}{where}")
        ax.set_yscale("log")
        ax.set_ylim(fmin_hz, fmax_hz * 1.05)
        ax.grid(alpha=0.3, which="both")
    handles = [Line2D([], [], color="tab:red", lw=2.0, marker="o", ms=3, label="payload swing"),
               Line2D([], [], color="tab:blue", lw=0.9, label="frame and coupled modes")]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=9)
    fig.suptitle("Pole migration of the linear plant (undamped: the poles stay on the imaginary axis)")
    return _lean(fig)


# ----------------------------------------------------------------------------------------
# closed loops
# ----------------------------------------------------------------------------------------
def closed_loop_figure(results, *, target=None, signals=("x_T", "theta", "f_drive", "cp_y"), title=None,
                       styles=None):
    """Closed-loop transfers compared: trolley position, swing, drive force, c_p.

    Parameters
    ----------
    results : dict of str to SimulationResult
        Results by controller label.
    target : float, optional
        Target trolley position [m], drawn as a dotted line in the ``x_T`` panel.
    signals : sequence of str, optional
        Signals drawn, one panel each.
    title : str, optional
        Figure title.
    styles : dict of str to (str, str), optional
        ``label -> (colour, line style)`` (see :func:`time_histories_figure`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _time_histories(results, signals, rigid=(), title=title, ncols=2, styles=styles, legend="figure")
    if target is not None and "x_T" in signals:
        ax = fig.axes[list(signals).index("x_T")]
        ax.axhline(float(target), color="k", ls=":", lw=0.8)
        ax.annotate(f"target {float(target):g} m", xy=(1.0, float(target)), xycoords=("axes fraction", "data"),
                    xytext=(-4, -12), textcoords="offset points", ha="right", fontsize=8)
    return _lean(fig)


def metrics_table_rows(rows):
    """The metrics table of :func:`~gantryctl.analysis.format_metrics_table` as cells.

    Parameters
    ----------
    rows : dict of str to TransferMetrics
        Runs by label, in column order.

    Returns
    -------
    header : list of str
    body : list of list of str
    """
    md = format_metrics_table(rows, markdown=True).splitlines()
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in md]
    return cells[0], cells[2:]


# ----------------------------------------------------------------------------------------
# files
# ----------------------------------------------------------------------------------------
def figure_bytes(fig, fmt="png", *, dpi=100):
    """Render a figure to bytes.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    fmt : {"png", "svg"}, optional
        Output format.
    dpi : int, optional
        Resolution of PNG output.

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    meta = {"Date": None} if fmt == "svg" else None
    # zlib level 3, not Pillow's 6: the same pixels, 4 % more bytes, encoded in half the time
    extra = {"pil_kwargs": {"compress_level": 3}} if fmt == "png" else {}
    fig.savefig(buf, format=fmt, dpi=dpi, metadata=meta, **extra)
    return buf.getvalue()


def figure_images(fig, formats=("png", "svg"), *, dpi=100):
    """Render a figure to several formats with its layout computed once.

    The first format is drawn with the figure's layout engine (constrained layout: the
    costly part, every tick label measured in two passes; none for the mode shapes, whose
    margins are fixed); the others reuse the axes
    positions it set (the engine is switched off for them and restored afterwards), so
    the files show the same layout.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    formats : sequence of {"png", "svg"}, optional
        Output formats, in rendering order.
    dpi : int, optional
        Resolution of PNG output.

    Returns
    -------
    dict of str to bytes
    """
    formats = list(formats)
    out = {formats[0]: figure_bytes(fig, formats[0], dpi=dpi)} if formats else {}
    if len(formats) > 1:
        engine = fig.get_layout_engine()
        fig.set_layout_engine("none")
        try:
            for fmt in formats[1:]:
                out[fmt] = figure_bytes(fig, fmt, dpi=dpi)
        finally:
            fig.set_layout_engine(engine)
    return out


def save_figure(fig, path, *, dpi=110):
    """Write a figure to ``path`` (format from the suffix: PNG, SVG, PDF).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or pathlib.Path
        Output file.
    dpi : int, optional
        Resolution of raster output.

    Returns
    -------
    pathlib.Path
    """
    p = Path(path)
    fig.savefig(p, dpi=dpi)
    return p


def check_output_dir(path, *, field="out"):
    """Create ``path`` if needed and check it is a writable directory (before any work).

    Parameters
    ----------
    path : str or pathlib.Path
        Output directory.
    field : str, optional
        Option name for the error message.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    GantryError
        If ``path`` is a file, cannot be created, or is not writable.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise GantryError("exists and is not a directory", field=field, value=str(p), expected="a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GantryError(f"cannot create the output directory ({exc.strerror})", field=field, value=str(p),
                          expected="a directory that can be created") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise GantryError("directory is not writable", field=field, value=str(p), expected="a writable directory")
    return p


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1250px;margin:1.5em auto;
padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em;border-bottom:2px solid #345;padding-bottom:.2em}h2{font-size:1.25em;margin-top:1.8em;
color:#234}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}th,td{border:1px solid #bbb;padding:.2em .55em;
text-align:right}th{background:#eef2f6}td:first-child,th:first-child{text-align:left}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.88em;color:#555}
pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:.85em}.note{color:#8a5a00}
caption{caption-side:top;text-align:left;font-size:.9em;color:#444;padding:.2em 0}
"""


def _slug(text):
    return re.sub(r"[^a-z0-9]+", "_", str(text).lower()).strip("_") or "figure"


class HTMLReport:
    """A self-contained HTML report: sections, text, tables and embedded figures.

    Figures are rendered when added, embedded in the page as base64 PNG (the page opens
    from disk with nothing beside it) and also written as PNG and SVG files by
    :meth:`write`.

    Parameters
    ----------
    title : str
        Page title.
    subtitle : str, optional
        A line under the title.
    dpi : int, optional
        Resolution of the PNG figures.
    svg : bool, optional
        Also render every figure as SVG (written beside the page).
    """

    def __init__(self, title, *, subtitle=None, dpi=100, svg=True):
        self.title = str(title)
        self.subtitle = subtitle
        self.dpi = int(dpi)
        self.svg = bool(svg)
        self._parts = []
        self.figures = {}
        self.tables = []

    def section(self, title, text=None):
        """Start a section.

        Parameters
        ----------
        title : str
            Heading.
        text : str, optional
            A paragraph under it.
        """
        self._parts.append(f"<h2>{html.escape(str(title))}</h2>")
        if text:
            self.paragraph(text)

    def paragraph(self, text, *, note=False):
        """Add a paragraph of plain text (escaped).

        Parameters
        ----------
        text : str
            The text.
        note : bool, optional
            Set off as a note (a skipped section, a warning).
        """
        cls = ' class="note"' if note else ""
        self._parts.append(f"<p{cls}>{html.escape(str(text))}</p>")

    def preformatted(self, text):
        """Add a block of preformatted text (a text table).

        Parameters
        ----------
        text : str
            The text.
        """
        self._parts.append(f"<pre>{html.escape(str(text))}</pre>")

    def table(self, header, rows, *, caption=None, table_id=None):
        """Add a table.

        Parameters
        ----------
        header : sequence of str
            Column headings.
        rows : sequence of sequence
            Cells; numbers are written with :func:`format_number`.
        caption : str, optional
            Caption above the table.
        table_id : str, optional
            ``id`` attribute (tests and scripts find tables by it).
        """
        header = [str(h) for h in header]
        body = [[c if isinstance(c, str) else format_number(c) for c in r] for r in rows]
        if not body or any(len(r) != len(header) for r in body):
            raise GantryError("a table needs rows as long as its header", field="rows",
                              value=[len(r) for r in body], expected=f"at least one row of {len(header)} cells")
        tid = f' id="{html.escape(table_id)}"' if table_id else ""
        out = [f"<table{tid}>"]
        if caption:
            out.append(f"<caption>{html.escape(caption)}</caption>")
        out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>")
        for r in body:
            out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>")
        out.append("</table>")
        self._parts.append("\n".join(out))
        self.tables.append((table_id, header, body))

    def figure(self, fig, name, *, caption=None):
        """Add a figure: rendered to PNG (embedded) and SVG (kept for :meth:`write`).

        Parameters
        ----------
        fig : matplotlib.figure.Figure
            The figure.
        name : str
            File stem of the PNG / SVG files (made unique).
        caption : str, optional
            Caption under the figure.
        """
        img = figure_images(fig, ("png", "svg") if self.svg else ("png",), dpi=self.dpi)
        self.image(name, img["png"], img.get("svg"), caption=caption)

    def image(self, name, png, svg=None, *, caption=None):
        """Add a figure already rendered (by :func:`figure_images`, e.g. in another process).

        Parameters
        ----------
        name : str
            File stem of the PNG / SVG files (made unique).
        png : bytes
            The PNG (embedded in the page).
        svg : bytes, optional
            The SVG (written beside the page when the report keeps SVG).
        caption : str, optional
            Caption under the figure.
        """
        stem = _slug(name)
        base, k = stem, 2
        while stem in self.figures:
            stem, k = f"{base}_{k}", k + 1
        self.figures[stem] = (png, svg if self.svg else None)
        b64 = base64.b64encode(png).decode("ascii")
        alt = html.escape(caption or stem)
        cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
        self._parts.append(f'<figure id="fig-{stem}"><img alt="{alt}" src="data:image/png;base64,{b64}">{cap}</figure>')

    def data(self, obj, element_id="summary"):
        """Embed JSON data in the page (``<script type="application/json">``).

        Parameters
        ----------
        obj : object
            JSON-serialisable data.
        element_id : str, optional
            ``id`` of the script element.
        """
        text = json.dumps(obj, indent=1, allow_nan=False).replace("</", "<\\/")
        self._parts.append(f'<script type="application/json" id="{html.escape(element_id)}">{text}</script>')

    def html(self):
        """The page as one string.

        Returns
        -------
        str
        """
        head = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(self.title)}'
                f"</title><style>{_CSS}</style></head><body>\n<h1>{html.escape(self.title)}</h1>")
        sub = f"<p>{html.escape(self.subtitle)}</p>" if self.subtitle else ""
        return head + sub + "\n" + "\n".join(self._parts) + "\n</body></html>\n"

    def write(self, out_dir):
        """Write ``index.html`` and ``figures/<name>.png`` / ``.svg`` into ``out_dir``.

        Every file is written atomically. A figure written without SVG removes its SVG
        from an earlier report in the same place, which would show an older run.

        Parameters
        ----------
        out_dir : str or pathlib.Path
            Output directory (created if needed).

        Returns
        -------
        pathlib.Path
            The ``index.html`` written.
        """
        from .result import atomic_write

        d = check_output_dir(out_dir)
        fd = d / "figures"
        fd.mkdir(exist_ok=True)
        for stem, (png, svg) in self.figures.items():
            with atomic_write(fd / f"{stem}.png") as tmp:
                tmp.write_bytes(png)
            if svg is not None:
                with atomic_write(fd / f"{stem}.svg") as tmp:
                    tmp.write_bytes(svg)
            else:  # an SVG of this figure from an earlier run (--svg) would be out of date
                (fd / f"{stem}.svg").unlink(missing_ok=True)
        page = d / "index.html"
        with atomic_write(page) as tmp:
            tmp.write_text(self.html(), encoding="utf-8")
        return page


def format_number(v):
    """A number as the report writes it (6 significant digits; ``-`` for NaN / None).

    Parameters
    ----------
    v : float or int or bool or None
        The value.

    Returns
    -------
    str
    """
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if math.isnan(v):
        return "-"
    return f"{v:.6g}"



# ----------------------------------------------------------------------------------------
# ``gantryctl report``: saved results -> report
# ----------------------------------------------------------------------------------------
class ResultFile:
    """A saved result and what its file says about where it came from.

    Parameters
    ----------
    path : pathlib.Path
        The ``.npz`` file.
    result : SimulationResult
        Its content (one run of the file).
    notes : list of str
        Provenance warnings (another gantryctl version, another model hash).
    label : str, optional
        The run's label in a file of several runs (``gantryctl simulate --out``); by
        default ``info["label"]`` or the file stem.
    """

    def __init__(self, path, result, notes, label=None):
        self.path = Path(path)
        self.result = result
        self.notes = list(notes)
        self._label = label

    @property
    def label(self):
        """Label of the run: its label in the file, ``info["label"]`` or the file stem."""
        return str(self._label or self.result.info.get("label") or self.path.stem)


def _provenance_notes(p, res, ref_hash):
    """Notes on a result from another gantryctl version or another model.

    Parameters
    ----------
    p : pathlib.Path
        The result's file (named in the notes).
    res : SimulationResult
        The result.
    ref_hash : list
        ``[file name, model hash]`` of the first result that has one; filled here from
        ``res`` while it is empty.

    Returns
    -------
    list of str
    """
    from . import __version__
    from .result import file_hash

    notes = []
    ver = res.info.get("gantryctl")
    if ver is None:
        notes.append(f"{p.name}: no gantryctl version recorded (this is {__version__})")
    elif str(ver) != __version__:
        notes.append(f"{p.name}: written by gantryctl {ver}, this is {__version__}")
    h = res.info.get("model_hash")
    if h is not None:
        if not ref_hash:
            ref_hash[:] = [p.name, h]
        elif h != ref_hash[1]:
            notes.append(f"{p.name}: model hash {h[:12]} differs from {ref_hash[0]}'s {ref_hash[1][:12]}")
        mf = res.info.get("model_file")
        if mf and Path(mf).is_file():
            now = file_hash(mf)
            if now != h:
                notes.append(f"{p.name}: model file {mf} changed since the run (hash {h[:12]}, now {now[:12]})")
    return notes


def load_results(paths):
    """Load saved results and check their provenance against this gantryctl and each other.

    A file may hold one result (:meth:`SimulationResult.save`) or several
    (``gantryctl simulate --out``, :func:`gantryctl.result.save_runs`); each run becomes
    its own :class:`ResultFile`, labelled by its label in the file. A result written by
    another gantryctl version, or whose model hash differs from the first one's (or from
    the current content of the model file it names in ``info["model_file"]``), gets a
    note naming the file and both versions or hashes; the runs of one file share their
    notes, which are given once (on the file's first run).

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        ``.npz`` files.

    Returns
    -------
    list of ResultFile

    Raises
    ------
    GantryError
        If no path is given, a file is missing or is not a gantryctl result (the message
        names the file, the missing key and what was expected).
    """
    from .result import load_runs

    paths = [Path(p) for p in paths]
    if not paths:
        raise GantryError("no result files", field="results", value=0, expected="one or more .npz files")
    out = []
    ref_hash = []
    for p in paths:
        runs = load_runs(p)
        said = set()
        for lab, res in runs.items():
            notes = [n for n in _provenance_notes(p, res, ref_hash) if n not in said]
            said.update(notes)
            out.append(ResultFile(p, res, notes, label=lab))
    return out


def _run_row(rf, label):
    r = rf.result
    info = r.info
    th = _signal(r, "theta")
    cp = _signal(r, "cp_y")
    dt = r.dt()
    peaks = dominant_frequencies(th, dt, n=1, fmax=3.0) if th is not None and th.size >= 16 and np.any(th) else []
    return [label, rf.path.name, str(info.get("simulator", "?")), str(info.get("gantryctl", "?")),
            (str(info.get("model_hash"))[:12] if info.get("model_hash") else "-"),
            float(r.time[-1] - r.time[0]), float(info.get("dt", dt)),
            float(np.degrees(np.max(np.abs(th)))) if th is not None else None,
            float(peaks[0].frequency) if peaks else None,
            float(1e3 * np.max(np.abs(cp))) if cp is not None else None,
            "yes" if r.truncated else "no"]


def results_report(paths, out_dir, *, title="gantryctl report", target=None, progress=None):
    """Build the HTML report of saved simulation results (``gantryctl report``).

    The output directory is checked first. Every run of every file is its own labelled
    result (:func:`load_results`; a label already taken by another file's run becomes
    ``<file stem>/<label>``). The report holds a table of the runs (label, file,
    simulator, version, model hash, duration, peak swing, swing frequency, peak c_p
    deflection), the provenance notes of :func:`load_results`, time histories, swing
    spectra and, with a ``target``, the transfer-metrics table of every run that moves a
    trolley (``x_T`` and ``theta``; the others get a note).

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        Result files (``.npz``): one result or several runs each.
    out_dir : str or pathlib.Path
        Output directory (created if needed): ``index.html`` and ``figures/``.
    title : str, optional
        Page title.
    target : float, optional
        Target trolley position [m] of closed-loop transfers (enables the metrics table).
    progress : callable, optional
        Called with a short text before each stage (the CLI shows it on a terminal).

    Returns
    -------
    tuple of (pathlib.Path, list of str)
        The page written and the provenance notes.
    """
    from .analysis import transfer_metrics

    out_dir = check_output_dir(out_dir)
    say = progress or (lambda text: None)
    say("loading results")
    files = load_results(paths)
    results, labels = {}, []
    for rf in files:
        # the same run label in two files ("rigid" of two scenarios): name the file
        lab = rf.label if rf.label not in results else f"{rf.path.stem}/{rf.label}"
        base, k = lab, 2
        while lab in results:
            lab, k = f"{base} ({k})", k + 1
        results[lab] = rf.result
        labels.append(lab)
    notes = [n for rf in files for n in rf.notes]
    n_files = len({rf.path for rf in files})
    rep = HTMLReport(title, subtitle=f"{len(files)} run(s) from {n_files} result file(s)")
    rep.section("Runs")
    for n in notes:
        rep.paragraph(n, note=True)
    rep.table(["run", "file", "simulator", "gantryctl", "model hash", "duration [s]", "dt [s]", "max |theta| [deg]",
               "f_theta [Hz]", "max |cp_y| [mm]", "truncated"],
              [_run_row(rf, lab) for rf, lab in zip(files, labels)], caption="Runs and their provenance",
              table_id="runs")
    say("time histories")
    names = [n for n in ("x_T", "theta", "phi", "f_drive", "cp_x", "cp_y")
             if any(n in r and np.any(_signal(r, n)) for r in results.values())]
    if names:
        rep.section("Time histories")
        rep.figure(time_histories_figure(results, names), "time_histories",
                   caption="Named signals of every run (rigid crane dashed, flexible solid)")
    if any(np.any(_signal(r, "theta")) for r in results.values() if "theta" in r):
        say("spectra")
        rep.section("Spectra")
        rep.figure(spectra_figure(results, "theta"), "spectrum_theta",
                   caption="Amplitude spectrum of the in-plane swing with the peaks labelled")
    if target is not None:
        say("metrics")
        rep.section("Transfer metrics", f"target x_T = {target:g} m (definitions: docs/metrics.md)")
        moves = {lab: r for lab, r in results.items() if "x_T" in r and "theta" in r}
        for lab in results:
            if lab not in moves:  # a case II moving load: no trolley transfer to measure
                rep.paragraph(f"{lab}: no transfer metrics (the run has no x_T and theta signals)", note=True)
        rows = {}
        for lab, r in moves.items():
            g = lambda n: _signal(r, n)  # noqa: E731
            rows[lab] = transfer_metrics(r.time, r["x_T"], r["theta"], target=target, theta_dot=g("theta_dot"),
                                         x_T_dot=g("x_T_dot"), x_T_ddot=g("x_T_ddot"), force=g("f_drive"),
                                         cp=g("cp_y"))
        if rows:
            header, body = metrics_table_rows(rows)
            rep.table(header, body, table_id="metrics")
            rep.figure(closed_loop_figure(moves, target=target), "closed_loop", caption="The transfers compared")
    say("writing")
    return rep.write(out_dir), notes
