"""The hypothesis metrics on hand-made sequences where the answer is known."""

import numpy as np
import pandas as pd
import pytest

from imitation.metrics import (
    HypothesisThresholds,
    boundary_f1,
    context_assignment,
    detail_hypotheses,
    hypothesis_metrics,
    nmi,
    nmi_prior_context,
    purity,
    rp_context_spread,
    rp_lambda_corr,
)

CONTEXT = np.repeat([0, 1, 2, 3], 36)


def test_perfect_partition_under_any_relabelling_gives_nmi_one():
    for perm in ([0, 1, 2, 3], [3, 1, 0, 2], [2, 3, 1, 0]):
        winner = np.array(perm)[CONTEXT]
        assert nmi(winner, CONTEXT) == pytest.approx(1.0)
        assert purity(winner, CONTEXT) == pytest.approx(1.0)
        assert boundary_f1(winner, CONTEXT) == pytest.approx(1.0)


def test_constant_winner_gives_nmi_zero_and_low_purity():
    winner = np.zeros_like(CONTEXT)
    assert nmi(winner, CONTEXT) == 0.0
    assert purity(winner, CONTEXT) == pytest.approx(0.25)
    assert boundary_f1(winner, CONTEXT) == 0.0


def test_independent_labelings_give_small_nmi():
    rng = np.random.default_rng(0)
    winner = rng.integers(0, 4, 5000)
    context = rng.integers(0, 4, 5000)
    assert nmi(winner, context) < 0.01


def test_two_modules_for_four_movements_share_information():
    winner = np.array([0, 0, 1, 1])[CONTEXT]  # each module owns two whole movements
    assert 0.5 < nmi(winner, CONTEXT) < 1.0
    assert purity(winner, CONTEXT) == pytest.approx(0.5)


def test_boundary_f1_tolerance_and_extra_switches():
    shifted = np.repeat([0, 1, 2, 3], [38, 36, 36, 34])  # every switch 2 steps late
    assert boundary_f1(shifted, CONTEXT, tolerance=2) == pytest.approx(1.0)
    assert boundary_f1(shifted, CONTEXT, tolerance=1) == 0.0
    flicker = np.array([0, 1, 2, 3])[CONTEXT]
    flicker[10] = 3  # two extra changes (into and out of the blip): precision 3/5, recall 1
    assert boundary_f1(flicker, CONTEXT) == pytest.approx(2 * 0.6 * 1 / 1.6)
    assert boundary_f1(np.zeros(10), np.zeros(10)) == 1.0


def test_predictor_numbers():
    lam = np.eye(4)[CONTEXT]
    p_follows = 0.1 + 0.8 * lam
    assert rp_lambda_corr(p_follows, lam) == pytest.approx(1.0)
    assert rp_context_spread(p_follows, CONTEXT) == pytest.approx(0.8)
    p_stuck = np.full_like(lam, 0.97)  # the thesis' finding: high everywhere
    assert np.isnan(rp_lambda_corr(p_stuck, lam))
    assert rp_context_spread(p_stuck, CONTEXT) == 0.0
    assert nmi_prior_context(p_follows, CONTEXT) == pytest.approx(1.0)


def test_h3_tells_a_collapsed_predictor_from_one_that_follows_the_context():
    """corr(p, λ) is as high for a p that copies a collapsed λ as for a split one; NMI(argmax p, c) is not."""
    rng = np.random.default_rng(1)
    split = np.eye(4)[CONTEXT] * 0.96 + 0.01
    collapsed = np.tile([0.97, 0.01, 0.01, 0.01], (CONTEXT.size, 1))
    collapsed[:, 0] += 0.001 * CONTEXT  # tiny context-locked variations of the favourite
    collapsed[:, 1:] += 0.0005 * rng.random((CONTEXT.size, 3))
    for p in (split, collapsed):
        assert rp_lambda_corr(p, p) == pytest.approx(1.0)  # p = λ: corr cannot tell them apart
    assert nmi_prior_context(split, CONTEXT) == pytest.approx(1.0)
    assert nmi_prior_context(collapsed, CONTEXT) == 0.0
    held = [hypothesis_metrics(p, p, CONTEXT)["hypotheses"]["H3"] for p in (split, collapsed)]
    assert [h["holds"] for h in held] == [True, False]
    assert held[0]["value"] == {"nmi_prior_context": pytest.approx(1.0), "rp_context_spread": pytest.approx(0.96)}
    assert held[0]["threshold"] == {"nmi_prior_context": 0.8, "rp_context_spread": 0.3}
    # a favourite that follows the context by differences too small to matter fails the spread
    faint = 0.25 + 1e-4 * np.eye(4)[CONTEXT]
    out = hypothesis_metrics(faint, faint, CONTEXT)
    assert out["nmi_prior_context"] == pytest.approx(1.0) and out["hypotheses"]["H3"]["holds"] is False


def test_hypotheses_hold_or_not_by_the_thresholds():
    lam = np.eye(4)[CONTEXT] * 0.9 + 0.025
    out = hypothesis_metrics(lam, lam, CONTEXT, np.array(list("YMCA"))[CONTEXT])
    assert out["context_assignment"] == {"Y": 0, "M": 1, "C": 2, "A": 3}
    assert all(out["hypotheses"][h]["holds"] for h in ("H1", "H2", "H3"))
    for strict in (HypothesisThresholds(h3_spread=0.95), HypothesisThresholds(h3_nmi=1.01)):
        out = hypothesis_metrics(lam, lam, CONTEXT, thresholds=strict)
        assert out["hypotheses"]["H3"]["holds"] is False and out["hypotheses"]["H1"]["holds"] is True


def test_context_assignment_majority_and_detail_table():
    winner = np.array([2, 0, 0, 1])[CONTEXT]
    winner[:5] = 1  # a short transient does not change the majority
    labels = np.array(list("YMCA"))[CONTEXT]
    assert context_assignment(winner, labels) == {"Y": 2, "M": 0, "C": 0, "A": 1}
    lam = np.eye(3)[winner]
    table = pd.DataFrame({"context": CONTEXT, "context_label": labels,
                          **{f"m{i}_lambda": lam[:, i] for i in range(3)},
                          **{f"m{i}_p": np.full(len(CONTEXT), 1 / 3) for i in range(3)}})
    out = detail_hypotheses(table, 3)
    assert out["purity"] == pytest.approx(0.75 - 5 / 144)
    assert out["rp_context_spread"] == 0.0
