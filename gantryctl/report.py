"""Figures from results only (matplotlib, no recomputation).

``crane_figure`` draws the thesis-style panels of a case I/III run set: swing angles against
the rigid model with their deviation (Figs. 5.13-5.14), the c_p displacements with the static
deflection (Fig. 5.15), the swing spectrum (Fig. 5.16) and phase portraits.
"""

from __future__ import annotations

import numpy as np

from .analysis import spectrum
from .errors import GantryError

__all__ = ["phase_portrait", "crane_figure", "save_crane_figure"]


def phase_portrait(run, angle="theta"):
    """The phase-plane trajectory of a swing angle.

    Parameters
    ----------
    run : CraneRun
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
    runs : dict of str to CraneRun
        Runs to draw; a run whose flexibility is "rigid" is the reference for the
        deviations.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if not runs:
        raise GantryError("nothing to plot", field="runs", value=0, expected="at least one run")
    rigid = next((r for r in runs.values() if r.info.get("flexibility") == "rigid"), None)
    fig, ax = plt.subplots(2, 3, figsize=(15, 8), constrained_layout=True)
    for lab, r in runs.items():
        t = r.time
        deg = np.degrees
        ax[0, 0].plot(t, deg(r["theta"]), label=lab, lw=1)
        ax[0, 1].plot(t, deg(r["phi"]), label=lab, lw=1)
        if rigid is not None and r is not rigid and rigid.time.size == t.size:
            ax[0, 2].plot(t, deg(r["theta"] - rigid["theta"]), label=f"{lab}: dtheta", lw=1)
        if "cp.uy" in r.frame_names and np.ptp(r["cp.uy"]) > 0:
            for d, ls in (("ux", ":"), ("uy", "-"), ("uz", "--")):
                ax[1, 0].plot(t, 1e3 * r[f"cp.{d}"], ls, lw=1, label=f"{lab} {d}")
            st = r.info.get("static_cp")
            if st is not None:
                ax[1, 0].axhline(1e3 * st[1], color="k", lw=0.6, ls="--")
        dt = float(t[1] - t[0])
        f, S, _ = spectrum(r["theta"], dt)
        keep = f < 3.0
        ax[1, 1].semilogy(f[keep], S[keep] + 1e-300, lw=1, label=lab)
        th, thd = phase_portrait(r, "theta")
        ax[1, 2].plot(deg(th), deg(thd), lw=0.6, label=lab)
    ax[0, 0].set(xlabel="t [s]", ylabel="theta [deg]", title="in-plane swing")
    ax[0, 1].set(xlabel="t [s]", ylabel="phi [deg]", title="out-of-plane swing")
    ax[0, 2].set(xlabel="t [s]", ylabel="[deg]", title="flexible minus rigid")
    ax[1, 0].set(xlabel="t [s]", ylabel="[mm]", title="c_p displacement (dashed: static uy)")
    ax[1, 1].set(xlabel="f [Hz]", ylabel="|Theta(f)|", title="swing spectrum")
    ax[1, 2].set(xlabel="theta [deg]", ylabel="theta rate [deg/s]", title="phase portrait")
    for a in ax.ravel():
        if a.lines:
            a.legend(fontsize=7)
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def save_crane_figure(runs, path, *, title=None, dpi=110):
    """Draw :func:`crane_figure` and write it to ``path`` (PNG, PDF, SVG by suffix).

    Parameters
    ----------
    runs : dict of str to CraneRun
        Runs to draw.
    path : str or Path
        Output file.
    title : str, optional
        Figure title.
    dpi : int
        Resolution of raster output.
    """
    import matplotlib.pyplot as plt

    fig = crane_figure(runs, title=title)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
