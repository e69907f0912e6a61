"""Donor fills: a marker predicted from the other markers (see ``gapfill``'s docstring).

The marker in the local frame of its donors (a weighted Kabsch fit per frame, with a second
pass that discounts a donor off by more than its usual wobble), regressed there on the other
markers' local coordinates — the conditional mean of a Gaussian fitted to their covariance
(Gløersen & Federolf 2016) — or the same regression in the room's frame, or its
probabilistic-PCA form; and each such fill held to the donors' usual distances (soft skeleton
constraints, ``_bone_refine``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .common import N_DONORS, Distances, norm, weighted_kabsch
from .layout import _gap_layout, _Gaps, _window_free

MAX_INPUTS = 24  # PCA inputs per target, nearest first (the far ones weigh ~0)
N_TRAIN = 1000  # frames used to fit the model of a marker
PCA_VARIANCE = 0.999  # the low-rank model keeps the components that explain this much ...
PCA_MAX_COMPONENTS = 20  # ... and at most this many
BONE_STEPS = 8  # most Gauss-Newton steps of the distance constraints (``_held_to_distances``)
BONE_TOLERANCE_MM = 1e-3  # ... which stop once no step moves a point by more than this
CHI3_MEAN = 2.0 * np.sqrt(2.0 / np.pi)  # mean length of a 3-D standard normal vector: mean 3-D error -> per-axis std


#: A rigid donor frame per frame: rotations (K, 3, 3), current and reference centroids (K, 3).
_Fit = tuple[np.ndarray, np.ndarray, np.ndarray]


def _rigid_fit(ref: np.ndarray, cur: np.ndarray, weight: np.ndarray, spread: np.ndarray) -> _Fit:
    """Per-frame rigid motion of a donor set: ``cur[k] ≈ R[k] (ref - rc[k]) + cc[k]``.

    ``ref`` (n, 3) is the donors' reference configuration, ``cur`` (K, n, 3) the donors at K
    frames (NaN: not seen, weight 0 there), ``weight`` (n,) their trust (1/std² of their
    distance to the target). A second, reweighted pass discounts a donor that is off by
    more than its usual wobble (3 std + 5 mm) at that frame (a swapped or glitching
    marker), so one bad donor cannot swing the frame.
    """
    seen = np.isfinite(cur).all(axis=2)
    cur = np.where(seen[:, :, None], cur, 0.0)
    w = np.where(seen, weight, 0.0)
    R, cc, rc = weighted_kabsch(ref, cur, w)
    pred = np.einsum("kij,knj->kni", R, ref[None] - rc[:, None]) + cc[:, None]
    excess = norm(cur - pred) / (3.0 * spread + 5.0)
    redo = np.flatnonzero(((excess > 1.0) & seen).any(axis=1))
    if len(redo):  # second pass, only where some donor is off
        w2 = w[redo] * np.minimum(1.0, 1.0 / np.maximum(excess[redo], 1e-9)) ** 2
        R[redo], cc[redo], rc[redo] = weighted_kabsch(ref, cur[redo], w2)
    return R, cc, rc


def _take(fit: _Fit | None, rows: np.ndarray) -> _Fit | None:
    """The frames ``rows`` of a fit (None, the room's own frame, stays None)."""
    return None if fit is None else (fit[0][rows], fit[1][rows], fit[2][rows])


def _to_local(x: np.ndarray, fit: _Fit | None) -> np.ndarray:
    """Positions (K, ..., 3) into the donor frame (the reference configuration's frame);
    ``fit`` None: the room's own frame (nothing to do)."""
    if fit is None:
        return x
    R, cc, rc = fit
    if x.ndim == 2:
        return np.einsum("kji,kj->ki", R, x - cc) + rc
    return np.einsum("kji,knj->kni", R, x - cc[:, None]) + rc[:, None]


def _to_global(x: np.ndarray, fit: _Fit | None) -> np.ndarray:
    if fit is None:
        return x
    R, cc, rc = fit
    return np.einsum("kij,kj->ki", R, x - rc) + cc


@dataclass
class _DonorModel:
    """A marker in the local frame of its donors, regressed on the other markers there."""

    target: int
    donors: list[int]
    inputs: list[int]
    ref: np.ndarray  # donors' reference configuration (n_donors, 3)
    weight: np.ndarray  # donors' trust in the rigid fit: 1 / (1 mm + distance std)²
    spread: np.ndarray  # donors' distance std to the target (outlier tolerance)
    lengths: np.ndarray  # donors' mean distance to the target (mm)
    mu: np.ndarray  # mean local coordinates, target first then the inputs (3 + 3K,)
    colw: np.ndarray  # Gaussian distance weight of each coordinate (3 + 3K,)
    cov: np.ndarray  # covariance of the weighted local coordinates (3 + 3K, 3 + 3K)
    seen: np.ndarray  # (markers, frames) presence as read: only those samples are used
    kind: str = "donor"  # "donor" (local frame), "room" (room frame), "pca" (room frame, low rank)

    @property
    def rigid(self) -> bool:
        """Whether the model works in its donors' frame (else in the room's)."""
        return self.kind == "donor"

    def frame_fit(self, positions: np.ndarray, wframes: np.ndarray, wfirst: np.ndarray) -> tuple[_Fit | None, np.ndarray]:
        """Rigid donor frame at each frame of some windows (starting at ``wfirst`` in
        ``wframes``), each window using only the donors seen throughout it, so that the
        frame cannot jump inside a gap when a donor drops out. Also: how many donors each
        window had (the room's frame, None, for a model that is not ``rigid``, needs none)."""
        if not self.rigid:
            return None, np.full(len(wfirst), len(self.donors))
        cur = positions[np.ix_(wframes, self.donors)]
        seen = self.seen[np.ix_(self.donors, wframes)].T
        kept = np.logical_and.reduceat(seen, wfirst, axis=0)  # (windows, donors)
        wid = np.repeat(np.arange(len(wfirst)), np.diff(np.append(wfirst, len(wframes))))
        cur[~kept[wid]] = np.nan
        return _rigid_fit(self.ref, cur, self.weight, self.spread), kept.sum(axis=1)

    def predict(self, positions: np.ndarray, frames: np.ndarray, fit: _Fit | None, alphas: tuple[float, ...]) -> np.ndarray:
        """The target's local coordinates at ``frames`` (len(alphas), F, 3).

        The conditional mean of the target's coordinates given the inputs seen at that
        frame, from the training covariance with a ridge of ``alpha`` × the mean input
        variance (one prediction per alpha): missing inputs just drop out of the system,
        and the ridge keeps it from fitting noise or leaning on one input.
        """
        K = len(self.inputs)
        loc = _to_local(positions[np.ix_(frames, self.inputs)], fit).reshape(len(frames), 3 * K)
        z = (loc - self.mu[3:]) * self.colw[3:]
        seen = self.seen[np.ix_(self.inputs, frames)].T
        out = np.zeros((len(alphas), len(frames), 3))
        if seen.all():
            patterns, inverse = [np.ones(K, bool)], None
        else:  # which inputs are seen, as one integer per frame (K ≤ MAX_INPUTS < 63)
            codes, inverse = np.unique(seen @ (1 << np.arange(K, dtype=np.int64)), return_inverse=True)
            patterns = (codes[:, None] >> np.arange(K)) & 1 == 1
        for p, code in enumerate(patterns):
            rows = slice(None) if inverse is None else np.flatnonzero(inverse == p)
            o = 3 + np.flatnonzero(np.repeat(code, 3))
            if not len(o):
                continue
            evals, evecs = np.linalg.eigh(self.cov[np.ix_(o, o)])
            proj = self.cov[:3, o] @ evecs  # (3, |o|)
            zo = z[rows][:, o - 3] @ evecs  # (rows, |o|)
            scale = max(float(np.trace(self.cov[np.ix_(o, o)])) / len(o), 1e-12)
            for i, alpha in enumerate(alphas):
                out[i, rows] = (zo / (evals + alpha * scale)) @ proj.T
        return out / self.colw[:3] + self.mu[:3]


def _fit_donor_model(
    positions: np.ndarray, present_t: np.ndarray, seen: np.ndarray, m: int,
    named: list[int], dist: Distances, donors: list[int] | None = None, rigid: bool = True,
    low_rank: bool = False,
) -> _DonorModel | None:
    """Fit the local-frame regression model of marker ``m`` (once per marker and donor set).

    Donors: the ``N_DONORS`` named markers whose distance to ``m`` varies least, each
    weighted by 1/(1 mm + its std)²; at a frame where some are missing the others carry
    the frame (at least 3 needed). Training frames: an even subsample (≤ ``N_TRAIN``) of
    frames where the target and all donors are present. Inputs: the donors, then the other
    markers nearest first, each kept only if the frames where all inputs are present stay
    at least half of the training frames (so that gappy markers do not starve the
    model). Inputs are weighted by a Gaussian of their mean distance to the target
    (σ = 5 × the nearest one's, after Gløersen & Federolf 2016) so that near markers
    dominate. Coordinates stay in mm (no per-column scaling): a marker rigidly fixed in
    the donor frame has only noise left there, and scaling that noise up to unit variance
    would let the regression fit it. Not ``rigid``: the same regression on the room
    coordinates (Gløersen & Federolf's own setting), which wins where the donors are not
    rigid enough to carry a frame. ``low_rank`` (with ``rigid`` False): every input weighed
    the same and the covariance replaced by its probabilistic-PCA approximation
    (``_ppca_covariance``): Gløersen & Federolf's PCA regression, as one more candidate.
    """
    n = positions.shape[0]
    if donors is None:
        donors = dist.ranking(m, named)[:N_DONORS]
    if len(donors) < 3:
        return None
    idx = np.linspace(0, n - 1, min(n, 4 * N_TRAIN)).round().astype(np.int64)
    rows = present_t[idx] & seen[np.ix_(donors, idx)].all(axis=0)
    if rows.sum() < 20:
        return None
    d_all = np.nan_to_num(dist.mean[m], nan=1e5)
    others = sorted((j for j in named if j != m and j not in donors), key=lambda j: d_all[j])
    inputs = list(donors)
    need = max(20, rows.sum() // 2)
    for j in others[:MAX_INPUTS]:
        with_j = rows & seen[j, idx]
        if with_j.sum() >= need:
            rows = with_j
            inputs.append(j)
    idx = idx[rows]
    if len(idx) > N_TRAIN:
        idx = idx[np.linspace(0, len(idx) - 1, N_TRAIN).round().astype(np.int64)]
    spread = np.minimum(dist.std[m, donors], 1e3)
    weight = 1.0 / (spread + 1.0) ** 2
    ref = positions[idx[len(idx) // 2], donors]
    fit = _rigid_fit(ref, positions[np.ix_(idx, donors)], weight, spread) if rigid else None
    loc = _to_local(positions[np.ix_(idx, [m] + inputs)], fit).reshape(len(idx), -1)
    mu = loc.mean(axis=0)
    d = d_all[inputs]
    sigma = 5.0 * max(float(d.min()), 1.0)
    colw = np.ones(len(mu)) if low_rank else np.repeat(np.concatenate(([1.0], np.exp(-(d**2) / (2 * sigma**2)))), 3)
    zc = (loc - mu) * colw
    cov = zc.T @ zc / len(zc)
    if low_rank:
        cov = _ppca_covariance(cov)
    return _DonorModel(m, donors, inputs, ref, weight, spread, dist.mean[m, donors], mu, colw, cov,
                       seen, "pca" if low_rank else ("donor" if rigid else "room"))


def _ppca_covariance(cov: np.ndarray) -> np.ndarray:
    """The probabilistic-PCA approximation of a covariance (Tipping & Bishop 1999): its
    leading components that explain ``PCA_VARIANCE`` of the variance (at most
    ``PCA_MAX_COMPONENTS``), plus the mean of the rest as isotropic noise. Conditioning it
    on the inputs seen is Gløersen & Federolf's PCA regression, whose truncation is the
    regulariser: a marker's position comes from the few whole-body patterns, not from noise."""
    evals, evecs = np.linalg.eigh(cov)
    evals, evecs = np.maximum(evals[::-1], 0.0), evecs[:, ::-1]
    explained = np.cumsum(evals) / max(float(evals.sum()), 1e-12)
    k = min(int(np.searchsorted(explained, PCA_VARIANCE)) + 1, PCA_MAX_COMPONENTS, len(evals) - 1)
    noise = float(evals[k:].mean()) if k < len(evals) else 0.0
    return (evecs[:, :k] * (evals[:k] - noise)) @ evecs[:, :k].T + noise * np.eye(len(evals))


def _donor_fill(
    model: _DonorModel, positions: np.ndarray, a: np.ndarray, b: np.ndarray, alphas: tuple[float, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """Donor fills of gaps [a, b) of the model's marker in the gap layout.

    Returns (len(alphas), F, 3) positions (one per ridge strength) and ok (G,): whether at least 3 donors were seen at
    every frame of the gap and at its edge samples. The model's prediction is offset to
    meet the measured sample at each edge, the two offsets blended linearly across the
    gap in the donor frame (a leading or trailing gap keeps its one offset).
    """
    n = positions.shape[0]
    m = model.target
    frames, gid = _gap_layout(a, b)
    out = np.full((len(alphas), len(frames), 3), np.nan)
    if not len(a):
        return out, np.zeros(0, bool)
    lo, hi = np.maximum(a - 1, 0), np.minimum(b, n - 1)
    wl = hi - lo + 1  # window: the gap and its edge samples
    wframes, wgid = _gap_layout(lo, hi + 1)
    wfirst = np.concatenate(([0], np.cumsum(wl)[:-1]))
    fit, n_donors = model.frame_fit(positions, wframes, wfirst)
    ok = n_donors >= 3
    pred = model.predict(positions, wframes, fit, alphas)
    ia, ib = wfirst, wfirst + wl - 1
    ends = np.r_[ia, ib]
    meas = _to_local(positions[wframes[ends], m], _take(fit, ends))
    oa, ob = meas[: len(a)] - pred[:, ia], meas[len(a):] - pred[:, ib]
    has_a, has_b = (a > 0)[:, None], (b < n)[:, None]
    oa, ob = np.where(has_a, oa, ob), np.where(has_b, ob, oa)
    s = ((wframes - lo[wgid]) / np.maximum(wl - 1, 1)[wgid])[:, None]
    inside = (wframes >= a[wgid]) & (wframes < b[wgid])
    s, g = s[inside], wgid[inside]
    fit = _take(fit, inside)
    for i in range(len(alphas)):
        local = pred[i, inside] + (1 - s) * oa[i, g] + s * ob[i, g]
        out[i] = _to_global(local, fit)
    out[:, ~ok[gid]] = np.nan
    return out, ok


def _donor_sets(n: int, runs_of: _Gaps, m: int, a: np.ndarray, b: np.ndarray,
                named: list[int], dist: Distances, max_sets: int = 6) -> Iterator[list[int]]:
    """Donor sets to try for marker m, best first: the ``N_DONORS`` most rigid markers,
    then, for gaps where fewer than 3 of those are seen, the most rigid ``N_DONORS`` among
    the markers seen throughout each such gap (most common sets first)."""
    ranking = dist.ranking(m, named)
    main = ranking[:N_DONORS]
    if len(main) >= 3:
        yield main
    if len(ranking) <= N_DONORS or not len(a):
        return
    lo, hi = np.maximum(a - 1, 0), np.minimum(b, n - 1)
    seen = np.stack([_window_free(*runs_of[j], lo, hi) for j in ranking], axis=1)
    need = seen[:, : len(main)].sum(axis=1) < 3
    if not need.any():
        return
    chosen = seen[need] & (np.cumsum(seen[need], axis=1) <= N_DONORS)
    chosen = chosen[chosen.sum(axis=1) >= 3]
    if not len(chosen):
        return
    sets, counts = np.unique(chosen, axis=0, return_counts=True)
    for row in sets[np.argsort(-counts)][:max_sets]:
        yield [ranking[i] for i in np.flatnonzero(row)]


def _bone_refine(fill: np.ndarray, positions: np.ndarray, seen: np.ndarray, a: np.ndarray, b: np.ndarray,
                 model: _DonorModel, err: np.ndarray) -> np.ndarray:
    """A fill of the target's gaps [a, b) (gap layout) held to the donors' usual distances.

    Soft skeleton constraints (Tits, Tilmanne & Dutoit 2018, PLoS ONE; each distance by
    its mean and std, as in "A fully-automatic gap filling approach for motion capture
    trajectories", Appl. Sci. 11:9847, 2021): at each frame, the point nearest the fill
    (weight 1/σ², σ the per-axis error that the gap's expected mean 3-D error ``err``
    means) whose distance to each donor seen there is near its mean over the recording
    (weight 1/(1 mm + its std)², as the donor frame weighs them), by Gauss-Newton steps. A regression in the room's frame, or from donors that carry a
    poor frame, errs along a bone's length as much as across it; where a donor is
    rigidly attached (a wrist's elbow), this removes that part. The
    correction at the gap's edge samples (the measured ones) is blended out linearly,
    as the donor fill's offsets are, so the fill still meets them and a recording-wide
    mean distance that is off here shifts the whole gap, not its ends.
    """
    n = positions.shape[0]
    m = model.target
    lo, hi = np.maximum(a - 1, 0), np.minimum(b, n - 1)
    wl = hi - lo + 1
    wframes, wgid = _gap_layout(lo, hi + 1)
    inside = (wframes >= a[wgid]) & (wframes < b[wgid])
    x0 = positions[wframes, m].copy()
    x0[inside] = fill
    ok = np.isfinite(x0).all(axis=1)
    P = np.nan_to_num(positions[np.ix_(wframes, model.donors)])
    w = np.where(seen[np.ix_(model.donors, wframes)].T & ok[:, None], model.weight, 0.0)
    sigma = np.where(np.isfinite(err) & (err > 0), err, 1.0) / CHI3_MEAN
    x0 = np.nan_to_num(x0)
    x = _held_to_distances(x0, P, np.nan_to_num(model.lengths), w, (1.0 / sigma**2)[wgid])
    delta = x - x0
    first, last = np.concatenate(([0], np.cumsum(wl)[:-1])), np.cumsum(wl) - 1
    da, db = delta[first], delta[last]
    has_a, has_b = (a > 0)[:, None], (b < n)[:, None]
    da, db = np.where(has_a, da, db), np.where(has_b, db, da)
    s = ((wframes - lo[wgid]) / np.maximum(wl - 1, 1)[wgid])[:, None]
    out = x - (1 - s) * da[wgid] - s * db[wgid]
    out[~ok] = np.nan
    return out[inside]


def _held_to_distances(x0: np.ndarray, P: np.ndarray, length: np.ndarray, w: np.ndarray, w0: np.ndarray) -> np.ndarray:
    """argmin over x of ``w0 |x - x0|² + Σ_j w_j (|x - P_j| - length_j)²`` at each frame, by
    Gauss-Newton steps from x0 (F, 3); P (F, J, 3), w (F, J), w0 (F,)."""
    x = x0.copy()
    for _ in range(BONE_STEPS):
        v = x[:, None] - P
        r = np.maximum(np.sqrt(np.einsum("fjd,fjd->fj", v, v)), 1e-9)
        u = v / r[..., None]
        A = w0[:, None, None] * np.eye(3) + np.einsum("fj,fji,fjk->fik", w, u, u)
        g = w0[:, None] * (x - x0) + np.einsum("fj,fj,fji->fi", w, r - length, u)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        x -= step
        if not np.abs(step).max(initial=0.0) > BONE_TOLERANCE_MM:  # converged
            break
    return x
