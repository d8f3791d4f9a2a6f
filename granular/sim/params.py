"""Run parameters of ``granular simulate``: defaults, units, valid ranges, help (SPEC 8).

:class:`RunParams` is the one owner of every run parameter: each field declares its default
and, in its metadata (:func:`_param`), its command-line help, unit, valid range and whether
it belongs to the run's identity (``key``: parameters that must match for a checkpoint to be
continued and that the tables' metadata records). ``granular.commands.simulate`` builds its
options from these fields, so a field cannot be parsed and then dropped.

Every check raises :class:`granular.errors.UserError` naming the value and its valid range,
before anything is written. This module imports neither numba nor numpy at import time, so
``granular simulate --help`` stays fast.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from granular.contracts import NU_MAX
from granular.errors import UserError, check_range

# Largest peculiar displacement per step, relative to d, before a run is flagged (issue 6).
MAX_STEP_DISPLACEMENT = 0.05
SEED_MAX = 2**63  # numpy's SeedSequence takes any int, but run.json/Parquet store int64

# Units of the help text: d = mean diameter, tau = the time unit (1/gamma_dot for sheared
# runs at --shear-rate 1, d/sqrt(T0) for unsheared ones), "1" = dimensionless or a count.


def _param(default, help, unit="1", type=float, lo=None, hi=None, lo_open=False,
           hi_open=False, key=True, metavar=None, cli_default=None, valid=None,
           aliases=()):  # fmt: skip
    """A :class:`RunParams` field with its command-line description.

    ``lo, hi, lo_open, hi_open``: valid range (checked by :meth:`RunParams.validate`, shown
    by ``--help``); ``None`` bounds are infinite and infinities are never valid.
    ``key=False``: not part of the run's identity (thread count, checkpoint interval,
    budget limits: they do not change the tables). ``cli_default``: what ``--help`` shows
    when the command line's default differs from the field's (e.g. threads). ``valid``: the
    valid range as ``--help`` states it, where it depends on other fields. ``aliases``: more
    command-line flags for the field beside the one derived from its name.
    """
    meta = dict(help=help, unit=unit, type=type, lo=lo, hi=hi, lo_open=lo_open,
                hi_open=hi_open, key=key, metavar=metavar, cli_default=cli_default,
                valid=valid, aliases=tuple(aliases))  # fmt: skip
    return field(default=default, metadata=meta)


def range_text(f) -> str:
    """Valid range of a field as text, e.g. ``[0, 1]`` or ``(0, inf)``."""
    m = f.metadata
    if m["valid"]:
        return m["valid"]
    if m["lo"] is None and m["hi"] is None:
        return ""
    left = "(" if (m["lo_open"] or m["lo"] is None) else "["
    right = ")" if (m["hi_open"] or m["hi"] is None) else "]"
    lo = "-inf" if m["lo"] is None else f"{m['lo']:g}"
    hi = "inf" if m["hi"] is None else f"{m['hi']:g}"
    if f.name == "seed":
        hi = "2^63"
    return f"{left}{lo}, {hi}{right}"


@dataclass
class RunParams:
    """Parameters of one run. Units: d (mean diameter), tau (1/gamma_dot or d/sqrt(T0))."""

    e: float | None = _param(None, "normal restitution coefficient (required)", lo=0.0, hi=1.0)
    nu: float | None = _param(
        None, "packing fraction (required unless --scene)", lo=0.0, hi=NU_MAX, lo_open=True
    )
    dt: float | None = _param(None, "time step (required)", "tau", lo=0.0, lo_open=True)
    n_grains: int = _param(1000, "number of disks", type=int, lo=2)
    shear_rate: float = _param(
        1.0, "shear rate gamma_dot; 0 makes an unsheared run (with --scene: the scene's)",
        "1/tau", lo=0.0,
    )  # fmt: skip
    strain: float = _param(
        40.0, "total strain of a sheared run (with --target-error: the most)", lo=0.0,
        lo_open=True,
    )  # fmt: skip
    transient: float = _param(
        10.0, "strain (sheared) or time (unsheared) discarded before sampling",
        "1 (strain) or tau", lo=0.0, valid="[0, strain) sheared, [0, time) unsheared",
    )  # fmt: skip
    time: float | None = _param(
        None, "duration of an unsheared or scene run (required for those)", "tau", lo=0.0,
        lo_open=True,
    )  # fmt: skip
    T0: float = _param(
        1.0, "initial granular temperature, in (gamma_dot d)^2 when sheared; unsheared runs "
        "take it as their temperature unit", lo=0.0, lo_open=True,
    )  # fmt: skip
    seed: int = _param(0, "random seed of the packing and the velocities", type=int, lo=0,
                       hi=SEED_MAX, hi_open=True)  # fmt: skip
    tol: float = _param(1e-4, "solver tolerance (relative residual)", lo=0.0, hi=1.0,
                        lo_open=True, hi_open=True)  # fmt: skip
    max_iter: int = _param(
        5000, "Gauss-Seidel sweep cap of a whole step, near-pair rounds included (a step "
        "that reaches it is counted as unconverged)",
        type=int, lo=1,
    )  # fmt: skip
    sample_every: float = _param(
        0.05, "time between sampled steps of the contacts and grains tables", "tau", lo=0.0,
        lo_open=True,
    )  # fmt: skip
    polydispersity: float = _param(
        0.2, "half-width of the uniform diameter distribution", "d", lo=0.0, hi=0.5,
        hi_open=True,
    )  # fmt: skip
    scene: str | None = _param(None, "JSON initial state: box, grains, shear_rate "
                               "(docs/observables.md)", type=str, metavar="FILE")  # fmt: skip
    continue_from: str | None = _param(
        None, "continue the finished run DIR from its final state (granular.sim.continuation):"
        " --strain (unsheared: --time) is then the amount to add, the physics is DIR's",
        type=str, metavar="DIR", aliases=("--continue",),
    )  # fmt: skip
    threads: int = _param(1, "numba threads", type=int, lo=1, key=False,
                          cli_default="NUMBA_NUM_THREADS or 1")  # fmt: skip
    skin: float = _param(0.2, "Verlet skin", "d", lo=0.0, hi=1.0, lo_open=True)
    omega: float = _param(
        1.5, "over-relaxation of large clusters' Gauss-Seidel sweeps", lo=0.0, hi=2.0,
        lo_open=True, hi_open=True,
    )  # fmt: skip
    checkpoint_every: float = _param(
        5.0, "time between checkpoints (and table segments)", "tau", lo=0.0, lo_open=True,
        key=False,
    )  # fmt: skip
    target_error: float | None = _param(
        None, "stop once the relative standard errors of p_s and s_s are below this "
        "(checked at every checkpoint; --strain is then the most)", lo=0.0, hi=1.0,
        lo_open=True, hi_open=True,
    )  # fmt: skip
    min_strain: float = _param(
        5.0, "with --target-error: least strain averaged after the transient", lo=0.0,
        valid="[0, strain - transient]",
    )  # fmt: skip
    max_steps: int = _param(
        10**8, "budget: refuse a run of more steps than this", type=int, lo=1, key=False
    )
    max_output_gb: float = _param(
        20.0, "budget: refuse a run whose tables are estimated larger than this", "GB",
        lo=0.0, lo_open=True, key=False,
    )  # fmt: skip
    max_memory_gb: float | None = _param(
        None, "budget: refuse a run estimated to need more memory than this", "GB", lo=0.0,
        lo_open=True, key=False, cli_default="the available memory",
    )  # fmt: skip

    def to_dict(self) -> dict:
        return asdict(self)

    def key_dict(self) -> dict:
        """The parameters of the run's identity (fields with ``key=True``)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.metadata["key"]}

    @property
    def mode(self) -> str:
        if self.scene is not None:
            return "scene"
        if self.shear_rate == 0.0:
            return "equilibrium" if self.e == 1.0 else "cooling"
        return "shear"

    def validate(self) -> None:
        """Check every value; raise UserError on the first bad one.

        Ranges come from the fields' metadata; the checks below them are the ones between
        fields. The scene's own fields are checked by :func:`load_scene`.
        """
        if self.e is None:
            raise UserError("--e is required (restitution coefficient, valid range [0, 1])")
        if self.dt is None:
            raise UserError("--dt is required (time step, valid range (0, inf))")
        if self.scene is None and self.nu is None:
            raise UserError(f"--nu is required (packing fraction, valid range (0, {NU_MAX}])")
        for f in fields(self):
            v = getattr(self, f.name)
            m = f.metadata
            if v is None:
                continue
            if m["type"] is int:
                if (
                    isinstance(v, bool)
                    or not isinstance(v, int)
                    and not (isinstance(v, float) and math.isfinite(v) and v == int(v))
                ):
                    raise UserError(f"{f.name} = {v!r} must be an integer in {range_text(f)}")
                if f.name == "seed" and not 0 <= v < SEED_MAX:
                    raise UserError(f"seed = {v!r} is out of range; valid range is [0, 2^63)")
            if m["type"] is str:
                if not isinstance(v, str) or not v:
                    raise UserError(f"{f.name} = {v!r} must be a non-empty path")
                continue
            if m["type"] is float and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise UserError(f"{f.name} = {v!r} must be a number in {range_text(f)}")
            if f.name == "nu" and self.scene is not None:
                continue  # a scene sets its own packing fraction
            if m["lo"] is not None or m["hi"] is not None:
                check_range(f.name, v, m["lo"], m["hi"], m["lo_open"], m["hi_open"])
        if self.mode == "shear" and self.e == 1.0:
            raise UserError(
                "e = 1 with shear_rate > 0 has no steady state (elastic grains heat up "
                "without bound); valid: e in [0, 1) when sheared, or --shear-rate 0"
            )
        if self.mode == "shear":
            check_range("transient", self.transient, 0.0, self.strain, hi_open=True)
        else:
            if self.time is None:
                raise UserError(
                    f"--time is required for a {self.mode} run (duration, valid range (0, inf))"
                )
            if self.mode != "scene":  # a scene is run from its first step
                check_range("transient", self.transient, 0.0, self.time, hi_open=True)
        if self.target_error is not None:
            if self.mode != "shear":
                raise UserError("--target-error applies to sheared runs only (p_s and s_s)")
            check_range("min_strain", self.min_strain, 0.0, self.strain - self.transient)
        self.validate_steps()

    def validate_steps(self) -> None:
        """Checks of the step counts (again after a scene has set the shear rate)."""
        n = self.n_steps()
        if n < 1:
            raise UserError(
                f"dt = {self.dt:g} is longer than the run ({self.duration():g}); "
                "valid: dt < duration"
            )
        if self.mode != "scene" and self.transient_steps() >= n:
            raise UserError(
                f"transient = {self.transient:g} is {self.transient_steps()} steps of dt = "
                f"{self.dt:g}, which leaves no step to sample of the run's {n}; valid: a "
                "transient at least one step shorter than the run"
            )

    def duration(self) -> float:
        """Length of the run in time units."""
        if self.mode == "shear":
            return self.strain / self.shear_rate
        return float(self.time)

    def n_steps(self) -> int:
        return int(round(self.duration() / self.dt))

    def transient_steps(self) -> int:
        if self.mode == "scene":
            return 0
        if self.mode == "shear":
            return int(round(self.transient / (self.shear_rate * self.dt)))
        return int(round(self.transient / self.dt))

    def sample_stride(self) -> int:
        return max(1, int(round(self.sample_every / self.dt)))


def default_threads() -> int:
    """numba threads when ``--threads`` is not given: ``NUMBA_NUM_THREADS`` or 1 (a value that
    is not an integer is a user error, one line)."""
    import os

    env = os.environ.get("NUMBA_NUM_THREADS", "1")
    try:
        return int(env)
    except ValueError:
        raise UserError(f"NUMBA_NUM_THREADS = {env!r} must be an integer >= 1") from None


def _scene_number(path, name, v, lo=None, lo_open=False):
    """A finite number of the scene file (JSON allows NaN and Infinity; they are refused)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UserError(f"scene {name} = {v!r} must be a number (scene file {path!r})")
    v = float(v)
    if not math.isfinite(v) or (lo is not None and (v < lo or (lo_open and v == lo))):
        rng = f"{'(' if lo_open else '['}{lo:g}, inf)" if lo is not None else "(-inf, inf)"
        raise UserError(f"scene {name} = {v!r} is out of range; valid range is {rng}")
    return v


def load_scene(path: str, skin: float = 0.2) -> dict:
    """Read and check a ``--scene`` JSON file (SPEC 8).

    Every field is checked: ``box`` finite > 0, ``shear_rate`` finite >= 0 (default 0),
    ``grains.{x, y, vx, vy, d}`` arrays of equal length >= 2 of finite numbers, ``d > 0``, a
    box above ``2.1 (d_max + skin)``, no overlaps. Returns a dict with
    ``box`` (float), ``shear_rate`` (float) and arrays ``x, y, vx, vy, d`` (N,); positions
    are wrapped into the box.
    """
    import numpy as np

    from granular.lees_edwards import separation  # numba: not at import (fast --help)

    p = Path(path)
    if not p.exists():
        raise UserError(f"scene file {path!r} does not exist")
    if not p.is_file():
        raise UserError(f"scene file {path!r} is not a regular file (a directory?)")
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise UserError(
            f"scene file {path!r} is not valid JSON ({exc.msg} at line {exc.lineno})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"scene file {path!r} cannot be read ({type(exc).__name__})") from None
    if not isinstance(raw, dict):
        raise UserError(f"scene file {path!r} must hold a JSON object with keys box, grains")
    for key in ("box", "grains"):
        if key not in raw:
            raise UserError(f"scene file {path!r} is missing the field {key!r}")
    unknown = sorted(set(raw) - {"box", "grains", "shear_rate"})
    if unknown:
        raise UserError(
            f"scene file {path!r} has unknown fields {unknown}; valid: box, grains, shear_rate"
        )
    L = _scene_number(path, "box", raw["box"], 0.0, lo_open=True)
    shear_rate = _scene_number(path, "shear_rate", raw.get("shear_rate", 0.0), 0.0)
    g = raw["grains"]
    if not isinstance(g, dict):
        raise UserError("scene grains must be an object with arrays x, y, vx, vy, d")
    arrays = {}
    for key in ("x", "y", "vx", "vy", "d"):
        if key not in g:
            raise UserError(f"scene file {path!r} is missing the field grains.{key}")
        v = g[key]
        if not isinstance(v, list) or not all(
            isinstance(a, (int, float)) and not isinstance(a, bool) for a in v
        ):
            raise UserError(f"scene grains.{key} must be an array of numbers")
        arrays[key] = np.asarray(v, dtype=float).reshape(-1)
    n = arrays["x"].size
    for key, a in arrays.items():
        if a.size != n:
            raise UserError(f"scene grains.{key} has {a.size} entries; grains.x has {n}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise UserError(
                f"scene grains.{key}[{bad[0]}] = {float(a[bad[0]])!r} is out of range; valid range "
                "is (-inf, inf) (finite numbers)"
            )
    if n < 2:
        raise UserError(f"scene has {n} grains; valid range is >= 2")
    if np.any(arrays["d"] <= 0):
        raise UserError(
            f"scene grains.d = {arrays['d'].min()!r} is out of range; valid range is (0, inf)"
        )
    # the Verlet cutoff d_max + skin must stay below L/2 (minimum image), with a margin
    box_min = 2.0 * (arrays["d"].max() + skin) * 1.05
    if box_min >= L:
        raise UserError(
            f"scene box = {L:g} is too small for disks of diameter {arrays['d'].max():g}; "
            f"valid: box > 2.1 (d_max + skin) = {box_min:g}"
        )
    x = arrays["x"] - L * np.floor(arrays["x"] / L)
    y = arrays["y"] - L * np.floor(arrays["y"] / L)
    x[x >= L] -= L  # floor can give x == L for x = -tiny
    y[y >= L] -= L
    # overlap check with the periodic (offset zero) minimum image, in row blocks so memory
    # stays O(block * N)
    d = arrays["d"]
    block = max(1, 2**22 // n)
    for a0 in range(0, n, block):
        a1 = min(n, a0 + block)
        dx, dy, _ = separation(x[a0:a1, None], y[a0:a1, None], x[None, :], y[None, :], L, 0.0)
        gap = np.hypot(dx, dy) - 0.5 * (d[None, :] + d[a0:a1, None])
        rows, cols = np.nonzero((gap < 0) & (np.arange(n)[None, :] > np.arange(a0, a1)[:, None]))
        if rows.size:
            a, b = a0 + rows[0], cols[0]
            raise UserError(
                f"scene disks {a} and {b} overlap by {-gap[rows[0], b]:.3g}; valid: all gaps >= 0"
            )
    return {
        "box": L,
        "shear_rate": shear_rate,
        **{k: arrays[k] for k in arrays if k not in ("x", "y")},
        "x": x,
        "y": y,
    }
