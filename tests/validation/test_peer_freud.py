"""Peer check of the reductions with freud (issue 15; the ``peer`` extra), skipped without it.

Two independent computations each:

* chi(nu) of an elastic equilibrium run of equal disks: the reduction's chi comes from the
  collision rate (omega = sqrt(2 pi T) chi n sigma, granular.observables.kinetic_theory);
  here g(r) is histogrammed by ``freud.density.RDF`` on the sampled frames of the same run
  and extrapolated to contact. For equal hard disks in equilibrium chi = g(sigma+) exactly
  (Enskog's collision rate is exact at equilibrium), so the two must agree within errors.
* the contact network of a sheared run: the cell's contacts (P > 0) as bonds in freud's
  triclinic box with tilt xy = delta/L (the Lees-Edwards lattice: the image above, y + L, is
  shifted by +delta = gamma_dot L t mod L in x, freud's lattice vector (xy L, L)); freud's
  minimum-image distances must equal the table's ``dist``, across the sheared boundary too,
  and ``freud.cluster.Cluster`` must give the clusters of granular.observables.network:
  the number of clusters of touching grains per step and the reduction's
  ``largest_cluster_fraction``.
"""

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

freud = pytest.importorskip("freud")

GR = [sys.executable, "-m", "granular"]


def _run(args):
    r = subprocess.run(GR + args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


def _frames(run_dir):
    """Yield (step, x, y, d) per sampled step of grains.parquet, rows in grain order."""
    g = pq.read_table(run_dir / "grains.parquet", columns=["step", "i", "x", "y", "d"]).to_pandas()
    for step, f in g.groupby("step"):
        f = f.sort_values("i")
        yield int(step), f["x"].to_numpy(), f["y"].to_numpy(), f["d"].to_numpy()


def _box(L, delta):
    return freud.box.Box(Lx=L, Ly=L, xy=delta / L, is2D=True)


def _points(box, x, y, L):
    """Positions in freud's centred cell (a rigid shift keeps the lattice and the distances)."""
    return box.wrap(np.column_stack([x - L / 2, y - L / 2, np.zeros_like(x)]))


@pytest.fixture(scope="module")
def equilibrium(tmp_path_factory):
    d = tmp_path_factory.mktemp("peer") / "eq"
    _run(["simulate", "--progress-every", "0", "--e", "1", "--nu", "0.5", "--dt", "0.005",
          "--n-grains", "400", "--polydispersity", "0", "--shear-rate", "0", "--time", "12",
          "--transient", "2", "--sample-every", "0.1", "--seed", "3", "--out", str(d)])  # fmt: skip
    _run(["reduce", str(d)])
    return d


def test_chi_from_collisions_equals_freud_rdf_at_contact(equilibrium):
    run = json.loads((equilibrium / "run.json").read_text())
    obs = json.loads((equilibrium / "observables.json").read_text())
    L, dt = float(run["box"]), float(run["params"]["dt"])
    # sigma = 1 for equal disks of the mean diameter. Frames are the states at step ends:
    # a pair closer than about its approach speed times dt collides within the next step, so
    # contact Dynamics leaves a depleted layer of that width at contact (g = 2.4 in [1, 1.01)
    # against 3.1 just beyond at dt = 0.005, T = 1); the fit starts beyond it,
    # at r = 1 + 2 sqrt(T) dt (sqrt(T): rms normal speed of a pair at temperature T)
    r_min, width, r_max = 1.0 + 2.0 * np.sqrt(obs["T"]) * dt, 0.01, 1.3
    frames = list(_frames(equilibrium))
    assert len(frames) >= 80 and all(np.ptp(d) == 0 for *_, d in frames)
    g_contact = []
    for block in np.array_split(np.arange(len(frames)), 5):  # 5 blocks: an error bar
        rdf = freud.density.RDF(bins=round((r_max - r_min) / width), r_max=r_max, r_min=r_min)
        for k in block:
            _, x, y, _ = frames[k]
            box = _box(L, 0.0)
            rdf.compute(system=(box, _points(box, x, y, L)), reset=False)
        r, g = rdf.bin_centers, rdf.rdf
        # g(r) of hard disks falls off smoothly beyond contact: quadratic fit, value at r = 1
        g_contact.append(np.polyval(np.polyfit(r - 1.0, g, 2), 0.0))
    g_contact = np.array(g_contact)
    g_mean, g_err = g_contact.mean(), g_contact.std(ddof=1) / np.sqrt(g_contact.size)
    chi, chi_err = obs["chi"], obs["chi_err"]
    # Henderson's equation of state, chi = (1 - 7 nu / 16) / (1 - nu)^2 = 3.125 at nu = 0.5,
    # is within a few per cent of hard-disk simulations here: both estimates must be near it
    assert abs(g_mean / 3.125 - 1) < 0.08 and abs(chi / 3.125 - 1) < 0.08, (g_mean, chi)
    print(f"g(sigma) = {g_mean:.4f} +- {g_err:.4f}, chi = {chi:.4f} +- {chi_err:.4f}")
    assert abs(g_mean - chi) < 3 * np.hypot(g_err, chi_err), (g_mean, g_err, chi, chi_err)


@pytest.fixture(scope="module")
def sheared(tmp_path_factory):
    d = tmp_path_factory.mktemp("peer") / "shear"
    _run(["simulate", "--progress-every", "0", "--e", "0.2", "--nu", "0.78", "--dt", "0.005",
          "--n-grains", "300", "--strain", "1.5", "--transient", "0.5", "--sample-every", "0.05",
          "--out", str(d)])  # fmt: skip
    _run(["reduce", str(d)])
    return d


def test_contact_distances_in_freuds_tilted_box(sheared):
    run = json.loads((sheared / "run.json").read_text())
    L, dt, gd = float(run["box"]), float(run["params"]["dt"]), float(run["params"]["shear_rate"])
    c = pq.read_table(sheared / "contacts.parquet", columns=["step", "i", "j", "dist", "image"])
    c = c.to_pandas()
    n_images = 0
    for step, x, y, _ in _frames(sheared):
        cc = c[c["step"] == step]
        delta = np.fmod(gd * L * step * dt, L)
        box = _box(L, delta)
        p = _points(box, x, y, L)
        r = np.linalg.norm(box.wrap(p[cc["j"].to_numpy()] - p[cc["i"].to_numpy()]), axis=1)
        np.testing.assert_allclose(r, cc["dist"].to_numpy(), atol=2e-5 * L)  # freud: float32
        n_images += int((cc["image"] != 0).sum())
        # the opposite tilt is a different lattice: it would fail for the boundary contacts
        if (cc["image"] != 0).any() and 0.05 < delta / L < 0.45:
            bad = _box(L, -delta)
            pb = _points(bad, x, y, L)
            rb = np.linalg.norm(bad.wrap(pb[cc["j"].to_numpy()] - pb[cc["i"].to_numpy()]), axis=1)
            assert np.max(np.abs(rb - cc["dist"].to_numpy())) > 0.1
    assert n_images > 20  # contacts across the sheared boundary were checked


def test_clusters_equal_freuds(sheared):
    from granular.observables import network

    run = json.loads((sheared / "run.json").read_text())
    obs = json.loads((sheared / "observables.json").read_text())
    N, L = int(run["n_grains"]), float(run["box"])
    dt, gd = float(run["params"]["dt"]), float(run["params"]["shear_rate"])
    c = pq.read_table(sheared / "contacts.parquet", columns=["step", "i", "j"]).to_pandas()
    largest, contacts, sizes_seen = 0, 0, set()
    for step, x, y, _ in _frames(sheared):
        cc = c[c["step"] == step]
        i, j = cc["i"].to_numpy(), cc["j"].to_numpy()
        box = _box(L, np.fmod(gd * L * step * dt, L))
        p = _points(box, x, y, L)
        a, b = np.concatenate([i, j]), np.concatenate([j, i])  # each bond both ways
        o = np.argsort(a, kind="stable")  # freud wants the query indices sorted
        nl = freud.locality.NeighborList.from_arrays(N, N, a[o], b[o], box.wrap(p[b[o]] - p[a[o]]))
        cl = freud.cluster.Cluster().compute((box, p), neighbors=nl)
        idx = cl.cluster_idx
        isolated = N - np.unique(np.concatenate([i, j])).size  # singletons to freud
        per_cluster = np.bincount(idx[i], minlength=cl.num_clusters)  # contacts per cluster
        mine = network.cluster_step_stats(np.array([0, i.size]), i, j, N, [step])[0]
        names = network.CLUSTER_STAT_NAMES
        assert mine[names.index("n_clusters")] == cl.num_clusters - isolated
        assert mine[names.index("largest")] == per_cluster.max()
        largest += per_cluster.max()
        contacts += i.size
        sizes_seen.add(int(per_cluster.max()))
    assert len(sizes_seen) > 3  # the check saw a variety of networks, not one
    assert obs["largest_cluster_fraction"] == pytest.approx(largest / contacts, rel=1e-12)
