"""Running ``granular`` the way a user does, for the command-line tests: a subprocess, its
one-line errors, waiting for a run's checkpoint, and a run's three tables."""

from __future__ import annotations

import subprocess
import sys
import time

TABLES = ("series", "contacts", "grains")


def cli(*args, timeout=300, **kw):
    """``python -m granular ARGS`` (each argument str()-ed), output captured as text."""
    return subprocess.run([sys.executable, "-m", "granular", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, **kw)  # fmt: skip


def one_line_error(r, code, *needles):
    """Exit ``code``, one stderr line holding every needle, no traceback."""
    assert r.returncode == code, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if "warning" not in ln]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def wait_for(path, proc, limit=300):
    """Wait until ``path`` exists while ``proc`` runs; the run must still be running then."""
    deadline = time.time() + limit
    while not path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be interrupted"


def tables(out):
    """The three Parquet tables of the run directory ``out`` (pyarrow Tables by name)."""
    import pyarrow.parquet as pq

    return {t: pq.read_table(out / f"{t}.parquet") for t in TABLES}
