"""Training curricula: which movements each training epoch imitates, and in which order.

A target sequence is a chain of movements, its contiguous context segments
(``movement_segments``: "left K", "right K"; Y, M, C, A). ``[run] curriculum``
(``imitation.config.CURRICULA``) says what a training epoch shows:

* ``fixed``: the whole sequence in its own order, every epoch (the thesis).
* ``shuffled``: epoch e imitates the movements in the order ``epoch_order(seed, e, n)``, a
  permutation drawn from ``numpy.random.default_rng([seed, e])`` — uniform over all n!
  orders, the trained one included — so an epoch's order depends only on the run's seed
  and its number, and a resumed run draws the orders an uninterrupted one does. The
  robot starts at the demonstrator's pose where the order's first movement began
  (``reorder_targets``, as the shuffled test modes of ``imitation.evaluate`` start); the
  epoch's metrics and detail are scored against the order it imitated.
* ``sequential``: the movements one after another in the sequence's order, E =
  ``run.curriculum_epochs`` epochs each (``config.resolve_curriculum``): movement k alone
  in epochs k·E … (k+1)·E − 1, from the demonstrator's pose where it begins; earlier
  movements are not shown again. Right after each movement's block every movement is
  imitated alone, learning off, in the ``feedback`` and ``feedforward`` test modes
  (``movement_errors``); the last block's errors are the end's. Forgetting of a movement =
  its error at the end − its error right after its own block, per mode
  (``curriculum_report``, curriculum.json; summary.json's ``forgetting_*_deg`` are the
  means over the movements learnt before the last, which has had no time to be forgotten).

Only the target arrays change between epochs (``Imitator.epoch(targets=...)``); every
epoch still starts from a reset robot with the memories cleared, so resuming stays bit for
bit: the sequential curriculum's errors after each block are kept in the checkpoint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from dance.core.errors import InputError

from .architecture import Imitator
from .config import ExperimentConfig, resolve, resolve_curriculum
from .metrics import epoch_mode_numbers
from .rundir import CurriculumBlock, CurriculumMovement, CurriculumReport
from .targets import Targets

__all__ = ["FORGETTING_MODES", "SEQUENTIAL_SETTINGS", "Curriculum", "composite_targets", "curriculum_report", "epoch_order",
           "movement_errors", "movement_order", "movement_segments", "reorder_targets", "run_config"]

#: The test modes (``architecture.TEST_MODES``) each movement is measured in.
FORGETTING_MODES = ("feedback", "feedforward")

#: What a sequential curriculum needs to keep its movements (docs/training.md, "Curricula"): the
#: ownership prior from the first epoch, each movement kept to one module, no conscience.
SEQUENTIAL_SETTINGS = ("architecture.ownership=auto", "architecture.ownership_onset=0",
                       "architecture.ownership_exclusive=true", "architecture.balance=0")


def movement_segments(context: np.ndarray) -> list[tuple[int, int, int]]:
    """The contiguous movements of a context sequence.

    Parameters
    ----------
    context
        The context index per step.

    Returns
    -------
    list[tuple[int, int, int]]
        (start, end exclusive, context index) per movement, in order.

    Examples
    --------
    >>> movement_segments(np.array([0, 0, 1, 1, 1, 0]))
    [(0, 2, 0), (2, 5, 1), (5, 6, 0)]
    """
    context = np.asarray(context)
    cuts = np.flatnonzero(context[1:] != context[:-1]) + 1
    starts = np.concatenate([[0], cuts]).astype(int)
    ends = np.concatenate([cuts, [context.size]]).astype(int)
    return [(int(s), int(e), int(context[s])) for s, e in zip(starts, ends)]


def run_config(config: ExperimentConfig, targets: Targets) -> ExperimentConfig:
    """The config a run of ``targets`` has, as its config.toml says: derived values filled in.

    ``config.resolve`` (network sizes, "auto" values), then for the ``sequential`` curriculum
    its epochs per movement (``config.resolve_curriculum``, from the targets' movements). What
    ``dance train`` writes, and what a search compares an existing run directory against.

    Parameters
    ----------
    config
        A loaded config.
    targets
        The targets it imitates.

    Returns
    -------
    ExperimentConfig
        Resolved.

    Raises
    ------
    InputError
        When the config does not fit the targets.
    """
    return resolve_curriculum(resolve(config, targets), len(movement_segments(targets.context)))


def reorder_targets(targets: Targets, order: list[int]) -> Targets:
    """``targets`` with its movements in another order, or some of them alone.

    Each movement keeps its angles and its context; the robot starts where the
    demonstrator was when the new first movement began in the original sequence.

    Parameters
    ----------
    targets
        The trained targets.
    order
        Distinct indices of ``movement_segments(targets.context)``: all of them (a
        reordering) or some (those movements alone, e.g. ``[k]``).

    Returns
    -------
    Targets
        The reordered targets.

    Raises
    ------
    ValueError
        When ``order`` is empty or not distinct movements.
    """
    segments = movement_segments(targets.context)
    if not order or len(set(order)) != len(order) or not set(order) <= set(range(len(segments))):
        raise ValueError(f"order {order} is not distinct movements of the {len(segments)}")
    rows = np.concatenate([np.arange(segments[k][0], segments[k][1]) for k in order])
    first = segments[order[0]][0]
    initial = targets.initial.copy() if first == 0 else targets.angles[first - 1].copy()
    return replace(targets, angles=targets.angles[rows].copy(), context=targets.context[rows].copy(), initial=initial)


def composite_targets(targets: Targets, groups: Sequence[int], parts: Sequence[int]) -> Targets:
    """A demonstration no module saw whole: each joint group performs another trained movement at once.

    Joint j follows movement ``parts[groups[j]]`` from that movement's start (its angles
    and its starting posture), all of them together, for as many steps as the shortest
    of them lasts: the composite of the thesis' future work (the right arm doing one
    movement and the left foot another, one module for each).

    Parameters
    ----------
    targets
        The trained targets.
    groups
        (J,) the group of each joint, 0 … G − 1 (``ArchitectureSpec.joint_groups``).
    parts
        (G,) the movement (an index of ``movement_segments(targets.context)``) each group performs.

    Returns
    -------
    Targets
        The composite, named ``targets.name + " composite"``; its context is group 0's
        movement at every step (the truth per group is ``parts``).

    Raises
    ------
    ValueError
        When ``groups`` does not give every joint a group of ``parts``, or a part is not a movement.

    Examples
    --------
    >>> t = Targets("two", ("a", "b"), np.array([[1., 5.], [2., 6.], [3., 7.], [4., 8.]]), np.zeros(2),
    ...             np.array([0, 0, 1, 1]), ("A", "B"))
    >>> composite_targets(t, [0, 1], [0, 1]).angles.tolist()  # joint a does A while b does B
    [[1.0, 7.0], [2.0, 8.0]]
    """
    segments = movement_segments(targets.context)
    groups = np.asarray(groups, dtype=np.int64)
    if groups.shape != (len(targets.joints),) or groups.min(initial=0) < 0 or groups.max(initial=0) >= len(parts):
        raise ValueError(f"groups {groups.tolist()} must give each of the {len(targets.joints)} joints one of "
                         f"{len(parts)} groups")
    if not all(0 <= k < len(segments) for k in parts):
        raise ValueError(f"parts {list(parts)} must be movements 0 … {len(segments) - 1}")
    steps = min(segments[parts[g]][1] - segments[parts[g]][0] for g in set(groups.tolist()))
    angles = np.empty((steps, len(targets.joints)))
    initial = np.empty(len(targets.joints))
    for j, g in enumerate(groups):
        start = segments[parts[g]][0]
        angles[:, j] = targets.angles[start:start + steps, j]
        initial[j] = targets.initial[j] if start == 0 else targets.angles[start - 1, j]
    context = np.full(steps, segments[parts[groups[0]]][2], dtype=np.int64)
    return replace(targets, name=f"{targets.name} composite", angles=angles, initial=initial, context=context)


def movement_order(n_movements: int, seed: int) -> list[int]:
    """A permutation of the movements from ``seed`` that is never the original order.

    Parameters
    ----------
    n_movements
        How many movements.
    seed
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    list[int]
        The new order (indices into the movements); rotated by one where the draw gave
        the original order.

    Raises
    ------
    InputError
        With fewer than two movements.
    """
    if n_movements < 2:
        raise InputError("--shuffle-movements", f"the target has {n_movements} movement; nothing to reorder")
    order = np.random.default_rng(seed).permutation(n_movements)
    if np.array_equal(order, np.arange(n_movements)):
        order = np.roll(order, 1)
    return [int(k) for k in order]


def epoch_order(seed: int, epoch: int, n_movements: int) -> list[int]:
    """The movement order of a ``shuffled`` training epoch.

    Parameters
    ----------
    seed
        The run's seed.
    epoch
        The epoch (0-based).
    n_movements
        How many movements.

    Returns
    -------
    list[int]
        A permutation drawn from ``numpy.random.default_rng([seed, epoch])``.

    Examples
    --------
    >>> epoch_order(0, 5, 4) == epoch_order(0, 5, 4)
    True
    """
    return [int(k) for k in np.random.default_rng([seed, epoch]).permutation(n_movements)]


class Curriculum:
    """What each training epoch of a run imitates (the module docstring).

    Parameters
    ----------
    kind
        ``fixed``, ``shuffled`` or ``sequential`` (``run.curriculum``).
    targets
        The run's targets (the trained order).
    seed
        The run's seed (``shuffled``).
    epochs_per_movement
        E (``sequential``; ``run.curriculum_epochs`` after ``config.resolve_curriculum``).
    """

    def __init__(self, kind: str, targets: Targets, seed: int = 0, epochs_per_movement: int | None = None):
        if kind == "sequential" and not epochs_per_movement:
            raise ValueError("the sequential curriculum needs its epochs per movement")
        self.kind, self.targets, self.seed = kind, targets, seed
        self.epochs_per_movement = epochs_per_movement
        self.segments = movement_segments(targets.context)
        self._alone = [reorder_targets(targets, [k]) for k in range(len(self.segments))]

    @property
    def n_movements(self) -> int:
        """The movements of the targets."""
        return len(self.segments)

    def movement_alone(self, k: int) -> Targets:
        """Movement ``k`` alone, from the demonstrator's pose where it begins.

        Parameters
        ----------
        k
            The movement's index in the trained order.

        Returns
        -------
        Targets
            Its steps only.
        """
        return self._alone[k]

    def movement_of(self, epoch: int) -> int:
        """The movement a ``sequential`` epoch shows.

        Parameters
        ----------
        epoch
            The epoch (0-based).

        Returns
        -------
        int
            ``epoch // E``.
        """
        return epoch // self.epochs_per_movement

    def ends_block(self, epoch: int) -> bool:
        """Whether ``epoch`` is the last of a movement's block (``sequential`` only).

        Parameters
        ----------
        epoch
            The epoch (0-based).

        Returns
        -------
        bool
            True after the last epoch of each movement.
        """
        return self.kind == "sequential" and (epoch + 1) % self.epochs_per_movement == 0

    def steps_done(self, epochs: int) -> int:
        """Control steps of the first ``epochs`` training epochs.

        Parameters
        ----------
        epochs
            Epochs done.

        Returns
        -------
        int
            ``epochs × T``, or the steps of the movements shown (``sequential``).
        """
        if self.kind != "sequential":
            return epochs * self.targets.steps
        each = self.epochs_per_movement
        return sum(min(max(epochs - k * each, 0), each) * (e - s) for k, (s, e, _) in enumerate(self.segments))

    def targets_of(self, epoch: int) -> Targets | None:
        """What training epoch ``epoch`` imitates.

        Parameters
        ----------
        epoch
            The epoch (0-based).

        Returns
        -------
        Targets or None
            None for ``fixed`` (the imitator's own targets), the epoch's order for
            ``shuffled``, its movement alone for ``sequential``.
        """
        if self.kind == "shuffled":
            return reorder_targets(self.targets, epoch_order(self.seed, epoch, self.n_movements))
        if self.kind == "sequential":
            return self._alone[self.movement_of(epoch)]
        return None


def movement_errors(imitator: Imitator, curriculum: Curriculum) -> np.ndarray:
    """Every movement imitated alone, learning off, in each of ``FORGETTING_MODES``.

    Parameters
    ----------
    imitator
        The trained imitator; its weights are not changed.
    curriculum
        The run's curriculum (its movements alone).

    Returns
    -------
    numpy.ndarray
        (movements, modes) tracking errors in degrees (mean over steps and joints).
    """
    out = np.empty((curriculum.n_movements, len(FORGETTING_MODES)))
    for k in range(curriculum.n_movements):
        targets = curriculum.movement_alone(k)
        for m, mode in enumerate(FORGETTING_MODES):
            out[k, m] = epoch_mode_numbers(imitator.imitate(mode, targets), targets)["tracking_mae_deg"]
    return out


def _modes(values: np.ndarray) -> dict[str, float]:
    return {mode: float(v) for mode, v in zip(FORGETTING_MODES, values)}


def curriculum_report(curriculum: Curriculum, errors: np.ndarray, experiment: str) -> CurriculumReport:
    """curriculum.json of a finished sequential run.

    Parameters
    ----------
    curriculum
        The run's (sequential) curriculum.
    errors
        (blocks, movements, modes) ``movement_errors`` right after each movement's block.
    experiment
        The experiment's name.

    Returns
    -------
    CurriculumReport
        Per movement its errors right after it was learnt and at the end, and the forgetting;
        the means (forgetting over the movements before the last).
    """
    n, each = curriculum.n_movements, curriculum.epochs_per_movement
    labels = curriculum.targets.labels
    after, end = errors[np.arange(n), np.arange(n)], errors[-1]
    forgetting = end - after
    movements = [CurriculumMovement(label=labels[c], steps=e - s, start=s, first_epoch=k * each,
                                    last_epoch=(k + 1) * each - 1, after_learnt=_modes(after[k]), end=_modes(end[k]),
                                    forgetting=_modes(forgetting[k]))
                 for k, (s, e, c) in enumerate(curriculum.segments)]
    blocks = [CurriculumBlock(movement=k, epoch=(k + 1) * each - 1, errors=[_modes(row) for row in errors[k]])
              for k in range(n)]
    earlier = forgetting[:-1]
    return CurriculumReport(
        experiment=experiment,
        seed=curriculum.seed,
        epochs_per_movement=each,
        modes=list(FORGETTING_MODES),
        movements=movements,
        blocks=blocks,
        mean_after_learnt=_modes(after.mean(axis=0)),
        mean_end=_modes(end.mean(axis=0)),
        mean_forgetting={mode: float(earlier[:, m].mean()) if len(earlier) else None
                         for m, mode in enumerate(FORGETTING_MODES)},
    )
