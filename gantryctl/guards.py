"""Numerical guards: checks that refuse inputs and results outside the models' validity.

Each guard either returns quietly (with the figure it checked) or raises a
:class:`~gantryctl.errors.GantryError` / :class:`~gantryctl.errors.SimulationError` that
names the field, the value and the admissible range:

* :func:`check_run_size`: a run whose result would not fit in memory (``dt = 1e-9``,
  ``t_end = 1e7``) is refused before any allocation;
* :func:`check_frame_conditioning`: elements far shorter than their section's radius of
  gyration (Euler-Bernoulli beams no longer hold and K is ill-conditioned);
* :func:`check_static_sag`: a crane far too heavy for its frame (static sag under the
  trolley beyond :data:`SAG_LIMIT` of the span: the small-displacement frame model no
  longer holds);
* :func:`check_swing_step`: a free trolley much lighter than its payload swings through
  the bottom in a short burst (time :func:`swing_crossing_time`) that a step sized by
  RK4 stability alone does not resolve (energy errors of 30 % were found);
* :func:`check_cable_tension` / :func:`slack_index`: the elastic cable going slack
  (tension ``k delta <= 0``: the spring model of the cable no longer holds);
* :func:`check_result`: the hook for the simulators (finite results, cable tension);
* :func:`check_output`: an output file that cannot be written is refused before the run.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .errors import GantryError, SimulationError

__all__ = ["SAG_LIMIT", "SLENDERNESS_MIN", "MEMORY_LIMIT_BYTES", "check_run_size", "check_frame_conditioning",
           "static_sag", "check_static_sag", "swing_crossing_time", "check_swing_step", "slack_index", "check_cable_tension", "check_result", "check_output"]

#: Largest static sag under the trolley, as a fraction of the top-beam span [-]. Beyond
#: it the linear (small-displacement) frame model and the crane's "level rail" are far
#: outside their range: 1/100 is ~3x the usual serviceability limit of crane girders (L/300...L/1000).
SAG_LIMIT = 1.0 / 100.0

#: Smallest element length over the section's radius of gyration sqrt(I/A) [-]. Shorter
#: elements are no Euler-Bernoulli beams and make K ill-conditioned (a 1 m bar in 20 000
#: elements, L_e / r = 0.012, reads as a mechanism).
SLENDERNESS_MIN = 0.05

#: Largest result a run may allocate [bytes] (the simulators' ``MEMORY_LIMIT_BYTES``).
MEMORY_LIMIT_BYTES = 4 * 2**30


def check_run_size(t_end, dt, n_signals, *, field="t_end", dt_field="dt", limit=MEMORY_LIMIT_BYTES):
    """Refuse a run whose recorded histories would exceed ``limit`` bytes.

    Parameters
    ----------
    t_end, dt : float
        End time and time step [s] (finite, > 0: checked by the caller).
    n_signals : int
        Float64 values recorded per time step (states, outputs, inputs, work arrays).
    field, dt_field : str, optional
        Names of the two settings, for the message.
    limit : int, optional
        Memory limit [bytes].

    Returns
    -------
    int
        Number of time steps.

    Raises
    ------
    GantryError
        With the memory the run would need and the largest ``t_end`` (or smallest ``dt``)
        that fits.
    """
    n = t_end / dt
    need = (n + 1.0) * n_signals * 8.0
    if not math.isfinite(need) or need > limit:
        n_max = limit / (8.0 * n_signals) - 1.0
        raise GantryError(f"the run would need {need / 2**30:.3g} GiB for its {n:.3g} time steps",
                          field=f"{field} / {dt_field}", value=f"t_end = {t_end:g} s, dt = {dt:g} s",
                          expected=f"a result under {limit / 2**30:.0f} GiB: t_end <= {n_max * dt:.4g} s "
                                   f"at this dt, or dt >= {t_end / n_max:.3g} s for this t_end")
    return int(round(n))


def check_frame_conditioning(frame, *, minimum=SLENDERNESS_MIN):
    """Refuse elements far shorter than their section (ill-conditioned stiffness).

    Parameters
    ----------
    frame : Frame
        The frame.
    minimum : float, optional
        Smallest admissible ``L_e / r`` with ``r = sqrt(max(Iy, Iz) / A)`` [-].

    Returns
    -------
    float
        The smallest ``L_e / r`` of the frame.

    Raises
    ------
    GantryError
        Naming the element group, the ratio and the element length.
    """
    p = frame.element_props()
    r = np.sqrt(np.maximum(p["Iy"], p["Iz"]) / p["A"])
    ratio = np.asarray(frame.lengths) / r
    i = int(np.argmin(ratio))
    if ratio[i] < minimum:
        grp = frame.element_groups[i] if frame.element_groups else f"element {i}"
        raise GantryError(f"elements far shorter than their section (element {i}, {grp}: length "
                          f"{frame.lengths[i]:.3g} m, radius of gyration {r[i]:.3g} m): Euler-Bernoulli beams do "
                          "not hold and the stiffness matrix is ill-conditioned", field="frame.n_elements",
                          value=f"L_e / r = {ratio[i]:.3g}", expected=f"L_e / r >= {minimum:g}: fewer elements")
    return float(ratio[i])


def static_sag(frame_or_fem, weight, positions=None):
    """Static vertical deflection [m] under a weight at points of the top beam.

    Parameters
    ----------
    frame_or_fem : Frame or FEModel
        The frame.
    weight : float
        Vertical load [N] (acting along -y).
    positions : array_like, optional
        Positions along the top beam [m]; default 21 points over the span.

    Returns
    -------
    positions, sag : numpy.ndarray
        Positions [m] and the downward deflection of the load point (> 0 downward) [m].
    """
    import scipy.sparse.linalg as spla

    from .fe.assemble import FEModel, assemble, check_mechanism
    from .loads import TopBeam

    try:
        w = float(weight)
    except (TypeError, ValueError):
        w = math.nan
    if not math.isfinite(w):
        raise GantryError("the weight must be a finite force", field="weight", value=weight, expected="a finite N")
    fem = frame_or_fem if isinstance(frame_or_fem, FEModel) else assemble(frame_or_fem)
    top = TopBeam(fem.frame, fem.R)
    x = np.linspace(0.0, top.length, 21) if positions is None else np.atleast_1d(np.asarray(positions, float))
    k, Ng, _, _ = top.shape_functions(x)
    P = np.array([0.0, -w, 0.0])
    F = np.zeros((fem.n_dofs, x.size))
    ed = fem.element_dofs[top.elements[k]]
    for j in range(x.size):
        F[ed[j], j] += Ng[j].T @ P
    try:
        lu = spla.splu(fem.Kff.tocsc())
    except RuntimeError:
        check_mechanism(fem)
        raise
    U = fem.expand(lu.solve(F[fem.free]))
    sag = -np.array([Ng[j][1] @ U[ed[j], j] for j in range(x.size)])
    return x, sag


def check_static_sag(frame_or_fem, weight, *, positions=None, limit=SAG_LIMIT, field="crane"):
    """Refuse a crane far too heavy for its frame (static sag beyond ``limit`` of the span).

    Parameters
    ----------
    frame_or_fem : Frame or FEModel
        The frame.
    weight : float
        The crane's weight ``(m_T + m_p) g`` [N].
    positions : array_like, optional
        Trolley positions to check [m]; default 21 points over the span.
    limit : float, optional
        Largest sag over span [-].
    field : str, optional
        Name of the crane setting, for the message.

    Returns
    -------
    float
        The largest sag over span [-].

    Raises
    ------
    GantryError
        With the sag, where it occurs, and the weight the frame can take.
    """
    x, sag = static_sag(frame_or_fem, weight, positions)
    span = float(x.max()) if positions is None else _span(frame_or_fem)
    i = int(np.argmax(np.abs(sag)))
    ratio = abs(float(sag[i])) / span
    if not math.isfinite(ratio) or ratio > limit:
        w_max = abs(weight) * limit / ratio if ratio > 0 else math.inf
        raise GantryError(f"the crane is far too heavy for this frame: static sag {1e3 * sag[i]:.4g} mm under the "
                          f"trolley at x_T = {x[i]:.4g} m is 1/{1 / ratio:.3g} of the {span:g} m span "
                          f"(small-displacement model)", field=field,
                          value=f"(m_T + m_p) g = {abs(weight):.6g} N",
                          expected=f"a sag <= 1/{1 / limit:g} of the span: a weight <= {w_max:.4g} N "
                                   f"(m_T + m_p <= {w_max / 9.81:.4g} kg at g = 9.81) or a stiffer frame")
    return ratio


def _span(frame_or_fem):
    fr = getattr(frame_or_fem, "frame", frame_or_fem)
    return float(fr.top_beam_length)


def slack_index(delta, k=None, delta_dot=None, c_delta=0.0):
    """Index of the first sample with the cable slack (tension <= 0), or None.

    The tension of the cable spring is ``k delta + c_delta delta_dot``; a cable cannot
    push, so ``<= 0`` means the spring model no longer holds.

    Parameters
    ----------
    delta : array_like
        Cable stretch [m].
    k : float, optional
        Cable stiffness [N/m] (only its sign matters; ``inf``: rigid cable, never slack).
    delta_dot : array_like, optional
        Stretch rate [m/s], for the damper's share.
    c_delta : float, optional
        Cable damping [N s/m].

    Returns
    -------
    int or None
    """
    if k is not None and not math.isfinite(float(k)):
        return None
    d = np.asarray(delta, dtype=float)
    kk = 1.0 if k is None else float(k)
    tension = kk * d
    if delta_dot is not None and c_delta:
        tension = tension + float(c_delta) * np.asarray(delta_dot, dtype=float)
    bad = np.flatnonzero(~(tension > 0.0))
    return int(bad[0]) if bad.size else None


def check_cable_tension(time, delta, k, *, delta_dot=None, c_delta=0.0):
    """Raise :class:`SimulationError` where the cable goes slack.

    Parameters
    ----------
    time : array_like
        Sample times [s].
    delta : array_like
        Cable stretch [m].
    k : float
        Cable stiffness [N/m].
    delta_dot : array_like, optional
        Stretch rate [m/s].
    c_delta : float, optional
        Cable damping [N s/m].

    Raises
    ------
    SimulationError
        Naming the time and the stretch.
    """
    i = slack_index(delta, k, delta_dot, c_delta)
    if i is not None:
        raise SimulationError(f"the cable went slack at t = {float(np.asarray(time)[i]):.6g} s (tension k delta <= 0): "
                              "the elastic-cable (spring) model no longer holds", field="delta",
                              value=float(np.asarray(delta)[i]),
                              expected="delta > 0 m throughout: a smaller swing or vertical excitation, a stiffer "
                                       "cable, or the rigid-cable model")


def check_result(res, *, on_slack="truncate"):
    """Check a :class:`~gantryctl.result.SimulationResult`: finite, cable in tension.

    The hook for :meth:`gantryctl.simulators.Simulator.run` (``return
    check_result(rec.result(info, energy))``).

    Parameters
    ----------
    res : SimulationResult
        A finished run.
    on_slack : {"truncate", "raise"}, optional
        Keep the samples before the cable went slack, marked ``info["truncated"]`` with
        the message (default), or raise.

    Returns
    -------
    SimulationResult
        ``res`` itself when all is well.

    Raises
    ------
    SimulationError
        For non-finite values, or a slack cable with ``on_slack="raise"``.
    """
    if on_slack not in ("truncate", "raise"):
        raise GantryError("unknown slack handling", field="on_slack", value=on_slack, expected="truncate or raise")
    for nm, arr in (("states", res.states), ("outputs", res.outputs)):
        ok = np.isfinite(arr)
        if not ok.all():
            j = int(np.argmax(~ok.all(axis=0)))
            row = int(np.argmax(~ok[:, j]))
            names = res.state_names if nm == "states" else res.output_names
            raise SimulationError("the result contains non-finite values", field=f"{nm}.{names[row]}",
                                  value=f"t = {res.time[j]:.6g} s", expected="finite values")
    if "delta" not in res.state_names:
        return res
    crane = res.info.get("crane", {}) or {}
    k = crane.get("k", 1.0)
    dd = res["delta_dot"] if "delta_dot" in res else None
    delta = res["delta"]
    # an unstretched start (delta0 = 0, tension 0) is allowed: the weight stretches it at once
    skip = 1 if delta.size and delta[0] == 0.0 else 0
    i = slack_index(delta[skip:], k, None if dd is None else dd[skip:], crane.get("c_delta", 0.0) or 0.0)
    if i is None:
        return res
    i += skip
    if on_slack == "raise" or i == 0:
        check_cable_tension(res.time, res["delta"], k, delta_dot=dd, c_delta=crane.get("c_delta", 0.0) or 0.0)
    msg = (f"the cable went slack at t = {res.time[i]:.6g} s (delta = {res['delta'][i]:.3g} m, tension <= 0): "
           "the elastic-cable model no longer holds after it")
    info = dict(res.info, truncated=True, message=msg, slack_time=float(res.time[i]))
    return dataclasses.replace(res, time=res.time[:i], states=res.states[:, :i], outputs=res.outputs[:, :i],
                               inputs=res.inputs[:, :i], info=info)


def check_output(path, *, field="--out", suffixes=None):
    """Check, before any long work, that ``path`` can be written: suffix, directory, rights.

    :func:`gantryctl.result.check_writable` plus a real probe: a temporary file is
    created and removed in the target directory (``os.access`` says yes for root in
    ``/proc`` and on read-only mounts).

    Parameters
    ----------
    path : str or pathlib.Path
        The output file.
    field : str, optional
        The option, for the message.
    suffixes : sequence of str, optional
        Allowed suffixes.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    GantryError
        Naming the option, the path and what is wrong.
    """
    import os
    import tempfile
    from pathlib import Path

    from .result import check_writable

    p = check_writable(path, field=field, suffixes=suffixes)
    d = p.parent if str(p.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=d)
    except OSError as exc:
        raise GantryError(f"cannot create files in {d} ({exc.strerror or exc})", field=field, value=str(path),
                          expected="a path in a writable directory") from None
    os.close(fd)
    os.unlink(tmp)
    if p.exists() and not os.access(p, os.W_OK):
        raise GantryError("the existing file is not writable", field=field, value=str(path),
                          expected="a writable file name")
    return p


def swing_crossing_time(crane, theta0, phi0=0.0):
    """Time [s] the swing of a free trolley spends in its fast zone near the bottom.

    With a free (force-driven) trolley the in-plane swing obeys, roughly,
    ``theta'' ~ -(g / l) sin(theta) (m_T + m_p) / (m_T + m_p sin^2 theta)``: for
    ``m_T << m_p`` it is slow at large angles and fast within ``|theta| < sqrt(m_T / m_p)``,
    which the payload crosses at the rate ``theta_dot^2 = 2 g (1 - cos theta0 cos phi0)
    (m_T + m_p) / (l m_T)`` (energy and zero horizontal momentum). The crossing time is
    ``tau = m_T / sqrt(m_p (m_T + m_p)) * sqrt(l / (2 g (1 - cos theta0 cos phi0)))``.

    Parameters
    ----------
    crane : CraneParams
        Crane parameters.
    theta0, phi0 : float
        Initial swing [rad] (at rest).

    Returns
    -------
    float
        ``tau`` [s] (``inf`` without swing or gravity).
    """
    c = 1.0 - math.cos(theta0) * math.cos(phi0)
    if c <= 0.0 or crane.g <= 0.0:
        return math.inf
    return crane.m_T / math.sqrt(crane.m_p * (crane.m_T + crane.m_p)) * math.sqrt(crane.l_p / (2.0 * crane.g * c))


def check_swing_step(crane, dt, theta0, phi0=0.0, *, field="dt"):
    """Refuse a time step that does not resolve a free trolley's swing through the bottom.

    Measured (RK4, rigid frame, random cranes and swings up to 80 deg over two periods):
    ``dt <= 0.05 tau`` keeps the energy to 5e-5 of ``m_p g l_p``, ``dt <= 0.5 tau`` to
    2e-3; ``dt > tau`` is refused (30 % energy errors were seen at 10 tau).

    Parameters
    ----------
    crane : CraneParams
        Crane parameters.
    dt : float
        Time step [s].
    theta0, phi0 : float
        Initial swing [rad].
    field : str, optional
        Name of the step setting.

    Returns
    -------
    float
        ``tau`` [s].

    Raises
    ------
    GantryError
        With the crossing time and the largest step.
    """
    tau = swing_crossing_time(crane, theta0, phi0)
    if dt > tau:
        raise GantryError(f"time step too coarse for the swing: a trolley of {crane.m_T:g} kg under a {crane.m_p:g} kg "
                          f"payload swings through the bottom in {tau:.3g} s", field=field, value=dt,
                          expected=f"dt <= {tau:.3g} s (<= {0.05 * tau:.3g} s for energy to 5e-5), a heavier "
                                   "trolley or a smaller swing")
    return tau
