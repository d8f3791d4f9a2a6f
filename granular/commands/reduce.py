"""Reduce a cell's tables to observables.json (every key defined in docs/observables.md).

granular reduce DIR [DIR ...] [--equilibrium EQDIR] [--out FILE]

Reads DIR/run.json and DIR/{series,contacts,grains}.parquet and writes every observable with
its standard error (key + "_err") to FILE (default DIR/observables.json), NaN as null.
Histograms for the figures (C(theta), F_bc(theta), P(f), C(r)) go next to it, in
FILE with the suffix ".distributions.json". For a sheared cell, EQDIR is the reduced elastic
equilibrium run at the same nu: it gives chi(nu) and xi_el.

Several DIRs (e.g. every run at one nu: its elastic runs, its cells, their seeds) are reduced
one after the other in one process, each to its own DIR/observables.json (no --out), which
spares the start-up of one process per run (about 0.8 s of CPU); the outputs equal those of
one call per DIR. Among several DIRs, --equilibrium applies to the sheared runs; the elastic
runs are reduced without it, and before the sheared ones, so EQDIR may itself be one of the
DIRs (reduced first, then read). With no sheared run among the DIRs, --equilibrium is an
error.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from granular.atomic import is_temporary, replacing_all
from granular.errors import UserError


def add_arguments(parser) -> None:
    parser.add_argument(
        "dir",
        metavar="DIR",
        nargs="+",
        help="cell directory written by granular simulate (several: each to DIR/observables.json)",
    )
    parser.add_argument(
        "--equilibrium",
        metavar="EQDIR",
        default=None,
        help="reduced elastic equilibrium run at the same nu (gives chi and xi_el)",
    )
    parser.add_argument(
        "--out", metavar="FILE", default=None, help="output file (default DIR/observables.json)"
    )


def _jsonable(v):
    """Plain JSON types; NaN and infinities become null."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v


def write_json_files(files: dict) -> None:
    """Write several JSON files: each to a temporary file first, then all are renamed into
    place, so a failure while writing (a full disk) replaces none of them. On failure
    (UserError, one line naming the output file, not its temporary) no temporary file is
    left."""
    files = {Path(p): data for p, data in files.items()}
    current = next(iter(files), "")
    try:
        with replacing_all(files) as tmps:
            for (path, data), tmp in zip(files.items(), tmps, strict=True):
                current = path
                tmp.write_text(json.dumps(_jsonable(data), indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        # a failed rename names its output file; a failed write names the temporary
        name = exc.filename if exc.filename and not is_temporary(exc.filename) else current
        raise UserError(
            f"cannot write {str(name)!r} ({exc.strerror or type(exc).__name__})"
        ) from None


def distributions_path(out) -> Path:
    """Sidecar file of the histograms.

    ``observables.json`` -> ``observables.distributions.json``.
    """
    out = Path(out)
    return out.with_name(out.stem + ".distributions.json")


def main(args) -> int:
    from granular.numba_start import import_numba

    import_numba()  # before any kernel loads: numba without scipy.linalg (start-up)
    # numba kernels compile on first use only
    from granular.observables.reduce import read_run, reduce_cell

    dirs = [Path(d) for d in args.dir]
    if args.out and len(dirs) > 1:
        raise UserError(
            f"--out applies to one DIR, not {len(dirs)}; without it each DIR is reduced to "
            "DIR/observables.json"
        )
    outs = [_checked_out(d, args.out) for d in dirs]  # every DIR before any work
    sheared = [read_run(d)["mode"] == "shear" for d in dirs]  # run.json only: cheap
    if args.equilibrium is not None and len(dirs) > 1 and not any(sheared):
        raise UserError(
            "--equilibrium applies to sheared runs, and none of the DIRs is one; "
            "leave it out to reduce elastic runs"
        )
    # the elastic runs first (stable order): EQDIR may be among them
    order = sorted(range(len(dirs)), key=lambda k: sheared[k])
    for k in order:
        cell, out = dirs[k], outs[k]
        eq = args.equilibrium if sheared[k] or len(dirs) == 1 else None
        obs, dists = reduce_cell(cell, eq)
        write_json_files({distributions_path(out): dists, out: obs})
        # the warnings observables.json records, one line each on stderr too
        where = f" {cell}" if len(dirs) > 1 else ""
        for w in filter(None, str(obs.get("warnings") or "").split("; ")):
            print(f"granular reduce:{where} warning: {w}", file=sys.stderr)
    return 0


def _checked_out(cell: Path, out_arg) -> Path:
    """The output file of cell directory ``cell``, checked before any work is done."""
    if not cell.is_dir():
        raise UserError(f"cell directory {str(cell)!r} does not exist")
    out = Path(out_arg) if out_arg else cell / "observables.json"
    if out.is_dir():
        if not out_arg:  # DIR/observables.json itself: nothing the user passed
            raise UserError(
                f"{str(out)!r} is a directory; reduce writes its output there as a file "
                "(remove it, or give --out FILE)"
            )
        raise UserError(
            f"--out {str(out)!r} is a directory; valid: a file path such as "
            f"{str(out / 'observables.json')!r}"
        )
    if not out.parent.is_dir():
        raise UserError(f"the directory of --out {str(out)!r} does not exist")
    if not os.access(out.parent, os.W_OK):  # before the work (also: a read-only filesystem)
        raise UserError(f"cannot write {str(out)!r} (its directory is read-only)")
    return out
