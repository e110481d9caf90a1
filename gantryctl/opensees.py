"""Bridge to OpenSeesPy: the same frame mesh built in OpenSees, for cross-checks.

OpenSeesPy is an optional dependency (``pip install gantryctl[opensees]``); it is
imported inside the functions, so importing this module never needs it, and a clear
:class:`~gantryctl.errors.GantryError` is raised when it is missing.

Mapping of a :class:`~gantryctl.params.Frame`
---------------------------------------------
* ``model basic -ndm 3 -ndf 6``; node ``i`` gets tag ``i + 1``, element ``e`` gets tag
  ``e + 1`` and its own ``geomTransf Linear`` (tag ``e + 1``) with the element's explicit
  ``vecxz``. OpenSees builds the local axes as ours do: ``y = vecxz x x``,
  ``z = x x y``.
* ``fix`` per restraint mask; ``mass tag m m m 0 0 0`` per point mass (translational only,
  as in :func:`~gantryctl.fe.assemble.assemble`).
* ``element elasticBeamColumn tag i j A E G J Iy Iz transf -mass rho*A -cMass``.
  ``Iz`` and ``Iy`` carry the same meaning in both codes: ``Iz`` is the second moment
  about local z and resists bending in the local x-y plane (v, rz), ``Iy`` about local y
  for bending in the local x-z plane (w, ry). No swap is needed.

Torsional inertia of the consistent mass (finding)
--------------------------------------------------
``ElasticBeam3d::getMass`` with ``-cMass`` (OpenSees source,
``SRC/element/elasticBeamColumn/ElasticBeam3d.cpp``; checked empirically on one element
with OpenSeesPy 3.7.1, where the assembled mass matrix obtained through the
``GimmeMCK`` integrator equals :func:`~gantryctl.fe.element.local_mass` with
``Ip = J`` to round-off) writes the torsion block as::

    m = rho_l * L / 420        (rho_l = the -mass value, mass per length = rho*A)
    M[rx_i, rx_i] = M[rx_j, rx_j] = m * (J/A) * 140   = rho * J * L / 3
    M[rx_i, rx_j]                 = m * (J/A) * 70    = rho * J * L / 6

that is, OpenSees takes the **Saint-Venant torsion constant J** as the polar moment of
inertia of the section: rho*J per length, where gantryctl uses ``rho * Section.Ip``
(``Ip = Iy + Iz`` by default). For a closed or solid section J ~ Ip and the two agree
closely; for an open thin-walled section (the provisional thesis top beam: J = 1.6e-6 m^4
against Iy + Iz = 8.9e-4 m^4) OpenSees under-estimates the torsional inertia by the factor
Ip/J (~560 there), which moves the torsion-dominated modes. (The lumped mass, without
``-cMass``, has no rotational inertia at all.) Everything else of the consistent mass --
axial 140/70, Hermite bending 156/22L/54/13L/4L^2/3L^2 in both planes with the ry sign
flip, no rotary inertia -- is identical to ours.

So a like-for-like comparison either sets ``Ip = J`` in gantryctl
(``torsional_inertia="opensees"``, the default, which passes the physical ``G`` and ``J``)
or makes OpenSees use ``rho * Ip``: ``torsional_inertia="section"`` passes
``J' = Ip`` and ``G' = G J / Ip``. ``G`` enters ElasticBeam3d only through ``G J``, so
the stiffness is unchanged while the mass becomes ``rho_l * Ip / A = rho * Ip``.

Eigen solver
------------
:func:`opensees_modes` uses OpenSees' default ``-genBandArpack`` solver (ARPACK on the
banded K and M, the lowest eigenvalues first). ``-fullGenLapack`` calls LAPACK ``dggev``
on the full dense, unsymmetric-treated pencil and computes *all* n eigenvalues and right
eigenvectors -- O(n^3) time and O(n^2) memory, OpenSees itself warns that it is "VERY
SLOW" -- so it is kept (``solver=``) only as a dense reference for small meshes. On the
shipped thesis and portal frames (OpenSeesPy 3.7.1) the two solvers agree to ~5e-11
relative and both agree with gantryctl's frequencies to ~2e-10. The assembled K and M
agree to ~2e-16 (see :func:`opensees_matrices`); the remainder is the round-off of
gantryctl's dense ``eigh(K, M)`` path (~eps * lambda_max / lambda_1 relative, since it
reduces with the Cholesky factor of M), while a shift-inverted solve of the same
matrices agrees with OpenSees to ~1e-13 (see benchmarks/README.md). Each call wipes the analysis before and after ``eigen``: OpenSees
otherwise reuses the previous analysis without an eigen system and fails.
``-symmBandLapack`` is not offered: it keeps only the diagonal of M and solves only the
standard problem, so it fails with a consistent mass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GantryError
from .params import Frame

__all__ = ["OpenSeesMesh", "build_opensees", "opensees_matrices", "opensees_modes", "opensees_static",
           "require_opensees"]

# '-symmBandLapack' is not offered: it keeps only the diagonal of M and solves the
# standard problem only, so it fails on a consistent mass matrix.
_SOLVERS = ("-genBandArpack", "-fullGenLapack")
_TORSION = ("opensees", "section")


def require_opensees():
    """Import and return ``openseespy.opensees``.

    Returns
    -------
    module
        The OpenSeesPy interpreter module.

    Raises
    ------
    GantryError
        If OpenSeesPy is not installed.
    """
    try:
        import openseespy.opensees as ops
    except ImportError as exc:  # also covers a broken binary wheel
        raise GantryError(
            f"OpenSeesPy is needed for the OpenSees cross-checks but could not be imported ({exc})",
            field="openseespy", value="missing",
            expected="install it with `pip install gantryctl[opensees]` (openseespy >= 3.5)",
        ) from None
    return ops


@dataclass(frozen=True, eq=False)
class OpenSeesMesh:
    """Handle of a frame built in the OpenSees interpreter.

    OpenSees keeps one global domain: the handle is valid until the next
    ``ops.wipe()`` (which :func:`build_opensees` issues itself).

    Attributes
    ----------
    ops : module
        ``openseespy.opensees``.
    frame : Frame
        The frame that was built.
    node_tags : ndarray of int, shape (nn,)
        OpenSees tag of each node (``index + 1``).
    element_tags : ndarray of int, shape (ne,)
        OpenSees tag of each element (``index + 1``).
    """

    ops: object
    frame: Frame
    node_tags: np.ndarray
    element_tags: np.ndarray


def build_opensees(frame: Frame, *, torsional_inertia="opensees") -> OpenSeesMesh:
    """Build ``frame`` in OpenSeesPy (after wiping any previous model).

    Parameters
    ----------
    frame : Frame
        The frame to mirror.
    torsional_inertia : {'opensees', 'section'}
        ``'opensees'`` passes the physical ``G`` and ``J``: OpenSees then uses rho*J as
        the torsional inertia (compare with a gantryctl frame whose ``Ip = J``).
        ``'section'`` passes ``J' = Ip`` and ``G' = G J / Ip`` so that OpenSees uses
        rho*Ip, the gantryctl section's value, with the same torsional stiffness G J.

    Returns
    -------
    OpenSeesMesh
        The interpreter handle and the node and element tags.

    Raises
    ------
    GantryError
        If OpenSeesPy is missing, ``torsional_inertia`` is unknown, or ``'section'`` is
        asked for a section with ``Ip = 0`` (OpenSees cannot drop the torsional inertia
        while keeping the torsional stiffness).
    """
    if torsional_inertia not in _TORSION:
        raise GantryError("unknown torsional-inertia mapping", field="torsional_inertia",
                          value=torsional_inertia, expected=" or ".join(_TORSION))
    ops = require_opensees()
    p = frame.element_props()
    G, J = p["G"], p["J"]
    if torsional_inertia == "section":
        if np.any(p["Ip"] <= 0.0):
            k = int(np.argmax(p["Ip"] <= 0.0))
            raise GantryError("OpenSees cannot represent a section without torsional inertia",
                              field=f"sections.{frame.sections[k].name}.Ip", value=float(p["Ip"][k]),
                              expected="Ip > 0 m^4 with torsional_inertia='section'")
        G, J = G * J / p["Ip"], p["Ip"]
    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    ntag = np.arange(1, frame.n_nodes + 1)
    etag = np.arange(1, frame.n_elements + 1)
    for t, xyz in zip(ntag, frame.nodes):
        ops.node(int(t), *map(float, xyz))
    for t, mask in zip(ntag, frame.restraints):
        if mask.any():
            ops.fix(int(t), *map(int, mask))
    for t, m in zip(ntag, frame.point_masses):
        if m > 0.0:
            ops.mass(int(t), float(m), float(m), float(m), 0.0, 0.0, 0.0)
    for k, (t, (i, j)) in enumerate(zip(etag, frame.elements)):
        ops.geomTransf("Linear", int(t), *map(float, frame.vecxz[k]))
        ops.element("elasticBeamColumn", int(t), int(ntag[i]), int(ntag[j]),
                    float(p["A"][k]), float(p["E"][k]), float(G[k]), float(J[k]),
                    float(p["Iy"][k]), float(p["Iz"][k]), int(t),
                    "-mass", float(p["rho"][k] * p["A"][k]), "-cMass")
    return OpenSeesMesh(ops, frame, ntag, etag)


def opensees_modes(frame: Frame, n_modes=10, *, solver="-genBandArpack", torsional_inertia="opensees",
                   mesh: OpenSeesMesh | None = None):
    """Lowest natural frequencies of ``frame`` computed by OpenSees.

    Parameters
    ----------
    frame : Frame
        The frame (built afresh unless ``mesh`` is given).
    n_modes : int
        Number of modes.
    solver : {'-genBandArpack', '-fullGenLapack'}
        OpenSees eigen solver; the default ARPACK one (see the module notes).
    torsional_inertia : {'opensees', 'section'}
        See :func:`build_opensees`.
    mesh : OpenSeesMesh, optional
        A model already built by :func:`build_opensees` for this frame.

    Returns
    -------
    ndarray, shape (n_modes,)
        Natural frequencies [Hz], ascending.
    """
    if solver not in _SOLVERS:
        raise GantryError("unknown OpenSees eigen solver", field="solver", value=solver,
                          expected=", ".join(_SOLVERS))
    n_free = int((~frame.restraints).sum())
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or not 1 <= n_modes < n_free:
        raise GantryError("number of modes out of range", field="n_modes", value=n_modes,
                          expected=f"an integer 1..{n_free - 1}")
    if mesh is None:
        mesh = build_opensees(frame, torsional_inertia=torsional_inertia)
    ops = mesh.ops
    # an analysis left by a previous command (or eigen itself) would be reused without
    # an eigen system of equations and fail: start from a clean analysis each time
    ops.wipeAnalysis()
    lam = ops.eigen(solver, int(n_modes))
    ops.wipeAnalysis()
    lam = np.asarray(lam, dtype=float)
    if lam.size != n_modes or not np.all(np.isfinite(lam)):
        raise GantryError("OpenSees eigen analysis failed", field="solver", value=solver,
                          expected=f"{n_modes} finite eigenvalues")
    return np.sqrt(np.maximum(np.sort(lam), 0.0)) / (2.0 * np.pi)


def opensees_static(frame: Frame, F=None, *, torsional_inertia="opensees", mesh: OpenSeesMesh | None = None):
    """Static displacements of ``frame`` under nodal loads, computed by OpenSees.

    Parameters
    ----------
    frame : Frame
        The frame (built afresh unless ``mesh`` is given).
    F : array_like, shape (6 n_nodes,), optional
        Nodal loads over all DOFs [N, N m] (ux..rz per node); the model file's loads
        by default.
    torsional_inertia : {'opensees', 'section'}
        See :func:`build_opensees` (irrelevant to the statics, kept for a shared mesh).
    mesh : OpenSeesMesh, optional
        A model already built by :func:`build_opensees` for this frame.

    Returns
    -------
    ndarray, shape (6 n_nodes,)
        Displacements [m, rad], zero at restrained DOFs.
    """
    F = frame.nodal_loads.reshape(-1) if F is None else np.asarray(F, dtype=float)
    if F.shape != (frame.n_dofs,):
        raise GantryError("load vector has the wrong length", field="F", value=F.shape,
                          expected=f"({frame.n_dofs},) (6 per node)")
    if mesh is None:
        mesh = build_opensees(frame, torsional_inertia=torsional_inertia)
    ops = mesh.ops
    ops.wipeAnalysis()
    # a fresh pattern tag each call, so one mesh can take several load cases
    tag = int(max(ops.getPatterns(), default=0)) + 1
    ops.timeSeries("Constant", tag)
    ops.pattern("Plain", tag, tag)
    Fn = F.reshape(-1, 6)
    for t, f in zip(mesh.node_tags, Fn):
        if np.any(f != 0.0):
            ops.load(int(t), *map(float, f))
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system("UmfPack")
    ops.algorithm("Linear")
    ops.integrator("LoadControl", 1.0)
    ops.analysis("Static")
    ok = ops.analyze(1)
    u = np.array([ops.nodeDisp(int(t)) for t in mesh.node_tags], dtype=float).reshape(-1)
    # leave the mesh as found: unloaded, at rest, no analysis
    ops.remove("loadPattern", tag)
    ops.remove("timeSeries", tag)
    ops.wipeAnalysis()
    ops.setTime(0.0)
    for t in mesh.node_tags:
        for d in range(6):
            ops.setNodeDisp(int(t), d + 1, 0.0, "-commit")
    if ok != 0 or not np.all(np.isfinite(u)):
        raise GantryError("OpenSees static analysis failed", field="supports", value=ok,
                          expected="a frame restrained against rigid-body motion")
    return u


def opensees_matrices(frame: Frame, *, torsional_inertia="opensees", mesh: OpenSeesMesh | None = None):
    """Stiffness and mass matrices on the free DOFs as OpenSees assembles them.

    Uses the ``GimmeMCK`` integrator with a dense ``FullGeneral`` system, so only for
    small meshes (O(n^2) memory). Rows and columns follow gantryctl's free-DOF order
    (:attr:`~gantryctl.fe.assemble.FEModel.free`), so the result compares directly with
    ``FEModel.Kff`` and ``FEModel.Mff``.

    Parameters
    ----------
    frame : Frame
        The frame (built afresh unless ``mesh`` is given).
    torsional_inertia : {'opensees', 'section'}
        See :func:`build_opensees`.
    mesh : OpenSeesMesh, optional
        A model already built by :func:`build_opensees` for this frame.

    Returns
    -------
    K, M : ndarray, shape (n_free, n_free)
        Dense stiffness [N/m, N, N m] and mass [kg, kg m, kg m^2] matrices.
    """
    if mesh is None:
        mesh = build_opensees(frame, torsional_inertia=torsional_inertia)
    ops = mesh.ops
    out = []
    for m, c, k in ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)):
        ops.wipeAnalysis()
        ops.constraints("Plain")
        ops.numberer("Plain")
        ops.system("FullGeneral")
        ops.algorithm("Linear")
        ops.integrator("GimmeMCK", m, c, k)
        ops.analysis("Transient")
        ops.analyze(1, 0.0)
        n = ops.systemSize()
        out.append(np.array(ops.printA("-ret"), dtype=float).reshape(n, n))
    # equation numbers exist only while the analysis does: read them before wiping it
    eq = np.array([ops.nodeDOFs(int(t)) for t in mesh.node_tags], dtype=int).reshape(-1)
    ops.wipeAnalysis()
    free = np.flatnonzero(~frame.restraints.reshape(-1))
    idx = eq[free]
    if np.any(idx < 0) or np.unique(idx).size != idx.size:
        raise GantryError("OpenSees DOF numbering does not match the frame's free DOFs",
                          field="restraints", value=int(np.sum(idx < 0)), expected="0 unmatched DOFs")
    return out[0][np.ix_(idx, idx)], out[1][np.ix_(idx, idx)]
