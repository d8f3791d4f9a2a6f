"""A killed Snakemake study continues with --rerun-incomplete and redoes no finished cell
(issue 6)."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
from test_workflow import ENGINE_READY, SNAKEMAKE, TINY, needs_snakemake, workdir

CELLS = [f"results/cells/e={e}/nu={nu}/dt={dt}/run.json"
         for e in ("0.75", "0") for nu in ("0.3", "0.7") for dt in ("0.004", "0.002")]  # fmt: skip


@needs_snakemake
@pytest.mark.skipif(not ENGINE_READY, reason="granular simulate/reduce not available")
def test_killed_study_resumes_without_redoing_finished_cells(tmp_path):
    wd = workdir(tmp_path)
    (wd / "tiny.yaml").write_text(TINY)
    # targets before --configfile, which takes several values
    cmd = [SNAKEMAKE, "--workflow-profile", "none", "-j1", *CELLS, "--configfile", "tiny.yaml"]
    proc = subprocess.Popen(cmd, cwd=wd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    deadline = time.time() + 240
    done = []
    while time.time() < deadline and proc.poll() is None:
        done = [c for c in CELLS if (wd / c).exists()]
        if len(done) >= 2:
            break
        time.sleep(0.1)
    assert proc.poll() is None and len(done) >= 2, "the study ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # snakemake and the running simulation
    proc.wait()
    done = [c for c in CELLS if (wd / c).exists()]
    stamps = {c: (wd / c).stat().st_mtime_ns for c in done}
    assert len(done) < len(CELLS)
    # the newest cell may have been killed between its last write and Snakemake recording
    # the job as finished: Snakemake then rightly counts it incomplete. The others were
    # recorded before the next job (-j1) started.
    stamps.pop(max(stamps, key=stamps.get))

    subprocess.run([SNAKEMAKE, "--unlock", "--configfile", "tiny.yaml"], cwd=wd, check=True,
                   capture_output=True)  # fmt: skip
    r = subprocess.run([*cmd[:3], "-j2", "--rerun-incomplete", *cmd[4:]], cwd=wd,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert all((wd / c).exists() for c in CELLS)
    for c, t in stamps.items():
        assert (wd / c).stat().st_mtime_ns == t, f"{c} was redone"
