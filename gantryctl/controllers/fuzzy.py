"""Mamdani fuzzy controllers of the thesis (Sec. 2.5.2, Eqs. 24-39; Sec. 6.2.2.1, Eqs. 68-69).

Two PD-type fuzzy logic controllers and their sum, as in the thesis' Fig. 6.3:

* position: ``e = r - x_T`` [m] and ``de = d e/dt = -x_T_dot`` [m/s] (Eqs. 68-69, constant
  target ``r``), rule base Table 6.2;
* anti-sway: ``e_theta = theta`` [rad] and ``de_theta = theta_dot`` [rad/s], rule base
  Table 6.3 (one printed row, completed to 5 x 5 here);
* each input is scaled onto the normalised universe ``[-1, 1]`` by its gain (``G1`` for the
  error, ``G2`` for the rate), clipped there, and the defuzzified normalised output is
  scaled by ``G3``; the thesis uses ``G = {0.9, 0.07, 300}`` (:data:`THESIS_GAINS`);
* the drive command is ``u = u_x + u_theta`` (optionally saturated), a force ``f_x`` [N] by
  default or an acceleration ``a_x`` [m/s^2] with its own output gain.

Every choice the printed thesis leaves open (membership breakpoints, the completion of
Table 6.3, the operators, the defuzzification) is a field of :class:`FuzzyDesign`; see
``docs/control_fuzzy.md`` for thesis text vs choice vs reason.

Speed: scikit-fuzzy's ``ControlSystemSimulation.compute()`` loops over rules and terms in
Python (tens of ms per call). :class:`MamdaniPD` reproduces the same inference vectorised
over many inputs (:meth:`MamdaniPD.infer`, equal to ``compute()`` to round-off: the same
discretised output universe, the same cut-crossing points it adds, the same piecewise-linear
centroid) and tabulates it once on a dense grid; a controller call is a clipped bilinear
lookup in plain Python floats (a few microseconds), whose error is bounded by
:attr:`MamdaniPD.table_error_bound`.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import GantryError, check_positive
from .base import INPUT_NAMES

__all__ = [
    "SET_NAMES", "THESIS_BREAKPOINTS", "THESIS_POSITION_RULES", "CORRECTED_POSITION_RULES",
    "THESIS_ANTISWAY_RULES", "CORRECTED_ANTISWAY_RULES", "AND_METHODS", "IMPLICATIONS",
    "AGGREGATIONS", "DEFUZZ_METHODS", "FuzzyInputClipped", "FuzzyPartition", "FuzzyDesign",
    "FuzzyGains", "THESIS_GAINS", "FiredRule", "MamdaniPD", "position_design", "antisway_design",
    "FuzzyPositionController", "FuzzyAntiSwayController", "FuzzyCraneController",
]

#: Linguistic terms of every variable, from negative to positive (the thesis' Z is ZE here).
SET_NAMES = ("NB", "NS", "ZE", "PS", "PB")

#: Breakpoints ``(a, b, c, d)`` of Eq. 25 for NB..PB on ``[-1, 1]``: shoulder trapezoids at
#: the ends, triangles inside, peaks at -1..-0.6, -0.3, 0, 0.3, 0.6..1, neighbours crossing at
#: 0.5 (a Ruspini partition: the memberships of every point add up to 1). Figs. 6.4-6.5 are
#: not in the text; this is our reconstruction.
THESIS_BREAKPOINTS = (
    (-1.0, -1.0, -0.6, -0.3),
    (-0.6, -0.3, -0.3, 0.0),
    (-0.3, 0.0, 0.0, 0.3),
    (0.0, 0.3, 0.3, 0.6),
    (0.3, 0.6, 1.0, 1.0),
)

#: Table 6.2 as printed (rows: error NB..PB, columns: error rate NB..PB). Rows NB and PB are
#: not mirror images: row PB brakes (NB) for a negative rate, row NB never does.
THESIS_POSITION_RULES = (
    ("NB", "NB", "NB", "NB", "NB"),
    ("NB", "NS", "NS", "PS", "PB"),
    ("NB", "NS", "ZE", "PS", "PB"),
    ("NB", "NS", "PS", "PS", "PB"),
    ("NB", "NB", "PB", "PB", "PB"),
)

#: Table 6.2 made antisymmetric (``T[i][j] = -T[4-i][4-j]``): row NB is the mirror of the
#: printed row PB, so a large error of either sign with the trolley closing in fast brakes.
CORRECTED_POSITION_RULES = (
    ("NB", "NB", "NB", "PB", "PB"),
    ("NB", "NS", "NS", "PS", "PB"),
    ("NB", "NS", "ZE", "PS", "PB"),
    ("NB", "NS", "PS", "PS", "PB"),
    ("NB", "NB", "PB", "PB", "PB"),
)

#: Table 6.3 as printed has one row (theta is Z); it is repeated for every angle set, so the
#: output follows the swing rate and the angle only gates it. Antisymmetric as it stands.
THESIS_ANTISWAY_RULES = tuple(("NB", "NS", "ZE", "PS", "PB") for _ in range(5))

#: A complete antisymmetric anti-sway table using the angle as well (the thesis defines
#: membership functions for e_theta, Fig. 6.5a): output level = clip(i + j) of the two
#: input levels (the classical diagonal PD table).
CORRECTED_ANTISWAY_RULES = tuple(
    tuple(SET_NAMES[min(max(i + j - 2, 0), 4)] for j in range(5)) for i in range(5)
)

#: T-norms of Eq. 27 for the rules' AND (the Lukasiewicz norm is left out: with a Ruspini
#: partition it fires no rule at the crossover points, a gap).
AND_METHODS = ("min", "product")
#: Implication of Eq. 35: clip the consequent set (``min``) or scale it (``product``).
IMPLICATIONS = ("min", "product")
#: How activations of rules sharing a consequent set combine (Eq. 29, with the bounded sum
#: read as ``min(1, x + y)``; ``sum`` is the unbounded sum of Sec. 2.5.2 / Eq. 39).
AGGREGATIONS = ("max", "probor", "bounded_sum", "sum")
#: ``centroid``: centre of area of the aggregated set on the discretised output universe
#: (scikit-fuzzy); ``weighted_peaks``: Eq. 39, the activation-weighted mean of the peaks.
DEFUZZ_METHODS = ("centroid", "weighted_peaks")

_IN_NAMES = ("error", "rate")


class FuzzyInputClipped(UserWarning):
    """An input of a fuzzy controller was outside its universe and was clipped to it."""


def _as_breakpoints(value, fld):
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GantryError("breakpoints must be numbers", field=fld, value=value,
                          expected="5 rows (a, b, c, d)") from None
    if arr.shape != (len(SET_NAMES), 4):
        raise GantryError("wrong shape of breakpoints", field=fld, value=arr.shape,
                          expected=f"({len(SET_NAMES)}, 4): one (a, b, c, d) per set NB..PB")
    if not np.all(np.isfinite(arr)):
        raise GantryError("breakpoints must be finite", field=fld, value=value, expected="finite numbers")
    return arr


@dataclass(frozen=True)
class FuzzyPartition:
    """Five fuzzy sets NB, NS, ZE, PS, PB on the normalised universe ``[-1, 1]`` (Eq. 25).

    Each set is the trapezoid ``(a, b, c, d)`` of Eq. 25 (a triangle when ``b == c``; a
    shoulder when ``a == b`` or ``c == d``, which then has membership 1 at that end).

    Parameters
    ----------
    breakpoints : tuple of 5 tuples of 4 floats, optional
        ``(a, b, c, d)`` per set, ``-1 <= a <= b <= c <= d <= 1`` and ``a < d``
        (dimensionless, normalised). Default :data:`THESIS_BREAKPOINTS`.

    Raises
    ------
    GantryError
        Wrong shape, unordered or out-of-universe breakpoints.
    """

    breakpoints: tuple = THESIS_BREAKPOINTS

    def __post_init__(self):
        arr = _as_breakpoints(self.breakpoints, "breakpoints")
        for k, (a, b, c, d) in enumerate(arr):
            fld = f"breakpoints[{SET_NAMES[k]}]"
            if not (a <= b <= c <= d) or not a < d:
                raise GantryError("breakpoints out of order", field=fld, value=(a, b, c, d),
                                  expected="a <= b <= c <= d and a < d")
            if a < -1.0 or d > 1.0:
                raise GantryError("set leaves the universe", field=fld, value=(a, b, c, d),
                                  expected="-1 <= a and d <= 1")
        object.__setattr__(self, "breakpoints", tuple(tuple(float(v) for v in row) for row in arr))

    @property
    def array(self):
        """Breakpoints as a (5, 4) float array."""
        return np.array(self.breakpoints)

    def membership(self, x):
        """Memberships of ``x`` in NB..PB (Eq. 25).

        Parameters
        ----------
        x : array_like
            Normalised values (any shape).

        Returns
        -------
        numpy.ndarray
            Shape ``x.shape + (5,)``, values in ``[0, 1]``.
        """
        x = np.asarray(x, dtype=float)[..., None]
        bp = self.array
        a, b, c, d = bp.T
        with np.errstate(divide="ignore"):
            ia = np.where(b > a, 1.0 / np.where(b > a, b - a, 1.0), 0.0)
            idd = np.where(d > c, 1.0 / np.where(d > c, d - c, 1.0), 0.0)
        rise = np.where(x >= b, 1.0, (x - a) * ia)
        fall = np.where(x <= c, 1.0, (d - x) * idd)
        return np.clip(np.minimum(rise, fall), 0.0, 1.0)

    def peaks(self):
        """Centre of each set's plateau ``(b + c) / 2``, the peak points of Eq. 39.

        Returns
        -------
        numpy.ndarray
            Shape (5,).
        """
        bp = self.array
        return 0.5 * (bp[:, 1] + bp[:, 2])

    def gaps(self):
        """Parts of ``[-1, 1]`` where no set has a positive membership.

        Exact for piecewise-linear sets: the largest membership is checked at every
        breakpoint and at the middle of every interval between consecutive breakpoints
        (a linear function positive at the middle of an interval and non-negative at its
        ends is positive inside it).

        Returns
        -------
        list of tuple
            ``(lo, hi)`` intervals (``lo == hi`` for an isolated point), empty when covered.
        """
        pts = np.unique(np.concatenate([self.array.ravel(), [-1.0, 1.0]]))
        mids = 0.5 * (pts[:-1] + pts[1:])
        cover_p = self.membership(pts).max(-1) > 0.0
        cover_m = self.membership(mids).max(-1) > 0.0
        out = []
        for k, p in enumerate(pts):
            if not cover_p[k]:
                out.append((float(p), float(p)))
        for k in range(mids.size):
            if not cover_m[k]:
                out.append((float(pts[k]), float(pts[k + 1])))
        merged = []
        for lo, hi in sorted(out):
            if merged and lo <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(hi, merged[-1][1]))
            else:
                merged.append((lo, hi))
        return merged


def _rule_table(rules, fld):
    try:
        rows = tuple(tuple(str(n).strip().upper() for n in row) for row in rules)
    except TypeError:
        raise GantryError("rules must be a 5 x 5 table of set names", field=fld, value=rules,
                          expected="5 rows of 5 names from NB, NS, ZE, PS, PB") from None
    if len(rows) != 5 or any(len(r) != 5 for r in rows):
        raise GantryError("rules must be a 5 x 5 table", field=fld,
                          value=[len(r) for r in rows], expected="5 rows of 5 set names")
    aliases = {"Z": "ZE", "ZO": "ZE"}
    rows = tuple(tuple(aliases.get(n, n) for n in r) for r in rows)
    for i, r in enumerate(rows):
        for j, n in enumerate(r):
            if n not in SET_NAMES:
                raise GantryError("unknown output set", field=f"{fld}[{SET_NAMES[i]}][{SET_NAMES[j]}]",
                                  value=n, expected=", ".join(SET_NAMES))
    return rows


@dataclass(frozen=True)
class FuzzyDesign:
    """Everything that defines one two-input Mamdani controller, each choice explicit.

    Parameters
    ----------
    rules : tuple of 5 tuples of 5 str
        The decision matrix: ``rules[i][j]`` is the output set when the error is set ``i``
        and the rate set ``j`` (both in NB, NS, ZE, PS, PB order; ``"Z"`` is read as ZE).
    error_sets : FuzzyPartition, optional
        Sets of the normalised error.
    rate_sets : FuzzyPartition, optional
        Sets of the normalised error rate.
    output_sets : FuzzyPartition, optional
        Sets of the normalised output.
    and_method : {"min", "product"}, optional
        T-norm of the antecedent AND (Eq. 27a or 27b).
    implication : {"min", "product"}, optional
        Clip (Eq. 35 with min, Mamdani) or scale the consequent set by the activation.
    aggregation : {"max", "probor", "bounded_sum", "sum"}, optional
        How activations of rules with the same consequent set combine (Eq. 29a, 29b, 29c
        read as ``min(1, x + y)``, or the unbounded sum); sets with different
        consequents are then combined by max, as scikit-fuzzy does.
    defuzz : {"centroid", "weighted_peaks"}, optional
        Centre of area of the aggregated output set, or Eq. 39 (activation-weighted mean
        of the set peaks :meth:`FuzzyPartition.peaks`; ``implication`` does not enter).
    universe_points : int, optional
        Points of the discretised output universe (uniform on ``[-1, 1]``, joined with
        every breakpoint), >= 21. scikit-fuzzy uses the same universe.

    Raises
    ------
    GantryError
        Unknown option or set name, wrong table shape, or an input universe with a gap
        (some input value would fire no rule; the message gives the interval).
    """

    rules: tuple
    error_sets: FuzzyPartition = field(default_factory=FuzzyPartition)
    rate_sets: FuzzyPartition = field(default_factory=FuzzyPartition)
    output_sets: FuzzyPartition = field(default_factory=FuzzyPartition)
    and_method: str = "min"
    implication: str = "min"
    aggregation: str = "max"
    defuzz: str = "centroid"
    universe_points: int = 201

    def __post_init__(self):
        object.__setattr__(self, "rules", _rule_table(self.rules, "rules"))
        for name, allowed in (("and_method", AND_METHODS), ("implication", IMPLICATIONS),
                              ("aggregation", AGGREGATIONS), ("defuzz", DEFUZZ_METHODS)):
            if getattr(self, name) not in allowed:
                raise GantryError("unknown option", field=name, value=getattr(self, name),
                                  expected=" | ".join(allowed))
        for name in ("error_sets", "rate_sets", "output_sets"):
            if not isinstance(getattr(self, name), FuzzyPartition):
                raise GantryError("must be a FuzzyPartition", field=name,
                                  value=type(getattr(self, name)).__name__, expected="FuzzyPartition")
        n = self.universe_points
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 21:
            raise GantryError("output universe too coarse", field="universe_points", value=n,
                              expected="an integer >= 21")
        for name in ("error_sets", "rate_sets"):
            gaps = getattr(self, name).gaps()
            if gaps:
                where = ", ".join(f"x = {lo:g}" if lo == hi else f"{lo:g} < x < {hi:g}" for lo, hi in gaps)
                raise GantryError(f"no set covers {where}: an input there fires no rule", field=name,
                                  value=getattr(self, name).breakpoints,
                                  expected="sets whose supports cover [-1, 1]")

    @property
    def rule_index(self):
        """The rule table as a (5, 5) int array of output set indices (0 = NB ... 4 = PB)."""
        return np.array([[SET_NAMES.index(n) for n in row] for row in self.rules])

    def is_antisymmetric(self):
        """Whether ``u(-e, -de) = -u(e, de)`` holds by construction.

        True when the table satisfies ``T[i][j] = -T[4-i][4-j]`` and every partition is
        mirror-symmetric about 0.

        Returns
        -------
        bool
        """
        r = self.rule_index
        table_ok = bool(np.all(r == 4 - r[::-1, ::-1]))
        parts_ok = all(np.allclose(p.array, -p.array[::-1, ::-1], atol=1e-12)
                       for p in (self.error_sets, self.rate_sets, self.output_sets))
        return table_ok and parts_ok

    def replace(self, **changes):
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            Field names and new values.

        Returns
        -------
        FuzzyDesign
        """
        import dataclasses

        return dataclasses.replace(self, **changes)


def position_design(rules="corrected", **options):
    """The position controller's design (Table 6.2).

    Parameters
    ----------
    rules : {"corrected", "thesis"} or table, optional
        ``"corrected"``: :data:`CORRECTED_POSITION_RULES` (antisymmetric); ``"thesis"``:
        :data:`THESIS_POSITION_RULES` as printed; or an explicit 5 x 5 table.
    **options
        Other :class:`FuzzyDesign` fields.

    Returns
    -------
    FuzzyDesign
    """
    return FuzzyDesign(_pick(rules, THESIS_POSITION_RULES, CORRECTED_POSITION_RULES), **options)


def antisway_design(rules="corrected", **options):
    """The anti-sway controller's design (Table 6.3).

    Parameters
    ----------
    rules : {"corrected", "thesis"} or table, optional
        ``"corrected"``: :data:`CORRECTED_ANTISWAY_RULES` (uses angle and rate);
        ``"thesis"``: :data:`THESIS_ANTISWAY_RULES` (the printed row for every angle
        set); or an explicit 5 x 5 table.
    **options
        Other :class:`FuzzyDesign` fields.

    Returns
    -------
    FuzzyDesign
    """
    return FuzzyDesign(_pick(rules, THESIS_ANTISWAY_RULES, CORRECTED_ANTISWAY_RULES), **options)


def _pick(rules, thesis, corrected):
    if isinstance(rules, str):
        if rules == "thesis":
            return thesis
        if rules == "corrected":
            return corrected
        raise GantryError("unknown rule base", field="rules", value=rules,
                          expected='"thesis", "corrected" or a 5 x 5 table')
    return rules


@dataclass(frozen=True)
class FiredRule:
    """One rule's activation (firing strength) for a given input.

    Parameters
    ----------
    error_set : str
        The error's set of the antecedent.
    rate_set : str
        The rate's set of the antecedent.
    output_set : str
        The consequent set.
    strength : float
        Activation in ``(0, 1]``.
    """

    error_set: str
    rate_set: str
    output_set: str
    strength: float

    @property
    def name(self):
        """The rule as text, ``"IF e is PS AND de is ZE THEN u is PS"``."""
        return f"IF e is {self.error_set} AND de is {self.rate_set} THEN u is {self.output_set}"

    def __str__(self):
        return f"{self.name}  ({self.strength:.3f})"


_CHUNK_ELEMENTS = 2_000_000


class MamdaniPD:
    """Two-input Mamdani inference of a :class:`FuzzyDesign`, vectorised and tabulated.

    Parameters
    ----------
    design : FuzzyDesign
        Rule base, sets and operators.
    table_points : int, optional
        Nodes per input of the lookup table on ``[-1, 1]`` (odd, >= 21), so 0 and, for
        the default breakpoints, every breakpoint is a node. The table is built on the
        first :meth:`lookup` (vectorised, about a second at 201).

    Raises
    ------
    GantryError
        ``design`` is not a FuzzyDesign, or ``table_points`` is not an odd int >= 21.
    """

    def __init__(self, design, table_points=201):
        if not isinstance(design, FuzzyDesign):
            raise GantryError("must be a FuzzyDesign", field="design", value=type(design).__name__,
                              expected="FuzzyDesign")
        n = table_points
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 21 or n % 2 == 0:
            raise GantryError("bad lookup table size", field="table_points", value=n,
                              expected="an odd integer >= 21")
        self.design = design
        self.table_points = int(n)
        d = design
        self._me = d.error_sets
        self._md = d.rate_sets
        out = d.output_sets.array
        self._a, self._b, self._c, self._d = (out[:, k].copy() for k in range(4))
        self._peaks = d.output_sets.peaks()
        self._corners = []
        for a, b, c, dd in out:
            pts = [(a, 0.0)] if b > a else []
            pts += [(b, 1.0)] + ([(c, 1.0)] if c > b else []) + ([(dd, 0.0)] if dd > c else [])
            self._corners.append((np.array([p[0] for p in pts]), np.array([p[1] for p in pts])))
        self.universe = np.union1d(np.linspace(-1.0, 1.0, d.universe_points), out.ravel())
        idx = d.rule_index.ravel()
        self._by_output = [np.flatnonzero(idx == k) for k in range(5)]
        self._rows = None
        self._table = None
        self._bound = None

    # ---------------------------------------------------------------- exact inference
    def _strengths(self, e, de):
        me = self._me.membership(e)
        md = self._md.membership(de)
        if self.design.and_method == "min":
            w = np.minimum(me[:, :, None], md[:, None, :])
        else:
            w = me[:, :, None] * md[:, None, :]
        return w.reshape(e.size, 25)

    def _cuts(self, w):
        agg = self.design.aggregation
        cuts = np.zeros((w.shape[0], 5))
        for k, idx in enumerate(self._by_output):
            if idx.size == 0:
                continue
            s = w[:, idx]
            if agg == "max":
                cuts[:, k] = s.max(1)
            elif agg == "probor":
                cuts[:, k] = 1.0 - np.prod(1.0 - s, axis=1)
            elif agg == "bounded_sum":
                cuts[:, k] = np.minimum(1.0, s.sum(1))
            else:
                cuts[:, k] = s.sum(1)
        return cuts

    def _output_mf(self, y):
        # np.interp on each set's corner points: the same piecewise-linear sets as Eq. 25,
        # several times faster than the broadcast formula on large node arrays
        flat = y.ravel()
        out = np.empty(flat.shape + (5,))
        for k, (xp, fp) in enumerate(self._corners):
            out[:, k] = np.interp(flat, xp, fp)
        return out.reshape(y.shape + (5,))

    def _centroid(self, cuts):
        P = cuts.shape[0]
        grid = self.universe
        if self.design.implication == "min":
            # the points scikit-fuzzy adds: where each set's edges reach its cut level
            cc = np.clip(cuts, 0.0, 1.0)
            xr = self._a + cc * (self._b - self._a)
            xf = self._d - cc * (self._d - self._c)
            nodes = np.concatenate([np.broadcast_to(grid, (P, grid.size)), xr, xf], axis=1)
            nodes.sort(axis=1)
            F = np.zeros(nodes.shape)
            tmp = np.empty(nodes.shape)
            for k, (xp, fp) in enumerate(self._corners):
                np.minimum(np.interp(nodes, xp, fp), cuts[:, k:k + 1], out=tmp)
                np.maximum(F, tmp, out=F)
        else:
            nodes = np.broadcast_to(grid, (P, grid.size))
            F = (self._output_mf(grid)[None, :, :] * cuts[:, None, :]).max(-1)
        x1, x2 = nodes[:, :-1], nodes[:, 1:]
        y1, y2 = F[:, :-1], F[:, 1:]
        dx = x2 - x1
        area = 0.5 * np.sum(dx * (y1 + y2), axis=1)
        moment = np.sum(dx * (x1 * (2.0 * y1 + y2) + x2 * (y1 + 2.0 * y2)), axis=1) / 6.0
        return moment / np.fmax(area, np.finfo(float).eps)

    def infer(self, e, de):
        """Crisp normalised output for normalised inputs (exact, vectorised).

        Equals scikit-fuzzy's ``ControlSystemSimulation.compute()`` on the system of
        :meth:`to_skfuzzy` to round-off (``centroid``; for ``implication="product"``,
        which scikit-fuzzy lacks, the scaled sets are integrated on the same universe).

        Parameters
        ----------
        e : array_like
            Normalised error (``G1`` times the error), clipped to ``[-1, 1]``.
        de : array_like
            Normalised error rate (``G2`` times the rate), clipped to ``[-1, 1]``;
            broadcast against ``e``.

        Returns
        -------
        numpy.ndarray
            Normalised output, the broadcast shape of the inputs.
        """
        e, de = np.broadcast_arrays(np.asarray(e, dtype=float), np.asarray(de, dtype=float))
        shape = e.shape
        e = np.clip(e.ravel(), -1.0, 1.0)
        de = np.clip(de.ravel(), -1.0, 1.0)
        out = np.empty(e.size)
        per = max(1, _CHUNK_ELEMENTS // ((self.universe.size + 10) * 5))
        for s in range(0, e.size, per):
            sl = slice(s, s + per)
            cuts = self._cuts(self._strengths(e[sl], de[sl]))
            if self.design.defuzz == "weighted_peaks":
                out[sl] = cuts @ self._peaks / np.fmax(cuts.sum(1), np.finfo(float).eps)
            else:
                out[sl] = self._centroid(cuts)
        return out.reshape(shape)

    def fired_rules(self, e, de):
        """The rules that fire for one normalised input pair, strongest first.

        Parameters
        ----------
        e : float
            Normalised error (clipped to ``[-1, 1]``).
        de : float
            Normalised error rate (clipped to ``[-1, 1]``).

        Returns
        -------
        list of FiredRule
            Rules with a positive activation.
        """
        e = float(np.clip(e, -1.0, 1.0))
        de = float(np.clip(de, -1.0, 1.0))
        w = self._strengths(np.array([e]), np.array([de]))[0].reshape(5, 5)
        fired = [FiredRule(SET_NAMES[i], SET_NAMES[j], self.design.rules[i][j], float(w[i, j]))
                 for i in range(5) for j in range(5) if w[i, j] > 0.0]
        return sorted(fired, key=lambda r: -r.strength)

    # ---------------------------------------------------------------- lookup table
    def _build_table(self):
        cached = _load_table(self)
        if cached is not None:
            self._set_table(*cached)
            return
        tab, use_main, centre_error = self._compute_table()
        self._set_table(tab, use_main, centre_error)
        _save_table(self, tab, use_main, centre_error)

    def _compute_table(self):
        """The table, the diagonal of each cell and the largest error at the cell centres."""
        n = self.table_points
        g = np.linspace(-1.0, 1.0, n)
        E, D = np.meshgrid(g, g, indexing="ij")
        tab = self.infer(E, D)
        c = 0.5 * (g[:-1] + g[1:])
        Ec, Dc = np.meshgrid(c, c, indexing="ij")
        centre = self.infer(Ec, Dc)
        # each cell is split into two triangles along the diagonal that interpolates the
        # exact centre value better: a kink of the surface (where two rule strengths or two
        # memberships are equal) along a cell diagonal is then reproduced exactly
        main = 0.5 * (tab[:-1, :-1] + tab[1:, 1:])
        anti = 0.5 * (tab[1:, :-1] + tab[:-1, 1:])
        use_main = np.abs(main - centre) <= np.abs(anti - centre)
        err_centre = np.where(use_main, np.abs(main - centre), np.abs(anti - centre))
        return tab, use_main, float(err_centre.max())

    def _set_table(self, tab, use_main, centre_error):
        """Install a table (computed or read from the cache) and its error bounds."""
        g = np.linspace(-1.0, 1.0, self.table_points)
        h = g[1] - g[0]  # as the table was built (not 2 / (n - 1): one ulp matters to the lookup)
        self._table = tab
        self._use_main = use_main
        self._rows = tab.tolist()
        self._diag = use_main.tolist()
        self._inv_h = 1.0 / h
        self._centre_error = float(centre_error)
        # a Lipschitz bound for the cells whose kink is not on a diagonal: linear
        # interpolation on a triangle is a convex combination of its corner values, each
        # within L_e dx + L_de dy of the true value
        le = np.abs(np.diff(tab, axis=0)).max() / h
        ld = np.abs(np.diff(tab, axis=1)).max() / h
        self._lipschitz = (float(le), float(ld))
        self._bound = max(2.0 * self._centre_error, 1e-12)

    @property
    def table(self):
        """The lookup table: normalised output at the grid ``linspace(-1, 1, table_points)``
        of (error, rate), shape ``(table_points, table_points)``."""
        if self._table is None:
            self._build_table()
        return self._table

    @property
    def table_error_bound(self):
        """A-posteriori error estimate of :meth:`lookup` against :meth:`infer` (normalised).

        Twice the largest error of the triangulated table at the cell centres (where
        piecewise-linear interpolation errs most for a smooth surface, and where a kink
        crossing a cell shows). The tests check it against the exact inference at random
        points. The worst case for an arbitrary Lipschitz surface is
        ``h (L_e + L_de)`` (:attr:`table_lipschitz`), far larger.
        """
        if self._table is None:
            self._build_table()
        return self._bound

    @property
    def table_lipschitz(self):
        """Largest difference quotients ``(L_e, L_de)`` of the table (per normalised unit)."""
        if self._table is None:
            self._build_table()
        return self._lipschitz

    def lookup(self, e, de):
        """Piecewise-linear interpolation in :attr:`table` for one input pair (fast path).

        Each table cell is split into two triangles along the diagonal chosen when the
        table is built; the interpolant is continuous.

        Parameters
        ----------
        e : float
            Normalised error, already within ``[-1, 1]``.
        de : float
            Normalised error rate, already within ``[-1, 1]``.

        Returns
        -------
        float
            Normalised output.
        """
        rows = self._rows
        if rows is None:
            self._build_table()
            rows = self._rows
        last = self.table_points - 2
        fx = (e + 1.0) * self._inv_h
        i = int(fx)
        if i > last:
            i = last
        tx = fx - i
        fy = (de + 1.0) * self._inv_h
        j = int(fy)
        if j > last:
            j = last
        ty = fy - j
        r0 = rows[i]
        r1 = rows[i + 1]
        if self._diag[i][j]:
            f00 = r0[j]
            f11 = r1[j + 1]
            if tx >= ty:
                f10 = r1[j]
                return f00 + tx * (f10 - f00) + ty * (f11 - f10)
            f01 = r0[j + 1]
            return f00 + ty * (f01 - f00) + tx * (f11 - f01)
        f10 = r1[j]
        f01 = r0[j + 1]
        if tx + ty <= 1.0:
            f00 = r0[j]
            return f00 + tx * (f10 - f00) + ty * (f01 - f00)
        f11 = r1[j + 1]
        return f11 + (1.0 - tx) * (f01 - f11) + (1.0 - ty) * (f10 - f11)

    # ---------------------------------------------------------------- scikit-fuzzy
    def to_skfuzzy(self):
        """The same controller as a scikit-fuzzy ``ControlSystem`` (the reference).

        Antecedents ``"e"``, ``"de"`` and consequent ``"u"`` on :attr:`universe`, the
        25 rules of the table with the chosen AND, accumulation and defuzzification.

        Returns
        -------
        skfuzzy.control.ControlSystem

        Raises
        ------
        GantryError
            For ``implication="product"`` or ``defuzz="weighted_peaks"``, which
            scikit-fuzzy's control API does not offer.
        """
        import skfuzzy
        from skfuzzy import control as ctrl

        d = self.design
        if d.implication != "min":
            raise GantryError("scikit-fuzzy clips consequents only", field="implication",
                              value=d.implication, expected='"min"')
        if d.defuzz != "centroid":
            raise GantryError("scikit-fuzzy has no weighted-peaks defuzzification", field="defuzz",
                              value=d.defuzz, expected='"centroid"')
        u = self.universe
        e = ctrl.Antecedent(u, "e")
        de = ctrl.Antecedent(u, "de")
        out = ctrl.Consequent(u, "u", defuzzify_method="centroid")
        for var, part in ((e, d.error_sets), (de, d.rate_sets), (out, d.output_sets)):
            for name, bp in zip(SET_NAMES, part.breakpoints):
                var[name] = skfuzzy.trapmf(u, list(bp))
        out.accumulation_method = {
            "max": np.fmax,
            "probor": lambda a, b: a + b - a * b,
            "bounded_sum": lambda a, b: np.fmin(1.0, a + b),
            "sum": lambda a, b: a + b,
        }[d.aggregation]
        and_func = np.fmin if d.and_method == "min" else np.multiply
        rules = [ctrl.Rule(e[SET_NAMES[i]] & de[SET_NAMES[j]], out[d.rules[i][j]], and_func=and_func)
                 for i in range(5) for j in range(5)]
        return ctrl.ControlSystem(rules)


def _table_file(engine):
    """Cache file of an engine's lookup table: keyed by the design's parameters, the table
    size and this module's source (a change of the inference code invalidates it)."""
    from ..result import derived_data_file, params_hash

    return derived_data_file("fuzzy", "table", f"{params_hash(engine.design)}:{engine.table_points}", (__file__,))


def _load_table(engine):
    """The cached ``(table, use_main, centre_error)`` of ``engine``, or None (missing or unreadable)."""
    try:
        with np.load(_table_file(engine)) as z:
            tab, use_main, err = z["table"], z["use_main"], float(z["centre_error"])
    except (OSError, KeyError, ValueError):
        return None
    n = engine.table_points
    if tab.shape != (n, n) or use_main.shape != (n - 1, n - 1) or not np.isfinite(tab).all():
        return None
    return tab, use_main, err


def _save_table(engine, tab, use_main, centre_error):
    """Write the table atomically into the cache."""
    from ..result import save_derived_data

    save_derived_data(_table_file(engine), {"table": tab, "use_main": use_main,
                                            "centre_error": np.array(centre_error)})


@functools.lru_cache(maxsize=32)
def _engine(design, table_points):
    return MamdaniPD(design, table_points)


@dataclass(frozen=True)
class FuzzyGains:
    """Scaling gains of one PD-type fuzzy controller (the thesis' ``G1``, ``G2``, ``G3``).

    Parameters
    ----------
    error : float
        ``G1``: normalised error per unit error [1/m] (position) or [1/rad] (anti-sway), > 0.
    rate : float
        ``G2``: normalised rate per unit rate [s/m] or [s/rad], > 0.
    output : float
        ``G3``: command per unit normalised output, [N] for ``f_x``, [m/s^2] for ``a_x``,
        [m/s] for ``v_x``; > 0.
    """

    error: float
    rate: float
    output: float

    def __post_init__(self):
        for name in ("error", "rate", "output"):
            object.__setattr__(self, name, check_positive(f"gains.{name}", getattr(self, name)))


#: ``G = {0.9, 0.07, 300}`` of Sec. 6.2.2.1: 0.9 /m on the error, 0.07 s/m on its rate,
#: 300 N on the output (for the force input ``f_x``).
THESIS_GAINS = FuzzyGains(0.9, 0.07, 300.0)


def _check_input(input_name, gains):
    if input_name not in INPUT_NAMES:
        raise GantryError("unknown input", field="input_name", value=input_name,
                          expected=" | ".join(INPUT_NAMES))
    if gains is None:
        if input_name != "f_x":
            raise GantryError(f"the thesis gains are for a force [N]; give FuzzyGains for {input_name}",
                              field="gains", value=None, expected=f"FuzzyGains with output in {input_name} units")
        return THESIS_GAINS
    if not isinstance(gains, FuzzyGains):
        raise GantryError("must be FuzzyGains", field="gains", value=gains, expected="FuzzyGains(error, rate, output)")
    return gains


def _check_limit(u_max):
    if u_max is None:
        return math.inf
    return check_positive("u_max", u_max)


class _FuzzyChannel:
    """One scaled fuzzy PD channel: clip, warn once, look up, scale."""

    def __init__(self, label, design, gains, table_points, inference="table"):
        if inference not in ("table", "exact"):
            raise GantryError("unknown inference path", field="inference", value=inference,
                              expected='"table" | "exact"')
        self.label = label
        self.engine = _engine(design, table_points)
        self._f = self.engine.lookup if inference == "table" else self._exact_scalar
        self.g1 = gains.error
        self.g2 = gains.rate
        self.g3 = gains.output
        self.warned = False

    def __call__(self, e, de):
        en = self.g1 * e
        dn = self.g2 * de
        if en > 1.0 or en < -1.0 or dn > 1.0 or dn < -1.0:
            if not (math.isfinite(en) and math.isfinite(dn)):
                raise GantryError("non-finite fuzzy input", field=self.label, value=(e, de),
                                  expected="finite measurements")
            if not self.warned:
                self.warned = True
                warnings.warn(f"{self.label}: normalised input (e, de) = ({en:.4g}, {dn:.4g}) is outside "
                              f"[-1, 1] and is clipped (reported once until reset())",
                              FuzzyInputClipped, stacklevel=3)
            en = 1.0 if en > 1.0 else (-1.0 if en < -1.0 else en)
            dn = 1.0 if dn > 1.0 else (-1.0 if dn < -1.0 else dn)
        elif en != en or dn != dn:
            raise GantryError("non-finite fuzzy input", field=self.label, value=(e, de),
                              expected="finite measurements")
        return self.g3 * self._f(en, dn)

    def _exact_scalar(self, en, dn):
        return float(self.engine.infer(en, dn))

    def exact(self, e, de):
        en = np.clip(self.g1 * np.asarray(e, dtype=float), -1.0, 1.0)
        dn = np.clip(self.g2 * np.asarray(de, dtype=float), -1.0, 1.0)
        return self.g3 * self.engine.infer(en, dn)

    def fired(self, e, de):
        return self.engine.fired_rules(self.g1 * float(e), self.g2 * float(de))


def _check_sample_time(sample_time):
    return check_positive("sample_time", sample_time, unit="s")


class _Base:
    def reset(self):
        """Re-arm the once-per-run clipping warnings (the controllers have no other state)."""
        for ch in self._channels:
            ch.warned = False

    def _sat(self, u):
        lim = self.u_max
        return lim if u > lim else (-lim if u < -lim else u)


class FuzzyPositionController(_Base):
    """PD-type fuzzy position controller (Eqs. 68-69, Table 6.2).

    ``e = r - x_T`` [m], ``de = -x_T_dot`` [m/s] (constant target), ``u = G3 f(G1 e, G2 de)``
    with ``f`` the Mamdani inference on ``[-1, 1]`` (tabulated, see :class:`MamdaniPD`).

    Parameters
    ----------
    target : float
        Target trolley position ``r`` [m].
    sample_time : float
        Sample time [s], > 0.
    design : FuzzyDesign, optional
        Default ``position_design("corrected")``.
    gains : FuzzyGains, optional
        Default :data:`THESIS_GAINS` for ``f_x``; required for another input.
    input_name : {"f_x", "a_x", "v_x"}, optional
        The command returned: drive force [N] or acceleration [m/s^2] (velocity [m/s]).
    u_max : float, optional
        Saturation of the command (its units), > 0; none by default.
    table_points : int, optional
        Lookup-table nodes per input (odd).
    inference : {"table", "exact"}, optional
        ``"table"``: interpolate the precomputed table (microseconds a call; error
        :attr:`MamdaniPD.table_error_bound`); ``"exact"``: run :meth:`MamdaniPD.infer`
        each call (equal to scikit-fuzzy, about 100 times slower than the table).

    Attributes
    ----------
    inputs : tuple of str
        ``(input_name,)``.
    sensors : tuple of str
        ``("x_T", "x_T_dot")``.
    """

    def __init__(self, target, sample_time, *, design=None, gains=None, input_name="f_x", u_max=None,
                 table_points=201, inference="table"):
        try:
            self.target = float(target)
        except (TypeError, ValueError):
            raise GantryError("must be a number", field="target", value=target, expected="a position [m]") from None
        if not math.isfinite(self.target):
            raise GantryError("must be finite", field="target", value=target, expected="a position [m]")
        self.sample_time = _check_sample_time(sample_time)
        self.design = position_design() if design is None else design
        self.gains = _check_input(input_name, gains)
        self.inputs = (input_name,)
        self.sensors = ("x_T", "x_T_dot")
        self.u_max = _check_limit(u_max)
        self._ch = _FuzzyChannel("position", self.design, self.gains, table_points, inference)
        self._channels = (self._ch,)

    @property
    def engine(self):
        """The :class:`MamdaniPD` inference (shared between controllers of one design)."""
        return self._ch.engine

    def control(self, e, de):
        """The command for an error and its rate (table lookup, clipped, saturated).

        Parameters
        ----------
        e : float
            Position error ``r - x_T`` [m].
        de : float
            Its rate [m/s].

        Returns
        -------
        float
            Command in the units of ``input_name``.
        """
        return self._sat(self._ch(float(e), float(de)))

    def exact(self, e, de):
        """The command by the exact vectorised inference (no table; no saturation).

        Parameters
        ----------
        e : array_like
            Position error [m].
        de : array_like
            Its rate [m/s].

        Returns
        -------
        numpy.ndarray
        """
        return self._ch.exact(e, de)

    def fired_rules(self, e, de):
        """Rules fired by an error and its rate, strongest first.

        Parameters
        ----------
        e : float
            Position error ``r - x_T`` [m].
        de : float
            Its rate [m/s].

        Returns
        -------
        list of FiredRule
        """
        return self._ch.fired(e, de)

    def __call__(self, t, y):
        """The command at time ``t`` [s] from ``y = (x_T [m], x_T_dot [m/s])``."""
        return np.array([self._sat(self._ch(self.target - float(y[0]), -float(y[1])))])


class FuzzyAntiSwayController(_Base):
    """PD-type fuzzy anti-sway controller (Table 6.3).

    ``e_theta = theta`` [rad], ``de_theta = theta_dot`` [rad/s]: with gantryctl's angle
    (positive when the payload is on the +x side of the trolley) a positive output, i.e.
    moving the trolley under the payload and along its swing velocity, removes swing
    energy; ``u = G3 f(G1 e_theta, G2 de_theta)``.

    Parameters
    ----------
    sample_time : float
        Sample time [s], > 0.
    design : FuzzyDesign, optional
        Default ``antisway_design("corrected")``.
    gains : FuzzyGains, optional
        Default :data:`THESIS_GAINS` (per rad, per rad/s) for ``f_x``; required otherwise.
    input_name : {"f_x", "a_x", "v_x"}, optional
        The command returned.
    u_max : float, optional
        Saturation of the command, > 0; none by default.
    table_points : int, optional
        Lookup-table nodes per input (odd).
    inference : {"table", "exact"}, optional
        ``"table"``: interpolate the precomputed table (microseconds a call; error
        :attr:`MamdaniPD.table_error_bound`); ``"exact"``: run :meth:`MamdaniPD.infer`
        each call (equal to scikit-fuzzy, about 100 times slower than the table).

    Attributes
    ----------
    inputs : tuple of str
        ``(input_name,)``.
    sensors : tuple of str
        ``("theta", "theta_dot")``.
    """

    def __init__(self, sample_time, *, design=None, gains=None, input_name="f_x", u_max=None,
                 table_points=201, inference="table"):
        self.sample_time = _check_sample_time(sample_time)
        self.design = antisway_design() if design is None else design
        self.gains = _check_input(input_name, gains)
        self.inputs = (input_name,)
        self.sensors = ("theta", "theta_dot")
        self.u_max = _check_limit(u_max)
        self._ch = _FuzzyChannel("anti-sway", self.design, self.gains, table_points, inference)
        self._channels = (self._ch,)

    @property
    def engine(self):
        """The :class:`MamdaniPD` inference."""
        return self._ch.engine

    def control(self, e, de):
        """The command for a swing angle and its rate (table lookup, clipped, saturated).

        Parameters
        ----------
        e : float
            Swing angle ``theta`` [rad].
        de : float
            Its rate [rad/s].

        Returns
        -------
        float
        """
        return self._sat(self._ch(float(e), float(de)))

    def exact(self, e, de):
        """The command by the exact vectorised inference (no table; no saturation).

        Parameters
        ----------
        e : array_like
            Swing angle [rad].
        de : array_like
            Its rate [rad/s].

        Returns
        -------
        numpy.ndarray
        """
        return self._ch.exact(e, de)

    def fired_rules(self, e, de):
        """Rules fired by a swing angle and its rate, strongest first.

        Parameters
        ----------
        e : float
            Swing angle [rad].
        de : float
            Its rate [rad/s].

        Returns
        -------
        list of FiredRule
        """
        return self._ch.fired(e, de)

    def __call__(self, t, y):
        """The command at time ``t`` [s] from ``y = (theta [rad], theta_dot [rad/s])``."""
        return np.array([self._sat(self._ch(float(y[0]), float(y[1])))])


class FuzzyCraneController(_Base):
    """Position plus anti-sway fuzzy control, ``u = sat(u_x + u_theta)`` (thesis Fig. 6.3).

    Parameters
    ----------
    target : float
        Target trolley position ``r`` [m].
    sample_time : float
        Sample time [s], > 0.
    position_design : FuzzyDesign, optional
        Default ``position_design("corrected")``.
    antisway_design : FuzzyDesign, optional
        Default ``antisway_design("corrected")``.
    position_gains : FuzzyGains, optional
        Default :data:`THESIS_GAINS` for ``f_x``.
    antisway_gains : FuzzyGains, optional
        Default :data:`THESIS_GAINS` for ``f_x`` (the thesis gives one set of gains).
    input_name : {"f_x", "a_x", "v_x"}, optional
        The command returned.
    u_max : float, optional
        Saturation of the summed command, > 0; none by default.
    table_points : int, optional
        Lookup-table nodes per input (odd).
    inference : {"table", "exact"}, optional
        ``"table"``: interpolate the precomputed table (microseconds a call; error
        :attr:`MamdaniPD.table_error_bound`); ``"exact"``: run :meth:`MamdaniPD.infer`
        each call (equal to scikit-fuzzy, about 100 times slower than the table).

    Attributes
    ----------
    inputs : tuple of str
        ``(input_name,)``.
    sensors : tuple of str
        ``("x_T", "x_T_dot", "theta", "theta_dot")``.
    """

    def __init__(self, target, sample_time, *, position_design=None, antisway_design=None,
                 position_gains=None, antisway_gains=None, input_name="f_x", u_max=None, table_points=201,
                 inference="table"):
        self.position = FuzzyPositionController(target, sample_time, design=position_design, gains=position_gains,
                                                input_name=input_name, table_points=table_points,
                                                inference=inference)
        self.antisway = FuzzyAntiSwayController(sample_time, design=antisway_design, gains=antisway_gains,
                                                input_name=input_name, table_points=table_points,
                                                inference=inference)
        self.target = self.position.target
        self.sample_time = self.position.sample_time
        self.inputs = (input_name,)
        self.sensors = ("x_T", "x_T_dot", "theta", "theta_dot")
        self.u_max = _check_limit(u_max)
        self._px = self.position._ch
        self._pt = self.antisway._ch
        self._channels = (self._px, self._pt)

    def control(self, e, de, e_theta, de_theta):
        """The summed, saturated command.

        Parameters
        ----------
        e : float
            Position error [m].
        de : float
            Its rate [m/s].
        e_theta : float
            Swing angle [rad].
        de_theta : float
            Its rate [rad/s].

        Returns
        -------
        float
        """
        return self._sat(self._px(float(e), float(de)) + self._pt(float(e_theta), float(de_theta)))

    def fired_rules(self, e, de, e_theta=0.0, de_theta=0.0):
        """Fired rules of both controllers.

        Parameters
        ----------
        e : float
            Position error [m].
        de : float
            Its rate [m/s].
        e_theta : float, optional
            Swing angle [rad].
        de_theta : float, optional
            Its rate [rad/s].

        Returns
        -------
        dict
            ``{"position": [...], "antisway": [...]}`` of :class:`FiredRule`.
        """
        return {"position": self._px.fired(e, de), "antisway": self._pt.fired(e_theta, de_theta)}

    def __call__(self, t, y):
        """The command at ``t`` [s] from ``y = (x_T, x_T_dot, theta, theta_dot)`` [m, m/s, rad, rad/s]."""
        u = self._px(self.target - float(y[0]), -float(y[1])) + self._pt(float(y[2]), float(y[3]))
        return np.array([self._sat(u)])
