"""The full-body experiment from a real capture: `dance ingest --subject`, `dance angles
--segments` (mocap/angles/contexts.py) and `dance train tennis-serve` through the real stages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from _helpers import NEXUS_GAIT, RAW_YMCA
from click.testing import CliRunner

from dance.cli import main
from dance.core.errors import InputError
from imitation.config import load_config
from mocap.angles import angles_stage
from mocap.angles.contexts import read_segments, segment_column
from mocap.ingest import ingest

REPO = Path(__file__).resolve().parents[1]
SEGMENTS = REPO / "data" / "tennis-serve.segments.csv"


@pytest.fixture(scope="module")
def ymca_markers(tmp_path_factory) -> Path:
    """The shipped synthetic YMCA through `dance ingest` (no recording)."""
    return ingest(RAW_YMCA, tmp_path_factory.mktemp("ymca"), "ymca", rrd=False).markers_path


@pytest.mark.parametrize("text, line, message", [
    ("start_s,end_s,name\n0,1,Y\n1,2\n", 3, "expected 3 columns (start s, end s, name), got 2"),
    ("0,1,Y\n1,x,M\n", 2, "end 'x' is not a finite number of seconds"),
    ("# a comment\n\n0,inf,Y\n", 3, "end 'inf' is not a finite number of seconds"),
    ("0,1,Y\n2,1.5,M\n", 2, "start 2 s is not before end 1.5 s"),
    ("0,1,Y\n0.5,2,M\n", 2, "starts at 0.5 s, before the segment of line 1 ends (1 s): segments must be in time order and not overlap"),
    ("0,1, \n", 1, "the movement name is empty"),
])
def test_a_bad_segments_file_is_one_line_with_its_line_number(tmp_path, text, line, message):
    path = tmp_path / "segments.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_segments(path)
    assert str(err.value) == f"{path}:{line}: {message}"


def test_segments_read_with_header_comments_and_quotes(tmp_path):
    path = tmp_path / "segments.csv"
    path.write_text('# phases\nstart,end,name\n\n0.5, 1.0, "toss, high"\n1.0,2,strike\n')
    got = read_segments(path)
    assert [(s.start, s.end, s.name, s.line) for s in got] == [(0.5, 1.0, "toss, high", 4), (1.0, 2.0, "strike", 5)]
    path.write_text("start,end,name\n")
    with pytest.raises(InputError, match="no segments"):
        read_segments(path)
    assert read_segments(SEGMENTS)[0].name == "preparation"  # the shipped file reads


def test_the_context_column_follows_the_segments(tmp_path, ymca_markers):
    segments = tmp_path / "phases.csv"
    segments.write_text("start,end,name\n1.0,2.5,rise\n3.0,4.0,fall\n30,31,late\n")
    result = angles_stage(ymca_markers, tmp_path, rrd=False, segments=segments)
    df = pd.read_csv(result.csv_path, keep_default_na=False)
    t = df["time"].to_numpy()
    expected = np.where((t >= 1.0 - 1e-6) & (t < 2.5 - 1e-6), "rise",
                        np.where((t >= 3.0 - 1e-6) & (t < 4.0 - 1e-6), "fall", ""))
    assert df["context"].tolist() == expected.tolist()  # the capture's letters (events) are not used
    report = json.loads(result.report_path.read_text())
    assert report["context_source"] == "segments" and report["segments_file"] == str(segments)
    assert report["contexts"] == [{"name": "rise", "steps": 30}, {"name": "fall", "steps": 20},
                                  {"name": "late", "steps": 0}]
    assert any("segment 'late' (30-31 s) holds no step" in w for w in report["warnings"])
    np.testing.assert_array_equal(segment_column(t, read_segments(segments)), df["context"].to_numpy())


def test_bad_segments_on_the_command_line_write_nothing(tmp_path, ymca_markers):
    bad = tmp_path / "bad.csv"
    bad.write_text("start,end,name\n0,1,Y\n0.5,x,M\n")
    out_dir = tmp_path / "out"
    result = CliRunner().invoke(main, ["angles", str(ymca_markers), "--segments", str(bad), "--out", str(out_dir)])
    assert result.exit_code == 2
    assert result.output == f"error: {bad}:3: end 'x' is not a finite number of seconds\n"
    assert not out_dir.exists() or not any(out_dir.iterdir())
    result = CliRunner().invoke(main, ["angles", "--segments", str(bad)])
    assert result.exit_code == 2 and result.output.startswith("error: --segments: needs a TARGET")


def test_subject_picks_one_of_two(tmp_path, shared_data):
    two = shared_data / "kinematics_tennis_serve_2players.c3d"
    result = ingest(two, tmp_path, "derrick", rrd=False, subject="Derrick")
    report = json.loads(result.report_path.read_text())
    assert report["subject"] == "Derrick" and report["subjects"] == ["Derrick", "Viktor"]
    assert report["non_marker_points"] == {} and report["zero_samples"] == 0
    assert "RSHO" in report["markers"] and not any(":" in m for m in report["markers"])
    angles = angles_stage(result.markers_path, tmp_path, rrd=False)
    assert angles.report["spec"]["name"] == "plugin-gait" and len(angles.report["joints"]) == 18
    assert np.isfinite(angles.angles[list(angles.report["joints"])].to_numpy()).all()
    out_dir = tmp_path / "other"
    cli = CliRunner().invoke(main, ["ingest", str(two), "--subject", "Nobody", "--out", str(out_dir), "--no-rrd"])
    assert cli.exit_code == 2
    assert cli.output == f"error: {two}: no subject 'Nobody' in this file: its subjects are Derrick, Viktor\n"
    assert not out_dir.exists() or not any(out_dir.iterdir())


def test_full_body_experiment_from_the_real_capture(tmp_path, shared_data, monkeypatch):
    """`dance ingest`, `dance angles --segments`, `dance train tennis-serve` as the docs say, a few epochs."""
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    missing = runner.invoke(main, ["train", "tennis-serve", "--epochs", "2"])
    assert missing.exit_code == 2 and missing.output.rstrip().endswith(
        "`dance angles tennis-serve --segments data/tennis-serve.segments.csv`")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "tennis-serve.segments.csv").write_bytes(SEGMENTS.read_bytes())
    for args in (["ingest", str(shared_data / "kinematics_tennis_serve.c3d"), "--name", "tennis-serve", "--no-rrd"],
                 ["angles", "tennis-serve", "--segments", "data/tennis-serve.segments.csv", "--no-rrd"],
                 ["train", "tennis-serve", "--epochs", "3", "--out", "run", "--no-rrd"]):
        out = runner.invoke(main, args)
        assert out.exit_code == 0, out.output
    angles = json.loads((tmp_path / "data/processed/tennis-serve.angles.json").read_text())
    config = load_config("tennis-serve")
    assert list(config.robot.active) == angles["joint_order"]  # every joint the spec gives
    assert [c["name"] for c in angles["contexts"]] == ["preparation", "backswing", "strike", "follow-through"]
    run = tmp_path / "run"
    for name in ("config.toml", "checkpoint.npz", "metrics.csv", "summary.json", "epochs/epoch_00002.parquet"):
        assert (run / name).is_file(), name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["epochs"] == 3 and summary["steps_per_epoch"] == angles["steps_with_context"] == 336
    last = pq.read_table(run / "epochs/epoch_00002.parquet").to_pandas()
    for j in config.robot.active:  # each joint is commanded and moves with its target
        assert np.abs(last[f"u_{j}"]).max() > 0.01, j
        assert np.corrcoef(last[f"actual_{j}"], last[f"desired_{j}"])[0, 1] > 0.3, j
        assert np.ptp(last[f"actual_{j}"]) > 0.3 * np.ptp(last[f"desired_{j}"]), j
    with np.load(run / "checkpoint.npz", allow_pickle=False) as z:
        assert list(z["targets_labels"]) == ["preparation", "backswing", "strike", "follow-through"]


def test_gait_experiment_from_the_shipped_nexus_walk(tmp_path, monkeypatch):
    """`dance ingest`, `dance angles` (contexts from the capture's gait events), `dance train gait`
    as imitation/experiments/gait.toml says, a few epochs; the capture ships, so this never skips."""
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    missing = runner.invoke(main, ["train", "gait", "--epochs", "2"])
    assert missing.exit_code == 2 and missing.output.rstrip().endswith(
        "make it with `dance ingest data/raw/nexus_treadmill_gait.c3d --name gait` then `dance angles gait`")
    for args in (["ingest", str(NEXUS_GAIT), "--name", "gait", "--no-rrd"],
                 ["angles", "gait", "--no-rrd"],
                 ["train", "gait", "--epochs", "3", "--out", "run", "--no-rrd"]):
        out = runner.invoke(main, args)
        assert out.exit_code == 0, out.output
    angles = json.loads((tmp_path / "data/processed/gait.angles.json").read_text())
    assert angles["spec"]["name"] == "plugin-gait-lower"
    assert list(load_config("gait").robot.active) == angles["joint_order"]  # every joint the spec gives
    names = [c["name"] for c in angles["contexts"]]
    assert sorted(names) == ["Left Foot Off", "Left Foot Strike", "Right Foot Off", "Right Foot Strike"]
    summary = json.loads((tmp_path / "run/summary.json").read_text())
    assert summary["epochs"] == 3 and summary["steps_per_epoch"] == angles["steps_with_context"] == 240
