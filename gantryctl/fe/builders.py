"""Parametric frame builders: simply supported beam, planar portal, 3D gantry frame.

Each returns a validated :class:`~gantryctl.params.Frame`. Geometry follows the thesis
axes (x along the top beam, y up, z lateral); the top beam always runs along +x from
x = 0 and its elements are listed in ``Frame.top_beam``.
"""

from __future__ import annotations

import numpy as np

from ..errors import GantryError
from ..params import MAX_ELEMENTS, Frame, FrameSpec, Material, Section, support_mask

__all__ = ["beam", "portal", "gantry", "FrameBuilder", "MAX_ELEMENTS", "build_frame", "support_mask"]

# Largest node coordinate [m]: a frame of 1000 km is a unit mistake (mm for m).
_MAX_COORD = 1.0e6


class FrameBuilder:
    """Incremental node/element collector that merges coincident nodes.

    Used by the builders; handy for explicit frames written in code as well.

    Parameters
    ----------
    tol : float
        Distance below which two points are the same node [m].
    """

    def __init__(self, tol=1e-9):
        self.tol = tol
        self._cells = {}  # grid cell of size tol -> node indices (coincidence lookup in O(1))
        self.xyz = []
        self.labels = []
        self.el = []
        self.mat = []
        self.sec = []
        self.vec = []
        self.groups = []

    def node(self, xyz, label=None):
        """Index of the node at ``xyz`` [m], created if new.

        Parameters
        ----------
        xyz : sequence of 3 float
            Position [m].
        label : str, optional
            Label of a new node (or of an unlabelled existing one at ``xyz``).

        Returns
        -------
        int
        """
        p = np.asarray(xyz, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise GantryError("node coordinates must be 3 finite numbers",
                              field=f"nodes.{label}" if label is not None else "nodes", value=p.tolist(),
                              expected="[x, y, z] in m")
        if np.abs(p).max() > _MAX_COORD:
            raise GantryError("node coordinate out of range", field=f"nodes.{label}" if label is not None else "nodes",
                              value=p.tolist(), expected=f"|x|, |y|, |z| <= {_MAX_COORD:g} m")
        # a point within tol of a node lies in the node's grid cell or a neighbouring one
        h = self.tol if self.tol > 0 else 1e-300
        c = tuple(int(v) for v in np.floor(p / h))
        best = None
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for i in self._cells.get((c[0] + dx, c[1] + dy, c[2] + dz), ()):
                        if (best is None or i < best) and np.linalg.norm(p - self.xyz[i]) <= self.tol:
                            best = i
        if best is not None:
            if label is not None and self.labels[best].startswith("_"):
                self.labels[best] = str(label)
            return best
        self._cells.setdefault(c, []).append(len(self.xyz))
        self.xyz.append(p)
        self.labels.append(str(label) if label is not None else f"_{len(self.xyz)}")
        return len(self.xyz) - 1

    def member(self, a, b, n, material, section, vecxz, group):
        """Add a straight member from point ``a`` to ``b`` [m] split into ``n`` elements.

        Returns the element indices in order from ``a`` to ``b``.

        Parameters
        ----------
        a, b : sequence of 3 float
            End points [m].
        n : int
            Number of elements, 1 <= n and the frame's total <= :data:`MAX_ELEMENTS`.
        material, section : Material, Section
            Properties.
        vecxz : sequence of 3 float
            Orientation vector (local x-z plane).
        group : str
            Element group name.

        Returns
        -------
        list of int
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer, float)) or int(n) != n or n < 1:
            raise GantryError("element count must be a positive integer", field=f"{group}.n_elements",
                              value=n, expected=">= 1")
        if len(self.el) + int(n) > MAX_ELEMENTS:
            raise GantryError("too many elements", field=f"{group}.n_elements", value=int(n),
                              expected=f"at most {MAX_ELEMENTS} elements in the whole frame "
                                       f"({len(self.el)} already)")
        a, b = np.asarray(a, float), np.asarray(b, float)
        ids = []
        prev = self.node(a)
        for k in range(1, int(n) + 1):
            cur = self.node(a + (b - a) * k / n)
            self.el.append((prev, cur))
            self.mat.append(material)
            self.sec.append(section)
            self.vec.append(np.asarray(vecxz, float))
            self.groups.append(group)
            ids.append(len(self.el) - 1)
            prev = cur
        return ids

    def build(self, name, supports, top_beam, cp_node, point_masses=None, nodal_loads=None):
        """Finish: ``supports`` maps node index -> kind name or 6-mask."""
        nn = len(self.xyz)
        rs = np.zeros((nn, 6), dtype=bool)
        for i, kind in supports.items():
            rs[i] = support_mask(kind, f"supports.{self.labels[i]}")
        # give unnamed nodes stable labels: n<index>
        labels = [lab if not lab.startswith("_") else f"n{i}" for i, lab in enumerate(self.labels)]
        pm = np.zeros(nn) if point_masses is None else point_masses
        nl = np.zeros((nn, 6)) if nodal_loads is None else nodal_loads
        return Frame(name=name, nodes=np.array(self.xyz), node_labels=tuple(labels),
                     elements=np.array(self.el, dtype=int), materials=tuple(self.mat),
                     sections=tuple(self.sec), vecxz=np.array(self.vec), restraints=rs,
                     point_masses=pm, nodal_loads=nl, top_beam=np.array(top_beam, dtype=int),
                     cp_node=cp_node, element_groups=tuple(self.groups))


def _centre_node(fb, top, L):
    """Node of the top beam nearest its midpoint (c_p)."""
    idx = [fb.el[top[0]][0]] + [fb.el[e][1] for e in top]
    xs = np.array([fb.xyz[i][0] for i in idx])
    k = int(np.argmin(np.abs(xs - xs[0] - 0.5 * L)))
    if abs(xs[k] - xs[0] - 0.5 * L) > 1e-9 * L:
        raise GantryError("the top beam needs a node at its centre c_p: use an even element count",
                          field="n_top", value=len(top), expected="an even number")
    return idx[k]


def beam(name, length, n_elements, material: Material, section: Section,
         supports=("pinned_torsion", "roller_x")):
    """A straight beam along x from 0 to ``length`` [m].

    Parameters
    ----------
    name : str
        Model name.
    length : float
        Span [m].
    n_elements : int
        Number of elements (even, so c_p is a node).
    material, section : Material, Section
        Properties.
    supports : (str, str)
        Support kinds at the left and right ends; default is simply supported
        (pins with torsion held at the left end, a roller along x at the right).
    """
    if isinstance(supports, str) or not hasattr(supports, "__len__") or len(supports) != 2:
        raise GantryError("a beam has two supports: the left and the right end", field="frame.supports",
                          value=supports if isinstance(supports, (str, list, tuple)) else repr(supports),
                          expected='[left, right], e.g. ["pinned_torsion", "roller_x"]')
    fb = FrameBuilder()
    top = fb.member((0, 0, 0), (length, 0, 0), n_elements, material, section, (0, 0, 1), "beam")
    cp = _centre_node(fb, top, length)
    fb.labels[cp] = "cp"
    left, right = fb.el[top[0]][0], fb.el[top[-1]][1]
    return fb.build(name, {left: supports[0], right: supports[1]}, top, cp)


def portal(name, span, height, n_top, n_leg, material: Material, leg: Section, top: Section,
           supports="fixed"):
    """A planar portal frame in the x-y plane with fixed feet.

    Parameters
    ----------
    name : str
        Model name.
    span, height : float
        Top-beam length and leg height [m].
    n_top, n_leg : int
        Elements in the top beam and in each leg.
    material : Material
        Material of all members.
    leg, top : Section
        Leg and top-beam sections. Every member has vecxz = global z, so ``Iz``
        bends all members in the frame's own (x-y) plane.
    supports : str
        Support kind at both feet.
    """
    fb = FrameBuilder()
    fb.member((0, 0, 0), (0, height, 0), n_leg, material, leg, (0, 0, 1), "leg_left")
    fb.member((span, 0, 0), (span, height, 0), n_leg, material, leg, (0, 0, 1), "leg_right")
    tb = fb.member((0, height, 0), (span, height, 0), n_top, material, top, (0, 0, 1), "top_beam")
    cp = _centre_node(fb, tb, span)
    fb.labels[cp] = "cp"
    feet = {fb.node((0, 0, 0)): supports, fb.node((span, 0, 0)): supports}
    return fb.build(name, feet, tb, cp)


def gantry(name, *, span, height, material: Material, leg: Section, top: Section,
           end_beam: Section | None = None, brace: Section | None = None,
           plan_brace: Section | None = None,
           leg_base_z=0.0, leg_top_z=0.0, leg_base_x=0.0, leg_base_y=0.0, brace_heights=(),
           plan_brace_x=0.0, n_top=12, n_leg=6, n_end=2, n_brace=2, n_plan=2,
           leg_vecxz=(0.0, 0.0, 1.0), top_mass_per_length=0.0, supports="fixed"):
    """A 3D gantry framework: one top beam on two end frames of two legs each.

    Each end frame stands near the plane x = 0 or x = span. Its two legs run from feet
    at (x_end -/+ leg_base_x/2 outward, leg_base_y, +/- leg_base_z/2) to heads at
    (x_end, height, +/- leg_top_z/2). With ``leg_top_z = 0`` the legs meet at the
    top-beam end (an A-frame); otherwise an end beam joins the leg heads and carries
    the top beam at its middle. Optional horizontal braces join the two legs of an end
    frame at given heights, and optional plan braces (horizontal diagonals in the
    plane y = height) run from each leg head to the top beam at ``plan_brace_x`` from
    its end, bracing the top beam laterally.

    The top beam is the trolley's runway: ``n_top`` equal elements along +x from
    (0, height, 0) to (span, height, 0), local y vertical (``vecxz = z``). Multiplying
    ``n_top`` by k (1x, 4x, 16x) refines only the runway, for convergence studies; the
    measurement node c_p at x = span/2 and the plan-brace joints stay nodes as long as
    they fall on the element grid.

    Parameters
    ----------
    name : str
        Model name.
    span : float
        Top-beam length L_B [m].
    height : float
        Height of the top beam H_F above the rail [m].
    material : Material
        Material of all members.
    leg, top : Section
        Leg and top-beam sections (top beam: local y vertical, so ``Iz`` is vertical
        bending and ``Iy`` lateral bending).
    end_beam, brace, plan_brace : Section, optional
        Sections of the end beams (default ``top``), of the horizontal leg braces
        (default ``leg``) and of the plan braces (none if omitted). End beams have
        local y vertical (``Iz`` bends them vertically).
    leg_base_z, leg_top_z : float
        Lateral distance between the two legs of an end frame at the feet and at the
        heads [m].
    leg_base_x : float
        Outward splay of the feet along x [m] (0 = legs in the planes x = 0, x = span).
    leg_base_y : float
        Height of the leg clamps above the rail [m]: the top of the sill beams (lower
        end carriages) and bogies, taken as rigid, on which the legs stand. 0 clamps the
        legs at the rail, 0 <= leg_base_y < height.
    brace_heights : sequence of float
        Heights [m] of horizontal braces between the two legs of each end frame,
        leg_base_y < h < height.
    plan_brace_x : float
        Distance along the top beam from each of its ends to the joint of the plan
        braces [m]; must be a multiple of span / n_top. Used only with ``plan_brace``.
    n_top, n_leg, n_end, n_brace, n_plan : int
        Elements per member: top beam, each leg (split at brace joints in proportion),
        each end-beam half, each leg brace, each plan brace. ``n_top`` must be even.
    leg_vecxz : sequence of 3 float
        Orientation vector of the legs. The default (global z) puts the legs' local y
        along x, so the leg section's ``Iz`` bends the legs along x (sway along the top
        beam) and ``Iy`` along z.
    top_mass_per_length : float
        Non-structural mass on the top beam (rails, walkway, drives) lumped at its
        nodes [kg/m].
    supports : str
        Support kind at the feet.

    Returns
    -------
    Frame
        Node labels: ``cp`` (top-beam centre), ``top_0`` and ``top_L`` (top-beam ends),
        ``foot_<end>_<side>`` and ``head_<end>_<side>`` with end ``0`` / ``L`` and side
        ``m`` / ``p`` (z < 0 / z > 0; an A-frame apex is the top-beam end); other nodes
        ``n<index>``. Element groups: top_beam, leg, end_beam, brace, plan_brace.
    """
    if end_beam is None:
        end_beam = top
    if brace is None:
        brace = leg
    heights = _check_gantry(height, n_top, leg_base_z, leg_top_z, leg_base_x, leg_base_y, brace_heights,
                            top_mass_per_length, plan_brace_x)
    dx = span / int(n_top)
    k_plan = None if plan_brace is None else _plan_brace_joint(span, dx, leg_top_z, plan_brace_x)
    fb = FrameBuilder()
    feet = []
    # the runway first, so its elements are 0..n_top-1 and its node labels are stable
    tb = fb.member((0.0, height, 0.0), (span, height, 0.0), n_top, material, top, (0.0, 0.0, 1.0), "top_beam")
    fb.labels[fb.el[tb[0]][0]] = "top_0"
    fb.labels[fb.el[tb[-1]][1]] = "top_L"
    span_h = height - leg_base_y
    for xe, out, tag in ((0.0, -1.0, "0"), (span, 1.0, "L")):
        legs = _add_legs(fb, xe, out, tag, height=height, leg_base_x=leg_base_x, leg_base_y=leg_base_y,
                         leg_base_z=leg_base_z, leg_top_z=leg_top_z, heights=heights, n_leg=n_leg,
                         material=material, leg=leg, leg_vecxz=leg_vecxz)
        feet += [fi for fi, _, _ in legs]
        heads = [head for _, _, head in legs]
        if leg_top_z > 0:
            mid = (xe, height, 0.0)
            fb.member(heads[0], mid, n_end, material, end_beam, (1.0, 0.0, 0.0), "end_beam")
            fb.member(mid, heads[1], n_end, material, end_beam, (1.0, 0.0, 0.0), "end_beam")
        for h in heights:
            pts = [f + (hd - f) * ((h - leg_base_y) / span_h) for _, f, hd in legs]
            fb.member(pts[0], pts[1], n_brace, material, brace, (1.0, 0.0, 0.0), "brace")
        if k_plan is not None:
            xj = k_plan * dx if out < 0 else span - k_plan * dx
            joint = (xj, height, 0.0)
            for head in heads:
                fb.member(head, joint, n_plan, material, plan_brace, (0.0, 1.0, 0.0), "plan_brace")
    cp = _centre_node(fb, tb, span)
    fb.labels[cp] = "cp"
    pm = _runway_masses(fb, tb, top_mass_per_length) if top_mass_per_length else None
    return fb.build(name, {f: supports for f in feet}, tb, cp, point_masses=pm)


def _check_gantry(height, n_top, leg_base_z, leg_top_z, leg_base_x, leg_base_y, brace_heights,
                  top_mass_per_length, plan_brace_x):
    """Check the dimensions and mesh of a :func:`gantry`; the brace heights in order.

    Parameters
    ----------
    height, n_top, leg_base_z, leg_top_z, leg_base_x, leg_base_y
        As in :func:`gantry` [m].
    brace_heights, top_mass_per_length, plan_brace_x
        As in :func:`gantry` ([m], [kg/m], [m]).

    Returns
    -------
    list of float
        ``brace_heights`` sorted upwards [m].
    """
    if int(n_top) != n_top or n_top < 2 or int(n_top) % 2:
        raise GantryError("the top beam needs an even element count so c_p is a node", field="n_top",
                          value=n_top, expected="an even integer >= 2")
    for fld, v in (("leg_base_z", leg_base_z), ("leg_top_z", leg_top_z), ("leg_base_x", leg_base_x),
                   ("top_mass_per_length", top_mass_per_length), ("plan_brace_x", plan_brace_x)):
        if not np.isfinite(v) or v < 0:
            raise GantryError("must be finite and >= 0", field=fld, value=v, expected=">= 0")
    if not (np.isfinite(leg_base_y) and 0.0 <= leg_base_y < height):
        raise GantryError("leg clamps must lie between the rail and the top beam", field="leg_base_y",
                          value=leg_base_y, expected=f"0 <= leg_base_y < {height} m")
    if leg_top_z == 0 and leg_base_z == 0:
        raise GantryError("the legs of an end frame coincide: spread them at the feet or at the heads",
                          field="leg_base_z", value=0.0, expected="leg_base_z > 0 or leg_top_z > 0")
    heights = sorted(float(h) for h in brace_heights)
    for h in heights:
        if not leg_base_y < h < height:
            raise GantryError("brace height must lie between the feet and the heads",
                              field="brace_heights", value=h, expected=f"{leg_base_y} < h < {height} m")
    return heights


def _plan_brace_joint(span, dx, leg_top_z, plan_brace_x):
    """Index of the top-beam node, counted from an end, where the plan braces meet it.

    Parameters
    ----------
    span : float
        Top-beam length [m].
    dx : float
        Top-beam element length [m].
    leg_top_z, plan_brace_x : float
        As in :func:`gantry` [m].

    Returns
    -------
    int
    """
    if leg_top_z == 0:
        raise GantryError("plan braces need leg heads off the top beam (an A-frame apex is on it)",
                          field="leg_top_z", value=leg_top_z, expected="> 0 m with plan_brace")
    k = plan_brace_x / dx
    if not (0 < plan_brace_x < 0.5 * span) or abs(k - round(k)) > 1e-9 * max(k, 1.0):
        raise GantryError("plan braces must meet the top beam at one of its nodes, between an end and c_p",
                          field="plan_brace_x", value=plan_brace_x,
                          expected=f"a multiple of span/n_top = {dx:g} m in (0, {0.5 * span:g}) m")
    return int(round(k))


def _add_legs(fb, xe, out, tag, *, height, leg_base_x, leg_base_y, leg_base_z, leg_top_z, heights, n_leg,
              material, leg, leg_vecxz):
    """Add the two legs of the end frame at ``x = xe`` of a :func:`gantry` and label their ends.

    Parameters
    ----------
    fb : FrameBuilder
        The frame being built.
    xe : float
        x of the end frame's heads [m].
    out : float
        -1 or +1: the direction along x in which the feet splay outward.
    tag : str
        End name in the node labels (``"0"`` or ``"L"``).
    height, leg_base_x, leg_base_y, leg_base_z, leg_top_z, n_leg, material, leg, leg_vecxz
        As in :func:`gantry`.
    heights : list of float
        Brace heights [m], sorted; each leg is split there so the braces end on leg nodes.

    Returns
    -------
    list of (int, ndarray, ndarray)
        Foot node index, foot and head positions [m] of the ``m`` (z < 0) and ``p`` legs.
    """
    span_h = height - leg_base_y
    legs = []
    for side, st in ((-1.0, "m"), (1.0, "p")):
        foot = np.array((xe + out * 0.5 * leg_base_x, leg_base_y, side * 0.5 * leg_base_z))
        head = np.array((xe, height, side * 0.5 * leg_top_z))
        fr_pts = [0.0] + [(h - leg_base_y) / span_h for h in heights] + [1.0]
        for a, b in zip(fr_pts[:-1], fr_pts[1:]):
            n = max(1, int(round(n_leg * (b - a))))
            fb.member(foot + (head - foot) * a, foot + (head - foot) * b, n, material, leg, leg_vecxz, "leg")
        fi = fb.node(foot)
        fb.labels[fi] = f"foot_{tag}_{st}"
        hi = fb.node(head)
        if leg_top_z > 0:
            fb.labels[hi] = f"head_{tag}_{st}"
        legs.append((fi, foot, head))
    return legs


def _runway_masses(fb, tb, top_mass_per_length):
    """Non-structural top-beam mass lumped half to each end node of its elements.

    Parameters
    ----------
    fb : FrameBuilder
        The frame being built.
    tb : list of int
        Top-beam elements.
    top_mass_per_length : float
        Mass per length [kg/m].

    Returns
    -------
    ndarray
        Point mass at every node of ``fb`` [kg].
    """
    pm = np.zeros(len(fb.xyz))
    for e in tb:
        i, j = fb.el[e]
        le = np.linalg.norm(fb.xyz[j] - fb.xyz[i])
        pm[i] += 0.5 * top_mass_per_length * le
        pm[j] += 0.5 * top_mass_per_length * le
    return pm


def _path(fb, ia, ib):
    """Elements on the straight line from node ia to node ib, in order."""
    pa, pb = fb.xyz[ia], fb.xyz[ib]
    d = pb - pa
    L = np.linalg.norm(d)
    u = d / L
    chain, cur = [], ia
    while cur != ib:
        nxt = None
        for e, (i, j) in enumerate(fb.el):
            if i == cur:
                q = fb.xyz[j]
                if np.linalg.norm(np.cross(q - pa, u)) < 1e-9 * L and (q - pa) @ u > (fb.xyz[cur] - pa) @ u:
                    nxt = (e, j)
                    break
        if nxt is None:
            raise GantryError("no chain of elements (i -> j, along the line) joins the top-beam ends",
                              field="frame.top_beam", value=[fb.labels[ia], fb.labels[ib]],
                              expected="elements from 'from' to 'to' with nodes ordered i -> j")
        chain.append(nxt[0])
        cur = nxt[1]
    return chain


def explicit(name, *, nodes, members, supports, top_beam):
    """A frame given node by node and member by member (``builder = "explicit"``).

    Parameters
    ----------
    name : str
        Model name.
    nodes : sequence of (str, (float, float, float))
        Node labels and positions [m].
    members : sequence of dict
        Each with ``ends`` (two node labels), ``n`` (elements along the member),
        ``material``, ``section``, ``vecxz`` (a vector in the local x-z plane) and ``group``.
    supports : sequence of (str, kind)
        Restrained node labels and their kind (a name or six 0/1 flags, ux..rz).
    top_beam : (str, str, str or None)
        The runway's end labels and the measurement node c_p (default: the node nearest
        the runway's midpoint).

    Returns
    -------
    Frame
    """
    index = {lab: np.asarray(xyz, float) for lab, xyz in nodes}
    fb = FrameBuilder()
    for lab, xyz in nodes:
        fb.node(xyz, label=lab)
    for m in members:
        a, b = m["ends"]
        fb.member(index[a], index[b], m["n"], m["material"], m["section"], m["vecxz"], m["group"])
    restraints = {fb.node(index[lab]): kind for lab, kind in supports}
    a, b, cp_lab = top_beam
    top = _path(fb, fb.node(index[a]), fb.node(index[b]))
    if cp_lab is not None:
        cp = fb.node(index[cp_lab])
    else:
        cp = _centre_node(fb, top, float(np.linalg.norm(index[b] - index[a])))
    return fb.build(name, restraints, top, cp)


_BUILDERS = {"beam": "beam", "portal": "portal", "gantry": "gantry", "explicit": "explicit"}


def build_frame(spec: FrameSpec) -> Frame:
    """Build the frame a :class:`~gantryctl.params.FrameSpec` describes.

    Parameters
    ----------
    spec : FrameSpec
        As read from a model file by :mod:`gantryctl.io`.

    Returns
    -------
    Frame
        With the spec's point masses [kg] and nodal loads [N, N m] added at their nodes.

    Raises
    ------
    GantryError
        For an unknown builder, or a point mass or load on a node label the frame lacks.
    """
    if spec.builder not in _BUILDERS:
        raise GantryError("unknown frame builder", field="frame.builder", value=spec.builder,
                          expected="beam, portal, gantry or explicit")
    kw = spec.kwargs()
    if spec.builder == "beam":
        frame = beam(spec.name, kw.pop("length"), kw.pop("n_elements"), kw.pop("material"), kw.pop("section"),
                     **kw)
    elif spec.builder == "portal":
        frame = portal(spec.name, kw.pop("span"), kw.pop("height"), kw.pop("n_top"), kw.pop("n_leg"),
                       kw.pop("material"), kw.pop("leg"), kw.pop("top"), **kw)
    else:
        frame = globals()[_BUILDERS[spec.builder]](spec.name, **kw)
    if not spec.point_masses and not spec.loads:
        return frame
    masses = frame.point_masses.copy()
    loads = frame.nodal_loads.copy()
    for lab, m in spec.point_masses:
        masses[_label_index(frame, lab, "frame.point_masses")] += m
    for lab, v in spec.loads:
        loads[_label_index(frame, lab, "frame.loads")] += np.asarray(v, float)
    return frame.replace(point_masses=masses, nodal_loads=loads)


def _label_index(frame, lab, path):
    if str(lab) not in frame.node_labels:
        raise GantryError("unknown node", field=f"{path}.{lab}", value=lab,
                          expected="a node label of the frame, e.g. " + ", ".join(frame.node_labels[:5]))
    return frame.node_labels.index(str(lab))
