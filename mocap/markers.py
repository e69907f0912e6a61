"""The one data model every capture stage takes and returns: a marker table.

A ``MarkerTable`` is a time series of 3D marker positions (mm, NaN where missing) at a
fixed rate, with named events and, per sample, where the value came from (``Status``):
read as is, put back by relabelling, or filled. Readers produce it, cleaning stages
return a new one, writers store it. Parquet is its file form (``write_markers`` /
``read_markers``): QTM's own column naming ``<name> X/Y/Z`` plus ``frame`` and ``time``,
with the rate, events and subject kept in the file's metadata so it stands alone.
"""

from __future__ import annotations

import dataclasses
import json
import mmap
import os
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import DTypeLike

from dance.core.errors import InputError

__all__ = [
    "AXES",
    "SKELETONS",
    "Event",
    "MarkerTable",
    "Status",
    "marker_names",
    "page_backed",
    "read_markers",
    "release_after",
    "skeleton_edges",
    "transposed",
    "write_markers",
]

AXES = ("X", "Y", "Z")

# Plausibility limits of a capture: a value beyond them is damage, not a recording (and would
# overflow later: Rerun keeps times as int64 nanoseconds, frame numbers are int64).
MAX_FREQUENCY_HZ = 1e6
MIN_FREQUENCY_HZ = 1e-3
MAX_TIME_S = 1e9  # |time| of any frame or event (about 31 years)
MAX_FRAME = 2**53  # |frame number|: exact in a double
MAX_COORDINATE_MM = 1e9  # |coordinate| (1000 km)
_META_KEY = b"dance.markers"


class Status(IntEnum):
    """Where a sample's value came from (stored as uint8 in ``MarkerTable.status``).

    Attributes
    ----------
    MISSING
        No value (NaN).
    RAW
        As recorded under this marker's name.
    RELABELLED
        Recorded under a fragment's name, merged back onto this marker.
    SPLINE
        Filled by a polynomial in time.
    DONOR
        Filled from other markers (rigid body and regression).
    """

    MISSING = 0
    RAW = 1
    RELABELLED = 2
    SPLINE = 3
    DONOR = 4


@dataclass(frozen=True)
class Event:
    """A named instant of a capture (QTM ``EVENT`` lines, C3D events).

    Parameters
    ----------
    name
        The event's label.
    frame
        Its frame, in the source's frame numbering.
    time
        Its time, s, on the table's time axis.
    """

    name: str
    frame: int
    time: float


@dataclass
class MarkerTable:
    """Marker positions over time. ``positions[f, m]`` is marker ``names[m]`` at frame f.

    Parameters
    ----------
    positions
        (n_frames, n_markers, 3) float64, mm, NaN where missing (converted to float64).
    names
        One name per marker column.
    frequency
        Frame rate, Hz.
    first_frame
        The source's number of the first frame (QTM counts from 1).
    time_start
        Time of the first frame, s.
    events
        Named instants of the capture.
    status
        (n_frames, n_markers) uint8 of ``Status``; None: ``RAW`` where the sample is
        finite, ``MISSING`` elsewhere.
    subject
        The subject's name, where the file gives one.
    source
        Where the data came from (a path, or a generator's name).
    format
        The source's format (``qtm-tsv``, ``c3d``, ``parquet``…).
    meta
        Anything else a reader or generator reports (e.g. ``warnings``).

    Raises
    ------
    ValueError
        If ``positions`` is not (frames, markers, 3), or ``names`` or ``status`` do not
        match its shape.
    """

    positions: np.ndarray
    names: list[str]
    frequency: float
    first_frame: int = 1
    time_start: float = 0.0
    events: list[Event] = field(default_factory=list)
    status: np.ndarray | None = None
    subject: str | None = None
    source: str = ""
    format: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise ValueError(f"positions must be (frames, markers, 3), got {self.positions.shape}")
        self.names = [str(n) for n in self.names]
        if len(self.names) != self.positions.shape[1]:
            raise ValueError("one name per marker column is required")
        if self.status is None:
            p = self.positions
            finite = np.isfinite(p[..., 0]) & np.isfinite(p[..., 1]) & np.isfinite(p[..., 2])
            self.status = finite.astype(np.uint8) * np.uint8(Status.RAW)
        else:
            self.status = np.asarray(self.status, dtype=np.uint8)
            if self.status.shape != self.positions.shape[:2]:
                raise ValueError("status must be (frames, markers)")

    # -- shape and time ---------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        """Number of frames (rows)."""
        return int(self.positions.shape[0])

    @property
    def n_markers(self) -> int:
        """Number of marker columns."""
        return int(self.positions.shape[1])

    @property
    def frames(self) -> np.ndarray:
        """The source's frame number of each row (int64)."""
        return self.first_frame + np.arange(self.n_frames, dtype=np.int64)

    @property
    def time(self) -> np.ndarray:
        """The time of each row, s."""
        return self.time_start + np.arange(self.n_frames, dtype=np.float64) / self.frequency

    @property
    def duration(self) -> float:
        """Frames over the rate, s (one frame period longer than last minus first time)."""
        return self.n_frames / self.frequency

    # -- access -----------------------------------------------------------------------
    def index(self, name: str) -> int:
        """The column of a marker.

        Parameters
        ----------
        name
            The marker's name.

        Returns
        -------
        int
            Its column in ``positions`` and ``status``.

        Raises
        ------
        KeyError
            If there is no marker of that name.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no marker named {name!r}") from None

    def marker(self, name: str) -> np.ndarray:
        """Positions of one marker.

        Parameters
        ----------
        name
            The marker's name.

        Returns
        -------
        np.ndarray
            (n_frames, 3) mm, a view into the table.

        Raises
        ------
        KeyError
            If there is no marker of that name.
        """
        return self.positions[:, self.index(name), :]

    def missing(self) -> np.ndarray:
        """Which samples are missing.

        Returns
        -------
        np.ndarray
            (n_frames, n_markers) bool, True where a sample is not finite.
        """
        p = self.positions
        return ~(np.isfinite(p[..., 0]) & np.isfinite(p[..., 1]) & np.isfinite(p[..., 2]))

    def replace(self, **changes: object) -> MarkerTable:
        """A new table with some fields changed (arrays are not copied unless given).

        Parameters
        ----------
        **changes
            Fields and their new values (as ``dataclasses.replace`` takes them).

        Returns
        -------
        MarkerTable
            The new table; unchanged fields are shared with this one.
        """
        return dataclasses.replace(self, **changes)

    def copy(self) -> MarkerTable:
        """A deep copy: arrays, names, events and metadata.

        Returns
        -------
        MarkerTable
            A table that shares nothing mutable with this one.
        """
        return self.replace(
            positions=self.positions.copy(),
            names=list(self.names),
            status=self.status.copy(),
            events=list(self.events),
            meta=json.loads(json.dumps(self.meta, default=str)),
        )

    def select(self, names: list[str]) -> MarkerTable:
        """A table with only these markers, in this order (arrays copied).

        Parameters
        ----------
        names
            The markers to keep.

        Returns
        -------
        MarkerTable
            The table of those markers.

        Raises
        ------
        KeyError
            If a name is not a marker of this table.
        """
        idx = [self.index(n) for n in names]
        return self.replace(
            positions=self.positions[:, idx, :].copy(), names=list(names), status=self.status[:, idx].copy()
        )


# -- buffers a long recording can shrink in place -----------------------------------------
def page_backed(shape: tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
    """A zero-filled array in its own private anonymous memory mapping.

    Unlike a heap array, the part of it a later step no longer needs can be given back to
    the system (``release_after``): relabelling compacts the parsed positions in place
    and drops the merged fragments' share, so a long recording with many fragments is not
    held twice. Falls back to ``np.zeros`` where anonymous mappings are not available.

    Parameters
    ----------
    shape
        The array's shape.
    dtype
        Its element type.

    Returns
    -------
    np.ndarray
        The zero-filled, C-contiguous array.
    """
    count = int(np.prod(shape))
    nbytes = count * np.dtype(dtype).itemsize
    flags = getattr(mmap, "MAP_PRIVATE", 0) | getattr(mmap, "MAP_ANONYMOUS", 0)
    if nbytes == 0 or not hasattr(mmap, "MAP_ANONYMOUS"):
        return np.zeros(shape, dtype=dtype)
    return np.frombuffer(mmap.mmap(-1, nbytes, flags=flags), dtype=dtype, count=count).reshape(shape)


def release_after(a: np.ndarray, used_bytes: int) -> bool:
    """Give back the memory pages of ``a``'s buffer beyond its first ``used_bytes``.

    Reading them afterwards gives zeros.

    Parameters
    ----------
    a
        An array, or a view of one.
    used_bytes
        Bytes from the start of ``a``'s data that are still needed.

    Returns
    -------
    bool
        True if it could (``a`` is a view of a ``page_backed`` array, on a system that
        has ``MADV_DONTNEED``).
    """
    root = a
    while isinstance(root.base, np.ndarray):
        root = root.base
    buf = root.base.obj if isinstance(root.base, memoryview) else root.base
    if not isinstance(buf, mmap.mmap) or not hasattr(mmap, "MADV_DONTNEED"):
        return False
    start = a.__array_interface__["data"][0] - root.__array_interface__["data"][0] + used_bytes
    start = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE
    if start < len(buf):
        buf.madvise(mmap.MADV_DONTNEED, start, len(buf) - start)
    return True


# -- known marker sets: stick-figure edges for drawing ------------------------------------
#: Plug-in-Gait's pelvis and legs, shared by its full-body and lower-body sets
_PIG_PELVIS = [("RASI", "LASI"), ("LASI", "LPSI"), ("LPSI", "RPSI"), ("RPSI", "RASI")]
_PIG_LEGS = [
    ("RASI", "RTHI"), ("RTHI", "RKNE"), ("RKNE", "RTIB"), ("RTIB", "RANK"), ("RANK", "RHEE"),
    ("RANK", "RTOE"), ("RHEE", "RTOE"),
    ("LASI", "LTHI"), ("LTHI", "LKNE"), ("LKNE", "LTIB"), ("LTIB", "LANK"), ("LANK", "LHEE"),
    ("LANK", "LTOE"), ("LHEE", "LTOE"),
]
SKELETONS: dict[str, list[tuple[str, str]]] = {
    # the 14-marker Pro Reflex set of the thesis (and of `dance synth ymca`)
    "proreflex14": [
        ("HEAD", "STERNUM"),
        ("STERNUM", "R_SHOULDER"), ("STERNUM", "L_SHOULDER"),
        ("R_SHOULDER", "R_ELBOW"), ("R_ELBOW", "R_WRIST"),
        ("L_SHOULDER", "L_ELBOW"), ("L_ELBOW", "L_WRIST"),
        ("R_SHOULDER", "R_HIP"), ("L_SHOULDER", "L_HIP"), ("R_HIP", "L_HIP"),
        ("R_HIP", "R_KNEE"), ("R_KNEE", "R_ANKLE"),
        ("L_HIP", "L_KNEE"), ("L_KNEE", "L_ANKLE"),
    ],
    # Vicon Plug-in-Gait full body
    "plugin-gait": [
        ("LFHD", "RFHD"), ("RFHD", "RBHD"), ("RBHD", "LBHD"), ("LBHD", "LFHD"),
        ("C7", "CLAV"), ("CLAV", "STRN"), ("C7", "T10"),
        ("C7", "RSHO"), ("C7", "LSHO"), ("CLAV", "RSHO"), ("CLAV", "LSHO"),
        ("RSHO", "RUPA"), ("RUPA", "RELB"), ("RELB", "RFRM"), ("RFRM", "RWRA"), ("RWRA", "RWRB"),
        ("RWRA", "RFIN"), ("RWRB", "RFIN"),
        ("LSHO", "LUPA"), ("LUPA", "LELB"), ("LELB", "LFRM"), ("LFRM", "LWRA"), ("LWRA", "LWRB"),
        ("LWRA", "LFIN"), ("LWRB", "LFIN"),
        *_PIG_PELVIS, *_PIG_LEGS,
        ("STRN", "RASI"), ("STRN", "LASI"), ("T10", "RPSI"), ("T10", "LPSI"),
    ],
    # its lower body (the clinical gait set), either pelvis: RPSI/LPSI or one SACR
    "plugin-gait-lower": [*_PIG_PELVIS, ("RASI", "SACR"), ("LASI", "SACR"), *_PIG_LEGS],
}


def skeleton_edges(names: list[str]) -> tuple[str | None, list[tuple[int, int]]]:
    """The best-matching known marker set and its edges as index pairs into ``names``.

    A set matches when at least 60 % of its markers are present; edges with a missing end
    are dropped.

    Parameters
    ----------
    names
        The table's marker names.

    Returns
    -------
    set_name : str or None
        The key of ``SKELETONS`` that matches best; None for an unknown marker set.
    edges : list of (int, int)
        Its edges as column pairs (empty for an unknown marker set).
    """
    position = {n: i for i, n in enumerate(names)}
    best: tuple[str | None, list[tuple[int, int]]] = (None, [])
    best_score = 0.0
    for set_name, edges in SKELETONS.items():
        wanted = {n for e in edges for n in e}
        score = len(wanted & position.keys()) / len(wanted)
        if score >= 0.6 and score > best_score:
            kept = [(position[a], position[b]) for a, b in edges if a in position and b in position]
            best, best_score = (set_name, kept), score
    return best


# -- Parquet ------------------------------------------------------------------------------
def _column_names(names: list[str]) -> list[str]:
    return [f"{n} {a}" for n in names for a in AXES]


#: Rows per Parquet row group: bounds the writer's memory and keeps each block's
#: transpose (frames × markers × 3 → columns) in cache.
ROW_GROUP = 65_536


def transposed(block: np.ndarray, tile: int = 1024) -> np.ndarray:
    """``block.T`` as a C-contiguous array, copied in tiles of rows that stay in cache.

    Three times faster than one ``ascontiguousarray`` of a whole row group.

    Parameters
    ----------
    block
        A 2-D array.
    tile
        Rows of ``block`` copied at a time.

    Returns
    -------
    np.ndarray
        The transpose, C-contiguous.
    """
    out = np.empty(block.shape[::-1], dtype=block.dtype)
    for lo in range(0, block.shape[0], tile):
        out[:, lo:lo + tile] = block[lo:lo + tile].T
    return out


def write_markers(table: MarkerTable, path: str | os.PathLike) -> None:
    """Write ``table`` as Parquet: ``frame``, ``time``, then ``<name> X/Y/Z`` in mm.

    Status codes follow as one uint8 column per marker (``<name> status``) so that a later
    stage can tell recorded from filled samples; rate, events, subject and source go into
    the file's metadata. Written a row group at a time, so memory beyond the table itself
    stays small.

    Parameters
    ----------
    table
        The markers.
    path
        The file, written directly: use a temp path from ``OutputSet`` for an atomic write.
    """
    fields = ["frame", "time", *_column_names(table.names), *(f"{n} status" for n in table.names)]
    types = [pa.int64(), pa.float64()] + [pa.float64()] * (3 * table.n_markers) + [pa.uint8()] * table.n_markers
    meta = {
        "frequency_hz": table.frequency,
        "first_frame": table.first_frame,
        "time_start": table.time_start,
        "markers": table.names,
        "events": [dataclasses.asdict(e) for e in table.events],
        "subject": table.subject,
        "source": table.source,
        "format": table.format,
    }
    schema = pa.schema([pa.field(f, t) for f, t in zip(fields, types)]).with_metadata(
        {_META_KEY: json.dumps(meta, sort_keys=True).encode()}
    )
    frames, times = table.frames, table.time
    # dictionary encoding only where values repeat (status codes): on coordinates it is
    # tried and abandoned page after page, a quarter of the write time for nothing.
    # Coordinates are byte-stream split (each byte of the doubles in a stream of its own)
    # and snappy-compressed: 2.4 times as fast to write as plain zstd, for 0.62 of the raw
    # size on C3D's float32-born values (zstd 0.60) and 0.79 on a TSV's 3-decimal ones
    # (zstd 0.39): an hour at 200 Hz writes in 0.5 s instead of 1.2 s.
    status_columns = [f"{n} status" for n in table.names]
    with pq.ParquetWriter(path, schema, compression="snappy", use_dictionary=status_columns,
                          use_byte_stream_split=_column_names(table.names)) as writer:
        for lo in range(0, max(table.n_frames, 1), ROW_GROUP):
            hi = min(lo + ROW_GROUP, table.n_frames)
            xyz = transposed(table.positions[lo:hi].reshape(hi - lo, -1))  # (3M, rows)
            status = transposed(table.status[lo:hi])  # (M, rows)
            arrays = [pa.array(frames[lo:hi]), pa.array(times[lo:hi])]
            arrays += [pa.array(col) for col in xyz] + [pa.array(col) for col in status]
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))


def _open_markers(path: str | os.PathLike) -> tuple[pq.ParquetFile, dict, list[str]]:
    """(ParquetFile, its metadata dict, marker names) of a markers file, or ``InputError``."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    try:
        pf = pq.ParquetFile(path)
        schema = pf.schema_arrow
    except Exception as exc:  # pyarrow raises many kinds; all mean "not a readable parquet"
        raise InputError(path, f"not a readable Parquet file ({type(exc).__name__})") from None
    meta_raw = (schema.metadata or {}).get(_META_KEY)
    try:
        meta = json.loads(meta_raw) if meta_raw else {}
    except ValueError:
        raise InputError(path, "damaged marker metadata (not JSON)") from None
    if not isinstance(meta, dict):
        raise InputError(path, "damaged marker metadata (not a JSON object)")
    columns = schema.names
    names = meta.get("markers")
    if names is None:
        names = []
        for c in columns:
            if c.endswith(" X") and c[:-2] not in names:
                names.append(c[:-2])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError(path, "damaged marker metadata (markers is not a list of names)")
    missing = [c for c in _column_names(names) if c not in columns]
    if missing:
        raise InputError(path, f"missing column {missing[0]!r}")
    return pf, meta, names


def _scatter(block: np.ndarray, columns: list[np.ndarray], rows: int = 2048) -> None:
    """``block[:, k] = columns[k]``, a few thousand rows at a time: writing whole columns
    into a wide row-major array misses the cache on every element (six times slower)."""
    for lo in range(0, len(block), rows):
        sub = block[lo:lo + rows]
        for k, col in enumerate(columns):
            sub[:, k] = col[lo:lo + rows]


def marker_names(path: str | os.PathLike) -> list[str]:
    """The marker names of a markers file (read from its metadata; no data is read).

    Parameters
    ----------
    path
        A file written by ``write_markers`` (or any Parquet with ``<name> X/Y/Z``).

    Returns
    -------
    list of str
        The names, in column order.

    Raises
    ------
    InputError
        If the file is missing, not Parquet, or its marker metadata or columns are damaged.
    """
    return list(_open_markers(path)[2])


def read_markers(path: str | os.PathLike, markers: list[str] | None = None, *, step: int = 1) -> MarkerTable:
    """Read a table written by ``write_markers`` (or any Parquet with ``<name> X/Y/Z``).

    Read a row group at a time straight into the result, so that only the result and one
    row group are ever held (a whole-file read would hold the data twice).

    Parameters
    ----------
    path
        The markers file.
    markers
        Only these markers, in this order; None: all.
    step
        Only every step-th frame, e.g. to draw a long recording: the table's rate is then
        divided by ``step``, so its times stay right; its frame numbers then count the
        rows kept.

    Returns
    -------
    MarkerTable
        The table, with the statuses written (all ``RAW``/``MISSING`` for a file without
        status columns).

    Raises
    ------
    InputError
        If the file is missing, not a readable Parquet file, has no such marker, or its
        metadata is damaged or out of range.
    ValueError
        If ``step`` is not a positive integer.
    """
    path = Path(path)
    pf, meta, names = _open_markers(path)
    if markers is not None:
        unknown = [m for m in markers if m not in names]
        if unknown:
            raise InputError(path, f"no marker {unknown[0]!r} (the file has: {', '.join(names)})")
        names = list(markers)
    if not (isinstance(step, int) and step >= 1):
        raise ValueError(f"step must be a positive integer, got {step!r}")
    rows = _read_rows(path, pf, names, step, with_times=meta.get("frequency_hz") is None)
    freq, first_frame, time_start, events = _timing(path, meta, rows, pf.metadata.num_rows)
    return MarkerTable(
        positions=rows.positions,
        names=list(names),
        frequency=freq / step,
        first_frame=first_frame,
        time_start=time_start,
        events=events,
        status=rows.status,
        subject=meta.get("subject"),
        source=meta.get("source", str(path)),
        format=meta.get("format", "parquet"),
    )


@dataclass
class _Rows:
    """What ``_read_rows`` read: the data, and what the metadata may lack."""

    positions: np.ndarray  # (n, markers, 3)
    status: np.ndarray | None  # (n, markers), None when the file has no status columns
    first_row: dict[str, float]  # ``frame`` and ``time`` of the file's first row, where present
    times: list[np.ndarray]  # the first row groups' times (only when asked: to tell the rate)


def _read_rows(path: Path, pf: pq.ParquetFile, names: list[str], step: int, *, with_times: bool) -> _Rows:
    """Every step-th row of markers ``names``, a row group at a time into the result."""
    columns = pf.schema_arrow.names
    with_status = all(f"{name} status" in columns for name in names)
    wanted = _column_names(names) + ([f"{n} status" for n in names] if with_status else [])
    if "time" in columns:
        wanted.append("time")
    if "frame" in columns:
        wanted.append("frame")
    n = -(-pf.metadata.num_rows // step)
    out = _Rows(np.empty((n, len(names), 3), dtype=np.float64),
                np.empty((n, len(names)), dtype=np.uint8) if with_status else None, {}, [])
    lo = 0  # first file row of this row group
    try:
        for g in range(pf.metadata.num_row_groups):
            rg = pf.read_row_group(g, columns=wanted)
            rows = rg.num_rows
            take = slice((-lo) % step, rows, step)  # the rows of this group at a multiple of step
            into = slice(-(-lo // step), -(-(lo + rows) // step))
            coords = [rg.column(c).to_numpy(zero_copy_only=False)[take] for c in _column_names(names)]
            _scatter(out.positions[into].reshape(-1, len(coords)), coords)
            if out.status is not None:
                _scatter(out.status[into], [rg.column(f"{n} status").to_numpy(zero_copy_only=False)[take] for n in names])
            if lo == 0 and rows:
                for c in ("frame", "time"):
                    if c in rg.column_names:
                        out.first_row[c] = rg.column(c)[0].as_py()
            if with_times and "time" in rg.column_names and len(out.times) < 2:
                out.times.append(rg.column("time").to_numpy(zero_copy_only=False))
            lo += rows
            del rg
    except Exception as exc:  # pyarrow: truncated or damaged pages, columns of another type, ...
        raise InputError(path, f"not a readable Parquet file ({type(exc).__name__})") from None
    return out


def _timing(path: Path, meta: dict, rows: _Rows, n_all: int) -> tuple[float, int, float, list[Event]]:
    """Rate, first frame, start time and events of a markers file: from its metadata, else
    from its ``frame``/``time`` columns; ``InputError`` where damaged or out of range."""
    freq = meta.get("frequency_hz")
    if freq is None:
        t = np.concatenate(rows.times) if rows.times else np.zeros(0)
        if len(t) < 2:
            raise InputError(path, "cannot tell the frame rate (no metadata, no time column)")
        freq = float(round(1.0 / np.median(np.diff(t)), 6))
    try:
        freq = float(freq)
        first_frame = int(meta.get("first_frame", rows.first_row.get("frame", 1)))
        time_start = float(meta.get("time_start", rows.first_row.get("time", 0.0)))
        events = [Event(str(e["name"]), int(e["frame"]), float(e["time"])) for e in meta.get("events", [])]
    except (KeyError, TypeError, ValueError, OverflowError):
        raise InputError(path, "damaged marker metadata (rate, first frame, time or events)") from None
    if not MIN_FREQUENCY_HZ <= freq <= MAX_FREQUENCY_HZ:  # NaN fails too
        raise InputError(path, f"damaged marker metadata (frame rate {freq!r} Hz)")
    end = time_start + n_all / freq
    if not (abs(time_start) <= MAX_TIME_S and abs(end) <= MAX_TIME_S and abs(first_frame) <= MAX_FRAME
            and all(abs(e.time) <= MAX_TIME_S and abs(e.frame) <= MAX_FRAME for e in events)):
        raise InputError(path, "damaged marker metadata (times or frame numbers out of range)")
    return freq, first_frame, time_start, events
