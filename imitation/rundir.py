"""The run directory: the name of every file a training run writes, and its JSON records.

A run directory (``dance train``) holds::

    config.toml                    the resolved config
    checkpoint.npz                 weights, metrics so far, targets (``imitation.trainer``)
    metrics.csv                    one row per epoch (``metric_columns``)
    epochs/epoch_NNNNN.parquet     per-step detail of the detail epochs (``detail_epochs``)
    recording.rrd                  the Rerun recording of the training
    timing.json                    ``Timing``: when it was made, the accumulated wall time
    curriculum.json                ``CurriculumReport``: the sequential curriculum's forgetting
    summary.json                   ``Summary``: the headline numbers, written last
    eval.json, eval.rrd,           ``dance run``: ``EvalReport``, its recording and the
    eval/epoch_eval.parquet        per-step detail of the evaluated epoch
    figures/*.png|pdf, figures/figures.json     ``dance analyze``
    video_<epoch>.mp4              ``dance video``

``RunDir`` spells these names once; every stage asks it for its paths. ``Summary`` and
``EvalReport`` are the typed contents of ``summary.json`` and ``eval.json``, written and
read through ``RunDir`` with the JSON keys unchanged (sorted; NaN written as null).
"""

from __future__ import annotations

import json
import os
import tomllib
import types
import typing
import zipfile
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dance.core.errors import InputError
from dance.core.files import TEMP_PREFIX, OutputSet, atomic_write_json

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "CurriculumBlock",
    "CurriculumMovement",
    "CurriculumReport",
    "EpochHypotheses",
    "EvalMovement",
    "EvalRecognition",
    "EvalReference",
    "EvalReport",
    "ModeNumbers",
    "RunDir",
    "Summary",
    "Timing",
    "detail_epochs",
    "flatten_summary",
    "metric_columns",
]


def metric_columns(n_modules: int) -> list[str]:
    """The columns of metrics.csv (``trainer.METRICS_DOC``).

    Parameters
    ----------
    n_modules
        Modules of the architecture (one ``pred_err_<i>`` and ``pred_err_lambda_<i>`` each).

    Returns
    -------
    list[str]
        ``epoch`` first, then the per-module and the per-epoch metrics.
    """
    return [
        "epoch",
        *(f"pred_err_{i}" for i in range(n_modules)),
        *(f"pred_err_lambda_{i}" for i in range(n_modules)),
        "u_fb_sum", "fb_ratio_mean", "fb_ratio_std", "transitions",
        "abs_error_sum", "tracking_mae_deg", "rp_mean", "rp_std",
    ]


def detail_epochs(epochs: int, every: int) -> list[int]:
    """The epochs with a detail file: the first, every ``every``-th, the last.

    Parameters
    ----------
    epochs
        Epochs of the run.
    every
        ``run.detail_every`` of the config.

    Returns
    -------
    list[int]
        Sorted epoch numbers (0-based).
    """
    return sorted({0, epochs - 1, *range(0, epochs, every)})


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True)
class EpochHypotheses:
    """The hypothesis numbers of one epoch (``imitation.metrics.hypothesis_metrics``).

    Shared by ``Summary`` (the last trained epoch) and ``EvalReport`` (the evaluated one);
    a number that is not defined (NaN, written as null) reads back as None.
    """

    nmi_winner_context: float | None
    purity: float | None
    boundary_f1: float | None
    rp_lambda_corr: float | None  # reported beside H3, no test of it
    rp_context_spread: float | None
    context_assignment: dict[str, int]  # movement label -> the module winning most of its steps
    hypotheses: dict[str, dict[str, Any]]  # H1, H2, H3 -> value, threshold, holds
    #: H3: NMI of argmax p and the movement; None in a file written without it
    nmi_prior_context: float | None = field(default=None, kw_only=True)


@dataclass(frozen=True)
class Summary(EpochHypotheses):
    """``summary.json``: the headline numbers of a training run (``trainer.summarise``)."""

    experiment: str
    variant: str
    seed: int
    epochs: int
    steps_per_epoch: int
    tracking_mae_deg: float
    feedback_only_mae_deg: float
    feedback_ratio_mean: float
    feedback_ratio_first10: float
    feedback_ratio_last10: float
    feedback_ratio_fall: float | None
    transitions: int
    rp_mean: float
    rp_std: float
    prediction_error: list[float]
    sigma_last_epoch: float
    usage: list[float] | None
    wall_seconds: float
    control_steps_per_second: float | None
    created: str
    #: False for the summary a stopped run (Ctrl-C) leaves: ``epochs`` of ``epochs_planned``
    #: done, the hypotheses from its last detail epoch ``hypotheses_epoch``
    complete: bool = True
    epochs_planned: int | None = None
    hypotheses_epoch: int | None = None
    #: after training, one action-generation epoch per test mode (``ModeNumbers``); None in
    #: a summary.json written without them. feedforward: the tracking with K = 0;
    #: feedback_share: Σ|u_fb| / Σ|u| with the feedback on; no_context: NMI and boundary F1
    #: without the label (the priors recognised from the demonstration, imitation.recognition)
    tracking_feedforward_deg: float | None = None
    feedback_share: float | None = None
    nmi_no_context: float | None = None
    boundary_f1_no_context: float | None = None
    #: the same two for recognition's simple baseline on the trained targets: the movement of the
    #: nearest trained posture, each step's own left out (imitation.posture_baseline)
    nmi_posture_baseline: float | None = None
    boundary_f1_posture_baseline: float | None = None
    #: the tracking with K = 0 on the movements in another order (seed 0 of
    #: ``curriculum.movement_order``, as `dance run`'s shuffled_feedforward mode); None for one movement
    tracking_shuffled_feedforward_deg: float | None = None
    #: the tracking with neither the label nor the feedback (`dance run`'s no_context_feedforward
    #: mode: the recognised priors, K = 0), the imitator's own skill; None in an older summary.json
    tracking_no_context_feedforward_deg: float | None = None
    #: the sequential curriculum (curriculum.json): the mean over the movements learnt before
    #: the last of (tracking error at the end − right after the movement was learnt), each
    #: movement alone, learning off, in the feedback / feedforward test mode; None for the
    #: other curricula, a run of one movement or a run stopped before the end
    forgetting_feedback_deg: float | None = None
    forgetting_feedforward_deg: float | None = None
    #: the same tuning budget for both (``metrics.tuned_feedback``): the tracking, learning off,
    #: of the imitator (feedforward on) with the K of ``metrics.FEEDBACK_GAINS`` that tracks best,
    #: that K, the feedback controller alone with its best K, and the ratio of the two errors
    tracking_feedback_tuned_deg: float | None = None
    feedback_gain_tuned: float | None = None
    tracking_feedback_only_tuned_deg: float | None = None
    tuned_feedback_ratio: float | None = None
    #: the ownership prior's F (architecture.ownership > 0): per movement label, each module's
    #: mean λ over the learning steps of that movement; None when the prior is off
    ownership: dict[str, list[float]] | None = None


@dataclass(frozen=True)
class ModeNumbers:
    """One action-generation epoch in a test mode (``imitation.metrics.mode_numbers``)."""

    tracking_mae_deg: float
    tracking_max_deg: float
    feedback_share: float  # Σ_t Σ_j |u_fb| / Σ_t Σ_j |u|
    nmi_winner_context: float | None
    boundary_f1: float | None
    transitions: int
    #: K (1/s) chosen from ``metrics.FEEDBACK_GAINS`` in a tuned mode; None in the others
    feedback_gain: float | None = None


@dataclass(frozen=True)
class EvalMovement:
    """One movement of an evaluated epoch, in the order it was imitated."""

    label: str
    steps: int
    start: int  # first step in the evaluated order
    original_start: int  # first step in the trained order


@dataclass(frozen=True)
class EvalReference:
    """The trained order under the same mode, the reference of a recognition test."""

    order: list[str]
    context_assignment: dict[str, int]
    tracking_mae_deg: float
    feedback_ratio_mean: float
    transitions: int


@dataclass(frozen=True)
class EvalRecognition:
    """Whether each reordered movement is won by the module that wins it in the trained order."""

    recognised: dict[str, bool]
    steps_recognised: dict[str, float]
    all_recognised: bool
    reference_distinct: bool


@dataclass(frozen=True)
class EvalReport(EpochHypotheses):
    """``eval.json``: one action-generation epoch of a trained run (``imitation.evaluate``)."""

    mode: str
    experiment: str
    variant: str
    seed: int
    trained_epochs: int
    steps_per_epoch: int
    epochs: int
    epochs_identical: bool
    shuffled: bool
    shuffle_seed: int | None
    permutation: list[int]
    movement_order: list[str]
    original_order: list[str]
    movements: list[EvalMovement]
    start_pose: dict[str, float]
    start_pose_from: str
    tracking_mae_deg: float
    feedback_ratio_mean: float
    feedback_ratio_std: float
    transitions: int
    rp_mean: float
    rp_std: float
    prediction_error: list[float]
    prediction_error_lambda: list[float]
    u_fb_sum: float
    abs_error_sum: float
    files: dict[str, str | None]  # detail, recording: paths relative to the run directory
    #: left out of the file when None: the training's assignment (when summary.json was
    #: readable), and for a reordering the reference and the recognition
    training_assignment: dict[str, int] | None = None
    reference: EvalReference | None = None
    recognition: EvalRecognition | None = None
    #: mode name → its numbers (``imitation.evaluate.MODES``); None in an eval.json written
    #: without them
    modes: dict[str, ModeNumbers] | None = None
    #: modes ``feedback_tuned`` / ``feedback_only_tuned`` tracking error: the imitator against
    #: the feedback controller alone, each with its best K; None without the modes
    tuned_feedback_ratio: float | None = None
    #: per joint, the inverse models' loop gain ∂u/∂v* (``imitation.loop_gain``): its median over
    #: the trained order's feedforward epoch; None in an eval.json written without it
    loop_gain: dict[str, float] | None = None


@dataclass(frozen=True)
class CurriculumMovement:
    """One movement of a sequential curriculum: when it was learnt and how well it is kept.

    Errors are tracking errors in degrees (mean over steps and joints) of the movement
    imitated alone from its start pose, learning off, per test mode.
    """

    label: str
    steps: int
    start: int  # its first step in the trained sequence
    first_epoch: int  # the epochs that showed it
    last_epoch: int
    after_learnt: dict[str, float]  # right after its own block
    end: dict[str, float]  # after the last block
    forgetting: dict[str, float]  # end − after_learnt


@dataclass(frozen=True)
class CurriculumBlock:
    """Every movement alone, right after one movement's block of epochs."""

    movement: int  # index of the movement just learnt
    epoch: int  # the block's last epoch
    errors: list[dict[str, float]]  # per movement in order: mode → tracking error (deg)


@dataclass(frozen=True)
class CurriculumReport:
    """``curriculum.json``: forgetting in the sequential curriculum (``imitation.curriculum``)."""

    experiment: str
    seed: int
    epochs_per_movement: int
    modes: list[str]
    movements: list[CurriculumMovement]
    blocks: list[CurriculumBlock]
    mean_after_learnt: dict[str, float]
    mean_end: dict[str, float]
    #: over the movements learnt before the last (the last cannot be forgotten yet); None
    #: with one movement
    mean_forgetting: dict[str, float | None]


@dataclass(frozen=True)
class Timing:
    """``timing.json``: when the run was made and its accumulated wall time."""

    created: str = ""
    wall_seconds: float = 0.0


_LEFT_OUT_WHEN_NONE = ("training_assignment", "reference", "recognition", "modes")


def _to_json_object(record) -> dict[str, Any]:
    data = asdict(record)
    return {k: v for k, v in data.items() if not (k in _LEFT_OUT_WHEN_NONE and v is None)}


def _is_record(hint) -> bool:
    return isinstance(hint, type) and is_dataclass(hint)


def _convert(hint, value, path: Path, what: str):
    """``value`` read from JSON as the type ``hint``: nested records built, the rest as read."""
    if _is_record(hint):
        return _build(hint, value, path, what)
    args = typing.get_args(hint)
    if typing.get_origin(hint) is list and args and _is_record(args[0]):
        if not isinstance(value, list):
            raise InputError(path, f"damaged {what} (expected a list, got {type(value).__name__})")
        return [_build(args[0], v, path, what) for v in value]
    if typing.get_origin(hint) is dict and len(args) == 2 and _is_record(args[1]):
        if not isinstance(value, dict):
            raise InputError(path, f"damaged {what} (expected an object, got {type(value).__name__})")
        return {k: _build(args[1], v, path, what) for k, v in value.items()}
    if isinstance(hint, types.UnionType) and value is not None:
        kinds = [a for a in args if a is not type(None)]
        if len(kinds) == 1:
            return _convert(kinds[0], value, path, what)
    return value


def _build(cls, data, path: Path, what: str):
    """The record ``cls`` from a JSON object; ``InputError`` naming the first missing key."""
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object")
    hints = typing.get_type_hints(cls)
    values = {}
    for f in fields(cls):
        if f.name in data:
            values[f.name] = _convert(hints[f.name], data[f.name], path, what)
        elif f.default is MISSING:
            raise InputError(path, f"damaged {what} (no {f.name!r})")
    return cls(**values)


def _read_json_object(path: Path, missing: str) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, missing) from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    try:
        return json.loads(text)
    except ValueError as exc:
        raise InputError(path, f"not readable JSON ({exc})") from None


# --------------------------------------------------------------------------- the layout


class RunDir:
    """The files of one run directory, by name.

    Parameters
    ----------
    path
        The run directory (need not exist yet).
    """

    CONFIG = "config.toml"
    CHECKPOINT = "checkpoint.npz"
    METRICS = "metrics.csv"
    TIMING = "timing.json"
    SUMMARY = "summary.json"
    CURRICULUM = "curriculum.json"
    RECORDING = "recording.rrd"
    EPOCHS = "epochs"
    EVAL_JSON = "eval.json"
    EVAL_RRD = "eval.rrd"
    #: `dance recognize`'s outputs (imitation.recognize)
    RECOGNITION = ("recognition.csv", "recognition.json", "recognition.rrd")
    #: `dance compose`'s outputs (imitation.composite)
    COMPOSITES = ("composites.csv", "composites.json")
    EVAL_DETAIL = "eval/epoch_eval.parquet"
    FIGURES = "figures"
    FIGURES_INDEX = "figures.json"

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    # The paths of the files (the module's docstring says what each holds).

    @property
    def config(self) -> Path:
        """config.toml."""
        return self.path / self.CONFIG

    @property
    def checkpoint(self) -> Path:
        """checkpoint.npz."""
        return self.path / self.CHECKPOINT

    @property
    def metrics(self) -> Path:
        """metrics.csv."""
        return self.path / self.METRICS

    @property
    def timing(self) -> Path:
        """timing.json."""
        return self.path / self.TIMING

    @property
    def summary(self) -> Path:
        """summary.json."""
        return self.path / self.SUMMARY

    @property
    def curriculum(self) -> Path:
        """curriculum.json."""
        return self.path / self.CURRICULUM

    @property
    def recording(self) -> Path:
        """recording.rrd."""
        return self.path / self.RECORDING

    @property
    def epochs_dir(self) -> Path:
        """epochs/, the detail files of training."""
        return self.path / self.EPOCHS

    @property
    def eval_json(self) -> Path:
        """eval.json."""
        return self.path / self.EVAL_JSON

    @property
    def eval_rrd(self) -> Path:
        """eval.rrd."""
        return self.path / self.EVAL_RRD

    @property
    def eval_detail(self) -> Path:
        """eval/epoch_eval.parquet."""
        return self.path / self.EVAL_DETAIL

    @property
    def figures_dir(self) -> Path:
        """figures/."""
        return self.path / self.FIGURES

    @property
    def figures_index(self) -> Path:
        """figures/figures.json, written last by ``dance analyze``."""
        return self.figures_dir / self.FIGURES_INDEX

    def is_run_dir(self) -> bool:
        """Whether the folder has a config.toml (what makes it a run directory)."""
        return self.path.is_dir() and self.config.exists()

    def require(self) -> RunDir:
        """This run directory, or ``InputError`` where the folder is none (it has no config.toml).

        Cheap (no file is read), so that the command line refuses a wrong RUN_DIR before it
        imports the stage that reads it.
        """
        if not self.is_run_dir():
            raise InputError(self.path, "not a run directory (no config.toml; make one with `dance train`)")
        return self

    def detail(self, epoch: int) -> Path:
        """The detail file of a training epoch.

        Parameters
        ----------
        epoch
            The epoch (0-based).

        Returns
        -------
        Path
            ``epochs/epoch_NNNNN.parquet``.
        """
        return self.epochs_dir / f"epoch_{epoch:05d}.parquet"

    def detail_files(self) -> dict[int, Path]:
        """The training epochs that have a detail file, epoch → path, in epoch order."""
        out = {}
        for path in sorted(self.epochs_dir.glob("epoch_*.parquet")):
            stem = path.stem.removeprefix("epoch_")
            if stem.isdigit():
                out[int(stem)] = path
        return out

    def video(self, epoch: str) -> Path:
        """The default video of an epoch.

        Parameters
        ----------
        epoch
            The epoch's name: its number or ``eval``.

        Returns
        -------
        Path
            ``video_<epoch>.mp4``.
        """
        return self.path / f"video_{epoch}.mp4"

    def temp_files(self) -> list[Path]:
        """Half-written files of a killed process (``dance.core.files.TEMP_PREFIX``)."""
        return [*self.path.glob(TEMP_PREFIX + "*"), *self.epochs_dir.glob(TEMP_PREFIX + "*")]

    def epochs_done(self) -> int:
        """Epochs in the checkpoint; 0 while there is none (or it is being replaced)."""
        try:
            with open(self.checkpoint, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # our handle: closed on a damaged file too
                return int(z["epochs_done"])
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return 0

    def is_complete(self) -> bool:
        """Whether the run has finished: a summary.json not marked ``"complete": false``."""
        try:
            return json.loads(self.summary.read_text(encoding="utf-8")).get("complete", True) is not False
        except (OSError, ValueError, AttributeError):
            return False

    def stale_evaluation(self) -> str | None:
        """Why eval.json no longer describes the run (made from an older checkpoint); None if it does.

        Returns
        -------
        str or None
            ``RUN_DIR/eval.json is from epoch E, the run is at N: run `dance run RUN_DIR` again``,
            or None when eval.json is missing or made from the run's checkpoint.
        """
        try:
            made_from = json.loads(self.eval_json.read_text(encoding="utf-8")).get("trained_epochs")
        except (OSError, ValueError, AttributeError):
            return None
        now = self.epochs_done()
        if made_from == now:
            return None
        return f"{self.eval_json} is from epoch {made_from}, the run is at {now}: run `dance run {self.path}` again"

    def derived_outputs(self) -> list[Path]:
        """What the later stages made from the checkpoint (eval, recognition, composites, figures, the eval video), as found.

        A resumed run trains on, so these describe an older checkpoint; the videos of
        training epochs (``video_N.mp4``) stay right, as their epochs' detail files do.
        """
        found = [self.eval_json, self.eval_rrd, self.eval_detail, self.video("eval")]
        found += [self.path / name for name in self.RECOGNITION + self.COMPOSITES]
        if self.figures_dir.is_dir():
            found += sorted(p for p in self.figures_dir.iterdir() if p.is_file())
        return [p for p in found if p.is_file()]

    def config_table(self) -> dict:
        """config.toml as plain TOML, unvalidated; empty when it cannot be read.

        For labels that should not fail on an odd config (the figures' titles); use
        ``imitation.config.load_config`` for the config itself.
        """
        try:
            return tomllib.loads(self.config.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            return {}

    def experiment_name(self) -> str:
        """The experiment named in config.toml; the folder's name where there is none."""
        return str(self.config_table().get("experiment", self.path.name))

    def read_metrics(self) -> pd.DataFrame:
        """metrics.csv as a DataFrame (``trainer.METRICS_DOC``).

        Returns
        -------
        pandas.DataFrame
            One row per epoch done so far.

        Raises
        ------
        InputError
            When the run has no metrics.csv yet.
        """
        if not self.metrics.exists():
            raise InputError(self.metrics, "no metrics yet (the run has not reached its first checkpoint)")
        import pandas as pd  # lazy import: RunDir.require serves the command line before any stage is imported

        return pd.read_csv(self.metrics)

    def read_timing(self) -> Timing:
        """timing.json; the empty ``Timing()`` where it is missing or unreadable."""
        try:
            data = json.loads(self.timing.read_text(encoding="utf-8"))
            return Timing(str(data.get("created", "")), float(data.get("wall_seconds", 0.0)))
        except (OSError, ValueError, AttributeError, TypeError):
            return Timing()

    def write_timing(self, timing: Timing) -> None:
        """Write timing.json atomically.

        Parameters
        ----------
        timing
            When the run was made and its wall time so far (written rounded to ms).
        """
        atomic_write_json(self.timing, {"created": timing.created, "wall_seconds": round(timing.wall_seconds, 3)})

    def write_summary(self, summary: Summary) -> None:
        """Write summary.json atomically.

        Parameters
        ----------
        summary
            The run's headline numbers.
        """
        atomic_write_json(self.summary, _to_json_object(summary))

    def read_summary(self) -> Summary:
        """Read summary.json.

        Returns
        -------
        Summary
            The run's headline numbers as written.

        Raises
        ------
        InputError
            When it is missing (the run has not finished), not JSON, or lacks a key.
        """
        data = _read_json_object(self.summary, "no summary yet (the run has not finished)")
        return _build(Summary, data, self.summary, "summary")

    def training_assignment(self) -> dict[str, int] | None:
        """The movement → module assignment of summary.json, where there is a readable one.

        Returns
        -------
        dict[str, int] or None
            Each movement's winning module in training; None without a readable summary.json.
        """
        if not self.summary.exists():
            return None
        try:
            return self.read_summary().context_assignment
        except InputError:
            return None

    def write_curriculum(self, report: CurriculumReport) -> None:
        """Write curriculum.json atomically.

        Parameters
        ----------
        report
            The sequential curriculum's errors and forgetting.
        """
        atomic_write_json(self.curriculum, _to_json_object(report))

    def read_curriculum(self) -> CurriculumReport:
        """Read curriculum.json.

        Returns
        -------
        CurriculumReport
            As written.

        Raises
        ------
        InputError
            When it is missing (not a finished sequential run), not JSON, or lacks a key.
        """
        data = _read_json_object(self.curriculum, "no curriculum.json (not a finished run of the sequential curriculum)")
        return _build(CurriculumReport, data, self.curriculum, "curriculum report")

    def read_evaluation(self) -> EvalReport:
        """Read eval.json.

        Returns
        -------
        EvalReport
            The action-generation epoch of ``dance run`` as written.

        Raises
        ------
        InputError
            When it is missing (``dance run`` has not run), not JSON, or lacks a key.
        """
        data = _read_json_object(self.eval_json, "no evaluation yet (run `dance run RUN_DIR` first)")
        return _build(EvalReport, data, self.eval_json, "evaluation")

    def write_evaluation(self, report: EvalReport, detail: bytes,
                         record: Callable[[Path], None] | None = None) -> None:
        """Write an evaluation's files together (``OutputSet``), eval.json last.

        Parameters
        ----------
        report
            The contents of eval.json.
        detail
            eval/epoch_eval.parquet's bytes.
        record
            Writes eval.rrd to the temp path it is given; None writes none and removes an
            older evaluation's recording (it would describe another epoch).
        """
        with OutputSet(self.path) as out:
            if record is not None:
                record(out.path(self.EVAL_RRD))
            with OutputSet(self.eval_detail.parent) as detail_out:
                detail_out.write_bytes(self.eval_detail.name, detail)
            out.write_json(self.EVAL_JSON, _to_json_object(report))
        if record is None:
            self.eval_rrd.unlink(missing_ok=True)


def flatten_summary(summary: Summary) -> dict:
    """summary.json's values as flat columns: the rows of compare.csv and sweep.csv.

    Parameters
    ----------
    summary
        A run's summary.

    Returns
    -------
    dict
        Keys sorted; lists as ``KEY_<i>``, tables as ``KEY_<k>``, the hypotheses as
        ``H1_holds`` …, the context assignment as ``label:module`` pairs.
    """
    row: dict = {}
    for key, value in sorted(asdict(summary).items()):
        if key == "hypotheses":
            for h, result in value.items():
                row[f"{h}_holds"] = bool(result["holds"])
        elif key == "context_assignment":
            row[key] = "; ".join(f"{label}:{module}" for label, module in value.items())
        elif isinstance(value, list):
            row.update({f"{key}_{i}": v for i, v in enumerate(value)})
        elif isinstance(value, dict):
            row.update({f"{key}_{k}": v for k, v in value.items()})
        else:
            row[key] = value
    return row
