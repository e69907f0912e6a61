"""The export stage: cleaned markers out as a file other tools read (C3D, QTM TSV, TRC).

``export_markers`` reads ``NAME.markers.parquet`` (what ``dance ingest`` wrote) and writes
it, atomically, in one of ``EXPORT_FORMATS``. Read back by ``read_recording`` (or
``dance ingest``), each gives the same markers, frames and rate, within its precision:

* ``c3d`` — float32 coordinates (a relative error of 6e-8), float32 rate, events kept;
* ``tsv`` — QTM TSV 3D export, 3 decimals (0.0005 mm), events kept (times to 1 ms);
* ``trc`` — OpenSim TRC, 6 decimals (5e-7 mm); TRC has no events.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from dance.core.errors import InputError
from dance.core.files import OutputSet

from .formats import SUPPORTED_EXTENSIONS, write_qtm_tsv
from .formats.c3d_write import write_c3d
from .formats.trc_write import write_trc
from .markers import MarkerTable, read_markers
from .recordings import resolve_markers_arg

__all__ = ["EXPORT_FORMATS", "ExportResult", "export_markers"]

#: The formats ``export_markers`` writes: the extension it gives and the format it means.
EXPORT_FORMATS: dict[str, tuple[str, str]] = {
    "c3d": (".c3d", "c3d"),
    "tsv": (".tsv", "qtm-tsv"),
    "trc": (".trc", "trc"),
}
_KEEPS_EVENTS = {"c3d": True, "tsv": True, "trc": False}


@dataclass
class ExportResult:
    """What ``export_markers`` wrote."""

    source: Path  # the markers file read
    out: Path  # the file written
    fmt: str  # one of EXPORT_FORMATS
    table: MarkerTable  # the markers written
    size: int  # bytes written

    def summary_lines(self) -> list[str]:
        """The lines ``dance export`` prints."""
        t = self.table
        if not t.events:
            events = "no events"
        elif _KEEPS_EVENTS[self.fmt]:
            events = f"{len(t.events)} event(s)"
        else:
            events = f"{len(t.events)} event(s) left out (TRC has none)"
        return [f"{self.source}: {t.n_frames} frames at {t.frequency:g} Hz, {t.n_markers} markers, {events}",
                f"  wrote {self.out} ({self.fmt}, {self.size / 1e3:.0f} kB)"]


def export_markers(markers: str | os.PathLike, fmt: str, out: str | os.PathLike | None = None, *,
                   processed_dir: str | os.PathLike = "data/processed") -> ExportResult:
    """Write a cleaned markers table as a C3D, QTM TSV or TRC file, atomically.

    Parameters
    ----------
    markers : str or os.PathLike
        A recording NAME (``processed_dir/NAME.markers.parquet``) or the path of a
        markers Parquet file.
    fmt : str
        ``"c3d"``, ``"tsv"`` or ``"trc"``.
    out : str or os.PathLike, optional
        The file to write; default: ``NAME.<fmt>`` beside the markers file. Its folder
        is made if missing.
    processed_dir : str or os.PathLike, default "data/processed"
        Where a NAME is looked up.

    Returns
    -------
    ExportResult
        The file written, the table and the byte count.

    Raises
    ------
    InputError
        If ``fmt`` is not one of ``EXPORT_FORMATS``, the markers are missing or damaged,
        ``out`` is a folder, the markers file itself, or has the extension of another
        capture format, the folder cannot be written, or the table cannot be stored in
        the format (e.g. a marker name with a tab for TRC). Nothing is written then.
    """
    if fmt not in EXPORT_FORMATS:
        raise InputError("--format", f"unknown format {fmt!r}: one of {', '.join(EXPORT_FORMATS)}")
    extension, kind = EXPORT_FORMATS[fmt]
    source = resolve_markers_arg(str(markers), processed_dir)
    target = _target(source, extension, kind, out)
    table = read_markers(source)
    try:
        if fmt == "c3d":
            data = write_c3d(table)
        elif fmt == "trc":
            data = write_trc(table, file_name=target.name)
        else:
            data = write_qtm_tsv(table).encode("utf-8")
    except ValueError as exc:
        raise InputError(source, f"cannot be written as {fmt}: {exc}") from None
    with OutputSet(target.parent) as outputs:
        outputs.write_bytes(target.name, data)
    return ExportResult(source=source, out=target, fmt=fmt, table=table, size=len(data))


def _target(source: Path, extension: str, kind: str, out: str | os.PathLike | None) -> Path:
    """The file to write: ``out``, checked, or ``NAME<extension>`` beside ``source``."""
    if out is None:
        stem = source.name.removesuffix(".parquet").removesuffix(".markers")
        return source.with_name(stem + extension)
    target = Path(out)
    if target.is_dir():
        raise InputError(target, "is a folder; --out takes the file to write")
    other = SUPPORTED_EXTENSIONS.get(target.suffix.lower())
    if other is not None and other != kind:
        raise InputError(target, f"the extension {target.suffix} means {other}, not {kind}; "
                         f"give a file name ending in {extension}")
    if target.exists() and target.resolve() == source.resolve():
        raise InputError(target, "is the markers file being exported; give another --out")
    return target
