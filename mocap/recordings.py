"""Recording names and their files: ``NAME`` stands for ``data/processed/NAME.markers.parquet``.

Kept apart from the stages so that the command line can resolve a TARGET, and refuse a
wrong one, before it imports a stage's dependencies (SciPy, Rerun: seconds).
"""

from __future__ import annotations

from pathlib import Path

from dance.core.errors import InputError

__all__ = ["recording_name", "resolve_markers_arg"]


def recording_name(markers_path: Path) -> str:
    """The NAME of a recording's markers file.

    Parameters
    ----------
    markers_path
        ``NAME.markers.parquet`` (or ``NAME.parquet``), in any folder.

    Returns
    -------
    str
        NAME.

    Examples
    --------
    >>> recording_name(Path("data/processed/ymca.markers.parquet"))
    'ymca'
    """
    return markers_path.name.removesuffix(".parquet").removesuffix(".markers")


def resolve_markers_arg(arg: str, processed_dir: str | Path = "data/processed") -> Path:
    """The markers file a command-line TARGET means.

    Parameters
    ----------
    arg
        A NAME (``processed_dir/NAME.markers.parquet``) or a path to a markers Parquet file.
    processed_dir
        Where NAMEs are looked up.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        No such file or name (the names there are listed).
    """
    processed_dir = Path(processed_dir)
    p = Path(arg)
    if p.suffix == ".parquet" or p.is_file():
        if not p.exists():
            raise InputError(p, "no such markers file")
        return p
    if Path(arg).name != arg or arg in (".", ".."):  # "../x", "a/b": a path, not a name
        raise InputError(p, "is not a recording name (a NAME has no folders: it stands for "
                         f"{processed_dir}/NAME.markers.parquet) nor a markers file; give the path of a "
                         "NAME.markers.parquet file instead")
    candidate = processed_dir / f"{arg}.markers.parquet"
    if candidate.exists():
        return candidate
    have = sorted(recording_name(m) for m in processed_dir.glob("*.markers.parquet")) if processed_dir.is_dir() else []
    raise InputError(candidate, f"no processed recording named {arg!r} "
                     + (f"(have: {', '.join(have)})" if have else "(none yet: run `dance ingest RAW` first)"))
