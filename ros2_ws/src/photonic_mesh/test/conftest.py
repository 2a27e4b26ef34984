"""Fixtures of the pure-core tests: a seeded random generator, never the global one."""

import numpy as np
import pytest

SEED = 20240614


@pytest.fixture
def rng() -> np.random.Generator:
    """Return a freshly seeded ``np.random.Generator``: every test sees the same stream."""
    return np.random.default_rng(SEED)
