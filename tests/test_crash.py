"""Crash safety: real `dance ingest`, `dance angles` and `dance train` processes killed (SIGKILL)
at exact points of their output writing, not at lucky moments: ``DANCE_TEST_KILL_AT``, the
fault injection of ``dance.core.files``, makes a process kill itself at its N-th temp file or
just before its N-th rename of a finished temp file into place.

Each of ingest and angles is killed over the earlier good outputs of the same names at a
spread of points (``KILL_POINTS``): while its temp files are written, between the renames of
its data files, and once every data file is in place, just before its report is renamed (the
commit). After every kill:

* the kill landed where it was aimed: before the commit every output is the earlier one; in
  the commit the report is gone and the data files renamed so far are the new ones;
* every output that exists is complete: byte-identical either to the earlier good output
  of the same name that was there before (intact) or to the reference (fully replaced) —
  a JSON report compared without its ``created`` time, an ``.rrd`` by its content;
* a report on disk describes the data beside it (rows of markers.parquet = n_frames of
  ingest.json; rows and columns of angles.csv = angles.json);
* temp files (``TEMP_PREFIX``) are hidden and never look like an output;

and finally the stage runs again over the stale temp files and gives the reference.
For training, a run is killed three times (twice between checkpoints, once while it writes
its recording) and resumed each time; the result is bit-identical to an uninterrupted run, and
resuming the finished run changes nothing.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from _helpers import cli, dance_command, dance_env
from _helpers import epochs_done as _epochs_done

from dance.core.files import TEMP_PREFIX
from mocap.formats import write_qtm_tsv
from mocap.markers import Event, MarkerTable

CAPTURE_S = 12.0  # long enough for fragments to relabel and gaps to fill
#: Where ingest and angles are killed (each writes three outputs: two data files, then its
#: report), in this order (each kill starts from what the one before left): in the middle of
#: writing its temp files, between its two data-file renames, just before the report's rename.
KILL_POINTS = ["write:2", "rename:2", "rename:3"]


# ------------------------------------------------------------------------------ helpers
def long_capture(seconds: float, seed: int = 0) -> MarkerTable:
    """The synthetic YMCA capture played forwards and backwards for ``seconds``, with fresh
    noise: 14 markers plus the fragments of its lost markers, gaps, an event."""
    from mocap.synth import synthesize_ymca

    table, _ = synthesize_ymca(seed=seed)
    n = int(seconds * table.frequency)
    one = table.positions
    reps = -(-n // (2 * len(one)))
    pos = np.tile(np.concatenate([one, one[::-1]]), (reps, 1, 1))[:n].copy()
    pos += np.random.default_rng(seed).normal(0.0, 0.3, pos.shape)
    return MarkerTable(pos, table.names, table.frequency, events=[Event("start", 1, 0.0), Event("Y", 201, 1.0)])


def run_dance(args: list[str], cwd: Path, kill_at: str | None = None) -> None:
    """Run `dance ARGS` in this checkout: to the end (it must succeed), or with ``kill_at``
    (``DANCE_TEST_KILL_AT``) until it kills itself there (it must)."""
    env = dance_env() if kill_at is None else dance_env(DANCE_TEST_KILL_AT=kill_at)
    out = subprocess.run(dance_command(*args), cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    if kill_at is None:
        assert out.returncode == 0, out.stderr[-2000:]
    else:
        assert out.returncode == -signal.SIGKILL, f"not killed at {kill_at}: {out.returncode} {out.stderr[-2000:]}"


def run_in_process(args: list) -> None:
    """`dance ARGS` to the end in this process (the kills need processes of their own; the run after
    them does not, and saves a process start)."""
    code, stderr = cli(*args)
    assert code == 0, stderr[-2000:]


def without_created(path: Path) -> dict:
    data = json.loads(path.read_text(encoding="utf-8"))
    data.pop("created", None)
    return data


def rrd_content(path: Path) -> dict[str, int]:
    """Rows per entity of a Rerun recording (its bytes differ between runs: chunk ids)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def snapshot(folder: Path, names: list[str]) -> dict:
    """The comparable content of each output: bytes, JSON without ``created``, .rrd rows."""
    snap = {}
    for n in names:
        p = folder / n
        if n.endswith(".json"):
            snap[n] = without_created(p)
        elif n.endswith(".rrd"):
            snap[n] = rrd_content(p)
        else:
            snap[n] = p.read_bytes()
    return snap


def check_outputs(folder: Path, names: list[str], old: dict, new: dict) -> None:
    """Every output present is the old one intact or the new one complete; temp files are
    hidden and never named like an output."""
    present = sorted(os.listdir(folder))
    temps = [n for n in present if n.startswith(TEMP_PREFIX)]
    stem = os.path.commonprefix(names)  # noqa: RUF071 - a string prefix is meant; "long." for ingest, "long.angles." for angles
    assert {n for n in present if n.startswith(stem)} <= set(names), present
    for t in temps:
        assert t.startswith(".") and not t.endswith((".parquet", ".json", ".csv", ".rrd")), t
    now = snapshot(folder, [n for n in names if n in present])
    for n, value in now.items():
        assert value == old.get(n) or value == new[n], f"{n} is neither the earlier output nor a complete new one"


def check_kill_point(folder: Path, names: list[str], old: dict, new: dict, point: str) -> None:
    """The outputs are where a kill at ``point`` leaves them (``names``: data files, report
    last): every one the earlier output before the commit (``write:N``); in the commit
    (``rename:N``) no report, and N - 1 data files already the new ones, the rest the old."""
    now = snapshot(folder, [n for n in names if (folder / n).exists()])
    if point.startswith("write:"):
        assert now == old, point
        return
    *data, report = names
    assert report not in now, f"{point}: the report is there before the data files are all in place"
    renamed = [n for n in data if now[n] == new[n]]
    assert len(renamed) == int(point.split(":")[1]) - 1, (point, renamed)
    assert all(now[n] == old[n] for n in data if n not in renamed), point


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def captures(tmp_path_factory) -> dict[str, Path]:
    """A capture (the one to kill on), a shorter different one (for the earlier output), and
    the reference: the first one ingested uninterrupted."""
    from mocap.ingest import ingest

    d = tmp_path_factory.mktemp("captures")
    paths = {"long": d / "long.tsv", "other": d / "other.tsv", "ref": d / "ref"}
    write_qtm_tsv(long_capture(CAPTURE_S), paths["long"], return_text=False)
    write_qtm_tsv(long_capture(CAPTURE_S / 2, seed=1), paths["other"], return_text=False)
    ingest(paths["long"], paths["ref"], "long")
    return paths


INGEST_OUT = ["long.markers.parquet", "long.ingest.rrd", "long.ingest.json"]
ANGLES_OUT = ["long.angles.csv", "long.angles.rrd", "long.angles.json"]


def assert_all_differ(old: dict, new: dict) -> None:
    """Each earlier output differs from the new one, so a check can tell which one is there."""
    assert all(old[n] != new[n] for n in new), [n for n in new if old[n] == new[n]]


# ------------------------------------------------------------------------------ ingest
def test_sigkilled_ingest_leaves_old_or_complete_outputs(captures, tmp_path):
    from mocap.ingest import ingest

    new = snapshot(captures["ref"], INGEST_OUT)
    report = new["long.ingest.json"]
    assert report["n_frames"] == int(CAPTURE_S * 200) and report["relabels"]  # real work was done
    out = tmp_path / "out"
    ingest(captures["other"], out, "long")  # the earlier good output of the same name
    old = snapshot(out, INGEST_OUT)
    assert_all_differ(old, new)

    args = ["ingest", captures["long"], "--name", "long", "--out", out]
    for point in KILL_POINTS:
        run_dance(args, tmp_path, kill_at=point)
        check_after_ingest_kill(out, old, new)
        check_kill_point(out, INGEST_OUT, old, new, point)
    assert any(n.startswith(TEMP_PREFIX) for n in os.listdir(out))

    run_in_process(args)  # stale temp files do not get in the way
    assert snapshot(out, INGEST_OUT) == new

def check_after_ingest_kill(out: Path, old: dict, new: dict) -> None:
    check_outputs(out, INGEST_OUT, old, new)
    report_path = out / "long.ingest.json"
    if report_path.exists():  # the commit record: it describes the data beside it
        report = without_created(report_path)
        markers = pq.ParquetFile(out / "long.markers.parquet")
        assert markers.metadata.num_rows == report["n_frames"]
        assert [f"{m} X" for m in report["markers"]] == [c for c in markers.schema_arrow.names if c.endswith(" X")]
        assert (out / "long.ingest.rrd").exists()
        which = old if report == old["long.ingest.json"] else new
        assert (out / "long.markers.parquet").read_bytes() == which["long.markers.parquet"]


# ------------------------------------------------------------------------------ angles
def test_sigkilled_angles_leaves_old_or_complete_outputs(captures, tmp_path, monkeypatch):
    from mocap.angles import angles_stage, convert
    from mocap.ingest import ingest

    monkeypatch.chdir(tmp_path)  # the reference names its input as `dance angles long` does
    processed = tmp_path / "data" / "processed"
    ingest(captures["other"], processed, "other")
    angles_stage(processed / "other.markers.parquet", tmp_path / "old", name="long")  # the earlier output
    for name in ("long.markers.parquet", "long.ingest.json"):
        (processed / name).write_bytes((captures["ref"] / name).read_bytes())
    ref = tmp_path / "ref"
    angles_stage(Path("data/processed/long.markers.parquet"), ref)
    new = snapshot(ref, ANGLES_OUT)
    for name in ANGLES_OUT:
        (processed / name).write_bytes((tmp_path / "old" / name).read_bytes())
    old = snapshot(processed, ANGLES_OUT)
    assert_all_differ(old, new)

    args = ["angles", "long", "--out", processed]
    for point in KILL_POINTS:
        run_dance(args, tmp_path, kill_at=point)
        check_after_angles_kill(processed, old, new)
        check_kill_point(processed, ANGLES_OUT, old, new, point)

    run_in_process(args)
    assert snapshot(processed, ANGLES_OUT) == new
    # plain `dance angles` sees the recordings, not the stale temp files beside them
    lines = convert(processed_dir=processed, rrd=False).summary_lines()
    assert lines[0] == f"converting 1 recording(s) in {processed}: other (up to date: long)", lines[0]


def check_after_angles_kill(folder: Path, old: dict, new: dict) -> None:
    check_outputs(folder, ANGLES_OUT, old, new)
    report_path = folder / "long.angles.json"
    if report_path.exists():
        report = without_created(report_path)
        csv = pd.read_csv(folder / "long.angles.csv", keep_default_na=False)
        assert len(csv) == report["n_steps"]
        assert list(csv.columns) == ["time", "step", *report["joint_order"], "context"]
        assert (folder / "long.angles.rrd").exists()


# ------------------------------------------------------------------------------ train
def test_train_killed_three_times_resumes_bit_identical(tmp_path):
    from imitation.config import load_config
    from imitation.trainer import resume, train

    epochs, every = 40, 10
    args = ["train", "ks", "--epochs", epochs, "--detail-every", 15, "--set", f"run.checkpoint_every={every}"]
    killed = tmp_path / "killed"
    whole = train(load_config("ks", [f"run.checkpoint_every={every}"], epochs=epochs, detail_every=15),
                  tmp_path / "whole", progress=False).dir

    # checkpoints are written after epoch 0 (the start) and every 10 epochs
    progress = []
    # 1: between checkpoints of the first process: its third (epoch 20) is never renamed into place
    run_dance([*args, "--out", killed], tmp_path, kill_at="rename:3:checkpoint.npz")
    progress.append(_epochs_done(killed))
    assert not (killed / "summary.json").exists()
    # 2: between checkpoints of the resumed process, once it has made a checkpoint of its own
    run_dance(["train", "--resume", killed], tmp_path, kill_at="rename:2:checkpoint.npz")
    progress.append(_epochs_done(killed))
    # 3: while it writes its recording (after the last epoch)
    run_dance(["train", "--resume", killed], tmp_path, kill_at="write:1:recording.rrd")
    progress.append(_epochs_done(killed))
    assert progress == [every, 2 * every, epochs], progress
    assert not (killed / "summary.json").exists() and not (killed / "recording.rrd").exists()
    run_in_process(["train", "--resume", killed])
    assert not [p for p in killed.rglob(TEMP_PREFIX + "*")]

    names = sorted(p.relative_to(whole).as_posix() for p in whole.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(killed).as_posix() for p in killed.rglob("*") if p.is_file())
    for name in names:
        if name in ("summary.json", "timing.json", "recording.rrd"):
            continue
        assert (killed / name).read_bytes() == (whole / name).read_bytes(), name
    timing = ("created", "wall_seconds", "control_steps_per_second")
    a, b = without_created(killed / "summary.json"), without_created(whole / "summary.json")
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert rrd_content(killed / "recording.rrd") == rrd_content(whole / "recording.rrd")
    before = {p: p.read_bytes() for p in killed.rglob("*") if p.is_file()}
    resume(killed, progress=False)  # a finished run: nothing to do, nothing rewritten
    assert {p: p.read_bytes() for p in killed.rglob("*") if p.is_file()} == before
