"""The layering of docs/architecture.md: no module imports anything downstream of it.

Reads every module's relative imports (module level and inside functions) with ``ast``
and checks each against the layer table below; a new module must be given a layer here
and in the doc. ``python tests/test_architecture.py`` prints the import graph (DOT).
"""

import ast
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "gantryctl"

#: Layer of every module (lower layers never import higher ones). Mirrors docs/architecture.md.
LAYERS = {
    0: ["gantryctl", "errors", "compiled"],
    1: ["params", "result", "fe", "fe.element", "integrate"],
    2: ["fe.assemble", "fe.builders", "drives", "analysis", "reference"],
    3: ["loads", "eom", "newmark", "opensees", "guards", "basis"],
    4: ["io", "coupled", "reduce"],
    5: ["linearize", "crane_scenarios"],
    6: ["simulators", "cases", "simulate", "studies"],
    7: ["controllers", "controllers.base", "controllers.shaping", "controllers.pid", "controllers.fuzzy",
        "controllers.lqr", "controllers.mpc", "controllers.optimal", "controllers.codegen"],
    8: ["design", "sweep", "report"],
    9: ["cli", "__main__", "commands", "commands.*"],
}


def layer_of(mod):
    for lv, mods in LAYERS.items():
        for m in mods:
            if mod == m or (m.endswith(".*") and mod.startswith(m[:-1])):
                return lv
    return None


def module_name(path):
    rel = path.relative_to(PKG).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts) if parts else "gantryctl"


def imports(path):
    """Package-internal modules imported by ``path`` (relative imports)."""
    mod = module_name(path)
    pkg_parts = [] if mod == "gantryctl" else mod.split(".")
    if path.name != "__init__.py":
        pkg_parts = pkg_parts[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = pkg_parts[:len(pkg_parts) - (node.level - 1)] if node.level > 1 else pkg_parts
            target = ".".join(base + ([node.module] if node.module else []))
            if not node.module:  # "from . import x": x may be a module
                for a in node.names:
                    cand = ".".join(base + [a.name])
                    out.add(cand if (PKG / Path(*cand.split(".")).with_suffix(".py")).exists()
                            or (PKG / Path(*cand.split("."))).is_dir() else (target or "gantryctl"))
            else:
                out.add(target)
    return {m if m else "gantryctl" for m in out}


def graph():
    return {module_name(p): imports(p) for p in sorted(PKG.rglob("*.py"))}


def test_every_module_has_a_layer():
    missing = [m for m in graph() if layer_of(m) is None]
    assert not missing, f"give these modules a layer in tests/test_architecture.py and docs/architecture.md: {missing}"


def test_no_module_imports_downstream():
    bad = []
    for mod, deps in graph().items():
        lv = layer_of(mod)
        for d in deps:
            ld = layer_of(d)
            if ld is not None and lv is not None and ld > lv:
                bad.append(f"{mod} (layer {lv}) imports {d} (layer {ld})")
    assert not bad, "\n".join(bad)


def test_simulators_import_no_controller():
    deps = graph()["simulators"]
    assert not any(d.startswith("controllers") for d in deps)


if __name__ == "__main__":  # pragma: no cover
    print("digraph gantryctl {\n  rankdir=BT;")
    for mod, deps in graph().items():
        for d in sorted(deps):
            if d != mod:
                print(f'  "{mod}" -> "{d}";')
    print("}")
    sys.exit(0)


def test_public_api_names_are_not_shadowed_by_submodules():
    """Every name in gantryctl.__all__ resolves to its object even after every submodule is
    imported (a submodule import rebinds a package attribute of the same name)."""
    import importlib
    import pkgutil

    import gantryctl

    for info in pkgutil.walk_packages(gantryctl.__path__, "gantryctl."):
        if "opensees" not in info.name:
            importlib.import_module(info.name)
    import types

    for name in gantryctl.__all__:
        obj = getattr(gantryctl, name)
        assert not isinstance(obj, types.ModuleType), name
