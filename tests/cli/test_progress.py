"""Progress lines of ``granular simulate`` (issue 15): at least every --progress-every
seconds even inside one long chunk, plain lines, and no effect on the tables."""

import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from granular.errors import UserError
from granular.sim.engine import N_SF, N_SI, SI_ITER
from granular.sim.params import RunParams
from granular.sim.progress import Progress

CMD = [sys.executable, "-m", "granular", "simulate", "--e", "0.5", "--nu", "0.75", "--dt",
       "0.01", "--n-grains", "120", "--strain", "1.5", "--transient", "0.5"]  # fmt: skip


class _SlowEngine:
    """Stands in for Engine: ``per_step`` wall seconds per step, rows tagged with the step."""

    def __init__(self, per_step):
        self.per_step = per_step
        self.step = 0
        self.calls = []

    def run(self, k, sample_first=False):
        time.sleep(k * self.per_step)
        f = np.zeros((k, N_SF))
        i = np.zeros((k, N_SI), dtype=np.int64)
        i[:, SI_ITER] = np.arange(self.step, self.step + k)
        self.calls.append((self.step, k, sample_first))
        self.step += k
        return f, i, ({"at": self.step - k} if sample_first else None)


def test_lines_come_inside_one_long_chunk(capsys):
    eng = _SlowEngine(0.002)
    prog = Progress(RunParams(e=0.5, nu=0.5, dt=0.01), sys.stderr, every=0.25)
    prog._cold = False  # the fake engine compiles nothing
    t0 = time.perf_counter()
    f, i, smp = prog.run(eng, 1000, True, 1000)  # one chunk of ~2 s
    wall = time.perf_counter() - t0
    lines = capsys.readouterr().err.splitlines()
    # a header and one line per 0.25 s (sub-chunks of ~1 s would give at most 3)
    assert len(lines) - 1 >= int(wall / 0.25) - 2, lines
    assert len(eng.calls) > 2
    # the pieces join into the chunk's rows in order; only the first samples contacts
    assert np.array_equal(i[:, SI_ITER], np.arange(1000)) and f.shape == (1000, N_SF)
    assert smp == {"at": 0} and [c[2] for c in eng.calls] == [True] + [False] * (len(eng.calls) - 1)
    assert "\r" not in "".join(lines)


def test_off_runs_the_chunk_whole(capsys):
    eng = _SlowEngine(0.0)
    prog = Progress(RunParams(e=0.5, nu=0.5, dt=0.01), sys.stderr, every=0)
    prog.run(eng, 500, False, 500)
    assert eng.calls == [(0, 500, False)] and capsys.readouterr().err == ""


def test_negative_interval_is_a_user_error():
    with pytest.raises(UserError, match=r"progress_every = -1.0 is out of range"):
        Progress(RunParams(e=0.5, nu=0.5, dt=0.01), sys.stderr, every=-1.0)


def test_tables_do_not_depend_on_progress(tmp_path):
    """Many tiny sub-chunks (a line every millisecond) leave every table bit for bit equal."""
    outs = {}
    for every in ("0", "0.001"):
        out = tmp_path / f"p{every}"
        r = subprocess.run(CMD + ["--out", str(out), "--progress-every", every],
                           capture_output=True, text=True)  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert "\r" not in r.stderr
        outs[every] = (out, r.stderr.splitlines())

    def rows(lines):  # "granular simulate: step strain T p_s s_s sweeps resid rate ETA"
        return [ln for ln in lines if len(ln.split()) == 11 and ln.split()[2].isdigit()]

    table = rows(outs["0.001"][1])
    assert len(table) > 10, outs["0.001"][1]
    assert rows(outs["0"][1]) == []
    steps = [int(ln.split()[2]) for ln in table]
    assert steps == sorted(steps) and steps[-1] <= 150
    for name in ("series", "contacts", "grains"):
        a = pq.read_table(outs["0"][0] / f"{name}.parquet")
        b = pq.read_table(outs["0.001"][0] / f"{name}.parquet")
        assert a.equals(b), name


def test_bad_interval_on_the_command_line(tmp_path):
    r = subprocess.run(CMD + ["--out", str(tmp_path / "x"), "--progress-every", "-2"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "progress_every = -2.0" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "x").exists()
