"""Motor noise at the joins: where it acts, how large, and the config keys that set it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dance.core.errors import InputError
from imitation.architecture import ArchitectureSpec, Imitator, join_window
from imitation.config import architecture_spec, derived_noise_sigma, load_config, resolve
from imitation.networks import NetShape
from imitation.targets import Targets, load_targets
from sim.robot import Robot

STEPS = 30
CHANGES = (10, 20)  # the movements a (0–9), b (10–19), a (20–29)


def _problem() -> tuple[Targets, ArchitectureSpec]:
    joints = ("r_shoulder_x", "r_elbow_x")
    t = np.arange(STEPS)
    angles = np.stack([-0.5 + 0.4 * np.sin(t / 6.0), 0.6 + 0.3 * np.sin(t / 4.0)], axis=1)
    context = np.array([0] * 10 + [1] * 10 + [0] * 10, dtype=np.int64)
    targets = Targets("toy", joints, angles, angles[0].copy(), context, ("a", "b"))
    spec = ArchitectureSpec(
        n_modules=2, n_joints=2, n_contexts=2, forward=NetShape(4, 3, 2), inverse=NetShape(4, 2, 2),
        rp=NetShape(2, 2, 1), variant="anneal", feedback_gain=3.0, output_gain=2.5, rate_forward=0.3,
        rate_inverse=0.4, rate_rp=0.5, noise_sigma=(0.8, 1.2), noise_window=3, noise_seed=5,
    )
    return targets, spec


def test_join_noise_is_zero_inside_movements_and_repeats_with_its_seed():
    """`noise_window`: ε_t ≠ 0 only on the first W steps after each join, the same draw for the same seed and epoch."""
    targets, spec = _problem()
    window = join_window(targets.context, spec.noise_window)
    at_joins = window >= 0
    assert np.flatnonzero(at_joins).tolist() == [10, 11, 12, 20, 21, 22]
    for hold in (False, True):
        noisy = replace(spec, noise_hold=hold)
        a, b = (Imitator(noisy, Robot(targets.joints), targets, noisy.init_weights(2)) for _ in range(2))
        eps = a._motor_noise(targets)
        np.testing.assert_array_equal(eps, b._motor_noise(targets))
        assert (eps[~at_joins] == 0).all() and (eps[at_joins] != 0).all()
        if hold:  # one push per join, held for its window
            np.testing.assert_array_equal(eps[10], eps[12])
            assert not np.array_equal(eps[10], eps[20])
        else:
            assert not np.array_equal(eps[10], eps[11])
    alone = replace(targets, context=np.zeros(STEPS, dtype=np.int64))  # one movement: no join, no noise
    held = replace(spec, noise_hold=True)
    assert not Imitator(held, Robot(targets.joints), alone, held.init_weights(2))._motor_noise(alone).any()
    windowed, everywhere = (Imitator(s, Robot(targets.joints), targets, s.init_weights(2))._motor_noise(targets)
                            for s in (spec, replace(spec, noise_window=0)))
    assert (everywhere != 0).all()
    np.testing.assert_array_equal(windowed, everywhere * at_joins[:, None])  # the window keeps the same draws


def test_join_noise_leaves_the_robot_alone_until_the_first_join():
    """In the real simulation a learning epoch with the join noise follows the noiseless one step for step up to the first join."""
    targets, spec = _problem()
    quiet = replace(spec, noise_sigma=())
    noisy_log, quiet_log = (Imitator(s, Robot(targets.joints), targets, s.init_weights(4)).epoch(learn=True).theta
                            for s in (spec, quiet))
    first = CHANGES[0]
    np.testing.assert_array_equal(noisy_log[: first + 1], quiet_log[: first + 1])
    assert np.abs(noisy_log[first + 1] - quiet_log[first + 1]).max() > 1e-4


def test_noise_scales_derived_from_the_demonstration():
    """"joins": c·s_j / Δt from the jumps between movements (≈ 0 on Ks); "speed": c × the RMS target speed."""
    targets, _ = _problem()
    config = load_config("ks", ["architecture.command_noise=2", "architecture.noise_scale=joins",
                                "architecture.noise_window=4"])
    ends, starts = targets.angles[[9, 19, 29]], targets.angles[[0, 10, 20]]
    jumps = np.array([starts[b] - ends[a] for a in range(3) for b in range(3) if a != b])
    expected = 2 * np.sqrt(np.mean(jumps ** 2, axis=0)) / 0.05
    np.testing.assert_allclose(derived_noise_sigma(targets, 0.05, config.architecture), expected)
    speed = replace(config.architecture, noise_scale="speed")
    steps = np.diff(np.vstack([targets.initial, targets.angles]), axis=0) / 0.05
    np.testing.assert_allclose(derived_noise_sigma(targets, 0.05, speed), 2 * np.sqrt(np.mean(steps ** 2, axis=0)))
    ks = load_targets(config)
    spec = architecture_spec(resolve(config, ks), ks)
    assert spec.noise_window == 4 and len(spec.noise_sigma) == 4
    assert 0 < max(spec.noise_sigma) < 0.5  # Ks' two movements begin and end in one pose: almost no join to cross


def test_join_noise_keys_are_checked():
    """A window is needed for `noise_hold`; "auto" has its own scale; the thesis adds no noise, the shipped Ks almost none."""
    for sets, key in ((["architecture.noise_hold=true"], "noise_hold"),
                      (["architecture.command_noise=auto", "architecture.noise_scale=speed"], "noise_scale")):
        with pytest.raises(InputError, match=f"architecture.{key}"):
            load_config("ks", sets)
    config = load_config("ks-thesis")
    assert derived_noise_sigma(load_targets(config), 0.05, config.architecture) == ()
    shipped = load_config("ks")  # the joins-sized noise: almost none on Ks, whose movements begin and end in one pose
    assert 0 < max(derived_noise_sigma(load_targets(shipped), 0.05, shipped.architecture)) < 0.05
