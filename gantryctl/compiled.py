"""Compile CasADi Functions to native code once per machine and cache the libraries.

CasADi's SX virtual machine interprets each instruction; the crane's coupled-step
Function has ~10^4 of them (~240 us a call). Generated C compiled by gcc runs it in
a few microseconds.

Every compiled artefact lives in :func:`cache_dir` (``$GANTRYCTL_CACHE``, else the
user cache folder ``$XDG_CACHE_HOME/gantryctl`` or ``~/.cache/gantryctl``), named by a
key that is computed **without generating C**: a hash of the Function's serialization
(a few ms to ~40 ms for the largest pass, against ~80 ms to generate its C) together
with the compiler flags, the CasADi version and the platform. A warm call therefore
only hashes and loads: it writes no C and runs no compiler. A cold call writes the C
into a private temporary folder (never the working directory), runs gcc there and
moves the library into the cache atomically, so concurrent processes can share one
cache.

A Function that is costly to build (a coupling pass: ~0.2 s of symbolic derivation and
``casadi.cse``) can be handed over as a :class:`Recipe` instead: its name, sizes and the
structure and source files it is built from. Its library is found through
:func:`recipe_key` (no graph is built) and an alias file in the cache that records the
Function key of what the recipe built; the Function is built only on a miss (see
:func:`library`). Any edit of a recipe's sources changes its key.

In a process that asked for it (:func:`tiered`: ``gantryctl demo``, a short first
command), a large Function missing from the cache (at least
:data:`TIER_MIN_INSTRUCTIONS` instructions) is compiled in two tiers. This process
compiles it at ``-O0`` (about 4x less compiler time: 1.5 s against 8.7 s for the largest
pass of the demo) and uses that library; the library at the requested level (``-O1``)
is then compiled by a detached, niced compiler process that waits for this one to end
(at most :data:`UPGRADE_WAIT_S`) and moves its result into the cache atomically. The next process that finds it uses it; until then the ``-O0`` library is
used (no compiler call either way). Both libraries give the same numbers: the
optimisation level does not change floating-point results (no ``-ffast-math``; the
coupling passes are compiled with ``-ffp-contract=off``), only speed (a warm demo on
``-O0`` libraries costs ~2 % more CPU; a long full-FE run up to 2x). ``GANTRYCTL_NO_TIER``
turns this off. A Function asked for with ``defer`` (:func:`library`; the rigid crane's
step) is not compiled in such a process at all: the caller interprets it, and only the
detached compiler builds its library.

Compilation runs on a small thread pool (one worker per available core):
:func:`native_vector` returns at once and the library is waited for at the first call,
so the several libraries one simulator needs compile side by side. Without a working
C compiler (or with ``GANTRYCTL_NO_COMPILE`` set) the interpreted Function is used:
slower, same numbers.

Environment
-----------
``GANTRYCTL_CACHE``
    Cache folder (the libraries go in its ``casadi`` subfolder).
``GANTRYCTL_CC``
    C compiler to use (default: ``gcc``, else ``cc`` on ``PATH``).
``GANTRYCTL_NO_COMPILE``
    Non-empty: never compile; use CasADi's interpreter.
``GANTRYCTL_COMPILE_LOG``
    Path of a file that gets one line per compiler run of this process (name, seconds):
    lets a test or a user check that a warm run compiled nothing. The detached ``-O1``
    compilers do not write to it.
``GANTRYCTL_NO_TIER``
    Non-empty: never tier (every library at its own flags at once, even where
    :func:`tiered` was called).
``GANTRYCTL_VERIFY_RECIPES``
    Non-empty: build every :class:`Recipe` found in the cache anyway and raise if it does
    not build the Function its alias records (a check that a recipe names all its sources).
"""

from __future__ import annotations

import concurrent.futures as _cf
import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["native", "native_vector", "NativeVectorFunction", "cache_dir", "function_key", "library", "Recipe",
           "recipe_key", "source_hash",
           "compile_count", "run_compiler", "tiered", "TIER_MIN_INSTRUCTIONS", "UPGRADE_WAIT_S"]

#: Functions with at least this many instructions are compiled at ``-O0`` first (see the
#: module docstring); below it the two levels cost about the same gcc time. The demo's
#: smallest coupling pass (3.4k instructions) takes 0.34 s of CPU at -O1 against 0.14 s at
#: -O0; its largest (13k) 1.8 s against 0.5 s.
TIER_MIN_INSTRUCTIONS = 2000

#: A detached ``-O1`` compile younger than this [s] is taken to be still running.
_UPGRADE_STALE_S = 1800.0

_LOCK = threading.RLock()
_LOADED = {}  # library path -> loaded casadi external
_KEYS = weakref.WeakKeyDictionary()  # Function -> {flags: key}: hash each Function once per process
_PENDING = {}  # library path -> Future (one compile per library per process)
_POOL = None
_COUNT = [0]


def _after_fork_in_child():
    """A forked child has none of the parent's compiler threads: start afresh."""
    global _POOL, _LOCK
    _POOL = None
    _LOCK = threading.RLock()
    _PENDING.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def cache_dir():
    """Folder of the compiled libraries (created on demand).

    Returns
    -------
    pathlib.Path
        ``$GANTRYCTL_CACHE/casadi`` if the variable is set, else
        ``$XDG_CACHE_HOME/gantryctl/casadi`` (``~/.cache/gantryctl/casadi``).
    """
    root = os.environ.get("GANTRYCTL_CACHE")
    if not root:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gantryctl"
    d = Path(root) / "casadi"
    d.mkdir(parents=True, exist_ok=True)
    return d


def compile_count():
    """Number of compiler runs this process has started (cache misses).

    Returns
    -------
    int
    """
    return _COUNT[0]


def _compiler():
    if os.environ.get("GANTRYCTL_NO_COMPILE"):
        return None
    cc = os.environ.get("GANTRYCTL_CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def function_key(fun: ca.Function, flags=("-O1",)):
    """Cache key of ``fun`` compiled with ``flags``, computed without generating C.

    The SHA-1 of the Function's serialization (which holds every instruction and
    constant), the flags, the CasADi version and the platform; with ``-march=native``
    also the CPU model. Memoised per Function object for the life of the process.

    Parameters
    ----------
    fun : casadi.Function
        The Function.
    flags : sequence of str
        Compiler flags.

    Returns
    -------
    str
        16 hex digits.
    """
    flags = tuple(flags)
    try:
        memo = _KEYS.setdefault(fun, {})
    except TypeError:  # pragma: no cover - not weak-referenceable
        memo = {}
    key = memo.get(flags)
    if key is None:
        base = memo.get(None)
        if base is None:  # the serialization is hashed once, whatever the flags
            base = memo[None] = hashlib.sha1(fun.serialize().encode())
        h = base.copy()
        h.update(_platform_tag(flags).encode())
        key = memo[flags] = h.hexdigest()[:16]
    return key


def _platform_tag(flags):
    """What besides the generated C decides the library: CasADi, platform, flags (CPU for -march=native)."""
    extra = [ca.__version__, platform.machine(), platform.system(), " ".join(flags)]
    if any("native" in f for f in flags):
        extra.append(_cpu_model())
    return "\0".join(extra)


def _pool():
    global _POOL
    with _LOCK:
        if _POOL is None:
            try:
                n = len(os.sched_getaffinity(0))
            except AttributeError:  # pragma: no cover - not on Linux
                n = os.cpu_count() or 1
            _POOL = _cf.ThreadPoolExecutor(max_workers=max(1, min(n, 4)), thread_name_prefix="gantryctl-cc")
        return _POOL


def _log(name, seconds):
    path = os.environ.get("GANTRYCTL_COMPILE_LOG")
    if path:
        with open(path, "a") as fh:
            fh.write(f"compiled {name} in {seconds:.2f} s\n")


def run_compiler(cmd, log, timeout):
    """Run a compiler command, its output into the open file ``log``; raises on failure.

    Started by ``posix_spawn`` (no pipe, not even subprocess's exec-error pipe; no
    ``cwd``, absolute paths): a process forked by another thread while the compiler runs
    (the demo's pool, a test) then holds no end of a pipe this thread reads, so the wait
    here ends when the compiler does. With a pipe the fork's copy of its write end would
    keep the read open, the compile lock held, and a child that waits for that lock would
    deadlock with its parent.

    Parameters
    ----------
    cmd : sequence of str
        The command; ``cmd[0]`` an absolute path (``shutil.which``).
    log : file
        Open binary file for the compiler's stdout and stderr.
    timeout : float
        Seconds before the compiler is killed.
    """
    exe = cmd[0] if os.path.isabs(cmd[0]) else (shutil.which(cmd[0]) or cmd[0])
    subprocess.run([exe, *cmd[1:]], check=True, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                   timeout=timeout, close_fds=False)


class _FileLock:
    """An exclusive POSIX record lock on ``path`` (a no-op where ``fcntl`` does not exist).

    Processes that miss the same library at once (the demo's workers, two commands started
    together) wait for the first one's compiler instead of running their own. A record lock
    (``lockf``), not ``flock``: it belongs to the process, so a child forked while a
    compiler thread holds it does not inherit it (with ``flock`` the child would share the
    parent's lock and wait for itself).
    """

    def __init__(self, path):
        self.path = path
        self.fh = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self
        try:
            self.fh = open(self.path, "a")
            fcntl.lockf(self.fh.fileno(), fcntl.LOCK_EX)
        except OSError:  # pragma: no cover - a cache on a file system without locks
            if self.fh is not None:
                self.fh.close()
            self.fh = None
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()  # releases the lock
        return False


_TIER = {"on": False, "wait_pid": None}


def tiered(enabled=True, *, wait=True):
    """Compile large missing Functions in two tiers from now on in this process (and its forks).

    For a short command, the first thing a user runs (``gantryctl demo``): the command
    uses ``-O0`` libraries compiled in a fraction of the time, and the libraries at the
    requested flags are compiled after it, for the commands that follow. A long-lived
    process (a sweep, a notebook) should not tier: it would run on ``-O0`` libraries to
    its end. Off by default.

    Parameters
    ----------
    enabled : bool
        Tier from now on (True) or not (False).
    wait : bool
        The detached compilers wait for this process to end (at most
        :data:`UPGRADE_WAIT_S`) before they start, so they do not compete with it.
    """
    _TIER["on"] = bool(enabled)
    _TIER["wait_pid"] = os.getpid() if (enabled and wait) else None


#: Longest wait [s] of a detached second-tier compile for the command that started it.
UPGRADE_WAIT_S = 120


def _tiering():
    """True in a process that tiers (:func:`tiered`, and no ``GANTRYCTL_NO_TIER``)."""
    return bool(_TIER["on"]) and not os.environ.get("GANTRYCTL_NO_TIER")


def _quick_flags(fun, flags):
    """The first-tier flags for ``fun`` (``flags`` at ``-O0``), or None when it is not tiered."""
    if not _tiering():
        return None
    if not any(f in ("-O1", "-O2", "-O3", "-Os") for f in flags):
        return None
    try:
        if fun.n_instructions() < TIER_MIN_INSTRUCTIONS:
            return None
    except Exception:  # pragma: no cover - not an SX Function
        return None
    return tuple("-O0" if f in ("-O1", "-O2", "-O3", "-Os") else f for f in flags)


def _upgrade_running(lib):
    """True while a detached compile of ``lib`` is under way (its marker is recent)."""
    try:
        return time.time() - Path(str(lib) + ".upgrading").stat().st_mtime < _UPGRADE_STALE_S
    except OSError:
        return False


def _upgrade(cc, src, lib, tmp, flags):
    """Compile ``src`` with ``flags`` into ``lib`` in a detached, niced process (no wait).

    The process runs in its own session (a command's end or its process group's signals
    do not stop it), writes into ``tmp`` and moves the library into the cache with one
    rename; a marker file beside ``lib`` tells other processes it is under way. ``tmp``
    is removed at the end. Returns False (and removes ``tmp``) when it cannot start.
    """
    mark = Path(str(lib) + ".upgrading")
    try:
        fd = os.open(mark, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        if _upgrade_running(lib):
            shutil.rmtree(tmp, ignore_errors=True)
            return True
        try:  # a stale marker (a killed compile): take it over
            os.utime(mark)
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
            return False
    else:
        os.close(fd)
    out = Path(tmp, lib.name)
    # wait (bounded) for the command that started it to end, then compile and move (unless
    # another process has compiled the library meanwhile)
    script = ('i=0; while [ -n "$WAITPID" ] && [ $i -lt "$WAITN" ] && kill -0 "$WAITPID" 2>/dev/null; '
              'do sleep 0.2; i=$((i+1)); done; '
              '[ -e "$LIB" ] || { "$@" >/dev/null 2>&1 && mv -f "$OUT" "$LIB"; }; rm -rf "$TMP"; rm -f "$MARK"')
    nice, flock = shutil.which("nice"), shutil.which("flock")
    sh = shutil.which("sh") or "/bin/sh"
    # one detached compiler at a time per cache (flock: they queue instead of running at once)
    argv = [sh, "-c", script, "sh"] + ([flock, str(lib.parent / ".upgrade.lock")] if flock else []) + \
        ([nice, "-n", "19"] if nice else []) + [cc, *flags, "-shared", "-fPIC", "-w", "-o", str(out), str(src), "-lm"]
    wait_pid = _TIER["wait_pid"]
    env = dict(os.environ, OUT=str(out), LIB=str(lib), TMP=str(tmp), MARK=str(mark),
               WAITPID="" if wait_pid is None else str(wait_pid), WAITN=str(int(UPGRADE_WAIT_S * 5)))
    try:
        # posix_spawn: no pipe a fork in another thread could hold; a new session
        pid = os.posix_spawn(sh, argv, env, setsid=True,
                             file_actions=[(os.POSIX_SPAWN_OPEN, 0, os.devnull, os.O_RDONLY, 0),
                                           (os.POSIX_SPAWN_OPEN, 1, os.devnull, os.O_WRONLY, 0),
                                           (os.POSIX_SPAWN_OPEN, 2, os.devnull, os.O_WRONLY, 0)])
    except (OSError, AttributeError, TypeError):  # pragma: no cover - no posix_spawn
        mark.unlink(missing_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        return False
    _DETACHED.append(pid)
    _reap()
    return True


_DETACHED = []  # pids of detached compilers, reaped when they are done


def _reap():
    for pid in list(_DETACHED):
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            done = pid
        if done:
            _DETACHED.remove(pid)


def _compile(cc, src, lib, tmp, flags, name, then=None):
    """Run the compiler on ``src`` in ``tmp`` and move the result to ``lib`` (path, or None).

    Under a lock file beside ``lib``: if another process made ``lib`` while this one
    waited, its library is used and no compiler runs. ``then``: ``(lib, flags)`` of the
    second tier, handed to :func:`_upgrade` with ``tmp`` (which it then removes).
    """
    if then is not None:
        try:
            return _compile(cc, src, lib, tempfile.mkdtemp(prefix="gantryctl-cc-"), flags, name)
        finally:
            if not _upgrade(cc, src, then[0], tmp, then[1]):
                shutil.rmtree(tmp, ignore_errors=True)
    try:
        with _FileLock(str(lib) + ".lock"):
            if lib.exists():
                return lib
            out = Path(tmp, lib.name)
            t0 = time.perf_counter()
            logf = Path(tmp, "cc.log")
            try:
                with open(logf, "wb") as log:
                    run_compiler([cc, *flags, "-shared", "-fPIC", "-w", "-o", str(out), str(src), "-lm"], log,
                                 timeout=600)
            except (subprocess.SubprocessError, OSError) as exc:
                try:
                    detail = logf.read_text(errors="replace").strip()[-500:]
                except OSError:
                    detail = ""
                warnings.warn(f"gantryctl: compiling {name} failed ({exc}{': ' + detail if detail else ''}); "
                              "using the interpreted Function")
                return None
            _log(name, time.perf_counter() - t0)
            os.replace(out, lib)  # atomic: another process sees the whole library or none
            return lib
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_SOURCE_HASHES = {}  # path -> SHA-1 of its bytes (read once per process)


def source_hash(path):
    """SHA-1 (hex) of the bytes of the file ``path``, memoised for the life of the process.

    Parameters
    ----------
    path : str or pathlib.Path
        A source file.

    Returns
    -------
    str
    """
    path = str(path)
    h = _SOURCE_HASHES.get(path)
    if h is None:
        h = _SOURCE_HASHES[path] = hashlib.sha1(Path(path).read_bytes()).hexdigest()
    return h


class Recipe:
    """A CasADi Function named by how it is built, built only when its library is missing.

    Building a large Function (symbolic derivation, ``casadi.cse``) costs far more than
    loading its library: ~0.1-0.2 s for a coupling pass against ~1 ms. A recipe stands in
    for the Function where only its name and sizes are needed; :func:`library` finds the
    library from :func:`recipe_key` and an alias file in the cache that maps the recipe to
    the Function's own :func:`function_key`, and builds the Function (``build()``) only
    when the alias or the library is missing, an interpreted evaluation is asked for, or
    ``GANTRYCTL_VERIFY_RECIPES`` is set.

    Parameters
    ----------
    name : str
        Name of the Function ``build`` returns.
    parts : tuple
        The structure the Function is built from (options, sizes, flags of the builder),
        made of values whose ``repr`` is stable across processes.
    build : callable
        ``build() -> casadi.Function`` with one dense input of ``n_in`` and one dense output
        of ``n_out`` entries.
    n_in, n_out : int
        Sizes of the input and output vectors.
    sources : sequence of path
        Every source file whose code shapes the Function: their bytes enter the key.
    """

    def __init__(self, name, parts, build, n_in, n_out, sources):
        self._name = str(name)
        self.parts = tuple(parts)
        self._build = build
        self.n_in, self.n_out = int(n_in), int(n_out)
        self.sources = tuple(str(x) for x in sources)
        self._fun = None
        self._keys = {}

    def name(self):
        """Name of the Function."""
        return self._name

    def nnz_in(self, i=0):
        """Size of the (single, dense) input."""
        if i != 0:
            raise IndexError(i)
        return self.n_in

    def nnz_out(self, i=0):
        """Size of the (single, dense) output."""
        if i != 0:
            raise IndexError(i)
        return self.n_out

    @property
    def built(self):
        """True once the Function has been built in this process."""
        return self._fun is not None

    @property
    def function(self):
        """The Function itself (built at the first access; checked against the recipe)."""
        if self._fun is None:
            fun = self._build()
            if fun.name() != self._name or fun.nnz_in(0) != self.n_in or fun.nnz_out(0) != self.n_out:
                raise RuntimeError(f"recipe {self._name}: built {fun.name()} with {fun.nnz_in(0)} -> "
                                   f"{fun.nnz_out(0)} entries, expected {self.n_in} -> {self.n_out}")
            self._fun = fun
        return self._fun

    def __call__(self, *args):
        return self.function(*args)

    def n_instructions(self):
        """Instructions of the Function (builds it)."""
        return self.function.n_instructions()

    def __repr__(self):
        return f"Recipe({self._name!r}, built={self.built})"


def recipe_key(recipe, flags=("-O1",)):
    """Cache key of ``recipe`` compiled with ``flags``, computed without building it.

    The SHA-1 of the recipe's name and structural ``parts``, of the bytes of every one of
    its source files, of the NumPy and Python versions, and of the flags, the CasADi version
    and the platform (the same tag :func:`function_key` hashes). Any edit of a source that
    builds the Function, another CasADi, other flags or another structure give another
    key. Memoised per recipe.

    Parameters
    ----------
    recipe : Recipe
    flags : sequence of str

    Returns
    -------
    str
        16 hex digits.
    """
    flags = tuple(flags)
    key = recipe._keys.get(flags)
    if key is None:
        h = hashlib.sha1(b"gantryctl-recipe-1\0")
        h.update(f"{recipe.name()}\0{recipe.parts!r}\0{recipe.n_in}\0{recipe.n_out}\0".encode())
        # constants of a graph can come from NumPy arithmetic; the sources run on this Python
        h.update(f"{np.__version__}\0{sys.version_info[0]}.{sys.version_info[1]}\0".encode())
        for src in recipe.sources:
            h.update(f"{Path(src).name}\0{source_hash(src)}\0".encode())
        h.update(_platform_tag(flags).encode())
        key = recipe._keys[flags] = h.hexdigest()[:16]
    return key


def _first_tier(flags):
    """``flags`` at ``-O0`` (the first tier's), or None when they name no optimisation level."""
    if not any(f in ("-O1", "-O2", "-O3", "-Os") for f in flags):
        return None
    return tuple("-O0" if f in ("-O1", "-O2", "-O3", "-Os") else f for f in flags)


def _alias_path(recipe, flags):
    return cache_dir() / f"{recipe.name()}_{recipe_key(recipe, flags)}.recipe"


def _is_key(k):
    return isinstance(k, str) and len(k) == 16 and all(c in "0123456789abcdef" for c in k)


def _read_alias(path, name):
    """The alias file's content (``key``, ``quick``, ``n_instructions``), or None when it is
    missing or not a well-formed alias of ``name`` (then the recipe is built afresh)."""
    import json

    try:
        info = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or info.get("name") != name or not _is_key(info.get("key")):
        return None
    if info.get("quick") is not None and not _is_key(info["quick"]):
        return None
    if not isinstance(info.get("n_instructions"), int):
        return None
    return info


def _write_alias(path, fun, flags):
    """Record that the recipe at ``path`` builds ``fun`` (its keys at ``flags`` and at the
    first tier's flags): written to a temporary file and renamed, so a reader sees all or nothing."""
    import json

    quick = _first_tier(flags)
    info = {"name": fun.name(), "key": function_key(fun, flags),
            "quick": function_key(fun, quick) if quick is not None else None,
            "n_instructions": int(fun.n_instructions())}
    try:
        fd, tmp = tempfile.mkstemp(prefix=".recipe-", dir=str(path.parent))
        with os.fdopen(fd, "w") as fh:
            json.dump(info, fh)
        os.replace(tmp, path)
    except OSError:  # pragma: no cover - a read-only cache: the recipe is built each time
        pass
    return info


def _recipe_library(recipe, flags, defer):
    """:func:`library` of a :class:`Recipe`: the alias gives the library without the Function."""
    name = recipe.name()
    alias = _alias_path(recipe, flags)
    info = _read_alias(alias, name)
    if info is not None:
        if os.environ.get("GANTRYCTL_VERIFY_RECIPES") and function_key(recipe.function, flags) != info["key"]:
            raise RuntimeError(f"gantryctl: the cached recipe {alias.name} does not build {name} as recorded "
                               "(a source of the Function is missing from its recipe)")
        lib = cache_dir() / f"{name}_{info['key']}.so"
        with _LOCK:
            fut = _known(lib)
            if fut is not None:
                return fut
            if (not defer and info["quick"] is not None and _tiering()
                    and info["n_instructions"] >= TIER_MIN_INSTRUCTIONS and _upgrade_running(lib)):
                # the first tier's library while the upgrade is compiled
                fut = _known(cache_dir() / f"{name}_{info['quick']}.so")
                if fut is not None:
                    return fut
    # a miss (or a library to compile): build the Function, record the alias, go the usual way
    fun = recipe.function
    fut = library(fun, flags, defer=defer)
    if info is None or info["key"] != function_key(fun, flags):
        _write_alias(alias, fun, flags)
    return fut


def library(fun: ca.Function, flags=("-O1",), *, defer=False):
    """Future of the cached shared library of ``fun`` (a path), compiling it if missing.

    A library already in :func:`cache_dir` gives a finished future at the cost of one
    hash (no C is written, no compiler runs). Otherwise the C is generated into a new
    temporary folder and the compiler is started there on the thread pool.

    Parameters
    ----------
    fun : casadi.Function or Recipe
        Function to compile; a :class:`Recipe` is built only when its library (or the
        alias naming it) is missing.
    flags : sequence of str
        Compiler flags, e.g. ``("-O1",)``.
    defer : bool, optional
        In a :func:`tiered` process, a missing library is not compiled here at all: the
        future resolves to None at once (the caller interprets ``fun``) and the library
        is compiled at ``flags`` by the detached second tier, after this process, for
        the next one. For small Functions whose interpreted evaluation costs this
        process less than a compiler run and gives the same numbers (the rigid crane's
        step: ~0.1 s interpreted against 0.3-0.9 s of gcc on a loaded 2-core machine).

    Returns
    -------
    concurrent.futures.Future
        Resolves to the library's :class:`~pathlib.Path`, or None when no compiler is
        available, compiling failed or was deferred.
    """
    flags = tuple(flags)
    done = _cf.Future()
    cc = _compiler()
    if cc is None:
        done.set_result(None)
        return done
    if isinstance(fun, Recipe):
        return _recipe_library(fun, flags, defer)
    name = fun.name()
    lib = cache_dir() / f"{name}_{function_key(fun, flags)}.so"
    with _LOCK:
        fut = _known(lib)
        if fut is not None:
            return fut
        if defer and _tiering():
            if not _upgrade_running(lib):
                _start_upgrade(cc, fun, lib, flags)
            done.set_result(None)
            return done
        quick = _quick_flags(fun, flags)
        then = None
        if quick is not None:  # first tier: -O0 here, the requested flags detached
            lib0 = cache_dir() / f"{name}_{function_key(fun, quick)}.so"
            fut = _PENDING.get(str(lib0))
            if fut is not None:
                return fut
            if lib0.exists():
                if not _upgrade_running(lib):  # the first process's upgrade did not happen
                    _start_upgrade(cc, fun, lib, flags)
                done.set_result(lib0)
                return done
            then, lib, flags = (lib, flags), lib0, quick
        tmp = tempfile.mkdtemp(prefix="gantryctl-cc-")
        src = _generate(fun, tmp)
        _COUNT[0] += 1
        fut = _pool().submit(_compile, cc, src, lib, tmp, flags, name, then)
        _PENDING[str(lib)] = fut
        return fut


def _known(lib):
    """The future of ``lib`` if it is being compiled or already exists, else None (call under ``_LOCK``)."""
    fut = _PENDING.get(str(lib))
    if fut is None and lib.exists():
        fut = _cf.Future()
        fut.set_result(lib)
    return fut


def _start_upgrade(cc, fun, lib, flags):
    """Generate the C of ``fun`` and hand it to the detached compiler for ``lib`` at ``flags``."""
    tmp = tempfile.mkdtemp(prefix="gantryctl-cc-")
    _COUNT[0] += 1
    _upgrade(cc, _generate(fun, tmp), lib, tmp, flags)


def _generate(fun, tmp):
    """Write the C of ``fun`` into the folder ``tmp``; its path."""
    cg = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
    cg.add(fun)
    return cg.generate(tmp + os.sep)  # the prefix is a folder: nothing in the working directory


def load_function(path, name):
    """Load a generated library and its Function ``name``, with the sizes of its work arrays.

    Parameters
    ----------
    path : str or pathlib.Path
        Shared library (from :func:`library`).
    name : str
        Name of the generated Function.

    Returns
    -------
    dl : ctypes.CDLL
        The library (keep it loaded while the function pointer is used).
    f : ctypes function
        The entry point ``f(arg, res, iw, w, mem) -> int``.
    sizes : tuple of int
        ``(n_arg, n_res, n_iw, n_w)``, each at least 1.
    """
    dl = ctypes.CDLL(str(path))
    f = getattr(dl, name)
    f.restype = ctypes.c_int
    work = getattr(dl, f"{name}_work")
    work.restype = ctypes.c_int
    sz = [ctypes.c_longlong(0) for _ in range(4)]
    work(*(ctypes.byref(x) for x in sz))
    return dl, f, tuple(max(int(x.value), 1) for x in sz)


class NativeVectorFunction:
    """Direct ctypes call of a compiled one-vector-in, one-vector-out CasADi Function.

    The Python-to-CasADi call costs ~15-35 us in argument conversion; calling the
    generated C entry point on preallocated numpy buffers costs ~2 us. The input and
    output buffers exist from construction on; the library is loaded at the first call
    (waiting for its compilation if that is still running), so several libraries can
    compile at once.

    Parameters
    ----------
    lib : str, Path or concurrent.futures.Future
        Shared library produced from ``fun``, or a future of it (see :func:`library`);
        None (or a future of None) evaluates the interpreted Function instead.
    fun : casadi.Function
        The Function (dense input and output vectors).
    flags : sequence of str
        The flags ``lib`` was compiled with: a process forked while the compilation was
        running (its thread is not in the child) looks the library up again with them.
    """

    def __init__(self, lib, fun, flags=("-O1",)):
        self.fun = fun
        self._lib_src = lib
        self._flags = tuple(flags)
        self._pid = os.getpid()
        self._lib = None
        self.inbuf = np.zeros(fun.nnz_in(0))
        self.outbuf = np.zeros(fun.nnz_out(0))
        self._args = ()
        self._bound = False
        self._call = self._bind

    def _bind(self, *_):
        """First call: load the library (or fall back to the interpreter), then evaluate."""
        lib = self._lib_src
        if isinstance(lib, _cf.Future):
            # in a forked child the parent's future may never resolve: ask the cache again
            lib = lib.result() if os.getpid() == self._pid else library(self.fun, self._flags).result()
        if lib is None:
            def interp(*_a):
                self.outbuf[:] = np.asarray(self.fun(self.inbuf)).ravel()
                return 0

            self._call = interp
            self._bound = True
            return interp()
        self._lib, f, (n_arg, n_res, n_iw, n_w) = load_function(lib, self.fun.name())
        self._iw = np.zeros(n_iw, dtype=np.int64)
        self._w = np.zeros(n_w)
        self._arg = (ctypes.c_void_p * n_arg)()
        self._res = (ctypes.c_void_p * n_res)()
        self._arg[0] = self.inbuf.ctypes.data
        self._res[0] = self.outbuf.ctypes.data
        self._args = (self._arg, self._res, self._iw.ctypes.data_as(ctypes.c_void_p),
                      self._w.ctypes.data_as(ctypes.c_void_p), 0)
        self._call = f
        self._bound = True
        return f(*self._args)

    @property
    def ready(self):
        """True once the library is loaded (or known to be unavailable)."""
        return self._bound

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
        if self._lib is not None:
            self._arg[0] = self.inbuf.ctypes.data

    def __call__(self, v):
        """Evaluate at ``v``; returns the shared output buffer (copy what you keep).

        Parameters
        ----------
        v : ndarray
            Input vector (the input buffer itself is not copied).

        Returns
        -------
        ndarray
        """
        if v is not self.inbuf:
            self.inbuf[:] = v
        if self._call(*self._args):
            raise RuntimeError(f"{self.fun.name()} failed")
        return self.outbuf


def native_vector(fun: ca.Function, *, enabled=True, opt="-O1"):
    """A fast callable ``v -> out`` for a dense vector-to-vector CasADi Function.

    Compiled through C (in the background: the first call waits) and called with
    ctypes when a compiler is available, else the interpreted Function wrapped to the
    same interface.

    Parameters
    ----------
    fun : casadi.Function
        One dense vector input, one dense vector output.
    enabled : bool
        False keeps the interpreter.
    opt : str
        gcc optimisation flag.

    Returns
    -------
    callable
    """
    if not enabled or _compiler() is None:
        return lambda v: np.asarray(fun(v)).ravel()
    return NativeVectorFunction(library(fun, (opt,)), fun, (opt,))


def native(fun: ca.Function, *, enabled=True, opt="-O1", flags=None):
    """A natively compiled copy of ``fun`` (same inputs and outputs), or ``fun`` itself.

    The copy is a ``casadi.external`` of the cached library: it evaluates (numerically
    and inside MX graphs) but has no derivatives; differentiate ``fun`` itself.

    Parameters
    ----------
    fun : casadi.Function
        Function to compile.
    enabled : bool
        False returns ``fun`` untouched (the interpreted reference).
    opt : str
        gcc optimisation flag; -O1 compiles these long straight-line functions in a
        fraction of -O2's time for nearly the same speed.
    flags : sequence of str, optional
        All compiler flags (overrides ``opt``).

    Returns
    -------
    casadi.Function
    """
    if not enabled:
        return fun
    lib = library(fun, tuple(flags) if flags is not None else (opt,)).result()
    if lib is None:
        return fun
    with _LOCK:
        key = str(lib)
        if key not in _LOADED:
            _LOADED[key] = ca.external(fun.name(), key)
        return _LOADED[key]
