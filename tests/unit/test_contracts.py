"""The contracts of granular.contracts hold where they are produced and where they are read.

reduce writes exactly the keys collect makes columns (issue 14: reduce never wrote ``n_err``,
which collect expected, and collect treated the ``iterations_mean_err`` reduce writes as an
unlisted extra); the series block the engine fills maps one-to-one onto the series schema;
the copies that cannot import the module (the workflow's JSON schema) agree with it; every
key and column has a unit.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest
import reduce_fixtures as rf
import yaml

from granular import contracts as C
from granular.commands import reduce as reduce_cmd
from granular.sim import engine
from granular.sim.run import _series_columns
from granular.study import collect
from granular.tables import SCHEMAS, SERIES

ROOT = Path(__file__).resolve().parents[2]


def _reduce(directory, *extra):
    p = argparse.ArgumentParser()
    reduce_cmd.add_arguments(p)
    assert reduce_cmd.main(p.parse_args([str(directory), *extra])) == 0
    return json.loads((Path(directory) / "observables.json").read_text())


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    """observables.json of a synthetic equilibrium run and of a sheared cell reduced with it."""
    base = tmp_path_factory.mktemp("contracts")
    rf.write_cell(base / "eq", mode="equilibrium", n_steps=120, n_collisions=2)
    rf.write_cell(base / "cells" / "shear", n_steps=120, transient=20)
    eq = _reduce(base / "eq")
    shear = _reduce(base / "cells" / "shear", "--equilibrium", str(base / "eq"))
    return base, shear, eq


def _contract_part(obs: dict, keys) -> set[str]:
    """The keys of ``obs`` that are contract keys or their ``_err`` partners."""
    ks = set(keys)
    return {k for k in obs if k in ks or (k.endswith("_err") and k[: -len("_err")] in ks)}


@pytest.mark.parametrize("mode", ["shear", "equilibrium"])
def test_reduce_writes_exactly_the_columns_collect_expects(reduced, mode):
    base, shear, eq = reduced
    obs, keys, columns = (
        (shear, C.SHEAR_KEYS, C.OBSERVABLE_COLUMNS)
        if mode == "shear"
        else (eq, C.EQUILIBRIUM_KEYS, C.EQUILIBRIUM_COLUMNS)
    )
    assert _contract_part(obs, keys) == set(columns)
    # and in the contract's order, at the head of the file
    assert list(obs)[: len(columns)] == columns


@pytest.mark.parametrize("mode", ["shear", "equilibrium"])
def test_collect_carries_every_reduced_key_into_its_column(reduced, mode):
    base, shear, eq = reduced
    if mode == "shear":
        df, obs, columns = collect.observables_table([base / "cells"]), shear, C.OBSERVABLE_COLUMNS
    else:
        df, obs, columns = collect.equilibrium_table([base / "eq"]), eq, C.EQUILIBRIUM_COLUMNS
    assert len(df) == 1
    assert list(df.columns[: len(columns)]) == columns
    extras = list(df.columns[len(columns) :])
    assert extras[-1] == "path"
    # no extra column duplicates or completes a contract key
    assert not _contract_part(dict.fromkeys(extras), columns)
    row = df.iloc[0]
    for c in columns:
        want = math.nan if obs[c] is None else float(obs[c])
        got = float(row[c])
        assert (math.isnan(want) and math.isnan(got)) or got == want, c


def test_spec8_key_lists():
    # SPEC 8's prose lists 44 sheared and 9 equilibrium keys
    assert len(C.SHEAR_KEYS) == 44 and len(set(C.SHEAR_KEYS)) == 44
    assert len(C.EQUILIBRIUM_KEYS) == 9
    assert C.SHEAR_EXACT <= set(C.SHEAR_KEYS)
    assert C.EQUILIBRIUM_EXACT <= set(C.EQUILIBRIUM_KEYS)
    assert "n" in C.SHEAR_EXACT and "iterations_mean" not in C.SHEAR_EXACT


def test_series_block_maps_onto_the_series_schema():
    n = 3
    # every float column holds its own index, every integer column its index + 100
    ser_f = np.tile(np.arange(C.N_SF, dtype=float), (n, 1))
    ser_i = np.tile(np.arange(C.N_SI, dtype=np.int64) + 100, (n, 1))
    cols = _series_columns(7, ser_f, ser_i, shear_rate=1.0)
    assert list(cols) == SERIES.names
    for kind, first in zip(C.STRESS_KINDS, C.SF_STRESS, strict=True):
        for c, comp in enumerate(C.STRESS_COMPONENTS):
            assert np.all(cols[f"sigma_{kind}_{comp}"] == first + c)
    assert np.all(cols["t"] == C.SF_T) and np.all(cols["T"] == C.SF_TEMP)
    assert np.all(cols["residual"] == C.SF_RES) and np.all(cols["max_overlap"] == C.SF_OVL)
    assert np.all(cols["dissipated"] == C.SF_DISS)
    assert np.all(cols["iterations"] == 100 + C.SI_ITER)
    # no two float columns of the table read the same block column
    used = [
        int(cols[k][0])
        for k in SERIES.names
        if k not in ("step", "strain", "converged", "near_capped")
    ]
    used = [u for u in used if u < 100]
    assert len(used) == len(set(used)) == C.N_SF
    assert list(cols["step"]) == [7, 8, 9]


def test_engine_reads_the_contract_layout():
    for name in ("SF_T", "SF_TEMP", "SF_S", "SF_BC", "SF_KIN", "SF_RES", "SF_OVL", "SF_DISS"):
        assert getattr(engine, name) == getattr(C, name), name
    assert engine.N_SF == C.N_SF and engine.N_SI == C.N_SI


def test_workflow_schema_nu_limit_is_nu_max():
    schema = yaml.safe_load((ROOT / "workflow/schemas/config.schema.yaml").read_text())
    assert schema["definitions"]["packing"]["maximum"] == C.NU_MAX


def test_every_key_and_column_has_a_unit(reduced):
    _, shear, eq = reduced
    missing = sorted((set(shear) | set(eq)) - set(C.UNITS))
    assert not missing, missing
    for table, schema in SCHEMAS.items():
        assert list(C.TABLE_UNITS[table]) == schema.names, table


def test_figure_names_reach_the_cli():
    from granular.commands import plot

    p = argparse.ArgumentParser()
    plot.add_arguments(p)
    action = next(a for a in p._actions if a.dest == "name")
    # the study's figures (SPEC 7) and those of the xi study (issue 11), nothing else
    assert tuple(action.choices) == C.FIGURES + C.XI_FIGURES
