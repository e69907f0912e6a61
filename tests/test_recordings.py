"""Every kind of recording read back: its application id, timelines and entity paths, and
the training recording streamed live over gRPC to a real Rerun server (``rerun --save``)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from rerun.chunk import RrdReader

from dance.cli import main, view_files
from dance.core.rrd import Sink
from imitation.config import load_config
from imitation.evaluate import evaluate
from imitation.recording import detail_entity
from imitation.trainer import train
from mocap.angles import angles_stage
from mocap.ingest_rrd import log_markers_rrd
from mocap.markers import Event, MarkerTable, Status, write_markers
from sim.draw import record_joint_sweeps

REPO = Path(__file__).resolve().parents[1]
EPOCHS = 12  # detail epochs 0, 5, 10, 11


def _read(path: Path) -> tuple[list[str], dict[str, set[str]], dict[str, tuple[int, int]]]:
    """Application ids, the timelines of each entity and the span of each timeline (and a default
    blueprint of the same application id beside the recording)."""
    reader = RrdReader(path)
    apps = [r.application_id for r in reader.recordings()]
    assert [b.application_id for b in reader.blueprints()] == apps  # its own default blueprint, in the file
    timelines: dict[str, set[str]] = {}
    span: dict[str, tuple[int, int]] = {}
    for chunk in reader.stream():
        timelines.setdefault(chunk.entity_path, set()).update(chunk.timeline_names)
        batch = chunk.to_record_batch()
        for name in chunk.timeline_names:
            values = batch.column(name).to_numpy(zero_copy_only=False).astype(np.int64)
            lo, hi = span.get(name, (values.min(), values.max()))
            span[name] = (int(min(lo, values.min())), int(max(hi, values.max())))
    return apps, timelines, span


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recordings") / "ks"
    train(load_config("ks", epochs=EPOCHS, detail_every=5), out, progress=False)
    return out


def test_training_recording_plays_each_detail_epoch_on_its_own_step_axis(run_dir):
    apps, timelines, span = _read(run_dir / "recording.rrd")
    assert apps == ["dance_train"]
    steps = pd.read_parquet(run_dir / "epochs" / "epoch_00000.parquet", columns=["step"])["step"]
    assert span["step"] == (0, len(steps) - 1)  # restarts per detail epoch: no gaps of epochs · T
    assert span["epoch"] == (0, EPOCHS - 1)
    assert timelines["/epoch/tracking_mae_deg"] == {"epoch"}
    for epoch in (0, 5, 10, 11):
        prefix = "/" + detail_entity(epoch)
        assert timelines[f"{prefix}/lambda"] == {"step"}
        assert f"{prefix}/prediction_error/boundaries/0" in timelines  # the movement boundary, named
        assert timelines[f"{prefix}/movement"] == {"step"}
        # posed and shaped on both timelines: never an unposed heap on `epoch`
        assert timelines[f"{prefix}/robot/imitator/r_upper_arm"] == {"step", "epoch"}
        shapes = [e for e in timelines if e.startswith(f"{prefix}/robot/demonstrator/") and e.endswith("capsules")]
        assert shapes and all(timelines[e] == {"step", "epoch"} for e in shapes)
    assert "/detail/boundaries/lambda/boundaries/0" in timelines  # the same in every epoch: logged once
    assert not any(e.startswith("/step/") or e.startswith("/robot/") for e in timelines)


def test_eval_recording_names_its_movements(run_dir):
    evaluate(run_dir)
    apps, timelines, span = _read(run_dir / "eval.rrd")
    assert apps == ["dance_eval"] and span["step"][0] == 0 and "epoch" not in span
    for entity in ("/step/movement", "/step/lambda/boundaries/0", "/step/angles/r_shoulder_x/boundaries/0",
                   "/robot/imitator/r_upper_arm"):
        assert entity in timelines, entity


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_training_streams_live_to_a_grpc_server(tmp_path, run_dir):
    """`--connect URL`: a real gRPC server (the rerun CLI saving what it receives) gets the
    same entities as recording.rrd, under a recording of its own."""
    port, saved = _free_port(), tmp_path / "live.rrd"
    # its own process group: `python -m rerun` runs the viewer binary as a child, which a signal to the
    # wrapper alone would leave running
    server = subprocess.Popen([sys.executable, "-m", "rerun", "--port", str(port), "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        time.sleep(1.0)
        config = load_config("ks", epochs=EPOCHS, detail_every=5, rrd=False)
        train(config, tmp_path / "run", progress=False, live=Sink.connect(f"rerun+http://127.0.0.1:{port}/proxy"))
        size = -1
        for _ in range(50):  # until the server has written everything it got
            time.sleep(0.2)
            if saved.exists() and saved.stat().st_size == size:
                break
            size = saved.stat().st_size if saved.exists() else -1
    finally:
        os.killpg(server.pid, signal.SIGINT)
        try:
            server.wait(3)  # the viewer's own shutdown: 0.2 s alone, past 15 s in the full suite at times
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)  # what it received is on disk already (its size stopped growing)
            server.wait()
    reader = RrdReader(saved)
    assert [(r.application_id, r.recording_id) for r in reader.recordings()] == [("dance_train", "ks-0-live")]
    _, live, span = _read(saved)
    _, whole, _ = _read(run_dir / "recording.rrd")
    assert set(whole) <= set(live) and span["epoch"] == (0, EPOCHS - 1)


def test_ingest_angles_and_robot_recordings_have_their_own_ids(tmp_path):
    truth = pd.read_parquet(REPO / "data" / "raw" / "ymca.truth.parquet").iloc[::4].reset_index(drop=True)
    names = [c[:-2] for c in truth.columns if c.endswith(" X")]
    pos = np.stack([truth[[f"{n} X", f"{n} Y", f"{n} Z"]].to_numpy() for n in names], axis=1)
    status = np.full(pos.shape[:2], Status.RAW, np.uint8)
    status[40:50, 0] = Status.SPLINE
    events = [Event("Y", 200, 1.0), Event("M", 920, 4.6)]
    table = MarkerTable(pos, names, 50.0, status=status, events=events)
    log_markers_rrd(table, tmp_path / "t.ingest.rrd", title="t")
    apps, timelines, _ = _read(tmp_path / "t.ingest.rrd")
    assert apps == ["dance_ingest"] and timelines[f"/series/X/{names[0]}"] == {"time"}
    for entity in ("/gaps", "/event", "/marks/X/0", "/marks/Z/1", f"/filled/Y/{names[0]}/spline"):
        assert entity in timelines, entity

    write_markers(table, tmp_path / "t.markers.parquet")
    res = angles_stage(tmp_path / "t.markers.parquet", tmp_path)
    apps, timelines, _ = _read(res.rrd_path)
    assert apps == ["dance_angles"]
    for entity in ("/event", "/angles/r_elbow_x/target", "/angles/r_elbow_x/events/1"):
        assert entity in timelines, entity

    sweep = record_joint_sweeps(tmp_path / "robot.rrd", joints=["r_elbow_x"])
    assert _read(Path(sweep["path"]))[0] == ["dance_robot"]


def test_view_opens_the_right_files_and_live_options_fail_in_one_line(tmp_path, run_dir):
    assert view_files(str(run_dir)) == [run_dir / "recording.rrd", run_dir / "eval.rrd"] or \
        view_files(str(run_dir)) == [run_dir / "recording.rrd"]
    for suffix in ("ingest", "angles"):
        (tmp_path / f"x.{suffix}.rrd").write_bytes(b"")
    assert view_files("x", tmp_path) == [tmp_path / "x.ingest.rrd", tmp_path / "x.angles.rrd"]
    runner = CliRunner()
    for args, message in ((["view", "nothing", "--dir", str(tmp_path)], "no nothing.ingest.rrd"),
                          (["train", "ks", "--spawn", "--connect", "rerun+http://h:1/proxy"], "not both"),
                          (["train", "ks", "--connect", "http://h:1"], "not a Rerun URL")):
        result = runner.invoke(main, args)
        assert result.exit_code == 2 and result.stderr.count("\n") == 1 and message in result.stderr, result.output
