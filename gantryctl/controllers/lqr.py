"""Gain-scheduled discrete LQR with integral action, and the LQG output-feedback controller.

Design model (docs/control_pid_lqr.md): the planar crane (``phi = 0``, thesis chapter 6)
with a rigid cable on the frame reduced to the few modes that carry the trolley-direction
response (:func:`select_modes`). The cable stretch is left out because on a rigid frame it
is exactly uncontrollable from ``f_x`` and undamped (the PBH test of
:class:`ScheduledLQR` rejects it), and on the flexible frame it couples only through the
small vertical slope terms.

Operating point and deviation coordinates. At a trolley position ``s`` the linear plant
(:func:`gantryctl.linearize.plant_family`) describes deviations from the static equilibrium
``(x0(s), u0(s))`` of :func:`gantryctl.linearize.static_equilibrium`: ``x0`` has
``x_T = s``, no swing, the frame at its static deflection ``eta0(s)`` under the crane, all
rates zero; ``u0 = f_x0(s)`` is the trim (holding) force. The controllers schedule on the
measured trolley position ``s = x_T`` and use the error state ``e = x - x0(s)`` with its
``x_T`` entry replaced by ``x_T - r`` (the reference ``r``): the frame coordinates enter as
their dynamic part ``eta - eta0(x_T)``. The input is ``u = u0(s) - K(s) [e; xi]`` with the
integral ``xi_{k+1} = xi_k + Ts (x_T,k - r)`` of the measured position error.

Discretisation: zero-order hold (exact for the sampled, held input); gains, discrete
matrices and operating points are interpolated linearly in ``s`` between grid points.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import GantryError, check_positive
from ..integrate import zoh as c2d_zoh  # noqa: F401 (re-exported: the one ZOH)
from .base import INPUT_NAMES

__all__ = [
    "ModeSelection",
    "select_modes",
    "design_plant",
    "c2d_zoh",
    "pbh_uncontrollable",
    "StabilityReport",
    "ScheduledLQR",
    "LQGController",
]


# ----------------------------------------------------------------------------------------
# which frame modes
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ModeSelection:
    """Frame modes ranked by their share of the trolley-direction response.

    Parameters
    ----------
    indices : tuple of int
        Selected modes (0-based indices into the candidate basis), ascending.
    scores : numpy.ndarray
        Per candidate mode: largest relative change of ``f_x -> outputs`` over the band
        and the positions when that mode alone is removed [-].
    frequencies_hz : numpy.ndarray
        Candidate mode frequencies [Hz].
    outputs : tuple of str
        Outputs scored.
    positions : tuple of float
        Trolley positions [m] scored.
    """

    indices: tuple
    scores: np.ndarray
    frequencies_hz: np.ndarray
    outputs: tuple
    positions: tuple


def _sub_basis(basis, idx):
    from ..reduce import ModalBasis

    idx = list(idx)
    return ModalBasis(basis.frame, basis.omega[idx], basis.shapes[:, idx], tuple(basis.kinds[i] for i in idx),
                      tuple(basis.types[i] for i in idx), basis.damping[idx], basis.n_free)


def _frf_peak_rel(sys_a, sys_b, w):
    """max over outputs of max_w |G_a - G_b| / max_w |G_b| (first input)."""
    Ha = sys_a.frequency_response(w).complex[:, 0, :]
    Hb = sys_b.frequency_response(w).complex[:, 0, :]
    scale = np.max(np.abs(Hb), axis=1)
    return float(np.max(np.max(np.abs(Ha - Hb), axis=1) / np.where(scale > 0, scale, 1.0)))


def select_modes(frame, crane, *, n_candidates=12, n_keep=3, positions=None, outputs=("x_T", "theta", "cp_x"),
                 rayleigh_zeta=0.005, band_hz=(0.05, 40.0), n_freq=400):
    """Rank the frame modes by participation in ``f_x -> (x_T, theta, cp_x)``; keep the top ones.

    Each candidate mode is removed alone from the planar rigid-cable plant built on the
    first ``n_candidates`` modes; its score is the largest peak-relative change of the
    frequency responses from ``f_x`` to ``outputs`` over the band, at every position.

    Parameters
    ----------
    frame : Frame or FEModel or Model
        The frame.
    crane : CraneParams
        Crane parameters.
    n_candidates : int, optional
        Candidate modes (the lowest ones).
    n_keep : int, optional
        Modes kept (``1 <= n_keep <= n_candidates``).
    positions : sequence of float, optional
        Trolley positions [m]; default a quarter, half and three quarters of the beam.
    outputs : sequence of str, optional
        Outputs scored.
    rayleigh_zeta : float, optional
        Rayleigh damping ratio at the first two modes [-] (thesis: 0.5 %).
    band_hz : (float, float), optional
        Frequency band [Hz].
    n_freq : int, optional
        Log-spaced frequencies.

    Returns
    -------
    ModeSelection
    """
    import control  # noqa: F401  (frequency_response)

    from ..linearize import linearize
    from ..reduce import ReducedPlant, modal_basis

    n_candidates, n_keep = int(n_candidates), int(n_keep)
    if not 1 <= n_keep <= n_candidates:
        raise GantryError("need 1 <= n_keep <= n_candidates", field="n_keep", value=n_keep,
                          expected=f"1..{n_candidates}")
    full = modal_basis(frame, n_candidates, rayleigh_zeta=rayleigh_zeta)
    if positions is None:
        positions = (0.25 * full.length, 0.5 * full.length, 0.75 * full.length)
    w = 2 * np.pi * np.geomspace(band_hz[0], band_hz[1], int(n_freq))
    ref_plant = ReducedPlant(full, crane, planar=True, rigid_cable=True, outputs=outputs)
    refs = [linearize(ref_plant, s) for s in positions]
    scores = np.zeros(n_candidates)
    for i in range(n_candidates):
        keep = [j for j in range(n_candidates) if j != i]
        pl = ReducedPlant(_sub_basis(full, keep), crane, planar=True, rigid_cable=True, outputs=outputs)
        scores[i] = max(_frf_peak_rel(linearize(pl, s), ref, w) for s, ref in zip(positions, refs))
    top = tuple(sorted(int(i) for i in np.argsort(-scores)[:n_keep]))
    return ModeSelection(top, scores, full.frequencies_hz.copy(), tuple(outputs), tuple(float(s) for s in positions))


def design_plant(frame, crane, modes, *, n_candidates=None, outputs=("x_T", "theta", "cp_x"), rayleigh_zeta=0.005,
                 trolley="force"):
    """The planar rigid-cable reduced plant on selected frame modes (the LQR/LQG design model).

    Parameters
    ----------
    frame : Frame or FEModel or Model
        The frame.
    crane : CraneParams
        Crane parameters.
    modes : sequence of int or ModeSelection
        0-based indices of the frame modes kept (renamed ``eta_1..eta_k`` in order).
    n_candidates : int, optional
        Basis the indices refer to (default ``max(modes) + 1``; the modes of a basis do
        not depend on its size, but its Rayleigh coefficients are fixed by the first
        two modes in both cases).
    outputs : sequence of str, optional
        Plant outputs (must hold the sensors of an LQG controller).
    rayleigh_zeta : float, optional
        Rayleigh damping ratio at the first two modes [-].
    trolley : {"force", "acceleration"}, optional
        The input: the drive force ``f_x`` [N] or a commanded trolley acceleration
        ``a_x`` [m/s^2] (a drive that bounds ``|x_T''|`` directly).

    Returns
    -------
    ReducedPlant
    """
    from ..reduce import ReducedPlant, modal_basis

    if trolley not in ("force", "acceleration"):
        raise GantryError("unknown trolley input", field="trolley", value=trolley,
                          expected="'force' or 'acceleration'")
    idx = list(modes.indices if isinstance(modes, ModeSelection) else modes)
    if not idx or min(idx) < 0:
        raise GantryError("give at least one mode index >= 0", field="modes", value=idx, expected="indices >= 0")
    n = max(idx) + 1 if n_candidates is None else int(n_candidates)
    full = modal_basis(frame, max(n, 2), rayleigh_zeta=rayleigh_zeta)
    return ReducedPlant(_sub_basis(full, sorted(idx)), crane, planar=True, rigid_cable=True, outputs=outputs,
                        trolley=trolley)


# ----------------------------------------------------------------------------------------
# discrete-time tools
# ----------------------------------------------------------------------------------------
def pbh_uncontrollable(Ad, Bd, *, radius=1.0, tol=1e-9):
    """Eigenvalues of ``Ad`` with ``|z| >= radius`` that ``Bd`` cannot move (PBH test).

    ``rank [z I - Ad, Bd] < n`` for such ``z`` means the pair is not stabilisable. Apply it
    to ``(Ad^T, C^T)`` for detectability.

    Parameters
    ----------
    Ad : array_like
        Discrete state matrix ``(n, n)``.
    Bd : array_like
        Input matrix ``(n, m)``.
    radius : float, optional
        Only eigenvalues on or outside this circle count (1: stabilisability).
    tol : float, optional
        Relative singular-value threshold (a small margin below ``radius`` is included).

    Returns
    -------
    list of (complex, numpy.ndarray)
        The offending eigenvalues and their left eigenvectors (``w^T Ad = z w^T``,
        ``w^T Bd = 0``), which name the states involved.
    """
    Ad, Bd = np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float)
    n = Ad.shape[0]
    lam = np.linalg.eigvals(Ad)
    out = []
    scale = max(np.linalg.norm(Ad, 2), np.linalg.norm(Bd, 2), 1.0)
    for z in lam:
        if abs(z) < radius * (1 - 1e-9) or (out and any(abs(z - o[0]) < 1e-9 for o in out)):
            continue
        Mz = np.hstack([z * np.eye(n) - Ad, Bd])
        U, sv, _ = np.linalg.svd(Mz)
        if sv[-1] <= tol * scale:
            out.append((complex(z), U[:, -1]))
    return out


def _check_psd(name, M, n, definite, labels):
    M = np.asarray(M, dtype=float)
    if M.ndim == 0:
        M = M * np.eye(n)
    elif M.ndim == 1:
        if M.size != n:
            raise GantryError("wrong size", field=name, value=M.size, expected=str(n))
        M = np.diag(M)
    if M.shape != (n, n):
        raise GantryError("wrong shape", field=name, value=M.shape, expected=f"({n}, {n})")
    if not np.all(np.isfinite(M)):
        raise GantryError("non-finite weights", field=name, value="nan/inf", expected="finite numbers")
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-14 * max(np.max(np.abs(M)), 1.0)):
        raise GantryError("must be symmetric", field=name, value="asymmetric matrix", expected="M == M^T")
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    lim = 1e-12 * max(lam[-1], 1e-300) if definite else -1e-12 * max(abs(lam[-1]), 1e-300)
    bad = lam <= lim if definite else lam < lim
    if np.any(bad):
        j = int(np.argmin(lam))
        who = labels[int(np.argmax(np.abs(V[:, j])))]
        raise GantryError(f"must be positive {'definite' if definite else 'semi-definite'}: eigenvalue "
                          f"{lam[j]:.3g} along {who}", field=name, value=float(lam[j]),
                          expected="> 0" if definite else ">= 0")
    return 0.5 * (M + M.T)


def _weights(q, names, field):
    n = len(names)
    if isinstance(q, dict):
        out = np.zeros(n)
        for k, v in q.items():
            if k not in names:
                raise GantryError("unknown state", field=f"{field}.{k}", value=k, expected="one of " + ", ".join(names))
            out[names.index(k)] = float(v)
        return out
    return q


def _name_mode(vec, labels):
    return labels[int(np.argmax(np.abs(vec)))]


@dataclasses.dataclass(frozen=True)
class StabilityReport:
    """Closed-loop spectral radii along the travel.

    Parameters
    ----------
    s : numpy.ndarray
        Positions checked [m].
    spectral_radius : numpy.ndarray
        Largest closed-loop eigenvalue magnitude at each position [-].
    on_grid : numpy.ndarray
        Whether each position is a design grid point (bool).
    """

    s: np.ndarray
    spectral_radius: np.ndarray
    on_grid: np.ndarray

    @property
    def stable(self):
        """True if every closed loop has all eigenvalues inside the unit circle."""
        return bool(np.all(self.spectral_radius < 1.0))

    @property
    def worst(self):
        """``(s, spectral radius)`` of the least stable position."""
        i = int(np.argmax(self.spectral_radius))
        return float(self.s[i]), float(self.spectral_radius[i])


def _interp_index(grid, s):
    if grid.size == 1:
        return 0, 0.0
    j = int(np.clip(np.searchsorted(grid, s) - 1, 0, grid.size - 2))
    return j, (s - grid[j]) / (grid[j + 1] - grid[j])


# ----------------------------------------------------------------------------------------
# scheduled LQR
# ----------------------------------------------------------------------------------------
class ScheduledLQR:
    """Discrete LQR with integral action on ``x_T``, designed at every grid position of a family.

    At each grid point the family's plant is discretised (ZOH, ``Ts``) and augmented with
    ``xi_{k+1} = xi_k + Ts x_T,k``; ``control.dlqr`` gives ``K`` minimising
    ``sum z^T Q z + u^T R u`` with ``Q = blockdiag(q, q_integral)``. The gain at any ``s``
    is interpolated linearly between grid points (see the module notes for coordinates).

    Parameters
    ----------
    family : PlantFamily
        Linear plants on the schedule grid (one input, ``f_x`` [N] or ``a_x``); states
        must include ``x_T``.
    sample_time : float
        ``Ts`` [s], > 0.
    q : dict or array_like, optional
        State weights: ``{state name: weight}`` (others 0), a diagonal, or a full PSD
        matrix in the family's state order. Default Bryson-style
        ``x_T: 1/0.05^2, theta: 1/0.02^2, x_T_dot: 1/0.5^2, theta_dot: 1/0.2^2``
        [1/m^2, 1/rad^2, s^2/m^2, s^2/rad^2].
    r : float or array_like, optional
        Input weight (positive definite) [1/N^2]; default ``1/250^2``.
    q_integral : float, optional
        Weight on the integral ``xi`` [1/(m s)^2] (>= 0); default ``1/0.1^2``.
    travel : (float, float), optional
        Trolley positions that will be visited [m]; the grid must cover them. Default
        the grid's own range.

    Raises
    ------
    GantryError
        ``sample_time <= 0``; ``q``/``q_integral`` not positive semi-definite or ``r`` not
        positive definite (names the state along the bad direction); an unstabilisable
        design (PBH test: names the grid position, the eigenvalue and the state most
        involved) or an undetectable one (``(Q^1/2, A)``); a grid not covering ``travel``.
    """

    def __init__(self, family, *, sample_time, q=None, r=None, q_integral=None, travel=None):
        import control

        self.sample_time = Ts = check_positive("sample_time", sample_time, unit="s")
        self.family = family
        names = tuple(family.state_names)
        if "x_T" not in names:
            raise GantryError("the family's states must include x_T", field="family", value=names)
        if family.B.shape[2] != 1:
            raise GantryError("one input expected", field="family", value=family.input_names, expected="(f_x,) or (a_x,)")
        self.state_names = names
        self.input_name = family.input_names[0]
        if self.input_name not in INPUT_NAMES:
            raise GantryError("unknown input", field="family.input_names", value=self.input_name,
                              expected="one of " + ", ".join(INPUT_NAMES))
        self.grid = np.asarray(family.s, dtype=float)
        lo, hi = (self.grid[0], self.grid[-1]) if travel is None else (float(min(travel)), float(max(travel)))
        if self.grid[0] > lo + 1e-12 or self.grid[-1] < hi - 1e-12:
            raise GantryError("the schedule grid does not cover the travel", field="family.s",
                              value=(float(self.grid[0]), float(self.grid[-1])), expected=f"a grid over {lo:g}..{hi:g} m")
        self.travel = (lo, hi)
        n = len(names)
        if q is None:
            q = {"x_T": 1 / 0.05**2, "theta": 1 / 0.02**2, "x_T_dot": 1 / 0.5**2, "theta_dot": 1 / 0.2**2}
        Q = _check_psd("q", _weights(q, names, "q"), n, False, names)
        R = _check_psd("r", 1 / 250.0**2 if r is None else r, 1, True, (self.input_name,))
        qi = 1 / 0.1**2 if q_integral is None else q_integral
        try:
            qi = float(qi)
        except (TypeError, ValueError):
            raise GantryError("must be a number", field="q_integral", value=q_integral, expected=">= 0") from None
        if not math.isfinite(qi) or qi < 0:
            raise GantryError("must be positive semi-definite (>= 0)", field="q_integral", value=qi, expected=">= 0")
        self.Q = np.zeros((n + 1, n + 1))
        self.Q[:n, :n] = Q
        self.Q[n, n] = qi
        self.R = R
        self.ix = names.index("x_T")
        labels = names + ("xi",)
        N = self.grid.size
        self.Ad = np.empty((N, n, n))
        self.Bd = np.empty((N, n, 1))
        self.K = np.empty((N, n + 1))
        self.x0 = np.array([op.x for op in family.operating_points])
        self.u0 = np.array([op.u[0] for op in family.operating_points])
        lq, Vq = np.linalg.eigh(self.Q)
        Qh = (Vq * np.sqrt(np.clip(lq, 0, None))) @ Vq.T
        for i in range(N):
            Ad, Bd = c2d_zoh(family.A[i], family.B[i], Ts)
            Aa, Ba = self._augment(Ad, Bd)
            bad = pbh_uncontrollable(Aa, Ba)
            if bad:
                z, w = bad[0]
                raise GantryError(f"not stabilisable at s = {self.grid[i]:g} m: the mode z = {z:.6g} "
                                  f"(continuous {np.log(z) / Ts:.4g} 1/s) cannot be moved by {self.input_name} "
                                  f"(PBH); it is mostly {_name_mode(w, labels)}", field="family",
                                  value=_name_mode(w, labels), expected="a stabilisable design model")
            bad = pbh_uncontrollable(Aa.T, Qh.T)
            if bad:
                z, w = bad[0]
                raise GantryError(f"not detectable at s = {self.grid[i]:g} m: the mode z = {z:.6g} is not seen by "
                                  f"the weights q (PBH on (Q^1/2, A)); it is mostly {_name_mode(w, labels)}",
                                  field="q", value=_name_mode(w, labels), expected="a weight on that mode")
            K, _, _ = control.dlqr(Aa, Ba, self.Q, self.R)
            self.Ad[i], self.Bd[i], self.K[i] = Ad, Bd, np.asarray(K).ravel()

    def _augment(self, Ad, Bd):
        n = Ad.shape[0]
        Aa = np.zeros((n + 1, n + 1))
        Aa[:n, :n] = Ad
        Aa[n, self.ix] = self.sample_time
        Aa[n, n] = 1.0
        return Aa, np.vstack([Bd, np.zeros((1, Bd.shape[1]))])

    def augmented(self, i):
        """Augmented discrete model ``(Aa, Ba)`` at grid point ``i`` (state ``(x, xi)``).

        Parameters
        ----------
        i : int
            Grid index.

        Returns
        -------
        Aa, Ba : numpy.ndarray
        """
        return self._augment(self.Ad[i], self.Bd[i])

    def _clip(self, s):
        return float(np.clip(s, self.grid[0], self.grid[-1]))

    def gain(self, s):
        """Interpolated gain ``K(s)`` over ``(x, xi)``, shape ``(n_x + 1,)``.

        Parameters
        ----------
        s : float
            Trolley position [m] (clipped to the grid).

        Returns
        -------
        numpy.ndarray
        """
        j, w = _interp_index(self.grid, self._clip(s))
        return self.K[j] if w == 0 else (1 - w) * self.K[j] + w * self.K[j + 1]

    def model(self, s):
        """Interpolated discrete model and operating point at ``s``.

        Parameters
        ----------
        s : float
            Trolley position [m] (clipped to the grid).

        Returns
        -------
        Ad, Bd, x0, u0 : numpy.ndarray, numpy.ndarray, numpy.ndarray, float
            ``x0`` [SI state], ``u0`` [N or m/s^2].
        """
        j, w = _interp_index(self.grid, self._clip(s))
        if w == 0:
            return self.Ad[j], self.Bd[j], self.x0[j], float(self.u0[j])
        lin = lambda X: (1 - w) * X[j] + w * X[j + 1]  # noqa: E731
        return lin(self.Ad), lin(self.Bd), lin(self.x0), float(lin(self.u0))

    def check_stability(self, family, fine_grid):
        """Closed-loop eigenvalues with the interpolated gain on plants between grid points.

        For each ``s`` in ``fine_grid`` the plant is ``family``'s (exact at its grid
        points, interpolated between them), discretised with ZOH; the closed loop is
        ``Aa(s) - Ba(s) K(s)`` with ``K(s)`` interpolated from this design's grid.

        Parameters
        ----------
        family : PlantFamily
            The plants to check (same states and input as the design family), e.g.
            :func:`~gantryctl.linearize.plant_family` on a finer grid.
        fine_grid : array_like
            Positions [m] inside the design's travel.

        Returns
        -------
        StabilityReport
        """
        if tuple(family.state_names) != self.state_names:
            raise GantryError("the family must have the design's states", field="family",
                              value=len(family.state_names), expected=f"{len(self.state_names)} states as designed")
        sg = np.asarray(fine_grid, dtype=float).ravel()
        rad = np.empty(sg.size)
        for k, s in enumerate(sg):
            A, B, _, _ = family.matrices_at(s)
            Aa, Ba = self._augment(*c2d_zoh(A, B, self.sample_time))
            rad[k] = np.max(np.abs(np.linalg.eigvals(Aa - Ba @ self.gain(s)[None, :])))
        on = np.array([np.min(np.abs(self.grid - s)) < 1e-9 for s in sg])
        return StabilityReport(sg, rad, on)


# ----------------------------------------------------------------------------------------
# LQG: steady-state Kalman filter + scheduled LQR
# ----------------------------------------------------------------------------------------
class LQGController:
    """Output feedback: a scheduled steady-state Kalman filter and the scheduled LQR gain.

    At each grid point the discrete Kalman filter (``control.dlqe``) of the design model
    with process noise ``w = (input disturbance, state noise)``,
    ``x_{k+1} = Ad x_k + Bd (u_k + w_u) + w_x``, and measurement noise ``v`` gives the a
    priori covariance ``P`` and the filter gain ``M = P C^T (C P C^T + V)^-1`` (the
    predictor gain of ``dlqe`` is ``L = Ad M``). Each sample (current estimator):

    1. schedule on the measured ``s = x_T`` (clipped to the grid);
    2. correct: ``x_hat = x_pred + M(s) (y - C(s) x_pred)`` (the outputs are linear in
       the state, so ``y0 = C x0``);
    3. ``u = u0(s) - K(s) [x_hat - x0(s) with x_T -> x_hat_T - r; xi]``, limited to
       ``|u| <= u_max``; the integrator ``xi += Ts (x_T - r)`` is clamped while the
       output is limited and the error pushes further into the limit;
    4. predict with the applied input: ``x_pred = x0 + Ad (x_hat - x0) + Bd (u - u0)``.

    Parameters
    ----------
    lqr : ScheduledLQR
        The state-feedback design (its family's outputs must include the sensors).
    sensors : sequence of str, optional
        Measured outputs, e.g. ``("x_T", "theta")`` or ``("x_T", "theta", "cp_x")``.
    measurement_noise : sequence of float, optional
        Standard deviations of the sensors [m, rad, m]; default 1 mm, 1 mrad, 10 um.
    input_noise : float, optional
        Standard deviation of the input disturbance per sample [N] (> 0).
    state_noise : float, optional
        Standard deviation of white noise on every state per sample [SI] (>= 0; default
        1e-4; keeps the filter gain away from zero on weakly excited states). Frame modes
        seen only through ``x_T`` and ``theta`` are estimated at about their own damping
        rate; measure ``cp_x`` to estimate them faster.
    reference : float or callable, optional
        Trolley position reference ``r`` [m] (number or ``r(t)``).
    u_max : float, optional
        Input limit [N] (> 0); ``None`` for none.
    trajectory : ReferenceTrajectory, optional
        A full crane-state reference with its input feedforward
        (:class:`~gantryctl.controllers.optimal.ReferenceTrajectory`, e.g. a time-optimal
        transfer; acceleration input only): the error state takes ``x_T, theta, x_T_dot,
        theta_dot`` minus the trajectory's, and the input adds the trajectory's mean
        acceleration over the coming sample, ``u = u0 + a_ff - K [e; xi]``. Replaces
        ``reference``.

    Attributes
    ----------
    estimate : numpy.ndarray
        Current state estimate in the design model's absolute coordinates
        (``lqr.state_names``; frame coordinates include the static deflection).
    integral : float
        The integrator ``xi`` [m s].

    Raises
    ------
    GantryError
        Unknown sensors, non-positive noise levels or an undetectable sensor set (PBH on
        ``(C, A)``, names the unseen state).
    """

    def __init__(self, lqr, *, sensors=("x_T", "theta"), measurement_noise=None, input_noise=10.0,
                 state_noise=1e-4, reference=0.0, u_max=None, trajectory=None):
        import control

        if not isinstance(lqr, ScheduledLQR):
            raise GantryError("must be a ScheduledLQR", field="lqr", value=type(lqr).__name__)
        self.lqr = lqr
        fam = lqr.family
        self.sensors = tuple(sensors) if not isinstance(sensors, str) else (sensors,)
        outs = list(fam.output_names)
        for nm in self.sensors:
            if nm not in outs:
                raise GantryError("sensor not among the family's outputs", field="sensors", value=nm,
                                  expected="one of " + ", ".join(outs))
        if "x_T" not in self.sensors:
            raise GantryError("x_T must be measured (scheduling and integral action)", field="sensors",
                              value=self.sensors, expected="names including 'x_T'")
        rows = [outs.index(nm) for nm in self.sensors]
        self.C = np.asarray(fam.C)[:, rows, :]
        defaults = {"x_T": 1e-3, "theta": 1e-3, "cp_x": 1e-5, "cp_y": 1e-5, "cp_z": 1e-5}
        if measurement_noise is None:
            measurement_noise = [defaults.get(nm, 1e-3) for nm in self.sensors]
        sig = np.asarray(measurement_noise, dtype=float).ravel()
        if sig.size != len(self.sensors) or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
            raise GantryError("one positive standard deviation per sensor", field="measurement_noise",
                              value=sig.tolist(), expected=f"{len(self.sensors)} numbers > 0")
        self.V = np.diag(sig**2)
        wu = check_positive("input_noise", input_noise, unit="N")
        try:
            ws = float(state_noise)
        except (TypeError, ValueError):
            raise GantryError("must be a number", field="state_noise", value=state_noise, expected=">= 0") from None
        if not math.isfinite(ws) or ws < 0:
            raise GantryError("must be >= 0", field="state_noise", value=state_noise, expected=">= 0")
        self.u_max = None if u_max is None else check_positive("u_max", u_max)
        n = len(lqr.state_names)
        N = lqr.grid.size
        self.M = np.empty((N, n, len(self.sensors)))
        self.P = np.empty((N, n, n))
        self.L = np.empty((N, n, len(self.sensors)))
        self.QN = np.diag(np.r_[wu**2, np.full(n, ws**2)])
        for i in range(N):
            Ad, Bd, C = lqr.Ad[i], lqr.Bd[i], self.C[i]
            bad = pbh_uncontrollable(Ad.T, C.T)
            if bad:
                z, w = bad[0]
                raise GantryError(f"not detectable at s = {lqr.grid[i]:g} m with sensors {self.sensors}: the mode "
                                  f"z = {z:.6g} is unobservable (PBH on (C, A)); it is mostly "
                                  f"{_name_mode(w, lqr.state_names)}", field="sensors",
                                  value=_name_mode(w, lqr.state_names), expected="a sensor that sees that mode")
            G = np.hstack([Bd, np.eye(n)])
            L, P, _ = control.dlqe(Ad, G, C, self.QN, self.V)
            P = np.asarray(P)
            self.P[i], self.L[i] = P, np.asarray(L)
            self.M[i] = P @ C.T @ np.linalg.inv(C @ P @ C.T + self.V)
        self.sample_time = lqr.sample_time
        self.inputs = (lqr.input_name,)
        self.state_names = lqr.state_names
        self.reference = reference
        self.trajectory = trajectory
        if trajectory is not None:
            if lqr.input_name != "a_x":
                raise GantryError("a trajectory feedforward is an acceleration", field="trajectory",
                                  value=lqr.input_name, expected="a design on the acceleration input a_x")
            missing = [nm for nm in ("state", "mean_acceleration", "state_names") if not hasattr(trajectory, nm)]
            if missing:
                raise GantryError("not a reference trajectory", field="trajectory", value=type(trajectory).__name__,
                                  expected="a ReferenceTrajectory (state, mean_acceleration, state_names)")
            self._traj_idx = [(lqr.state_names.index(nm), j) for j, nm in enumerate(trajectory.state_names)
                              if nm in lqr.state_names]
        self._ix_y = self.sensors.index("x_T")
        self.reset()

    def reset(self):
        """Forget the estimate and the integrator (the next call starts at the equilibrium)."""
        self._pred = None
        self.estimate = None
        self.integral = 0.0
        self.last_u = None

    def _r(self, t):
        r = self.reference
        return float(r(t)) if callable(r) else float(r)

    def _interp(self, X, s):
        j, w = _interp_index(self.lqr.grid, s)
        return X[j] if w == 0 else (1 - w) * X[j] + w * X[j + 1]

    def __call__(self, t, y):
        """Input at sample time ``t`` [s] from measurements ``y`` (ordered as ``sensors``).

        Parameters
        ----------
        t : float
            Sample time [s].
        y : array_like
            Measurements [SI].

        Returns
        -------
        numpy.ndarray
            ``(u,)`` [N] (or [m/s^2]).
        """
        y = np.asarray(y, dtype=float).ravel()
        if y.size != len(self.sensors):
            raise GantryError("wrong number of measurements", field="y", value=y.size,
                              expected=f"{len(self.sensors)} ({', '.join(self.sensors)})")
        lqr = self.lqr
        Ts = self.sample_time
        s = lqr._clip(y[self._ix_y])
        Ad, Bd, x0, u0 = lqr.model(s)
        C, M, K = self._interp(self.C, s), self._interp(self.M, s), lqr.gain(s)
        if self._pred is None:
            self._pred = x0.copy()
        xh = self._pred + M @ (y - C @ self._pred)
        e = xh - x0
        u_ff = 0.0
        if self.trajectory is None:
            r = self._r(t)
            e[lqr.ix] = xh[lqr.ix] - r
        else:
            xr = self.trajectory.state(t)
            for i, j in self._traj_idx:
                e[i] = xh[i] - xr[j]
            r = float(xr[0])
            u_ff = self.trajectory.mean_acceleration(t, t + Ts)
        v = u0 + u_ff - float(K[:-1] @ e) - float(K[-1]) * self.integral
        u = v if self.u_max is None else min(max(v, -self.u_max), self.u_max)
        inc = Ts * (y[self._ix_y] - r)
        # the integral enters as -K_xi xi: it pushes into the limit when -K_xi inc has the sign of v - u
        if not (u != v and np.sign(-K[-1] * inc) == np.sign(v - u)):
            self.integral += inc
        self._pred = x0 + Ad @ (xh - x0) + Bd[:, 0] * (u - u0)
        self.estimate = xh
        self.last_u = u
        return np.array([u])

    def linear_controller(self, s):
        """The frozen-``s`` linear controller (deviation coordinates, ``r = 0``, no limit).

        States ``(x_pred, xi)``, inputs the sensors, output ``u``:
        ``x_pred+ = (Ad - Bd K)(I - M C) x_pred + (Ad - Bd K) M y - Bd K_xi xi``,
        ``xi+ = xi + Ts y_x``, ``u = -K (I - M C) x_pred - K M y - K_xi xi``.

        Parameters
        ----------
        s : float
            Trolley position [m].

        Returns
        -------
        Ac, Bc, Cc, Dc : numpy.ndarray
        """
        lqr = self.lqr
        s = lqr._clip(s)
        Ad, Bd, _, _ = lqr.model(s)
        C, M, K = self._interp(self.C, s), self._interp(self.M, s), lqr.gain(s)
        Kx, Ki = K[None, :-1], K[-1]
        n, p = Ad.shape[0], C.shape[0]
        IMC = np.eye(n) - M @ C
        Ac = np.zeros((n + 1, n + 1))
        Ac[:n, :n] = (Ad - Bd @ Kx) @ IMC
        Ac[:n, n] = -Bd[:, 0] * Ki
        Ac[n, n] = 1.0
        Bc = np.zeros((n + 1, p))
        Bc[:n] = (Ad - Bd @ Kx) @ M
        Bc[n, self._ix_y] = self.sample_time
        Cc = np.hstack([-Kx @ IMC, [[-Ki]]])
        Dc = -Kx @ M
        return Ac, Bc, Cc, Dc

    def check_stability(self, family, fine_grid):
        """Closed-loop eigenvalues of the output-feedback loop on plants along the travel.

        The plant may differ from the design model (e.g. more frame modes): it needs the
        sensors among its outputs and the same input. Closed loop of the ZOH plant at
        ``s`` with :meth:`linear_controller` at ``s``.

        Parameters
        ----------
        family : PlantFamily
            Plants to check.
        fine_grid : array_like
            Positions [m].

        Returns
        -------
        StabilityReport
        """
        outs = list(family.output_names)
        missing = [nm for nm in self.sensors if nm not in outs]
        if missing:
            raise GantryError("the family lacks sensor outputs", field="family", value=missing,
                              expected="outputs including " + ", ".join(self.sensors))
        rows = [outs.index(nm) for nm in self.sensors]
        sg = np.asarray(fine_grid, dtype=float).ravel()
        rad = np.empty(sg.size)
        for k, s in enumerate(sg):
            A, B, Cy, _ = family.matrices_at(s)
            Ad, Bd = c2d_zoh(A, B, self.sample_time)
            Cp = Cy[rows]
            Ac, Bc, Cc, Dc = self.linear_controller(s)
            top = np.hstack([Ad + Bd @ Dc @ Cp, Bd @ Cc])
            bot = np.hstack([Bc @ Cp, Ac])
            rad[k] = np.max(np.abs(np.linalg.eigvals(np.vstack([top, bot]))))
        on = np.array([np.min(np.abs(self.lqr.grid - s)) < 1e-9 for s in sg])
        return StabilityReport(sg, rad, on)
