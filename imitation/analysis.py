"""The thesis' chapter-7 figures of a run directory, and its hypotheses as a table.

``dance analyze RUN_DIR`` reads only the run's files (``metrics.csv``, the detail
Parquet files ``epochs/epoch_NNNNN.parquet`` or ``eval/epoch_eval.parquet``,
``summary.json`` and ``eval.json``) and writes ``RUN_DIR/figures/``, in the thesis' order
(§7.1):

1. ``training.<fmt>``  the whole run against epoch (figure 7.1): one panel per module with
   its summed prediction error (dashed) and the error × λ (solid, the error while in
   charge); Σ|u_fb|; mean ± s.d. of the feedback ratio |u_fb|/|u|; transitions of the
   winning module; the summed absolute error Σ|x' − x|.  n + 4 panels.
2. ``epoch_<E>.<fmt>``  one epoch against step (figure 7.2): per module its prediction
   error, then its λ with the predictor's prior p; the feedback ratio; every λ superposed
   over the movements (context) as grey bands.  2n + 2 panels.
3. ``tracking_<E>.<fmt>``  desired vs reached angle of each joint in degrees (figure 7.3).
   One panel per joint.
4. ``tracking_lambda_<E>.<fmt>``  the same over a background in the pale colour of the
   winning module (figure 7.10).  One panel per joint.
5. ``attractors_<E>_module<K>.<fmt>``  hidden-node activity of module K's forward and
   inverse model, adjacent nodes against each other (1–2, 2–3, …), over the whole epoch and
   only where λ^K > 0.1, the first ``transient`` steps (default 10 = 0.5 s) left out
   (figures 7.11/7.12, after Ito & Tani).  2·(H_fwd − 1) + 2·(H_inv − 1) panels.

Every figure uses the same colour for a module (``imitation.recording.MODULE_COLORS``, also
used by the recordings and the video). Figures are built by functions that return
``matplotlib.figure.Figure`` objects (Agg canvas, no pyplot state) and saved by
``save_figures``; ``figures/figures.json`` lists what was written.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from dance.core.errors import InputError
from dance.core.files import OutputSet
from sim.joints import JOINT_NAMES, joint

from .recording import module_color
from .rundir import EvalReport, RunDir, Summary

__all__ = [
    "FORMATS",
    "LAMBDA_ON",
    "MOVEMENT_RGB",
    "TRANSIENT_STEPS",
    "AnalysisResult",
    "EpochDetail",
    "analyze",
    "attractor_figure",
    "context_grey",
    "epoch_figure",
    "hypothesis_table",
    "modes_table",
    "module_rgb",
    "overview_figures",
    "pale",
    "read_detail",
    "resolve_epoch",
    "run_figures",
    "save_figures",
    "tracking_figure",
    "training_figure",
]

#: Movement colours of the attractor plots (matplotlib's Dark2: apart from the module colours' hues).
MOVEMENT_RGB = ((0.106, 0.620, 0.467), (0.851, 0.373, 0.008), (0.459, 0.439, 0.702), (0.902, 0.671, 0.008),
                (0.651, 0.463, 0.114), (0.4, 0.4, 0.4))
#: Steps at the start of an epoch left out of the attractor plots (the networks' memories
#: start cleared, so the first steps are a transient; 10 steps = 0.5 s).
TRANSIENT_STEPS = 10
#: The attractor plots' filter: a module counts as contributing where its λ exceeds this.
LAMBDA_ON = 0.1
FORMATS = ("png", "pdf")
DPI = 110
STEP_LABEL = "control step t (20 per second)"
DESIRED_STYLE = dict(color="0.45", linestyle="--", linewidth=1.8, label="desired θ'")
ACTUAL_STYLE = dict(color="black", linestyle="-", linewidth=1.2, label="reached θ")


# ------------------------------------------------------------------------------ colours


def module_rgb(i: int) -> tuple[float, float, float]:
    """Module i's colour as matplotlib RGB (the project's one module palette).

    Parameters
    ----------
    i
        Module index.

    Returns
    -------
    tuple[float, float, float]
        Red, green, blue in [0, 1].
    """
    return tuple(c / 255.0 for c in module_color(i))  # type: ignore[return-value]


def pale(rgb: tuple[float, float, float], amount: float = 0.72) -> tuple[float, float, float]:
    """The colour mixed with white: the thesis' pale background.

    Parameters
    ----------
    rgb
        Red, green, blue in [0, 1].
    amount
        The share of white.

    Returns
    -------
    tuple[float, float, float]
        The pale colour.
    """
    return tuple(c + (1.0 - c) * amount for c in rgb)  # type: ignore[return-value]


def context_grey(k: int, n: int) -> str:
    """The shade of grey of movement (context) k of n, light to darker, behind the lines.

    Parameters
    ----------
    k
        Context index.
    n
        Number of contexts.

    Returns
    -------
    str
        A matplotlib grey level.
    """
    return str(round(0.95 - 0.15 * (k / max(n - 1, 1)), 3))


# --------------------------------------------------------------------------- the files


def resolve_epoch(run_dir: str | Path, epoch: str | int | None = "last") -> tuple[str, Path]:
    """The detail file of an epoch of a run.

    Parameters
    ----------
    run_dir
        A run directory.
    epoch
        A detail epoch's number, ``last`` (None) or ``eval`` (the action-generation
        epoch of ``dance run``).

    Returns
    -------
    tuple[str, Path]
        The epoch's name (its number or ``eval``) and its Parquet file.

    Raises
    ------
    InputError
        When ``run_dir`` is not a run directory, or the epoch has no detail file (the
        message lists those that have one).
    """
    run = RunDir(run_dir).require()
    files = run.detail_files()
    available = ", ".join(str(e) for e in files) or "none"
    evaluated = run.eval_detail
    text = "last" if epoch is None else str(epoch).strip().lower()
    if text == "eval":
        if not evaluated.exists():
            raise InputError(evaluated, "no action-generation epoch yet (run `dance run RUN_DIR` first)")
        stale = run.stale_evaluation()
        if stale:
            raise InputError(None, stale)
        return "eval", evaluated
    if text == "last":
        if not files:
            raise InputError(run.epochs_dir, "no detail epochs in this run directory")
        last = max(files)
        return str(last), files[last]
    if not text.isdigit():
        raise InputError("--epoch", f"must be an epoch number, 'last' or 'eval', got {epoch!r}")
    number = int(text)
    if number not in files:
        raise InputError(run.detail(number),
                         f"no detail file for epoch {number}; epochs with detail: {available}"
                         + (", eval" if evaluated.exists() else "")
                         + " (train with --detail-every N for more)")
    return str(number), files[number]


@dataclass(frozen=True)
class EpochDetail:
    """One epoch's per-step detail (``trainer.DETAIL_DOC``), parsed once for the figures."""

    name: str  # the epoch number, or "eval"
    table: pd.DataFrame
    n_modules: int
    joints: tuple[str, ...]
    labels: tuple[str, ...]  # movements in order of first appearance

    @property
    def steps(self) -> int:
        return len(self.table)

    @property
    def step(self) -> np.ndarray:
        return self.table["step"].to_numpy()

    def per_module(self, column: str) -> np.ndarray:
        """A per-module column of every module.

        Parameters
        ----------
        column
            The part after ``m<i>_``, e.g. ``lambda``, ``p``, ``pred_err``.

        Returns
        -------
        numpy.ndarray
            (T, n) floats.
        """
        return np.stack([self.table[f"m{i}_{column}"].to_numpy(dtype=float) for i in range(self.n_modules)], axis=1)

    @property
    def lam(self) -> np.ndarray:
        return self.per_module("lambda")

    @property
    def winner(self) -> np.ndarray:
        return self.table["winner"].to_numpy()

    @property
    def context(self) -> np.ndarray:
        return self.table["context"].to_numpy()

    def angles(self, kind: str) -> np.ndarray:
        """The desired or the reached angles.

        Parameters
        ----------
        kind
            ``desired`` or ``actual``.

        Returns
        -------
        numpy.ndarray
            (T, J) radians, joints in ``self.joints`` order.
        """
        return np.stack([self.table[f"{kind}_{j}"].to_numpy(dtype=float) for j in self.joints], axis=1)

    def hidden(self, module: int, net: str) -> np.ndarray:
        """The hidden activations of one of a module's networks.

        Parameters
        ----------
        module
            The module.
        net
            ``fwd``, ``inv`` or ``rp``.

        Returns
        -------
        numpy.ndarray
            (T, H), hidden nodes in order; (T, 0) when the network has none.
        """
        cols = [c for c in self.table.columns if c.startswith(f"m{module}_{net}_h")]
        cols.sort(key=lambda c: int(c.rsplit("_h", 1)[1]))
        if not cols:
            return np.zeros((self.steps, 0))
        return np.stack([self.table[c].to_numpy(dtype=float) for c in cols], axis=1)

    def segments(self) -> list[tuple[int, int, int]]:
        """Contiguous movements as (start step, end step exclusive, context index)."""
        return _runs(self.context)


def _runs(values: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of equal values: (start, end exclusive, value)."""
    values = np.asarray(values)
    if values.size == 0:
        return []
    cuts = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [values.size]])
    return [(int(s), int(e), int(values[s])) for s, e in zip(starts, ends)]


def read_detail(path: str | Path, name: str) -> EpochDetail:
    """Read a detail Parquet file of ``dance train`` or ``dance run``.

    Parameters
    ----------
    path
        The Parquet file (``resolve_epoch``).
    name
        The epoch's name, kept in the result (its number or ``eval``).

    Returns
    -------
    EpochDetail
        The parsed table.

    Raises
    ------
    InputError
        When the file is unreadable, has no rows or lacks the detail columns.
    """
    path = Path(path)
    try:
        table = pq.read_table(path).to_pandas()
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read the detail file ({exc})") from None
    columns = set(table.columns)
    missing = [c for c in ("step", "context", "context_label", "winner", "fb_ratio", "m0_lambda", "m0_p", "m0_pred_err")
               if c not in columns]
    if missing or len(table) == 0:
        raise InputError(path, "not a detail file of `dance train`/`dance run` "
                               + (f"(missing {', '.join(missing)})" if missing else "(no rows)"))
    n = 0
    while f"m{n}_lambda" in columns:
        n += 1
    joints = tuple(c.removeprefix("desired_") for c in table.columns if c.startswith("desired_"))
    labels: dict[int, str] = {}
    for index, label in zip(table["context"].to_numpy(), table["context_label"].astype(str)):
        labels.setdefault(int(index), label)
    ordered = tuple(labels.get(k, f"context {k}") for k in range(max(labels) + 1))
    return EpochDetail(name, table, n, joints, ordered)


def _boundary_tolerance(run: RunDir) -> int:
    try:
        return int(run.config_table().get("hypotheses", {}).get("boundary_tolerance", 2))
    except (AttributeError, TypeError, ValueError):
        return 2


# ----------------------------------------------------------------------------- figures


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _n_modules(metrics) -> int:
    n = 0
    while f"pred_err_{n}" in metrics.columns:
        n += 1
    return n


def training_figure(metrics, title: str = ""):
    """Figure 7.1: the whole run against epoch, n + 4 panels.

    Parameters
    ----------
    metrics
        metrics.csv (``RunDir.read_metrics``).
    title
        The experiment's name, in the title.

    Returns
    -------
    Figure
        One panel per module, then Σ|u_fb|, the feedback ratio, transitions, Σ|x' − x|.

    Raises
    ------
    InputError
        When there are no per-module columns or no epochs.
    """
    n = _n_modules(metrics)
    if n == 0 or len(metrics) == 0:
        raise InputError(RunDir.METRICS, "no per-module prediction errors (pred_err_<i> columns) or no epochs")
    epoch = metrics["epoch"].to_numpy()
    fig = _figure(10.0, 1.75 * (n + 4) + 0.6)
    axes = fig.subplots(n + 4, 1, sharex=True)
    lw = 1.0 if len(epoch) < 500 else 0.7
    for i in range(n):
        ax, color = axes[i], module_rgb(i)
        ax.plot(epoch, metrics[f"pred_err_{i}"], color=color, linestyle="--", linewidth=lw, label="summed error")
        ax.plot(epoch, metrics[f"pred_err_lambda_{i}"], color=color, linestyle="-", linewidth=lw + 0.3,
                label="summed error × λ (while in charge)")
        ax.set_title(f"module {i}: forward-model prediction error per epoch", loc="left", fontsize=10)
        ax.set_ylabel(r"$\Sigma_t\,|x - \hat{x}|$")
        ax.legend(loc="upper right", fontsize=8, frameon=False)
    grey = "0.25"
    ax = axes[n]
    ax.plot(epoch, metrics["u_fb_sum"], color=grey, linewidth=lw)
    ax.set_title("total feedback-error command (0 = the modules need no correction)", loc="left", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.set_ylabel(r"$\Sigma_t\,|u_{fb}|$ (rad/s)")
    ax = axes[n + 1]
    mean, std = metrics["fb_ratio_mean"].to_numpy(), metrics["fb_ratio_std"].to_numpy()
    ax.fill_between(epoch, np.maximum(mean - std, 0.0), mean + std, color="0.8", linewidth=0, label="± s.d. over the epoch's steps")
    ax.plot(epoch, mean, color=grey, linewidth=lw, label="mean")
    ax.set_title("share of the command that is feedback, |u_fb| / |u| (ideally → 0)", loc="left", fontsize=10)
    ax.set_ylabel("ratio")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right", fontsize=8, frameon=False)
    ax = axes[n + 2]
    ax.plot(epoch, metrics["transitions"], color=grey, linewidth=lw, drawstyle="steps-mid")
    ax.set_title("transitions of the winning module (argmax λ), counting the first", loc="left", fontsize=10)
    ax.set_ylabel("transitions")
    ax.set_ylim(0, float(metrics["transitions"].max()) + 1)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax = axes[n + 3]
    ax.plot(epoch, metrics["abs_error_sum"], color=grey, linewidth=lw)
    last_deg = float(metrics["tracking_mae_deg"].iloc[-1]) if "tracking_mae_deg" in metrics else float("nan")
    ax.set_title(f"summed absolute tracking error (last epoch: {last_deg:.2f}° mean per joint and step)",
                 loc="left", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.set_ylabel("$\\Sigma_t \\Sigma_j\\,|x' - x|$\n(joint ranges → [0, 1])")
    ax.set_xlabel("epoch")
    ax.set_xlim(epoch[0], max(epoch[-1], epoch[0] + 1))
    for ax in axes:
        ax.grid(True, color="0.92", linewidth=0.6)
    fig.suptitle(f"{title}: the training run ({len(epoch)} epochs)".strip(": "), fontsize=12)
    return fig


def _shade_context(ax, detail: EpochDetail, labels: bool = False) -> None:
    """Movements as grey bands (with their names on top if ``labels``)."""
    n = len(detail.labels)
    for start, end, k in detail.segments():
        ax.axvspan(start - 0.5, end - 0.5, color=context_grey(k, n), linewidth=0, zorder=0)
        if labels:
            ax.text((start + end - 1) / 2, 1.02, detail.labels[k], transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=8, color="0.3", clip_on=False)


def _boundaries(ax, detail: EpochDetail, lines: bool = True) -> None:
    """A dotted line where each movement starts (after the first), and every movement's name."""
    for n, (start, _, k) in enumerate(detail.segments()):
        if lines and n:
            ax.axvline(start - 0.5, color="0.55", linestyle=":", linewidth=0.9, zorder=1)
        ax.text(start, 0.97, detail.labels[k], transform=ax.get_xaxis_transform(), ha="left", va="top",
                fontsize=7.5, color="0.35", zorder=5)


def _epoch_title(detail: EpochDetail) -> str:
    return "action generation (learning off)" if detail.name == "eval" else f"epoch {detail.name} (learning on)"


def epoch_figure(detail: EpochDetail, title: str = ""):
    """Figure 7.2: one epoch against step, 2n + 2 panels.

    Parameters
    ----------
    detail
        The epoch (``read_detail``).
    title
        The experiment's name, in the title.

    Returns
    -------
    Figure
        Per module its prediction error and its λ with p; the feedback ratio; every λ
        over the movements.
    """
    n = detail.n_modules
    fig = _figure(10.0, 1.45 * (2 * n + 2) + 0.8)
    axes = fig.subplots(2 * n + 2, 1, sharex=True)
    t = detail.step
    err, lam, p = detail.per_module("pred_err"), detail.lam, detail.per_module("p")
    top = float(np.nanmax(err)) * 1.08 if np.isfinite(err).any() and np.nanmax(err) > 0 else 1.0
    for i in range(n):
        color = module_rgb(i)
        ax = axes[2 * i]
        ax.plot(t, err[:, i], color=color, linewidth=1.3)
        ax.set_ylim(0, top)
        ax.set_ylabel(r"$|x - \hat{x}|$")
        ax.set_title(f"module {i}: prediction error of its forward model", loc="left", fontsize=10)
        ax = axes[2 * i + 1]
        ax.plot(t, lam[:, i], color=color, linewidth=2.6, alpha=0.55, label="λ responsibility")
        ax.plot(t, p[:, i], color=color, linewidth=1.2, linestyle=(0, (4, 2)), label="p (predictor's prior)")
        ax.set_ylim(-0.03, 1.05)
        ax.set_ylabel("λ, p")
        ax.set_title(f"module {i}: responsibility λ and the predictor's prior p", loc="left", fontsize=10)
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
    ax = axes[2 * n]
    ratio = detail.table["fb_ratio"].to_numpy(dtype=float)
    ax.plot(t, ratio, color="0.25", linewidth=1.2)
    finite = ratio[np.isfinite(ratio)]
    ceiling = max(1.0, float(np.percentile(finite, 99)) * 1.1) if finite.size else 1.0
    ax.set_ylim(0, ceiling)
    ax.set_ylabel(r"$|u_{fb}|\,/\,|u|$")
    ax.set_title("share of the command that is feedback (ideally ≈ 0 after training)", loc="left", fontsize=10)
    ax = axes[2 * n + 1]
    _shade_context(ax, detail, labels=True)
    for i in range(n):
        ax.plot(t, lam[:, i], color=module_rgb(i), linewidth=1.5, label=f"module {i}")
    ax.set_ylim(-0.03, 1.05)
    ax.set_ylabel("λ")
    ax.set_title("all responsibilities λ over the movements (grey bands = context)", loc="left", fontsize=10, pad=14)
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)
    ax.set_xlabel(STEP_LABEL)
    ax.set_xlim(t[0] - 0.5, t[-1] + 0.5)
    for ax in axes[: 2 * n + 1]:
        _boundaries(ax, detail)
    for ax in axes:
        ax.grid(True, axis="y", color="0.92", linewidth=0.6)
    fig.suptitle(f"{title}: {_epoch_title(detail)}, modules and responsibilities".strip(": "), fontsize=12)
    return fig


def _meaning(name: str) -> str:
    """'+ = <what a positive angle means>' of a robot joint (``sim.joints``), if known."""
    if name not in JOINT_NAMES:
        return ""
    spec = joint(name)
    return f"{spec.side} {name[2:].split('_')[0]}, + = {spec.meaning}"


def _grid(fig, count: int, columns: int, **kw):
    """``count`` axes in a grid of ``columns`` (the unused cells removed)."""
    rows = -(-count // columns)
    axes = np.atleast_1d(fig.subplots(rows, columns, squeeze=False, **kw)).ravel()
    for ax in axes[count:]:
        fig.delaxes(ax)
    return list(axes[:count])


def tracking_figure(detail: EpochDetail, title: str = "", winner_background: bool = False):
    """Figure 7.3, or 7.10 with ``winner_background``: desired vs reached angle per joint.

    Parameters
    ----------
    detail
        The epoch (``read_detail``).
    title
        The experiment's name, in the title.
    winner_background
        Shade the background in the pale colour of the winning module (figure 7.10)
        instead of marking the movement boundaries.

    Returns
    -------
    Figure
        One panel per joint, in degrees.

    Raises
    ------
    InputError
        When the detail file has no joints.
    """
    joints = detail.joints
    if not joints:
        raise InputError(None, f"epoch {detail.name}: the detail file has no desired_<joint> columns")
    columns = 1 if len(joints) == 1 else 2
    rows = -(-len(joints) // columns)
    fig = _figure(11.0, 2.5 * rows + 1.0)
    axes = _grid(fig, len(joints), columns, sharex=True)
    t = detail.step
    desired, actual = np.degrees(detail.angles("desired")), np.degrees(detail.angles("actual"))
    for k, (ax, name) in enumerate(zip(axes, joints)):
        if winner_background:
            for start, end, w in _runs(detail.winner):
                ax.axvspan(start - 0.5, end - 0.5, color=pale(module_rgb(w)), linewidth=0, zorder=0)
        _boundaries(ax, detail, lines=not winner_background)
        ax.plot(t, desired[:, k], zorder=3, **DESIRED_STYLE)
        ax.plot(t, actual[:, k], zorder=4, **ACTUAL_STYLE)
        mae = float(np.abs(desired[:, k] - actual[:, k]).mean())
        ax.set_title(f"{name}  (mean |error| {mae:.2f}°)\n{_meaning(name)}", loc="left", fontsize=9.5)
        ax.set_ylabel("angle (degrees)")
        ax.set_xlim(t[0] - 0.5, t[-1] + 0.5)
        ax.grid(True, color="0.9", linewidth=0.5, zorder=1)
    for ax in axes[-columns:]:
        ax.set_xlabel(STEP_LABEL)
        ax.xaxis.set_tick_params(labelbottom=True)
    handles, names = axes[0].get_legend_handles_labels()
    if winner_background:
        used = sorted(set(int(w) for w in detail.winner))
        handles += [Patch(color=pale(module_rgb(i)), label=f"module {i} in charge") for i in used]
        names += [f"module {i} in charge (winning λ)" for i in used]
        what = "desired vs reached angles, background = the winning module"
    else:
        what = "desired vs reached angles (dotted: movement boundaries, named)"
    fig.legend(handles, names, loc="outside lower center", ncols=min(len(names), 4), fontsize=9, frameon=False)
    fig.suptitle(f"{title}: {_epoch_title(detail)}, {what}".strip(": "), fontsize=12)
    return fig


_UNIT_TICKS = (0.0, 0.5, 1.0)  #: the ticks of an attractor panel (hidden activations lie in [0, 1])


def attractor_figure(detail: EpochDetail, module: int, title: str = "", transient: int = TRANSIENT_STEPS,
                     threshold: float = LAMBDA_ON):
    """Figures 7.11/7.12: a module's hidden nodes k against k + 1.

    Parameters
    ----------
    detail
        The epoch (``read_detail``).
    module
        The module.
    title
        The experiment's name, in the title.
    transient
        Steps at the start left out.
    threshold
        The filtered panels keep the steps where the module's λ exceeds this.

    Returns
    -------
    Figure or None
        2·(H_fwd − 1) + 2·(H_inv − 1) panels (forward and inverse model, whole epoch and
        filtered); None when neither network has two hidden nodes.
    """
    nets = [(label, detail.hidden(module, short)) for label, short in (("forward model", "fwd"), ("inverse model", "inv"))]
    nets = [(label, h) for label, h in nets if h.shape[1] >= 2]
    if not nets:
        return None
    skip = min(max(int(transient), 0), detail.steps - 1)
    lam = detail.lam[:, module]
    keep = np.arange(detail.steps) >= skip
    active = keep & (lam > threshold)
    columns = max(h.shape[1] - 1 for _, h in nets)
    rows = 2 * len(nets)
    size = 2.35 if columns > 3 else 2.9
    fig = _figure(max(size * columns, 6.0) + 0.4, size * rows + 1.0)
    grid = fig.subplots(rows, columns, squeeze=False)
    step_rgb = np.array([MOVEMENT_RGB[c % len(MOVEMENT_RGB)] for c in detail.context])
    for r, (label, h) in enumerate(nets):
        for f, (mask, which) in enumerate(((keep, "whole epoch"), (active, f"only where λ > {threshold:g}"))):
            row = 2 * r + f
            for k in range(columns):
                ax = grid[row, k]
                if k >= h.shape[1] - 1:
                    fig.delaxes(ax)
                    continue
                x, y = h[:, k].copy(), h[:, k + 1].copy()
                x[~mask], y[~mask] = np.nan, np.nan  # gaps where filtered out: no false segments
                ax.scatter(h[mask, k], h[mask, k + 1], s=4, color=step_rgb[mask], zorder=3, linewidths=0)
                _movement_loops(ax, detail, x, y)
                if not mask.any():
                    ax.text(0.5, 0.5, "no steps", transform=ax.transAxes, ha="center", va="center", color="0.4")
                ax.set_xlim(-0.02, 1.02)
                ax.set_ylim(-0.02, 1.02)
                ax.set_aspect("equal")
                ax.set_xticks(_UNIT_TICKS)  # three ticks, not six: a third of the figure's drawing time
                ax.set_yticks(_UNIT_TICKS)
                ax.tick_params(labelsize=7)
                ax.set_xlabel(f"hidden node {k + 1}", fontsize=8)
                ax.set_ylabel(f"hidden node {k + 2}", fontsize=8)
                ax.grid(True, color="0.93", linewidth=0.5)
                if k == 0:
                    ax.set_title(f"{label}, {which} ({int(mask.sum())} steps)", loc="left", fontsize=9)
    handles = [Patch(color=MOVEMENT_RGB[k % len(MOVEMENT_RGB)], label=name) for k, name in enumerate(detail.labels)]
    fig.legend(handles, [h.get_label() for h in handles], loc="outside lower center", ncols=min(len(handles), 6),
               fontsize=8, frameon=False, title="movement (arrows: direction of time)", title_fontsize=8)
    fig.suptitle(f"{title}: {_epoch_title(detail)}, module {module} hidden-layer attractors "
                 f"(first {skip} steps left out as transient)".strip(": "), fontsize=11)
    return fig


def _movement_loops(ax, detail: EpochDetail, x: np.ndarray, y: np.ndarray) -> None:
    """Each movement's path in its colour, named at its start, with arrows along it (time's direction)."""
    for start, end, k in detail.segments():
        rgb = MOVEMENT_RGB[k % len(MOVEMENT_RGB)]
        xs, ys = x[start:end], y[start:end]
        ax.plot(xs, ys, color=rgb, linewidth=0.8, alpha=0.85)
        ok = np.flatnonzero(np.isfinite(xs[:-1]) & np.isfinite(xs[1:]))
        if not len(ok):
            continue
        ax.text(xs[ok[0]], ys[ok[0]], detail.labels[k], fontsize=6.5, color=rgb, ha="right", va="bottom", zorder=5)
        for i in ok[np.linspace(0, len(ok) - 1, min(3, len(ok))).round().astype(int)]:
            ax.annotate("", xy=(xs[i + 1], ys[i + 1]), xytext=(xs[i], ys[i]), zorder=4,
                        arrowprops={"arrowstyle": "-|>", "color": rgb, "linewidth": 0.8, "mutation_scale": 8})


def run_figures(run_dir: str | Path, epoch: str | int | None = "last", transient: int = TRANSIENT_STEPS) -> dict:
    """All figures of a run, in the thesis' order (not saved).

    Parameters
    ----------
    run_dir
        A run directory.
    epoch
        The epoch of the per-epoch figures (``resolve_epoch``).
    transient
        Steps left out of the attractor plots.

    Returns
    -------
    dict[str, Figure]
        File stem → figure.

    Raises
    ------
    InputError
        When the run, its metrics or the epoch's detail file cannot be read.
    """
    run = RunDir(run_dir)
    name, path = resolve_epoch(run.path, epoch)
    detail = read_detail(path, name)
    title = run.experiment_name()
    figures = {"training": training_figure(run.read_metrics(), title)}
    figures[f"epoch_{name}"] = epoch_figure(detail, title)
    figures[f"tracking_{name}"] = tracking_figure(detail, title)
    figures[f"tracking_lambda_{name}"] = tracking_figure(detail, title, winner_background=True)
    for i in range(detail.n_modules):
        fig = attractor_figure(detail, i, title, transient)
        if fig is not None:
            figures[f"attractors_{name}_module{i}"] = fig
    return figures


def save_figures(figures: dict, out_dir: str | Path, fmt: str = "png", report: dict | None = None) -> list[Path]:
    """Save figures together (atomically), with figures.json written last.

    Parameters
    ----------
    figures
        File stem → figure.
    out_dir
        The folder (``RunDir.figures_dir``).
    fmt
        ``png`` or ``pdf``.
    report
        What else figures.json says (it adds the format and each file's panel count).

    Returns
    -------
    list[Path]
        The image files, in the order of ``figures``.

    Raises
    ------
    InputError
        For another format, or a folder that cannot be written.
    """
    if fmt not in FORMATS:
        raise InputError("--format", f"must be one of {', '.join(FORMATS)}, got {fmt!r}")
    out_dir = Path(out_dir)
    written = []
    index = []
    with OutputSet(out_dir) as out:
        for stem, fig in figures.items():
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=DPI, metadata={"Software": "dance analyze"} if fmt == "png" else None)
            out.write_bytes(f"{stem}.{fmt}", buf.getvalue())
            written.append(out_dir / f"{stem}.{fmt}")
            index.append({"file": f"{stem}.{fmt}", "panels": len(fig.axes)})
        out.write_json(RunDir.FIGURES_INDEX, {**(report or {}), "format": fmt, "figures": index})
    return written


# -------------------------------------------------------------------------- hypotheses


_HYPOTHESES = (
    ("H1", "each module owns movements", "NMI(winner, context)"),
    ("H2", "switches follow the context", "boundary F1"),
    ("H3", "p reflects the context", "NMI(argmax p, context); spread of p"),
)
#: the first number of H3: NMI(argmax p, c), or corr(p, λ) in the files of runs that tested that
_H3_KEYS = ("nmi_prior_context", "rp_lambda_corr")


def _h3_keys(record: dict) -> tuple[str, str]:
    first = next((k for k in _H3_KEYS if k in record), _H3_KEYS[0])
    return first, "rp_context_spread"


def _cell(entry: dict | None) -> str:
    """'value  holds?' of one hypothesis entry of summary.json/eval.json."""
    if not entry:
        return "-"
    value = entry.get("value")
    if isinstance(value, dict):
        shown = "; ".join(_num(value.get(k)) for k in _h3_keys(value))
    else:
        shown = _num(value)
    return f"{shown}  {'yes' if entry.get('holds') else 'no'}"


def _num(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{float(v):.3f}"


def _threshold(entry: dict | None) -> str:
    if not entry:
        return "-"
    th = entry.get("threshold")
    if isinstance(th, dict):
        return "; ".join(f">= {float(th[k]):.2f}" for k in _h3_keys(th) if k in th)
    return f">= {float(th):.2f}" if th is not None else "-"


def hypothesis_table(summary: Summary | None, evaluation: EvalReport | None = None, tolerance: int = 2) -> list[str]:
    """The three hypotheses as a small text table: value, threshold and holds per source.

    Parameters
    ----------
    summary
        The training's summary.json (None: the run has not finished).
    evaluation
        ``dance run``'s eval.json, if any.
    tolerance
        H2's boundary tolerance in steps (shown in the measure's name).

    Returns
    -------
    list[str]
        The table's lines (header, rule, one row per hypothesis, purity).
    """
    sources: list[tuple[str, Summary | EvalReport]] = []
    if summary:
        if summary.complete:
            label = f"training (epoch {summary.epochs - 1})"
        else:  # a stopped run: its hypotheses are of its last detail epoch
            at = ("a learning-off epoch of the whole sequence" if summary.hypotheses_epoch is None
                  else f"epoch {summary.hypotheses_epoch}")  # None: the sequential curriculum's
            label = f"training ({at}, stopped at {summary.epochs} of {summary.epochs_planned})"
        sources.append((label, summary))
    if evaluation:
        order = " [movements reordered]" if evaluation.shuffled else ""
        sources.append((f"action generation{order}", evaluation))
    if not sources:
        return ["hypotheses: no summary.json yet (the run has not finished) and no eval.json"]
    reference = sources[0][1].hypotheses
    rows = [["hypothesis", "measure", "threshold", *(name for name, _ in sources)]]
    for key, meaning, measure in _HYPOTHESES:
        if key == "H2":
            measure = f"{measure} (±{tolerance} steps)"
        rows.append([f"{key} {meaning}", measure, _threshold(reference.get(key)),
                     *(_cell(s.hypotheses.get(key)) for _, s in sources)])
    rows.append(["   (H1 also)", "purity", "", *(_num(s.purity) for _, s in sources)])
    rows.append(["   (no test of H3)", "corr(p, λ)", "", *(_num(s.rp_lambda_corr) for _, s in sources)])
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return lines


_MODE_MEANINGS = {
    "feedback": "as trained (u = u_fb + Σλu)",
    "feedforward": "K = 0: inverse models alone",
    "no_context": "no label: recognised priors",
    "no_context_feedforward": "no label, K = 0",
    "posture_baseline": "no label: nearest posture",
    "shuffled": "movements reordered",
    "shuffled_feedforward": "reordered, K = 0",
    "feedback_tuned": "as trained, K tuned",
    "feedback_only_tuned": "feedback alone, K tuned",
}


def modes_table(summary: Summary | None, evaluation: EvalReport | None = None) -> list[str]:
    """Who carries the skill: the action-generation modes as a small text table.

    From eval.json's ``modes`` (``dance run``) when present, else the modes summary.json
    records at the end of training.

    Parameters
    ----------
    summary
        The training's summary.json (None: the run has not finished).
    evaluation
        ``dance run``'s eval.json, if any.

    Returns
    -------
    list[str]
        The table's lines; none when neither file has modes.
    """
    rows = [["mode", "what", "K 1/s", "tracking °", "max °", "feedback share", "NMI", "boundary F1", "transitions"]]
    if evaluation is not None and evaluation.modes:
        source = f"action generation after {evaluation.trained_epochs} epochs (eval.json)"
        ratio = evaluation.tuned_feedback_ratio
        order = list(_MODE_MEANINGS)  # eval.json's keys are sorted: the modes in their own order
        for name, m in sorted(evaluation.modes.items(), key=lambda item: (order + [item[0]]).index(item[0])):
            rows.append([name, _MODE_MEANINGS.get(name, ""), _gain(m.feedback_gain), f"{m.tracking_mae_deg:.2f}",
                         f"{m.tracking_max_deg:.2f}", f"{m.feedback_share:.3f}", _num(m.nmi_winner_context),
                         _num(m.boundary_f1), str(m.transitions)])
    elif summary is not None and summary.tracking_feedforward_deg is not None:
        source = "after training (summary.json; `dance run` gives every mode)"
        ratio = summary.tuned_feedback_ratio
        rows.append(["feedback", _MODE_MEANINGS["feedback"], "", "", "", _num(summary.feedback_share), "", "", ""])
        rows.append(["feedforward", _MODE_MEANINGS["feedforward"], "", f"{summary.tracking_feedforward_deg:.2f}", "",
                     "0.000", "", "", ""])
        rows.append(["no_context", _MODE_MEANINGS["no_context"], "", "", "", "", _num(summary.nmi_no_context),
                     _num(summary.boundary_f1_no_context), ""])
        if summary.tracking_no_context_feedforward_deg is not None:
            rows.append(["no_context_feedforward", _MODE_MEANINGS["no_context_feedforward"], "",
                         f"{summary.tracking_no_context_feedforward_deg:.2f}", "", "0.000", "", "", ""])
        if summary.nmi_posture_baseline is not None:
            rows.append(["posture_baseline", _MODE_MEANINGS["posture_baseline"], "", "", "", "",
                         _num(summary.nmi_posture_baseline), _num(summary.boundary_f1_posture_baseline), ""])
        if summary.tracking_feedback_tuned_deg is not None:
            rows.append(["feedback_tuned", _MODE_MEANINGS["feedback_tuned"], _gain(summary.feedback_gain_tuned),
                         f"{summary.tracking_feedback_tuned_deg:.2f}", "", "", "", "", ""])
            rows.append(["feedback_only_tuned", _MODE_MEANINGS["feedback_only_tuned"], "",
                         f"{summary.tracking_feedback_only_tuned_deg:.2f}", "", "1.000", "", "", ""])
    else:
        return []
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if ratio is not None:
        lines.append(f"each with its best K: tracking of the imitator / the feedback controller alone = {ratio:.3f}")
    return [f"modes, learning off: {source}", *lines]


def ownership_table(summary: Summary | None) -> list[str]:
    """Which module owns which movement under the ownership prior, and the forgetting.

    Parameters
    ----------
    summary
        The training's summary.json (None: the run has not finished).

    Returns
    -------
    list[str]
        Per movement each module's mean λ over that movement's learning steps; then the
        mean forgetting of a sequential run; none when the prior was off.
    """
    if summary is None or summary.ownership is None:
        return []
    owned = summary.ownership
    n = len(next(iter(owned.values())))
    rows = [["movement", *(f"module {i}" for i in range(n)), "owner"]]
    for label, row in owned.items():
        rows.append([label, *(f"{v:.3f}" for v in row), str(max(range(n), key=row.__getitem__)) if any(row) else "–"])
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if summary.forgetting_feedback_deg is not None:
        lines.append(f"forgetting (sequential): {summary.forgetting_feedback_deg:.2f}° with the feedback, "
                     f"{summary.forgetting_feedforward_deg:.2f}° without")
    return ["ownership prior: each module's mean λ over the learning steps of each movement", *lines]


def _gain(k: float | None) -> str:
    return "" if k is None else f"{k:g}"


def overview_figures(run_dir: str | Path) -> list[Path]:
    """The PNG figures worth a link in a report: training, the epoch and the tracking.

    Parameters
    ----------
    run_dir
        A run directory after ``analyze``.

    Returns
    -------
    list[Path]
        At most four files, sorted by name; none when the run has no figures.
    """
    figures_dir = RunDir(run_dir).figures_dir
    found = sorted(figures_dir.glob("*.png")) if figures_dir.is_dir() else []
    return [f for f in found if f.stem == "training" or f.stem.startswith(("epoch_", "tracking_"))][:4]


# --------------------------------------------------------------------------------- API


@dataclass
class AnalysisResult:
    """What ``analyze`` wrote and the hypothesis table it prints."""

    dir: Path
    files: list[Path]
    panels: dict[str, int]
    table: list[str] = field(default_factory=list)

    def summary_lines(self) -> list[str]:
        """What `dance analyze` prints: the hypothesis table and the figures written."""
        return [*self.table, "",
                f"wrote {len(self.files)} figures to {self.dir}/: "
                + ", ".join(f"{p.name} ({self.panels[p.stem]} panels)" for p in self.files)]


def analyze(run_dir: str | Path, epoch: str | int | None = "last", fmt: str = "png",
            transient: int = TRANSIENT_STEPS) -> AnalysisResult:
    """`dance analyze`: write a run's figures and its hypothesis table.

    Parameters
    ----------
    run_dir
        A run directory.
    epoch
        The epoch of the per-epoch figures: a detail epoch's number, ``last`` or ``eval``.
    fmt
        ``png`` or ``pdf``.
    transient
        Steps at the start of the epoch left out of the attractor plots.

    Returns
    -------
    AnalysisResult
        The figures written to ``RUN_DIR/figures/`` and the hypothesis table.

    Raises
    ------
    InputError
        For a bad option, a folder that is not a run directory, a missing epoch, or an
        unreadable file of the run.
    """
    run = RunDir(run_dir)
    if fmt not in FORMATS:
        raise InputError("--format", f"must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if transient < 0:
        raise InputError("--transient", f"must be >= 0 steps, got {transient}")
    figures = run_figures(run.path, epoch, transient)
    name, path = resolve_epoch(run.path, epoch)
    report = {"run": str(run.path), "epoch": name, "detail_file": str(path.relative_to(run.path)),
              "transient_steps": transient, "lambda_threshold": LAMBDA_ON, "run_epochs_done": run.epochs_done()}
    files = save_figures(figures, run.figures_dir, fmt, report)
    panels = {stem: len(fig.axes) for stem, fig in figures.items()}
    summary = run.read_summary() if run.summary.exists() else None
    stale = run.stale_evaluation()
    evaluation = run.read_evaluation() if run.eval_json.exists() and not stale else None
    table = hypothesis_table(summary, evaluation, _boundary_tolerance(run))
    modes = modes_table(summary, evaluation)
    if modes:
        table += ["", *modes]
    owners = ownership_table(summary)
    if owners:
        table += ["", *owners]
    return AnalysisResult(run.figures_dir, files, panels, [*table, *([stale] if stale else [])])
