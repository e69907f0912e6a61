"""Rerun recording streams: to a file (saved through ``OutputSet``, written by this process), a spawned
viewer or a viewer at a URL."""

from __future__ import annotations

import errno
import functools
import os
import threading
import weakref
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.encodings import Vec3DBatch

from .errors import InputError

__all__ = ["MARK_RGB", "Sink", "close_rrd", "distinct_colors", "log_marks", "log_states", "open_rrd", "open_stream", "segment_strips"]

#: Colour of event and movement-boundary lines: light, apart from every series colour.
MARK_RGB = (235, 235, 235)


@dataclass(frozen=True)
class Sink:
    """Where a recording stream goes: a file, a viewer spawned for it, or a viewer at a URL.

    Build one with ``Sink.save(path)``, ``Sink.spawn()`` or ``Sink.connect(url)``, or from
    the command line's ``--spawn`` / ``--connect URL`` with ``Sink.live``.

    Parameters
    ----------
    kind
        ``"save"``, ``"spawn"`` or ``"connect"``.
    target
        The file of ``"save"``, the gRPC URL of ``"connect"`` (None: Rerun's default,
        ``rerun+http://127.0.0.1:9876/proxy``), unused by ``"spawn"``.
    """

    kind: Literal["save", "spawn", "connect"]
    target: str | None = None

    @classmethod
    def save(cls, path: str | os.PathLike) -> Sink:
        """A file (a temp path of an ``OutputSet`` for an atomic write).

        Parameters
        ----------
        path
            The .rrd file.

        Returns
        -------
        Sink
        """
        return cls("save", os.fspath(path))

    @classmethod
    def spawn(cls) -> Sink:
        """A Rerun viewer started for the stream (or the one already on the default port).

        Returns
        -------
        Sink
        """
        return cls("spawn")

    @classmethod
    def connect(cls, url: str | None = None) -> Sink:
        """A running viewer or gRPC server (``rerun+http://HOST:PORT/proxy``).

        Parameters
        ----------
        url
            Its URL; None: Rerun's default local viewer.

        Returns
        -------
        Sink
        """
        return cls("connect", url)

    @classmethod
    def live(cls, spawn: bool, connect: str | None) -> Sink | None:
        """The live sink of ``--spawn`` / ``--connect URL`` (None when neither is given).

        Parameters
        ----------
        spawn
            ``--spawn`` was given.
        connect
            ``--connect``'s URL, or None.

        Returns
        -------
        Sink or None

        Raises
        ------
        InputError
            When both are given, or the URL is not a ``rerun://``, ``rerun+http://`` or
            ``rerun+https://`` URL.
        """
        if spawn and connect is not None:
            raise InputError("--connect", "give either --spawn or --connect URL, not both")
        if connect is not None:
            if not connect.startswith(_URL_SCHEMES):
                raise InputError("--connect", f"{connect!r} is not a Rerun URL "
                                              "(like rerun+http://127.0.0.1:9876/proxy)")
            return cls.connect(connect)
        return cls.spawn() if spawn else None


_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def open_stream(sink: Sink, blueprint=None, *, application_id: str, recording_id: str) -> rr.RecordingStream:
    """A Rerun recording stream to ``sink``: the one place that chooses save, spawn or connect.

    Log time and log tick are off: the data's own timelines are what a reader wants,
    and a file does not change with the wall clock beyond Rerun's own header. Close it
    with ``close_rrd`` (before committing the ``OutputSet`` of a saved file).

    Parameters
    ----------
    sink
        Where the stream goes.
    blueprint : rerun.blueprint.Blueprint, optional
        The default layout the viewer opens it with.
    application_id
        The kind of recording (``dance_ingest``, ``dance_train``, ...): the viewer keeps
        one layout per application id, so each kind has its own.
    recording_id
        Identifies the recording (the same id merges recordings in the viewer).

    Returns
    -------
    rerun.RecordingStream
        The stream to log to.

    Raises
    ------
    OSError
        When the file of a ``"save"`` sink cannot be made.
    """
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    if sink.kind == "save":
        _drains[rec] = _FileDrain(rec, str(sink.target), blueprint)
    elif sink.kind == "spawn":
        rec.spawn(default_blueprint=blueprint)
    else:
        rec.connect_grpc(sink.target, default_blueprint=blueprint)
    return rec


def open_rrd(path: str | os.PathLike, blueprint=None, *, application_id: str,
             recording_id: str) -> rr.RecordingStream:
    """A Rerun recording stream saving to ``path``: ``open_stream(Sink.save(path), ...)``.

    Parameters
    ----------
    path : str or os.PathLike
        Where to save (a temp path of an ``OutputSet``).
    blueprint : rerun.blueprint.Blueprint, optional
        The default layout the viewer opens the file with.
    application_id : str
        The kind of recording (see ``open_stream``).
    recording_id : str
        Identifies the recording.

    Returns
    -------
    rerun.RecordingStream
        The stream to log to.
    """
    return open_stream(Sink.save(path), blueprint, application_id=application_id, recording_id=recording_id)


class _FileDrain:
    """The file of a saved stream, written by this process: Rerun encodes into a pipe, a thread
    copies the pipe into the file.

    Rerun's own file sink stops at its first failed write, and its ``flush()`` and
    ``disconnect()`` may then wait for ever. A pipe never refuses Rerun's writes, because
    the thread keeps reading it to the end; a failed write of the file (a full disk) is kept
    as the OSError it is, the rest of the stream read and dropped, and ``finish`` raises it.
    Rerun's file sink on ``/dev/fd/N`` still writes the one stream, with its footer, that a
    file of its own would hold (``rr.binary_stream()`` would not: every read of it is a
    complete stream, header to footer, and ``RrdReader`` refuses them one after the other).
    """

    #: The most the thread reads from the pipe at once.
    READ_BYTES = 1 << 20

    def __init__(self, rec: rr.RecordingStream, path: str, blueprint) -> None:
        self.path = path
        self.error: OSError | None = None
        file = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)  # an error here: at once
        read_end, write_end = os.pipe()
        self._thread = threading.Thread(target=self._copy, args=(read_end, file), name=f"rrd {path}", daemon=True)
        self._thread.start()
        try:
            rec.save(f"/dev/fd/{write_end}", default_blueprint=blueprint)  # Rerun opens its own end
        finally:
            os.close(write_end)  # the pipe ends when Rerun closes its end (or at once, had save failed)

    def _copy(self, read_end: int, file: int) -> None:
        try:
            with open(file, "wb") as out:
                while chunk := os.read(read_end, self.READ_BYTES):
                    if self.error is None:
                        try:
                            out.write(chunk)
                        except OSError as exc:
                            self.error = exc
        except OSError as exc:  # closing it: the buffered rest, on a full disk
            self.error = self.error or exc
        finally:
            os.close(read_end)

    def finish(self, shown: str | os.PathLike | None = None) -> None:
        """Wait for the file's last bytes (Rerun has closed its end of the pipe).

        Parameters
        ----------
        shown
            The file to name in the error (default: the one written).

        Raises
        ------
        OSError
            The failed write, with the file's name.
        """
        self._thread.join()
        if self.error is not None:
            code = self.error.errno or errno.EIO
            raise OSError(code, os.strerror(code), os.fspath(shown or self.path))


#: The file of each stream saving to one (weak: a stream never closed does not stay alive).
_drains: weakref.WeakKeyDictionary[rr.RecordingStream, _FileDrain] = weakref.WeakKeyDictionary()

#: Longest wait of ``close_rrd`` for a viewer to take the rest of a stream.
VIEWER_FLUSH_S = 10.0


def close_rrd(rec: rr.RecordingStream, path: str | os.PathLike | None = None) -> None:
    """Flush everything to its file or viewer and close it.

    Parameters
    ----------
    rec : rerun.RecordingStream
        A stream from ``open_stream`` / ``open_rrd``.
    path : str or os.PathLike, optional
        The file to name in the error of a failed write (default: the one it saves to).

    Raises
    ------
    OSError
        When the file could not be written (a full disk, a folder gone read-only), with
        the file's name, as every other failed write of a stage.
    """
    drain = _drains.pop(rec, None)
    try:
        if drain is None:
            rec.flush(timeout_sec=VIEWER_FLUSH_S)
        else:
            rec.flush()  # never blocks for long: the thread reads the pipe to its end
    finally:
        rec.disconnect()  # closes Rerun's end of the pipe
    if drain is not None:
        drain.finish(path)


@functools.cache
def _line_strips_type() -> pa.DataType:
    """The Arrow type of a batch of 3D line strips, as Rerun's own (public) conversion makes it."""
    return rr.components.LineStrip3DBatch([]).as_arrow_array().type


def segment_strips(segments: np.ndarray) -> pa.ListArray:
    """Two-point line strips as the Arrow array ``rr.LineStrips3D.columns`` takes.

    Rerun's own conversion of an array of strips walks them in Python (0.2 s for the
    336,000 bones of an hour's stick figure); these all have two points, so the offsets
    are a range.

    Parameters
    ----------
    segments
        (K, 2, 3) the strips' end points.

    Returns
    -------
    pa.ListArray
        K strips of two float32 points each, of Rerun's line-strip Arrow type.
    """
    segments = np.ascontiguousarray(segments, dtype=np.float32)
    points = Vec3DBatch(segments.reshape(-1, 3)).as_arrow_array()
    offsets = pa.array(np.arange(0, 2 * len(segments) + 1, 2, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, points, type=_line_strips_type())


def _time_column(timeline: str, times) -> rr.TimeColumn:
    """A sequence column for integer times, a duration column (seconds) for floats."""
    t = np.asarray(times)
    if np.issubdtype(t.dtype, np.integer):
        return rr.TimeColumn(timeline, sequence=t.astype(np.int64))
    return rr.TimeColumn(timeline, duration=t.astype(np.float64))


def log_marks(rec: rr.RecordingStream, entity: str, timeline: str, times, names, low: float, high: float,
              color=MARK_RGB) -> None:
    """Vertical lines in a time series plot: one entity per mark, named, from ``low`` to ``high``.

    A TimeSeriesView has no vertical-line primitive; two values at the same time with
    aggregation off draw one. Put ``entity`` inside the plot's contents.

    Parameters
    ----------
    rec
        The recording.
    entity
        The parent entity; mark k goes to ``entity/k``.
    timeline
        The timeline's name.
    times
        The marks' times: integers (a sequence timeline) or seconds (a duration one).
    names
        A name per mark (shown on hover, in the legend and in the streams panel).
    low, high
        The line's ends (the plot's data range).
    color
        RGB.
    """
    if not (np.isfinite(low) and np.isfinite(high)):
        return
    for k, (t, name) in enumerate(zip(times, names)):
        path = f"{entity}/{k}"
        rec.log(path, rr.SeriesLines(names=str(name), colors=[color], widths=1.0, aggregation_policy="Off"), static=True)
        rec.send_columns(path, indexes=[_time_column(timeline, [t, t])],
                         columns=rr.Scalars.columns(scalars=np.array([low, high], dtype=np.float64)))


def log_states(rec: rr.RecordingStream, entity: str, timeline: str, times, labels, palette=None) -> None:
    """Named bands over time (a StateTimelineView): ``labels[k]`` from ``times[k]`` on.

    Parameters
    ----------
    rec
        The recording.
    entity
        Where the states go.
    timeline
        The timeline's name.
    times
        When each state starts: integers (sequence) or seconds (duration).
    labels
        Each state's name.
    palette
        Optional ``{label: RGB}``.
    """
    if palette:
        values = list(palette)
        rec.log(entity, rr.StateConfiguration(values=values, labels=values, colors=[palette[v] for v in values]),
                static=True)
    rec.send_columns(entity, indexes=[_time_column(timeline, times)],
                     columns=rr.StateChange.columns(state=[str(v) for v in labels]))


def distinct_colors(n: int) -> np.ndarray:
    """``n`` colours apart from each other and light enough for the viewer's dark theme.

    Hues in golden-ratio steps around the circle (neighbours in the list differ most),
    saturation 0.55, value 0.95.

    Parameters
    ----------
    n
        How many.

    Returns
    -------
    np.ndarray
        (n, 4) uint8 RGBA.

    Examples
    --------
    >>> distinct_colors(2)[:, :3].tolist()
    [[242, 109, 109], [109, 148, 242]]
    """
    hue = (np.arange(n) * 0.618034) % 1.0
    k = (np.array([5.0, 3.0, 1.0])[None] + hue[:, None] * 6.0) % 6.0
    rgb = 0.95 - 0.95 * 0.55 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    return np.concatenate([np.round(rgb * 255), np.full((n, 1), 255)], axis=1).astype(np.uint8)
