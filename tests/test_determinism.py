"""Determinism: the same inputs and seed give byte-identical Parquet/CSV/JSON outputs, across
runs in one process and across processes (with different hash seeds).

The one run-dependent field a report may have is ``created`` (a timestamp); every other
field must be identical and no other field may hold a timestamp. Training also writes wall
times: ``timing.json`` and ``summary.json``'s ``wall_seconds`` / ``control_steps_per_second``
(``RUN_DEPENDENT`` below, the trainer's documented exceptions). ``.rrd`` files are not
byte-stable (Rerun's chunk ids are made from the clock); their content is compared.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _helpers import dance_command, dance_env
from conftest import RAW, REPO
from test_crash import rrd_content

_TIMESTAMP = re.compile(r"\d{4}-\d\d-\d\d[T ]\d\d:\d\d")
#: summary.json fields that hold wall-clock measurements (documented in imitation/trainer.py)
RUN_DEPENDENT = {"summary.json": {"created", "wall_seconds", "control_steps_per_second"},
                 "timing.json": {"created", "wall_seconds"}}


def _dance(args: list[str], cwd: Path, hash_seed: int) -> None:
    out = subprocess.run(dance_command(*args), cwd=cwd, env=dance_env(hash_seed), capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_dance_subprocesses_run_this_checkout(tmp_path, monkeypatch):
    """`dance` subprocesses import the code under test, not whatever the venv has installed
    (a second clone once compared the installed package with itself)."""
    monkeypatch.delenv("PYTHONPATH", raising=False)  # only dance_env points at this checkout
    script = "import dance, mocap; print(dance.__file__); print(mocap.__file__)"
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=dance_env(), capture_output=True, text=True, check=True)
    files = [Path(line) for line in out.stdout.splitlines()]
    assert files == [REPO / "dance" / "__init__.py", REPO / "mocap" / "__init__.py"], files


def _strings(obj, path=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _strings(v, f"{path}.{k}" if path else k)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _strings(v, f"{path}[{i}]")
    elif isinstance(obj, str):
        yield path, obj


def assert_same_report(a: Path, b: Path, allowed: set[str] = frozenset({"created"})) -> None:
    """Two JSON reports equal except for ``allowed`` top-level keys; only ``created`` is a timestamp."""
    ja, jb = json.loads(a.read_text(encoding="utf-8")), json.loads(b.read_text(encoding="utf-8"))
    differ = {k for k in ja.keys() | jb.keys() if ja.get(k) != jb.get(k)}
    assert differ <= set(allowed), f"{a.name}: fields that differ between runs: {sorted(differ - set(allowed))}"
    stamped = [p for p, s in _strings(ja) if _TIMESTAMP.search(s) and p != "created"]
    assert not stamped, f"{a.name}: timestamps outside 'created': {stamped}"


def _compare_dirs(a: Path, b: Path) -> None:
    names = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())
    for name in names:
        pa, pb = a / name, b / name
        if name.endswith(".json"):
            assert_same_report(pa, pb, RUN_DEPENDENT.get(name, {"created"}) | {"created"})
        elif name.endswith(".rrd"):
            assert rrd_content(pa) == rrd_content(pb), name
        else:
            assert pa.read_bytes() == pb.read_bytes(), f"{name} differs between runs"


def _pipeline_in_process(work: Path) -> None:
    from mocap.angles import angles_stage
    from mocap.ingest import ingest

    result = ingest(work / "ymca.tsv", work / "out")
    angles_stage(result.markers_path, work / "out")


@pytest.fixture(scope="module")
def pipeline_runs(tmp_path_factory) -> list[Path]:
    """ingest + angles of data/raw/ymca.tsv: twice in this process, once as `dance` processes
    (another hash seed: this one's is random); all at the same paths (reports name their inputs),
    outputs copied away."""
    work = tmp_path_factory.mktemp("det")
    shutil.copy(RAW / "ymca.tsv", work / "ymca.tsv")
    runs = []
    for k, how in enumerate(("api", "api", "cli")):
        shutil.rmtree(work / "out", ignore_errors=True)
        if how == "api":
            _pipeline_in_process(work)
        else:
            _dance(["ingest", str(work / "ymca.tsv"), "--out", str(work / "out")], work, hash_seed=k)
            _dance(["angles", str(work / "out" / "ymca.markers.parquet")], work, hash_seed=k + 10)
        runs.append(shutil.copytree(work / "out", work / f"run{k}"))
    return runs


def test_ingest_and_angles_outputs_are_identical(pipeline_runs):
    """Run 0 against 1 (same process), 0 against 2 (API and CLI: two processes, two hash seeds);
    one test, so that parallel workers do not each make ``pipeline_runs``."""
    assert sorted(p.name for p in pipeline_runs[0].iterdir()) == [
        "ymca.angles.csv", "ymca.angles.json", "ymca.angles.rrd", "ymca.ingest.json", "ymca.ingest.rrd",
        "ymca.markers.parquet"]
    for a, b in ((0, 1), (0, 2)):
        _compare_dirs(pipeline_runs[a], pipeline_runs[b])


def test_train_outputs_are_identical_across_processes(tmp_path):
    """A `dance train` process (hash seed 100) against the API in this process (its own hash seed)."""
    from imitation.config import load_config
    from imitation.trainer import train

    args = ["train", "ks", "--epochs", "12", "--detail-every", "5", "--seed", "3", "--out", "run"]
    _dance(args, tmp_path, hash_seed=100)
    train(load_config("ks", epochs=12, seed=3, detail_every=5), tmp_path / "api", progress=False)
    dirs = [tmp_path / "run", tmp_path / "api"]
    expected = {"checkpoint.npz", "config.toml", "metrics.csv", "recording.rrd", "summary.json", "timing.json",
                "epochs/epoch_00000.parquet", "epochs/epoch_00005.parquet", "epochs/epoch_00010.parquet",
                "epochs/epoch_00011.parquet"}
    assert {p.relative_to(dirs[0]).as_posix() for p in dirs[0].rglob("*") if p.is_file()} == expected
    _compare_dirs(dirs[0], dirs[1])
