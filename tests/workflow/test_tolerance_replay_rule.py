"""The tolerance replay's rules (issue 16) in dry runs of the default and the quick config:
planned, with the config's sizes, feeding the tolerance_replay figure and the advice table."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from test_workflow import SNAKEMAKE, snakemake, workdir  # noqa: E402

pytestmark = pytest.mark.skipif(SNAKEMAKE is None, reason="snakemake is not installed")


def _plan(cwd: Path, config: str, *targets: str) -> str:
    r = snakemake(cwd, "-n", "-p", *targets, "--configfile", config)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    return out


@pytest.mark.parametrize(
    "config, root, size",
    [
        ("config/config.yaml", "results", "--steps 8 --every 250"),
        ("config/quick.yaml", "results/quick", "--steps 2 --every 10"),
    ],
)
def test_the_study_plans_the_replay_its_table_and_figure(tmp_path, config, root, size):
    wd = workdir(tmp_path)
    out = _plan(wd, config)
    for rule in ("rule tolerance_replay:", "rule tolerance_replay_table:"):
        assert rule in out
    assert f"{root}/figures/tolerance_replay.png" in out
    assert f"{root}/tables/speed_advice.csv" in out
    cmd = next(ln for ln in out.splitlines() if "granular tolerance-replay --cells" in ln)
    assert size in cmd and f"--out-steps {root}/tolerance_replay/replay_steps.csv" in cmd
    table = next(ln for ln in out.splitlines() if "granular tolerance-replay --from-steps" in ln)
    assert f"--error-table {root}/tables/convergence_points.csv" in table
    assert f"--dt-bias {root}/tables/dt_bias.csv" in table
    fig = next(ln for ln in out.splitlines() if "granular plot tolerance_replay" in ln)
    assert f"--advice {root}/tables/speed_advice.csv" in fig
    sve = next(ln for ln in out.splitlines() if "granular plot speed_vs_error" in ln)
    assert "--peer benchmarks/data/peer_lammps.csv" in sve


def test_peer_table_is_a_config_key(tmp_path):
    """speed_vs_error.peer_table reaches the figure's command; a file that is not there is
    no input of the figure (its panel says so), one that is there is one."""
    wd = workdir(tmp_path)
    peer = wd / "peer.csv"
    text = (wd / "config" / "quick.yaml").read_text()
    text = text.replace("  max_iter: null\n  replay:", f"  max_iter: null\n  peer_table: {peer}\n"
                        "  replay:", 1)  # fmt: skip
    assert str(peer) in text
    (wd / "q.yaml").write_text(text)
    target = "results/quick/figures/speed_vs_error.png"

    def figure_job(out):  # the input line of the job block that writes the target
        block = next(b for b in out.split("\n\n") if f"output: {target}" in b)
        return next(ln for ln in block.splitlines() if ln.strip().startswith("input:"))

    out = _plan(wd, "q.yaml", target)
    assert f"--peer {peer}" in out and str(peer) not in figure_job(out)
    peer.write_text("e,nu\n")
    out = _plan(wd, "q.yaml", target)
    assert f"--peer {peer}" in out and str(peer) in figure_job(out)
