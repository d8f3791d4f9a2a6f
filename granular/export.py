"""Viewer-ready frames of one run: extended XYZ (ASE, OVITO) or GSD (HOOMD, OVITO, freud).

One frame per sampled step of ``grains.parquet`` (the last one the final state). Each grain
is written with its radius d/2, mass, id and lab-frame velocity; ``forces`` adds the scalar
grain force f_i = sum_j F_ij over the contacts with P > 0 of that step (the field of the
``corr`` network estimator, docs/observables.md) and, in GSD, the contacts as bonds with
their force F = P/dt.

The sheared box as a periodic cell
----------------------------------
Lees-Edwards boundaries (docs/observables.md, "Box") make the images of a grain
r + m (L, 0) + n (delta, L) for integers m, n, with delta(t) = gamma_dot L t (mod L): that is
an ordinary periodic lattice with cell vectors a = (L, 0) and b = (delta, L), i.e. a
triclinic cell of tilt factor xy = delta / L. Every program that understands a tilted cell
then draws the right neighbours across the top and bottom edges, including the contacts of
image -1/+1 (``contacts.image``).

A lattice does not fix its cell: b and b - a span the same images. The tilt is written in
[-1/2, 1/2) (delta - L round(delta / L)), the least skewed choice and LAMMPS' range for xy;
the cell therefore flips from tilt +1/2 to -1/2 whenever the offset passes L/2, i.e. at
strain gamma_dot t = k + 1/2 for every box size, with no change in the images. Unsheared
runs have tilt 0. Positions are wrapped into that cell (fractional coordinates in [0, 1));
velocities stay lab-frame v (not v - u(y)), so a grain and its image
differ by (gamma_dot L) n in v_x, which a viewer does not use.

Coordinates: extxyz has the cell's corner at the origin, ``Lattice`` rows a, b, c with
c = (0, 0, 1) and ``pbc="T T F"``; GSD (HOOMD convention) centres the box on the origin,
``configuration/box = [L, L, 1, xy, 0, 0]``, ``dimensions = 2``. Units: d (mean diameter),
m (d^2 for unit diameter), time 1/gamma_dot (sheared) or d/sqrt(T0) (unsheared); forces in
m gamma_dot^2 d (or m T0 / d).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from granular.atomic import replacing
from granular.errors import UserError
from granular.lees_edwards import offset_array

FORMATS = ("extxyz", "gsd")


def tilt(delta: float, L: float) -> float:
    """Tilt factor xy in [-1/2, 1/2) of the cell (L, 0), (delta', L) equivalent to offset
    ``delta`` (delta' = delta - L round(delta/L), the same lattice)."""
    f = float(delta) / float(L)
    f -= np.floor(f + 0.5)
    return float(f)


def wrap_into_cell(x, y, L: float, xy: float):
    """Positions (N,) each brought into the cell a = (L, 0), b = (xy L, L) with fractional
    coordinates in [0, 1). Input y may lie anywhere (a periodic image is taken along b)."""
    fy = np.floor(y / L)
    y = y - fy * L
    x = x - fy * xy * L
    fx = np.floor((x - xy * y) / L)
    return x - fx * L, y


def _run_info(run_dir: Path) -> dict:
    rj = run_dir / "run.json"
    if not rj.exists():
        raise UserError(f"{str(run_dir)!r} holds no run.json (not a finished granular run)")
    run = json.loads(rj.read_text())
    p = run["params"]
    return {"L": float(run["box"]), "dt": float(p["dt"]), "shear_rate": float(p["shear_rate"])}


def frames(run_dir, forces: bool = False):
    """Yield one dict per sampled step of ``run_dir``: step, t, strain, le_offset (delta),
    xy (tilt), L, and arrays (N,) id, x, y (wrapped into the cell), vx, vy, radius, mass,
    plus with ``forces`` force_sum (N,), contacts_i, contacts_j (K,) and contacts_force (K,).
    """
    from granular.tables import open_table  # pyarrow: only when a command reads tables

    run_dir = Path(run_dir)
    info = _run_info(run_dir)
    L, dt, gd = info["L"], info["dt"], info["shear_rate"]
    g = open_table(run_dir / "grains.parquet", "grains").read().to_pandas()
    c = None
    if forces:
        c = open_table(run_dir / "contacts.parquet", "contacts").read(
            columns=["step", "i", "j", "force"]
        )
        c = c.to_pandas()
        c["i"] = c["i"].astype(np.int64)
        c["j"] = c["j"].astype(np.int64)
        c = dict(tuple(c.groupby("step")))
    for step, fr in g.groupby("step", sort=True):
        fr = fr.sort_values("i")
        t = int(step) * dt
        delta = float(offset_array(t, gd, L))  # as the engine computes it
        xy = tilt(delta, L)
        x, y = wrap_into_cell(fr["x"].to_numpy(), fr["y"].to_numpy(), L, xy)
        out = {
            "step": int(step), "t": t, "strain": gd * t, "le_offset": delta, "xy": xy,
            "L": L, "id": fr["i"].to_numpy().astype(np.int64), "x": x, "y": y,
            "vx": fr["vx"].to_numpy(), "vy": fr["vy"].to_numpy(),
            "radius": 0.5 * fr["d"].to_numpy(), "mass": fr["m"].to_numpy(),
        }  # fmt: skip
        if forces:
            n = x.shape[0]
            cs = c.get(step)
            ci = np.empty(0, np.int64) if cs is None else cs["i"].to_numpy()
            cj = np.empty(0, np.int64) if cs is None else cs["j"].to_numpy()
            cf = np.empty(0) if cs is None else cs["force"].to_numpy()
            pos = np.full(int(out["id"].max()) + 1, -1, dtype=np.int64)
            pos[out["id"]] = np.arange(n)  # grain id -> row of this frame
            fsum = np.zeros(n)
            np.add.at(fsum, pos[ci], cf)
            np.add.at(fsum, pos[cj], cf)
            out.update(force_sum=fsum, contacts_i=pos[ci], contacts_j=pos[cj], contacts_force=cf)
        yield out


def write_extxyz(run_dir, out_path, forces: bool = False) -> int:
    """Write every frame to one extended-XYZ file; returns the frame count."""
    nfr = 0
    with replacing(out_path) as tmp, open(tmp, "w") as fh:
        for fr in frames(run_dir, forces):
            n = fr["x"].shape[0]
            L, xy = fr["L"], fr["xy"]
            props = "species:S:1:pos:R:3:velo:R:3:radius:R:1:masses:R:1:id:I:1"
            cols = [fr["x"], fr["y"], np.zeros(n), fr["vx"], fr["vy"], np.zeros(n),
                    fr["radius"], fr["mass"]]  # fmt: skip
            if forces:
                props += ":force_sum:R:1"
            fh.write(f"{n}\n")
            fh.write(
                f'Lattice="{L!r} 0.0 0.0 {xy * L!r} {L!r} 0.0 0.0 0.0 1.0" '
                f'Properties={props} pbc="T T F" step={fr["step"]} time={fr["t"]!r} '
                f"strain={fr['strain']!r} le_offset={fr['le_offset']!r}\n"
            )
            body = np.column_stack(cols)
            for k in range(n):
                row = " ".join(repr(float(v)) for v in body[k])
                extra = f" {float(fr['force_sum'][k])!r}" if forces else ""
                fh.write(f"X {row} {int(fr['id'][k])}{extra}\n")
            nfr += 1
    return nfr


def write_gsd(run_dir, out_path, forces: bool = False) -> int:
    """Write every frame to a GSD trajectory (HOOMD schema); returns the frame count."""
    try:
        import gsd.hoomd
    except ImportError:
        raise UserError(
            "--format gsd needs the gsd package (pip install 'granular[viz]' or pip install gsd)"
        ) from None
    nfr = 0
    with replacing(out_path) as tmp, gsd.hoomd.open(str(tmp), "w") as traj:
        for fr in frames(run_dir, forces):
            n = fr["x"].shape[0]
            L, xy = fr["L"], fr["xy"]
            f = gsd.hoomd.Frame()
            f.configuration.step = fr["step"]
            f.configuration.dimensions = 2
            f.configuration.box = [L, L, 1.0, xy, 0.0, 0.0]
            # HOOMD boxes are centred on the origin: r_hoomd = r - (a + b) / 2
            pos = np.zeros((n, 3), dtype=np.float32)
            pos[:, 0] = fr["x"] - 0.5 * (L + xy * L)
            pos[:, 1] = fr["y"] - 0.5 * L
            vel = np.zeros((n, 3), dtype=np.float32)
            vel[:, 0], vel[:, 1] = fr["vx"], fr["vy"]
            f.particles.N = n
            f.particles.types = ["disk"]
            f.particles.typeid = np.zeros(n, dtype=np.uint32)
            f.particles.position = pos
            f.particles.velocity = vel
            f.particles.diameter = (2.0 * fr["radius"]).astype(np.float32)
            f.particles.mass = fr["mass"].astype(np.float32)
            f.log = {
                "particles/id": fr["id"],
                "granular/time": np.array([fr["t"]]),
                "granular/strain": np.array([fr["strain"]]),
                "granular/le_offset": np.array([fr["le_offset"]]),
            }
            if forces:
                k = fr["contacts_i"].shape[0]
                f.bonds.N = k
                f.bonds.types = ["contact"]
                f.bonds.typeid = np.zeros(k, dtype=np.uint32)
                f.bonds.group = np.column_stack([fr["contacts_i"], fr["contacts_j"]]).astype(
                    np.uint32
                )
                f.log["particles/force_sum"] = fr["force_sum"]
                f.log["bonds/force"] = fr["contacts_force"]
            traj.append(f)
            nfr += 1
    return nfr


def export(run_dir, fmt: str, out_path=None, forces: bool = False) -> tuple[Path, int]:
    """Export ``run_dir`` as ``fmt`` (one of :data:`FORMATS`) to ``out_path`` (default
    ``run_dir/frames.<fmt>``). Returns ``(path, frame count)``."""
    if fmt not in FORMATS:
        raise UserError(f"format = {fmt!r} is not one of {', '.join(FORMATS)}")
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"run directory {str(run_dir)!r} does not exist")
    out = Path(out_path) if out_path else run_dir / f"frames.{fmt}"
    if not out.parent.is_dir():
        raise UserError(f"the directory of --out {str(out)!r} does not exist")
    writer = write_extxyz if fmt == "extxyz" else write_gsd
    return out, writer(run_dir, out, forces)


__all__ = ["export", "frames", "tilt", "wrap_into_cell", "FORMATS"]
