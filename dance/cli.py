"""The ``dance`` command line: one command per pipeline stage, each a thin wrapper.

    raw.tsv / raw.c3d --ingest--> markers --angles--> joint angles @20 Hz
        --train--> run dir --analyze / video / run--> figures, mp4, reports

Every command turns an ``InputError``, a usage mistake (a bad option value, an unknown
option, a missing argument) and a failure of the operating system (no space left,
permission denied, a read-only file system) into one line ``error: ...`` on stderr and exit
code 2, without a traceback.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from dance.core.errors import InputError, os_reason

# Rerun's Rust side logs a failed file write on stderr itself (several lines, while the same
# failure comes back as an exception that ends in one `error:` line); only the one line is kept.
os.environ.setdefault("RUST_LOG", "off")

# lazy imports: each command imports its stage inside its function, a measured start-up reason: `dance --help`
# takes 0.1 s, importing every stage 2.4 s (numba, MuJoCo, Rerun, matplotlib). Before that import each command
# checks its input with the stage's own cheap check (capture_kind, resolve_markers_arg, read_experiment,
# RunDir.require), so that a wrong name or path is refused in a fraction of a second, not after the imports.


class _Group(click.Group):
    """Click group that reports every user-facing failure as one ``error:`` line, exit code 2.

    An ``InputError`` of a stage, click's own usage errors (shown by ``main``, which click
    would otherwise print as three lines of usage) and OSErrors (the file and the operating
    system's reason). Ctrl-C ends with what the interrupted stage says (``dance train``:
    where its checkpoint is and how to resume), exit code 130.
    """

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """Run the command line; usage errors as one line (``--help`` and no arguments show help)."""
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:
            click.echo(exc.ctx.get_help(), err=True)
            code = 2
        except click.ClickException as exc:  # UsageError, BadParameter, NoSuchOption, ...
            click.echo(f"error: {exc.format_message()}", err=True)
            code = 2
        except click.Abort:
            click.echo("interrupted", err=True)
            code = 130
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except InputError as exc:
            click.echo(f"error: {exc}", err=True)
            ctx.exit(2)
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            click.echo(f"error: {where}{os_reason(exc)}", err=True)
            ctx.exit(2)
        except KeyboardInterrupt as exc:
            click.echo(str(exc) or "interrupted", err=True)
            ctx.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="dance")
def main() -> None:
    """dance: teach a simulated humanoid to imitate a motion-capture dance.

    \b
    Pipeline (each stage reads the previous stage's files):
      dance synth ymca            generate the synthetic YMCA capture (data/raw/ymca.tsv)
      dance ingest RAW            read QTM TSV / C3D / TRC, relabel, fill gaps -> data/processed/
      dance angles [NAME]         markers -> robot joint angles at 20 Hz
      dance train EXPERIMENT      learn to imitate with multiple paired models -> runs/
      dance analyze RUN_DIR       the thesis' figures and the hypotheses as numbers
      dance run RUN_DIR           action generation (learning off), optionally reordered
      dance recognize RUN_DIR     which movement the architecture sees, with no label given
      dance compose RUN_DIR       movements superposed, one limb each: one λ per limb vs one for the body
      dance video RUN_DIR         demonstrator and imitator side by side as MP4
      dance compare EXPERIMENT    variants x seeds, with a report
      dance scorecard EXPERIMENT  do the modules earn their keep? issue 13's targets against their baselines
      dance sweep EXPERIMENT      a grid of settings x seeds on Ray, with a report
      dance evolve EXPERIMENT     CMA-ES over the settings on Ray, with a report
      dance robot                 sweep every robot joint (a check of axes and limits)
      dance export NAME           cleaned markers -> C3D, QTM TSV or TRC (for other tools)
      dance view NAME|RUN_DIR     open the recordings in the Rerun viewer
    """


@main.command()
@click.argument("raw", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("data/processed"), show_default=True,
              help="Folder for NAME.markers.parquet, NAME.ingest.json and NAME.ingest.rrd.")
@click.option("--name", default=None, help="Output name  [default: the raw file's stem]")
@click.option("--max-gap", type=float, default=1.0, show_default=True, metavar="SECONDS",
              help="Fill gaps up to this long; longer gaps stay missing and are reported.")
@click.option("--unlabelled", default=None, metavar="REGEX",
              help=r"Names of unidentified trajectories (fragments to relabel)  [default: ^New \d+$, QTM's]")
@click.option("--subject", default=None, metavar="NAME",
              help="Keep this subject of a C3D file with several (its prefix, as in NAME:C7, dropped)  "
                   "[default: a file's only subject; of several, all, with their prefixes]")
@click.option("--no-rrd", is_flag=True, help="Do not write the Rerun recording.")
def ingest(raw: Path, out_dir: Path, name: str | None, max_gap: float, unlabelled: str | None, subject: str | None,
           no_rrd: bool) -> None:
    """Read a capture (QTM TSV, C3D or OpenSim TRC), relabel fragments, fill gaps.

    RAW is a Qualisys QTM TSV 3D export (.tsv), a C3D file (.c3d) or an OpenSim TRC file
    (.trc). Fragments of lost markers that reappear under a new name ("New 0012") are put
    back on their marker; gaps up to --max-gap are filled (in time for short ones, from
    other markers for longer ones, each by the method that measures best on the recording). Writes OUT/NAME.markers.parquet (mm), OUT/NAME.ingest.json (every gap, merge
    and what is still missing; the subjects found) and OUT/NAME.ingest.rrd (open with
    `dance view NAME`).
    """
    from mocap.formats import capture_kind

    capture_kind(raw)
    from mocap.cleaning import DEFAULT_UNLABELLED
    from mocap.ingest import ingest as run_ingest

    result = run_ingest(raw, out_dir, name, max_gap=max_gap, unlabelled=unlabelled or DEFAULT_UNLABELLED, rrd=not no_rrd,
                        subject=subject)
    _echo_summary(result.summary_lines())


@main.command()
@click.argument("what", metavar="WHAT", type=click.Choice(["ymca"]))
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("data/raw"), show_default=True,
              help="Folder for ymca.tsv and ymca.truth.parquet.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the noise, gaps and sway; the same seed gives the same bytes.")
def synth(what: str, out_dir: Path, seed: int) -> None:
    """Generate a synthetic capture with its ground truth (WHAT: ymca).

    A kinematic skeleton dances Y-M-C-A with the arms (1 s still lead-in, then 7.2 s =
    144 steps at 20 Hz); 14 markers at 200 Hz in mm with ~1 mm noise, occlusion gaps and
    lost markers that come back as "New NNNN" trajectories; the letters are EVENT lines.
    Writes OUT/ymca.tsv (QTM TSV, the input of `dance ingest`) and OUT/ymca.truth.parquet
    (true marker positions, joint angles in radians under the robot's joint names, and
    the letter per frame).
    """
    from mocap.synth import write_ymca

    tsv, truth = write_ymca(out_dir, seed=seed)
    _echo_summary([f"wrote {tsv} ({tsv.stat().st_size / 1e3:.0f} kB) and {truth} ({truth.stat().st_size / 1e3:.0f} kB)"])


@main.command()
@click.argument("target", required=False, metavar="[NAME|MARKERS.parquet]")
@click.option("--spec", default=None, metavar="SPEC.toml",
              help="Angle spec file, or a shipped spec's name (proreflex14, plugin-gait, plugin-gait-sacr, "
                   "plugin-gait-upper, plugin-gait-lower, plugin-gait-lower-sacr, optitrack-baseline, "
                   "qualisys-animation)  "
                   "[default: the shipped spec whose markers the recording has]")
@click.option("--rate", type=float, default=20.0, show_default=True, metavar="HZ",
              help="Target rate (the robot's control rate).")
@click.option("--lowpass", type=float, default=None, metavar="HZ",
              help="Zero-lag 4th-order Butterworth low-pass at this cut-off before resampling  [default: none]")
@click.option("--decimate", type=click.Choice(["poly", "naive"]), default="poly", show_default=True,
              help="poly: anti-aliased zero-phase resampling; naive: keep every k-th sample (thesis, for comparison).")
@click.option("--clip/--no-clip", default=True, show_default=True,
              help="Limit the written angles to the robot's joint ranges (counted in the report either way).")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=None,
              help="Output folder  [default: the markers file's folder]")
@click.option("--segments", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="FILE.csv",
              help="Movement contexts: one row per movement, start s, end s, name (needs TARGET)  "
                   "[default: the capture's events, each until the next]")
@click.option("--no-rrd", is_flag=True, help="Do not write the Rerun recording.")
def angles(target: str | None, spec: str | None, rate: float, lowpass: float | None, decimate: str, clip: bool,
           out_dir: Path | None, segments: Path | None, no_rrd: bool) -> None:
    """Turn markers into robot joint angles at the control rate.

    TARGET is a recording NAME (data/processed/NAME.markers.parquet, from `dance ingest`)
    or a markers Parquet file. Without TARGET, converts every recording in data/processed
    whose angles are missing or older than its markers. Writes NAME.angles.csv (time,
    step, one column per robot joint in radians, context), NAME.angles.json (spec, rates,
    filter, ranges, gaps) and NAME.angles.rrd (open with `rerun`).
    """
    from mocap.recordings import resolve_markers_arg

    if target is not None:
        resolve_markers_arg(target)
    from mocap.angles import convert

    _echo_summary(convert(target, out_dir=out_dir, spec=spec, rate=rate, lowpass=lowpass, decimate=decimate,
                          rrd=not no_rrd, clip=clip, segments=segments).summary_lines())


@main.command("robot")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=Path("robot.rrd"), show_default=True,
              help="The Rerun recording to write.")
@click.option("--speed", type=float, default=2.0, show_default=True, metavar="RAD/S",
              help="Commanded joint speed of the sweeps.")
def robot(out: Path, speed: float) -> None:
    """Sweep each robot joint through its range in turn (a visual check of axes and limits).

    Each of the 20 joints alone is driven by velocity commands in the simulation: up to
    its upper limit, down to its lower limit, back to 0, then held at zero command (gravity
    sags it). The recording shows the simulated robot, the commanded posture as a
    translucent ghost, the hinge axis, the joint's meaning and its angle against its
    limits. Open it with `rerun OUT`.
    """
    from sim.draw import record_joint_sweeps

    summary = record_joint_sweeps(out, speed=speed)
    _echo_summary([f"wrote {out} ({summary['steps']} steps: {len(summary['joints'])} joints swept at {speed:g} rad/s)"])


@main.command()
@click.argument("experiment", required=False, metavar="EXPERIMENT|CONFIG.toml")
@click.option("--epochs", type=click.IntRange(min=1), default=None, help="Epochs to train  [default: the config's]")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Seed of the initial weights  [default: the config's]")
@click.option("--out", type=click.Path(path_type=Path), default=None, metavar="RUN_DIR",
              help="Run directory (must not exist or be empty)  [default: runs/EXPERIMENT-SEED-TIME]")
@click.option("--resume", "resume_dir", type=click.Path(path_type=Path), default=None, metavar="RUN_DIR",
              help="Continue a killed run from its checkpoint (gives the same result as an uninterrupted run).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a config value by its dotted key, e.g. --set architecture.learning_rate=0.05 (repeatable).")
@click.option("--detail-every", type=click.IntRange(min=1), default=None, metavar="N",
              help="Write per-step detail (epochs/epoch_NNNNN.parquet) for epoch 0, every N-th and the last.")
@click.option("--no-rrd", is_flag=True, help="Do not write recording.rrd.")
@click.option("--spawn", is_flag=True, help="Also stream the recording live to a Rerun viewer started for it.")
@click.option("--connect", metavar="URL", default=None,
              help="Also stream it live to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.")
def train(experiment: str | None, epochs: int | None, seed: int | None, out: Path | None, resume_dir: Path | None,
          sets: tuple[str, ...], detail_every: int | None, no_rrd: bool, spawn: bool, connect: str | None) -> None:
    """Learn to imitate with multiple paired inverse/forward models.

    EXPERIMENT is a shipped experiment (ks, cheerleader, ymca; ks-unequal; the full-body
    tennis-serve from a real capture; gait, the legs from the shipped gait-lab capture; the
    exact 2006 settings ks-thesis, cheerleader-thesis, ymca-thesis) or a CONFIG.toml (your capture: copy an experiment
    and point [targets] path at your angles CSV, or --set targets.path=FILE). The robot
    imitates the target sequence epoch after epoch, learning online; a progress bar shows
    the tracking error. Writes RUN_DIR/config.toml, checkpoint.npz, metrics.csv,
    epochs/*.parquet, recording.rrd (open with `dance view RUN_DIR`) and summary.json.
    With --spawn or --connect URL the same recording streams to a viewer as it learns.
    """
    if experiment is not None and resume_dir is None:  # a wrong config or --set is named before the trainer loads
        from imitation.config import load_config

        load_config(experiment, sets, epochs=epochs, seed=seed, detail_every=detail_every,
                    rrd=False if no_rrd else None)
    from dance.core.rrd import Sink
    from imitation.trainer import train_experiment

    live = Sink.live(spawn, connect)
    _echo_summary(train_experiment(experiment, resume_dir=resume_dir, epochs=epochs, seed=seed, out=out,
                                   settings=sets, detail_every=detail_every,
                                   rrd=False if no_rrd else None, live=live).summary_lines())


@main.command("recognize")
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.argument("target", metavar="[TARGET]", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--shuffle", "shuffle_seed", type=click.IntRange(min=0), default=None, metavar="SEED",
              help="Watch the run's own movements in another order, drawn with SEED.")
@click.option("--switch-prob", type=click.FloatRange(min=0.0, max=1.0, min_open=True), default=0.3, show_default=True,
              help="α: probability per step that another module takes over.")
@click.option("--sharpness", type=click.FloatRange(min=0.0, min_open=True), default=2.0, show_default=True,
              help="κ: power of the error in the likelihood (e + f + ε)^-κ.")
@click.option("--error-floor", type=click.FloatRange(min=0.0), default=0.5, show_default=True,
              help="c: errors below c × the running median of the best module's error count as that floor (0: none).")
@click.option("--motion-scale", type=click.FloatRange(min=0.0), default=1.0, show_default=True,
              help="c_m: α falls as |Δ|² / (|Δ|² + (c_m × running median |Δ|)²) where the demonstrator "
                   "hardly moves (0: α at every step).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None, metavar="DIR",
              help="Where to write  [default: RUN_DIR]")
@click.option("--no-rrd", is_flag=True, help="Do not write recognition.rrd.")
def recognize_command(run_dir: Path, target: Path | None, shuffle_seed: int | None, switch_prob: float,
                      sharpness: float, error_floor: float, motion_scale: float, out: Path | None,
                      no_rrd: bool) -> None:
    """Recognition without the label: which module is responsible at every step of a demonstration.

    The trained architecture watches TARGET (a joint-angle CSV of `dance angles` over the
    run's joints; default: the run's own targets, reordered with --shuffle) with no context
    given; every module's inverse model proposes the command for the demonstrator's next
    posture, its forward model predicts where that leads, and an online filter turns the
    errors into responsibilities. Writes recognition.csv, recognition.json (NMI, boundary
    F1, switch latency, and the same for the simple baseline: the movement of the nearest
    trained posture; and the skill behind it: each movement performed by each module in
    turn, feedforward and without the label, and whether its owner performs it best) and
    recognition.rrd.
    """
    _require_run_dir(run_dir)
    from imitation.recognition import RecognitionSettings
    from imitation.recognize import recognize

    settings = RecognitionSettings(switch_prob=switch_prob, sharpness=sharpness, error_floor=error_floor,
                                   motion_scale=motion_scale)
    _echo_summary(recognize(run_dir, target, shuffle_seed, out, settings, rrd=not no_rrd).summary_lines())


@main.command("compose")
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.option("--groups", type=click.Choice(["limbs", "joints"]), default="limbs", show_default=True,
              help="The joint groups that get their own responsibilities, against one λ for the body.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None, metavar="DIR",
              help="Where to write  [default: RUN_DIR]")
def compose_command(run_dir: Path, groups: str, out: Path | None) -> None:
    """Composites: the arms perform one trained movement while the legs perform another.

    Every pair of the run's movements (for a robot of arms only: the right arm one, the
    left arm the other), imitated with learning off and no label — with one λ for the body
    and with one per joint group, each recognised from its own joints — in the modes
    no_context and no_context_feedforward, beside the zero-lag P controller and the
    feedback controller alone with its best K. Writes composites.csv and composites.json.
    """
    _require_run_dir(run_dir)
    from imitation.composite import compose

    _echo_summary(compose(run_dir, groups, out).summary_lines())


@main.command()
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.option("--epoch", default="last", show_default=True, metavar="N|last|eval",
              help="The epoch of the per-epoch figures: a detail epoch of training, or eval (`dance run`'s).")
@click.option("--format", "fmt", type=click.Choice(["png", "pdf"]), default="png", show_default=True,
              help="Image format of the figures.")
@click.option("--transient", type=click.IntRange(min=0), default=10, show_default=True, metavar="STEPS",
              help="Steps at the start of the epoch left out of the attractor plots.")
def analyze(run_dir: Path, epoch: str, fmt: str, transient: int) -> None:
    """Draw the thesis' figures of a run and print its hypotheses.

    Writes RUN_DIR/figures/: training (the whole run against epoch), epoch_E (prediction
    errors, λ and p per module, feedback ratio, λ over the movements), tracking_E
    (desired vs reached angles), tracking_lambda_E (the same over the winning module) and
    attractors_E_moduleK (hidden-node pairs), plus figures.json. Prints H1-H3 (value,
    threshold, holds) from summary.json and, when present, eval.json.
    """
    _require_run_dir(run_dir)
    from imitation.analysis import analyze as run_analysis

    _echo_summary(run_analysis(run_dir, epoch=epoch, fmt=fmt, transient=transient).summary_lines())


@main.command("run")
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.option("--epochs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Evaluation epochs (without learning every epoch is the same; more only checks that).")
@click.option("--shuffle-movements", is_flag=True,
              help="Put the target's movements in another order (a recognition test); see --seed.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Seed of the movement order with --shuffle-movements  [default: 0]")
@click.option("--no-rrd", is_flag=True, help="Do not write eval.rrd.")
def run_command(run_dir: Path, epochs: int, shuffle_movements: bool, seed: int | None, no_rrd: bool) -> None:
    """Action generation: the trained run imitates with learning off.

    Loads RUN_DIR's latest weights and runs the target with no weight change. With
    --shuffle-movements the movements (context segments) come in another order, each
    with its own context, starting from the pose where the first of them began; a
    movement is recognised when the module that wins it is the one winning it in the
    trained order. Writes RUN_DIR/eval.json (metrics and hypotheses as in summary.json,
    movement order, recognition, the test modes, the inverse models' loop gain per joint),
    eval/epoch_eval.parquet and eval.rrd (open with `rerun`).
    """
    _require_run_dir(run_dir)
    from imitation.evaluate import evaluate

    _echo_summary(evaluate(run_dir, epochs=epochs, shuffle=shuffle_movements, seed=seed, rrd=not no_rrd).summary_lines())


@main.command()
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.option("--epoch", default="last", show_default=True, metavar="last|N|eval",
              help="Which epoch: the last detail epoch of training, another one, or eval (`dance run`'s).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="FILE.mp4",
              help="The video to write  [default: RUN_DIR/video_<epoch>.mp4]")
@click.option("--size", default="960x540", show_default=True, metavar="WxH", help="Frame size in pixels (even).")
def video(run_dir: Path, epoch: str, out: Path | None, size: str) -> None:
    """Render the demonstrator and the imitator side by side as an MP4.

    One frame per control step at 20 fps (real time): left the target replayed on the
    robot, right the imitator tinted by the winning module with the target as a ghost,
    below λ of every module over the movements. Rendered off-screen by MuJoCo (EGL, or
    OSMesa where EGL is missing; MUJOCO_GL=osmesa forces it), encoded as H.264.
    """
    _require_run_dir(run_dir)
    from imitation.video import make_video

    _echo_summary(make_video(run_dir, epoch=epoch, out=out, size=size).summary_lines())


def _table_options(f):
    """The options `dance compare` and `dance scorecard` share: the seeds, epochs, settings and where runs go."""
    options = [
        click.option("--seeds", type=click.IntRange(min=1), default=5, show_default=True, metavar="N",
                     help="Seeds 0 ... N-1 of every item."),
        click.option("--epochs", type=click.IntRange(min=1), default=None, metavar="E",
                     help="Epochs of every run  [default: the experiment's]"),
        click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
                     help="Override a config value of every run by its dotted key (repeatable)."),
        click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True,
                     help="Trainings at once (Ray tasks; a local Ray instance gets this many CPUs)."),
        click.option("--address", default=None, metavar="HOST:PORT",
                     help="Run on an existing Ray cluster (its head's address; see docs/search.md)  [default: local]"),
    ]
    for option in reversed(options):
        f = option(f)
    return f


@main.command("compare")
@click.argument("experiment", metavar="EXPERIMENT|CONFIG.toml")
@click.option("--variants", required=True, metavar="A,B,...",
              help="Variants to compare (thesis, posterior, likelihood, conscience, anneal, hmm); an item may add "
                   "settings of its own with '+', e.g. anneal+modules=6 or anneal+context=constant.")
@_table_options
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None, metavar="DIR",
              help="Folder for runs/, logs/, compare.csv and report.md  [default: compare/<experiment>]")
@click.option("--no-rrd", is_flag=True, help="Do not write each run's recording.rrd.")
@click.option("--no-figures", is_flag=True, help="Do not run `dance analyze` on each run.")
@click.option("--baselines", is_flag=True,
              help="Add the baselines: thesis, one module of the same capacity, the tuned feedback controller, "
                   "the clipped zero-lag P controller.")
def compare(experiment: str, variants: str, seeds: int, epochs: int | None, out: Path | None, sets: tuple[str, ...],
            jobs: int, address: str | None, no_rrd: bool, no_figures: bool, baselines: bool) -> None:
    """Train a table of variants x seeds and compare them.

    Every run is a real `dance train` into DIR/runs/<variant>-s<seed>/. Writes
    DIR/compare.csv (one row per run, every summary number) and DIR/report.md (median
    and interquartile range per variant, which hypotheses hold, the learnt context ->
    module assignment of every seed, links to the runs' figures). Rerunning the same
    command skips finished runs and resumes killed ones.
    """
    from imitation.plan import plan

    plan(experiment, variants, seeds, epochs=epochs, sets=sets)  # a wrong item, config or --set before Ray loads
    from imitation.compare import compare as run_compare

    _echo_summary(run_compare(experiment, variants, seeds, epochs=epochs, out=out, sets=sets, jobs=jobs,
                              address=address, rrd=not no_rrd, figures=not no_figures,
                              baselines=baselines).summary_lines())


@main.command("scorecard")
@click.argument("experiment", metavar="EXPERIMENT|CONFIG.toml")
@_table_options
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None, metavar="DIR",
              help="Folder for runs/, recognition/, scorecard.md and scorecard.json  [default: scorecard/<experiment>]")
@click.option("--performance", "performances", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILE.angles.csv",
              help="Another performance of the same dance (`dance angles` over the same joints and movement names), "
                   "watched by every run with no label (repeatable).")
def scorecard_command(experiment: str, seeds: int, epochs: int | None, out: Path | None, sets: tuple[str, ...],
                      performances: tuple[Path, ...], jobs: int, address: str | None) -> None:
    """Do the modules earn their keep on this dance? Issue 13's targets, each beside its baseline.

    Trains five items x N seeds as one `dance compare` (the experiment; one module of the
    same size; both learnt one movement after another; the experiment given a constant
    context), watches every modules run with no label in the trained order and reordered,
    and scores: recognition NMI >= 0.8, boundary F1 >= 0.6, latency <= 3 steps (the nearest
    trained posture beside them); forgetting <= 0.5 x one module's; reordered tracking with
    the feedback off <= one module's; the control's NMI < 0.3 in every seed. Each other
    performance given gets the same recognition cells. Writes DIR/scorecard.md and
    scorecard.json (and compare.csv, report.md); a rerun resumes.
    """
    from imitation.config import load_config

    load_config(experiment, sets, epochs=epochs)  # a wrong config or --set named before Ray and the trainer load
    from imitation.scorecard import scorecard

    _echo_summary(scorecard(experiment, seeds=seeds, epochs=epochs, out=out, sets=sets, performances=performances,
                            jobs=jobs, address=address).summary_lines())


def _search_options(f):
    """The options `dance sweep` and `dance evolve` share."""
    options = [
        click.option("--epochs", type=click.IntRange(min=1), default=None, metavar="E",
                     help="Epochs of every run  [default: the experiment's]"),
        click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
                     help="Override a config value of every run by its dotted key (repeatable)."),
        click.option("--address", default=None, metavar="HOST:PORT",
                     help="Run on an existing Ray cluster (its head's address; see docs/search.md)  [default: local]"),
        click.option("--workers", type=click.IntRange(min=1), default=None, metavar="W",
                     help="Runs at once  [default: every CPU of this machine, or of the cluster]"),
        click.option("--config", "search", type=click.Path(dir_okay=False, path_type=Path), default=None,
                     metavar="EVOLVE.toml", help="Search definition: parameters, bounds, fitness  "
                                                 "[default: the shipped imitation/searches/evolve.toml]"),
    ]
    for option in reversed(options):
        f = option(f)
    return f


@main.command("sweep")
@click.argument("experiment", required=False, metavar="EXPERIMENT[,EXPERIMENT...]")
@click.option("--experiment", "experiment_option", default=None, metavar="A,B",
              help="The experiments, instead of the argument (a setting chosen on more than one target).")
@click.option("--grid", multiple=True, metavar="KEY=V1,V2,...",
              help="A config key and its values, e.g. --grid architecture.sigma=0.1,0.2 (repeatable: every combination).")
@click.option("--seeds", type=click.IntRange(min=1), default=2, show_default=True, metavar="N",
              help="Seeds 0 ... N-1 of every combination.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None, metavar="DIR",
              help="Folder for runs/, logs/, sweep.csv and report.md  [default: sweeps/<experiment>]")
@_search_options
@click.option("--no-rrd", is_flag=True, help="Do not write each run's recording.rrd.")
def sweep(experiment: str | None, experiment_option: str | None, grid: tuple[str, ...], seeds: int, out: Path | None,
          epochs: int | None, sets: tuple[str, ...], address: str | None, workers: int | None, search: Path | None,
          no_rrd: bool) -> None:
    """Train every combination of a grid x seeds on Ray and report the best.

    Every run is a real training into DIR/runs/<experiment>/<point>-s<seed>/, a Ray task
    (a local instance, or a cluster with --address). DIR/sweep.csv gets a row per run as
    it finishes (every summary number, the fitness of evolve.toml); a progress bar counts
    finished and failed runs. Then DIR/report.md, parameters.png (each parameter against
    fitness) and search.rrd. Rerunning the same command skips finished runs and resumes
    the rest; a failed run is a row with its error and does not stop the sweep.
    """
    from imitation.sweep import sweep as run_sweep

    _echo_summary(run_sweep(_experiments(experiment, experiment_option), grid, seeds, epochs=epochs, out=out,
                            sets=sets, address=address, workers=workers, search=search,
                            rrd=not no_rrd).summary_lines())


@main.command("evolve")
@click.argument("experiment", required=False, metavar="EXPERIMENT[,EXPERIMENT...]")
@click.option("--experiment", "experiment_option", default=None, metavar="A,B",
              help="The experiments, instead of the argument (the fitness is their mean).")
@click.option("--budget", type=click.IntRange(min=1), required=True, metavar="RUNS",
              help="Training runs in all; generations = RUNS // (population x experiments x seeds).")
@click.option("--population", type=click.IntRange(min=2), default=None, metavar="P",
              help="Candidates per generation  [default: the search definition's]")
@click.option("--seeds", type=click.IntRange(min=1), default=None, metavar="N",
              help="Seeds per candidate and experiment  [default: the search definition's]")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None, metavar="DIR",
              help="Folder for runs/, evolve.csv, the best configs and report.md  [default: evolve/<experiment>]")
@_search_options
@click.option("--rrd", is_flag=True, help="Write each run's recording.rrd (off: hundreds of runs).")
def evolve(experiment: str | None, experiment_option: str | None, budget: int, population: int | None,
           seeds: int | None, out: Path | None, epochs: int | None, sets: tuple[str, ...], address: str | None,
           workers: int | None, search: Path | None, rrd: bool) -> None:
    """Evolve the parameters with CMA-ES, every candidate trained on Ray.

    The parameters, their bounds and the fitness are in the search definition (--config;
    the shipped one: σ, P, δ, K, M and the number of modules; fitness = feedback-off
    tracking / 10° + feedback share + (1 - NMI without the context), the mean over seeds
    and experiments). Writes DIR/evolve.csv (one row per generation), candidates.csv,
    runs.csv, best-<experiment>.toml (a config `dance train` takes), report.md,
    parameters.png, generations.png and search.rrd. Rerunning the same command resumes.
    """
    from imitation.evolve import evolve as run_evolve

    _echo_summary(run_evolve(_experiments(experiment, experiment_option), budget, population=population, seeds=seeds,
                             epochs=epochs, out=out, sets=sets, address=address, workers=workers, search=search,
                             rrd=rrd).summary_lines())


def _require_run_dir(run_dir: Path) -> None:
    """Refuse a folder that is not a run directory before the stage that reads it is imported."""
    from imitation.rundir import RunDir

    RunDir(run_dir).require()


def _experiments(argument: str | None, option: str | None) -> str:
    if (argument is None) == (option is None):
        raise InputError("EXPERIMENT", "give the experiments either as the argument or as --experiment, once")
    return argument if argument is not None else option


@main.command("export")
@click.argument("target", metavar="NAME|MARKERS.parquet")
@click.option("--format", "fmt", type=click.Choice(["c3d", "tsv", "trc"]), required=True,
              help="c3d (float32, events), tsv (QTM TSV 3D export, 3 decimals, events) or trc (OpenSim, no events).")
@click.option("--out", type=click.Path(path_type=Path), default=None, metavar="FILE",
              help="The file to write  [default: NAME.<format> beside the markers file]")
def export(target: str, fmt: str, out: Path | None) -> None:
    """Write a recording's cleaned markers as C3D, QTM TSV or TRC.

    TARGET is a recording NAME (data/processed/NAME.markers.parquet, from `dance ingest`)
    or a markers Parquet file. The file is written atomically (never half-written); read
    back by `dance ingest` it gives the same markers, frames and rate within the format's
    precision.
    """
    from mocap.recordings import resolve_markers_arg

    resolve_markers_arg(target)
    from mocap.export import export_markers

    _echo_summary(export_markers(target, fmt, out).summary_lines())


@main.command("view")
@click.argument("target", metavar="NAME|RUN_DIR|FILE.rrd")
@click.option("--dir", "data_dir", type=click.Path(path_type=Path), default=Path("data/processed"), show_default=True,
              help="Where NAME's recordings are.")
def view(target: str, data_dir: Path) -> None:
    """Open a stage's recordings in the Rerun viewer.

    NAME opens DIR/NAME.ingest.rrd and DIR/NAME.angles.rrd (those that exist), a run
    directory its recording.rrd and eval.rrd, an .rrd file itself. Each kind of
    recording opens with its own default layout.
    """
    import subprocess  # lazy import: only this command starts a process

    files = view_files(target, data_dir)
    sys.exit(subprocess.call([sys.executable, "-m", "rerun", *map(str, files)]))


def view_files(target: str, data_dir: Path = Path("data/processed")) -> list[Path]:
    """The recordings ``dance view TARGET`` opens.

    Parameters
    ----------
    target
        A recording NAME, a run directory or an .rrd file.
    data_dir
        Where NAME's recordings are.

    Returns
    -------
    list[Path]
        The existing files, in viewing order.

    Raises
    ------
    InputError
        When none of them exists.
    """
    path = Path(target)
    if path.suffix == ".rrd" and path.is_file():
        return [path]
    if path.is_dir():
        files = [path / "recording.rrd", path / "eval.rrd", path / "recognition.rrd"]
        what = "recording.rrd or eval.rrd (train without --no-rrd)"
    else:
        files = [data_dir / f"{target}.ingest.rrd", data_dir / f"{target}.angles.rrd"]
        what = f"{target}.ingest.rrd or {target}.angles.rrd (from `dance ingest` / `dance angles`)"
        path = data_dir
    found = [f for f in files if f.is_file()]
    if not found:
        raise InputError(path, f"no {what}")
    return found


def _echo_summary(lines: list[str]) -> None:
    for line in lines:
        click.echo(line)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
