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

Where the parts are: this module chooses and applies a fill per gap (``fill_gaps``,
``_fill_marker``); ``fill_in_time`` holds the fills in time, ``donors`` the donor models,
their fills and the distance constraints, ``validation`` the validation gaps and the
expected errors they give, ``layout`` the gap layout they all work in.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..markers import MarkerTable, Status
from .common import DEFAULT_UNLABELLED, Distances, distance_stats, one_blas_thread, seen_mask
from .donors import _bone_refine, _donor_fill, _donor_sets, _DonorModel, _fit_donor_model
from .fill_in_time import SPLINE_CONTEXT_S, TIME_FILLS, TIME_NAMES
from .layout import _gap_layout, _Gaps, _runs
from .validation import _InTime, _measure_donor, _Measured, _Validation

__all__ = ["GapRecord", "fill_gaps"]

PARALLEL_FILL_FRAMES = 20_000  # recordings at least this long fill two markers at a time
ROOM_MIN_ERROR_MM = 5.0  # the room-frame regressions are tried only for gaps expected worse than this
DEFAULT_SPLINE_MAX = 0.1  # s: the rule's threshold when there is nothing to measure on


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
