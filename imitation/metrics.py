"""The thesis' three hypotheses as numbers (SPEC §6), all permutation-free.

Per step t of one epoch we have the winning module w_t = argmax_i λ_t^i, the movement
(context) c_t, the responsibilities λ_t^i and the predictor's priors p_t^i.

H1 — each module owns movements:
    ``nmi_winner_context`` = I(W; C) / ((H(W) + H(C)) / 2), the normalised mutual
    information between winner and context over steps (1: the winners partition the steps
    exactly as the movements do, under any relabelling of modules; 0: independent, e.g. a
    constant winner). ``purity`` = Σ_k max_c |{t: w_t = k, c_t = c}| / T, the share of
    steps whose winner's majority movement is their own.
H2 — λ transitions follow context transitions:
    ``boundary_f1``: the steps where the winner changes matched one-to-one to the steps
    where the context changes, within ±``tolerance`` steps (2 by default); F1 of precision
    (matched / winner changes) and recall (matched / context changes).
H3 — the predictor reflects the context:
    ``nmi_prior_context`` = NMI(argmax_i p_t^i, c_t), the normalised mutual information of
    the predictors' favourite module and the movement (1: each movement has its own
    favourite; 0: one module is favoured everywhere, the collapse of the 2006 scheme, or
    the favourite ignores the movement); ``rp_context_spread``: per module, the maximum
    over movements minus the minimum over movements of its mean p, averaged over modules
    (0: p ignores the context), so that differences too small to matter do not count.
    H3 holds when both reach their thresholds. ``rp_lambda_corr``, the Pearson
    correlation of p_t^i with λ_t^i over all steps and modules, is reported beside them
    but is no test of H3: a predictor that copies a collapsed λ has it as high (≥ 0.998)
    as one that follows the movements. Neither is the correlation ratio η² of p over
    the movements (between-movement variance / total variance): it is blind to scale, so
    the tiny variations of a collapsed p (s.d. 0.001) give 0.3–0.8 (docs/results.md,
    "The hypotheses as numbers").

Who carries the skill (``mode_numbers``, one action-generation epoch in a test mode):
    ``tracking_mae_deg`` / ``tracking_max_deg``: mean / largest |θ'_t − θ_{t+1}| over steps and
    joints, in degrees; ``feedback_share`` = Σ_t Σ_j |u_fb,t,j| / Σ_t Σ_j |u_t,j|, the part of
    the command the feedback controller supplied (0 with K = 0, 1 for the controller alone).
    ``tuned_feedback``: the same numbers with K tuned, the K of ``FEEDBACK_GAINS`` that
    tracks best, with the modules on or off, so that the imitator and the feedback
    controller alone get the same tuning budget.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # for the hints only: the numbers need neither
    from .architecture import Imitator
    from .targets import Targets

__all__ = [
    "FEEDBACK_GAINS",
    "HypothesisThresholds",
    "boundary_f1",
    "change_points",
    "context_assignment",
    "detail_hypotheses",
    "epoch_mode_numbers",
    "hypothesis_metrics",
    "mode_numbers",
    "nmi",
    "nmi_prior_context",
    "p_controller_angles",
    "purity",
    "rp_context_spread",
    "rp_lambda_corr",
    "tuned_feedback",
    "tuned_ratio",
]

#: the grid of K (1/s) a tuned feedback controller chooses from (``tuned_feedback``)
FEEDBACK_GAINS: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0, 25.0, 30.0, 40.0, 50.0)


@dataclass(frozen=True)
class HypothesisThresholds:
    """When a hypothesis counts as holding (the config's ``[hypotheses]`` table)."""

    h1_nmi: float = 0.8  # H1 holds when nmi_winner_context >= this
    h2_boundary_f1: float = 0.8  # H2 holds when boundary_f1 >= this
    h3_nmi: float = 0.8  # H3 holds when nmi_prior_context >= this ...
    h3_spread: float = 0.3  # ... and rp_context_spread >= this
    h3_corr: float = 0.8  # no test: kept so that the config.toml of runs that tested corr(p, λ) still loads
    boundary_tolerance: int = 2  # steps within which a winner change matches a context change


def _codes(labels) -> np.ndarray:
    _, codes = np.unique(np.asarray(labels), return_inverse=True)
    return codes.ravel()


def _entropy(counts: np.ndarray) -> float:
    p = counts[counts > 0] / counts.sum()
    return float(-(p * np.log(p)).sum())


def nmi(a, b) -> float:
    """Normalised mutual information of two labelings (arithmetic-mean normalisation).

    Parameters
    ----------
    a, b
        Labels per step (any hashable values), the same length.

    Returns
    -------
    float
        1 for identical partitions (under any relabelling), 0 when either labeling is
        constant while the other is not, or when they are independent; NaN when empty.

    Raises
    ------
    ValueError
        When the lengths differ.
    """
    a, b = _codes(a), _codes(b)
    if a.size != b.size:
        raise ValueError("labelings must have the same length")
    if a.size == 0:
        return float("nan")
    joint = np.zeros((a.max() + 1, b.max() + 1))
    np.add.at(joint, (a, b), 1.0)
    ha, hb = _entropy(joint.sum(axis=1)), _entropy(joint.sum(axis=0))
    if ha == 0.0 and hb == 0.0:
        return 1.0
    if ha == 0.0 or hb == 0.0:
        return 0.0
    pj = joint / joint.sum()
    pa, pb = pj.sum(axis=1, keepdims=True), pj.sum(axis=0, keepdims=True)
    nz = pj > 0
    mi = float((pj[nz] * np.log(pj[nz] / (pa @ pb)[nz])).sum())
    return float(np.clip(mi / ((ha + hb) / 2.0), 0.0, 1.0))


def purity(winner, context) -> float:
    """Share of steps whose winner's majority context is their own context.

    Parameters
    ----------
    winner, context
        The winning module and the context per step.

    Returns
    -------
    float
        In [0, 1]; NaN when empty.
    """
    w, c = _codes(winner), _codes(context)
    if w.size == 0:
        return float("nan")
    joint = np.zeros((w.max() + 1, c.max() + 1))
    np.add.at(joint, (w, c), 1.0)
    return float(joint.max(axis=1).sum() / w.size)


def change_points(labels) -> np.ndarray:
    """Steps t ≥ 1 where the label differs from the step before.

    Parameters
    ----------
    labels
        A label per step.

    Returns
    -------
    numpy.ndarray
        The step indices, ascending.
    """
    x = np.asarray(labels)
    return np.flatnonzero(x[1:] != x[:-1]) + 1


def boundary_f1(winner, context, tolerance: int = 2) -> float:
    """F1 of winner changes matched one-to-one to context changes within ±tolerance steps.

    Matching is optimal (an assignment minimising the number of unmatched changes).

    Parameters
    ----------
    winner, context
        The winning module and the context per step.
    tolerance
        Steps within which a winner change matches a context change.

    Returns
    -------
    float
        In [0, 1]: 1 when neither changes, 0 when one side changes and the other not.
    """
    bw, bc = change_points(winner), change_points(context)
    if bw.size == 0 and bc.size == 0:
        return 1.0
    if bw.size == 0 or bc.size == 0:
        return 0.0
    dist = np.abs(bw[:, None] - bc[None, :])
    cost = np.where(dist <= tolerance, dist / (tolerance + 1.0), 1e6)
    from scipy.optimize import linear_sum_assignment  # lazy import: scipy.optimize takes 0.7 s

    rows, cols = linear_sum_assignment(cost)
    matched = int((dist[rows, cols] <= tolerance).sum())
    if matched == 0:
        return 0.0
    precision, recall = matched / bw.size, matched / bc.size
    return 2 * precision * recall / (precision + recall)


def rp_lambda_corr(p: np.ndarray, lam: np.ndarray) -> float:
    """Pearson correlation of priors and responsibilities over steps × modules.

    Parameters
    ----------
    p, lam
        (steps, modules) priors p and responsibilities λ.

    Returns
    -------
    float
        The correlation; NaN when either is constant or there are fewer than 2 values.
    """
    x, y = np.asarray(p, dtype=float).ravel(), np.asarray(lam, dtype=float).ravel()
    if x.size < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def nmi_prior_context(p: np.ndarray, context) -> float:
    """NMI of the predictors' favourite module argmax_i p_t^i and the context over the steps.

    Parameters
    ----------
    p
        (steps, modules) priors.
    context
        The context per step.

    Returns
    -------
    float
        1 when each context has its own favourite module at all of its steps, 0 when one
        module is favoured at every step (a collapsed predictor) or the favourite is
        independent of the context.

    Examples
    --------
    >>> context = np.array([0, 0, 1, 1])
    >>> nmi_prior_context(np.array([[0.9, 0.1], [0.8, 0.2], [0.1, 0.9], [0.3, 0.6]]), context)
    1.0
    >>> nmi_prior_context(np.array([[0.99, 0.01]] * 4), context)  # one module favoured everywhere
    0.0
    """
    return nmi(np.asarray(p, dtype=float).argmax(axis=1), context)


def rp_context_spread(p: np.ndarray, context) -> float:
    """Per module the max − min over contexts of its mean prior, averaged over modules.

    Parameters
    ----------
    p
        (steps, modules) priors.
    context
        The context per step.

    Returns
    -------
    float
        0 when p ignores the context, up to 1.
    """
    p = np.asarray(p, dtype=float)
    c = _codes(context)
    means = np.stack([p[c == k].mean(axis=0) for k in range(c.max() + 1)])  # (contexts, modules)
    return float((means.max(axis=0) - means.min(axis=0)).mean())


def context_assignment(winner, context_labels) -> dict[str, int]:
    """For each context, the module winning most of its steps.

    Parameters
    ----------
    winner
        The winning module per step.
    context_labels
        The context's label per step.

    Returns
    -------
    dict[str, int]
        Label → module, labels in order of first appearance.
    """
    w = np.asarray(winner)
    labels = [str(x) for x in np.asarray(context_labels)]
    out: dict[str, int] = {}
    for label in dict.fromkeys(labels):
        mask = np.array([x == label for x in labels])
        out[label] = int(np.bincount(w[mask]).argmax())
    return out


def hypothesis_metrics(
    lam: np.ndarray,
    p: np.ndarray,
    context,
    context_labels=None,
    thresholds: HypothesisThresholds = HypothesisThresholds(),
) -> dict:
    """Every hypothesis number of one epoch, and whether each hypothesis holds.

    Parameters
    ----------
    lam, p
        (steps, modules) responsibilities λ and priors p.
    context
        The movement per step (index or label).
    context_labels
        Names of the movements per step for ``context_assignment`` (default ``context``).
    thresholds
        When a hypothesis holds.

    Returns
    -------
    dict
        ``nmi_winner_context``, ``purity``, ``boundary_f1``, ``nmi_prior_context``,
        ``rp_context_spread``, ``rp_lambda_corr``, ``context_assignment`` and
        ``hypotheses`` (H1, H2, H3: value, threshold, holds) — the fields of
        ``rundir.EpochHypotheses``.
    """
    lam = np.asarray(lam, dtype=float)
    winner = lam.argmax(axis=1)
    context = np.asarray(context)
    labels = context if context_labels is None else np.asarray(context_labels)
    values = {
        "nmi_winner_context": nmi(winner, context),
        "purity": purity(winner, context),
        "boundary_f1": boundary_f1(winner, context, thresholds.boundary_tolerance),
        "nmi_prior_context": nmi_prior_context(p, context),
        "rp_lambda_corr": rp_lambda_corr(p, lam),
        "rp_context_spread": rp_context_spread(p, context),
        "context_assignment": context_assignment(winner, labels),
    }
    prior, spread = values["nmi_prior_context"], values["rp_context_spread"]
    values["hypotheses"] = {
        "H1": {"value": values["nmi_winner_context"], "threshold": thresholds.h1_nmi,
               "holds": bool(values["nmi_winner_context"] >= thresholds.h1_nmi)},
        "H2": {"value": values["boundary_f1"], "threshold": thresholds.h2_boundary_f1,
               "holds": bool(values["boundary_f1"] >= thresholds.h2_boundary_f1)},
        "H3": {"value": {"nmi_prior_context": prior, "rp_context_spread": spread},
               "threshold": {"nmi_prior_context": thresholds.h3_nmi, "rp_context_spread": thresholds.h3_spread},
               "holds": bool(prior >= thresholds.h3_nmi and spread >= thresholds.h3_spread)},
    }
    return values


def detail_hypotheses(detail, n_modules: int, thresholds: HypothesisThresholds = HypothesisThresholds()) -> dict:
    """``hypothesis_metrics`` of one epoch's detail table.

    Parameters
    ----------
    detail
        The table (pandas or pyarrow; ``trainer.DETAIL_DOC``).
    n_modules
        Modules of the architecture.
    thresholds
        When a hypothesis holds.

    Returns
    -------
    dict
        As ``hypothesis_metrics``.
    """
    table = detail.to_pandas() if hasattr(detail, "to_pandas") else detail
    lam = np.stack([table[f"m{i}_lambda"].to_numpy() for i in range(n_modules)], axis=1)
    p = np.stack([table[f"m{i}_p"].to_numpy() for i in range(n_modules)], axis=1)
    return hypothesis_metrics(lam, p, table["context"].to_numpy(), table["context_label"].to_numpy(), thresholds)


def mode_numbers(lam: np.ndarray, context, targets_rad: np.ndarray, reached_rad: np.ndarray, u_fb: np.ndarray,
                 u: np.ndarray, tolerance: int = 2) -> dict:
    """The numbers of one action-generation epoch in a test mode (``rundir.ModeNumbers``).

    Parameters
    ----------
    lam
        (T, n) responsibilities λ_t.
    context
        (T,) the true movement per step (whatever the predictors were given).
    targets_rad, reached_rad
        (T, J) the targets θ'_t and the angles reached θ_{t+1}, in radians.
    u_fb, u
        (T, J) the feedback part u_fb,t of each command and the command u_t (rad/s).
    tolerance
        Steps within which a winner change matches a movement change.

    Returns
    -------
    dict
        ``tracking_mae_deg``, ``tracking_max_deg``, ``feedback_share``,
        ``nmi_winner_context``, ``boundary_f1`` and ``transitions`` (counting the first).

    Examples
    --------
    >>> lam = np.array([[1.0, 0.0], [0.0, 1.0]])
    >>> u = np.array([[1.0], [1.0]])
    >>> m = mode_numbers(lam, [0, 1], np.zeros((2, 1)), np.zeros((2, 1)), 0.25 * u, u)
    >>> m["feedback_share"], m["nmi_winner_context"], m["transitions"]
    (0.25, 1.0, 2)
    """
    winner = np.asarray(lam).argmax(axis=1)
    error = np.degrees(np.abs(np.asarray(targets_rad) - np.asarray(reached_rad)))
    total = float(np.abs(u).sum())
    return {
        "tracking_mae_deg": float(error.mean()),
        "tracking_max_deg": float(error.max()),
        "feedback_share": float(np.abs(u_fb).sum()) / total if total > 0 else 0.0,
        "nmi_winner_context": nmi(winner, context),
        "boundary_f1": boundary_f1(winner, context, tolerance),
        "transitions": 1 + int(np.count_nonzero(winner[1:] != winner[:-1])),
    }


def epoch_mode_numbers(log, targets, tolerance: int = 2) -> dict:
    """``mode_numbers`` of an ``architecture.EpochLog`` against the targets it imitated.

    Parameters
    ----------
    log
        The epoch (``Imitator.imitate``): its ``lam``, ``theta``, ``u_fb`` and ``u``.
    targets
        The ``targets.Targets`` of the epoch (angles and true movement per step).
    tolerance
        Steps within which a winner change matches a movement change.

    Returns
    -------
    dict
        As ``mode_numbers``.
    """
    return mode_numbers(log.lam, targets.context, targets.angles, log.theta[1:], log.u_fb[:-1], log.u, tolerance)


def tuned_ratio(tuned_deg: float, alone_deg: float) -> float | None:
    """The imitator's tracking error with its best K over the feedback controller's alone with its own.

    Parameters
    ----------
    tuned_deg, alone_deg
        The two tracking errors of ``tuned_feedback`` (modules on, off).

    Returns
    -------
    float or None
        Their ratio; None where the controller alone tracks exactly.

    Examples
    --------
    >>> tuned_ratio(0.25, 1.0)
    0.25
    """
    return tuned_deg / alone_deg if alone_deg > 0 else None


def tuned_feedback(imitator: Imitator, targets: Targets | None, feedforward: bool,
                   tolerance: int = 2) -> tuple[float, dict]:
    """The K of ``FEEDBACK_GAINS`` that tracks best, and the numbers of its epoch.

    One action-generation epoch (learning off) per K; the smallest mean tracking error
    wins (the smaller K on a tie). The weights do not change.

    Parameters
    ----------
    imitator
        The ``architecture.Imitator`` (trained or not: with ``feedforward`` off the
        weights do not act).
    targets
        The ``targets.Targets`` to imitate (None: the imitator's own).
    feedforward
        True: the modules act beside the feedback controller (the imitator with K tuned);
        False: the feedback controller alone (the tuned feedback-only baseline).
    tolerance
        Steps within which a winner change matches a movement change.

    Returns
    -------
    tuple[float, dict]
        The chosen K (1/s) and ``epoch_mode_numbers`` of its epoch.
    """
    targets = imitator.targets if targets is None else targets
    numbers = {gain: epoch_mode_numbers(imitator.epoch(learn=False, feedforward=feedforward, feedback_gain=gain,
                                                       targets=targets), targets, tolerance)
               for gain in FEEDBACK_GAINS}
    best = min(FEEDBACK_GAINS, key=lambda gain: numbers[gain]["tracking_mae_deg"])
    return best, numbers[best]


def p_controller_angles(targets: Targets, robot, limit: float) -> np.ndarray:
    """The zero-lag P controller's epoch, u_t = clip((θ'_t − θ_t)/Δt, ±limit): the angles θ_{t+1}.

    The strongest controller without learning a reviewer would try: it sees the state it
    acts on (no one-step lag) and asks for the whole remaining step at once.

    Parameters
    ----------
    targets
        The sequence to track, from its ``initial`` pose.
    robot
        A ``sim.robot.Robot`` over the targets' joints; it is reset and stepped.
    limit
        The command's bound (rad/s), M of the architecture.

    Returns
    -------
    numpy.ndarray
        (T, J) the angles reached after every step.
    """
    theta = robot.reset(targets.initial)
    reached = np.zeros_like(targets.angles)
    for t, target in enumerate(targets.angles):
        theta = robot.step(np.clip((target - theta) / robot.control_dt, -limit, limit))
        reached[t] = theta
    return reached
