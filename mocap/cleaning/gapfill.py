"""Gap filling: in time or from the other markers, the method chosen per gap by measurement.

Gaps up to ``max_gap`` seconds are filled by one of several methods, chosen per gap *by
measurement on the recording itself*: gaps of the same lengths are cut into the marker's
own data (two next to each real gap, more elsewhere until ``MIN_SIMILAR`` of similar
length), filled every way, and the method with the lowest median error on gaps of similar
length (×/÷ 2) fills the real one. A validation gap sees the other markers as the real
gap it stands for does: a marker missing with the target there (two markers behind one
arm) is missing in the validation too, so a donor fill is measured with the inputs it
will have. Each gap's record names the fill used and its measured error
(``GapRecord.fill``, ``expected_mm``). With ``spline_max`` given, a fixed rule instead
(polynomial up to that length, donors beyond). Measured: no fixed threshold suits every
recording — on the 14-marker YMCA set at 200 Hz a fill in time wins up to 200 ms, on the
39-marker tennis serve at 50 Hz the donors win from 2 frames on.

* in time (``spline``; ``TIME_FILLS``): linear interpolation; a least-squares quintic
  polynomial through ``SPLINE_CONTEXT_S`` of samples on each side (robust to noise in long
  gaps); an interpolating cubic spline through the marker's trajectory (the best at a few
  frames of smooth motion).
* ``donor``: the marker in the local frame of its donors (a weighted Kabsch fit per
  frame, with a second pass that discounts a donor off by more than its usual wobble),
  predicted there from the other markers' local coordinates: the conditional mean of
  a Gaussian fitted to their covariance, markers weighted by a Gaussian of their
  distance to the target and a ridge against fitting noise (the inter-marker
  correlation idea of Gløersen & Federolf 2016, PLoS ONE 11:e0152616). Missing inputs
  just drop out of the regression; the ridge strength is chosen by the validation.
  A gap whose donors are missing is tried with the most rigid markers seen there. The
  same regression on the room coordinates (no donor frame) is one more candidate, and
  PCA regression (Gløersen & Federolf's own: a probabilistic-PCA model of all markers,
  conditioned on those seen) another (both for gaps the others are expected to fill
  worse than ``ROOM_MIN_ERROR_MM``). Each donor
  fill is also tried held to the donors' usual distances from the target (soft skeleton
  constraints, ``_bone_refine``: a wrist stays a forearm's length from its elbow), and
  used so where that measured better (``-bones`` in the fill's name). Where a donor
  fill wins, its blend with the best fill in time (the weight that fits the validation
  gaps best) is one more candidate, measured leaving each validation gap out of its own
  weight (``_blend_stats``).

All meet the measured samples at both ends: the prediction's offsets from the sample
before and the sample after the gap are blended linearly across it (in the donor frame
for ``donor``). A gap at the start or end of the recording can only come from donors
(one offset). Longer gaps stay NaN and are reported ``unfilled``.

Measured (mean 3D error of filled samples): the tennis serve's 145 real RSHO gap
samples 3.4 mm (linear 65.6, cubic spline 26.0, rigid body 13.4, PCA 15.2); artificial
10–40-frame gaps in each of its 39 markers 2–3 mm; the YMCA capture's real gaps 1.3 mm;
against the three baselines at 0.1–2 s on five captures: ``bench/gapfill.py``.

All work is on the frames around the gaps, vectorised over all gaps of a marker, with the
marker statistics computed once on a subsample; the input table is not modified (unless
``copy=False``) and ``fill_gaps`` makes one copy of the positions.
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline

from ..markers import MarkerTable, Status
from .common import (
    DEFAULT_UNLABELLED,
    N_DONORS,
    Distances,
    distance_stats,
    norm,
    one_blas_thread,
    seen_mask,
    weighted_kabsch,
)

__all__ = ["GapRecord", "fill_gaps"]

SPLINE_CONTEXT_S = 0.12  # samples used on each side of a gap by the polynomial
PARALLEL_FILL_FRAMES = 20_000  # recordings at least this long fill two markers at a time
SPLINE_DEGREE = 5
CUBIC_KNOTS = 6  # present samples on each side of a gap that the cubic spline goes through
MAX_INPUTS = 24  # PCA inputs per target, nearest first (the far ones weigh ~0)
N_TRAIN = 1000  # frames used to fit the model of a marker
RIDGE = (1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 1e6)  # candidates; validation picks one per marker
RIDGE_DEFAULT = 1e-2  # when there is nothing to validate on
MAX_VALIDATION = 40  # artificial gaps per marker next to its real ones
MIN_SIMILAR = 8  # validation gaps of similar length wanted for each gap
PCA_VARIANCE = 0.999  # the low-rank model keeps the components that explain this much ...
PCA_MAX_COMPONENTS = 20  # ... and at most this many
ROOM_MIN_ERROR_MM = 5.0  # the room-frame regressions are tried only for gaps expected worse than this
DEFAULT_SPLINE_MAX = 0.1  # s: the rule's threshold when there is nothing to measure on
BONE_STEPS = 8  # most Gauss-Newton steps of the distance constraints (``_held_to_distances``)
BONE_TOLERANCE_MM = 1e-3  # ... which stop once no step moves a point by more than this
CHI3_MEAN = 2.0 * np.sqrt(2.0 / np.pi)  # mean length of a 3-D standard normal vector: mean 3-D error -> per-axis std


@dataclass
class GapRecord:
    """One gap of one marker and what was done with it.

    Parameters
    ----------
    marker
        The marker's name.
    start_frame
        The first missing frame, in the table's own frame numbering.
    n_frames
        The gap's length in frames.
    method
        ``"spline"`` (a fill in time alone), ``"donor"`` (a fill from the other markers,
        alone or blended with one in time) or ``"unfilled"``.
    fill
        The candidate that filled it: ``linear``, ``quintic`` or ``cubic`` (in time),
        ``donor`` (the local-frame regression), ``room`` (the room-frame one), ``pca`` (PCA
        regression), either held to the donors' distances (``donor-bones``, ``room-bones``,
        ``pca-bones``), or a blend such as
        ``donor+cubic``; ``""`` where unfilled.
    expected_mm
        Its mean 3D error on the validation gaps of similar length (the median over
        them), mm; None where nothing was measured (a fixed rule chose, or unfilled).
    """

    marker: str
    start_frame: int
    n_frames: int
    method: str
    fill: str = ""
    expected_mm: float | None = None

    def to_dict(self) -> dict:
        """The record as a JSON-ready dict (the field names as keys).

        Built by hand: ``asdict``'s deep copy is slow for an hour's thousands of gaps.

        Returns
        -------
        dict
            ``marker``, ``start_frame``, ``n_frames``, ``method``, ``fill``, ``expected_mm``.
        """
        return {"marker": self.marker, "start_frame": self.start_frame, "n_frames": self.n_frames, "method": self.method,
                "fill": self.fill, "expected_mm": self.expected_mm}


# ----------------------------------------------------------------------------- geometry
#: A rigid donor frame per frame: rotations (K, 3, 3), current and reference centroids (K, 3).
_Fit = tuple[np.ndarray, np.ndarray, np.ndarray]
#: Each marker's gaps: their starts and ends (exclusive), by column.
_Gaps = dict[int, tuple[np.ndarray, np.ndarray]]


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) of every run of True in a 1-D boolean array."""
    d = np.diff(np.concatenate(([0], mask.view(np.int8), [0])))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _window_free(starts: np.ndarray, ends: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """For each window [lo, hi] (inclusive): True if it meets none of the runs [start, end)."""
    i = np.searchsorted(ends, lo, side="right")  # first run ending after lo
    nxt = np.append(starts, np.iinfo(np.int64).max)[i]
    return nxt > hi


def _gap_layout(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames of all gaps [a, b) concatenated in gap order, and each frame's gap index."""
    lengths = b - a
    gid = np.repeat(np.arange(len(a)), lengths)
    first = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    frames = np.arange(int(lengths.sum())) - np.repeat(first - a, lengths)
    return frames, gid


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


# ----------------------------------------------------------------------------- the polynomial
def _polynomial_fill(x: np.ndarray, present: np.ndarray, a: np.ndarray, b: np.ndarray, context: int) -> np.ndarray:
    """Polynomial-in-time fill of interior gaps [a, b) of one marker, in the gap layout.

    A weighted least-squares polynomial (degree ``SPLINE_DEGREE``, lower when few samples
    are around) through up to ``context`` present samples on each side; its residuals at the
    two edge samples are blended linearly across the gap so that the fill meets them. A
    least-squares fit rather than an interpolating spline: with ~1 mm noise an interpolating
    cubic through the edge samples swings by far more than the noise inside a long gap.
    """
    n = len(x)
    lengths = b - a
    side = np.arange(1, context + 1)
    ctx = np.concatenate([a[:, None] - side[::-1], (b - 1)[:, None] + side], axis=1)
    ctxc = np.clip(ctx, 0, n - 1)
    ok = (ctx >= 0) & (ctx < n) & present[ctxc]
    deg = np.clip(ok.sum(axis=1) - 2, 1, SPLINE_DEGREE)
    centre = (a + b - 1) / 2.0
    half = lengths / 2.0 + context + 0.5
    u = (ctx - centre[:, None]) / half[:, None]
    vals = np.where(ok[:, :, None], x[ctxc], 0.0)
    frames, gid = _gap_layout(a, b)
    uf = (frames - centre[gid]) / half[gid]
    ue = (np.stack([a - 1, b], axis=1) - centre[:, None]) / half[:, None]
    out = np.empty((len(frames), 3))
    for d in np.unique(deg):
        g = np.flatnonzero(deg == d) if (deg != d).any() else slice(None)
        V = _powers(u[g], d)  # (G, 2c, d+1)
        VW = V * ok[g][:, :, None]
        A = VW.transpose(0, 2, 1) @ V + 1e-12 * np.eye(d + 1)
        coef = np.linalg.solve(A, VW.transpose(0, 2, 1) @ vals[g])  # (G, d+1, 3)
        edge = _powers(ue[g], d) @ coef  # fit at the two edge samples (G, 2, 3)
        oa, ob = x[a[g] - 1] - edge[:, 0], x[b[g]] - edge[:, 1]
        rows = np.isin(gid, np.arange(len(a))[g]) if isinstance(g, np.ndarray) else slice(None)
        local = np.searchsorted(np.arange(len(a))[g], gid[rows])
        fit = np.einsum("fi,fid->fd", _powers(uf[rows], d), coef[local])
        s = ((frames[rows] - a[g][local] + 1) / (lengths[g][local] + 1))[:, None]
        out[rows] = fit + (1 - s) * oa[local] + s * ob[local]
    return out


def _linear_fill(x: np.ndarray, present: np.ndarray, a: np.ndarray, b: np.ndarray, context: int) -> np.ndarray:
    """Linear interpolation across interior gaps [a, b) of one marker, in the gap layout."""
    frames, gid = _gap_layout(a, b)
    s = ((frames - a[gid] + 1) / (b - a + 1)[gid])[:, None]
    return (1 - s) * x[a - 1][gid] + s * x[b][gid]


def _cubic_fill(x: np.ndarray, present: np.ndarray, a: np.ndarray, b: np.ndarray, context: int) -> np.ndarray:
    """Interpolating cubic spline (not-a-knot) fill of interior gaps [a, b), in the gap layout.

    The spline through the marker's whole present trajectory, computed locally: through the
    ``CUBIC_KNOTS`` present samples nearest each side of the gap (a knot's pull on the
    spline decays by about 2 - √3 per knot, so farther ones change the fill by < 0.1 %).
    The spline is linear in the samples, so gaps whose knots sit at the same offsets share
    one weight matrix (for the usual gap, one per length); it is computed once from the
    spline through unit samples. ``context`` is unused (the signature of ``TIME_FILLS``).
    """
    where = np.flatnonzero(present)
    frames, gid = _gap_layout(a, b)
    ia, ib = np.searchsorted(where, a), np.searchsorted(where, b)
    side = np.arange(CUBIC_KNOTS)
    before = np.clip(ia[:, None] - CUBIC_KNOTS + side, 0, len(where) - 1)
    after = np.clip(ib[:, None] + side, 0, len(where) - 1)
    knots = where[np.concatenate([before, after], axis=1)]  # (G, 2K), repeats at the recording's ends
    offsets = np.concatenate([knots - a[:, None], (b - a)[:, None]], axis=1)
    keys, group = np.unique(offsets, axis=0, return_inverse=True)
    out = np.empty((len(frames), 3))
    for k, key in enumerate(keys):
        t, inside = np.unique(key[:-1], return_index=True)
        weights = _cubic_weights(tuple(t), int(key[-1]))
        g = np.flatnonzero(group.ravel() == k)
        y = x[knots[np.ix_(g, inside)]]  # (G, knots, 3)
        rows = np.isin(gid, g)
        out[rows] = np.einsum("lk,gkd->gld", weights, y).reshape(-1, 3)
    return out


@functools.lru_cache(maxsize=1024)
def _cubic_weights(knots: tuple[int, ...], length: int) -> np.ndarray:
    """(length, knots): the not-a-knot cubic spline through unit samples at ``knots``, at
    frames 0 … length - 1 (offsets from the gap's start); cached: gap lengths recur."""
    weights = CubicSpline(np.array(knots), np.eye(len(knots)))(np.arange(length))
    weights.flags.writeable = False
    return weights


def _powers(u: np.ndarray, d: int) -> np.ndarray:
    """u⁰ … uᵈ stacked on a new last axis (Vandermonde)."""
    out = np.empty(u.shape + (d + 1,))
    out[..., 0] = 1.0
    for i in range(1, d + 1):
        out[..., i] = out[..., i - 1] * u
    return out


#: The fills in time, each measured on the validation gaps: linear, the least-squares
#: polynomial, the interpolating cubic spline. Each: (x, present, a, b, context) -> fill.
TIME_FILLS = (_linear_fill, _polynomial_fill, _cubic_fill)
TIME_NAMES = ("linear", "quintic", "cubic")  # their names in the gap records


# ----------------------------------------------------------------------------- donors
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


# ----------------------------------------------------------------------------- validation
def _validation_gaps(present_t: np.ndarray, a: np.ndarray, b: np.ndarray,
                     context: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Artificial gaps for measuring the methods on this marker: [va, vb) in present data,
    and the real gap (index into [a, b)) each was cut for.

    For up to ``MAX_VALIDATION // 2`` of the marker's interior gaps (evenly chosen), a gap
    of the same length is placed just before it and just after, where the marker and
    ``context`` samples on either side are all present: near the real gap, so the motion is
    alike; of the same length, so the comparison is for the gaps at hand. Where that leaves
    fewer than ``MIN_SIMILAR`` validation gaps of similar length (×/÷ 2), more of the
    gap's length are placed elsewhere in the recording, nearest first, so that one or two
    lucky or unlucky stretches do not decide. No two share a sample or their context.
    """
    n = len(present_t)
    lengths = b - a
    pick = np.unique(np.linspace(0, len(a) - 1, min(len(a), MAX_VALIDATION // 2)).round().astype(np.int64)) if len(a) else []
    free = present_t.copy()
    va: list[int] = []
    vb: list[int] = []
    owner: list[int] = []

    def take(start: int, L: int, g: int) -> bool:
        lo, hi = start - context, start + L + context
        if lo < 0 or hi > n or not free[lo:hi].all():
            return False
        free[lo:hi] = False
        va.append(start)
        vb.append(start + L)
        owner.append(g)
        return True

    for g in pick:
        L = int(lengths[g])
        take(int(a[g]) - context - 1 - L, L, g)
        take(int(b[g]) + context + 1, L, g)
    for g in pick:
        L = int(lengths[g])
        have = sum(L / 2 <= e - s <= 2 * L for s, e in zip(va, vb))
        if have >= MIN_SIMILAR:
            continue
        spots = np.linspace(context, n - L - context, 4 * MIN_SIMILAR).round().astype(np.int64)
        for start in spots[np.argsort(np.abs(spots - a[g]), kind="stable")]:
            if have >= MIN_SIMILAR or len(va) >= 2 * MAX_VALIDATION:
                break
            have += take(int(start), L, g)
    order = np.argsort(va)
    return np.array(va, np.int64)[order], np.array(vb, np.int64)[order], np.array(owner, np.int64)[order]


def _per_gap_mean(err: np.ndarray, gid: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(gid, weights=err, minlength=n) / np.maximum(np.bincount(gid, minlength=n), 1)


def _similar_length(len_v: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(gaps, validation gaps): which validation gaps are of similar length to each gap
    (within a factor 2; else the 3 nearest in length)."""
    lv, lg = len_v.astype(np.float64), lengths.astype(np.float64)
    close = (lv[None] >= lg[:, None] / 2) & (lv[None] <= lg[:, None] * 2)
    none = ~close.any(axis=1)
    if none.any():
        far = np.abs(np.log(lv[None] / lg[none][:, None]))
        close[none] = far <= np.sort(far, axis=1)[:, [min(2, len(lv) - 1)]]
    return close


def _similar_length_error(err_v: np.ndarray, len_v: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Expected error of a method for each gap: the median of its errors on the validation
    gaps of similar length (``_similar_length``). A median, so that one validation gap
    across a glitch in the data does not decide for the marker."""
    return np.nanmedian(np.where(_similar_length(len_v, lengths), err_v[None], np.nan), axis=1)


# ----------------------------------------------------------------------------- filling
@one_blas_thread
def fill_gaps(
    table: MarkerTable,
    max_gap: float = 1.0,
    *,
    spline_max: float | None = None,
    unlabelled: str = DEFAULT_UNLABELLED,
    copy: bool = True,
) -> tuple[MarkerTable, list[GapRecord]]:
    """Fill every gap of every named marker up to ``max_gap`` seconds; report all gaps.

    Gaps at the start or end come from donors only; fragments are neither filled nor used
    to fill. See the module docstring for the methods and how one is chosen.

    Parameters
    ----------
    table
        The markers (after relabelling).
    max_gap
        Longest gap filled, s; longer ones stay NaN (``unfilled``).
    spline_max
        None: each gap's method is the one that measured better on gaps of its length cut
        into the marker's own data. A number (s): a fixed rule instead — the polynomial
        for interior gaps up to that long, donors for longer ones (the polynomial where no
        donors are seen).
    unlabelled
        Regular expression (``re.search``) that the names of fragments match.
    copy
        False: fill the table's own arrays instead of copies (for a caller that gives the
        table up, e.g. a pipeline stage: saves a full copy).

    Returns
    -------
    table : MarkerTable
        A new table, filled samples marked ``Status.SPLINE`` / ``Status.DONOR``.
    gaps : list of GapRecord
        One record per gap, in marker order (``start_frame`` in the table's numbering).

    Raises
    ------
    ValueError
        If ``max_gap`` is negative or not finite.
    re.error
        If ``unlabelled`` is not a valid regular expression.
    """
    if not (max_gap >= 0 and np.isfinite(max_gap)):
        raise ValueError(f"max_gap must be a number of seconds >= 0, got {max_gap}")
    freq = float(table.frequency)
    max_frames = int(np.floor(max_gap * freq + 1e-9))
    context = max(3, int(round(SPLINE_CONTEXT_S * freq)))
    pattern = re.compile(unlabelled)
    named = [i for i, nm in enumerate(table.names) if not pattern.search(nm)]
    src = table.positions
    seen = seen_mask(table)
    runs_of = {j: _runs(~seen[j]) for j in named}
    todo = [j for j in named if len(runs_of[j][0])]
    if not todo:
        return table.replace(), []  # nothing to fill: nothing copied
    dist = distance_stats(src, named)
    positions = src.copy() if copy else src
    status = table.status.copy() if copy else table.status

    def fill_one(m: int) -> list[GapRecord]:
        a, b = runs_of[m]
        lengths = b - a
        method = np.full(len(a), "unfilled", dtype=object)
        fill = np.full(len(a), "", dtype=object)
        expected = np.full(len(a), np.nan)
        if seen[m].any():
            fillable = lengths <= max_frames
            method[fillable], fill[fillable], expected[fillable] = _fill_marker(
                positions, status, src, seen, runs_of, m, a[fillable], b[fillable], named, dist,
                context, freq, spline_max,
            )
        mm = [round(float(e), 2) if e == e else None for e in expected]
        return [GapRecord(table.names[m], int(table.first_frame + s), int(L), str(k), str(f), e)
                for s, L, k, f, e in zip(a, lengths, method, fill, mm)]

    records = [r for marker_records in _for_each_marker(fill_one, todo, table.n_frames) for r in marker_records]
    return table.replace(positions=positions, status=status), records


def _for_each_marker(fill_one: Callable[[int], list[GapRecord]], markers: list[int],
                     n_frames: int) -> list[list[GapRecord]]:
    """``fill_one(m)`` for each marker, in order; two at a time on a long recording.

    Markers are independent (each reads only samples present in the input and writes only
    its own gaps), so two threads fill them at once; numpy releases the GIL in the big steps.
    """
    workers = min(2, os.cpu_count() or 1, len(markers))
    if workers > 1 and n_frames >= PARALLEL_FILL_FRAMES:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            return list(pool.map(fill_one, markers))
    return [fill_one(m) for m in markers]


def _fill_marker(
    positions: np.ndarray, status: np.ndarray, src: np.ndarray, seen: np.ndarray,
    runs_of: _Gaps, m: int, a: np.ndarray, b: np.ndarray, named: list[int], dist: Distances,
    context: int, freq: float, spline_max: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fill gaps [a, b) of marker m (all ≤ max_gap) into ``positions``/``status``.

    Per gap, the candidate (each of ``TIME_FILLS``, the donor sets, the room-frame
    regression) with the lowest error on the validation gaps of similar length; a donor
    fill so chosen is blended with the best fill in time where the blend measured better
    still (``_blend_stats``). Returns each gap's method (``spline``, ``donor``,
    ``unfilled``), its fill (``_fill_names``) and its expected error (mm; NaN where not
    measured). Uses only the samples present in the input (``seen``), so
    markers filled earlier never serve as donors for later ones, even when ``positions``
    is ``src`` itself (``copy=False``).
    """
    n = seen.shape[1]
    lengths = (b - a).astype(np.float64)
    interior = (a > 0) & (b < n)
    if spline_max is None:
        val = _Validation.cut(src, seen, m, a[interior], b[interior], context)
    else:
        val = _Validation.none(seen, m)
    rule_short = lengths <= (spline_max if spline_max is not None else DEFAULT_SPLINE_MAX) * freq
    in_time = _InTime.measure(src[:, m], val, lengths, interior, context)
    donor = _donor_fills(src, seen, runs_of, m, a, b, named, dist, val, in_time, interior, rule_short)
    if val.measured:  # the room-frame regressions where they beat them: distance-weighted, then low-rank (PCA)
        for low_rank in (False, True):
            _room_fill(src, seen, m, a, b, named, dist, val, in_time, interior, donor, low_rank)

    # per gap, the candidate with the lowest expected error (or the rule), then the blend; none: unfilled
    if val.measured:
        use_s = interior & (in_time.err <= donor.err)
        blend = donor.ok & ~use_s & (donor.blend_err < donor.err)
    else:
        use_s = interior & (~donor.ok | rule_short)
        blend = np.zeros(len(a), bool)
    use_d = donor.ok & ~use_s
    frames, gid = _gap_layout(a, b)
    value = donor.fill
    weight = np.where(blend, donor.blend_w, 1.0)  # the fill in time's: 1 alone, the stacking weight in a blend
    for k, fill in enumerate(TIME_FILLS):
        pick = (use_s | blend) & (in_time.best == k)
        if pick.any():
            rows = pick[gid]
            wf = weight[gid[rows], None]
            value[rows] = wf * fill(src[:, m], seen[m], a[pick], b[pick], context) + (1 - wf) * np.nan_to_num(value[rows])
    rows = (use_s | use_d)[gid]
    positions[frames[rows], m] = value[rows]
    status[frames[rows], m] = np.where(use_s[gid][rows], Status.SPLINE, Status.DONOR)
    methods = np.where(use_s, "spline", np.where(use_d, "donor", "unfilled")).astype(object)
    expected = np.where(use_s, in_time.err, np.where(blend, donor.blend_err, np.where(use_d, donor.err, np.nan)))
    return methods, _fill_names(use_s, use_d, blend, in_time.best, donor), np.where(np.isfinite(expected), expected, np.nan)


def _fill_names(use_s: np.ndarray, use_d: np.ndarray, blend: np.ndarray, best_time: np.ndarray,
                donor: _DonorFills) -> np.ndarray:
    """Each gap's fill by name: one of ``TIME_NAMES``, ``donor`` (the local-frame
    regression), ``room`` (the room-frame one), ``pca``, ``-bones`` added where held to the donors'
    distances, a blend as ``donor+cubic``; "" unfilled."""
    time_name = np.array(TIME_NAMES, dtype=object)[best_time]
    donor_name = np.array([*donor.kinds, ""], dtype=object)[donor.source] + np.where(donor.bones, "-bones", "")
    return np.where(use_s, time_name, np.where(blend, donor_name + "+" + time_name, np.where(use_d, donor_name, "")))


@dataclass
class _InTime:
    """The fills in time of one marker's gaps, as measured on its validation gaps."""

    val_fills: list[np.ndarray]  # each of TIME_FILLS' fill of the validation gaps
    best: np.ndarray  # (G,) which of TIME_FILLS each gap gets (unmeasured: the polynomial)
    err: np.ndarray  # (G,) its expected error (NaN at an edge, inf where unmeasured)

    @classmethod
    def measure(cls, x: np.ndarray, val: _Validation, lengths: np.ndarray, interior: np.ndarray,
                context: int) -> _InTime:
        if not val.measured:
            return cls([], np.ones(len(lengths), np.int64), np.where(interior, np.inf, np.nan))
        fills = [fill(x, val.present, val.va, val.vb, context) for fill in TIME_FILLS]
        err = np.stack([_similar_length_error(val.errors(f), val.vb - val.va, lengths) for f in fills])
        return cls(fills, np.argmin(err, axis=0), np.where(interior, err.min(axis=0), np.nan))


def _measure_donor(model: _DonorModel, src: np.ndarray, val: _Validation, in_time: _InTime,
                   lengths: np.ndarray, interior: np.ndarray) -> _Measured:
    """A donor model on the validation gaps: its best ridge strength, and per gap its
    expected error alone and blended with the gap's fill in time (``_blend_stats``), each
    as it is or held to the donors' usual distances (``_bone_refine``), whichever of the
    two measured better for the gap."""
    G = len(lengths)
    none = _Measured(RIDGE_DEFAULT, np.full(G, np.inf), np.zeros(G), np.full(G, np.inf), np.zeros(G, bool),
                     np.full(G, np.inf))
    if not val.measured:
        return none
    vd, vok = val.donor_fills(model, src)
    if not vok.any():
        return none
    e_d = np.stack([val.errors(d) for d in vd])[:, vok]
    best = int(np.argmin(np.median(e_d, axis=1)))
    len_v = val.vb - val.va
    err = _similar_length_error(e_d[best], len_v[vok], lengths)
    blend_w, blend_err = _blend_stats(val, vd[best], in_time, lengths, interior)
    sigma_v = _similar_length_error(e_d[best], len_v[vok], len_v)  # each validation gap's expected error
    bones_v = _bone_refine(vd[best], src, val.seen, val.va, val.vb, model, sigma_v)
    err_b = _similar_length_error(val.errors(bones_v)[vok], len_v[vok], lengths)
    blend_wb, blend_eb = _blend_stats(val, bones_v, in_time, lengths, interior)
    bones = np.fmin(err_b, blend_eb) < np.fmin(err, blend_err)
    return _Measured(RIDGE[best], np.where(bones, err_b, err), np.where(bones, blend_wb, blend_w),
                     np.where(bones, blend_eb, blend_err), bones, err)


@dataclass
class _Measured:
    """What the validation said of one donor model (``_measure_donor``)."""

    alpha: float  # the ridge strength
    err: np.ndarray  # (G,) expected error alone (inf: unknown)
    blend_w: np.ndarray  # (G,) the fill in time's weight in the blend
    blend_err: np.ndarray  # (G,) the blend's expected error (inf: unknown)
    bones: np.ndarray  # (G,) whether the fill is held to the donors' distances (``_bone_refine``)
    plain_err: np.ndarray  # (G,) the expected error of the fill as it is (what ``_bone_refine`` weighs it by)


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


def _blend_stats(val: _Validation, donor_v: np.ndarray, in_time: _InTime, lengths: np.ndarray,
                 interior: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The blend ``w·time + (1 - w)·donor`` of a donor fill with each gap's fill in time:
    its weight and its expected error, per gap.

    The weight is the least-squares one on the validation gaps of similar length
    (stacking, Breiman 1996: the two err in largely independent ways), clipped to [0, 1].
    The expected error is measured as honestly as the others': each validation gap's
    error with the weight fitted to the other ones (leave one out), then the median. Only
    interior gaps blend (a fill in time needs both sides); 0 and inf elsewhere.
    """
    G, V = len(lengths), len(val.va)
    w, err = np.zeros(G), np.full(G, np.inf)
    gaps = np.flatnonzero(interior)
    if not len(gaps):
        return w, err
    close = _similar_length(val.vb - val.va, lengths[gaps])
    ok = np.isfinite(donor_v).all(axis=1)
    resid = donor_v - val.truth
    for k in np.unique(in_time.best[gaps]):
        diff = donor_v - in_time.val_fills[k]
        num = np.bincount(val.gid[ok], weights=np.einsum("fd,fd->f", resid[ok], diff[ok]), minlength=V)
        den = np.bincount(val.gid[ok], weights=np.einsum("fd,fd->f", diff[ok], diff[ok]), minlength=V)
        sel = np.flatnonzero(in_time.best[gaps] == k)
        rows, inverse = np.unique(close[sel], axis=0, return_inverse=True)
        for u, row in enumerate(rows):
            g = gaps[sel[inverse.ravel() == u]]
            total_num, total_den = row @ num, row @ den
            w[g] = np.clip(total_num / max(total_den, 1e-12), 0.0, 1.0)
            w_loo = np.clip((total_num - num) / np.maximum(total_den - den, 1e-12), 0.0, 1.0)
            e = val.errors(donor_v - w_loo[val.gid, None] * diff)[row]
            e = e[np.isfinite(e)]
            err[g] = np.median(e) if len(e) else np.inf
    return w, err


def _room_fill(
    src: np.ndarray, seen: np.ndarray, m: int, a: np.ndarray, b: np.ndarray, named: list[int],
    dist: Distances, val: _Validation, in_time: _InTime, interior: np.ndarray, donor: _DonorFills,
    low_rank: bool = False,
) -> None:
    """The donor regression in the room's frame, into ``donor`` for the gaps where it alone
    measured better than the fill in time and the donor fills so far alone.

    ``low_rank``: the probabilistic-PCA model instead of the distance-weighted one
    (``_ppca_covariance``). Tried only for gaps whose best candidate so far (a blend
    included) is expected above ``ROOM_MIN_ERROR_MM``: below that there is little left to
    gain, and each model's fit and validation cost about a quarter of the filling time of a
    long recording of short gaps (measured for the low-rank one: ungated, 1.47× that time
    for 0.1 mm less error at 1 s on ``bench/gapfill.py``).
    """
    if not (donor.best_err(in_time.err) > ROOM_MIN_ERROR_MM).any():
        return
    model = _fit_donor_model(src, val.present, seen, m, named, dist, rigid=False, low_rank=low_rank)
    if model is None:
        return
    measured = _measure_donor(model, src, val, in_time, (b - a).astype(np.float64), interior)
    g = np.flatnonzero((measured.err < np.fmin(in_time.err, donor.err)) & (donor.best_err(in_time.err) > ROOM_MIN_ERROR_MM))
    if len(g):
        donor.add(model, src, a, b, g, measured)


@dataclass
class _DonorFills:
    """Donor fills of one marker's gaps, in the gap layout, and where each came from."""

    fill: np.ndarray  # (F, 3), NaN where none
    ok: np.ndarray  # (G,) whether the gap has one
    err: np.ndarray  # (G,) its expected error (inf: unknown)
    blend_w: np.ndarray  # (G,) the fill in time's weight if blended
    blend_err: np.ndarray  # (G,) the blend's expected error (inf: unknown)
    source: np.ndarray  # (G,) which model filled it (index into kinds; -1: none)
    bones: np.ndarray  # (G,) whether it is held to the donors' distances (``_bone_refine``)
    kinds: list[str]  # each model's kind: "donor" (local frame), "room" or "pca" (``_DonorModel.kind``)

    @classmethod
    def empty(cls, a: np.ndarray, b: np.ndarray) -> _DonorFills:
        n_frames, G = int((b - a).sum()), len(a)
        return cls(np.full((n_frames, 3), np.nan), np.zeros(G, bool), np.full(G, np.inf), np.zeros(G),
                   np.full(G, np.inf), np.full(G, -1), np.zeros(G, bool), [])

    def best_err(self, err_s: np.ndarray) -> np.ndarray:
        """Per gap, the lowest expected error of the donor fill, its blend and ``err_s``."""
        return np.fmin(np.fmin(err_s, self.err), self.blend_err)

    def add(self, model: _DonorModel, src: np.ndarray, a: np.ndarray, b: np.ndarray, g: np.ndarray,
            measured: _Measured) -> np.ndarray:
        """Fill gaps ``g`` (of [a, b)) by ``model``; returns the ones it could fill."""
        fill, ok = _donor_fill(model, src, a[g], b[g], (measured.alpha,))
        g, fill = g[ok], fill[0][ok[_gap_layout(a[g], b[g])[1]]]
        bones = measured.bones[g]
        if bones.any():
            rows = bones[_gap_layout(a[g], b[g])[1]]
            held = g[bones]
            fill[rows] = _bone_refine(fill[rows], src, model.seen, a[held], b[held], model, measured.plain_err[held])
        self.fill[np.isin(_gap_layout(a, b)[1], g)] = fill
        self.ok[g] = True
        self.err[g] = measured.err[g]
        self.blend_w[g] = measured.blend_w[g]
        self.blend_err[g] = measured.blend_err[g]
        self.source[g] = len(self.kinds)
        self.bones[g] = bones
        self.kinds.append(model.kind)
        return g


@dataclass
class _Validation:
    """Artificial gaps [va, vb) cut into one marker's own data, to measure the methods on."""

    va: np.ndarray
    vb: np.ndarray
    gid: np.ndarray  # the validation gap of each frame of their gap layout
    truth: np.ndarray  # the marker's measured samples there (F, 3)
    present: np.ndarray  # (frames,) the marker's presence with the artificial gaps cut out
    seen: np.ndarray  # (markers, frames) the other markers' presence as the donor fills see it there

    @classmethod
    def cut(cls, src: np.ndarray, seen: np.ndarray, m: int, a: np.ndarray, b: np.ndarray,
            context: int) -> _Validation:
        """Validation gaps next to the marker's interior gaps [a, b) (``_validation_gaps``).

        Each validation gap, with its edge samples, sees the other markers only where they
        are seen at the same offsets in the real gap it was cut for: a marker occluded
        with the target (two markers behind one arm) is missing in the validation too, so
        the donor fills are measured with the inputs they will have.
        """
        present = seen[m]
        va, vb, owner = _validation_gaps(present, a, b, context)
        if len(va):
            present = present.copy()
            for s, e in zip(va, vb):
                present[s:e] = False
        vframes, vgid = _gap_layout(va, vb)
        return cls(va, vb, vgid, src[vframes, m], present, _co_missing(seen, m, a[owner], va, vb))

    @classmethod
    def none(cls, seen: np.ndarray, m: int) -> _Validation:
        """No validation: a fixed rule chooses the method."""
        empty = np.zeros(0, np.int64)
        return cls(empty, empty, empty, np.zeros((0, 3)), seen[m], seen)

    @property
    def measured(self) -> bool:
        return len(self.va) > 0

    def errors(self, fill: np.ndarray) -> np.ndarray:
        """Mean 3D error of a fill (F, 3) of the validation gaps, per gap."""
        return _per_gap_mean(norm(fill - self.truth), self.gid, len(self.va))

    def donor_fills(self, model: _DonorModel, src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``_donor_fill`` of the validation gaps at every ridge strength, the other markers
        seen as ``self.seen`` says."""
        return _donor_fill(replace(model, seen=self.seen), src, self.va, self.vb, RIDGE)


def _co_missing(seen: np.ndarray, m: int, a_real: np.ndarray, va: np.ndarray, vb: np.ndarray) -> np.ndarray:
    """``seen`` with each validation window [va - 1, vb] missing the other markers that are
    missing at the same offsets of its real gap's window (starting at ``a_real - 1``);
    ``seen`` itself where no real gap has a marker missing with the target."""
    n = seen.shape[1]
    frames_v, gid = _gap_layout(va - 1, vb + 1)
    frames_r = np.clip(frames_v - va[gid] + a_real[gid], 0, n - 1)
    inside = (frames_v >= 0) & (frames_v < n)
    frames_v, frames_r = frames_v[inside], frames_r[inside]
    lost = ~seen[:, frames_r]
    lost[m] = False
    if not lost.any():
        return seen
    out = seen.copy()
    out[:, frames_v] &= ~lost
    return out


def _donor_fills(
    src: np.ndarray, seen: np.ndarray, runs_of: _Gaps, m: int, a: np.ndarray, b: np.ndarray,
    named: list[int], dist: Distances, val: _Validation, in_time: _InTime, interior: np.ndarray,
    rule_short: np.ndarray,
) -> _DonorFills:
    """Donor fills of marker m's gaps [a, b): the main donor model, then models on other
    donor sets (``_donor_sets``) for the gaps it cannot fill.

    Each model's ridge strength is the one that measured best on the validation gaps.
    Donors fill only the gaps where they (alone or blended) are expected to beat the
    (much cheaper) fill in time, or without validation, where the rule asks for them
    (gaps not ``rule_short``, and every gap at an edge).
    """
    n = seen.shape[1]
    lengths = (b - a).astype(np.float64)
    out = _DonorFills.empty(a, b)
    todo = np.ones(len(a), bool)
    for donors in _donor_sets(n, runs_of, m, a, b, named, dist):
        if not todo.any():
            break
        model = _fit_donor_model(src, val.present, seen, m, named, dist, donors)
        if model is None:
            continue
        measured = _measure_donor(model, src, val, in_time, lengths, interior)
        if val.measured:
            useful = todo & ~(interior & (measured.err >= in_time.err))
        else:
            useful = todo & ~(interior & rule_short)
        g = np.flatnonzero(useful)
        if len(g):
            out.add(model, src, a, b, g, measured)
        todo &= useful & ~out.ok
    return out
