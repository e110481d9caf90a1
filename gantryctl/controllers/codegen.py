"""C export of controllers: CasADi code generation of self-contained C files.

Three generators, each writing ``<name>.c`` and ``<name>.h`` into a given directory:

* :func:`generate_state_feedback`: ``<name>_step(x, x_ref) -> u = u_ref - K (x - x_ref)``
  and, given ``A, B, C, L``, ``<name>_observer(x_hat, u, y) -> A x_hat + B u + L (y - C x_hat)``
  (a discrete predictor observer). Plain matrices, so any LQR or pole-placement design works.
* :func:`generate_shaper`: an input shaper with impulse times ``t_i`` [s] and amplitudes
  ``A_i``, as ``<name>_fir(buf, r) -> (u, buf_next)``, a FIR filter on the command sampled
  at ``Ts`` (off-grid impulse times split linearly between the two neighbouring taps, exact
  for a piecewise-linear command), and ``<name>_step(t, r) -> r sum_{t_i <= t} A_i``, the
  shaped step of height ``r`` [m] or [m/s] started at ``t = 0``.
* :func:`generate_mpc`: the whole linear-MPC step of a
  :class:`~gantryctl.controllers.mpc.LinearMPC` (``(x, r) -> (u, U)``): the condensed QP
  data built from the state and the target, solved by
  :func:`~gantryctl.controllers.mpc.ipm_qp_function`, a fixed-iteration Mehrotra
  interior point written in CasADi, so all of it generates as plain C. (DAQP's generated
  code includes ``<daqp/api.h>`` and needs the DAQP library; CasADi's ``ipqp`` refuses code
  generation; its active-set ``qrqp`` generates plain C but fails on this QP when input
  and state bounds are active together.)

The generated code uses CasADi's C API: for a function ``f``, ``int f(const double** arg,
double** res, long long* iw, double* w, int mem)`` with work sizes from ``f_work``, and
``f_checkout`` / ``f_release`` for the memory. :func:`compile_shared` builds a shared
library with the system compiler in a temporary directory and :class:`CFunction` calls it
through ``ctypes`` (the tests use it to check the C against Python).
"""

from __future__ import annotations

import ctypes
import dataclasses
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import GantryError, check_positive

__all__ = [
    "GeneratedCode",
    "CFunction",
    "state_feedback_functions",
    "generate_state_feedback",
    "shaper_taps",
    "shaper_functions",
    "generate_shaper",
    "generate_mpc",
    "compile_shared",
]


@dataclasses.dataclass(frozen=True, eq=False)
class GeneratedCode:
    """Generated C source files.

    Parameters
    ----------
    name : str
        Base name (``<name>.c``, ``<name>.h``).
    c_file : pathlib.Path
        The C source.
    h_file : pathlib.Path
        The header.
    functions : dict
        ``{function name: casadi.Function}``: what was generated (the Python reference).
    """

    name: str
    c_file: Path
    h_file: Path
    functions: dict


def _matrix(name, M, shape=None):
    try:
        M = np.atleast_2d(np.asarray(M, dtype=float))
    except (TypeError, ValueError):
        raise GantryError("must be a numeric matrix", field=name, value=type(M).__name__) from None
    if not np.all(np.isfinite(M)):
        raise GantryError("contains non-finite values", field=name, expected="finite numbers")
    if shape is not None and M.shape != shape:
        raise GantryError("wrong shape", field=name, value=M.shape, expected=str(shape))
    return M


def _identifier(name):
    if not isinstance(name, str) or not name.isidentifier():
        raise GantryError("must be a C identifier", field="name", value=name, expected="letters, digits, '_'")
    return name


def _write(name, functions, out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True, "casadi_real": "double", "casadi_int": "long long int"})
    for f in functions.values():
        cg.add(f)
    cg.generate(str(out) + "/")
    return GeneratedCode(name, out / f"{name}.c", out / f"{name}.h", dict(functions))


# ----------------------------------------------------------------------------------------
# (a) state feedback and observer
# ----------------------------------------------------------------------------------------
def state_feedback_functions(K, *, u_ref=None, A=None, B=None, C=None, L=None, name="lqr"):
    """CasADi Functions of a state-feedback step (and a predictor observer).

    Parameters
    ----------
    K : array_like
        Gain ``(n_u, n_x)`` (SI units of the inputs per state unit).
    u_ref : array_like, optional
        Input at the reference (feedforward, e.g. a trim force [N]); default zero.
    A, B, C, L : array_like, optional
        Discrete observer matrices ``(n_x, n_x)``, ``(n_x, n_u)``, ``(n_y, n_x)``,
        ``(n_x, n_y)``; all four or none.
    name : str, optional
        Base name: functions ``<name>_step`` and ``<name>_observer``.

    Returns
    -------
    dict
        ``{name: casadi.Function}``.
    """
    name = _identifier(name)
    K = _matrix("K", K)
    nu, nx = K.shape
    ur = np.zeros(nu) if u_ref is None else _matrix("u_ref", u_ref).ravel()
    if ur.size != nu:
        raise GantryError("wrong length", field="u_ref", value=ur.size, expected=str(nu))
    x = ca.SX.sym("x", nx)
    xr = ca.SX.sym("x_ref", nx)
    u = ca.DM(ur) - ca.mtimes(ca.DM(K), x - xr)
    funs = {f"{name}_step": ca.Function(f"{name}_step", [x, xr], [u], ["x", "x_ref"], ["u"])}
    given = [m is not None for m in (A, B, C, L)]
    if any(given):
        if not all(given):
            raise GantryError("the observer needs A, B, C and L", field="observer",
                              value=[n for n, g in zip("ABCL", given) if not g], expected="all four matrices")
        A = _matrix("A", A, (nx, nx))
        B = _matrix("B", B, (nx, nu))
        C = _matrix("C", C)
        if C.shape[1] != nx:
            raise GantryError("wrong shape", field="C", value=C.shape, expected=f"(n_y, {nx})")
        L = _matrix("L", L, (nx, C.shape[0]))
        xh = ca.SX.sym("x_hat", nx)
        uu = ca.SX.sym("u", nu)
        y = ca.SX.sym("y", C.shape[0])
        xn = ca.mtimes(ca.DM(A), xh) + ca.mtimes(ca.DM(B), uu) + ca.mtimes(ca.DM(L), y - ca.mtimes(ca.DM(C), xh))
        funs[f"{name}_observer"] = ca.Function(f"{name}_observer", [xh, uu, y], [xn], ["x_hat", "u", "y"],
                                               ["x_hat_next"])
    return funs


def generate_state_feedback(K, out_dir, *, u_ref=None, A=None, B=None, C=None, L=None, name="lqr"):
    """Write ``<name>.c``/``<name>.h``: the state-feedback step (and the observer update).

    Parameters
    ----------
    K : array_like
        Gain ``(n_u, n_x)``.
    out_dir : str or pathlib.Path
        Output directory (created if missing).
    u_ref : array_like, optional
        Input at the reference.
    A, B, C, L : array_like, optional
        Discrete observer matrices (see :func:`state_feedback_functions`).
    name : str, optional
        Base name of the files and functions.

    Returns
    -------
    GeneratedCode
    """
    return _write(name, state_feedback_functions(K, u_ref=u_ref, A=A, B=B, C=C, L=L, name=name), out_dir)


# ----------------------------------------------------------------------------------------
# (b) input shaper
# ----------------------------------------------------------------------------------------
def _impulses(times, amplitudes):
    t = _matrix("times", times).ravel()
    a = _matrix("amplitudes", amplitudes).ravel()
    if t.size != a.size or t.size == 0:
        raise GantryError("one amplitude per impulse time", field="amplitudes", value=a.size, expected=str(t.size))
    if np.any(t < 0):
        raise GantryError("impulse times must be >= 0", field="times", value=t.tolist(), expected=">= 0 s")
    return t, a


def shaper_taps(times, amplitudes, sample_time):
    """FIR taps of an input shaper for a command sampled at ``sample_time``.

    An impulse at ``t_i = (n_i + f_i) Ts`` (``0 <= f_i < 1``) puts ``A_i (1 - f_i)`` on
    tap ``n_i`` and ``A_i f_i`` on tap ``n_i + 1``: the shaped command
    ``u_k = sum_i A_i r(t_k - t_i)`` with ``r`` interpolated linearly between samples.

    Parameters
    ----------
    times : array_like
        Impulse times [s], >= 0.
    amplitudes : array_like
        Impulse amplitudes [-] (sum 1 for a unity-gain shaper).
    sample_time : float
        Sample time [s], > 0.

    Returns
    -------
    numpy.ndarray
        Taps ``h_0 .. h_M`` (``u_k = sum_j h_j r_{k-j}``).
    """
    t, a = _impulses(times, amplitudes)
    Ts = check_positive("sample_time", sample_time, unit="s")
    pos = t / Ts
    n = np.floor(pos + 1e-9).astype(int)  # an impulse on a grid point stays on it
    f = np.clip(pos - n, 0.0, 1.0)
    taps = np.zeros(int(n.max()) + 2)
    np.add.at(taps, n, a * (1 - f))
    np.add.at(taps, n + 1, a * f)
    if taps[-1] == 0.0 and taps.size > 1:
        taps = taps[:-1]
    return taps


def shaper_functions(times, amplitudes, sample_time, *, name="shaper"):
    """CasADi Functions of an input shaper (FIR on a sampled command; shaped step).

    Parameters
    ----------
    times : array_like
        Impulse times [s].
    amplitudes : array_like
        Impulse amplitudes [-].
    sample_time : float
        Sample time of the FIR [s].
    name : str, optional
        Base name: ``<name>_fir(buf, r) -> (u, buf_next)`` with ``buf`` the last
        ``M`` commands (newest first), and ``<name>_step(t, r) -> u``.

    Returns
    -------
    dict
        ``{name: casadi.Function}``.
    """
    name = _identifier(name)
    t, a = _impulses(times, amplitudes)
    h = shaper_taps(t, a, sample_time)
    M = max(h.size - 1, 1)
    buf = ca.SX.sym("buf", M)
    r = ca.SX.sym("r")
    hist = ca.vertcat(r, buf)
    hh = np.zeros(M + 1)
    hh[:h.size] = h
    u = ca.dot(ca.DM(hh), hist)
    fir = ca.Function(f"{name}_fir", [buf, r], [u, hist[:M]], ["buf", "r"], ["u", "buf_next"])
    tt = ca.SX.sym("t")
    us = 0
    for ti, ai in zip(t, a):
        us = us + ca.if_else(tt >= float(ti), float(ai), 0.0)
    step = ca.Function(f"{name}_step", [tt, r], [r * us], ["t", "r"], ["u"])
    return {fir.name(): fir, step.name(): step}


def generate_shaper(times, amplitudes, sample_time, out_dir, *, name="shaper"):
    """Write ``<name>.c``/``<name>.h``: the shaper as a FIR step and as a shaped step command.

    Parameters
    ----------
    times : array_like
        Impulse times [s].
    amplitudes : array_like
        Impulse amplitudes [-].
    sample_time : float
        Sample time of the FIR [s].
    out_dir : str or pathlib.Path
        Output directory.
    name : str, optional
        Base name.

    Returns
    -------
    GeneratedCode
    """
    return _write(name, shaper_functions(times, amplitudes, sample_time, name=name), out_dir)


# ----------------------------------------------------------------------------------------
# (c) MPC
# ----------------------------------------------------------------------------------------
def generate_mpc(mpc, out_dir, *, name="mpc", n_iter=30):
    """Write ``<name>.c``/``<name>.h``: the MPC step ``<name>_step(x, r) -> (u, U)``.

    Parameters
    ----------
    mpc : LinearMPC
        The controller (its plant, weights, horizon and constraints are baked in).
    out_dir : str or pathlib.Path
        Output directory.
    name : str, optional
        Base name.
    n_iter : int, optional
        Interior-point iterations.

    Returns
    -------
    GeneratedCode
    """
    from .mpc import LinearMPC

    if not isinstance(mpc, LinearMPC):
        raise GantryError("must be a LinearMPC", field="mpc", value=type(mpc).__name__, expected="LinearMPC")
    name = _identifier(name)
    f = mpc.casadi_step("ipm", name=f"{name}_step", n_iter=n_iter)
    return _write(name, {f.name(): f}, out_dir)


# ----------------------------------------------------------------------------------------
# compile and call
# ----------------------------------------------------------------------------------------
def compile_shared(code, directory=None, *, flags=("-O2",), compiler="gcc"):
    """Compile generated code into a shared library (never in the working directory).

    Parameters
    ----------
    code : GeneratedCode
        What to compile.
    directory : str or pathlib.Path, optional
        Where to put the library; default a new temporary directory.
    flags : sequence of str, optional
        Compiler flags.
    compiler : str, optional
        The C compiler.

    Returns
    -------
    pathlib.Path
        The ``.so`` file.

    Raises
    ------
    GantryError
        If the compiler is missing or fails.
    """
    if shutil.which(compiler) is None:
        raise GantryError("C compiler not found", field="compiler", value=compiler, expected="gcc or cc on PATH")
    d = Path(tempfile.mkdtemp(prefix="gantryctl_cg_")) if directory is None else Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    so = d / f"lib{code.name}.so"
    cmd = [compiler, "-shared", "-fPIC", *flags, "-o", str(so), str(code.c_file), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise GantryError(f"compilation failed: {res.stderr[:500]}", field="compiler", value=" ".join(cmd))
    return so


class CFunction:
    """Call a generated CasADi function in a shared library through ctypes.

    Parameters
    ----------
    library : str or pathlib.Path
        The shared library (:func:`compile_shared`).
    name : str
        Function name (e.g. ``"lqr_step"``).
    n_in : sequence of int
        Lengths of the (dense) inputs.
    n_out : sequence of int
        Lengths of the (dense) outputs.
    """

    def __init__(self, library, name, n_in, n_out):
        from ..compiled import load_function

        self._lib, self._f, (sz_arg, sz_res, sz_iw, sz_w) = load_function(library, name)
        self.name = name
        self.n_in, self.n_out = tuple(int(n) for n in n_in), tuple(int(n) for n in n_out)
        self._in = [np.zeros(max(n, 1)) for n in self.n_in]
        self._out = [np.zeros(max(n, 1)) for n in self.n_out]
        dp = ctypes.POINTER(ctypes.c_double)
        self._arg = (dp * max(sz_arg, len(self.n_in)))()
        self._res = (dp * max(sz_res, len(self.n_out)))()
        for i, a in enumerate(self._in):
            self._arg[i] = a.ctypes.data_as(dp)
        for i, a in enumerate(self._out):
            self._res[i] = a.ctypes.data_as(dp)
        self._iw = (ctypes.c_longlong * sz_iw)()
        self._w = (ctypes.c_double * sz_w)()
        co = getattr(self._lib, f"{name}_checkout", None)
        self._mem = int(co()) if co is not None else 0
        self._release = getattr(self._lib, f"{name}_release", None)

    def __call__(self, *args):
        """Evaluate.

        Parameters
        ----------
        *args : array_like
            One array per input, of the declared lengths.

        Returns
        -------
        list of numpy.ndarray
            Copies of the outputs.
        """
        if len(args) != len(self.n_in):
            raise GantryError("wrong number of inputs", field=self.name, value=len(args), expected=str(len(self.n_in)))
        for buf, a, n in zip(self._in, args, self.n_in):
            a = np.asarray(a, dtype=float).ravel()
            if a.size != n:
                raise GantryError("wrong input length", field=self.name, value=a.size, expected=str(n))
            buf[:n] = a
        flag = self._f(self._arg, self._res, self._iw, self._w, self._mem)
        if flag != 0:
            raise GantryError("the generated function failed", field=self.name, value=int(flag), expected="0")
        return [o[:n].copy() for o, n in zip(self._out, self.n_out)]

    def __del__(self):
        rel = getattr(self, "_release", None)
        if rel is not None:
            try:
                rel(ctypes.c_int(self._mem))
            except Exception:  # noqa: BLE001 - interpreter shutdown
                pass
