"""Training curricula (imitation.curriculum): shuffled orders per epoch, movements learnt in sequence and
their forgetting (curriculum.json), resumed bit for bit, bad values in one line."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _helpers import dance_command, dance_env
from click.testing import CliRunner
from rerun.chunk import RrdReader

from dance.cli import main
from dance.core.errors import InputError
from imitation.config import load_config, resolve_curriculum
from imitation.curriculum import Curriculum, epoch_order, movement_errors, movement_segments, reorder_targets
from imitation.evaluate import reorder_targets as evaluate_reorder_targets
from imitation.rundir import RunDir
from imitation.targets import load_targets
from imitation.trainer import SEQUENTIAL_NOTE, load_run, resume, train

EPOCHS = 30  # Ks: 2 movements of 60 steps, 15 epochs each in sequence
TIMING_FIELDS = ("created", "wall_seconds", "control_steps_per_second")


def _train(tmp_path: Path, name: str, curriculum: str, *sets: str, rrd: bool = False) -> Path:
    config = load_config("ks", [f"run.curriculum={curriculum}", "run.checkpoint_every=10", *sets],
                         epochs=EPOCHS, detail_every=10, rrd=rrd)
    return train(config, tmp_path / name, progress=False).dir


def _labels(run: Path, epoch: int) -> list[str]:
    return pd.read_parquet(run / "epochs" / f"epoch_{epoch:05d}.parquet", columns=["context_label"])[
        "context_label"].tolist()


@pytest.fixture(scope="module")
def sequential(tmp_path_factory) -> Path:
    return _train(tmp_path_factory.mktemp("curriculum"), "seq", "sequential", rrd=True)


def test_shuffled_orders_change_between_epochs_and_come_from_seed_and_epoch(tmp_path):
    orders = [tuple(epoch_order(0, e, 2)) for e in range(EPOCHS)]
    assert len(set(orders)) == 2 and orders == [tuple(epoch_order(0, e, 2)) for e in range(EPOCHS)]
    assert [epoch_order(1, e, 4) for e in range(5)] != [epoch_order(0, e, 4) for e in range(5)]
    run = _train(tmp_path, "shuffled", "shuffled")
    targets = load_run(run).targets
    segments = movement_segments(targets.context)
    first = {}
    for epoch in (0, 10, 20, 29):  # the detail epochs: each in the order its epoch drew
        order = epoch_order(0, epoch, 2)
        expected = [targets.labels[segments[k][2]] for k in order for _ in range(60)]
        assert _labels(run, epoch) == expected
        first[epoch] = expected[0]
    assert len(set(first.values())) == 2  # the orders differ between epochs
    # the epoch's metrics are scored against the order it imitated: a detail epoch recomputed
    d = pd.read_parquet(run / "epochs" / "epoch_00010.parquet")
    joints = targets.joints
    desired = d[[f"desired_{j}" for j in joints]].to_numpy()
    np.testing.assert_array_equal(desired, reorder_targets(targets, epoch_order(0, 10, 2)).angles)
    actual = d[[f"actual_{j}" for j in joints]].to_numpy()
    m = pd.read_csv(run / "metrics.csv")
    assert m["tracking_mae_deg"][10] == pytest.approx(np.degrees(np.abs(desired - actual)).mean())
    assert evaluate_reorder_targets is reorder_targets  # one implementation, named by evaluate too
    summary = json.loads((run / "summary.json").read_text())
    assert summary["forgetting_feedback_deg"] is None and summary["forgetting_feedforward_deg"] is None


def test_sequential_shows_one_movement_per_block(sequential):
    config = RunDir(sequential).config.read_text()
    assert 'curriculum = "sequential"' in config and "curriculum_epochs = 15" in config
    assert set(_labels(sequential, 0)) == {"left K"} and len(_labels(sequential, 0)) == 60
    assert set(_labels(sequential, 10)) == {"left K"}
    assert set(_labels(sequential, 20)) == set(_labels(sequential, 29)) == {"right K"}
    run = load_run(sequential)
    d = pd.read_parquet(sequential / "epochs" / "epoch_00020.parquet")
    second = Curriculum("sequential", run.targets, 0, 15).movement_alone(1)
    np.testing.assert_array_equal(second.initial, run.targets.angles[59])  # from where the demonstrator was
    np.testing.assert_array_equal(d[[f"desired_{j}" for j in run.targets.joints]].to_numpy(), second.angles)
    # the recording plays the short epochs and names where they are
    entities = {chunk.entity_path for chunk in RrdReader(sequential / "recording.rrd").stream()}
    assert "/detail/epoch_00020/movement" in entities and "/detail/epoch_00020/lambda" in entities
    assert not any(e.startswith("/detail/boundaries/") for e in entities)  # no boundary shared by all epochs


def test_curriculum_json_has_each_movement_after_learnt_and_at_the_end(sequential):
    report = RunDir(sequential).read_curriculum()
    data = json.loads((sequential / "curriculum.json").read_text())
    assert data["modes"] == ["feedback", "feedforward"] and data["epochs_per_movement"] == 15
    assert [m.label for m in report.movements] == ["left K", "right K"]
    assert [(m.first_epoch, m.last_epoch, m.start, m.steps) for m in report.movements] == [(0, 14, 0, 60),
                                                                                          (15, 29, 60, 60)]
    assert [b.epoch for b in report.blocks] == [14, 29]
    for k, m in enumerate(report.movements):
        assert m.after_learnt == report.blocks[k].errors[k] and m.end == report.blocks[-1].errors[k]
        for mode in ("feedback", "feedforward"):
            assert m.forgetting[mode] == pytest.approx(m.end[mode] - m.after_learnt[mode])
    assert report.movements[-1].forgetting == {"feedback": 0.0, "feedforward": 0.0}
    assert report.mean_forgetting == report.movements[0].forgetting  # the movements before the last
    summary = json.loads((sequential / "summary.json").read_text())
    assert summary["forgetting_feedback_deg"] == report.mean_forgetting["feedback"]
    assert summary["forgetting_feedforward_deg"] == report.mean_forgetting["feedforward"]
    assert summary["hypotheses_epoch"] is None  # from the whole sequence, learning off
    # the end's errors are the trained weights' own: each movement alone, learning off, recomputed
    run = load_run(sequential)
    end = movement_errors(run.imitator, run.curriculum)
    np.testing.assert_array_equal(end, [[m.end["feedback"], m.end["feedforward"]] for m in report.movements])
    assert (end[:, 1] > end[:, 0]).all()  # without feedback, worse


def _same_run(a: Path, b: Path, files: tuple[str, ...]) -> None:
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    with np.load(a / "checkpoint.npz", allow_pickle=False) as x, np.load(b / "checkpoint.npz", allow_pickle=False) as y:
        assert x.files == y.files
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    for key in TIMING_FIELDS:
        sa.pop(key), sb.pop(key)
    assert sa == sb


@pytest.mark.parametrize("curriculum", ["shuffled", "sequential"])
def test_resumed_mid_curriculum_is_bit_identical(tmp_path, curriculum, sequential):
    rrd = curriculum == "sequential"  # as the fixture's run
    args = ["ks", "--epochs", str(EPOCHS), "--detail-every", "10", "--set", f"run.curriculum={curriculum}",
            "--set", "run.checkpoint_every=10", *([] if rrd else ["--no-rrd"])]
    killed = tmp_path / "killed"
    # SIGKILLed as its last checkpoint is renamed into place: the checkpoint of epoch 20 stands (in the
    # second movement's block, the first one's errors in it)
    proc = subprocess.run(dance_command("train", *args, "--out", killed), cwd=tmp_path,
                          env=dance_env(DANCE_TEST_KILL_AT="rename:4:checkpoint.npz"), capture_output=True, text=True)
    assert proc.returncode != 0 and not (killed / "summary.json").exists(), proc.stderr
    assert RunDir(killed).epochs_done() == 20
    resume(killed, progress=False)
    whole = sequential if curriculum == "sequential" else _train(tmp_path, "whole", curriculum)
    files = ("config.toml", "metrics.csv", "epochs/epoch_00000.parquet", "epochs/epoch_00010.parquet",
             "epochs/epoch_00020.parquet", "epochs/epoch_00029.parquet")
    _same_run(killed, whole, files + (("curriculum.json",) if curriculum == "sequential" else ()))


def test_resumed_with_motor_noise_and_ownership_is_bit_identical(tmp_path):
    """The noise (drawn from the seed and the epoch) and the ownership means (kept with the
    weights; its onset from the epoch count kept there too) continue after a kill exactly as in
    the whole run."""
    sets = ("architecture.command_noise=0.5", "architecture.ownership=auto", "architecture.ownership_onset=15",
            "architecture.balance=0")
    args = ["ks", "--epochs", str(EPOCHS), "--detail-every", "10", "--set", "run.curriculum=sequential",
            "--set", "run.checkpoint_every=10", "--no-rrd", *(x for kv in sets for x in ("--set", kv))]
    killed = tmp_path / "killed"
    proc = subprocess.run(dance_command("train", *args, "--out", killed), cwd=tmp_path,
                          env=dance_env(DANCE_TEST_KILL_AT="rename:4:checkpoint.npz"), capture_output=True, text=True)
    assert proc.returncode != 0 and RunDir(killed).epochs_done() == 20, proc.stderr
    resume(killed, progress=False)
    whole = _train(tmp_path, "whole", "sequential", *sets)
    _same_run(killed, whole, ("config.toml", "metrics.csv", "curriculum.json", "epochs/epoch_00029.parquet"))
    assert json.loads((whole / "summary.json").read_text())["ownership"] is not None


def test_bad_curriculum_values_fail_in_one_line(tmp_path):
    out = CliRunner().invoke(main, ["train", "ks", "--epochs", "2", "--set", "run.curriculum=random",
                                    "--out", str(tmp_path / "a")])
    assert out.exit_code == 2 and "run.curriculum must be one of" in out.output and "sequential" in out.output
    assert len(out.output.strip().splitlines()) == 1 and not (tmp_path / "a").exists()
    out = CliRunner().invoke(main, ["train", "ks", "--set", "run.curriculum_epochs=5"])
    assert out.exit_code == 2 and 'only applies to run.curriculum = "sequential"' in out.output
    out = CliRunner().invoke(main, ["train", "ks", "--set", "run.curriculum=sequential", "--set",
                                    "run.curriculum_epochs=0"])
    assert out.exit_code == 2 and "run.curriculum_epochs must be" in out.output
    out = CliRunner().invoke(main, ["train", "ks", "--epochs", "30", "--set", "run.curriculum=sequential",
                                    "--set", "run.curriculum_epochs=10", "--out", str(tmp_path / "b")])
    assert out.exit_code == 2 and "20 epochs, but run.epochs = 30" in out.output and not (tmp_path / "b").exists()
    assert len(out.output.strip().splitlines()) == 1
    config = load_config("ks", ["run.curriculum=sequential"], epochs=1)
    with pytest.raises(InputError, match="fewer than the 2 movements"):
        resolve_curriculum(config, 2)
    # E left out: epochs // movements each, the rest dropped
    resolved = resolve_curriculum(load_config("ks", ["run.curriculum=sequential"], epochs=31), 2)
    assert (resolved.run.curriculum_epochs, resolved.run.epochs) == (15, 30)
    with pytest.raises(ValueError, match="not distinct movements"):
        reorder_targets(load_targets(load_config("ks")), [0, 0])


def test_exclusive_ownership_keeps_a_movement_learnt_alone_to_one_module_and_nothing_is_forgotten(tmp_path):
    """Without ``ownership_exclusive`` the left K, learnt alone, leans on the free module that the right K
    then takes, and is forgotten; with it the left K keeps one module and its error does not change.
    (Each module its own servo: a shared one still learning in these 30 epochs would move both.)"""
    sets = ("architecture.ownership=auto", "architecture.ownership_onset=0", "architecture.balance=0",
            "architecture.skip_sharing=own", "architecture.skip_shared_epochs=0")
    forgetting, owned = {}, {}
    for exclusive in (False, True):
        run = _train(tmp_path, f"x{exclusive}", "sequential", *sets, f"architecture.ownership_exclusive={str(exclusive).lower()}")
        forgetting[exclusive] = json.loads((run / "curriculum.json").read_text())["movements"][0]["forgetting"]
        owned[exclusive] = load_run(run).imitator.ownership
    assert owned[False][0].min() > 0.1 and forgetting[False]["feedforward"] > 0.1  # shared, then taken
    assert owned[True][0].min() < 1e-3 and owned[True][1].min() < 1e-12
    assert forgetting[True] == {"feedback": 0.0, "feedforward": 0.0}


def test_a_sequential_run_without_the_ownership_prior_says_how_to_keep_the_movements(tmp_path, capsys):
    sets = ["run.curriculum=sequential", "run.rrd=false"]
    train(load_config("ks", sets, epochs=4), tmp_path / "plain", progress=True)  # the shipped onset and conscience
    assert SEQUENTIAL_NOTE in capsys.readouterr().err
    train(load_config("ks", [*sets, "architecture.ownership=0"], epochs=4), tmp_path / "none", progress=True)
    assert SEQUENTIAL_NOTE in capsys.readouterr().err
    owned = [*sets, "architecture.ownership=auto", "architecture.ownership_onset=0", "architecture.balance=0"]
    train(load_config("ks", owned, epochs=4), tmp_path / "shared", progress=True)  # a module may still share a movement
    assert SEQUENTIAL_NOTE in capsys.readouterr().err
    train(load_config("ks", [*owned, "architecture.ownership_exclusive=true"], epochs=4), tmp_path / "owned",
          progress=True)
    assert SEQUENTIAL_NOTE not in capsys.readouterr().err
