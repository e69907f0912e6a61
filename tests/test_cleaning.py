"""Relabelling and gap filling (mocap.cleaning) on real and synthetic captures.

The real tennis serve (../shared/data) is the ground truth for gap filling: its ``_nan``
copy has RSHO missing in 10 real occlusion gaps and equals the complete file elsewhere.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.cleaning import (
    DEFAULT_UNLABELLED,
    GapRecord,
    RelabelRecord,
    fill_gaps,
    relabel_fragments,
)
from mocap.cleaning.common import rotations, svd_rotations
from mocap.formats import read_c3d
from mocap.markers import MarkerTable, Status

ARM = ["RSHO", "RUPA", "RELB", "RFRM", "RWRA", "RWRB", "RFIN", "LUPA", "LELB", "LWRA"]


@functools.cache
def _read_tennis(folder: str):
    return read_c3d(Path(folder) / "kinematics_tennis_serve.c3d"), read_c3d(Path(folder) / "kinematics_tennis_serve_nan.c3d")


@pytest.fixture
def tennis(shared_data):
    """(complete, with RSHO's real gaps), read once per session; tests copy before changing."""
    return _read_tennis(str(shared_data))


def _err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


# --------------------------------------------------------------------------- gap filling
def test_tennis_rsho_real_gaps_beat_every_baseline(tennis):
    full, holed = tennis
    m = holed.index("RSHO")
    miss = holed.missing()[:, m]
    assert miss.sum() == 145
    before = holed.positions.copy()
    out, gaps = fill_gaps(holed)
    assert np.array_equal(holed.positions, before, equal_nan=True), "input modified"
    rsho = [g for g in gaps if g.marker == "RSHO"]
    assert len(rsho) == 10 and sum(g.n_frames for g in rsho) == 145
    assert all(g.method in ("spline", "donor") for g in rsho)
    err = _err(out.positions[miss, m], full.positions[miss, m])
    # measured 3.4 mm; baselines: linear 65.6, cubic spline 26.0, rigid body 13.4, PCA 15.2
    assert err.mean() <= 7.0, err.mean()
    assert np.all(np.isin(out.status[miss, m], [Status.SPLINE, Status.DONOR]))
    keep = ~miss
    assert np.array_equal(out.positions[keep, m], holed.positions[keep, m])
    assert (out.status[keep, m] == Status.RAW).all()
    # every other marker is complete and untouched
    assert not out.missing().any()


def test_tennis_artificial_gaps_in_other_markers(tennis):
    full, _ = tennis
    rng = np.random.default_rng(7)
    pos = full.positions.copy()
    names = ["LSHO", "RELB", "LWRA", "RFIN", "LKNE", "RTOE", "C7", "LFHD"]
    for name in names:
        m = full.index(name)
        for s in rng.choice(np.arange(30, full.n_frames - 80, 90), 3, replace=False):
            pos[s:s + rng.integers(10, 41), m] = np.nan
    holed = full.replace(positions=pos, status=None)
    holed.__post_init__()
    out, gaps = fill_gaps(holed)
    miss = holed.missing()
    assert not out.missing().any()
    err = _err(out.positions[miss], full.positions[miss])
    assert err.mean() <= 8.0, err.mean()  # measured ≈ 3 mm
    assert {g.marker for g in gaps} == set(names)


def test_fill_meets_the_samples_at_both_ends(tennis):
    _, holed = tennis
    out, gaps = fill_gaps(holed)
    m = holed.index("RSHO")
    x = out.positions[:, m]
    step = np.linalg.norm(np.diff(holed.positions[:, m], axis=0), axis=1)
    typical = np.nanpercentile(step, 95)
    for g in gaps:
        a = g.start_frame - holed.first_frame
        b = a + g.n_frames
        # entering and leaving the fill is no bigger a step than the motion itself makes
        assert np.linalg.norm(x[a] - x[a - 1]) <= 1.5 * typical
        assert np.linalg.norm(x[b] - x[b - 1]) <= 1.5 * typical


def _synthetic(n: int = 1200, freq: float = 200.0, seed: int = 0, noise: float = 1.0) -> MarkerTable:
    """A rigid 4-marker 'trunk' turning and swaying, and a 2-segment 'arm' on it, 1 mm noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / freq
    yaw = 0.6 * np.sin(2 * np.pi * 0.3 * t)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.stack([np.stack([c, -s, 0 * c], 1), np.stack([s, c, 0 * c], 1), np.tile([0, 0, 1.0], (n, 1))], 1)
    origin = np.stack([300 * np.sin(2 * np.pi * 0.2 * t), 100 * t, 1000 + 20 * np.sin(2 * np.pi * 1.0 * t)], 1)
    body = np.array([[0, 0, 500], [150, 0, 450], [-150, 0, 450], [0, 80, 250.0]])
    trunk = np.einsum("nij,kj->nki", R, body) + origin[:, None]
    shoulder = body[1]
    el = 0.8 + 0.6 * np.sin(2 * np.pi * 0.7 * t)
    elbow_l = shoulder + np.stack([280 * np.sin(el), 0 * el, -280 * np.cos(el)], 1)
    wr = el + 0.9 * np.sin(2 * np.pi * 0.9 * t + 1)
    wrist_l = elbow_l + np.stack([250 * np.sin(wr), 0 * wr, -250 * np.cos(wr)], 1)
    arm = np.stack([np.einsum("nij,nj->ni", R, p) + origin for p in (elbow_l, wrist_l)], 1)
    pos = np.concatenate([trunk, arm], axis=1) + rng.normal(0, noise, (n, 6, 3))
    return MarkerTable(pos, ["HEAD", "R_SHO", "L_SHO", "PELVIS", "R_ELB", "R_WRI"], freq)


def test_max_gap_edges_and_fragments_on_synthetic():
    truth = _synthetic()
    clean = _synthetic(noise=0.0).positions
    pos = truth.positions.copy()
    pos[100:130, 4] = np.nan  # 150 ms: filled
    pos[400:700, 5] = np.nan  # 1.5 s: longer than max_gap, stays missing
    pos[:20, 0] = np.nan  # leading gap on a rigid-trunk marker: donors only
    pos[-15:, 1] = np.nan  # trailing gap
    frag = np.full((truth.n_frames, 1, 3), np.nan)
    frag[800:900, 0] = truth.positions[800:900, 5] + 400.0  # a ghost nobody claims
    table = MarkerTable(np.concatenate([pos, frag], axis=1), truth.names + ["New 0007"], truth.frequency, first_frame=11)
    out, gaps = fill_gaps(table, max_gap=1.0)
    by = {(g.marker, g.start_frame): g for g in gaps}
    assert by[("R_ELB", 111)].method in ("spline", "donor") and by[("R_ELB", 111)].n_frames == 30
    assert by[("R_WRI", 411)] == GapRecord("R_WRI", 411, 300, "unfilled")
    assert np.isnan(out.positions[400:700, 5]).all()
    assert by[("HEAD", 11)].method == "donor"
    assert by[("R_SHO", 11 + truth.n_frames - 15)].method == "donor"
    assert _err(out.positions[100:130, 4], clean[100:130, 4]).mean() < 3.0
    # an edge gap keeps the offset of its one neighbouring sample, noise (1 mm/axis) and all
    for m, sl in ((0, slice(0, 20)), (1, slice(-15, None))):
        assert _err(out.positions[sl, m], clean[sl, m]).mean() < 6.0
    # the fragment: neither filled nor reported
    assert "New 0007" not in {g.marker for g in gaps}
    assert np.isnan(out.positions[:800, 6]).all()
    assert by[("R_WRI", 411)].to_dict() == {"marker": "R_WRI", "start_frame": 411, "n_frames": 300, "method": "unfilled",
                                            "fill": "", "expected_mm": None}
    filled = by[("R_ELB", 111)]  # what filled it, and how well that measured on gaps cut into the marker's own data
    assert filled.fill.split("+")[0].removesuffix("-bones") in ("linear", "quintic", "cubic", "donor", "room", "pca"), filled
    assert filled.expected_mm is not None and 0 < filled.expected_mm < 10


def test_fixed_rule_splits_by_length():
    truth = _synthetic(seed=1)
    pos = truth.positions.copy()
    pos[200:205, 4] = np.nan  # 25 ms
    pos[500:560, 4] = np.nan  # 300 ms
    table = MarkerTable(pos, truth.names, truth.frequency)
    _, gaps = fill_gaps(table, spline_max=0.05)
    assert [(g.n_frames, g.method) for g in gaps] == [(5, "spline"), (60, "donor")]
    _, gaps = fill_gaps(table, max_gap=0.1)
    assert gaps[0].method in ("spline", "donor") and gaps[1].method == "unfilled"


def test_in_place_variants_give_the_same_result():
    truth = _synthetic(seed=2)
    pos = truth.positions.copy()
    frag = np.full((truth.n_frames, 2, 3), np.nan)
    frag[610:, 0] = pos[610:, 5]
    pos[600:, 5] = np.nan  # the wrist lost, back as a fragment
    frag[100:140, 1] = pos[100:140, 4] + 300.0  # a ghost
    pos[300:330, 4] = np.nan
    pos[700:720, 0] = np.nan
    names = truth.names + ["New 0001", "New 0002"]
    make = lambda: MarkerTable(np.concatenate([pos, frag], axis=1), names, truth.frequency)  # noqa: E731
    original = make()
    a, rep_a = relabel_fragments(original)
    a, gaps_a = fill_gaps(a)
    assert np.array_equal(original.positions, np.concatenate([pos, frag], axis=1), equal_nan=True)
    b, rep_b = relabel_fragments(make(), copy=False)
    b, gaps_b = fill_gaps(b, copy=False)
    assert rep_a == rep_b and gaps_a == gaps_b and a.names == b.names == truth.names + ["New 0002"]
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    assert np.array_equal(a.status, b.status)
    assert [r.marker for r in rep_a.relabels] == ["R_WRI"]


def test_fast_rotations_match_the_svd():
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3000, 3, 3)))
    q[np.linalg.det(q) < 0, :, 0] *= -1
    s = np.abs(rng.normal(size=(3000, 3))) + 0.1
    H = q * s[:, None, :] @ np.linalg.qr(rng.normal(size=(3000, 3, 3)))[0]
    H[:7, :, 2] = 0.0  # singular: collinear donors
    R = rotations(H)
    assert np.allclose(R, svd_rotations(H), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)


# ---------------------------------------------------------------------------- relabelling
def _cut(full: MarkerTable, markers: list[str], seed: int, n_first: int = 1):
    """Cut each marker into two pieces around a 10–40-frame gap; the later piece becomes a
    fragment column; columns shuffled. Returns the table and fragment -> marker truth."""
    rng = np.random.default_rng(seed)
    n = full.n_frames
    cols = [full.positions[:, i].copy() for i in range(full.n_markers)]
    names = list(full.names)
    truth = {}
    for k, name in enumerate(markers):
        m = full.index(name)
        s, gap = int(rng.integers(100, n - 200)), int(rng.integers(10, 41))
        frag = np.full((n, 3), np.nan)
        frag[s + gap:] = full.positions[s + gap:, m]
        cols[m][s:] = np.nan
        cols.append(frag)
        names.append(f"New {n_first + k:04d}")
        truth[names[-1]] = name
    order = rng.permutation(len(names))
    return MarkerTable(np.stack([cols[i] for i in order], 1), [names[i] for i in order], full.frequency), truth


def test_tennis_cut_arm_markers_all_go_back(tennis):
    full, _ = tennis
    table, truth = _cut(full, ARM, seed=0)
    out, report = relabel_fragments(table)
    got = {r.fragment: r.marker for r in report.relabels}
    assert got == truth
    assert report.unassigned == []
    assert sorted(out.names) == sorted(full.names)
    for name in ARM:
        x = out.marker(name)
        ok = np.isfinite(x[:, 0])
        assert np.array_equal(x[ok], full.marker(name)[ok])  # exactly the recorded samples
    rec = next(r for r in report.relabels if r.marker == "RELB")
    frag = next(f for f, m in truth.items() if m == "RELB")
    seen = np.flatnonzero(np.isfinite(table.marker(frag)[:, 0]))
    assert rec == RelabelRecord(frag, "RELB", int(table.first_frame + seen[0]), len(seen))
    assert (out.status[seen, out.index("RELB")] == Status.RELABELLED).all()


def test_tennis_cut_no_wrong_merge_over_seeds(tennis):
    full, _ = tennis
    merged = 0
    for seed in range(1, 6):
        table, truth = _cut(full, ARM, seed=seed, n_first=100 * seed)
        _, report = relabel_fragments(table)
        for r in report.relabels:
            assert truth[r.fragment] == r.marker, (seed, r)
        merged += len(report.relabels)
    assert merged >= 48  # of 50 (measured: 57 of 60 seeds put all ten back)


def _base(full):
    return [full.positions[:, i].copy() for i in range(full.n_markers)], list(full.names)


def _piece(full, name, start, end=None):
    col = np.full((full.n_frames, 3), np.nan)
    col[start:end] = full.marker(name)[start:end]
    return col


def _table(full, cols, names, seed):
    order = np.random.default_rng(seed).permutation(len(names))
    return MarkerTable(np.stack([cols[i] for i in order], 1), [names[i] for i in order], full.frequency)


@pytest.mark.parametrize("s", [150, 420, 800])
def test_tennis_hard_cases(tennis, s):
    full, _ = tennis
    # ghosts: a static reflection near the lost wrist, and a point riding 120 mm off the elbow
    cols, names = _base(full)
    cols[full.index("RWRA")][s:] = np.nan
    cols.append(_piece(full, "RWRA", s + 20))
    ghost = np.full((full.n_frames, 3), np.nan)
    ghost[s + 5:s + 80] = full.marker("RWRA")[s - 1] + [150.0, 0, 0]
    cols[full.index("RELB")][s + 100:s + 140] = np.nan
    rider = np.full((full.n_frames, 3), np.nan)
    rider[s + 100:s + 140] = full.marker("RELB")[s + 100:s + 140] + [0, 120.0, 0]
    cols += [ghost, rider]
    names += ["New 0001", "New 0002", "New 0003"]
    _, report = relabel_fragments(_table(full, cols, names, s))
    assert {r.fragment: r.marker for r in report.relabels} == {"New 0001": "RWRA"}
    assert sorted(report.unassigned) == ["New 0002", "New 0003"]

    # two markers lost at the same moment
    cols, names = _base(full)
    cols[full.index("RELB")][s:] = np.nan
    cols[full.index("RWRA")][s:] = np.nan
    cols += [_piece(full, "RELB", s + 15), _piece(full, "RWRA", s + 25)]
    names += ["New 0011", "New 0012"]
    _, report = relabel_fragments(_table(full, cols, names, s + 1))
    assert {r.fragment: r.marker for r in report.relabels} == {"New 0011": "RELB", "New 0012": "RWRA"}

    # reappearing with no gap at all, and with two frames of overlap
    cols, names = _base(full)
    cols[full.index("RFIN")][s:] = np.nan
    cols[full.index("LWRA")][s + 50:] = np.nan
    cols += [_piece(full, "RFIN", s), _piece(full, "LWRA", s + 48)]
    names += ["New 0021", "New 0022"]
    out, report = relabel_fragments(_table(full, cols, names, s + 2))
    assert {r.fragment: r.marker for r in report.relabels} == {"New 0021": "RFIN", "New 0022": "LWRA"}
    assert np.array_equal(out.marker("LWRA"), full.marker("LWRA"))
    assert next(r for r in report.relabels if r.marker == "LWRA").n_frames == full.n_frames - s - 50

    # one marker back in two fragments, one after the other
    cols, names = _base(full)
    cols[full.index("RWRB")][s:] = np.nan
    cols += [_piece(full, "RWRB", s + 12, s + 90), _piece(full, "RWRB", s + 104)]
    names += ["New 0031", "New 0032"]
    _, report = relabel_fragments(_table(full, cols, names, s + 3))
    assert {r.fragment: r.marker for r in report.relabels} == {"New 0031": "RWRB", "New 0032": "RWRB"}


def test_relabel_without_fragments_and_custom_pattern():
    truth = _synthetic(n=600)
    out, report = relabel_fragments(truth)
    assert report.relabels == [] and report.unassigned == []
    assert out.names == truth.names and out.positions is truth.positions
    pos = truth.positions.copy()
    frag = np.full((truth.n_frames, 1, 3), np.nan)
    frag[310:, 0] = pos[310:, 5]
    pos[300:, 5] = np.nan
    table = MarkerTable(np.concatenate([pos, frag], axis=1), truth.names + ["*unlabeled*3"], truth.frequency)
    assert relabel_fragments(table)[1].relabels == []  # not a QTM name: a marker
    out, report = relabel_fragments(table, r"^\*unlabeled\*\d+$")
    assert report.to_dict() == {
        "relabels": [{"fragment": "*unlabeled*3", "marker": "R_WRI", "start_frame": 311, "n_frames": 290}],
        "unassigned": [],
    }
    assert out.names == truth.names
    assert DEFAULT_UNLABELLED == r"^New \d+$"


def test_ymca_capture_relabel_and_fill_against_truth(repo):
    raw, truth_path = repo / "data" / "raw" / "ymca.tsv", repo / "data" / "raw" / "ymca.truth.parquet"
    from mocap.formats import read_qtm_tsv

    table = read_qtm_tsv(raw)
    truth = pd.read_parquet(truth_path)
    relabelled, report = relabel_fragments(table)
    assert report.unassigned == []
    names = relabelled.names
    true = np.stack([truth[[f"{n} X", f"{n} Y", f"{n} Z"]].to_numpy() for n in names], axis=1)
    for r in report.relabels:  # each merge put the fragment on the marker it came from
        m = names.index(r.marker)
        rows = relabelled.status[:, m] == Status.RELABELLED
        assert _err(relabelled.positions[rows, m], true[rows, m]).mean() < 5.0
    frags = [n for n in table.names if n.startswith("New ")]
    assert len(report.relabels) == len(frags)
    filled, _gaps = fill_gaps(relabelled)
    miss = relabelled.missing()
    assert not filled.missing().any()
    err = _err(filled.positions[miss], true[miss])
    assert err.mean() <= 3.0, err.mean()  # measured 1.3 mm (noise 1 mm)
