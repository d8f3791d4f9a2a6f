"""Force-network size against system size (SPEC 4): N = 1000 and 4000 at dense cells.

For each cell and N: an elastic equilibrium run at the same nu (for xi_el), the sheared run,
and ``granular reduce`` with ``--equilibrium``; prints the three xi/xi_el estimators, z and
the lhs/rhs of the pressure relation under each. ``span`` is set by the box near jamming;
an estimator that measures the physics should not grow with N.

    python benchmarks/size_dependence.py [--cells 0.5,0.77 0,0.79] [--sizes 1000 4000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def granular(*args):
    subprocess.run([sys.executable, "-m", "granular", *map(str, args)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", nargs="+", default=["0.5,0.77", "0,0.79"])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000])
    ap.add_argument("--strain", type=float, default=8.0)
    ap.add_argument("--transient", type=float, default=3.0)
    ap.add_argument("--dt", type=float, default=2e-3)
    args = ap.parse_args()
    keys = ["xi_ratio_span", "xi_ratio_chem", "xi_ratio_corr", "z", "lhs_p", "rhs_p_span",
            "rhs_p_chem", "rhs_p_corr"]  # fmt: skip
    print("| e | nu | N | " + " | ".join(keys) + " |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in keys) + " |")
    with tempfile.TemporaryDirectory() as tmp:
        for cell in args.cells:
            e, nu = cell.split(",")
            for n in args.sizes:
                eq = Path(tmp) / f"eq_{nu}_{n}"
                run = Path(tmp) / f"run_{e}_{nu}_{n}"
                granular("simulate", "--shear-rate", "0", "--e", "1", "--nu", nu, "--dt",
                         args.dt, "--time", 10, "--transient", 2, "--n-grains", n,
                         "--sample-every", 0.1, "--out", eq)  # fmt: skip
                granular("reduce", eq)
                granular("simulate", "--e", e, "--nu", nu, "--dt", args.dt, "--n-grains", n,
                         "--strain", args.strain, "--transient", args.transient,
                         "--out", run)  # fmt: skip
                granular("reduce", run, "--equilibrium", eq)
                o = json.loads((run / "observables.json").read_text())

                def cell_text(k, o=o):
                    v, err = o.get(k), o.get(k + "_err")
                    if v is None:
                        return "—"
                    return f"{v:.3g} ± {err:.2g}" if err is not None else f"{v:.3g}"

                print(f"| {e} | {nu} | {n} | " + " | ".join(cell_text(k) for k in keys) + " |",
                      flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
