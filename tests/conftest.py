"""Shared test fixtures: paths to the repository, its data and the shared real captures."""

from __future__ import annotations

import os
from collections import Counter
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
    use it as it is (``RaySession`` takes a running instance). Shut down after the module (a search
    run without it starts and stops a Ray of its own, seconds each). Yields the gcs address for
    ``--address``."""
    import ray

    path = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(REPO) + (os.pathsep + path if path else "")
    context = ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                       logging_level="WARNING")
    yield context.address_info["gcs_address"]
    ray.shutdown()


# Test modules that never call the training kernels (numba, ``cache=True``): parsing, cleaning,
# angles, structure. On a fresh clone those kernels compile in ≈ 25 s, in every worker that
# trains before the disk cache has them.
COMPILE_FREE = {"test_angles", "test_c3d", "test_cleaning", "test_compat_c3d", "test_compat_mujoco",
                "test_export", "test_formats", "test_fuzz", "test_fuzz_trc", "test_gapfill",
                "test_ingest", "test_metrics", "test_scale", "test_specs", "test_structure",
                "test_synth", "test_typed_toml"}
#: tests of those modules that do compile kernels (the docstrings' examples call some)
COMPILING = {"test_structure::test_docstring_examples_run"}


def pytest_collection_modifyitems(session, config, items):
    """The training tests first, then the compile-free ones, the modules with most tests first.

    xdist's worksteal hands the first half of this list to one worker and the second half to
    the other; with more compile-free tests than training ones the second half is all
    compile-free, so that worker parses files while the first compiles the kernels, and finds
    them on disk when it takes training tests over (from the end of the other's queue). On a
    fresh clone this saves one of the two compilations; a module not listed above counts as
    training, which costs nothing but this saving. The order is the same in every worker.
    """
    def module(item) -> str:
        return Path(str(item.fspath)).stem

    counts = Counter(module(item) for item in items)  # in the order of first appearance
    first = {name: k for k, name in enumerate(counts)}

    def key(item) -> tuple:
        name = module(item)
        if name not in COMPILE_FREE or f"{name}::{getattr(item, 'originalname', item.name)}" in COMPILING:
            return (0, first[name])
        return (1, -counts[name], name)

    items.sort(key=key)  # stable: the tests of one module keep their order
