"""Compile CasADi Functions to native code once and cache the shared library.

CasADi's SX virtual machine interprets each instruction; the crane's coupled-step
Function has ~10^4 of them (~240 us a call). Generated C compiled by gcc runs it in
a few microseconds. Libraries are cached by a hash of the generated source under
``$GANTRYCTL_CACHE`` (default ``~/.cache/gantryctl``), so each distinct model is
compiled once per machine (~1-3 s). Without a working C compiler the interpreted
Function is returned unchanged: slower, same numbers.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import ctypes

import casadi as ca
import numpy as np

__all__ = ["native", "native_vector", "NativeVectorFunction", "cache_dir"]

_LOCK = threading.Lock()
_LOADED = {}


def cache_dir():
    """Folder of the compiled libraries (created on demand)."""
    d = Path(os.environ.get("GANTRYCTL_CACHE", Path.home() / ".cache" / "gantryctl")) / "casadi"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _build_library(fun, opt):
    """Path of the cached shared library of ``fun`` (compiled now if missing), or None."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None or os.environ.get("GANTRYCTL_NO_COMPILE"):
        return None
    name = fun.name()
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            src = fun.generate(f"{name}.c", {"with_header": False})
            text = Path(tmp, src).read_text()
        finally:
            os.chdir(cwd)
        key = hashlib.sha1((text + opt).encode()).hexdigest()[:16]
        lib = cache_dir() / f"{name}_{key}.so"
        with _LOCK:
            if not lib.exists():
                tmp_lib = Path(tmp, lib.name)
                try:
                    subprocess.run([cc, opt, "-shared", "-fPIC", "-w", "-o", str(tmp_lib), str(Path(tmp, src)), "-lm"],
                                   check=True, capture_output=True, timeout=300)
                except (subprocess.SubprocessError, OSError) as exc:  # pragma: no cover - no usable compiler
                    warnings.warn(f"gantryctl: compiling {name} failed ({exc}); using the interpreted Function")
                    return None
                shutil.move(str(tmp_lib), lib)
    return lib


class NativeVectorFunction:
    """Direct ctypes call of a compiled one-vector-in, one-vector-out CasADi Function.

    The Python-to-CasADi call costs ~15-35 us in argument conversion; calling the
    generated C entry point on preallocated numpy buffers costs ~2 us.

    Parameters
    ----------
    lib : str or Path
        Shared library produced from ``fun``.
    fun : casadi.Function
        The Function (dense input and output vectors).
    """

    def __init__(self, lib, fun):
        name = fun.name()
        self._lib = ctypes.CDLL(str(lib))
        f = getattr(self._lib, name)
        f.restype = ctypes.c_int
        work = getattr(self._lib, f"{name}_work")
        work.restype = ctypes.c_int
        sz = [ctypes.c_longlong(0) for _ in range(4)]
        work(*(ctypes.byref(x) for x in sz))
        n_arg, n_res, n_iw, n_w = (max(int(x.value), 1) for x in sz)
        self.inbuf = np.zeros(fun.nnz_in(0))
        self.outbuf = np.zeros(fun.nnz_out(0))
        self._iw = np.zeros(n_iw, dtype=np.int64)
        self._w = np.zeros(n_w)
        self._arg = (ctypes.c_void_p * n_arg)()
        self._res = (ctypes.c_void_p * n_res)()
        self._arg[0] = self.inbuf.ctypes.data
        self._res[0] = self.outbuf.ctypes.data
        self._call = f
        self._args = (self._arg, self._res, self._iw.ctypes.data_as(ctypes.c_void_p),
                      self._w.ctypes.data_as(ctypes.c_void_p), 0)
        self.fun = fun

    def share_input(self, other):
        """Read the input from ``other``'s buffer (two Functions with one input layout).

        Parameters
        ----------
        other : NativeVectorFunction
            Function whose input buffer this one reads from now on.
        """
        if other.inbuf.size != self.inbuf.size:
            raise ValueError("input sizes differ")
        self.inbuf = other.inbuf
        self._arg[0] = self.inbuf.ctypes.data

    def __call__(self, v):
        """Evaluate at ``v``; returns the shared output buffer (copy what you keep)."""
        if v is not self.inbuf:
            self.inbuf[:] = v
        if self._call(*self._args):
            raise RuntimeError(f"{self.fun.name()} failed")
        return self.outbuf


def native_vector(fun: ca.Function, *, enabled=True, opt="-O1"):
    """A fast callable ``v -> out`` for a dense vector-to-vector CasADi Function.

    Compiled through C and called with ctypes when a compiler is available, else the
    interpreted Function wrapped to the same interface.

    Parameters
    ----------
    fun : casadi.Function
        One dense vector input, one dense vector output.
    enabled : bool
        False keeps the interpreter.
    opt : str
        gcc optimisation flag.
    """
    lib = _build_library(fun, opt) if enabled else None
    if lib is None:
        return lambda v: np.asarray(fun(v)).ravel()
    return NativeVectorFunction(lib, fun)


def native(fun: ca.Function, *, enabled=True, opt="-O1"):
    """A natively compiled copy of ``fun`` (same inputs and outputs), or ``fun`` itself.

    Parameters
    ----------
    fun : casadi.Function
        Function to compile.
    enabled : bool
        False returns ``fun`` untouched (the interpreted reference).
    opt : str
        gcc optimisation flag; -O1 compiles these long straight-line functions in a
        fraction of -O2's time for nearly the same speed.

    Returns
    -------
    casadi.Function
    """
    lib = _build_library(fun, opt) if enabled else None
    if lib is None:
        return fun
    with _LOCK:
        key = str(lib)
        if key not in _LOADED:
            _LOADED[key] = ca.external(fun.name(), key)
        return _LOADED[key]
