"""Parametric frame builders: simply supported beam, planar portal, 3D gantry frame.

Each returns a validated :class:`~gantryctl.params.Frame`. Geometry follows the thesis
axes (x along the top beam, y up, z lateral); the top beam always runs along +x from
x = 0 and its elements are listed in ``Frame.top_beam``.
"""

from __future__ import annotations

import numpy as np

from ..errors import GantryError
from ..params import SUPPORT_KINDS, Frame, Material, Section

__all__ = ["beam", "portal", "gantry", "FrameBuilder"]


class FrameBuilder:
    """Incremental node/element collector that merges coincident nodes.

    Used by the builders; handy for explicit frames written in code as well.
    """

    def __init__(self, tol=1e-9):
        self.tol = tol
        self.xyz = []
        self.labels = []
        self.el = []
        self.mat = []
        self.sec = []
        self.vec = []
        self.groups = []

    def node(self, xyz, label=None):
        """Index of the node at ``xyz`` [m], created if new."""
        p = np.asarray(xyz, dtype=float)
        for i, q in enumerate(self.xyz):
            if np.linalg.norm(p - q) <= self.tol:
                if label is not None and self.labels[i].startswith("_"):
                    self.labels[i] = str(label)
                return i
        self.xyz.append(p)
        self.labels.append(str(label) if label is not None else f"_{len(self.xyz)}")
        return len(self.xyz) - 1

    def member(self, a, b, n, material, section, vecxz, group):
        """Add a straight member from point ``a`` to ``b`` [m] split into ``n`` elements.

        Returns the element indices in order from ``a`` to ``b``.
        """
        if int(n) != n or n < 1:
            raise GantryError("element count must be a positive integer", field=f"{group}.n_elements",
                              value=n, expected=">= 1")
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


def support_mask(kind, field="supports"):
    """Restraint mask over (ux, uy, uz, rx, ry, rz) from a kind name or a 6-list of 0/1."""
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
           leg_base_z=0.0, leg_top_z=0.0, leg_base_x=0.0, brace_heights=(),
           n_top=12, n_leg=6, n_end=2, n_brace=2, leg_vecxz=(0.0, 0.0, 1.0),
           top_mass_per_length=0.0, supports="fixed"):
    """A 3D gantry framework: one top beam on two end frames of two legs each.

    Each end frame stands in the y-z plane at x = 0 and x = span. Its two legs run from
    feet at (x_end -/+ leg_base_x/2 outward, 0, +/- leg_base_z/2) to heads at
    (x_end, height, +/- leg_top_z/2). With ``leg_top_z = 0`` the legs meet at the
    top-beam end (an A-frame); otherwise an end beam joins the leg heads and carries
    the top beam at its middle. Optional braces join the two legs at given heights.

    Parameters
    ----------
    span : float
        Top-beam length L_B [m].
    height : float
        Height of the top beam H_F [m].
    material : Material
        Material of all members.
    leg, top : Section
        Leg and top-beam sections (top beam: local y vertical, so ``Iz`` is vertical
        bending and ``Iy`` lateral bending).
    end_beam, brace : Section, optional
        Sections of the end beams and braces; default to ``top`` and ``leg``.
    leg_base_z, leg_top_z : float
        Lateral distance between the two legs of an end frame at the feet and at the
        heads [m].
    leg_base_x : float
        Outward splay of the feet along x [m] (0 = plumb legs in the x-y plane).
    brace_heights : sequence of float
        Heights [m] of horizontal braces between the two legs of each end frame.
    n_top, n_leg, n_end, n_brace : int
        Elements per member (top beam, each leg, each end-beam half, each brace).
    leg_vecxz : sequence of 3 float
        Orientation vector of the legs (chooses which leg inertia bends along x).
    top_mass_per_length : float
        Non-structural mass on the top beam (rails, walkway, drives) lumped at its
        nodes [kg/m].
    supports : str
        Support kind at the feet.
    """
    if end_beam is None:
        end_beam = top
    if brace is None:
        brace = leg
    fb = FrameBuilder()
    feet = []
    for xe, out in ((0.0, -1.0), (span, 1.0)):
        heads = []
        legs = []
        for side in (-1.0, 1.0):
            foot = (xe + out * 0.5 * leg_base_x, 0.0, side * 0.5 * leg_base_z)
            head = (xe, height, side * 0.5 * leg_top_z)
            legs.append((np.array(foot), np.array(head)))
            fb.member(foot, head, n_leg, material, leg, leg_vecxz, "leg")
            feet.append(fb.node(foot))
            heads.append(head)
        if leg_top_z > 0:
            mid = (xe, height, 0.0)
            fb.member(heads[0], mid, n_end, material, end_beam, (1.0, 0.0, 0.0), "end_beam")
            fb.member(mid, heads[1], n_end, material, end_beam, (1.0, 0.0, 0.0), "end_beam")
        for h in brace_heights:
            if not 0.0 < h < height:
                raise GantryError("brace height must lie between the feet and the heads",
                                  field="brace_heights", value=h, expected=f"0 < h < {height} m")
            pts = [f + (hd - f) * (h / height) for f, hd in legs]
            fb.member(pts[0], pts[1], n_brace, material, brace, (1.0, 0.0, 0.0), "brace")
    tb = fb.member((0.0, height, 0.0), (span, height, 0.0), n_top, material, top, (0.0, 0.0, 1.0), "top_beam")
    cp = _centre_node(fb, tb, span)
    fb.labels[cp] = "cp"
    pm = None
    if top_mass_per_length:
        if top_mass_per_length < 0:
            raise GantryError("non-structural mass must be >= 0", field="top_mass_per_length",
                              value=top_mass_per_length, expected=">= 0 kg/m")
        pm = np.zeros(len(fb.xyz))
        for e in tb:
            i, j = fb.el[e]
            le = np.linalg.norm(fb.xyz[j] - fb.xyz[i])
            pm[i] += 0.5 * top_mass_per_length * le
            pm[j] += 0.5 * top_mass_per_length * le
    return fb.build(name, {f: supports for f in feet}, tb, cp, point_masses=pm)
