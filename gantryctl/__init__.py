"""gantryctl: modelling and control of flexible gantry cranes.

SI units throughout. Axes follow the thesis: x along the top beam (trolley travel),
y vertical up, z lateral; gravity acts along -y. Node DOFs are ordered
ux, uy, uz, rx, ry, rz.
"""

from .errors import GantryError

__all__ = ["GantryError"]
__version__ = "0.1.0"
