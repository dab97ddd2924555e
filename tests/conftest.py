"""Shared fixtures: the scenes tests use, and a private cache so tests never touch ~/.cache/ipp."""

import os
import tempfile

import pytest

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
