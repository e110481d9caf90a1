"""Figures are drawn from results: the drawn data is the result's data, styles follow the rules.

Synthetic results (known sines, a two-state family) keep these fast; the demo test covers
the figures on real runs.
"""

import base64
import math

import control
import numpy as np
import pytest

from html_page import Page

from gantryctl import __version__
from gantryctl.analysis import dominant_frequencies, transfer_metrics
from gantryctl.cases import run_crane
from gantryctl.errors import GantryError
from gantryctl.fe.assemble import assemble, modal_analysis
from gantryctl.io import load_crane_params, load_model
from gantryctl.linearize import PoleMigration
from gantryctl.report import (HTMLReport, bode_family_figure, check_output_dir, closed_loop_figure, crane_figure,
                              format_number, load_results, metrics_table_rows, mode_shapes_figure, model_colors,
                              phase_portrait, pole_migration_figure, results_report, save_crane_figure,
                              figure_images, spectra_figure, step_family_figure, time_histories_figure)
from gantryctl.result import SimulationResult


def _result(f_theta, *, rigid=False, t_end=20.0, dt=0.01, cp=1e-3, info=None):
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    th = math.radians(5.0) * np.cos(2 * np.pi * f_theta * t)
    x = 2.0 + 0.1 * t
    out = np.vstack([x, th, -2 * np.pi * f_theta * math.radians(5.0) * np.sin(2 * np.pi * f_theta * t),
                     np.full_like(t, 0.1), np.zeros_like(t), (0.0 if rigid else -cp) * (1 + 0.1 * np.sin(40 * t))])
    names = ("x_T", "theta", "theta_dot", "x_T_dot", "f_drive", "cp_y")
    inf = {"simulator": "rigid", "rigid_cable": True} if rigid else {"simulator": "full-fe", "flexibility": "full"}
    inf.update({"gantryctl": __version__, "dt": dt, **(info or {})})
    return SimulationResult(t, out[:2], out, np.zeros((1, t.size)), names[:2], names, ("f_x",), inf)


@pytest.fixture(scope="module")
def results():
    return {"rigid": _result(0.4985, rigid=True), "full": _result(0.4861)}


def test_colours_one_per_model_and_stable_across_figures():
    a = model_colors(["rigid", "full", "PD", "ZVDD"])
    b = model_colors(["full", "ZVDD"])
    assert a["full"] == b["full"] == "tab:blue" and a["rigid"] == "#222222"
    assert len(set(a.values())) == 4


def test_time_histories_draw_the_result_data_rigid_dashed(results):
    fig = time_histories_figure(results, ("theta", "cp_y"))
    ax_th, ax_cp = fig.axes[:2]
    lines = {ln.get_label(): ln for ln in ax_th.lines}
    assert np.allclose(lines["full"].get_ydata(), np.degrees(results["full"]["theta"]))
    assert lines["rigid"].get_linestyle() == "--" and lines["full"].get_linestyle() == "-"
    # the same colour for a model in every panel
    assert lines["full"].get_color() == ax_cp.lines[0].get_color()
    # the rigid frame's cp_y is identically zero: not drawn
    assert [ln.get_label() for ln in ax_cp.lines] == ["full"]
    assert np.allclose(ax_cp.lines[0].get_ydata(), 1e3 * results["full"]["cp_y"])
    assert ax_th.get_ylabel() == "theta [deg]" and ax_cp.get_ylabel() == "cp_y [mm]"
    with pytest.raises(GantryError, match="nothing to plot"):
        time_histories_figure({}, ("theta",))


def test_spectra_peaks_are_labelled_with_the_refined_frequencies(results):
    fig = spectra_figure(results, "theta", fmax=1.5)
    ax = fig.axes[0]
    texts = sorted(t.get_text() for t in ax.texts)
    want = sorted(f"{lab}: {dominant_frequencies(np.degrees(r['theta']), r.dt(), n=1, fmax=1.5)[0].frequency:.4f} Hz"
                  for lab, r in results.items())
    assert texts == want
    assert abs(float(want[0].split()[1]) - 0.4861) < 1e-3 and abs(float(want[1].split()[1]) - 0.4985) < 1e-3
    # labels stacked: no two at the same height
    ys = [t.get_position()[1] for t in ax.texts]
    assert len(set(ys)) == len(ys)


def test_bode_and_step_family_use_python_control_and_a_colour_scale():
    s = np.array([1.0, 2.0, 3.0])
    systems = [control.ss([[0, 1], [-(2 * np.pi * k) ** 2, -0.2]], [[0], [1]], [[1, 0]], 0,
                          inputs=["f_x"], outputs=["theta"]) for k in s]
    f = np.logspace(-1, 1, 50)
    fig = bode_family_figure((s, systems), outputs=("theta",), f_hz=f)
    mag_ax = fig.axes[0]
    ref = np.abs(control.frequency_response(systems[1], 2 * np.pi * f).complex).ravel() * 180 / np.pi
    assert np.allclose(mag_ax.lines[1].get_ydata(), ref, rtol=1e-12)
    assert mag_ax.lines[0].get_color() != mag_ax.lines[2].get_color()
    assert any(a.get_ylabel() == "trolley position s [m]" for a in fig.axes)  # the colour bar
    fig2 = step_family_figure((s, systems), outputs=("theta",), t_end=2.0, amplitude=10.0, n=201)
    r = control.step_response(systems[2], T=np.linspace(0, 2.0, 201))
    assert np.allclose(fig2.axes[0].lines[2].get_ydata(), 10.0 * np.degrees(r.outputs.ravel()))


def test_pole_migration_draws_the_tracked_frequencies():
    v = np.linspace(50.0, 500.0, 5)
    w = 2 * np.pi * np.sqrt(9.81 * (1 + v / 50.0)) / (2 * np.pi)
    P = np.column_stack([1j * w, -1j * w, 1j * np.full(5, 2 * np.pi * 6.5), -1j * np.full(5, 2 * np.pi * 6.5)])
    fig = pole_migration_figure([PoleMigration("m_p", v, P, 6.0)], swing_hz=w[0] / (2 * np.pi))
    ax = fig.axes[0]
    red = [ln for ln in ax.lines if ln.get_color() == "tab:red"]
    assert len(red) == 1 and np.allclose(red[0].get_ydata(), w / (2 * np.pi))
    assert ax.get_xlabel() == "payload mass m_p [kg]" and "s = 6 m" in ax.get_title()


def _drawn(fig):
    """Lay the figure out and draw it as its PNG is; return the renderer."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    figure_images(fig, ("png",))
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def test_titles_clear_of_offset_texts_and_every_text_inside_the_figure(results):
    # c_p of a nanometre (1e-6 mm): the y axis shows an offset text above the panel, where
    # the title is; the swing panel has none and its title is fixed at the top of the axes
    tiny = {"rigid": results["rigid"], "tiny": _result(0.4861, cp=1e-9)}
    fig = time_histories_figure(tiny, ("theta", "cp_y"))
    r = _drawn(fig)
    fig_box = fig.bbox
    ax_th, ax_cp = fig.axes[:2]
    assert ax_cp.yaxis.offsetText.get_text() and not ax_th.yaxis.offsetText.get_text()
    for ax in (ax_th, ax_cp):
        title = ax.title.get_window_extent(r)
        assert title.y0 >= ax.bbox.y1  # above the axes, not on them
        off = ax.yaxis.offsetText
        if off.get_text():
            assert not title.overlaps(off.get_window_extent(r))
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        shown = [t for t in ax.get_xticklabels() if x0 <= t.get_position()[0] <= x1] + \
            [t for t in ax.get_yticklabels() if y0 <= t.get_position()[1] <= y1]  # the ticks in view are drawn
        texts = [ax.title, ax.xaxis.label, ax.yaxis.label, off, *shown]
        for t in texts:
            if t.get_visible() and t.get_text():
                bb = t.get_window_extent(r)
                assert fig_box.x0 <= bb.x0 and bb.x1 <= fig_box.x1 and fig_box.y0 <= bb.y0 and bb.y1 <= fig_box.y1, \
                    t.get_text()


def test_bode_top_row_out_of_the_layout_minor_labels_off():
    s = np.array([1.0, 5.0])
    systems = [control.ss([[0, 1], [-(2 * np.pi) ** 2 * (1 + 0.1 * k), -0.2]], [[0], [1]], [[1, 0]], [[0]],
                          inputs=["f_x"], outputs=["theta"]) for k in range(2)]
    fig = bode_family_figure((s, systems), outputs=("theta",))
    mag, ph = fig.axes[:2]
    assert not mag.xaxis.get_in_layout() and ph.xaxis.get_in_layout()  # no text on the upper x axis
    # 0.1..20 Hz: decades labelled only; minor ticks (and their grid) in view only
    locs = ph.xaxis.get_minorticklocs()
    assert locs.min() >= 0.1 and locs.max() <= 20.0 and np.isclose(locs, 0.2).any() and np.isclose(locs, 9.0).any()
    r = _drawn(fig)
    assert all(not t.get_visible() or not t.get_text() for t in ph.xaxis.get_minorticklabels())
    # the phase axes' labels below the magnitude's ticks: the rows do not overlap
    assert mag.bbox.y0 > ph.xaxis.get_tightbbox(r).y1 - 1 or mag.bbox.y0 > ph.bbox.y1


def test_mode_shapes_on_the_frame(fe):
    modes = modal_analysis(fe, 4)
    fig = mode_shapes_figure(fe, modes, n=4, ncols=2)
    assert len(fig.axes) == 4
    assert fig.axes[0].get_title().startswith(f"mode 1: {modes.frequencies_hz[0]:.3f} Hz, axial")
    with pytest.raises(GantryError, match="modes to draw"):
        mode_shapes_figure(fe, modes, n=5)


def test_closed_loop_and_metrics_table(results):
    m = {lab: transfer_metrics(r.time, r["x_T"], r["theta"], target=4.0, theta_dot=r["theta_dot"])
         for lab, r in results.items()}
    header, body = metrics_table_rows(m)
    assert header == ["metric", "rigid", "full"]
    row = next(b for b in body if b[0].startswith("peak swing"))
    assert row[1:] == [f"{m['rigid'].peak_swing_deg:.4g}", f"{m['full'].peak_swing_deg:.4g}"]
    fig = closed_loop_figure(results, target=4.0, styles={"rigid": ("k", ":")})
    assert fig.axes[0].lines[0].get_linestyle() == ":"
    assert fig.legends  # one legend below the panels


def test_html_report_embeds_png_and_writes_svg(tmp_path, results):
    rep = HTMLReport("t", subtitle="s")
    rep.section("one", "text & <escaped>")
    rep.table(["a", "b [m]"], [["x", 1.23456789], ["y", float("nan")]], table_id="tab")
    rep.figure(time_histories_figure(results, ("theta",)), "Fig One")
    rep.data({"a": 1.5})
    page = rep.write(tmp_path / "out")
    text = page.read_text()
    assert "text &amp; &lt;escaped&gt;" in text and "<td>1.23457</td>" in text and "<td>-</td>" in text
    b64 = text.split('src="data:image/png;base64,')[1].split('"')[0]
    assert base64.b64decode(b64)[:4] == b"\x89PNG"
    assert (tmp_path / "out" / "figures" / "fig_one.svg").stat().st_size > 5_000
    assert (tmp_path / "out" / "figures" / "fig_one.png").read_bytes() == base64.b64decode(b64)
    assert format_number(3) == "3" and format_number(None) == "-" and format_number(True) == "yes"
    # the same report again without SVG: no out-of-date SVG stays, no temporary file either
    rep2 = HTMLReport("t", subtitle="s", svg=False)
    rep2.figure(time_histories_figure(results, ("theta",)), "Fig One")
    rep2.write(tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out" / "figures").iterdir()) == ["fig_one.png"]


def test_output_dir_checked(tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(GantryError, match="not a directory"):
        check_output_dir(f)
    assert check_output_dir(tmp_path / "a" / "b").is_dir()


def test_results_report_names_foreign_files(tmp_path, results):
    p1 = results["full"].save(tmp_path / "ok.npz")
    other = _result(0.5, info={"gantryctl": "9.9.9", "model_hash": "ab" * 32})
    first = _result(0.5, info={"model_hash": "cd" * 32})
    p2, p3 = first.save(tmp_path / "first.npz"), other.save(tmp_path / "other.npz")
    files = load_results([p1, p2, p3])
    assert files[0].notes == []
    assert files[2].notes == ["other.npz: written by gantryctl 9.9.9, this is " + __version__,
                              "other.npz: model hash abababababab differs from first.npz's cdcdcdcdcdcd"]
    page, notes = results_report([p1, p3], tmp_path / "rep", target=4.0)
    assert notes == ["other.npz: written by gantryctl 9.9.9, this is " + __version__]
    html = page.read_text()
    assert html.count("data:image/png;base64,") == 3 and 'id="metrics"' in html
    with pytest.raises(GantryError, match="not found"):
        load_results([tmp_path / "missing.npz"])


# -- the case I/III figure of ``gantryctl simulate --plot`` ---------------------------------
@pytest.fixture(scope="module")
def runs():
    fr = load_model("thesis_frame").frame
    p = load_crane_params()
    return {f: run_crane(fr, p, theta0=math.radians(3), phi0=math.radians(1), t_end=4.0, flexibility=f)
            for f in ("rigid", "full")}


def test_phase_portrait_is_the_run_data(runs):
    th, thd = phase_portrait(runs["full"], "theta")
    assert np.array_equal(th, runs["full"]["theta"]) and np.array_equal(thd, runs["full"]["theta_dot"])
    with pytest.raises(GantryError, match="angle"):
        phase_portrait(runs["full"], "delta")


def test_crane_figure_panels_and_file(runs, tmp_path):
    fig = crane_figure(runs, title="t")
    axes = fig.axes
    assert len(axes) == 6
    # the deviation panel shows flexible minus rigid, the data we computed
    line = axes[2].lines[0]
    assert np.allclose(line.get_ydata(), np.degrees(runs["full"]["theta"] - runs["rigid"]["theta"]))
    assert axes[0].lines[0].get_linestyle() == "--"  # rigid dashed
    out = save_crane_figure(runs, tmp_path / "f.png")
    assert out.stat().st_size > 20_000
    with pytest.raises(GantryError, match="nothing to plot"):
        crane_figure({})


# -- ``gantryctl report`` of the files ``gantryctl simulate --out`` writes (issue 11) -------


def _cli(capsys, *argv):
    from gantryctl.cli import main

    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def _simulate(capsys, scenario, out, t_end):
    rc, _, err = _cli(capsys, "simulate", scenario, "--t-end", t_end, "--no-progress", "--out", out)
    assert rc == 0, err
    return list(np.load(out)["labels"])


def _svg_labels(path, labels):
    """The labels drawn as text in an SVG figure (matplotlib writes each text as a comment)."""
    text = path.read_text(encoding="utf-8")
    return [lab for lab in labels if f"<!-- {lab} -->" in text or f"<!-- {lab}: " in text]


# several runs per file: cases I, II and III (2-4 runs); the MSD scenario writes one
@pytest.mark.parametrize("scenario,t_end,n_runs", [("case3_bangbang", 1.0, 3), ("case1_flexibility", 1.0, 4),
                                                   ("case2_beam", 0.1, 2), ("msd_pendulum", 1.0, 1)])
def test_report_reads_every_run_of_a_simulate_out_file(tmp_path, capsys, scenario, t_end, n_runs):
    from gantryctl.result import load_runs

    f = tmp_path / f"{scenario}.npz"
    labels = _simulate(capsys, scenario, f, t_end)
    assert len(labels) == n_runs
    runs = load_runs(f)
    assert list(runs) == labels
    crane = all("theta" in r for r in runs.values())
    argv = ["report", f, "-o", tmp_path / "rep"] + (["--target", "2.0"] if crane else [])
    rc, out, err = _cli(capsys, *argv)
    assert rc == 0, err
    page = Page((tmp_path / "rep" / "index.html").read_text(encoding="utf-8"))
    # one row per run, labelled, in file order, naming its file; the numbers are the file's
    rows = page.tables["runs"]
    assert rows[0][:2] == ["run", "file"] and [r[:2] for r in rows[1:]] == [[lab, f.name] for lab in labels]
    col = {h: i for i, h in enumerate(rows[0])}
    for row, r in zip(rows[1:], runs.values()):
        assert float(row[col["duration [s]"]]) == pytest.approx(r.time[-1] - r.time[0], rel=1e-5)
        assert row[col["gantryctl"]] == __version__ and row[col["truncated"]] == "no"
        if "theta" in r:
            assert float(row[col["max |theta| [deg]"]]) == pytest.approx(np.degrees(np.abs(r["theta"]).max()),
                                                                          rel=1e-5)
    # every figure embedded as a real PNG, written as PNG and SVG, with every run in its legend
    stems = ["time_histories"] + (["spectrum_theta", "closed_loop"] if crane else [])
    assert [im["alt"] for im in page.images] == [im["alt"] for im in page.images if im["src"].startswith(
        "data:image/png;base64,")] and len(page.images) == len(stems)
    for im in page.images:
        png = base64.b64decode(im["src"].split(",", 1)[1])
        assert png[:4] == b"\x89PNG" and len(png) > 10_000
    figs = tmp_path / "rep" / "figures"
    for stem in stems:
        assert (figs / f"{stem}.png").stat().st_size > 10_000
        assert _svg_labels(figs / f"{stem}.svg", labels) == labels, stem
    if crane:  # the metrics table: one column per run
        assert page.tables["metrics"][0] == ["metric", *labels]
    assert page.notes == [] and "note:" not in out


def test_load_runs_gives_each_run_the_file_provenance(tmp_path, capsys):
    from gantryctl.io import models_dir
    from gantryctl.result import file_hash, load_runs, save_runs

    f = tmp_path / "c3.npz"
    _simulate(capsys, "case3_bangbang", f, 0.2)
    runs = load_runs(f)
    want = file_hash(models_dir() / "thesis_frame.toml")
    for r in runs.values():
        assert r.info["model_hash"] == want and r.info["scenario_file"].endswith("case3_bangbang.toml")
        assert r.info["simulator"] == "full-fe"  # the run's own keys are kept
    # save_runs / load_runs round trip, arrays bit for bit
    g = save_runs(tmp_path / "again.npz", runs, {"note": "x"})
    back = load_runs(g)
    for lab, r in runs.items():
        assert np.array_equal(back[lab].outputs, r.outputs) and back[lab].output_names == r.output_names
        assert back[lab].info == {"note": "x", **r.info}
    one = next(iter(runs.values()))
    assert list(load_runs(one.save(tmp_path / "single.npz"))) == ["single"]


def _rewrite(src, dst, edit):
    """Copy a result file with ``edit(key, array) -> array`` applied to every entry."""
    with np.load(src) as z:
        arrays = {k: edit(k, z[k]) for k in z.files}
    np.savez(dst, **arrays)
    return dst


def test_report_names_results_from_another_gantryctl_version(tmp_path, capsys):
    """Issue 11 bad input: a report of results from another version says which file and
    which version, once per file (not once per run), in the output and on the page."""
    import json

    f = tmp_path / "now.npz"
    _simulate(capsys, "case3_bangbang", f, 0.2)

    def old(key, a):
        if key == "info" or key.endswith("/info"):
            return np.array(json.dumps(dict(json.loads(str(a)), gantryctl="0.0.1", model_hash="0" * 64)))
        return a

    g = _rewrite(f, tmp_path / "old.npz", old)
    rc, out, err = _cli(capsys, "report", f, g, "-o", tmp_path / "rep")
    assert rc == 0, err
    notes = [ln[len("note: "):] for ln in out.splitlines() if ln.startswith("note: ")]
    h = load_results([f])[0].result.info["model_hash"]
    mf = load_results([f])[0].result.info["model_file"]
    assert notes == [f"old.npz: written by gantryctl 0.0.1, this is {__version__}",
                     f"old.npz: model hash 000000000000 differs from now.npz's {h[:12]}",
                     f"old.npz: model file {mf} changed since the run (hash 000000000000, now {h[:12]})"]
    page = Page((tmp_path / "rep" / "index.html").read_text(encoding="utf-8"))
    assert page.notes == notes
    # the same run labels in both files: the second file's runs are named by their file
    assert [r[0] for r in page.tables["runs"][1:]] == ["distance=3.0", "distance=6.0", "distance=12.0",
                                                       "old/distance=3.0", "old/distance=6.0", "old/distance=12.0"]


def test_report_names_a_model_file_changed_since_the_run(tmp_path, capsys):
    from gantryctl.io import models_dir

    for name in ("case2_beam", "ss_beam"):  # the scenario finds its frame beside it
        (tmp_path / f"{name}.toml").write_text((models_dir() / f"{name}.toml").read_text())
    f = tmp_path / "beam.npz"
    _simulate(capsys, tmp_path / "case2_beam.toml", f, 0.05)
    before = load_results([f])[0].result.info["model_hash"]
    with open(tmp_path / "ss_beam.toml", "a") as fh:
        fh.write("\n# edited after the run\n")
    rc, out, err = _cli(capsys, "report", f, "-o", tmp_path / "rep")
    assert rc == 0, err
    from gantryctl.result import file_hash

    now = file_hash(tmp_path / "ss_beam.toml")
    assert out.count("note: ") == 1  # two runs, one file: said once
    assert (f"note: beam.npz: model file {tmp_path / 'ss_beam.toml'} changed since the run (hash {before[:12]}, "
            f"now {now[:12]})") in out


def test_report_refuses_what_it_cannot_read_naming_file_and_field(tmp_path, capsys):
    f = tmp_path / "c3.npz"
    _simulate(capsys, "case3_bangbang", f, 0.2)
    bad = {
        # an array of one run missing
        "part.npz": (lambda k, a: a, lambda arrays: arrays.pop("distance=6.0/states"),
                     ["part.npz", "distance=6.0/states", "incomplete", "expected every array of a result"]),
        # the layout `simulate --out` wrote for MSD scenarios before: histories only
        "msd_old.npz": (None, None, ["msd_old.npz", "states", "no 'states' array", "run the scenario again"]),
        "dup.npz": (lambda k, a: np.array(["x", "x"]) if k == "labels" else a, None,
                    ["dup.npz", "labels", "distinct"]),
        "text.npz": (None, None, ["text.npz", "not a gantryctl result file"]),
    }
    for name, (edit, drop, words) in bad.items():
        p = tmp_path / name
        if name == "msd_old.npz":
            np.savez(p, time=np.arange(3.0), theta=np.zeros(3), y=np.zeros(3), info=np.array("{}"))
        elif name == "text.npz":
            p.write_text("not a zip file")
        else:
            with np.load(f) as z:
                arrays = {k: edit(k, z[k]) for k in z.files}
            if drop:
                drop(arrays)
            np.savez(p, **arrays)
        rc, out, err = _cli(capsys, "report", f, p, "-o", tmp_path / "rep")
        assert rc == 2, name
        assert all(w in err for w in words), (name, err)
        assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "rep" / "index.html").exists()  # nothing written before the refusal
