"""Generated C equals Python: LQR + observer, input shaper, MPC step (compiled in a tmp dir)."""

import numpy as np
import pytest

from gantryctl.controllers import codegen as cg
from gantryctl.controllers.mpc import LinearMPC
from gantryctl.errors import GantryError
from gantryctl.linearize import linearize, load_crane_params
from gantryctl.reduce import ReducedPlant


def test_state_feedback_and_observer(tmp_path):
    rng = np.random.default_rng(3)
    nx, nu, ny = 6, 1, 3
    K, A, B = rng.normal(size=(nu, nx)), rng.normal(size=(nx, nx)), rng.normal(size=(nx, nu))
    C, L, ur = rng.normal(size=(ny, nx)), rng.normal(size=(nx, ny)), rng.normal(size=nu)
    code = cg.generate_state_feedback(K, tmp_path / "src", u_ref=ur, A=A, B=B, C=C, L=L, name="lqr")
    assert code.c_file.exists() and code.h_file.exists()
    assert "lqr_step" in code.h_file.read_text()
    so = cg.compile_shared(code, tmp_path / "build")
    step = cg.CFunction(so, "lqr_step", [nx, nx], [nu])
    obs = cg.CFunction(so, "lqr_observer", [nx, nu, ny], [nx])
    for _ in range(20):  # recorded inputs
        x, xr, u, y = rng.normal(size=nx), rng.normal(size=nx), rng.normal(size=nu), rng.normal(size=ny)
        np.testing.assert_allclose(step(x, xr)[0], ur - K @ (x - xr), rtol=0, atol=1e-12)
        np.testing.assert_allclose(obs(x, u, y)[0], A @ x + B @ u + L @ (y - C @ x), rtol=0, atol=1e-12)


def test_observer_needs_all_matrices(tmp_path):
    with pytest.raises(GantryError):
        cg.generate_state_feedback(np.ones((1, 2)), tmp_path, A=np.eye(2))


def test_input_shaper(tmp_path):
    Ts = 0.05
    times, amps = np.array([0.0, 0.513, 1.026]), np.array([0.25, 0.5, 0.25])  # off-grid ZVD-like
    code = cg.generate_shaper(times, amps, Ts, tmp_path, name="zvd")
    so = cg.compile_shared(code, tmp_path / "build")
    M = code.functions["zvd_fir"].numel_in(0)
    fir = cg.CFunction(so, "zvd_fir", [M, 1], [1, M])
    stp = cg.CFunction(so, "zvd_step", [1, 1], [1])
    # a sampled command: ramp up, hold, ramp down
    t = np.arange(120) * Ts
    r = np.interp(t, [0, 1.0, 3.0, 4.0], [0, 1.0, 1.0, 0.0])
    buf = np.zeros(M)
    out = []
    for rk in r:
        u, buf = fir(buf, [rk])
        out.append(u[0])
    # reference: the impulses applied to the linearly interpolated command (zero before t = 0)
    ref = sum(a * np.interp(t - ti, t, r, left=0.0) for ti, a in zip(times, amps))
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)
    for tk in [0.0, 0.3, 0.513, 0.8, 1.1, 2.0]:
        np.testing.assert_allclose(stp([tk], [2.0])[0], 2.0 * amps[times <= tk].sum(), rtol=0, atol=1e-12)


def test_mpc_step(tmp_path):
    crane = load_crane_params(variant="chapter6")
    plant = ReducedPlant(None, crane, planar=True, rigid_cable=True, trolley="acceleration")
    m = LinearMPC(linearize(plant, 0.0), 0.1, 2.0, target=1.0, u_max=1.0, v_max=0.5, theta_max=0.08)
    code = cg.generate_mpc(m, tmp_path, name="mpc")
    assert "#include <daqp" not in code.c_file.read_text()
    so = cg.compile_shared(code, tmp_path / "build")
    N = m.horizon_steps
    step = cg.CFunction(so, "mpc_step", [4, 1], [1, N])
    x = np.zeros(4)
    for k in range(60):  # a closed loop: the C step against DAQP in Python
        u_c, U_c = step(x, [1.0])
        s = m.solve(x)
        np.testing.assert_allclose(U_c, s.inputs[:, 0], rtol=0, atol=1e-8)
        x = m.Ad @ x + m.Bd @ u_c
    np.testing.assert_allclose(x, [1.0, 0, 0, 0], atol=2e-3)
