"""Shared fixtures: the scenes tests use, and a private cache so tests never touch ~/.cache/ipp."""

import os
import tempfile

import pytest
from threadpoolctl import threadpool_limits

# Set before any ipp import reads it; one folder per test session.
os.environ.setdefault("IPP_CACHE_DIR", tempfile.mkdtemp(prefix="ipp-test-cache-"))

from ipp.scenes import cylinder_tank  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def one_blas_thread():
    """One BLAS thread per test process, as in a sweep's jobs: the suite runs on two pytest-xdist workers on
    2 cores, where threaded LAPACK on these small matrices spends most of its time synchronising (10× on the
    learning tests)."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="session")
def tank():
    """The paper's tank (≈2190 facets)."""
    return cylinder_tank()


@pytest.fixture(scope="session")
def small_tank():
    """A coarse tank (≈400 facets) for tests whose reference is slow."""
    return cylinder_tank(facets=400)
