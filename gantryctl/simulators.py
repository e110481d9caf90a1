"""One simulator interface for the rigid crane, the reduced plant and the full-FE crane.

Every simulator is built from parameters and offers

* ``initial_state(Initial(...))``: the crane (and frame) state to start from;
* ``advance(state, t1, u)``: integrate from ``state.t`` to ``t1`` [s] with the drive
  command ``u`` held;
* ``measure(state, names)``: named measurements (:mod:`gantryctl.controllers.base` lists
  the names; the same from every simulator);
* ``run(initial, t_end, *, inputs=... | controller=..., sample_time=Ts, sensors=...,
  noise=..., seed=...)`` returning a :class:`~gantryctl.result.SimulationResult`.

A controller is any callable ``(t, y) -> u`` called at ``t_k = k Ts`` under zero-order hold
(``y`` ordered as ``sensors``); the simulators import no controller. Between samples the
rigid and reduced simulators roll their compiled step inside CasADi (``mapaccum``), with no
Python per integration step.

Open-loop inputs are callables ``u(t)`` of the command. A callable that has a
``switch_times`` attribute (a bang-bang force, a shaped command) is piecewise constant
between those times: a step that contains a switch is split there, so a switch off the
time grid is integrated exactly. Other callables are taken as smooth and sampled at the
RK4 stage times (one-sided at the step ends), as the thesis drives are; the reduced
simulator holds them over each step.
"""

from __future__ import annotations

import abc
import dataclasses
import math

import casadi as ca
import numpy as np

from . import __version__
from .drives import drive_law, drive_parameters, plant_mode, symbolic_drive
from .eom import CraneParams, build_crane_model, rigid_field, static_stretch
from .errors import GantryError, SimulationError, check_finite, check_nonnegative, check_positive
from .guards import check_result, check_run_size, check_swing_step
from .integrate import RK4_STAGE_SAMPLE, rk_step
from .params import Drive, Initial
from .result import SimulationResult, params_hash

__all__ = ["SimState", "Simulator", "RigidCrane", "ReducedCrane", "MEMORY_LIMIT_BYTES", "switch_times_of"]

#: Largest result a run may allocate before it is refused (see ``record_every``) [bytes].
MEMORY_LIMIT_BYTES = 4 * 2**30

_CRANE_NAMES = ("x_T", "theta", "phi", "delta")
_EPS = 1e-9  # relative tolerance on time-grid comparisons (of dt)
_SEGMENT = 20000  # longest open-loop stretch integrated in one piece [steps]


@dataclasses.dataclass
class SimState:
    """The state of a simulator at one time.

    Parameters
    ----------
    t : float
        Time [s].
    x : numpy.ndarray
        The simulator's state vector (crane coordinates and rates; modal coordinates for
        the reduced plant; the full-FE simulator adds ``frame``).
    frame : object, optional
        The full-FE simulator's frame state (displacement, velocity, acceleration).
    command : float, optional
        The drive command held over the last step (recorded with the state).
    pending : tuple, optional
        Full-FE simulator stopped at an input switch inside a step: the step's start
        time and the input before the switch (the step is finished, split, by the next
        advance).
    """

    t: float
    x: np.ndarray
    frame: object = None
    command: float = 0.0
    pending: tuple = None


def switch_times_of(inputs, t_end):
    """The switch times of a piecewise-constant input inside ``(0, t_end)`` [s].

    Parameters
    ----------
    inputs : callable
        Input function; its ``switch_times`` attribute (a sequence of times [s] or a
        callable returning one) marks it as piecewise constant.
    t_end : float
        End of the run [s].

    Returns
    -------
    numpy.ndarray
        Sorted unique times, empty for a smooth input.
    """
    st = getattr(inputs, "switch_times", None)
    if st is None:
        return np.zeros(0)
    st = st() if callable(st) else st
    st = np.unique(np.asarray(st, dtype=float).ravel())
    if not np.all(np.isfinite(st)):
        raise GantryError("switch times must be finite", field="inputs.switch_times", value=st.tolist())
    return st[(st > 0.0) & (st < t_end)]


class Simulator(abc.ABC):
    """Common run loop of the rigid, reduced and full-FE simulators.

    Subclasses set ``dt``, ``drive``, ``crane``, ``state_names``, ``output_names`` and
    ``length`` and implement :meth:`initial_state`, :meth:`_steps`, :meth:`measure` and
    :meth:`_outputs`.
    """

    dt: float
    drive: Drive
    crane: CraneParams
    state_names: tuple
    output_names: tuple
    length: float
    kind = "simulator"

    # -- the interface --------------------------------------------------------------------
    @property
    def input_names(self):
        """The command input of the drive (``("f_x",)``, ``("a_x",)`` or ``("v_x",)``)."""
        return (self.drive.input_name,)

    @abc.abstractmethod
    def initial_state(self, initial: Initial) -> SimState:
        """The state at ``t = 0`` described by ``initial``.

        Parameters
        ----------
        initial : Initial
            Trolley position, swing, stretch and frame start.
        """

    @abc.abstractmethod
    def measure(self, state: SimState, names) -> np.ndarray:
        """Measurements at one state.

        Parameters
        ----------
        state : SimState
            Current state.
        names : sequence of str
            Measurement names (from ``output_names``).
        """

    def advance(self, state: SimState, t1, u):
        """Integrate from ``state.t`` to ``t1`` with the command ``u`` held.

        Parameters
        ----------
        state : SimState
            Start state (not modified).
        t1 : float
            End time [s], >= ``state.t``.
        u : float
            Drive command (``input_names[0]``).

        Returns
        -------
        SimState
        """
        u = self._check_command(u, state.t)
        new, _ = self._segment(state, float(t1), lambda t: u, record=False)
        return new

    def run(self, initial, t_end, *, inputs=None, controller=None, sample_time=None, sensors=None, noise=None,
            seed=None, record_every=1, energy=False):
        """Simulate from ``initial`` to ``t_end`` open loop or with a controller in the loop.

        Parameters
        ----------
        initial : Initial or SimState
            Start.
        t_end : float
            End time [s] (rounded to the time grid).
        inputs : callable, optional
            Open-loop command ``inputs(t)`` (see the module notes on ``switch_times``);
            default zero.
        controller : callable, optional
            Feedback ``controller(t, y) -> u`` (``y`` ordered as ``sensors``); called at
            ``k * sample_time`` and held. Its ``reset()`` is called first if it has one.
        sample_time : float, optional
            Controller sample time [s], > 0; default ``controller.sample_time``.
        sensors : sequence of str, optional
            Measurements passed to the controller; default ``controller.sensors``.
        noise : dict, optional
            ``{sensor: standard deviation}`` of white Gaussian measurement noise (SI units
            of the sensor), drawn from ``numpy.random.default_rng(seed)``.
        seed : int, optional
            Seed of the noise generator.
        record_every : int, optional
            Record every n-th time step (decimation for long runs).
        energy : bool, optional
            Record the total mechanical energy ``energy`` [J].

        Returns
        -------
        SimulationResult
            ``info["truncated"]`` is True (with ``info["message"]``) if the trolley
            reached the end of the top beam before ``t_end``.
        """
        t_end = check_positive("t_end", t_end, unit="s")
        dt = self.dt
        nst = int(round(t_end / dt))
        if nst < 1:
            raise GantryError("end time shorter than one step", field="t_end", value=t_end, expected=f">= dt = {dt}")
        every = _positive_int("record_every", record_every)
        n_rec = nst // every + 1
        n_sig = len(self.state_names) + len(self.output_names) + 2
        need = n_rec * n_sig * 8
        if need > MEMORY_LIMIT_BYTES:
            raise GantryError(f"the result would need {need / 2**30:.1f} GiB", field="t_end", value=t_end,
                              expected=f"a result under {MEMORY_LIMIT_BYTES / 2**30:.0f} GiB: a shorter run or "
                                       f"record_every >= {math.ceil(need / MEMORY_LIMIT_BYTES) * every}")
        if inputs is not None and controller is not None:
            raise GantryError("give inputs or a controller, not both", field="inputs", value="both",
                              expected="inputs=... (open loop) or controller=... (closed loop)")
        state = self.initial_state(initial) if isinstance(initial, Initial) else initial
        if not isinstance(state, SimState):
            raise GantryError("initial must be an Initial or a SimState", field="initial",
                              value=type(initial).__name__, expected="Initial(x_T=...)")
        t_end = nst * dt
        rec = _Recorder(self, every)
        info = {"simulator": self.kind, "dt": dt, "t_end": t_end, "record_every": every,
                "drive": dataclasses.asdict(self.drive), "crane": dataclasses.asdict(self.crane),
                "gantryctl": __version__, **self._info()}
        try:
            if controller is None:
                fn = _open_loop(inputs, self)
                switches = switch_times_of(inputs, t_end) if inputs is not None else np.zeros(0)
                info["switch_times"] = switches.tolist()
                state = rec.start(self._prepare(state, fn(_EPS * dt)))
                # segments of at most _SEGMENT steps: the rows of a segment are held until it
                # ends, so long runs keep their memory flat (bounds on the grid: same numbers)
                grid = np.arange(1, int(nst // _SEGMENT) + 1) * (_SEGMENT * dt)
                for tb in np.unique(np.concatenate([switches, grid[grid < t_end], [t_end]])):
                    state, rows = self._segment(state, float(tb), fn, record=True)
                    rec.add(rows)
            else:
                state = self._closed_loop(state, t_end, controller, sample_time, sensors, noise, seed, rec, info)
        except _Truncated as tr:
            rec.add(tr.rows)
            info["truncated"] = True
            info["message"] = tr.message
        info.setdefault("truncated", False)
        # finite, and the elastic cable in tension (a slack cable ends the run, marked)
        return check_result(rec.result(info, energy))

    def _prepare(self, state, u0):
        """The state to start from once the first command ``u0`` is known (the full-FE
        simulator computes the frame's initial acceleration with it)."""
        return state

    # -- closed loop ----------------------------------------------------------------------
    def _closed_loop(self, state, t_end, controller, sample_time, sensors, noise, seed, rec, info):
        if not callable(controller):
            raise GantryError("the controller must be callable", field="controller",
                              value=type(controller).__name__, expected="controller(t, y) -> u")
        Ts = sample_time if sample_time is not None else getattr(controller, "sample_time", None)
        if Ts is None:
            raise GantryError("no sample time", field="sample_time", value=None,
                              expected="sample_time=Ts [s] or a controller with a sample_time attribute")
        Ts = check_positive("sample_time", Ts, unit="s")
        self._check_sample_time(Ts)
        names = tuple(sensors if sensors is not None else getattr(controller, "sensors", ()))
        if not names:
            raise GantryError("no sensors", field="sensors", value=names,
                              expected="a sequence of measurement names: " + ", ".join(self.output_names))
        bad = [n for n in names if n not in self.output_names]
        if bad:
            raise GantryError("unknown sensor", field="sensors", value=bad[0],
                              expected="one of " + ", ".join(self.output_names))
        want = getattr(controller, "inputs", None)
        if want is not None and tuple(want) != self.input_names:
            raise GantryError("the controller drives another input than the simulator's drive",
                              field="controller.inputs", value=tuple(want),
                              expected=f"{self.input_names} (a Drive(kind=...) to match)")
        sigma = np.zeros(len(names))
        for k, v in (noise or {}).items():
            if k not in names:
                raise GantryError("noise on a signal that is not measured", field="noise", value=k,
                                  expected="one of the sensors " + ", ".join(names))
            sigma[names.index(k)] = check_nonnegative(f"noise.{k}", v)
        rng = np.random.default_rng(seed)
        if hasattr(controller, "reset"):
            controller.reset()
        info.update(sample_time=Ts, sensors=list(names), noise={k: float(v) for k, v in (noise or {}).items()},
                    seed=seed, controller=type(controller).__name__)
        # a tiny sample time would run for hours: refuse it by its cost, as a run size
        check_run_size(t_end, Ts, 2 + len(names), field="t_end", dt_field="sample_time")
        n_samples = int(math.ceil(t_end / Ts - _EPS))
        dt = self.dt
        # a sample time on the time grid from a state on it: each sample is ``kk`` whole steps
        # with the command held (no splitting), taken by the simulator's fast held-input path
        kk = int(round(Ts / dt))
        on_grid = (kk >= 1 and abs(Ts / dt - kk) <= _EPS * max(kk, 1) and state.pending is None
                   and abs(state.t / dt - round(state.t / dt)) <= _EPS)
        k_start = int(round(state.t / dt))
        noisy = bool(sigma.any())
        measure, check = self.measure, self._check_command
        for j in range(n_samples):
            t = j * Ts
            y = measure(state, names)
            if noisy:
                y = y + sigma * rng.standard_normal(y.size)
            u = controller(t, y)
            u = u if type(u) is float and math.isfinite(u) else check(u, t)
            if j == 0:
                state = rec.start(self._prepare(state, u))
            if on_grid and (k_start + (j + 1) * kk) * dt <= t_end * (1 + _EPS):
                state, rows = self._steps_held(state, k_start + j * kk, kk, u)
            else:
                state, rows = self._segment(state, min((j + 1) * Ts, t_end), lambda tt, u=u: u, record=True)
            rec.add(rows)
        return state

    def _steps_held(self, state, k0, n, u):
        """``n`` whole steps from grid index ``k0`` with the command ``u`` held (recorded)."""
        return self._steps(state, k0, n, lambda t: u, True)

    def _check_sample_time(self, Ts):
        """Subclasses that cannot split steps refuse sample times off the grid."""

    def _check_command(self, u, t):
        a = np.asarray(u, dtype=float).ravel() if not isinstance(u, (float, int)) else np.array([float(u)])
        if a.size != 1:
            raise GantryError("the controller returned the wrong number of inputs", field="controller",
                              value=f"{a.size} values at t = {t:.6g} s", expected=f"1 ({self.input_names[0]})")
        if not np.isfinite(a[0]):
            raise GantryError("the controller returned a non-finite input", field=f"controller.{self.input_names[0]}",
                              value=f"{a[0]} at t = {t:.6g} s", expected="a finite number")
        return float(a[0])

    # -- stepping on the grid -------------------------------------------------------------
    def _segment(self, state, t_b, fn, *, record):
        """Integrate to ``t_b`` on the time grid, splitting the first and last steps if needed.

        Returns the new state and the recorded rows (grid points in ``(t_a, t_b]``).
        """
        dt = self.dt
        t_a = state.t
        if t_b < t_a - _EPS * dt:
            raise GantryError("cannot integrate backwards", field="t1", value=t_b, expected=f">= {t_a}")
        k_a = t_a / dt
        rows = []
        # a partial step up to the next grid point
        k_next = math.floor(k_a + _EPS) + 1
        if abs(k_a - round(k_a)) > _EPS:
            t_g = k_next * dt
            h = min(t_g, t_b) - t_a
            if h > _EPS * dt:
                state = self._partial(state, h, fn)
                if abs(state.t - t_g) <= _EPS * dt:
                    state.t = t_g
                    rows.append(self._row(state))
            t_a = state.t
        # whole steps
        k0 = int(round(t_a / dt)) if abs(t_a / dt - round(t_a / dt)) <= _EPS else None
        if k0 is not None:
            k1 = math.floor(t_b / dt + _EPS)
            if k1 > k0:
                state, r = self._steps(state, k0, k1 - k0, fn, record)
                rows.extend(r)
        # a partial step from the last grid point to t_b
        h = t_b - state.t
        if h > _EPS * dt:
            state = self._partial(state, h, fn)
        state.t = t_b if abs(state.t - t_b) <= _EPS * dt else state.t
        return state, rows

    @abc.abstractmethod
    def _steps(self, state, k0, n, fn, record):
        """``n`` whole steps from grid index ``k0``; returns the state and recorded rows."""

    @abc.abstractmethod
    def _partial(self, state, h, fn):
        """One step of length ``h < dt`` (not recorded)."""

    @abc.abstractmethod
    def _row(self, state):
        """The recorded row of one state."""

    @abc.abstractmethod
    def _outputs(self, R, cmd, energy):
        """(outputs (n, n_y), names) from the recorded rows ``R`` (the state first, then any
        extra recorded values) and the commands of the steps that ended at each row."""

    def _info(self):
        return {}

class _RolledSimulator(Simulator):
    """A simulator whose steps are one compiled step Function rolled over many steps: the
    rigid and the reduced crane (the full-FE crane has its own native loop)."""

    #: A tiered process (``gantryctl demo`` on a fresh cache) interprets the step instead of
    #: compiling it (the library is compiled after the process, see ``defer`` of
    #: :func:`gantryctl.compiled.library`): only where the interpreted roll is cheap and
    #: gives the compiled one's numbers bit for bit.
    _defer_compile = False

    def _first_off_beam(self, X):
        """Index of the first state in ``X`` (rows) with the trolley off the top beam, or None."""
        L = self.length
        if L is None:
            return None
        if X.shape[0] == 1:
            return None if -1e-9 * L <= X[0, 0] <= L * (1 + 1e-9) else 0
        xT = X[:, 0]
        if xT.min() >= -1e-9 * L and xT.max() <= L * (1 + 1e-9):  # the common case, without an index search
            return None
        off = np.flatnonzero((xT < -1e-9 * L) | (xT > L * (1 + 1e-9)))
        return int(off[0]) if off.size else None

    def _native_roll(self):
        """The compiled roll of :meth:`_roll_step` (:class:`~gantryctl.coupled.NativeRoll`), or None.

        One roll per structure (:meth:`_structure`) and thread, shared by every simulator
        of that structure: the parameters (:meth:`_roll_params`) are an input of the
        compiled step, so a new payload or drive limit compiles and builds nothing.
        """
        nr = getattr(self, "_nroll", None)
        if nr is None:
            from .coupled import NativeRoll, shared

            nr = False
            if self.compile:
                nr = shared(("roll",) + self._structure(),
                            lambda: NativeRoll(self._roll_step(), f"gantry_{self.kind}_step",
                                               defer=self._defer_compile))
            self._nroll = nr = nr if nr and nr.native else False
        return nr or None

    @abc.abstractmethod
    def _structure(self):
        """What the compiled step depends on besides its parameters (a hashable tuple)."""

    @abc.abstractmethod
    def _roll_step(self):
        """The one-step Function ``(x, c, h, pv) -> x_next`` the rolled steps repeat."""

    @abc.abstractmethod
    def _param_vector(self):
        """The numbers of ``pv``: crane (and modal) parameters, then the finite drive limits."""

    def _roll_params(self):
        """The parameter vector ``pv`` of :meth:`_roll_step` (cached)."""
        pv = getattr(self, "_pv", None)
        if pv is None:
            pv = self._pv = np.ascontiguousarray(self._param_vector(), dtype=float)
        return pv

    def _step_function(self):
        """The step ``(x, c, h) -> x_next`` with the parameters as constants (interpreted path)."""
        if self._step1 is None:
            from .coupled import shared

            S = shared(("step",) + self._structure(), self._roll_step, per_thread=False)
            x, c, h = (ca.MX.sym(n, S.size1_in(i)) for i, n in enumerate(("x", "c", "h")))
            self._step1 = ca.Function(f"{self.kind}_step", [x, c, h], [S(x, c, h, ca.DM(self._roll_params()))])
        return self._step1

    def _roll_rows(self, roll, x, C, k0, n, cmd_row):
        """Rows of ``n`` rolled steps from grid index ``k0`` (chunks of 1000 steps): the
        last state and an array ``(n, n_x + 1)`` of the states and their commands."""
        dt = self.dt
        rows = []
        blocks = []
        k = 0
        nr = self._native_roll()
        while k < n:
            m = min(1000, n - k)
            X = nr(x, C[:, k:k + m], dt, self._roll_params()) if nr is not None else \
                np.asarray(roll(m)(x, C[:, k:k + m], dt)).T
            if not np.isfinite(X).all():
                i = int(np.argmax(~np.all(np.isfinite(X), axis=1)))
                raise SimulationError("the state became non-finite", field="state",
                                      value=f"t = {(k0 + k + i + 1) * dt:.6g} s", expected="finite states")
            R = np.empty((m, X.shape[1] + 1))
            R[:, :-1] = X
            R[:, -1] = cmd_row[k:k + m]
            i = self._first_off_beam(X)
            if i is not None:
                for B in blocks:
                    rows.extend(B)
                raise _Truncated([*rows, *R[:i]], f"the trolley reached the end of the top beam "
                                                  f"(x_T = {X[i, 0]:.4g} m, 0..{self.length:g} m) at "
                                                  f"t = {(k0 + k + i + 1) * dt:.6g} s")
            blocks.append(R)
            x = R[-1, :-1]
            k += m
        if not blocks:
            return x, np.zeros((0, np.size(x) + 1))
        return x, (blocks[0] if len(blocks) == 1 else np.vstack(blocks))


class _Truncated(Exception):
    def __init__(self, rows, message):
        super().__init__(message)
        self.rows = list(rows)
        self.message = message


class _Recorder:
    """The record of every ``every``-th grid state, streamed: memory grows with the
    recorded samples only (a row is the state at ``t_k+1`` and the command held over
    ``[t_k, t_k+1)``). Blocks of rows are taken apart with array indexing, not row by row."""

    def __init__(self, sim, every):
        self.sim, self.every = sim, every
        self.blocks, self.left, self.held = [], [], []
        self.count = 0
        self.pending = False

    def start(self, state):
        self.blocks = [np.asarray(self.sim._row(state)[:-1], dtype=float)[None, :]]
        self.left, self.held = [np.array([np.nan])], []  # the start's left command: the first held one
        self.pending = True
        return state

    def add(self, rows):
        if type(rows) is np.ndarray and rows.ndim == 2 and rows.shape[0] == 1:
            return self._add1(rows[0])
        R = np.asarray(rows, dtype=float)
        if R.size == 0:
            return
        R = R.reshape(-1, R.shape[-1])
        n = R.shape[0]
        if n == 1:
            return self._add1(R[0])
        c = R[:, -1]
        if self.pending:  # the command held from the last recorded time on
            self.held.append(c[:1].copy())
            if np.isnan(self.left[0][0]):
                self.left[0] = c[:1].copy()
        if self.every == 1:  # every row recorded: no index arithmetic
            self.count += n
            self.blocks.append(R[:, :-1])
            self.left.append(c)
            self.held.append(c[1:])
            self.pending = True
            return
        rec = np.flatnonzero((np.arange(self.count + 1, self.count + n + 1) % self.every) == 0)
        self.count += n
        if rec.size:
            self.blocks.append(R[rec, :-1])
            self.left.append(c[rec])  # outputs at t_k: the command of the step that ended there
            nxt = rec + 1
            self.held.append(c[nxt[nxt < n]])
            self.pending = bool(nxt[-1] >= n)
        else:
            self.pending = False

    def _add1(self, r):
        """One row (a controller's sample at Ts = dt): plain Python is cheaper than arrays."""
        c = r.item(-1)
        self.count += 1
        if self.pending:
            self.held.append(c)
            if math.isnan(self.left[0].item(0)):
                self.left[0] = np.array([c])
        self.pending = self.count % self.every == 0
        if self.pending:
            self.blocks.append(r[:-1])
            self.left.append(c)

    def result(self, info, energy):
        sim = self.sim
        R = np.vstack(self.blocks)
        left = _flat(self.left)
        left[np.isnan(left)] = 0.0
        held = _flat(self.held + ([left[-1:]] if self.pending else []))
        time = np.arange(R.shape[0]) * sim.dt * self.every
        outputs, out_names = sim._outputs(R, left, energy)
        X = R[:, :len(sim.state_names)]
        return SimulationResult(time, X.T, outputs.T, held[None, :], sim.state_names, out_names,
                                sim.input_names, info)


def _flat(parts):
    """One float array of a list of floats and arrays (the recorder's commands)."""
    if all(type(v) is float for v in parts):
        return np.array(parts, dtype=float)
    out = []
    for v in parts:
        if type(v) is float:
            out.append(v)
        else:
            out.extend(np.ravel(v).tolist())
    return np.array(out, dtype=float)


def _positive_int(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise GantryError("must be a positive integer", field=name, value=v, expected=">= 1")
    return int(v)


def _open_loop(inputs, sim):
    if inputs is None:
        return lambda t: 0.0
    if not callable(inputs):
        raise GantryError("inputs must be a function of time", field="inputs", value=type(inputs).__name__,
                          expected=f"inputs(t) -> {sim.input_names[0]}")

    def fn(t):
        v = inputs(t)
        v = float(v[0]) if isinstance(v, (tuple, list, np.ndarray)) else float(v)
        if not math.isfinite(v):
            raise GantryError("the input is not finite", field="inputs", value=f"{v} at t = {t:.6g} s",
                              expected="finite values")
        return v

    values = getattr(inputs, "values", None)
    if callable(values):  # a drive that evaluates many times at once (drives.BangBang, ...)
        def vector(t):
            v = np.asarray(values(t), dtype=float)
            if v.shape != np.shape(t):
                raise GantryError("inputs.values(t) must return one value per time", field="inputs",
                                  value=v.shape, expected=str(np.shape(t)))
            bad = np.flatnonzero(~np.isfinite(v.ravel()))
            if bad.size:
                i = int(bad[0])
                raise GantryError("the input is not finite", field="inputs",
                                  value=f"{v.ravel()[i]} at t = {np.ravel(t)[i]:.6g} s", expected="finite values")
            return v

        fn.vector = vector
    return fn


def _stage_values(fn, t0, n, h):
    """Commands at the RK4 stage times of ``n`` steps from ``t0``: one-sided at the ends."""
    eps = _EPS * h
    t = t0 + np.arange(n) * h
    vector = getattr(fn, "vector", None)
    if vector is not None:  # one call for every stage of the segment (no Python per step)
        return vector(np.stack([t + eps, t + 0.5 * h, t + h - eps]))
    return np.array([[fn(a), fn(b), fn(c)] for a, b, c in zip((t + eps).tolist(), (t + 0.5 * h).tolist(),
                                                              (t + h - eps).tolist())]).T


# ----------------------------------------------------------------------------------------
# rigid crane
# ----------------------------------------------------------------------------------------
class RigidCrane(_RolledSimulator):
    """Trolley and (rigid or elastic) spherical pendulum on a rigid frame.

    Parameters
    ----------
    crane : CraneParams
        Trolley, cable and payload.
    dt : float
        Time step [s] (RK4).
    drive : Drive, optional
        Drive command and limits (default: the thesis' force drive).
    planar : bool, optional
        Swing in the x-y plane only.
    rigid_cable : bool, optional
        Inextensible cable.
    length : float, optional
        Top-beam length [m]: a run stops (truncated) when the trolley leaves ``[0, length]``.
    compile : bool, optional
        Roll the steps between samples in compiled code (one native call a sample, any
        number of steps; cached on disk). False keeps CasADi's interpreted ``mapaccum``.
    """

    kind = "rigid"
    # its RK4 step has ~2600 SX instructions: a 15 s run interprets in ~0.1-0.3 s, bit
    # for bit the compiled numbers (the same operations in the same order), against two
    # gcc runs (step, post) per structure that a fresh demo would wait for
    _defer_compile = True

    def __init__(self, crane, dt, *, drive=None, planar=False, rigid_cable=False, length=None, compile=True):
        if not isinstance(crane, CraneParams):
            raise GantryError("must be a CraneParams", field="crane", value=type(crane).__name__)
        self.crane = crane
        self.drive = Drive() if drive is None else drive
        self.dt = check_positive("dt", dt, unit="s")
        from .coupled import rk4_dt_limit

        mode = plant_mode(self.drive)
        lim = rk4_dt_limit(crane, rigid_cable, mode)
        if self.dt > lim:
            raise GantryError("time step too large for RK4 on the crane's fastest mode", field="dt", value=self.dt,
                              expected=f"dt <= {lim:.4g} s for these crane parameters")
        self.planar, self.rigid_cable = bool(planar), bool(rigid_cable)
        self.compile = bool(compile)
        self.length = None if length is None else check_positive("length", length, unit="m")
        self.model = build_crane_model(rigid_field(), rigid_cable=rigid_cable, planar=planar, trolley=mode)
        cm = self.model
        self.p = cm.pack_params(crane)
        self.ps = cm.pack_support()
        self.state_names = cm.crane_state_names
        self._ixd = self.state_names.index("x_T_dot")
        self.output_names = self.state_names + ("x_T_ddot", "f_drive", "cp_x", "cp_y", "cp_z")
        self._rolls = {}
        self._step1 = None
        self._state_idx = {}

    def _info(self):
        return {"planar": self.planar, "rigid_cable": self.rigid_cable, "length": self.length}

    def initial_state(self, initial: Initial):
        """The crane at rest-swing at ``initial`` (the frame start does not apply).

        Parameters
        ----------
        initial : Initial
            Trolley position, swing, stretch.

        Returns
        -------
        SimState
        """
        if self.drive.kind == "force":  # a free trolley: the step must resolve the swing
            check_swing_step(self.crane, self.dt, initial.theta, initial.phi)
        return SimState(0.0, crane_state(self.state_names, self.crane, initial, self.rigid_cable))

    def measure(self, state, names):
        """Measurements at one state (``cp_*`` are zero on a rigid frame).

        Parameters
        ----------
        state : SimState
            Current state.
        names : sequence of str
            Measurement names.

        Returns
        -------
        numpy.ndarray
        """
        idx = self._state_idx.get(names) if isinstance(names, tuple) else None
        if idx is None and isinstance(names, tuple):
            idx = self._state_idx[names] = (np.array([self.state_names.index(n) for n in names])
                                            if all(n in self.state_names for n in names) else False)
        if idx is not None and idx is not False:  # states measured directly
            return state.x[idx]
        vals = dict(zip(self.state_names, state.x))
        out = []
        for n in names:
            if n in vals:
                out.append(vals[n])
            elif n in ("cp_x", "cp_y", "cp_z"):
                out.append(0.0)
            else:  # x_T_ddot, f_drive: from the equations at the held command
                out.append(self._derived(state.x[None, :], np.array([state.command]))[n][0])
        return np.array(out, dtype=float)

    # -- compiled steps -------------------------------------------------------------------
    def _structure(self):
        return ("rigid", self.model, self.drive.kind, drive_parameters(self.drive)[0])

    def _param_vector(self):
        return np.concatenate([self.p, self.ps, drive_parameters(self.drive)[1]])

    def _split_params(self, pv):
        """``(p, ps, drive)`` of a symbolic parameter vector."""
        n_p, n_s = self.p.size, self.ps.size
        return pv[:n_p], pv[n_p:n_p + n_s], symbolic_drive(self.drive, pv[n_p + n_s:])

    def _roll_step(self):
        """RK4 with the drive law at the step start: ``(x, c (3 stages), h, pv) -> x_next``."""
        cm = self.model
        x, c, h = ca.SX.sym("x", cm.n_x), ca.SX.sym("c", 3), ca.SX.sym("h")
        pv = ca.SX.sym("pv", self._roll_params().size)
        p, ps, drive = self._split_params(pv)
        v = x[self._ixd]
        u = [ca.vertcat(drive_law(drive, c[i], v, h, fmin=ca.fmin, fmax=ca.fmax), 0, 0) for i in range(3)]
        x_next = rk_step(lambda xx, i: cm.rhs(xx, u[RK4_STAGE_SAMPLE[i]], p, ps)[0], x, h)
        return ca.Function("rigid_step", [x, c, h, pv], [x_next])

    def _post_map(self):
        """Compiled ``(x; command) -> (x_T_ddot, f_drive, applied input, energy)`` over rows."""
        from .coupled import NativeMap, shared

        def build():
            cm = self.model
            r, pv, h = ca.SX.sym("r", cm.n_x + 1), ca.SX.sym("pv", self._roll_params().size), ca.SX.sym("h")
            p, ps, drive = self._split_params(pv)
            x = r[:cm.n_x]
            u0 = drive_law(drive, r[cm.n_x], x[self._ixd], h, fmin=ca.fmin, fmax=ca.fmax)
            xd, fd = cm.rhs(x, ca.vertcat(u0, 0, 0), p, ps)
            out = ca.vertcat(xd[self._ixd], fd, u0, cm.total_energy(x, p, ps))
            return NativeMap(ca.Function("rigid_post", [r, pv, h], [out]), "gantry_rigid_post", self.compile,
                             defer=self._defer_compile)

        return shared(("post", self.compile) + self._structure(), build)

    def _roll(self, n):
        fun = self._rolls.get(n)
        if fun is None:
            F = self._step_function()
            x, C, h = ca.MX.sym("x", self.model.n_x), ca.MX.sym("C", 3, n), ca.MX.sym("h")
            fun = ca.Function("rigid_roll", [x, C, h], [F.mapaccum(n)(x, C, ca.repmat(h, 1, n))])
            if len(self._rolls) > 16:
                self._rolls.pop(next(iter(self._rolls)))
            self._rolls[n] = fun
        return fun

    def _steps(self, state, k0, n, fn, record):
        C = _stage_values(fn, k0 * self.dt, n, self.dt)
        x, rows = self._roll_rows(self._roll, state.x, C, k0, n, C[0])
        new = SimState((k0 + n) * self.dt, x.copy())
        new.command = float(C[2, -1])
        return new, rows

    def _steps_held(self, state, k0, n, u):
        nr = self._native_roll() if n == 1 else None
        if nr is not None:  # one step a sample: the shortest path
            X = nr.step1(state.x, u, self.dt, self._roll_params())
            L = self.length
            if math.isfinite(X.sum()) and (L is None or -1e-9 * L <= X[0, 0] <= L * (1 + 1e-9)):
                row = np.empty((1, X.shape[1] + 1))
                row[0, :-1] = X[0]
                row[0, -1] = u
                new = SimState((k0 + 1) * self.dt, row[0, :-1].copy())
                new.command = u
                return new, row
        C = np.full((3, n), u)
        x, rows = self._roll_rows(self._roll, state.x, C, k0, n, C[0])
        new = SimState((k0 + n) * self.dt, x.copy())
        new.command = u
        return new, rows

    def _partial(self, state, h, fn):
        t = state.t
        c = np.array([fn(t + _EPS * h), fn(t + 0.5 * h), fn(t + h - _EPS * h)])
        x = np.asarray(self._step_function()(state.x, c, h)).ravel()
        new = SimState(t + h, x)
        new.command = float(c[2])
        return new

    def _row(self, state):
        return np.append(state.x, state.command)

    def _derived(self, X, cmd):
        """``x_T_ddot`` [m/s^2], ``f_drive`` [N], the applied input and the energy [J] at
        states ``X`` under commands ``cmd``."""
        Y = self._post_map()(np.column_stack([X, cmd]), self._roll_params(), self.dt)
        return {"x_T_ddot": Y[:, 0], "f_drive": Y[:, 1], "applied": Y[:, 2], "energy": Y[:, 3]}

    def _outputs(self, X, cmd, energy):
        d = self._derived(X, cmd)
        n = X.shape[0]
        outs = [X, d["x_T_ddot"][:, None], d["f_drive"][:, None], np.zeros((n, 3))]
        names = self.output_names
        if energy:
            outs.append(d["energy"][:, None])
            names = names + ("energy",)
        return np.hstack(outs), names


def frame_hash(frame):
    """:func:`~gantryctl.result.params_hash` of a frame, computed once per frame object.

    A frame is frozen (its assembly is cached on it the same way); hashing its arrays
    took ~4 ms of every short run of a sweep.

    Parameters
    ----------
    frame : Frame
        The frame.

    Returns
    -------
    str
    """
    h = frame.__dict__.get("_params_hash")
    if h is None:
        h = params_hash(frame)
        object.__setattr__(frame, "_params_hash", h)  # a cache on the frozen frame, not a field
    return h


def crane_state(names, crane, initial: Initial, rigid_cable):
    """The crane state vector (in ``names`` order) of an :class:`Initial` at rest.

    Parameters
    ----------
    names : sequence of str
        Crane state names (``x_T, theta[, phi][, delta], x_T_dot, ...``).
    crane : CraneParams
        For the static stretch.
    initial : Initial
        Initial values.
    rigid_cable : bool
        Inextensible cable (no ``delta``).

    Returns
    -------
    numpy.ndarray
    """
    vals = {"x_T": initial.x_T, "theta": initial.theta, "phi": initial.phi, "x_T_dot": initial.x_T_dot}
    if "phi" not in names and initial.phi != 0.0:
        raise GantryError("a planar model has no out-of-plane swing", field="initial.phi", value=initial.phi,
                          expected="0")
    if not rigid_cable:
        d = static_stretch(crane) if initial.delta == "static" else float(initial.delta)
        if d <= -crane.l_p:
            raise GantryError("initial stretch makes the cable length non-positive", field="initial.delta",
                              value=d, expected=f"> {-crane.l_p} m")
        vals["delta"] = d
    return np.array([vals.get(n, 0.0) for n in names], dtype=float)


# ----------------------------------------------------------------------------------------
# reduced plant
# ----------------------------------------------------------------------------------------
class ReducedCrane(_RolledSimulator):
    """The crane on the modally reduced frame (:class:`~gantryctl.reduce.ReducedPlant`).

    Parameters
    ----------
    plant : ReducedPlant
        The reduced nonlinear plant; its ``trolley`` mode must match the drive (force for
        a force drive, acceleration otherwise).
    dt : float
        Time step [s].
    drive : Drive, optional
        Drive command and limits (default: force).
    method : {"rk4", "dop853"}, optional
        Fixed-step method.
    jit : bool, optional
        JIT-compile the right-hand side (of the interpreted path).
    compile : bool, optional
        Roll the steps between samples in compiled code (one native call a sample for
        any number of steps; one library per plant structure, cached on disk, whatever
        the parameter values). False keeps CasADi's interpreted ``mapaccum``.

    Notes
    -----
    Open-loop smooth inputs are held over each step (the plant is a sampled-input plant,
    as for MPC); piecewise-constant inputs split their steps at the switches.
    """

    kind = "reduced"

    def __init__(self, plant, dt, *, drive=None, method="rk4", jit=False, compile=True):
        from .reduce import ReducedPlant

        if not isinstance(plant, ReducedPlant):
            raise GantryError("must be a ReducedPlant", field="plant", value=type(plant).__name__)
        self.plant = plant
        self.crane = plant.crane
        self.drive = Drive() if drive is None else drive
        if plant_mode(self.drive) != plant.trolley:
            raise GantryError("the drive does not match the plant's trolley input", field="drive.kind",
                              value=self.drive.kind,
                              expected=f"a plant built with trolley={plant_mode(self.drive)!r}")
        self.dt = check_positive("dt", dt, unit="s")
        self.method, self.jit, self.compile = method, bool(jit), bool(compile)
        self._state_idx = {}
        self.length = plant.basis.length if plant.basis is not None else None
        self.state_names = plant.state_names
        self._ixd = plant.n_q
        outs = list(plant.crane_names) + [f"{n}_dot" for n in plant.crane_names] + ["x_T_ddot", "f_drive"]
        outs += ["cp_x", "cp_y", "cp_z"]
        outs += [o for o in plant.available_outputs if o not in outs]
        self.output_names = tuple(outs)
        self._meas = plant.with_outputs(tuple(o for o in self.output_names if o not in ("x_T_ddot", "f_drive")
                                              and (plant.basis is not None or not o.startswith("cp_"))))
        self._rolls = {}
        self._step1 = None
        w = plant.fastest_frequency()
        from .reduce import _STABILITY

        lim = _STABILITY.get(method, 2.82) / w
        if self.dt > lim:
            raise GantryError(f"time step too large for {method} on the plant's fastest mode "
                              f"({w / (2 * math.pi):.4g} Hz)", field="dt", value=self.dt, expected=f"dt <= {lim:.4g} s")

    def _info(self):
        b = self.plant.basis
        return {"n_modes": self.plant.n_modes, "method": self.method, "planar": self.plant.planar,
                "rigid_cable": self.plant.rigid_cable, "length": self.length,
                "frequencies_hz": [] if b is None else [float(f) for f in b.frequencies_hz],
                "frame": None if b is None else b.frame.name,
                "frame_hash": None if b is None else frame_hash(b.frame)}

    def initial_state(self, initial: Initial):
        """The plant state of ``initial``: frame undeformed (``"rest"``) or in static equilibrium.

        Parameters
        ----------
        initial : Initial
            Trolley position, swing, stretch and frame start (``"static"`` and
            ``"static_vertical"`` both take the static deflection under the hanging
            payload at ``x_T``: the reduced plant's static state has zero swing).

        Returns
        -------
        SimState
        """
        pl = self.plant
        x = np.zeros(pl.n_x)
        xc = crane_state(pl.crane_names + tuple(f"{n}_dot" for n in pl.crane_names), pl.crane, initial,
                         pl.rigid_cable)
        nc = pl.n_c
        x[:nc] = xc[:nc]
        x[pl.n_q:pl.n_q + nc] = xc[nc:]
        if pl.basis is not None and initial.frame != "rest":
            from .linearize import static_equilibrium

            op = static_equilibrium(pl, initial.x_T)  # trimmed: only its frame coordinates are used
            x[nc:pl.n_q] = op.x[nc:pl.n_q]
        return SimState(0.0, x)

    def measure(self, state, names):
        """Measurements at one state.

        Parameters
        ----------
        state : SimState
            Current state.
        names : sequence of str
            Measurement names.

        Returns
        -------
        numpy.ndarray
        """
        idx = self._state_idx.get(tuple(names)) if isinstance(names, tuple) else None
        if idx is None and isinstance(names, tuple):
            idx = self._state_idx[names] = (np.array([self.state_names.index(n) for n in names])
                                            if all(n in self.state_names for n in names) else False)
        if idx is not None and idx is not False:  # states measured directly: no output evaluation
            return state.x[idx]
        y = dict(zip(self._meas.output_names, self._meas.outputs_of(state.x)))
        out = []
        for n in names:
            if n in y:
                out.append(y[n])
            elif n.startswith("cp_"):
                out.append(0.0)
            else:
                out.append(self._derived(state.x[None, :], np.array([state.command]))[n][0])
        return np.array(out, dtype=float)

    def _step_function(self):
        if self._step1 is None:
            step = self.plant.core.step(self.method, self.jit)
            x = ca.MX.sym("x", self.plant.n_x)
            c = ca.MX.sym("c")
            h = ca.MX.sym("h")
            u = ca.vertcat(drive_law(self.drive, c, x[self._ixd], h, fmin=ca.fmin, fmax=ca.fmax), 0, 0)
            self._step1 = ca.Function("reduced_drive_step", [x, c, h], [step(x, u, ca.DM(self.plant.p), h)])
        return self._step1

    def _structure(self):
        return ("reduced", self.plant.core, self.method, self.drive.kind, drive_parameters(self.drive)[0])

    def _param_vector(self):
        return np.concatenate([self.plant.p, drive_parameters(self.drive)[1]])

    def _split_params(self, pv):
        """``(p, drive)`` of a symbolic parameter vector."""
        n_p = self.plant.p.size
        return pv[:n_p], symbolic_drive(self.drive, pv[n_p:])

    def _roll_step(self):
        # the interpreted path's JIT right-hand side cannot be generated as C: build the
        # compiled roll from the plain step (compiling it natively does what JIT did)
        step = self.plant.core.step(self.method, False)
        x, c, h = ca.MX.sym("x", self.plant.n_x), ca.MX.sym("c"), ca.MX.sym("h")
        pv = ca.MX.sym("pv", self._roll_params().size)
        p, drive = self._split_params(pv)
        u = ca.vertcat(drive_law(drive, c, x[self._ixd], h, fmin=ca.fmin, fmax=ca.fmax), 0, 0)
        return ca.Function("reduced_drive_step_c", [x, c, h, pv], [step(x, u, p, h)])

    def _post_map(self):
        """Compiled ``(x; command) -> (applied input, state derivative)`` over rows."""
        from .coupled import NativeMap, shared

        def build():
            pl = self.plant
            r, pv, h = ca.MX.sym("r", pl.n_x + 1), ca.MX.sym("pv", self._roll_params().size), ca.MX.sym("h")
            p, drive = self._split_params(pv)
            x = r[:pl.n_x]
            u0 = drive_law(drive, r[pl.n_x], x[self._ixd], h, fmin=ca.fmin, fmax=ca.fmax)
            out = ca.vertcat(u0, pl.core.rhs(x, ca.vertcat(u0, 0, 0), p))
            return NativeMap(ca.Function("reduced_post", [r, pv, h], [out]), "gantry_reduced_post", self.compile)

        return shared(("post", self.compile) + self._structure(), build)

    def _roll(self, n):
        fun = self._rolls.get(n)
        if fun is None:
            F = self._step_function()
            x, C, h = ca.MX.sym("x", self.plant.n_x), ca.MX.sym("C", 1, n), ca.MX.sym("h")
            fun = ca.Function("reduced_roll", [x, C, h], [F.mapaccum(n)(x, C, ca.repmat(h, 1, n))])
            if len(self._rolls) > 16:
                self._rolls.pop(next(iter(self._rolls)))
            self._rolls[n] = fun
        return fun

    def _steps(self, state, k0, n, fn, record):
        dt = self.dt
        C = np.array([[fn(t) for t in (k0 * dt + np.arange(n) * dt + _EPS * dt).tolist()]])
        x, rows = self._roll_rows(self._roll, state.x, C, k0, n, C[0])
        new = SimState((k0 + n) * dt, x.copy())
        new.command = float(C[0, -1])
        return new, rows

    def _steps_held(self, state, k0, n, u):
        C = np.full((1, n), u)
        x, rows = self._roll_rows(self._roll, state.x, C, k0, n, C[0])
        new = SimState((k0 + n) * self.dt, x.copy())
        new.command = u
        return new, rows

    def _partial(self, state, h, fn):
        c = fn(state.t + _EPS * h)
        new = SimState(state.t + h, np.asarray(self._step_function()(state.x, c, h)).ravel())
        new.command = float(c)
        return new

    def _row(self, state):
        return np.append(state.x, state.command)

    def _derived(self, X, cmd):
        pl = self.plant
        Y = self._post_map()(np.column_stack([X, cmd]), self._roll_params(), self.dt)
        u0, xd = Y[:, 0], Y[:, 1:].T
        xdd = xd[self._ixd]
        if self.drive.kind == "force":
            fd = u0
        else:  # the force the drive must apply: total horizontal momentum of trolley and payload
            fd = reduced_drive_force(pl, X, xd)
        return {"x_T_ddot": xdd, "f_drive": fd, "applied": u0}

    def _outputs(self, X, cmd, energy):
        d = self._derived(X, cmd)
        Y = dict(zip(self._meas.output_names, self._meas.outputs_of(X).T))
        n = X.shape[0]
        cols = []
        for nm in self.output_names:
            if nm in Y:
                cols.append(Y[nm])
            elif nm in d:
                cols.append(d[nm])
            else:
                cols.append(np.zeros(n))
        names = self.output_names
        if energy:
            raise GantryError("energy is not recorded by the reduced simulator", field="energy", value=True,
                              expected="False (use RigidCrane or FECrane for energy balances)")
        return np.column_stack(cols), names


def reduced_drive_force(plant, X, Xd):
    """Drive force [N] a prescribed trolley acceleration needs, on a rigid frame.

    From the horizontal momentum of trolley and payload: ``f = m_T x_T'' + m_p x_p''`` with
    the payload's x acceleration from the swing kinematics (a frame's horizontal reaction at
    the rail is neglected; exact on a rigid frame).

    Parameters
    ----------
    plant : ReducedPlant
        The plant.
    X, Xd : numpy.ndarray
        States ``(n, n_x)`` and state derivatives ``(n_x, n)``.

    Returns
    -------
    numpy.ndarray
    """
    cr = plant.crane
    nm = plant.crane_names
    nq = plant.n_q
    get = lambda name, A, off: A[:, off + nm.index(name)] if name in nm else np.zeros(A.shape[0])  # noqa: E731
    Xd = Xd.T
    th, thd, thdd = get("theta", X, 0), get("theta", X, nq), get("theta", Xd, nq)
    ph, phd, phdd = get("phi", X, 0), get("phi", X, nq), get("phi", Xd, nq)
    de, ded, dedd = get("delta", X, 0), get("delta", X, nq), get("delta", Xd, nq)
    xdd = Xd[:, nq]
    rho = cr.l_p + de
    # x_p = x_T + rho sin(theta) cos(phi): second time derivative
    s, c, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    f = s * cp
    fd = c * cp * thd - s * sp * phd
    fdd = (-s * cp * thd**2 - 2 * c * sp * thd * phd - s * cp * phd**2 + c * cp * thdd - s * sp * phdd)
    xpdd = xdd + dedd * f + 2 * ded * fd + rho * fdd
    return cr.m_T * xdd + cr.m_p * xpdd


# ----------------------------------------------------------------------------------------
# full-FE crane
# ----------------------------------------------------------------------------------------
class FECrane(Simulator):
    """The crane on the full finite-element frame (the coupled Newmark-RK4 scheme).

    Parameters
    ----------
    frame : Frame or FEModel
        The framework (top beam along +x).
    crane : CraneParams
        Trolley, cable and payload.
    dt : float
        Time step [s] (Newmark and RK4).
    drive : Drive, optional
        Drive command and limits (default force).
    flexibility : {"frame", "full"}, optional
        Elastic frame with a rigid (``"frame"``) or elastic (``"full"``) cable (Table 5.5;
        a rigid frame is :class:`RigidCrane`).
    damping : float, optional
        Rayleigh damping ratio of the frame at its two lowest modes [-].
    coupling : {"corrected", "thesis", "iterated"}, optional
        Frame-crane coupling (see :mod:`gantryctl.coupled`).
    planar : bool, optional
        Planar swing.
    nodes : sequence of str, optional
        Further frame nodes whose displacements are measured (``<label>_x`` ...).
    compile : bool, optional
        Compile the coupling pass natively.
    solver : {"banded", "auto", "dense"}, optional
        Newmark's solver (:class:`~gantryctl.coupled.MovingNewmark`): ``"banded"`` (default)
        steps natively (banded Cholesky, Newmark update and the crane pass in one C loop,
        n steps a call, the drive law in C); ``"dense"`` is the legacy NumPy loop.

    Notes
    -----
    The state's ``frame`` is the :class:`~gantryctl.coupled.CoupledStepper`; ``advance``
    moves it forward in place. A controller's sample time must be a multiple of ``dt``
    (a Newmark step cannot be split); open-loop switches off the grid split the crane's
    RK4 step (the frame sees the switch through the contact force at the step end).
    """

    kind = "full-fe"

    def __init__(self, frame, crane, dt, *, drive=None, flexibility="full", damping=0.0, coupling="corrected",
                 planar=False, nodes=(), compile=True, solver="banded"):
        from .cases import frame_damping
        from .coupled import CoupledSimulator, TopBeamSupport
        from .fe.assemble import FEModel, assemble

        if flexibility not in ("frame", "full"):
            raise GantryError("the full-FE simulator has an elastic frame", field="flexibility", value=flexibility,
                              expected="'frame' or 'full' (RigidCrane for 'rigid' / 'cable')")
        if not isinstance(crane, CraneParams):
            raise GantryError("must be a CraneParams", field="crane", value=type(crane).__name__)
        fem = frame if isinstance(frame, FEModel) else assemble(frame)
        fr = fem.frame
        self.fem = fem
        self.drive = Drive() if drive is None else drive
        self.rigid_cable = flexibility == "frame"
        if self.rigid_cable:
            crane = dataclasses.replace(crane, k=math.inf)
        self.crane = crane
        self.flexibility, self.damping, self.coupling, self.planar = flexibility, float(damping), coupling, planar
        self.length = fr.top_beam_length
        labels = ["cp"] + [str(n) for n in nodes]
        node_idx = [fr.cp_node] + [fr.node_index(n) for n in nodes]
        dofs = [fem.dof(ni, d) for ni in node_idx for d in ("ux", "uy", "uz")]
        fidx = fem.free_index(dofs)
        fidx = np.where(fidx >= 0, fidx, fem.n_free)  # a restrained DOF reads the dummy slot (0)
        self._node_names = tuple(f"{lab}_{a}" for lab in labels for a in "xyz")
        C = frame_damping(fem, damping)
        self.sim = CoupledSimulator(fem.Mff, C, fem.Kff, TopBeamSupport(fem), crane, dt,
                                    rigid_cable=self.rigid_cable, planar=planar, trolley=plant_mode(self.drive),
                                    coupling=coupling, output_dofs=fidx, output_names=self._node_names,
                                    compile=compile, solver=solver)
        nxc, nout = len(self.sim.crane_model.crane_state_names), len(self._node_names)
        # native record rows (xc, x_T_ddot, f_drive, contact (3), nodes) -> this simulator's rows
        self._cols = np.r_[0:nxc + 2, nxc + 5:nxc + 5 + nout, nxc + 2:nxc + 5]
        self._meas_idx = {}
        self.dt = self.sim.dt
        self.state_names = self.sim.crane_model.crane_state_names
        self._ixd = self.state_names.index("x_T_dot")
        self.output_names = (self.state_names + ("x_T_ddot", "f_drive") + self._node_names
                             + ("contact_fx", "contact_fy", "contact_fz"))

    def _info(self):
        fr = self.fem.frame
        return {"flexibility": self.flexibility, "damping": self.damping, "coupling": self.coupling,
                "planar": self.planar, "length": self.length, "n_free": int(self.sim.n), "frame": fr.name,
                "frame_hash": frame_hash(fr)}

    def _check_sample_time(self, Ts):
        r = Ts / self.dt
        if abs(r - round(r)) > 1e-9 * max(r, 1.0) or round(r) < 1:
            raise GantryError("the full-FE simulator needs a sample time that is a multiple of dt",
                              field="sample_time", value=Ts, expected=f"k * {self.dt} s (k = 1, 2, ...)")

    def initial_state(self, initial: Initial, u0=0.0):
        """Crane state of ``initial`` with the frame deflected as ``initial.frame`` says.

        The one start convention of the full-FE crane: the frame is in static equilibrium
        with the crane as it starts and the drive command ``u0`` acting (0: at rest before
        any input; :func:`gantryctl.cases.run_crane` passes its drive's value at t = 0,
        the deflection cases I/III start from).

        Parameters
        ----------
        initial : Initial
            Trolley position, swing, stretch and frame start (``"static"``: deflected
            under the swung payload at rest, the thesis' start; ``"static_vertical"``:
            under the hanging payload; ``"rest"``: undeformed).
        u0 : float, optional
            Drive command at t = 0 the frame is in equilibrium with [N, m/s^2 or m/s, by
            the drive kind].

        Returns
        -------
        SimState
        """
        if not 0.0 <= initial.x_T <= self.length:
            raise GantryError("initial trolley position off the top beam", field="initial.x_T", value=initial.x_T,
                              expected=f"0 <= x_T <= {self.length:g} m")
        if self.drive.kind == "force":  # a free trolley: the step must resolve the swing
            check_swing_step(self.crane, self.dt, initial.theta, initial.phi)
        xc = crane_state(self.state_names, self.crane, initial, self.rigid_cable)
        u0 = np.array([check_finite("u0", u0), 0.0, 0.0])
        if initial.frame == "rest":
            q0 = np.zeros(self.sim.n)
        elif initial.frame == "static_vertical":
            hang = dataclasses.replace(initial, theta=0.0, phi=0.0, x_T_dot=0.0)
            q0 = self.sim.static_state(initial.x_T, crane_state(self.state_names, self.crane, hang,
                                                                self.rigid_cable), u0)
        else:
            q0 = None
        st = self.sim.start(xc, u0, q0=q0)
        return SimState(0.0, st.xc.copy(), frame=st)

    def _stage_inputs(self, fn, t, h, v):
        c3 = (fn(t + _EPS * h), fn(t + 0.5 * h), fn(t + h - _EPS * h))
        u = [drive_law(self.drive, c, v, h) for c in c3]
        return np.array([u[0], 0.0, 0.0, u[1], 0.0, 0.0, u[2], 0.0, 0.0]), np.array([u[2], 0.0, 0.0]), c3

    def _segment(self, state, t_b, fn, *, record):
        dt = self.dt
        st = state.frame
        rows = []
        if state.pending is not None:  # finish the step that holds a switch: split it there
            t_g0, fn_a = state.pending
            k = int(round(t_g0 / dt)) + 1
            if t_b < k * dt - _EPS * dt:
                raise GantryError("two input switches inside one time step", field="inputs.switch_times",
                                  value=f"{state.t:.6g} and {t_b:.6g} s", expected=f"switches at least dt = {dt} s apart")
            tau = state.t - t_g0
            v = st.xc[self._ixd]
            u9a, _, ca_ = self._stage_inputs(fn_a, t_g0, tau, v)
            u9b, u1, cb = self._stage_inputs(fn, state.t, k * dt - state.t, v)
            try:
                st.step(k, u9a, u1, split=(tau, u9b))
            except SimulationError as exc:
                if exc.field != "x_T" or "left the top beam" not in str(exc):
                    raise
                raise _Truncated([], f"the trolley reached the end of the top beam at t = {k * dt:.6g} s") from None
            rows.append(self._row_of(st, ca_[0]))
            self._check_beam_fe(st, k, rows[:-1])
            state = SimState(k * dt, st.xc.copy(), frame=st, command=float(cb[2]))
        if abs(state.t / dt - round(state.t / dt)) > _EPS:
            raise GantryError("the full-FE simulator integrates on its time grid", field="t", value=state.t,
                              expected=f"a multiple of dt = {dt} s")
        k0 = int(round(state.t / dt))
        k1 = math.floor(t_b / dt + _EPS)
        if k1 > k0:
            state, r = self._steps(state, k0, k1 - k0, fn, record)
            rows.extend(r)
        if t_b - k1 * dt > _EPS * dt:  # stop at a switch inside the next step
            state = SimState(t_b, st.xc.copy(), frame=st, command=state.command, pending=(k1 * dt, fn))
        return state, rows

    def _prepare(self, state, u0):
        if state.t != 0.0 or state.frame.k != 0:
            return state
        u = drive_law(self.drive, u0, state.frame.xc[self._ixd], self.dt)
        if u == 0.0:
            return state
        # the frame's initial acceleration (Eq. 61) with the drive's first input
        st0, n = state.frame, self.sim.n
        st1 = self.sim.start(st0.xc, np.array([u, 0.0, 0.0]), q0=st0.X[0, :n].copy(), v0=st0.X[1, :n].copy())
        return SimState(0.0, st1.xc.copy(), frame=st1, command=state.command)

    def _check_beam_fe(self, st, k, rows):
        if not 0.0 <= st.xc[0] <= self.length:
            raise _Truncated(rows, f"the trolley reached the end of the top beam (x_T = {st.xc[0]:.4g} m, "
                                   f"0..{self.length:g} m) at t = {k * self.dt:.6g} s")

    def _steps(self, state, k0, n, fn, record):
        st = state.frame
        nat = st.native()
        if nat is not None:
            return self._steps_native(state, st, nat, k0, n, fn)
        dt = self.dt
        rows = []
        c3 = (state.command,) * 3
        for j in range(n):
            k = k0 + j + 1
            u9, u1, c3 = self._stage_inputs(fn, (k - 1) * dt, dt, st.xc[self._ixd])
            try:
                st.step(k, u9, u1)
            except SimulationError as exc:  # crossed the beam end inside the step
                if exc.field != "x_T" or "left the top beam" not in str(exc):
                    raise
                raise _Truncated(rows, f"the trolley reached the end of the top beam at t = {k * dt:.6g} s "
                                       f"(x_T = {float(exc.value):.4g} m, 0..{self.length:g} m)") from None
            self._check_beam_fe(st, k, rows)
            rows.append(self._row_of(st, c3[0]))
            if k % st.check_every == 0:
                st.check(k)
        return SimState((k0 + n) * dt, st.xc.copy(), frame=st, command=float(c3[2])), rows

    def _rows_native(self, R, cmd):
        """Recorded rows from the native loop's rows ``R`` and the commands ``cmd``."""
        out = np.empty((R.shape[0], R.shape[1] + 1))
        out[:, :-1] = R[:, self._cols]
        out[:, -1] = cmd
        return out

    def _steps_held(self, state, k0, n, u):
        st = state.frame
        nat = st.native()
        if nat is None:
            return self._steps(state, k0, n, lambda t: u, True)
        return self._steps_native(state, st, nat, k0, n, None, u)

    def _steps_native(self, state, st, nat, k0, n, fn, held=None):
        """``n`` whole steps in the native loop (the drive law applied in C); ``held``: the
        command held over them instead of ``fn``."""
        dt = self.dt
        _, _, C3, buf = nat.buffers(n)
        if held is not None:
            if n == 1:  # one step a sample: the shortest path
                C3[0] = held
                done, why = st.advance(1, "c", self.drive, 0)
                if why == "check":
                    st.check(st.k)
                if done:
                    row = np.empty((1, buf.shape[1] + 1))
                    row[0, :-1] = buf[0].take(self._cols)
                    row[0, -1] = held
                    if not 0.0 <= row.item(0) <= self.length:
                        self._truncate_native(row, k0)
                    return SimState((k0 + 1) * dt, st.xc.copy(), frame=st, command=held), row
            C3[:n] = held
            fn = lambda t: held  # noqa: E731 (the Python fallback step)
        elif n == 1:
            t = k0 * dt
            C3[0, 0], C3[0, 1], C3[0, 2] = fn(t + _EPS * dt), fn(t + 0.5 * dt), fn(t + dt - _EPS * dt)
        else:
            C3[:n] = _stage_values(fn, k0 * dt, n, dt).T
        j = 0
        while j < n:
            done, why = st.advance(n - j, "c", self.drive, j)
            j += done
            if why == "check":
                st.check(st.k)
            elif why == "python":  # a step the native loop leaves to Python (the trolley leaving the beam)
                k = k0 + j + 1
                u9, u1, _ = self._stage_inputs(fn, (k - 1) * dt, dt, st.xc[self._ixd])
                try:
                    st.step(k, u9, u1)
                except SimulationError as exc:
                    if exc.field != "x_T" or "left the top beam" not in str(exc):
                        raise
                    rows = self._rows_native(buf[:j], C3[:j, 0])
                    self._truncate_native(rows, k0)
                    raise _Truncated(list(rows), f"the trolley reached the end of the top beam at t = {k * dt:.6g} s "
                                                 f"(x_T = {float(exc.value):.4g} m, 0..{self.length:g} m)") from None
                nx = len(st.xc)
                buf[j, :nx] = st.xc
                buf[j, nx:nx + 5] = (st.last[0], st.last[1], *st.last[2])
                buf[j, nx + 5:] = st.X[0, self.sim.out_dofs]
                j += 1
        rows = self._rows_native(buf[:n], C3[:n, 0])
        self._truncate_native(rows, k0)
        return SimState((k0 + n) * dt, st.xc.copy(), frame=st, command=float(C3[n - 1, 2])), rows

    def _truncate_native(self, rows, k0):
        """Stop at the first recorded state with the trolley off ``[0, length]``."""
        xT = rows[:, 0]
        if rows.shape[0] == 1:
            if 0.0 <= xT[0] <= self.length:
                return
        off = np.flatnonzero((xT < 0.0) | (xT > self.length))
        if off.size:
            i = int(off[0])
            raise _Truncated(list(rows[:i]), f"the trolley reached the end of the top beam (x_T = {xT[i]:.4g} m, "
                                             f"0..{self.length:g} m) at t = {(k0 + i + 1) * self.dt:.6g} s")

    def _partial(self, state, h, fn):
        raise GantryError("the full-FE simulator integrates on its time grid", field="t1", value=state.t + h,
                          expected=f"a multiple of dt = {self.dt} s")

    def _row_of(self, st, cmd):
        nx, no = len(st.xc), len(self._node_names)
        row = np.empty(nx + no + 6)
        row[:nx] = st.xc
        row[nx] = st.last[0]
        row[nx + 1] = st.last[1]
        row[nx + 2:nx + 2 + no] = st.X[0].take(self.sim.out_dofs)
        row[nx + 2 + no:nx + 5 + no] = st.last[2]
        row[-1] = cmd
        return row

    def _row(self, state):
        return self._row_of(state.frame, state.command)

    def measure(self, state, names):
        """Measurements at one state.

        Parameters
        ----------
        state : SimState
            Current state.
        names : sequence of str
            Measurement names.

        Returns
        -------
        numpy.ndarray
        """
        hit = self._meas_idx.get(names if type(names) is tuple else tuple(names))
        if hit is None:
            idx = np.array([self.output_names.index(n) for n in names])
            # crane states only: read them, build no row
            hit = self._meas_idx[tuple(names)] = (idx, bool(idx.max() < len(self.state_names)))
        idx, direct = hit
        return state.frame.xc[idx] if direct else self._row(state)[idx]

    def _outputs(self, R, cmd, energy):
        if energy:
            raise GantryError("the full-FE simulator records no energy here", field="energy", value=True,
                              expected="False (CoupledSimulator.run(energy=True) records it open loop)")
        return R, self.output_names
