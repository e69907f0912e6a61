"""Motor babbling: the inverse models learn the real plant's inverse before imitation, and nothing else changes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _helpers import two_joint_targets

from dance.core.errors import InputError
from imitation.architecture import FWD, INV, RP, ArchitectureSpec, Imitator
from imitation.babble import babble, babble_movements
from imitation.config import load_config
from imitation.networks import NetShape
from imitation.targets import Targets
from sim.robot import Robot

STEPS = 40


def _problem(inverse_input: str = "change") -> tuple[Targets, ArchitectureSpec]:
    targets = two_joint_targets(STEPS)
    spec = ArchitectureSpec(
        n_modules=2, n_joints=2, n_contexts=2, forward=NetShape(4, 4, 2), inverse=NetShape(4, 4, 2),
        rp=NetShape(2, 2, 1), variant="anneal", feedback_gain=3.0, output_gain=2.5, rate_inverse=0.1,
        inverse_input=inverse_input, control_dt=0.05,
    )
    return targets, spec


def _feedforward_error_deg(imitator: Imitator) -> float:
    log = imitator.imitate("feedforward")
    return float(np.degrees(np.abs(log.theta[1:] - imitator.targets.angles)).mean())


def test_babbling_alone_teaches_the_inverse_models_to_track():
    """After babbling, before any imitation, the inverse models alone (K = 0) follow a movement they never saw."""
    targets, spec = _problem()
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(0))
    untrained = _feedforward_error_deg(imitator)
    report = babble(imitator, epochs=20, sequences=20, seed=0)
    assert all(a < 0.6 * b for a, b in zip(report.error_after, report.error_before))
    babbled = _feedforward_error_deg(imitator)
    assert babbled < 0.25 * untrained, (babbled, untrained)


def test_babbling_is_seeded_and_changes_only_the_inverse_models():
    targets, spec = _problem()
    w0 = spec.init_weights(1)
    runs = []
    for seed in (5, 5, 6):
        imitator = Imitator(spec, Robot(targets.joints), targets, w0.copy())
        babble(imitator, epochs=2, sequences=3, seed=seed)
        runs.append(imitator.weights.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])
    nets = spec.net_table()
    for i in range(spec.n_modules):
        for kind in (FWD, RP):
            off, n_in, n_hid, n_out = nets[3 * i + kind]
            size = n_hid * (n_in + n_hid + 1) + n_out * (n_hid + 1)
            np.testing.assert_array_equal(runs[0][off:off + size], w0[off:off + size])
        off = nets[3 * i + INV, 0]
        assert not np.array_equal(runs[0][off:off + 8], w0[off:off + 8])
    state = spec.n_params - spec.n_state
    np.testing.assert_array_equal(runs[0][state:], w0[state:])  # usages and epoch count untouched
    imitator = Imitator(spec, Robot(targets.joints), targets, w0.copy())
    assert babble(imitator, epochs=0, sequences=3, seed=5).epochs == 0
    np.testing.assert_array_equal(imitator.weights, w0)
    with pytest.raises(ValueError, match="babbling needs"):
        babble(imitator, epochs=-1, sequences=3, seed=5)


def test_babbling_movements_are_the_real_robot_within_range_and_speed():
    robot = Robot(("r_shoulder_x", "r_elbow_x"))
    lower, upper = np.array([-1.0, 0.2]), np.array([0.0, 1.2])
    theta, command = babble_movements(robot, np.array([-0.5, 0.6]), lower, upper, 30, 4, 2.0,
                                      np.random.default_rng(0))
    assert theta.shape == (4, 31, 2) and command.shape == (4, 30, 2)
    assert np.abs(command).max() <= 2.0 + 1e-12 and np.abs(command).max() > 1.0
    robot.reset(theta[2, 0])
    for t in range(30):  # replaying the commands on a fresh robot gives the same angles: the real plant
        np.testing.assert_allclose(robot.step(command[2, t]), theta[2, t + 1], atol=1e-9)
    speed = np.abs(np.diff(theta, axis=1)) / robot.control_dt
    assert speed.max() < 1.5 * 2.0  # the servos follow the clipped command (with their own overshoot)


def test_babbling_settings_are_checked_and_shipped():
    for bad in ("architecture.babble_epochs=-1", "architecture.babble_sequences=0"):
        with pytest.raises(InputError, match=bad.split("=")[0].split(".")[1]):
            load_config("ks", [bad])
    for name in ("ks", "cheerleader", "ymca", "ks-unequal"):  # the direct weights replaced the babbling
        architecture = load_config(name).architecture
        assert architecture.babble_epochs == 0 and architecture.inverse_skip, name
    for name in ("ks-thesis", "ymca-thesis"):
        architecture = load_config(name).architecture
        assert architecture.babble_epochs == 0 and not architecture.inverse_skip, name
    assert replace(load_config("ks").architecture, babble_epochs=0).babble_epochs == 0


def test_training_babbles_before_its_first_epoch(tmp_path):
    """`dance train` babbles when the config asks: the first epochs already need far less feedback."""
    from imitation.trainer import train

    def first_epochs(sets):
        config = load_config("ks", ["run.rrd=false", "architecture.inverse_skip=false",
                                    "architecture.skip_sharing=own", "architecture.skip_shared_epochs=0", *sets], epochs=3)
        return train(config, tmp_path / str(len(sets)), progress=False).summary.feedback_ratio_first10

    babbled, from_scratch = first_epochs(["architecture.babble_epochs=3"]), first_epochs([])
    assert babbled < 0.5 * from_scratch, (babbled, from_scratch)


@pytest.mark.parametrize("inverse_input,headroom,skip", [("change", 1.0, False), ("target", 1.0, False),
                                                        ("change", 1.5, False), ("change", 1.0, True)])
def test_loop_gain_is_the_commands_answer_to_a_moved_target(inverse_input, headroom, skip):
    """∂u/∂v* as `loop_gains` computes it is what the real epoch's command does when one target moves."""
    from imitation.loop_gain import loop_gains

    targets, spec = _problem(inverse_input)
    spec = replace(spec, n_modules=1, output_headroom=headroom, inverse_skip=skip)  # λ = 1: the one module's
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(2))
    if skip:
        imitator.weights[spec.n_net_params - spec.n_skip:spec.n_net_params] = (1.5, -0.7)
    log = imitator.imitate("feedforward")
    gains, u = loop_gains(imitator, log), log.u.copy()
    t, delta = 12, 1e-5
    for j in range(2):
        moved = targets.angles.copy()
        moved[t, j] += delta
        answer = imitator.imitate("feedforward", replace(targets, angles=moved)).u[t, j] - u[t, j]
        assert answer / (delta / spec.control_dt) == pytest.approx(gains[t, j], rel=1e-3, abs=1e-9)
    assert np.abs(gains[t]).min() > 1e-5  # not 0 ≈ 0


def test_babbling_raises_the_loop_gain_towards_one():
    from imitation.loop_gain import loop_gains

    targets, spec = _problem()
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(0))
    before = np.median(loop_gains(imitator, imitator.imitate("feedforward")), axis=0)
    babble(imitator, epochs=20, sequences=20, seed=0)
    after = np.median(loop_gains(imitator, imitator.imitate("feedforward")), axis=0)
    assert np.all((after > 0.25) & (after < 2.5)), after
    assert np.all(np.abs(before) < 0.5 * after), (before, after)


def test_headroom_lets_a_module_saturate_and_keeps_its_commands_in_range():
    """With H > 1 a babbled inverse model reaches ±M inside the sigmoid's range at a jump; never beyond ±M."""
    targets, spec = _problem()
    half = STEPS // 2
    jumped = targets.angles.copy()
    jumped[half:] = targets.angles[: STEPS - half]  # back to the start: +0.24 rad on joint 0, 4.9 rad/s > M
    peaks = {}
    for headroom in (1.0, 1.5):
        h_spec = replace(spec, output_headroom=headroom)
        imitator = Imitator(h_spec, Robot(targets.joints), targets, h_spec.init_weights(0))
        babble(imitator, epochs=20, sequences=20, seed=0)
        log = imitator.imitate("feedforward", replace(targets, angles=jumped))
        assert np.abs(log.u_mod).max() <= spec.output_gain + 1e-12
        peaks[headroom] = log.u[half, 0]
    assert peaks[1.5] > 0.99 * spec.output_gain, peaks  # at the limit, as a servo would be
    assert peaks[1.0] < 0.95 * spec.output_gain, peaks  # the sigmoid's asymptote is not reached


def test_headroom_one_is_the_thesis_command():
    targets, spec = _problem()
    w = spec.init_weights(3)
    logs = [Imitator(s, Robot(targets.joints), targets, w.copy()).imitate("feedforward").u.copy()
            for s in (spec, replace(spec, output_headroom=1.0))]
    np.testing.assert_array_equal(*logs)
    with pytest.raises(InputError, match="output_headroom"):
        load_config("ks", ["architecture.output_headroom=0.5"])


def test_direct_weights_learn_the_servo_part_of_the_plant_inverse():
    """``inverse_skip``: J weights per module after the networks, 0 at the start (the thesis network), and
    babbling makes them positive — a faster change asks a larger command — with a closer fit than without."""
    targets, spec = _problem()
    plain = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(0))
    skip_spec = replace(spec, inverse_skip=True)
    direct = Imitator(skip_spec, Robot(targets.joints), targets, skip_spec.init_weights(0))
    assert skip_spec.n_params == spec.n_params + spec.n_modules * spec.n_joints
    block = slice(skip_spec.n_net_params - skip_spec.n_skip, skip_spec.n_net_params)
    np.testing.assert_array_equal(direct.weights[block], 0.0)
    np.testing.assert_allclose(direct.imitate("feedforward").u, plain.imitate("feedforward").u, rtol=1e-12, atol=1e-14)
    fit_plain = babble(plain, epochs=20, sequences=20, seed=0).error_after
    fit_direct = babble(direct, epochs=20, sequences=20, seed=0).error_after
    assert np.all(direct.weights[block] > 1.0), direct.weights[block]
    assert max(fit_direct) < 0.8 * min(fit_plain), (fit_direct, fit_plain)


def test_direct_weights_need_the_change_input():
    with pytest.raises(InputError, match="inverse_skip needs inverse_input"):
        load_config("ks-thesis", ["architecture.inverse_skip=true"])
    assert load_config("ks", ["architecture.inverse_skip=true"]).architecture.inverse_skip
