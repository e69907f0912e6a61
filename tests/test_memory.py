"""Which networks keep an Elman memory (``[architecture] memory``): feedforward nets see no past."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _helpers import unpack_elman, weight_offsets
from reference_epoch import reference_epochs

from dance.core.errors import InputError
from imitation.architecture import FWD, INV, NETWORK_KINDS, RP, ArchitectureSpec, Imitator
from imitation.config import architecture_spec, load_config
from imitation.networks import NetShape, elman_forward, n_params
from imitation.targets import Targets, load_targets
from sim.robot import Robot

REPO = Path(__file__).resolve().parents[1]
KINDS = {FWD: "forward", INV: "inverse", RP: "rp"}


def _problem(variant: str = "anneal", memory=NETWORK_KINDS, depth: int = 3, steps: int = 25):
    joints = ("r_shoulder_x", "r_elbow_x")
    t = np.arange(steps)
    angles = np.stack([-0.5 + 0.4 * np.sin(t / 6.0), 0.6 + 0.3 * np.sin(t / 4.0)], axis=1)
    context = (t >= steps // 2).astype(np.int64)
    targets = Targets("toy", joints, angles, np.array([-0.5, 0.6]), context, ("a", "b"))
    spec = ArchitectureSpec(
        n_modules=2, n_joints=2, n_contexts=2, forward=NetShape(4, 3, 2), inverse=NetShape(4, 2, 2),
        rp=NetShape(2, 2, 1), variant=variant, feedback_gain=3.0, output_gain=2.5, sigma=0.15,
        error_proportion=4.0, rate_forward=0.3, rate_inverse=0.4, rate_rp=0.2, bptt_depth=depth,
        memory=tuple(memory),
    )
    return targets, spec


@pytest.mark.parametrize("memory", [(), ("inverse",), ("forward", "rp")])
def test_memoryless_epochs_equal_the_numpy_reference(memory):
    """Truncated BPTT of depth 3 with some kinds feedforward: the compiled epochs equal the oracle."""
    targets, spec = _problem(memory=memory)
    w0 = spec.init_weights(3)
    imitator = Imitator(spec, Robot(targets.joints), targets, w0.copy())
    logs = [(imitator.epoch(learn=True).lam.copy(), imitator.log.u.copy()) for _ in range(2)]
    w_ref = w0.copy()
    ref = reference_epochs(spec, targets, w_ref, 2)
    for (lam, u), r in zip(logs, ref, strict=True):
        np.testing.assert_allclose(lam, r["lam"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(u, r["u"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(imitator.weights, w_ref, rtol=1e-9, atol=1e-12)


def test_without_memory_each_output_depends_only_on_its_step_input():
    """memory = []: every network's output at step t is that of a fresh network on step t's input,
    so a constant input gives the same prior at every step; W_ctx is never learnt."""
    targets, spec = _problem(memory=())
    w0 = spec.init_weights(4)
    imitator = Imitator(spec, Robot(targets.joints), targets, w0.copy())
    for _ in range(3):
        imitator.epoch(learn=True)
    log = imitator.epoch(learn=False, context=imitator.constant_context())
    nets, w = spec.net_table(), imitator.weights
    for k in range(nets.shape[0]):
        off, n_in, n_hid, n_out = nets[k]
        h, y = np.empty(n_hid), np.empty(n_out)
        for t in range(targets.steps):
            elman_forward(w, off, n_in, n_hid, n_out, log.inputs[k, t, :n_in].copy(), np.zeros(n_hid), h, y)
            np.testing.assert_array_equal(log.outputs[k, t, :n_out], y)
    assert np.ptp(log.p, axis=0).max() == 0.0  # the same input at every step, the same prior
    offs = weight_offsets(spec)
    changed = imitator.weights[:spec.n_net_params] != w0[:spec.n_net_params]
    for (i, kind), off in offs.items():
        shape = spec.shape(kind)
        block = unpack_elman(changed[off:off + n_params(shape)], shape)
        assert not block[1].any(), f"W_ctx of module {i} {KINDS[kind]} changed"
        assert block[0].any() and block[3].any()  # W_in and W_out learnt


def test_with_memory_a_constant_input_can_give_changing_priors():
    """The control of the test above: with the predictors' memory the same input need not give the same p."""
    targets, spec = _problem(memory=NETWORK_KINDS)
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(4))
    log = imitator.epoch(learn=False, context=imitator.constant_context())
    assert np.ptp(log.p, axis=0).max() > 0.0


@pytest.mark.parametrize("variant,fingerprint", [
    # made with the code before `memory` existed: sum of the weights, Σ_q q·w_q, Σ u and Σ p of the 3rd epoch
    ("thesis", (0.10292938541801333, 199.52512983881815, 2.055893953746655, 25.300939192584448)),
    ("anneal", (2.9627727436077995, 547.6830011818132, 2.163151590964066, 24.915572656708395)),
])
def test_default_memory_is_every_network_as_before(variant, fingerprint):
    """The default (all three kinds, as the thesis) learns exactly as the architecture without the option did."""
    targets, spec = _problem(variant, depth=2)
    assert spec.memory == NETWORK_KINDS == ArchitectureSpec(2, 2, 2, spec.forward, spec.inverse, spec.rp).memory
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(3))
    for _ in range(3):
        log = imitator.epoch(learn=True)
    w = imitator.weights
    got = (w.sum(), w @ np.arange(w.size), log.u.sum(), log.p.sum())
    np.testing.assert_allclose(got, fingerprint, rtol=1e-12, atol=0)


def test_memory_is_read_from_the_config_and_set():
    assert load_config("ks").architecture.memory == ("forward", "inverse")  # shipped: predictors without memory
    assert load_config("ks-thesis").architecture.memory == NETWORK_KINDS
    config = load_config("ks", ['architecture.memory=["forward", "inverse"]'])
    assert architecture_spec(config, load_targets(config)).memory == ("forward", "inverse")
    assert load_config("ks", ["architecture.memory=inverse,rp"]).architecture.memory == ("inverse", "rp")
    assert load_config("ks", ["architecture.memory=[]"]).architecture.memory == ()
    spec = architecture_spec(load_config("ks", ["architecture.memory=[]"]), load_targets(load_config("ks")))
    with pytest.raises(ValueError, match="unknown network kinds"):
        replace(spec, memory=("brain",)).iparams()


@pytest.mark.parametrize("setting,message", [
    ('architecture.memory=["forward", "brain"]',
     "--set: architecture.memory has unknown network kind 'brain'; kinds are: forward, inverse, rp"),
    ("architecture.memory=rp,rp", "--set: architecture.memory lists a network kind twice"),
    ("architecture.memory=[rp]", "--set: architecture.memory must be a list of network kinds, got '[rp]'"),
])
def test_bad_memory_settings_are_one_line_errors(setting, message):
    with pytest.raises(InputError) as err:
        load_config("ks", [setting])
    assert str(err.value) == message


def test_bad_memory_kind_in_a_file_names_its_line(tmp_path):
    base = (REPO / "imitation" / "experiments" / "ks.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(base.replace('memory = ["forward", "inverse"]', 'memory = ["forward", "hippocampus"]', 1))
    with pytest.raises(InputError) as err:
        load_config(bad)
    line = bad.read_text().splitlines().index('memory = ["forward", "hippocampus"]') + 1
    assert str(err.value) == (f"{bad}:{line}: architecture.memory has unknown network kind 'hippocampus'; "
                              "kinds are: forward, inverse, rp")
