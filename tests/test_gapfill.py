"""Gap filling no worse than the best of three baselines on gaps cut into a real capture.

The baselines are those of ``bench/gapfill.py`` (which measures all lengths on several
captures): linear interpolation, a cubic spline through the marker's whole trajectory, and
PCA regression on the other markers (Gløersen & Federolf 2016).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from mocap.cleaning import fill_gaps
from mocap.formats import read_recording
from mocap.markers import MarkerTable
from mocap.synth import synthesize_ymca


def _linear(pos: np.ndarray, m: int, frames: np.ndarray) -> np.ndarray:
    ok = np.flatnonzero(np.isfinite(pos[:, m, 0]))
    return np.stack([np.interp(frames, ok, pos[ok, m, d]) for d in range(3)], axis=1)


def _cubic(pos: np.ndarray, m: int, frames: np.ndarray) -> np.ndarray:
    ok = np.flatnonzero(np.isfinite(pos[:, m, 0]))
    return CubicSpline(ok, pos[ok, m])(frames)


def _pca(pos: np.ndarray, m: int, frames: np.ndarray, n_pc: int = 20) -> np.ndarray:
    flat = pos.reshape(len(pos), -1)
    train = flat[np.isfinite(flat).all(axis=1)]
    mu = train.mean(axis=0)
    v = np.linalg.svd(train - mu, full_matrices=False)[2][:n_pc].T
    out = []
    for row in flat[frames]:
        obs = np.isfinite(row)
        scores = np.linalg.lstsq(v[obs], row[obs] - mu[obs], rcond=None)[0]
        out.append((mu + v @ scores)[3 * m:3 * m + 3])
    return np.array(out)


@pytest.mark.parametrize("length_s", [0.1, 1.0])
def test_tennis_fill_no_worse_than_the_best_baseline(shared_data, length_s):
    full = read_recording(shared_data / "kinematics_tennis_serve.c3d")
    rng = np.random.default_rng(4)
    L = int(round(length_s * full.frequency))
    errors: dict[str, list[np.ndarray]] = {k: [] for k in ("product", "linear", "cubic", "pca")}
    for _ in range(3):  # two markers at a time lose the same stretch
        pair = rng.choice(full.n_markers, 2, replace=False)
        a = int(rng.integers(15, full.n_frames - 15 - L))
        pos = full.positions.copy()
        pos[a:a + L, pair] = np.nan
        table = MarkerTable(pos, list(full.names), full.frequency)
        filled, _ = fill_gaps(table, max_gap=length_s + 1e-6)
        frames = np.arange(a, a + L)
        for m in pair:
            truth = full.positions[frames, m]
            for k, guess in (("product", filled.positions[frames, m]), ("linear", _linear(pos, m, frames)),
                             ("cubic", _cubic(pos, m, frames)), ("pca", _pca(pos, m, frames))):
                errors[k].append(np.linalg.norm(guess - truth, axis=1))
    mean = {k: float(np.concatenate(v).mean()) for k, v in errors.items()}
    best = min(mean[k] for k in ("linear", "cubic", "pca"))
    assert mean["product"] <= best, mean


def test_short_gaps_in_a_real_capture_no_worse_than_the_cubic_spline(shared_data):
    """0.1 s gaps (5 frames at 50 Hz) in six markers of the tennis serve: the fills the
    per-gap validation picks are together no worse than the cubic spline through each
    marker's whole trajectory (the baseline that wins most short gaps), and each gap's
    record names its fill and the error that fill measured on the marker's own data."""
    full = read_recording(shared_data / "kinematics_tennis_serve.c3d")
    rng = np.random.default_rng(0)
    L = int(round(0.1 * full.frequency))
    pos = full.positions.copy()
    cuts = [(int(m), int(rng.integers(L + 20, full.n_frames - 2 * L - 20))) for m in rng.choice(full.n_markers, 6, replace=False)]
    for m, a in cuts:
        pos[a:a + L, m] = np.nan
    filled, gaps = fill_gaps(MarkerTable(pos, list(full.names), full.frequency), max_gap=0.2)
    product, cubic = [], []
    for m, a in cuts:
        frames = np.arange(a, a + L)
        truth = full.positions[frames, m]
        product.append(np.linalg.norm(filled.positions[frames, m] - truth, axis=1))
        cubic.append(np.linalg.norm(_cubic(pos, m, frames) - truth, axis=1))
    assert np.concatenate(product).mean() <= np.concatenate(cubic).mean()
    assert len(gaps) == 6
    for g in gaps:
        assert g.fill.split("+")[0].removesuffix("-bones") in ("linear", "quintic", "cubic", "donor", "room", "pca"), g
        assert g.expected_mm is not None and 0 < g.expected_mm < 10, g
        assert (g.method == "spline") == (g.fill in ("linear", "quintic", "cubic")), g


def test_a_wrist_gap_keeps_the_forearm_length():
    """1 s gaps of a wrist (with a knee) in the synthetic YMCA dance, one marker per
    segment: no donor set carries the wrist, but its elbow stays a forearm's length away.
    The fill chosen is held to that distance (``-bones``): the filled wrist keeps the
    forearm's length within its usual wobble and beats PCA regression on the others."""
    _, truth = synthesize_ymca(seed=0)
    names = [c[:-2] for c in truth.columns if c.endswith(" X")]
    pos = np.stack([truth[[f"{n} X", f"{n} Y", f"{n} Z"]].to_numpy() for n in names], axis=1)
    pos = pos + np.random.default_rng(0).normal(0.0, 1.0, pos.shape)
    wrist, elbow = names.index("R_WRIST"), names.index("R_ELBOW")
    forearm = np.linalg.norm(pos[:, wrist] - pos[:, elbow], axis=1)
    for a in (300, 700):
        holed = pos.copy()
        holed[a:a + 200, [wrist, names.index("L_KNEE")]] = np.nan
        filled, gaps = fill_gaps(MarkerTable(holed, names, 200.0), max_gap=1.0)
        (gap,) = [g for g in gaps if g.marker == "R_WRIST"]
        assert gap.fill.endswith("-bones"), gap
        frames = np.arange(a, a + 200)
        kept = np.linalg.norm(filled.positions[frames, wrist] - filled.positions[frames, elbow], axis=1)
        assert np.abs(kept - forearm.mean()).max() < 3 * forearm.std() + 1.0
        error = np.linalg.norm(filled.positions[frames, wrist] - pos[frames, wrist], axis=1).mean()
        assert error < np.linalg.norm(_pca(holed, wrist, frames) - pos[frames, wrist], axis=1).mean()


def test_pca_regression_is_a_candidate():
    """A 0.5 s gap of the right wrist, with the head, in the synthetic YMCA dance (seed 2):
    the wrist has no rigid donor set, and the local-frame donor fill that the validation
    preferred before PCA regression was a candidate missed it by 88 mm. Gløersen &
    Federolf's PCA regression (a probabilistic-PCA model of all markers) measured better
    on the wrist's own data and fills it within a few mm, better than the PCA baseline."""
    _, truth = synthesize_ymca(seed=2)
    names = [c[:-2] for c in truth.columns if c.endswith(" X")]
    pos = np.stack([truth[[f"{n} X", f"{n} Y", f"{n} Z"]].to_numpy() for n in names], axis=1)
    pos = pos + np.random.default_rng(2).normal(0.0, 1.0, pos.shape)
    wrist = names.index("R_WRIST")
    holed = pos.copy()
    holed[173:273, [wrist, names.index("HEAD")]] = np.nan
    filled, gaps = fill_gaps(MarkerTable(holed, names, 200.0), max_gap=0.5)
    (gap,) = [g for g in gaps if g.marker == "R_WRIST"]
    assert gap.fill.startswith("pca"), gap
    frames = np.arange(173, 273)
    error = np.linalg.norm(filled.positions[frames, wrist] - pos[frames, wrist], axis=1).mean()
    assert error < 10.0
    assert error < np.linalg.norm(_pca(holed, wrist, frames) - pos[frames, wrist], axis=1).mean()
