"""Shared fixtures. Numba kernels are compiled (or loaded from cache) once per session."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def warm_numba():
    """Compile the engine once: a 2-disk collision exercises every kernel of a step."""
    from granular.sim.engine import Engine

    eng = Engine([1.0, 2.5], [1.0, 1.0], [1.0, -1.0], [0.0, 0.0], [1.0, 1.0], 6.0, 0.0, 1e-2, 0.5)
    eng.run(2, sample_first=True)
    return True


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
