"""Run parameters of ``granular simulate``, their defaults and valid ranges (SPEC 8).

Every check raises :class:`granular.errors.UserError` naming the value and its valid range,
before anything is written.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from granular.contracts import NU_MAX
from granular.errors import UserError, check_range

# Largest peculiar displacement per step, relative to d, before a run is flagged (issue 6).
MAX_STEP_DISPLACEMENT = 0.05


@dataclass
class RunParams:
    """Parameters of one run. Units: d (mean diameter), 1/gamma_dot or d/sqrt(T0)."""

    e: float | None = None
    nu: float | None = None
    dt: float | None = None
    n_grains: int = 1000
    shear_rate: float = 1.0
    strain: float = 40.0
    transient: float = 10.0
    time: float | None = None
    T0: float = 1.0
    seed: int = 0
    tol: float = 1e-4
    max_iter: int = 5000
    sample_every: float = 0.05
    polydispersity: float = 0.2
    scene: str | None = None
    threads: int = 1
    skin: float = 0.2
    omega: float = 1.5
    checkpoint_every: float = 5.0
    target_error: float | None = None
    min_strain: float = 5.0

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def mode(self) -> str:
        if self.scene is not None:
            return "scene"
        if self.shear_rate == 0.0:
            return "equilibrium" if self.e == 1.0 else "cooling"
        return "shear"

    def validate(self) -> None:
        """Check every value; raise UserError on the first bad one."""
        if self.e is None:
            raise UserError("--e is required (restitution coefficient, valid range [0, 1])")
        check_range("e", self.e, 0.0, 1.0)
        if self.dt is None:
            raise UserError("--dt is required (time step, valid range (0, inf))")
        check_range("dt", self.dt, 0.0, None, lo_open=True)
        check_range("shear_rate", self.shear_rate, 0.0, None)
        if self.scene is None:
            if self.nu is None:
                raise UserError(f"--nu is required (packing fraction, valid range (0, {NU_MAX}])")
            check_range("nu", self.nu, 0.0, NU_MAX, lo_open=True)
            if int(self.n_grains) != self.n_grains:
                raise UserError(f"n_grains = {self.n_grains!r} must be an integer >= 2")
            check_range("n_grains", self.n_grains, 2, None)
        if self.shear_rate > 0.0 and self.e == 1.0:
            raise UserError(
                "e = 1 with shear_rate > 0 has no steady state (elastic grains heat up "
                "without bound); valid: e in [0, 1) when sheared, or --shear-rate 0"
            )
        if self.mode == "shear":
            check_range("strain", self.strain, 0.0, None, lo_open=True)
            check_range("transient", self.transient, 0.0, self.strain, hi_open=True)
        else:
            if self.time is None:
                raise UserError(
                    f"--time is required for a {self.mode} run (duration, valid range (0, inf))"
                )
            check_range("time", self.time, 0.0, None, lo_open=True)
            if self.mode != "scene":  # a scene is run from its first step
                check_range("transient", self.transient, 0.0, self.time, hi_open=True)
        check_range("T0", self.T0, 0.0, None, lo_open=True)
        check_range("tol", self.tol, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("max_iter", self.max_iter, 1, None)
        check_range("sample_every", self.sample_every, 0.0, None, lo_open=True)
        check_range("polydispersity", self.polydispersity, 0.0, 0.5, hi_open=True)
        check_range("threads", self.threads, 1, None)
        check_range("skin", self.skin, 0.0, 1.0, lo_open=True)
        check_range("omega", self.omega, 0.0, 2.0, lo_open=True, hi_open=True)
        check_range("checkpoint_every", self.checkpoint_every, 0.0, None, lo_open=True)
        if self.target_error is not None:
            if self.mode != "shear":
                raise UserError("--target-error applies to sheared runs only (p_s and s_s)")
            check_range("target_error", self.target_error, 0.0, 1.0, lo_open=True, hi_open=True)
            check_range("min_strain", self.min_strain, 0.0, self.strain - self.transient)
        if self.n_steps() < 1:
            raise UserError(
                f"dt = {self.dt:g} is longer than the run ({self.duration():g}); "
                "valid: dt < duration"
            )
        if self.seed < 0:
            raise UserError(f"seed = {self.seed!r} is out of range; valid range is [0, 2^63)")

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


def load_scene(path: str) -> dict:
    """Read and check a ``--scene`` JSON file (SPEC 8).

    Returns dict with ``box`` (float), ``shear_rate`` (float) and arrays ``x, y, vx, vy, d``.
    Positions are wrapped into the box; overlapping disks are an error.
    """
    p = Path(path)
    if not p.exists():
        raise UserError(f"scene file {path!r} does not exist")
    try:
        raw = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(
            f"scene file {path!r} is not valid JSON ({exc.msg} at line {exc.lineno})"
        ) from None
    if not isinstance(raw, dict):
        raise UserError(f"scene file {path!r} must hold a JSON object with keys box, grains")
    for key in ("box", "grains"):
        if key not in raw:
            raise UserError(f"scene file {path!r} is missing the field {key!r}")
    box = raw["box"]
    if not isinstance(box, (int, float)) or not box > 0:
        raise UserError(f"scene box = {box!r} is out of range; valid range is (0, inf)")
    g = raw["grains"]
    if not isinstance(g, dict):
        raise UserError("scene grains must be an object with arrays x, y, vx, vy, d")
    arrays = {}
    for key in ("x", "y", "vx", "vy", "d"):
        if key not in g:
            raise UserError(f"scene file {path!r} is missing the field grains.{key}")
        try:
            arrays[key] = np.asarray(g[key], dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise UserError(f"scene grains.{key} must be an array of numbers") from None
    n = arrays["x"].size
    for key, a in arrays.items():
        if a.size != n:
            raise UserError(f"scene grains.{key} has {a.size} entries; grains.x has {n}")
        if not np.all(np.isfinite(a)):
            raise UserError(f"scene grains.{key} holds a non-finite value")
    if n < 2:
        raise UserError(f"scene has {n} grains; valid range is >= 2")
    if np.any(arrays["d"] <= 0):
        raise UserError(
            f"scene grains.d = {arrays['d'].min()!r} is out of range; valid range is (0, inf)"
        )
    shear_rate = float(raw.get("shear_rate", 0.0))
    L = float(box)
    if 2.0 * (arrays["d"].max() + 0.2) * 1.05 >= L:
        raise UserError(
            f"scene box = {L:g} is too small for disks of diameter {arrays['d'].max():g}"
        )
    x = arrays["x"] - L * np.floor(arrays["x"] / L)
    y = arrays["y"] - L * np.floor(arrays["y"] / L)
    # overlap check with the periodic (offset zero) minimum image
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    dx -= L * np.round(dx / L)
    dy -= L * np.round(dy / L)
    dist = np.hypot(dx, dy)
    gap = dist - 0.5 * (arrays["d"][None, :] + arrays["d"][:, None])
    iu = np.triu_indices(n, 1)
    bad = np.nonzero(gap[iu] < 0)[0]
    if bad.size:
        a, b = iu[0][bad[0]], iu[1][bad[0]]
        raise UserError(
            f"scene disks {a} and {b} overlap by {-gap[a, b]:.3g}; valid: all gaps >= 0"
        )
    return {
        "box": L,
        "shear_rate": shear_rate,
        **{k: arrays[k] for k in arrays if k not in ("x", "y")},
        "x": x,
        "y": y,
    }
