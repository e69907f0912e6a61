"""Benchmark: gap filling against three baselines on gaps cut into complete real captures.

Captures: the real tennis serve (50 Hz, 39 markers, complete), the complete stretches of
the other real samples in ``../shared/data`` (walkingOptiTrack 160 Hz, duplicate_labels
100 Hz, dec_real 50 Hz: the longest window in which the most markers are all present),
the shipped Vicon Nexus treadmill walk (``data/raw``, 100 Hz, complete; its 26 physical
markers, ``GAIT_MARKERS``) and the synthetic YMCA dance (``mocap.synth``, 200 Hz, its noise-free truth plus 1 mm
noise). Into each, per gap length (0.1, 0.25, 0.5, 1, 2 s) and trial, two random markers
lose the same random stretch of frames (an occlusion of two markers at once); a capture
too short for a length (under 4 gap lengths) sits that length out.

Each trial's gaps are filled by the product (``fill_gaps``, ``max_gap`` 2 s) and by the
baselines, all on the same holed table, and compared with the samples cut out (mean 3D
error, mm):

* ``linear``: linear interpolation across the gap, per coordinate;
* ``cubic``: a cubic spline (``scipy.interpolate.CubicSpline``, not-a-knot) through the
  marker's whole present trajectory;
* ``pca``: PCA regression on the other markers (Gløersen & Federolf 2016, PLoS ONE
  11:e0152616): principal components of the frames where every marker is present
  (centred), enough to explain 99.9 % of the variance and at most 20; at a gap frame the
  scores are the least-squares fit to the coordinates present, the missing ones
  reconstructed from them.

Per length, a capture's error is the mean over its trials' gap samples; the summary is the
mean over captures (each capture weighs the same). The last line printed is JSON::

    {"lengths_s": {"0.1": {"product_mm": ..., "linear_mm": ..., "cubic_mm": ...,
     "pca_mm": ..., "best_baseline": ..., "ratio_product_over_best_baseline": ...,
     "worst_capture_ratio": ...}, ...}, "real_rsho_gaps": {...}, "max_ratio": ...}

``ratio_product_over_best_baseline`` must be ≤ 1.0 at every length. ``real_rsho_gaps``:
the tennis serve's 145 real missing RSHO samples (``_nan`` twin) against the complete file.
Run: ``python bench/gapfill.py [--trials 12] [--seed 0] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import zlib
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from mocap.cleaning import fill_gaps
from mocap.formats import read_recording
from mocap.markers import MarkerTable
from mocap.synth import synthesize_ymca

REPO = Path(__file__).resolve().parents[1]
#: ../shared/data (or one level further up, from a git worktree), or $DANCE_SHARED_DATA
DATA = Path(os.environ.get("DANCE_SHARED_DATA") or next(
    (p for p in (REPO.parent / "shared" / "data", REPO.parent.parent / "shared" / "data") if p.is_dir()),
    REPO.parent / "shared" / "data"))
LENGTHS_S = (0.1, 0.25, 0.5, 1.0, 2.0)
MIN_STRETCH_S = 4.0
MIN_MARKERS = 6
PCA_VARIANCE = 0.999
PCA_MAX_COMPONENTS = 20
#: The shipped Nexus walk's physical markers: its file also holds each Plug-in-Gait marker a
#: second time under a CAST-style name (LASIS = LASI, LLEK = LKNE, XIPH = STRN, …, within
#: 0.1 mm) and model-made segment points (PELO, LFEA, …, exactly rigid), which would fill a
#: cut marker from its own copy.
GAIT_MARKERS = ("C7", "T10", "CLAV", "STRN", *(f"{S}{m}" for S in "RL" for m in (
    "ASI", "PSI", "THI", "KNE", "TIB", "ANK", "HEE", "TOE", "MEK", "MM", "MT5")))


# ----------------------------------------------------------------------------- captures
def complete_stretch(table: MarkerTable) -> MarkerTable:
    """The window of frames and the markers all present in it that hold the most samples
    (at least ``MIN_MARKERS`` markers; as long as possible up to the whole recording)."""
    present = ~table.missing()
    n = table.n_frames
    best, best_score = None, -1.0
    step = max(1, int(table.frequency * 0.5))
    for length in sorted({n, *(int(table.frequency * s) for s in (4, 6, 8, 10, 15, 20, 30, 60))}):
        if length > n:
            continue
        for start in range(0, n - length + 1, step):
            cols = np.flatnonzero(present[start:start + length].all(axis=0))
            score = len(cols) * length
            if len(cols) >= MIN_MARKERS and score > best_score:
                best, best_score = (start, length, cols), score
    if best is None:
        raise SystemExit(f"no complete stretch of {MIN_MARKERS} markers in {table.source}")
    start, length, cols = best
    return MarkerTable(table.positions[start:start + length][:, cols].copy(),
                       [table.names[c] for c in cols], table.frequency)


def captures(seed: int) -> dict[str, MarkerTable]:
    """The complete captures by name (real files that are not found are left out)."""
    out = {}
    for stem in ("kinematics_tennis_serve", "walkingOptiTrack", "duplicate_labels", "dec_real"):
        path = DATA / f"{stem}.c3d"
        if path.exists():
            out[stem] = complete_stretch(read_recording(path))
    gait = REPO / "data" / "raw" / "nexus_treadmill_gait.c3d"
    if gait.exists():
        table = read_recording(gait)
        cols = [table.index(m) for m in GAIT_MARKERS]
        out["nexus_treadmill_gait"] = MarkerTable(table.positions[:, cols].copy(), list(GAIT_MARKERS), table.frequency)
    _, truth = synthesize_ymca(seed=seed)
    names = [c[:-2] for c in truth.columns if c.endswith(" X")]
    pos = np.stack([truth[[f"{n} X", f"{n} Y", f"{n} Z"]].to_numpy() for n in names], axis=1)
    pos = pos + np.random.default_rng(seed).normal(0.0, 1.0, pos.shape)
    out["ymca_synthetic"] = MarkerTable(pos, names, 200.0)
    return out


def holed(table: MarkerTable, cut: list[tuple[int, int, int]]) -> MarkerTable:
    """The table with frames [start, end) of each (marker, start, end) missing."""
    pos = table.positions.copy()
    for m, a, b in cut:
        pos[a:b, m] = np.nan
    return MarkerTable(pos, list(table.names), table.frequency)


# ----------------------------------------------------------------------------- baselines
def linear(pos: np.ndarray, m: int, frames: np.ndarray) -> np.ndarray:
    """Linear interpolation of marker m at ``frames`` from its present samples."""
    ok = np.isfinite(pos[:, m, 0])
    t = np.flatnonzero(ok)
    return np.stack([np.interp(frames, t, pos[ok, m, d]) for d in range(3)], axis=1)


def cubic(pos: np.ndarray, m: int, frames: np.ndarray) -> np.ndarray:
    """A cubic spline through marker m's whole present trajectory, at ``frames``."""
    ok = np.isfinite(pos[:, m, 0])
    return CubicSpline(np.flatnonzero(ok), pos[ok, m])(frames)


def pca(pos: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """PCA regression of the missing coordinates at ``frames`` on the present ones.

    Returns the reconstructed positions (F, markers, 3) at those frames.
    """
    n, k = pos.shape[0], pos.shape[1] * 3
    flat = pos.reshape(n, k)
    train = flat[np.isfinite(flat).all(axis=1)]
    mu = train.mean(axis=0)
    _, s, vt = np.linalg.svd(train - mu, full_matrices=False)
    explained = np.cumsum(s**2) / np.sum(s**2)
    out = flat[frames].copy()
    for f, row in enumerate(out):
        obs = np.isfinite(row)
        n_pc = min(int(np.searchsorted(explained, PCA_VARIANCE)) + 1, PCA_MAX_COMPONENTS, int(obs.sum()) - 1)
        v = vt[:n_pc].T
        scores = np.linalg.lstsq(v[obs], row[obs] - mu[obs], rcond=None)[0]
        out[f, ~obs] = mu[~obs] + v[~obs] @ scores
    return out.reshape(len(frames), -1, 3)


# ----------------------------------------------------------------------------- measuring
METHODS = ("product", "linear", "cubic", "pca")


def trial_errors(full: MarkerTable, cut: list[tuple[int, int, int]]) -> dict[str, np.ndarray]:
    """Each method's 3D errors (mm) on the samples of the gaps ``cut``."""
    table = holed(full, cut)
    filled, _ = fill_gaps(table, max_gap=max(b - a for _, a, b in cut) / full.frequency + 1e-6)
    frames = np.unique(np.concatenate([np.arange(a, b) for _, a, b in cut]))
    rec = pca(table.positions, frames)
    errors: dict[str, list[np.ndarray]] = {k: [] for k in METHODS}
    for m, a, b in cut:
        fr = np.arange(a, b)
        truth = full.positions[fr, m]
        guess = {"product": filled.positions[fr, m], "linear": linear(table.positions, m, fr),
                 "cubic": cubic(table.positions, m, fr), "pca": rec[np.searchsorted(frames, fr), m]}
        for k in METHODS:
            errors[k].append(np.linalg.norm(guess[k] - truth, axis=1))
    return {k: np.concatenate(v) for k, v in errors.items()}


def random_cuts(table: MarkerTable, length: int, trials: int, rng: np.random.Generator) -> list[list[tuple[int, int, int]]]:
    """``trials`` cuts: two distinct markers, one random stretch of ``length`` frames in both
    (at least 0.25 s of samples before and after)."""
    margin = max(2, int(round(0.25 * table.frequency)))
    cuts = []
    for _ in range(trials):
        pair = rng.choice(table.n_markers, 2, replace=False)
        a = int(rng.integers(margin, table.n_frames - margin - length))
        cuts.append([(int(m), a, a + length) for m in pair])
    return cuts


def real_rsho() -> dict[str, float] | None:
    """Every method on the tennis serve's 145 real missing RSHO samples."""
    full_path, nan_path = DATA / "kinematics_tennis_serve.c3d", DATA / "kinematics_tennis_serve_nan.c3d"
    if not (full_path.exists() and nan_path.exists()):
        return None
    full, table = read_recording(full_path), read_recording(nan_path)
    m = table.index("RSHO")
    frames = np.flatnonzero(table.missing()[:, m])
    filled, _ = fill_gaps(table)
    truth = full.positions[frames, m]
    guess = {"product": filled.positions[frames, m], "linear": linear(table.positions, m, frames),
             "cubic": cubic(table.positions, m, frames), "pca": pca(table.positions, frames)[:, m]}
    return {f"{k}_mm": round(float(np.linalg.norm(guess[k] - truth, axis=1).mean()), 2) for k in METHODS}


def summarise(per_capture: dict[str, dict[float, dict[str, float]]]) -> dict[str, dict]:
    """Per length: the mean over captures of each method, the best baseline, the ratios."""
    out = {}
    for length in LENGTHS_S:
        rows = [r[length] for r in per_capture.values() if length in r]
        mean = {k: float(np.mean([r[k] for r in rows])) for k in METHODS}
        best = min(METHODS[1:], key=lambda k: mean[k])
        worst = max(r["product"] / min(r[k] for k in METHODS[1:]) for r in rows)
        out[str(length)] = {**{f"{k}_mm": round(mean[k], 2) for k in METHODS}, "best_baseline": best,
                            "ratio_product_over_best_baseline": round(mean["product"] / mean[best], 3),
                            "worst_capture_ratio": round(worst, 3), "captures": len(rows)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=12, help="cuts per capture and gap length")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="3 trials per capture and length")
    args = ap.parse_args()
    trials = 3 if args.quick else args.trials
    t0 = time.perf_counter()
    per_capture: dict[str, dict[float, dict[str, float]]] = {}
    print(f"{'capture':<24}{'Hz':>5}{'mk':>4}{'s':>6}{'gap s':>7}" + "".join(f"{k:>9}" for k in METHODS) + f"{'ratio':>8}")
    for name, full in captures(args.seed).items():
        rng = np.random.default_rng([args.seed, zlib.crc32(name.encode())])  # its own cuts, whatever else is measured
        per_capture[name] = {}
        for length_s in LENGTHS_S:
            length = max(1, int(round(length_s * full.frequency)))
            if full.n_frames < 4 * length:
                continue
            errs = [trial_errors(full, cut) for cut in random_cuts(full, length, trials, rng)]
            row = {k: float(np.concatenate([e[k] for e in errs]).mean()) for k in METHODS}
            per_capture[name][length_s] = row
            ratio = row["product"] / min(row[k] for k in METHODS[1:])
            print(f"{name:<24}{full.frequency:>5.0f}{full.n_markers:>4}{full.n_frames / full.frequency:>6.1f}{length_s:>7}"
                  + "".join(f"{row[k]:>9.2f}" for k in METHODS) + f"{ratio:>8.2f}", flush=True)
    summary = summarise(per_capture)
    print("\nmean over captures (mm)")
    for length, r in summary.items():
        print(f"  {length:>5} s: " + "  ".join(f"{k} {r[f'{k}_mm']:.2f}" for k in METHODS)
              + f"  ratio {r['ratio_product_over_best_baseline']:.2f} (worst capture {r['worst_capture_ratio']:.2f})")
    rsho = real_rsho()
    if rsho:
        print("tennis RSHO, 145 real missing samples: " + "  ".join(f"{k} {v}" for k, v in rsho.items()))
    print(f"{time.perf_counter() - t0:.0f} s")
    print(json.dumps({"lengths_s": summary, "real_rsho_gaps": rsho, "trials": trials, "seed": args.seed,
                      "max_ratio": max(r["ratio_product_over_best_baseline"] for r in summary.values())}))


if __name__ == "__main__":
    main()
