"""Which ``granular`` the workflow's jobs run (workflow/rules/common.smk calls this once).

The jobs inherit the environment of the Snakemake process. :func:`interpreter_first` puts the
scripts directory of the Python that runs Snakemake first on its PATH, so every job runs the
``granular`` installed beside that Python: the one whose version and sources the workflow's
rerun triggers were computed from. Without it, ``venv/bin/snakemake`` run from a shell where
the environment is not activated finds no ``granular``, or another installation's. A job's
conda environment (``--use-conda``) is activated inside the job and still comes first.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from pathlib import Path


def interpreter_first(
    environ: MutableMapping[str, str] | None = None, executable: str | None = None
) -> bool:
    """Prepend the directory of ``executable`` (default ``sys.executable``) to
    ``environ["PATH"]`` (default ``os.environ``) if a ``granular`` script lies there and that
    directory is not first already. Returns whether PATH changed."""
    environ = os.environ if environ is None else environ
    bindir = Path(executable or sys.executable).parent
    if not (bindir / "granular").is_file():
        return False
    path = environ.get("PATH", "")
    parts = path.split(os.pathsep) if path else []
    if parts[:1] == [str(bindir)]:
        return False
    environ["PATH"] = os.pathsep.join([str(bindir), *parts])
    return True
