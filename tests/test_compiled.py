"""The native-code cache (:mod:`gantryctl.compiled`): no files in the working directory,
every compiled artefact reused by the next process, keys computed without generating C,
the interpreter as the fallback, and forked children that still get their libraries."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gantryctl import compiled

ROOT = Path(__file__).resolve().parent.parent

# a short coupled crane run (the coupling pass is compiled) and a reduced-plant run with
# the JIT (the plant's right-hand side is compiled): every kind of compiled artefact
SIM = textwrap.dedent("""
    import numpy as np
    from gantryctl.cases import run_crane
    from gantryctl.eom import CraneParams
    from gantryctl.io import load_model
    from gantryctl.linearize import load_crane_params, static_equilibrium
    from gantryctl.reduce import ReducedPlant, modal_basis

    frame = load_model("portal_frame").frame
    crane = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)
    r = run_crane(frame, crane, theta0=0.05, t_end=0.05, flexibility="frame", planar=True,
                  coupling="thesis", progress=False)
    plant = ReducedPlant(modal_basis(frame, 2), load_crane_params(), planar=True)
    op = static_equilibrium(plant, 0.5 * plant.basis.length)
    U = np.zeros((3, 20))
    U[0] = op.u[0] + 100.0
    X = plant.simulate(op.x, U, dt=0.005, jit=True).states.T
    print("ok", float(r["theta"][-1]), float(X[-1, 1]))
""")


def _gcc_wrapper(folder, log):
    """``gcc`` and ``cc`` on a private PATH entry that record every call and run the real one."""
    real = compiled.shutil.which("gcc") or compiled.shutil.which("cc")
    folder.mkdir()
    for name in ("gcc", "cc"):
        w = folder / name
        w.write_text(f'#!/bin/sh\necho "$PWD $*" >> "{log}"\nexec "{real}" "$@"\n')
        w.chmod(0o755)
    return real


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_second_process_compiles_nothing_and_no_file_lands_in_the_working_directory(tmp_path):
    log = tmp_path / "gcc.log"
    _gcc_wrapper(tmp_path / "bin", log)
    cache, cwd = tmp_path / "cache", tmp_path / "cwd"
    cwd.mkdir()
    env = dict(os.environ, PATH=f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}",
               GANTRYCTL_CACHE=str(cache), GANTRYCTL_COMPILE_LOG=str(tmp_path / "compile.log"),
               OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    env.pop("GANTRYCTL_NO_COMPILE", None)
    env.pop("GANTRYCTL_CC", None)
    outs = []
    for run in (1, 2):
        p = subprocess.run([sys.executable, "-c", SIM], cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr
        outs.append(p.stdout.split())
        assert sorted(os.listdir(cwd)) == [], f"run {run} left files in the working directory"
        if run == 1:
            _wait_for_upgrades(cache / "casadi")  # a tiered library's detached -O1 compile
            first = log.read_text().splitlines()
            libs = {f: f.stat().st_mtime_ns for f in (cache / "casadi").iterdir()}
    # at least the coupling pass and the reduced plant's right-hand side
    assert sum(".so " in line for line in first) >= 2
    assert log.read_text().splitlines() == first, "the second process ran the compiler"
    assert {f: f.stat().st_mtime_ns for f in (cache / "casadi").iterdir()} == libs
    assert not list((cache / "casadi").glob("*.c"))
    assert outs[0] == outs[1]  # the same numbers from the cached libraries
    assert (tmp_path / "compile.log").read_text().count("compiled ") >= 2


def _wait_for_upgrades(folder, timeout=120.0):
    """Wait until no detached second-tier compile is under way in ``folder``."""
    import time

    t0 = time.monotonic()
    while list(Path(folder).glob("*.upgrading")):
        assert time.monotonic() - t0 < timeout, "a detached compile did not finish"
        time.sleep(0.1)


def _big_fun(c=1.0, n=None):
    """A straight-line Function above the tiering threshold."""
    x = ca.SX.sym("x", 4)
    y, outs = x, []
    for i in range(n or compiled.TIER_MIN_INSTRUCTIONS // 4 + 50):
        y = ca.vertcat(ca.sin(y[1] * c + y[0]), y[2] * y[3] + 0.5, ca.sqrt(y[0] ** 2 + 1.0), y[1] - y[2] / 3.0)
        if i % 97 == 0:
            outs.append(y)
    return ca.Function("gantry_big", [x], [ca.vertcat(*outs)])


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_a_large_function_is_used_at_O0_first_and_at_its_own_flags_once_compiled(tmp_path, monkeypatch):
    """First tier -O0 at once, -O1 by a detached process; the same numbers from both; the
    next lookup uses the -O1 library with no C generated and no compiler run."""
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    monkeypatch.delenv("GANTRYCTL_NO_TIER", raising=False)
    monkeypatch.setitem(compiled._TIER, "on", False)
    monkeypatch.setitem(compiled._TIER, "wait_pid", None)
    monkeypatch.chdir(tmp_path)
    assert compiled._quick_flags(_big_fun(), ("-O1",)) is None  # off unless asked for
    compiled.tiered(True, wait=False)
    f = _big_fun()
    assert f.n_instructions() >= compiled.TIER_MIN_INSTRUCTIONS
    v = np.array([0.3, -0.2, 0.7, 1.1])
    lib0 = compiled.library(f).result()
    assert lib0.name == f"gantry_big_{compiled.function_key(f, ('-O0',))}.so"
    _wait_for_upgrades(compiled.cache_dir())
    lib1 = compiled.cache_dir() / f"gantry_big_{compiled.function_key(f, ('-O1',))}.so"
    assert lib1.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["casadi"]  # nothing in the working directory
    assert not [p for p in compiled.cache_dir().iterdir() if p.suffix not in (".so", ".lock")]
    outs = [np.asarray(ca.external("gantry_big", str(lib))(v)).ravel() for lib in (lib0, lib1)]
    assert np.array_equal(outs[0], outs[1])  # bit for bit: the level changes speed only
    np.testing.assert_allclose(outs[0], np.asarray(f(v)).ravel(), rtol=1e-14)
    compiled._PENDING.clear()  # as in a new process

    def forbidden(*a, **k):
        raise AssertionError("a warm lookup generated C or ran the compiler")

    monkeypatch.setattr(compiled.ca, "CodeGenerator", forbidden)
    monkeypatch.setattr(compiled.subprocess, "run", forbidden)
    monkeypatch.setattr(compiled.os, "posix_spawn", forbidden)
    n = compiled.compile_count()
    assert compiled.library(_big_fun()).result() == lib1
    assert compiled.compile_count() == n


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_no_tier_compiles_the_requested_flags_at_once(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    monkeypatch.setenv("GANTRYCTL_NO_TIER", "1")
    monkeypatch.setitem(compiled._TIER, "on", True)
    f = _big_fun(c=2.0)
    lib = compiled.library(f).result()
    assert lib.name == f"gantry_big_{compiled.function_key(f, ('-O1',))}.so"
    assert not list(compiled.cache_dir().glob("*.upgrading"))


def _fun(c=2.0, name="f"):
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [ca.vertcat(ca.sin(x[0]) * x[1] + c, x[2] ** 2, ca.exp(-x[1]))])


def test_key_is_stable_and_distinguishes_functions_and_flags(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    k = compiled.function_key(_fun())
    assert k == compiled.function_key(_fun())  # another object, the same Function
    assert k != compiled.function_key(_fun(c=2.0 + 1e-12))  # a constant differs
    assert k != compiled.function_key(_fun(), ("-O2",))
    assert k != compiled.function_key(_fun(name="g"))
    assert os.listdir(tmp_path) == []  # no C generated for a key


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_warm_lookup_generates_no_c_and_runs_no_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    f = _fun(c=3.25)
    lib = compiled.library(f).result()
    assert lib is not None and lib.parent == compiled.cache_dir()
    compiled._PENDING.clear()  # as in a new process

    def forbidden(*a, **k):
        raise AssertionError("a warm lookup generated C or ran the compiler")

    monkeypatch.setattr(compiled.ca, "CodeGenerator", forbidden)
    monkeypatch.setattr(compiled.subprocess, "run", forbidden)
    n = compiled.compile_count()
    assert compiled.library(_fun(c=3.25)).result() == lib
    assert compiled.compile_count() == n
    assert sorted(os.listdir(tmp_path)) == ["cache"]


def test_a_library_another_process_made_meanwhile_is_used_without_compiling(tmp_path, monkeypatch):
    # two processes missing one library: the second waits on the lock file, then finds it
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path / "cache"))
    lib = compiled.cache_dir() / "gantry_x_0123456789abcdef.so"
    lib.write_bytes(b"made by the other process")
    tmp = tmp_path / "work"
    tmp.mkdir()

    def forbidden(*a, **k):
        raise AssertionError("compiled a library that was already there")

    monkeypatch.setattr(compiled.subprocess, "run", forbidden)
    assert compiled._compile("gcc", tmp / "x.c", lib, str(tmp), ("-O1",), "gantry_x") == lib
    assert not tmp.exists()  # the private folder is removed all the same


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_native_vector_and_native_equal_the_interpreter(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    f = _fun(c=-1.5)
    v = np.array([0.3, -0.7, 1.1])
    ref = np.asarray(f(v)).ravel()
    nv = compiled.native_vector(f)
    assert isinstance(nv, compiled.NativeVectorFunction) and not nv.ready
    np.testing.assert_allclose(nv(v), ref, rtol=1e-15)
    assert nv.ready
    g = compiled.native(f)
    assert g is not f
    np.testing.assert_allclose(np.asarray(g(v)).ravel(), ref, rtol=1e-15)
    # a second Function reading the first one's input buffer
    other = compiled.native_vector(_fun(c=4.0))
    other.share_input(nv)
    nv.inbuf[:] = v
    np.testing.assert_allclose(other(nv.inbuf), np.asarray(_fun(c=4.0)(v)).ravel(), rtol=1e-15)


def test_no_compiler_or_a_failing_one_falls_back_to_the_interpreter(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    v = np.array([0.1, 0.2, 0.3])
    monkeypatch.setenv("GANTRYCTL_NO_COMPILE", "1")
    f = _fun(c=7.0)
    assert compiled.native(f) is f
    np.testing.assert_allclose(compiled.native_vector(f)(v), np.asarray(f(v)).ravel())
    monkeypatch.delenv("GANTRYCTL_NO_COMPILE")
    failing = tmp_path / "failing-cc"  # a compiler that is found and always fails
    failing.write_text("#!/bin/sh\nexit 1\n")
    failing.chmod(0o755)
    monkeypatch.setenv("GANTRYCTL_CC", str(failing))
    assert compiled._compiler() == str(failing)
    g = _fun(c=8.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        nv = compiled.native_vector(g)
        out = nv(v).copy()
    np.testing.assert_allclose(out, np.asarray(g(v)).ravel())
    assert any("compiling" in str(w.message) for w in caught)
    assert not list(tmp_path.glob("casadi/*.so"))


@pytest.mark.skipif(not hasattr(os, "fork") or compiled._compiler() is None, reason="needs fork and a compiler")
def test_forked_child_gets_its_library_while_the_parent_compiles(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    f = _fun(c=0.125)
    v = np.array([0.5, 0.25, -0.5])
    nv = compiled.native_vector(f)  # compiling on the pool now
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            ok = np.allclose(nv(v), np.asarray(f(v)).ravel(), rtol=1e-15)
            os._exit(0 if ok else 3)
        except BaseException:
            os._exit(4)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    np.testing.assert_allclose(nv(v), np.asarray(f(v)).ravel(), rtol=1e-15)


def test_cache_dir_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path / "a"))
    assert compiled.cache_dir() == tmp_path / "a" / "casadi"
    monkeypatch.delenv("GANTRYCTL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_dir() == tmp_path / "xdg" / "gantryctl" / "casadi"


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_the_detached_compile_waits_for_the_command_that_started_it(tmp_path):
    """A tiering process gets its -O0 library at once; the -O1 one appears only after it ends."""
    code = textwrap.dedent("""
        import sys, time
        sys.path.insert(0, sys.argv[1])
        from gantryctl import compiled
        from test_compiled import _big_fun
        compiled.tiered(True)
        lib = compiled.library(_big_fun(c=3.0)).result()
        print(lib.name, flush=True)
        time.sleep(3.0)
        print(len(list(compiled.cache_dir().glob("*.so"))), flush=True)
    """)
    env = dict(os.environ, GANTRYCTL_CACHE=str(tmp_path), PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    env.pop("GANTRYCTL_NO_TIER", None)
    p = subprocess.run([sys.executable, "-c", code, str(ROOT / "tests")], env=env, capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    name, n_during = p.stdout.split()
    assert n_during == "1"  # only the -O0 library while the command ran
    _wait_for_upgrades(tmp_path / "casadi")
    assert len(list((tmp_path / "casadi").glob("*.so"))) == 2
    assert (tmp_path / "casadi" / name).exists()


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_a_deferred_library_is_compiled_only_after_the_tiered_process(tmp_path, monkeypatch):
    """``defer``: a tiered process gets None at once (it interprets) and runs no compiler;
    the library at the requested flags appears by the detached compile, and is then used."""
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path))
    monkeypatch.setenv("GANTRYCTL_COMPILE_LOG", str(tmp_path / "compile.log"))
    monkeypatch.delenv("GANTRYCTL_NO_TIER", raising=False)
    monkeypatch.setitem(compiled._TIER, "on", False)
    monkeypatch.setitem(compiled._TIER, "wait_pid", None)
    compiled.tiered(True, wait=False)
    f = _fun(c=4.5, name="gantry_deferred")
    assert compiled.library(f, ("-O3",), defer=True).result() is None
    assert not (tmp_path / "compile.log").exists()  # no compiler run in this process
    _wait_for_upgrades(compiled.cache_dir())
    lib = compiled.cache_dir() / f"gantry_deferred_{compiled.function_key(f, ('-O3',))}.so"
    assert lib.exists()
    assert compiled.library(f, ("-O3",), defer=True).result() == lib
    # outside a tiered process defer changes nothing: the library is compiled at once
    compiled.tiered(False)
    g = _fun(c=5.5, name="gantry_deferred")
    assert compiled.library(g, ("-O3",), defer=True).result().exists()


@pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")
def test_the_kernel_library_is_tiered_at_O1_then_at_its_own_flags(tmp_path):
    """A tiered process builds the native step loop at -O1 and leaves the -O3 library to
    the detached compiler."""
    code = textwrap.dedent("""
        import sys
        sys.path.insert(0, sys.argv[1])
        from gantryctl import compiled, coupled, newmark
        compiled.tiered(True)
        assert coupled._kernel() is not None
        print(newmark._library_path(coupled._KERNEL_SOURCE, "gantry_kernel", newmark.KERNEL_QUICK_FLAGS).name)
        print(newmark._library_path(coupled._KERNEL_SOURCE, "gantry_kernel", newmark.KERNEL_FLAGS).name)
        print(sorted(p.name for p in compiled.cache_dir().glob("*.so")))
    """)
    env = dict(os.environ, GANTRYCTL_CACHE=str(tmp_path), PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    env.pop("GANTRYCTL_NO_TIER", None)
    p = subprocess.run([sys.executable, "-c", code, str(ROOT)], env=env, capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    quick, full, during = p.stdout.splitlines()
    assert during == repr([quick])  # the -O1 library only, while the process ran
    _wait_for_upgrades(tmp_path / "casadi")
    assert sorted(q.name for q in (tmp_path / "casadi").glob("*.so")) == sorted([quick, full])
