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
"""

from __future__ import annotations

import math

import numpy as np

from .params import Drive

__all__ = ["Drive", "drive_law", "plant_mode"]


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
        return x if math.isinf(lim) else fmin(fmax(x, -lim), lim)

    if drive.kind == "force":
        return clip(command, drive.f_max)
    if drive.kind == "acceleration":
        a = command
    else:  # velocity: first-order speed loop; tau = 0 reaches the command within one step
        a = (command - v) / (h if drive.tau == 0.0 else fmax(drive.tau, h))
    a = clip(a, drive.a_max)
    if not math.isinf(drive.v_max):
        a = fmin(fmax(a, (-drive.v_max - v) / h), (drive.v_max - v) / h)
    return a
