"""Responsibilities per joint group (``[architecture] responsibility_groups``): one module per limb at once."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from _helpers import dance_command, dance_env
from click.testing import CliRunner

from dance.cli import main
from dance.core.errors import InputError
from imitation.architecture import Imitator
from imitation.composite import limb_composites
from imitation.config import architecture_spec, joint_groups, load_config
from imitation.curriculum import composite_targets
from imitation.metrics import epoch_mode_numbers
from imitation.targets import Targets, load_targets
from imitation.trainer import load_run, train

LIMBS = (0, 1, 2, 3)  # Ks' joints r_shoulder_x, l_shoulder_x, r_hip_y, l_hip_y: one limb each
BOTH_KS = [1, 0, 1, 0]  # the right limbs do the right K (movement 1) while the left ones do the left K


@pytest.fixture(scope="module")
def ks_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("groups") / "ks"
    train(load_config("ks", epochs=300, rrd=False), out, progress=False)
    return load_run(out)


def _grouped(run, groups) -> Imitator:
    """The run's weights acting with other joint groups (the weights do not depend on them)."""
    return Imitator(replace(run.spec, joint_groups=groups), run.imitator.robot, run.targets, run.imitator.weights.copy())


def _composite_feedforward(imitator: Imitator, composite) -> float:
    priors = imitator.recognised_group_priors(targets=composite)
    log = imitator.epoch(learn=False, feedback_gain=0.0, context=imitator.constant_context(composite), prior=priors,
                         targets=composite)
    return epoch_mode_numbers(log, composite)["tracking_mae_deg"]


def test_a_limb_per_module_tracks_a_composite_no_module_saw_whole(ks_run):
    """Both Ks at once (each side its own K): one λ for the body gives the whole robot one module and
    the other side goes untracked; a λ per limb, each recognised from that limb's errors, gives each
    side its own module."""
    composite = composite_targets(ks_run.targets, LIMBS, BOTH_KS)
    assert composite.steps == 60 and composite.name == "ks composite"
    left, right = ks_run.targets.angles[:60], ks_run.targets.angles[60:]
    np.testing.assert_array_equal(composite.angles[:, [1, 3]], left[:, [1, 3]])
    np.testing.assert_array_equal(composite.angles[:, [0, 2]], right[:, [0, 2]])
    body, limbs = _grouped(ks_run, ()), _grouped(ks_run, LIMBS)
    priors = limbs.recognised_group_priors(targets=composite)
    assert priors.shape == (60, 4, 2)
    np.testing.assert_allclose(priors.sum(axis=2), 1.0)
    owner = priors[20:50].mean(axis=0).argmax(axis=1)  # mid-movement, the module each limb is given
    assert owner[0] == owner[2] != owner[1] == owner[3]  # the right limbs one module, the left ones the other
    # 0.67× after these 300 epochs, where the modules' servos are still one (skip_sharing), 0.17× after the 4000
    assert _composite_feedforward(limbs, composite) < 0.75 * _composite_feedforward(body, composite)
    # with one group the per-group priors are the body's recognition
    np.testing.assert_allclose(body.recognised_group_priors()[:, 0], body.recognised_priors())


def test_grouped_log_mixes_each_joint_by_its_groups_lambda(ks_run):
    limbs = _grouped(ks_run, LIMBS)
    composite = composite_targets(ks_run.targets, LIMBS, BOTH_KS)
    log = limbs.epoch(learn=False, context=limbs.constant_context(composite),
                      prior=limbs.recognised_group_priors(targets=composite), targets=composite)
    mixed = log.u_fb[:-1] + np.einsum("tjn,tnj->tj", log.lam_joint, log.u_mod)
    np.testing.assert_allclose(log.u, mixed, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(log.lam, log.lam_joint.mean(axis=1), rtol=1e-12)
    body = _grouped(ks_run, ()).imitate("feedback")  # one group: every joint has λ_t
    np.testing.assert_array_equal(body.lam_joint, np.repeat(body.lam[:, None, :], 4, axis=1))


def test_config_groups_the_joints_by_limb_and_trains(tmp_path):
    config = load_config("cheerleader", ["architecture.responsibility_groups=limbs", "run.rrd=false"], epochs=3)
    targets = load_targets(config)
    spec = architecture_spec(config, targets)
    # r_shoulder_x, r_shoulder_y, l_shoulder_x, l_shoulder_y, r_hip_x, r_hip_y, l_hip_x
    assert spec.joint_groups == (0, 0, 1, 1, 2, 2, 3) and spec.n_groups == 4
    assert joint_groups(targets.joints, "joints") == tuple(range(7)) and joint_groups(targets.joints, "body") == ()
    result = train(config, tmp_path / "run", progress=False)
    run = load_run(result.dir)
    assert run.spec.joint_groups == spec.joint_groups
    log = run.imitator.imitate("no_context")  # the body's recognised priors, each limb's own likelihood
    assert not np.allclose(log.lam_joint[:, 0], log.lam_joint[:, 6])


def test_a_wrong_grouping_is_one_error_line(tmp_path):
    with pytest.raises(InputError, match="responsibility_groups"):
        load_config("ks", ["architecture.responsibility_groups=arms"])
    proc = subprocess.run(dance_command("train", "ks", "--set", "architecture.responsibility_groups=arms",
                                        "--out", tmp_path / "o"), env=dance_env(), capture_output=True, text=True)
    assert proc.returncode == 2 and not (tmp_path / "o").exists()
    assert proc.stderr.count("\n") == 1 and "body, limbs, joints" in proc.stderr
    with pytest.raises(ValueError, match="parts"):
        composite_targets(load_targets(load_config("ks")), LIMBS, [0, 1, 2, 0])


def test_dance_compose_writes_every_composite_beside_the_baselines(ks_run, tmp_path):
    proc = CliRunner().invoke(main, ["compose", str(ks_run.files.path), "--out", str(tmp_path / "c")])
    assert proc.exit_code == 0, proc.output
    report = json.loads((tmp_path / "c" / "composites.json").read_text())
    assert sorted(report["composites"]) == ["arms left K + legs right K", "arms right K + legs left K"]
    assert report["composites"]["arms left K + legs right K"] == {"r_arm": "left K", "l_arm": "left K",
                                                                  "r_leg": "right K", "l_leg": "right K"}
    table = pd.read_csv(tmp_path / "c" / "composites.csv")
    assert len(table) == 2 * (2 * 2 + 2)  # body and groups in two modes, two baselines
    ff = table[table["mode"] == "no_context_feedforward"].set_index(["composite", "responsibilities"])
    for name in report["composites"]:  # a module per limb, recognised per limb, against one for the body
        assert ff.loc[(name, "groups"), "tracking_mae_deg"] < 0.75 * ff.loc[(name, "body"), "tracking_mae_deg"]
        assert ff.loc[(name, "groups"), "owner_share"] > ff.loc[(name, "body"), "owner_share"]
    assert report["medians"]["groups"]["no_context_feedforward"] == pytest.approx(
        ff.xs("groups", level=1)["tracking_mae_deg"].median(), rel=1e-5)
    assert "P controller" in proc.stdout and "wrote" in proc.stdout
    bad = CliRunner().invoke(main, ["compose", str(ks_run.files.path), "--groups", "body", "--out", str(tmp_path / "d")])
    assert bad.exit_code == 2 and not (tmp_path / "d").exists()


def test_a_repeated_movement_makes_one_composite_per_pair_of_movements():
    """A dance that performs its movements again (the tennis serve's five serves) gives one composite
    per ordered pair of distinct movements, each from its first performance."""
    joints = ("r_shoulder_x", "l_shoulder_x")
    angles = np.arange(12.0).reshape(6, 2)
    targets = Targets("rep", joints, angles, np.zeros(2), np.array([0, 0, 1, 1, 0, 0]), ("A", "B"))
    made = limb_composites(targets)
    assert [(name, parts) for name, _, parts in made] == [("right A + left B", [0, 1]), ("right B + left A", [1, 0])]
    composite = composite_targets(targets, made[0][1], made[0][2])
    np.testing.assert_array_equal(composite.angles, [[0.0, 5.0], [2.0, 7.0]])  # A's first steps beside B's
    np.testing.assert_array_equal(composite.initial, [0.0, angles[1, 1]])  # each joint from where its movement began
    assert limb_composites(Targets("one", joints, angles, np.zeros(2), np.zeros(6, dtype=np.int64), ("A",))) == []
