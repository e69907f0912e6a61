"""The simple baseline for recognition: the movement of the nearest trained posture.

A reviewer who doubts that the modules recognise anything would first try this: label
each step of a demonstration with the movement of the most similar step of the trained
targets, and smooth the labels with the same online filter the architecture uses. It
knows the trained movements' labels (the modules were trained with them too) and nothing
of the modules. Its numbers stand next to the modules' in ``recognition.json``.

Each step t of a demonstration d_0 … d_T (postures scaled to [0, 1]) is described by
where the demonstrator goes and how: f_t = [d_{t+1}, w (d_{t+1} − d_t)], the same two
postures the modules' models see at step t, so it is causal like them. The evidence for
movement c is the squared distance to the nearest trained step of c, relative to the
typical nearest distance of the demonstration,

    ℓ^c_t = −min_{s: c_s = c} |f_t − g_s|² / median_t min_s |f_t − g_s|²,

filtered online with the architecture's switching probability α
(``recognition.filter_log_evidence``). A trained step identical to the demonstration's
step is left out (leave one out): on the run's own targets, in any order, a step is
never its own nearest neighbour, so the baseline is not a lookup of the answer. Its
neighbours one step away are still there — in a held posture they are nearly the same
step — so it is a generous baseline there.

w = 3 and the filter were chosen as the strongest of w ∈ {0, 1, 3, 5, 10} (by the steps'
displacement, in units of the joint range) × {raw nearest label, filtered with α = 0.1 or
0.3} on the shipped runs of five dances (docs/results.md, "Recognition without the
label"): a baseline is meant to be as strong as a reviewer could make it.
"""

from __future__ import annotations

import numpy as np

from .recognition import filter_log_evidence
from .targets import Targets

__all__ = ["VELOCITY_WEIGHT", "nearest_posture_movements", "nearest_posture_responsibilities"]

#: w: the weight of the step's displacement against the posture in the step's features
VELOCITY_WEIGHT = 3.0

#: demonstration steps compared with the whole reference at once (bounds the memory)
_CHUNK = 512


def _features(postures: np.ndarray) -> np.ndarray:
    """f_t = [d_{t+1}, w (d_{t+1} − d_t)] for the T steps of T + 1 postures."""
    return np.hstack([postures[1:], VELOCITY_WEIGHT * (postures[1:] - postures[:-1])])


def nearest_posture_responsibilities(reference: np.ndarray, reference_context: np.ndarray, n_movements: int,
                                     demo: np.ndarray, switch_prob: float) -> np.ndarray:
    """Per step of ``demo``, the filtered responsibility of each trained movement.

    Parameters
    ----------
    reference
        (S + 1, J) the trained postures scaled to [0, 1]: the pose at t = 0, then the targets.
    reference_context
        (S,) the movement (0 … n_movements − 1) of each trained step.
    n_movements
        How many movements the reference names.
    demo
        (T + 1, J) the demonstration's postures, scaled the same way.
    switch_prob
        α of the online filter.

    Returns
    -------
    numpy.ndarray
        (T, n_movements) λ over the trained movements, each row summing to 1; a movement
        with no trained step has λ = 0.

    Raises
    ------
    ValueError
        When the shapes do not match.

    Examples
    --------
    >>> ref = np.array([[0.0], [0.05], [0.1], [0.15], [0.85], [0.9], [0.95], [1.0]])
    >>> ctx = np.array([0, 0, 0, 1, 1, 1, 1])
    >>> nearest_posture_responsibilities(ref, ctx, 2, ref, 0.3).argmax(axis=1).tolist()  # each step without itself
    [0, 0, 0, 1, 1, 1, 1]
    """
    reference, demo = np.asarray(reference, dtype=np.float64), np.asarray(demo, dtype=np.float64)
    reference_context = np.asarray(reference_context)
    if reference.ndim != 2 or demo.ndim != 2 or reference.shape[1] != demo.shape[1]:
        raise ValueError(f"postures {reference.shape} and {demo.shape} are not over the same joints")
    if reference_context.shape != (reference.shape[0] - 1,):
        raise ValueError(f"{reference_context.shape[0]} movement labels for {reference.shape[0] - 1} trained steps")
    if reference_context.size and not (reference_context.min() >= 0 and reference_context.max() < n_movements):
        raise ValueError(f"movement labels must be 0 … {n_movements - 1}")
    order = np.argsort(reference_context, kind="stable")  # the trained steps grouped by movement
    g, f = _features(reference)[order], _features(demo)
    present, starts = np.unique(reference_context[order], return_index=True)
    g_sq = (g * g).sum(1)
    nearest = np.full((f.shape[0], n_movements), np.inf)
    for lo in range(0, f.shape[0], _CHUNK):
        block = f[lo:lo + _CHUNK]
        dist = np.maximum((block * block).sum(1)[:, None] - 2.0 * block @ g.T + g_sq[None, :], 0.0)
        for row, col in np.argwhere(dist <= 1e-12):  # leave one out: not the step itself
            if np.array_equal(block[row], g[col]):
                dist[row, col] = np.inf
        nearest[lo:lo + _CHUNK, present] = np.minimum.reduceat(dist, starts, axis=1)
    closest = nearest.min(axis=1)
    scale = float(np.median(closest[np.isfinite(closest)])) if np.isfinite(closest).any() else 1.0
    evidence = np.where(np.isfinite(nearest), -nearest / max(scale, 1e-12), -1e300)
    return filter_log_evidence(evidence, switch_prob)


def nearest_posture_movements(scale, trained: Targets, demo: Targets, switch_prob: float) -> np.ndarray:
    """The baseline's movement at every step of ``demo``: an index into ``trained.labels``.

    Parameters
    ----------
    scale
        Angles → [0, 1] per joint (``Robot.scale``), over the targets' joints.
    trained
        The trained targets (with their labels).
    demo
        The demonstration, over the same joints.
    switch_prob
        α of the online filter.

    Returns
    -------
    numpy.ndarray
        (T,) int, the most responsible trained movement per step.
    """
    reference = scale(np.vstack([trained.initial[None, :], trained.angles]))
    postures = scale(np.vstack([demo.initial[None, :], demo.angles]))
    return nearest_posture_responsibilities(reference, trained.context, len(trained.labels), postures,
                                            switch_prob).argmax(axis=1)
