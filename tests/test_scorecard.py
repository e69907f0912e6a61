"""`dance scorecard`: issue 13's targets on one experiment, from real trainings and recognitions."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from _helpers import cli, make_ymca_angles

from dance.core.errors import InputError
from imitation.config import load_config
from imitation.scorecard import THRESHOLDS, scorecard, scorecard_items
from imitation.targets import load_targets


@pytest.fixture(scope="module")
def card(tmp_path_factory):
    out = tmp_path_factory.mktemp("scorecard")
    return scorecard("ks", seeds=1, epochs=2, out=out, progress=False)


def test_every_target_is_scored_beside_its_baseline(card):
    report = json.loads((card.dir / "scorecard.json").read_text())
    cells = {c["target"]: c for c in report["cells"]}
    assert len(cells) == 10 and report["seeds"] == 1
    for order in ("trained", "reordered"):
        nmi = cells[f"recognition without the label ({order}): NMI"]
        recognised = json.loads((card.dir / "recognition" / "anneal-s0" / order / "recognition.json").read_text())
        assert nmi["value"] == pytest.approx(recognised["nmi_winner_context"])
        assert nmi["baseline"] == pytest.approx(recognised["baseline"]["nmi_winner_context"])
        assert nmi["met"] == (nmi["value"] >= THRESHOLDS["nmi"])
    rows = pd.read_csv(card.dir / "compare.csv")
    assert len(rows) == 5 and set(rows["seed"]) == {0}
    tracking = cells["reordered tracking, feedback off (°)"]
    one = rows[rows["item"] == report["items"]["one_module"]]["tracking_shuffled_feedforward_deg"].item()
    assert tracking["baseline"] == pytest.approx(one) and tracking["met"] == (tracking["value"] <= one)
    for mode in ("on", "off"):
        forgetting = cells[f"forgetting in sequence, feedback {mode} (°)"]
        assert forgetting["met"] == (forgetting["value"] <= THRESHOLDS["forgetting_ratio"] * forgetting["baseline"])
    control = cells["constant-context control: NMI(winner, movement), the largest of the seeds"]
    constant = rows[rows["item"] == report["items"]["control"]]
    assert "targets.context=constant" in constant["settings"].item()
    assert control["value"] == pytest.approx(constant["nmi_winner_context"].max())
    table = (card.dir / "scorecard.md").read_text()
    assert table.count("\n| ") == 11 and ("✓" in table or "✗" in table)


def _performance(path):
    """Ks as another performance: its scripted targets written as `dance angles` writes a capture's."""
    targets = load_targets(load_config("ks"))
    table = pd.DataFrame(targets.angles, columns=list(targets.joints))
    table.insert(0, "step", range(targets.steps))
    table.insert(0, "time", table["step"] * 0.05)
    table["context"] = [targets.labels[c] for c in targets.context]
    table.to_csv(path, index=False)
    return path


def test_a_rerun_trains_nothing_scores_the_same_and_watches_other_performances(card, tmp_path):
    again = scorecard("ks", seeds=1, epochs=2, out=card.dir, progress=False)
    assert again.comparison.ran == 0 and again.comparison.skipped == 5
    assert [c.value for c in again.cells] == [c.value for c in card.cells]
    other = _performance(tmp_path / "take2.angles.csv")
    watched = scorecard("ks", seeds=1, epochs=2, out=card.dir, performances=[other], progress=False)
    assert watched.comparison.ran == 0 and len(watched.cells) == 13
    cell = next(c for c in watched.cells if c.target == f"recognition without the label (performance 1: {other}): NMI")
    recognised = json.loads((card.dir / "recognition" / "anneal-s0" / "performance-1" / "recognition.json").read_text())
    assert cell.value == pytest.approx(recognised["nmi_winner_context"]) and recognised["steps"] == 120
    bad = tmp_path / "legs.angles.csv"
    pd.read_csv(other).drop(columns=["r_shoulder_x"]).to_csv(bad, index=False)
    with pytest.raises(InputError, match="missing joint column"):
        scorecard("ks", seeds=1, epochs=2, out=tmp_path / "never", performances=[bad], progress=False)
    assert not (tmp_path / "never").exists()


def test_one_movement_cannot_be_scored(tmp_path):
    csv = make_ymca_angles(tmp_path)
    angles = pd.read_csv(csv)
    angles["context"] = "Y"
    angles.to_csv(csv, index=False)
    with pytest.raises(InputError, match=r"the targets hold 1 movement\(s\); a scorecard needs at least two"):
        scorecard_items("ymca", [f"targets.path={csv}"])
    code, err = cli("scorecard", "no-such-experiment")
    assert code == 2 and err.startswith("error: unknown experiment 'no-such-experiment'")
