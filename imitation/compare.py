"""Tables of variants × seeds: ``dance compare EXPERIMENT --variants A,B --seeds N``.

Every row of the table is a *variant item*: a variant name (``imitation.architecture``'s
``VARIANTS``), optionally followed by settings that hold for that row only, joined with
``+``: ``anneal+modules=6``, ``thesis+architecture.learning_rate=0.01``,
``anneal+context=constant`` (a bare key is looked up in the config's tables, so
``modules`` is ``architecture.modules``; a piece without ``=`` continues the value before
it, as in ``anneal+rp_input=context+state+rp_net=6-2-1``). ``--set`` applies to every row.

For each item and seed 0 … N−1 a real training runs as a Ray task (``imitation.engine``:
``--jobs`` at once on a local instance, or on a cluster with ``--address``) into
``DIR/runs/<item>-s<seed>/``; its output goes to ``DIR/logs/<item>-s<seed>.log``. Then

``DIR/compare.csv``  one row per run: item, variant, seed, settings, and every number of
                     its ``summary.json`` (lists and tables flattened: ``prediction_error_<i>``,
                     ``H1_holds`` …, ``context_assignment`` as ``label:module`` pairs);
``DIR/report.md``    per item the median and interquartile range of every metric over the
                     seeds, which hypotheses hold (in the majority of the seeds), the learnt
                     context → module assignment of every seed, and links to the runs and
                     their figures (``dance analyze`` per run, unless ``--no-figures``).

Baselines (``baselines=True``, ``dance compare --baselines``): the rows a reviewer asks
for, beside the variants. Two controllers without learning, computed once (they do not
depend on a seed): ``feedback-only (K tuned)``, the architecture's feedback controller
alone (the same one-step lag, u_t = K(θ'_{t−1} − θ_t)) with the K of ``metrics.FEEDBACK_GAINS``
that tracks best, and ``P controller (zero lag, ±M)``, u_t = clip((θ'_t − θ_t)/Δt, ±M), the
command that would reach the target in one step, limited to the inverse models' range M.
Two trained items, added to the variants where they are not among them: ``thesis`` and
one module with the n modules' hidden units (``one_module_item``: every network's hidden
layer n times as large), so that n modules are compared with the same capacity in one.

Both are written atomically (temporary file + rename), the CSV first. A rerun with the
same arguments skips finished runs (``summary.json`` present), resumes killed ones from
their checkpoint and refuses a run directory that was made with other settings. The runs
die with the comparison: Ray stops a job's workers when its driver ends.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dance.core.errors import InputError
from dance.core.files import atomic_write_text, safe_name

from .analysis import analyze, overview_figures
from .architecture import VARIANT_SCHEMES
from .config import ExperimentConfig, load_config, resolve
from .curriculum import run_config
from .engine import RaySession, check_same_settings, make_task, run_state, run_tasks
from .metrics import FEEDBACK_GAINS, p_controller_angles, tuned_feedback
from .networks import parse_shape
from .plan import RunSpec, parse_items, plan  # re-exported: the table, checked before any work
from .rundir import RunDir, flatten_summary
from .targets import Targets, load_targets
from .trainer import new_imitator

__all__ = ["FEEDBACK_GAINS", "METRICS", "CompareResult", "RunSpec", "compare", "controller_baselines",
           "one_module_item", "parse_items", "plan", "report_markdown"]

#: The comparison folder's files: one run directory per cell under RUNS, each training's
#: output under LOGS, the table and the report.
RUNS, LOGS, TABLE, REPORT = "runs", "logs", "compare.csv", "report.md"

#: summary.json numbers summarised per item in report.md (name, what it is)
METRICS: tuple[tuple[str, str], ...] = (
    ("nmi_winner_context", "H1: NMI of winner and movement"),
    ("purity", "H1: purity"),
    ("boundary_f1", "H2: winner changes at movement changes (F1, ±tolerance)"),
    ("nmi_prior_context", "H3: NMI of the predictors' favourite (argmax p) and movement"),
    ("rp_context_spread", "H3: spread of p across movements"),
    ("rp_lambda_corr", "correlation of p and λ (no test of H3: as high when p copies a collapse)"),
    ("transitions", "winner changes in the last epoch (counting the first)"),
    ("tracking_mae_deg", "tracking error, last epoch, feedback on (°)"),
    ("tracking_feedforward_deg", "tracking error, learning off, feedback off (K = 0) (°)"),
    ("tracking_shuffled_feedforward_deg", "tracking error, movements reordered, feedback off (K = 0) (°)"),
    ("tracking_no_context_feedforward_deg", "tracking error, neither the label nor the feedback (recognised priors, K = 0) (°)"),
    ("forgetting_feedforward_deg", "sequential curriculum: forgetting, feedback off (°)"),
    ("feedback_share", "feedback share Σ|u_fb| / Σ|u|, learning off"),
    ("tracking_feedback_tuned_deg", "tracking error, learning off, feedback on with the best K of the grid (°)"),
    ("tuned_feedback_ratio", "each with its best K: tracking of the imitator / the feedback controller alone"),
    ("nmi_no_context", "NMI without the label (recognised priors), learning off"),
    ("boundary_f1_no_context", "boundary F1 without the label (recognised priors)"),
    ("nmi_posture_baseline", "the same, recognition's baseline: the nearest trained posture's movement (leave one out)"),
    ("boundary_f1_posture_baseline", "boundary F1 of that baseline"),
    ("feedback_only_mae_deg", "feedback controller alone, the experiment's K (°)"),
    ("feedback_gain", "baselines: the K chosen (1/s)"),
    ("feedback_ratio_fall", "feedback ratio, first 10 / last 10 epochs"),
    ("feedback_ratio_mean", "feedback ratio |u_fb|/|u|, last epoch"),
    ("rp_mean", "predictor output p, mean"),
    ("rp_std", "predictor output p, s.d."),
    ("wall_seconds", "wall time (s)"),
)

_HYPOTHESES = ("H1", "H2", "H3")

#: the variant column of the controller baselines' rows
BASELINE = "baseline"


@dataclass
class CompareResult:
    """A finished comparison: its folder, its runs and compare.csv's rows."""

    dir: Path
    runs: list[RunSpec]
    rows: list[dict]
    ran: int  # trained or resumed now
    skipped: int  # finished before

    def summary_lines(self) -> list[str]:
        """What `dance compare` prints: the runs and the files written."""
        return [f"{len(self.runs)} runs ({self.ran} trained or resumed, {self.skipped} already finished)",
                f"wrote {self.dir / TABLE} and {self.dir / REPORT}"]


# ----------------------------------------------------------------------------- baselines


def one_module_item(experiment: str, sets: Sequence[str] = ()) -> str:
    """The capacity-matched item: one module with as many hidden units as the n modules.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml.
    sets
        ``KEY=VALUE`` overrides of every run.

    Returns
    -------
    str
        A variant item (``parse_items``), the experiment's variant with ``modules=1`` and
        each network's hidden layer n times the configured one. With one module a set of
        direct weights every module shares is a second copy of its own (``skip_sharing``),
        so the item keeps the one set: ``skip_sharing=own``, ``skip_shared_epochs=0``.
    """
    config = load_config(experiment, sets)
    config = resolve(config, load_targets(config))
    a = config.architecture
    nets = []
    for key in ("forward_net", "inverse_net", "rp_net"):
        shape = parse_shape(getattr(a, key))
        nets.append(f"{key}={shape.n_in}-{a.modules * shape.n_hidden}-{shape.n_out}")
    if a.skip_sharing != "own":
        nets += ["skip_sharing=own", "skip_shared_epochs=0"]
    return "+".join([a.variant, "modules=1", *nets])


def _tracking(targets: Targets, reached: np.ndarray) -> tuple[float, float]:
    """Mean and largest |θ'_t − θ_{t+1}| over steps and joints (°)."""
    error = np.degrees(np.abs(targets.angles - reached))
    return float(error.mean()), float(error.max())


def controller_baselines(experiment: str, sets: Sequence[str] = ()) -> list[dict]:
    """The two controllers without learning, as compare.csv rows.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml.
    sets
        ``KEY=VALUE`` overrides of every run (the robot, targets and M they give).

    Returns
    -------
    list[dict]
        ``feedback-only (K tuned)`` (the best K of ``FEEDBACK_GAINS``, the architecture's
        one-step lag) and ``P controller (zero lag, ±M)``: item, variant ``baseline``,
        settings, ``tracking_mae_deg``, ``tracking_max_deg``, ``feedback_share`` (1: the
        command is all feedback) and ``feedback_gain``.
    """
    imitator = new_imitator(load_config(experiment, sets))  # the modules stay off: the weights do not matter
    targets, spec = imitator.targets, imitator.spec
    best, alone = tuned_feedback(imitator, targets, feedforward=False)
    clipped = _tracking(targets, p_controller_angles(targets, imitator.robot, spec.output_gain))
    rows = []
    for item, settings, (mean, largest), gain in (
        ("feedback-only (K tuned)", f"feedback_gain={best:g} (best of {len(FEEDBACK_GAINS)} from "
         f"{FEEDBACK_GAINS[0]:g} to {FEEDBACK_GAINS[-1]:g} 1/s)",
         (alone["tracking_mae_deg"], alone["tracking_max_deg"]), best),
        ("P controller (zero lag, ±M)", f"u = clip((θ' − θ)/Δt, ±{spec.output_gain:g} rad/s)", clipped, None),
    ):
        rows.append({"item": item, "variant": BASELINE, "seed": None, "settings": settings, "run_dir": None,
                     "tracking_mae_deg": mean, "tracking_max_deg": largest, "feedback_share": 1.0, "feedback_gain": gain})
    return rows


# ------------------------------------------------------------------------------- running


def _expected_config(experiment: str, run: RunSpec, epochs: int | None) -> ExperimentConfig:
    config = load_config(experiment, run.settings, epochs=epochs, seed=run.seed)
    return run_config(config, load_targets(config))


def _run_all(experiment: str, todo: list[tuple[RunSpec, Path]], out: Path, epochs: int | None, jobs: int,
             address: str | None, rrd: bool, progress: bool) -> None:
    """Train every run of ``todo`` as Ray tasks, ``jobs`` at a time, with one progress bar."""
    tasks = [make_task(run.name, run_dir, experiment, run.settings, run.seed, epochs, rrd, out / LOGS / f"{run.name}.log")
             for run, run_dir in todo]
    with RaySession(address, jobs) as session:
        outcomes = run_tasks(tasks, session, progress=progress, desc="compare")
    failed = [f"{o.task.name} ({o.error}, see {out / LOGS / (o.task.name + '.log')})" for o in outcomes if not o.ok]
    if failed:
        raise InputError(out, "some runs failed: " + "; ".join(failed) + " (rerun the same command to retry)")


def _figures(run_dir: Path) -> None:
    """``dance analyze`` of a finished run, once."""
    if not RunDir(run_dir).figures_index.is_file():
        analyze(run_dir)


def compare(experiment: str, variants: str, seeds: int, *, epochs: int | None = None, out: str | Path | None = None,
            sets: Sequence[str] = (), jobs: int = 1, address: str | None = None, rrd: bool = True,
            figures: bool = True, progress: bool = True, baselines: bool = False) -> CompareResult:
    """`dance compare`: train a table of variants × seeds, then write compare.csv and report.md.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml.
    variants
        Comma-separated variant items (``parse_items``), e.g. ``"thesis,anneal+modules=6"``.
    seeds
        Seeds 0 … seeds − 1 of every item.
    epochs
        Epochs of every run (None: the experiment's).
    out
        The comparison's folder (default ``compare/<experiment>``).
    sets
        ``KEY=VALUE`` overrides of every run.
    jobs
        Trainings at once.
    address
        A Ray cluster's address (None: a local instance with ``jobs`` CPUs).
    rrd
        Write each run's recording.rrd.
    figures
        Run ``dance analyze`` on each run.
    progress
        Show a progress bar.
    baselines
        Add the baselines (the module docstring): ``thesis`` and the capacity-matched
        one module as items, the two controllers as rows.

    Returns
    -------
    CompareResult
        The folder, the runs and compare.csv's rows.

    Raises
    ------
    InputError
        For bad arguments, a run directory made with other settings, an unreachable
        cluster, or failed runs.
    """
    if jobs < 1:
        raise InputError("--jobs", f"must be at least 1, got {jobs}")
    if baselines:
        variants = _with_baseline_items(experiment, variants, sets)
    runs = plan(experiment, variants, seeds, epochs, sets)
    out = Path(out) if out is not None else Path("compare") / safe_name(Path(experiment).stem, "experiment")
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    todo, skipped = [], 0
    for run in runs:
        run_dir = out / RUNS / run.name
        check_same_settings(run_dir, _expected_config(experiment, run, epochs))
        if run_state(run_dir) == "done":
            skipped += 1
        else:
            todo.append((run, run_dir))
    try:
        (out / RUNS).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(out, f"cannot create the folder ({exc.strerror})") from None
    if todo:
        _run_all(experiment, todo, out, epochs, jobs, address, rrd, progress)
    if figures:
        for run in runs:
            _figures(out / RUNS / run.name)
    rows = [_row(run, out / RUNS / run.name) for run in runs]
    if baselines:
        rows += controller_baselines(experiment, sets)
    atomic_write_text(out / TABLE, _csv(rows))
    atomic_write_text(out / REPORT, report_markdown(experiment, rows, out, seeds))
    return CompareResult(out, runs, rows, len(todo), skipped)


def _with_baseline_items(experiment: str, variants: str, sets: Sequence[str]) -> str:
    """``variants`` with ``thesis`` and the capacity-matched one module added where missing."""
    given = {safe_name(item, "variant item") for item, _, _ in parse_items(variants)}
    extra = [item for item in ("thesis", one_module_item(experiment, sets)) if safe_name(item, "variant item") not in given]
    return ",".join([variants, *extra])


# ------------------------------------------------------------------------------- tables


def _row(run: RunSpec, run_dir: Path) -> dict:
    """One compare.csv row: the run's identity and its flattened summary.json (keys sorted, as in the file)."""
    row: dict = {"item": run.item, "variant": run.variant, "seed": run.seed,
                 "settings": " ".join(s for s in run.settings if not s.startswith("architecture.variant=")),
                 "run_dir": f"{RUNS}/{run.name}"}
    row.update(flatten_summary(RunDir(run_dir).read_summary()))
    return row


def _csv(rows: list[dict]) -> str:
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    return buf.getvalue()


def _stats(values: list) -> tuple[float, float, float]:
    """Median, 25th and 75th percentile of the finite values (NaN when none)."""
    x = np.array([float(v) for v in values if v is not None and v != ""], dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    return tuple(float(v) for v in np.percentile(x, [50, 25, 75]))


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"


def _assignment_key(text: str) -> tuple[int, ...]:
    return tuple(int(pair.rsplit(":", 1)[1]) for pair in text.split("; ") if pair)


def report_markdown(experiment: str, rows: list[dict], out: Path, seeds: int) -> str:
    """report.md: per item the medians and IQRs, the hypotheses, the assignments, links.

    Parameters
    ----------
    experiment
        The experiment as given (the report's title).
    rows
        compare.csv's rows.
    out
        The comparison's folder (the runs' figures are found there).
    seeds
        Seeds per item.

    Returns
    -------
    str
        The Markdown text.
    """
    items = list(dict.fromkeys(r["item"] for r in rows))
    epochs = sorted({r["epochs"] for r in rows if r.get("epochs") is not None})
    lines = [f"# `dance compare {experiment}`", "",
             f"{len(items)} variant items × {seeds} seeds (0 … {seeds - 1}), "
             f"{', '.join(map(str, epochs))} epochs; numbers from each run's `summary.json` (last epoch).",
             "Each cell: median [25th – 75th percentile] over the seeds. A hypothesis *holds* for an item when it "
             "holds in the majority of its seeds (thresholds in the config's `[hypotheses]`).", "",
             "| metric | " + " | ".join(f"`{i}`" for i in items) + " |",
             "|---|" + "---|" * len(items)]
    by_item = {i: [r for r in rows if r["item"] == i] for i in items}
    for key, what in METRICS:
        cells = []
        for i in items:
            med, lo, hi = _stats([r.get(key) for r in by_item[i]])
            cells.append(f"{_fmt(med)} [{_fmt(lo)} – {_fmt(hi)}]")
        lines.append(f"| {_cell(what)} | " + " | ".join(cells) + " |")
    trained = [i for i in items if by_item[i][0]["variant"] != BASELINE]
    for h in _HYPOTHESES:
        cells = []
        for i in items:
            held = sum(r.get(f"{h}_holds") is True for r in by_item[i])
            n = len(by_item[i])
            cells.append(f"{'**holds**' if held * 2 > n else 'fails'} ({held}/{n})" if i in trained else "–")
        lines.append(f"| {h} holds | " + " | ".join(cells) + " |")
    cells = []
    for i in items:
        distinct = {_assignment_key(str(r.get("context_assignment", ""))) for r in by_item[i]}
        cells.append(str(len(distinct)) if i in trained else "–")
    lines.append("| distinct context → module assignments over the seeds | " + " | ".join(cells) + " |")
    lines += _baseline_notes([by_item[i][0] for i in items if i not in trained])
    lines += ["", "## Runs", ""]
    for i in trained:
        first = by_item[i][0]
        lines += [f"### `{i}`", "", f"variant `{first['variant']}` ({_cell(VARIANT_SCHEMES[first['variant']].summary)})"
                  + (f", settings `{first['settings']}`" if first["settings"] else "") + "", "",
                  "| seed | context → module | NMI | boundary F1 | NMI(argmax p) | p–λ corr | tracking ° | run | figures |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in by_item[i]:
            run_dir = out / r["run_dir"]
            links = ", ".join(f"[{f.stem}]({f.relative_to(out).as_posix()})" for f in overview_figures(run_dir)) or "–"
            assignment = str(r.get("context_assignment", "")).replace("; ", ", ").replace(":", " → ")
            lines.append(f"| {r['seed']} | {assignment} | {_num(r.get('nmi_winner_context'))} | "
                         f"{_num(r.get('boundary_f1'))} | {_num(r.get('nmi_prior_context'))} | "
                         f"{_num(r.get('rp_lambda_corr'))} | "
                         f"{_num(r.get('tracking_mae_deg'))} | [{r['run_dir']}]({r['run_dir']}/) | {links} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _baseline_notes(rows: list[dict]) -> list[str]:
    """What each controller baseline of the table is (its settings)."""
    if not rows:
        return []
    return ["", "Baselines without learning (computed once, no seed): "
            + "; ".join(f"`{r['item']}`: {_cell(r['settings'])}" for r in rows) + "."]


def _cell(text: str) -> str:
    """Text for a Markdown table cell (a '|' would end the cell)."""
    return str(text).replace("|", "\\|")


def _num(v) -> str:
    try:
        return _fmt(float(v))
    except (TypeError, ValueError):
        return "–"
