"""The reconstructed thesis framework (models/thesis_frame.toml, docs/thesis_frame.md).

Appendix B of the thesis is missing; the frame is rebuilt from Table 5.4 and calibrated to
Table 5.1. These tests pin what the rest of the toolbox relies on: the first three modes
(type, order, frequency), the runway and c_p, the mesh refinement knob ``n_top`` and the
mass bookkeeping.
"""

from __future__ import annotations

import copy
import math
import sys

import numpy as np
import pytest

from gantryctl.errors import GantryError
from gantryctl.fe.assemble import assemble, modal_analysis
from gantryctl.fe.builders import gantry
from gantryctl.io import load_model, models_dir, parse_model
from gantryctl.params import Material, Section

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Thesis Table 5.1, "present code" row [Hz] (ANSYS: 6.55, 6.64, 6.77).
THESIS_HZ = np.array([6.56, 6.65, 6.78])
THESIS_TYPES = ("axial", "lateral", "vertical")
#: Required agreement with the thesis (the reconstruction brief): 3 %.
THESIS_RTOL = 0.03
#: Observed with the shipped model (n_top = 10): 6.5616 / 6.6516 / 6.7774 Hz, i.e.
#: +0.025 %, +0.023 %, -0.039 % from the thesis. The regression tolerance 0.2 % flags any
#: change of the element, assembly or model file that would call for recalibration.
OBSERVED_HZ = np.array([6.5616, 6.6516, 6.7774])
REGRESSION_RTOL = 2e-3
#: Measured change of the first three frequencies from n_top = 10 to 40 and 160:
#: at most 2.6e-5 relative (the lateral mode); asserted below 1e-4.
REFINE_RTOL = 1e-4


def _raw():
    return tomllib.loads((models_dir() / "thesis_frame.toml").read_text())


def _frame(**frame_changes):
    data = copy.deepcopy(_raw())
    data["frame"].update(frame_changes)
    return parse_model(data, source="thesis_frame (modified)").frame


@pytest.fixture(scope="module")
def model():
    return load_model("thesis_frame")


@pytest.fixture(scope="module")
def modes(model):
    return modal_analysis(assemble(model.frame), 6)


def test_model_loads_with_the_documented_mesh(model):
    fr = model.frame
    assert model.name == "thesis_frame"
    # 58 elements like the thesis's Fig. 5.12 (its "82 nodes" cannot go with 58 elements
    # in a connected frame, see the docs); 55 nodes, 306 free DOFs (< 600: dense solvers)
    assert fr.n_elements == 58 and fr.n_nodes == 55
    assert assemble(fr).n_free == 306
    groups = {g: fr.element_groups.count(g) for g in set(fr.element_groups)}
    assert groups == {"top_beam": 10, "leg": 32, "end_beam": 8, "plan_brace": 8}
    assert fr.restraints.sum() == 4 * 6  # four clamped feet
    assert np.allclose(fr.nodes[fr.restraints.any(axis=1), 1], 1.54)  # on the sill beams


def test_first_three_modes_are_axial_lateral_vertical_as_in_table_5_1(modes):
    f = modes.frequencies_hz[:3]
    assert modes.types[:3] == THESIS_TYPES
    assert np.all(np.abs(f / THESIS_HZ - 1.0) < THESIS_RTOL), f
    np.testing.assert_allclose(f, OBSERVED_HZ, rtol=REGRESSION_RTOL, atol=0)
    # the next mode (yaw of the end frames, 7.09 Hz observed) stays clear of the third
    assert modes.frequencies_hz[3] > 1.03 * THESIS_HZ[2]


def test_first_three_modes_move_the_frame_as_described(modes):
    # effective masses observed: 67.8 % in x, 62.0 % in z, 19.9 % in y
    s = modes.mass_shares
    assert s[0, 0] > 0.6 and s[1, 2] > 0.55 and s[2, 1] > 0.15
    assert s[0, 1:].max() < 1e-6 and s[1, :2].max() < 1e-6 and s[2, [0, 2]].max() < 1e-6


def test_cp_is_the_top_beam_centre(model):
    fr = model.frame
    cp = fr.cp_node
    assert fr.node_labels[cp] == "cp"
    np.testing.assert_allclose(fr.nodes[cp], [6.0, 10.6, 0.0], rtol=0, atol=1e-12)
    top_nodes = np.unique(fr.elements[fr.top_beam])
    assert cp in top_nodes
    # the runway: 10 chained elements along +x from (0, 10.6, 0) to (12, 10.6, 0),
    # local y vertical (vecxz = z) as the moving-load code assumes
    np.testing.assert_allclose(fr.top_beam_x, np.linspace(0.0, 12.0, 11), rtol=0, atol=1e-12)
    first, last = fr.elements[fr.top_beam[0], 0], fr.elements[fr.top_beam[-1], 1]
    np.testing.assert_allclose(fr.nodes[[first, last]], [[0.0, 10.6, 0.0], [12.0, 10.6, 0.0]], atol=1e-12)
    assert np.all(fr.vecxz[fr.top_beam] == [0.0, 0.0, 1.0])
    chain = [int(fr.elements[fr.top_beam[0], 0])] + [int(j) for j in fr.elements[fr.top_beam, 1]]
    assert fr.top_beam_x[chain.index(cp)] == pytest.approx(6.0, abs=1e-12)


@pytest.mark.parametrize("factor", [4, 16])
def test_refining_the_top_beam_leaves_the_first_three_modes(modes, factor):
    fr = _frame(n_top=10 * factor)
    assert len(fr.top_beam) == 10 * factor
    assert fr.nodes[fr.cp_node, 0] == pytest.approx(6.0, abs=1e-12)
    m = modal_analysis(assemble(fr), 6)
    assert m.types[:3] == THESIS_TYPES
    rel = np.abs(m.frequencies_hz[:3] / modes.frequencies_hz[:3] - 1.0)
    assert rel.max() < REFINE_RTOL, rel


def test_total_mass_is_the_sum_of_rho_a_l(model):
    fr = model.frame
    rho = 7860.0
    H, ys, w, b, L, c = 10.6, 1.54, 12.52, 15.71, 12.0, 3.6
    legs = 4 * 3.45e-2 * math.hypot(H - ys, 0.5 * (b - w))
    top = 1.516e-2 * L
    ends = 2 * 62.6e-4 * w
    plan = 4 * 21.16e-4 * math.hypot(c, 0.5 * w)
    expected = rho * (legs + top + ends + plan)  # no point masses in this model
    assert fr.point_masses.sum() == 0.0
    assert fr.total_mass() == pytest.approx(expected, rel=1e-12, abs=0)
    # the assembled consistent mass matrix carries the same mass in each rigid translation
    fem = assemble(fr)
    for d in range(3):
        r = np.zeros(fem.n_dofs)
        r[d::6] = 1.0
        assert r @ (fem.M @ r) == pytest.approx(expected, rel=1e-12, abs=0)


# --- the builder options the model uses ---------------------------------------------------

STEEL = Material.from_poisson("steel", 2.1e11, 0.3, 7860.0)
LEG = Section("leg", 3.45e-2, 2.7e-3, 3.139e-3, 4.357e-3)
TOP = Section("top", 1.516e-2, 1.76e-5, 8.741e-4, 2.476e-6)


def _gantry(**kw):
    args = dict(span=12.0, height=10.6, material=STEEL, leg=LEG, top=TOP, leg_top_z=4.0, leg_base_z=4.0,
                n_top=10)
    args.update(kw)
    return gantry("g", **args)


def test_plan_braces_must_meet_a_top_beam_node():
    with pytest.raises(GantryError, match="plan_brace_x"):
        _gantry(plan_brace=LEG, plan_brace_x=3.5)  # not on the 1.2 m grid
    fr = _gantry(plan_brace=LEG, plan_brace_x=3.6, n_top=20)
    assert fr.element_groups.count("plan_brace") == 4 * 2


def test_builder_rejects_bad_geometry():
    with pytest.raises(GantryError, match="n_top"):
        _gantry(n_top=11)
    with pytest.raises(GantryError, match="leg_base_y"):
        _gantry(leg_base_y=10.6)
    with pytest.raises(GantryError, match="brace_heights"):
        _gantry(leg_base_y=2.0, brace_heights=(1.0,))


def test_leg_braces_end_on_leg_nodes():
    # the legs are split at the brace joints, so a brace at any height is connected
    fr = _gantry(brace_heights=(3.3,), n_leg=6, leg_base_y=0.5)
    modal_analysis(assemble(fr), 3)  # raises SingularFrameError if a brace hung free
    assert fr.element_groups.count("brace") == 2 * 2
