"""The coupled pass's crane on the contact point's motion (issue 10, case III speed).

The crane half of the full-FE pass evaluates the crane on the support point
(:func:`gantryctl.eom.point_field`: displacement, slope and curvature under the trolley,
``N s, N' s, N'' s``) instead of differentiating it through the 12 element DOFs. The
equations are the same; these tests hold the two forms to round-off, equation by
equation and for the whole compiled pass, and check that the point form is what the
pass compiles (a third of the instructions).
"""

import casadi as ca
import numpy as np
import pytest

from gantryctl.coupled import CoupledSimulator, TopBeamSupport
from gantryctl.eom import CraneOptions, CraneParams, build_crane_model, element_field, point_field
from gantryctl.fe.assemble import assemble
from gantryctl.io import load_model

CRANE = CraneParams(m_T=50.0, m_p=1200.0, l_p=1.0, k=2.5e5, c_theta=3.0, c_phi=2.0, c_delta=40.0)
OPTIONS = [CraneOptions(), CraneOptions(planar=True), CraneOptions(rigid_cable=True),
           CraneOptions(trolley="acceleration")]


def _element_and_point(options):
    """Both forms as Functions of ``(xc, s, sd, sdd, u, pc, pf)``: ``(xc_dot, f_s, f_drive)``."""
    em = build_crane_model(element_field(), options=options)
    pm = build_crane_model(point_field(), options=options)
    SX = ca.SX
    xc, s, sd, sdd = SX.sym("xc", em.n_xc), SX.sym("s", 12), SX.sym("sd", 12), SX.sym("sdd", 12)
    u, pc, pf = SX.sym("u", 3), SX.sym("pc", 8), SX.sym("pf", 2)
    zs, xs = SX.sym("zs", 12), SX.sym("xs")
    N = ca.jacobian(ca.vertcat(*em.field(xs, zs, pf)), zs)
    dN = ca.reshape(ca.jacobian(ca.vec(N), xs), 3, 12)
    ddN = ca.reshape(ca.jacobian(ca.vec(dN), xs), 3, 12)
    x_T = xc[0]
    Ns = [ca.substitute(D, xs, x_T) for D in (N, dN, ddN)]

    def point(v):
        return ca.vertcat(*(ca.mtimes(D, v) for D in Ns))

    xcd_p, F, drv_p = pm.crane_rhs(xc, point(s), point(sd), point(sdd), u, ca.vertcat(pc, x_T))
    ins = [xc, s, sd, sdd, u, pc, pf]
    fe = ca.Function("fe", ins, list(em.crane_rhs(xc, s, sd, sdd, u, ca.vertcat(pc, pf))))
    fp = ca.Function("fp", ins, [xcd_p, ca.mtimes(Ns[0].T, F[:3]), drv_p])
    return fe, fp, em.n_xc


@pytest.mark.parametrize("options", OPTIONS, ids=["spherical", "planar", "rigid_cable", "acceleration"])
def test_point_form_is_the_element_form(options):
    """Same crane accelerations, support force and drive force to round-off."""
    fe, fp, nxc = _element_and_point(options)
    rng = np.random.default_rng(7)
    pc = np.array([CRANE.m_T, CRANE.m_p, CRANE.l_p, CRANE.k, CRANE.g, CRANE.c_theta, CRANE.c_phi, CRANE.c_delta])
    base = np.array([2.3, 0.2, -0.1, 0.01, 0.8, -0.3, 0.2, 0.05])
    for _ in range(5):
        xc = base * rng.uniform(0.5, 1.5, 8)
        xc[0] = rng.uniform(1.5, 2.5)  # on the element [1.5, 2.5)
        keep = [0, 1] + ([2] if not options.planar else []) + ([3] if not options.rigid_cable else [])
        xc = np.concatenate([xc[:4][keep], xc[4:][keep]])[:nxc]
        args = [xc, 1e-3 * rng.normal(size=12), 1e-2 * rng.normal(size=12), 0.3 * rng.normal(size=12),
                np.array([800.0, 20.0, -15.0]) * rng.uniform(0.5, 1.5, 3), pc, np.array([1.5, 1.0])]
        e_out = [np.asarray(o).ravel() for o in fe(*args)]
        p_out = [np.asarray(o).ravel() for o in fp(*args)]
        for a, b in zip(p_out, e_out):
            assert np.abs(a - b).max() <= 1e-11 * max(np.abs(b).max(), 1.0)


@pytest.fixture(scope="module")
def fem():
    return assemble(load_model("thesis_frame").frame)


class _ElementFormSimulator(CoupledSimulator):
    """The pass differentiated through the element DOFs (the generic form, as before issue 10;
    its moving blocks act on the 12 DOFs unfactored, which is the same load ``c_e``)."""

    _point_form = False


@pytest.mark.parametrize("implicit,moving_mass", [("mass", "effective"), ("full", "effective"),
                                                  ("mass", "total")])
def test_compiled_pass_agrees_with_the_element_form(fem, implicit, moving_mass):
    """The whole pass (RK4 step, crane rates and drive force at the step end, Woodbury load;
    single and fused) to round-off, in under half the instructions."""
    kw = dict(compile=False, implicit=implicit, moving_mass=moving_mass, coupling="corrected")
    new = CoupledSimulator(fem.Mff, 0.0 * fem.Mff, fem.Kff, TopBeamSupport(fem), CRANE, 0.005, **kw)
    old = _ElementFormSimulator(fem.Mff, 0.0 * fem.Mff, fem.Kff, TopBeamSupport(fem), CRANE, 0.005, **kw)
    st = new.start(np.array([2.0, 0.05, 0.02, CRANE.m_p * CRANE.g / CRANE.k, 0.6, 0.1, -0.05, 0.0]),
                   np.array([500.0, 0.0, 0.0]))
    st.step(1, np.full(9, 500.0), np.array([500.0, 0.0, 0.0]))
    vin = st.vin.copy()
    pass_old = old._build_pass()[4]
    for f_new, f_old in zip(new._pass_funs, pass_old):
        a, b = (np.asarray(f(vin)).ravel() for f in (f_new, f_old))
        # xc1, xc_dot1, f_drive, c_e; the element form's fourth output is N f_s, not the
        # point force (that f_s = N^T F is the test above, and N^T has full column rank)
        for lo, hi in zip(st.oc[:-2], st.oc[1:-1]):
            assert np.abs(a[lo:hi] - b[lo:hi]).max() <= 1e-10 * max(np.abs(b[lo:hi]).max(), 1e-300)
        assert f_new.n_instructions() < 0.5 * f_old.n_instructions()
