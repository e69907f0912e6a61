"""Measuring the gap fills on the recording itself: validation gaps and expected errors.

Gaps of the same lengths as a marker's real ones are cut into its own data (``_Validation``),
every candidate fills them, and each real gap's expected error for a candidate is the median
of its errors on the validation gaps of similar length (×/÷ 2). ``_measure_donor`` does this
for a donor model: its ridge strength, its error alone, held to the donors' distances, and
blended with the fill in time (``_blend_stats``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .common import norm
from .donors import _bone_refine, _donor_fill, _DonorModel
from .fill_in_time import TIME_FILLS
from .layout import _gap_layout, _per_gap_mean

RIDGE = (1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 1e6)  # candidates; validation picks one per marker
RIDGE_DEFAULT = 1e-2  # when there is nothing to validate on
MAX_VALIDATION = 40  # artificial gaps per marker next to its real ones
MIN_SIMILAR = 8  # validation gaps of similar length wanted for each gap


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
