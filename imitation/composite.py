"""`dance compose`: movements superposed, one limb each — what one λ for the whole body cannot drive.

The thesis' future work (ch. 9): responsibilities "governing one specific output motor
neuron", so that an action composed of movements — "moving your right arm and your left
foot, with one module for each" — can be split between modules. A composite is made from
the run's own trained movements (``curriculum.composite_targets``): the arms perform one
movement while the legs perform another (for a robot of arms only, the right arm one and
the left arm another), every pair of distinct movements, all starting together. No module
saw it whole, and no label is given: the architecture recognises each limb's module from
that limb's errors (``Imitator.recognised_group_priors``) and acts on them.

Every composite is imitated, learning off, in the two label-free test modes
(``no_context``: feedback on; ``no_context_feedforward``: K = 0, the imitator's own skill),
once with one λ for the body and once with a λ per joint group (``groups``, default the
limbs; the weights are the same, so a run trained with one λ can act per limb), beside the
two controllers without learning on the same composite: the zero-lag P controller
u = clip((θ' − θ)/Δt, ±M) and the feedback controller alone with its best K. Run it on a
one-module run of the same size for the network that needs no choosing (there body and
groups are the same). ``owner_share`` is the share of steps at which each group's winner
is the module that won that group's movement in training (summary.json's assignment).

Outputs in RUN_DIR (or ``out``), written together and atomically:

``composites.csv``   composite, responsibilities (body | groups | a baseline), mode,
                     ``tracking_mae_deg``, ``tracking_max_deg``, ``owner_share``
``composites.json``  the same rows, the groups (their joints), the parts of every composite,
                     and the medians over the composites per responsibilities and mode
"""

from __future__ import annotations

import csv
import io
import itertools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dance.core.errors import InputError
from dance.core.files import OutputSet

from .architecture import Imitator
from .config import RESPONSIBILITY_GROUPS, joint_groups, limb_of
from .curriculum import composite_targets, movement_segments
from .metrics import epoch_mode_numbers, p_controller_angles, tuned_feedback
from .rundir import RunDir
from .targets import Targets
from .trainer import load_run

__all__ = ["CSV", "JSON", "Composites", "compose", "limb_composites"]

CSV, JSON = RunDir.COMPOSITES
#: the two label-free test modes and their feedback gain (None: as trained)
_MODES = {"no_context": None, "no_context_feedforward": 0.0}


@dataclass
class Composites:
    """What `dance compose` found: composites.json's contents and where it wrote."""

    dir: Path
    report: dict

    def summary_lines(self) -> list[str]:
        """What the command prints."""
        r = self.report
        lines = [f"{r['experiment']}: {len(r['composites'])} composites of its movements, one per "
                 f"{r['groups_by']} group, no label (median tracking over the composites, °):"]
        for who, modes in r["medians"].items():
            lines.append(f"  {who:28s} " + "  ".join(f"{m} {v:.3f}" for m, v in modes.items()))
        lines.append(f"  wrote {self.dir}/ ({CSV}, {JSON})")
        return lines


def _limb_names(joints: tuple[str, ...], groups: tuple[int, ...]) -> list[str]:
    """r_arm, l_arm, r_leg, l_leg for each limb group (``config.joint_groups(…, "limbs")``)."""
    return [limb_of(joints[groups.index(g)]) for g in range(max(groups) + 1)]


def limb_composites(targets: Targets) -> list[tuple[str, tuple[int, ...], list[int]]]:
    """Every composite of two distinct movements: the arms one and the legs the other (arms only: each arm one).

    A movement the dance performs more than once is taken from its first performance.

    Parameters
    ----------
    targets
        The trained targets.

    Returns
    -------
    list of (name, groups, parts)
        The limb groups of the targets' joints and, per limb, the movement it performs
        (an index of ``movement_segments``, ``curriculum.composite_targets``); empty for
        fewer than two movements or two limb kinds (one arm, or one leg, alone).
    """
    groups = joint_groups(targets.joints, "limbs")
    segments = movement_segments(targets.context)
    first = {}  # each movement's first performance (a dance may repeat its movements)
    for k, (_, _, context) in enumerate(segments):
        first.setdefault(context, k)
    if not groups or len(first) < 2:
        return []
    limbs = _limb_names(targets.joints, groups)
    legs = any(name.endswith("leg") for name in limbs)
    arms = any(name.endswith("arm") for name in limbs)
    if legs and arms:
        one, other, side = "arms", "legs", lambda name: name.endswith("arm")
    elif len({name[:2] for name in limbs}) > 1:
        one, other, side = "right", "left", lambda name: name.startswith("r_")
    else:
        return []
    return [(f"{one} {targets.labels[a]} + {other} {targets.labels[b]}", groups,
             [first[a] if side(name) else first[b] for name in limbs])
            for a, b in itertools.permutations(sorted(first), 2)]


def _owner_share(lam_joint: np.ndarray, groups: tuple[int, ...], parts: list[int], owners: list[int | None]) -> float | None:
    """The share of (step, group) at which the group's winner is its movement's module in training
    (None where a movement has no module, or with one module, where there is nothing to choose)."""
    if lam_joint.shape[2] == 1:
        return None
    hits = []
    for g, part in enumerate(parts):
        if owners[part] is None:
            return None
        hits.append(lam_joint[:, groups.index(g)].argmax(axis=1) == owners[part])
    return float(np.mean(hits))


def compose(run_dir: str | Path, groups: str = "limbs", out: str | Path | None = None) -> Composites:
    """`dance compose`: the trained run imitates composites of its movements, one limb each.

    Parameters
    ----------
    run_dir
        A run directory of ``dance train``.
    groups
        How the joints are grouped for the per-group responsibilities (``config.RESPONSIBILITY_GROUPS``,
        not ``body``: that is the other side of the comparison).
    out
        The folder to write to; None: the run directory.

    Returns
    -------
    Composites
        Where it wrote and composites.json's contents.

    Raises
    ------
    InputError
        For a folder that is not a trained run, a run whose movements make no composite, or an
        unknown grouping.
    """
    if groups not in RESPONSIBILITY_GROUPS[1:]:
        raise InputError("--groups", f"must be one of {', '.join(RESPONSIBILITY_GROUPS[1:])}, got {groups!r}")
    run = load_run(run_dir)
    if run.epochs_done == 0:
        raise InputError(run.files.checkpoint, "no epoch trained yet; nothing to imitate with")
    made = limb_composites(run.targets)
    if not made:
        raise InputError(run.files.path, f"{len(set(run.targets.context.tolist()))} movement(s) over "
                                         f"{', '.join(run.targets.joints)}: composites need two movements and two limbs")
    assignment = run.files.training_assignment() or {}
    segments = movement_segments(run.targets.context)
    owners = [assignment.get(run.targets.labels[k]) for _, _, k in segments]
    acting = {"body": (), "groups": joint_groups(run.targets.joints, groups)}
    imitators = {who: Imitator(replace(run.spec, joint_groups=g), run.imitator.robot, run.targets,
                               run.imitator.weights.copy()) for who, g in acting.items()}
    rows = []
    for name, limb_groups, parts in made:
        composite = composite_targets(run.targets, limb_groups, parts)
        for who, imitator in imitators.items():
            priors = imitator.recognised_group_priors(targets=composite)
            for mode, gain in _MODES.items():
                log = imitator.epoch(learn=False, feedback_gain=gain, context=imitator.constant_context(composite),
                                     prior=priors, targets=composite)
                numbers = epoch_mode_numbers(log, composite)
                rows.append({"composite": name, "responsibilities": who, "mode": mode,
                             "tracking_mae_deg": numbers["tracking_mae_deg"],
                             "tracking_max_deg": numbers["tracking_max_deg"],
                             "owner_share": _owner_share(log.lam_joint, limb_groups, parts, owners)})
        reached = p_controller_angles(composite, run.imitator.robot, run.spec.output_gain)
        error = np.degrees(np.abs(reached - composite.angles))
        rows.append({"composite": name, "responsibilities": "P controller (zero lag, ±M)", "mode": "baseline",
                     "tracking_mae_deg": float(error.mean()), "tracking_max_deg": float(error.max()), "owner_share": None})
        _, alone = tuned_feedback(run.imitator, composite, feedforward=False)
        rows.append({"composite": name, "responsibilities": "feedback-only (K tuned)", "mode": "baseline",
                     "tracking_mae_deg": alone["tracking_mae_deg"], "tracking_max_deg": alone["tracking_max_deg"],
                     "owner_share": None})
    medians: dict[str, dict[str, float]] = {}
    for who, mode in dict.fromkeys((r["responsibilities"], r["mode"]) for r in rows):
        values = [r["tracking_mae_deg"] for r in rows if r["responsibilities"] == who and r["mode"] == mode]
        medians.setdefault(who, {})[mode] = float(np.median(values))
    names = _limb_names(run.targets.joints, acting["groups"]) if groups == "limbs" else list(run.targets.joints)
    limbs = _limb_names(run.targets.joints, made[0][1])  # every composite is over the limb groups
    report = {
        "experiment": run.config.experiment, "trained_epochs": run.epochs_done, "n_modules": run.spec.n_modules,
        "groups_by": groups,
        "groups": {names[g]: [j for j, k in zip(run.targets.joints, acting["groups"]) if k == g]
                   for g in range(max(acting["groups"]) + 1)},
        "composites": {name: {limb: run.targets.labels[segments[part][2]]
                              for limb, part in zip(limbs, parts)}
                       for name, _, parts in made},
        "medians": medians, "rows": rows,
    }
    folder = Path(out) if out is not None else run.files.path
    with OutputSet(folder) as files:
        files.write_bytes(CSV, _csv_bytes(rows))
        files.write_json(JSON, report)
    return Composites(folder, report)


def _csv_bytes(rows: list[dict]) -> bytes:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)) for k, v in row.items()})
    return buffer.getvalue().encode()
