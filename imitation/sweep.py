"""Parameter sweeps: ``dance sweep EXPERIMENT[,…] --grid KEY=V1,V2 … --seeds N``.

Every combination of the grid's values (a *point*) × experiment × seed 0 … N−1 is a real
training, run as a Ray task (``imitation.engine``) into its own run directory
``DIR/runs/<experiment>/<point>-s<seed>/`` (the point's name is made of its values:
``sigma0.1_error_proportion5``), its output in ``DIR/logs/``. Grid keys are dotted config
keys as ``--set`` takes them; values are split at commas outside brackets and quotes
(``--grid 'targets.movement_steps=[40,40],[60,60]'``). Every config is validated before
any work.

``DIR/sweep.csv``  one row per finished or failed run, rewritten (atomically) as each run
                   finishes: experiment, point, seed, status, error, the run directory,
                   the grid's values, the run's fitness and its terms (``evolve.toml``'s
                   fitness, ``imitation.search_config``) and every number of its
                   summary.json (lists and tables flattened as in compare.csv);
``DIR/report.md``  the best points, each parameter against fitness (``parameters.png``),
                   and ``search.rrd`` (``imitation.search_report``).

A rerun of the same command skips finished runs and resumes or restarts the others, so a
sweep goes on after Ctrl-C, a killed driver or a lost worker; a failed run is a row with
its error and does not stop the sweep; a run directory made with other settings is refused.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from dance.core.errors import InputError
from dance.core.files import atomic_write_text, safe_name

from .config import ExperimentConfig, load_config
from .curriculum import run_config
from .engine import RaySession, RunOutcome, RunTask, check_same_settings, make_task, run_tasks
from .rundir import RunDir, flatten_summary
from .search_config import SearchConfig, load_search, run_fitness
from .search_report import write_report
from .targets import Targets, load_targets

__all__ = ["SweepResult", "SweepRun", "outcome_row", "parse_experiments", "parse_grid", "plan",
           "prepare_runs", "run_search_batch", "sweep", "table_csv"]

RUNS, LOGS, TABLE = "runs", "logs", "sweep.csv"


@dataclass(frozen=True)
class SweepRun:
    """One run of a search: an experiment, a point's settings and a seed, in a folder of ``DIR/runs``."""

    experiment: str
    point: str  # the point's name (a folder-name part)
    values: dict[str, str | float | int]  # the point's values by dotted key
    settings: tuple[str, ...]  # KEY=VALUE overrides: --set first, then the point's
    seed: int

    @property
    def exp_name(self) -> str:
        """The experiment as a folder name."""
        return safe_name(Path(self.experiment).stem, "experiment")

    @property
    def rel_dir(self) -> str:
        """The run directory relative to the search's folder."""
        return f"{RUNS}/{self.exp_name}/{self.point}-s{self.seed}"

    def task(self, out: Path, epochs: int | None, rrd: bool) -> RunTask:
        """The engine's task of this run.

        Parameters
        ----------
        out
            The search's folder.
        epochs
            Epochs of every run (None: the experiment's).
        rrd
            Write the run's recording.rrd.

        Returns
        -------
        RunTask
        """
        log = out / LOGS / self.exp_name / f"{self.point}-s{self.seed}.log"
        return make_task(self.rel_dir, out / self.rel_dir, self.experiment, self.settings, self.seed, epochs, rrd, log)


# ---------------------------------------------------------------------------- planning


def parse_experiments(text: str) -> list[str]:
    """The experiments of a comma-separated list, each a shipped name or a CONFIG.toml.

    Parameters
    ----------
    text
        E.g. ``"ks,cheerleader"``.

    Returns
    -------
    list[str]

    Raises
    ------
    InputError
        For no experiment or one given twice.
    """
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise InputError("EXPERIMENT", "give at least one experiment, e.g. ks or ks,cheerleader")
    if len({safe_name(Path(n).stem, "experiment") for n in names}) != len(names):
        raise InputError("EXPERIMENT", f"lists the same experiment twice: {text!r}")
    return names


def _split_values(text: str) -> list[str]:
    """``a,b,[1,2]`` → ``a``, ``b``, ``[1,2]``: commas inside brackets or quotes do not split."""
    values, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            values.append(text[start:i].strip())
            start = i + 1
    values.append(text[start:].strip())
    return values


def parse_grid(grid: Sequence[str], experiment: str) -> list[tuple[str, list[str]]]:
    """The ``--grid KEY=V1,V2`` options, each value checked against ``experiment``'s config.

    Parameters
    ----------
    grid
        The options as given.
    experiment
        An experiment to check the keys and values with.

    Returns
    -------
    list[tuple[str, list[str]]]
        (dotted key, its values) per option, in the order given.

    Raises
    ------
    InputError
        ``--grid: ...`` for a malformed option, an unknown key, a bad or repeated value or
        a key given twice.
    """
    out: list[tuple[str, list[str]]] = []
    for item in grid:
        key, sep, text = item.partition("=")
        key = key.strip()
        values = _split_values(text)
        if not sep or not key or any(not v for v in values):
            raise InputError("--grid", f"expected KEY=VALUE,VALUE,..., got {item!r}")
        if key in (k for k, _ in out):
            raise InputError("--grid", f"gives {key} twice; list all its values in one --grid")
        if len(set(values)) != len(values):
            raise InputError("--grid", f"lists a value of {key} twice: {item!r}")
        for value in values:
            try:
                load_config(experiment, [f"{key}={value}"])
            except InputError as exc:
                raise InputError("--grid", exc.message) from None
        out.append((key, values))
    return out


def _point_name(values: dict[str, str]) -> str:
    if not values:
        return "base"
    shorts = [k.rsplit(".", 1)[-1] for k in values]
    names = shorts if len(set(shorts)) == len(shorts) else [k.replace(".", "-") for k in values]
    return safe_name("_".join(f"{n}{v}" for n, v in zip(names, values.values())), "grid point")


def plan(experiments: Sequence[str], grid: Sequence[tuple[str, list[str]]], seeds: int, epochs: int | None = None,
         sets: Sequence[str] = ()) -> list[SweepRun]:
    """Every run of a sweep, each config validated now, before any work.

    Parameters
    ----------
    experiments
        Shipped names or CONFIG.toml files.
    grid
        ``parse_grid``'s keys and values.
    seeds
        Seeds 0 … seeds − 1 of every point.
    epochs
        Epochs of every run (None: the experiment's).
    sets
        ``KEY=VALUE`` overrides of every run.

    Returns
    -------
    list[SweepRun]
        Experiment by experiment, point by point (the grid's first key varying slowest), seeds inner.

    Raises
    ------
    InputError
        For a bad seed count or config.
    """
    if not 1 <= seeds <= 1000:
        raise InputError("--seeds", f"must be from 1 to 1000, got {seeds}")
    keys = [k for k, _ in grid]
    points = [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in grid))]
    runs = []
    for experiment in experiments:
        for point in points:
            settings = (*sets, *(f"{k}={v}" for k, v in point.items()))
            for seed in range(seeds):
                load_config(experiment, settings, epochs=epochs, seed=seed)
                runs.append(SweepRun(experiment, _point_name(point), point, settings, seed))
    return runs


def prepare_runs(runs: Sequence[SweepRun], out: Path, epochs: int | None) -> None:
    """Make the search's folder and refuse run directories made with other settings.

    Parameters
    ----------
    runs
        The search's runs.
    out
        The search's folder.
    epochs
        Epochs of every run (None: the experiment's).

    Raises
    ------
    InputError
        When ``out`` is not a folder or cannot be made, or a run directory has other settings.
    """
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    loaded: dict[tuple, Targets] = {}
    for run in runs:
        run_dir = out / run.rel_dir
        if not RunDir(run_dir).config.is_file():
            continue
        config = load_config(run.experiment, run.settings, epochs=epochs, seed=run.seed)
        targets_key = (run.experiment, repr(config.targets), repr(config.robot))
        if targets_key not in loaded:
            loaded[targets_key] = load_targets(config)
        check_same_settings(run_dir, _resolved(config, loaded[targets_key]))
    try:
        (out / RUNS).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(out, f"cannot create the folder ({exc.strerror})") from None


def _resolved(config: ExperimentConfig, targets: Targets) -> ExperimentConfig:
    try:
        return run_config(config, targets)
    except InputError:  # a config the run itself will fail on: nothing to compare
        return config


# ------------------------------------------------------------------------------- tables


def outcome_row(run: SweepRun, outcome: RunOutcome, search: SearchConfig, extra: dict | None = None) -> dict:
    """One row of sweep.csv (or evolve's runs.csv): the run, its values, fitness and summary.

    Parameters
    ----------
    run
        The run.
    outcome
        Its outcome.
    search
        The search definition (the fitness terms).
    extra
        Columns put after the identity (evolve's generation and candidate).

    Returns
    -------
    dict
    """
    row: dict = {"experiment": run.exp_name, "point": run.point, "seed": run.seed, **(extra or {}),
                 "status": "done" if outcome.ok else "failed", "error": outcome.error or "", "run_dir": run.rel_dir}
    row.update(run.values)
    if outcome.summary is not None:
        score = run_fitness(outcome.summary, search.fitness)
        row["fitness"] = score.fitness
        row.update({f"fitness_{k}": v for k, v in score.terms.items()})
        row["fitness_fallbacks"] = " ".join(score.fallbacks)
        row.update({k: v for k, v in flatten_summary(outcome.summary).items() if k not in row})
    return row


def table_csv(rows: Sequence[dict]) -> str:
    """Rows as CSV text, the columns in order of first appearance (missing cells empty).

    Parameters
    ----------
    rows
        The rows.

    Returns
    -------
    str
    """
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})
    return buf.getvalue()


def _cell(value) -> object:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return value


def run_search_batch(runs: Sequence[SweepRun], out: Path, table: Path, session: RaySession, search: SearchConfig, *,
                     epochs: int | None, rrd: bool, progress: bool, rows: dict[str, dict] | None = None,
                     extra: dict[str, dict] | None = None, desc: str = "sweep") -> list[RunOutcome]:
    """Run a batch of a search's runs; ``table`` is rewritten with every finished run.

    Parameters
    ----------
    runs
        The runs (relative folders unique).
    out
        The search's folder.
    table
        The CSV to rewrite (sweep.csv, runs.csv).
    session
        An entered ``RaySession``.
    search
        The search definition (the fitness).
    epochs, rrd
        As every run has them.
    progress
        Show a progress bar.
    rows
        The table's rows so far by run folder (earlier batches); updated in place.
    extra
        Extra columns of each run by its folder.
    desc
        The progress bar's label.

    Returns
    -------
    list[RunOutcome]
        One per run, in order.
    """
    rows = {} if rows is None else rows
    by_dir = {run.rel_dir: run for run in runs}

    def on_outcome(outcome: RunOutcome) -> None:
        run = by_dir[outcome.task.name]
        rows[run.rel_dir] = outcome_row(run, outcome, search, (extra or {}).get(run.rel_dir))
        atomic_write_text(table, table_csv(list(rows.values())))

    tasks = [run.task(out, epochs, rrd) for run in runs]
    return run_tasks(tasks, session, on_outcome=on_outcome, progress=progress, desc=desc)


# -------------------------------------------------------------------------------- sweep


@dataclass
class SweepResult:
    """A finished sweep: its folder, its runs and their outcomes."""

    dir: Path
    runs: list[SweepRun]
    outcomes: list[RunOutcome]

    def summary_lines(self) -> list[str]:
        """What `dance sweep` prints: the runs, the failed ones, the best point and the files written."""
        done = [o for o in self.outcomes if o.ok]
        failed = [o for o in self.outcomes if not o.ok]
        lines = [f"{len(self.runs)} runs ({sum(o.trained for o in done)} trained or resumed, "
                 f"{sum(not o.trained for o in done)} already finished, {len(failed)} failed)"]
        lines += [f"  failed: {o.task.name}: {o.error}" for o in failed[:5]]
        lines.append(f"wrote {self.dir / TABLE} and {self.dir / 'report.md'}")
        return lines


def sweep(experiments: str, grid: Sequence[str], seeds: int, *, epochs: int | None = None,
          out: str | Path | None = None, sets: Sequence[str] = (), address: str | None = None,
          workers: int | None = None, search: str | Path | None = None, rrd: bool = True,
          progress: bool = True) -> SweepResult:
    """`dance sweep`: train every grid point × experiment × seed on Ray, then write the report.

    Parameters
    ----------
    experiments
        Comma-separated shipped names or CONFIG.toml files.
    grid
        ``KEY=V1,V2,...`` options (``parse_grid``).
    seeds
        Seeds 0 … seeds − 1 of every point.
    epochs
        Epochs of every run (None: the experiment's).
    out
        The sweep's folder (default ``sweeps/<first experiment>``).
    sets
        ``KEY=VALUE`` overrides of every run.
    address
        A Ray cluster's address (None: a local instance).
    workers
        Runs at once (None: every CPU).
    search
        The ``evolve.toml`` whose fitness scores the runs (None: the shipped one).
    rrd
        Write each run's recording.rrd.
    progress
        Show a progress bar.

    Returns
    -------
    SweepResult

    Raises
    ------
    InputError
        For bad arguments, configs, a run directory made with other settings or an
        unreachable cluster (a failed run is a row of sweep.csv instead).
    """
    names = parse_experiments(experiments)
    definition = load_search(search)
    grid_values = parse_grid(grid, names[0])
    runs = plan(names, grid_values, seeds, epochs, sets)
    out = Path(out) if out is not None else Path("sweeps") / runs[0].exp_name
    prepare_runs(runs, out, epochs)
    with RaySession(address, workers) as session:
        outcomes = run_search_batch(runs, out, out / TABLE, session, definition, epochs=epochs, rrd=rrd,
                                    progress=progress)
    rows = [outcome_row(run, o, definition) for run, o in zip(runs, outcomes)]
    atomic_write_text(out / TABLE, table_csv(rows))
    write_report(out, "sweep", rows, [k for k, _ in grid_values], definition,
                 title=f"`dance sweep {experiments}`")
    return SweepResult(out, runs, outcomes)
