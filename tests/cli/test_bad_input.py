"""Faults and bad input, second round (issue 13): every case through the command line.

Each bad input gives one line on stderr naming the bad value and the valid range, a
non-zero exit (2 bad input, 3 a failed run, 130/143 a signal) and no traceback.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import fields

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_helpers import cli, one_line_error, tables, wait_for

from granular.atomic import PART, is_temporary
from granular.sim.params import RunParams

Q = ["--e", "0.5", "--nu", "0.5", "--dt", "1e-3", "--n-grains", "50", "--strain", "0.2",
     "--transient", "0.1", "--sample-every", "0.02"]  # fmt: skip
# long enough to be interrupted after its first checkpoint (8 segments of 5000 steps)
LONG = ["--e", "0.5", "--nu", "0.7", "--dt", "1e-3", "--n-grains", "200", "--strain", "40",
        "--transient", "1", "--sample-every", "0.1", "--checkpoint-every", "5",
        "--threads", "1", "--seed", "4", "--progress-every", "0"]  # fmt: skip


# ------------------------------------------------------------------ item 1: every field


def test_every_runparams_field_survives_the_command_line(tmp_path):
    """Every RunParams field set on the command line (to a non-default value) is the value
    in run.json's params; a new field without a flag, or a dropped flag, fails here."""
    shear = dict(e=0.4, nu=0.45, dt=0.002, n_grains=40, shear_rate=0.5, strain=0.3,
                 transient=0.05, T0=1.5, seed=3, tol=5e-4, max_iter=4000, sample_every=0.04,
                 polydispersity=0.15, threads=1, skin=0.3, omega=1.3, checkpoint_every=0.1,
                 target_error=0.9, min_strain=0.1, max_steps=10**6, max_output_gb=5.0,
                 max_memory_gb=50.0)  # fmt: skip
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(
        json.dumps(
            {
                "box": 10.0,
                "grains": {
                    "x": [2.0, 5.0],
                    "y": [2.0, 2.0],
                    "vx": [1.0, 0.0],
                    "vy": [0.0, 0.0],
                    "d": [1, 1],
                },
            }
        )
    )
    scene = dict(scene=str(scene_file), time=0.05, e=0.7, dt=1e-3)
    cont = dict(continue_from=str((tmp_path / "shear").resolve()), strain=0.1)
    every = {f.name for f in fields(RunParams)}
    assert set(shear) | set(scene) | set(cont) == every, "give the new field a test value here"
    env = dict(os.environ, NUMBA_NUM_THREADS="2")  # so --threads 1 is not the default
    runs = ((shear, tmp_path / "shear"), (scene, tmp_path / "scene"), (cont, tmp_path / "c"))
    for values, out in runs:
        args = [a for k, v in values.items() for a in ("--" + k.replace("_", "-"), v)]
        r = cli("simulate", *args, "--out", out, "--progress-every", "0", env=env)
        assert r.returncode == 0, r.stderr
        params = json.loads((out / "run.json").read_text())["params"]
        for k, v in values.items():
            if values is cont and k == "strain":  # --strain MORE adds to DIR's strain
                first = json.loads((tmp_path / "shear" / "run.json").read_text())
                reached = first["steps"] * shear["dt"] * shear["shear_rate"]
                assert params["strain"] - reached == pytest.approx(0.1)
                continue
            assert params[k] == v, (k, params[k], v)
            assert params[k] != getattr(RunParams(), k) or k == "threads", k


def test_help_shows_default_and_unit_of_every_option():
    r = cli("simulate", "--help")
    assert r.returncode == 0
    options = r.stdout.split("options:", 1)[1]
    entries = {}
    for chunk in options.split("\n  --")[1:]:
        entries["--" + chunk.split()[0]] = " ".join(chunk.split())
    for f in fields(RunParams):
        flag = "--" + f.name.replace("_", "-")
        text = entries[flag]
        assert "default" in text, flag
        if f.metadata["type"] is float:
            assert "unit" in text or "dimensionless" in text, flag


def test_help_imports_no_numba():
    """--help stays fast by importing neither numba nor pyarrow (its time is measured in the
    README, not asserted here: the machines are shared)."""
    code = ("import sys; from granular import cli\n"
            "try:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('numba' in sys.modules, 'pyarrow' in sys.modules)")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    numba, pyarrow = r.stdout.split()[-2:]
    assert numba == "False" and pyarrow == "False"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--omega", "2.5"], "omega = 2.5"),
        (["--checkpoint-every", "0"], "checkpoint_every = 0.0"),
        (["--target-error", "1.5"], "target_error = 1.5"),
        (["--shear-rate", "inf"], "shear_rate = inf"),  # was blamed on dt
        (["--strain", "nan"], "strain = nan"),
        (["--seed", str(2**63)], "seed = 9223372036854775808"),
        (["--transient", "0.1996"], "transient = 0.1996"),  # rounds to the last step
        (["--skin", "0"], "skin = 0.0"),
        (["--max-steps", "0"], "max_steps = 0"),
    ],
)
def test_bad_value_one_line(args, needle, tmp_path):
    r = cli("simulate", *Q, *args, "--out", tmp_path / "out")
    one_line_error(r, 2, needle, "valid")
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------- items 2, 5: lock and signals, resume


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    r = cli("simulate", *LONG, "--out", out)
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["checkpoints"] == 8  # --checkpoint-every 5 over 40 time units
    return out


def test_second_writer_is_refused_and_touches_nothing(tmp_path):
    out = tmp_path / "run"
    long = [*LONG, "--strain", "5000"]  # 5 10^6 steps: still running when the second starts
    cmd = [sys.executable, "-m", "granular", "simulate", *long, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(out / "checkpoint.npz", proc)
        parts = (out / ".parts").glob("*.parquet")  # finished segments (not .part files)
        before = {f: f.stat().st_mtime_ns for f in parts}
        assert before
        second = cli("simulate", *LONG, "--seed", "5", "--out", out)
        one_line_error(second, 2, "in use by another granular simulate", f"pid {proc.pid}")
        assert proc.poll() is None  # the first is still running: the lock was held
        for f, t in before.items():  # the second writer changed nothing of the first's
            assert f.exists() and f.stat().st_mtime_ns == t
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_checkpoints_exits_and_resume_equals_uninterrupted(sig, code, tmp_path, reference):
    """SIGINT/SIGTERM stop the run at the end of a chunk with a checkpoint and exit 130/143
    in one line; --resume then gives the tables of an uninterrupted run."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "granular", "simulate", *LONG, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(out / "checkpoint.npz", proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert f"stopped by {sig.name}" in last and "--resume" in last
    assert (out / "checkpoint.npz").exists() and not (out / "run.json").exists()
    r = cli("simulate", *LONG, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["resumed_from_step"] > 0
    assert run["checkpoints"] == 9  # the interrupted segment is closed early: one more
    a, b = tables(reference), tables(out)
    for name in a:
        assert a[name].equals(b[name]), name


# ------------------------------------------------------------- item 3: stale derived files


def test_fresh_start_removes_derived_files(tmp_path):
    out = tmp_path / "r"
    assert cli("simulate", *Q, "--out", out).returncode == 0
    for name in ("observables.json", "observables.distributions.json"):
        (out / name).write_text("{}")  # as granular reduce leaves them
    r = cli("simulate", *Q, "--nu", "0.3", "--seed", "7", "--out", out)
    assert r.returncode == 0, r.stderr
    assert not (out / "observables.json").exists()
    assert not (out / "observables.distributions.json").exists()


# ----------------------------------------------------------- item 4: identity, contiguity


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("two")
    for name, e in (("a", "0.5"), ("b", "0.7")):
        args = list(Q)
        args[1] = e
        r = cli("simulate", *args, "--out", base / name)
        assert r.returncode == 0, r.stderr
    return base


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_reduce_refuses_a_table_of_another_run(two_runs, tmp_path):
    a = _copy(two_runs / "a", tmp_path / "a")
    shutil.copy(two_runs / "b" / "contacts.parquet", a / "contacts.parquet")
    one_line_error(cli("reduce", a), 2, "contacts.parquet", "belongs to another run", "run_id")


def _rewrite_series(cell, fn):
    p = cell / "series.parquet"
    t = pq.read_table(p)
    t = fn(t).replace_schema_metadata(t.schema.metadata)
    pq.write_table(t, p)


def test_reduce_refuses_missing_steps(two_runs, tmp_path):
    a = _copy(two_runs / "a", tmp_path / "a")
    _rewrite_series(a, lambda t: pa.concat_tables([t.slice(0, 50), t.slice(80)]))
    one_line_error(cli("reduce", a), 2, "not a contiguous series", "step 80 follows step 49")


def test_reduce_refuses_truncated_series(two_runs, tmp_path):
    a = _copy(two_runs / "a", tmp_path / "a")
    _rewrite_series(a, lambda t: t.slice(0, 150))
    one_line_error(cli("reduce", a), 2, "has 150 steps; run.json says 200")


def test_reduce_refuses_nan_in_series(two_runs, tmp_path):
    a = _copy(two_runs / "a", tmp_path / "a")

    def poison(t):
        T = t.column("T").to_numpy().copy()
        T[150] = float("nan")
        return t.set_column(t.schema.get_field_index("T"), "T", pa.array(T))

    _rewrite_series(a, poison)
    one_line_error(cli("reduce", a), 2, "T = nan at step 150", "finite")


# --------------------------------------------------------------------- item 5: segfaults


def _scene(tmp_path, text=None, **over):
    sc = {"box": 10.0, "shear_rate": 0.0,
          "grains": {"x": [2.0, 5.0], "y": [2.0, 2.0], "vx": [1.0, 0.0], "vy": [0.0, 0.0],
                     "d": [1.0, 1.0]}}  # fmt: skip
    for k, v in over.items():
        (sc["grains"] if k in sc["grains"] else sc)[k] = v
    p = tmp_path / "scene.json"
    p.write_text(text if text is not None else json.dumps(sc))
    return p


SCENE_ARGS = ["--e", "0.5", "--dt", "1e-3", "--time", "0.1"]


@pytest.mark.parametrize(
    ("over", "code", "needles"),
    [
        ({"shear_rate": float("nan")}, 2, ["shear_rate = nan", "valid range"]),
        ({"vx": [1e6, 0.0]}, 2, ["dt = 0.001", "1e+06", "Verlet skin"]),
        ({"box": float("inf")}, 2, ["box = inf", "valid range"]),  # exited 3
        ({"shear_rate": "fast"}, 2, ["shear_rate = 'fast'", "number"]),
        ({"d": [1.0, -1.0]}, 2, ["grains.d", "(0, inf)"]),
        ({"y": [2.0, float("nan")]}, 2, ["grains.y[1] = nan"]),
    ],
)
def test_bad_scene(over, code, needles, tmp_path):
    sp = _scene(tmp_path, **over)
    one_line_error(cli("simulate", "--scene", sp, *SCENE_ARGS, "--out", tmp_path / "o"), code,
                   *needles)  # fmt: skip
    assert not (tmp_path / "o").exists()


def test_scene_is_a_directory(tmp_path):
    one_line_error(cli("simulate", "--scene", tmp_path, *SCENE_ARGS, "--out", tmp_path / "o"), 2,
                   "not a regular file")  # fmt: skip


def test_elastic_scene_uses_the_scenes_shear_rate(tmp_path):
    """e = 1 is refused for sheared steady states; a scene with shear_rate 0 is not sheared,
    whatever --shear-rate's default says (it was refused)."""
    sp = _scene(tmp_path)
    r = cli("simulate", "--scene", sp, "--e", "1", "--dt", "1e-3", "--time", "0.1", "--out",
            tmp_path / "o")  # fmt: skip
    assert r.returncode == 0, r.stderr


def test_long_dt_is_refused_before_the_run(tmp_path):
    r = cli("simulate", "--e", "0.5", "--nu", "0.8", "--dt", "0.2", "--n-grains", "200",
            "--out", tmp_path / "o")  # fmt: skip
    one_line_error(r, 2, "dt = 0.2", "Verlet skin 0.2 d", "valid: dt <=")
    assert not (tmp_path / "o").exists()


def test_max_iter_1_names_the_solver(tmp_path):
    """A run that fails with --max-iter 1 says the solver hit max_iter (not only
    'non-finite state'), and says there is no checkpoint when none was written."""
    r = cli("simulate", "--e", "0", "--nu", "0.8", "--dt", "1e-3", "--n-grains", "200",
            "--strain", "1", "--transient", "0.5", "--max-iter", "1",
            "--out", tmp_path / "o")  # fmt: skip
    one_line_error(r, 3, "max_iter = 1", "no checkpoint was written yet")


# ------------------------------------------------------------------------ item 6: budget


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--dt", "1e-12"], ["steps", "--max-steps"]),
        (["--n-grains", str(10**8), "--max-output-gb", "1e9"], ["memory", "--max-memory-gb"]),
        (
            ["--n-grains", str(10**6), "--max-output-gb", "1e9", "--max-memory-gb", "1"],
            ["memory", "more than 1 GB (--max-memory-gb)"],
        ),  # fmt: skip
        (["--sample-every", "1e-3", "--max-output-gb", "1e-4"], ["GB", "--max-output-gb"]),
    ],
)
def test_budget_refusals_name_the_override(args, needles, tmp_path):
    # refused before any packing of 10^8 grains (which would outlast the timeout)
    r = cli("simulate", *Q, *args, "--out", tmp_path / "o", timeout=60)
    one_line_error(r, 2, *needles)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ items 7, 8: --out etc.


def test_empty_out(tmp_path):
    one_line_error(cli("simulate", *Q, "--out", "", cwd=tmp_path), 2, "--out = ''", "empty")
    assert list(tmp_path.iterdir()) == []


def test_out_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    one_line_error(cli("simulate", *Q, "--out", f), 2, "is not a directory")
    assert f.read_text() == "x"


def test_out_not_utf8(tmp_path):
    bad = os.fsencode(tmp_path) + b"/run\xff"
    r = subprocess.run([sys.executable, "-m", "granular", "simulate", *Q, "--out", bad],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    one_line_error(r, 2, "not a UTF-8 path")


@pytest.fixture
def small_fs(tmp_path):
    """A 2 MB tmpfs (root only; skipped elsewhere)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                       capture_output=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_disk_full_is_one_line_and_leaves_no_part_files(small_fs):
    out = small_fs / "run"
    r = cli("simulate", "--e", "0.5", "--nu", "0.5", "--dt", "1e-3", "--n-grains", "300",
            "--strain", "3", "--transient", "0.1", "--sample-every", "1e-3",
            "--progress-every", "0", "--out", out)  # fmt: skip
    one_line_error(r, 3, "No space left on device", "checkpoint")
    assert not [f for f in out.rglob("*") if is_temporary(f)]
    assert not (out / "run.json").exists()


def test_read_only_out(small_fs, two_runs):
    cell = small_fs / "a"
    shutil.copytree(two_runs / "a", cell)
    subprocess.run(["mount", "-o", "remount,ro", str(small_fs)], check=True)
    one_line_error(cli("simulate", *Q, "--out", small_fs / "new"), 2, "not writable")
    r = cli("reduce", cell, timeout=600)  # reduce --out on a read-only filesystem
    line = one_line_error(r, 2, "cannot write", "read-only")
    assert "observables.json'" in line and PART not in line  # the output, not its temporary


def test_corrupt_checkpoint_with_resume_starts_afresh(tmp_path):
    """A retried workflow job passes --resume: a damaged checkpoint is discarded with a
    warning (kept in run.json) and the run starts again, instead of failing every retry."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "granular", "simulate", *LONG, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(out / "checkpoint.npz", proc)
    proc.kill()
    proc.wait()
    (out / "checkpoint.npz").write_bytes(b"not a checkpoint")
    r = cli("simulate", *LONG, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "checkpoint.npz' was discarded: it cannot be read" in r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["resumed_from_step"] is None
    assert any("was discarded" in w for w in run["warnings"])


# -------------------------------------------------------------- item 9: reduce's messages


def test_reduce_missing_dir_is_not_called_output_directory(tmp_path):
    line = one_line_error(cli("reduce", tmp_path / "nowhere"), 2, "cell directory")
    assert "output directory" not in line


def test_reduce_out_is_a_directory_leaves_nothing(two_runs, tmp_path):
    a = _copy(two_runs / "a", tmp_path / "a")
    target = tmp_path / "outdir"
    target.mkdir()
    one_line_error(cli("reduce", a, "--out", target), 2, "is a directory")
    assert not (tmp_path / "outdir.distributions.json").exists()
    assert list(target.iterdir()) == []


def test_reduce_default_output_is_a_directory_names_no_flag(two_runs, tmp_path):
    """Without --out, a directory in the way of DIR/observables.json is named as such (the
    message spoke of --out, which the user never gave)."""
    a = _copy(two_runs / "a", tmp_path / "a")
    (a / "observables.json").mkdir(exist_ok=True)
    line = one_line_error(cli("reduce", a), 2, "is a directory")
    assert "--out FILE" in line and not line.split("error: ")[1].startswith("--out")
    assert list((a / "observables.json").iterdir()) == []


def test_reduce_prints_its_warnings(tmp_path):
    import reduce_fixtures as rf  # tests/helpers (pyproject: pythonpath)

    rf.write_cell(tmp_path / "cell", n_steps=200, transient=20)
    r = cli("reduce", tmp_path / "cell", timeout=600)
    assert r.returncode == 0, r.stderr
    obs = json.loads((tmp_path / "cell" / "observables.json").read_text())
    warned = [ln for ln in r.stderr.splitlines() if ln.startswith("granular reduce: warning: ")]
    assert obs["warnings"] and len(warned) == len(obs["warnings"].split("; "))


def test_max_iter_caps_every_step_near_pair_rounds_included(tmp_path):
    """`--max-iter N` bounds each step's sweeps, the near-pair rounds included (issue 13 item 9:
    it capped each of up to 21 solves, so a step could sweep many times N). Near jamming at a
    cap far below what the steps need: every step stops at exactly N and is counted."""
    out = tmp_path / "cap"
    r = cli(
        "simulate", "--e", "0", "--nu", "0.8", "--n-grains", "200", "--dt", "0.002",
        "--strain", "0.15", "--transient", "0.05", "--max-iter", "8", "--out", out,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    solver = json.loads((out / "run.json").read_text())["solver"]
    series = pq.read_table(out / "series.parquet").to_pandas()
    assert series["iterations"].max() == solver["iterations_max"] == 8
    assert solver["unconverged_steps"] == len(series) == int((~series["converged"]).sum())
