"""Compiled Functions keyed on their recipe (:class:`gantryctl.compiled.Recipe`): a warm
process loads the coupling passes without building their expression graphs, and every
change of what builds them (a source, the structure, the flags) gives another key; a
damaged alias is rebuilt, a wrong one is caught under ``GANTRYCTL_VERIFY_RECIPES``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gantryctl import compiled, coupled, eom

ROOT = Path(__file__).resolve().parent.parent
needs_cc = pytest.mark.skipif(compiled._compiler() is None, reason="needs a C compiler")

# a full-FE crane on the small portal frame, planar, rigid cable: its two passes compile fast
SIM = textwrap.dedent("""
    import json, math
    import numpy as np
    from gantryctl import compiled
    from gantryctl.eom import CraneParams
    from gantryctl.io import load_model
    from gantryctl.params import Initial
    from gantryctl.simulators import FECrane

    frame = load_model("portal_frame").frame
    crane = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)
    sim = FECrane(frame, crane, 0.005, flexibility="frame", planar=True)
    r = sim.run(Initial(x_T=0.5 * sim.length, theta=0.05), 0.05, inputs=lambda t: 0.0)
    print(json.dumps({"built": [f.built for f in sim.sim._pass_funs], "compiles": compiled.compile_count(),
                      "theta": r["theta"].tolist(), "cp_y": r["cp_y"].tolist()}))
""")


def _run(env, cwd):
    p = subprocess.run([sys.executable, "-c", SIM], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@needs_cc
def test_a_warm_process_does_not_build_the_pass_graphs(tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    env = dict(os.environ, GANTRYCTL_CACHE=str(tmp_path / "cache"), OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(ROOT), GANTRYCTL_NO_TIER="1")
    for k in ("GANTRYCTL_NO_COMPILE", "GANTRYCTL_CC", "GANTRYCTL_VERIFY_RECIPES"):
        env.pop(k, None)
    cold = _run(env, cwd)
    assert cold["built"] == [True, True] and cold["compiles"] >= 2
    warm = _run(env, cwd)
    assert warm["built"] == [False, False], "the warm process built a pass graph"
    assert warm["compiles"] == 0
    assert warm["theta"] == cold["theta"] and warm["cp_y"] == cold["cp_y"]
    # the recorded alias builds what it says (the check builds the graphs)
    checked = _run(dict(env, GANTRYCTL_VERIFY_RECIPES="1"), cwd)
    assert checked["built"] == [True, True] and checked["compiles"] == 0
    assert checked["theta"] == cold["theta"]
    assert sorted(os.listdir(cwd)) == []


def _toy(tmp_path, c=2.0, src_text="a = 1\n"):
    src = tmp_path / "toy_source.py"
    if not src.exists() or src.read_text() != src_text:
        src.write_text(src_text)
    calls = []

    def build():
        calls.append(1)
        x = ca.SX.sym("x", 3)
        return ca.Function("gantry_toy", [x], [ca.sin(x) * c + x[0]])

    return compiled.Recipe("gantry_toy", ("toy", c), build, 3, 3, [src]), calls


def test_the_key_follows_sources_structure_and_flags(tmp_path):
    r, _ = _toy(tmp_path)
    k = compiled.recipe_key(r, ("-O1",))
    assert compiled.recipe_key(_toy(tmp_path)[0], ("-O1",)) == k  # the same recipe, the same key
    assert compiled.recipe_key(r, ("-O0",)) != k
    assert compiled.recipe_key(_toy(tmp_path, c=3.0)[0], ("-O1",)) != k
    compiled._SOURCE_HASHES.clear()  # a new process reads the edited source
    assert compiled.recipe_key(_toy(tmp_path, src_text="a = 2\n")[0], ("-O1",)) != k


def test_pass_sources_cover_every_gantryctl_module_that_builds_a_pass():
    """Trace a pass build: no gantryctl code outside :func:`gantryctl.coupled.pass_sources` runs."""
    from gantryctl.eom import CraneParams
    from gantryctl.fe.assemble import assemble
    from gantryctl.io import load_model

    fem = assemble(load_model("portal_frame").frame)
    crane = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)
    pkg = str(ROOT / "gantryctl")
    for kw in ({"implicit": "mass"}, {"implicit": "full"}, {"moving_mass": "total"}):
        sim = coupled.CoupledSimulator(fem.Mff, 0.0 * fem.Mff, fem.Kff, coupled.TopBeamSupport(fem), crane, 0.005,
                                       compile=False, **kw)
        flat, flat2 = sim._pass_funs
        assert isinstance(flat, compiled.Recipe)
        seen = set()
        # the crane models too (built before the graph, or cached from an earlier test)
        cache = dict(eom._CACHE)
        eom._CACHE.clear()

        def prof(frame, event, arg):
            if event == "call" and frame.f_code.co_filename.startswith(pkg):
                seen.add(frame.f_code.co_filename)

        sys.setprofile(prof)
        try:
            m = eom.build_crane_model(sim.crane_model.field, options=sim.crane_model.options)
            m.crane_rhs, m.crane_step
            flat.function, flat2.function
        finally:
            sys.setprofile(None)
            eom._CACHE.clear()
            eom._CACHE.update(cache)
        srcs = set(coupled.pass_sources(sim.crane_model))
        assert seen and seen <= srcs, sorted(seen - srcs)
        for name in ("coupled.py", "eom.py", "integrate.py", "compiled.py"):
            assert any(s.endswith(os.sep + name) for s in srcs)


def test_recipes_and_eager_graphs_are_the_same_functions():
    """The recipe builds exactly the Function the eager path builds (same serialization)."""
    from gantryctl.eom import CraneParams
    from gantryctl.fe.assemble import assemble
    from gantryctl.io import load_model

    fem = assemble(load_model("portal_frame").frame)
    crane = CraneParams(m_T=50.0, m_p=200.0, l_p=1.0, k=2.5e5)
    sim = coupled.CoupledSimulator(fem.Mff, 0.0 * fem.Mff, fem.Kff, coupled.TopBeamSupport(fem), crane, 0.005,
                                   compile=False, planar=True)
    eager = sim._pass_graphs(tuple(f.name() for f in sim._pass_funs))
    for r, f in zip(sim._pass_funs, eager):
        assert r.function.serialize() == f.serialize()
        assert r.nnz_in(0) == f.nnz_in(0) and r.nnz_out(0) == f.nnz_out(0)


@needs_cc
def test_a_damaged_or_wrong_alias_is_never_trusted(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCTL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("GANTRYCTL_NO_TIER", "1")
    monkeypatch.delenv("GANTRYCTL_NO_COMPILE", raising=False)
    monkeypatch.delenv("GANTRYCTL_VERIFY_RECIPES", raising=False)
    monkeypatch.setattr(compiled, "_PENDING", {})  # this test's compiles only
    r, calls = _toy(tmp_path)
    lib = compiled.library(r, ("-O1",)).result()
    assert lib is not None and calls == [1]
    alias = compiled._alias_path(r, ("-O1",))
    info = json.loads(alias.read_text())
    assert lib.name == f"gantry_toy_{info['key']}.so"
    # warm: the alias and the library, no build
    r2, calls2 = _toy(tmp_path)
    assert compiled.library(r2, ("-O1",)).result() == lib and calls2 == []
    # a damaged alias: rebuilt and rewritten, the same library (no compiler run)
    alias.write_text("{not json")
    n = compiled.compile_count()
    r3, calls3 = _toy(tmp_path)
    assert compiled.library(r3, ("-O1",)).result() == lib and calls3 == [1]
    assert compiled.compile_count() == n and json.loads(alias.read_text()) == info
    # an alias naming another Function's library: caught when verifying
    other = dict(info, key="0123456789abcdef")
    (lib.parent / "gantry_toy_0123456789abcdef.so").write_bytes(lib.read_bytes())
    alias.write_text(json.dumps(other))
    monkeypatch.setenv("GANTRYCTL_VERIFY_RECIPES", "1")
    with pytest.raises(RuntimeError, match="does not build"):
        compiled.library(_toy(tmp_path)[0], ("-O1",))
    # an alias whose library is gone: the Function is built and compiled again
    monkeypatch.delenv("GANTRYCTL_VERIFY_RECIPES")
    alias.write_text(json.dumps(info))
    lib.unlink()
    compiled._PENDING.clear()  # as in a new process
    r5, calls5 = _toy(tmp_path)
    f = compiled.NativeVectorFunction(compiled.library(r5, ("-O1",)), r5)
    x = np.array([0.1, 0.2, 0.3])
    assert np.array_equal(f(x), np.asarray(r5.function(x)).ravel()) and calls5 == [1] and lib.exists()
