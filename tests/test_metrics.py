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


def test_hypotheses_hold_or_not_by_the_thresholds():
    lam = np.eye(4)[CONTEXT] * 0.9 + 0.025
    out = hypothesis_metrics(lam, lam, CONTEXT, np.array(list("YMCA"))[CONTEXT])
    assert out["context_assignment"] == {"Y": 0, "M": 1, "C": 2, "A": 3}
    assert all(out["hypotheses"][h]["holds"] for h in ("H1", "H2", "H3"))
    strict = HypothesisThresholds(h3_spread=0.95)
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
