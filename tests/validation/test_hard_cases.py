"""Hard cases of issue 6 (slow): stable, bounded, and honest about convergence.

The case list lives in ``benchmarks/hard_cases.py``, which prints the README's table."""

from __future__ import annotations

import pytest

from benchmarks.hard_cases import CASES, run_case

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("name", [c for c in CASES if "threads" not in c])
def test_hard_case_is_stable(name, tmp_path):
    r = run_case(name, tmp_path)
    assert r["finite"]
    assert r["max_overlap"] < 1e-3
    assert r["T_max_over_mean"] < 10.0  # no blow-up of the fluctuations
    assert r["profile_drift"] < 0.2  # the mean velocity profile stays the imposed one


def test_one_and_two_threads_agree(tmp_path):
    """The engine's kernels are serial, so 1 and 2 threads give the same run bit for bit."""
    a = run_case("e0.5_nu0.7_threads1", tmp_path / "a")
    b = run_case("e0.5_nu0.7_threads2", tmp_path / "b")
    for key in ("p_s", "s_s", "T_mean", "max_overlap", "unconverged_steps"):
        assert a[key] == b[key], key
