"""``granular tolerance-replay`` as a user runs it (issue 16): options in --help, a tiny
replay with its metadata, the summary and advice from a per-step table and the study's
tables, bad input (one line, exit 2, nothing written)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from granular.study import speed_vs_error as sve
from granular.study import tolerance_replay as tr


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "granular", "tolerance-replay", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)  # fmt: skip


def test_help_lists_every_option_with_its_default_and_range():
    r = run("--help")
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    opts = ("--cells", "--tols", "--steps", "--every", "--transient", "--dt", "--n-grains",
            "--seed", "--run-tol", "--batches", "--batch-s", "--error-table", "--from-steps",
            "--out-steps", "--out-table", "--dt-bias", "--out-advice")  # fmt: skip
    for opt in opts:
        assert opt in text, opt
    assert "(default 8)" in text and "[1/gamma_dot], in (0, 0.01]" in text
    assert "nu in (0, 0.82]" in text and "in [10, 4000]" in text


@pytest.mark.parametrize(
    "args, message",
    [
        (["--tols", "2"], "--tols = 2"),
        (["--cells", "0.5"], "'0.5' is not of the form E,NU"),
        (["--cells", "0.5,0.9"], "nu = 0.9"),
        (["--n-grains", "5"], "--n-grains = 5"),
        (["--dt", "0"], "--dt = 0"),
        (["--steps", "0"], "--steps = 0"),
        (["--from-steps", "missing.csv", "--out-table", "t.csv"], "does not exist"),
        (["--dt-bias", "x.csv"], "--out-advice and --dt-bias go together"),
        (["--out-steps", "s.txt"], "must end in .csv"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, message):
    full = list(args) if "--out-steps" in args or "--from-steps" in args else [
        *args, "--out-steps", "s.csv", "--out-table", "t.csv"]  # fmt: skip
    r = run(*full, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_bad_csv_is_one_line(tmp_path):
    bad = tmp_path / "steps.csv"
    bad.write_text("a,b\n1,2\n")
    r = run("--from-steps", str(bad), "--out-table", str(tmp_path / "t.csv"))
    assert r.returncode == 2 and "lacks the columns" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "t.csv").exists()


def _points(cells):
    """A convergence_points.csv of the study, two dt per cell, chosen numbers."""
    rows = []
    for k, (e, nu) in enumerate(cells):
        for dt in (1e-3, 2e-3):
            for q, v, one in (("p_s", 2.0, 0.04 * (k + 1)), ("s_s", 1.0, 0.03 * (k + 1))):
                rows.append({"e": e, "nu": nu, "observable": q, "dt": dt, "value": v,
                             "err_one_run": one if dt == 1e-3 else 9.0,
                             "error_scale": 1.5})  # fmt: skip
    return pd.DataFrame(rows)


def _dt_bias(cells):
    """A dt_bias.csv with known ``enough`` flags: for the first cell p^s is enough at the
    two smaller dt, s^s at all three (-> dt_enough 2e-3); the second fails at the smallest
    (-> NaN)."""
    rows = []
    for k, (e, nu) in enumerate(cells):
        for q in ("p_s", "s_s", "z", "lhs_p"):
            for dt, ok in zip((1e-3, 2e-3, 4e-3), ((True, True, False) if q == "p_s" else
                              (True, True, True)), strict=True):  # fmt: skip
                rows.append({"e": e, "nu": nu, "observable": q, "dt": dt,
                             "wall_per_strain": 0.1 / dt, "value": 1.0, "extrapolated": 1.0,
                             "rel_bias": 0.0, "rel_bias_err": 0.01, "rel_err_one_run": 0.02,
                             "enough": ok and k == 0})  # fmt: skip
    return pd.DataFrame(rows)


def test_tiny_replay_then_summary_and_advice(tmp_path):
    """The replay writes its per-step table (one row per recorded step and tol) with a
    .json of parameters, version and threads; --from-steps with the study's tables gives
    the seed-scaled one-run errors of the nearest cell and dt (err_one_run / |value|) and
    the advice (largest dt and tol enough with every smaller one)."""
    import granular

    steps_csv = tmp_path / "steps.csv"
    r = run("--cells", "0,0.7", "0.5,0.3", "--n-grains", "100", "--steps", "2", "--every", "10",
            "--transient", "0.3", "--tols", "1e-2", "1e-6", "--batches", "1", "--batch-s",
            "0.001", "--seed", "3", "--run-tol", "1e-5",
            "--out-steps", str(steps_csv))  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    steps = pd.read_csv(steps_csv)
    assert list(steps.columns) == tr.STEP_COLUMNS and len(steps) == 2 * 2 * 2
    # the recording run's tolerance reaches every recorded step (dt: its default, 1e-3)
    assert (steps["run_tol"] == 1e-5).all() and (steps["dt"] == 1e-3).all()
    meta = json.loads(steps_csv.with_suffix(".json").read_text())
    assert meta["version"] == granular.__version__ and meta["threads"] >= 1
    assert meta["params"]["steps"] == 2 and meta["params"]["cells"] == [[0.0, 0.7], [0.5, 0.3]]
    assert meta["params"]["seed"] == 3 and meta["params"]["run_tol"] == 1e-5
    assert meta["cpu_s"] > 0 and len(meta["own_error"]) == 2
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries

    cells = [(0.0, 0.7), (0.5, 0.3)]
    _points(cells).to_csv(tmp_path / "points.csv", index=False)
    _dt_bias(cells).to_csv(tmp_path / "bias.csv", index=False)
    r = run("--from-steps", str(steps_csv), "--error-table", str(tmp_path / "points.csv"),
            "--dt-bias", str(tmp_path / "bias.csv"), "--out-table", str(tmp_path / "t.csv"),
            "--out-advice", str(tmp_path / "a.csv"))  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    table = pd.read_csv(tmp_path / "t.csv")
    assert list(table.columns) == tr.TABLE_COLUMNS and len(table) == 4
    t = table.set_index(["e", "nu", "tol"])
    # nearest dt to the replay's 1e-3 is 1e-3: err_one_run / value = 0.04/2, 0.03/1 (cell 1)
    assert t.loc[(0.0, 0.7), "rel_err_one_run"].tolist() == pytest.approx([0.02, 0.02])
    assert t.loc[(0.0, 0.7), "rel_err_one_run_s"].tolist() == pytest.approx([0.03, 0.03])
    assert t.loc[(0.5, 0.3), "rel_err_one_run"].tolist() == pytest.approx([0.04, 0.04])
    assert json.loads((tmp_path / "t.json").read_text())["params"]["from_steps"] == str(steps_csv)
    adv = pd.read_csv(tmp_path / "a.csv")
    assert list(adv.columns) == sve.ADVICE_COLUMNS
    a = adv.set_index(["e", "nu"])
    assert a.loc[(0.0, 0.7), "dt_enough"] == 2e-3  # p^s fails at 4e-3
    assert a.loc[(0.0, 0.7), "dt_enough_s_s"] == 4e-3
    assert math.isnan(a.loc[(0.5, 0.3), "dt_enough"])  # the smallest dt already fails
    # tol: errors of a 100-grain replay are far below 2 %: the largest replayed is enough
    ok = table.groupby(["e", "nu"])["enough"].all()
    for (e, nu), row in a.iterrows():
        assert (row["tol_enough"] == 1e-2) == bool(ok.loc[(e, nu)])
        assert row["tol_values"] == "1e-06;0.01"


def test_advice_rules_on_synthetic_tables():
    """advice_table: 'enough' must hold at the value and at every smaller one; a replayed
    cell farther than CELL_MATCH from a study cell is not used for it."""
    bias = _dt_bias([(0.5, 0.7)])
    tol = pd.DataFrame({"e": 0.5, "nu": 0.3, "tol": [1e-6, 1e-4, 1e-2],
                        "enough": [True, False, True], "rel_err_one_run": 0.02,
                        "rel_err_one_run_s": 0.03, "p_s_err": [1e-7, 1e-5, 1e-3],
                        "s_s_err": 1e-5, "cpu_us_per_step": 1.0, "err_source": "x"})  # fmt: skip
    adv = sve.advice_table(bias, tol)
    assert adv["dt_enough"].tolist() == [2e-3] and np.isnan(adv["tol_enough"].iloc[0])
    tol["nu"] = 0.7
    adv = sve.advice_table(bias, tol)
    assert adv["tol_enough"].tolist() == [1e-6]  # 1e-4 fails, so 1e-2 does not count
    assert adv["regime"].tolist() == ["dense"]


# ---------------------------------------------------------------- figures ------------------


def _peer(path, cells=((0.5, 0.7), (0.0, 0.79))):
    """A synthetic peer table in benchmarks/peer_lammps.py's columns: LAMMPS at two finite
    stiffnesses and the extrapolated k = inf row, and the granular run, per cell."""
    rows = []
    for e, nu in cells:
        for q, base in (("p_s", 0.05), ("s_s", 0.03), ("T", 0.08)):
            for k, w in ((1e4, 2.0), (1e5, 6.0)):
                d = base * 1e4 / k
                rows.append({"e": e, "nu": nu, "engine": "lammps", "k": k,
                             "contact_time": k**-0.5, "n_seeds": 3, "wall_s_per_strain": w,
                             "observable": q, "value": 1 + d, "err": 0.01,
                             "dev_from_limit": d, "dev_from_limit_err": 0.3 * d})  # fmt: skip
            rows.append({"e": e, "nu": nu, "engine": "lammps", "k": "inf", "contact_time": 0.0,
                         "n_seeds": 3, "wall_s_per_strain": math.nan, "observable": q,
                         "value": 1.0, "err": 0.01, "dev_from_limit": 0.0,
                         "dev_from_limit_err": 0.01})  # fmt: skip
            rows.append({"e": e, "nu": nu, "engine": "granular", "k": math.nan,
                         "contact_time": math.nan, "n_seeds": 3, "wall_s_per_strain": 0.7,
                         "observable": q, "value": 0.99, "err": 0.01, "dev_from_limit": -0.01,
                         "dev_from_limit_err": 0.012})  # fmt: skip
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def _sve(path):
    """A speed_vs_error.csv of one cell: tol varied at one dt, the finest the reference."""
    from granular.study.speed_vs_error import COLUMNS

    rows = []
    for i, tol in enumerate((1e-6, 1e-4, 1e-2)):
        r = dict.fromkeys(COLUMNS, math.nan)
        r.update(e=0.5, nu=0.7, dt=5e-4, tol=tol, wall_per_strain=0.3 - 0.05 * i,
                 is_reference=i == 0, path="x")  # fmt: skip
        for q in ("p_s", "s_s", "z"):
            r[f"err_{q}"], r[f"err_{q}_err"] = (0.0, math.nan) if i == 0 else (0.01 * i, 0.02)
        rows.append(r)
    pd.DataFrame(rows, columns=COLUMNS).to_csv(path, index=False)
    return path


def _plot(*args):
    return subprocess.run([sys.executable, "-m", "granular", "plot", *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_speed_vs_error_figure_with_the_peer_missing_or_present(tmp_path):
    """`granular plot speed_vs_error --peer`: draws with a peer table, and with a missing
    one (its panel says so, exit 0); a peer table without the documented columns is one
    line, exit 2."""
    sve_csv = _sve(tmp_path / "sve.csv")
    for name, peer in (("with", _peer(tmp_path / "peer.csv")), ("missing", tmp_path / "no.csv")):
        out = tmp_path / f"{name}.png"
        r = _plot("speed_vs_error", "--speed-vs-error", str(sve_csv), "--peer", str(peer),
                  "--out", str(out))  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        assert out.stat().st_size > 10_000 and out.with_suffix(".pdf").is_file()
    bad = tmp_path / "bad.csv"
    bad.write_text("e,nu\n0.5,0.7\n")
    r = _plot("speed_vs_error", "--speed-vs-error", str(sve_csv), "--peer", str(bad), "--out",
              str(tmp_path / "bad.png"))  # fmt: skip
    assert r.returncode == 2 and "lacks the columns" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "bad.png").exists()


def test_peer_panels_one_per_cell_with_rows(tmp_path):
    """A panel per cell of the peer table, each with every LAMMPS stiffness and the
    granular point (the k = inf row has no time: not drawn)."""
    from granular.study import figures as gf

    peer = gf.peer_table(_peer(tmp_path / "peer.csv"))
    fig = gf.fig_speed_vs_error(pd.read_csv(_sve(tmp_path / "sve.csv")), peer)
    titles = [ax.get_title() for ax in fig.axes]
    assert sum(t.startswith("soft-contact peer") for t in titles) == 2
    ax = next(a for a in fig.axes if a.get_title().endswith("e = 0.5, nu = 0.7"))
    # 3 observables x (2 stiffnesses + granular) markers (error-bar caps are "_")
    pts = [ln for ln in ax.get_lines() if ln.get_marker() not in ("None", None, "", "_")]
    assert len([p for p in pts if len(p.get_xdata()) == 1]) == 9
    assert sum(p.get_marker() == "*" for p in pts) == 3  # granular, one per observable
    assert gf.peer_table(None) == (None, None)
    assert "benchmarks/peer_lammps.py" in gf.peer_table(tmp_path / "missing.csv")[1]


def test_tolerance_replay_figure_with_the_advice(tmp_path):
    """`granular plot tolerance_replay` from a summary table and an advice table (both
    synthetic, in the documented columns)."""
    rows = []
    for tol in (1e-2, 1e-4, 1e-6):
        r = dict.fromkeys(tr.TABLE_COLUMNS, 1e-3 * tol)
        r.update(e=0.5, nu=0.7, dt=1e-3, N=100, tol=tol, steps=2, cpu_us_per_step=5 - tol * 100,
                 sweeps_mean=10, unconverged=0, rel_err_one_run=0.02, rel_err_one_run_s=0.03,
                 err_source="test", enough=True)  # fmt: skip
        rows.append(r)
    table = tmp_path / "tolerance_replay.csv"
    pd.DataFrame(rows, columns=tr.TABLE_COLUMNS).to_csv(table, index=False)
    advice = tmp_path / "advice.csv"
    sve.advice_table(_dt_bias([(0.5, 0.7)]), pd.read_csv(table)).to_csv(advice, index=False)
    out = tmp_path / "tr.png"
    r = _plot("tolerance_replay", "--tolerance-replay", str(table), "--advice", str(advice),
              "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert out.stat().st_size > 10_000 and out.with_suffix(".pdf").is_file()
