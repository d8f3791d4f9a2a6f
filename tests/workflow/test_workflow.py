"""The study workflow (issue 4): Snakemake files, config schema, collect, figures, and an
end-to-end run of a tiny study in a temporary directory.

The end-to-end test needs ``granular simulate`` and ``granular reduce``; it is skipped (with
the reason) while either command is missing, and runs otherwise (about a minute on 2 cores).
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # test_workflow, beside this file

from synthetic import write_cells  # noqa: E402

from granular.contracts import FIGURES  # noqa: E402
from granular.errors import UserError  # noqa: E402
from granular.study import collect as gc  # noqa: E402
from granular.study import figures as gf  # noqa: E402
from granular.study.speed_vs_error import COLUMNS as SVE_COLUMNS  # noqa: E402
from granular.study.speed_vs_error import speed_vs_error_table  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SNAKEMAKE = shutil.which("snakemake")
SNAKEFMT = shutil.which("snakefmt")

needs_snakemake = pytest.mark.skipif(SNAKEMAKE is None, reason="snakemake is not installed")


def _has(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


ENGINE_READY = _has("granular.commands.simulate") and _has("granular.commands.reduce")

TINY = """
n_grains: 100
seed: 0
polydispersity: 0.2
threads: 1
shear:
  e: [0.75, 0.0]
  nu: [0.3, 0.7]
  dt: [0.004, 0.002]
  dt_rules: []
  seeds: {count: 2, nu_min: 0.7}
  target_error: null
  strain: 2.0
  transient: 0.5
  tol: 1.0e-4
  max_iter: null
  sample_every: 0.05
equilibrium:
  time: 2.0
  transient: 0.5
  dt: 0.002
  T0: 1.0
  tol: 1.0e-4
  sample_every: 0.1
speed_vs_error:
  cells:
    - {e: 0.0, nu: 0.7}
  dt: [0.004, 0.002]
  tol: [1.0e-3, 1.0e-4]
  design: cross
  strain: 1.5
  transient: 0.5
  max_iter: null
  replay: {steps: 2, every: 10, transient: 0.3, n_grains: 100, tols: [1.0e-2, 1.0e-6],
           batches: 1, batch_s: 0.002}
figures:
  polar_cell: {e: 0.0, nu: 0.79}
  xi_estimator: corr
  xi_threshold: 1.25
size_series: {enabled: false}  # on in the default config; the tiny study stays tiny
equilibrium_dt: {enabled: false}  # likewise (elastic runs at three dt, issue 12)
"""


def workdir(tmp_path: Path) -> Path:
    """A copy of the workflow (Snakefile, workflow/, config/, profiles/) in ``tmp_path``."""
    for name in ("Snakefile", "workflow", "config", "profiles"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, tmp_path / name)
        else:
            shutil.copy(src, tmp_path / name)
    return tmp_path


# the snakemake script installed beside this interpreter, and a PATH without that directory:
# an unactivated virtual environment (or a version manager's shims left out)
BESIDE = Path(sys.executable).parent
BARE_PATH = os.pathsep.join(
    d for d in ("/usr/local/bin", "/usr/bin", "/bin") if Path(d).is_dir() and Path(d) != BESIDE
)


def snakemake(
    cwd: Path, *args: str, timeout: float = 300, bare_path: bool = False
) -> subprocess.CompletedProcess:
    """Run the snakemake CLI in ``cwd`` without the workflow profile. ``bare_path``: run the
    snakemake beside this interpreter with :data:`BARE_PATH`, as ``venv/bin/snakemake`` runs
    from a shell where the environment is not activated."""
    exe, env = SNAKEMAKE, None
    if bare_path:
        exe, env = str(BESIDE / "snakemake"), {**os.environ, "PATH": BARE_PATH}
    return subprocess.run(
        [exe, "--workflow-profile", "none", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


# ---------------------------------------------------------------- Snakemake files ----------


@needs_snakemake
def test_default_target_is_the_study(tmp_path):
    """Plain `snakemake -n` (the root Snakefile's default target) plans the whole study."""
    wd = workdir(tmp_path)
    r = snakemake(wd, "-n", "-j2")
    assert r.returncode == 0, r.stderr + r.stdout
    out = r.stdout + r.stderr
    # reduce_nu_<k>: every run at one nu in one job (issue 10.4), one rule per layout of runs
    for rule in ("simulate", "equilibrate", "reduce_nu_0", "collect", "figure", "default"):
        assert f"\n{rule} " in out or f"\n{rule}  " in out, rule
    # 6 e x 14 nu x 3 dt sheared cells, 2 further seeds at the finest dt of the 7 dense nu
    # (0.7 ... 0.8), an equilibrium run per nu, the N series (N = 1000 and 4000 at four
    # cells, an equilibrium run at each of their three nu per N) (the job table lists the
    # count after the rule name)
    counts = dict(
        line.split()[:2] for line in out.splitlines() if len(line.split()) == 2 and line[0] != " "
    )
    assert counts.get("simulate") == str(6 * 14 * 3)
    assert counts.get("simulate_seed") == str(6 * 7 * 2)
    assert counts.get("equilibrate") == "14"
    # the elastic runs again at three dt (equilibrium_dt)
    # (dt = 0.002 is the equilibrium runs' own: they are its points, not run twice)
    assert counts.get("equilibrate_dt") == str(14 * 2)
    # one reduce job per nu (reduce_nu_<k>) and per (N, nu) of the N series (size_reduce_<k>)
    assert sum(int(v) for k, v in counts.items() if k.startswith("reduce_nu_")) == 14
    assert sum(int(v) for k, v in counts.items() if k.startswith("size_reduce_")) == 2 * 4
    assert counts.get("size_simulate") == str(4 * 2)
    assert counts.get("convergence") == "1"


def _job_counts(out: str) -> dict:
    """The job table of `snakemake -n` (rule, count)."""
    lines = [line.split() for line in out.splitlines() if line and line[0] != " "]
    return {w[0]: w[1] for w in lines if len(w) == 2 and w[1].isdigit()}


@needs_snakemake
def test_workflow_snakefile_and_module_import_plan_the_same_study(tmp_path):
    """`snakemake -s workflow/Snakefile` (its rule all) and a workflow that imports it with
    `module` plan the same jobs as the root Snakefile; the figure rule makes the SPEC 7
    figures of granular.contracts from its table."""
    wd = workdir(tmp_path)
    root = snakemake(wd, "-n", "-j2")
    assert root.returncode == 0, root.stderr + root.stdout
    want = _job_counts(root.stdout + root.stderr)
    want.pop("default")
    direct = snakemake(wd, "-n", "-j2", "-s", "workflow/Snakefile")
    assert direct.returncode == 0, direct.stderr + direct.stdout
    got = _job_counts(direct.stdout + direct.stderr)
    assert got.pop("all") == "1" and got == want
    (wd / "imported").mkdir()
    (wd / "imported" / "Snakefile").write_text(
        'configfile: "config/config.yaml"\n\n\n'
        "module granular:\n"
        '    snakefile:\n        "../workflow/Snakefile"\n'
        "    config:\n        config\n\n\n"
        "use rule * from granular\n"
    )
    mod = snakemake(wd, "-n", "-j2", "-s", "imported/Snakefile", "-d", ".")
    assert mod.returncode == 0, mod.stderr + mod.stdout
    got = _job_counts(mod.stdout + mod.stderr)
    assert got.pop("all") == "1" and got == want
    # one rule draws every figure: SPEC 7's, the converged study's, and the xi study's
    # (deflection always, xi_vs_n with the N series, on in the default config)
    assert want.get("figure") == str(len(FIGURES) + 2)


@needs_snakemake
def test_dense_cells_stop_at_the_target_error(tmp_path):
    """Inside shear.target_error's region the rule passes --target-error, --min-strain and
    the maximum strain as --strain; elsewhere the fixed strain; further seeds likewise."""
    wd = workdir(tmp_path)
    dense = "results/cells/e=0.5/nu=0.7/dt=0.001/run.json"
    seed = "results/seeds/e=0/nu=0.79/dt=0.0005/seed=2/run.json"
    dilute = "results/cells/e=0.5/nu=0.3/dt=0.001/run.json"
    r = snakemake(wd, "-n", "-p", dense, seed, dilute)
    assert r.returncode == 0, r.stderr + r.stdout
    cmds = [ln for ln in (r.stdout + r.stderr).splitlines() if "granular simulate" in ln]
    assert len(cmds) == 3, cmds
    for c in cmds:
        if "nu 0.3" in c:
            assert "--strain 15.0" in c and "--target-error" not in c
        else:
            assert "--target-error 0.02 --min-strain 5.0" in c and "--strain 15.0" in c
    assert any("--seed 2" in c and "results/seeds/" in c for c in cmds)


@needs_snakemake
def test_workflow_profile_default_is_used(tmp_path):
    """A plain `snakemake` picks profiles/default (2 cores)."""
    wd = workdir(tmp_path)
    r = subprocess.run(
        [SNAKEMAKE, "-n"], cwd=wd, capture_output=True, text=True, timeout=120
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "profiles/default" in r.stderr + r.stdout


@needs_snakemake
@pytest.mark.parametrize(
    "bad, message",
    [
        ("n_grain: 100\n", "Additional properties are not allowed ('n_grain' was unexpected)"),
        ("shear:\n  strain: ten\n", "'ten' is not of type 'number'"),
        ("shear:\n  tol: 1e-4\n", "'1e-4' is not valid"),
        ("figures:\n  xi_estimator: best\n", "'best' is not one of"),
        ("shear:\n  seeds: {count: 0}\n", "0 is less than the minimum of 1"),
        ("shear:\n  target_error: {error: 2.0}\n", "is not valid under any of the given schemas"),
    ],
)
def test_schema_rejects_wrong_key_or_type(tmp_path, bad, message):
    wd = workdir(tmp_path)
    (wd / "bad.yaml").write_text(bad)
    r = snakemake(wd, "-n", "--configfile", "bad.yaml")
    assert r.returncode != 0
    out = r.stdout + r.stderr
    assert "Error validating config file" in out
    assert message in out, out[-2000:]


@needs_snakemake
def test_noncanonical_wildcard_is_refused(tmp_path):
    wd = workdir(tmp_path)
    r = snakemake(wd, "-n", "results/cells/e=0.5/nu=0.70/dt=0.001/run.json")
    assert "request nu=0.7 instead" in r.stdout + r.stderr


@needs_snakemake
def test_results_dir_separates_trees(tmp_path):
    """The quick config writes every output under its own results_dir (issue 15), and a
    results_dir given on the command line moves the whole default study."""
    wd = workdir(tmp_path)
    for args, root in (
        (("--configfile", "config/quick.yaml"), "results/quick/"),
        (("--config", "results_dir=elsewhere/run1"), "elsewhere/run1/"),
    ):
        r = snakemake(wd, "-n", "--summary", *args)
        assert r.returncode == 0, (r.stdout + r.stderr)[-2000:]
        rows = [line.split("\t") for line in r.stdout.splitlines() if "\t" in line]
        paths = [row[0] for row in rows if row[0] != "output_file"]
        assert len(paths) > 20, r.stdout[-2000:]
        outside = [p for p in paths if not p.startswith(root)]
        assert not outside, outside[:5]


@needs_snakemake
def test_equilibrium_time_step_series_is_planned_and_switched_off(tmp_path):
    """config equilibrium_dt (issue 12): the quick config runs its elastic runs at two more
    dt (3 nu x 2 dt; the third, equilibrium.dt, is the equilibrium runs'), each reduced,
    under results/quick/equilibrium_dt/, as inputs of the convergence table;
    `equilibrium_dt: {enabled: false}` in a further --configfile plans none, and the
    existing elastic runs (results/.../equilibrium/nu=...) are planned either way."""
    wd = workdir(tmp_path)
    quick = ("--configfile", "config/quick.yaml")
    r = snakemake(wd, "-n", "-j2", *quick)
    assert r.returncode == 0, (r.stdout + r.stderr)[-2000:]
    out = r.stdout + r.stderr
    counts = _job_counts(out)
    assert counts.get("equilibrate_dt") == "6"
    assert counts.get("equilibrate") == "3"
    assert "results/quick/equilibrium_dt/nu=0.79/dt=0.001/observables.json" in out
    (wd / "off.yaml").write_text("equilibrium_dt: {enabled: false}\n")
    r = snakemake(wd, "-n", "-j2", *quick, "off.yaml")
    assert r.returncode == 0, (r.stdout + r.stderr)[-2000:]
    counts = _job_counts(r.stdout + r.stderr)
    assert "equilibrate_dt" not in counts and counts.get("equilibrate") == "3"


@needs_snakemake
def test_every_run_is_reduced_once_in_one_job_per_nu(tmp_path):
    """Issue 10.4: the quick config's plan reduces every run it simulates exactly once, each
    nu's runs in one `granular reduce` (its elastic runs first in the list, the sheared ones
    against that nu's equilibrium run), so a reduce's start-up is paid once per nu."""
    wd = workdir(tmp_path)
    r = snakemake(wd, "-n", "-p", "-j2", "--configfile", "config/quick.yaml")
    assert r.returncode == 0, (r.stdout + r.stderr)[-2000:]
    out = r.stdout + r.stderr
    simulated, reduced = [], []
    for line in out.splitlines():
        words = line.split()
        if "granular" not in words:
            continue
        cmd = words[words.index("granular") + 1]
        if cmd == "simulate":
            simulated.append(words[words.index("--out") + 1])
        elif cmd == "reduce":
            args = words[words.index("reduce") + 1 : words.index(">")]
            eq = args[args.index("--equilibrium") + 1] if "--equilibrium" in args else None
            dirs = args[: args.index("--equilibrium")] if eq else args
            nus = {d.split("nu=")[1].split("/")[0] for d in dirs}
            assert len(nus) == 1, dirs  # one nu per job
            if eq is not None:
                assert eq in dirs and "/equilibrium/" in eq, (eq, dirs)
            reduced.append(dirs)
    flat = [d for dirs in reduced for d in dirs]
    assert sorted(flat) == sorted(set(flat)) == sorted(simulated)
    # the main grid's jobs: one per nu of the grid and the sweep; the N series per (N, nu)
    grid = [d for d in reduced if not d[0].startswith("results/quick/size/")]
    assert len(grid) == len({d[0].split("nu=")[1].split("/")[0] for d in grid})


@needs_snakemake
def test_lint_is_clean(tmp_path):
    wd = workdir(tmp_path)
    r = snakemake(wd, "--lint")
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "Congratulations, your workflow is in a good condition" in out, out


@pytest.mark.skipif(SNAKEFMT is None, reason="snakefmt is not installed")
def test_snakefmt_check():
    r = subprocess.run(
        [SNAKEFMT, "--check", "Snakefile", "workflow"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr + r.stdout


# ---------------------------------------------------------------- collect ------------------


# the force-network model's sums and rhs: tests/unit/test_force_network.py


def test_collect_tables(tmp_path):
    cells, eqs = write_cells(tmp_path / "results")
    obs = gc.observables_table([tmp_path / "results" / "cells"])  # a directory is searched
    assert len(obs) == len(cells) == 12
    assert list(obs.columns[: len(gc.OBSERVABLE_COLUMNS)]) == gc.OBSERVABLE_COLUMNS
    assert obs["path"].str.contains("e=").all()
    col = gc.collapse_table(obs, "chem")
    for part in ("p", "s", "xx"):
        for c in (f"lhs_{part}", f"lhs_{part}_err", f"rhs_{part}_chem", f"rhs_{part}_corr_lin"):
            assert c in col.columns
    assert (col["xi_estimator"] == "chem").all()
    # xi_ratio_corr is null in the dilute synthetic cells: NaN rhs, not an exception
    assert col.loc[col["nu"] == 0.3, "rhs_p_corr"].isna().all()
    eq = gc.equilibrium_table(eqs)
    assert list(eq.columns[: len(gc.EQUILIBRIUM_COLUMNS)]) == gc.EQUILIBRIUM_COLUMNS
    with pytest.raises(UserError, match="does not exist"):
        gc.read_observables(tmp_path / "nope" / "observables.json")


def test_speed_vs_error_table(tmp_path):
    dirs = []
    for dt, tol in [(0.004, 1e-5), (0.002, 1e-5), (0.002, 1e-3)]:
        d = tmp_path / f"e=0/nu=0.7/dt={dt:g}/tol={tol:g}"
        d.mkdir(parents=True)
        run = {"params": {"e": 0.0, "nu": 0.7, "dt": dt, "tol": tol, "shear_rate": 1.0}}
        run.update(steps=int(round(5 / dt)), wall_s=10.0 * 0.004 / dt, n_grains=100)
        (d / "run.json").write_text(json.dumps(run))
        obs = {"p_s": 1 + dt + tol, "p_s_err": 1e-3, "s_s": 0.5, "s_s_err": 1e-3, "z": None}
        (d / "observables.json").write_text(json.dumps(obs))
        dirs.append(d)
    df = speed_vs_error_table(dirs)
    assert list(df.columns) == SVE_COLUMNS
    ref = df[df["is_reference"]]
    assert len(ref) == 1 and ref["dt"].iloc[0] == 0.002 and ref["tol"].iloc[0] == 1e-5
    assert ref["err_p_s"].iloc[0] == 0.0
    coarse = df[(df["dt"] == 0.004)].iloc[0]
    assert coarse["err_p_s"] == pytest.approx(0.002 / (1 + 0.002 + 1e-5))
    assert coarse["wall_per_strain"] == pytest.approx(10.0 / 5.0)
    assert df["err_z"].isna().all()


# ---------------------------------------------------------------- figures ------------------


@pytest.fixture
def tables(tmp_path):
    """Synthetic observables/collapse/equilibrium CSVs like the workflow writes."""
    cells, eqs = write_cells(tmp_path / "results")
    obs = gc.observables_table(cells)
    paths = {k: tmp_path / f"{k}.csv" for k in ("observables", "collapse", "equilibrium")}
    gc.write_csv(obs, paths["observables"])
    gc.write_csv(gc.collapse_table(obs, "corr"), paths["collapse"])
    gc.write_csv(gc.equilibrium_table(eqs), paths["equilibrium"])
    return paths


def _check_written(paths):
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    for p in paths:
        assert p.is_file() and p.stat().st_size > 1000


@pytest.mark.parametrize(
    "name", ["stress_large_e", "stress_small_e", "anisotropy", "network", "collapse"]
)
def test_figures_from_synthetic_tables(tmp_path, tables, name):
    out = tmp_path / "fig" / f"{name}.png"
    _check_written(
        gf.make_figure(
            name,
            out,
            observables=tables["observables"],
            collapse=tables["collapse"],
            equilibrium=tables["equilibrium"],
        )
    )


def test_collapse_estimators_figure(tmp_path, tables):
    out = tmp_path / "collapse_estimators.png"
    _check_written(gf.make_figure("collapse_estimators", out, collapse=tables["collapse"]))


def test_figures_survive_nan_and_missing_cells(tmp_path, tables):
    obs = pd.read_csv(tables["observables"])
    obs = obs[obs["e"] == 0.0].copy()  # no large-e cell at all
    for c in ("z", "Phi", "C_v", "p_s", "xi_ratio_corr", "a_c"):
        obs[c] = np.nan
    obs = obs.drop(columns=["Psi", "a_f_prime"])  # columns missing entirely
    p = tmp_path / "sparse.csv"
    obs.to_csv(p, index=False)
    col = pd.read_csv(tables["collapse"]).iloc[:1]
    col.loc[:, [c for c in col.columns if c.startswith("rhs_")]] = np.nan
    pc = tmp_path / "sparse_collapse.csv"
    col.to_csv(pc, index=False)
    for name in ("stress_large_e", "stress_small_e", "anisotropy", "network"):
        _check_written(gf.make_figure(name, tmp_path / f"{name}.png", observables=p))
    for name in ("collapse", "collapse_estimators"):
        _check_written(gf.make_figure(name, tmp_path / f"{name}.png", collapse=pc))
    empty = tmp_path / "empty.csv"
    pd.DataFrame(columns=SVE_COLUMNS).to_csv(empty, index=False)
    _check_written(gf.make_figure("speed_vs_error", tmp_path / "sve.png", speed_vs_error=empty))


def test_figure_errors_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="unknown figure"):
        gf.make_figure("nope", tmp_path / "x.png")
    with pytest.raises(UserError, match="does not exist"):
        gf.make_figure("network", tmp_path / "x.png", observables=tmp_path / "missing.csv")
    with pytest.raises(UserError, match="polar figure needs"):
        gf.make_figure("polar", tmp_path / "x.png", cell=tmp_path)


def test_polar_from_contacts_table(tmp_path):
    """Without reduced histograms, the polar figure histograms contacts.parquet; contacts
    along the compressive axis (lab angle -45 deg) give a_c > 0 (theta clockwise)."""
    from granular.tables import TableWriter, file_metadata

    rng = np.random.default_rng(0)
    n = 4000
    lab = np.where(rng.random(n) < 0.7, -np.pi / 4, rng.uniform(-np.pi, np.pi, n))
    lab = lab + 0.2 * rng.standard_normal(n)
    cols = {
        "step": np.repeat(np.arange(40), n // 40),
        "i": rng.integers(0, 100, n),
        "j": rng.integers(0, 100, n),
        "nx": np.cos(lab),
        "ny": np.sin(lab),
        "dist": np.ones(n),
        "impulse": np.ones(n),
        "force": np.ones(n),
        "un_pre": -np.ones(n),
        "un_post": np.zeros(n),
        "f_bc": rng.random(n),
        "persistent": np.zeros(n, bool),
        "image": np.zeros(n, np.int8),
        "age": np.ones(n, np.int32),
    }
    meta = file_metadata({"e": 0.0, "nu": 0.79, "dt": 0.002}, 1)
    with TableWriter(tmp_path / "contacts.parquet", "contacts", meta) as w:
        w.append(cols)
    data = gf.cell_angular(tmp_path)
    assert data["a_c"] > 0.3
    assert np.trapezoid(data["C"], data["theta"]) == pytest.approx(1.0, rel=0.05)
    _check_written(gf.make_figure("polar", tmp_path / "polar.png", cell=tmp_path))


# ---------------------------------------------------------------- end to end ---------------


def expected_outputs():
    out = [
        "results/tables/observables.csv",
        "results/tables/collapse.csv",
        "results/tables/equilibrium.csv",
        "results/tables/speed_vs_error.csv",
        "results/tables/convergence.csv",
        "results/tables/convergence_points.csv",
        "results/tables/seed_consistency.csv",
        "results/tables/dt_bias.csv",
        "results/tables/collapse_limit.csv",
        "results/tables/tolerance_replay.csv",
        "results/tables/speed_advice.csv",
        "results/tolerance_replay/replay_steps.csv",
    ]
    for name in FIGURES:
        out += [f"results/figures/{name}.png", f"results/figures/{name}.pdf"]
    for e in ("0.75", "0"):
        d = f"results/seeds/e={e}/nu=0.7/dt=0.002/seed=1"
        out += [f"{d}/run.json", f"{d}/observables.json"]
    for e in ("0.75", "0"):
        for nu in ("0.3", "0.7"):
            for dt in ("0.004", "0.002"):
                d = f"results/cells/e={e}/nu={nu}/dt={dt}"
                out += [f"{d}/{f}" for f in ("run.json", "series.parquet", "contacts.parquet")]
                out += [f"{d}/grains.parquet", f"{d}/observables.json"]
    for nu in ("0.3", "0.7"):
        out += [
            f"results/equilibrium/nu={nu}/run.json",
            f"results/equilibrium/nu={nu}/observables.json",
        ]
    return out


@needs_snakemake
@pytest.mark.skipif(not ENGINE_READY, reason="granular simulate/reduce are not in the package yet")
def test_tiny_study_end_to_end(tmp_path):
    wd = workdir(tmp_path)
    (wd / "tiny.yaml").write_text(TINY)
    t0 = time.perf_counter()
    # as from an unactivated virtual environment: the jobs find the `granular` installed beside
    # this snakemake (workflow/rules/common.smk), though it is not on the caller's PATH
    r = snakemake(wd, "-j2", "--configfile", "tiny.yaml", timeout=600, bare_path=True)
    elapsed = time.perf_counter() - t0
    assert r.returncode == 0, (r.stdout + r.stderr)[-6000:]
    missing = [p for p in expected_outputs() if not (wd / p).is_file()]
    assert not missing, missing
    tables = wd / "results" / "tables"
    obs = pd.read_csv(tables / "observables.csv")
    assert len(obs) == 8
    assert set(gc.OBSERVABLE_COLUMNS) <= set(obs.columns)
    assert np.isfinite(obs["p_s"]).all() and (obs["p_s"] > 0).all()
    col = pd.read_csv(tables / "collapse.csv")
    for part in ("p", "s", "xx"):
        assert {f"lhs_{part}", f"lhs_{part}_err", f"rhs_{part}", f"rhs_{part}_err"} <= set(
            col.columns
        )
    assert (col["xi_estimator"] == "corr").all()
    eq = pd.read_csv(tables / "equilibrium.csv")
    assert len(eq) == 2 and set(gc.EQUILIBRIUM_COLUMNS) <= set(eq.columns)
    sve = pd.read_csv(tables / "speed_vs_error.csv")
    assert list(sve.columns) == SVE_COLUMNS and len(sve) == 3
    assert sve["is_reference"].sum() == 1
    # the converged study's tables: 4 cells x every figure observable, 2 dt each (a line
    # through two points: dof 0, chi2_dof empty); the seeds of the two dense cells
    from granular.study import convergence as cv

    conv = pd.read_csv(tables / "convergence.csv")
    assert list(conv.columns) == cv.CONVERGENCE_COLUMNS
    assert set(conv["dt_values"].dropna()) <= {"0.002;0.004", "0.002", "0.004"}
    p_s = conv[conv["observable"] == "p_s"]
    assert len(p_s) == 4 and np.isfinite(p_s["extrapolated"]).all()
    pts = pd.read_csv(tables / "convergence_points.csv")
    dense = pts[(pts["observable"] == "p_s") & (pts["nu"] == 0.7) & (pts["dt"] == 0.002)]
    assert list(dense["n_seeds"]) == [2, 2]
    seeds = pd.read_csv(tables / "seed_consistency.csv").set_index("observable")
    assert seeds.loc["p_s", "n_pairs"] == 2
    assert set(pd.read_csv(tables / "dt_bias.csv")["nu"]) == {0.7}
    assert len(list((wd / "results" / "benchmarks" / "simulate_seed").rglob("*.tsv"))) == 2
    # logs and benchmarks of every simulation
    assert len(list((wd / "results" / "benchmarks" / "simulate").rglob("*.tsv"))) == 8
    assert (wd / "results" / "logs" / "collect.log").is_file()
    # a second run has nothing to do
    r2 = snakemake(wd, "-n", "-j2", "--configfile", "tiny.yaml")
    assert r2.returncode == 0
    out2 = r2.stdout + r2.stderr
    reasons = sorted(
        {
            ln.strip()[:300]
            for ln in out2.splitlines()
            if "reason:" in ln and "another job" not in ln
        }
    )
    # (a source file of the package edited during the run is a legitimate rerun trigger)
    assert "Nothing to be done" in out2, reasons
    # the HTML report builds from the same results
    r3 = snakemake(wd, "--configfile", "tiny.yaml", "--report", "report.html")
    assert r3.returncode == 0, (r3.stdout + r3.stderr)[-3000:]
    assert (wd / "report.html").stat().st_size > 10_000
    # its time is reported, not asserted: the machines are shared (benchmarks/ measures speed)
    print(f"tiny study: {elapsed:.0f} s")
