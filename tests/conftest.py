"""Fixtures shared by several test modules."""

import numpy as np
import pytest

from gantryctl.fe.assemble import assemble, static_solve
from gantryctl.io import load_model


@pytest.fixture(scope="session")
def frame():
    """The shipped thesis frame (models/thesis_frame.toml)."""
    return load_model("thesis_frame").frame


@pytest.fixture(scope="session")
def fe(frame):
    """The thesis frame assembled."""
    return assemble(frame)


@pytest.fixture(scope="session")
def cp_compliance(fe):
    """Quasi-static horizontal compliance of the thesis frame's top beam at c_p [m/N].

    ``{"ux": ..., "uz": ...}``: the c_p displacement under a unit force along x and z.
    """
    fr = fe.frame
    out = {}
    for d in ("ux", "uz"):
        F = np.zeros(fe.n_dofs)
        F[fe.dof(fr.cp_node, d)] = 1.0
        out[d] = static_solve(fe, F)[fe.dof(fr.cp_node, d)]
    return out
