"""Signals and pipes: Ctrl-C and SIGTERM end a run within 1 s with a clean message and exit
130 / 143, the previous ``--out`` file survives; a closed pipe ends the output quietly.

The runs are real ``gantryctl`` processes (``python -m gantryctl.cli``): signals and pipes
are process matters.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")
CLI = [sys.executable, "-m", "gantryctl.cli"]


def _restore_sigint():
    # a background shell job starts its children with SIGINT ignored: give the child the default
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args, cwd, **kw):
    return subprocess.Popen(CLI + list(args), cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=_restore_sigint, **kw)


def _wait_running(p, seconds=2.0):
    time.sleep(seconds)
    assert p.poll() is None, p.communicate()


LONG_RUNS = {
    # case I, full flexibility (coupled Newmark-RK4 on the full FE frame): minutes of work
    "case1_full": ["simulate", "case1_flexibility", "--only", "full", "--t-end", "600", "--no-progress"],
    # case II moving mass (Newmark with the low-rank update): 0.4 M steps
    "case2_mass": ["simulate", "case2_beam", "--only", "mass", "--dt", "3e-6", "--no-progress"],
}


@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
                         ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("run", sorted(LONG_RUNS))
def test_a_signal_ends_the_run_within_1s_and_keeps_the_previous_file(tmp_path, sig, code, word, run):
    out = tmp_path / "result.npz"
    np.savez(out, previous=np.arange(5.0))
    before = out.read_bytes()
    p = _start(LONG_RUNS[run] + ["--out", str(out)], tmp_path)
    _wait_running(p)
    t0 = time.perf_counter()
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    dt = time.perf_counter() - t0
    err = err.decode()
    assert p.returncode == code, err
    assert dt < 1.0, f"took {dt:.2f} s to stop"
    assert word in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert out.read_bytes() == before  # the previous result is intact
    with np.load(out) as z:
        assert z["previous"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["result.npz"]  # no temporary file left


def test_an_interrupted_write_keeps_the_previous_file(tmp_path, monkeypatch):
    """Ctrl-C inside the write itself (np.savez_compressed half done): the old file stays, no temp file."""
    from gantryctl.result import save_arrays

    out = tmp_path / "r.npz"
    save_arrays(out, {"a": np.arange(3.0)})
    before = out.read_bytes()

    def half_then_interrupt(path, **arrays):
        with open(path, "wb") as f:
            f.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        save_arrays(out, {"a": np.arange(1e6)})
    assert out.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["r.npz"]


def test_a_pipe_closed_before_the_output_ends_quietly(tmp_path):
    """The reader is gone before gantryctl prints (``| head -c 0``): exit 141, nothing on stderr."""
    p = _start(["modal", "thesis_frame", "--modes", "50", "--json"], tmp_path)
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=60)
    assert p.returncode == 141, err
    assert err == ""


def test_json_into_head_prints_the_start_and_no_traceback(tmp_path):
    """``gantryctl modal thesis_frame --json | head -c 10`` through a shell."""
    cmd = (f"{sys.executable} -m gantryctl.cli modal thesis_frame --modes 200 --json 2>{tmp_path / 'err'} "
           f"| head -c 10; echo \" ${{PIPESTATUS[0]}}\"")
    r = subprocess.run(["bash", "-c", cmd], capture_output=True, env=ENV, cwd=tmp_path, timeout=120)
    text = r.stdout.decode()
    assert text.startswith('{\n  "model')  # the first 10 bytes of the JSON
    assert int(text.split()[-1]) in (0, 141)  # 0 when the output fit the pipe before head left
    assert (tmp_path / "err").read_text() == ""


def test_in_process_main_restores_the_sigterm_handler():
    from gantryctl.cli import main

    before = signal.getsignal(signal.SIGTERM)
    assert main(["modal", "portal_frame", "--modes", "2", "--json"]) == 0
    assert signal.getsignal(signal.SIGTERM) is before
