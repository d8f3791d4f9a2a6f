"""Atomic file output: every file granular writes appears under its final name only once it
is complete, and a failure (a full disk, an error, a kill) replaces nothing.

The one owner of how that is done; every writer of the package (run tables and checkpoints,
run.json, observables.json, the study's CSV tables, the figures, the viewer files) goes
through it. A file is first written to its :func:`temporary`, beside it in the same
directory (so that the final rename is atomic on POSIX), hidden, named with this process's
id (two writers never share one), and ending in ``.part`` -- or in ``.part<suffix>`` where
the writer picks its format from the suffix, as matplotlib's ``savefig`` and
``numpy.savez`` do. Once complete it is renamed onto the final name; on any failure it is
removed. What a kill leaves behind is only such a temporary (:func:`is_temporary`), which
``granular simulate --resume`` removes from its run directory.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

PART = ".part"
_TEMPORARY = re.compile(r"^\..+\.[0-9]+\.part(\.[^.]+)?$")


def temporary(path, keep_suffix: bool = False) -> Path:
    """The temporary file an atomic write of ``path`` goes through:
    ``.<name>.<pid>.part`` beside it, or ``.<stem>.<pid>.part<suffix>`` with ``keep_suffix``."""
    path = Path(path)
    if keep_suffix:
        return path.with_name(f".{path.stem}.{os.getpid()}{PART}{path.suffix}")
    return path.with_name(f".{path.name}.{os.getpid()}{PART}")


def is_temporary(path) -> bool:
    """Whether ``path`` is named like a :func:`temporary` (of any process)."""
    return _TEMPORARY.match(Path(path).name) is not None


def remove_quietly(path) -> None:
    """Remove a file if it exists; a failure (a read-only filesystem) is ignored, as the
    error that led here is the one to report."""
    with contextlib.suppress(OSError):
        Path(path).unlink(missing_ok=True)


@contextlib.contextmanager
def replacing_all(paths: Iterable, keep_suffix: bool = False) -> Iterator[list[Path]]:
    """Write several files that appear together: yields their temporaries (one per path, in
    order) for the body to write; after it, each is renamed onto its path in the order
    given. On a failure in the body nothing is replaced; every temporary not renamed is
    removed whatever happens. The renames themselves are one at a time: should one fail
    (rare: e.g. a directory in the way), the files renamed before it stay replaced. An
    ``OSError`` of a rename names the final file (``exc.filename``), not its temporary."""
    finals = [Path(p) for p in paths]
    tmps = [temporary(p, keep_suffix) for p in finals]
    try:
        yield tmps
        for tmp, final in zip(tmps, finals, strict=True):
            try:
                os.replace(tmp, final)
            except OSError as exc:
                raise OSError(exc.errno, exc.strerror, str(final)) from exc
    finally:
        for tmp in tmps:
            remove_quietly(tmp)


@contextlib.contextmanager
def replacing(path, keep_suffix: bool = False) -> Iterator[Path]:
    """One file: yields its temporary; renamed onto ``path`` after the body
    (:func:`replacing_all`)."""
    with replacing_all([path], keep_suffix) as (tmp,):
        yield tmp


__all__ = ["PART", "is_temporary", "remove_quietly", "replacing", "replacing_all", "temporary"]
