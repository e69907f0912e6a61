"""Errors for bad input and crash-safe output files, shared by every stage.

Every stage promises: a bad file, option or config ends with one line naming the file,
the place and what is wrong (``InputError``), and no half-written output ever appears
under an output name (``OutputSet``: everything is written to hidden temp files first and
renamed into place only once all of it is complete, the JSON report last).
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from pathlib import Path
from typing import Any

__all__ = [
    "InputError",
    "OutputSet",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "safe_name",
    "to_json",
    "TEMP_PREFIX",
]

#: Temp files start with this prefix (hidden, never mistaken for an output).
TEMP_PREFIX = ".dance-tmp-"


class InputError(Exception):
    """A user-facing problem with an input file, option or config.

    ``str(err)`` is ``FILE[:LINE]: what is wrong``; the CLI prints ``error: <that>`` and
    exits with code 2, without a traceback.
    """

    def __init__(self, source: str | os.PathLike | None, message: str, line: int | None = None):
        self.source = None if source is None else _one_line(str(source))
        self.message = _one_line(str(message))
        self.line = line
        super().__init__(self.__str__())

    def __str__(self) -> str:  # noqa: D105
        if self.source is None:
            return self.message
        where = self.source if self.line is None else f"{self.source}:{self.line}"
        return f"{where}: {self.message}"


_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f\x85\u2028\u2029]")


def _one_line(text: str) -> str:
    """``text`` with line breaks and control characters (from a user's file) escaped, so
    that an error is always one line and cannot drive the terminal."""
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1], text)


_SAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_name(name: str, what: str = "name") -> str:
    """A file-name component derived from user input that cannot escape its folder."""
    cleaned = _SAFE.sub("_", str(name)).strip("._")
    if not cleaned:
        raise InputError(None, f"{what} {name!r} gives an empty file name")
    return cleaned


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp makes 0600


def _temp_path(target: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX + target.name + ".", dir=target.parent)
    os.fchmod(fd, _FILE_MODE)
    os.close(fd)
    return Path(tmp)


def _fsync_replace(tmp: Path, target: Path) -> None:
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, target)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file + rename (never half-written)."""
    target = Path(path)
    tmp = _temp_path(target)
    try:
        tmp.write_bytes(data)
        _fsync_replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def to_json(obj: Any) -> str:
    """Deterministic, human-readable JSON (sorted keys; NaN/inf become null)."""
    return json.dumps(_json_clean(obj), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, to_json(obj))


def _json_clean(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_json_clean(v) for v in obj.tolist()]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def read_text_file(path: str | os.PathLike, what: str) -> str:
    """A UTF-8 text file (a BOM is dropped) for a TOML reader; ``what`` names it in errors."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, f"no such {what}") from None
    except OSError as exc:
        raise InputError(path, f"cannot read the {what} ({exc.strerror})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"{what} is not UTF-8 text (byte {exc.start})") from None


def parse_toml(text: str, label: str | os.PathLike) -> dict:
    """``tomllib.loads`` with its errors as one-line ``InputError``s carrying the line."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column \d+\)", msg)
        what = re.sub(r" ?\(at .*?\)", "", msg)
        raise InputError(label, f"not valid TOML: {what}", line=int(m.group(1)) if m else None) from None
    except RecursionError:
        raise InputError(label, "not valid TOML: nested too deeply") from None


class OutputSet:
    """The files one stage writes, made visible together only when all are complete.

    Usage::

        with OutputSet(out_dir) as out:
            df.to_parquet(out.path("x.markers.parquet"))   # writes a hidden temp file
            out.write_json("x.ingest.json", report)       # the report: renamed last
        # leaving the block without an exception renames everything into place;
        # an exception (or a kill) leaves earlier outputs of the same names intact.

    The report (``write_json``) is the commit record: it is removed first and renamed
    last, so a report on disk always describes the data files beside it.
    """

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory)
        self._pending: list[tuple[Path, Path]] = []  # (temp, final), in write order
        self._reports: list[tuple[Path, Path]] = []
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(self.directory, f"cannot create output folder ({exc.strerror})") from None
        if not os.access(self.directory, os.W_OK | os.X_OK):
            raise InputError(self.directory, "output folder is not writable")

    def _final(self, name: str) -> Path:
        final = (self.directory / name).resolve()
        if final.parent != self.directory.resolve():
            raise InputError(None, f"output name {name!r} would leave {self.directory}")
        return final

    def path(self, name: str) -> Path:
        """A temp path to write ``name`` to; it becomes ``directory/name`` on commit."""
        final = self._final(name)
        try:
            tmp = _temp_path(final)
        except OSError as exc:
            raise InputError(self.directory, f"cannot write output ({exc.strerror})") from None
        self._pending.append((tmp, final))
        return tmp

    def write_bytes(self, name: str, data: bytes) -> None:
        self.path(name).write_bytes(data)

    def write_text(self, name: str, text: str) -> None:
        self.write_bytes(name, text.encode("utf-8"))

    def write_json(self, name: str, obj: Any, *, text: str | None = None) -> None:
        """The stage's report; renamed into place after every other file. ``text``:
        ``to_json(obj)`` where the caller has made it already."""
        final = self._final(name)
        tmp = _temp_path(final)
        tmp.write_text(to_json(obj) if text is None else text, encoding="utf-8")
        self._reports.append((tmp, final))

    def commit(self) -> None:
        for _, final in self._reports:
            final.unlink(missing_ok=True)
        for tmp, final in self._pending + self._reports:
            _fsync_replace(tmp, final)
        self._pending.clear()
        self._reports.clear()

    def discard(self) -> None:
        for tmp, _ in self._pending + self._reports:
            tmp.unlink(missing_ok=True)
        self._pending.clear()
        self._reports.clear()

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.discard()
                raise
        else:
            self.discard()


def open_rrd(path: str | os.PathLike, blueprint=None, *, recording_id: str, application_id: str = "dance"):
    """A Rerun recording stream saving to ``path`` (a temp path from ``OutputSet``).

    Log time and log tick are off: the data's own timelines are what a reader wants,
    and the file does not change with the wall clock beyond Rerun's own header.
    Close it with ``close_rrd`` before committing the ``OutputSet``.
    """
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(str(path), default_blueprint=blueprint)
    return rec


def close_rrd(rec) -> None:
    """Flush everything to the file and close it."""
    rec.flush()
    rec.disconnect()


def segment_strips(segments):
    """Two-point line strips (K, 2, 3) as the Arrow array ``rr.LineStrips3D.columns`` takes.

    Rerun's own conversion of an array of strips walks them in Python (0.2 s for the
    336,000 bones of an hour's stick figure); these all have two points, so the offsets
    are a range.
    """
    import numpy as np
    import pyarrow as pa
    import rerun as rr
    from rerun.encodings import Vec3DBatch

    segments = np.ascontiguousarray(segments, dtype=np.float32)
    points = Vec3DBatch(segments.reshape(-1, 3)).as_arrow_array()
    offsets = pa.array(np.arange(0, 2 * len(segments) + 1, 2, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, points, type=rr.components.LineStrip3DBatch._ARROW_DATATYPE)
