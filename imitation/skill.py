"""Which module performs each movement best: the skill behind recognition.

Recognition from the modules' own models (``imitation.recognition``) can give a movement
to its owner — the module that won it in training — only where the owner's models fit it
better than the others'. Whether the owner also *performs* it better is a question of
skill, not of recognition, and this module measures it: each movement performed by each
module in turn, the others by their owners, with the feedback controller off (K = 0: the
inverse models alone) and no label (the predictors see the constant input and the priors
are fixed one-hot, so λ_t is exactly the chosen module at every step of the movement).
Every movement starts from where the dance, performed by its owners, brings the robot.

A module that performs another's movement better than its owner does shows where the
modules have split the label without splitting the skill; there the models' recognition
follows the skill (the tennis arms' follow-through, docs/results.md).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .architecture import Imitator
from .targets import Targets

__all__ = ["MODE", "movement_skill"]

#: How the numbers are measured, as ``recognition.json`` says it.
MODE = ("each movement performed by each module in turn, every other movement by its owner; "
        "feedforward (K = 0), no label (constant context, priors one-hot); mean |θ' − θ| over the movement's steps and joints (°)")


def movement_skill(imitator: Imitator, demo: Targets, owners: Mapping[str, int]) -> dict | None:
    """Each movement of ``demo`` performed by each module in turn (module docstring).

    Parameters
    ----------
    imitator
        The trained architecture; its weights are not changed.
    demo
        The demonstration performed (the run's targets, reordered, or another performance
        over the same joints); its contexts say which steps belong to which movement.
    owners
        Movement → the module that won it in training (summary.json's assignment).

    Returns
    -------
    dict or None
        ``movements`` (those of ``demo`` with an owner, in the order of ``demo.labels``),
        ``owner`` and ``best_module`` per movement, ``tracking_deg`` (per movement, one error
        per module), ``owner_best`` (how many movements their owner performs best) and
        ``mode``; None where no movement of ``demo`` has an owner.

    Examples
    --------
    >>> skill = movement_skill(run.imitator, run.targets, run.files.training_assignment())  # doctest: +SKIP
    >>> skill["owner_best"], len(skill["movements"])  # doctest: +SKIP
    (2, 2)
    """
    n = imitator.spec.n_modules
    context = np.asarray(demo.context)
    scored = [c for c, label in enumerate(demo.labels) if label in owners and np.any(context == c)]
    if not scored or n < 2:
        return None
    if any(not 0 <= owners[demo.labels[c]] < n for c in scored):
        raise ValueError(f"an owner outside the {n} modules: {dict(owners)}")
    owned = np.full((demo.steps, n), 1.0 / n)  # steps of no movement or of one without an owner: no preference
    for c in scored:
        owned[context == c] = np.eye(n)[owners[demo.labels[c]]]
    constant = imitator.constant_context(demo)
    errors = np.empty((len(scored), n))
    for row, c in enumerate(scored):
        steps = context == c
        for i in range(n):
            prior = owned.copy()
            prior[steps] = np.eye(n)[i]
            log = imitator.epoch(learn=False, feedback_gain=0.0, prior=prior, context=constant, targets=demo)
            errors[row, i] = np.degrees(np.abs(log.theta[1:][steps] - demo.angles[steps])).mean()
    owner = [int(owners[demo.labels[c]]) for c in scored]
    best = errors.argmin(axis=1)
    return {
        "mode": MODE,
        "movements": [demo.labels[c] for c in scored],
        "owner": owner,
        "best_module": [int(b) for b in best],
        "tracking_deg": [[float(v) for v in row] for row in errors],
        "owner_best": int(sum(int(b) == o for b, o in zip(best, owner))),
    }
