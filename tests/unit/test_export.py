"""``granular export`` (issue 15): frames read back by ASE and gsd; the tilted cell is the
Lees-Edwards lattice, checked against the engine's own contact distances."""

import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

ase_io = pytest.importorskip("ase.io", reason="ase not installed (pip install 'granular[viz]')")
gsd_hoomd = pytest.importorskip("gsd.hoomd", reason="gsd not installed")

from granular.export import tilt  # noqa: E402

GR = [sys.executable, "-m", "granular"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "run"
    r = subprocess.run(
        GR + ["simulate", "--e", "0.5", "--nu", "0.75", "--dt", "0.01", "--n-grains", "80",
              "--strain", "1.3", "--transient", "0.2", "--sample-every", "0.1", "--out",
              str(out), "--progress-every", "0"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out


def _export(run_dir, fmt, out):
    r = subprocess.run(GR + ["export", str(run_dir), "--format", fmt, "--forces", "--out",
                             str(out)], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out


def _tables(run_dir):
    g = pq.read_table(run_dir / "grains.parquet").to_pandas()
    c = pq.read_table(run_dir / "contacts.parquet").to_pandas()
    return g, c


def _mic_dist(pos, i, j, cell):
    """Minimum-image distance in the lattice of ``cell`` (rows a, b) by brute force over the
    nine nearest images: independent of ASE, gsd and the engine."""
    d = pos[j] - pos[i]
    best = np.full(len(i), np.inf)
    for m in (-1, 0, 1):
        for n in (-1, 0, 1):
            best = np.minimum(best, np.hypot(*(d + m * cell[0] + n * cell[1]).T))
    return best


def test_tilt_is_folded_lattice_equivalent():
    L = 10.0
    for delta in (0.0, 2.0, 5.0, 7.5, 9.99):
        xy = tilt(delta, L)
        assert -0.5 <= xy < 0.5
        assert np.isclose((xy * L - delta) / L, round((xy * L - delta) / L))  # b' - b = k a


def test_extxyz_reads_back_with_ase(run_dir, tmp_path):
    out = _export(run_dir, "extxyz", tmp_path / "f.extxyz")
    frames = ase_io.read(out, index=":")
    g, c = _tables(run_dir)
    steps = sorted(g.step.unique())
    assert len(frames) == len(steps)
    n_checked = 0
    for at, step in zip(frames, steps, strict=True):
        fr = g[g.step == step].sort_values("i")
        assert at.info["step"] == step
        cell = np.asarray(at.cell[:])
        L = cell[0, 0]
        delta = np.fmod(at.info["strain"] * L, L)
        assert np.isclose(cell[1, 0] / L, tilt(delta, L)) and np.isclose(cell[1, 1], L)
        assert list(at.pbc) == [True, True, False]
        np.testing.assert_array_equal(at.arrays["id"], fr.i.to_numpy())
        np.testing.assert_allclose(at.arrays["radius"], fr.d.to_numpy() / 2)
        pos = at.positions[:, :2]
        # inside the cell, and the same grain as in the table up to a lattice vector
        frac = np.linalg.solve(cell[:2, :2].T, pos.T).T
        assert np.all((frac >= -1e-12) & (frac < 1 + 1e-12))
        shift = np.linalg.solve(cell[:2, :2].T, (pos - fr[["x", "y"]].to_numpy()).T).T
        np.testing.assert_allclose(shift, np.round(shift), atol=1e-9)
        # every contact (the engine's Lees-Edwards distance) is a minimum-image pair here
        cs = c[c.step == step]
        if len(cs):
            i, j = cs.i.to_numpy(), cs.j.to_numpy()
            np.testing.assert_allclose(_mic_dist(pos, i, j, cell[:2, :2]), cs.dist, rtol=1e-9)
            ase_d = np.array([at.get_distance(a, b, mic=True) for a, b in zip(i, j, strict=True)])
            np.testing.assert_allclose(ase_d, cs.dist, rtol=1e-9)
            n_checked += int((cs.image != 0).sum())
            f = np.zeros(len(pos))
            np.add.at(f, i, cs.force.to_numpy())
            np.add.at(f, j, cs.force.to_numpy())
            np.testing.assert_allclose(at.arrays["force_sum"], f)
    assert n_checked > 0  # contacts across the sheared boundary were among those checked


def test_gsd_reads_back(run_dir, tmp_path):
    out = _export(run_dir, "gsd", tmp_path / "f.gsd")
    g, c = _tables(run_dir)
    steps = sorted(g.step.unique())
    with gsd_hoomd.open(str(out)) as traj:
        assert len(traj) == len(steps)
        for fr, step in zip(traj, steps, strict=True):
            assert fr.configuration.step == step and fr.configuration.dimensions == 2
            Lx, Ly, _, xy = fr.configuration.box[:4]
            cell = np.array([[Lx, 0.0], [xy * Ly, Ly]])
            pos = fr.particles.position[:, :2].astype(float)
            tab = g[g.step == step].sort_values("i")
            np.testing.assert_allclose(fr.particles.diameter, tab.d, rtol=1e-6)
            cs = c[c.step == step]
            assert fr.bonds.N == len(cs)
            if len(cs):
                np.testing.assert_array_equal(fr.bonds.group, cs[["i", "j"]].to_numpy())
                # float32 positions: distances to ~1e-6 of L
                dist = _mic_dist(pos, cs.i.to_numpy(), cs.j.to_numpy(), cell)
                np.testing.assert_allclose(dist, cs.dist, atol=2e-5 * Lx)
                np.testing.assert_allclose(fr.log["bonds/force"], cs.force)


def test_bad_format_and_missing_run(tmp_path):
    r = subprocess.run(GR + ["export", str(tmp_path), "--format", "pdb"], capture_output=True,
                       text=True)  # fmt: skip
    assert r.returncode == 2 and "pdb" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(GR + ["export", str(tmp_path), "--format", "extxyz"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "run.json" in r.stderr and len(r.stderr.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
