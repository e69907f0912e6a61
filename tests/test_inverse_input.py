"""The inverse models' "change" input: what they are given, in training, in recognition and in the configs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _helpers import two_joint_targets

from dance.core.errors import InputError
from imitation.architecture import INV, ArchitectureSpec, Imitator
from imitation.config import architecture_spec, load_config, resolve
from imitation.networks import NetShape, elman_forward
from imitation.recognition import _evidence
from imitation.targets import Targets, load_targets
from sim.robot import Robot

STEPS = 20
DT = 0.05


def _problem() -> tuple[Targets, ArchitectureSpec]:
    targets = two_joint_targets(STEPS)
    spec = ArchitectureSpec(
        n_modules=2, n_joints=2, n_contexts=2, forward=NetShape(4, 3, 2), inverse=NetShape(4, 3, 2),
        rp=NetShape(2, 2, 1), variant="anneal", feedback_gain=3.0, output_gain=2.5, rate_forward=0.3,
        rate_inverse=0.4, rate_rp=0.5, inverse_input="change", control_dt=DT,
    )
    return targets, spec


def test_change_input_is_the_one_step_speed_in_the_output_units():
    """In the real simulation the inverse models get [x_t, ((θ'_t − θ_t)/Δt / M + 1)/2]; "target" gets [x_t, x'_t]."""
    targets, spec = _problem()
    robot = Robot(targets.joints)
    for learn in (False, True):
        log = Imitator(spec, robot, targets, spec.init_weights(3)).epoch(learn=learn)
        speed = (targets.angles - log.theta[:STEPS]) / DT
        for i in range(spec.n_modules):
            inputs = log.inputs[3 * i + INV, :STEPS]
            np.testing.assert_allclose(inputs[:, :2], log.x[:STEPS])
            np.testing.assert_allclose(inputs[:, 2:], (speed / spec.output_gain + 1.0) / 2.0)
    assert np.abs(speed).max() > 0.1  # the robot is off its targets: the two inputs differ
    thesis = replace(spec, inverse_input="target")
    log = Imitator(thesis, robot, targets, thesis.init_weights(3)).epoch(learn=False)
    np.testing.assert_allclose(log.inputs[INV, :STEPS, 2:], robot.scale(targets.angles))


def test_recognition_gives_the_inverse_models_the_same_input():
    """`dance recognize` asks each inverse model for the command d_t → d_t+1 with the input it was trained on."""
    targets, spec = _problem()
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(7))
    demo = np.vstack([imitator.robot.scale(targets.initial)[None, :], imitator.robot.scale(targets.angles)])
    span = imitator._plant.span
    nets = spec.net_table()
    off, n_in, n_hid, n_out = nets[INV]
    results = []
    for change in (True, False):
        sq = [np.zeros((STEPS, 2, 1)) for _ in range(4)]  # one group of both joints
        _evidence(imitator.weights, nets, np.array([True, True]), spec.output_gain, demo, span, DT, *sq, change, 1.0, -1,
                  np.zeros(2, dtype=np.int64))
        results.append(sq[1])  # the inverse models' squared errors
        # step 0 of module 0 by hand (memories start cleared)
        second = ((demo[1] - demo[0]) * span / DT / spec.output_gain + 1) / 2 if change else demo[1]
        h, y = np.empty(n_hid), np.empty(n_out)
        elman_forward(imitator.weights, off, n_in, n_hid, n_out, np.concatenate([demo[0], second]), np.zeros(n_hid), h, y)
        v = (demo[1] - demo[0]) * span / DT
        assert sq[1][0, 0] == pytest.approx(np.sum((spec.output_gain * (2 * y - 1) - v) ** 2))
    assert not np.allclose(results[0], results[1])


def test_inverse_input_in_the_configs():
    """Unknown values are refused naming the key; the shipped experiments use the change, the *-thesis ones the target."""
    with pytest.raises(InputError, match="architecture.inverse_input"):
        load_config("ks", ["architecture.inverse_input=velocity"])
    for name, sets, expected in (("ks", [], "change"), ("cheerleader", [], "change"), ("ks-thesis", [], "target"),
                                 ("cheerleader-thesis", [], "target"),
                                 ("ks", ["architecture.inverse_input=target", "architecture.inverse_skip=false"], "target")):
        config = load_config(name, sets)
        targets = load_targets(config)
        spec = architecture_spec(resolve(config, targets), targets)
        assert (spec.inverse_input, spec.control_dt) == (expected, 0.05), name


def test_recognition_uses_the_inverse_models_direct_weights():
    """With ``inverse_skip`` recognition's command for d_0 → d_1 is the network's output moved by the direct weight."""
    from imitation.networks import add_direct

    targets, spec = _problem()
    spec = replace(spec, inverse_skip=True)
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(7))
    skip = spec.n_net_params - spec.n_skip
    imitator.weights[skip:spec.n_net_params] = np.linspace(-2.0, 3.0, spec.n_skip)
    demo = np.vstack([imitator.robot.scale(targets.initial)[None, :], imitator.robot.scale(targets.angles)])
    span, nets = imitator._plant.span, spec.net_table()
    sq = {s: [np.zeros((STEPS, spec.n_modules, 1)) for _ in range(4)] for s in (skip, -1)}  # one group
    for s, out in sq.items():
        _evidence(imitator.weights, nets, np.array([True, True]), spec.output_gain, demo, span, DT, *out, True, 1.0, s,
                  np.zeros(demo.shape[1], dtype=np.int64))
    off, n_in, n_hid, n_out = nets[INV]
    second = ((demo[1] - demo[0]) * span / DT / spec.output_gain + 1) / 2
    x, h, y = np.concatenate([demo[0], second]), np.empty(n_hid), np.empty(n_out)
    elman_forward(imitator.weights, off, n_in, n_hid, n_out, x, np.zeros(n_hid), h, y)
    add_direct(imitator.weights, skip, x, 2, y, 2)
    v = (demo[1] - demo[0]) * span / DT
    assert sq[skip][1][0, 0] == pytest.approx(np.sum((spec.output_gain * (2 * y - 1) - v) ** 2))
    assert not np.allclose(sq[skip][1], sq[-1][1])
