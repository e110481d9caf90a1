"""Frame assembly and modal analysis against analytic references and invariances."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from gantryctl.errors import GantryError, SingularFrameError
from gantryctl.fe.assemble import assemble, check_mechanism, modal_analysis, rayleigh_coefficients, static_solve
from gantryctl.fe.builders import beam
from gantryctl.io import load_model
from gantryctl.params import Material, Section

STEEL = Material.from_poisson("steel", 2.1e11, 0.3, 7860.0)
B = 0.015
BAR = Section("bar", B * B, B**4 / 12, B**4 / 12, 0.1406 * B**4)


def analytic_ss(n, L=1.0):
    EI, rA = STEEL.E * B**4 / 12, STEEL.rho * B * B
    return (n * np.pi / L) ** 2 * np.sqrt(EI / rA) / (2 * np.pi)


def vertical_freqs(frame, k):
    modes = modal_analysis(assemble(frame), 4 * k + 4)
    f = [fr for fr, t in zip(modes.frequencies_hz, modes.types) if t == "vertical"]
    return np.array(f[:k])


def test_ss_beam_first_five_bending_frequencies_within_half_percent():
    frame = load_model("ss_beam").frame
    f = vertical_freqs(frame, 5)
    ref = np.array([analytic_ss(n) for n in range(1, 6)])
    assert ref[0] == pytest.approx(35.16, abs=0.005)
    err = np.abs(f / ref - 1)
    assert err.max() < 5e-3, err  # observed: 4e-6 (mode 1) .. 2.6e-4 (mode 5)


def test_ss_beam_frequency_error_converges_at_fourth_order():
    # cubic Hermite + consistent mass: eigenvalue error O(h^4) (Strang & Fix)
    errs = []
    for n in (4, 8, 16):
        f = vertical_freqs(beam("b", 1.0, n, STEEL, BAR), 2)
        errs.append(abs(f[1] / analytic_ss(2) - 1))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 3.8) and np.all(rates < 4.2), rates
    # the error is positive: consistent mass FE is an upper bound (Rayleigh-Ritz)
    assert all(e > 0 for e in errs)


def _rotate(frame, R, shift):
    return frame.replace(nodes=frame.nodes @ R.T + shift, vecxz=frame.vecxz @ R.T)


def _random_rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_rotated_frame_has_identical_frequencies():
    frame = load_model("thesis_frame").frame
    f0 = modal_analysis(assemble(frame), 10).frequencies_hz
    R = _random_rotation(3)
    # the top beam no longer runs along +x, which the FE core allows (straight is enough)
    f1 = modal_analysis(assemble(_rotate(frame, R, [3.0, -1.0, 7.0])), 10).frequencies_hz
    assert np.allclose(f1, f0, rtol=1e-9, atol=0)


def test_free_frame_has_exactly_six_rigid_body_modes():
    frame = load_model("portal_frame").frame
    free = np.zeros_like(frame.restraints)
    free[0, 0] = True  # Frame needs one restraint; remove it again below
    model = assemble(frame.replace(restraints=free))
    model = type(model)(model.frame, model.K, model.M, np.arange(model.n_dofs), model.element_dofs, model.R)
    modes = modal_analysis(model, 10, check=False)
    w = modes.omega
    assert np.all(w[:6] < 1e-4)  # rigid: round-off level [rad/s]
    assert w[6] > 0.5  # first elastic mode (out-of-plane twist, 0.80 rad/s observed) well separated


def test_matrices_symmetric_and_mass_positive_definite():
    m = assemble(load_model("thesis_frame").frame)
    assert abs(m.K - m.K.T).max() == 0.0 and abs(m.M - m.M.T).max() == 0.0
    w = spla.eigsh(m.Mff, k=1, which="SA", return_eigenvectors=False)
    assert w[0] > 0


def test_mass_normalised_shapes():
    m = assemble(load_model("portal_frame").frame)
    modes = modal_analysis(m, 6)
    Phi = modes.shapes[m.free]
    assert np.allclose(Phi.T @ (m.Mff @ Phi), np.eye(6), atol=1e-10)
    assert np.allclose(Phi.T @ (m.Kff @ Phi), np.diag(modes.omega**2), rtol=1e-9, atol=1e-6)


def test_static_equilibrium_reactions_balance_load():
    m = assemble(load_model("thesis_frame").frame)
    F = np.zeros(m.n_dofs)
    F[m.dof(m.frame.cp_node, "uy")] = -1.0e4
    u = static_solve(m, F)
    reactions = m.K @ u - F
    assert np.sum(reactions[1::6]) == pytest.approx(1.0e4, rel=1e-9)
    assert u[m.dof(m.frame.cp_node, "uy")] < 0


def test_rayleigh_coefficients_give_ratio_at_both_frequencies():
    w1, w2, z = 41.2, 44.0, 0.005
    a, b = rayleigh_coefficients(w1, w2, z)
    for w in (w1, w2):
        assert (a / (2 * w) + b * w / 2) == pytest.approx(z, rel=1e-12)
    with pytest.raises(GantryError, match="zeta"):
        rayleigh_coefficients(w1, w2, -0.1)


def test_mechanism_reports_unrestrained_dofs():
    frame = load_model("ss_beam").frame
    rs = frame.restraints.copy()
    rs[:, 3] = False  # release torsion everywhere: the bar spins about x
    model = assemble(frame.replace(restraints=rs))
    with pytest.raises(SingularFrameError, match=r"rx"):
        check_mechanism(model)
    with pytest.raises(SingularFrameError, match="singular"):
        modal_analysis(model, 3)
    with pytest.raises(SingularFrameError):
        static_solve(model)


def test_too_many_modes_rejected():
    m = assemble(load_model("ss_beam").frame)
    with pytest.raises(GantryError, match=r"n_modes.*1\.\.119"):
        modal_analysis(m, m.n_free + 1)
    with pytest.raises(GantryError, match="n_modes"):
        modal_analysis(m, 0)


def test_a_frame_is_assembled_once_and_the_model_is_read_only():
    """One command hands the same Frame to several modules: one assembly, shared read-only."""
    import pickle

    from gantryctl.fe.assemble import assemble
    from gantryctl.io import load_model

    frame = load_model("thesis_frame").frame
    a = assemble(frame)
    assert assemble(frame) is a
    with pytest.raises(ValueError):
        a.K.data[0] = 0.0  # shared: in-place change refused
    # a copy of the frame (a worker process) carries no assembled model and re-assembles equal
    copy = pickle.loads(pickle.dumps(frame))
    assert "_assembled" not in copy.__dict__
    b = assemble(copy)
    assert b is not a and abs(b.K - a.K).max() == 0.0
