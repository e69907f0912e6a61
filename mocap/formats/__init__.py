"""Capture file formats: Qualisys QTM TSV 3D export, C3D and TRC, to and from ``MarkerTable``.

Readers turn a user's file into a ``MarkerTable`` (mm, NaN where missing) or raise
``InputError`` naming the file, the line where it applies, and what is wrong. Values beyond
the plausibility limits of ``mocap.markers`` (a rate outside 0.001 Hz–1 MHz, times beyond
10⁹ s, frame numbers beyond 2⁵³, coordinates beyond 10⁹ mm) are damage and refused too:
they would overflow later (Rerun keeps times as int64 nanoseconds).

* ``qtm`` reads a QTM TSV export (``_qtm_header`` its header), with one compiled pass
  over the data block (``_kernels``);
* ``qtm_write`` writes one, formatting the numbers with a compiled loop (``_kernels``);
* ``c3d`` reads the 3D points of a C3D file, ``c3d_write`` writes one;
* ``trc`` reads a TRC file (OpenSim's marker format), ``trc_write`` writes one;
* ``read_recording`` (here) picks the reader by the file's extension.
"""

from __future__ import annotations

import os
from pathlib import Path

from dance.core.errors import InputError

from ..markers import MarkerTable
from ._checks import check_readable_file
from .c3d import read_c3d
from .qtm import read_qtm_tsv
from .qtm_write import MISSING_STYLES, write_qtm_tsv
from .trc import read_trc

__all__ = [
    "MISSING_STYLES",
    "SUPPORTED_EXTENSIONS",
    "capture_kind",
    "read_c3d",
    "read_qtm_tsv",
    "read_recording",
    "read_trc",
    "write_qtm_tsv",
]

#: File extensions ``read_recording`` understands, and the format each one means.
SUPPORTED_EXTENSIONS: dict[str, str] = {".tsv": "qtm-tsv", ".txt": "qtm-tsv", ".c3d": "c3d", ".trc": "trc"}


def read_recording(path: str | os.PathLike, subject: str | None = None) -> MarkerTable:
    """Read a capture, choosing the reader by the file's extension (case-insensitive).

    Parameters
    ----------
    path : str or os.PathLike
        A QTM TSV 3D export (``.tsv``, ``.txt``), a C3D file (``.c3d``) or a TRC file
        (``.trc``).
    subject : str, optional
        The subject to keep in a C3D file with several (see ``read_c3d``); a QTM TSV
        export or a TRC file has none to pick.

    Returns
    -------
    MarkerTable
        What ``read_qtm_tsv``, ``read_c3d`` or ``read_trc`` returns for it.

    Raises
    ------
    InputError
        If the file is missing, a folder or unreadable, its extension is none of
        ``SUPPORTED_EXTENSIONS``, ``subject`` is given for a QTM TSV export or a TRC file, or the
        reader refuses it.
    """
    path = Path(path)
    kind = capture_kind(path)
    if kind == "qtm-tsv":
        if subject is not None:
            raise InputError(path, f"no subject {subject!r} to pick: a QTM TSV export holds one capture's markers")
        return read_qtm_tsv(path)
    if kind == "c3d":
        return read_c3d(path, subject=subject)
    if kind == "trc":
        if subject is not None:
            raise InputError(path, f"no subject {subject!r} to pick: a TRC file holds one set of markers")
        return read_trc(path)
    raise AssertionError(kind)  # capture_kind returns one of SUPPORTED_EXTENSIONS' kinds


def capture_kind(path: str | os.PathLike) -> str:
    """The format of a capture file by its extension, once it is known to be readable.

    Cheap (no reader runs), so that ``dance ingest`` refuses a wrong RAW before it imports
    the cleaning stages.

    Parameters
    ----------
    path : str or os.PathLike
        The capture file.

    Returns
    -------
    str
        ``"qtm-tsv"``, ``"c3d"`` or ``"trc"`` (the values of ``SUPPORTED_EXTENSIONS``).

    Raises
    ------
    InputError
        If the file is missing, a folder or unreadable, or its extension is none of
        ``SUPPORTED_EXTENSIONS``.

    Examples
    --------
    >>> capture_kind("data/raw/nexus_treadmill_gait.c3d")
    'c3d'
    """
    path = Path(path)
    check_readable_file(path)
    kind = SUPPORTED_EXTENSIONS.get(path.suffix.lower())
    if kind is None:
        shown = path.suffix or "(none)"
        raise InputError(
            path, f"unknown file type {shown}: supported are .tsv or .txt (QTM TSV 3D export), .c3d and .trc"
        )
    return kind
