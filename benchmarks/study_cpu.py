"""CPU and wall time of a finished study, by stage, from its jobs' logs and ``benchmark:`` files.

    python benchmarks/study_cpu.py [RESULTS_DIR] [--markdown]

Every rule of the workflow writes ``<results_dir>/benchmarks/<rule>/...tsv`` (Snakemake's
columns: ``s`` wall seconds, ``cpu_time`` user + system CPU seconds of the job's processes)
and ``<results_dir>/logs/<rule>/...log`` (the same path), whose last line, from every
``granular`` command that succeeds, is its own CPU count (``granular.cli.usage_line``:
the process from its start, interpreter and imports included). The logs' count is used
where present: the benchmark files sample a job every 0.5 s for 30 s, then every 30 s, and
miss what a job spent after its last sample (up to 30 s of a job of 20 s), so they
undercount the longer jobs most; both are printed. The rules are grouped into the stages:

* ``simulate``: the cells, their extra seeds and the elastic equilibrium runs (those at
  several dt and the N series' runs too, when on);
* ``sweep``: the speed-vs-error tolerance sweep's runs and the tolerance replay;
* ``reduce``: every ``granular reduce``;
* ``collect/figures``: tables, convergence, collapse statistics and figures.

Each stage's CPU is also given per job and as a ratio to the simulation CPU (``simulate`` +
``sweep``): issue 10 asks for a reduce / simulate ratio under 0.25 (benchmarks/bench_reduce.py
measures it per run, for a dilute and a dense cell, against another version).

The scheduler's own CPU (Snakemake's process, not its jobs) is in neither: when the study
ran under ``benchmarks/time_study.py``, its ``study_time.json`` (the whole run's CPU,
Snakemake's own process's, and the jobs') adds those rows.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

STAGES = {
    "simulate": "simulate",
    "simulate_seed": "simulate",
    "equilibrate": "simulate",
    "size_simulate": "simulate",
    "size_equilibrate": "simulate",
    "equilibrate_dt": "simulate",
    "simulate_sweep": "sweep",
    "tolerance_replay": "sweep",
    "reduce": "reduce",
    "reduce_seed": "reduce",
    "reduce_equilibrium": "reduce",
    "reduce_sweep": "reduce",
    "size_reduce": "reduce",
    "size_reduce_equilibrium": "reduce",
    "reduce_equilibrium_dt": "reduce",
}
ORDER = ("simulate", "sweep", "reduce", "collect/figures")
TIMING = "study_time.json"  # written by benchmarks/time_study.py around the whole run
# the rules of the last stage (any other rule is counted there too, with a note on stderr)
COLLECT_RULES = {"collect", "collapse_stats", "convergence", "figures", "size_table",
                 "speed_vs_error", "tolerance_replay_table"}  # fmt: skip


def read_benchmark(path: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one benchmark file (the mean over its repeats)."""
    with path.open() as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    if not rows:
        return 0.0, 0.0
    wall = sum(float(r["s"]) for r in rows) / len(rows)
    cpu = sum(float(r["cpu_time"]) for r in rows) / len(rows)
    return wall, cpu


# the reduce rules of earlier layouts, each now part of the one job per nu
# (benchmarks/reduce/nu=NU.tsv) or per (N, nu) (benchmarks/size_reduce/N=N/nu=NU.tsv)
PER_NU = {"reduce": "reduce", "reduce_seed": "reduce", "reduce_sweep": "reduce",
          "reduce_equilibrium": "reduce", "reduce_equilibrium_dt": "reduce",
          "size_reduce": "size_reduce", "size_reduce_equilibrium": "size_reduce"}  # fmt: skip


def _per_nu_file(f: Path, root: Path) -> Path | None:
    """The one-job-per-nu benchmark file that replaced reduce benchmark file ``f`` (under
    ``root`` = results/benchmarks), or None (``f`` is that file, or not a reduction)."""
    parts = f.relative_to(root).parts
    nu = next((x.removesuffix(".tsv") for x in parts if x.startswith("nu=")), None)
    if parts[0] not in PER_NU or nu is None:
        return None
    n = [x for x in parts if x.startswith("N=")][:1] if PER_NU[parts[0]] == "size_reduce" else []
    g = root.joinpath(PER_NU[parts[0]], *n, f"{nu}.tsv")
    return None if g == f else g


def stale(f: Path, root: Path | None = None) -> bool:
    """Whether benchmark file ``f`` is a leftover of an older layout of its rule's jobs:
    a reduce file of one run or one cell (``.../e=E/nu=NU/dt=DT.tsv``, ``.../e=E/nu=NU.tsv``,
    ``reduce_seed/...``) older than the file of the one reduce job per nu that now does its
    work (``reduce/nu=NU.tsv``; ``root``: results/benchmarks), or a per-run file next to a
    newer per-cell one, or the other way round. Snakemake never deletes such files, and
    counting both would count the reductions of a run twice."""
    g = _per_nu_file(f, root) if root is not None else None
    if g is not None and g.is_file() and g.stat().st_mtime > f.stat().st_mtime:
        return True
    cell = f.parent.parent / (f.parent.name + ".tsv")  # f per run: its cell's file
    if cell.is_file() and cell.stat().st_mtime > f.stat().st_mtime:
        return True
    runs = f.parent / f.name.removesuffix(".tsv")  # f per cell: its runs' files
    if runs.is_dir():
        newest = max((r.stat().st_mtime for r in runs.glob("*.tsv")), default=0.0)
        return newest > f.stat().st_mtime
    return False


USAGE = re.compile(r"^granular \S+: done in [0-9.]+ s wall, ([0-9.]+) s CPU$", re.M)


def log_cpu(log: Path) -> float | None:
    """CPU [s] of the ``granular`` commands of one job, from the last line each prints on
    success (``granular.cli.usage_line``) in the job's log; None without such a line."""
    try:
        found = USAGE.findall(log.read_text(errors="replace"))
    except OSError:
        return None
    return sum(float(x) for x in found) if found else None


def stage_totals(results: Path) -> dict[str, dict[str, float]]:
    """``{stage: {"jobs", "wall_s", "cpu_s", "bench_cpu_s", "counted"}}`` over
    ``results/benchmarks/**.tsv`` (less the :func:`stale` files, reported on stderr).

    ``bench_cpu_s``: the benchmark files' CPU. ``cpu_s``: each job's CPU as its ``granular``
    commands counted it themselves (the job's log, ``logs/<same path>.log``; ``counted`` jobs
    had it), else its benchmark file's. The files sample a job every 0.5 s for its first
    30 s, every 30 s after that, so they miss the CPU after the last sample: up to 30 s of a
    job that ran 20 s."""
    out = {s: {"jobs": 0, "wall_s": 0.0, "cpu_s": 0.0, "bench_cpu_s": 0.0, "counted": 0}
           for s in ORDER}  # fmt: skip
    n_stale = 0
    unknown: set[str] = set()
    for f in sorted((results / "benchmarks").rglob("*.tsv")):
        if stale(f, results / "benchmarks"):
            n_stale += 1
            continue
        rel = f.relative_to(results / "benchmarks")
        rule = rel.parts[0].removesuffix(".tsv")
        stage = STAGES.get(rule, "collect/figures")
        if rule not in STAGES and rule not in COLLECT_RULES:
            unknown.add(rule)
        wall, cpu = read_benchmark(f)
        own = log_cpu((results / "logs" / rel).with_suffix(".log"))
        v = out[stage]
        v["jobs"] += 1
        v["wall_s"] += wall
        v["bench_cpu_s"] += cpu
        v["cpu_s"] += cpu if own is None else own
        v["counted"] += own is not None
    if unknown:  # a new rule: say where it was counted, so that the table stays honest
        print(f"study_cpu: rules not in STAGES counted as collect/figures: "
              f"{', '.join(sorted(unknown))}", file=sys.stderr)  # fmt: skip
    if n_stale:
        print(f"study_cpu: {n_stale} stale benchmark files (an older job layout) left out",
              file=sys.stderr)  # fmt: skip
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="?", default="results")
    p.add_argument("--markdown", action="store_true")
    a = p.parse_args(argv)
    res = Path(a.results)
    if not (res / "benchmarks").is_dir():
        print(f"study_cpu: error: {res / 'benchmarks'} does not exist", file=sys.stderr)
        return 2
    tot = stage_totals(res)
    cpu_all = sum(v["cpu_s"] for v in tot.values())
    sim = tot["simulate"]["cpu_s"] + tot["sweep"]["cpu_s"]
    timing = res / "benchmarks" / TIMING
    extra = []  # benchmarks/time_study.py's totals of the same run, when it ran under it
    if timing.is_file():
        t = json.loads(timing.read_text())
        extra = [
            ("the jobs' shells and CPU not counted above", t["jobs_cpu_s"] - cpu_all),
            ("Snakemake's own process (scheduling, job threads, benchmark sampling)",
             t["scheduler_cpu_s"]),
            (f"whole run ({TIMING}: {t['wall_s'] / 60:.1f} min wall)", t["cpu_total_s"]),
        ]  # fmt: skip
    # shares of the whole run's CPU where it is known, else of the jobs' sum
    denom = extra[-1][1] if extra else cpu_all

    def per_job(v):
        return v["cpu_s"] / v["jobs"] if v["jobs"] else 0.0

    def to_sim(v):
        return f"{v['cpu_s'] / sim:.2f}" if sim else "-"

    def share(cpu):
        return f"{100 * cpu / denom:.0f} %" if denom else "-"

    if a.markdown:
        print("| stage | jobs | CPU (min) | benchmark files' CPU (min) | CPU per job (s) "
              "| job wall (min) | share of CPU | CPU / simulate CPU |")  # fmt: skip
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        for s in ORDER:
            v = tot[s]
            print(
                f"| {s} | {v['jobs']} | {v['cpu_s'] / 60:.1f} | {v['bench_cpu_s'] / 60:.1f} "
                f"| {per_job(v):.2f} | {v['wall_s'] / 60:.1f} | {share(v['cpu_s'])} "
                f"| {to_sim(v)} |"
            )
        for name, cpu in extra:
            print(f"| {name} | | {cpu / 60:.1f} | | | | {share(cpu)} | |")
    else:
        for s in ORDER:
            v = tot[s]
            print(
                f"{s:16s} {v['jobs']:5d} jobs  CPU {v['cpu_s'] / 60:7.2f} min "
                f"(benchmark files {v['bench_cpu_s'] / 60:7.2f})  {per_job(v):6.2f} s/job  "
                f"/ simulate {to_sim(v)}"
            )
        for name, cpu in extra:
            print(f"{name}: {cpu / 60:.2f} CPU-min")
    uncounted = sum(v["jobs"] - v["counted"] for v in tot.values())
    if uncounted:
        print(f"\n{uncounted} jobs' logs have no CPU line: their benchmark files' CPU is used")
    if sim:
        print(f"\nreduce CPU / simulation CPU (cells + sweep) = {tot['reduce']['cpu_s'] / sim:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
