"""benchmarks/study_cpu.py: CPU by stage from Snakemake's benchmark files, with the files of
older job layouts (a reduce job per run or per cell, since replaced by one per nu) left out
when the job that now does their work is newer."""

import os

from benchmarks.study_cpu import stage_totals

HEADER = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"


def _bench(root, rel, wall, cpu, mtime):
    f = root / "benchmarks" / rel
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(HEADER + f"{wall}\t0:00:01\t1\t1\t1\t1\t0\t0\t90\t{cpu}\n")
    os.utime(f, (mtime, mtime))


def test_stages_and_stale_layouts(tmp_path):
    _bench(tmp_path, "simulate/e=0.5/nu=0.7/dt=0.001.tsv", 10.0, 9.0, 100)
    _bench(tmp_path, "equilibrate/nu=0.7.tsv", 4.0, 3.0, 100)
    _bench(tmp_path, "simulate_sweep/e=0.5/nu=0.7/dt=0.0005/tol=0.01.tsv", 2.0, 2.0, 100)
    # an old study's per-run, per-cell and per-seed reductions at nu = 0.7, then the new
    # job per nu (newer): only the latter counts; nu = 0.8 has no new file: its old count
    _bench(tmp_path, "reduce/e=0.5/nu=0.7/dt=0.001.tsv", 1.0, 1.0, 50)
    _bench(tmp_path, "reduce/e=0.5/nu=0.7.tsv", 1.0, 1.0, 60)
    _bench(tmp_path, "reduce_seed/e=0.5/nu=0.7/dt=0.0005/seed=1.tsv", 1.0, 1.0, 60)
    _bench(tmp_path, "reduce_equilibrium/nu=0.7.tsv", 1.0, 1.0, 60)
    _bench(tmp_path, "reduce/nu=0.7.tsv", 5.0, 4.0, 200)
    _bench(tmp_path, "reduce_seed/e=0.5/nu=0.8/dt=0.0005/seed=1.tsv", 1.0, 0.5, 60)
    # the N series: per (N, nu) now; an old per-cell file at another N stays
    _bench(tmp_path, "size_reduce/N=4000/e=0/nu=0.79/dt=0.002.tsv", 1.0, 1.0, 60)
    _bench(tmp_path, "size_reduce/N=4000/nu=0.79.tsv", 3.0, 2.0, 200)
    _bench(tmp_path, "size_reduce/N=1000/e=0/nu=0.79/dt=0.002.tsv", 1.0, 0.25, 60)
    _bench(tmp_path, "collect.tsv", 1.0, 1.0, 300)
    tot = stage_totals(tmp_path)
    assert tot["simulate"] == {"jobs": 2, "wall_s": 14.0, "cpu_s": 12.0}
    assert tot["sweep"] == {"jobs": 1, "wall_s": 2.0, "cpu_s": 2.0}
    assert tot["reduce"] == {"jobs": 4, "wall_s": 10.0, "cpu_s": 4.0 + 0.5 + 2.0 + 0.25}
    assert tot["collect/figures"] == {"jobs": 1, "wall_s": 1.0, "cpu_s": 1.0}
