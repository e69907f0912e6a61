"""The variants of the responsibility scheme, the context controls and `dance compare` (issue 7)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from reference_epoch import reference_epochs

from dance.cli import main
from dance.core.errors import InputError
from imitation.analysis import ownership_table
from imitation.architecture import (
    VARIANTS,
    ArchitectureSpec,
    Imitator,
    epoch_sigma,
)
from imitation.compare import compare
from imitation.config import load_config
from imitation.networks import NetShape
from imitation.targets import Targets, load_targets
from imitation.trainer import load_run, train
from sim.robot import Robot

BEST = load_config("ks").architecture.variant
REPO = Path(__file__).resolve().parents[1]


def _problem(variant: str, learning: str = "online", rp_input: str = "context", steps: int = 24,
             ownership: float = 0.0, ownership_onset: float = 0.0, groups: tuple[int, ...] = (), **more):
    joints = ("r_shoulder_x", "r_elbow_x")
    t = np.arange(steps)
    angles = np.stack([-0.5 + 0.4 * np.sin(t / 6.0), 0.6 + 0.3 * np.sin(t / 4.0)], axis=1)
    context = (t >= steps // 2).astype(np.int64)
    targets = Targets("toy", joints, angles, np.array([-0.5, 0.6]), context, ("a", "b"))
    rp_in = 2 + (2 if rp_input == "context+state" else 0)
    spec = ArchitectureSpec(
        n_modules=3, n_joints=2, n_contexts=2, forward=NetShape(4, 3, 2), inverse=NetShape(4, 2, 2),
        rp=NetShape(rp_in, 2, 1), variant=variant, feedback_gain=3.0, output_gain=2.5, sigma=0.15,
        error_proportion=4.0, rate_forward=0.3, rate_inverse=0.4, rate_rp=0.5, learning=learning, rp_input=rp_input,
        balance=0.7, usage_rate=0.05, sigma_start=0.6, sigma_epochs=2.0, switch_prior=0.2, ownership=ownership,
        ownership_onset=ownership_onset, joint_groups=groups, **more,
    )
    return targets, spec


@pytest.mark.parametrize("variant,learning,rp_input,ownership,onset,groups,more", [
    *((v, "online", "context", 0.0, 0.0, (), {}) for v in VARIANTS if v != "thesis"),
    ("hmm", "batch", "context+state", 0.0, 0.0, (), {}),
    ("thesis", "batch", "context", 0.0, 0.0, (), {}),
    ("thesis", "online", "context", 2.5, 0.0, (), {}),
    ("anneal", "online", "context", 2.5, 0.0, (), {}),
    ("anneal", "online", "context", 2.5, 0.7, (), {}),
    ("anneal", "online", "context", 2.5, 0.0, (), {"ownership_exclusive": True}),
    ("anneal", "online", "context", 0.0, 0.0, (), {"inverse_target": "own"}),
    ("thesis", "online", "context", 0.0, 0.0, (0, 1), {}),  # a λ per joint
    ("hmm", "batch", "context", 2.5, 0.7, (1, 0), {"inverse_target": "own"}),
])
def test_every_variant_equals_its_equations(variant, learning, rp_input, ownership, onset, groups, more):
    """The compiled epoch of each variant (and with the ownership prior, from the start or with
    its onset, keeping each context to its main module, with responsibilities per joint, and with
    each inverse model learning the whole command) equals the NumPy transcription, over 3 learning epochs."""
    targets, spec = _problem(variant, learning, rp_input, ownership=ownership, ownership_onset=onset, groups=groups,
                             **more)
    w0 = spec.init_weights(5)
    imitator = Imitator(spec, Robot(targets.joints), targets, w0.copy())
    logs = []
    for _ in range(3):
        log = imitator.epoch(learn=True)
        logs.append({k: getattr(log, k).copy() for k in ("lam", "p", "u")})
        if groups:  # the joints' own λ differ, and λ is their mean
            assert not np.allclose(log.lam_joint[:, 0], log.lam_joint[:, 1])
            np.testing.assert_allclose(log.lam, log.lam_joint.mean(axis=1), rtol=1e-12)
    w_ref = w0.copy()
    ref = reference_epochs(spec, targets, w_ref, 3)
    for got, want in zip(logs, ref):
        for key in ("lam", "p", "u"):
            np.testing.assert_allclose(got[key], want[key], rtol=1e-8, atol=1e-11, err_msg=key)
    np.testing.assert_allclose(imitator.weights, w_ref, rtol=1e-8, atol=1e-11)
    if spec.n_state:
        assert imitator.weights[spec.n_net_params] == 3.0  # epochs learnt
        assert imitator.usage is None or imitator.usage.sum() == pytest.approx(1.0)
        assert imitator.sigma == pytest.approx(epoch_sigma(spec, 3.0))
    before = imitator.weights.copy()
    imitator.epoch(learn=False)  # action generation changes no weight and no state
    np.testing.assert_array_equal(imitator.weights, before)


def test_state_lives_in_the_weights_and_round_trips(tmp_path):
    """Usages and the epoch count are saved, loaded and copied with the weights."""
    config = load_config("ks", ["run.rrd=false", "architecture.variant=hmm"], epochs=4)
    result = train(config, tmp_path / "run", progress=False)
    run = load_run(result.dir)
    assert run.imitator.weights[run.spec.n_net_params] == 4.0
    np.testing.assert_allclose(run.imitator.usage, result.summary.usage)
    assert sum(result.summary.usage) == pytest.approx(1.0)
    assert result.summary.sigma_last_epoch == pytest.approx(epoch_sigma(run.spec, 3.0))
    thesis = load_config("ks-thesis").architecture
    assert ArchitectureSpec(2, 4, 2, NetShape(8, 4, 4), NetShape(8, 4, 4), NetShape(2, 2, 1),
                            variant=thesis.variant).n_state == 0  # the 2006 weight vector is unchanged


def test_best_variant_separates_by_context_and_the_constant_control_does_not(tmp_path):
    """Short Ks runs (400 epochs, σ annealed over 100): the context splits the modules; without it, they don't.

    Seed 0 (seeds 0–2 measured alike: NMI 1.00 with the context, 0.00 without; at 200 epochs the
    constant control still reached 0.22–0.37, hence 400).
    """
    sets = ["run.rrd=false", "run.detail_every=100000", "run.checkpoint_every=100000",
            "architecture.sigma_epochs=100", "architecture.learning_rate=0.2"]
    a = train(load_config("ks", sets, epochs=400), tmp_path / "ctx", progress=False).summary
    b = train(load_config("ks", [*sets, "targets.context=constant"], epochs=400), tmp_path / "const",
              progress=False).summary
    assert a.variant == BEST and a.rp_context_spread > 0.5
    assert b.rp_context_spread < 0.05  # a constant input cannot tell the movements apart
    assert a.nmi_winner_context >= 0.8, a.nmi_winner_context
    assert b.nmi_winner_context < 0.3, b.nmi_winner_context


def test_unequal_movement_lengths_and_constant_context_targets():
    config = load_config("ks", ["targets.movement_steps=60,120", "targets.context=constant"])
    targets = load_targets(config)
    assert targets.steps == 180 and np.bincount(targets.context).tolist() == [60, 120]
    np.testing.assert_allclose(targets.angles[-1], targets.initial, atol=0.05)  # the long K still comes home
    signal = targets.context_signal()
    assert signal.shape == (180, 2) and np.ptp(signal, axis=0).max() == 0.0
    assert replace(targets, signal="movements").context_signal()[60:].argmax(axis=1).tolist() == [1] * 120


@pytest.mark.parametrize("setting,message", [
    ("architecture.variant=magic", "must be one of thesis, posterior, likelihood, conscience, anneal, hmm"),
    ("architecture.learning=minibatch", "must be one of online, batch"),
    ("architecture.rp_input=state", "must be one of context, context+state"),
    ("architecture.balance=-0.1", "balance (β) must be from 0 to 10"),
    ("architecture.usage_rate=2", "usage_rate (η) must be from 0 to 1"),
    ("architecture.sigma_start=0", "sigma_start (σ_0) must be > 0"),
    ("architecture.sigma_epochs=-5", "sigma_epochs (τ) must be > 0 epochs"),
    ("architecture.switch_prior=1.5", "switch_prior (α) must be from 0 to 1"),
    ("targets.context=shuffled", "targets.context must be one of movements, constant"),
    ("targets.movement_steps=60,2", "must list step counts from 4"),
    ("targets.movement_steps=60,abc", "targets.movement_steps must be a list of integers"),
])
def test_variant_keys_are_validated(setting, message):
    with pytest.raises(InputError) as err:
        load_config("ks", [setting])
    assert message in str(err.value) and str(err.value).startswith("--set")


def test_variant_key_errors_in_files_and_sizes(tmp_path):
    with pytest.raises(InputError, match="needs 2 numbers for the ks script"):
        load_targets(load_config("ks", ["targets.movement_steps=60,60,60"]))
    with pytest.raises(InputError, match="only applies to the scripted sources"):
        load_config("ymca", ["targets.movement_steps=30,30,30,30"])
    config = load_config("ks", ["architecture.rp_input=context+state"])
    train_dir = tmp_path / "r"
    with pytest.raises(InputError, match="it must be '6-H-1'"):
        train(config, train_dir, progress=False)  # rp_net = "2-2-1" no longer fits
    ok = load_config("ks", ["architecture.rp_input=context+state", "architecture.rp_net=6-2-1"], epochs=2)
    assert train(ok, train_dir, progress=False).summary.epochs == 2
    bad = tmp_path / "bad.toml"
    base = (REPO / "imitation" / "experiments" / "ks.toml").read_text()
    assert "\nbalance = 0.5 " in base
    bad.write_text(base.replace("\nbalance = 0.5 ", "\nbalance = \"strong\" "))
    with pytest.raises(InputError, match="architecture.balance must be a number") as err:
        load_config(bad)
    assert base.splitlines()[err.value.line - 1].startswith("balance")


# ------------------------------------------------------------------------------ compare


def test_compare_writes_the_table_and_a_rerun_skips_finished_runs(cluster, tmp_path):
    """Both runs of the comparison on this module's Ray (``cluster``)."""
    out = tmp_path / "cmp"
    args = ["compare", "ks", "--variants", f"thesis,{BEST}+modules=3", "--seeds", "2", "--epochs", "3",
            "--out", str(out), "--no-rrd", "--no-figures", "--jobs", "2"]
    first = CliRunner().invoke(main, args)
    assert first.exit_code == 0, first.output
    assert "4 runs (4 trained or resumed, 0 already finished)" in first.output
    table = pd.read_csv(out / "compare.csv")
    assert table["item"].tolist() == ["thesis", "thesis", f"{BEST}+modules=3", f"{BEST}+modules=3"]
    assert table["seed"].tolist() == [0, 1, 0, 1] and (table["epochs"] == 3).all()
    assert table.loc[2, "settings"] == "architecture.modules=3" and "prediction_error_2" in table.columns
    for column in ("nmi_winner_context", "boundary_f1", "rp_lambda_corr", "tracking_mae_deg", "H1_holds",
                   "context_assignment"):
        assert column in table.columns
    for run_dir in table["run_dir"]:
        summary = json.loads((out / run_dir / "summary.json").read_text())
        assert summary["tracking_mae_deg"] == pytest.approx(table.set_index("run_dir").loc[run_dir, "tracking_mae_deg"])
    report = (out / "report.md").read_text()
    assert f"`{BEST}+modules=3`" in report and "| H2 holds |" in report and "distinct context → module" in report
    assert "[runs/thesis-s1](runs/thesis-s1/)" in report and "left K → " in report
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/summary.json")}
    # a killed run (no summary yet) is resumed, the finished ones are skipped
    (out / "runs" / "thesis-s1" / "summary.json").unlink()
    again = CliRunner().invoke(main, args)
    assert again.exit_code == 0, again.output
    assert "4 runs (1 trained or resumed, 3 already finished)" in again.output
    for path, stamp in stamps.items():
        if "thesis-s1" not in str(path):
            assert path.stat().st_mtime_ns == stamp
    timing = ["wall_seconds", "control_steps_per_second", "created"]
    assert pd.read_csv(out / "compare.csv").drop(columns=timing).equals(table.drop(columns=timing))
    assert args[6:8] == ["--epochs", "3"]
    other = CliRunner().invoke(main, [*args[:7], "4", *args[8:]])  # --epochs 4 into the same folder
    assert other.exit_code == 2 and "other settings" in other.output


def test_compare_writes_the_baselines(cluster, tmp_path):
    """The baselines of `dance compare` (issue 12), on this module's Ray (``cluster``)."""
    out = tmp_path / "cmp"
    result = compare("ks", "thesis", 1, epochs=1, out=out, jobs=2, rrd=False, figures=False, progress=False,
                     baselines=True)
    table = pd.read_csv(out / "compare.csv")
    items = table["item"].tolist()
    assert items == ["thesis", "anneal+modules=1+forward_net=8-8-4+inverse_net=8-8-4+rp_net=2-4-1"
                     "+skip_sharing=own+skip_shared_epochs=0",
                     "feedback-only (K tuned)", "P controller (zero lag, ±M)"]
    assert len(result.runs) == 2  # thesis is not added twice
    baseline = table.set_index("item")
    assert 0 < baseline.loc["feedback-only (K tuned)", "feedback_gain"] <= 50
    assert baseline.loc["P controller (zero lag, ±M)", "tracking_mae_deg"] > 0
    for column in ("tracking_feedforward_deg", "tracking_no_context_feedforward_deg", "feedback_share", "nmi_no_context",
                   "boundary_f1_no_context"):
        assert np.isfinite(baseline.loc["thesis", column])
    report = (out / "report.md").read_text()
    assert "`feedback-only (K tuned)`" in report and "feedback_gain=" in report
    assert "feedback off (K = 0)" in report and "the best K of the grid" in report
    assert table.set_index("item").loc["thesis", "tuned_feedback_ratio"] > 0


def test_compare_items_and_bad_items():
    from imitation.compare import parse_items

    assert parse_items("thesis, anneal+modules=6+rp_input=context+state") == [
        ("thesis", "thesis", ("architecture.variant=thesis",)),
        ("anneal+modules=6+rp_input=context+state", "anneal",
         ("architecture.variant=anneal", "architecture.modules=6", "architecture.rp_input=context+state")),
    ]
    runner = CliRunner()
    out = runner.invoke(main, ["compare", "ks", "--variants", "thesis,magic", "--seeds", "1"])
    assert out.exit_code == 2 and "unknown variant 'magic'" in out.output
    out = runner.invoke(main, ["compare", "ks", "--variants", "thesis+sigma", "--seeds", "1"])
    assert out.exit_code == 2 and "expected KEY=VALUE" in out.output
    out = runner.invoke(main, ["compare", "ks", "--variants", "thesis+sigma=-1", "--seeds", "1"])
    assert out.exit_code == 2 and "sigma (σ) must be > 0" in out.output
    out = runner.invoke(main, ["compare", "ks", "--variants", "thesis+nothing=3", "--seeds", "1"])
    assert out.exit_code == 2 and "cannot tell which table 'nothing' belongs to" in out.output


def test_ownership_prior_gives_a_new_context_to_a_free_module():
    """Learnt one after the other, the second context goes to a module the first does not own."""
    _, spec = _problem("posterior", ownership=20.0)
    full, _ = _problem("posterior")
    half = full.steps // 2
    first, second = (Targets("toy", full.joints, full.angles[s], full.angles[s][0], full.context[s], full.labels)
                     for s in (slice(0, half), slice(half, None)))
    imitator = Imitator(spec, Robot(full.joints), full, spec.init_weights(3))
    for _ in range(20):
        imitator.epoch(learn=True, targets=first)
    owned = imitator.ownership
    assert owned[1].sum() == 0.0  # the second context not seen yet
    owner = int(np.argmax(owned[0]))
    for _ in range(20):
        imitator.epoch(learn=True, targets=second)
    owned = imitator.ownership
    assert int(np.argmax(owned[1])) != owner
    assert owned[1, owner] < 0.01
    assert np.allclose(owned.sum(axis=1), 1.0)  # means of λ, which sums to 1
    log = imitator.epoch(learn=False, targets=first)  # the first context still chooses its module
    assert np.argmax(log.lam[1:].mean(axis=0)) == owner


def test_ownership_is_reported_and_auto_is_the_likelihood_bound(tmp_path):
    """`ownership = "auto"` resolves to J/2σ²; summary.json names each movement's owner."""
    config = load_config("ks", ["run.rrd=false", "architecture.ownership=auto"], epochs=3)
    result = train(config, tmp_path / "run", progress=False)
    run = load_run(result.dir)
    assert run.spec.ownership == pytest.approx(4 / (2 * 0.2**2))
    owned = result.summary.ownership
    assert list(owned) == list(run.targets.labels)
    assert all(sum(row) == pytest.approx(1.0) for row in owned.values())
    np.testing.assert_allclose(np.array(list(owned.values())), run.imitator.ownership)
    lines = ownership_table(result.summary)  # what `dance analyze` prints
    assert lines[0].startswith("ownership prior") and len(lines) == 3 + len(owned)
    assert lines[3].startswith(run.targets.labels[0])
    off = load_config("ks", ["run.rrd=false", "architecture.ownership=0"], epochs=3)
    assert train(off, tmp_path / "off", progress=False).summary.ownership is None


def test_motor_noise_moves_the_robot_while_learning_only_and_repeats_with_its_seed():
    """`command_noise`: learning epochs differ from the noiseless ones, the same seed repeats them, action generation has none."""
    targets, quiet = _problem("anneal")
    noisy = replace(quiet, command_noise=0.5, noise_seed=7)
    w0 = quiet.init_weights(2)
    a, b, c = (Imitator(spec, Robot(targets.joints), targets, w0.copy()) for spec in (noisy, noisy, quiet))
    logs = [imitator.epoch(learn=True).theta.copy() for imitator in (a, b, c)]
    np.testing.assert_array_equal(logs[0], logs[1])  # the same seed and epoch: the same noise
    assert np.abs(logs[0] - logs[2]).max() > 1e-3  # the noise moved the robot
    assert not np.array_equal(a.epoch(learn=True).theta, logs[0])  # the next epoch draws other noise
    same = Imitator(quiet, Robot(targets.joints), targets, a.weights.copy())
    np.testing.assert_array_equal(a.epoch(learn=False).theta, same.epoch(learn=False).theta)


def test_adaptive_motor_noise_is_the_learners_last_error():
    """`command_noise = "auto"`: the next epoch's σ_u,j is this learning epoch's RMS of u_fb,j; none before the first."""
    targets, quiet = _problem("anneal")
    spec = replace(quiet, adaptive_noise=True, noise_seed=3)
    imitator = Imitator(spec, Robot(targets.joints), targets, spec.init_weights(1))
    assert (imitator.weights[-spec.n_joints:] == 0).all()
    first = imitator.epoch(learn=True)
    sigma = np.sqrt(np.mean(first.u_fb[1:] ** 2, axis=0))
    np.testing.assert_array_equal(imitator.weights[-spec.n_joints:], sigma)
    assert (sigma > 0).all()
    twin = Imitator(quiet, Robot(targets.joints), targets, spec.init_weights(1)[:quiet.n_params])
    np.testing.assert_array_equal(first.theta, twin.epoch(learn=True).theta)  # epoch 0: σ = 0, no noise
    auto = load_config("ks", ["architecture.command_noise=auto", "architecture.noise_scale=rad/s"])
    assert auto.architecture.command_noise == "auto"
    with pytest.raises(InputError, match='or "auto"'):
        load_config("ks", ["architecture.command_noise=loud"])
