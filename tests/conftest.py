"""Fixtures shared by several test modules."""

import pytest

from gantryctl.fe.assemble import assemble
from gantryctl.io import load_model


@pytest.fixture(scope="session")
def frame():
    """The shipped thesis frame (models/thesis_frame.toml)."""
    return load_model("thesis_frame").frame


@pytest.fixture(scope="session")
def fe(frame):
    """The thesis frame assembled."""
    return assemble(frame)
