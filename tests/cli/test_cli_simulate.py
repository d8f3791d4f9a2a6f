"""`granular simulate` on bad input: one line, non-zero exit, nothing written (issue 2, 6)."""

from __future__ import annotations

import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from granular.atomic import is_temporary
from granular.tables import SCHEMAS

BAD = [
    (["--e", "1.5", "--nu", "0.5", "--dt", "1e-3"], "e = 1.5"),
    (["--e=-0.1", "--nu", "0.5", "--dt", "1e-3"], "e = -0.1"),
    (["--e", "0.5", "--nu", "0", "--dt", "1e-3"], "nu = 0.0"),
    (["--e", "0.5", "--nu", "0.9", "--dt", "1e-3"], "nu = 0.9"),
    (["--e", "0.5", "--nu", "0.5", "--dt", "0"], "dt = 0.0"),
    (["--e", "0.5", "--nu", "0.5", "--dt=-1e-3"], "dt = -0.001"),
    (["--e", "0.5", "--nu", "0.5", "--dt", "1e-3", "--n-grains", "1"], "n_grains = 1"),
    (["--e", "1", "--nu", "0.5", "--dt", "1e-3"], "e = 1 with shear_rate > 0"),
    (["--e", "0.5", "--nu", "0.5", "--dt", "1e-3", "--tol", "0"], "tol = 0.0"),
    (["--e", "1", "--nu", "0.5", "--dt", "1e-3", "--shear-rate", "0"], "--time is required"),
]


def run_cli(args, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "granular", "simulate", *args, "--out", str(out)],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    return r, out


@pytest.mark.parametrize(("args", "needle"), BAD)
def test_bad_input_one_line_nothing_written(args, needle, tmp_path):
    r, out = run_cli(args, tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert any(w in lines[0] for w in ("range", "required", "valid"))
    assert "Traceback" not in r.stderr
    assert not out.exists()


def _scene(tmp_path, **over):
    sc = {"box": 10.0, "shear_rate": 0.0,
          "grains": {"x": [2.0, 5.0], "y": [2.0, 2.0], "vx": [1.0, 0.0], "vy": [0.0, 0.0],
                     "d": [1.0, 1.0]}}  # fmt: skip
    for k, v in over.items():
        if k in sc["grains"]:
            sc["grains"][k] = v
        else:
            sc[k] = v
    p = tmp_path / "scene.json"
    p.write_text(json.dumps(sc))
    return p


@pytest.mark.parametrize(
    ("over", "needle"),
    [
        ({"x": [2.0, 2.5]}, "overlap"),
        ({"vy": [0.0]}, "grains.vy has 1 entries"),
        ({"box": -1.0}, "box = -1.0"),
    ],
)
def test_bad_scene(over, needle, tmp_path):
    sp = _scene(tmp_path, **over)
    r, out = run_cli(["--scene", str(sp), "--e", "0.5", "--dt", "1e-3", "--time", "1"], tmp_path)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_scene_missing_field(tmp_path):
    p = tmp_path / "scene.json"
    p.write_text(json.dumps({"box": 10.0, "grains": {"x": [1.0, 3.0], "y": [1.0, 1.0]}}))
    r, out = run_cli(["--scene", str(p), "--e", "0.5", "--dt", "1e-3", "--time", "1"], tmp_path)
    assert r.returncode == 2 and "grains.vx" in r.stderr
    assert not out.exists()


def test_outputs_follow_the_contract(tmp_path):
    """A small sheared cell writes run.json and three tables with the contract's columns and
    metadata (parameters, version, thread count)."""
    args = ["--e", "0.5", "--nu", "0.6", "--dt", "2e-3", "--n-grains", "100", "--strain", "1",
            "--transient", "0.5", "--sample-every", "0.1"]  # fmt: skip
    r, out = run_cli(args, tmp_path)
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["steps"] == 500 and run["transient_steps"] == 250 and run["mode"] == "shear"
    for name, schema in SCHEMAS.items():
        pf = pq.ParquetFile(out / f"{name}.parquet")
        assert pf.schema_arrow.names == schema.names
        meta = pf.schema_arrow.metadata
        params = json.loads(meta[b"granular.sim.params"])
        assert params["e"] == 0.5 and params["nu"] == 0.6
        assert meta[b"granular.threads"] == b"1" and b"granular.version" in meta
    s = pq.read_table(out / "series.parquet").to_pandas()
    assert len(s) == 500 and s.step.tolist() == list(range(500))
    c = pq.read_table(out / "contacts.parquet").to_pandas()
    g = pq.read_table(out / "grains.parquet").to_pandas()
    assert c.step.min() >= 250 and set(c.step) <= set(g.step)
    assert g.step.max() == 500  # the final state
    assert (c.impulse > 0).all() and not [f for f in out.rglob("*") if is_temporary(f)]
