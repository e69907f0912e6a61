"""Fuzzed readers: damaged user files end in ``InputError`` (one line, file and line), nothing else.

Property-based (hypothesis) over random mutations of valid files, for every reader of a
user's file: the QTM TSV and C3D readers, the angle-spec loader and the experiment-config
loader. A mutation is a short list of operations — truncation, byte flips, inserted and
deleted bytes, duplicated or dropped lines, swapped columns, cells replaced by huge numbers,
NaN/inf or junk, very long lines, CRLF line ends, a BOM, another encoding (latin-1, UTF-16),
random TOML values — applied to a seed file. Whatever comes out, reading it either works
(and gives a sane result) or raises ``InputError`` whose message is one line.

The runs are derandomized (same examples on every machine, CI reproducible). For a longer
local hunt: ``DANCE_FUZZ_EXAMPLES=50000 pytest tests/test_fuzz.py``. Every failure found is
kept under ``tests/fuzz_corpus/`` and replayed by ``test_corpus_replays`` (the expected
outcome of each file is in ``tests/fuzz_corpus/expected.json``).
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dance.core.errors import InputError
from imitation.config import load_config
from mocap.angles import SPECS_DIR, load_spec
from mocap.formats import read_c3d, read_qtm_tsv, write_qtm_tsv
from mocap.markers import Event, MarkerTable

REPO = Path(__file__).resolve().parents[1]
CORPUS = Path(__file__).resolve().parent / "fuzz_corpus"
EXPERIMENTS = REPO / "imitation" / "experiments"

N_EXAMPLES = int(os.environ.get("DANCE_FUZZ_EXAMPLES", "600"))  # CI: about 30 s of the suite's CPU time
FUZZ = settings(
    max_examples=N_EXAMPLES,
    deadline=None,
    database=None,
    derandomize=not os.environ.get("DANCE_FUZZ_RANDOM"),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)


# =========================================================================== seed files
def _thousandths(rng: np.random.Generator, shape) -> np.ndarray:
    """Values with 3 decimals that print and parse back exactly (k / 1000, correctly rounded)."""
    return rng.integers(-2_000_000, 2_000_000, shape) / 1000.0


def qtm_seeds() -> list[bytes]:
    """Small valid QTM exports covering the header variants (and a non-ASCII marker name)."""
    rng = np.random.default_rng(1)
    names = ["HEAD", "R_WRIST", "Hüfte", "New 0012"]
    pos = _thousandths(rng, (7, 4, 3))
    pos[2, 1] = np.nan
    pos[4:6, 3] = np.nan
    table = MarkerTable(pos, names, 200.0, events=[Event("Y", 2, 0.005), Event("M", 5, 0.02)])
    seeds = [
        write_qtm_tsv(table, file_version="2", trajectory_types=True),
        write_qtm_tsv(table, missing="empty", column_header=False, trailing_tab=True),
        write_qtm_tsv(table.select(["HEAD", "Hüfte"]), missing="nan", frame_time=False, line_ending="\r\n", bom=True),
        write_qtm_tsv(table.select(["R_WRIST"]), missing="null", column_header=False, frame_time=False),
    ]
    return [s.encode("utf-8") for s in seeds]


def c3d_seeds() -> list[bytes]:
    """Small valid C3D files written by the c3d package: float and integer storage, analog
    channels, events, a subject prefix."""
    import c3d

    out = []
    rng = np.random.default_rng(2)
    for scale, analog, labels, events in ((-1.0, 2, ["Bob:A", "Bob:B", "Bob:C"], True), (0.1, 0, ["A", "B"], False)):
        m = len(labels)
        pos = rng.normal(0, 300, (6, m, 3))
        pos[2, 0] = np.nan
        w = c3d.Writer(point_rate=100.0, analog_rate=200.0 if analog else 0.0, point_scale=scale, point_units="mm")
        w.set_point_labels(labels)
        if analog:
            w.set_analog_labels([f"EMG{i}" for i in range(analog)])
        for k in range(len(pos)):
            pts = np.zeros((m, 5), np.float32)
            pts[:, :3] = np.nan_to_num(pos[k])
            pts[:, 3] = np.where(np.isnan(pos[k]).any(axis=1), -1.0, 1.0)
            frame = np.empty((1, 2), dtype=object)
            frame[0, 0] = pts
            frame[0, 1] = np.full((analog, 2), 3.0, np.float32) if analog else np.zeros((0, 0), np.float32)
            w.add_frames(frame)
        if events:
            g = w.add_group(w.numeric_key_next, "EVENT", "events")
            g.add("USED", "count", 2, "<H", 2)
            g.add_str("LABELS", "labels", "Foot StrikeFoot Off   ", 11, 2)
            g.add_str("CONTEXTS", "contexts", "Left Right", 5, 2)
            g.add("TIMES", "times", 4, None, np.array([[0.0, 0.01], [0.0, 0.03]], np.float32).tobytes(), 2, 2)
        with tempfile.TemporaryFile() as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            w.write(fh)
            fh.seek(0)
            out.append(fh.read())
    return out


def spec_seeds() -> list[bytes]:
    return [p.read_bytes() for p in sorted(SPECS_DIR.glob("*.toml"))]


def config_seeds() -> list[bytes]:
    return [(EXPERIMENTS / f"{n}.toml").read_bytes() for n in ("ks", "cheerleader", "ymca-thesis")]


# =========================================================================== mutations
#: Cells that readers mishandle when they are not careful.
NASTY_CELLS = [
    "", " ", "0", "-0", "+0", "0.000", "1e308", "1e309", "-1e400", "1e-400", "4.9e-324", "9" * 40, "9" * 400,
    "1" + "0" * 30 + ".5", "0." + "0" * 30 + "1", "123456789012345678901234567890e-10", "1e99999999999999999999",
    "nan", "NaN", "-nan", "inf", "-inf", "+Infinity", "INF", "null", "NULL", "None", "1.2.3", "1e", "e5", "1e+",
    "+", "-", ".", "-.", ".5", "5.", "0x1F", "1_000", "１２", "\u22125", "٣", "1,5", "\x00", "\x0b", "\x0c",
    "\x85", "\u2028", "é", "😀", "\r", " 1 ", "\t", "Frame", "Time", "EVENT", "MARKER_NAMES",
]
#: TOML values (as TOML text) for random value changes.
TOML_VALUES = [
    "0", "1", "-1", "2", "-0.0", "0.5", "-3.5", "1e400", "-1e400", "1e-400", "nan", "-nan", "inf", "-inf",
    "9223372036854775807", "-9223372036854775808", "9" * 400, "-" + "9" * 30, "0x7fffffff", "0o17", "0b101", "1_000",
    "true", "false", '""', '" "', '"x"', '"../x"', '"/etc/passwd"', '"a\\u0000b"', '"\\n"', '"é"',
    "[]", "[1, 2]", "[1.5]", '["A", "B"]', '["A"]', '[["A", "B"], ["B", "C"]]', "[[]]", '[["A"]]', "[true]",
    "{}", "{a = 1}", '{up = "+Z"}', "1979-05-27", "1979-05-27T07:32:00Z", "07:32:00", "1979-05-27 07:32:00",
]
TEXT_TOKENS = ["\t", "\n", "\r\n", "\r", "\x00", "\xef\xbb\xbf", "EVENT\tX\t1\t0.0\n", "MARKER_NAMES\tA\n",
               "FREQUENCY\t0\n", "NO_OF_FRAMES\t-1\n", "[", "]", "=", '"', "'''", "#", "[joints.x]\n", "\\"]

_pos = st.integers(0, 1 << 20)  # a position, taken modulo the current length


def _ops(text: bool):
    """One mutation: a tuple (name, arguments...)."""
    ops = [
        st.tuples(st.just("truncate"), _pos),
        st.tuples(st.just("flip"), _pos, st.integers(0, 255)),
        st.tuples(st.just("xor"), _pos, st.sampled_from([1, 2, 4, 8, 16, 32, 64, 128])),
        st.tuples(st.just("insert"), _pos, st.binary(min_size=1, max_size=8)),
        st.tuples(st.just("delete"), _pos, st.integers(1, 64)),
    ]
    if text:
        ops += [
            st.tuples(st.just("insert"), _pos, st.sampled_from([t.encode("utf-8", "surrogatepass") for t in TEXT_TOKENS])),
            st.tuples(st.just("dup_line"), _pos),
            st.tuples(st.just("drop_line"), _pos),
            st.tuples(st.just("swap_lines"), _pos, _pos),
            st.tuples(st.just("swap_cols"), st.integers(0, 15), st.integers(0, 15)),
            st.tuples(st.just("cell"), _pos, st.integers(0, 15), st.sampled_from(NASTY_CELLS)),
            st.tuples(st.just("long_line"), _pos, st.sampled_from([1000, 70_000, 300_000]), st.sampled_from("1\tx ")),
            st.tuples(st.just("crlf")),
            st.tuples(st.just("bom")),
            st.tuples(st.just("encoding"), st.sampled_from(["latin-1", "utf-16", "utf-16-le", "utf-32", "cp1252"])),
        ]
    else:  # binary formats: whole numbers and blocks
        ops += [
            st.tuples(st.just("word"), _pos, st.sampled_from(["<h", "<H", "<f", ">f", "<i", "B"]),
                      st.sampled_from([0, 1, -1, 2, 255, 32767, -32768, 65535, 1e38, -1e38, math.inf, math.nan,
                                       1e-45, 0.5, 1000.0, -2.0])),
            st.tuples(st.just("header"), st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15,
                                                          16, 17, 18, 19, 20, 21, 22, 23]),
                      st.integers(0, 255)),
            st.tuples(st.just("swap_blocks"), st.integers(0, 8), st.integers(0, 8)),
            st.tuples(st.just("cut_block"), st.integers(0, 8)),
        ]
    return st.one_of(ops)


def mutations(text: bool, max_ops: int = 3):
    return st.lists(_ops(text), min_size=1, max_size=max_ops)


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [b""]


def apply_ops(data: bytes, ops) -> bytes:
    """``data`` with every operation of ``ops`` applied in turn (see ``_ops``)."""
    b = bytearray(data)
    for op in ops:
        name, args = op[0], op[1:]
        n = len(b)
        if name == "truncate":
            del b[args[0] % (n + 1):]
        elif name == "flip" and n:
            b[args[0] % n] = args[1]
        elif name == "xor" and n:
            b[args[0] % n] ^= args[1]
        elif name == "insert":
            i = args[0] % (n + 1)
            b[i:i] = args[1]
        elif name == "delete" and n:
            i = args[0] % n
            del b[i:i + args[1]]
        elif name in ("dup_line", "drop_line", "swap_lines"):
            lines = _lines(bytes(b))
            i = args[0] % len(lines)
            if name == "dup_line":
                lines.insert(i, lines[i])
            elif name == "drop_line":
                del lines[i]
            else:
                j = args[1] % len(lines)
                lines[i], lines[j] = lines[j], lines[i]
            b = bytearray(b"".join(lines))
        elif name == "swap_cols":
            out = []
            for line in _lines(bytes(b)):
                body = line.rstrip(b"\r\n")
                end = line[len(body):]
                cells = body.split(b"\t")
                i, j = args[0] % len(cells), args[1] % len(cells)
                cells[i], cells[j] = cells[j], cells[i]
                out.append(b"\t".join(cells) + end)
            b = bytearray(b"".join(out))
        elif name == "cell":
            lines = _lines(bytes(b))
            k = args[0] % len(lines)
            body = lines[k].rstrip(b"\r\n")
            cells = body.split(b"\t")
            cells[args[1] % len(cells)] = args[2].encode("utf-8", "surrogatepass")
            lines[k] = b"\t".join(cells) + lines[k][len(body):]
            b = bytearray(b"".join(lines))
        elif name == "long_line":
            lines = _lines(bytes(b))
            k = args[0] % (len(lines) + 1)
            unit = args[2].encode()
            lines.insert(k, unit * args[1] + b"\n")
            b = bytearray(b"".join(lines))
        elif name == "crlf":
            b = bytearray(bytes(b).replace(b"\r\n", b"\n").replace(b"\n", b"\r\n"))
        elif name == "bom":
            b[0:0] = b"\xef\xbb\xbf"
        elif name == "encoding":
            b = bytearray(bytes(b).decode("utf-8", "replace").encode(args[0], "replace"))
        elif name == "word" and n:
            fmt, value = args[1], args[2]
            size = struct.calcsize(fmt)
            i = args[0] % max(1, n - size)
            try:
                packed = struct.pack(fmt, value if "f" in fmt else int(value) if math.isfinite(value) else 0)
            except struct.error:
                packed = struct.pack(fmt, 0)
            b[i:i + size] = packed
        elif name == "header" and n > args[0]:
            b[args[0]] = args[1]
        elif name == "swap_blocks":
            blocks = [b[k:k + 512] for k in range(0, n, 512)]
            if blocks:
                i, j = args[0] % len(blocks), args[1] % len(blocks)
                blocks[i], blocks[j] = blocks[j], blocks[i]
                b = bytearray(b"".join(blocks))
        elif name == "cut_block":
            k = (args[0] * 512) % max(1, n)
            del b[k:k + 512]
    return bytes(b)


# =========================================================================== TOML value changes
def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if not isinstance(v, float) or math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


class _Raw(str):
    """A value already written as TOML text."""


def _dump_toml(d: dict) -> str:
    """Dotted-key TOML of a nested dict (scalars of ``_Raw`` are written as they are)."""
    lines = []

    def walk(prefix, node):
        for k, v in node.items():
            key = prefix + [_toml_key(k)]
            if isinstance(v, dict) and v and not isinstance(v, _Raw):
                walk(key, v)
            else:
                lines.append(f"{'.'.join(key)} = {v if isinstance(v, _Raw) else _toml_value(v)}")

    walk([], d)
    return "\n".join(lines) + "\n"


def _toml_edit():
    """One change to a parsed TOML document: set / delete / add a key at a path."""
    return st.tuples(st.sampled_from(["set", "set", "set", "delete", "add"]), _pos, _pos,
                     st.one_of(st.sampled_from(TOML_VALUES), st.text(max_size=6).map(json.dumps)),
                     st.sampled_from(["x", "nope", "segment", "frame", "modules", "../x", "", "joints", "lab"]))


def _paths(node, prefix=()):
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    return out


def apply_toml_edits(data: bytes, edits) -> bytes:
    """``data`` (valid TOML) parsed, changed by ``edits`` and written again."""
    import tomllib

    doc = tomllib.loads(data.decode("utf-8-sig"))
    for action, i, _j, value, new_key in edits:
        paths = _paths(doc)
        if not paths:
            break
        path = paths[i % len(paths)]
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if action == "set":
            parent[path[-1]] = _Raw(value)
        elif action == "delete":
            del parent[path[-1]]
        else:
            target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else parent
            target[new_key] = _Raw(value)
    return _dump_toml(doc).encode("utf-8")


# =========================================================================== the checks
def read_outcome(reader, path: Path):
    """Read ``path``; return the result, or the ``InputError``. Anything else propagates."""
    try:
        return reader(path)
    except InputError as err:
        msg = str(err)
        assert "\n" not in msg and "\r" not in msg, f"error message is not one line: {msg!r}"
        assert msg.startswith(str(path)) or msg.startswith("--") or err.source is None, msg
        assert err.line is None or (isinstance(err.line, int) and err.line >= 1), err.line
        return err


def _check_table(t) -> None:
    if isinstance(t, InputError):
        return
    assert t.n_frames >= 1 and t.n_markers >= 1 and len(t.names) == len(set(t.names))
    assert math.isfinite(t.frequency) and t.frequency > 0
    assert not np.isinf(t.positions).any()
    assert ((t.status == 0) == np.isnan(t.positions).any(axis=2)).all()


def _write(tmp: Path, name: str, data: bytes) -> Path:
    path = tmp / name
    path.unlink(missing_ok=True)  # a new file: truncating one makes ext4 flush it (~2 ms each)
    path.write_bytes(data)
    return path


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


_QTM, _C3D, _SPEC, _CONFIG = qtm_seeds(), c3d_seeds(), spec_seeds(), config_seeds()


@FUZZ
@given(seed=st.integers(0, len(_QTM) - 1), ops=mutations(text=True))
def test_qtm_tsv_mutations_raise_only_input_errors(fuzz_dir, seed, ops):
    path = _write(fuzz_dir, "m.tsv", apply_ops(_QTM[seed], ops))
    _check_table(read_outcome(read_qtm_tsv, path))


@FUZZ
@given(seed=st.integers(0, len(_C3D) - 1), ops=mutations(text=False, max_ops=4))
def test_c3d_mutations_raise_only_input_errors(fuzz_dir, seed, ops):
    path = _write(fuzz_dir, "m.c3d", apply_ops(_C3D[seed], ops))
    _check_table(read_outcome(read_c3d, path))


@FUZZ
@given(seed=st.integers(0, len(_SPEC) - 1), edits=st.lists(_toml_edit(), max_size=3),
       ops=st.lists(_ops(text=True), max_size=2))
def test_angle_spec_mutations_raise_only_input_errors(fuzz_dir, seed, edits, ops):
    data = apply_ops(apply_toml_edits(_SPEC[seed], edits) if edits else _SPEC[seed], ops)
    path = _write(fuzz_dir, "m.toml", data)
    read_outcome(load_spec, path)


@FUZZ
@given(seed=st.integers(0, len(_CONFIG) - 1), edits=st.lists(_toml_edit(), max_size=3),
       ops=st.lists(_ops(text=True), max_size=2))
def test_experiment_config_mutations_raise_only_input_errors(fuzz_dir, seed, edits, ops):
    data = apply_ops(apply_toml_edits(_CONFIG[seed], edits) if edits else _CONFIG[seed], ops)
    path = _write(fuzz_dir, "m.toml", data)
    read_outcome(load_config, path)


_SET_KEYS = ["architecture.modules", "architecture.sigma", "architecture.forward_net", "architecture.rp_net",
             "architecture.learning_rate_rp", "robot.active", "robot.fixed.r_elbow_x", "robot.fixed", "robot",
             "run.epochs", "run.seed", "run.rrd", "targets.movement_steps", "targets.source", "experiment",
             "hypotheses.h1_nmi", "nope", "run.nope", "a.b.c", "", "."]


@settings(FUZZ, max_examples=max(100, N_EXAMPLES // 4))
@given(key=st.sampled_from(_SET_KEYS), value=st.one_of(st.sampled_from(TOML_VALUES + NASTY_CELLS), st.text(max_size=8)),
       sep=st.sampled_from(["=", " = ", "=="]))
def test_set_overrides_raise_only_input_errors(key, value, sep):
    try:
        load_config("ks", [f"{key}{sep}{value}"])
    except InputError as err:
        assert "\n" not in str(err), str(err)


def test_set_a_huge_integer_is_an_input_error():
    """Found by test_set_overrides_raise_only_input_errors with more examples."""
    with pytest.raises(InputError, match="architecture.sigma"):
        load_config("ks", ["architecture.sigma=" + "9" * 400])


def test_resampler_refuses_rates_it_cannot_represent():
    """Found by reasoning on stage/frequency-tiny: a rate below 1e-6 Hz made Fraction(…, 0)."""
    from mocap.resample import Resampler

    for source, target in ((1e-9, 20.0), (200.0, 1e-9)):
        with pytest.raises(InputError):
            Resampler(source, target)


# =========================================================================== CRLF and BOM
_name = st.text(st.characters(blacklist_categories=("Cs", "Cc", "Zl", "Zp"), blacklist_characters="\t\x85"),
                min_size=1, max_size=8).map(str.strip).filter(bool)


@st.composite
def tables(draw) -> MarkerTable:
    n = draw(st.integers(1, 12))
    names = draw(st.lists(_name, min_size=1, max_size=4, unique=True))
    k = draw(st.lists(st.integers(-99_999_999, 99_999_999), min_size=n * len(names) * 3,
                      max_size=n * len(names) * 3))
    pos = (np.array(k, dtype=np.float64) / 1000.0).reshape(n, len(names), 3)
    gaps = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, len(names) - 1)), max_size=n))
    for f, m in gaps:
        pos[f, m] = np.nan
    pos[(pos == 0).all(axis=2)] = np.nan  # QTM's 0 0 0 is "missing"
    freq = draw(st.sampled_from([50.0, 100.0, 120.0, 200.0, 250.0, 59.94]))
    first = draw(st.integers(1, 500))
    events = [Event(draw(_name), first + f, round((f + first - 1) / freq, 3))
              for f in draw(st.lists(st.integers(0, n - 1), max_size=3))]
    return MarkerTable(pos, names, freq, first_frame=first, time_start=(first - 1) / freq, events=events)


def _same(a: MarkerTable, b: MarkerTable) -> None:
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.status, b.status)
    assert (a.names, a.events, a.frequency, a.first_frame, a.time_start) == (
        b.names, b.events, b.frequency, b.first_frame, b.time_start)
    assert {k: v for k, v in a.meta.items() if k != "bom"} == {k: v for k, v in b.meta.items() if k != "bom"}


@settings(max_examples=max(200, N_EXAMPLES // 4), deadline=None, database=None, derandomize=True)
@given(table=tables(), missing=st.sampled_from(["zeros", "empty", "nan", "null"]), header=st.booleans(),
       frame_time=st.booleans(), trailing=st.booleans(), extras=st.booleans(),
       windows=st.sampled_from([("\r\n", True), ("\r\n", False), ("\n", True)]))
def test_crlf_and_bom_read_exactly_like_lf(fuzz_dir, table, missing, header, frame_time, trailing, extras, windows):
    kw = dict(missing=missing, column_header=header, frame_time=frame_time, trailing_tab=trailing,
              file_version="2" if extras else None, trajectory_types=extras)
    unix = _write(fuzz_dir, "lf.tsv", write_qtm_tsv(table, **kw).encode("utf-8"))
    win = _write(fuzz_dir, "win.tsv", write_qtm_tsv(table, line_ending=windows[0], bom=windows[1], **kw).encode("utf-8"))
    a, b = read_qtm_tsv(unix), read_qtm_tsv(win)
    _same(a, b)
    assert b.meta["bom"] is windows[1]
    np.testing.assert_array_equal(a.positions, table.positions)  # and both are the table written
    assert a.names == table.names and a.events == table.events


# =========================================================================== the corpus
_READERS = {"qtm": read_qtm_tsv, "c3d": read_c3d, "spec": load_spec, "config": load_config}


def _corpus_cases() -> list:
    """``tests/fuzz_corpus/expected.json``: per file, ``ok`` or the ``error`` (and ``line``) it
    must give now; ``stage/`` files go through `dance ingest` and `dance angles` and give
    ``exit``; ``known_failure`` marks a failure in code this suite does not own (reported)."""
    expected = json.loads((CORPUS / "expected.json").read_text(encoding="utf-8"))
    cases = []
    for name, expect in sorted(expected.items()):
        marks = [pytest.mark.xfail(reason=expect["known_failure"], strict=False)] if "known_failure" in expect else []
        cases.append(pytest.param(name, expect, id=name, marks=marks))
    return cases


def test_corpus_lists_every_file():
    expected = json.loads((CORPUS / "expected.json").read_text(encoding="utf-8"))
    files = {p.relative_to(CORPUS).as_posix() for p in CORPUS.rglob("*") if p.is_file() and p.name != "expected.json"}
    assert files == set(expected)


@pytest.mark.parametrize("name,expect", _corpus_cases())
def test_corpus_replays(name, expect, tmp_path):
    """Every failure the fuzzers found, as a file, with the outcome it must have now."""
    path = CORPUS / name
    kind = name.split("/")[0]
    if kind == "markers":  # a markers file as `dance angles` gets it
        result = _cli("angles", str(path), "--spec", "proreflex14", "--out", str(tmp_path), "--no-rrd")
        _ok_or_one_line_error(result)
        assert result.exit_code == expect["exit"], result.output
        assert expect.get("error", "") in result.output, result.output
        return
    if kind == "stage":
        out = tmp_path / "out"
        result = _cli("ingest", str(path), "--out", str(out), "--name", "s")
        if _ok_or_one_line_error(result):
            result = _cli("angles", str(out / "s.markers.parquet"), "--spec", "proreflex14")
            _ok_or_one_line_error(result)
        assert result.exit_code == expect["exit"], result.output
        assert expect.get("error", "") in result.output, result.output
        if result.exit_code == 0:  # every marker is its own series in the recording, whatever its name
            from rerun.chunk import RrdReader

            markers = json.loads((out / "s.ingest.json").read_text())["markers"]
            store = RrdReader(out / "s.ingest.rrd").stream().collect()
            series = {c.entity_path for c in store.stream() if c.entity_path.startswith("/series/X/")}
            assert len(series) == len(markers), sorted(series)
        return
    got = read_outcome(_READERS[kind], path)
    if expect.get("ok"):
        assert not isinstance(got, InputError), str(got)
        if kind in ("qtm", "c3d"):
            _check_table(got)
        return
    assert isinstance(got, InputError), f"{name}: read without an error"
    assert expect["error"] in got.message, got.message
    assert got.line == expect.get("line"), (got.line, str(got))


# =========================================================================== through the stages
def stage_seeds() -> list[bytes]:
    """A slice of the synthetic YMCA capture (14 markers, fragments, a gap, an event) as QTM."""
    from mocap.synth import synthesize_ymca

    table, _ = synthesize_ymca(seed=0)
    cut = slice(180, 240)
    small = table.replace(positions=table.positions[cut].copy(), status=table.status[cut].copy(),
                          first_frame=cut.start + 1, time_start=cut.start / table.frequency,
                          events=[Event("Y", 201, 1.0)])
    small.positions[20:24, 5] = np.nan  # a gap to fill
    small.positions[30:, 14] = small.positions[30:, 4]  # R_ELBOW lost, back as a fragment
    small.positions[28:, 4] = np.nan
    small.status = None
    small.__post_init__()
    return [write_qtm_tsv(small).encode("utf-8"),
            write_qtm_tsv(small, missing="empty", frame_time=False, line_ending="\r\n", bom=True).encode("utf-8")]


_STAGE = stage_seeds()
N_STAGE = int(os.environ.get("DANCE_FUZZ_STAGE_EXAMPLES", "60"))


def _cli(*args: str):
    from click.testing import CliRunner

    from dance.cli import main

    return CliRunner().invoke(main, list(args), catch_exceptions=True)


def _ok_or_one_line_error(result) -> bool:
    assert result.exit_code in (0, 2), (result.exit_code, result.output, repr(result.exception))
    if result.exit_code == 2:
        lines = [x for x in result.output.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return result.exit_code == 0


@settings(FUZZ, max_examples=N_STAGE)
@given(seed=st.integers(0, len(_STAGE) - 1), ops=mutations(text=True, max_ops=2))
def test_damaged_captures_through_ingest_and_angles(fuzz_dir, seed, ops):
    """`dance ingest` then `dance angles` on a damaged capture: done, or one line and exit 2."""
    raw = _write(fuzz_dir, "stage.tsv", apply_ops(_STAGE[seed], ops))
    out = fuzz_dir / "stage-out"
    for old in out.glob("*"):
        old.unlink()
    if _ok_or_one_line_error(_cli("ingest", str(raw), "--out", str(out), "--name", "s")):
        _ok_or_one_line_error(_cli("angles", str(out / "s.markers.parquet"), "--spec", "proreflex14"))
