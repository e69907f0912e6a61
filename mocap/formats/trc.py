"""Reading a TRC file (OpenSim's and Motion Analysis' tab-separated marker format).

The layout, as OpenSim reads and writes it::

    PathFileType  4  (X/Y/Z)  walk.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    200  200  1441  14  mm  200  1  1441
    Frame#  Time  HEAD        STERNUM  ...
                  X1  Y1  Z1  X2  Y2  Z2  ...
    (a blank line, often)
    1  0.000  12.3  45.6  78.9  ...

Units are ``mm``, ``cm`` or ``m``; a missing sample is empty cells or ``NaN``. A row
that stops early (some exporters leave out the markers at its end that were not seen)
has those markers missing, and ``meta["warnings"]`` counts such rows.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from dance.core.errors import InputError

from ..markers import AXES, MAX_COORDINATE_MM, MAX_FRAME, MAX_FREQUENCY_HZ, MAX_TIME_S, MIN_FREQUENCY_HZ, MarkerTable
from ._checks import check_time_axis, checked_size

__all__ = ["TRC_UNITS", "read_trc"]

#: The units a TRC file may give, and how many mm one of them is.
TRC_UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0}

_HEADER_LINES = 5  # PathFileType, keys, values, marker names, X1 Y1 Z1
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
_MISSING = re.compile(r"|[+-]?nan", re.IGNORECASE)
#: The characters of a row of plain numbers and NaN: within them, ``float`` accepts what
#: ``_NUMBER`` and ``_MISSING`` do (and no ``inf``, ``1_000`` or other digits).
_PLAIN = re.compile(r"[0-9eE+\-. \tNnAa]*")


def read_trc(path: str | os.PathLike) -> MarkerTable:
    """Read a TRC file into a table in mm.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.trc`` file.

    Returns
    -------
    MarkerTable
        Positions converted to mm from the file's Units; missing samples (empty cells,
        ``NaN``, or any coordinate of a sample missing) are NaN. The frame numbers and
        time of the first frame come from its ``Frame#`` and ``Time`` columns, the rate
        from DataRate; frames that ``Frame#`` skips (dropped by the system) are missing rows. ``meta`` holds the header values and a ``warnings`` list.

    Raises
    ------
    InputError
        If the file is missing, unreadable, not a TRC file, or has a bad header or data
        line: the message names the file, the line and what is wrong.
    """
    path = Path(path)
    checked_size(path)
    lines, warn = _text_lines(path)
    header = _header_values(path, lines)
    frequency = _data_rate(path, header)
    scale = _units_scale(path, header)
    names = _marker_names(path, lines)
    _check_axis_labels(path, lines, len(names))
    frames, times, positions, short_rows = _data_rows(path, lines, names, scale)
    n_rows = len(frames)
    frames, times, positions = _placed_by_frame(frames, times, positions, warn)
    n_frames = len(frames)

    if "Units" not in header:
        warn.append("no Units in the header; assuming mm")
    if short_rows:
        warn.append(f"{short_rows} rows end before their last markers; those markers are missing there")
    declared = header.get("NumMarkers")
    if declared is not None and declared != str(len(names)):
        warn.append(f"NumMarkers is {declared} but the file names {len(names)} markers; using the names")
    declared = header.get("NumFrames")
    if declared is not None and declared not in (str(n_rows), str(n_frames)):
        warn.append(f"NumFrames is {declared} but the file has {n_rows} data rows; using the rows")
    if n_frames > 1:
        span, expected = float(times[-1] - times[0]), (n_frames - 1) / frequency
        if abs(span - expected) > max(2.0 / frequency, 1e-3 * expected):
            warn.append(f"Time column spans {span:.3f} s but {n_frames} rows at {frequency:g} Hz span "
                        f"{expected:.3f} s; using DataRate")
    first_frame, time_start = int(frames[0]), float(times[0])
    check_time_axis(path, time_start, n_frames, frequency, _HEADER_LINES + 1)
    return MarkerTable(
        positions=positions,
        names=names,
        frequency=frequency,
        first_frame=first_frame,
        time_start=time_start,
        source=str(path),
        format="trc",
        meta={"header": header, "units": header.get("Units"), "warnings": warn},
    )


def _placed_by_frame(frames: np.ndarray, times: np.ndarray, positions: np.ndarray,
                     warn: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows put at their Frame#: frames a file skips (dropped by the system) become missing rows.

    Only where Frame# rises at every row and the frames skipped are few (at most three times
    the rows, so a damaged number cannot ask for a huge table); otherwise the rows are taken
    as consecutive frames, with a warning.
    """
    if len(frames) < 2 or np.all(np.diff(frames) == 1):
        return frames, times, positions
    span = int(frames[-1] - frames[0]) + 1
    if not np.all(np.diff(frames) > 0) or span > 4 * len(frames):
        warn.append("Frame# numbers are not consecutive; frames are taken as evenly spaced")
        return frames, times, positions
    at = (frames - frames[0]).astype(np.int64)
    placed = np.full((span, *positions.shape[1:]), np.nan)
    placed[at] = positions
    every = np.arange(frames[0], frames[-1] + 1, dtype=frames.dtype)
    spaced = np.interp(every, frames, times)  # the Time column's clock, read across the skipped frames
    first_skip = int(frames[np.argmax(np.diff(frames) > 1)])
    warn.append(f"Frame# skips {span - len(frames)} frames (the first after frame {first_skip}); "
                "they are missing samples")
    return every, spaced, placed


def _text_lines(path: Path) -> tuple[list[str], list[str]]:
    """The file's lines (without line ends) and the warnings list, or InputError."""
    data = path.read_bytes()
    if b"\x00" in data:
        raise InputError(path, "not a text file (binary data); expected a TRC file")
    warn: list[str] = []
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
        warn.append("the file is not UTF-8; read as Latin-1")
    lines = text.split("\n")
    return [line[:-1] if line.endswith("\r") else line for line in lines], warn


def _cells(line: str) -> list[str]:
    """A header line's tab-separated cells, without the empty ones at its end."""
    cells = [c.strip() for c in line.split("\t")]
    while cells and not cells[-1]:
        cells.pop()
    return cells


def _header_values(path: Path, lines: list[str]) -> dict[str, str]:
    """The keys of line 2 with the values of line 3, after checking line 1."""
    first = lines[0].split()  # spaces or tabs, as OpenSim's TRCFileAdapter reads this line (its path may hold spaces)
    if not first or first[0] != "PathFileType":
        raise InputError(path, "not a TRC file: the first line does not start with PathFileType", line=1)
    if len(lines) < 3:
        raise InputError(path, "truncated TRC header: no DataRate line", line=len(lines))
    keys, values = _cells(lines[1]), _cells(lines[2])
    if "DataRate" not in keys and "CameraRate" not in keys:
        if "\t" not in lines[1] and any(k in lines[1].split() for k in ("DataRate", "CameraRate")):
            raise InputError(path, "line 2 is separated by spaces; a TRC file's fields are separated by tabs", line=2)
        raise InputError(path, "not a TRC file: line 2 names neither DataRate nor CameraRate", line=2)
    if len(values) < len(keys):
        raise InputError(path, f"line 3 has {len(values)} values for the {len(keys)} names of line 2", line=3)
    return dict(zip(keys, values))


def _data_rate(path: Path, header: dict[str, str]) -> float:
    """DataRate (else CameraRate) in Hz, checked to be plausible."""
    key = "DataRate" if "DataRate" in header else "CameraRate"
    text = header[key]
    rate = float(text) if _NUMBER.fullmatch(text) else math.nan
    if not MIN_FREQUENCY_HZ <= rate <= MAX_FREQUENCY_HZ:
        raise InputError(path, f"{key} {_shown(text)!r} is not a rate from {MIN_FREQUENCY_HZ:g} to "
                         f"{MAX_FREQUENCY_HZ:g} Hz", line=3)
    return rate


def _units_scale(path: Path, header: dict[str, str]) -> float:
    """mm per unit of the file's coordinates (Units; mm where the header has none)."""
    units = header.get("Units", "mm")
    scale = TRC_UNITS.get(units.lower())
    if scale is None:
        raise InputError(path, f"unknown Units {_shown(units)!r} (expected mm, cm or m)", line=3)
    return scale


def _marker_names(path: Path, lines: list[str]) -> list[str]:
    """The marker names of line 4 (``Frame#  Time  NAME    NAME ...``)."""
    if len(lines) < 4:
        raise InputError(path, "truncated TRC header: no Frame# line with the marker names", line=len(lines))
    cells = _cells(lines[3])
    if len(cells) < 2 or not cells[0].lower().startswith("frame") or cells[1].lower() != "time":
        raise InputError(path, "line 4 must start with the columns Frame# and Time", line=4)
    names = [c for c in cells[2:] if c]
    if not names:
        raise InputError(path, "no marker names after Frame# and Time", line=4)
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise InputError(path, f"marker name {_shown(name)!r} appears twice", line=4)
        seen.add(name)
    return names


def _check_axis_labels(path: Path, lines: list[str], n_markers: int) -> None:
    """Line 5 labels three coordinate columns per marker (``X1 Y1 Z1 X2 ...``)."""
    if len(lines) < _HEADER_LINES:
        raise InputError(path, "truncated TRC header: no X1 Y1 Z1 line", line=len(lines))
    labels = [c for c in _cells(lines[4]) if c]
    if len(labels) != 3 * n_markers:
        raise InputError(path, f"line 5 labels {len(labels)} coordinate columns, expected {3 * n_markers} "
                         f"(X, Y, Z for {n_markers} markers)", line=5)


def _data_rows(path: Path, lines: list[str], names: list[str],
               scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(Frame#, Time, positions in mm, rows that stop early) of the data lines.

    A row of plain numbers and empty cells is converted by ``float`` alone and the values'
    ranges are checked for all rows at once (ten times faster than checking every cell's
    syntax); any other row, and the first row out of range, is read by ``_checked_row``,
    which says what is wrong with it.
    """
    width = 2 + 3 * len(names)
    columns = ["Frame#", "Time", *(f"{n} {a}" for n in names for a in AXES)]
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    short_rows = 0
    for k in range(_HEADER_LINES, len(lines)):
        line = lines[k]
        if not line.strip():
            continue
        fields = line.split("\t")
        row = _plain_row(line, fields, width)
        if row is None:
            row = _checked_row(path, fields, columns, scale, k + 1)
            short_rows += len(fields) < width
        rows.append(row)
        line_numbers.append(k + 1)
    if not rows:
        raise InputError(path, f"no data rows after the header (it ends at line {_HEADER_LINES})")
    values = np.array(rows, dtype=np.float64)
    bad = _rows_out_of_range(values, scale)
    if bad.any():
        line_no = line_numbers[int(np.argmax(bad))]
        _checked_row(path, lines[line_no - 1].split("\t"), columns, scale, line_no)
        raise InputError(path, "cannot read this data row", line=line_no)  # pragma: no cover - checks agree
    positions = (values[:, 2:] * scale).reshape(len(rows), len(names), 3)
    positions[np.isnan(positions).any(axis=2)] = np.nan
    return values[:, 0].astype(np.int64), values[:, 1].copy(), positions, short_rows


def _plain_row(line: str, fields: list[str], width: int) -> list[float] | None:
    """The row's values (coordinates in the file's units) if it is ``width`` plain numbers
    or empty cells (and maybe one empty cell more), else None."""
    if len(fields) != width and not (len(fields) == width + 1 and not fields[-1].strip(" ")):
        return None
    if not _PLAIN.fullmatch(line):
        return None
    try:
        if "" in fields:
            return [float(f) if f else math.nan for f in fields[:width]]
        return list(map(float, fields[:width]))
    except ValueError:
        return None


def _rows_out_of_range(values: np.ndarray, scale: float) -> np.ndarray:
    """Per row: a Frame# that is not a whole number within 2**53, a Time not within
    ``MAX_TIME_S``, or a coordinate beyond ``MAX_COORDINATE_MM`` (NaN is missing, not bad)."""
    frame, time, xyz = values[:, 0], values[:, 1], values[:, 2:]
    with np.errstate(invalid="ignore"):
        bad = ~((np.abs(frame) <= MAX_FRAME) & (frame == np.floor(frame)))
        bad |= ~(np.abs(time) <= MAX_TIME_S)
        bad |= (np.abs(xyz * scale) > MAX_COORDINATE_MM).any(axis=1)
    return bad


def _checked_row(path: Path, fields: list[str], columns: list[str], scale: float, line_no: int) -> list[float]:
    """A data row's values, every cell checked: InputError for the first bad one. A row
    that stops early has the markers it leaves out missing."""
    width = len(columns)
    fields = [f.strip(" ") for f in fields]
    while len(fields) > width and not fields[-1]:
        fields.pop()
    if len(fields) > width:
        raise InputError(path, f"row has {len(fields)} fields, expected {width} (Frame#, Time and X, Y, Z "
                         f"for {(width - 2) // 3} markers)", line=line_no)
    fields += [""] * (width - len(fields))
    return [_frame_number(path, fields[0], line_no), _time(path, fields[1], line_no),
            *_coordinates(path, fields, columns, scale, line_no)]


def _frame_number(path: Path, text: str, line_no: int) -> float:
    value = float(text) if _NUMBER.fullmatch(text) else math.nan
    if not value.is_integer():
        raise InputError(path, f"column 'Frame#' (field 1): {_shown(text)!r} is not a whole number", line=line_no)
    if abs(value) > MAX_FRAME:
        raise InputError(path, f"column 'Frame#' (field 1): {_shown(text)!r} is out of range (at most 2**53)",
                         line=line_no)
    return value


def _time(path: Path, text: str, line_no: int) -> float:
    if not _NUMBER.fullmatch(text):
        raise InputError(path, f"column 'Time' (field 2): {_shown(text)!r} is not a number", line=line_no)
    value = float(text)
    if abs(value) > MAX_TIME_S:
        raise InputError(path, f"column 'Time' (field 2): {_shown(text)!r} s is out of range "
                         f"(at most {MAX_TIME_S:g} s)", line=line_no)
    return value


def _coordinates(path: Path, fields: list[str], columns: list[str], scale: float, line_no: int) -> list[float]:
    """The row's coordinates in the file's units (NaN where missing), each within
    ``MAX_COORDINATE_MM`` once in mm."""
    out = []
    for j in range(2, len(fields)):
        text = fields[j]
        if _NUMBER.fullmatch(text):
            value = float(text)
            if not abs(value * scale) <= MAX_COORDINATE_MM:
                raise InputError(path, f"column {columns[j]!r} (field {j + 1}): {_shown(text)!r} is out of range (at most "
                                 f"{MAX_COORDINATE_MM:g} mm; a damaged file?)", line=line_no)
            out.append(value)
        elif _MISSING.fullmatch(text):
            out.append(math.nan)
        else:
            raise InputError(path, f"column {columns[j]!r} (field {j + 1}): {_shown(text)!r} is not a number", line=line_no)
    return out


def _shown(text: str) -> str:
    """A cell as an error message shows it: at most 40 characters."""
    return text if len(text) <= 40 else text[:37] + "..."
