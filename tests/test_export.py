"""``dance export``: cleaned markers out as C3D, QTM TSV and TRC, and back in through ``dance ingest``.

Tolerances of a round trip, by format: C3D stores float32 coordinates (read back exactly
as the float32 of each value: a relative error of at most 2**-24); the QTM TSV writes 3
decimals (0.0005 mm); TRC 6 decimals (5e-7 mm, in mm). C3D and TSV keep the events (TSV
times to 1 ms), TRC has none.
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from dance.cli import main
from dance.core.errors import InputError
from mocap.export import EXPORT_FORMATS, export_markers
from mocap.formats import read_recording, read_trc
from mocap.formats.c3d_write import write_c3d
from mocap.formats.trc_write import write_trc
from mocap.ingest import ingest
from mocap.markers import Event, MarkerTable, read_markers, write_markers
from mocap.synth import write_ymca

#: |exported - markers| allowed, in mm: (absolute, relative).
TOLERANCE = {"c3d": (0.0, 2.0**-24), "tsv": (0.0005 + 1e-9, 1e-12), "trc": (5e-7 + 1e-9, 1e-12)}


@pytest.fixture(scope="module")
def ymca(tmp_path_factory):
    """The ingested synthetic YMCA capture (no gaps left: every sample is present)."""
    root = tmp_path_factory.mktemp("ymca")
    raw, _ = write_ymca(root / "raw", seed=0)
    result = ingest(raw, root / "processed", rrd=False)
    assert not result.table.missing().any()
    return result.markers_path


def _assert_same(got: MarkerTable, want: MarkerTable, fmt: str) -> None:
    atol, rtol = TOLERANCE[fmt]
    assert got.names == want.names
    assert got.n_frames == want.n_frames
    assert got.first_frame == want.first_frame
    assert got.frequency == want.frequency
    np.testing.assert_array_equal(np.isnan(got.positions), np.isnan(want.positions))
    err = np.abs(got.positions - want.positions)
    assert np.all(np.nan_to_num(err) <= atol + rtol * np.nan_to_num(np.abs(want.positions))), np.nanmax(err)
    if fmt == "trc":
        assert got.events == []
    else:
        assert [(e.name, e.frame) for e in got.events] == [(e.name, e.frame) for e in want.events]
        np.testing.assert_allclose([e.time for e in got.events], [e.time for e in want.events], atol=1e-3)


@pytest.mark.parametrize("fmt", sorted(EXPORT_FORMATS))
def test_export_reads_back_as_the_markers(ymca, tmp_path, fmt):
    result = export_markers(ymca, fmt, tmp_path / f"out{EXPORT_FORMATS[fmt][0]}")
    assert result.out.exists() and result.out.stat().st_size == result.size
    markers = read_markers(ymca)
    assert markers.events  # the letters Y, M, C, A
    _assert_same(read_recording(result.out), markers, fmt)


@pytest.mark.parametrize("fmt", sorted(EXPORT_FORMATS))
def test_export_ingests_to_the_same_markers(ymca, tmp_path, fmt):
    exported = export_markers(ymca, fmt, tmp_path / f"again{EXPORT_FORMATS[fmt][0]}").out
    again = ingest(exported, tmp_path / "processed", rrd=False)
    assert again.report["gaps"] == [] and again.report["relabels"] == []
    _assert_same(read_markers(again.markers_path), read_markers(ymca), fmt)


def test_default_output_is_beside_the_markers_and_a_name_is_looked_up(ymca):
    result = export_markers("ymca", "trc", processed_dir=ymca.parent)
    assert result.out == ymca.parent / "ymca.trc"
    lines = result.summary_lines()
    assert "4 event(s) left out (TRC has none)" in lines[0] and str(result.out) in lines[1]


def test_cli_export(ymca, tmp_path):
    out = tmp_path / "cli.c3d"
    run = CliRunner().invoke(main, ["export", str(ymca), "--format", "c3d", "--out", str(out)])
    assert run.exit_code == 0, run.output
    assert f"wrote {out}" in run.output
    assert read_recording(out).n_frames == read_markers(ymca).n_frames


@pytest.mark.parametrize("args, message", [
    (["--format", "trc", "--out", "{tmp}/x.c3d"], "the extension .c3d means c3d, not trc"),
    (["--format", "tsv", "--out", "{tmp}"], "is a folder"),
    (["--format", "c3d", "--out", "{markers}"], "is the markers file being exported"),
])
def test_cli_bad_options_are_one_line_and_write_nothing(ymca, tmp_path, args, message):
    args = [a.format(tmp=tmp_path, markers=ymca) for a in args]
    before = sorted(tmp_path.iterdir())
    run = CliRunner().invoke(main, ["export", str(ymca), *args])
    assert run.exit_code == 2 and message in run.output, run.output
    assert run.output.count("\n") == 1
    assert sorted(tmp_path.iterdir()) == before


def test_unknown_name_and_format(ymca, tmp_path):
    with pytest.raises(InputError, match="no processed recording named 'nope'"):
        export_markers("nope", "trc", processed_dir=ymca.parent)
    with pytest.raises(InputError, match="unknown format 'xyz'"):
        export_markers(ymca, "xyz")
    with pytest.raises(InputError, match="no such markers file"):
        export_markers(tmp_path / "missing.markers.parquet", "c3d")


def test_a_table_the_format_cannot_hold_is_refused_and_an_old_file_stays(tmp_path):
    markers = tmp_path / "tab.markers.parquet"
    write_markers(MarkerTable(np.ones((3, 1, 3)), ["A\tB"], 100.0), markers)
    old = tmp_path / "tab.trc"
    old.write_bytes(b"old")
    with pytest.raises(InputError, match="cannot be written as trc: marker name 'A\\\\tB'"):
        export_markers(markers, "trc")
    assert old.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tab.markers.parquet", "tab.trc"]


# --------------------------------------------------------------------------- TRC reader
OPENSIM_TRC = (
    "PathFileType\t4\t(X/Y/Z)\twalk.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "60.00\t60.00\t4\t2\tm\t60.00\t10\t4\n"
    "Frame#\tTime\tR.ASIS\t\t\tL.ASIS\t\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n"
    "\n"
    "10\t0.150000\t0.1\t0.2\t0.3\t-1.5\t1e-3\t0\n"
    "11\t0.166667\t\t\t\t-1.5\t0.002\t0\r\n"
    "12\t0.183333\tNaN\tNaN\tNaN\tNaN\t0.1\t0.2\t\n"
    "13\t0.200000\t0.4\t0.5\t0.6\n"
)


def test_read_an_opensim_trc_in_metres(tmp_path):
    path = tmp_path / "walk.trc"
    path.write_text(OPENSIM_TRC)
    t = read_recording(path)
    assert t.format == "trc" and t.names == ["R.ASIS", "L.ASIS"]
    assert t.frequency == 60.0 and t.first_frame == 10 and t.time_start == 0.15 and t.n_frames == 4
    np.testing.assert_allclose(t.positions[0], [[100, 200, 300], [-1500, 1, 0]])
    assert np.isnan(t.positions[1, 0]).all() and np.isnan(t.positions[2]).all()  # one NaN coordinate: missing
    np.testing.assert_allclose(t.positions[3, 0], [400, 500, 600])
    assert np.isnan(t.positions[3, 1]).all()
    assert t.meta["warnings"] == ["1 rows end before their last markers; those markers are missing there"]


def test_trc_frames_a_file_skips_are_missing_samples(tmp_path):
    """Frame# 10, 11, 14, 15: the system dropped frames 12 and 13, so they are missing, and the
    times stay where the Time column puts them."""
    path = tmp_path / "walk.trc"
    path.write_text(OPENSIM_TRC.replace("12\t0.183333", "14\t0.216667").replace("13\t0.200000", "15\t0.233333"))
    t = read_recording(path)
    assert t.n_frames == 6 and t.first_frame == 10 and t.time_start == 0.15
    np.testing.assert_allclose(t.positions[[0, 5], 0], [[100, 200, 300], [400, 500, 600]])
    assert np.isnan(t.positions[2:4]).all()
    assert t.meta["warnings"][0] == "Frame# skips 2 frames (the first after frame 11); they are missing samples"
    assert not any("NumFrames" in w or "Time column" in w for w in t.meta["warnings"])
    path.write_text(OPENSIM_TRC.replace("12\t0.183333", "11\t0.183333"))  # a frame twice: rows kept in turn
    t = read_recording(path)
    assert t.n_frames == 4 and "frames are taken as evenly spaced" in t.meta["warnings"][0]


def test_trc_first_line_may_use_spaces(tmp_path):
    """OpenSim splits the PathFileType line on spaces as well as tabs (the other lines on tabs)."""
    path = tmp_path / "walk.trc"
    path.write_text(OPENSIM_TRC.replace("PathFileType\t4\t(X/Y/Z)\twalk.trc", "PathFileType  4 (X/Y/Z) C:\\my walks\\walk.trc"))
    assert read_recording(path).names == ["R.ASIS", "L.ASIS"]


@pytest.mark.parametrize("line, replacement, message", [
    (1, "PathFile\t4", "walk.trc:1: not a TRC file: the first line does not start with PathFileType"),
    (2, "DataRate CameraRate NumFrames NumMarkers Units", "walk.trc:2: line 2 is separated by spaces; a TRC file's "
        "fields are separated by tabs"),
    (3, "0\t60\t4\t2\tm\t60\t10\t4", "walk.trc:3: DataRate '0' is not a rate"),
    (3, "60\t60\t4\t2\tinch\t60\t10\t4", "walk.trc:3: unknown Units 'inch'"),
    (4, "Time\tFrame#\tA", "walk.trc:4: line 4 must start with the columns Frame# and Time"),
    (4, "Frame#\tTime\tA\t\t\tA", "walk.trc:4: marker name 'A' appears twice"),
    (5, "\t\tX1\tY1\tZ1", "walk.trc:5: line 5 labels 3 coordinate columns, expected 6"),
    (7, "10\t0.15\t0.1\tx\t0.3\t1\t1\t1", "walk.trc:7: column 'R.ASIS Y' (field 4): 'x' is not a number"),
    (7, "10.5\t0.15\t0.1\t0.2\t0.3\t1\t1\t1", "walk.trc:7: column 'Frame#' (field 1): '10.5' is not a whole number"),
    (8, "11\t0.16\t1\t1\t1\t1\t1\t1\t5", "walk.trc:8: row has 9 fields, expected 8"),
    (9, "12\t1e10\t1\t1\t1\t1\t1\t1", "walk.trc:9: column 'Time' (field 2): '1e10' s is out of range"),
    (10, "13\t0.2\t1e7\t1\t1\t1\t1\t1", "walk.trc:10: column 'R.ASIS X' (field 3): '1e7' is out of range"),
])
def test_bad_trc_lines_name_the_line(tmp_path, line, replacement, message):
    lines = OPENSIM_TRC.split("\n")
    lines[line - 1] = replacement
    path = tmp_path / "walk.trc"
    path.write_text("\n".join(lines))
    with pytest.raises(InputError) as err:
        read_trc(path)
    assert str(err.value).startswith(str(tmp_path / message.split(":")[0]) + message[len("walk.trc"):])


def test_trc_without_units_is_in_mm(tmp_path):
    lines = OPENSIM_TRC.split("\n")
    lines[1], lines[2] = "DataRate\tNumFrames\tNumMarkers", "60\t4\t2"
    path = tmp_path / "walk.trc"
    path.write_text("\n".join(lines))
    t = read_trc(path)
    np.testing.assert_allclose(t.positions[0, 0], [0.1, 0.2, 0.3])
    assert t.meta["warnings"][0] == "no Units in the header; assuming mm"


def test_trc_without_data_rows_or_with_binary(tmp_path):
    path = tmp_path / "walk.trc"
    path.write_text("\n".join(OPENSIM_TRC.split("\n")[:6]))
    with pytest.raises(InputError, match="no data rows after the header"):
        read_trc(path)
    path.write_bytes(b"PathFileType\x00")
    with pytest.raises(InputError, match="not a text file"):
        read_trc(path)
    with pytest.raises(InputError, match="no subject 'Bob' to pick"):
        read_recording(path, subject="Bob")


# --------------------------------------------------------------------------- writers
def _table(n_frames=6, n_markers=3, first_frame=1, seed=0, names=None):
    rng = np.random.default_rng(seed)
    pos = rng.normal(0, 400, (n_frames, n_markers, 3))
    pos[1, 0] = np.nan
    names = names or [f"M{i}" for i in range(n_markers)]
    return MarkerTable(pos, names, 100.0, first_frame=first_frame, time_start=(first_frame - 1) / 100.0,
                       events=[Event("Left Foot Strike", first_frame + 2, (first_frame + 1) / 100.0)])


@pytest.mark.parametrize("units, atol", [("mm", 5e-7), ("cm", 5e-6), ("m", 5e-4)])
def test_trc_units(tmp_path, units, atol):
    table = _table()
    path = tmp_path / "u.trc"
    write_trc(table, path, units=units)
    back = read_trc(path)
    assert back.meta["units"] == units
    np.testing.assert_allclose(back.positions, table.positions, rtol=0, atol=atol * 1.001)


def test_trc_writer_refuses_bad_arguments():
    with pytest.raises(ValueError, match="units"):
        write_trc(_table(), units="inch")
    with pytest.raises(ValueError, match="decimals"):
        write_trc(_table(), decimals=12)
    with pytest.raises(ValueError, match="marker name ' A'"):
        write_trc(_table(names=[" A", "B", "C"]))


def test_c3d_many_and_non_ascii_labels_first_frame_and_events(tmp_path):
    names = [f"Mä{i}" for i in range(300)]  # past 255: POINT:LABELS2
    table = _table(n_markers=300, first_frame=40, names=names)
    path = tmp_path / "many.c3d"
    write_c3d(table, path)
    back = read_recording(path)
    assert back.names == names and back.first_frame == 40 and back.meta["warnings"] == []
    np.testing.assert_array_equal(back.positions, table.positions.astype(np.float32).astype(np.float64))
    assert [(e.name, e.frame) for e in back.events] == [("Left Foot Strike", 42)]


def test_c3d_writer_refuses_what_c3d_cannot_hold():
    with pytest.raises(ValueError, match="first frame is 0"):
        write_c3d(_table().replace(first_frame=0))
    with pytest.raises(ValueError, match="a C3D header holds 1 to 65534"):
        write_c3d(_table().replace(first_frame=70_000))
    with pytest.raises(ValueError, match="cannot be a C3D label"):
        write_c3d(_table(names=["A", "", "C"]))
