"""The user's path through the command line for what the internals tests cover elsewhere:
``simulate --target-error`` and the large-dt warning, and the options of ``collect`` and
``plot`` that the workflow passes (a tiny two-cell study, reduced and collected by
subprocess, every option on the command line)."""

from __future__ import annotations

import csv
import json

import pytest
from cli_helpers import cli

SMALL = ["--n-grains", "100", "--sample-every", "0.1", "--threads", "1",
         "--progress-every", "0"]  # fmt: skip


def ok(r):
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    return r


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_target_error_stops_the_run_early(tmp_path):
    """A loose --target-error ends a 30-strain run once p^s and s^s are known to 5 % (after
    --min-strain), says so in run.json, and the tables hold exactly the steps run."""
    out = tmp_path / "run"
    ok(cli("simulate", "--out", out, "--e", 0.5, "--nu", 0.6, "--dt", 2e-3, "--strain", 30,
           "--transient", 1, "--target-error", 0.05, "--min-strain", 2, *SMALL))  # fmt: skip
    run = json.loads((out / "run.json").read_text())
    assert run["params"]["target_error"] == 0.05 and run["params"]["min_strain"] == 2.0
    stop = run["stopped_early"]
    assert stop is not None, run
    assert stop["rel_err_p_s"] < 0.05 and stop["rel_err_s_s"] < 0.05
    full = round((30 + 1) / 2e-3)  # transient + strain at shear rate 1
    assert run["steps"] < full
    import pyarrow.parquet as pq

    assert pq.read_metadata(out / "series.parquet").num_rows == run["steps"]
    grains = pq.read_table(out / "grains.parquet", columns=["step"]).column("step")
    assert max(grains.to_pylist()) == run["steps"]  # the last sample is the stopping step


def test_large_dt_is_warned_on_stderr_and_recorded(tmp_path):
    """dt = 0.02 moves grains by more than 5 % of d per step: one warning line on stderr,
    the same text in run.json's warnings, and the run still completes (exit 0)."""
    out = tmp_path / "run"
    r = ok(cli("simulate", "--out", out, "--e", 0.5, "--nu", 0.6, "--dt", 0.02,
               "--strain", 2, "--transient", 0.5, *SMALL))  # fmt: skip
    warned = [ln for ln in r.stderr.splitlines() if "warning" in ln and "per step" in ln]
    assert len(warned) == 1, r.stderr
    run = json.loads((out / "run.json").read_text())
    assert any(w in warned[0] for w in run["warnings"]), (warned, run["warnings"])


def test_reduce_says_when_the_error_of_ell_is_likely_an_underestimate(tmp_path):
    """An elastic run of 80 sampled steps: enough for 20 time blocks, too few for blocks long
    against the force sums' correlation time (granular.observables.stats flags that; its
    rule is checked against AR(1) in tests/unit/test_forces.py). `granular reduce` says so in
    one stderr line, with the same text in observables.json's warnings."""
    eq = tmp_path / "eq"
    ok(cli("simulate", "--out", eq, "--e", 1.0, "--shear-rate", 0, "--nu", 0.5, "--dt", 2e-3,
           "--time", 10, "--transient", 2, "--n-grains", "200", "--sample-every", "0.1",
           "--threads", "1", "--progress-every", "0"))  # fmt: skip
    r = ok(cli("reduce", eq))
    warned = [ln for ln in r.stderr.splitlines() if "warning" in ln and "underestimate" in ln]
    assert len(warned) == 1 and "xi_el_corr" in warned[0], r.stderr
    assert "xi_el_corr: errors from only" not in r.stderr  # 20 blocks or more: the other rule
    obs = json.loads((eq / "observables.json").read_text())
    assert any(w in warned[0] for w in obs["warnings"]), (warned, obs["warnings"])


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """Two sheared cells at one nu (two e) and their elastic run, reduced by subprocess."""
    root = tmp_path_factory.mktemp("study")
    eq = root / "eq"
    ok(cli("simulate", "--out", eq, "--e", 1.0, "--shear-rate", 0, "--nu", 0.7,
           "--dt", 2e-3, "--time", 2, "--transient", 0.5, *SMALL))  # fmt: skip
    ok(cli("reduce", eq, "--out", eq / "observables.json"))
    cells = []
    for e in (0.0, 0.5):
        d = root / f"e={e}"
        ok(cli("simulate", "--out", d, "--e", e, "--nu", 0.7, "--dt", 2e-3, "--strain", 3,
               "--transient", 1, *SMALL))  # fmt: skip
        ok(cli("reduce", d, "--equilibrium", eq, "--out", d / "observables.json"))
        cells.append(d)
    return root, eq, cells


def test_collect_writes_every_table_it_is_asked_for(tiny_study, tmp_path):
    root, eq, cells = tiny_study
    t = tmp_path
    r = ok(cli("collect", "--cells", *cells, "--equilibrium", eq / "observables.json",
               "--xi-estimator", "chem", "--out-observables", t / "obs.csv",
               "--out-collapse", t / "collapse.csv", "--out-equilibrium", t / "eq.csv",
               "--out-collapse-stats", t / "stats.csv"))  # fmt: skip
    # the last stderr line is the command's own CPU count, in the form study_cpu reads
    from benchmarks.study_cpu import USAGE

    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("granular collect: done in") and float(USAGE.match(last)[1]) > 0
    obs = rows(t / "obs.csv")
    assert sorted(float(r["e"]) for r in obs) == [0.0, 0.5]
    assert {float(r["nu"]) for r in obs} == {0.7}
    assert len(rows(t / "eq.csv")) == 1
    col = rows(t / "collapse.csv")
    assert len(col) == 2 and {r["xi_estimator"] for r in col} == {"chem"}
    stats = rows(t / "stats.csv")
    assert {"span", "chem", "corr"} <= {r["estimator"] for r in stats}


def test_collect_rejects_an_unknown_estimator(tiny_study, tmp_path):
    root, eq, cells = tiny_study
    r = cli("collect", "--cells", *cells, "--xi-estimator", "box",
            "--out-observables", tmp_path / "o.csv")  # fmt: skip
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "box" in r.stderr and "corr" in r.stderr
    assert not (tmp_path / "o.csv").exists()


@pytest.fixture(scope="module")
def collected(tiny_study, tmp_path_factory):
    """The tiny study's observables, collapse and equilibrium tables (collect, once)."""
    root, eq, cells = tiny_study
    t = tmp_path_factory.mktemp("tables")
    ok(cli("collect", "--cells", *cells, "--equilibrium", eq / "observables.json",
           "--out-observables", t / "obs.csv", "--out-collapse", t / "collapse.csv",
           "--out-equilibrium", t / "eq.csv"))  # fmt: skip
    return t


@pytest.mark.parametrize(
    "name, extra",
    [
        ("stress_small_e", ["--e-values", "0.5", "0", "--xi-threshold", "1.5"]),
        ("network", []),
        ("collapse", ["--xi-estimator", "span"]),
        ("collapse_estimators", []),
    ],
)
def test_plot_draws_from_collected_tables(collected, tmp_path, name, extra):
    t = collected
    png = tmp_path / f"{name}.png"
    ok(cli("plot", name, "--observables", t / "obs.csv", "--collapse", t / "collapse.csv",
           "--equilibrium", t / "eq.csv", *extra, "--out", png))  # fmt: skip
    assert png.stat().st_size > 10_000  # a drawn figure, not an empty canvas
    assert png.with_suffix(".pdf").is_file()


@pytest.mark.parametrize("name", ["polar", "deflection"])
def test_plot_draws_from_reduced_cells(tiny_study, tmp_path, name):
    """`plot polar --cell DIR` and `plot deflection --cells DIR...` read a reduced cell's
    observables.distributions.json (C(theta), F_bc(theta); P_C(x))."""
    root, eq, cells = tiny_study
    where = ["--cell", cells[0]] if name == "polar" else ["--cells", *cells]
    png = tmp_path / f"{name}.png"
    ok(cli("plot", name, *where, "--out", png))
    assert png.stat().st_size > 10_000 and png.with_suffix(".pdf").is_file()


def _obs(d):
    return json.loads((d / "observables.json").read_text())


def test_collect_sweep_table_and_its_reference(tiny_study, tmp_path):
    """`collect --sweep RUN... --out-speed-vs-error`: one row per run; the finest (dt, tol)
    run of the cell is the reference, every error is |q - q_ref| / |q_ref| of the runs'
    observables.json, and the finest-tol runs at two dt give the linear dt -> 0 value."""
    root, eq, cells = tiny_study
    runs = []
    for dt, tol in ((2e-3, 1e-2), (2e-3, 1e-5), (1e-3, 1e-5)):
        d = tmp_path / f"dt={dt}" / f"tol={tol}"
        ok(cli("simulate", "--out", d, "--e", 0.5, "--nu", 0.7, "--dt", dt, "--tol", tol,
               "--strain", 2, "--transient", 0.5, *SMALL))  # fmt: skip
        runs.append(d)
    ok(cli("reduce", *runs, "--equilibrium", eq))
    out = tmp_path / "sve.csv"
    ok(cli("collect", "--sweep", *runs, "--out-speed-vs-error", out))
    table = {(float(r["dt"]), float(r["tol"])): r for r in rows(out)}
    assert sorted(table) == [(1e-3, 1e-5), (2e-3, 1e-5), (2e-3, 1e-2)]
    ref = _obs(runs[2])
    assert [k for k, r in table.items() if r["is_reference"] == "True"] == [(1e-3, 1e-5)]
    for (dt, tol), d in zip(((2e-3, 1e-2), (2e-3, 1e-5), (1e-3, 1e-5)), runs, strict=True):
        r = table[(dt, tol)]
        for q in ("p_s", "s_s", "z"):
            want = abs(_obs(d)[q] - ref[q]) / abs(ref[q])
            assert float(r[f"err_{q}"]) == pytest.approx(want, rel=1e-9, abs=1e-15), (dt, q)
    # linear in dt through (1e-3, q1), (2e-3, q2): q(0) = 2 q1 - q2
    q1, q2 = ref["p_s"], _obs(runs[1])["p_s"]
    assert float(table[(2e-3, 1e-2)]["p_s_richardson"]) == pytest.approx(2 * q1 - q2, rel=1e-9)
    r = cli("collect", "--sweep", *runs)
    assert r.returncode == 2 and "--sweep needs --out-speed-vs-error" in r.stderr


def test_collect_out_size_and_plot_xi_vs_n(tiny_study, tmp_path):
    """`collect --cells ... --out-size` on a cell at two N (the N series): one row per N with
    each estimator's xi/xi_el from the cells' observables.json, and the box-limited verdicts
    set only where two N exist; `plot xi_vs_n --size` draws it."""
    root, eq, cells = tiny_study
    big = tmp_path / "N=200"
    ok(cli("simulate", "--out", big, "--e", 0.5, "--nu", 0.7, "--dt", 2e-3, "--strain", 3,
           "--transient", 1, *SMALL, "--n-grains", "200"))  # fmt: skip
    ok(cli("reduce", big, "--equilibrium", eq))
    out = tmp_path / "size.csv"
    ok(cli("collect", "--cells", cells[1], big, cells[0], "--out-observables",
           tmp_path / "o.csv", "--out-size", out))  # fmt: skip
    table = rows(out)
    two = [r for r in table if float(r["e"]) == 0.5]
    assert [int(float(r["n_grains"])) for r in two] == [100, 200]
    for r, d in zip(two, (cells[1], big), strict=True):
        for est in ("corr", "chem", "span"):
            want = _obs(d)[f"xi_ratio_{est}"]
            got = float(r[f"xi_ratio_{est}"]) if r[f"xi_ratio_{est}"] else None
            assert got == (pytest.approx(want) if want is not None else None), est
        assert r["box_limited_corr"] in ("True", "False") and r["changes_lhs_p"] in (
            "True",
            "False",
        )
    one = [r for r in table if float(r["e"]) == 0.0]  # a single N: no verdict
    assert len(one) == 1 and one[0]["box_limited_corr"] == "" and one[0]["changes_lhs_p"] == ""
    png = tmp_path / "xi_vs_n.png"
    ok(cli("plot", "xi_vs_n", "--size", out, "--out", png))
    assert png.stat().st_size > 10_000 and png.with_suffix(".pdf").is_file()
