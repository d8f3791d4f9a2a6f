"""`granular reduce` on hand-built synthetic cells, and its errors on bad input."""

import argparse
import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import reduce_fixtures as rf

from granular import contracts
from granular.atomic import is_temporary
from granular.commands import reduce as cmd
from granular.errors import UserError
from granular.observables import kinetic_theory
from granular.observables import network_model as force_network
from granular.observables import reduce as red

TRANSIENT = 20
N_STEPS = 200


def run_cmd(argv):
    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    return cmd.main(p.parse_args(argv))


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    base = tmp_path_factory.mktemp("cells")
    rf.write_cell(base / "shear", n_steps=N_STEPS, transient=TRANSIENT)
    rf.write_cell(base / "eq", mode="equilibrium", n_steps=N_STEPS, n_collisions=2)
    return base


@pytest.fixture(scope="module")
def shear_obs(cells):
    return red.reduce_cell(cells / "shear")


def test_every_spec_key_is_present(shear_obs):
    obs, dists = shear_obs
    for k in contracts.SHEAR_KEYS:
        assert k in obs
        if k not in contracts.SHEAR_EXACT:
            assert k + "_err" in obs
    assert obs["chi_source"] == "henderson" and obs["xi_headline"] == "corr"
    assert {"theta_edges", "C_theta", "P_f", "C_r"} <= set(dists)


def test_synthetic_cell_values(shear_obs):
    obs, _ = shear_obs
    V = rf.BOX**2
    fc = rf.f_chain(np.arange(TRANSIENT, N_STEPS))
    assert obs["n"] == pytest.approx(rf.N / V)
    assert obs["steps_averaged"] == N_STEPS - TRANSIENT
    # stresses (SPEC 4): pair at -45 deg with F = F_bc = 1, chain along x with F = fc, F_bc = 0
    assert obs["p_bc"] == pytest.approx(0.5 / V)
    assert obs["s_bc"] == pytest.approx(0.5 / V) and obs["s_s"] == pytest.approx(0.5 / V)
    assert obs["p_s"] == pytest.approx((0.5 + fc.mean()) / V)
    # paired lhs: <p_s - p_bc>/<p_bc> = 2 <fc>; <s_s - s_bc> = 0; Sigma_11 excess 2 <fc> / V
    assert obs["lhs_p"] == pytest.approx(2 * fc.mean())
    assert obs["lhs_s"] == pytest.approx(0.0, abs=1e-12)
    assert obs["lhs_xx"] == pytest.approx(4 * fc.mean())
    assert 0 < obs["lhs_p_err"] < 0.1 * obs["lhs_p"]
    # temperature and kinetic pressure: |dv|^2 = 2 c^2 for every grain, m = 1
    T = 2 * rf.C_DV**2
    assert obs["T"] == pytest.approx(T)
    assert obs["p0"] == pytest.approx(rf.N / V * T / 2) and obs["p_kin"] == pytest.approx(obs["p0"])
    assert obs["chi"] == pytest.approx((1 - 7 * obs["nu"] / 16) / (1 - obs["nu"]) ** 2)
    assert obs["p_pred"] == pytest.approx(obs["p0"] * 1.5 * obs["chi"] * obs["nu"])
    assert obs["C_v"] == pytest.approx(1.0)
    # long-lived network: degrees 1,1,1,2,1 -> z = 6/5; straight chain: Phi = Psi = 2
    assert obs["z"] == pytest.approx(1.2)
    assert obs["Phi"] == pytest.approx(2.0) and obs["Psi"] == pytest.approx(2.0)
    assert obs["xi_ratio_span"] == pytest.approx(5 / 3)
    assert obs["xi_ratio_chem"] == pytest.approx(5 / 3)
    # fabric: phi_xy = -1/6, phi_xx - phi_yy = 2/3; chi = pair only (F_bc = 0 on the chain)
    assert obs["a_c"] == pytest.approx(2 / 3)
    assert obs["a_c_prime"] == pytest.approx(4 / 3)
    assert obs["a_f"] == pytest.approx(4 / 3)
    assert obs["a_f_prime"] == pytest.approx(-4 / 3)
    # rhs with the span estimator: r = q = min(2 * 0.2, 1) = 0.4, L = 2/3
    r, L = 0.4, 2 / 3
    g = r * (1 - r**L) / (1 - r)
    assert obs["rhs_p_span"] == pytest.approx(g)
    assert obs["rhs_p_span_lin"] == pytest.approx(L * r)
    # the headline (corr) estimator needs no equilibrium run: xi/xi_el = 1 + ell (docs/xi.md)
    assert obs["xi_ratio_corr"] == pytest.approx(1 + obs["xi_corr"])
    assert obs["rhs_p"] == obs["rhs_p_corr"]
    # solver statistics over the averaged steps
    steps = np.arange(TRANSIENT, N_STEPS)
    assert obs["iterations_max"] == 7
    assert obs["iterations_mean"] == pytest.approx(np.mean(1 + steps % 7))
    assert obs["unconverged_steps"] == int(np.sum(steps % 50 == 49))
    assert obs["max_overlap"] == pytest.approx(3e-6)
    assert obs["wall_s"] == 1.5
    assert "differs" not in obs["warnings"]  # the tables' stresses agree


def test_streaming_in_small_batches_gives_the_same_answer(cells, shear_obs, monkeypatch):
    monkeypatch.setattr(red, "BATCH_ROWS", 7)
    obs, _ = red.reduce_cell(cells / "shear")
    for k in (
        "z",
        "Phi",
        "xi_ratio_span",
        "xi_ratio_chem",
        "a_c",
        "a_f",
        "C_v",
        "xi_corr",
        "lhs_p",
    ):
        assert obs[k] == pytest.approx(shear_obs[0][k], rel=1e-12), k


def test_equilibrium_run_and_sheared_cell_with_it(cells):
    assert run_cmd([str(cells / "eq")]) == 0
    eq = json.loads((cells / "eq" / "observables.json").read_text())
    for k in contracts.EQUILIBRIUM_KEYS:
        assert k in eq and (k in contracts.EQUILIBRIUM_EXACT or k + "_err" in eq)
    V, dt, T = rf.BOX**2, 1e-3, 2 * rf.C_DV**2
    omega = 2 * 2 / (dt * rf.N)  # 2 collisions per step, 2 grains each, per grain
    assert eq["omega"] == pytest.approx(omega)
    n = rf.N / V
    assert eq["chi"] == pytest.approx(omega / (math.sqrt(2 * math.pi * T) * n))
    p0 = n * T / 2
    assert eq["chi_virial"] == pytest.approx(((eq["p_s"] + eq["p_kin"]) / p0 - 1) / (2 * eq["nu"]))
    assert eq["xi_el_corr"] > 0
    out = cells / "shear_with_eq.json"
    assert (
        run_cmd([str(cells / "shear"), "--equilibrium", str(cells / "eq"), "--out", str(out)]) == 0
    )
    obs = json.loads(out.read_text())
    assert (cells / "shear_with_eq.distributions.json").exists()
    assert obs["chi_source"] == "equilibrium" and obs["chi"] == pytest.approx(eq["chi"])
    assert obs["xi_ratio_corr"] == pytest.approx(1 + obs["xi_corr"])
    assert obs["xi_el_corr"] == eq["xi_el_corr"]  # reported beside it, for reference
    # headline rhs: closed forms at L = xi_ratio_corr - 1 with r = q = 0.4
    L = obs["xi_ratio_corr"] - 1
    assert obs["rhs_p"] == pytest.approx(force_network.rhs_p(2.0, 1.2, L), rel=1e-9)
    r = 0.4
    assert obs["rhs_p"] == pytest.approx(r * (1 - r**L) / (1 - r), rel=1e-9)
    assert obs["p_pred"] == pytest.approx(
        kinetic_theory.p_pred(0.5, obs["nu"], eq["chi"], obs["p0"]), rel=1e-12
    )


def test_cli_writes_json_with_null_for_nan(cells):
    from granular import cli

    assert cli.main(["reduce", str(cells / "shear")]) == 0
    text = (cells / "shear" / "observables.json").read_text()

    def no_constants(name):
        raise AssertionError(f"non-JSON constant {name}")

    obs = json.loads(text, parse_constant=no_constants)
    assert obs["xi_el_corr"] is None and obs["z"] == pytest.approx(1.2)
    assert not list((cells / "shear").glob(".*tmp"))  # atomic write leaves no temporary


@pytest.fixture
def cell(tmp_path):
    rf.write_cell(tmp_path / "c", n_steps=60)
    return tmp_path / "c"


def expect_user_error(directory, match, **kw):
    with pytest.raises(UserError, match=match) as info:
        red.reduce_cell(directory, **kw)
    assert "\n" not in str(info.value)


def test_missing_run_json(cell):
    (cell / "run.json").unlink()
    expect_user_error(cell, "run.json")


def test_missing_table(cell):
    (cell / "grains.parquet").unlink()
    expect_user_error(cell, "does not exist")


def test_truncated_table(cell):
    p = cell / "contacts.parquet"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    expect_user_error(cell, "not a readable Parquet")


def test_corrupt_pages_are_a_user_error(cell):
    p = cell / "series.parquet"
    data = bytearray(p.read_bytes())
    for k in range(8, len(data) // 2):  # keep the footer, damage the column chunks
        data[k] = 0xFF
    p.write_bytes(bytes(data))
    expect_user_error(cell, "series.parquet")


def test_foreign_table(cell):
    pq.write_table(pa.table({"step": [0, 1], "x": [1.0, 2.0]}), cell / "grains.parquet")
    expect_user_error(cell, "not written by granular")


def test_table_of_another_run(cell, tmp_path):
    other = tmp_path / "other"
    rf.write_cell(other, n_steps=60)
    run = json.loads((cell / "run.json").read_text())
    run["box"] = 12.0
    (cell / "run.json").write_text(json.dumps(run))
    expect_user_error(cell, "another run")


def test_wrong_mode(cell):
    run = json.loads((cell / "run.json").read_text())
    run["mode"] = "cooling"
    (cell / "run.json").write_text(json.dumps(run))
    expect_user_error(cell, "cooling")


def test_elastic_shear_is_refused(tmp_path):
    rf.write_cell(tmp_path / "el", n_steps=40, e=1.0)
    expect_user_error(tmp_path / "el", "no steady state")


def test_equilibrium_mismatch(cell, tmp_path):
    eqdir = tmp_path / "eq"
    eqdir.mkdir()
    (eqdir / "observables.json").write_text(json.dumps({"mode": "equilibrium", "nu": 0.5}))
    expect_user_error(cell, "nu", equilibrium=eqdir)
    expect_user_error(cell, "reduce", equilibrium=tmp_path / "nowhere")


def test_cli_error_is_one_line(tmp_path, capsys):
    from granular import cli

    assert cli.main(["reduce", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("granular reduce: error:") and "\n" not in err


def test_pf_is_the_histogram_of_every_sampled_force(cells, shear_obs, monkeypatch):
    """P(f) from one streamed read equals the histogram of F / <F> over all contacts at or
    after the transient, taken straight from the table; the fallback that reads the forces a
    second time (more than FORCE_KEEP_ROWS contacts) gives the same bits."""
    t = pq.read_table(cells / "shear" / "contacts.parquet", columns=["step", "force"])
    f = t.column("force").to_numpy()[t.column("step").to_numpy() >= TRANSIENT]
    edges = np.asarray(shear_obs[1]["f_edges"])
    counts, _ = np.histogram(f / f.mean(), bins=edges)
    total = f.size  # every force is below the last edge here: no overflow
    assert np.all(f / f.mean() < edges[-1])
    np.testing.assert_allclose(shear_obs[1]["P_f"] * total * np.diff(edges), counts, rtol=1e-12)
    monkeypatch.setattr(red, "FORCE_KEEP_ROWS", 1)
    obs, dists = red.reduce_cell(cells / "shear")
    assert np.array_equal(dists["P_f"], shear_obs[1]["P_f"])
    assert obs["Pf_mode"] == shear_obs[0]["Pf_mode"]


def test_a_reduce_process_imports_neither_pandas_nor_reads_a_table_twice(cells, tmp_path):
    """`granular reduce` as a user runs it (a fresh process): neither pandas nor scipy.linalg
    is imported (0.2-0.4 s and 0.15-0.2 s of every reduce), and each table is read once."""
    import subprocess
    import sys

    code = (
        "import sys, pyarrow.parquet as pq\n"
        "reads = []\n"
        "orig = pq.ParquetFile.iter_batches\n"
        "def spy(self, *a, **k):\n"
        "    reads.append(self.metadata.num_columns)\n"
        "    return orig(self, *a, **k)\n"
        "pq.ParquetFile.iter_batches = spy\n"
        "from granular.cli import main\n"
        f"rc = main(['reduce', {str(cells / 'shear')!r}, '--out', "
        f"{str(tmp_path / 'obs.json')!r}])\n"
        "assert rc == 0, rc\n"
        "print('pandas' in sys.modules, 'scipy.linalg' in sys.modules, len(reads))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "3"], out.stdout + out.stderr


def _granular(*argv):
    import subprocess
    import sys

    code = "import sys; from granular.cli import main; sys.exit(main())"
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True)


def test_several_dirs_in_one_process_equal_one_call_per_dir(cells, tmp_path):
    """`granular reduce A B --equilibrium EQ` writes A/observables.json and B/... (and their
    distributions), byte for byte what `granular reduce A --equilibrium EQ` and the same for
    B write."""
    import shutil

    eq = tmp_path / "eq"
    shutil.copytree(cells / "eq", eq, ignore=shutil.ignore_patterns("observables*"))
    assert _granular("reduce", str(eq)).returncode == 0
    one, many = tmp_path / "one", tmp_path / "many"
    for base in (one, many):
        for name in ("a", "b"):
            shutil.copytree(cells / "shear", base / name, ignore=shutil.ignore_patterns("obs*"))
    for name in ("a", "b"):
        r = _granular("reduce", str(one / name), "--equilibrium", str(eq))
        assert r.returncode == 0, r.stderr
    r = _granular("reduce", str(many / "a"), str(many / "b"), "--equilibrium", str(eq))
    assert r.returncode == 0, r.stderr
    for name in ("a", "b"):
        for f in ("observables.json", "observables.distributions.json"):
            assert (many / name / f).read_bytes() == (one / name / f).read_bytes(), (name, f)


def test_several_dirs_bad_input_is_one_line_and_writes_nothing(cells, tmp_path):
    import shutil

    a = tmp_path / "a"
    shutil.copytree(cells / "shear", a, ignore=shutil.ignore_patterns("observables*"))
    r = _granular("reduce", str(a), str(a), "--out", str(tmp_path / "o.json"))
    assert r.returncode == 2 and "--out applies to one DIR, not 2" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    # a missing second DIR is found before the first is reduced: nothing written
    r = _granular("reduce", str(a), str(tmp_path / "missing"))
    assert r.returncode == 2 and "missing" in r.stderr and "Traceback" not in r.stderr
    assert not (a / "observables.json").exists()
    assert not [f for f in tmp_path.rglob("*") if is_temporary(f)]


def test_elastic_and_sheared_dirs_in_one_process(cells, tmp_path):
    """`granular reduce A EQ --equilibrium EQ` (the workflow's one job per nu) reduces the
    elastic EQ first, without --equilibrium, then A against it: the same bytes as
    `granular reduce EQ` followed by `granular reduce A --equilibrium EQ`."""
    import shutil

    one, many = tmp_path / "one", tmp_path / "many"
    for base in (one, many):
        shutil.copytree(cells / "eq", base / "eq", ignore=shutil.ignore_patterns("obs*"))
        shutil.copytree(cells / "shear", base / "a", ignore=shutil.ignore_patterns("obs*"))
    assert _granular("reduce", str(one / "eq")).returncode == 0
    r = _granular("reduce", str(one / "a"), "--equilibrium", str(one / "eq"))
    assert r.returncode == 0, r.stderr
    # EQ listed after the sheared run that needs it
    r = _granular("reduce", str(many / "a"), str(many / "eq"), "--equilibrium", str(many / "eq"))
    assert r.returncode == 0, r.stderr
    for name in ("eq", "a"):
        for f in ("observables.json", "observables.distributions.json"):
            assert (many / name / f).read_bytes() == (one / name / f).read_bytes(), (name, f)
    # elastic runs only, with --equilibrium: a one-line error before any work
    e2 = tmp_path / "e2"
    shutil.copytree(cells / "eq", e2, ignore=shutil.ignore_patterns("obs*"))
    r = _granular("reduce", str(e2), str(many / "eq"), "--equilibrium", str(many / "eq"))
    assert r.returncode == 2 and "none of the DIRs is one" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (e2 / "observables.json").exists()
