"""Training runs for real (physics, learning, files): imitation.config/targets/trainer/recording, `dance train`."""

from __future__ import annotations

import json
import re
from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from _helpers import cli, make_ymca_angles
from click.testing import CliRunner

from dance.cli import main
from dance.core.errors import InputError
from imitation.config import experiment_names, load_config, resolve, to_toml
from imitation.rundir import metric_columns
from imitation.targets import SCRIPTS, load_targets, read_angles_csv
from imitation.trainer import DETAIL_DOC, load_run, train

REPO = Path(__file__).resolve().parents[1]
YMCA_JOINTS = ("r_shoulder_x", "r_elbow_x", "l_shoulder_x", "l_elbow_x")
TIMING_FIELDS = ("created", "wall_seconds", "control_steps_per_second")


def _angles_csv(path: Path, lead_in: int = 6, per_letter: int = 9) -> Path:
    """A stand-in for the capture pipeline's ymca.angles.csv (same columns), 4 letters."""
    n = lead_in + 4 * per_letter
    t = np.arange(n)
    rows = {
        "time": t * 0.05,
        "step": t,
        "r_shoulder_x": -1.2 + 0.8 * np.sin(t / 7.0) ** 2,
        "r_elbow_x": 0.3 + 0.5 * np.sin(t / 5.0) ** 2,
        "l_shoulder_x": -1.2 + 0.8 * np.cos(t / 6.0) ** 2,
        "l_elbow_x": 0.3 + 0.4 * np.cos(t / 4.0) ** 2,
        "context": [""] * lead_in + [c for c in "YMCA" for _ in range(per_letter)],
    }
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def _check_run(run_dir: Path, n_modules: int, joints, epochs: int, steps: int) -> dict:
    for name in ("config.toml", "checkpoint.npz", "metrics.csv", "summary.json", "timing.json"):
        assert (run_dir / name).is_file(), name
    m = pd.read_csv(run_dir / "metrics.csv")
    assert list(m.columns) == metric_columns(n_modules)
    assert m["epoch"].tolist() == list(range(epochs))
    assert (m["transitions"] >= 1).all() and (m["transitions"] <= steps).all()
    assert (m["fb_ratio_mean"] >= 0).all() and np.isfinite(m.to_numpy()).all()
    assert m["rp_mean"].between(0, 1).all()
    assert (m[[f"pred_err_lambda_{i}" for i in range(n_modules)]].sum(axis=1)
            <= m[[f"pred_err_{i}" for i in range(n_modules)]].sum(axis=1) + 1e-9).all()
    detail = sorted((run_dir / "epochs").glob("epoch_*.parquet"))
    assert detail[0].name == "epoch_00000.parquet" and detail[-1].name == f"epoch_{epochs - 1:05d}.parquet"
    d = pq.read_table(detail[-1]).to_pandas()
    assert len(d) == steps and d["step"].tolist() == list(range(steps))
    for j in joints:
        for prefix in ("desired_", "actual_", "u_", "u_fb_"):
            assert prefix + j in d.columns
    for i in range(n_modules):
        for col in ("lambda", "lambda_learn", "p", "pred_err"):
            assert f"m{i}_{col}" in d.columns
        assert f"m{i}_fwd_h0" in d.columns and f"m{i}_inv_h0" in d.columns and f"m{i}_rp_h0" in d.columns
    lam = d[[f"m{i}_lambda" for i in range(n_modules)]].to_numpy()
    np.testing.assert_allclose(lam.sum(axis=1), 1.0)
    assert (d["winner"].to_numpy() == lam.argmax(axis=1)).all()
    # the last row of metrics.csv is the last detail epoch, recomputed
    last = m.iloc[-1]
    desired = d[[f"desired_{j}" for j in joints]].to_numpy()
    actual = d[[f"actual_{j}" for j in joints]].to_numpy()
    assert last["tracking_mae_deg"] == pytest.approx(np.degrees(np.abs(desired - actual)).mean())
    assert last["fb_ratio_mean"] == pytest.approx(d["fb_ratio"].mean())
    with np.load(run_dir / "checkpoint.npz", allow_pickle=False) as z:
        assert int(z["epochs_done"]) == epochs
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["epochs"] == epochs and summary["tracking_mae_deg"] == pytest.approx(last["tracking_mae_deg"])
    return summary


@pytest.mark.parametrize("experiment", ["ks", "cheerleader"])
def test_short_scripted_runs_write_every_file(tmp_path, experiment):
    config = load_config(experiment, ["run.detail_every=2"], epochs=5, seed=3)
    result = train(config, tmp_path / "run", progress=False)
    joints, movements = SCRIPTS[experiment]
    steps = sum(m.steps for m in movements)
    summary = _check_run(result.dir, config.architecture.modules, joints, 5, steps)
    assert sorted(p.name for p in (result.dir / "epochs").iterdir()) == [
        "epoch_00000.parquet", "epoch_00002.parquet", "epoch_00004.parquet"]
    assert summary["experiment"] == experiment and summary["seed"] == 3
    assert summary["feedback_only_mae_deg"] > 1.0  # the feedback controller alone lags visibly
    assert (result.dir / "recording.rrd").stat().st_size > 10_000
    # the resolved config reads back to the same config
    again = load_config(result.dir / "config.toml")
    assert again == resolve(config, load_targets(config))


def test_scripted_targets_follow_the_script():
    """Targets are the robot's own angles under the scripted velocities: reachable, returning home."""
    from imitation.targets import scripted_targets
    from sim.robot import Robot

    targets = scripted_targets("ks", Robot(SCRIPTS["ks"][0]))
    assert targets.steps == 120 and targets.labels == ("left K", "right K")
    left, right = targets.angles[:60], targets.angles[60:]
    l_arm, r_arm = targets.joints.index("l_shoulder_x"), targets.joints.index("r_shoulder_x")
    assert left[:, l_arm].max() > 0.4 and np.ptp(left[:, r_arm]) < 0.05  # left K: only the left arm rises
    assert right[:, r_arm].max() > 0.4 and np.ptp(right[:, l_arm]) < 0.05
    np.testing.assert_allclose(targets.angles[-1], targets.initial, atol=0.05)


def test_ymca_from_an_angles_csv(tmp_path):
    csv = _angles_csv(tmp_path / "ymca.angles.csv")
    targets = read_angles_csv(csv, YMCA_JOINTS)
    assert targets.steps == 36 and targets.labels == ("Y", "M", "C", "A")
    np.testing.assert_array_equal(targets.initial, targets.angles[0])
    config = load_config("ymca", [f"targets.path={csv}", "targets.raw="], epochs=3)
    result = train(config, tmp_path / "run", progress=False)
    _check_run(result.dir, 4, YMCA_JOINTS, 3, 36)
    with np.load(result.dir / "checkpoint.npz", allow_pickle=False) as z:
        assert list(z["targets_labels"]) == ["Y", "M", "C", "A"]


def test_ymca_angles_csv_errors(tmp_path):
    csv = _angles_csv(tmp_path / "a.angles.csv")
    text = csv.read_text().splitlines()
    bad = tmp_path / "bad.angles.csv"
    bad.write_text("\n".join(text[:10] + [text[10].replace(text[10].split(",")[3], "45.0", 1)] + text[11:]) + "\n")
    with pytest.raises(InputError, match="radians") as err:
        read_angles_csv(bad, YMCA_JOINTS)
    assert err.value.line == 11
    with pytest.raises(InputError, match="missing joint column"):
        read_angles_csv(csv, ("r_shoulder_x", "r_knee_x"))
    missing = load_config("ymca", [f"targets.path={tmp_path / 'none.angles.csv'}", "targets.raw=data/raw/ymca.tsv"])
    with pytest.raises(InputError) as err:
        train(missing, tmp_path / "run", progress=False)
    assert str(err.value) == (f"{tmp_path / 'none.angles.csv'}: joint-angle file not found; make it with "
                              f"`dance ingest data/raw/ymca.tsv --name none --out {tmp_path}` then "
                              f"`dance angles {tmp_path / 'none.markers.parquet'}`")
    assert not (tmp_path / "run").exists()


def test_a_relative_targets_path_found_beside_the_config_says_so(tmp_path, monkeypatch):
    """Relative paths are read from the working directory; a user who runs `dance train` on their
    config from another folder is told where the file is and the two ways to point at it."""
    mine = tmp_path / "mine"
    mine.mkdir()
    csv = _angles_csv(mine / "a.angles.csv")
    config = mine / "my.toml"
    config.write_text(REPO.joinpath("imitation/experiments/ymca.toml").read_text().replace(
        'path = "data/processed/ymca.angles.csv"', 'path = "a.angles.csv"'))
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    code, err = cli("train", config, "--epochs", "1", "--out", tmp_path / "run")
    assert code == 2 and err == (f"error: a.angles.csv: no such file in the working directory ({tmp_path / 'elsewhere'}), "
                                 "which relative paths are read from; the config's folder has it: run from "
                                 f"{mine}, or set targets.path = \"{csv}\"\n")
    assert not (tmp_path / "run").exists()
    monkeypatch.chdir(mine)
    assert load_targets(load_config(config)).angles.shape[0] > 0


def test_train_ymca_runs_no_other_stage(tmp_path, monkeypatch):
    """`dance train ymca` on a fresh clone says how to make the angles; made by the stages, they train."""
    raw = REPO / "data" / "raw" / "ymca.tsv"
    assert raw.exists(), "data/raw/ymca.tsv is shipped with the project"
    (tmp_path / "data" / "raw").mkdir(parents=True)
    (tmp_path / "data" / "raw" / "ymca.tsv").write_bytes(raw.read_bytes())
    monkeypatch.chdir(tmp_path)
    out = CliRunner().invoke(main, ["train", "ymca", "--epochs", "2"])
    assert out.exit_code == 2
    assert out.stderr == ("error: data/processed/ymca.angles.csv: joint-angle file not found; make it with "
                          "`dance ingest data/raw/ymca.tsv` then `dance angles ymca`\n")
    assert not (tmp_path / "data" / "processed").exists() and not (tmp_path / "runs").exists()
    make_ymca_angles(tmp_path / "data" / "processed")
    result = train(load_config("ymca", epochs=2), progress=False)
    assert result.dir.resolve().parent == tmp_path / "runs" and result.summary.steps_per_epoch == 144


def test_learning_reduces_the_feedback_ratio_ks(tmp_path):
    """The shipped Ks config, 600 epochs (0.15 of the thesis' 4000): feedback falls, tracking improves.

    From scratch (no babbling): the feedback carries much of the first epochs' command (0.40 measured: the
    direct weights, shared and each module's own, learn within them) and over 10× less at the end (its
    ratio 0.025 at epoch 600 measured, 0.015 at 1000).
    """
    config = load_config("ks", ["run.rrd=false", "run.detail_every=100000"], epochs=600)
    assert config.architecture.babble_epochs == 0
    s = train(config, tmp_path / "run", progress=False).summary
    assert s.feedback_ratio_first10 > 0.3
    assert s.feedback_ratio_fall > 10.0
    assert s.tracking_mae_deg < 0.5 * s.feedback_only_mae_deg
    with np.load(tmp_path / "run" / "checkpoint.npz", allow_pickle=False) as z:
        weights = z["weights"]
    assert not np.array_equal(weights, config_weights(config))


def config_weights(config) -> np.ndarray:
    from imitation.config import architecture_spec

    return architecture_spec(config, load_targets(config)).init_weights(config.run.seed)


def test_no_rrd_and_the_recording_reads_back(tmp_path):
    from rerun.chunk import RrdReader

    runner = CliRunner()
    out = runner.invoke(main, ["train", "ks", "--epochs", "4", "--out", str(tmp_path / "a"), "--no-rrd"])
    assert out.exit_code == 0, out.output
    assert not (tmp_path / "a" / "recording.rrd").exists() and (tmp_path / "a" / "summary.json").exists()
    assert "tracking error" in out.output
    out = runner.invoke(main, ["train", "ks", "--epochs", "4", "--detail-every", "2", "--out", str(tmp_path / "b")])
    assert out.exit_code == 0, out.output
    store = RrdReader(tmp_path / "b" / "recording.rrd").stream().collect()
    entities, timelines, step_rows = set(), set(), {}
    for chunk in store.stream():
        entities.add(chunk.entity_path)
        timelines.update(chunk.timeline_names)
        if "step" in chunk.timeline_names:
            step_rows[chunk.entity_path] = step_rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert {"epoch", "step"} <= timelines
    detail = [f"/detail/epoch_{e:05d}" for e in (0, 2, 3)]  # detail epochs 0, 2, 3, each on its own step axis
    for entity in ("/epoch/tracking_mae_deg", "/epoch/prediction_error", "/epoch/fb_ratio", *(
            f"{d}/{e}" for d in detail for e in ("lambda", "p", "angles/l_shoulder_x", "robot/imitator/l_upper_arm",
                                                 "robot/demonstrator/l_upper_arm"))):
        assert entity in entities, entity
    assert all(step_rows[f"{d}/lambda"] == 120 and step_rows[f"{d}/robot/imitator/l_upper_arm"] == 120 for d in detail)


def test_refuses_an_existing_run_directory(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x").write_text("keep me")
    out = CliRunner().invoke(main, ["train", "ks", "--epochs", "2", "--out", str(tmp_path / "run")])
    assert out.exit_code == 2 and "never overwritten" in out.output
    assert (tmp_path / "run" / "x").read_text() == "keep me"


@pytest.mark.parametrize("setting,message", [
    ("architecture.sigma=0", "sigma (σ) must be > 0"),
    ("architecture.feedback_gain=-1", "feedback_gain must be >= 0"),
    ("architecture.modules=0", "modules must be from 1 to 64"),
    ("architecture.modules=2.5", "modules must be an integer"),
    ("architecture.forward_net=8-4-3", "'8-H-4'"),
    ("architecture.inverse_net=8-4", "IN-HIDDEN-OUT"),
    ("architecture.coupling=mosaic", "paired, efference"),
    ("architecture.variant=magic", "must be one of thesis"),
    ("architecture.nope=1", "unknown key 'architecture.nope'; allowed in architecture: babble_epochs, babble_sequences, balance"),
    ("nope.x=1", "unknown key 'nope.x'"),
    ("run.epochs=-3", "epochs must be from 1 to 1000000"),
    ("architecture.forward_net=8-5000-4", "at most 1024 hidden nodes"),
    ("run.rrd=yes", "must be true or false"),
    ("robot.active=r_shoulder_x,r_wing", "unknown joint 'r_wing'"),
    ("robot.fixed.r_elbow_x=9", "outside the joint's range"),
    ("sigma", "expected KEY=VALUE"),
])
def test_config_validation(setting, message):
    with pytest.raises(InputError, match=None) as err:
        load_config("ks", [setting])
    assert message in str(err.value) and str(err.value).startswith("--set")


def test_config_file_errors_name_the_file_and_line(tmp_path):
    base = (REPO / "imitation" / "experiments" / "ks.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(base.replace("sigma = 0.2", "sigma = -0.2"))
    with pytest.raises(InputError) as err:
        load_config(bad)
    assert err.value.source == str(bad) and "sigma" in err.value.message
    assert base.splitlines()[err.value.line - 1].startswith("sigma")
    bad.write_text(base.replace("modules = 2", "modules = \"two\""))
    with pytest.raises(InputError, match="modules must be an integer"):
        load_config(bad)
    bad.write_text(base.replace("[run]", "[run]\nepoch = 3"))
    with pytest.raises(InputError, match="unknown key 'run.epoch'"):
        load_config(bad)
    bad.write_text(base + "\n[architecture\n")
    with pytest.raises(InputError, match="not valid TOML") as err:
        load_config(bad)
    assert err.value.line == len(base.splitlines()) + 2
    with pytest.raises(InputError, match="unknown experiment 'kss'"):
        load_config("kss")
    out = CliRunner().invoke(main, ["train", str(bad)])
    assert out.exit_code == 2 and out.output.startswith("error: ")


def test_every_shipped_experiment_loads_and_thesis_files_keep_2006_values():
    names = experiment_names()
    assert {"ks", "cheerleader", "ymca", "ks-thesis", "cheerleader-thesis", "ymca-thesis"} <= set(names)
    table = {  # thesis tables 7.2–7.4: modules, epochs, K, M, σ, P, fwd/inv, RP
        "ks": (2, 4000, 2.0, 2.0, 0.2, 5.0, "8-4-4", "2-2-1"),
        "cheerleader": (3, 8000, 2.0, 2.0, 0.2, 5.0, "14-7-7", "3-3-1"),
        "ymca": (4, 12000, 3.0, 3.0, 0.1, 8.0, "8-4-4", "4-4-1"),
    }
    for name, (modules, epochs, K, M, sigma, P, net, rp) in table.items():
        for variant, rate in ((f"{name}-thesis", 0.01), (name, 0.1)):
            c = load_config(variant)
            a = c.architecture
            # the shipped configs derive M from the targets' speeds (config.derived_output_gain)
            expected_m = M if variant.endswith("-thesis") else "auto"
            assert (a.modules, c.run.epochs, a.feedback_gain, a.output_gain, a.sigma, a.error_proportion) == (
                modules, epochs, K, expected_m, sigma, P), variant
            assert (a.forward_net, a.inverse_net, a.rp_net, a.learning_rate, a.bptt_depth) == (net, net, rp, rate, 1)
        assert load_config(name).robot == load_config(f"{name}-thesis").robot
    assert to_toml(load_config("ks")).count("learning_rate = 0.1") == 1
    # "auto" resolves to the thesis' M where it holds the speeds, more for YMCA's letter jumps
    assert resolve(load_config("ks"), load_targets(load_config("ks"))).architecture.output_gain == 2.0
    assert load_config("ks", ["architecture.output_gain=auto"]).architecture.output_gain == "auto"
    with pytest.raises(InputError, match='output_gain must be a number of rad/s > 0 or "auto"'):
        load_config("ks", ["architecture.output_gain=-1"])


def test_resolved_config_round_trips_odd_strings(tmp_path):
    from dataclasses import replace

    config = replace(load_config("ks"), description='tab\t "quote" back\\slash \x01 \x7f ünï\nline')
    path = tmp_path / "c.toml"
    path.write_text(to_toml(config), encoding="utf-8")
    assert load_config(path) == config


def test_detail_doc_lists_the_columns():
    for token in ("desired_", "actual_", "m<i>_lambda", "m<i>_fwd_h<k>", "fb_ratio"):
        assert token in DETAIL_DOC


def test_load_run_and_action_generation(tmp_path):
    config = load_config("ks", ["run.rrd=false"], epochs=3)
    train(config, tmp_path / "run", progress=False)
    run = load_run(tmp_path / "run")
    assert run.epochs_done == 3
    before = run.imitator.weights.copy()
    a = run.imitator.epoch(learn=False).theta.copy()
    b = run.imitator.epoch(learn=False).theta.copy()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(run.imitator.weights, before)


def test_checkpoint_is_deterministic_and_damage_is_reported(tmp_path):
    for name in ("a", "b"):
        train(load_config("ks", ["run.rrd=false"], epochs=2), tmp_path / name, progress=False)
    for name in ("checkpoint.npz", "metrics.csv", "config.toml", "epochs/epoch_00001.parquet"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    data = (tmp_path / "a" / "checkpoint.npz").read_bytes()
    (tmp_path / "a" / "checkpoint.npz").write_bytes(data[: len(data) // 2])
    out = CliRunner().invoke(main, ["train", "--resume", str(tmp_path / "a")])
    assert out.exit_code == 2 and "damaged checkpoint" in out.output


def test_resume_refuses_other_options(tmp_path):
    out = CliRunner().invoke(main, ["train", "--resume", str(tmp_path), "--epochs", "5"])
    assert out.exit_code == 2 and "do not give --epochs" in out.output
    out = CliRunner().invoke(main, ["train", "--resume", str(tmp_path)])
    assert out.exit_code == 2 and "not a run directory" in out.output


def test_summary_reads_back_and_damage_is_one_line(tmp_path):
    from imitation.rundir import RunDir

    result = train(load_config("ks", ["run.rrd=false"], epochs=2), tmp_path / "run", progress=False)
    files = RunDir(result.dir)
    assert files.read_summary() == result.summary
    assert set(json.loads(files.summary.read_text())) == {f.name for f in fields(result.summary)}
    text = files.summary.read_text()
    for damaged, message in ((text[: len(text) // 2], "not readable JSON"),
                             (text.replace('"rp_std"', '"rp_sd"'), "damaged summary (no 'rp_std')"),
                             ("[1, 2]", "expected a JSON object")):
        files.summary.write_text(damaged)
        with pytest.raises(InputError, match=re.escape(message)) as err:
            files.read_summary()
        assert len(str(err.value).splitlines()) == 1 and str(err.value).startswith(str(files.summary))
    files.summary.unlink()
    with pytest.raises(InputError, match="no summary yet"):
        files.read_summary()
