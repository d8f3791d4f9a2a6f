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

Reported per cell: the simulation CPU, the median reduce CPU and their ratio. With
``--baseline DIR`` (a checkout of another version, e.g. ``git worktree add /tmp/old HEAD~3``:
DIR holds its ``granular`` package) that version's ``granular reduce`` runs on the same run
directories as one more variant, interleaved with this version's, and its ratio is printed
next to this version's (before / after, measured in the same benchmark run).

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
BASELINE = "baseline"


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
    variants = {CURRENT: _entry(None)}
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
        sim = timed(cmd + simulate_args(e, nu, dt, run, a.strain, a.transient, a.n_grains), env)
        red: dict[str, list] = {v: [] for v in variants}
        for v, (vcmd, venv) in variants.items():  # warm each variant's cache (untimed)
            timed(vcmd + ["reduce", str(run), "--out", str(work / f"{v}.json")], venv)
        for _ in range(a.reps):
            for v, (vcmd, venv) in variants.items():
                red[v].append(timed(vcmd + ["reduce", str(run), "--out", str(run / f"{v}.json")],
                                    venv))  # fmt: skip
        row = {"e": e, "nu": nu, "dt": dt, "simulate": sim, "reduce": red}
        for v in variants:
            cpu = statistics.median(r["cpu_s"] for r in red[v])
            row[f"reduce_cpu_s_{v}"] = cpu
            row[f"ratio_{v}"] = cpu / sim["cpu_s"]
        if a.baseline:  # both variants must give the same observables, byte for byte
            same = (run / f"{CURRENT}.json").read_bytes() == (run / f"{BASELINE}.json").read_bytes()
            row["observables_identical"] = same
        results.append(row)

    head = "| cell (e, nu, dt) | simulate CPU (s) | reduce CPU (s) | reduce / simulate |"
    if a.baseline:
        head += " baseline reduce CPU (s) | baseline reduce / simulate | same observables |"
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for r in results:
        line = (f"| {r['e']:g}, {r['nu']:g}, {r['dt']:g} | {r['simulate']['cpu_s']:.2f} "
                f"| {r['reduce_cpu_s_current']:.2f} | {r['ratio_current']:.3f} |")  # fmt: skip
        if a.baseline:
            line += (f" {r['reduce_cpu_s_baseline']:.2f} | {r['ratio_baseline']:.3f} "
                     f"| {'yes' if r['observables_identical'] else 'NO'} |")  # fmt: skip
        print(line)
    if a.json:
        Path(a.json).write_text(json.dumps({"args": vars(a), "cells": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
