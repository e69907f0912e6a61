"""Do the modules earn their keep on this dance? ``dance scorecard EXPERIMENT``.

Issue 13's targets, measured on any experiment — a shipped one or a CONFIG.toml of your own
capture — with the protocol of docs/results.md ("Targets (issue 13)"), each number next to
the baseline it is judged against. One ``dance compare`` (``imitation.compare``: Ray tasks,
resumable) trains five items, each over seeds 0 … N−1:

``modules``              the experiment as configured;
``one module``           one module with the n modules' hidden units (``compare.one_module_item``);
``sequential``           the experiment learnt one movement after another (``run.curriculum =
                         "sequential"``) with the ownership prior from the first epoch
                         (``ownership = "auto"``, ``ownership_onset = 0``, ``ownership_exclusive =
                         true``, ``balance = 0``);
``sequential, one module``  the same curriculum for one module of the same size;
``constant context``     the experiment given a constant input instead of the label
                         (``targets.context = "constant"``), the control.

Then every ``modules`` run watches its own movements with no label, in the trained order and
reordered (``dance recognize RUN_DIR`` and ``--shuffle 0``; ``recognition/<run>/trained`` and
``…/reordered``). The cells, medians over the seeds:

* recognition without the label, trained order and reordered: NMI ≥ 0.8, boundary F1 ≥ 0.6,
  median switch latency ≤ 3 steps — beside recognition's simple baseline, the movement of the
  nearest trained posture (leave one out);
* forgetting in the sequential curriculum, feedback on and off (``summary.json``'s
  ``forgetting_*_deg``): ≤ 0.5 × one module's;
* reordered tracking with the feedback off (``tracking_shuffled_feedforward_deg``): n modules
  ≤ one module;
* the constant-context control: NMI(winner, movement) < 0.3 in every seed.

Writes ``DIR/scorecard.md`` (the table, ✓ or ✗ per cell) and ``DIR/scorecard.json`` (every
cell: value, baseline, the threshold's words, met), atomically, after compare's
``compare.csv`` and ``report.md``. A rerun skips finished runs (and resumes killed ones).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dance.core.errors import InputError
from dance.core.files import atomic_write_text, safe_name

from .compare import RUNS, CompareResult, compare, one_module_item
from .config import load_config
from .curriculum import SEQUENTIAL_SETTINGS
from .recognition import DEFAULT_SETTINGS
from .recognize import recognize
from .targets import load_targets, read_angles_csv

__all__ = ["THRESHOLDS", "Cell", "ScorecardResult", "scorecard", "scorecard_items"]

#: the targets' thresholds (issue 13)
THRESHOLDS = {"nmi": 0.8, "boundary_f1": 0.6, "latency_steps": 3.0, "forgetting_ratio": 0.5, "control_nmi": 0.3}

#: the reordering every ``modules`` run is watched in (``dance recognize --shuffle``)
REORDER_SEED = 0


@dataclass(frozen=True)
class Cell:
    """One target: the measured value, the baseline it is judged against, and whether it is met."""

    target: str
    value: float | None
    baseline: float | None  # the baseline's number: what a relative threshold compares with, else shown beside
    baseline_what: str  # what the baseline is ("" where there is none)
    threshold: str  # the target in words, e.g. "≥ 0.8"
    met: bool | None  # None: not measurable (a value missing)
    seeds: list[float | None]  # the value per seed


@dataclass
class ScorecardResult:
    """What ``scorecard`` made: its folder, the comparison underneath and the cells."""

    dir: Path
    comparison: CompareResult
    cells: list[Cell]

    def summary_lines(self) -> list[str]:
        """What ``dance scorecard`` prints: one line per cell, then the files."""
        met = [c for c in self.cells if c.met]
        lines = [f"{len(met)} of {len(self.cells)} targets met ({self.comparison.ran} runs trained or resumed, "
                 f"{self.comparison.skipped} already finished)"]
        for c in self.cells:
            mark = "?" if c.met is None else ("met" if c.met else "NOT met")
            against = f" against {_num(c.baseline)} ({c.baseline_what})" if c.baseline_what else ""
            lines.append(f"  {c.target}: {_num(c.value)}{against}, target {c.threshold}: {mark}")
        lines.append(f"wrote {self.dir / 'scorecard.md'}, {self.dir / 'scorecard.json'} (and compare.csv, report.md)")
        return lines


def scorecard_items(experiment: str, sets: Sequence[str] = ()) -> dict[str, str]:
    """The five variant items of the scorecard (``compare.parse_items``' syntax), by role.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml.
    sets
        ``KEY=VALUE`` overrides of every run.

    Returns
    -------
    dict[str, str]
        ``modules``, ``one_module``, ``sequential``, ``sequential_one_module``, ``control`` →
        the item.

    Raises
    ------
    InputError
        For a bad experiment or setting, or targets of fewer than two movements (every target
        is about telling movements apart or keeping them).
    """
    config = load_config(experiment, sets)
    targets = load_targets(config)
    movements = len(set(targets.labels))
    if movements < 2:
        raise InputError(experiment, f"the targets hold {movements} movement(s); a scorecard needs at least two "
                         "(give the capture's movements with `dance angles --segments`, or its events)")
    variant = config.architecture.variant
    one = one_module_item(experiment, sets)
    return {
        "modules": variant,
        "one_module": one,
        "sequential": "+".join((variant, "run.curriculum=sequential", *SEQUENTIAL_SETTINGS)),
        "sequential_one_module": f"{one}+run.curriculum=sequential",
        "control": f"{variant}+targets.context=constant",
    }


def scorecard(experiment: str, *, seeds: int = 5, epochs: int | None = None, out: str | Path | None = None,
              sets: Sequence[str] = (), performances: Sequence[str | Path] = (), jobs: int = 1,
              address: str | None = None, progress: bool = True) -> ScorecardResult:
    """`dance scorecard`: train the five items, watch the modules' runs, score the targets.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml.
    seeds
        Seeds 0 … seeds − 1 of every item.
    epochs
        Epochs of every run (None: the experiment's).
    out
        The folder (default ``scorecard/<experiment>``).
    sets
        ``KEY=VALUE`` overrides of every run.
    performances
        Joint-angle CSVs of other performances of the same dance (``dance angles`` over the
        experiment's joints, the same movement names): every modules run watches each with no
        label, a test neither it nor the nearest-posture baseline can look up.
    jobs
        Trainings at once (Ray tasks).
    address
        A Ray cluster's address (None: a local instance with ``jobs`` CPUs).
    progress
        Show progress bars.

    Returns
    -------
    ScorecardResult
        The folder, the comparison and the cells (``scorecard.json``).

    Raises
    ------
    InputError
        For bad arguments, targets of one movement, a performance that does not fit the
        experiment's joints, or failed runs (``compare``'s errors).
    """
    if seeds < 1:
        raise InputError("--seeds", f"must be at least 1, got {seeds}")
    items = scorecard_items(experiment, sets)
    joints = tuple(load_config(experiment, sets).robot.active)
    performances = [Path(f) for f in performances]
    for performance in performances:  # before any training: a wrong file ends the command at once
        read_angles_csv(performance, joints)
    out = Path(out) if out is not None else Path("scorecard") / safe_name(Path(experiment).stem, "experiment")
    result = compare(experiment, ",".join(items.values()), seeds, epochs=epochs, out=out, sets=sets, jobs=jobs,
                     address=address, rrd=False, figures=False, progress=progress)
    by_item: dict[str, list[dict]] = {}
    for row in result.rows:
        by_item.setdefault(row["item"], []).append(row)
    rows = {role: sorted(by_item.get(item, []), key=lambda r: r["seed"]) for role, item in items.items()}
    watched = _watch(out, [run.name for run in result.runs if run.item == items["modules"]], performances, progress)
    cells = _cells(rows, watched)
    report = {"experiment": experiment, "seeds": seeds, "items": items, "thresholds": THRESHOLDS,
              "reorder_seed": REORDER_SEED, "performances": [str(f) for f in performances],
              "cells": [c.__dict__ for c in cells]}
    atomic_write_text(out / "scorecard.json", json.dumps(report, indent=2, ensure_ascii=False) + "\n")
    atomic_write_text(out / "scorecard.md", _markdown(experiment, seeds, items, cells))
    return ScorecardResult(out, result, cells)


# ------------------------------------------------------------------------------ watching


def _watch(out: Path, run_names: list[str], performances: list[Path], progress: bool) -> dict[str, list[dict]]:
    """recognition.json of every run: the trained order, reordered and each other performance
    (``recognition/<run>/trained``, ``…/reordered``, ``…/performance-K``)."""
    demos = {"trained": ("trained", None, None), "reordered": ("reordered", None, REORDER_SEED)}
    demos.update({f"performance {k}: {f}": (f"performance-{k}", f, None) for k, f in enumerate(performances, 1)})
    found: dict[str, list[dict]] = {what: [] for what in demos}
    jobs = [(name, what) for name in run_names for what in demos]
    for name, what in tqdm(jobs, desc="recognising", unit="recognition", disable=not progress, leave=False):
        folder, target, shuffle = demos[what]
        rec = recognize(out / RUNS / name, target, shuffle, out / "recognition" / name / folder, DEFAULT_SETTINGS,
                        rrd=False)
        found[what].append(rec.report)
    return found


# ------------------------------------------------------------------------------- scoring


def _median(values: Sequence[float | None]) -> float | None:
    kept = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.median(kept)) if kept else None


def _cell(target: str, seeds: list[float | None], threshold: str, test: Callable[[float, float | None], bool],
          baseline: float | None = None, baseline_what: str = "", decides: bool = False) -> Cell:
    """A cell from its per-seed values; ``decides``: the threshold is relative to the baseline."""
    value = _median(seeds)
    measurable = value is not None and (baseline is not None or not decides)
    return Cell(target, value, baseline, baseline_what, threshold, bool(test(value, baseline)) if measurable else None,
                seeds)


def _cells(rows: dict[str, list[dict]], watched: dict[str, list[dict]]) -> list[Cell]:
    """Every target's cell from compare.csv's rows (by role) and the recognitions."""
    t = THRESHOLDS
    posture = "the nearest trained posture's"
    one = "one module of the same size"
    cells = []
    for order, reports in watched.items():
        what = f"recognition without the label ({order})"
        cells += [
            _cell(f"{what}: NMI", [r["nmi_winner_context"] for r in reports], f"≥ {t['nmi']}",
                  lambda v, b: v >= t["nmi"], _median([r["baseline"]["nmi_winner_context"] for r in reports]), posture),
            _cell(f"{what}: boundary F1", [r["boundary_f1"] for r in reports], f"≥ {t['boundary_f1']}",
                  lambda v, b: v >= t["boundary_f1"], _median([r["baseline"]["boundary_f1"] for r in reports]), posture),
            _cell(f"{what}: median switch latency (steps)", [r["switch_latency_steps"] for r in reports],
                  f"≤ {t['latency_steps']:g}", lambda v, b: v <= t["latency_steps"],
                  _median([r["baseline"]["switch_latency_steps"] for r in reports]), posture),
        ]
    for mode in ("feedback", "feedforward"):
        key = f"forgetting_{mode}_deg"
        cells.append(_cell(f"forgetting in sequence, feedback {'on' if mode == 'feedback' else 'off'} (°)",
                           [r.get(key) for r in rows["sequential"]], f"≤ {t['forgetting_ratio']} × one module's",
                           lambda v, b: v <= t["forgetting_ratio"] * b,
                           _median([r.get(key) for r in rows["sequential_one_module"]]), one, decides=True))
    key = "tracking_shuffled_feedforward_deg"
    cells.append(_cell("reordered tracking, feedback off (°)", [r.get(key) for r in rows["modules"]],
                       "≤ one module's", lambda v, b: v <= b, _median([r.get(key) for r in rows["one_module"]]), one,
                       decides=True))
    control = [r.get("nmi_winner_context") for r in rows["control"]]
    largest = max((v for v in control if v is not None), default=None)
    cells.append(Cell("constant-context control: NMI(winner, movement), the largest of the seeds", largest, None, "",
                      f"< {t['control_nmi']} in every seed", None if largest is None else largest < t["control_nmi"],
                      control))
    return cells


def _num(v: float | None) -> str:
    """Three decimals; a value that rounds to zero reads 0.000, not −0.000 (forgetting of −1e-10°)."""
    return "–" if v is None else f"{0.0 if round(v, 3) == 0 else v:.3f}"


def _markdown(experiment: str, seeds: int, items: dict[str, str], cells: list[Cell]) -> str:
    met = sum(bool(c.met) for c in cells)
    lines = [f"# `dance scorecard {experiment}`", "",
             f"Issue 13's targets, medians over seeds 0 … {seeds - 1}; {met} of {len(cells)} met. Recognition is "
             f"watched with no label (`dance recognize`, reordered with `--shuffle {REORDER_SEED}`); tracking and "
             "forgetting with the label given.", "",
             "| cell | value | beside it | target | met | per seed |", "|---|---|---|---|---|---|"]
    for c in cells:
        base = f"{_num(c.baseline)} ({c.baseline_what})" if c.baseline_what else ""
        mark = "?" if c.met is None else ("✓" if c.met else "✗")
        per_seed = ", ".join(_num(v) for v in c.seeds)
        lines.append(f"| {c.target} | {_num(c.value)} | {base} | {c.threshold} | {mark} | {per_seed} |")
    lines += ["", "The items (`dance compare` syntax; their runs are in `runs/`, compare's table in `report.md`):", ""]
    lines += [f"- {role}: `{item}`" for role, item in items.items()]
    return "\n".join(lines) + "\n"
