"""Write the sampled grains of a finished run as frames for a viewer (OVITO, ASE, freud).

extxyz: one text file, ``Lattice``/``Properties`` header per frame (ASE, OVITO). gsd: a HOOMD
trajectory (OVITO, freud, HOOMD). Radii are d/2; the Lees-Edwards box is a tilted cell
a = (L, 0), b = (delta, L) with tilt delta/L folded into [-1/2, 1/2) (see
``granular.export`` and docs/observables.md). --forces adds the grain force f_i = sum_j F_ij
and, in gsd, the contacts with P > 0 as bonds with their force.
"""

from __future__ import annotations

import sys

from granular.export import FORMATS


def add_arguments(p) -> None:
    p.add_argument("dir", metavar="DIR", help="a finished run directory (holds run.json)")
    p.add_argument("--format", required=True, choices=FORMATS, help="extxyz or gsd")
    p.add_argument(
        "--forces", action="store_true", help="add contact forces (reads contacts.parquet)"
    )
    p.add_argument("--out", default=None, help="output file (default DIR/frames.<format>)")


def main(args) -> int:
    from granular.export import export

    out, n = export(args.dir, args.format, args.out, args.forces)
    print(f"granular export: {n} frames -> {out}", file=sys.stderr)
    return 0
