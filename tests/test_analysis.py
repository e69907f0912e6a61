"""The thesis' figures, the hypothesis table and action generation, on a real tiny run."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from PIL import Image

from dance.cli import main
from dance.core.errors import InputError
from imitation.analysis import (
    TRANSIENT_STEPS,
    analyze,
    hypothesis_table,
    module_rgb,
    pale,
    read_detail,
    resolve_epoch,
    run_figures,
    save_figures,
)
from imitation.config import load_config
from imitation.evaluate import evaluate, movement_order, movement_segments, reorder_targets
from imitation.rundir import RunDir
from imitation.targets import Targets
from imitation.trainer import load_run, train

EPOCHS = 20


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A real 20-epoch Ks run with detail epochs 0, 10 and 19 (no recording.rrd: faster)."""
    out = tmp_path_factory.mktemp("analysis") / "ks"
    train(load_config("ks", epochs=EPOCHS, detail_every=10, rrd=False), out, progress=False)
    return out


def _one_error_line(result) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def test_every_figure_has_the_thesis_panels(run_dir):
    spec = load_run(run_dir).spec
    n, joints = spec.n_modules, len(load_config(run_dir / "config.toml").robot.active)
    figures = run_figures(run_dir, "last")
    last = EPOCHS - 1
    assert list(figures) == ["training", f"epoch_{last}", f"tracking_{last}", f"tracking_lambda_{last}",
                             *(f"attractors_{last}_module{i}" for i in range(n))]
    pairs = 2 * (spec.forward.n_hidden - 1) + 2 * (spec.inverse.n_hidden - 1)
    expected = {"training": n + 4, f"epoch_{last}": 2 * n + 2, f"tracking_{last}": joints,
                f"tracking_lambda_{last}": joints, **{f"attractors_{last}_module{i}": pairs for i in range(n)}}
    assert {stem: len(fig.axes) for stem, fig in figures.items()} == expected


def test_figures_show_the_detail_data(run_dir):
    name, path = resolve_epoch(run_dir, 10)
    detail = read_detail(path, name)
    figures = run_figures(run_dir, 10)
    # tracking: the desired and reached curves are the detail file's angles in degrees
    ax = figures["tracking_10"].axes[2]
    curves = {line.get_label(): line.get_ydata() for line in ax.lines}
    desired, reached = curves["desired θ'"], curves["reached θ"]
    np.testing.assert_allclose(desired, np.degrees(detail.angles("desired")[:, 2]))
    np.testing.assert_allclose(reached, np.degrees(detail.angles("actual")[:, 2]))
    # winner background: one pale band per run of the same winner, in that module's pale colour
    winner = detail.winner
    runs = 1 + int(np.count_nonzero(winner[1:] != winner[:-1]))
    bands = figures["tracking_lambda_10"].axes[0].patches
    assert len(bands) == runs
    assert np.allclose(bands[0].get_facecolor()[:3], pale(module_rgb(int(winner[0]))))
    # the epoch figure's last panel superposes every module's λ in its colour
    lam_ax = figures["epoch_10"].axes[-1]
    for i, line in enumerate(lam_ax.lines):
        np.testing.assert_allclose(line.get_ydata(), detail.lam[:, i])
        assert np.allclose(line.get_color(), module_rgb(i))
    # attractors: the filtered panel has exactly the steps after the transient where λ > 0.1
    att = figures["attractors_10_module0"].axes
    columns = load_run(run_dir).spec.forward.n_hidden - 1
    whole, filtered = att[0].collections[0], att[columns].collections[0]
    lam0 = detail.lam[:, 0]
    assert len(whole.get_offsets()) == detail.steps - TRANSIENT_STEPS
    assert len(filtered.get_offsets()) == int(((np.arange(detail.steps) >= TRANSIENT_STEPS) & (lam0 > 0.1)).sum())


def test_analyze_writes_readable_images_and_the_hypothesis_table(run_dir):
    result = analyze(run_dir)
    assert [p.name for p in result.files][:2] == ["training.png", f"epoch_{EPOCHS - 1}.png"]
    for path in result.files:
        assert path.is_file() and path.stat().st_size > 20_000, path
        with Image.open(path) as image:
            image.verify()
        with Image.open(path) as image:
            width, height = image.size
            assert width >= 600 and height >= 400, (path, image.size)
            assert np.asarray(image.convert("L")).std() > 10  # not a blank page
    index = json.loads((run_dir / "figures" / "figures.json").read_text())
    assert {f["file"]: f["panels"] for f in index["figures"]} == {p.name: result.panels[p.stem] for p in result.files}
    assert index["transient_steps"] == TRANSIENT_STEPS
    summary = json.loads((run_dir / "summary.json").read_text())
    table = "\n".join(result.table)
    h1 = next(line for line in result.table if line.startswith("H1"))
    assert f"{summary['nmi_winner_context']:.3f}" in h1
    assert ("yes" if summary["hypotheses"]["H1"]["holds"] else "no") in h1.split()[-1]
    h3 = next(line for line in result.table if line.startswith("H3"))
    assert f"{summary['nmi_prior_context']:.3f}; {summary['rp_context_spread']:.3f}" in h3
    assert ">= 0.80; >= 0.30" in h3 and "H2" in table and "NMI(argmax p, context)" in h3
    corr = next(line for line in result.table if "corr(p, λ)" in line)
    assert "no test of H3" in corr and f"{summary['rp_lambda_corr']:.3f}" in corr


def test_pdf_figures(run_dir, tmp_path):
    figures = run_figures(run_dir, 0)
    written = save_figures({"training": figures["training"]}, tmp_path, "pdf")
    assert written[0].read_bytes()[:5] == b"%PDF-" and written[0].stat().st_size > 10_000


def test_hypothesis_table_marks_what_holds(run_dir):
    entry = {"hypotheses": {
        "H1": {"value": 0.91, "threshold": 0.8, "holds": True},
        "H2": {"value": 0.25, "threshold": 0.8, "holds": False},
        "H3": {"value": {"nmi_prior_context": None, "rp_context_spread": 0.01},
               "threshold": {"nmi_prior_context": 0.8, "rp_context_spread": 0.3}, "holds": False}},
        "purity": 0.97}
    summary = replace(RunDir(run_dir).read_summary(), epochs=100, **entry)
    evaluation = replace(evaluate(run_dir, rrd=False).report, shuffled=True, **entry)
    lines = hypothesis_table(summary, evaluation)
    assert "training (epoch 99)" in lines[0] and "reordered" in lines[0]
    rows = {line[:2]: line for line in lines if line[:2] in ("H1", "H2", "H3")}
    assert rows["H1"].count("0.910  yes") == 2
    assert rows["H2"].count("0.250  no") == 2
    assert "n/a; 0.010  no" in rows["H3"]
    older = {"value": {"rp_lambda_corr": 0.998, "rp_context_spread": 0.001},  # a run dir that tested corr(p, λ)
             "threshold": {"rp_lambda_corr": 0.8, "rp_context_spread": 0.3}, "holds": False}
    summary = replace(summary, hypotheses={**entry["hypotheses"], "H3": older})
    assert "0.998; 0.001  no" in next(line for line in hypothesis_table(summary) if line.startswith("H3"))
    assert hypothesis_table(None)[0].startswith("hypotheses: no summary.json")


def test_bad_run_dir_and_epoch_exit_2_with_one_line(run_dir, tmp_path):
    runner = CliRunner()
    line = _one_error_line(runner.invoke(main, ["analyze", str(tmp_path / "nope")]))
    assert "not a run directory" in line
    line = _one_error_line(runner.invoke(main, ["analyze", str(run_dir), "--epoch", "5"]))
    assert "no detail file for epoch 5" in line and "0, 10, 19" in line
    assert "'last' or 'eval'" in _one_error_line(runner.invoke(main, ["analyze", str(run_dir), "--epoch", "final"]))
    assert "not a run directory" in _one_error_line(runner.invoke(main, ["run", str(tmp_path)]))
    assert "--shuffle-movements" in _one_error_line(runner.invoke(main, ["run", str(run_dir), "--seed", "3"]))
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.toml").write_text((run_dir / "config.toml").read_text())
    assert "no checkpoint" in _one_error_line(runner.invoke(main, ["run", str(broken)]))


def test_run_writes_eval_json_detail_and_recording(run_dir):
    from rerun.chunk import RrdReader

    weights = (run_dir / "checkpoint.npz").read_bytes()
    result = CliRunner().invoke(main, ["run", str(run_dir), "--epochs", "3"])
    assert result.exit_code == 0, result.output
    assert "3 identical epochs" in result.output
    assert (run_dir / "checkpoint.npz").read_bytes() == weights  # learning off: nothing saved back
    report = json.loads((run_dir / "eval.json").read_text())
    assert report["epochs"] == 3 and report["epochs_identical"] is True and report["shuffled"] is False
    assert report["movement_order"] == ["left K", "right K"] and report["trained_epochs"] == EPOCHS
    for key in ("tracking_mae_deg", "feedback_ratio_mean", "transitions", "rp_mean", "rp_std", "nmi_winner_context",
                "purity", "boundary_f1", "nmi_prior_context", "rp_lambda_corr", "rp_context_spread",
                "context_assignment"):
        assert key in report, key
    assert set(report["hypotheses"]) == {"H1", "H2", "H3"}
    trained = pq.read_table(run_dir / "epochs" / f"epoch_{EPOCHS - 1:05d}.parquet")
    detail = pq.read_table(run_dir / "eval" / "epoch_eval.parquet").to_pandas()
    assert list(detail.columns) == trained.column_names and len(detail) == 120
    # the numbers in eval.json are the detail file's
    winner = detail[["m0_lambda", "m1_lambda"]].to_numpy().argmax(axis=1)
    assert report["transitions"] == 1 + int(np.count_nonzero(winner[1:] != winner[:-1]))
    joints = [c.removeprefix("desired_") for c in detail.columns if c.startswith("desired_")]
    error = np.abs(detail[[f"desired_{j}" for j in joints]].to_numpy() - detail[[f"actual_{j}" for j in joints]].to_numpy())
    assert report["tracking_mae_deg"] == pytest.approx(np.degrees(error.mean()))
    entities = {c.entity_path for c in RrdReader(run_dir / "eval.rrd").stream().collect().stream()}
    for entity in ("/step/lambda", "/step/p", "/step/fb_ratio", "/eval/about", "/robot/imitator/r_upper_arm",
                   "/robot/demonstrator/l_upper_arm", f"/step/angles/{joints[0]}"):
        assert entity in entities, entity
    # the run's eval epoch is drawable too
    assert "epoch_eval" in run_figures(run_dir, "eval")


def test_shuffled_movements_change_the_order_and_are_recorded(run_dir):
    evaluation = evaluate(run_dir, shuffle=True, seed=4)
    report = evaluation.report
    assert report.shuffled is True and report.shuffle_seed == 4
    assert report.movement_order == ["right K", "left K"] and report.permutation == [1, 0]
    assert [m.original_start for m in report.movements] == [60, 0]
    assert set(report.recognition.recognised) == {"left K", "right K"}
    reference = report.reference.context_assignment
    assert report.recognition.recognised == {k: report.context_assignment[k] == v for k, v in reference.items()}
    assert RunDir(run_dir).read_evaluation() == report  # eval.json reads back as written
    detail = pq.read_table(run_dir / "eval" / "epoch_eval.parquet").to_pandas()
    trained = pq.read_table(run_dir / "epochs" / "epoch_00000.parquet").to_pandas()
    assert detail["context_label"].iloc[0] == "right K" and detail["context_label"].iloc[-1] == "left K"
    np.testing.assert_array_equal(detail["desired_l_hip_y"].to_numpy()[:60], trained["desired_l_hip_y"].to_numpy()[60:])
    np.testing.assert_array_equal(detail["desired_l_hip_y"].to_numpy()[60:], trained["desired_l_hip_y"].to_numpy()[:60])
    assert report.start_pose == pytest.approx(dict(zip(report.start_pose, [
        trained[f"desired_{j}"].iloc[59] for j in report.start_pose])))
    assert "reordered with seed 4" in "\n".join(evaluation.summary_lines())


def test_movement_order_is_seeded_and_never_the_original():
    orders = {tuple(movement_order(4, seed)) for seed in range(40)}
    assert (0, 1, 2, 3) not in orders and len(orders) > 5
    assert all(sorted(o) == [0, 1, 2, 3] for o in orders)
    assert movement_order(4, 7) == movement_order(4, 7)
    with pytest.raises(InputError, match="nothing to reorder"):
        movement_order(1, 0)


def test_reorder_targets_keeps_each_movement_and_its_context():
    angles = np.arange(10, dtype=float)[:, None] * np.array([[1.0, -1.0]])
    context = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 0])
    targets = Targets("t", ("a", "b"), angles, np.array([5.0, 6.0]), context, ("x", "y", "z"))
    assert movement_segments(context) == [(0, 3, 0), (3, 5, 1), (5, 9, 2), (9, 10, 0)]
    same = reorder_targets(targets, [0, 1, 2, 3])
    np.testing.assert_array_equal(same.angles, angles)
    np.testing.assert_array_equal(same.initial, targets.initial)
    moved = reorder_targets(targets, [2, 0, 3, 1])
    np.testing.assert_array_equal(moved.angles[:, 0], [5, 6, 7, 8, 0, 1, 2, 9, 3, 4])
    np.testing.assert_array_equal(moved.context, [2, 2, 2, 2, 0, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(moved.initial, angles[4])  # where movement z began
