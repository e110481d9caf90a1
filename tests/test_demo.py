"""``gantryctl demo``: the report it writes holds every figure and table, with the numbers it prints.

One short demo (``--short --json``) runs in a temporary directory; the HTML is parsed with
``html.parser``: every ``<img>`` must be an embedded PNG, every table non-empty, and every
number in the tables must equal (as the report formats it) the JSON summary the command
printed. The physics numbers are checked against their references (thesis Table 5.1, the
rigid pendulum, the rigid coupled swing frequency).
"""

import base64
import contextlib
import io
import json
import math
import os
import subprocess
import sys
import types

import pytest

from html_page import Page

from gantryctl import __version__
from gantryctl.cli import main
from gantryctl.commands.demo import text_summary
from gantryctl.report import format_number
from gantryctl.result import SimulationResult


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    d = tmp_path_factory.mktemp("demo") / "gantryctl-report"
    # in its own process, as a user runs it (the benchmark's worker pool stays out of pytest)
    p = subprocess.run([sys.executable, "-m", "gantryctl.cli", "demo", "--short", "--svg", "--json", "--out", str(d)],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert p.returncode == 0, p.stderr
    out, err = p.stdout, p.stderr
    data = json.loads(out)
    page = Page()
    page.feed((d / "index.html").read_text(encoding="utf-8"))
    return d, data, page, err


def test_report_written_where_the_json_says(demo):
    d, data, _, err = demo
    assert data["report"] == str(d / "index.html")
    assert data["gantryctl"] == __version__ and data["short"] is True
    # progress bars only on a terminal: nothing from tqdm in captured output
    assert "it/s" not in err and "%|" not in err and "stage/s" not in err


def test_every_figure_is_an_embedded_png_and_also_a_file(demo):
    d, data, page, _ = demo
    names = {"mode_shapes", "case2_cp", "case1_histories", "case1_spectrum", "case3_histories", "case3_spectrum",
             "bode_family", "step_family", "pole_migration"}
    if "skipped" not in data["benchmark"]:
        names.add("benchmark_closed_loop")
    assert len(page.images) == len(names)
    for img in page.images:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    for n in names:
        assert (d / "figures" / f"{n}.png").stat().st_size > 20_000
    # --svg: a vector copy of each figure beside its PNG (without it, PNG only)
    assert sorted(p.stem for p in (d / "figures").glob("*.svg")) == sorted(names)
    for n in names:
        assert (d / "figures" / f"{n}.svg").read_text(encoding="utf-8").lstrip().startswith("<?xml")


def test_demo_writes_svg_only_when_asked():
    from gantryctl.cli import build_parser

    parser = build_parser(only="demo")
    assert parser.parse_args(["demo"]).svg is False and parser.parse_args(["demo", "--svg"]).svg is True


def test_every_table_is_present_and_filled(demo):
    _, data, page, _ = demo
    want = {"modes", "case2", "case1", "case3", "linear", "migration"}
    if "skipped" not in data["benchmark"]:
        want.add("benchmark")
    assert want <= set(page.tables)
    for tid, rows in page.tables.items():
        assert len(rows) >= 2, tid
        assert all(len(r) == len(rows[0]) for r in rows), tid
        assert all(c for r in rows[1:] for c in r[:1]), tid


def test_table_numbers_equal_the_json_output(demo):
    _, data, page, _ = demo
    fmt = format_number
    m = data["modes"]
    rows = page.tables["modes"][1:]
    assert [r[1] for r in rows] == [fmt(f) for f in m["frequency_hz"]]
    assert [r[2] for r in rows] == m["type"]
    assert [r[4] for r in rows] == [fmt(v) for v in m["m_eff_y"]]
    for r in page.tables["case2"][1:]:
        v = data["case2"]["runs"][r[0]]
        assert r[1:] == [fmt(v["peak_cp_y_mm"]), fmt(v["static_cp_y_mm"]), fmt(v["daf"])]
    for r in page.tables["case1"][1:]:
        v = data["case1"]["runs"][r[0]]
        assert r[1:] == [fmt(v[k]) for k in ("f_theta_hz", "f_phi_hz", "max_abs_dtheta_deg", "max_abs_cp_y_mm")]
    for r in page.tables["case3"][1:]:
        v = data["case3"]["runs"][r[0]]
        assert r[1:] == [fmt(v[k]) for k in ("final_x_T_m", "max_abs_theta_deg", "max_abs_cp_x_mm",
                                             "max_abs_cp_y_mm", "daf_cp_y")]
    fam = data["linear"]["family"]
    assert [r[0] for r in page.tables["linear"][1:]] == [fmt(s) for s in fam["s_m"]]
    assert [r[1] for r in page.tables["linear"][1:]] == [fmt(f) for f in fam["swing_hz"]]
    if "skipped" not in data["benchmark"]:
        runs = data["benchmark"]["runs"]
        body = page.tables["benchmark"][1:]
        assert [r[0] for r in body] == list(runs)
        for r in body:
            mt = runs[r[0]]["metrics"] or {}
            assert r[2] == fmt(mt.get("transfer_time_s")) and r[4] == fmt(mt.get("peak_swing_deg"))
    # the page carries the same summary, less what is only known after it was written
    embedded = page.scripts["summary"]
    assert embedded == {k: v for k, v in data.items()
                        if k not in ("report", "summary_s", "runtime_s", "stage_seconds")}
    # the numbers (the printed summary) are known before the figures are all rendered
    assert 0 < data["summary_s"] <= data["runtime_s"]


def test_demo_numbers_against_their_references(demo):
    _, data, _, _ = demo
    m = data["modes"]
    # thesis Table 5.1 (reconstructed frame: docs/thesis_frame.md)
    assert m["type"][:3] == ["axial", "lateral", "vertical"]
    for f, ref in zip(m["frequency_hz"][:3], (6.56, 6.65, 6.78)):
        assert abs(f - ref) < 0.01
    c = data["crane"]
    assert (c["m_T"], c["m_p"], c["l_p"], c["k"]) == (50.0, 1200.0, 1.0, 2.5e5)  # Table 5.3 from the file
    # case I, rigid crane held at c_p: the pendulum sqrt(g / l) (4-s record: 2 cycles)
    f_pend = math.sqrt(c["g"] / c["l_p"]) / (2 * math.pi)
    assert abs(data["case1"]["runs"]["rigid"]["f_theta_hz"] - f_pend) < 5e-3
    runs = data["case1"]["runs"]
    assert runs["rigid"]["max_abs_cp_y_mm"] == 0.0 and runs["full"]["max_abs_cp_y_mm"] > 4.0
    assert runs["full"]["f_theta_hz"] < runs["rigid"]["f_theta_hz"]  # the elastic cable lowers it
    # case II: the moving mass' inertia raises the dynamic response above the moving force's
    c2 = data["case2"]["runs"]
    assert c2["moving mass"]["daf"] > c2["moving force"]["daf"] > 1.0
    assert c2["moving mass"]["static_cp_y_mm"] == c2["moving force"]["static_cp_y_mm"]
    # linear plant: the swing pole near the rigid coupled swing sqrt(g/l (1 + m_p/m_T)) / 2 pi
    li = data["linear"]
    assert abs(li["at_cp"]["swing_hz"] / li["rigid_swing_hz"] - 1.0) < 0.01
    assert li["rigid_swing_hz"] == pytest.approx(math.sqrt(9.81 * 5.0) / (2 * math.pi), rel=1e-5)
    mp = li["migration"]["m_p"]["swing_hz"]
    assert mp[0] < mp[-1]  # heavier payload: faster coupled swing (free trolley)
    lp = li["migration"]["l_p"]["swing_hz"]
    assert all(a > b for a, b in zip(lp, lp[1:]))  # longer cable: slower swing


def test_text_summary_shows_the_numbers(demo):
    _, data, _, _ = demo
    text = text_summary(data)
    assert f"{data['modes']['frequency_hz'][0]:.4f} Hz axial" in text
    assert f"DAF {data['case2']['runs']['moving mass']['daf']:6.3f}" in text
    assert len(text.splitlines()) <= 40


def test_saved_runs_feed_gantryctl_report(demo, tmp_path):
    d, _, _, _ = demo
    files = sorted((d / "results").glob("*.npz"))
    assert {p.stem for p in files} == {"case1_rigid", "case1_cable", "case1_frame", "case1_full", "case3_full",
                                       "case3_rigid"}
    # one result from "another version" and "another model": the report says which file
    res = SimulationResult.load(d / "results" / "case3_full.npz")
    odd = SimulationResult(res.time, res.states, res.outputs, res.inputs, res.state_names, res.output_names,
                           res.input_names, dict(res.info, gantryctl="0.0.1", model_hash="0" * 64))
    odd_path = odd.save(tmp_path / "odd.npz")
    rc, out, err = _run(["report", *map(str, files[:2]), str(odd_path), "-o", str(tmp_path / "rep"),
                         "--target", "7.0"])
    assert rc == 0, err
    assert "odd.npz: written by gantryctl 0.0.1" in out and "odd.npz: model hash 000000000000 differs" in out
    page = Page()
    page.feed((tmp_path / "rep" / "index.html").read_text(encoding="utf-8"))
    assert len(page.images) == 3 and {"runs", "metrics"} <= set(page.tables)
    assert [r[0] for r in page.tables["runs"][1:]] == ["case1_cable", "case1_frame", "case3_full"]
    assert (tmp_path / "rep" / "figures" / "time_histories.svg").read_text(encoding="utf-8").lstrip().startswith("<?xml")


def test_report_refuses_an_unwritable_directory_before_any_work(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    rc, out, err = _run(["report", str(tmp_path / "missing.npz"), "-o", str(f)])
    assert rc == 2 and "--out" in err and "not a directory" in err
    rc, out, err = _run(["demo", "--out", str(f / "sub")])
    assert rc == 2 and "--out" in err


def test_benchmark_runs_one_task_per_design_and_rows_come_back_in_benchmark_order(monkeypatch):
    """Every plant of a design runs in one task (the fuzzy design first, flexible before
    rigid): what a design builds once per process is built once; the rows keep the
    benchmark's order (design by design, each one's plants in the file's order)."""
    import gantryctl.design as design
    from gantryctl.commands import demo as dm

    calls = []

    def fake_run_one(spec, plant):
        calls.append((spec.name, plant))
        return types.SimpleNamespace(label=f"{spec.name}/{plant}", design=spec.name, plant=plant, failed=False,
                                     result=None, metrics=None)

    monkeypatch.setattr(design, "run_one", fake_run_one)
    tasks = []

    class Jobs(dm._Jobs):
        def task(self, fn, *args):
            tasks.append(args[0])
            return super().task(fn, *args)

    started = dm._benchmark_start(Jobs(1, ("png",)), short=False)
    designs = started["bench"].designs
    assert len(tasks) == len(designs)
    assert [{s.name for s, _ in t} for t in tasks] == [{t[0][0].name} for t in tasks]  # one design a task
    kinds = [t[0][0].kind for t in tasks]
    assert "fuzzy" not in kinds or kinds[0] == "fuzzy"
    for t in tasks:
        plants = [p for _, p in t]
        assert plants == sorted(plants, key=lambda p: p == "rigid")
    art = {}
    out = dm._benchmark_collect(started, art)
    expected = [f"{d.name}/{p}" for d in designs for p in d.scenario.plants]
    assert list(out["runs"]) == expected
    assert sorted(calls) == sorted((d.name, p) for d in designs for p in d.scenario.plants)


def test_flexible_simulators_are_built_before_the_first_study(monkeypatch):
    """The crane simulators (whose construction starts their compiles) exist before the
    modal analysis runs, case III's full model first."""
    from gantryctl import simulators
    from gantryctl.commands import demo as dm
    from gantryctl.fe import assemble as fa

    # modules that bind modal_analysis by name at import: imported now, before the patch,
    # so that none binds the patched function for the rest of the session
    import gantryctl.basis  # noqa: F401
    import gantryctl.cases  # noqa: F401
    import gantryctl.newmark  # noqa: F401
    import gantryctl.simulate  # noqa: F401
    import gantryctl.studies  # noqa: F401

    order = []
    real_fe, real_modal = simulators.FECrane.__init__, fa.modal_analysis

    def fe_init(self, *a, **k):
        order.append(("FECrane", k.get("drive") is None, k.get("flexibility")))
        return real_fe(self, *a, **k)

    class _Stop(Exception):
        """Stops the demo at the modal analysis: only the order is checked."""

    def modal(*a, **k):
        order.append(("modal",))
        raise _Stop

    monkeypatch.setattr(simulators.FECrane, "__init__", fe_init)
    monkeypatch.setattr(fa, "modal_analysis", modal)
    monkeypatch.setattr(dm, "_benchmark_start", lambda jobs, short: {"skipped": "test"})
    args = types.SimpleNamespace(model=dm.DEFAULT_MODEL, modes=4, short=True)
    with pytest.raises(_Stop):
        dm.compute(args, dm._Progress(8, enabled=False))
    assert order[-1] == ("modal",)
    assert order[0] == ("FECrane", True, "full")  # case III (force drive) first
    assert len(order) == 4
