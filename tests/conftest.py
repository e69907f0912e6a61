"""Shared test fixtures: paths to the repository, its data and the shared real captures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RAW = REPO / "data" / "raw"


def _shared_data() -> Path:
    env = os.environ.get("DANCE_SHARED_DATA")
    if env:
        return Path(env)
    for base in (REPO.parent, REPO.parent.parent):
        candidate = base / "shared" / "data"
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared" / "data"


SHARED_DATA = _shared_data()


@pytest.fixture
def shared_data() -> Path:
    """The real captures of ../shared/data; tests using it skip when it is absent."""
    if not (SHARED_DATA / "kinematics_tennis_serve.c3d").exists():
        pytest.skip(f"real captures not found at {SHARED_DATA} (set DANCE_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance with 2 CPUs for the tests of one module (its workers import this checkout):
    started once there, as a Ray start and its workers' imports take seconds; searches and comparisons
    use it as it is (``RaySession`` takes a running instance). Shut down after the module, so a test
    elsewhere that starts its own (``test_modes``' comparison) does. Yields the gcs address for
    ``--address``."""
    import ray

    path = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(REPO) + (os.pathsep + path if path else "")
    context = ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                       logging_level="WARNING")
    yield context.address_info["gcs_address"]
    ray.shutdown()
