"""Recorded steps replayed at every solver tolerance (granular.study.tolerance_replay;
issue 16 item 1): the capture is faithful, the replay converges to an exact solve of the
step's complementarity problem, and its error falls as tol falls."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from granular.study import figures_replay
from granular.study import tolerance_replay as tr


@pytest.fixture(scope="module")
def dense_records():
    """Two steps of a sheared e = 0, nu = 0.8 run (N = 200, dt = 1e-3, tol = 1e-4): one
    large cluster, near pairs joining through rounds."""
    recs, p_s = tr.record_steps(0.0, 0.8, dt=1e-3, n_grains=200, seed=5, transient=1.5,
                                k_steps=2, every=20, tol=1e-4)  # fmt: skip
    assert len(recs) == 2 and p_s.size == 1 + 20
    return recs


def test_replay_at_the_run_tol_reproduces_the_run_bit_for_bit(dense_records):
    """The recorded problem solved at the run's own tol and sweep cap gives the run's own
    impulses, contact pairs, sweeps and complementarity residual exactly; its static stress
    equals the run's series to rounding (a different summation order)."""
    for s in dense_records:
        pb = tr.prepare(s)
        r = pb.replay(s["tol"], max_iter=s["max_iter"])
        sel = r["P"] > 0
        assert sel.sum() == s["own_P"].size > 50
        assert np.array_equal(r["P"][sel], s["own_P"])
        assert np.array_equal(r["i"][sel], s["own_i"]) and np.array_equal(r["j"][sel], s["own_j"])
        assert r["sweeps"] == s["own_sweeps"] and r["comp"] == s["own_comp"]
        # a second replay of the same problem (the restore is complete) is identical too
        r2 = pb.replay(s["tol"], max_iter=s["max_iter"])
        assert np.array_equal(r2["P"], r["P"]) and np.array_equal(r2["vx"], r["vx"])
        V = float(s["L"]) ** 2
        p_s, s_s = tr.step_stress(r["nx"], r["ny"], r["dist"], r["P"], float(s["dt"]), V)
        sxx, syy, sxy = s["own_sigma_s"]
        assert math.isclose(p_s, 0.5 * (sxx + syy), rel_tol=1e-12)
        assert math.isclose(s_s, -sxy, rel_tol=1e-12)


def test_tight_replay_equals_the_exact_reference(dense_records):
    """At tol = 1e-10 the replay's impulses equal the exact solve of the step's problem over
    every pair within the gap margin (built in numpy, certified complementary) to 1e-8, with
    the same active set; the reference is a genuine multi-round problem."""
    s = dense_records[-1]
    pb = tr.prepare(s)
    ref = tr.reference_solve(s)
    P_ref = ref["P"]
    w = ref["W"] @ P_ref + ref["q"]
    scale = np.abs(ref["q"]).max()
    assert P_ref.min() >= 0 and w.min() > -1e-12 * scale
    assert np.abs(P_ref * w).max() < 1e-12 * scale * P_ref.max()
    assert (P_ref > 0).sum() > 50 and ref["cond"] < 1e5
    r = pb.replay(1e-10)
    assert r["converged"] and r["rounds"] >= 1
    P = tr.on_reference(ref, r["i"], r["j"], r["P"])
    assert np.array_equal(P > 0, P_ref > 0)
    assert np.abs(P - P_ref).max() < 1e-8 * P_ref.max()
    (row,) = tr.measure_step(pb, ref, tols=(1e-10,), timing=False)
    assert row["imp_err_l2"] < 1e-8 and abs(row["p_s"] / row["p_s_ref"] - 1) < 1e-8
    assert row["comp"] < 1e-8 and row["comp_ref_problem"] < 1e-8


def test_impulse_error_falls_with_tol(dense_records):
    """On a recorded dense step, the impulse error against the exact solve falls (nearly)
    monotonically over tol = 1e-2 ... 1e-8: no step up by more than 20 %, and six decades of
    tol buy at least four decades of error; the sweeps grow as tol falls."""
    s = dense_records[0]
    pb = tr.prepare(s)
    rows = tr.measure_step(pb, tr.reference_solve(s), tols=tr.TOLS, timing=False)
    err = np.array([r["imp_err_l2"] for r in rows])
    sweeps = np.array([r["sweeps"] for r in rows])
    assert [r["tol"] for r in rows] == sorted(tr.TOLS, reverse=True)
    assert np.all(err[1:] <= 1.2 * err[:-1]), err
    assert err[-1] < 1e-4 * err[0] and err[0] > 0
    assert np.all(np.diff(sweeps) >= 0) and sweeps[-1] > sweeps[0]
    # the true complementarity residual falls with it
    comp = np.array([r["comp"] for r in rows])
    assert comp[-1] < 1e-4 * comp[0]


def test_summary_and_advice_on_a_synthetic_table(tmp_path):
    """summarise(): errors relative to the mean reference stress; largest_enough_tol(): the
    largest tol below the one-run error with every smaller tol also below; the figure is
    written as PNG and PDF."""
    rows = []
    for tol, dp in ((1e-2, 0.05), (1e-3, 0.01), (1e-4, 0.001)):
        for k, pref in enumerate((1.0, 3.0)):
            rows.append({"e": 0.5, "nu": 0.7, "dt": 1e-3, "N": 10, "step": k, "tol": tol,
                         "run_tol": 1e-4, "K": 3, "n_active": 2, "imp_err_l2": dp,
                         "imp_err_max": dp, "p_s": pref * (1 - dp), "s_s": -pref * (1 + dp),
                         "p_s_ref": pref, "s_s_ref": -pref, "comp": dp, "comp_ref_problem": dp,
                         "cpu_s": 1e-6 / tol**0.1, "sweeps": 3, "updates": 6, "rounds": 0,
                         "converged": True, "capped": False})  # fmt: skip
    steps = pd.DataFrame(rows, columns=tr.STEP_COLUMNS)
    table = tr.summarise(steps, {(0.5, 0.7): (0.02, "test")})
    assert list(table.columns) == tr.TABLE_COLUMNS
    t = table.set_index("tol")
    # mean |dp_k| / mean p_ref = dp (relative errors equal at both steps)
    assert np.allclose(t["p_s_err"], [0.001, 0.01, 0.05]) and np.allclose(
        t["p_s_bias"], t["p_s_err"] * -1
    )
    assert np.allclose(t["s_s_bias"], [-0.001, -0.01, -0.05])
    assert t["enough"].tolist() == [True, True, False]
    adv = tr.largest_enough_tol(table)
    assert adv["tol_enough"].tolist() == [1e-3]
    paths = figures_replay.make_figure(table, tmp_path / "tolerance_replay.png")
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)


def test_the_benchmark_script_writes_its_tables_and_figure(tmp_path):
    """benchmarks/tolerance_replay.py, run as a user runs it (tiny sizes): the summary table
    has one row per tol with the documented columns, the per-step table one row per step
    and tol, and the figure is written."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "tolerance_replay.py"
    cmd = [sys.executable, str(script), "--cells", "0,0.79", "--n-grains", "100", "--steps",
           "2", "--every", "10", "--transient", "0.3", "--tols", "1e-2", "1e-6", "--batches",
           "1", "--batch-s", "0.001", "--out-dir", str(tmp_path)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    table = pd.read_csv(tmp_path / "tolerance_replay.csv")
    steps = pd.read_csv(tmp_path / "tolerance_replay_steps.csv")
    assert list(table.columns) == tr.TABLE_COLUMNS and len(table) == 2
    assert list(steps.columns) == tr.STEP_COLUMNS and len(steps) == 4
    # without --stat-error: the recording run's own block error of p^s
    assert (table["err_source"] == "block error of p^s of the recording run").all()
    assert (table["rel_err_one_run"] > 0).all() and table["rel_err_one_run"].nunique() == 1
    assert (tmp_path / "tolerance_replay.png").is_file()
    assert (tmp_path / "tolerance_replay.pdf").is_file()
