"""Run one Contact Dynamics cell and write run.json and the Parquet tables into --out.

Sheared cell: --e, --nu, --dt (stress in m gamma_dot^2). --shear-rate 0 makes an unsheared
run of duration --time (time unit d/sqrt(T0)): with --e 1 the elastic equilibrium run, with
--e < 1 homogeneous cooling. --scene FILE starts from a hand-made state (SPEC 8).
"""

from __future__ import annotations

import argparse
import sys

from granular.contracts import NU_MAX
from granular.errors import UserError, check_range
from granular.sim.params import RunParams

_D = RunParams()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--e", type=float, help="normal restitution coefficient, [0, 1]")
    p.add_argument("--nu", type=float, help=f"packing fraction, (0, {NU_MAX}]")
    p.add_argument("--dt", type=float, help="time step (units 1/gamma_dot or d/sqrt(T0))")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--n-grains", type=int, default=_D.n_grains, help="number of disks")
    p.add_argument(
        "--shear-rate", type=float, default=_D.shear_rate, help="gamma_dot (0: unsheared)"
    )
    p.add_argument("--strain", type=float, default=_D.strain, help="total strain (sheared)")
    p.add_argument(
        "--transient",
        type=float,
        default=_D.transient,
        help="strain (sheared) or time (unsheared) discarded before sampling",
    )
    p.add_argument("--time", type=float, default=None, help="duration of an unsheared or scene run")
    p.add_argument(
        "--T0",
        type=float,
        default=_D.T0,
        help="initial granular temperature (unsheared; sheared: T0 (gamma_dot d)^2)",
    )
    p.add_argument("--seed", type=int, default=_D.seed, help="random seed")
    p.add_argument("--tol", type=float, default=_D.tol, help="solver tolerance (dimensionless)")
    p.add_argument("--max-iter", type=int, default=_D.max_iter, help="Gauss-Seidel sweep cap")
    p.add_argument(
        "--sample-every",
        type=float,
        default=_D.sample_every,
        help="time between sampled steps for contacts/grains tables",
    )
    p.add_argument(
        "--polydispersity",
        type=float,
        default=_D.polydispersity,
        help="half-width of the diameter distribution, [0, 0.5)",
    )
    p.add_argument("--scene", default=None, help="JSON initial state (SPEC 8)")
    p.add_argument(
        "--threads", type=int, default=None, help="numba threads (default NUMBA_NUM_THREADS or 1)"
    )
    p.add_argument("--skin", type=float, default=_D.skin, help="Verlet skin (d)")
    p.add_argument(
        "--omega",
        type=float,
        default=_D.omega,
        help="over-relaxation of large clusters' Gauss-Seidel sweeps, (0, 2)",
    )

    p.add_argument(
        "--checkpoint-every",
        type=float,
        default=_D.checkpoint_every,
        help="time between checkpoints (and table segments)",
    )
    p.add_argument(
        "--target-error",
        type=float,
        default=None,
        help="stop once the relative standard errors of p_s and s_s are below this "
        "(checked every --checkpoint-every; --strain is then the maximum)",
    )
    p.add_argument(
        "--min-strain",
        type=float,
        default=_D.min_strain,
        help="with --target-error: least strain averaged after the transient",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run from DIR's checkpoint (a fresh start if there is none)",
    )
    p.add_argument(
        "--progress-every",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="wall seconds between progress lines on stderr (0: none; default %(default)s)",
    )


def main(args) -> int:
    import os

    threads = args.threads
    if threads is None:
        threads = int(os.environ.get("NUMBA_NUM_THREADS", "1"))
    params = RunParams(
        e=args.e,
        nu=args.nu,
        dt=args.dt,
        n_grains=args.n_grains,
        shear_rate=args.shear_rate,
        strain=args.strain,
        transient=args.transient,
        time=args.time,
        T0=args.T0,
        seed=args.seed,
        tol=args.tol,
        max_iter=args.max_iter,
        sample_every=args.sample_every,
        polydispersity=args.polydispersity,
        scene=args.scene,
        threads=threads,
        skin=args.skin,
        omega=args.omega,
        checkpoint_every=args.checkpoint_every,
        target_error=args.target_error,
        min_strain=args.min_strain,
    )
    params.validate()  # before anything is written
    check_range("progress_every", args.progress_every, 0.0, None)
    import numba

    if threads > numba.config.NUMBA_NUM_THREADS:
        raise UserError(
            f"threads = {threads} is out of range; "
            f"valid range is [1, {numba.config.NUMBA_NUM_THREADS}]"
        )
    from granular.sim.run import SimulationError, simulate

    try:
        run = simulate(params, args.out, resume=args.resume, progress_every=args.progress_every)
    except SimulationError as exc:
        print(f"granular simulate: error: {exc}", file=sys.stderr)
        return 3
    s = run["solver"]
    print(
        f"granular simulate: {run['steps']} steps in {run['wall_s']:.1f} s, "
        f"{s['iterations_mean']:.2f} sweeps/step (max {s['iterations_max']}), "
        f"{s['unconverged_steps']} unconverged, max overlap {s['max_overlap']:.2e} d",
        file=sys.stderr,
    )
    return 0
