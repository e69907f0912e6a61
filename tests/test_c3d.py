"""C3D reading held against an independent reader, and the files where header, parameters
and data disagree.

The peer is ezc3d (the biomechanics community's reader); for MIPS files, which ezc3d
cannot read, the ``c3d`` package's own frame reader. Every sample both readers recorded
must be equal, the labels the same (after a subject prefix) and the frame count the same.
"""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest
from _helpers import NEXUS_GAIT

from dance.core.errors import InputError
from mocap.formats import read_c3d, read_recording
from mocap.markers import skeleton_edges

REAL = ["kinematics_tennis_serve.c3d", "kinematics_tennis_serve_nan.c3d", "kinematics_tennis_serve_2players.c3d",
        "dec_real.c3d", "walkingOptiTrack.c3d", "duplicate_labels.c3d"]
_TO_MM = {"mm": 1.0, "m": 1000.0}


@pytest.fixture
def ezc3d():
    return pytest.importorskip("ezc3d", reason="ezc3d (pip install ezc3d) is the independent reader these tests use")


def peer_points(ezc3d, path: Path) -> tuple[list[str], np.ndarray]:
    """(labels, points in mm (frames, points, 3), NaN where ezc3d says not recorded)."""
    c = ezc3d.c3d(str(path))
    point = c["parameters"]["POINT"]
    factor = _TO_MM[point["UNITS"]["value"][0].strip().lower()]
    points = np.transpose(c["data"]["points"][:3], (2, 1, 0)) * factor
    return list(point["LABELS"]["value"])[: points.shape[1]], points  # LABELS may name more than POINT:USED


def frame_reader_points(path: Path) -> np.ndarray:
    """The c3d package's own frame reader: (frames, points, 3), NaN where residual < 0."""
    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = np.array([p for _, p, _ in c3d.Reader(fh).read_frames()], dtype=np.float64)
    return np.where(frames[:, :, 3:4] < 0, np.nan, frames[:, :, :3])


def assert_reads_like(table, labels: list[str], points: np.ndarray, *, rtol: float = 0.0) -> None:
    """``table`` holds every peer column (label ``L``) in a column ``L`` or ``L#k`` equal at
    every sample both recorded, misses a peer sample only where it is exactly (0, 0, 0),
    holds no sample the peer's columns of that label lack, and has the peer's frame count."""
    assert table.n_frames == points.shape[0]
    assert {n.split("#")[0] for n in table.names} == set(labels)
    recorded = ~np.isnan(points[:, :, 0])
    zero = recorded & (points == 0).all(axis=2)
    for j, label in enumerate(labels):
        homes = [k for k, n in enumerate(table.names) if n.split("#")[0] == label]
        ours = [table.positions[:, k] for k in homes]
        found = [k for k, p in zip(homes, ours) if np.array_equal(~np.isnan(p[:, 0]) & recorded[:, j],
                                                                  recorded[:, j] & ~zero[:, j])]
        assert found, f"column {j} ({label}): no column of ours holds its samples"
        have = recorded[:, j] & ~zero[:, j]
        np.testing.assert_allclose(table.positions[have, found[0]], points[have, j], rtol=rtol, atol=0,
                                   err_msg=f"column {j} ({label})")
    for k, name in enumerate(table.names):
        peers = [j for j, label in enumerate(labels) if label == name.split("#")[0]]
        assert not (~np.isnan(table.positions[:, k, 0]) & ~recorded[:, peers].any(axis=1)).any(), name


def without(prefix: str, labels: list[str]) -> list[str]:
    return [s[len(prefix):] if s.startswith(prefix) else s for s in labels]


# -- the real samples ---------------------------------------------------------------------
@pytest.mark.parametrize("name", REAL)
def test_real_samples_read_like_ezc3d(shared_data, ezc3d, name):
    path = shared_data / name
    table = read_c3d(path)
    labels, points = peer_points(ezc3d, path)
    if table.subject:
        labels = without(table.subject + ":", labels)
    storage_rtol = 0.0 if table.meta["storage"] == "float" else 1e-6  # int * scale: float32 or float64 products
    assert_reads_like(table, labels, points, rtol=storage_rtol)
    assert table.meta["zero_samples"] == 0


def test_vicon_nexus_gait_capture_reads_like_ezc3d_with_its_model_outputs_kept_out(ezc3d):
    """A real Vicon Nexus 2.14 export (data/raw/README.md): 78 markers and 46 model
    outputs in POINT, force plates in ANALOG, 43 gait events."""
    table = read_c3d(NEXUS_GAIT)
    labels, points = peer_points(ezc3d, NEXUS_GAIT)
    outputs = {n for group in table.meta["non_marker_points"].values() for n in group}
    assert {g: len(v) for g, v in table.meta["non_marker_points"].items()} == {
        "ANGLES": 16, "FORCES": 12, "MOMENTS": 10, "POWERS": 8}
    assert {"LKneeAngles", "RHipPower"} <= outputs and not outputs & set(table.names)
    keep = [j for j, label in enumerate(labels) if label not in outputs]
    assert_reads_like(table, [labels[j] for j in keep], points[:, keep])
    assert (table.n_markers, table.first_frame, table.time_start) == (78, 45, 0.44)
    assert table.meta["zero_samples"] == 0 and table.meta["warnings"] == []
    c = ezc3d.c3d(str(NEXUS_GAIT))
    event = c["parameters"]["EVENT"]
    names = [f"{side} {label}" for side, label in zip(event["CONTEXTS"]["value"], event["LABELS"]["value"])]
    peer = sorted(zip(np.round(event["TIMES"]["value"][1], 4), names))
    assert sorted((round(e.time, 4), e.name) for e in table.events) == peer and len(peer) == 43


def test_vicon_nexus_gait_capture_gets_the_lower_body_stick_figure():
    names = read_c3d(NEXUS_GAIT).names
    assert skeleton_edges(names)[0] == "plugin-gait-lower"
    drawn = {frozenset((names[a], names[b])) for a, b in skeleton_edges(names)[1]}
    assert frozenset(("RKNE", "RTIB")) in drawn and len(drawn) == 18  # every bone but the two to SACR
    assert skeleton_edges([n for n in names if not n.startswith("R")])[0] is None  # one leg: too little of it


def test_real_samples_cover_processors_and_storage(shared_data):
    kinds = {(read_c3d(shared_data / n).meta["processor"], read_c3d(shared_data / n).meta["storage"]) for n in REAL}
    assert {("INTEL", "float"), ("DEC", "float"), ("DEC", "int")} <= kinds


def test_header_first_frame_zero_real(shared_data):
    t = read_c3d(shared_data / "walkingOptiTrack.c3d")
    assert t.n_frames == 3361 and t.first_frame == 1 and t.time_start == 0.0
    assert any("first frame is 0" in w for w in t.meta["warnings"])


def test_repeated_labels_real_file_joined(shared_data):
    t = read_c3d(shared_data / "duplicate_labels.c3d")
    assert len(t.names) == len(set(t.names)) == 22 and "T8" in t.names
    assert any("joined as fragments" in w and "T8 (3 columns)" in w for w in t.meta["warnings"])


def test_two_subjects(shared_data, ezc3d):
    path = shared_data / "kinematics_tennis_serve_2players.c3d"
    labels, points = peer_points(ezc3d, path)
    both = read_c3d(path)
    assert both.meta["subjects"] == ["Derrick", "Viktor"] and both.subject is None
    assert both.names == labels and any("2 subjects (Derrick, Viktor)" in w for w in both.meta["warnings"])
    for subject, prefix in (("Derrick", "Derrick:"), ("Viktor:", "Viktor:"), ("viktor", "Viktor:")):
        one = read_recording(path, subject=subject)
        keep = [j for j, s in enumerate(labels) if s.startswith(prefix)]
        assert one.subject == prefix[:-1] and one.n_markers == 39 and one.meta["subjects"] == ["Derrick", "Viktor"]
        assert not any("subjects" in w for w in one.meta["warnings"])
        assert_reads_like(one, without(prefix, [labels[j] for j in keep]), points[:, keep])
    with pytest.raises(InputError) as exc:
        read_c3d(path, subject="Roger")
    message = str(exc.value)
    assert "\n" not in message and "Roger" in message and "Derrick, Viktor" in message


def test_single_subject_by_name(shared_data):
    path = shared_data / "kinematics_tennis_serve.c3d"
    assert read_c3d(path, subject="Derrick").names == read_c3d(path).names
    with pytest.raises(InputError, match="its subjects are Derrick"):
        read_c3d(path, subject="Viktor")
    with pytest.raises(InputError, match="no subject prefix"):
        read_c3d(shared_data / "dec_real.c3d", subject="Viktor")


def test_truncated_real_file_with_analog_samples_never_reinterpreted(shared_data, tmp_path):
    src = shared_data / "dec_real.c3d"  # 36 points and 64 analog samples a frame: 832 bytes
    cut = tmp_path / "third.c3d"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 3])
    t = read_c3d(cut)
    assert t.n_frames == (src.stat().st_size // 3 - 12 * 512) // 832 == 24
    assert any("only 24 of the 89 declared frames" in w for w in t.meta["warnings"])
    np.testing.assert_array_equal(t.positions, read_c3d(src).positions[:24])


def test_truncated_real_file_read_up_to_its_last_complete_frame(shared_data, ezc3d, tmp_path):
    src = shared_data / "duplicate_labels.c3d"
    cut = tmp_path / "third.c3d"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 3])
    t = read_c3d(cut)
    assert t.n_frames == 347
    assert any("only 347 of the 1050 declared frames" in w for w in t.meta["warnings"])
    np.testing.assert_array_equal(t.positions, read_c3d(src).positions[:347])
    assert_reads_like(t, *peer_points(ezc3d, cut))


# -- synthetic files (c3d.Writer, then the header or a parameter changed) -------------------
def write_c3d(path: Path, points: np.ndarray, labels: list[str], *, analog: int = 0, per_frame: int = 2,
              scale: float = -1.0, point_groups: dict[str, list[str]] | None = None) -> Path:
    """A C3D written by the c3d package (NaN: residual -1), with extra POINT groups."""
    w = c3d.Writer(point_rate=100.0, analog_rate=100.0 * per_frame if analog else 0.0, point_scale=scale,
                   point_units="mm")
    w.set_point_labels(labels)
    if analog:
        w.set_analog_labels([f"EMG{i}" for i in range(analog)])
    for key, members in (point_groups or {}).items():
        width = max(map(len, members))
        w.get("POINT").add_str(key, key.lower(), "".join(s.ljust(width) for s in members), width, len(members))
    for k in range(len(points)):
        pts = np.zeros((len(labels), 5), np.float32)
        pts[:, :3] = np.nan_to_num(points[k])
        pts[:, 3] = np.where(np.isnan(points[k]).any(axis=1), -1.0, 1.0)
        frame = np.empty((1, 2), dtype=object)
        frame[0, 0] = pts
        frame[0, 1] = (np.arange(analog * per_frame, dtype=np.float32).reshape(analog, per_frame) + k if analog
                       else np.zeros((0, 0), np.float32))
        w.add_frames(frame)
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w.write(fh)
    return path


def moving_points(n: int = 40, m: int = 3, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 5, (n, m, 3)), axis=0) + rng.normal(0, 300, (1, m, 3))


def patch(path: Path, at: int, fmt: str, *values: int) -> Path:
    raw = bytearray(path.read_bytes())
    raw[at:at + struct.calcsize(fmt)] = struct.pack(fmt, *values)
    path.write_bytes(bytes(raw))
    return path


def param_at(path: Path, name: str) -> int:
    """The byte offset of the 16-bit value(s) of the parameter ``name`` (POINT:FRAMES,
    TRIAL:ACTUAL_START_FIELD)."""
    raw = path.read_bytes()
    at = raw.index(name.encode(), 512)
    while raw[at - 2] != len(name):
        at = raw.index(name.encode(), at + 1)
    kind, dims = raw[at + len(name) + 2], raw[at + len(name) + 3]
    assert kind == 2  # int16
    return at + len(name) + 4 + dims


def test_header_first_frame_zero(tmp_path, ezc3d):
    pts = moving_points()
    path = write_c3d(tmp_path / "f0.c3d", pts, ["A", "B", "C"])
    patch(path, 6, "<H", 0)
    patch(path, 8, "<H", len(pts) - 1)  # frames 0 .. n-1
    patch(path, param_at(path, "ACTUAL_START_FIELD"), "<HH", 0, 0)
    t = read_c3d(path)
    assert t.n_frames == len(pts) and t.first_frame == 1
    assert any("first frame is 0" in w for w in t.meta["warnings"])
    assert_reads_like(t, *peer_points(ezc3d, path), rtol=0.0)


@pytest.mark.parametrize("declared", [1149, 41, 7])
def test_point_frames_disagrees_with_header_and_data(tmp_path, declared):
    pts = moving_points()
    path = write_c3d(tmp_path / "frames.c3d", pts, ["A", "B", "C"], analog=2)
    patch(path, param_at(path, "FRAMES"), "<H", declared)
    t = read_c3d(path)
    assert t.n_frames == len(pts)
    (warning,) = [w for w in t.meta["warnings"] if "frame counts disagree" in w]
    assert f"{len(pts)} frames (the header)" in warning and f"{declared} frames (POINT:FRAMES)" in warning
    np.testing.assert_allclose(t.positions, pts, rtol=1e-6)


def test_header_says_more_frames_than_the_data_and_point_frames(tmp_path):
    pts = moving_points()
    path = write_c3d(tmp_path / "hdr.c3d", pts, ["A", "B", "C"], analog=2)
    patch(path, 8, "<H", 500)
    t = read_c3d(path)
    assert t.n_frames == len(pts) and any("the data hold 40" in w for w in t.meta["warnings"])
    np.testing.assert_allclose(t.positions, pts, rtol=1e-6)


@pytest.mark.parametrize("fraction", [3, 2])
def test_truncated_with_analog_samples_never_reinterpreted(tmp_path, fraction):
    pts = moving_points(200, 4)
    path = write_c3d(tmp_path / "full.c3d", pts, ["A", "B", "C", "D"], analog=8, per_frame=10)
    raw = path.read_bytes()
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(raw[: len(raw) // fraction])
    t = read_c3d(cut)
    stride = 4 * 4 * 4 + 8 * 10 * 4
    start = (raw[16] + raw[17] * 256 - 1) * 512
    complete = (len(raw) // fraction - start) // stride
    assert t.n_frames == complete < 200
    assert any(f"only {complete} of the 200 declared frames" in w for w in t.meta["warnings"])
    np.testing.assert_allclose(t.positions, pts[:complete], rtol=1e-6)


def test_truncated_before_the_first_frame_is_refused(tmp_path):
    path = write_c3d(tmp_path / "full.c3d", moving_points(), ["A", "B", "C"], analog=8, per_frame=10)
    start = (path.read_bytes()[16] - 1) * 512
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(path.read_bytes()[: start + 100])
    with pytest.raises(InputError, match="truncated C3D file: 40 frames of 3 points need") as exc:
        read_c3d(cut)
    assert "\n" not in str(exc.value)


def test_analog_count_header_and_parameters_disagree(tmp_path):
    pts = moving_points()
    path = write_c3d(tmp_path / "a.c3d", pts, ["A", "B", "C"], analog=2)
    patch(path, 4, "<H", 9)  # the header's analog samples per frame; ANALOG:USED x RATE says 4
    t = read_c3d(path)
    assert any("the data fit 4" in w for w in t.meta["warnings"])
    np.testing.assert_allclose(t.positions, pts, rtol=1e-6)
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(path.read_bytes()[:-1000])
    with pytest.raises(InputError, match="frame layout is uncertain") as exc:
        read_c3d(cut)
    assert "\n" not in str(exc.value)


def test_zero_samples_are_missing_and_counted(tmp_path):
    pts = moving_points()
    pts[3, 0] = 0.0
    pts[10:15, 2] = 0.0
    pts[20, 1] = [0.0, 5.0, 0.0]  # one coordinate is not zero: a sample
    pts[30, 1] = np.nan
    for scale in (-1.0, 0.1):
        t = read_c3d(write_c3d(tmp_path / f"z{scale}.c3d", pts, ["A", "B", "C"], scale=scale))
        assert t.meta["zero_samples"] == 6
        assert any(w.startswith("6 samples at exactly (0, 0, 0)") for w in t.meta["warnings"])
        missing = np.isnan(pts).any(axis=2) | (pts == 0).all(axis=2)
        np.testing.assert_array_equal(t.missing(), missing)


def test_repeated_labels_joined_or_kept_apart(tmp_path):
    pts = moving_points(30, 5)
    pts[10:, 0] = np.nan  # A: frames 0-9
    pts[:10, 2] = np.nan  # A again: frames 10-29, a second fragment
    pts[20:, 3] = np.nan  # A a third time, overlapping both: another marker
    pts[:, 4] = np.nan  # A, never present
    t = read_c3d(write_c3d(tmp_path / "dup.c3d", pts, ["A", "B", "A", "A", "A"]))
    assert t.names == ["A", "B", "A#2"]
    a = np.where(np.arange(30)[:, None] < 10, pts[:, 0], pts[:, 2])
    np.testing.assert_allclose(t.positions[:, 0], a, rtol=1e-6)
    np.testing.assert_allclose(t.positions[:, 2], pts[:, 3], rtol=1e-6)
    assert any("joined as fragments" in w and "A (4 columns, 2 markers)" in w for w in t.meta["warnings"])
    assert any("kept apart as A#2" in w for w in t.meta["warnings"])


def test_non_marker_point_groups_stay_out(tmp_path):
    pts = moving_points(20, 6)
    labels = ["Bob:LASI", "Bob:RASI", "Bob:LHipAngles", "Bob:LHipForce", "Bob:LHipPower", "Bob:LGRF"]
    groups = {"ANGLES": ["Bob:LHipAngles", "Bob:RHipAngles"], "FORCES": ["Bob:LHipForce"], "POWERS": ["LHipPower"],
              "REACTIONS": ["Bob:LGRF"], "CALIBRATION": ["Bob:LASI", "Wand"]}  # not all labels: no group
    t = read_c3d(write_c3d(tmp_path / "model.c3d", pts, labels, point_groups=groups))
    assert t.names == ["LASI", "RASI"] and t.subject == "Bob"
    assert t.meta["non_marker_points"] == {"ANGLES": ["Bob:LHipAngles"], "FORCES": ["Bob:LHipForce"],
                                           "POWERS": ["Bob:LHipPower"], "REACTIONS": ["Bob:LGRF"]}
    np.testing.assert_allclose(t.positions, pts[:, :2], rtol=1e-6)
    only = write_c3d(tmp_path / "only.c3d", pts[:, :1], ["LHipAngles"], point_groups={"ANGLES": ["LHipAngles"]})
    with pytest.raises(InputError, match="no markers"):
        read_c3d(only)


# -- every processor type x storage (c3d.Writer writes Intel only) --------------------------
def _dec_floats(values: np.ndarray) -> bytes:
    """IEEE float32 to DEC (VAX) F floats as a DEC C3D stores them: x4, 16-bit halves swapped."""
    words = (np.asarray(values, np.float32) * np.float32(4)).astype("<f4").view("<u2").reshape(-1, 2)
    return np.ascontiguousarray(words[:, ::-1]).tobytes()


def raw_c3d(points: np.ndarray, labels: list[str], *, processor: str, storage: str, scale: float = 0.05) -> bytes:
    """A C3D file written byte by byte for ``processor`` (INTEL, DEC, MIPS): header, a POINT
    group, the points ((frames, points, 3), NaN: residual -1)."""
    end = ">" if processor == "MIPS" else "<"
    n, m, _ = points.shape
    point_scale = -abs(scale) if storage == "float" else abs(scale)

    def floats(values) -> bytes:
        a = np.asarray(values, np.float32).ravel()
        return _dec_floats(a) if processor == "DEC" else a.astype(end + "f4").tobytes()

    def ints(*values: int) -> bytes:
        return np.asarray(values).astype(end + "i2").tobytes()

    def record(name: str, gid: int, body: bytes) -> bytes:
        return struct.pack("bb", len(name), gid) + name.encode() + ints(len(body) + 2) + body

    def param(name: str, kind: int, dims: list[int], data: bytes) -> bytes:
        return record(name, 1, struct.pack("bB", kind, len(dims)) + bytes(dims) + data + b"\x00")

    width = max(map(len, labels))
    n_blocks = 1
    data_start = 2 + n_blocks
    params = (record("POINT", -1, b"\x00") + param("USED", 2, [], ints(m)) + param("FRAMES", 2, [], ints(n))
              + param("SCALE", 4, [], floats(point_scale)) + param("RATE", 4, [], floats(100.0))
              + param("DATA_START", 2, [], ints(data_start)) + param("UNITS", -1, [2], b"mm")
              + param("LABELS", -1, [width, m], "".join(s.ljust(width) for s in labels).encode()))
    section = bytes([1, 0x50, n_blocks, {"INTEL": 84, "DEC": 85, "MIPS": 86}[processor]]) + params
    assert len(section) <= 512 * n_blocks
    header = (bytes([2, 0x50]) + ints(m, 0, 1, n, 10) + floats(point_scale) + ints(data_start, 0)
              + floats(100.0))
    missing = np.isnan(points).any(axis=2)
    if storage == "float":
        values = np.concatenate([np.nan_to_num(points), np.where(missing, -1.0, 0.5)[..., None]], axis=2)
        data = floats(values)
    else:
        values = np.concatenate([np.round(np.nan_to_num(points) / scale), np.where(missing, -1, 0)[..., None]], axis=2)
        data = values.astype(end + "i2").tobytes()
    return header.ljust(512, b"\x00") + section.ljust(512 * n_blocks, b"\x00") + data


def processor_file(tmp_path: Path, processor: str, storage: str) -> tuple[Path, np.ndarray, list[str]]:
    pts = np.round(moving_points(25, 3) / 0.05) * 0.05  # on the int grid, and exact in float32 x4
    pts[5, 1] = np.nan
    labels = ["LASI", "RASI", "LPSI"]
    path = tmp_path / f"{processor}-{storage}.c3d"
    path.write_bytes(raw_c3d(pts, labels, processor=processor, storage=storage))
    return path, pts, labels


@pytest.mark.parametrize("storage", ["float", "int"])
@pytest.mark.parametrize("processor", ["INTEL", "DEC", "MIPS"])
def test_every_processor_and_storage(tmp_path, processor, storage):
    path, pts, labels = processor_file(tmp_path, processor, storage)
    t = read_c3d(path)
    assert (t.meta["processor"], t.meta["storage"]) == (processor, storage) and t.meta["warnings"] == []
    np.testing.assert_allclose(t.positions, pts, rtol=1e-6)
    assert_reads_like(t, labels, frame_reader_points(path), rtol=1e-6)


@pytest.mark.parametrize("storage", ["float", "int"])
@pytest.mark.parametrize("processor", ["INTEL", "DEC"])  # ezc3d reads no MIPS file
def test_every_processor_and_storage_like_ezc3d(tmp_path, ezc3d, processor, storage):
    path, _, labels = processor_file(tmp_path, processor, storage)
    assert_reads_like(read_c3d(path), labels, peer_points(ezc3d, path)[1], rtol=1e-6)


def test_data_beyond_the_declared_frames_not_read(tmp_path):
    pts = moving_points(40, 8)  # 128 bytes a frame
    path = write_c3d(tmp_path / "long.c3d", pts, [f"M{i}" for i in range(8)])
    patch(path, 8, "<H", 30)
    patch(path, param_at(path, "FRAMES"), "<H", 30)
    patch(path, param_at(path, "ACTUAL_END_FIELD"), "<HH", 30, 0)
    t = read_c3d(path)
    assert t.n_frames == 30 and "1280 bytes after the 30 declared frames (room for 10 more) are not read" in (
        t.meta["warnings"])
    np.testing.assert_allclose(t.positions, pts[:30], rtol=1e-6)
