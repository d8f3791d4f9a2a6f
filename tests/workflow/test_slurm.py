"""The study on a real SLURM scheduler (issue 7): a one-node cluster on loopback
(tests/helpers/slurm_cluster.py) runs the tiny study of tests/workflow/test_workflow.py through
``profiles/slurm``, and every simulation and reduction equals a local run of the same
config bit for bit (one thread, same seed and parameters: the engine is deterministic).

Slow (a few minutes) and needs root, slurm-wlm, munge and snakemake-executor-plugin-slurm;
skipped with the reason otherwise. Run by .ci/slurm:

    python3 -m pytest -m slurm tests/workflow/test_slurm.py
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # test_workflow, beside this file

import slurm_cluster  # noqa: E402
from test_workflow import (  # noqa: E402
    ENGINE_READY,
    SNAKEMAKE,
    TINY,
    expected_outputs,
    snakemake,
    workdir,
)

pytestmark = [pytest.mark.slurm, pytest.mark.slow]

PLUGIN = importlib.util.find_spec("snakemake_executor_plugin_slurm") is not None

# the executor's options for a cluster without slurmdbd and without accounts
SLURM_ARGS = [
    "--slurm-no-account",
    "--slurm-status-command",
    "squeue",
    "--slurm-init-seconds-before-status-checks",
    "2",
    "--slurm-keep-successful-logs",
]


@pytest.fixture(scope="module")
def cluster():
    """A running one-node SLURM; yields its directory. Daemons are stopped afterwards."""
    reason = slurm_cluster.missing()
    if reason:
        pytest.skip(f"no SLURM cluster: {reason}")
    # not under pytest's tmp_path: munged (not root) must traverse the directory
    d = Path(tempfile.mkdtemp(prefix="granular-slurm-"))
    try:
        env = slurm_cluster.start(d)
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("SLURM_CONF", env["SLURM_CONF"])
            mp.setenv("PATH", env["PATH"])  # DIR/bin/srun: see slurm_cluster.write_srun_wrapper
            yield d
    finally:
        print("stopped:", ", ".join(slurm_cluster.stop(d)) or "nothing")
        shutil.rmtree(d, ignore_errors=True)


def _squeue() -> list[dict]:
    """Every job this cluster still knows (finished ones too, for MinJobAge)."""
    r = subprocess.run(
        ["squeue", "-h", "--states=all", "-o", "%i|%T|%l|%m|%C|%k"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    keys = ["id", "state", "time", "mem", "cpus", "comment"]
    return [dict(zip(keys, ln.split("|"), strict=True)) for ln in r.stdout.splitlines()]


def _same_table(a: Path, b: Path) -> None:
    pd.testing.assert_frame_equal(pd.read_parquet(a), pd.read_parquet(b), check_exact=True)


# wall-clock times: the only values allowed to differ between the two runs
TIMING = {"wall_s", "wall_per_strain"}


def _same(a, b) -> bool:
    """Equal JSON values but for TIMING keys, NaN equal to NaN; nothing else tolerated."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a if k not in TIMING)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return type(a) is type(b) and a == b


def _run_dirs(wd: Path) -> list[Path]:
    res = wd / "results"
    return sorted(p.parent.relative_to(wd) for p in res.rglob("run.json"))


@pytest.mark.skipif(SNAKEMAKE is None, reason="snakemake is not installed")
@pytest.mark.skipif(not PLUGIN, reason="snakemake-executor-plugin-slurm is not installed")
@pytest.mark.skipif(not ENGINE_READY, reason="granular simulate/reduce are not in the package")
def test_tiny_study_on_slurm_equals_local(cluster, tmp_path):
    (tmp_path / "local").mkdir()
    (tmp_path / "slurm").mkdir()
    local = workdir(tmp_path / "local")
    (local / "tiny.yaml").write_text(TINY)
    t0 = time.perf_counter()
    r = snakemake(local, "-j2", "--configfile", "tiny.yaml", timeout=600)
    t_local = time.perf_counter() - t0
    assert r.returncode == 0, (r.stdout + r.stderr)[-6000:]

    remote = workdir(tmp_path / "slurm")
    (remote / "tiny.yaml").write_text(TINY)
    t0 = time.perf_counter()
    # the profile alone, as a user's --profile (the helper adds `--workflow-profile none`)
    r = snakemake(
        remote,
        "--profile",
        "profiles/slurm",
        "--configfile",
        "tiny.yaml",
        *SLURM_ARGS,
        timeout=1500,
    )
    t_slurm = time.perf_counter() - t0
    out = r.stdout + r.stderr
    assert r.returncode == 0, (
        out[-8000:] + "\n" + slurm_cluster._log_tail(cluster / "log/slurmctld.log")
    )
    print(f"tiny study: local {t_local:.0f} s, SLURM {t_slurm:.0f} s")

    missing = [p for p in expected_outputs() if not (remote / p).is_file()]
    assert not missing, missing

    # every simulation and reduction ran as a SLURM job, with the profile's requests
    jobs = _squeue()
    by_rule: dict[str, list[dict]] = {}
    for j in jobs:
        rule = j["comment"].removeprefix("rule_").split("_wildcards_")[0]
        by_rule.setdefault(rule, []).append(j)
    counts = {k: len(v) for k, v in by_rule.items()}
    assert counts == {
        "simulate": 8,
        "simulate_seed": 2,  # TINY: 2 seeds at the finest dt of the dense cells (issue 12)
        "equilibrate": 2,
        "simulate_sweep": 3,
        # one job per nu (2) reduces every run at that nu in one process (issue 10.4): its
        # equilibrium run, cells, seeds and sweep runs
        "reduce_nu_0": 1,
        "reduce_nu_1": 1,
        "tolerance_replay": 1,  # issue 16: the replay of recorded steps (its table is local)
    }, counts  # collect, the sweep table and the figures are local rules
    assert all(j["state"] == "COMPLETED" for j in jobs), jobs
    # tiny config: 100 grains -> mem 4000 + 1 MB; cheap cells -> the 10 min floor; 1 thread
    for rule in ("simulate", "equilibrate", "simulate_sweep"):
        assert {(j["time"], j["mem"], j["cpus"]) for j in by_rule[rule]} == {
            ("10:00", "4001M", "1")
        }, by_rule[rule]
    assert {j["time"] for j in by_rule["reduce_nu_0"]} == {"30:00"}
    logs = remote / ".snakemake" / "slurm_logs"
    assert len(list((logs / "rule_simulate").rglob("*.log"))) == 8

    # the same numbers as the local run, bit for bit
    dirs = _run_dirs(remote)
    # 8 cells, 2 seeds, 2 equilibrium runs, 3 sweep runs
    assert dirs == _run_dirs(local) and len(dirs) == 8 + 2 + 2 + 3
    for d in dirs:
        for name in ("series", "contacts", "grains"):
            _same_table(local / d / f"{name}.parquet", remote / d / f"{name}.parquet")
        run_l = json.loads((local / d / "run.json").read_text())
        run_r = json.loads((remote / d / "run.json").read_text())
        assert run_r["params"] == run_l["params"] and run_r["steps"] == run_l["steps"]
        assert run_r["solver"] == run_l["solver"]
        for name in ("observables.json", "observables.distributions.json"):
            if (local / d / name).exists():
                a = json.loads((local / d / name).read_text())
                b = json.loads((remote / d / name).read_text())
                assert _same(a, b), (d, name)
    for table in ("observables", "collapse", "equilibrium", "speed_vs_error"):
        a, b = (pd.read_csv(w / f"results/tables/{table}.csv") for w in (local, remote))
        assert list(a.columns) == list(b.columns), table
        keep = [c for c in a.columns if c not in TIMING]
        pd.testing.assert_frame_equal(a[keep], b[keep], check_exact=True)
