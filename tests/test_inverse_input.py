"""The inverse models' "change" input: what they are given, in training, in recognition and in the configs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _helpers import two_joint_targets

from dance.core.errors import InputError
from imitation.architecture import INV, ArchitectureSpec, Imitator
from imitation.config import architecture_spec, load_config, resolve
from imitation.networks import NetShape, elman_forward, n_params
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
        # networks without memory, so that step 0 has a cleared context (with memory they settle first)
        _evidence(imitator.weights, nets, np.array([False, False]), spec.output_gain, demo, span, DT, *sq, change, 1.0, -1,
                  np.zeros(2, dtype=np.int64), -1)
        results.append(sq[1])  # the inverse models' squared errors
        # step 0 of module 0 by hand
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
                                 ("ks", ["architecture.inverse_input=target", "architecture.inverse_skip=false",
                                         "architecture.skip_sharing=own", "architecture.skip_shared_epochs=0"], "target")):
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
    for s, out in sq.items():  # without memory: step 0 has a cleared context
        _evidence(imitator.weights, nets, np.array([False, False]), spec.output_gain, demo, span, DT, *out, True, 1.0, s,
                  np.zeros(demo.shape[1], dtype=np.int64), -1)
    off, n_in, n_hid, n_out = nets[INV]
    second = ((demo[1] - demo[0]) * span / DT / spec.output_gain + 1) / 2
    x, h, y = np.concatenate([demo[0], second]), np.empty(n_hid), np.empty(n_out)
    elman_forward(imitator.weights, off, n_in, n_hid, n_out, x, np.zeros(n_hid), h, y)
    add_direct(imitator.weights, skip, x, 2, y, 2)
    v = (demo[1] - demo[0]) * span / DT
    assert sq[skip][1][0, 0] == pytest.approx(np.sum((spec.output_gain * (2 * y - 1) - v) ** 2))
    assert not np.allclose(sq[skip][1], sq[-1][1])


def test_shared_direct_weights_are_one_set_that_every_module_uses_and_learns():
    """``skip_sharing``: "shared" is J direct weights, the same s_j in every module's command and in
    recognition, moved by every module's learning; "both" adds them to each module's own; with one module
    "shared" is the per-module layout bit for bit."""
    targets, spec = _problem()
    spec = replace(spec, inverse_skip=True)
    shared, both = replace(spec, skip_sharing="shared"), replace(spec, skip_sharing="both")
    assert (spec.n_skip, shared.n_skip, both.n_skip) == (4, 2, 6)
    assert (shared.skip_offset, shared.shared_skip_offset) == (-1, shared.n_net_params - 2)
    assert (both.skip_offset, both.shared_skip_offset) == (both.n_net_params - 6, both.n_net_params - 2)
    robot = Robot(targets.joints)
    for kind in (shared, both):
        imitator = Imitator(kind, robot, targets, kind.init_weights(5))
        nets = kind.net_table()
        # module 1's inverse network made module 0's: with one shared s both propose the same command
        (off0, n_in, n_hid, n_out), (off1, *_) = nets[INV], nets[3 + INV]
        size = n_params(NetShape(n_in, n_hid, n_out))
        imitator.weights[off1:off1 + size] = imitator.weights[off0:off0 + size]
        imitator.weights[kind.shared_skip_offset:kind.n_net_params] = (1.5, -0.7)
        log = imitator.epoch(learn=False)
        np.testing.assert_array_equal(log.u_mod[:, 0], log.u_mod[:, 1])
        _, inv = imitator.demonstration_evidence()
        np.testing.assert_allclose(inv[:, 0], inv[:, 1])
        if kind is both:  # each module's own weights on top of the shared ones part them again
            imitator.weights[kind.skip_offset:kind.skip_offset + 2] = (0.8, 0.8)
            log = imitator.epoch(learn=False)
            assert not np.allclose(log.u_mod[:, 0], log.u_mod[:, 1])
        # learning moves the shared weights from 0
        fresh = Imitator(kind, robot, targets, kind.init_weights(5))
        fresh.epoch(learn=True)
        assert np.all(fresh.weights[kind.shared_skip_offset:kind.n_net_params] != 0.0)
    # one module: the same layout and the same learning as its own direct weights
    one, one_shared = replace(spec, n_modules=1), replace(spec, n_modules=1, skip_sharing="shared")
    a = Imitator(one, robot, targets, one.init_weights(2))
    b = Imitator(one_shared, robot, targets, one_shared.init_weights(2))
    for _ in range(2):
        a.epoch(learn=True)
        b.epoch(learn=True)
    np.testing.assert_array_equal(a.weights, b.weights)
    with pytest.raises(ValueError, match="unknown skip sharing"):
        replace(spec, skip_sharing="all").iparams()
    with pytest.raises(InputError, match="architecture.skip_sharing"):
        load_config("ks", ["architecture.inverse_skip=false", "architecture.skip_sharing=shared"])
    with pytest.raises(InputError, match="architecture.skip_sharing"):
        load_config("ks", ["architecture.skip_sharing=everyone"])


def test_the_shared_direct_weights_fade_out_of_learning():
    """``skip_shared_epochs`` τ_s: the shared set learns at δ e^(−e/τ_s) — as without the fade in the
    first epoch, not at all long after it — while each module's own set keeps learning."""
    targets, spec = _problem()
    both = replace(spec, inverse_skip=True, skip_sharing="both", variant="anneal")
    faded = replace(both, skip_shared_epochs=10.0)
    robot = Robot(targets.joints)
    shared = slice(both.shared_skip_offset, both.n_net_params)
    own = slice(both.skip_offset, both.shared_skip_offset)
    a, b = Imitator(both, robot, targets, both.init_weights(4)), Imitator(faded, robot, targets, faded.init_weights(4))
    a.epoch(learn=True)
    b.epoch(learn=True)
    np.testing.assert_array_equal(a.weights, b.weights)  # e = 0: e^0 = 1
    state = faded.n_net_params  # the epoch count e
    late = Imitator(faded, robot, targets, faded.init_weights(4))
    late.weights[state] = 1000.0
    before = late.weights.copy()
    late.epoch(learn=True)
    np.testing.assert_allclose(late.weights[shared], before[shared], atol=1e-12)
    assert not np.allclose(late.weights[own], before[own])
    with pytest.raises(InputError, match="architecture.skip_shared_epochs.*set it to 0"):
        load_config("ks", ["architecture.skip_sharing=own"])  # the shipped fade needs a shared set
    for sets, tau in (([], 100.0), (["architecture.skip_shared_epochs=1000"], 1000.0)):
        config = load_config("ks", sets)
        t = load_targets(config)
        spec = architecture_spec(resolve(config, t), t)
        assert (spec.skip_sharing, spec.skip_shared_epochs) == ("both", tau)
