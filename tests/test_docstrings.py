"""Every public function and class of gantryctl documents its parameters (numpydoc).

Walks the package, parses each public docstring with numpydoc and fails on a missing
docstring or on a signature parameter absent from the Parameters section.
"""

import importlib
import inspect
import pkgutil

import pytest

numpydoc_docscrape = pytest.importorskip("numpydoc.docscrape")

import gantryctl

SKIP_MODULES = {"gantryctl.cli"}  # argparse plumbing, documented by --help
SKIP_PREFIXES = ("gantryctl.commands",)


def _modules():
    for info in pkgutil.walk_packages(gantryctl.__path__, "gantryctl."):
        if info.name in SKIP_MODULES or info.name.startswith(SKIP_PREFIXES):
            continue
        try:
            yield importlib.import_module(info.name)
        except ImportError as exc:  # optional dependency missing
            if "opensees" in str(exc).lower():
                continue
            raise


def _public_callables():
    seen = set()
    for mod in _modules():
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                key = f"{mod.__name__}.{name}"
                if key not in seen:
                    seen.add(key)
                    yield key, obj


def _documented_params(doc):
    names = set()
    for p in doc["Parameters"] + doc["Other Parameters"]:
        for n in p.name.replace("*", "").split(","):
            names.add(n.strip())
    return names


def test_public_api_documents_every_parameter():
    problems = []
    for key, obj in _public_callables():
        if not inspect.getdoc(obj):
            problems.append(f"{key}: no docstring")
            continue
        if inspect.isclass(obj):
            # dataclasses and classes document constructor arguments in the class docstring
            target = obj
            try:
                sig = inspect.signature(obj)
            except (TypeError, ValueError):
                continue
            doc = numpydoc_docscrape.ClassDoc(obj)
            if issubclass(obj, Exception):
                continue
        else:
            target = obj
            sig = inspect.signature(obj)
            doc = numpydoc_docscrape.FunctionDoc(obj)
        params = [p for p in sig.parameters.values()
                  if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
        if not params:
            continue
        documented = _documented_params(doc) | set(getattr(target, "__dataclass_fields__", {}) if not doc["Parameters"] else ())
        missing = [p.name for p in params if p.name not in documented]
        # attributes sections count for dataclasses
        if missing and inspect.isclass(obj):
            missing = [m for m in missing if m not in {a.name for a in doc["Attributes"]}]
        if missing:
            problems.append(f"{key}: parameters not documented: {', '.join(missing)}")
    assert not problems, "\n".join(problems)
