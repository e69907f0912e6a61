"""Recognition without the label (issue 13): `dance recognize` and the `no_context` mode."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pandas as pd
import pytest
from _helpers import dance_command, dance_env
from rerun.chunk import RrdReader

from imitation.config import load_config
from imitation.recognition import RecognitionSettings, filter_responsibilities
from imitation.recognize import APPLICATION_ID, recognize, switch_latencies
from imitation.trainer import load_run, train


@pytest.fixture(scope="module")
def ks_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("recognize") / "ks"
    train(load_config("ks", epochs=300, rrd=False), out, progress=False)
    return out


def test_recognition_names_the_movements_from_the_models_alone(ks_run, tmp_path):
    result = recognize(ks_run, out=tmp_path / "plain")
    report = json.loads((tmp_path / "plain" / "recognition.json").read_text())
    assert report == json.loads(json.dumps(result.report))
    assert report["trained_epochs"] == 300 and report["movement_order"] == ["left K", "right K"]
    assert report["nmi_winner_context"] > 0.5  # chance is 0; the label was never given
    table = pd.read_csv(tmp_path / "plain" / "recognition.csv")
    assert len(table) == report["steps"] == 120
    lam = table[["lambda_0", "lambda_1"]].to_numpy()
    np.testing.assert_allclose(lam.sum(axis=1), 1.0, atol=1e-5)
    assert (table["winner"].to_numpy() == lam.argmax(axis=1)).all()
    # the recording: its own application id, one step timeline, the views' entities
    reader = RrdReader(str(tmp_path / "plain" / "recognition.rrd"))
    assert [r.application_id for r in reader.recordings()] == [APPLICATION_ID]
    entities, timelines = set(), set()
    for chunk in reader.stream():
        entities.add(chunk.entity_path)
        timelines.update(chunk.timeline_names)
    assert timelines == {"step"}
    assert {"/step/lambda", "/step/evidence", "/step/movement/true", "/step/movement/recognised"} <= entities
    # reordered: the other movement first, scored against its own labels
    shuffled = recognize(ks_run, shuffle_seed=0, out=tmp_path / "shuffled", rrd=False).report
    assert shuffled["movement_order"] == ["right K", "left K"] and shuffled["files"]["recording"] is None


def test_no_context_mode_acts_on_the_recognised_priors(ks_run):
    imitator = load_run(ks_run).imitator
    prior = imitator.recognised_priors()
    log = imitator.imitate("no_context")
    np.testing.assert_array_equal(log.p, prior)
    assert not np.array_equal(imitator.imitate("feedback").p, prior)


def test_filter_follows_the_evidence_with_a_switch_penalty():
    good, bad = 1e-4, 1e-2
    e = np.array([[good, bad]] * 5 + [[bad, good]] * 5)
    lam = filter_responsibilities(e, e, RecognitionSettings(switch_prob=0.3))
    assert lam.argmax(axis=1).tolist() == [0] * 5 + [1] * 5
    sticky = filter_responsibilities(e, e, RecognitionSettings(switch_prob=1e-9, sharpness=0.5))
    assert sticky.argmax(axis=1)[5] == 0  # nearly no switching: one step of evidence is not enough
    assert switch_latencies(np.array([0, 0, 0, 0, 1]), np.array([0, 0, 1, 1, 1])) == [2]
    assert switch_latencies(np.array([0, 0, 0, 0]), np.array([0, 0, 1, 1])) == [1]  # never followed: half a movement
    assert switch_latencies(np.array([0, 1, 1, 1, 1, 1, 1, 1]), np.array([0, 0, 0, 0, 1, 1, 1, 1])) == [2]  # early
    with pytest.raises(ValueError, match="switch_prob"):
        RecognitionSettings(switch_prob=0.0)


def test_bad_targets_and_options_are_one_line(ks_run, tmp_path):
    wrong = tmp_path / "wrong.angles.csv"
    wrong.write_text("time,step,r_elbow_x,context\n0,0,0.1,a\n")
    for args, message in (
        ((wrong,), "missing joint column(s)"),
        ((tmp_path / "nope.csv",), "nope.csv"),
        ((wrong, "--shuffle", "1"), "--shuffle"),
        (("--switch-prob", "0",), "--switch-prob"),
    ):
        proc = subprocess.run(dance_command("recognize", ks_run, *args, "--out", tmp_path / "o"),
                              capture_output=True, text=True, env=dance_env())
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], proc.stderr
    assert not (tmp_path / "o").exists()
