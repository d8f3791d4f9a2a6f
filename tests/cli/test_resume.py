"""Checkpoints: a run killed with SIGKILL and resumed equals an uninterrupted run (issue 6)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from cli_helpers import tables, wait_for

ARGS = ["simulate", "--e", "0.5", "--nu", "0.7", "--dt", "1e-3", "--n-grains", "300",
        "--strain", "30", "--transient", "1", "--sample-every", "0.1",
        "--checkpoint-every", "1", "--threads", "1", "--seed", "4"]  # fmt: skip


def _cmd(out, *extra):
    return [sys.executable, "-m", "granular", *ARGS, "--out", str(out), *extra]


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_then_resume_equals_uninterrupted(tmp_path):
    ref = tmp_path / "ref"
    subprocess.run(_cmd(ref), check=True, capture_output=True, timeout=600)

    out = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(out / "checkpoint.npz", proc)
    time.sleep(0.05)  # into the next segment
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "run.json").exists()  # a killed run never looks complete
    assert not (out / "series.parquet").exists()

    r = subprocess.run(_cmd(out, "--resume"), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "resuming at step" in r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["resumed_from_step"] > 0
    # --checkpoint-every 1 over 30 strain units at shear rate 1: 30 segments (the default of
    # 5 would give 6), and the kill came after the first checkpoint
    ref_run = json.loads((ref / "run.json").read_text())
    assert ref_run["checkpoints"] == 30 and run["checkpoints"] == 30
    assert run["resumed_from_step"] % 1000 == 0
    a, b = tables(ref), tables(out)
    for name in a:
        assert a[name].equals(b[name]), name  # bit for bit, column by column
    assert not (out / "checkpoint.npz").exists() and not (out / ".parts").exists()


def test_resume_with_other_parameters_starts_afresh(tmp_path):
    """A workflow rerun after a config change passes --resume too: a checkpoint of other
    parameters is discarded (and said so), never continued."""
    out = tmp_path / "run"
    proc = subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(out / "checkpoint.npz", proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    cmd = _cmd(out, "--resume")
    cmd[cmd.index("--seed") + 1] = "5"
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "other parameters was discarded" in r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["resumed_from_step"] is None and run["params"]["seed"] == 5


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_target_error_run_killed_and_resumed_stops_where_the_uninterrupted_one_does(tmp_path):
    """--target-error reads the finished segments' p^s and s^s back on --resume (their block
    errors decide the stop): a killed and resumed run stops at the same step, with the same
    errors and tables, as the uninterrupted one."""
    extra = ("--target-error", "0.05", "--min-strain", "3")
    ref = tmp_path / "ref"
    subprocess.run(_cmd(ref, *extra), check=True, capture_output=True, timeout=600)
    out = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(out, *extra), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    wait_for(out / "checkpoint.npz", proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    r = subprocess.run(_cmd(out, *extra, "--resume"), capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    a, b = (json.loads((d / "run.json").read_text()) for d in (ref, out))
    assert b["resumed_from_step"] > 0
    assert a["stopped_early"] is not None and b["stopped_early"] == a["stopped_early"]
    assert b["steps"] == a["steps"] < 31_000  # stopped before the 30 strain (+1 transient)
    ta, tb = tables(ref), tables(out)
    for name in ta:
        assert ta[name].equals(tb[name]), name
