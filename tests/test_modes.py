"""Evaluation modes and baselines (issue 12): who carries the skill, measured with learning off."""

from __future__ import annotations

import json

import numpy as np
import pytest

from imitation.analysis import modes_table
from imitation.architecture import RP, TEST_MODES
from imitation.config import load_config
from imitation.evaluate import MODES, TUNED_MODES, evaluate
from imitation.metrics import FEEDBACK_GAINS, epoch_mode_numbers
from imitation.rundir import ModeNumbers, RunDir
from imitation.trainer import load_run, train

MODE_KEYS = {"tracking_mae_deg", "tracking_max_deg", "feedback_share", "nmi_winner_context", "boundary_f1",
             "transitions", "feedback_gain"}
TUNED_KEYS = ("tracking_feedback_tuned_deg", "feedback_gain_tuned", "tracking_feedback_only_tuned_deg",
              "tuned_feedback_ratio")


@pytest.fixture(scope="module")
def ks_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("modes") / "ks"
    train(load_config("ks", epochs=20, rrd=False), out, progress=False)
    return out


def test_summary_and_eval_json_have_the_modes(ks_run):
    summary = json.loads((ks_run / "summary.json").read_text())
    for key in ("tracking_feedforward_deg", "tracking_no_context_feedforward_deg", "feedback_share", "nmi_no_context",
                "boundary_f1_no_context",
                "nmi_posture_baseline", "boundary_f1_posture_baseline"):
        assert summary[key] is not None, key
    # the baseline recognises the Ks targets' two movements by posture, each step without itself
    assert summary["nmi_posture_baseline"] > 0.5
    assert 0 < summary["feedback_share"] < 1 and summary["tracking_feedforward_deg"] > 0
    result = evaluate(ks_run, rrd=False)
    data = json.loads((ks_run / "eval.json").read_text())
    assert [*MODES, *TUNED_MODES] == ["feedback", "feedforward", "no_context", "no_context_feedforward", "shuffled",
                                      "shuffled_feedforward", "feedback_tuned", "feedback_only_tuned"]
    assert sorted(data["modes"]) == sorted([*MODES, *TUNED_MODES])  # eval.json's keys are sorted
    for name, numbers in data["modes"].items():
        assert set(numbers) == MODE_KEYS
        assert (numbers["feedback_gain"] in FEEDBACK_GAINS) if name in TUNED_MODES else numbers["feedback_gain"] is None
    modes = RunDir(ks_run).read_evaluation().modes
    assert isinstance(modes["feedforward"], ModeNumbers) and modes["feedforward"].feedback_share == 0.0
    # the feedback mode is the plain evaluation; the summary's numbers are the same epochs'
    assert modes["feedback"].tracking_mae_deg == pytest.approx(result.report.tracking_mae_deg)
    assert modes["feedforward"].tracking_mae_deg == pytest.approx(summary["tracking_feedforward_deg"])
    assert modes["no_context_feedforward"].tracking_mae_deg == pytest.approx(summary["tracking_no_context_feedforward_deg"])
    # the inverse models' loop gain per joint, read back; babbled (shipped ks) they close the loop
    gains = RunDir(ks_run).read_evaluation().loop_gain
    assert sorted(gains) == sorted(load_config("ks").robot.active) and all(0.05 < g < 3 for g in gains.values()), gains
    assert modes["no_context"].nmi_winner_context == pytest.approx(summary["nmi_no_context"])
    table = modes_table(None, RunDir(ks_run).read_evaluation())
    assert table[0].startswith("modes, learning off") and any(line.startswith("shuffled_feedforward") for line in table)
    assert any("mode feedforward" in line for line in result.summary_lines())


def test_tuned_modes_give_both_the_best_k_of_the_grid(ks_run):
    evaluate(ks_run, rrd=False)
    report = RunDir(ks_run).read_evaluation()
    modes = report.modes
    run = load_run(ks_run)
    assert run.spec.feedback_gain in FEEDBACK_GAINS  # so tuning can only help
    own_k_alone = epoch_mode_numbers(run.imitator.epoch(learn=False, feedforward=False), run.targets)
    assert modes["feedback_only_tuned"].tracking_mae_deg <= own_k_alone["tracking_mae_deg"]
    assert modes["feedback_only_tuned"].feedback_share == 1.0
    assert modes["feedback_tuned"].tracking_mae_deg <= modes["feedback"].tracking_mae_deg
    assert report.tuned_feedback_ratio == pytest.approx(modes["feedback_tuned"].tracking_mae_deg
                                                        / modes["feedback_only_tuned"].tracking_mae_deg)
    summary = RunDir(ks_run).read_summary()  # the end of training measures the same epochs
    assert summary.feedback_gain_tuned == modes["feedback_tuned"].feedback_gain
    assert summary.tracking_feedback_tuned_deg == pytest.approx(modes["feedback_tuned"].tracking_mae_deg)
    assert summary.tracking_feedback_only_tuned_deg == pytest.approx(modes["feedback_only_tuned"].tracking_mae_deg)
    assert summary.tuned_feedback_ratio == pytest.approx(report.tuned_feedback_ratio)
    table = "\n".join(modes_table(summary, report))
    assert "feedback_only_tuned" in table and "best K" in table
    assert "feedback_tuned" in "\n".join(modes_table(summary))


def test_a_summary_without_the_tuned_numbers_still_reads(ks_run, tmp_path):
    data = json.loads((ks_run / "summary.json").read_text())
    for key in TUNED_KEYS:
        del data[key]
    (tmp_path / "summary.json").write_text(json.dumps(data))
    summary = RunDir(tmp_path).read_summary()
    assert all(getattr(summary, key) is None for key in TUNED_KEYS)
    table = modes_table(summary)
    assert table and not any("tuned" in line for line in table)


def test_feedforward_has_no_feedback_and_no_context_a_constant_input(ks_run):
    run = load_run(ks_run)
    imitator = run.imitator
    n, c = run.spec.n_modules, len(run.targets.labels)
    assert set(TEST_MODES) == {"feedback", "feedforward", "no_context", "no_context_feedforward"}
    fb = imitator.imitate("feedback").u_fb.copy()
    assert np.abs(fb).sum() > 0
    log = imitator.imitate("feedforward")
    assert not log.u_fb.any()  # K = 0: u_fb is zero at every step
    np.testing.assert_array_equal(log.u, np.einsum("tji,tij->tj", log.lam_joint, log.u_mod))  # each joint by its limb's λ
    log = imitator.imitate("no_context")
    for i in range(n):
        np.testing.assert_array_equal(log.inputs[3 * i + RP, :, :c], 1.0 / c)
    both = imitator.imitate("no_context_feedforward")  # neither the label nor the feedback
    assert not both.u_fb.any()
    np.testing.assert_array_equal(both.p, log.p)  # the same recognised priors as no_context
    np.testing.assert_array_equal(both.inputs[RP, :, :c], log.inputs[RP, :, :c])
    log = imitator.imitate("feedback")
    assert log.inputs[RP, :, :c].max() == 1.0 and log.inputs[RP, :, :c].min() == 0.0  # the one-hot context
    with pytest.raises(ValueError, match="unknown mode"):
        imitator.imitate("magic")


def test_epoch_arguments_leave_training_bit_identical(ks_run):
    run = load_run(ks_run)
    w0 = run.imitator.weights.copy()
    plain = run.imitator.epoch(learn=True)
    plain = [a.copy() for a in plain]
    w1 = run.imitator.weights.copy()
    run.imitator.weights[:] = w0
    given = {"context": run.targets.context_signal()}
    if run.spec.feedback_gain_end is None:  # with the feedback fade an explicit K is a different epoch (no fade)
        given["feedback_gain"] = run.spec.feedback_gain
    explicit = run.imitator.epoch(learn=True, **given)
    for a, b in zip(plain, explicit):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(run.imitator.weights, w1)


def test_feedback_fade_applies_k_end_while_learning_and_full_k_at_test(tmp_path):
    config = load_config("ks", ["architecture.feedback_gain_end=0", "architecture.feedback_epochs=0.01"], epochs=3,
                         rrd=False)
    run = load_run(train(config, tmp_path / "fade", progress=False).dir)
    before = run.imitator.weights.copy()
    log = run.imitator.epoch(learn=True)  # K_e = e^(-300) K: no feedback reaches the robot
    assert np.abs(log.u_fb).max() < 1e-100
    assert not np.array_equal(before, run.imitator.weights)  # the inverse models' error keeps the full K
    assert np.abs(run.imitator.imitate("feedback").u_fb).sum() > 0
