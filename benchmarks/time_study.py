"""Wall time and CPU of a whole study run, split into Snakemake's own process and its jobs.

    python benchmarks/time_study.py [--out FILE] -- snakemake -j2 [ARGS ...]

Runs the command (normally ``snakemake -j2``) and writes FILE (default
``results/benchmarks/study_time.json``, next to the rules' benchmark files, where
``benchmarks/study_cpu.py`` finds it) with:

* ``wall_s``: the command's wall time;
* ``cpu_total_s``: user + system CPU of the command and every process it waited for
  (``getrusage(RUSAGE_CHILDREN)``, what ``/usr/bin/time`` reports);
* ``scheduler_cpu_s``: the CPU of the Snakemake process itself, all its threads (the
  scheduler, its job threads and its benchmark sampling), read from ``/proc/<pid>/stat``
  (utime + stime) every ``--every`` seconds until it exits (so up to that much of its last
  CPU is missed);
* ``jobs_cpu_s``: the difference, the CPU of the jobs' processes (bash and ``granular``).

Why both: the rules' ``benchmark:`` files sample each job's processes every 0.5 s (every 30 s
after the first 30 s), so a job's CPU after its last sample is not in them, about 0.4 s a job
on this machine; ``jobs_cpu_s`` counts it. Linux only (``/proc``). The exit status is the
command's.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path


def _self_cpu(pid: int, tick: float) -> float | None:
    """utime + stime [s] of process ``pid`` alone (not its children), or None once gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) * tick  # stat fields 14 and 15


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/benchmarks/study_time.json")
    p.add_argument("--every", type=float, default=0.5, help="sampling interval [s]")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command")
    a = p.parse_args(argv)
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not cmd:
        p.error("no command given; e.g. -- snakemake -j2")
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    start = datetime.now(UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd)
    last = [0.0]
    done = threading.Event()

    def sample():
        while not done.wait(a.every):
            v = _self_cpu(proc.pid, tick)
            if v is not None:
                last[0] = v

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    rc = proc.wait()
    wall = time.perf_counter() - t0
    done.set()
    th.join()
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = ru.ru_utime + ru.ru_stime
    out = {
        "command": cmd,
        "returncode": rc,
        "started_utc": start,
        "wall_s": round(wall, 2),
        "cpu_total_s": round(total, 2),
        "scheduler_cpu_s": round(last[0], 2),
        "jobs_cpu_s": round(total - last[0], 2),
        "cpus": os.cpu_count(),
        "host": platform.node(),
        "load_average_at_end": os.getloadavg(),
    }
    path = Path(a.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(
        f"time_study: {wall / 60:.1f} min wall, {total / 60:.1f} CPU-min "
        f"(Snakemake's process {last[0] / 60:.1f}, jobs {(total - last[0]) / 60:.1f}) -> {path}",
        file=sys.stderr,
    )
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
