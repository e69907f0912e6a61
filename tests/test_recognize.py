"""Recognition without the label (issue 13): `dance recognize` and the `no_context` mode."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest
from _helpers import dance_command, dance_env, weight_offsets
from click.testing import CliRunner
from rerun.chunk import RrdReader

from dance.cli import main
from imitation.architecture import FWD, INV
from imitation.config import load_config
from imitation.networks import n_params
from imitation.posture_baseline import VELOCITY_WEIGHT, nearest_posture_responsibilities
from imitation.recognition import (
    SETTLE_STEPS,
    RecognitionSettings,
    demonstration_motion,
    filter_log_evidence,
    filter_responsibilities,
    module_evidence,
    running_median,
    switching_probabilities,
)
from imitation.recognize import APPLICATION_ID, _about, recognize, switch_latencies
from imitation.skill import movement_skill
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
    alpha = table["switch_prob"].to_numpy()  # α_t: the filter's switching, gated by the motion
    assert ((alpha >= 0) & (alpha <= 0.3 + 1e-9)).all() and alpha.min() < 0.15 < alpha.max()
    # the baseline beside it: the nearest trained posture's movement, scored the same way
    baseline = report["baseline"]
    assert 0.0 <= baseline["nmi_winner_context"] <= 1.0 and len(baseline["latencies"]) == 1
    assert set(table["baseline_movement"]) <= {"left K", "right K"}
    assert baseline["share_correct"] == pytest.approx(np.mean(table["baseline_movement"] == table["movement"]))
    # the recording: its own application id, one step timeline, the views' entities
    reader = RrdReader(str(tmp_path / "plain" / "recognition.rrd"))
    assert [r.application_id for r in reader.recordings()] == [APPLICATION_ID]
    entities, timelines = set(), set()
    for chunk in reader.stream():
        entities.add(chunk.entity_path)
        timelines.update(chunk.timeline_names)
    assert timelines == {"step"}
    assert {"/step/lambda", "/step/evidence", "/step/switch_prob", "/step/movement/true", "/step/movement/recognised",
            "/step/movement/baseline"} <= entities
    # reordered: the other movement first, scored against its own labels
    shuffled = recognize(ks_run, shuffle_seed=0, out=tmp_path / "shuffled", rrd=False).report
    assert shuffled["movement_order"] == ["right K", "left K"] and shuffled["files"]["recording"] is None


def _elman(w, net, x, h):
    off, n_in, n_hid, n_out = (int(v) for v in net)
    blocks, at = [], off
    for size in (n_hid * n_in, n_hid * n_hid, n_hid, n_out * n_hid, n_out):
        blocks.append(w[at:at + size])
        at += size
    w_in, w_ctx, b_h, w_out, b_out = blocks
    sig = lambda a: 1.0 / (1.0 + np.exp(-a))  # noqa: E731
    h = sig(w_in.reshape(n_hid, n_in) @ x + w_ctx.reshape(n_hid, n_hid) @ h + b_h)
    return h, sig(w_out.reshape(n_out, n_hid) @ h + b_out)


def test_evidence_weighs_each_error_by_its_direction(ks_run):
    """module_evidence equals the module docstring's equations, transcribed in NumPy.

    The demonstration holds its first posture for three steps: there the displacement has
    no direction, the factor is 1 and ρ does not count the step. The memories start settled on
    that posture held, so the three steps change nothing after them (cleared memories did).
    """
    imitator = load_run(ks_run).imitator
    robot, nets, gain = imitator.robot, imitator.spec.net_table(), imitator.spec.output_gain
    span, dt = robot.upper - robot.lower, robot.control_dt
    postures = robot.scale(imitator.targets.angles)
    demo = np.vstack([postures[:1]] * 3 + [postures])
    fwd, inv = module_evidence(imitator.weights, nets, gain, demo, span, dt)
    steps, n = len(demo) - 1, len(nets) // 3
    size, cosine = np.zeros((2, steps, n)), np.full((2, steps, n), np.nan)
    for i in range(n):
        h_f, h_i = np.zeros(nets[3 * i, 2]), np.zeros(nets[3 * i + 1, 2])
        for _ in range(SETTLE_STEPS):  # the memories settled on the first posture held
            new_i, y = _elman(imitator.weights, nets[3 * i + 1], np.r_[demo[0], demo[0]], h_i)
            new_f, _ = _elman(imitator.weights, nets[3 * i], np.r_[demo[0], y], h_f)
            moved = max(np.abs(new_i - h_i).max(), np.abs(new_f - h_f).max())
            h_i, h_f = new_i, new_f
            if moved <= 1e-12:
                break
        for t in range(steps):
            h_i, y = _elman(imitator.weights, nets[3 * i + 1], np.r_[demo[t], demo[t + 1]], h_i)
            h_f, x_hat = _elman(imitator.weights, nets[3 * i], np.r_[demo[t], y], h_f)
            u, v = gain * (2 * y - 1), (demo[t + 1] - demo[t]) * span / dt
            moved, predicted = demo[t + 1] - demo[t], x_hat - demo[t]
            size[:, t, i] = np.sum((moved - predicted) ** 2), np.sum((u - v) ** 2)
            if np.any(moved):
                cosine[:, t, i] = (moved @ predicted / np.linalg.norm(moved) / np.linalg.norm(predicted),
                                   u @ v / np.linalg.norm(u) / np.linalg.norm(v))
    winner = (size[0] * size[1]).argmin(axis=1)
    for k, got in enumerate((fwd, inv)):
        c = cosine[k, np.arange(steps), winner]
        seen = np.cumsum(np.isfinite(c))
        rho = np.where(seen > 0, np.maximum(np.nancumsum(c) / np.maximum(seen, 1), 0.0), 0.0)
        expected = size[k] * (1 - np.nan_to_num(cosine[k])) ** (2 * rho[:, None])
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(got[:3], size[k, :3], rtol=1e-12)  # the hold: no direction, the size alone
    # settled memories: a hold before the demonstration changes nothing that follows it
    plain = module_evidence(imitator.weights, nets, gain, demo[3:], span, dt)
    for got, alone in zip((fwd, inv), plain):
        np.testing.assert_allclose(got[3:], alone, rtol=1e-6)


def test_no_context_mode_acts_on_the_recognised_priors(ks_run):
    imitator = load_run(ks_run).imitator
    prior = imitator.recognised_priors()
    log = imitator.imitate("no_context")
    np.testing.assert_array_equal(log.p, prior)
    assert not np.array_equal(imitator.imitate("feedback").p, prior)


def test_skill_is_each_module_performing_each_movement(ks_run, tmp_path):
    """recognition.json's skill: each K performed by each module; the weights decide who performs."""
    run = load_run(ks_run)
    report = json.loads((recognize(ks_run, out=tmp_path, rrd=False).dir / "recognition.json").read_text())
    skill = report["skill"]
    about = _about(report)  # the recording's text: the same numbers as a table, each movement's owner named
    assert about.count("(owner)") == 2 and "| left K |" in about and "| right K |" in about
    owners = run.files.training_assignment()
    assert skill["movements"] == ["left K", "right K"] and skill["owner"] == [owners["left K"], owners["right K"]]
    errors = np.array(skill["tracking_deg"])
    assert errors.shape == (2, 2) and skill["best_module"] == list(errors.argmin(axis=1))
    # the modules split both label and skill here: each owner performs its K at least twice as well as the other
    assert skill["owner_best"] == 2
    for row, owner in zip(errors, skill["owner"]):
        assert row[1 - owner] > 2 * row[owner]
    # given the left K owner's forward and inverse models and direct weights, the other module performs as it does
    imitator, spec = run.imitator, run.imitator.spec
    offsets, a = weight_offsets(spec), owners["left K"]
    b = 1 - a
    for kind, shape in ((FWD, spec.forward), (INV, spec.inverse)):
        size = n_params(shape)
        imitator.weights[offsets[b, kind]:offsets[b, kind] + size] = imitator.weights[offsets[a, kind]:offsets[a, kind] + size]
    j, skip = spec.n_joints, spec.skip_offset
    imitator.weights[skip + b * j:skip + (b + 1) * j] = imitator.weights[skip + a * j:skip + (a + 1) * j]
    copied = np.array(movement_skill(imitator, run.targets, owners)["tracking_deg"])
    np.testing.assert_allclose(copied[:, a], copied[:, b], rtol=1e-9)
    np.testing.assert_allclose(copied[0], errors[0, a], rtol=1e-9)  # the left K as its owner performed it
    assert movement_skill(imitator, run.targets, {"jump": 0}) is None  # no movement with an owner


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
    with pytest.raises(ValueError, match="error_floor"):
        RecognitionSettings(error_floor=-0.1)
    with pytest.raises(ValueError, match="motion_scale"):
        RecognitionSettings(motion_scale=-0.1)


def test_the_error_floor_keeps_the_module_in_charge_through_a_hold():
    """A movement (module 0 clearly best), then a hold where every module's error is tiny and their
    ratios are noise: without the floor the winner flickers, with it module 0 stays; a real change
    (module 1 clearly best) still switches at once."""
    rng = np.random.default_rng(0)
    moving = np.tile([1e-4, 1e-2], (20, 1))
    hold = 1e-7 * rng.uniform(0.1, 1.0, size=(10, 2))  # (the filter's memory fades by 1 − α a step)
    change = np.tile([1e-2, 1e-4], (5, 1))
    e = np.vstack([moving, hold, change])
    flicker = filter_responsibilities(e, e, RecognitionSettings(error_floor=0.0)).argmax(axis=1)
    steady = filter_responsibilities(e, e).argmax(axis=1)
    assert (flicker[20:30] == 1).any()  # noise decides without the floor
    assert steady.tolist() == [0] * 30 + [1] * 5
    values = rng.normal(size=101)
    np.testing.assert_allclose(running_median(values), [np.median(values[:t + 1]) for t in range(101)])


def test_the_module_in_charge_keeps_a_slow_end_and_a_moving_change_switches():
    """A movement (module 0 best) slows into a rest that module 1 predicts better (its movement is all
    rest): without the motion gate module 1 takes the slow end, with it module 0 keeps it; a change
    that moves switches at once, with the gate as without it."""
    moving, slow, change = np.tile([1e-4, 1e-2], (20, 1)), np.tile([5e-5, 2e-5], (8, 1)), np.tile([1e-2, 1e-4], (5, 1))
    e = np.vstack([moving, slow, change])
    motion = np.r_[np.full(20, 0.1), np.full(8, 0.01), np.full(5, 0.1)]  # the slow end: a tenth of the usual motion
    ungated = filter_responsibilities(e, e).argmax(axis=1)
    gated = filter_responsibilities(e, e, motion=motion).argmax(axis=1)
    assert (ungated[21:28] == 1).all()
    assert gated.tolist() == [0] * 28 + [1] * 5
    off = filter_responsibilities(e, e, RecognitionSettings(motion_scale=0.0), motion=motion)
    np.testing.assert_array_equal(off, filter_responsibilities(e, e))  # c_m = 0: α at every step
    # α_t = α |Δ|² / (|Δ|² + (c_m median_s≤t |Δ_s|)²), and 0 before anything moved
    alpha = switching_probabilities(np.array([0.0, 2.0, 1.0, 0.0, 4.0]), 0.3, 0.5)
    med = np.array([0.0, 1.0, 1.0, 0.5, 1.0])
    m = np.array([0.0, 2.0, 1.0, 0.0, 4.0])
    np.testing.assert_allclose(alpha, 0.3 * np.divide(m**2, m**2 + (0.5 * med) ** 2, out=np.zeros(5), where=m > 0))
    demo = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0]])
    np.testing.assert_allclose(demonstration_motion(demo), [5.0, 0.0])
    lam = filter_log_evidence(np.log(e), np.full(len(e), 0.3))
    np.testing.assert_allclose(lam, filter_log_evidence(np.log(e), 0.3))  # an α per step, or one for all


def test_bad_targets_and_options_are_one_line(ks_run, tmp_path):
    """The first case in a real process (no traceback reaches the terminal), the rest in this one."""
    wrong = tmp_path / "wrong.angles.csv"
    wrong.write_text("time,step,r_elbow_x,context\n0,0,0.1,a\n")
    for k, (args, message) in enumerate((
        ((wrong,), "missing joint column(s)"),
        ((tmp_path / "nope.csv",), "nope.csv"),
        ((wrong, "--shuffle", "1"), "--shuffle"),
        (("--switch-prob", "0",), "--switch-prob"),
        (("--motion-scale", "-1",), "--motion-scale"),
    )):
        argv = ["recognize", ks_run, *args, "--out", tmp_path / "o"]
        if k == 0:
            proc = subprocess.run(dance_command(*argv), capture_output=True, text=True, env=dance_env())
            code, stderr = proc.returncode, proc.stderr
        else:
            result = CliRunner().invoke(main, [str(a) for a in argv])
            code, stderr = result.exit_code, result.stderr
        assert code == 2, stderr
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], stderr
    assert not (tmp_path / "o").exists()
    # a summary.json whose assignment names a module the run does not have: the file and the place
    broken = tmp_path / "broken"
    shutil.copytree(ks_run, broken)
    summary = json.loads((broken / "summary.json").read_text())
    summary["context_assignment"]["left K"] = 9
    (broken / "summary.json").write_text(json.dumps(summary))
    result = CliRunner().invoke(main, ["recognize", str(broken), "--out", str(tmp_path / "o")])
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and "summary.json" in lines[0] and "context_assignment" in lines[0]
    assert not (tmp_path / "o").exists()


def test_posture_baseline_is_the_nearest_other_step_filtered():
    """The baseline equals its docstring's equations (brute force here), leaves each step's own sample
    out, and works in chunks over long demonstrations."""
    rng = np.random.default_rng(3)
    reference = rng.uniform(size=(700, 3))
    context = (np.arange(699) // 233).astype(int)  # three movements
    demo = np.vstack([reference[300:], rng.uniform(size=(500, 3)), reference[:300]])  # 1 199 steps > one chunk
    got = nearest_posture_responsibilities(reference, context, 4, demo, 0.3)  # movement 3 never trained
    feats = lambda p: np.hstack([p[1:], VELOCITY_WEIGHT * (p[1:] - p[:-1])])  # noqa: E731
    f, g = feats(demo), feats(reference)
    dist = ((f[:, None, :] - g[None, :, :]) ** 2).sum(axis=2)
    dist[dist == 0.0] = np.inf  # exactly the step itself (random postures: no other distance is 0)
    nearest = np.stack([dist[:, context == c].min(axis=1) for c in range(3)], axis=1)
    evidence = -nearest / np.median(nearest.min(axis=1))
    expected = filter_log_evidence(np.c_[evidence, np.full(len(f), -1e300)], 0.3)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    assert (got[:, 3] == 0.0).all()
    # leave one out: a movement with a single trained step is never found on the trained targets themselves
    lone = np.array([0, 0, 0, 1, 2, 2, 2])
    line = np.linspace(0.0, 1.0, 8)[:, None]
    assert 1 not in nearest_posture_responsibilities(line, lone, 3, line, 1.0).argmax(axis=1)
    with pytest.raises(ValueError, match="movement labels"):
        nearest_posture_responsibilities(line, lone[:-1], 3, line, 0.3)
