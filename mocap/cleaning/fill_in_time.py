"""The fills in time: a marker's gap filled from its own samples on either side.

Three candidates, each measured on the validation gaps (``validation``): linear
interpolation, a least-squares quintic polynomial through ``SPLINE_CONTEXT_S`` of samples
on each side (robust to noise in long gaps), and an interpolating cubic spline through the
marker's trajectory (the best at a few frames of smooth motion). Each takes the marker's
positions (n, 3), its presence, the gaps [a, b) and the context in samples, and returns the
fill in the gap layout (``layout._gap_layout``).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.interpolate import CubicSpline

from .layout import _gap_layout

SPLINE_CONTEXT_S = 0.12  # samples used on each side of a gap by the polynomial
SPLINE_DEGREE = 5
CUBIC_KNOTS = 6  # present samples on each side of a gap that the cubic spline goes through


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
