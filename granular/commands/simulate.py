"""Run one Contact Dynamics cell and write run.json and the Parquet tables into --out.

Sheared cell: --e, --nu, --dt (stress in m gamma_dot^2). --shear-rate 0 makes an unsheared
run of duration --time (time unit d/sqrt(T0)): with --e 1 the elastic equilibrium run, with
--e < 1 homogeneous cooling. --scene FILE starts from a hand-made state (format:
docs/observables.md). --continue DIR --strain MORE goes on from a finished run's final state.
Units: d = mean diameter, tau = time unit (1/gamma_dot sheared, d/sqrt(T0) unsheared). Exit
status: 0 done, 2 bad input, 3 the run failed, 130/143 stopped by SIGINT/SIGTERM (checkpoint
written; --resume continues).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import MISSING, fields

from granular.errors import EXIT_FAILED, EXIT_SIGNAL, UserError, check_range
from granular.sim.params import RunParams, default_threads, range_text

# options of the command that are not run parameters (they do not change the run)
PROGRESS_EVERY = 10.0  # = granular.sim.progress.DEFAULT_EVERY (not imported: needs numpy)


def flag(name: str) -> str:
    """Command-line flag of a RunParams field: ``n_grains`` -> ``--n-grains``."""
    return "--" + name.replace("_", "-")


def _help(f) -> str:
    m = f.metadata
    parts = [m["help"]]
    extra = []
    if m["type"] is float:
        extra.append("dimensionless" if m["unit"] == "1" else f"unit {m['unit']}")
    rng = range_text(f)
    if rng:
        extra.append(f"valid {rng}")
    default = m["cli_default"] if m["cli_default"] is not None else f.default
    if default is not MISSING:
        extra.append(f"default {'none' if default is None else default}")
    return parts[0] + ("; " + ", ".join(extra) if extra else "")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """One option per :class:`RunParams` field (flag, type, default, unit, range, help from the
    field's metadata), plus --out, --resume and --progress-every."""
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    for f in fields(RunParams):
        m = f.metadata
        kw = dict(type=m["type"], help=_help(f), dest=f.name)
        if m["metavar"]:
            kw["metavar"] = m["metavar"]
        # every default is None on the command line: a flag not given keeps the field's default
        p.add_argument(flag(f.name), *m.get("aliases", ()), default=None, **kw)
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run from DIR's checkpoint (a fresh start if there is none)",
    )
    p.add_argument(
        "--progress-every",
        type=float,
        default=PROGRESS_EVERY,
        metavar="SECONDS",
        help="wall seconds between progress lines on stderr (0: none; default %(default)s)",
    )


def params_from_args(args) -> RunParams:
    """The RunParams of the command line: every field given on it, the others default."""
    given = {f.name: getattr(args, f.name) for f in fields(RunParams)}
    given = {k: v for k, v in given.items() if v is not None}
    if "threads" not in given:
        given["threads"] = default_threads()
    return RunParams(**given)


def main(args) -> int:
    if args.continue_from is not None:  # DIR's parameters, more strain or time
        from granular.sim.continuation import continued_params

        params = continued_params(args)
    else:
        params = params_from_args(args)
    params.validate()  # before anything is written
    check_range("progress_every", args.progress_every, 0.0, None)
    from granular.numba_start import import_numba  # without scipy.linalg (start-up)

    numba = import_numba()

    if params.threads > numba.config.NUMBA_NUM_THREADS:
        raise UserError(
            f"threads = {params.threads} is out of range; "
            f"valid range is [1, {numba.config.NUMBA_NUM_THREADS}]"
        )
    from granular.sim.run import Interrupted, SimulationError, simulate

    try:
        run = simulate(params, args.out, resume=args.resume, progress_every=args.progress_every)
    except SimulationError as exc:
        print(f"granular simulate: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except Interrupted as exc:
        print(f"granular simulate: {exc}", file=sys.stderr)
        return EXIT_SIGNAL[exc.signame]
    s = run["solver"]
    print(
        f"granular simulate: {run['steps']} steps in {run['wall_s']:.1f} s, "
        f"{s['iterations_mean']:.2f} sweeps/step (max {s['iterations_max']}), "
        f"{s['unconverged_steps']} unconverged, max overlap {s['max_overlap']:.2e} d",
        file=sys.stderr,
    )
    return 0
