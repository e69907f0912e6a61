"""``recording.rrd`` of a training run, and the same stream sent live to a viewer.

The file is written once the run is complete, from ``metrics.csv``'s numbers and the
detail epochs' Parquet files, so a run that was killed and resumed records exactly what
an uninterrupted one does. ``LiveRecording`` sends the same entities to a viewer while
the run learns (``dance train --spawn`` / ``--connect URL``). Timelines and entities:

``epoch`` timeline (every epoch, sent in bulk with ``send_columns``)::

    epoch/prediction_error          one series per module (Σ|x − x̂|), colour of the module
    epoch/prediction_error_lambda   the same × λ
    epoch/u_fb_sum, epoch/fb_ratio (mean, s.d.), epoch/transitions, epoch/abs_error_sum,
    epoch/tracking_mae_deg, epoch/rp (mean, s.d.)

``step`` timeline: the steps 0 … T−1 of one epoch, the same axis for every detail epoch
(each plays as its own T-step sequence at the control rate; T is the epoch's own: a
``sequential`` curriculum's epoch shows one movement, ``imitation.curriculum``), each
detail epoch E under its own ``detail/epoch_EEEEE``::

    detail/epoch_EEEEE/lambda, p, prediction_error   one series per module
    detail/epoch_EEEEE/fb_ratio
    detail/epoch_EEEEE/angles/<joint>                desired and actual, degrees
    detail/epoch_EEEEE/<plot>/boundaries/<k>         a line where movement k + 1 starts (prediction
                                                     error, feedback ratio: their range is the epoch's)
    detail/boundaries/<plot>/boundaries/<k>          the same for λ, p and the angles, shared by every epoch
                                                     (under detail/epoch_EEEEE/<plot>/ instead where
                                                     the run's curriculum changes what an epoch shows)
    detail/epoch_EEEEE/movement                      the movement's name per step (states)
    detail/epoch_EEEEE/robot/imitator                the simulated robot, coloured by the winner
    detail/epoch_EEEEE/robot/demonstrator            translucent, at the target angles, beside it

The robots' poses and colours are on the ``epoch`` timeline too (at E, the epoch's last
step), and their shapes start at step 0 / epoch E, so on either timeline each drawing is
either posed or absent, never an unposed heap.

The default blueprint has one tab of curves over training and one tab per detail epoch
(at most ``MAX_DETAIL_TABS``, evenly spread, the first and last always; the other detail
epochs stay in the streams panel), starting on the last detail epoch's tab, the ``step``
timeline playing in a loop at the control rate.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import rerun as rr
import rerun.blueprint as rrb

from dance.core.files import OutputSet
from dance.core.rrd import Sink, close_rrd, log_marks, log_states, open_rrd, open_stream
from sim.draw import RobotDrawing

from .rundir import RunDir, detail_epochs, metric_columns

__all__ = [
    "ACTUAL_RGB",
    "APPLICATION_ID",
    "DEMONSTRATOR_OFFSET",
    "DEMONSTRATOR_RGBA",
    "DESIRED_RGB",
    "MAX_DETAIL_TABS",
    "MODULE_COLORS",
    "SHARED_BOUNDARIES",
    "LiveRecording",
    "detail_entity",
    "log_epoch_steps",
    "module_color",
    "movement_palette",
    "robot_drawings",
    "style_step_series",
    "training_blueprint",
    "write_recording",
]

#: The application id of training recordings (each kind of recording has its own layout).
APPLICATION_ID = "dance_train"
#: The thesis' module colours (blue, red, magenta, green), then more distinct ones.
MODULE_COLORS = (
    (31, 119, 180), (214, 39, 40), (200, 50, 200), (44, 160, 44),
    (255, 127, 14), (140, 86, 75), (23, 190, 207), (188, 189, 34),
)
DEMONSTRATOR_OFFSET = (0.0, 1.1, 0.0)  # beside the imitator (y is the robot's left)
#: translucent neutral grey: the demonstrator must not look like any module's colour
DEMONSTRATOR_RGBA = (150, 150, 150, 110)
#: desired (light blue) and actual (orange) angles: apart on the viewer's dark theme
DESIRED_RGB = (90, 170, 255)
ACTUAL_RGB = (255, 165, 50)
MAX_DETAIL_TABS = 13
_LIGHT = (225, 225, 225)  # a single series
_MID = (150, 150, 150)  # its s.d.
#: Muted band colours of the movements (states), in the order the labels first appear.
_MOVEMENT_RGB = ((70, 110, 160), (160, 90, 70), (120, 90, 160), (80, 140, 90), (150, 140, 60), (60, 140, 140))
#: Where the boundary lines shared by every detail epoch's plots are.
SHARED_BOUNDARIES = "detail/boundaries"
_CURVES = ("epoch/prediction_error", "epoch/prediction_error_lambda", "epoch/u_fb_sum", "epoch/fb_ratio",
           "epoch/transitions", "epoch/abs_error_sum", "epoch/tracking_mae_deg", "epoch/rp")


def module_color(i: int) -> tuple[int, int, int]:
    """Module i's colour, RGB 0-255: the one palette of recordings, figures and videos.

    Parameters
    ----------
    i
        Module index (the palette repeats after ``len(MODULE_COLORS)``).

    Returns
    -------
    tuple[int, int, int]
        Red, green, blue.
    """
    return MODULE_COLORS[i % len(MODULE_COLORS)]


def movement_palette(labels: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """The band colour of each movement label (state timeline views).

    Parameters
    ----------
    labels
        The movements' labels (e.g. Y, M, C, A), in order.

    Returns
    -------
    dict[str, tuple[int, int, int]]
        RGB per label.
    """
    return {str(label): _MOVEMENT_RGB[k % len(_MOVEMENT_RGB)] for k, label in enumerate(dict.fromkeys(labels))}


def detail_entity(epoch: int) -> str:
    """The entity under which a detail epoch is recorded.

    Parameters
    ----------
    epoch
        The detail epoch (0-based).

    Returns
    -------
    str
        ``detail/epoch_EEEEE``.

    Examples
    --------
    >>> detail_entity(1000)
    'detail/epoch_01000'
    """
    return f"detail/epoch_{epoch:05d}"


# -------------------------------------------------------------------------- blueprint


def _step_plots(prefix: str, joints: Sequence[str]) -> list[rrb.Container]:
    """The modules' plots and the angle plots of one epoch, under the movement bands."""
    def plot(name: str, entity: str, **kw) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=f"/{prefix}/{entity}", plot_legend=rrb.PlotLegend(visible=False),
                                  contents=["$origin/**", f"/{SHARED_BOUNDARIES}/{entity}/**"], **kw)

    unit = rrb.ScalarAxis(range=(-0.02, 1.02))
    modules = rrb.Vertical(
        rrb.StateTimelineView(name="movement", origin=f"/{prefix}/movement"),
        plot("λ per module (colour of the module)", "lambda", axis_y=unit),
        plot("prior p per module", "p", axis_y=unit),
        plot("prediction error per module", "prediction_error"),
        plot("feedback ratio |u_fb|/|u|", "fb_ratio"),
        row_shares=[3, 3, 3, 3, 3], name="modules",
    )
    angles = rrb.Vertical(
        rrb.StateTimelineView(name="movement", origin=f"/{prefix}/movement"),
        rrb.Grid(*[plot(f"{j} (deg): blue desired, orange actual", f"angles/{j}") for j in joints]),
        row_shares=[1, 4], name="desired vs actual",
    )
    return [modules, angles]


def _eye() -> rrb.EyeControls3D:
    return rrb.EyeControls3D(position=(4.0, 0.55, 1.6), look_target=(0.0, 0.55, 1.0), eye_up=(0, 0, 1))


def _tab_epochs(epochs: Sequence[int]) -> list[int]:
    """At most ``MAX_DETAIL_TABS`` of the detail epochs, evenly spread, first and last kept."""
    epochs = sorted(epochs)
    if len(epochs) <= MAX_DETAIL_TABS:
        return epochs
    pick = np.unique(np.round(np.linspace(0, len(epochs) - 1, MAX_DETAIL_TABS)).astype(int))
    return [epochs[k] for k in pick]


def training_blueprint(joints: Sequence[str], epochs: Sequence[int]) -> rrb.Blueprint:
    """The default layout: curves over training, then one tab per detail epoch.

    Parameters
    ----------
    joints
        The active joints.
    epochs
        The detail epochs (tabs for ``MAX_DETAIL_TABS`` of them).

    Returns
    -------
    rerun.blueprint.Blueprint
        Opens on the last detail epoch, the ``step`` timeline playing in a loop at 20 fps.
    """
    # the whole run: without a range the viewer shows only the last 1000 or so epochs
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))

    def curve(name: str, entity: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=f"/{entity}", plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop),
                                  axis_x=whole)

    curves = rrb.Grid(
        curve("prediction error per module", "epoch/prediction_error"),
        curve("prediction error × λ", "epoch/prediction_error_lambda"),
        curve("Σ|u_fb|", "epoch/u_fb_sum"),
        curve("feedback ratio (mean, s.d.)", "epoch/fb_ratio"),
        curve("transitions", "epoch/transitions"),
        curve("tracking error (deg)", "epoch/tracking_mae_deg"),
        name="over training (timeline: epoch)",
    )
    tabs = []
    for epoch in _tab_epochs(epochs):
        prefix = detail_entity(epoch)
        tabs.append(rrb.Horizontal(
            rrb.Spatial3DView(name=f"epoch {epoch}: imitator (colour of the winning module), demonstrator grey",
                              origin=f"/{prefix}/robot", eye_controls=_eye()),
            rrb.Tabs(*_step_plots(prefix, joints)),
            column_shares=[2, 3], name=f"epoch {epoch} (timeline: step)",
        ))
    return rrb.Blueprint(
        rrb.Tabs(curves, *tabs, active_tab=len(tabs)),
        rrb.TimePanel(timeline="step", fps=20.0, play_state="playing", loop_mode="all"),
        collapse_panels=True,
    )


# --------------------------------------------------------------------------- logging


def _style(rec, entity: str, names, colors) -> None:
    rec.log(entity, rr.SeriesLines(names=list(names), colors=[list(c) for c in colors]), static=True)


def _send(rec, entity: str, timeline: str, index: np.ndarray, values: np.ndarray) -> None:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, sequence=index)], columns=rr.Scalars.columns(scalars=values))


def _style_curves(rec, n: int) -> None:
    """Names and colours of the ``epoch/...`` series."""
    mods = [f"module {i}" for i in range(n)]
    colors = [module_color(i) for i in range(n)]
    styles = (
        (mods, colors), (mods, colors), (["Σ|u_fb|"], [_LIGHT]), (["mean", "s.d."], [_LIGHT, _MID]),
        (["transitions"], [_LIGHT]), (["Σ|x' − x|"], [_LIGHT]), (["tracking error"], [_LIGHT]),
        (["mean p", "s.d. p"], [_LIGHT, _MID]),
    )
    for entity, (names, cols) in zip(_CURVES, styles):
        _style(rec, entity, names, cols)


def _send_curves(rec, epochs: np.ndarray, metrics: np.ndarray, n: int) -> None:
    """The ``epoch/...`` series of ``epochs`` from their rows of ``run.metrics``."""
    names = metric_columns(n)[1:]
    col = {name: metrics[:, k] for k, name in enumerate(names)}
    values = (
        np.stack([col[f"pred_err_{i}"] for i in range(n)], 1), np.stack([col[f"pred_err_lambda_{i}"] for i in range(n)], 1),
        col["u_fb_sum"], np.stack([col["fb_ratio_mean"], col["fb_ratio_std"]], 1), col["transitions"],
        col["abs_error_sum"], col["tracking_mae_deg"], np.stack([col["rp_mean"], col["rp_std"]], 1),
    )
    for entity, v in zip(_CURVES, values):
        _send(rec, entity, "epoch", epochs, v)


def style_step_series(rec: rr.RecordingStream, n_modules: int, joints: Sequence[str], prefix: str = "step") -> None:
    """Log the names and colours (static) of the series of ``log_epoch_steps``.

    Parameters
    ----------
    rec
        The open recording.
    n_modules
        Modules of the architecture.
    joints
        The active joints.
    prefix
        Their parent entity.
    """
    mods = [f"module {i}" for i in range(n_modules)]
    colors = [module_color(i) for i in range(n_modules)]
    for entity in ("lambda", "p", "prediction_error"):
        _style(rec, f"{prefix}/{entity}", mods, colors)
    _style(rec, f"{prefix}/fb_ratio", ["|u_fb|/|u|"], [_LIGHT])
    for j in joints:
        _style(rec, f"{prefix}/angles/{j}", ["desired", "actual"], [DESIRED_RGB, ACTUAL_RGB])


def _log_boundaries(rec, prefix: str, plots: Mapping[str, np.ndarray], labels: np.ndarray, step: np.ndarray) -> None:
    """A named vertical line in every plot where a movement starts (after the first)."""
    starts = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    names = [f"{labels[k]} starts (step {step[k]})" for k in starts]
    for entity, values in plots.items():
        finite = values[np.isfinite(values)]
        if finite.size:
            log_marks(rec, f"{prefix}/{entity}/boundaries", "step", step[starts], names, float(finite.min()),
                      float(finite.max()))


def log_epoch_steps(rec: rr.RecordingStream, table: pa.Table, n: int, joints: Sequence[str], step: np.ndarray,
                    imitator: RobotDrawing, demonstrator: RobotDrawing, prefix: str = "step",
                    also: Mapping[str, int] | None = None, marks: Sequence[str] | None = None) -> None:
    """Log one epoch's detail table on the ``step`` timeline under ``prefix``.

    The series ``lambda|p|prediction_error`` (per module), ``fb_ratio`` and
    ``angles/<joint>`` (desired, actual in degrees), a boundary line per movement in each,
    the movement's name per step (``movement``, for a StateTimelineView) and the two
    robots (the imitator coloured by the winning module).

    Parameters
    ----------
    rec
        The open recording.
    table
        The epoch's detail (``trainer.DETAIL_DOC``; pyarrow).
    n
        Modules of the architecture.
    joints
        The active joints.
    step
        The ``step`` timeline's value of every row.
    imitator, demonstrator
        The two robots (``robot_drawings``), already under their entities.
    prefix
        The parent entity of the series.
    also
        Other sequence timelines with one value for every row of the robots' poses and
        colours (``{"epoch": E}`` in a training recording).
    marks
        The plots that get their boundary lines here (``"lambda"``, ``"angles/<joint>"``,
        ...); None: all. A training recording draws the lines of the plots whose range
        is the same in every epoch once, for all of them (``_Detail``).
    """

    def cols(names: list[str]) -> np.ndarray:
        return np.stack([table.column(c).to_numpy() for c in names], axis=1)

    palette = np.array([(*module_color(i), 255) for i in range(n)], dtype=np.uint8)
    plots = {"lambda": cols([f"m{i}_lambda" for i in range(n)]), "p": cols([f"m{i}_p" for i in range(n)]),
             "prediction_error": cols([f"m{i}_pred_err" for i in range(n)]), "fb_ratio": cols(["fb_ratio"])}
    desired = cols([f"desired_{j}" for j in joints])
    actual = cols([f"actual_{j}" for j in joints])
    for k, j in enumerate(joints):
        plots[f"angles/{j}"] = np.degrees(np.stack([desired[:, k], actual[:, k]], 1))
    for entity, values in plots.items():
        _send(rec, f"{prefix}/{entity}", "step", step, values)
    labels = np.asarray(table.column("context_label").to_pylist(), dtype=object)
    change = np.r_[True, labels[1:] != labels[:-1]]
    log_states(rec, f"{prefix}/movement", "step", step[change], labels[change], movement_palette(labels))
    plots["lambda"] = plots["p"] = np.array([0.0, 1.0])  # their axes' fixed range
    _log_boundaries(rec, prefix, {e: v for e, v in plots.items() if marks is None or e in marks}, labels, step)
    imitator.log_poses(rec, "step", step, actual, joints, also)
    imitator.log_colors(rec, "step", step, palette[table.column("winner").to_numpy()], also)
    demonstrator.log_poses(rec, "step", step, desired, joints, also)


def robot_drawings(rec: rr.RecordingStream | None, fixed: Mapping[str, float],
                   prefix: str = "") -> tuple[RobotDrawing, RobotDrawing]:
    """The two robots: the imitator and the translucent demonstrator beside it.

    Parameters
    ----------
    rec
        The open recording to log their (static) geometry to; None: log nothing (each
        detail epoch of a training recording logs its own, ``_log_detail``).
    fixed
        The angles of the joints the experiment does not move.
    prefix
        Their parent entity (``prefix/robot/imitator``, ``prefix/robot/demonstrator``).

    Returns
    -------
    tuple[sim.draw.RobotDrawing, sim.draw.RobotDrawing]
        The imitator (its colours logged per step) and the demonstrator.
    """
    root = f"{prefix}/robot" if prefix else "robot"
    imitator = RobotDrawing(f"{root}/imitator", fixed=fixed)
    demonstrator = imitator.with_entity(f"{root}/demonstrator", DEMONSTRATOR_RGBA, DEMONSTRATOR_OFFSET)
    if rec is not None:
        imitator.log_geometry(rec, static_colors=False)
        demonstrator.log_geometry(rec)
    return imitator, demonstrator


class _Detail:
    """Logs detail epochs under ``detail/epoch_EEEEE`` (robots built once, re-rooted per epoch).

    The boundary lines of the plots with the same range in every epoch (λ, p, each
    angle: the targets do not change) are logged once, under ``detail/boundaries``, which
    every epoch's plots include; only the prediction error and the feedback ratio get
    their own per epoch. This keeps a detail epoch's logging cheap (docs/training.md).
    Where the curriculum changes the movements or their order between epochs
    (``run.curriculum`` other than "fixed"), every epoch gets all its own lines.
    """

    PER_EPOCH = ("prediction_error", "fb_ratio")

    def __init__(self, run):
        self.n, self.joints = run.spec.n_modules, run.targets.joints
        self.imitator, self.demonstrator = robot_drawings(None, run.config.robot.fixed)
        self._same_targets = run.config.run.curriculum == "fixed"
        self._shared = False

    def _log_shared(self, rec: rr.RecordingStream, table: pa.Table) -> None:
        step = table.column("step").to_numpy().astype(np.int64)
        labels = np.asarray(table.column("context_label").to_pylist(), dtype=object)
        plots = {"lambda": np.array([0.0, 1.0]), "p": np.array([0.0, 1.0])}
        for j in self.joints:
            plots[f"angles/{j}"] = np.degrees(np.r_[table.column(f"desired_{j}").to_numpy(),
                                                    table.column(f"actual_{j}").to_numpy()])
        _log_boundaries(rec, SHARED_BOUNDARIES, plots, labels, step)
        self._shared = True

    def log(self, rec: rr.RecordingStream, epoch: int, table: pa.Table) -> None:
        if self._same_targets and not self._shared:
            self._log_shared(rec, table)
        prefix = detail_entity(epoch)
        imitator = self.imitator.with_entity(f"{prefix}/robot/imitator")
        demonstrator = self.demonstrator.with_entity(f"{prefix}/robot/demonstrator")
        rec.set_time("step", sequence=0)
        rec.set_time("epoch", sequence=epoch)
        imitator.log_geometry(rec, static_colors=False, static=False)
        demonstrator.log_geometry(rec, static=False)
        rec.reset_time()
        style_step_series(rec, self.n, self.joints, prefix)
        step = table.column("step").to_numpy().astype(np.int64)
        log_epoch_steps(rec, table, self.n, self.joints, step, imitator, demonstrator, prefix, {"epoch": epoch},
                        self.PER_EPOCH if self._same_targets else None)


def _detail_columns(n: int, joints: Sequence[str]) -> list[str]:
    return ["step", "winner", "fb_ratio", "context_label", *(f"m{i}_{c}" for i in range(n) for c in ("lambda", "p", "pred_err")),
            *(f"{c}_{j}" for c in ("desired", "actual") for j in joints)]


def _recording_id(run) -> str:
    return f"{run.config.experiment}-{run.config.run.seed}"


def write_recording(run) -> Path:
    """Write a run's recording.rrd (atomically) from its metrics and detail epochs.

    Parameters
    ----------
    run
        A ``trainer.Run`` with its detail files written.

    Returns
    -------
    Path
        recording.rrd.
    """
    n, joints = run.spec.n_modules, run.targets.joints
    done = [e for e in detail_epochs(run.config.run.epochs, run.config.run.detail_every) if e < run.epochs_done]
    with OutputSet(run.dir) as out:
        rec = open_rrd(out.path(RunDir.RECORDING), training_blueprint(joints, done), application_id=APPLICATION_ID,
                       recording_id=_recording_id(run))
        _style_curves(rec, n)
        _send_curves(rec, np.arange(run.epochs_done, dtype=np.int64), run.metrics[: run.epochs_done], n)
        detail = _Detail(run)
        for epoch in done:
            detail.log(rec, epoch, pq.read_table(run.files.detail(epoch), columns=_detail_columns(n, joints)))
        close_rrd(rec)
    return run.files.recording


class LiveRecording:
    """The training recording streamed to a viewer while the run learns.

    The trainer calls ``epoch`` after every epoch and ``detail`` after every detail
    epoch, then ``close``. The curves are sent in batches (at most every
    ``interval`` seconds, and at the end), a detail epoch at once: the cost stays a few
    per cent of training (docs/training.md).

    Parameters
    ----------
    run
        The ``trainer.Run`` being trained.
    sink
        Where to stream (``Sink.spawn()`` or ``Sink.connect(url)``; a file works too).
    interval
        Seconds between batches of curves.
    """

    def __init__(self, run, sink: Sink, interval: float = 0.5):
        self.run, self.interval = run, interval
        epochs = detail_epochs(run.config.run.epochs, run.config.run.detail_every)
        self.rec = open_stream(sink, training_blueprint(run.targets.joints, epochs), application_id=APPLICATION_ID,
                               recording_id=f"{_recording_id(run)}-live")
        _style_curves(self.rec, run.spec.n_modules)
        self._detail = _Detail(run)
        self._sent = 0  # a resumed run's earlier epochs go with the first batch
        columns = _detail_columns(run.spec.n_modules, run.targets.joints)
        for epoch in (e for e in epochs if e < run.epochs_done):  # and its detail epochs done before
            self._detail.log(self.rec, epoch, pq.read_table(run.files.detail(epoch), columns=columns))
        self._last = time.perf_counter()

    def _flush_curves(self) -> None:
        done = self.run.epochs_done
        if done > self._sent:
            _send_curves(self.rec, np.arange(self._sent, done, dtype=np.int64), self.run.metrics[self._sent:done],
                         self.run.spec.n_modules)
            self._sent = done
        self._last = time.perf_counter()

    def epoch(self, epoch: int) -> None:
        """After epoch ``epoch`` (its metrics in ``run.metrics``): send a batch when due.

        Parameters
        ----------
        epoch
            The epoch just trained.
        """
        if time.perf_counter() - self._last >= self.interval:
            self._flush_curves()

    def detail(self, epoch: int, table: pa.Table) -> None:
        """After a detail epoch: its steps, at once.

        Parameters
        ----------
        epoch
            The detail epoch.
        table
            Its detail table (``trainer.detail_table``).
        """
        self._detail.log(self.rec, epoch, table)

    def close(self) -> None:
        """Send what is left and close the stream; a viewer that cannot be reached is reported, not raised.

        The run's own files do not depend on the live stream, so a closed or missing
        viewer costs only this one warning on stderr.
        """
        self._flush_curves()
        try:
            close_rrd(self.rec)  # a file sink (Sink.save): its copying thread is waited for, a failed write raised
        except RuntimeError as exc:  # the SDK's error when the viewer never answered
            print(f"warning: live recording not delivered ({exc})", file=sys.stderr)
