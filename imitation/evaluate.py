"""Action generation (``dance run``): the trained architecture imitates with learning off.

``evaluate(run_dir)`` loads the run's latest weights (``trainer.load_run``) and runs one
epoch of the same loop with learning off (thesis §5.5): the robot starts from the target's
initial pose with the networks' memories cleared, and the modules, the responsibilities
and the feedback controller act exactly as in training, but no weight changes.

Recognition test (``shuffle=True``, the thesis' future work). The target's movements —
its contiguous context segments, e.g. "left K", "right K" — are put in another order,
each keeping its own context, and the architecture imitates the reordered sequence. The
order is a permutation drawn from ``seed`` (``numpy.random.default_rng(seed)``); if it
comes out as the trained order, it is rotated by one so the order always changes. The
robot starts from the pose the demonstrator had when the new first movement began in the
original sequence (the target's initial pose if it was the first, else the target angle
just before it), so each movement starts as it was trained and the identity order
reproduces the plain evaluation exactly; where reordered movements meet, the target may
jump (the feedback controller and the modules must cope, as they would with a new dance).
A movement counts as *recognised* when the module winning most of its steps is the one
that wins it in the trained order under the same mode (an action-generation epoch of the
original sequence, the reference); ``steps_recognised`` gives the share of its steps won
by that module. Where the reference gives several movements the same module (at worst one
module wins everything) recognition is a weak test: ``reference_distinct`` says whether
the reference gives each movement its own module.

Modes (``MODES``, eval.json's ``modes``). Besides the evaluated epoch, every evaluation
runs one action-generation epoch in each mode and records ``rundir.ModeNumbers`` for it:
``feedback`` (the architecture as trained), ``feedforward`` (K = 0: the commands of the
inverse models alone, so the tracking is the learnt skill's), ``no_context`` (no label:
the predictors get the constant control input (1/C, …, 1/C) and their priors are the
responsibilities recognised from the demonstration, ``imitation.recognition``),
``no_context_feedforward`` (neither the label nor the feedback: what the imitator does on
its own), and ``shuffled`` / ``shuffled_feedforward`` (the first two on
the movements reordered with ``seed``, as ``shuffle`` reorders them; left out for a target
of one movement). NMI and boundary F1 score the winners against the true movements.
Two more (``TUNED_MODES``) give the imitator and the feedback controller alone the same
tuning budget on the trained order: ``feedback_tuned`` (the architecture as trained, K the
best of ``metrics.FEEDBACK_GAINS``) and ``feedback_only_tuned`` (the modules off, the
feedback controller alone with its best K: the tuned feedback-only baseline of
``dance compare``, here on the run's own robot and targets); their ``feedback_gain`` is the
K chosen, and eval.json's ``tuned_feedback_ratio`` is the first's tracking error over the
second's.

Several epochs (``epochs > 1``): without learning an epoch depends only on the weights
(robot reset, memories cleared, deterministic physics), so every epoch is the same. They
are run anyway, their identity is checked and recorded (``epochs_identical``), and the
numbers are those of the (single) evaluated epoch.

Outputs, written atomically (the report last):

``eval/epoch_eval.parquet``  per-step detail of the evaluated epoch (``trainer.DETAIL_DOC``;
                             step, context and targets in the evaluated order)
``eval.rrd``                 per-step series on a ``step`` timeline and the imitator
                             (coloured by the winning module) beside the translucent
                             demonstrator, like ``recording.rrd``
``eval.json``                the metrics of the evaluated epoch under summary.json's names,
                             the hypothesis numbers (``imitation.metrics``), the movement
                             order and, for a reordering, the recognition per movement
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import rerun as rr
import rerun.blueprint as rrb

from dance.core.errors import InputError
from dance.core.rrd import close_rrd, open_rrd

from .architecture import EpochLog, Imitator
from .curriculum import movement_order, movement_segments, reorder_targets
from .loop_gain import loop_gains
from .metrics import context_assignment, detail_hypotheses, epoch_mode_numbers, tuned_feedback, tuned_ratio
from .recording import log_epoch_steps, robot_drawings, style_step_series
from .rundir import EvalMovement, EvalRecognition, EvalReference, EvalReport, ModeNumbers, RunDir, metric_columns
from .targets import Targets
from .trainer import Run, detail_table, epoch_metrics, load_run

__all__ = [
    "APPLICATION_ID",
    "MODES",
    "TUNED_MODES",
    "Evaluation",
    "evaluate",
    "evaluate_modes",
    "movement_order",
    "movement_segments",
    "reorder_targets",
    "write_eval_recording",
]

#: The application id of eval.rrd (each kind of recording has its own layout).
APPLICATION_ID = "dance_eval"


#: the modes of every evaluation: name → (test mode of ``Imitator.imitate``, movements reordered)
MODES: dict[str, tuple[str, bool]] = {
    "feedback": ("feedback", False),
    "feedforward": ("feedforward", False),
    "no_context": ("no_context", False),
    "no_context_feedforward": ("no_context_feedforward", False),
    "shuffled": ("feedback", True),
    "shuffled_feedforward": ("feedforward", True),
}
#: the modes with K tuned (``metrics.tuned_feedback``, the trained order): name → the modules act
TUNED_MODES: dict[str, bool] = {"feedback_tuned": True, "feedback_only_tuned": False}

# ------------------------------------------------------------------ movement reordering
# ``movement_order``, ``movement_segments`` and ``reorder_targets`` are
# ``imitation.curriculum``'s (training reorders movements too), named here as well.


# ------------------------------------------------------------------------- evaluation


@dataclass
class Evaluation:
    """The outcome of ``evaluate``: where it wrote and what eval.json holds."""

    dir: Path
    report: EvalReport

    def summary_lines(self) -> list[str]:
        """What `dance run` prints: the evaluated epoch's numbers and where it wrote."""
        r = self.report
        lines = [
            f"{r.experiment}: action generation (learning off) after {r.trained_epochs} trained epochs"
            + (f", {r.epochs} identical epochs" if r.epochs > 1 and r.epochs_identical else "")
            + (f", {r.epochs} epochs (NOT identical: see eval.json)" if r.epochs > 1 and not r.epochs_identical else ""),
            f"  movements: {' -> '.join(r.movement_order)}"
            + (f" (reordered with seed {r.shuffle_seed}; trained order {' -> '.join(r.original_order)})"
               if r.shuffled else ""),
            f"  tracking error {r.tracking_mae_deg:.2f} deg; feedback ratio {r.feedback_ratio_mean:.3f}; "
            f"winner transitions {r.transitions}; p mean {r.rp_mean:.3f}, s.d. {r.rp_std:.3f}",
            "  winning module per movement: " + ", ".join(f"{k} -> {v}" for k, v in r.context_assignment.items()),
        ]
        rec = r.recognition
        if rec:
            marks = ", ".join(f"{k} {'yes' if ok else 'no'} ({rec.steps_recognised[k]:.0%} of steps)"
                              for k, ok in rec.recognised.items())
            lines.append(f"  recognised (same module as in the trained order): {marks}"
                         + ("" if rec.reference_distinct else
                            "  [weak test: in the trained order some movements share a module]"))
        for name, m in (r.modes or {}).items():
            lines.append(f"  mode {name:<22} tracking {m.tracking_mae_deg:6.2f} deg (max {m.tracking_max_deg:6.2f}); "
                         f"feedback share {m.feedback_share:.3f}; NMI {_number(m.nmi_winner_context)}; "
                         f"boundary F1 {_number(m.boundary_f1)}; transitions {m.transitions}"
                         + ("" if m.feedback_gain is None else f"; K {m.feedback_gain:g} 1/s"))
        if r.tuned_feedback_ratio is not None:
            lines.append(f"  each with its best K: imitator / feedback controller alone = {r.tuned_feedback_ratio:.3f}")
        if r.loop_gain:
            lines.append("  inverse models' loop gain du/dv* (feedforward, median; 1: an offset is removed in one step): "
                         + ", ".join(f"{j} {g:.2f}" for j, g in r.loop_gain.items()))
        files = [RunDir.EVAL_JSON, RunDir.EVAL_DETAIL] + ([RunDir.EVAL_RRD] if r.files.get("recording") else [])
        lines.append(f"  wrote {self.dir}/ ({', '.join(files)})")
        return lines


def _number(v: float | None) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.2f}"


def _summary_metrics(log: EpochLog, targets_scaled: np.ndarray, targets: Targets, n: int) -> dict:
    """The numbers summary.json reports for an epoch, under the same names."""
    row = epoch_metrics(log, targets_scaled, targets.angles)
    col = dict(zip(metric_columns(n)[1:], (float(v) for v in row)))
    return {
        "tracking_mae_deg": col["tracking_mae_deg"],
        "feedback_ratio_mean": col["fb_ratio_mean"],
        "feedback_ratio_std": col["fb_ratio_std"],
        "transitions": int(col["transitions"]),
        "rp_mean": col["rp_mean"],
        "rp_std": col["rp_std"],
        "prediction_error": [col[f"pred_err_{i}"] for i in range(n)],
        "prediction_error_lambda": [col[f"pred_err_lambda_{i}"] for i in range(n)],
        "u_fb_sum": col["u_fb_sum"],
        "abs_error_sum": col["abs_error_sum"],
    }


def _copy_log(log: EpochLog) -> EpochLog:
    return type(log)(*(a.copy() for a in log))


def _logs_equal(a: EpochLog, b: EpochLog) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b))


def _run_epochs(imitator: Imitator, epochs: int) -> tuple[EpochLog, bool]:
    first = _copy_log(imitator.epoch(learn=False))
    identical = True
    for _ in range(epochs - 1):
        identical &= _logs_equal(first, imitator.epoch(learn=False))
    return first, identical


def _assignment_share(winner: np.ndarray, labels: np.ndarray, assignment: dict[str, int]) -> dict[str, float]:
    return {label: float(np.mean(winner[labels == label] == module)) for label, module in assignment.items()}


def _movements(segments: list[tuple[int, int, int]], order: list[int], labels: tuple[str, ...]) -> list[EvalMovement]:
    """The movements in the evaluated ``order``, with where each starts then and in training."""
    start, movements = 0, []
    for k in order:
        s, e, c = segments[k]
        movements.append(EvalMovement(label=labels[c], steps=e - s, start=start, original_start=s))
        start += e - s
    return movements


def _recognition_test(run: Run, winner: np.ndarray, targets: Targets,
                      assignment: dict[str, int]) -> tuple[EvalReference, EvalRecognition]:
    """The trained order under the same mode (the reference), and which movements are recognised."""
    original, labels = run.targets, run.targets.labels
    ref_log, _ = _run_epochs(run.imitator, 1)
    reference = context_assignment(np.argmax(ref_log.lam, axis=1), np.array(labels, dtype=object)[original.context])
    numbers = _summary_metrics(ref_log, run.imitator.targets_scaled, original, run.spec.n_modules)
    step_labels = np.array(labels, dtype=object)[targets.context]
    return (
        EvalReference(order=[labels[c] for _, _, c in movement_segments(original.context)],
                      context_assignment=reference, tracking_mae_deg=numbers["tracking_mae_deg"],
                      feedback_ratio_mean=numbers["feedback_ratio_mean"], transitions=numbers["transitions"]),
        EvalRecognition(recognised={label: assignment[label] == reference[label] for label in reference},
                        steps_recognised=_assignment_share(winner, step_labels, reference),
                        all_recognised=all(assignment[label] == reference[label] for label in reference),
                        reference_distinct=len(set(reference.values())) == len(reference)),
    )


def evaluate_modes(run: Run, seed: int = 0) -> dict[str, ModeNumbers]:
    """One action-generation epoch of the trained run in each of ``MODES``.

    Parameters
    ----------
    run
        The trained run (``trainer.load_run``); its weights are not changed.
    seed
        Seed of the movement order of the shuffled modes (``movement_order``).

    Returns
    -------
    dict[str, ModeNumbers]
        Mode name → its numbers, in the order of ``MODES`` then ``TUNED_MODES``; the
        shuffled modes only for targets of two or more movements.
    """
    tolerance = run.config.hypotheses.boundary_tolerance
    segments = movement_segments(run.targets.context)
    shuffled = reorder_targets(run.targets, movement_order(len(segments), seed)) if len(segments) > 1 else None
    out = {}
    for name, (mode, reordered) in MODES.items():
        targets = shuffled if reordered else run.targets
        if targets is not None:
            out[name] = ModeNumbers(**epoch_mode_numbers(run.imitator.imitate(mode, targets), targets, tolerance))
    for name, feedforward in TUNED_MODES.items():
        gain, numbers = tuned_feedback(run.imitator, run.targets, feedforward, tolerance)
        out[name] = ModeNumbers(**numbers, feedback_gain=gain)
    return out


def _loop_gain(run: Run) -> dict[str, float]:
    """Per joint, the median loop gain of the inverse models over the trained order without feedback."""
    gains = np.median(loop_gains(run.imitator, run.imitator.imitate("feedforward")), axis=0)
    return {joint: float(g) for joint, g in zip(run.targets.joints, gains)}


def evaluate(run_dir: str | Path, epochs: int = 1, shuffle: bool = False, seed: int | None = None,
             rrd: bool = True) -> Evaluation:
    """`dance run`: the trained run imitates with learning off; writes eval.json and its files.

    Parameters
    ----------
    run_dir
        A run directory of ``dance train``.
    epochs
        Evaluation epochs (without learning all are the same; more only checks that).
    shuffle
        Put the movements in another order (a recognition test).
    seed
        Seed of that order (default 0); only with ``shuffle``.
    rrd
        Write eval.rrd.

    Returns
    -------
    Evaluation
        The run directory and eval.json's contents.

    Raises
    ------
    InputError
        For a bad option, a folder that is not a run directory, or a run with no
        trained epoch.
    """
    if epochs < 1:
        raise InputError("--epochs", f"must be at least 1, got {epochs}")
    if seed is not None and not shuffle:
        raise InputError("--seed", "only chooses the movement order; give it with --shuffle-movements")
    run = load_run(run_dir)
    files = run.files
    if run.epochs_done == 0:
        raise InputError(files.checkpoint, "no epoch trained yet; nothing to evaluate")
    n, original = run.spec.n_modules, run.targets
    segments = movement_segments(original.context)
    order = movement_order(len(segments), 0 if seed is None else seed) if shuffle else list(range(len(segments)))
    targets = reorder_targets(original, order) if shuffle else original
    imitator = run.imitator if not shuffle else Imitator(run.spec, run.imitator.robot, targets, run.imitator.weights.copy())
    log, identical = _run_epochs(imitator, epochs)
    table = detail_table(log, targets, run.spec)
    hypotheses = detail_hypotheses(table, n, run.config.hypotheses)
    movements = _movements(segments, order, original.labels)
    reference, recognition = (_recognition_test(run, np.argmax(log.lam, axis=1), targets,
                                                hypotheses["context_assignment"]) if shuffle else (None, None))
    first = movements[0]
    modes = evaluate_modes(run, 0 if seed is None else seed)
    report = EvalReport(
        mode="action generation (learning off)",
        experiment=run.config.experiment,
        variant=run.config.architecture.variant,
        seed=run.config.run.seed,
        trained_epochs=run.epochs_done,
        steps_per_epoch=targets.steps,
        epochs=epochs,
        epochs_identical=bool(identical),
        shuffled=bool(shuffle),
        shuffle_seed=(0 if seed is None else seed) if shuffle else None,
        permutation=order,
        movement_order=[m.label for m in movements],
        original_order=[original.labels[c] for _, _, c in segments],
        movements=movements,
        start_pose=dict(zip(targets.joints, (float(a) for a in targets.initial))),
        start_pose_from=("the target's initial pose" if first.original_start == 0 else
                         f"the target angle before step {first.original_start} of the trained sequence "
                         f"(where {first.label} began)"),
        **_summary_metrics(log, imitator.targets_scaled, targets, n),
        **hypotheses,
        files={"detail": RunDir.EVAL_DETAIL, "recording": RunDir.EVAL_RRD if rrd else None},
        training_assignment=files.training_assignment(),
        reference=reference,
        recognition=recognition,
        modes=modes,
        tuned_feedback_ratio=tuned_ratio(modes["feedback_tuned"].tracking_mae_deg,
                                         modes["feedback_only_tuned"].tracking_mae_deg),
        loop_gain=_loop_gain(run),
    )
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    record = (lambda path: write_eval_recording(path, run, targets, table, report)) if rrd else None
    files.write_evaluation(report, buf.getvalue(), record)
    return Evaluation(files.path, report)


# -------------------------------------------------------------------------- recording


def _eval_blueprint(joints, ratio_top: float) -> rrb.Blueprint:
    def plot(name: str, entity: str, **kw) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=f"/step/{entity}", plot_legend=rrb.PlotLegend(visible=False), **kw)

    unit = rrb.ScalarAxis(range=(-0.02, 1.02))
    def movement() -> rrb.StateTimelineView:  # a view has one parent: one per tab
        return rrb.StateTimelineView(name="movement", origin="/step/movement")

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="imitator (colour of the winning module) and demonstrator (grey)", origin="/robot",
                    eye_controls=rrb.EyeControls3D(position=(4.0, 0.55, 1.6), look_target=(0.0, 0.55, 1.0), eye_up=(0, 0, 1)),
                ),
                rrb.TextDocumentView(name="evaluation", origin="/eval/about"),
                row_shares=[3, 1],
            ),
            rrb.Tabs(
                rrb.Vertical(
                    movement(),
                    plot("λ per module (colour of the module)", "lambda", axis_y=unit),
                    plot("prior p per module", "p", axis_y=unit),
                    plot("feedback ratio |u_fb|/|u|", "fb_ratio", axis_y=rrb.ScalarAxis(range=(0.0, ratio_top))),
                    plot("prediction error per module", "prediction_error"),
                    row_shares=[3, 3, 3, 3, 3], name="modules",
                ),
                rrb.Vertical(
                    movement(),
                    rrb.Grid(*[plot(f"{j} (deg): blue desired, orange actual", f"angles/{j}") for j in joints]),
                    row_shares=[1, 4], name="desired vs actual",
                ),
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline="step", fps=20.0, play_state="playing", loop_mode="all"),
        collapse_panels=True,
    )


def _about(report: EvalReport) -> str:
    r = report
    text = [f"## {r.experiment}: action generation (learning off)",
            f"After **{r.trained_epochs}** trained epochs. Movements: **{' → '.join(r.movement_order)}**"
            + (f" (reordered, seed {r.shuffle_seed}; trained: {' → '.join(r.original_order)})" if r.shuffled else ""),
            f"Tracking error **{r.tracking_mae_deg:.2f}°**, feedback ratio {r.feedback_ratio_mean:.3f}, "
            f"{r.transitions} winner transitions.",
            "Winning module per movement: " + ", ".join(f"{k} → module {v}" for k, v in r.context_assignment.items())]
    if r.recognition:
        text.append("Recognised: " + ", ".join(f"{k} {'✓' if ok else '✗'}" for k, ok in r.recognition.recognised.items()))
    text.append("Opaque robot: the imitator, coloured by the module with the largest λ. Translucent: the demonstrator "
                "grey (the target angles).")
    return "\n\n".join(text)


def write_eval_recording(path: Path, run: Run, targets: Targets, table: pa.Table, report: EvalReport) -> None:
    """Write eval.rrd at ``path``.

    Parameters
    ----------
    path
        Where to write (a temp path of an ``OutputSet``).
    run
        The evaluated run (``trainer.load_run``).
    targets
        The targets as evaluated (possibly reordered).
    table
        The evaluated epoch's detail (``trainer.detail_table``).
    report
        eval.json's contents (the text panel and the movements' marks).
    """
    n, joints = run.spec.n_modules, targets.joints
    ratio = table.column("fb_ratio").to_numpy()
    ratio_top = max(1.0, float(np.percentile(ratio, 99)) * 1.1) if ratio.size else 1.0
    blueprint = _eval_blueprint(joints, ratio_top)
    rec = open_rrd(path, blueprint, recording_id=f"{run.config.experiment}-{run.config.run.seed}-eval",
                   application_id=APPLICATION_ID)
    imitator, demonstrator = robot_drawings(rec, run.config.robot.fixed)
    style_step_series(rec, n, joints)
    rec.log("eval/about", rr.TextDocument(_about(report), media_type=rr.MediaType.MARKDOWN), static=True)
    step = table.column("step").to_numpy().astype(np.int64)
    log_epoch_steps(rec, table, n, joints, step, imitator, demonstrator)
    for m in report.movements:
        rec.set_time("step", sequence=m.start)
        rec.log("eval/movement", rr.TextLog(f"movement {m.label} ({m.steps} steps)"))
    close_rrd(rec)
