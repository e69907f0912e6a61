"""Training runs: the epoch loop, the run directory, checkpoints, resume, metrics, summary.

``train(config)`` creates a run directory (default ``runs/<experiment>-<seed>-<time>``,
never overwritten) and fills it:

``config.toml``      the resolved config (every default written out; reloadable).
``checkpoint.npz``   weights after ``epochs_done`` epochs, the metrics so far, the targets and
                     the feedback-only baseline; written atomically at the start, every
                     ``run.checkpoint_every`` epochs and at the end (no object arrays:
                     ``np.load(..., allow_pickle=False)`` reads it).
``metrics.csv``      one row per epoch (``METRICS_DOC``), rewritten atomically with each checkpoint.
``epochs/epoch_NNNNN.parquet``  per-step detail of epochs 0, every ``run.detail_every``, the
                     last (``DETAIL_DOC``).
``recording.rrd``    written at the end from metrics.csv and the detail files (so a resumed
                     run records everything), see ``imitation.recording``.
``curriculum.json``  the sequential curriculum's errors of each movement alone and its forgetting
                     (``imitation.curriculum``), written at the end; the errors after each
                     movement's block are kept in checkpoint.npz until then.
``timing.json``      ``created`` and the accumulated ``wall_seconds`` (the only run-dependent file).
``summary.json``     written last: the run's headline numbers (``summarise``, ``rundir.Summary``).

Ctrl-C stops a run after the epoch it is in: the checkpoint, recording.rrd and a summary.json
marked ``"complete": false`` then hold every epoch done, and ``TrainingInterrupted`` says so
with the command that resumes it. Resuming a finished run changes nothing.

The names are ``imitation.rundir.RunDir``'s.

Epochs are numbered from 0. ``run.curriculum`` says what each imitates (the whole
sequence, the movements in an order drawn from the seed and the epoch, or one movement;
``imitation.curriculum``). Every epoch starts from the pose its movements start at with the
networks' memories cleared, and nothing but the weights carries over, so a run resumed
from a checkpoint (``resume``) gives bit-for-bit the files of an uninterrupted run; only
``timing.json`` and the ``created``/``wall_seconds``/``control_steps_per_second`` fields of
``summary.json`` differ between runs.

For later stages: ``load_run(run_dir)`` gives a ``Run`` whose ``imitator.epoch(learn=False)``
is the action-generation mode; ``epoch_metrics``/``detail_table`` turn its ``EpochLog`` into
the same numbers and columns as training.
"""

from __future__ import annotations

import io
import shutil
import signal
import sys
import threading
import time
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from dance.core.compat_numba import compiled_on_disk
from dance.core.errors import InputError
from dance.core.files import atomic_write_bytes, atomic_write_text, safe_name
from dance.core.rrd import Sink
from sim.robot import Robot

from .architecture import FWD, INV, RP, ArchitectureSpec, EpochLog, Imitator, epoch_sigma, run_epoch
from .babble import babble
from .config import ExperimentConfig, architecture_spec, load_config, to_toml
from .curriculum import (
    FORGETTING_MODES,
    SEQUENTIAL_SETTINGS,
    Curriculum,
    curriculum_report,
    movement_errors,
    movement_order,
    movement_segments,
    reorder_targets,
    run_config,
)
from .metrics import boundary_f1, detail_hypotheses, epoch_mode_numbers, nmi, tuned_feedback, tuned_ratio
from .posture_baseline import nearest_posture_movements
from .recognition import DEFAULT_SETTINGS
from .recording import LiveRecording, write_recording
from .rundir import RunDir, Summary, Timing, detail_epochs, metric_columns
from .targets import Targets, load_targets

__all__ = [
    "DETAIL_DOC",
    "METRICS_DOC",
    "Run",
    "TrainResult",
    "TrainingInterrupted",
    "detail_table",
    "epoch_metrics",
    "feedback_ratio",
    "load_run",
    "new_imitator",
    "resume",
    "summarise",
    "train",
    "train_experiment",
]

METRICS_DOC = """\
metrics.csv, one row per epoch (sums and means over the epoch's T steps t = 0 … T−1):
  epoch                 0-based epoch number
  pred_err_<i>          Σ_t |x_{t+1} − x̂^i_{t+1}| of module i (Euclidean over joints, scaled units)
  pred_err_lambda_<i>   Σ_t λ_t^i |x_{t+1} − x̂^i_{t+1}| (the error while in charge)
  u_fb_sum              Σ_t |u_fb,t+1| (rad/s, Euclidean over joints): the feedback error of every step
  fb_ratio_mean/_std    mean and s.d. over steps of |u_fb,t| / |u_t| (Euclidean norms over joints;
                        0 when |u_t| = 0; step 0 has u_fb,0 = 0)
  transitions           winner changes (winner = argmax_i λ_t^i), counting the first: 1 + #changes
  abs_error_sum         Σ_t Σ_j |x'_t − x_{t+1}| (scaled units, the thesis' summed absolute error)
  tracking_mae_deg      mean over steps and joints of |θ'_t − θ_{t+1}| in degrees
  rp_mean, rp_std       mean and s.d. of the priors p_t^i over steps and modules
"""

DETAIL_DOC = """\
epochs/epoch_NNNNN.parquet, one row per step t (wide format):
  step, context (index), context_label, winner (argmax λ_t), fb_ratio (|u_fb,t| / |u_t|)
  desired_<joint>   θ'_t, the target for t+1 (rad)      actual_<joint>  θ_{t+1}, reached (rad)
  u_<joint>         u_t, the command sent (rad/s)        u_fb_<joint>    u_fb,t, its feedback part (rad/s)
  m<i>_lambda, m<i>_lambda_learn, m<i>_p       λ_t^i, λ̃_t^i (after P, for learning), prior p_t^i
  m<i>_pred_err                                |x_{t+1} − x̂^i_{t+1}| (scaled units)
  m<i>_u_<joint>, m<i>_xhat_<joint>            inverse command u_t^i (rad/s), prediction x̂^i_{t+1} (scaled)
  m<i>_fwd_h<k>, m<i>_inv_h<k>, m<i>_rp_h<k>   hidden node k of module i's forward model, inverse
                                               model and responsibility predictor at step t
"""


# ---------------------------------------------------------------------------- metrics


_INT_COLUMNS = ("epoch", "transitions")


def feedback_ratio(log: EpochLog) -> np.ndarray:
    """|u_fb,t| / |u_t| per step (Euclidean norms over joints).

    Parameters
    ----------
    log
        One epoch of ``Imitator.epoch``.

    Returns
    -------
    numpy.ndarray
        (T,) ratios; 0 where |u_t| = 0.
    """
    fb = np.sqrt(np.einsum("tj,tj->t", log.u_fb[:-1], log.u_fb[:-1]))
    u = np.sqrt(np.einsum("tj,tj->t", log.u, log.u))
    return np.divide(fb, u, out=np.zeros_like(fb), where=u > 0)


def epoch_metrics(log: EpochLog, targets_scaled: np.ndarray, targets_rad: np.ndarray) -> np.ndarray:
    """The metrics of one epoch (``METRICS_DOC``).

    Parameters
    ----------
    log
        One epoch of ``Imitator.epoch``.
    targets_scaled
        (T, J) the targets in the networks' [0, 1] units.
    targets_rad
        (T, J) the targets in radians.

    Returns
    -------
    numpy.ndarray
        The values in ``metric_columns`` order without ``epoch``.
    """
    pred = np.sqrt(log.pred_sq)
    ratio = feedback_ratio(log)
    winner = np.argmax(log.lam, axis=1)
    transitions = 1 + int(np.count_nonzero(winner[1:] != winner[:-1]))
    u_fb_next = log.u_fb[1:]
    return np.concatenate([
        pred.sum(axis=0),
        (log.lam * pred).sum(axis=0),
        [
            np.sqrt(np.einsum("tj,tj->t", u_fb_next, u_fb_next)).sum(),
            ratio.mean(),
            ratio.std(),
            transitions,
            np.abs(targets_scaled - log.x[1:]).sum(),
            np.degrees(np.abs(targets_rad - log.theta[1:]).mean()),
            log.p.mean(),
            log.p.std(),
        ],
    ])


def _csv_line(epoch: int, row: np.ndarray, columns: list[str]) -> str:
    cells = [str(epoch)]
    for name, value in zip(columns[1:], row):
        cells.append(str(int(value)) if name in _INT_COLUMNS else repr(float(value)))
    return ",".join(cells)


def detail_table(log: EpochLog, targets: Targets, spec: ArchitectureSpec) -> pa.Table:
    """The per-step detail of one epoch (``DETAIL_DOC``).

    Parameters
    ----------
    log
        One epoch of ``Imitator.epoch``.
    targets
        The targets the epoch imitated (in the order it imitated them).
    spec
        The architecture (module count, hidden sizes).

    Returns
    -------
    pyarrow.Table
        One row per step, the columns of ``DETAIL_DOC``.
    """
    steps = targets.steps
    cols: dict[str, np.ndarray] = {
        "step": np.arange(steps, dtype=np.int64),
        "context": targets.context.astype(np.int64),
        "context_label": np.array(targets.labels, dtype=object)[targets.context],
        "winner": np.argmax(log.lam, axis=1).astype(np.int64),
        "fb_ratio": feedback_ratio(log),
    }
    for j, name in enumerate(targets.joints):
        cols[f"desired_{name}"] = targets.angles[:, j]
        cols[f"actual_{name}"] = log.theta[1:, j]
        cols[f"u_{name}"] = log.u[:, j]
        cols[f"u_fb_{name}"] = log.u_fb[:-1, j]
    pred = np.sqrt(log.pred_sq)
    for i in range(spec.n_modules):
        cols[f"m{i}_lambda"] = log.lam[:, i]
        cols[f"m{i}_lambda_learn"] = log.lam_learn[:, i]
        cols[f"m{i}_p"] = log.p[:, i]
        cols[f"m{i}_pred_err"] = pred[:, i]
        for j, name in enumerate(targets.joints):
            cols[f"m{i}_u_{name}"] = log.u_mod[:, i, j]
        for j, name in enumerate(targets.joints):
            cols[f"m{i}_xhat_{name}"] = log.xhat[:, i, j]
        for kind, short in ((FWD, "fwd"), (INV, "inv"), (RP, "rp")):
            for k in range(spec.shape(kind).n_hidden):
                cols[f"m{i}_{short}_h{k}"] = log.hidden[3 * i + kind, 1:, k]
    return pa.table({k: pa.array(np.ascontiguousarray(v) if v.dtype != object else v.tolist()) for k, v in cols.items()})


# ------------------------------------------------------------------------- run state


@dataclass
class Run:
    """A run directory loaded for use: config, targets, robot, trained imitator."""

    dir: Path
    config: ExperimentConfig
    spec: ArchitectureSpec
    targets: Targets
    imitator: Imitator
    epochs_done: int
    metrics: np.ndarray  # (epochs_done, len(metric_columns) - 1)
    baseline_mae_deg: float
    csv_lines: list[str] = field(default_factory=list)  # metrics.csv so far (header + a line per epoch)
    #: (movements, movements, modes) of the sequential curriculum: ``movement_errors`` after
    #: each movement's block (NaN until it is done); None for the other curricula
    block_errors: np.ndarray | None = None

    @property
    def curriculum(self) -> Curriculum:
        """What each training epoch imitates (``run.curriculum``)."""
        r = self.config.run
        return Curriculum(r.curriculum, self.targets, r.seed, r.curriculum_epochs)

    @property
    def files(self) -> RunDir:
        """The run directory's file names."""
        return RunDir(self.dir)


def _robot_for(config: ExperimentConfig) -> Robot:
    return Robot(config.robot.active, config.robot.fixed)


_CHECKPOINT_KEYS = ("weights", "epochs_done", "metrics", "metric_columns", "baseline_mae_deg", "targets_angles",
                    "targets_initial", "targets_context", "targets_labels", "targets_joints", "targets_name")
_BLOCK_ERRORS = "curriculum_errors"  # the sequential curriculum's only (``Run.block_errors``)


def _checkpoint_bytes(run: Run) -> bytes:
    """checkpoint.npz as bytes: plain arrays, fixed zip timestamps (same run → same bytes)."""
    t = run.targets
    arrays = dict(zip(_CHECKPOINT_KEYS, (
        run.imitator.weights, np.int64(run.epochs_done), run.metrics[: run.epochs_done],
        np.array(metric_columns(run.spec.n_modules)[1:]), np.float64(run.baseline_mae_deg),
        t.angles, t.initial, t.context, np.array(t.labels, dtype=np.str_), np.array(t.joints, dtype=np.str_),
        np.array(t.name, dtype=np.str_),
    )))
    if run.block_errors is not None:
        arrays[_BLOCK_ERRORS] = run.block_errors
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def _read_checkpoint(files: RunDir) -> dict[str, np.ndarray]:
    path = files.checkpoint
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # our handle: closed on a damaged file too
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError(path, "no checkpoint in this run directory") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(path, f"damaged checkpoint ({exc})") from None
    missing = [k for k in _CHECKPOINT_KEYS if k not in data]
    if missing:
        raise InputError(path, f"damaged checkpoint (missing {', '.join(missing)})")
    return data


def load_run(run_dir: str | Path) -> Run:
    """A run directory's config, targets and latest weights, for resuming or evaluating.

    Parameters
    ----------
    run_dir
        A run directory of ``dance train``.

    Returns
    -------
    Run
        Its imitator holds the checkpoint's weights; ``imitator.epoch(learn=False)`` is
        the action-generation mode.

    Raises
    ------
    InputError
        When the folder has no config.toml, or the checkpoint is missing, damaged or does
        not fit the config.
    """
    files = RunDir(run_dir).require()
    config = load_config(files.config)
    z = _read_checkpoint(files)
    targets = Targets(
        str(z["targets_name"]), tuple(str(s) for s in z["targets_joints"]), z["targets_angles"],
        z["targets_initial"], z["targets_context"], tuple(str(s) for s in z["targets_labels"]),
        config.targets.context,
    )
    if targets.joints != tuple(config.robot.active):
        raise InputError(files.checkpoint, "checkpoint targets do not match config.toml's robot.active")
    spec = architecture_spec(config, targets)
    if z["weights"].shape != (spec.n_params,):
        raise InputError(files.checkpoint, f"has {z['weights'].size} weights; config.toml's architecture needs {spec.n_params}")
    imitator = Imitator(spec, _robot_for(config), targets, z["weights"].astype(np.float64))
    epochs_done = int(z["epochs_done"])
    metrics = np.zeros((config.run.epochs, len(metric_columns(spec.n_modules)) - 1))
    if not 0 <= epochs_done <= config.run.epochs or z["metrics"].shape != (epochs_done, metrics.shape[1]):
        raise InputError(files.checkpoint, f"damaged checkpoint ({epochs_done} epochs done, metrics "
                                           f"{z['metrics'].shape}, config.toml has {config.run.epochs} epochs)")
    metrics[:epochs_done] = z["metrics"]
    run = Run(files.path, config, spec, targets, imitator, epochs_done, metrics, float(z["baseline_mae_deg"]))
    if config.run.curriculum == "sequential":
        n = run.curriculum.n_movements
        if _BLOCK_ERRORS not in z or z[_BLOCK_ERRORS].shape != _block_errors(n).shape:
            raise InputError(files.checkpoint, f"damaged checkpoint (no {_BLOCK_ERRORS} of {n} movements "
                                               "for the sequential curriculum)")
        run.block_errors = z[_BLOCK_ERRORS].astype(np.float64)
    return run


def _block_errors(n_movements: int) -> np.ndarray:
    """The sequential curriculum's errors after each block, none done yet."""
    return np.full((n_movements, n_movements, len(FORGETTING_MODES)), np.nan)


# ----------------------------------------------------------------------------- training


def _default_run_dir(config: ExperimentConfig, base: Path) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    stem = f"{safe_name(config.experiment, 'experiment name')}-{config.run.seed}-{stamp}"
    candidate, n = base / stem, 1
    while candidate.exists():
        n += 1
        candidate = base / f"{stem}-{n}"
    return candidate


def _new_run_dir(out: Path | None, config: ExperimentConfig, base: Path) -> RunDir:
    files = RunDir(out if out is not None else _default_run_dir(config, base))
    if files.path.exists() and (not files.path.is_dir() or any(files.path.iterdir())):
        raise InputError(files.path, "exists and is not empty; a run directory is never overwritten "
                                     "(choose another --out, or --resume it)")
    try:
        files.epochs_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(files.path, f"cannot create the run directory ({exc.strerror})") from None
    return files


def train(
    config: ExperimentConfig,
    out: str | Path | None = None,
    *,
    base_dir: str | Path = "runs",
    progress: bool = True,
    live: Sink | None = None,
) -> TrainResult:
    """Train ``config`` in a new run directory.

    Parameters
    ----------
    config
        The experiment (``imitation.config.load_config``).
    out
        The run directory; it must not exist or be empty. None: a new
        ``<base_dir>/<experiment>-<seed>-<time>``.
    base_dir
        Where the default run directory goes.
    progress
        Show a progress bar.
    live
        Also stream the recording to a viewer while training (``imitation.recording.LiveRecording``).

    Returns
    -------
    TrainResult
        The run directory and its summary (summary.json).

    Raises
    ------
    InputError
        When the targets cannot be read, the config does not fit them, or ``out`` is
        not empty.
    """
    robot = _robot_for(config)
    targets = load_targets(config, robot)
    config = run_config(config, targets)
    n_movements = len(movement_segments(targets.context))
    spec = architecture_spec(config, targets)
    given_empty = out is not None and Path(out).is_dir()
    files = _new_run_dir(Path(out) if out is not None else None, config, Path(base_dir))
    try:
        atomic_write_text(files.config, to_toml(config))
        if progress:
            _say_if_compiling()
            if config.run.curriculum == "sequential" and spec.n_modules > 1 and not (
                    spec.ownership > 0 and spec.ownership_onset == 0 and spec.ownership_exclusive and spec.balance == 0):
                print(SEQUENTIAL_NOTE, file=sys.stderr, flush=True)
        imitator = Imitator(spec, robot, targets, spec.init_weights(config.run.seed))
        _babble(imitator, config)
        baseline = _feedback_only_mae(imitator)
        metrics = np.zeros((config.run.epochs, len(metric_columns(spec.n_modules)) - 1))
        run = Run(files.path, config, spec, targets, imitator, 0, metrics, baseline,
                  block_errors=_block_errors(n_movements) if config.run.curriculum == "sequential" else None)
        timing = Timing(datetime.now(UTC).isoformat(timespec="seconds"), 0.0)
        _write_checkpoint(run, timing)
    except BaseException:
        shutil.rmtree(files.path, ignore_errors=True)  # nothing to resume yet: leave nothing behind
        if given_empty:
            files.path.mkdir(exist_ok=True)  # the user's own (empty) folder stays
        raise
    return _continue(run, timing, progress, live)


#: What the first run of an install prints while numba compiles the epoch (measured on the 2-core
#: machine with an empty cache: the first `dance train ks --epochs 2` 27 s, its second 3.7 s).
COMPILING_NOTE = "compiling the training kernels (once per install, about 30 s)..."


#: What a sequential run says at its start unless the ownership prior acts from the first epoch and the
#: conscience is off (docs/results.md, "The ownership prior")
SEQUENTIAL_NOTE = ("note: movements in sequence keep their modules only with the ownership prior from the start and "
                   f"no conscience ({' '.join(f'--set {s}' for s in SEQUENTIAL_SETTINGS)}); otherwise a new "
                   "movement overwrites a learnt module")


def new_imitator(config: ExperimentConfig) -> Imitator:
    """The architecture of ``config`` bound to its robot and targets, with its initial weights.

    Parameters
    ----------
    config
        The experiment (``imitation.config.load_config``).

    Returns
    -------
    Imitator
        Weights ``spec.init_weights(config.run.seed)``, before any babbling or learning.

    Raises
    ------
    InputError
        When the targets cannot be read or the config does not fit them.
    """
    robot = _robot_for(config)
    targets = load_targets(config, robot)
    config = run_config(config, targets)
    spec = architecture_spec(config, targets)
    return Imitator(spec, robot, targets, spec.init_weights(config.run.seed))


def _babble(imitator: Imitator, config: ExperimentConfig) -> None:
    """Motor babbling before the first epoch, when ``[architecture] babble_epochs`` asks for it (well under a second)."""
    a = config.architecture
    babble(imitator, a.babble_epochs, a.babble_sequences, config.run.seed)


def _say_if_compiling() -> None:
    """Say on stderr that this run compiles the kernels, when numba's disk cache lacks them."""
    if not compiled_on_disk(run_epoch):
        print(COMPILING_NOTE, file=sys.stderr, flush=True)


def resume(run_dir: str | Path, *, progress: bool = True, live: Sink | None = None) -> TrainResult:
    """Continue a killed run from its checkpoint; the files equal an uninterrupted run's.

    Parameters
    ----------
    run_dir
        The run directory of the killed run (a finished one is left as it is).
    progress
        Show a progress bar.
    live
        Also stream the recording to a viewer while training.

    Returns
    -------
    TrainResult
        The run directory and its summary; ``was_complete`` for a finished run, whose
        files are left as they were.

    Raises
    ------
    InputError
        When ``run_dir`` is not a run directory or its checkpoint is damaged.
    """
    run = load_run(run_dir)
    if run.epochs_done == run.config.run.epochs and run.files.is_complete():
        return TrainResult(run.dir, run.files.read_summary(), was_complete=True)
    for stale in run.files.temp_files():
        stale.unlink(missing_ok=True)  # half-written files of the killed process
    if run.epochs_done < run.config.run.epochs:
        _remove_stale_outputs(run.files)
    if progress:
        _say_if_compiling()
    return _continue(run, run.files.read_timing(), progress, live)


def _remove_stale_outputs(files: RunDir) -> None:
    """Remove what describes the checkpoint the run now trains past: a partial summary.json and
    recording.rrd (rewritten at the end), and the evaluation, figures and eval video."""
    stale = [files.summary, files.recording] if files.summary.exists() and not files.is_complete() else []
    derived = files.derived_outputs()
    for path in stale + derived:
        path.unlink(missing_ok=True)
    for folder in (files.eval_detail.parent, files.figures_dir):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    if derived:
        parts = [p.relative_to(files.path).parts for p in derived]
        names = sorted({part[0] + ("/" if len(part) > 1 else "") for part in parts})
        print(f"removed {', '.join(names)} of {files.path}: made from its checkpoint of {files.epochs_done()} "
              "epochs or older, which the run now trains past", file=sys.stderr)


def _feedback_only_mae(imitator: Imitator) -> float:
    """Tracking error (deg) of the feedback controller alone (modules off, u = u_fb)."""
    log = imitator.epoch(learn=False, feedforward=False)
    return float(np.degrees(np.abs(imitator.targets.angles - log.theta[1:]).mean()))


def _write_checkpoint(run: Run, timing: Timing) -> None:
    columns = metric_columns(run.spec.n_modules)
    lines = run.csv_lines
    if not lines:
        lines.append(",".join(columns))
    lines.extend(_csv_line(e, run.metrics[e], columns) for e in range(len(lines) - 1, run.epochs_done))
    files = run.files
    atomic_write_text(files.metrics, "\n".join(lines) + "\n")
    atomic_write_bytes(files.checkpoint, _checkpoint_bytes(run))
    files.write_timing(timing)


def _write_detail(run: Run, epoch: int, log: EpochLog, shown: Targets) -> pa.Table:
    table = detail_table(log, shown, run.spec)
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    atomic_write_bytes(run.files.detail(epoch), buf.getvalue())
    return table


def _continue(run: Run, timing: Timing, progress: bool, live: Sink | None = None) -> TrainResult:
    """The epoch loop from ``run.epochs_done`` to the end, then recording and summary."""
    cfg = run.config.run
    detail = set(detail_epochs(cfg.epochs, cfg.detail_every))
    imitator, curriculum = run.imitator, run.curriculum
    tracking = metric_columns(run.spec.n_modules).index("tracking_mae_deg") - 1
    bar = tqdm(total=cfg.epochs, initial=run.epochs_done, desc=run.config.experiment, unit="epoch",
               disable=not progress, dynamic_ncols=True, mininterval=0.5)
    start = time.perf_counter()
    stop = _CtrlC()
    stream = LiveRecording(run, live) if live is not None else None  # called per epoch and per detail epoch
    try:
        for epoch in stop.epochs(run.epochs_done, cfg.epochs):
            shown = curriculum.targets_of(epoch)  # None: the whole sequence, the imitator's own
            log = imitator.epoch(learn=True, targets=shown)
            shown = run.targets if shown is None else shown
            scaled = imitator.targets_scaled if shown is run.targets else imitator.robot.scale(shown.angles)
            row = epoch_metrics(log, scaled, shown.angles)
            run.metrics[epoch] = row
            run.epochs_done = epoch + 1
            if curriculum.ends_block(epoch):  # every movement alone, learning off
                run.block_errors[curriculum.movement_of(epoch)] = movement_errors(imitator, curriculum)
            if epoch in detail:
                table = _write_detail(run, epoch, log, shown)
                if stream:
                    stream.detail(epoch, table)
            if stream:
                stream.epoch(epoch)
            if run.epochs_done % cfg.checkpoint_every == 0 and run.epochs_done < cfg.epochs:
                _write_checkpoint(run, Timing(timing.created, timing.wall_seconds + time.perf_counter() - start))
            bar.set_postfix_str(f"tracking {row[tracking]:.2f}°", refresh=False)
            bar.update(1)
    except InputError as exc:  # a write failed (a full disk): the last checkpoint stands
        raise _resumable(exc, run.files) from None
    finally:
        stop.restore()
        bar.close()
        if stream:
            stream.close()
    timing = Timing(timing.created, timing.wall_seconds + time.perf_counter() - start)
    try:
        _write_checkpoint(run, timing)
        if cfg.rrd:
            write_recording(run)
        if run.block_errors is not None and run.epochs_done == cfg.epochs:
            run.files.write_curriculum(curriculum_report(curriculum, run.block_errors, run.config.experiment))
        if run.epochs_done > 0:
            summary = summarise(run, timing)
            run.files.write_summary(summary)
    except KeyboardInterrupt:
        raise TrainingInterrupted(run, wrote=()) from None
    except InputError as exc:
        raise _resumable(exc, run.files) from None
    if stop.requested and run.epochs_done < cfg.epochs:
        raise TrainingInterrupted(run, wrote=(RunDir.SUMMARY, RunDir.RECORDING) if cfg.rrd else (RunDir.SUMMARY,))
    return TrainResult(run.dir, summary)


def _resumable(exc: InputError, files: RunDir) -> InputError:
    """A failed write of a run, with what its checkpoint holds and the command that resumes it."""
    return InputError(exc.source, f"{exc.message}; {RunDir.CHECKPOINT} holds {files.epochs_done()} epochs: "
                                  f"resume with `dance train --resume {files.path}`", exc.line)


class _CtrlC:
    """Ctrl-C (SIGINT) during the epoch loop, taken at the end of the epoch it came in.

    An epoch is one numba call that updates the weights as it goes; stopping between epochs
    keeps the weights, the metrics and ``epochs_done`` of one moment, so the checkpoint
    written on the way out resumes bit for bit. A second Ctrl-C stops at once.
    """

    def __init__(self):
        self.requested = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def epochs(self, first: int, end: int) -> Iterator[int]:
        """The epochs ``first`` … ``end - 1``, ending early after a Ctrl-C."""
        for epoch in range(first, end):
            if self.requested:
                return
            yield epoch

    def restore(self) -> None:
        """Put back the SIGINT handler there was before."""
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


class TrainingInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C, its checkpoint written; ``str()`` says where it stopped and how
    to resume (what `dance train` prints).

    Parameters
    ----------
    run
        The run, ``epochs_done`` as in its checkpoint.
    wrote
        The files written on the way out besides the checkpoint (the partial summary.json,
        recording.rrd), for the message.
    """

    def __init__(self, run: Run, wrote: Sequence[str]):
        self.run_dir = run.dir
        self.epochs_done = run.epochs_done
        total = run.config.run.epochs
        where = (f"interrupted after epoch {run.epochs_done - 1} ({run.epochs_done} of {total} epochs done)"
                 if run.epochs_done else f"interrupted before the first epoch (0 of {total} done)")
        also = f"; {' and '.join(wrote)} show them so far" if wrote and run.epochs_done else ""
        super().__init__(f"{where}: {RunDir.CHECKPOINT} holds {run.epochs_done} epochs{also}\n"
                         f"resume with: dance train --resume {run.dir}")


def summarise(run: Run, timing: Timing) -> Summary:
    """The headline numbers of the last epoch and the run (summary.json).

    A stopped run's summary (``complete`` false) has the numbers of its last epoch done and
    the hypotheses of its last detail epoch (``hypotheses_epoch``). The sequential
    curriculum's epochs show one movement each, so its hypotheses come from an
    action-generation epoch of the whole sequence (``hypotheses_epoch`` None), and its
    forgetting from ``run.block_errors`` (``curriculum_report``).

    Parameters
    ----------
    run
        A run with at least one epoch done and its detail files written.
    timing
        When it was made and its accumulated wall time.

    Returns
    -------
    Summary
        What summary.json holds.
    """
    columns = metric_columns(run.spec.n_modules)[1:]
    m = run.metrics[: run.epochs_done]
    col = {name: m[:, k] for k, name in enumerate(columns)}
    last = {name: float(v[-1]) for name, v in col.items()}
    first10 = float(col["fb_ratio_mean"][:10].mean())
    last10 = float(col["fb_ratio_mean"][-10:].mean())
    curriculum = run.curriculum
    steps = curriculum.steps_done(run.epochs_done)
    complete = run.epochs_done == run.config.run.epochs
    detail = [e for e in detail_epochs(run.config.run.epochs, run.config.run.detail_every) if e < run.epochs_done]
    sequential = run.block_errors is not None
    table = (detail_table(run.imitator.imitate("feedback"), run.targets, run.spec) if sequential
             else pq.read_table(run.files.detail(detail[-1])))
    hypotheses = detail_hypotheses(table, run.spec.n_modules, run.config.hypotheses)
    forgetting = (curriculum_report(curriculum, run.block_errors, run.config.experiment).mean_forgetting
                  if sequential and complete else {})
    usage = run.imitator.usage
    owned = run.imitator.ownership
    tolerance = run.config.hypotheses.boundary_tolerance
    modes = {mode: epoch_mode_numbers(run.imitator.imitate(mode), run.targets, tolerance)
             for mode in ("feedback", "feedforward", "no_context", "no_context_feedforward")}  # learning off
    posture = nearest_posture_movements(run.imitator.robot.scale, run.targets, run.targets, DEFAULT_SETTINGS.switch_prob)
    segments = len(movement_segments(run.targets.context))
    reordered = reorder_targets(run.targets, movement_order(segments, 0)) if segments > 1 else None
    shuffled_ff = (epoch_mode_numbers(run.imitator.imitate("feedforward", reordered), reordered, tolerance)
                   if reordered is not None else None)  # the movements in another order, K = 0
    gain, tuned = tuned_feedback(run.imitator, run.targets, True, tolerance)  # each with its best K
    _, alone = tuned_feedback(run.imitator, run.targets, False, tolerance)
    wall = timing.wall_seconds
    return Summary(
        experiment=run.config.experiment,
        variant=run.config.architecture.variant,
        seed=run.config.run.seed,
        epochs=run.epochs_done,
        steps_per_epoch=run.targets.steps,
        tracking_mae_deg=last["tracking_mae_deg"],
        feedback_only_mae_deg=run.baseline_mae_deg,
        feedback_ratio_mean=last["fb_ratio_mean"],
        feedback_ratio_first10=first10,
        feedback_ratio_last10=last10,
        feedback_ratio_fall=first10 / last10 if last10 > 0 else None,
        transitions=int(last["transitions"]),
        rp_mean=last["rp_mean"],
        rp_std=last["rp_std"],
        prediction_error=[last[f"pred_err_{i}"] for i in range(run.spec.n_modules)],
        sigma_last_epoch=epoch_sigma(run.spec, run.epochs_done - 1),
        usage=None if usage is None else [float(f) for f in usage],
        **hypotheses,
        wall_seconds=round(wall, 3),
        control_steps_per_second=round(steps / wall, 1) if wall > 0 else None,
        created=timing.created,
        complete=complete,
        epochs_planned=run.config.run.epochs,
        hypotheses_epoch=None if sequential else detail[-1],
        tracking_feedforward_deg=modes["feedforward"]["tracking_mae_deg"],
        feedback_share=modes["feedback"]["feedback_share"],
        nmi_no_context=modes["no_context"]["nmi_winner_context"],
        boundary_f1_no_context=modes["no_context"]["boundary_f1"],
        nmi_posture_baseline=nmi(posture, run.targets.context),
        boundary_f1_posture_baseline=boundary_f1(posture, run.targets.context, tolerance),
        tracking_shuffled_feedforward_deg=None if shuffled_ff is None else shuffled_ff["tracking_mae_deg"],
        tracking_no_context_feedforward_deg=modes["no_context_feedforward"]["tracking_mae_deg"],
        forgetting_feedback_deg=forgetting.get("feedback"),
        forgetting_feedforward_deg=forgetting.get("feedforward"),
        tracking_feedback_tuned_deg=tuned["tracking_mae_deg"],
        feedback_gain_tuned=gain,
        tracking_feedback_only_tuned_deg=alone["tracking_mae_deg"],
        tuned_feedback_ratio=tuned_ratio(tuned["tracking_mae_deg"], alone["tracking_mae_deg"]),
        ownership=None if owned is None else {label: [float(f) for f in row]
                                              for label, row in zip(run.targets.labels, owned)},
    )


@dataclass
class TrainResult:
    """A finished run: its directory and summary; ``was_complete``: finished before this call."""

    dir: Path
    summary: Summary
    was_complete: bool = False

    def summary_lines(self) -> list[str]:
        """What `dance train` prints: the run's headline numbers and where it wrote."""
        s = self.summary
        if self.was_complete:
            return [f"{self.dir} is complete ({s.epochs} epochs); nothing to do"]
        fall = s.feedback_ratio_fall
        return [
            f"{s.experiment} (seed {s.seed}): {s.epochs} epochs"
            + (f" x {s.steps_per_epoch} steps" if s.forgetting_feedback_deg is None else " (one movement at a time)")
            + " in "
            f"{s.wall_seconds:.1f} s ({s.control_steps_per_second:.0f} control steps/s)",
            f"  tracking error (last epoch) {s.tracking_mae_deg:.2f} deg; feedback controller alone "
            f"{s.feedback_only_mae_deg:.2f} deg",
            f"  feedback ratio |u_fb|/|u|: {s.feedback_ratio_first10:.3f} (first 10 epochs) -> "
            f"{s.feedback_ratio_last10:.3f} (last 10)" + (f", {fall:.1f}x lower" if fall else ""),
            f"  winner transitions {s.transitions}; responsibility predictor p mean {s.rp_mean:.3f}, "
            f"s.d. {s.rp_std:.3f}",
            f"  learning off: feedback share {s.feedback_share:.3f}; tracking with K = 0 "
            f"{s.tracking_feedforward_deg:.2f} deg; NMI without the label {s.nmi_no_context:.2f} (the nearest "
            f"trained posture's: {s.nmi_posture_baseline:.2f})",
            f"  each with its best K: tracking {s.tracking_feedback_tuned_deg:.2f} deg (K {s.feedback_gain_tuned:g} 1/s); "
            f"feedback controller alone {s.tracking_feedback_only_tuned_deg:.2f} deg",
            f"  wrote {self.dir}/ ({RunDir.SUMMARY}, {RunDir.METRICS}, {RunDir.CHECKPOINT}, {RunDir.EPOCHS}/"
            + (f", {RunDir.RECORDING})" if RunDir(self.dir).recording.exists() else ")"),
        ]


def train_experiment(
    experiment: str | Path | None = None,
    *,
    resume_dir: str | Path | None = None,
    epochs: int | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    settings: Sequence[str] = (),
    detail_every: int | None = None,
    rrd: bool | None = None,
    progress: bool = True,
    live: Sink | None = None,
) -> TrainResult:
    """`dance train`: a new run of an experiment, or a killed run resumed.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml; not with ``resume_dir``.
    resume_dir
        A killed run to continue with its own config (no other argument then).
    epochs, seed, detail_every
        Override the config's ``run.epochs``, ``run.seed``, ``run.detail_every``.
    out
        The new run directory (default ``runs/<experiment>-<seed>-<time>``).
    settings
        ``KEY=VALUE`` overrides of config values by dotted key.
    rrd
        Write recording.rrd; None: as the config says.
    progress
        Show a progress bar.
    live
        Also stream the recording to a viewer while training (``--spawn`` / ``--connect``).

    Returns
    -------
    TrainResult
        The run directory and its summary.

    Raises
    ------
    InputError
        For a bad experiment, config or override, options given with ``resume_dir``,
        or neither an experiment nor ``resume_dir``.
    """
    if resume_dir is not None:
        given = [name for name, v in (("EXPERIMENT", experiment), ("--epochs", epochs), ("--seed", seed), ("--out", out),
                                      ("--set", settings or None), ("--detail-every", detail_every),
                                      ("--no-rrd", rrd)) if v is not None]
        if given:
            raise InputError("--resume", f"continues a run with its own config.toml; do not give {', '.join(given)}")
        return resume(resume_dir, progress=progress, live=live)
    if experiment is None:
        raise InputError(None, "give an EXPERIMENT (a name or a CONFIG.toml) or --resume RUN_DIR")
    config = load_config(experiment, settings, epochs=epochs, seed=seed, detail_every=detail_every, rrd=rrd)
    return train(config, out, progress=progress, live=live)
