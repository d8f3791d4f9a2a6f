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
    # (path, wall s, cpu s, mtime)
    files = [
        ("simulate/e=0.5/nu=0.7/dt=0.001.tsv", 10.0, 9.0, 100),
        ("equilibrate/nu=0.7.tsv", 4.0, 3.0, 100),
        ("simulate_sweep/e=0.5/nu=0.7/dt=0.0005/tol=0.01.tsv", 2.0, 2.0, 100),
        # an old study's per-run, per-cell and per-seed reductions at nu = 0.7, then the new
        # job per nu (newer): only the latter counts; nu = 0.8 has no new file: its old count
        ("reduce/e=0.5/nu=0.7/dt=0.001.tsv", 1.0, 1.0, 50),
        ("reduce/e=0.5/nu=0.7.tsv", 1.0, 1.0, 60),
        ("reduce_seed/e=0.5/nu=0.7/dt=0.0005/seed=1.tsv", 1.0, 1.0, 60),
        ("reduce_equilibrium/nu=0.7.tsv", 1.0, 1.0, 60),
        ("reduce/nu=0.7.tsv", 5.0, 4.0, 200),
        ("reduce_seed/e=0.5/nu=0.8/dt=0.0005/seed=1.tsv", 1.0, 0.5, 60),
        # the N series: per (N, nu) now; an old per-cell file at another N stays
        ("size_reduce/N=4000/e=0/nu=0.79/dt=0.002.tsv", 1.0, 1.0, 60),
        ("size_reduce/N=4000/nu=0.79.tsv", 3.0, 2.0, 200),
        ("size_reduce/N=1000/e=0/nu=0.79/dt=0.002.tsv", 1.0, 0.25, 60),
        ("collect.tsv", 1.0, 1.0, 300),
    ]
    for rel, wall, cpu, mtime in files:
        _bench(tmp_path, rel, wall, cpu, mtime)
    tot = stage_totals(tmp_path)
    no_logs = {"counted": 0}
    assert tot["simulate"] == {"jobs": 2, "wall_s": 14.0, "cpu_s": 12.0, "bench_cpu_s": 12.0,
                               **no_logs}  # fmt: skip
    assert tot["sweep"] == {"jobs": 1, "wall_s": 2.0, "cpu_s": 2.0, "bench_cpu_s": 2.0, **no_logs}
    cpu = 4.0 + 0.5 + 2.0 + 0.25
    assert tot["reduce"] == {"jobs": 4, "wall_s": 10.0, "cpu_s": cpu, "bench_cpu_s": cpu,
                             **no_logs}  # fmt: skip
    assert tot["collect/figures"]["cpu_s"] == 1.0


def test_a_jobs_own_cpu_line_wins_over_its_benchmark_file(tmp_path):
    """The last line of a granular command (granular.cli.usage_line) in the job's log is its
    CPU; the sampled benchmark file's (which misses the tail of a job) is kept beside it."""
    from granular.cli import usage_line

    _bench(tmp_path, "simulate/e=0.5/nu=0.7/dt=0.001.tsv", 20.0, 15.0, 100)
    _bench(tmp_path, "simulate/e=0.5/nu=0.7/dt=0.002.tsv", 5.0, 4.0, 100)
    log = tmp_path / "logs/simulate/e=0.5/nu=0.7/dt=0.001.log"
    log.parent.mkdir(parents=True)
    line = usage_line("simulate", 20.0)
    cpu = float(line.split(", ")[1].split()[0])
    log.write_text("granular simulate: 20000 steps in 19.8 s\n" + line + "\n")
    tot = stage_totals(tmp_path)["simulate"]
    assert tot["counted"] == 1 and tot["bench_cpu_s"] == 19.0
    assert tot["cpu_s"] == cpu + 4.0


def test_whole_run_rows_from_time_study(tmp_path, capsys):
    """With benchmarks/time_study.py's study_time.json, the table adds the jobs' CPU not in
    their counts (the jobs' total less their sum) and Snakemake's own process."""
    import json

    from benchmarks.study_cpu import main

    _bench(tmp_path, "simulate/e=0.5/nu=0.7/dt=0.001.tsv", 10.0, 60.0, 100)
    _bench(tmp_path, "reduce/nu=0.7.tsv", 5.0, 6.0, 100)
    t = {"wall_s": 120.0, "cpu_total_s": 120.0, "scheduler_cpu_s": 30.0, "jobs_cpu_s": 90.0}
    (tmp_path / "benchmarks" / "study_time.json").write_text(json.dumps(t))
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "the jobs' shells and CPU not counted above: 0.40 CPU-min" in out  # (90 - 66) s
    assert "Snakemake's own process (scheduling, job threads, benchmark sampling): 0.50" in out
    assert "reduce CPU / simulation CPU (cells + sweep) = 0.10" in out


def test_time_study_splits_the_process_from_its_children(tmp_path):
    """time_study.py on a command that spins 0.4 s itself and 0.4 s in a child: the
    command's own CPU and its children's add up to the total, each about 0.4 s."""
    import json
    import subprocess
    import sys

    spin = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.4: pass\n"
    code = spin + f"import subprocess, sys\nsubprocess.run([sys.executable, '-c', {spin!r}])\n"
    out = tmp_path / "t.json"
    r = subprocess.run(
        [
            sys.executable,
            "benchmarks/time_study.py",
            "--out",
            str(out),
            "--every",
            "0.05",
            "--",
            sys.executable,
            "-c",
            code,
        ],  # fmt: skip
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    t = json.loads(out.read_text())
    assert abs(t["scheduler_cpu_s"] + t["jobs_cpu_s"] - t["cpu_total_s"]) < 0.02
    assert 0.35 < t["scheduler_cpu_s"] < 0.8 and 0.35 < t["jobs_cpu_s"] < 0.8, t
