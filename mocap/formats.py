"""Capture file formats: Qualisys QTM TSV 3D export and C3D, to and from ``MarkerTable``."""

from __future__ import annotations

import io
import os

import numpy as np

from .markers import AXES, MarkerTable

__all__ = ["write_qtm_tsv"]


def write_qtm_tsv(
    table: MarkerTable,
    path: str | os.PathLike | None = None,
    *,
    missing: str = "zeros",
    column_header: bool = True,
    frame_time: bool = True,
    description: str = "--",
    time_stamp: str = "2006-03-01, 12:00:00",
    n_cameras: int = 5,
    file_version: str | None = None,
    trajectory_types: bool = False,
    decimals: int = 3,
) -> str:
    """Write ``table`` as a QTM TSV 3D export (mm, tab separated); returns the text.

    ``missing`` says how missing samples are written, as QTM and its exporters do:
    ``"zeros"`` (``0.000 0.000 0.000``), ``"empty"`` (empty cells), ``"nan"`` or ``"null"``.
    Writes nothing to disk when ``path`` is None; otherwise writes ``path`` directly
    (use ``files.atomic_write_text`` with the returned text for an atomic write).
    """
    out = io.StringIO()
    w = out.write
    if file_version:
        w(f"FILE_VERSION\t{file_version}\n")
    w(f"NO_OF_FRAMES\t{table.n_frames}\n")
    w(f"NO_OF_CAMERAS\t{n_cameras}\n")
    w(f"NO_OF_MARKERS\t{table.n_markers}\n")
    freq = table.frequency
    w(f"FREQUENCY\t{int(freq) if float(freq).is_integer() else freq}\n")
    w("NO_OF_ANALOG\t0\n")
    w("ANALOG_FREQUENCY\t0\n")
    w(f"DESCRIPTION\t{description}\n")
    w(f"TIME_STAMP\t{time_stamp}\n")
    w("DATA_INCLUDED\t3D\n")
    for ev in table.events:
        w(f"EVENT\t{ev.name}\t{ev.frame}\t{ev.time:.3f}\n")
    w("MARKER_NAMES\t" + "\t".join(table.names) + "\n")
    if trajectory_types:
        w("TRAJECTORY_TYPES\t" + "\t".join("Measured" for _ in table.names) + "\n")
    if column_header:
        cols = ["Frame", "Time"] if frame_time else []
        cols += [f"{n} {a}" for n in table.names for a in AXES]
        w("\t".join(cols) + "\n")

    flat = table.positions.reshape(table.n_frames, -1)
    fmt = f"%.{decimals}f"
    missing_cell = {"zeros": fmt % 0.0, "empty": "", "nan": "NaN", "null": "null"}[missing]
    text = np.char.mod(fmt, np.nan_to_num(flat, nan=0.0))
    bad = ~np.isfinite(flat)
    if bad.any():
        text = np.where(bad, missing_cell, text)
    lead = []
    if frame_time:
        lead = [table.frames.astype(str), np.char.mod("%.5f", table.time)]
    for i in range(table.n_frames):
        row = [lead[0][i], lead[1][i]] if lead else []
        w("\t".join(row + text[i].tolist()) + "\n")
    result = out.getvalue()
    if path is not None:
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(result)
    return result
