"""Reduction cost against simulation cost: CPU of ``granular reduce`` per run over the CPU of
the ``granular simulate`` that wrote the run (issue 10.4; the study's target is < 0.25).

For each cell (e, nu, dt), at the default study's run length (N = 1000, 15 strain units of
which 5 are transient, one thread), the benchmark runs ``granular simulate`` once and then
``granular reduce`` on its output ``--reps`` times, each as a fresh process exactly as the
workflow runs them, so that every start-up cost (interpreter, numpy, pyarrow, numba and its
cache) is counted. CPU is user + system time of the child process (``resource.getrusage``),
which a shared, loaded machine disturbs far less than wall time; wall times are kept too.
A tiny simulate and one reduce of each variant run first, untimed, so that numba's cache is
warm (a stale cache would otherwise count its compilation).

Reported per cell: the simulation CPU, the median reduce CPU and their ratio; and the reduce
CPU per run when one process reduces ``BATCH`` runs (``granular reduce RUN RUN RUN``, as the
workflow's reduce_nu rules do with every run at a nu: the start-up is paid once). With
``--baseline DIR`` (a checkout of another version, e.g. ``git worktree add /tmp/old HEAD~3``:
DIR holds its ``granular`` package) that version simulates the same cell too (its tables
must equal this version's) and its ``granular reduce`` runs on this version's run, interleaved
with this version's reduce; its reduce / simulate ratio (its own simulation CPU) is printed
next to this version's (before / after, measured in the same benchmark run), with whether
both versions' observables.json are the same bytes.

    python benchmarks/bench_reduce.py [--cells 0.5,0.1,0.002 0.5,0.8,0.001] [--reps 3]
        [--baseline DIR] [--workdir DIR] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# dilute and dense cells of the default study, at the dt the study runs them
DEFAULT_CELLS = ["0.5,0.1,0.002", "0.5,0.8,0.001"]
CURRENT = "current"
BATCHED = "current_batched"
BASELINE = "baseline"
BATCH = 3  # runs per reduce process in the batched variant (the dt of a cell)


def _entry(pythonpath: str | None) -> tuple[list[str], dict]:
    """The command line and environment of ``granular`` for one variant: the installed
    version, or the checkout at ``pythonpath``; one numba thread, as in the workflow."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    if pythonpath:
        env["PYTHONPATH"] = str(Path(pythonpath).resolve())
    code = "import sys; from granular.cli import main; sys.exit(main())"
    return [sys.executable, "-c", code], env


def timed(argv: list[str], env: dict) -> dict:
    """Run a child process; its CPU seconds (user + system) and wall seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(argv, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"bench_reduce: {' '.join(argv[3:])} failed:\n{res.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"cpu_s": cpu, "wall_s": wall}


def same_tables(a: Path, b: Path) -> bool:
    """Whether two runs' tables hold the same columns, values and parameters (the run id,
    random per run, aside)."""
    import pyarrow.parquet as pq

    for name in ("series", "contacts", "grains"):
        ta, tb = pq.read_table(a / f"{name}.parquet"), pq.read_table(b / f"{name}.parquet")
        ma, mb = dict(ta.schema.metadata), dict(tb.schema.metadata)
        ma.pop(b"granular.run_id", None)
        mb.pop(b"granular.run_id", None)
        if ma != mb or ta.schema.names != tb.schema.names:
            return False
        for c in ta.column_names:  # buffer bytes: NaN-safe, bit for bit
            x, y = ta.column(c).combine_chunks(), tb.column(c).combine_chunks()
            if x.type != y.type or [v and v.to_pybytes() for v in x.buffers()] != [
                v and v.to_pybytes() for v in y.buffers()
            ]:
                return False
    return True


def simulate_args(e, nu, dt, out, strain, transient, n):
    return ["simulate", "--out", str(out), "--e", str(e), "--nu", str(nu), "--dt", str(dt),
            "--n-grains", str(n), "--strain", str(strain), "--transient", str(transient),
            "--threads", "1", "--progress-every", "0"]  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cells", nargs="+", default=DEFAULT_CELLS, metavar="E,NU,DT")
    p.add_argument("--reps", type=int, default=3, help="reduces per run and variant")
    p.add_argument("--n-grains", type=int, default=1000)
    p.add_argument("--strain", type=float, default=15.0)
    p.add_argument("--transient", type=float, default=5.0)
    p.add_argument("--baseline", metavar="DIR", default=None,
                   help="checkout of another version (holds its granular package)")  # fmt: skip
    p.add_argument("--workdir", metavar="DIR", default=None, help="keep the runs here")
    p.add_argument("--json", metavar="F", default=None)
    a = p.parse_args(argv)
    if a.reps < 1:
        p.error(f"--reps {a.reps}: valid 1 or more")
    cells = []
    for c in a.cells:
        try:
            e, nu, dt = (float(x) for x in c.split(","))
        except ValueError:
            p.error(f"--cells {c!r}: valid E,NU,DT such as 0.5,0.8,0.001")
        cells.append((e, nu, dt))
    if a.baseline and not (Path(a.baseline) / "granular" / "__init__.py").exists():
        p.error(f"--baseline {a.baseline!r} holds no granular package")
    variants = {CURRENT: _entry(None), BATCHED: _entry(None)}
    if a.baseline:
        variants[BASELINE] = _entry(a.baseline)
    work = Path(a.workdir) if a.workdir else Path(tempfile.mkdtemp(prefix="bench_reduce_"))
    work.mkdir(parents=True, exist_ok=True)

    cmd, env = variants[CURRENT]
    # warm numba's cache of the engine (untimed)
    timed(cmd + simulate_args(0.5, 0.5, 2e-3, work / "warm", 0.02, 0.01, a.n_grains), env)
    results = []
    for e, nu, dt in cells:
        run = work / f"e={e:g}_nu={nu:g}_dt={dt:g}"
        sims = {CURRENT: timed(cmd + simulate_args(e, nu, dt, run, a.strain, a.transient,
                                                   a.n_grains), env)}  # fmt: skip
        row = {"e": e, "nu": nu, "dt": dt}
        if a.baseline:
            bcmd, benv = variants[BASELINE]
            brun = work / f"baseline_e={e:g}_nu={nu:g}_dt={dt:g}"
            timed(bcmd + simulate_args(0.5, 0.5, 2e-3, work / "warm_b", 0.02, 0.01, a.n_grains),
                  benv)  # fmt: skip
            sims[BASELINE] = timed(bcmd + simulate_args(e, nu, dt, brun, a.strain, a.transient,
                                                        a.n_grains), benv)  # fmt: skip
            row["tables_identical"] = same_tables(run, brun)

        def argv(v, rep, run=run):
            if v == BATCHED:  # BATCH runs in one process (the same run: the same work each)
                return ["reduce"] + [str(run)] * BATCH
            return ["reduce", str(run), "--out", str(work / f"{v}.{rep}.json")]

        red: dict[str, list] = {v: [] for v in variants}
        for v, (vcmd, venv) in variants.items():  # warm each variant's cache (untimed)
            timed(vcmd + argv(v, "warm"), venv)
        for k in range(a.reps):
            for v, (vcmd, venv) in variants.items():
                t = timed(vcmd + argv(v, k), venv)
                if v == BATCHED:
                    t = {key: val / BATCH for key, val in t.items()}
                red[v].append(t)
        row.update(simulate=sims, reduce=red)
        for v in variants:
            cpu = statistics.median(r["cpu_s"] for r in red[v])
            row[f"reduce_cpu_s_{v}"] = cpu
            row[f"ratio_{v}"] = cpu / sims[BASELINE if v == BASELINE else CURRENT]["cpu_s"]
        if a.baseline:  # both versions must give the same observables, byte for byte
            row["observables_identical"] = all(
                (work / f"{CURRENT}.{k}.json").read_bytes()
                == (work / f"{BASELINE}.{k}.json").read_bytes()
                for k in range(a.reps)
            )
        results.append(row)

    head = (
        "| cell (e, nu, dt) | simulate CPU (s) | reduce CPU (s) | reduce / simulate "
        f"| reduce CPU per run, {BATCH} per process (s) | reduce / simulate, batched |"
    )
    if a.baseline:
        head += (" baseline simulate CPU (s) | baseline reduce CPU (s) "
                 "| baseline reduce / simulate | same tables | same observables |")  # fmt: skip
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for r in results:
        line = (f"| {r['e']:g}, {r['nu']:g}, {r['dt']:g} | {r['simulate'][CURRENT]['cpu_s']:.2f} "
                f"| {r['reduce_cpu_s_current']:.2f} | {r['ratio_current']:.3f} "
                f"| {r['reduce_cpu_s_current_batched']:.2f} "
                f"| {r['ratio_current_batched']:.3f} |")  # fmt: skip
        if a.baseline:
            line += (f" {r['simulate'][BASELINE]['cpu_s']:.2f} "
                     f"| {r['reduce_cpu_s_baseline']:.2f} | {r['ratio_baseline']:.3f} "
                     f"| {'yes' if r['tables_identical'] else 'NO'} "
                     f"| {'yes' if r['observables_identical'] else 'NO'} |")  # fmt: skip
        print(line)
    if a.json:
        Path(a.json).write_text(json.dumps({"args": vars(a), "cells": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
