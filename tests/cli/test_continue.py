"""``granular simulate --continue DIR --strain MORE`` (issue 15), through the command line.

A run of strain 2 against a run of strain 1 continued by 1, same seed. Exact at the junction:
the continued run starts from the first run's final state bit for bit, at the same step,
time, strain and Lees-Edwards offset (so the first solve sees the same contact geometry,
images included). After it: the same physics within the solver tolerance, then statistics.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from granular.observables.stats import block_average

GR = [sys.executable, "-m", "granular", "simulate", "--progress-every", "0"]
CELL = ["--e", "0.5", "--nu", "0.75", "--dt", "0.01", "--n-grains", "100", "--transient",
        "0.2", "--sample-every", "0.1"]  # fmt: skip
S1 = 100  # steps of strain 1 at dt 0.01 (and a sampled step: (100 - 20) % 10 == 0)


def _run(args):
    r = subprocess.run(GR + args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("continue")
    _run(CELL + ["--strain", "2", "--out", str(d / "two")])
    _run(CELL + ["--strain", "1", "--out", str(d / "one")])
    _run(["--continue", str(d / "one"), "--strain", "1", "--out", str(d / "cont")])
    return d


def _t(d, name):
    return pq.read_table(d / f"{name}.parquet").to_pandas()


def test_junction_is_exact(runs):
    one, two, cont = (_t(runs / k, "grains") for k in ("one", "two", "cont"))
    a = one[one.step == S1].sort_values("i").reset_index(drop=True)
    b = cont[cont.step == S1].sort_values("i").reset_index(drop=True)
    c = two[two.step == S1].sort_values("i").reset_index(drop=True)
    assert len(a) == 100
    for k in ("x", "y", "vx", "vy", "d", "m"):
        np.testing.assert_array_equal(a[k], b[k])  # DIR's final state, bit for bit
        np.testing.assert_array_equal(c[k], b[k])  # = the uninterrupted run at that step
    run = json.loads((runs / "cont" / "run.json").read_text())
    assert run["steps"] == 2 * S1 and run["continued_from"]["step"] == S1
    assert run["params"]["e"] == 0.5 and run["params"]["strain"] == pytest.approx(2.0)
    s_cont, s_two = _t(runs / "cont", "series"), _t(runs / "two", "series")
    np.testing.assert_array_equal(s_cont.step, np.arange(S1, 2 * S1))
    tail = s_two[s_two.step >= S1].reset_index(drop=True)
    np.testing.assert_array_equal(s_cont.t, tail.t)
    np.testing.assert_array_equal(s_cont.strain, tail.strain)
    # the first step's contact geometry: same pairs, same Lees-Edwards images, same distances
    # (the offset at step S1 continues; a reset to zero would change the image pairs)
    k1 = _t(runs / "cont", "contacts")
    k2 = _t(runs / "two", "contacts")
    k1 = k1[k1.step == S1].sort_values(["i", "j"]).reset_index(drop=True)
    k2 = k2[k2.step == S1].sort_values(["i", "j"]).reset_index(drop=True)
    assert (k2.image != 0).any() and len(k1) == len(k2)
    for k in ("i", "j", "image", "dist", "nx", "ny"):
        np.testing.assert_array_equal(k1[k], k2[k])
    # the first solve starts cold (no warm start in the tables): the same solution to the
    # solver's tolerance (tol = 1e-4 relative; 10 tol of the mean impulse allowed)
    np.testing.assert_allclose(k1.impulse, k2.impulse, rtol=0, atol=1e-3 * k2.impulse.mean())


def test_same_statistics_after_the_junction(runs):
    s_cont, s_two = _t(runs / "cont", "series"), _t(runs / "two", "series")
    tail = s_two[s_two.step >= S1]
    for name, f in (("p_s", lambda s: 0.5 * (s.sigma_s_xx + s.sigma_s_yy)),
                    ("s_s", lambda s: -s.sigma_s_xy), ("T", lambda s: s["T"])):  # fmt: skip
        a, b = block_average(f(s_cont).to_numpy()), block_average(f(tail).to_numpy())
        assert abs(a.mean - b.mean) < 3 * np.hypot(a.err, b.err), (name, a, b)


def test_reduce_reads_a_continued_run(runs):
    r = subprocess.run([sys.executable, "-m", "granular", "reduce", str(runs / "cont")],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    obs = json.loads((runs / "cont" / "observables.json").read_text())
    assert obs["steps"] == 2 * S1


@pytest.mark.parametrize(
    "extra, needle",
    [(["--strain", "1", "--e", "0.3"], "--e cannot be changed"),
     ([], "give --strain MORE"), (["--strain", "-1"], "strain = -1.0 is out of range")],
)  # fmt: skip
def test_bad_continuations(runs, tmp_path, extra, needle):
    r = subprocess.run(GR + ["--continue", str(runs / "one"), "--out", str(tmp_path / "x")]
                       + extra, capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


def test_continue_of_a_missing_run(tmp_path):
    r = subprocess.run(GR + ["--continue", str(tmp_path / "none"), "--strain", "1", "--out",
                             str(tmp_path / "x")], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "no run.json" in r.stderr


def test_continue_is_an_option_of_its_own():
    """``--continue`` is a declared alias of ``--continue-from``, not argparse's prefix
    abbreviation (which would break as soon as a second option began with --continue)."""
    import argparse

    from granular.commands.simulate import add_arguments

    h = subprocess.run(GR + ["--help"], capture_output=True, text=True)
    assert h.returncode == 0 and "--continue-from DIR, --continue DIR" in h.stdout
    p = argparse.ArgumentParser(allow_abbrev=False)
    add_arguments(p)
    assert p.parse_args(["--out", "x", "--continue", "D"]).continue_from == "D"


def test_continue_with_a_bad_thread_variable_is_one_line(runs, tmp_path):
    """NUMBA_NUM_THREADS that is not an integer: exit 2 with one line, as a fresh run gives
    (the --continue path read it without the check and raised a traceback)."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "x"}
    r = subprocess.run(
        GR + ["--continue", str(runs / "one"), "--strain", "0.1", "--out", str(tmp_path / "n")],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "NUMBA_NUM_THREADS = 'x'" in r.stderr
    assert "Traceback" not in r.stderr
