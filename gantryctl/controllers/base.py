"""The controller protocol shared by every controller and every simulator.

A controller is a callable ``u = controller(t, y)`` called by a simulator at its sample
times ``t_k = k * sample_time`` [s] and held constant until the next sample (zero-order
hold). ``y`` is a 1-D float array ordered as ``controller.sensors``; ``u`` a 1-D float
array (or a float for one input) ordered as ``controller.inputs``.

Signal names (SI units), the same from every simulator:

=============  =======  ==================================================
name           unit     meaning
=============  =======  ==================================================
``x_T``        m        trolley position along the top beam from its left end
``x_T_dot``    m/s      trolley velocity
``x_T_ddot``   m/s^2    trolley acceleration
``theta``      rad      in-plane swing angle (x-y plane)
``theta_dot``  rad/s    its rate
``phi``        rad      out-of-plane swing angle
``phi_dot``    rad/s    its rate
``delta``      m        cable stretch
``cp_x``       m        displacement of the top-beam measurement point c_p (also
``cp_y``, ``cp_z``      ``cp_y``, ``cp_z``)
=============  =======  ==================================================

Inputs: ``f_x`` [N] drive force on the trolley (the thesis' input), ``a_x`` [m/s^2] a
trolley acceleration command, ``v_x`` [m/s] a trolley velocity command (both through a
drive model with limits, see the simulators).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

#: Default measurement set of the chapter 6 controllers.
DEFAULT_SENSORS = ("x_T", "x_T_dot", "theta", "theta_dot")

#: Input names a controller may drive.
INPUT_NAMES = ("f_x", "a_x", "v_x")


@runtime_checkable
class Controller(Protocol):
    """What a simulator needs of a controller.

    Attributes
    ----------
    inputs : tuple of str
        Names of the returned inputs, from :data:`INPUT_NAMES`.
    sensors : tuple of str
        Names of the measurements, the order of ``y``.
    sample_time : float
        Sample time [s] (> 0).
    """

    inputs: tuple
    sensors: tuple
    sample_time: float

    def reset(self) -> None:
        """Clear the internal state (integrators, filters, memories) before a run."""

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        """The input at sample time ``t`` [s] from the measurements ``y``."""
