"""Frozen parameter dataclasses, validated on construction.

No physical value is defaulted silently: every number a model needs comes from a
model file or the caller. Each check raises :class:`~gantryctl.errors.GantryError`
naming the field, the value and the expected range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import GantryError, check_nonnegative, check_positive

__all__ = ["Material", "Section", "Frame", "DOF_NAMES", "SUPPORT_KINDS", "CraneParams", "G_STANDARD",
           "CRANE_PARAM_NAMES", "static_stretch", "Drive", "DRIVE_INPUTS", "Initial",
           "FRAME_STARTS", "FrameSpec", "MAX_ELEMENTS", "support_mask"]

#: Node DOF names in their order.
DOF_NAMES = ("ux", "uy", "uz", "rx", "ry", "rz")

#: Most elements a frame may have [-]. Beyond it the dense modal and static solves of a
#: model take minutes to hours and gigabytes (2 million elements hung the CLI): refused
#: with a message instead. 20 000 elements (120 000 DOFs) is 40x the finest shipped mesh.
MAX_ELEMENTS = 20_000

#: Named support conditions as restraint masks over (ux, uy, uz, rx, ry, rz).
SUPPORT_KINDS = {
    "fixed": (True, True, True, True, True, True),
    "pinned": (True, True, True, False, False, False),
    # pinned but torsion held: the 3D "simply supported" end of a beam model
    "pinned_torsion": (True, True, True, True, False, False),
    "roller_x": (False, True, True, True, False, False),  # free to slide along x
    "free": (False, False, False, False, False, False),
}

# Steel-like structural E lies in 1e9..1e12 N/m^2; E in GPa or N/mm^2 lands far below.
_E_RANGE = (1.0e8, 1.0e13)


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material.

    Parameters
    ----------
    name : str
        Label used in model files.
    E : float
        Young's modulus [N/m^2].
    G : float
        Shear modulus [N/m^2].
    rho : float
        Density [kg/m^3].
    """

    name: str
    E: float
    G: float
    rho: float

    def __post_init__(self):
        f = f"materials.{self.name}"
        E = check_positive(f"{f}.E", self.E, unit="N/m^2")
        if E < _E_RANGE[0]:
            hint = ""
            if 50.0 <= E <= 1000.0:
                hint = " (this looks like GPa: multiply by 1e9)"
            elif 1.0e4 <= E <= 1.0e6:
                hint = " (this looks like N/mm^2 = MPa: multiply by 1e6)"
            raise GantryError(
                "Young's modulus is far too small for SI units" + hint,
                field=f"{f}.E", value=E, expected=f"{_E_RANGE[0]:g}..{_E_RANGE[1]:g} N/m^2",
            )
        if E > _E_RANGE[1]:
            raise GantryError("Young's modulus is implausibly large", field=f"{f}.E", value=E,
                              expected=f"{_E_RANGE[0]:g}..{_E_RANGE[1]:g} N/m^2")
        G = check_positive(f"{f}.G", self.G, unit="N/m^2")
        if not (E / 3.0 - 1e-9 * E <= G <= E / 2.0 + 1e-9 * E):
            raise GantryError("shear modulus inconsistent with E (Poisson ratio outside 0..0.5)",
                              field=f"{f}.G", value=G, expected=f"{E / 3:g}..{E / 2:g} N/m^2")
        rho = check_positive(f"{f}.rho", self.rho, unit="kg/m^3")
        if rho > 1.0e5:
            raise GantryError("density is implausibly large (units?)", field=f"{f}.rho", value=rho,
                              expected="< 1e5 kg/m^3 (steel is 7850)")
        object.__setattr__(self, "E", E)
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "rho", rho)

    @classmethod
    def from_poisson(cls, name, E, nu, rho):
        """Build from Young's modulus [N/m^2], Poisson's ratio [-] and density [kg/m^3]."""
        nu = float(nu)
        if not (0.0 <= nu < 0.5):
            raise GantryError("Poisson's ratio out of range", field=f"materials.{name}.nu", value=nu,
                              expected="0 <= nu < 0.5")
        E = check_positive(f"materials.{name}.E", E, unit="N/m^2")
        return cls(name, E, E / (2.0 * (1.0 + nu)), rho)


@dataclass(frozen=True)
class Section:
    """Prismatic cross-section.

    Parameters
    ----------
    name : str
        Label used in model files.
    A : float
        Area [m^2].
    Iy, Iz : float
        Second moments of area about the local y and z axes [m^4]. With the local
        y axis vertical (the usual orientation of a horizontal beam), ``Iz`` resists
        vertical bending and ``Iy`` lateral bending.
    J : float
        Saint-Venant torsion constant [m^4].
    Ip : float, optional
        Polar moment of area for the torsional inertia [m^4]; ``Iy + Iz`` if omitted.
    """

    name: str
    A: float
    Iy: float
    Iz: float
    J: float
    Ip: float | None = None

    def __post_init__(self):
        f = f"sections.{self.name}"
        for attr, unit in (("A", "m^2"), ("Iy", "m^4"), ("Iz", "m^4"), ("J", "m^4")):
            object.__setattr__(self, attr, check_positive(f"{f}.{attr}", getattr(self, attr), unit=unit))
        if self.A > 10.0:
            raise GantryError("area is implausibly large (units?)", field=f"{f}.A", value=self.A,
                              expected="< 10 m^2")
        ip = self.Iy + self.Iz if self.Ip is None else check_nonnegative(f"{f}.Ip", self.Ip, unit="m^4")
        object.__setattr__(self, "Ip", ip)

    def scaled(self, factor):
        """The same shape with every dimension scaled by ``factor`` (A ~ s^2, I ~ s^4)."""
        s = check_positive("section scale", factor)
        return Section(self.name, self.A * s**2, self.Iy * s**4, self.Iz * s**4, self.J * s**4, self.Ip * s**4)


def _ro(a, dtype=float):
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def _frame_nodes(nodes, node_labels):
    """Node coordinates and labels of a :class:`Frame`, checked.

    Parameters
    ----------
    nodes : array_like, shape (nn, 3)
        Node coordinates [m].
    node_labels : sequence or None
        One label per node; empty or None: ``"0"``, ``"1"``, ...

    Returns
    -------
    nodes : ndarray, shape (nn, 3)
        Read-only copy [m].
    labels : tuple of str
    """
    nodes = _ro(nodes)
    if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] < 2:
        raise GantryError("nodes must be an (n, 3) array with n >= 2", field="nodes",
                          value=nodes.shape, expected="(n, 3)")
    if not np.all(np.isfinite(nodes)):
        raise GantryError("node coordinates must be finite", field="nodes", value="non-finite")
    nn = nodes.shape[0]
    labels = tuple(str(x) for x in (node_labels or range(nn)))
    if len(labels) != nn:
        raise GantryError("one label per node", field="node_labels", value=len(labels), expected=str(nn))
    return nodes, labels


def _frame_elements(elements, nn):
    """Element connectivity of a :class:`Frame`, checked against the node count.

    Parameters
    ----------
    elements : array_like of int, shape (ne, 2)
        Node indices i, j of each element.
    nn : int
        Number of nodes.

    Returns
    -------
    ndarray of int, shape (ne, 2)
        Read-only copy.
    """
    el = _ro(elements, dtype=int)
    if el.ndim != 2 or el.shape[1] != 2 or el.shape[0] < 1:
        raise GantryError("elements must be an (m, 2) array of node indices", field="elements",
                          value=el.shape, expected="(m, 2), m >= 1")
    if el.min() < 0 or el.max() >= nn:
        bad = int(np.argwhere((el < 0) | (el >= nn))[0, 0])
        raise GantryError("element references an unknown node", field=f"elements[{bad}]",
                          value=el[bad].tolist(), expected=f"node indices 0..{nn - 1}")
    return el


def _element_lengths(nodes, labels, el):
    """Element lengths [m], refusing coincident nodes and zero-length elements.

    Parameters
    ----------
    nodes : ndarray, shape (nn, 3)
        Node coordinates [m].
    labels : tuple of str
        Node labels (for the message).
    el : ndarray of int, shape (ne, 2)
        Element connectivity.

    Returns
    -------
    ndarray, shape (ne,)
        Lengths [m].
    """
    # both tolerances are relative to the model size (1e-9 of its largest extent)
    scale = max(float(np.ptp(nodes, axis=0).max()), 1e-300)
    order = np.lexsort(nodes.T[::-1])
    srt = nodes[order]
    gap = np.linalg.norm(np.diff(srt, axis=0), axis=1)
    if np.any(gap <= 1e-9 * scale):
        k = int(np.argmax(gap <= 1e-9 * scale))
        a, b = labels[order[k]], labels[order[k + 1]]
        raise GantryError(f"nodes {a} and {b} coincide", field=f"nodes.{b}",
                          value=srt[k + 1].tolist(), expected="distinct node positions")
    lengths = np.linalg.norm(nodes[el[:, 1]] - nodes[el[:, 0]], axis=1)
    if np.any(lengths <= 1e-9 * scale):
        k = int(np.argmin(lengths))
        raise GantryError("element has zero length", field=f"elements[{k}]",
                          value=float(lengths[k]), expected="> 0 m")
    return lengths


def _element_axes(vecxz, nodes, el, lengths):
    """Orientation vectors and unit axes of the elements, refusing a vector along an axis.

    Parameters
    ----------
    vecxz : array_like, shape (ne, 3)
        Orientation vector of each element (local x-z plane).
    nodes : ndarray, shape (nn, 3)
        Node coordinates [m].
    el : ndarray of int, shape (ne, 2)
        Element connectivity.
    lengths : ndarray, shape (ne,)
        Element lengths [m].

    Returns
    -------
    vz : ndarray, shape (ne, 3)
        Read-only copy of ``vecxz``.
    ex : ndarray, shape (ne, 3)
        Unit vector from node i to node j of each element.
    """
    ne = el.shape[0]
    vz = _ro(vecxz)
    if vz.shape != (ne, 3):
        raise GantryError("one orientation vector per element", field="vecxz", value=vz.shape,
                          expected=f"({ne}, 3)")
    ex = (nodes[el[:, 1]] - nodes[el[:, 0]]) / lengths[:, None]
    cr = np.linalg.norm(np.cross(vz, ex), axis=1)
    nv = np.linalg.norm(vz, axis=1)
    if np.any(cr <= 1e-8 * np.maximum(nv, 1e-300)):
        k = int(np.argmax(cr <= 1e-8 * np.maximum(nv, 1e-300)))
        raise GantryError("orientation vector is parallel to the element axis (or zero)",
                          field=f"elements[{k}].vecxz", value=vz[k].tolist(),
                          expected=f"a vector not parallel to {ex[k].round(6).tolist()}")
    return vz, ex


def _frame_nodal_arrays(restraints, point_masses, nodal_loads, nn):
    """Supports, point masses and nodal loads of a :class:`Frame`, checked.

    Parameters
    ----------
    restraints : array_like of bool, shape (nn, 6)
        True where a DOF is held; at least one must be.
    point_masses : array_like, shape (nn,)
        Lumped masses [kg], finite and >= 0.
    nodal_loads : array_like, shape (nn, 6)
        Static loads [N, N m], finite.
    nn : int
        Number of nodes.

    Returns
    -------
    rs, pm, nl : ndarray
        Read-only copies.
    """
    rs = _ro(restraints, dtype=bool)
    if rs.shape != (nn, 6):
        raise GantryError("restraints must be (n_nodes, 6)", field="restraints", value=rs.shape,
                          expected=f"({nn}, 6)")
    if not rs.any():
        raise GantryError("the frame has no supports", field="supports", value="none",
                          expected="at least one restrained node (fixed, pinned, or a DOF mask)")
    pm = _ro(point_masses)
    if pm.shape != (nn,) or np.any(pm < 0) or not np.all(np.isfinite(pm)):
        raise GantryError("point masses must be finite and >= 0, one per node", field="point_masses",
                          value=pm.shape, expected=f"({nn},), >= 0 kg")
    nl = _ro(nodal_loads)
    if nl.shape != (nn, 6) or not np.all(np.isfinite(nl)):
        raise GantryError("nodal loads must be finite, (n_nodes, 6)", field="nodal_loads",
                          value=nl.shape, expected=f"({nn}, 6)")
    return rs, pm, nl


def _frame_top_beam(top_beam, el, ex):
    """The top-beam element list of a :class:`Frame`: valid indices, chained and straight.

    Parameters
    ----------
    top_beam : array_like of int
        Elements of the top beam, in order.
    el : ndarray of int, shape (ne, 2)
        Element connectivity.
    ex : ndarray, shape (ne, 3)
        Unit axis of each element.

    Returns
    -------
    ndarray of int
        Read-only copy.
    """
    ne = el.shape[0]
    tb = _ro(top_beam, dtype=int)
    if tb.ndim != 1 or tb.size < 1 or tb.min() < 0 or tb.max() >= ne:
        raise GantryError("top beam must list element indices", field="top_beam",
                          value=tb.tolist(), expected=f"indices 0..{ne - 1}")
    # chained, along +x, straight, horizontal
    for a, b in zip(tb[:-1], tb[1:]):
        if el[a, 1] != el[b, 0]:
            raise GantryError("top-beam elements must be chained node j -> node i in order",
                              field="top_beam", value=[int(a), int(b)],
                              expected="consecutive elements sharing a node")
    # straight: every top-beam element along the first one's axis (the thesis
    # frame has it along +x; moving loads check that where they need it)
    if np.any(np.abs(ex[tb] - ex[tb[0]]) > 1e-9):
        k = int(tb[np.argmax(np.abs(ex[tb] - ex[tb[0]]).max(axis=1))])
        raise GantryError("top-beam elements must lie on one straight line", field=f"elements[{k}]",
                          value=ex[k].round(6).tolist(), expected=f"direction {ex[tb[0]].round(6).tolist()}")
    return tb


@dataclass(frozen=True, eq=False)
class Frame:
    """A 3D space frame of 12-DOF beam elements with its top beam identified.

    Parameters
    ----------
    name : str
        Model name.
    nodes : array_like, shape (nn, 3)
        Node coordinates [m] (x along the top beam, y up, z lateral).
    node_labels : tuple of str
        The node names used in the model file (for messages and output).
    elements : array_like of int, shape (ne, 2)
        Node indices (into ``nodes``) of each element, i then j.
    materials, sections : tuple
        Per-element :class:`Material` and :class:`Section`.
    vecxz : array_like, shape (ne, 3)
        Per-element orientation vector in the local x-z plane.
    restraints : array_like of bool, shape (nn, 6)
        True where a DOF is held (ux, uy, uz, rx, ry, rz).
    point_masses : array_like, shape (nn,)
        Lumped translational mass at each node [kg].
    nodal_loads : array_like, shape (nn, 6)
        Static nodal loads [N, N m].
    top_beam : array_like of int
        Elements of the top beam in order of increasing x; the trolley travels on them.
    cp_node : int
        Index of the measurement node c_p at the top-beam centre.
    element_groups : tuple of str
        Member name of each element (for reports).
    """

    name: str
    nodes: np.ndarray
    node_labels: tuple
    elements: np.ndarray
    materials: tuple
    sections: tuple
    vecxz: np.ndarray
    restraints: np.ndarray
    point_masses: np.ndarray
    nodal_loads: np.ndarray
    top_beam: np.ndarray
    cp_node: int
    element_groups: tuple = field(default=())

    def __post_init__(self):
        # the steps run in this order so the first error found is the one reported
        nodes, labels = _frame_nodes(self.nodes, self.node_labels)
        nn = nodes.shape[0]
        el = _frame_elements(self.elements, nn)
        ne = el.shape[0]
        lengths = _element_lengths(nodes, labels, el)
        if len(self.materials) != ne or len(self.sections) != ne:
            raise GantryError("one material and one section per element", field="elements",
                              value=(len(self.materials), len(self.sections)), expected=str(ne))
        vz, ex = _element_axes(self.vecxz, nodes, el, lengths)
        rs, pm, nl = _frame_nodal_arrays(self.restraints, self.point_masses, self.nodal_loads, nn)
        tb = _frame_top_beam(self.top_beam, el, ex)
        cp = int(self.cp_node)
        if not 0 <= cp < nn:
            raise GantryError("measurement node out of range", field="cp_node", value=cp, expected=f"0..{nn - 1}")
        groups = tuple(self.element_groups) if self.element_groups else tuple("member" for _ in range(ne))
        for k, v in (("nodes", nodes), ("node_labels", labels), ("elements", el), ("vecxz", vz),
                     ("restraints", rs), ("point_masses", pm), ("nodal_loads", nl), ("top_beam", tb),
                     ("cp_node", cp), ("element_groups", groups)):
            object.__setattr__(self, k, v)

    # convenience ---------------------------------------------------------
    @property
    def n_nodes(self):
        """Number of nodes."""
        return self.nodes.shape[0]

    @property
    def n_elements(self):
        """Number of elements."""
        return self.elements.shape[0]

    @property
    def n_dofs(self):
        """Total DOFs before supports (6 per node)."""
        return 6 * self.n_nodes

    @property
    def lengths(self):
        """Element lengths [m]."""
        return np.linalg.norm(self.nodes[self.elements[:, 1]] - self.nodes[self.elements[:, 0]], axis=1)

    @property
    def top_beam_x(self):
        """Positions of the top-beam nodes along it from its left end [m], shape (n_top + 1,)."""
        L = self.lengths[self.top_beam]
        return np.concatenate([[0.0], np.cumsum(L)])

    @property
    def top_beam_length(self):
        """Length of the top beam [m]."""
        return float(self.top_beam_x[-1])

    def node_index(self, label):
        """Index of the node called ``label`` in the model file."""
        try:
            return self.node_labels.index(str(label))
        except ValueError:
            raise GantryError("unknown node", field="node", value=label,
                              expected=f"one of {list(self.node_labels)[:8]}...") from None

    def element_props(self):
        """Per-element arrays ``E, G, rho, A, Iy, Iz, J, Ip`` (each shape (ne,))."""
        mats, secs = self.materials, self.sections
        return dict(
            E=np.array([m.E for m in mats]), G=np.array([m.G for m in mats]),
            rho=np.array([m.rho for m in mats]), A=np.array([s.A for s in secs]),
            Iy=np.array([s.Iy for s in secs]), Iz=np.array([s.Iz for s in secs]),
            J=np.array([s.J for s in secs]), Ip=np.array([s.Ip for s in secs]),
        )

    def replace(self, **changes):
        """A copy with some fields changed (validated again)."""
        kw = {k: getattr(self, k) for k in self.__dataclass_fields__}
        kw.update(changes)
        return Frame(**kw)

    def __getstate__(self):
        # the assembled model cached by fe.assemble.assemble is rebuilt, not shipped to workers
        return {k: v for k, v in self.__dict__.items() if k != "_assembled"}

    def total_mass(self):
        """Structural plus point mass [kg]."""
        p = self.element_props()
        return float(np.sum(p["rho"] * p["A"] * self.lengths) + self.point_masses.sum())



#: Drive kinds and the name of their command input.
DRIVE_INPUTS = {"force": "f_x", "acceleration": "a_x", "velocity": "v_x"}


@dataclass(frozen=True)
class FrameSpec:
    """A frame as a model file describes it, validated but not yet built.

    The file layer (:mod:`gantryctl.io`) reads and validates a ``[frame]`` table into a
    spec; the FE layer builds the :class:`Frame` from it
    (:func:`gantryctl.fe.builders.build_frame`). Neither knows the other's internals.

    Attributes
    ----------
    name : str
        Model name.
    builder : {"beam", "portal", "gantry", "explicit"}
        How the frame is built.
    args : tuple of (str, object)
        The builder's keyword arguments (materials and sections as :class:`Material` and
        :class:`Section`; lengths [m], masses [kg]). For ``"explicit"``: ``nodes``
        (``(label, (x, y, z))`` pairs), ``members`` (dicts with ``ends``, ``n``,
        ``material``, ``section``, ``vecxz``, ``group``), ``supports`` (``(label, kind)``
        pairs, a kind name or six 0/1 flags) and ``top_beam`` (``(from, to, cp or None)``).
    point_masses : tuple of (str, float)
        Extra point masses by node label [kg].
    loads : tuple of (str, tuple of 6 float)
        Nodal loads by node label, ``(Fx, Fy, Fz, Mx, My, Mz)`` [N, N m].
    """

    name: str
    builder: str
    args: tuple = ()
    point_masses: tuple = ()
    loads: tuple = ()

    def kwargs(self):
        """The builder's keyword arguments as a dict."""
        return dict(self.args)


@dataclass(frozen=True)
class Drive:
    """The trolley drive: which command it takes and its limits (see :mod:`gantryctl.drives`).

    Parameters
    ----------
    kind : {"force", "acceleration", "velocity"}
        Command: the drive force ``f_x`` [N] (the thesis' input), a trolley acceleration
        ``a_x`` [m/s^2] or a trolley velocity ``v_x`` [m/s].
    a_max : float, optional
        Acceleration limit [m/s^2], > 0 (``inf``: none). Acceleration and velocity drives.
    v_max : float, optional
        Speed limit [m/s], > 0 (``inf``: none). Acceleration and velocity drives.
    f_max : float, optional
        Force limit [N], > 0 (``inf``: none). Force drive.
    tau : float, optional
        Time constant of the speed loop of a velocity drive [s], >= 0 (0: the command is
        reached within one step, as far as ``a_max`` allows).
    """

    kind: str = "force"
    a_max: float = float("inf")
    v_max: float = float("inf")
    f_max: float = float("inf")
    tau: float = 0.0

    def __post_init__(self):
        if self.kind not in DRIVE_INPUTS:
            raise GantryError("unknown drive kind", field="drive.kind", value=self.kind,
                              expected=", ".join(DRIVE_INPUTS))
        for name in ("a_max", "v_max", "f_max"):
            v = getattr(self, name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise GantryError("must be a number", field=f"drive.{name}", value=v, expected="> 0") from None
            if not fv > 0.0:  # also catches NaN
                raise GantryError("a drive limit must be positive", field=f"drive.{name}", value=v,
                                  expected="> 0 (inf for none)")
            object.__setattr__(self, name, fv)
        object.__setattr__(self, "tau", check_nonnegative("drive.tau", self.tau, unit="s"))
        if self.kind == "force" and (self.a_max != float("inf") or self.v_max != float("inf")):
            raise GantryError("a force drive cannot limit acceleration or speed directly", field="drive.a_max",
                              value=(self.a_max, self.v_max),
                              expected="inf (use an acceleration or velocity drive, or f_max)")
        if self.kind != "force" and self.f_max != float("inf"):
            raise GantryError("f_max limits a force drive only", field="drive.f_max", value=self.f_max,
                              expected="inf for an acceleration or velocity drive")

    @property
    def input_name(self):
        """Name of the command input (``f_x``, ``a_x`` or ``v_x``)."""
        return DRIVE_INPUTS[self.kind]


#: Initial frame states of cases I/III (see :class:`Initial`).
FRAME_STARTS = ("static", "static_vertical", "rest")


@dataclass(frozen=True)
class Initial:
    """Initial state of the crane on its frame.

    Parameters
    ----------
    x_T : float
        Trolley position along the top beam [m].
    theta, phi : float, optional
        Swing angles [rad] (at rest).
    delta : float or "static", optional
        Cable stretch [m]; ``"static"`` is ``m_p g / k``.
    x_T_dot : float, optional
        Trolley velocity [m/s].
    frame : {"static", "static_vertical", "rest"}, optional
        Frame start: deflected under the swung payload at rest (``"static"``, the thesis'
        cases I/III), under the hanging weight only (``"static_vertical"``), or undeformed
        (``"rest"``). The rigid simulator ignores it.
    """

    x_T: float
    theta: float = 0.0
    phi: float = 0.0
    delta: object = "static"
    x_T_dot: float = 0.0
    frame: str = "static"

    def __post_init__(self):
        import math

        for name in ("x_T", "theta", "phi", "x_T_dot"):
            v = getattr(self, name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise GantryError("must be a number", field=f"initial.{name}", value=v) from None
            if not math.isfinite(fv):
                raise GantryError("must be finite", field=f"initial.{name}", value=v)
            object.__setattr__(self, name, fv)
        if not abs(self.theta) < math.pi / 2:
            raise GantryError("initial in-plane swing out of range", field="initial.theta", value=self.theta,
                              expected="|theta| < pi/2 rad")
        if not abs(self.phi) < math.radians(85.0):
            raise GantryError("initial out-of-plane swing near the spherical-coordinate singularity",
                              field="initial.phi", value=self.phi, expected="|phi| < 85 deg")
        if self.delta != "static":
            try:
                d = float(self.delta)
            except (TypeError, ValueError):
                raise GantryError("must be a number or 'static'", field="initial.delta", value=self.delta,
                                  expected="a stretch [m] or 'static'") from None
            if not math.isfinite(d):
                raise GantryError("must be finite", field="initial.delta", value=self.delta)
            object.__setattr__(self, "delta", d)
        if self.frame not in FRAME_STARTS:
            raise GantryError("unknown initial frame state", field="initial.frame", value=self.frame,
                              expected=", ".join(FRAME_STARTS))


# ----------------------------------------------------------------------------------------
# crane
# ----------------------------------------------------------------------------------------
#: Standard gravity used by the thesis [m/s^2]; the documented default of ``CraneParams.g``.
G_STANDARD = 9.81

#: Order of the crane parameters at the head of every parameter vector ``p``.
CRANE_PARAM_NAMES = ("m_T", "m_p", "l_p", "k", "g", "c_theta", "c_phi", "c_delta")


@dataclass(frozen=True)
class CraneParams:
    """Physical parameters of the trolley, the hoist cable and the payload.

    Parameters
    ----------
    m_T : float
        Trolley mass [kg], > 0.
    m_p : float
        Payload mass [kg], > 0.
    l_p : float
        Unstretched cable length (pendulum length of the rigid-cable model) [m], > 0.
    k : float
        Axial stiffness of the hoist cable [N/m], > 0. ``math.inf`` is accepted and
        means a rigid cable (only models built with ``rigid_cable=True`` accept it).
    g : float, optional
        Gravitational acceleration [m/s^2], >= 0. Defaults to ``G_STANDARD`` = 9.81,
        the value used throughout the thesis.
    c_theta : float, optional
        Viscous damping of the in-plane swing [N m s/rad], >= 0. Default 0.
    c_phi : float, optional
        Viscous damping of the out-of-plane swing [N m s/rad], >= 0. Default 0.
    c_delta : float, optional
        Viscous damping of the cable stretch [N s/m], >= 0. Default 0.

    Raises
    ------
    GantryError
        If a value is out of range; the error names the field.
    """

    m_T: float
    m_p: float
    l_p: float
    k: float
    g: float = G_STANDARD
    c_theta: float = 0.0
    c_phi: float = 0.0
    c_delta: float = 0.0

    def __post_init__(self):
        self._validate()
        for name in CRANE_PARAM_NAMES:  # store plain floats (frozen: bypass __setattr__)
            object.__setattr__(self, name, float(getattr(self, name)))

    def _validate(self):
        check_positive("m_T", self.m_T, unit="kg")
        check_positive("m_p", self.m_p, unit="kg")
        check_positive("l_p", self.l_p, unit="m")
        try:
            k = float(self.k)
        except (TypeError, ValueError):
            raise GantryError("must be a number", field="k", value=self.k, expected="> 0 N/m (inf: rigid)") from None
        if math.isnan(k) or k <= 0.0:
            raise GantryError("must be > 0", field="k", value=self.k, expected="> 0 N/m (inf: rigid)")
        g = check_nonnegative("g", self.g, unit="m/s^2")
        if not math.isfinite(g):
            raise GantryError("must be finite", field="g", value=self.g, expected=">= 0 m/s^2")
        check_nonnegative("c_theta", self.c_theta, unit="N m s/rad")
        check_nonnegative("c_phi", self.c_phi, unit="N m s/rad")
        check_nonnegative("c_delta", self.c_delta, unit="N s/m")

    def as_vector(self):
        """The parameters as a float array.

        Returns
        -------
        numpy.ndarray
            Values in the order of ``CRANE_PARAM_NAMES``.
        """
        return np.array([float(getattr(self, n)) for n in CRANE_PARAM_NAMES])


def static_stretch(params):
    """Static cable stretch ``m_p g / k`` [m] of a hanging payload at rest.

    Parameters
    ----------
    params : CraneParams
        Crane parameters; ``k = inf`` gives 0.

    Returns
    -------
    float
        The stretch [m].
    """
    return float(params.m_p) * float(params.g) / float(params.k)


def support_mask(kind, field="supports"):
    """Restraint mask over (ux, uy, uz, rx, ry, rz) from a kind name or a 6-list of 0/1.

    Parameters
    ----------
    kind : str or sequence of 6 int
        A name from :data:`~gantryctl.params.SUPPORT_KINDS` or six flags (1 = held).
    field : str
        Field name for error messages.

    Returns
    -------
    ndarray of bool, shape (6,)
    """
    if isinstance(kind, str):
        if kind not in SUPPORT_KINDS:
            raise GantryError("unknown support kind", field=field, value=kind,
                              expected=f"one of {sorted(SUPPORT_KINDS)} or a 6-list of 0/1 for ux..rz")
        return np.array(SUPPORT_KINDS[kind], dtype=bool)
    m = np.asarray(kind)
    if m.shape != (6,) or not np.all(np.isin(m, (0, 1, True, False))):
        raise GantryError("support mask must list 6 flags (0/1) for ux, uy, uz, rx, ry, rz", field=field,
                          value=kind, expected="e.g. [1, 1, 1, 0, 0, 0]")
    return m.astype(bool)
