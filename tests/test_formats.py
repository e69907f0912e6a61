"""Capture file readers and the QTM TSV writer: every header variant, bad input, real C3D."""

from __future__ import annotations

import itertools
import shutil
import struct
import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest

from dance.core.errors import InputError
from mocap import formats
from mocap.formats import qtm, read_c3d, read_qtm_tsv, read_recording, write_qtm_tsv
from mocap.markers import Event, MarkerTable, Status

DATA = Path(__file__).parent / "data" / "formats"
NAMES = ["HEAD", "R_WRIST", "New 0012", "L_WRIST"]


def make_table(n: int = 40, first_frame: int = 1, seed: int = 0) -> MarkerTable:
    """A small table with negative values, missing samples and events."""
    rng = np.random.default_rng(seed)
    pos = np.round(rng.normal(0, 600, (n, len(NAMES), 3)), 3)
    pos[3, 1] = np.nan
    pos[10:14, 2] = np.nan
    pos[n - 1, 3] = np.nan  # the very last sample: its cells end the row
    pos[5, 0] = [0.0, 0.0, 7.25]  # zeros but not all three: a real sample
    return MarkerTable(
        pos, NAMES, 200.0, first_frame=first_frame, time_start=(first_frame - 1) / 200.0,
        events=[Event("Y", first_frame + 2, 0.01), Event("M start", first_frame + 20, 0.1)],
    )


def expect_message(exc: pytest.ExceptionInfo, path: Path, *parts: str, line: int | None = None) -> None:
    text = str(exc.value)
    assert text.startswith(f"{path}:{line}: " if line else f"{path}: "), text
    assert exc.value.line == line
    for part in parts:
        assert part in text, text


def lines_of(path: Path) -> list[str]:
    return path.read_text().splitlines()


def write_lines(path: Path, lines: list[str], end: str = "\n") -> Path:
    path.write_bytes("".join(line + end for line in lines).encode("utf-8"))
    return path


# -- QTM TSV round trips ------------------------------------------------------------------
VARIANTS = list(itertools.product(formats.MISSING_STYLES, [True, False], [True, False], [True, False], [True, False]))


@pytest.mark.parametrize("missing,column_header,frame_time,extras,trailing", VARIANTS)
def test_round_trip_every_header_variant(tmp_path, missing, column_header, frame_time, extras, trailing):
    table = make_table(first_frame=7 if frame_time else 1)
    path = tmp_path / "x.tsv"
    write_qtm_tsv(table, path, missing=missing, column_header=column_header, frame_time=frame_time,
                  file_version="2" if extras else None, trajectory_types=extras, trailing_tab=trailing)
    got = read_qtm_tsv(path)
    assert got.names == NAMES
    assert got.frequency == 200.0
    assert got.events == table.events
    assert got.first_frame == table.first_frame
    assert got.time_start == pytest.approx(table.time_start)
    np.testing.assert_array_equal(got.positions, table.positions)
    np.testing.assert_array_equal(got.status, np.where(table.missing(), Status.MISSING, Status.RAW))
    assert got.format == "qtm-tsv" and got.source == str(path) and got.subject is None
    assert got.meta["warnings"] == []
    assert got.meta["column_header"] is column_header
    assert got.meta["frame_time_columns"] is frame_time
    assert got.meta["trailing_tab"] is trailing
    assert got.meta["NO_OF_MARKERS"] == 4 and got.meta["DATA_INCLUDED"] == "3D"
    assert ("FILE_VERSION" in got.meta) is extras
    if extras:
        assert got.meta["TRAJECTORY_TYPES"] == ["Measured"] * 4


@pytest.mark.parametrize("missing", formats.MISSING_STYLES)
def test_windows_crlf_and_bom_read_exactly_like_lf(tmp_path, missing):
    table = make_table()
    unix = tmp_path / "unix.tsv"
    win = tmp_path / "win.tsv"
    write_qtm_tsv(table, unix, missing=missing, trailing_tab=True)
    write_qtm_tsv(table, win, missing=missing, trailing_tab=True, line_ending="\r\n", bom=True)
    raw = win.read_bytes()
    assert raw.startswith(b"\xef\xbb\xbfNO_OF_FRAMES\t40\t\r\n") and raw.count(b"\r\n") == raw.count(b"\n")
    a, b = read_qtm_tsv(unix), read_qtm_tsv(win)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert (a.names, a.events, a.frequency, a.first_frame, a.time_start) == (
        b.names, b.events, b.frequency, b.first_frame, b.time_start)
    assert b.meta["bom"] and not a.meta["bom"]
    assert {k: v for k, v in a.meta.items() if k != "bom"} == {k: v for k, v in b.meta.items() if k != "bom"}


def test_handwritten_qtm_windows_export():
    """A file written by hand the way QTM writes it on Windows (not by our writer)."""
    t = read_recording(DATA / "qtm_windows.tsv")
    assert t.names == ["HEAD", "R_WRIST", "New 0012"]
    assert t.n_frames == 6 and t.frequency == 200.0 and t.first_frame == 1 and t.time_start == 0.0
    assert t.events == [Event("Start Y", 3, 0.01)]
    np.testing.assert_array_equal(t.positions[0, 1], [300.0, -150.125, 1200.0])
    np.testing.assert_array_equal(t.positions[5, 0], [-0.5, 0.0, 1700.5])
    assert t.missing()[:, 1].tolist() == [False, True, True, True, False, False]
    assert t.missing()[:, 2].tolist() == [True, True, False, False, True, True]
    np.testing.assert_array_equal(t.positions[2, 2], [305.5, -149.0, 1201.0])
    assert t.meta["TIME_STAMP"] == "2019-05-02, 14:08:03.345\t2345.23451"
    assert t.meta["FILE_VERSION"] == "2" and t.meta["NO_OF_CAMERAS"] == 8
    assert t.meta["header_lines"] == 13 and t.meta["trailing_tab"] and t.meta["bom"]


def test_every_missing_spelling_in_one_file(tmp_path):
    rows = [
        "1\t0.000\t1\t2\t3\t0.000\t0.000\t0.000",
        "2\t0.005\t1\t2\t3\t\t\t",
        "3\t0.010\t1\t2\t3\tNaN\tNaN\tNaN\t",
        "4\t0.015\t1\t2\t3\tnull\tnull\tnull",
        "5\t0.020\t1\t2\t3\t12.5\tnan\t3",  # one bad coordinate: the sample is missing
        "6\t0.025\t1\t2\t3\t0.000\t0.000\t5.000",  # not all zero: present
        "7\t0.030\t1\t2\t3\t -1.5e1 \t+2\t.5",
    ]
    path = write_lines(tmp_path / "m.tsv", ["FREQUENCY\t200", "MARKER_NAMES\tA\tB", *rows])
    t = read_qtm_tsv(path)
    assert t.missing()[:, 1].tolist() == [True, True, True, True, True, False, False]
    assert np.isnan(t.positions[:5, 1]).all()
    np.testing.assert_array_equal(t.positions[5:, 1], [[0, 0, 5], [-15, 2, 0.5]])
    assert not t.missing()[:, 0].any()


def test_blank_lines_and_no_final_newline(tmp_path):
    path = tmp_path / "b.tsv"
    path.write_bytes(b"FREQUENCY\t100\nMARKER_NAMES\tA\n\n1\t2\t3\n\n\r\n4\t5\t6")
    t = read_qtm_tsv(path)
    np.testing.assert_array_equal(t.positions[:, 0], [[1, 2, 3], [4, 5, 6]])
    assert t.first_frame == 1 and t.time_start == 0.0 and t.meta["frame_time_columns"] is False


def _long_rows(n: int, seed: int = 0) -> list[str]:
    """``n`` data rows of 3 markers, long enough together (> 1 MiB) to be parsed in halves."""
    rng = np.random.default_rng(seed)
    values = np.round(rng.normal(0, 800, (n, 9)), 3)
    return ["\t".join(f"{v:.3f}" for v in row) for row in values]


@pytest.mark.parametrize("declared", [None, 100])
def test_long_file_parsed_in_halves_matches_a_single_pass(tmp_path, monkeypatch, declared):
    """Blank lines (LF and CRLF) everywhere, so the second half's rows move up; NO_OF_FRAMES
    absent or far too small, so the halves must not overrun the arrays; chunks of 256 KiB,
    so there are several and lines cross their ends."""
    monkeypatch.setattr(qtm, "_CHUNK_BYTES", 1 << 18)
    monkeypatch.setattr(qtm, "_SPLIT_BYTES", 1 << 16)
    rows = _long_rows(30_000)
    lines = ["FREQUENCY\t200", "MARKER_NAMES\tA\tB\tC"] + ([f"NO_OF_FRAMES\t{declared}"] if declared else [])
    for i, row in enumerate(rows):
        lines.append(row + ("\r" if i % 2 else ""))  # CRLF and LF line ends
        if i % 997 == 0:
            lines += ["", "\r"]
    path = write_lines(tmp_path / "long.tsv", lines)
    path.write_bytes(path.read_bytes()[:-1])  # no line end after the last row
    assert path.stat().st_size > 8 * qtm._CHUNK_BYTES
    halves = read_qtm_tsv(path)
    monkeypatch.setattr(qtm, "_SPLIT_BYTES", 1 << 62)  # one pass, no second thread
    single = read_qtm_tsv(path)
    assert halves.n_frames == single.n_frames == len(rows)
    np.testing.assert_array_equal(halves.positions, single.positions)
    np.testing.assert_array_equal(halves.positions[-1].ravel(), [float(v) for v in rows[-1].split("\t")])


@pytest.mark.parametrize("where", [0.2, 0.9])
def test_bad_line_in_either_half_names_its_line(tmp_path, where):
    rows = _long_rows(30_000, seed=1)
    bad = int(len(rows) * where)
    rows[bad] = rows[bad].replace("\t", "\tx", 1)
    path = write_lines(tmp_path / "bad.tsv", ["FREQUENCY\t200", "MARKER_NAMES\tA\tB\tC", *rows])
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "is not a number", line=bad + 3)


def test_trailing_tab_on_some_rows_only(tmp_path):
    path = write_lines(tmp_path / "t.tsv", ["FREQUENCY\t100\t", "MARKER_NAMES\tA\tB\t",
                                            "1\t0\t1\t2\t3\t4\t5\t6\t", "2\t0.01\t1\t2\t3\t4\t5\t6"])
    t = read_qtm_tsv(path)
    assert t.names == ["A", "B"] and t.n_frames == 2
    np.testing.assert_array_equal(t.positions[1, 1], [4, 5, 6])


def test_a_6d_export_is_named_as_such(tmp_path):
    """QTM's 6DOF export (rigid bodies, DATA_INCLUDED 6D) has no markers: the error says what it is."""
    path = write_lines(tmp_path / "bat_6d.tsv", ["NO_OF_FRAMES\t1", "FREQUENCY\t100", "DATA_INCLUDED\t6D",
                                                  "BODY_NAMES\tbat", "1\t0.0\t1\t2\t3\t0\t0\t0"])
    with pytest.raises(InputError, match=r"bat_6d.tsv: a QTM 6D export \(DATA_INCLUDED 6D\), not 3D"):
        read_qtm_tsv(path)


def test_unknown_header_keys_are_kept(tmp_path):
    path = write_lines(tmp_path / "u.tsv", ["FREQUENCY\t120.5", "CUSTOM_KEY\tsome\tvalue", "MARKER_NAMES\tA",
                                            "1\t2\t3"])
    t = read_qtm_tsv(path)
    assert t.meta["CUSTOM_KEY"] == "some\tvalue" and t.frequency == 120.5


def test_no_of_frames_disagreeing_is_a_warning(tmp_path):
    table = make_table(n=30)
    path = tmp_path / "f.tsv"
    for declared in (5, 3000):  # fewer rows promised than there are, and more
        text = write_qtm_tsv(table).replace("NO_OF_FRAMES\t30\n", f"NO_OF_FRAMES\t{declared}\n")
        path.write_text(text)
        t = read_qtm_tsv(path)
        assert t.n_frames == 30
        np.testing.assert_array_equal(t.positions, table.positions)
        assert t.meta["warnings"] == [f"NO_OF_FRAMES is {declared} but the file has 30 data rows; using the rows"]


def test_small_chunks_give_the_same_table(tmp_path, monkeypatch):
    """Reading in chunks far smaller than a row (and a row longer than the buffer)."""
    table = make_table(n=300)
    path = tmp_path / "c.tsv"
    write_qtm_tsv(table, path, missing="empty", line_ending="\r\n")
    whole = read_qtm_tsv(path)
    monkeypatch.setattr(qtm, "_CHUNK_BYTES", 50)
    chunked = read_qtm_tsv(path)
    np.testing.assert_array_equal(whole.positions, chunked.positions)
    np.testing.assert_array_equal(whole.positions, table.positions)
    lines = lines_of(path)
    lines[250] = lines[250].replace("\t", "\tx", 1)
    write_lines(path, lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "column 'Time' (field 2)", "'x", line=251)


def test_writer_formats_like_printf_and_streams(tmp_path):
    rng = np.random.default_rng(3)
    pos = rng.normal(0, 1000, (500, 2, 3)) * rng.choice([1e-3, 1, 1e3], (500, 2, 3))
    table = MarkerTable(pos, ["A", "B"], 100.0)
    text = write_qtm_tsv(table, frame_time=False, column_header=False)
    rows = [line.split("\t") for line in text.splitlines()[10:]]
    expected = [[(f"{v:.3f}").replace("-0.000", "0.000") for v in row] for row in pos.reshape(500, 6)]
    assert rows == expected
    path = tmp_path / "s.tsv"
    assert write_qtm_tsv(table, path, return_text=False) == ""
    assert path.read_text() == write_qtm_tsv(table)
    zeros = write_qtm_tsv(make_table(), missing="zeros").splitlines()
    assert "\t".join(["0.000"] * 3) in zeros[12 + 3 + 1]


# -- QTM TSV: bad input ---------------------------------------------------------------------
def good_lines(n_rows: int = 20) -> list[str]:
    return write_qtm_tsv(make_table(n=n_rows)).splitlines()


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(tmp_path / "nope.tsv")
    expect_message(exc, tmp_path / "nope.tsv", "no such file")
    empty = tmp_path / "empty.tsv"
    empty.write_bytes(b"")
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(empty)
    expect_message(exc, empty, "file is empty")
    blank = tmp_path / "blank.tsv"
    blank.write_bytes(b"\xef\xbb\xbf\r\n\r\n")
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(blank)
    expect_message(exc, blank, "empty")
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(tmp_path)
    expect_message(exc, tmp_path, "folder")


def test_binary_garbage_and_other_encodings(tmp_path):
    garbage = tmp_path / "g.tsv"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(garbage)
    expect_message(exc, garbage, "not a text file")
    latin = tmp_path / "latin.tsv"
    latin.write_bytes(b"FREQUENCY\t200\nMARKER_NAMES\tM\xe4rker\n1\t2\t3\n")
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(latin)
    expect_message(exc, latin, "not UTF-8", line=2)
    data_garbage = tmp_path / "dg.tsv"
    data_garbage.write_bytes(b"FREQUENCY\t200\nMARKER_NAMES\tA\n1\t2\t3\n\xff\xfe\t2\t3\n")
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(data_garbage)
    expect_message(exc, data_garbage, "not UTF-8", line=4)


def test_not_a_qtm_export(tmp_path):
    path = write_lines(tmp_path / "c.tsv", ["a,b,c", "1,2,3"])
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "not a QTM TSV", "MARKER_NAMES")


def test_header_without_data_rows(tmp_path):
    lines = good_lines()[:13]  # the header and the column-header row
    path = write_lines(tmp_path / "h.tsv", lines + [""])
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "no data rows")


@pytest.mark.parametrize("row,fields", [(14, 13), (16, 15), (33, 12)])
def test_row_with_wrong_number_of_fields(tmp_path, row, fields):
    lines = good_lines()
    cells = lines[row - 1].split("\t")
    lines[row - 1] = "\t".join(cells[:fields] if fields < len(cells) else cells + ["1"] * (fields - len(cells)))
    path = write_lines(tmp_path / "w.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, f"row has {fields} fields, expected 14", line=row)


def test_non_numeric_cell_names_the_column(tmp_path):
    lines = good_lines()
    cells = lines[14].split("\t")
    cells[6] = "12,5"
    lines[14] = "\t".join(cells)
    path = write_lines(tmp_path / "n.tsv", lines, end="\r\n")
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "column 'R_WRIST Y' (field 7)", "'12,5' is not a number", line=15)


def test_bad_frame_number(tmp_path):
    lines = good_lines()
    assert lines[14].startswith("2\t")
    lines[14] = "2.5" + lines[14][1:]
    path = write_lines(tmp_path / "f.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "column 'Frame'", "whole number", line=15)


@pytest.mark.parametrize("value,message", [
    (None, "no FREQUENCY line"), ("abc", "FREQUENCY is not a number"),
    ("0", "FREQUENCY must be positive"), ("-200", "FREQUENCY must be positive"),
])
def test_bad_frequency(tmp_path, value, message):
    lines = [line for line in good_lines() if not line.startswith("FREQUENCY")]
    if value is not None:
        lines.insert(3, f"FREQUENCY\t{value}")
    path = write_lines(tmp_path / "q.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, message, line=None if value is None else 4)


def test_no_of_markers_disagreeing(tmp_path):
    lines = [line.replace("NO_OF_MARKERS\t4", "NO_OF_MARKERS\t5") for line in good_lines()]
    path = write_lines(tmp_path / "k.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "NO_OF_MARKERS is 5 but MARKER_NAMES lists 4", line=12)


def test_duplicate_marker_names(tmp_path):
    lines = good_lines()
    lines[11] = "MARKER_NAMES\tHEAD\tR_WRIST\tHEAD\tL_WRIST"
    path = write_lines(tmp_path / "d.tsv", lines[:12] + lines[13:])
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "duplicate marker names", "HEAD", line=12)


def test_column_header_not_matching_marker_names(tmp_path):
    lines = good_lines()
    lines[12] = lines[12].replace("R_WRIST Y", "R_WRIST Q")
    path = write_lines(tmp_path / "ch.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "column 7 is 'R_WRIST Q', expected 'R_WRIST Y'", line=13)


def test_bad_event_line(tmp_path):
    lines = good_lines()
    lines[9] = "EVENT\tY\tthree\t0.01"
    path = write_lines(tmp_path / "e.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "EVENT 'Y'", "'three'", line=10)


def test_only_3d_exports(tmp_path):
    lines = [line.replace("DATA_INCLUDED\t3D", "DATA_INCLUDED\t6D") for line in good_lines()]
    path = write_lines(tmp_path / "6d.tsv", lines)
    with pytest.raises(InputError) as exc:
        read_qtm_tsv(path)
    expect_message(exc, path, "only 3D", line=9)


# -- C3D ------------------------------------------------------------------------------------
def write_c3d(path: Path, pos_mm: np.ndarray, labels: list[str], *, scale: float = -1.0, units: str = "mm",
              analog: int = 0, events: list[tuple[str, str, float]] | None = None, first_frame: int = 1) -> Path:
    """A C3D written by the c3d package's Writer (residual -1 where NaN)."""
    n, m, _ = pos_mm.shape
    per_frame = 2
    w = c3d.Writer(point_rate=100.0, analog_rate=100.0 * per_frame if analog else 0.0,
                   point_scale=scale, point_units=units)
    w.set_point_labels(labels)
    if analog:
        w.set_analog_labels([f"EMG{i}" for i in range(analog)])
    factor = {"mm": 1.0, "m": 1000.0, "cm": 10.0}[units]
    for k in range(n):
        pts = np.zeros((m, 5), np.float32)
        pts[:, :3] = np.nan_to_num(pos_mm[k]) / factor
        pts[:, 3] = np.where(np.isnan(pos_mm[k]).any(axis=1), -1.0, 1.0)
        frame = np.empty((1, 2), dtype=object)
        frame[0, 0] = pts
        frame[0, 1] = np.full((analog, per_frame), 3.0, np.float32) if analog else np.zeros((0, 0), np.float32)
        w.add_frames(frame)
    if first_frame != 1:
        w.set_start_frame(first_frame)
    if events:
        g = w.add_group(w.numeric_key_next, "EVENT", "events")
        g.add("USED", "count", 2, "<H", len(events))
        for key, values in (("LABELS", [e[0] for e in events]), ("CONTEXTS", [e[1] for e in events])):
            width = max(map(len, values))
            g.add_str(key, key, "".join(v.ljust(width) for v in values), width, len(values))
        times = np.array([[0.0, e[2]] for e in events], np.float32)
        g.add("TIMES", "times", 4, None, times.tobytes(), 2, len(events))
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w.write(fh)
    return path


def c3d_positions(seed: int = 0) -> np.ndarray:
    pos = np.random.default_rng(seed).normal(0, 300, (30, 3, 3))
    pos[4, 1] = np.nan
    pos[20:25, 2] = np.nan
    return pos


@pytest.mark.parametrize("scale,units,tol", [(-1.0, "mm", 1e-4), (-1.0, "m", 1e-3), (0.1, "mm", 0.1001),
                                             (0.01, "cm", 0.1001)])
def test_c3d_written_by_the_c3d_package(tmp_path, scale, units, tol):
    pos = c3d_positions()
    path = write_c3d(tmp_path / "w.c3d", pos, ["Bob:A", "Bob:B", "Bob:C"], scale=scale, units=units, analog=3,
                     events=[("Foot Strike", "Left", 0.05), ("Foot Off", "Right", 0.12)], first_frame=11)
    t = read_c3d(path)
    assert t.names == ["A", "B", "C"] and t.subject == "Bob"
    assert t.meta["labels"] == ["Bob:A", "Bob:B", "Bob:C"]
    assert t.meta["storage"] == ("float" if scale < 0 else "int")
    assert t.frequency == 100.0 and t.first_frame == 11 and t.time_start == pytest.approx(0.1)
    ok = ~np.isnan(pos).any(axis=2)
    np.testing.assert_array_equal(t.missing(), ~ok)
    assert np.abs(t.positions[ok] - pos[ok]).max() < tol
    assert t.events == [Event("Left Foot Strike", 6, 0.05), Event("Right Foot Off", 13, 0.12)]
    assert t.format == "c3d"


def test_c3d_points_do_not_depend_on_the_analog_section(tmp_path):
    pos = c3d_positions()
    path = write_c3d(tmp_path / "a.c3d", pos, ["A", "B", "C"], analog=2)
    raw = bytearray(path.read_bytes())
    raw[18:20] = struct.pack("<H", 7)  # header: analog samples per frame disagrees with ANALOG:RATE
    path.write_bytes(bytes(raw))
    with open(path, "rb") as fh, pytest.raises(AssertionError), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c3d.Reader(fh)  # the package refuses the file ...
    t = read_c3d(path)  # ... its points read fine
    ok = ~np.isnan(pos).any(axis=2)
    assert np.abs(t.positions[ok] - pos[ok]).max() < 1e-4 and t.subject is None


def test_c3d_duplicate_labels_after_stripping(tmp_path):
    path = write_c3d(tmp_path / "d.c3d", c3d_positions(), ["Bob:A", "A", "Bob:C"])
    with pytest.raises(InputError) as exc:
        read_c3d(path)
    expect_message(exc, path, "duplicate point labels", "A")


def test_c3d_bad_files(tmp_path):
    good = write_c3d(tmp_path / "g.c3d", c3d_positions(), ["A", "B", "C"])
    half = tmp_path / "half.c3d"
    half.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    text = tmp_path / "text.c3d"
    text.write_text("FREQUENCY\t200\n" * 100)
    params_cut = tmp_path / "params.c3d"
    params_cut.write_bytes(good.read_bytes()[:600])
    zero = tmp_path / "zero.c3d"
    raw = bytearray(good.read_bytes())
    raw[2:4] = struct.pack("<H", 0)
    # POINT:USED = 0: a parameter record is name, 2-byte offset, type, 0 dimensions, value
    at = raw.index(b"USED", 512)
    while raw[at + 8:at + 10] != struct.pack("<H", 3):
        at = raw.index(b"USED", at + 1)
    raw[at + 8:at + 10] = struct.pack("<H", 0)
    zero.write_bytes(bytes(raw))
    for path, message in [(tmp_path / "none.c3d", "no such file"), (half, "truncated"), (text, "not a C3D"),
                          (params_cut, "not a readable C3D"), (zero, "no 3D points")]:
        with pytest.raises(InputError) as exc:
            read_c3d(path)
        expect_message(exc, path, message)
    (tmp_path / "e.c3d").write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        read_c3d(tmp_path / "e.c3d")


def test_real_c3d_tennis_serve(shared_data):
    full = read_c3d(shared_data / "kinematics_tennis_serve.c3d")
    gaps = read_recording(shared_data / "kinematics_tennis_serve_nan.c3d")
    for t in (full, gaps):
        assert t.n_markers == 39 and t.frequency == 50.0 and t.subject == "Derrick"
        assert "RSHO" in t.names and not any(":" in n for n in t.names)
        assert t.meta["units"] == "m"
    assert full.names == gaps.names and full.n_frames == gaps.n_frames
    assert not full.missing().any()
    # metres became millimetres: the markers of a standing person span about 1.5-2 m
    span = np.nanmax(full.positions[..., 2]) - np.nanmin(full.positions[..., 2])
    assert 1000 < span < 2500
    have = ~gaps.missing()
    np.testing.assert_array_equal(gaps.positions[have], full.positions[have])
    rsho = gaps.missing()[:, gaps.index("RSHO")]
    assert rsho.sum() == 145
    assert int(np.sum(np.diff(rsho.astype(int)) == 1) + rsho[0]) == 10
    # the same points as the c3d package's own frame reader (x1000 for metres)
    with open(shared_data / "kinematics_tennis_serve.c3d", "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = np.array([p for _, p, _ in c3d.Reader(fh).read_frames()])
    np.testing.assert_allclose(full.positions, frames[:, :, :3].astype(np.float64) * 1000, rtol=1e-6)


def test_real_c3d_truncated(shared_data, tmp_path):
    src = shared_data / "kinematics_tennis_serve.c3d"
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    t = read_recording(cut)  # read up to the last complete frame, and said so
    assert t.n_frames == 543 and any("543 of the 1092 declared frames" in w for w in t.meta["warnings"])
    np.testing.assert_array_equal(t.positions, read_c3d(src).positions[:543])


# -- dispatch -------------------------------------------------------------------------------
def test_read_recording_dispatches_on_extension(tmp_path):
    table = make_table()
    for name in ("a.tsv", "b.TSV", "c.txt"):
        write_qtm_tsv(table, tmp_path / name)
        assert read_recording(tmp_path / name).format == "qtm-tsv"
    write_c3d(tmp_path / "d.C3D", c3d_positions(), ["A", "B", "C"])
    assert read_recording(tmp_path / "d.C3D").format == "c3d"
    shutil.copy(tmp_path / "a.tsv", tmp_path / "e.csv")
    with pytest.raises(InputError) as exc:
        read_recording(tmp_path / "e.csv")
    expect_message(exc, tmp_path / "e.csv", "unknown file type .csv", ".tsv", ".c3d")
    with pytest.raises(InputError) as exc:
        read_recording(tmp_path / "missing.tsv")
    expect_message(exc, tmp_path / "missing.tsv", "no such file")
