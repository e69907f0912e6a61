"""The header of a Qualisys QTM TSV 3D export: ``KEY<TAB>value`` lines, then an optional
column-header row.

``read_header`` parses it in Python and checks what the data block depends on (the
marker names, NO_OF_MARKERS, DATA_INCLUDED, the column-header row), raising
``InputError`` with the line where it applies.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from dance.core.errors import InputError

from ..markers import AXES, MAX_FRAME, MAX_FREQUENCY_HZ, MAX_TIME_S, MIN_FREQUENCY_HZ, Event

__all__ = ["QtmHeader", "decode_line", "header_frequency", "read_header", "split_line"]

_HEADER_KEY = re.compile(r"^[A-Z][A-Z0-9_]*$")
_INT_KEYS = ("NO_OF_FRAMES", "NO_OF_CAMERAS", "NO_OF_MARKERS", "NO_OF_ANALOG")
_FLOAT_KEYS = ("FREQUENCY", "ANALOG_FREQUENCY")
_MAX_HEADER_LINE = 1 << 20  # bytes; a longer "header line" is not a QTM header


@dataclass
class QtmHeader:
    """What the header of a QTM TSV says, with the lines where it said it."""

    meta: dict = field(default_factory=dict)
    lines: dict = field(default_factory=dict)  # key -> 1-based line number
    names: list[str] | None = None
    events: list[Event] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    n_header_lines: int = 0  # lines before the column-header row / first data row
    column_header: bool = False
    column_header_line: int | None = None
    column_header_frame_time: bool = False  # the column-header row starts with Frame, Time
    data_offset: int = 0  # byte offset of the first line after the header (+ column header)
    data_line: int = 0  # its 1-based line number
    bom: bool = False


def decode_line(raw: bytes, path: Path, line_no: int) -> str:
    """One line as text; a line that is not UTF-8 is refused with its number."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(path, "not UTF-8 text (binary data or another encoding)", line=line_no) from None


def split_line(raw: bytes, path: Path, line_no: int) -> list[str]:
    """The tab-separated fields of one line, without its line end."""
    return decode_line(raw, path, line_no).rstrip("\r\n").split("\t")


def _strip_trailing_empty(fields: list[str]) -> list[str]:
    end = len(fields)
    while end > 1 and fields[end - 1].strip() == "":
        end -= 1
    return fields[:end]


def read_header(fh: BinaryIO, path: Path, bom: bool) -> QtmHeader:
    """Parse the ``KEY<TAB>value`` lines (and the column-header row, if any).

    Parameters
    ----------
    fh : BinaryIO
        The open file; it is left after the header.
    path : Path
        The file's name, for messages.
    bom : bool
        The file starts with a UTF-8 byte order mark (skipped).

    Returns
    -------
    QtmHeader
        What the header says, and where the data rows start.

    Raises
    ------
    InputError
        If the header is not a QTM TSV 3D export's or contradicts itself.
    """
    h = QtmHeader(bom=bom)
    fh.seek(3 if bom else 0)
    line_no = 0
    while True:
        offset = fh.tell()
        raw = fh.readline(_MAX_HEADER_LINE)
        if not raw:
            break
        line_no += 1
        if len(raw) >= _MAX_HEADER_LINE and not raw.endswith(b"\n"):
            raise InputError(path, "line too long for a QTM TSV header line (binary data?)", line=line_no)
        fields = split_line(raw, path, line_no)
        if fields == [""]:
            continue  # a blank line inside the header: harmless
        key = fields[0].strip()
        if not _HEADER_KEY.match(key):
            h.data_offset, h.data_line = offset, line_no
            break
        values = _strip_trailing_empty(fields)[1:]
        h.lines.setdefault(key, line_no)
        if key == "MARKER_NAMES":
            h.lines[key] = line_no
            h.names = [v.strip() for v in values]
        elif key == "TRAJECTORY_TYPES":
            h.meta[key] = [v.strip() for v in values]
        elif key == "EVENT":
            h.events.append(_parse_event(values, path, line_no))
        else:
            h.meta[key] = _header_value(key, "\t".join(values).strip(), h)
    if h.data_line == 0:  # reached the end of the file inside the header
        h.data_offset, h.data_line = fh.tell(), line_no + 1
    if h.names is None:
        included = str(h.meta.get("DATA_INCLUDED", "")).strip()
        if included and included.upper() != "3D":
            raise InputError(path, f"a QTM {included} export (DATA_INCLUDED {included}), not 3D: export the 3D "
                             "trajectories (the TSV with MARKER_NAMES) instead")
        raise InputError(path, "not a QTM TSV 3D export (no MARKER_NAMES line in the header)")
    h.n_header_lines = h.data_line - 1
    _check_marker_names(h, path)
    included = h.meta.get("DATA_INCLUDED")
    if included is not None and str(included).upper() != "3D":
        raise InputError(
            path, f"DATA_INCLUDED is {included!r}: only 3D exports are supported", line=h.lines["DATA_INCLUDED"]
        )
    _read_column_header(fh, path, h)
    return h


def _header_value(key: str, text: str, h: QtmHeader):
    """Known numeric keys as numbers (kept as text, with a warning, when they are not)."""
    if key in _INT_KEYS:
        try:
            return int(text)
        except ValueError:
            try:
                as_float = float(text)
            except ValueError:
                as_float = math.nan
            if as_float.is_integer():
                return int(as_float)
            if key != "NO_OF_MARKERS":  # NO_OF_MARKERS is checked (and reported) later
                h.warnings.append(f"{key} is not a whole number: {text!r}")
            return text
    if key in _FLOAT_KEYS:
        try:
            return float(text)
        except ValueError:
            return text  # FREQUENCY is checked later; ANALOG_FREQUENCY is informative
    return text


def _parse_event(values: list[str], path: Path, line_no: int) -> Event:
    if len(values) < 3:
        raise InputError(path, "EVENT line needs a name, a frame and a time (EVENT<TAB>name<TAB>frame<TAB>time)",
                         line=line_no)
    name, frame_text, time_text = values[0].strip(), values[1].strip(), values[2].strip()
    try:
        frame_f = float(frame_text)
        if not frame_f.is_integer():
            raise ValueError
        frame = int(frame_f)
    except (ValueError, OverflowError):
        raise InputError(path, f"EVENT {name!r}: frame {_short(frame_text)!r} is not a whole number",
                         line=line_no) from None
    if abs(frame) > MAX_FRAME:
        raise InputError(path, f"EVENT {name!r}: frame {_short(frame_text)!r} is out of range (at most 2**53)",
                         line=line_no)
    try:
        time = float(time_text)
        if not math.isfinite(time):
            raise ValueError
    except ValueError:
        raise InputError(path, f"EVENT {name!r}: time {_short(time_text)!r} is not a number", line=line_no) from None
    if abs(time) > MAX_TIME_S:
        raise InputError(path, f"EVENT {name!r}: time {_short(time_text)!r} s is out of range (at most "
                         f"{MAX_TIME_S:g} s)", line=line_no)
    return Event(name, frame, time)


def _short(text: str, n: int = 40) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _check_marker_names(h: QtmHeader, path: Path) -> None:
    names = h.names or []
    line = h.lines["MARKER_NAMES"]
    if not names or names == [""]:
        raise InputError(path, "MARKER_NAMES lists no markers", line=line)
    empty = [i + 1 for i, n in enumerate(names) if not n]
    if empty:
        raise InputError(path, f"MARKER_NAMES: marker {empty[0]} has an empty name", line=line)
    seen: set[str] = set()
    dups: list[str] = []
    for n in names:
        if n in seen and n not in dups:
            dups.append(n)
        seen.add(n)
    if dups:
        raise InputError(path, "duplicate marker names in MARKER_NAMES: " + ", ".join(dups), line=line)
    declared = h.meta.get("NO_OF_MARKERS")
    if declared is not None:
        if not isinstance(declared, int):
            raise InputError(path, f"NO_OF_MARKERS is not a whole number: {declared!r}", line=h.lines["NO_OF_MARKERS"])
        if declared != len(names):
            raise InputError(
                path, f"NO_OF_MARKERS is {declared} but MARKER_NAMES lists {len(names)} markers", line=line
            )


def _read_column_header(fh: BinaryIO, path: Path, h: QtmHeader) -> None:
    """Consume the optional ``Frame Time NAME X NAME Y NAME Z ...`` row and check it."""
    fh.seek(h.data_offset)
    raw = fh.readline(_MAX_HEADER_LINE)
    if not raw:
        return
    fields = _strip_trailing_empty(split_line(raw, path, h.data_line))
    names = h.names or []
    first = fields[0].strip()
    if first.lower() != "frame" and first != f"{names[0]} X":
        return  # a data row
    got = [f.strip() for f in fields]
    marker_cols = [f"{n} {a}" for n in names for a in AXES]
    frame_time = first.lower() == "frame"
    expected = (["Frame", "Time"] if frame_time else []) + marker_cols
    if len(got) != len(expected):
        raise InputError(
            path, f"column header row has {len(got)} columns, expected {len(expected)} "
            f"({'Frame, Time and ' if frame_time else ''}X, Y, Z for {len(names)} markers)", line=h.data_line
        )
    for i, (g, e) in enumerate(zip(got, expected)):
        if g != e and g.lower() != e.lower():
            raise InputError(
                path, f"column header row: column {i + 1} is {g!r}, expected {e!r} (from MARKER_NAMES)",
                line=h.data_line,
            )
    h.column_header = True
    h.column_header_line = h.data_line
    h.column_header_frame_time = frame_time
    h.data_offset = fh.tell()
    h.data_line += 1


def header_frequency(h: QtmHeader, path: Path) -> float:
    if "FREQUENCY" not in h.meta:
        raise InputError(path, "no FREQUENCY line in the header (the capture rate in Hz is needed)")
    value = h.meta["FREQUENCY"]
    line = h.lines["FREQUENCY"]
    if not isinstance(value, float) or not math.isfinite(value):
        raise InputError(path, f"FREQUENCY is not a number: {value!r}", line=line)
    if value <= 0:
        raise InputError(path, f"FREQUENCY must be positive, got {value:g}", line=line)
    if not MIN_FREQUENCY_HZ <= value <= MAX_FREQUENCY_HZ:
        raise InputError(path, f"FREQUENCY {value:g} Hz is out of range ({MIN_FREQUENCY_HZ:g} to "
                         f"{MAX_FREQUENCY_HZ:g} Hz)", line=line)
    return value
