"""Where a marker's gaps are, and the one layout every gap filler works in.

The fillers work on all gaps of a marker at once: the frames of gaps [a, b) concatenated
in gap order (``_gap_layout``), each frame tagged with its gap's index, so one vectorised
step serves every gap.
"""

from __future__ import annotations

import numpy as np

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


def _per_gap_mean(err: np.ndarray, gid: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(gid, weights=err, minlength=n) / np.maximum(np.bincount(gid, minlength=n), 1)
