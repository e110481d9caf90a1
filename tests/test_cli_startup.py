"""``gantryctl --help`` imports no subcommand (and none of the numerical stack); a
subcommand imports only itself."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from gantryctl.cli import COMMANDS

ROOT = Path(__file__).resolve().parent.parent

PROBE = """
import json, sys
from gantryctl.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
mods = sorted(m for m in sys.modules if m.startswith(("gantryctl", "numpy", "scipy", "casadi", "control")))
print("\\n@@" + json.dumps({"code": code, "modules": mods}))
"""


def _run(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, env=env, timeout=120)
    text, _, tail = p.stdout.rpartition("\n@@")
    return json.loads(tail), text, p.stderr


def test_top_level_help_imports_no_subcommand():
    info, text, _ = _run("--help")
    assert info["code"] == 0
    assert not [m for m in info["modules"] if m.startswith("gantryctl.commands.")]
    assert not [m for m in info["modules"] if not m.startswith("gantryctl")]  # no numpy, casadi, ...
    for name in COMMANDS:  # every installed subcommand is listed with its one-line help
        if (ROOT / "gantryctl" / "commands" / f"{name}.py").exists():
            assert name in text
            assert COMMANDS[name].split()[0] in text


def test_subcommand_help_imports_only_that_subcommand():
    info, text, _ = _run("modal", "--help")
    assert info["code"] == 0
    assert [m for m in info["modules"] if m.startswith("gantryctl.commands.")] == ["gantryctl.commands.modal"]
    assert "usage: gantryctl modal" in text


def test_unknown_subcommand_is_a_usage_error_without_imports():
    info, _, err = _run("no-such-command")
    assert info["code"] == 2
    assert "invalid choice" in err
    assert not [m for m in info["modules"] if m.startswith("gantryctl.commands.")]


def test_options_before_the_subcommand_and_debug_still_parse():
    info, text, _ = _run("--debug", "modal", "--help")
    assert info["code"] == 0
    assert "usage: gantryctl modal" in text
