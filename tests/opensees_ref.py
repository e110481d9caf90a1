"""OpenSeesPy reference transients for the moving-load tests and benchmarks.

Builds the same mesh as a gantryctl Frame (elasticBeamColumn, consistent mass,
``geomTransf Linear`` with the same ``vecxz``) and runs Newmark-beta with time-varying
nodal loads: one ``Path`` time series and one ``Plain`` pattern per loaded DOF.

OpenSees' consistent mass uses ``rho J`` for the torsional inertia where gantryctl uses
``rho Ip``; :func:`opensees_compatible` gives a frame with ``Ip = J`` so both assemble the
same mass matrix.
"""

from __future__ import annotations

import numpy as np

from gantryctl.params import Section


def opensees_compatible(frame):
    """The same frame with ``Ip = J`` on every section (OpenSees' torsional inertia)."""
    secs = tuple(Section(s.name, s.A, s.Iy, s.Iz, s.J, Ip=s.J) for s in frame.sections)
    return frame.replace(sections=secs)


def build(ops, frame):
    """Define nodes, supports, masses and elements of ``frame`` in a fresh OpenSees domain."""
    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    for i, (x, y, z) in enumerate(frame.nodes):
        ops.node(i + 1, float(x), float(y), float(z))
    for i, r in enumerate(frame.restraints):
        if r.any():
            ops.fix(i + 1, *[int(v) for v in r])
    for i, m in enumerate(frame.point_masses):
        if m > 0:
            ops.mass(i + 1, float(m), float(m), float(m), 0.0, 0.0, 0.0)
    for e, (ni, nj) in enumerate(frame.elements):
        mat, sec = frame.materials[e], frame.sections[e]
        ops.geomTransf("Linear", e + 1, *[float(v) for v in frame.vecxz[e]])
        ops.element("elasticBeamColumn", e + 1, int(ni) + 1, int(nj) + 1, sec.A, mat.E, mat.G, sec.J, sec.Iy, sec.Iz,
                    e + 1, "-mass", mat.rho * sec.A, "-cMass")


def _analysis(ops, dt, rayleigh, factor_once, system="FullGeneral"):
    if rayleigh is not None and (rayleigh[0] or rayleigh[1]):
        ops.rayleigh(float(rayleigh[0]), float(rayleigh[1]), 0.0, 0.0)
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system(system)
    if factor_once:
        ops.algorithm("Linear", "-factorOnce")
    else:
        ops.algorithm("Linear")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")


def _path_loads(ops, F, dt, tag0=1):
    """One Path series + Plain pattern per DOF column of F (nt, n_dofs) that is loaded."""
    nn = F.shape[1] // 6
    tag = tag0
    for d in np.flatnonzero(np.any(F != 0.0, axis=0)):
        # one extra sample: OpenSees' accumulated time lands a few ulps past the last
        # level, where a Path series returns 0
        vals = F[:, d].tolist() + [float(F[-1, d])]
        ops.timeSeries("Path", tag, "-dt", dt, "-values", *vals)
        ops.pattern("Plain", tag, tag)
        unit = [0.0] * 6
        unit[d % 6] = 1.0
        ops.load(int(d // 6) + 1, *unit)
        tag += 1
    assert nn * 6 == F.shape[1]
    return tag


def moving_force(frame, F, dt, *, rayleigh=None, acc0=None, out_node, factor_once=True, system="FullGeneral"):
    """Newmark transient under nodal loads ``F`` (nt, 6 n_nodes) sampled at ``k dt``.

    Parameters
    ----------
    acc0 : ndarray, shape (6 n_nodes,), optional
        Initial accelerations to set (OpenSees starts from zero otherwise).
    out_node : int
        0-based node whose x, y, z displacements are returned.

    Returns
    -------
    ndarray, shape (nt, 3)
    """
    import openseespy.opensees as ops

    build(ops, frame)
    _path_loads(ops, F, dt)
    _analysis(ops, dt, rayleigh, factor_once, system)
    if acc0 is not None:
        for i in range(frame.n_nodes):
            for d in range(6):
                v = float(acc0[6 * i + d])
                if v != 0.0 and not frame.restraints[i, d]:
                    ops.setNodeAccel(i + 1, d + 1, v, "-commit")
    nt = F.shape[0]
    out = np.zeros((nt, 3))
    node = int(out_node) + 1
    for k in range(1, nt):
        if ops.analyze(1, dt) != 0:
            raise RuntimeError(f"OpenSees failed at step {k}")
        out[k] = ops.nodeDisp(node)[:3]
    ops.wipe()
    return out


def moving_lumped_mass(frame, top_nodes, elem, zeta, mass, g, dt, *, out_node, system="UmfPack"):
    """The usual OpenSees moving mass: nodal masses and weights shared between the two
    nodes of the element under the load by the lever rule, re-factored every step.

    Parameters
    ----------
    top_nodes : ndarray of int, shape (n_top + 1,)
        0-based top-beam node indices in order.
    elem, zeta : ndarray, shape (nt,)
        Top-beam element index and local coordinate at every level.
    """
    import openseespy.opensees as ops

    build(ops, frame)
    nt = elem.size
    F = np.zeros((nt, 6 * frame.n_nodes))
    wi, wj = 1.0 - zeta, zeta
    ni, nj = top_nodes[elem], top_nodes[elem + 1]
    F[np.arange(nt), 6 * ni + 1] -= mass * g * wi
    F[np.arange(nt), 6 * nj + 1] -= mass * g * wj
    _path_loads(ops, F, dt)
    _analysis(ops, dt, None, False, system)
    out = np.zeros((nt, 3))
    node = int(out_node) + 1
    prev = ()
    for k in range(1, nt):
        for p in prev:
            ops.mass(int(p) + 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        a, b = int(ni[k]), int(nj[k])
        ma, mb = mass * wi[k], mass * wj[k]
        ops.mass(a + 1, ma, ma, ma, 0.0, 0.0, 0.0)
        ops.mass(b + 1, mb, mb, mb, 0.0, 0.0, 0.0)
        prev = (a, b)
        if ops.analyze(1, dt) != 0:
            raise RuntimeError(f"OpenSees failed at step {k}")
        out[k] = ops.nodeDisp(node)[:3]
    ops.wipe()
    return out
