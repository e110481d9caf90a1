"""Cross-check of the frame FE against OpenSeesPy on the same meshes.

OpenSees' ``elasticBeamColumn -cMass`` uses rho*J as the torsional inertia (see
``gantryctl/opensees.py``); the comparisons either give the gantryctl sections
``Ip = J`` or build OpenSees with ``torsional_inertia="section"``.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

ops = pytest.importorskip("openseespy.opensees")

from gantryctl.errors import GantryError  # noqa: E402
from gantryctl.fe.assemble import assemble, modal_analysis, static_solve  # noqa: E402
from gantryctl.fe.element import local_mass  # noqa: E402
from gantryctl.io import load_model  # noqa: E402
from gantryctl.opensees import (  # noqa: E402
    build_opensees,
    opensees_matrices,
    opensees_modes,
    opensees_static,
    require_opensees,
)
from gantryctl.params import Frame, Material, Section  # noqa: E402

N_MODES = 10
FREQ_RTOL = 1e-6
DISP_RTOL = 1e-8


@pytest.fixture(autouse=True)
def _clean_interpreter():
    """OpenSees keeps one global domain: start and leave each test with it empty."""
    ops.wipe()
    yield
    ops.wipe()


def ip_equal_j(frame: Frame) -> Frame:
    """The frame with every section's torsional inertia set to rho*J, as OpenSees has it."""
    return frame.replace(sections=tuple(dataclasses.replace(s, Ip=s.J) for s in frame.sections))


def rel(a, b):
    """Largest difference relative to the largest entry of the reference ``b``."""
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


def frame_of(name):
    return load_model(name).frame


def rotated(frame: Frame, Q) -> Frame:
    """A rigidly rotated copy: node coordinates and orientation vectors turned by ``Q``."""
    return frame.replace(nodes=frame.nodes @ Q.T, vecxz=frame.vecxz @ Q.T)


def rotation(axis, angle):
    """Rotation matrix about ``axis`` by ``angle`` [rad] (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def cp_load(frame: Frame):
    """A general nodal load at c_p with all six components [N, N m]."""
    F = np.zeros(frame.n_dofs)
    F[6 * frame.cp_node:6 * frame.cp_node + 6] = [1.5e3, -2.0e4, 3.0e3, 4.0e2, -5.0e2, 6.0e2]
    return F


# --- the torsional-inertia finding, on one element ---------------------------------

def test_single_element_mass_uses_rho_J():
    """OpenSees' consistent mass equals ours with Ip = J: M[rx, rx] = rho J L / 3."""
    mat = Material("steel", 2.1e11, 8.0e10, 7850.0)
    sec = Section("s", A=1e-2, Iy=2e-5, Iz=5e-5, J=3e-6)  # Ip = Iy + Iz = 7e-5 by default
    L = 2.0
    fr = Frame(name="cantilever", nodes=[[0, 0, 0], [L, 0, 0]], node_labels=("a", "b"),
               elements=[[0, 1]], materials=(mat,), sections=(sec,), vecxz=[[0, 0, 1]],
               restraints=[[True] * 6, [False] * 6], point_masses=[0, 0], nodal_loads=np.zeros((2, 6)),
               top_beam=[0], cp_node=1)
    _, M = opensees_matrices(fr)
    assert M[3, 3] == pytest.approx(mat.rho * sec.J * L / 3.0, rel=1e-12)
    np.testing.assert_allclose(M, local_mass(mat.rho, sec.A, L, sec.J)[6:, 6:], rtol=0, atol=1e-12 * M.max())
    # with gantryctl's default Ip the torsion entry differs by Ip / J
    assert local_mass(mat.rho, sec.A, L, sec.Ip)[9, 9] / M[3, 3] == pytest.approx(sec.Ip / sec.J)


def test_assembled_matrices_match_thesis_frame():
    frame = frame_of("thesis_frame")
    fem = assemble(ip_equal_j(frame))
    K, M = opensees_matrices(frame)
    assert rel(K, fem.Kff.toarray()) < 1e-13
    assert rel(M, fem.Mff.toarray()) < 1e-13


# --- frequencies ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["thesis_frame", "portal_frame"])
def test_first_ten_frequencies_agree(name):
    frame = frame_of(name)
    f_ours = modal_analysis(assemble(ip_equal_j(frame)), N_MODES).frequencies_hz
    f_ops = opensees_modes(frame, N_MODES)
    np.testing.assert_allclose(f_ops, f_ours, rtol=FREQ_RTOL, atol=0)


def test_section_mapping_reproduces_default_torsional_inertia():
    """torsional_inertia='section' (J' = Ip, G' = G J / Ip) matches the unmodified frame."""
    frame = frame_of("thesis_frame")
    f_ours = modal_analysis(assemble(frame), N_MODES).frequencies_hz
    f_ops = opensees_modes(frame, N_MODES, torsional_inertia="section")
    np.testing.assert_allclose(f_ops, f_ours, rtol=FREQ_RTOL, atol=0)
    # the mapping leaves the statics alone
    F = cp_load(frame)
    np.testing.assert_allclose(opensees_static(frame, F, torsional_inertia="section"),
                               static_solve(assemble(frame), F), rtol=0,
                               atol=DISP_RTOL * np.abs(static_solve(assemble(frame), F)).max())


def test_full_lapack_solver_agrees_with_arpack():
    frame = frame_of("portal_frame")
    f_arpack = opensees_modes(frame, N_MODES)
    f_lapack = opensees_modes(frame, N_MODES, solver="-fullGenLapack")
    np.testing.assert_allclose(f_lapack, f_arpack, rtol=FREQ_RTOL, atol=0)


# --- statics -------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["thesis_frame", "portal_frame"])
def test_static_load_at_cp_agrees(name):
    frame = frame_of(name)
    F = cp_load(frame)
    u_ours = static_solve(assemble(frame), F)
    u_ops = opensees_static(frame, F)
    assert rel(u_ops, u_ours) < DISP_RTOL


def test_one_mesh_takes_several_analyses():
    """Static cases and eigen analyses can share one OpenSees build."""
    frame = frame_of("portal_frame")
    mesh = build_opensees(frame)
    F = cp_load(frame)
    u1 = opensees_static(frame, F, mesh=mesh)
    u2 = opensees_static(frame, 2.0 * F, mesh=mesh)
    f1 = opensees_modes(frame, N_MODES, mesh=mesh)
    f2 = opensees_modes(frame, N_MODES, mesh=mesh)
    assert rel(u2, 2.0 * u1) < 1e-12
    np.testing.assert_allclose(f2, f1, rtol=1e-12)


# --- rotated copy --------------------------------------------------------------------

def test_rotated_thesis_frame_agrees():
    frame = ip_equal_j(frame_of("thesis_frame"))
    Q = rotation([0.3, -0.8, 0.5], 0.7) @ rotation([1.0, 0.2, 0.0], -1.1)
    rot = rotated(frame, Q)
    f_ours = modal_analysis(assemble(rot), N_MODES).frequencies_hz
    np.testing.assert_allclose(opensees_modes(rot, N_MODES), f_ours, rtol=FREQ_RTOL, atol=0)
    # a load turned with the frame gives the turned displacements in both codes
    F = cp_load(frame)
    Fr = (F.reshape(-1, 2, 3) @ Q.T).reshape(-1)
    u_ours = static_solve(assemble(rot), Fr)
    assert rel(opensees_static(rot, Fr), u_ours) < DISP_RTOL
    # a restraint mask is rotation invariant only if each node holds all or none of
    # its translations and all or none of its rotations (fixed, pinned, free feet)
    r = frame.restraints.reshape(-1, 2, 3)
    if np.all(r.all(axis=2) | ~r.any(axis=2)):
        f_orig = modal_analysis(assemble(frame), N_MODES).frequencies_hz
        np.testing.assert_allclose(f_ours, f_orig, rtol=1e-9)
        u_orig = static_solve(assemble(frame), F)
        assert rel(u_ours, (u_orig.reshape(-1, 2, 3) @ Q.T).reshape(-1)) < DISP_RTOL


# --- errors --------------------------------------------------------------------------

def test_missing_openseespy_raises_gantry_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "openseespy.opensees", None)  # makes the import fail
    with pytest.raises(GantryError, match="pip install gantryctl\\[opensees\\]"):
        require_opensees()
    with pytest.raises(GantryError, match="OpenSeesPy"):
        opensees_modes(frame_of("portal_frame"), 3)


def test_bad_arguments_raise():
    frame = frame_of("portal_frame")
    with pytest.raises(GantryError, match="solver"):
        opensees_modes(frame, 3, solver="-symmBandLapack")
    with pytest.raises(GantryError, match="torsional_inertia"):
        build_opensees(frame, torsional_inertia="polar")
    with pytest.raises(GantryError, match="n_modes"):
        opensees_modes(frame, 0)
    with pytest.raises(GantryError, match="load vector"):
        opensees_static(frame, np.zeros(5))
    no_ip = frame.replace(sections=tuple(dataclasses.replace(s, Ip=0.0) for s in frame.sections))
    with pytest.raises(GantryError, match="Ip"):
        build_opensees(no_ip, torsional_inertia="section")
