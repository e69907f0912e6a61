"""`dance recognize`: the trained architecture watches a demonstration and names its movements.

No context label is given: the responsibilities come from the modules' own inverse and
forward models (``imitation.recognition``, HAMMER's way), step by step and causally. The
demonstration is the run's own targets, the same movements in another order
(``shuffle_seed``, as ``dance run --shuffle-movements`` reorders them), or any joint-angle
CSV of ``dance angles`` over the run's joints (its contexts are used only to score).

Outputs, written together and atomically (``RUN_DIR`` or ``out``), the JSON last:

``recognition.csv``   step, true movement, winner, the movement the winner stands for
                      (the training assignment: the movement it won most of, from
                      summary.json), the baseline's movement, λ per module, and
                      ``switch_prob``: the step's α_t, lower where the demonstrator hardly moves
``recognition.rrd``   the demonstrator coloured by the recognised module, true, recognised
                      and baseline movement as state timelines, λ and the evidence per module,
                      α_t
``recognition.json``  ``nmi_winner_context``, ``boundary_f1``, ``switch_latency_steps``
                      (median over the movement changes of the steps to the nearest winner
                      change, early or late, within half a movement; ``switch_latencies``),
                      ``latencies``, ``share_correct`` (steps whose winner
                      stands for the true movement), the settings and the epoch of the
                      weights (``trained_epochs``), and ``baseline``: the same numbers for
                      the simple baseline a reviewer would try first — the movement of the
                      nearest trained posture, filtered with α at every step (``imitation.posture_baseline``),
                      and ``skill``: each movement performed by each module in turn, feedforward
                      and without the label — whether its owner performs it best, the skill the
                      models' recognition can find (``imitation.skill``)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from dance.core.errors import InputError
from dance.core.files import OutputSet
from dance.core.rrd import close_rrd, log_states, open_rrd

from .evaluate import movement_order, movement_segments, reorder_targets
from .metrics import boundary_f1, change_points, nmi
from .posture_baseline import VELOCITY_WEIGHT, nearest_posture_movements
from .recognition import DEFAULT_SETTINGS, RecognitionSettings, filter_responsibilities, switching_probabilities
from .recording import module_color, movement_palette, robot_drawings
from .rundir import RunDir
from .skill import movement_skill
from .targets import Targets, read_angles_csv
from .trainer import load_run

__all__ = ["APPLICATION_ID", "Recognition", "recognize", "switch_latencies"]

#: The application id of recognition.rrd (each kind of recording has its own layout).
APPLICATION_ID = "dance_recognize"
CSV, JSON, RRD = RunDir.RECOGNITION


@dataclass
class Recognition:
    """What `dance recognize` found: recognition.json's contents and where it wrote."""

    dir: Path
    report: dict

    def summary_lines(self) -> list[str]:
        """What the command prints."""
        r = self.report
        b = r["baseline"]
        return [
            f"{r['experiment']}: recognition without the label after {r['trained_epochs']} trained epochs "
            f"({r['steps']} steps, movements {' -> '.join(r['movement_order'])})",
            f"  NMI {_number(r['nmi_winner_context'])}; boundary F1 {_number(r['boundary_f1'])} "
            f"(±{r['boundary_tolerance']} steps); median switch latency {_number(r['switch_latency_steps'])} steps; "
            f"steps recognised {_number(r['share_correct'])}",
            f"  baseline, the nearest trained posture's movement: NMI {_number(b['nmi_winner_context'])}; "
            f"boundary F1 {_number(b['boundary_f1'])}; median switch latency {_number(b['switch_latency_steps'])} steps; "
            f"steps recognised {_number(b['share_correct'])}",
            *_skill_lines(r.get("skill")),
            f"  wrote {self.dir}/ ({CSV}, {JSON}" + (f", {RRD})" if r["files"]["recording"] else ")"),
        ]


def _skill_lines(skill: dict | None) -> list[str]:
    """recognition.json's ``skill`` in a line, and one per movement another module performs better."""
    if skill is None:
        return []
    lines = [f"  skill, each movement by each module (feedforward, no label): its owner performs "
             f"{skill['owner_best']} of {len(skill['movements'])} best"]
    for name, owner, best, errors in zip(skill["movements"], skill["owner"], skill["best_module"], skill["tracking_deg"]):
        if best != owner:
            lines.append(f"    {name}: module {best} {errors[best]:.2f} deg against its owner's (module {owner}) "
                         f"{errors[owner]:.2f} deg")
    return lines


def _number(v) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.2f}"


def switch_latencies(winner: np.ndarray, context: np.ndarray) -> list[int]:
    """Per movement change: the steps between it and the nearest winner change.

    A winner change belongs to a movement change when it lies within half a movement of it
    (between the midpoints of the movements on either side), before or after it; one that
    comes early counts as much as one that comes late. A movement change with no winner
    change near it counts the half-movements' length, as if it were never followed.

    Parameters
    ----------
    winner, context
        The recognised module and the true movement per step.

    Returns
    -------
    list[int]
        One latency (≥ 0 steps) per change of ``context``.

    Examples
    --------
    >>> switch_latencies(np.array([0, 0, 0, 1, 1, 1]), np.array([0, 0, 1, 1, 1, 1]))
    [1]
    >>> switch_latencies(np.array([0, 1, 1, 1, 1, 1]), np.array([0, 0, 1, 1, 1, 1]))
    [1]
    """
    changes, switches = change_points(context), change_points(winner)
    bounds = np.r_[0, changes, len(context)]
    out = []
    for k, change in enumerate(changes):
        lo = (bounds[k] + change) // 2
        hi = (change + bounds[k + 2] + 1) // 2
        near = switches[(switches >= lo) & (switches < hi)]
        out.append(int(np.abs(near - change).min()) if near.size else int(max(change - lo, hi - change)))
    return out


def _demonstration(run, target: str | Path | None, shuffle_seed: int | None) -> Targets:
    if target is not None and shuffle_seed is not None:
        raise InputError("--shuffle", "reorders the run's own movements; leave it out with a TARGET file")
    if target is not None:
        return read_angles_csv(target, run.targets.joints)
    if shuffle_seed is None:
        return run.targets
    segments = movement_segments(run.targets.context)
    if len(segments) < 2:
        raise InputError("--shuffle", f"the run's targets hold one movement ({run.targets.labels[0]}); nothing to reorder")
    return reorder_targets(run.targets, movement_order(len(segments), shuffle_seed))


def _scores(winner: np.ndarray, named: np.ndarray, demo: Targets, tolerance: int, known: bool) -> dict:
    """NMI, boundary F1, latencies and the share of steps named right, of one labelling."""
    latencies = switch_latencies(winner, demo.context)
    true_labels = np.array(demo.labels, dtype=object)[demo.context]
    return {
        "nmi_winner_context": nmi(winner, demo.context),
        "boundary_f1": boundary_f1(winner, demo.context, tolerance),
        "switch_latency_steps": float(np.median(latencies)) if latencies else None,
        "latencies": latencies,
        # only where the demonstration's movements are the ones the run was trained on
        "share_correct": float(np.mean(named == true_labels)) if known else None,
        "transitions": int(change_points(winner).size),
    }


def _report(run, demo: Targets, lam: np.ndarray, baseline: np.ndarray, baseline_named: np.ndarray,
            assignment: dict[str, int], stands_for: dict[int, str], settings: RecognitionSettings,
            recording: bool) -> dict:
    winner = lam.argmax(axis=1)
    tolerance = run.config.hypotheses.boundary_tolerance
    named = np.array([stands_for.get(int(w), "") for w in winner], dtype=object)
    return {
        "experiment": run.config.experiment,
        "seed": run.config.run.seed,
        "trained_epochs": run.epochs_done,
        "steps": demo.steps,
        "movement_order": [demo.labels[c] for _, _, c in movement_segments(demo.context)],
        **_scores(winner, named, demo, tolerance, set(demo.labels) <= set(assignment)),
        "boundary_tolerance": tolerance,
        "training_assignment": assignment,
        "settings": asdict(settings),
        "baseline": {
            "method": "the movement of the nearest trained posture (leave one out), filtered with the same switch_prob at every step",
            "velocity_weight": VELOCITY_WEIGHT,
            **_scores(baseline, baseline_named, demo, tolerance, set(demo.labels) <= set(run.targets.labels)),
        },
        "files": {"table": CSV, "recording": RRD if recording else None},
    }


def _csv_bytes(demo: Targets, lam: np.ndarray, alpha: np.ndarray, baseline_named: np.ndarray,
               stands_for: dict[int, str]) -> bytes:
    n = lam.shape[1]
    lines = ["step,movement,winner,winner_movement,baseline_movement,"
             + ",".join(f"lambda_{i}" for i in range(n)) + ",switch_prob"]
    for t, (c, row) in enumerate(zip(demo.context, lam)):
        w = int(row.argmax())
        lines.append(f"{t},{demo.labels[c]},{w},{stands_for.get(w, '')},{baseline_named[t]},"
                     + ",".join(f"{v:.6g}" for v in row) + f",{alpha[t]:.6g}")
    return ("\n".join(lines) + "\n").encode()


def _blueprint(n: int) -> rrb.Blueprint:
    def plot(name: str, entity: str, **kw) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=f"/step/{entity}", plot_legend=rrb.PlotLegend(visible=False), **kw)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="demonstrator, coloured by the recognised module", origin="/robot",
                                  eye_controls=rrb.EyeControls3D(position=(4.0, 0.55, 1.6), look_target=(0.0, 0.55, 1.0),
                                                                 eye_up=(0, 0, 1))),
                rrb.TextDocumentView(name="recognition", origin="/recognition/about"),
                plot("switching probability α_t: low where the demonstrator hardly moves", "switch_prob"),
                row_shares=[5, 3, 2],
            ),
            rrb.Vertical(
                rrb.StateTimelineView(name="true movement / recognised (module's movement) / baseline (nearest posture)",
                                      origin="/step/movement"),
                plot("λ per module (the robot's colour is the winner's)", "lambda", axis_y=rrb.ScalarAxis(range=(-0.02, 1.02))),
                plot("evidence per module: log10 √(e_f · e_u), lower is better (colour of the module)", "evidence"),
                row_shares=[3, 3, 3],
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline="step", fps=20.0, play_state="playing", loop_mode="all"),
        collapse_panels=True,
    )


def _about(report: dict) -> str:
    r = report
    return "\n\n".join([
        f"## {r['experiment']}: recognition without the label",
        f"Weights of epoch **{r['trained_epochs']}**. Movements: **{' → '.join(r['movement_order'])}**.",
        f"NMI **{_number(r['nmi_winner_context'])}**, boundary F1 {_number(r['boundary_f1'])}, "
        f"median switch latency {_number(r['switch_latency_steps'])} steps. The baseline (the movement of the "
        f"nearest trained posture): NMI {_number(r['baseline']['nmi_winner_context'])}, boundary F1 "
        f"{_number(r['baseline']['boundary_f1'])}, latency {_number(r['baseline']['switch_latency_steps'])} steps.",
        "The robot is the demonstrator, coloured by the module the architecture recognises from its own "
        "inverse and forward models (no context given).",
        *_skill_table(r.get("skill")),
    ])


def _skill_table(skill: dict | None) -> list[str]:
    """recognition.json's ``skill`` as a Markdown table: each movement's owner named, its best in bold."""
    if skill is None:
        return []
    n = len(skill["tracking_deg"][0])
    rows = [f"**Skill**: each movement performed by each module, feedforward and without the label (mean tracking "
            f"error, °; the best in bold): its owner performs {skill['owner_best']} of "
            f"{len(skill['movements'])} best.",
            "| movement | " + " | ".join(f"module {i}" for i in range(n)) + " |",
            "|---|" + "---|" * n]
    for name, owner, best, errors in zip(skill["movements"], skill["owner"], skill["best_module"], skill["tracking_deg"]):
        cells = [(f"**{e:.2f}**" if i == best else f"{e:.2f}") + (" (owner)" if i == owner else "") for i, e in enumerate(errors)]
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return [rows[0], "\n".join(rows[1:])]


def _write_recording(path: Path, run, demo: Targets, lam: np.ndarray, evidence: np.ndarray, alpha: np.ndarray,
                     baseline: np.ndarray, stands_for: dict[int, str], report: dict) -> None:
    n = lam.shape[1]
    rec = open_rrd(path, _blueprint(n), application_id=APPLICATION_ID,
                   recording_id=f"{run.config.experiment}-{run.config.run.seed}-recognize")
    _, demonstrator = robot_drawings(None, run.config.robot.fixed)
    demonstrator.log_geometry(rec, static_colors=False)
    rec.log("recognition/about", rr.TextDocument(_about(report), media_type=rr.MediaType.MARKDOWN), static=True)
    step = np.arange(demo.steps, dtype=np.int64)
    colors = [module_color(i) for i in range(n)]
    for entity, values in (("lambda", lam), ("evidence", np.log10(evidence + 1e-12))):
        rec.log(f"step/{entity}", rr.SeriesLines(colors=colors, names=[f"module {i}" for i in range(n)]), static=True)
        rec.send_columns(f"step/{entity}", indexes=[rr.TimeColumn("step", sequence=step)],
                         columns=rr.Scalars.columns(scalars=values))
    rec.log("step/switch_prob", rr.SeriesLines(colors=[(200, 200, 200)], names=["α_t"]), static=True)
    rec.send_columns("step/switch_prob", indexes=[rr.TimeColumn("step", sequence=step)],
                     columns=rr.Scalars.columns(scalars=alpha))
    true = np.array(demo.labels, dtype=object)[demo.context]
    winner = lam.argmax(axis=1)
    named = np.array([f"module {w}" + (f" ({stands_for[w]})" if w in stands_for else "") for w in winner], dtype=object)
    palette = movement_palette([*dict.fromkeys(true), *run.targets.labels])
    # a recognised module in the colour of the movement it stands for, so right and wrong show at a glance
    module_palette = {f"module {i}" + (f" ({stands_for[i]})" if i in stands_for else ""):
                      palette.get(stands_for.get(i), module_color(i)) for i in range(n)}
    for entity, labels, colours in (("step/movement/true", true, palette),
                                    ("step/movement/recognised", named, module_palette),
                                    ("step/movement/baseline", baseline, palette)):
        change = np.r_[True, labels[1:] != labels[:-1]]
        log_states(rec, entity, "step", step[change], labels[change], colours)
    demonstrator.log_poses(rec, "step", step, demo.angles, demo.joints)
    rgba = np.array([(*module_color(i), 255) for i in range(n)], dtype=np.uint8)
    demonstrator.log_colors(rec, "step", step, rgba[winner])
    close_rrd(rec)


def recognize(run_dir: str | Path, target: str | Path | None = None, shuffle_seed: int | None = None,
              out: str | Path | None = None, settings: RecognitionSettings = DEFAULT_SETTINGS,
              rrd: bool = True) -> Recognition:
    """`dance recognize`: which module the architecture sees at every step of a demonstration.

    Parameters
    ----------
    run_dir
        A run directory of ``dance train``.
    target
        A joint-angle CSV of ``dance angles`` over the run's joints; None: the run's targets.
    shuffle_seed
        Reorder the run's movements with this seed (``evaluate.movement_order``).
    out
        The folder to write to; None: the run directory.
    settings
        α and κ of the recognition filter.
    rrd
        Write recognition.rrd.

    Returns
    -------
    Recognition
        Where it wrote and recognition.json's contents.

    Raises
    ------
    InputError
        For a folder that is not a trained run, a bad TARGET file, or options that do not go together.
    """
    run = load_run(run_dir)
    if run.epochs_done == 0:
        raise InputError(run.files.checkpoint, "no epoch trained yet; nothing to recognise with")
    demo = _demonstration(run, target, shuffle_seed)
    fwd_sq, inv_sq = run.imitator.demonstration_evidence(demo)
    motion = run.imitator.demonstration_motion(demo)
    lam = filter_responsibilities(fwd_sq, inv_sq, settings, motion)
    alpha = switching_probabilities(motion, settings.switch_prob, settings.motion_scale)
    baseline = nearest_posture_movements(run.imitator.robot.scale, run.targets, demo, settings.switch_prob)
    baseline_named = np.array(run.targets.labels, dtype=object)[baseline]
    assignment = run.files.training_assignment() or {}
    outside = {name: m for name, m in assignment.items() if not 0 <= m < run.spec.n_modules}
    if outside:
        raise InputError(run.files.summary, f"context_assignment names modules the run does not have ({run.spec.n_modules} "
                                            f"modules): {outside}")
    stands_for = {m: label for label, m in assignment.items()}  # module → the movement it won in training
    report = _report(run, demo, lam, baseline, baseline_named, assignment, stands_for, settings, rrd)
    report["skill"] = movement_skill(run.imitator, demo, assignment)
    folder = Path(out) if out is not None else run.files.path
    with OutputSet(folder) as files:
        files.write_bytes(CSV, _csv_bytes(demo, lam, alpha, baseline_named, stands_for))
        if rrd:
            _write_recording(files.path(RRD), run, demo, lam, np.sqrt(fwd_sq * inv_sq), alpha, baseline_named, stands_for,
                             report)
        files.write_json(JSON, report)
    return Recognition(folder, report)
