"""Shared fixtures: the scenes tests use, and a private cache so tests never touch ~/.cache/ipp."""

import os
import tempfile

import pytest
from threadpoolctl import threadpool_limits

# Set before any ipp import reads it; one folder per test session.
os.environ.setdefault("IPP_CACHE_DIR", tempfile.mkdtemp(prefix="ipp-test-cache-"))

from ipp.scenes import cylinder_tank  # noqa: E402


@pytest.fixture(scope="session")
def tank():
    """The paper's tank (≈2190 facets)."""
    return cylinder_tank()


@pytest.fixture(scope="session")
def small_tank():
    """A coarse tank (≈400 facets) for tests whose reference is slow."""
    return cylinder_tank(facets=400)


@pytest.fixture(scope="module")
def one_blas_thread():
    """One BLAS thread for a module (``pytestmark = pytest.mark.usefixtures("one_blas_thread")``), as in a
    sweep's jobs: on two xdist workers and 2 cores, threaded LAPACK on small matrices mostly synchronises (10×
    on the learning tests). Per module, not per session: a session-wide limit made the suite slower (549 vs 450 s)."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def tank_world(small_tank):
    """The coarse tank's world (its default shell library); per module, as each test module built its own."""
    from ipp.planners import World

    return World.build(small_tank)


@pytest.fixture(scope="module")
def lattice_world(small_tank):
    """The coarse tank with the authors' 48-pose ring lattice as the library (``library=lattice``)."""
    from ipp.planners import World

    return World.build(small_tank, library_kind="lattice")
