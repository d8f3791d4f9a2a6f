"""Run length: block-averaged relative standard error of p^s and s^s against averaged strain.

Reads the ``series.parquet`` of finished cells (e.g. the study's ``results/cells/...``),
drops the transient, and block-averages the first 1/8, 1/4, 1/2 and all of the steady
state with ``granular.observables.stats`` (the reduction's estimator). An error that falls as
1/sqrt(strain) means the run is long against its correlation time.

    python benchmarks/run_length.py results/cells/e=0.5/nu=0.7/dt=0.002 [...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pyarrow.parquet as pq

from granular.observables.stats import block_average


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cells", nargs="+")
    args = ap.parse_args()
    print("| cell | averaged strain | rel. error p^s | rel. error s^s | no plateau |")
    print("| --- | --- | --- | --- | --- |")
    for cell in args.cells:
        run = json.loads((Path(cell) / "run.json").read_text())
        t = pq.read_table(Path(cell) / "series.parquet").to_pandas()
        t = t[t.step >= run["transient_steps"]]
        p = (0.5 * (t.sigma_s_xx + t.sigma_s_yy)).to_numpy()
        s = (-t.sigma_s_xy).to_numpy()
        strain = t.strain.to_numpy()
        for frac in (0.125, 0.25, 0.5, 1.0):
            n = int(len(p) * frac)
            rp, rs = block_average(p[:n]), block_average(s[:n])
            name = "/".join(Path(cell).parts[-3:])
            print(f"| {name} | {strain[n - 1] - strain[0]:.2f} | {rp.err / rp.mean:.3f} | "
                  f"{rs.err / rs.mean:.3f} | {rp.limited or rs.limited} |")  # fmt: skip


if __name__ == "__main__":
    main()
