"""Model files: every shipped model loads and runs from the CLI; bad input gives a
GantryError naming the file, the field, the value and the expected range."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gantryctl.cli import main
from gantryctl.errors import GantryError
from gantryctl.io import load_model, parse_model, shipped_models

BEAM = {
    "model": {"name": "t"},
    "materials": {"steel": {"E": 2.1e11, "nu": 0.3, "rho": 7860.0}},
    "sections": {"bar": {"A": 2.25e-4, "Iy": 4.2e-9, "Iz": 4.2e-9, "J": 7.1e-9}},
    "frame": {"builder": "beam", "length": 1.0, "n_elements": 4, "material": "steel", "section": "bar"},
}

EXPLICIT = {
    "model": {"name": "x"},
    "materials": {"steel": {"E": 2.1e11, "G": 8.1e10, "rho": 7860.0}},
    "sections": {"s": {"A": 1e-2, "Iy": 1e-5, "Iz": 2e-5, "J": 1e-6}},
    "frame": {
        "builder": "explicit",
        "nodes": {"a": [0.0, 0.0, 0.0], "b": [0.0, 3.0, 0.0], "c": [4.0, 3.0, 0.0], "d": [4.0, 0.0, 0.0]},
        "elements": [
            {"nodes": ["a", "b"], "material": "steel", "section": "s", "vecxz": [0, 0, 1], "n_elements": 2},
            {"nodes": ["b", "c"], "material": "steel", "section": "s", "vecxz": [0, 0, 1], "n_elements": 4},
            {"nodes": ["d", "c"], "material": "steel", "section": "s", "vecxz": [0, 0, 1], "n_elements": 2},
        ],
        "supports": {"a": "fixed", "d": "fixed"},
        "top_beam": {"from": "b", "to": "c"},
    },
}


def variant(base, path, value, delete=False):
    d = copy.deepcopy(base)
    *head, last = path
    t = d
    for k in head:
        t = t[k]
    if delete:
        del t[last]
    else:
        t[last] = value
    return d


def test_explicit_frame_parses():
    m = parse_model(EXPLICIT)
    assert m.frame.n_elements == 8 and m.frame.top_beam_length == pytest.approx(4.0)
    assert m.frame.nodes[m.frame.cp_node].tolist() == [2.0, 3.0, 0.0]


@pytest.mark.parametrize(
    "base, path, value, delete, match",
    [
        (BEAM, ("frame", "length"), None, True, r"frame\.length.*missing"),
        (BEAM, ("frame", "lenght"), 1.0, False, r"frame\.lenght.*unknown key"),
        (BEAM, ("materials", "steel", "Ee"), 1.0, False, r"materials\.steel\.Ee.*unknown"),
        (BEAM, ("materials", "steel", "E"), -2.1e11, False, r"materials\.steel\.E.*> 0"),
        (BEAM, ("materials", "steel", "E"), 210.0, False, r"materials\.steel\.E.*GPa"),
        (BEAM, ("materials", "steel", "E"), 2.1e5, False, r"materials\.steel\.E.*N/mm\^2"),
        (BEAM, ("materials", "steel", "rho"), 0.0, False, r"materials\.steel\.rho.*> 0"),
        (BEAM, ("sections", "bar", "A"), 0.0, False, r"sections\.bar\.A.*> 0"),
        (BEAM, ("sections", "bar", "Iz"), -1e-9, False, r"sections\.bar\.Iz.*> 0"),
        (BEAM, ("sections", "bar", "J"), "big", False, r"sections\.bar\.J.*number"),
        (BEAM, ("frame", "length"), 0.0, False, r"frame\.length.*> 0"),
        (BEAM, ("frame", "section"), "nope", False, r"frame\.section.*unknown section.*bar"),
        (BEAM, ("frame", "n_elements"), 3, False, r"c_p.*even"),
        (EXPLICIT, ("frame", "nodes", "c"), [0.0, 3.0, 0.0], False, r"coincide"),
        (EXPLICIT, ("frame", "supports"), {}, False, r"no supports"),
        (EXPLICIT, ("frame", "supports", "a"), "glued", False, r"supports\.a.*unknown support kind"),
        (EXPLICIT, ("frame", "top_beam", "to"), "zz", False, r"unknown node"),
    ],
)
def test_bad_input_names_field_value_and_range(base, path, value, delete, match):
    with pytest.raises(GantryError, match=match):
        parse_model(variant(base, path, value, delete))


def test_element_with_unknown_node():
    d = copy.deepcopy(EXPLICIT)
    d["frame"]["elements"][1]["nodes"] = ["b", "q"]
    with pytest.raises(GantryError, match=r"frame\.elements\[1\]\.nodes.*unknown node.*'q'"):
        parse_model(d)


def test_orientation_vector_parallel_to_element():
    d = copy.deepcopy(EXPLICIT)
    d["frame"]["elements"][0]["vecxz"] = [0, 2, 0]
    with pytest.raises(GantryError, match=r"vecxz.*parallel"):
        parse_model(d)


def test_mechanism_named_in_error(tmp_path):
    d = copy.deepcopy(EXPLICIT)
    d["frame"]["supports"] = {"a": "pinned", "d": "pinned"}  # pinned portal in 3D: sways freely
    f = tmp_path / "mech.toml"
    f.write_text(_toml(d))
    code, out, err = run_cli(["modal", str(f)])
    assert code == 2 and "Traceback" not in err
    assert "mech.toml" in err and "singular" in err and "unrestrained DOFs" in err


def test_too_many_modes_from_cli():
    code, out, err = run_cli(["modal", "ss_beam", "--modes", "500"])
    assert code == 2 and "n_modes" in err and "1..119" in err


def test_file_errors_name_the_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(_toml(variant(BEAM, ("materials", "steel", "E"), 210.0)))
    with pytest.raises(GantryError) as exc:
        load_model(f)
    assert str(f) in str(exc.value) and "materials.steel.E" in str(exc.value) and "210" in str(exc.value)
    f.write_text("this is = = not toml")
    with pytest.raises(GantryError, match="not valid TOML"):
        load_model(f)
    with pytest.raises(GantryError, match="not found"):
        load_model(tmp_path / "missing.toml")


def run_cli(argv, capsys=None):
    """Run the CLI in a subprocess (exit code, stdout, stderr)."""
    p = subprocess.run([sys.executable, "-m", "gantryctl.cli", *argv], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


@pytest.mark.parametrize("path", shipped_models(), ids=lambda p: p.stem)
def test_every_shipped_model_loads_and_runs_modal(path, capsys):
    m = load_model(path)
    if "frame" not in m.extra.get("scenario", {}) and m.frame is None:  # pragma: no cover
        pytest.fail("model without a frame")
    assert main(["modal", str(path), "--modes", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["frequencies_hz"]) == 4 and len(out["mode_types"]) == 4
    assert np.all(np.diff(out["frequencies_hz"]) >= 0) and out["frequencies_hz"][0] > 0


def test_modal_table_text():
    code, out, err = run_cli(["modal", "ss_beam", "--modes", "2"])
    assert code == 0 and "35.15" in out and "vertical" in out or "lateral" in out


def _toml(d):
    """Minimal TOML writer for the test dicts (tables, arrays of tables, scalars, lists)."""
    lines = []

    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    def table(prefix, t):
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f'"{k}" = {val(v)}')
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{prefix}.{k}]]")
                    for kk, vv in item.items():
                        lines.append(f'"{kk}" = {val(vv)}')

    table("", d)
    return "\n".join(lines) + "\n"


def test_io_validates_into_a_spec_and_fe_builds_it():
    """io reads and validates a [frame] into a pure-data FrameSpec; fe.builders builds it."""
    import ast
    import inspect

    from gantryctl import io as gio
    from gantryctl.fe.builders import build_frame
    from gantryctl.params import FrameSpec

    data, _ = gio.read_toml("thesis_frame")
    spec, _, _ = gio.parse_frame_spec(data)
    assert isinstance(spec, FrameSpec) and spec.builder == "gantry"
    built = build_frame(spec)
    ref = gio.load_model("thesis_frame").frame
    np.testing.assert_array_equal(built.nodes, ref.nodes)
    np.testing.assert_array_equal(built.elements, ref.elements)
    assert built.cp_node == ref.cp_node and len(built.top_beam) == 10
    # explicit frames too: the spec lists nodes and members by label, nothing built
    spec, _, _ = gio.parse_frame_spec(EXPLICIT)
    kw = spec.kwargs()
    assert spec.builder == "explicit" and [m["ends"] for m in kw["members"]] == [("a", "b"), ("b", "c"), ("d", "c")]
    assert kw["top_beam"] == ("b", "c", None)
    frame = build_frame(spec)
    assert frame.n_elements == 8 and frame.nodes[frame.cp_node].tolist() == [2.0, 3.0, 0.0]
    # io uses no FE construction internals (FrameBuilder, private helpers), only build_frame
    tree = ast.parse(inspect.getsource(gio))
    names = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)} | {
        n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert not {"FrameBuilder", "_centre_node", "builders"} & names


def test_a_file_is_read_once_per_process_until_it_changes(tmp_path, monkeypatch):
    """Several modules ask io for the same file in one command: one disk read, private copies."""
    import os

    from gantryctl import io as gio

    f = tmp_path / "m.toml"
    f.write_text('[model]\nname = "a"\n')
    reads = []
    orig = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: reads.append(self) or orig(self))
    a, _ = gio.read_toml(f)
    b, _ = gio.read_toml(f)
    assert len(reads) == 1 and a == b == {"model": {"name": "a"}}
    a["model"]["name"] = "mutated"  # a caller's copy is its own
    assert gio.read_toml(f)[0]["model"]["name"] == "a" and len(reads) == 1
    f.write_text('[model]\nname = "bb"\n')
    os.utime(f, ns=(1, 10**18))  # a changed file (size and mtime) is read again
    assert gio.read_toml(f)[0]["model"]["name"] == "bb" and len(reads) == 2
