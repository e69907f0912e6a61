"""The angles stage: a markers file in; the joint angles at the control rate, a report and
a Rerun recording out (``NAME.angles.csv``, ``NAME.angles.json``, ``NAME.angles.rrd``).

``angles_stage`` converts one recording; ``convert`` is what ``dance angles`` does (one
named recording, or every one whose angles are missing or stale) and returns what it did.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from dance.core.errors import InputError
from dance.core.files import OutputSet, safe_name
from sim.joints import joint as robot_joint

from ..markers import Event, MarkerTable, marker_names, read_markers
from ..recordings import recording_name, resolve_markers_arg
from ..resample import METHODS, Resampler, finite_runs
from .compute import AngleSeries, angle_series, context_column, target_frame
from .contexts import MovementSegment, read_segments, segment_column
from .rrd import log_angles_rrd, view_step
from .spec import AngleSpec, resolve_spec

__all__ = ["AnglesResult", "Conversion", "angles_stage", "convert", "pending_recordings", "read_angles",
           "resolve_markers_arg"]


def read_angles(path: str | Path) -> pd.DataFrame:
    """Read a ``NAME.angles.csv``.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    pandas.DataFrame
        ``time``, ``step``, the joints (radians, NaN where missing) and ``context`` (strings,
        ``''`` where empty).

    Raises
    ------
    InputError
        No such file, a missing column, a non-numeric joint column or not a CSV.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such angles file")
    try:
        header = list(pd.read_csv(path, nrows=0).columns)
        for col in ("time", "step", "context"):
            if col not in header:
                raise InputError(path, f"missing column {col!r}")
        numeric = [c for c in header if c != "context"]
        df = pd.read_csv(path, keep_default_na=False, na_values={c: ["NaN", "nan", ""] for c in numeric},
                         dtype={"context": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(path, f"not a readable angles CSV ({type(exc).__name__})") from None
    for col in numeric:
        if not pd.api.types.is_numeric_dtype(df[col]):
            raise InputError(path, f"column {col!r} is not numeric")
    return df


@dataclass
class AnglesResult:
    """One converted recording: where it came from, where its outputs are, its report and the angles as written."""

    markers_path: Path
    name: str
    csv_path: Path
    report_path: Path
    rrd_path: Path | None
    report: dict
    angles: pd.DataFrame = field(repr=False)

    def summary_lines(self) -> list[str]:
        """What the conversion gave, as lines to print: rates, per joint range, warnings, files."""
        r = self.report
        lines = [
            f"{r['markers_file']}: {r['n_source_frames']} frames at {r['source_hz']:g} Hz -> "
            f"{r['n_steps']} steps at {r['target_hz']:g} Hz ({r['resampling']['decimation']['method']}"
            + (f", low-pass {r['resampling']['lowpass']['cutoff_hz']:g} Hz" if r["resampling"]["lowpass"] else "")
            + f"), spec {r['spec']['name']}, {len(r['joints'])} joints",
        ]
        for j, s in r["joints"].items():
            rng = (f"{s['min_deg']:7.1f} .. {s['max_deg']:7.1f} deg" if s["min_deg"] is not None else "   all missing")
            extra = []
            if s["outside_range"]:
                extra.append(f"{s['outside_range']} steps outside the robot's range")
            if s["nan_count"]:
                extra.append(f"{s['nan_count']} missing")
            lines.append(f"  {j:14s} {rng}" + (f"  ({'; '.join(extra)})" if extra else ""))
        if r["contexts"]:
            lines.append("  contexts: " + ", ".join(f"{c['name']} {c['steps']}" for c in r["contexts"]))
        for w in r["warnings"]:
            lines.append(f"  warning: {w}")
        lines.append(f"  wrote {self.csv_path}, {self.report_path}" + (f", {self.rrd_path}" if self.rrd_path else ""))
        return lines


def angles_stage(
    markers_path: str | Path,
    out_dir: str | Path | None = None,
    spec: str | Path | AngleSpec | None = None,
    rate: float = 20.0,
    lowpass: float | None = None,
    decimate: str = "poly",
    rrd: bool = True,
    name: str | None = None,
    clip: bool = True,
    segments: str | Path | None = None,
) -> AnglesResult:
    """Convert one markers file to ``NAME.angles.csv``, ``NAME.angles.json`` (written last) and ``NAME.angles.rrd``.

    Parameters
    ----------
    markers_path
        A ``NAME.markers.parquet`` (from ``dance ingest``); its ``NAME.ingest.json`` beside
        it, when there, gives the events (if the markers have none) and the gaps ingest left.
    out_dir
        The output folder (default: the markers file's).
    spec
        A spec file, a shipped spec's name, an ``AngleSpec``, or None: the shipped spec
        whose markers the recording has.
    rate
        The target (control) rate, Hz.
    lowpass
        An optional zero-lag low-pass cut-off (Hz) before resampling.
    decimate
        ``"poly"`` (anti-aliased) or ``"naive"`` (every k-th sample).
    rrd
        Write the Rerun recording.
    name
        The output name (default: the markers file's NAME).
    clip
        Limit the written targets to the robot's joint ranges (the nearest reachable
        angle); the report counts the steps outside either way, the .rrd shows the raw angles.
    segments
        A movement segments CSV (``mocap.angles.contexts``): the contexts are its segments'
        names; None: each event's name from it to the next event (the capture's events).

    Returns
    -------
    AnglesResult

    Raises
    ------
    InputError
        A bad option, markers or ingest file, spec, or output folder; nothing is written then.
    """
    markers_path = Path(markers_path)
    if name is None:
        name = markers_path.name.removesuffix(".parquet").removesuffix(".markers")
    name = safe_name(name, "recording name")
    out_dir = Path(out_dir) if out_dir is not None else markers_path.parent
    if decimate not in METHODS:
        raise InputError("--decimate", f"unknown method {decimate!r} (choose {' or '.join(METHODS)})")
    movements = read_segments(segments) if segments is not None else None
    all_names = marker_names(markers_path)
    the_spec = resolve_spec(spec, all_names, markers_path)
    needed = set(the_spec.markers)
    table = read_markers(markers_path, [m for m in all_names if m in needed])  # only the markers the angles need
    if table.n_frames < 2:
        raise InputError(markers_path, f"has {table.n_frames} frame(s); at least 2 are needed")
    ingest_path = markers_path.with_name(f"{name}.ingest.json")
    ingest = _read_ingest_report(ingest_path)
    events = list(table.events) or _ingest_events(ingest, ingest_path)
    resampler = Resampler(float(table.frequency), float(rate), decimate, lowpass)
    out = OutputSet(out_dir)  # checks the folder before the work; writes nothing until the end
    try:
        computed = angle_series(table, the_spec)
    except BaseException:
        out.discard()  # removes the folder again when it made it
        raise
    target = target_frame(resampler(computed.angles), the_spec.joint_names, table.time_start, rate)
    if movements is None:
        target["context"] = context_column(target["time"].to_numpy(), events)
    else:
        target["context"] = segment_column(target["time"].to_numpy(), movements)

    report = _report(name, markers_path, ingest_path if ingest else None, ingest, table, the_spec, resampler,
                     computed, target, events, clip)
    if movements is not None:
        _segments_report(report, Path(segments), movements, target["time"].to_numpy())
    raw_target = target
    if clip:
        target = target.copy()
        for j in the_spec.joint_names:
            lo, hi = robot_joint(j).range
            target[j] = target[j].clip(lo, hi)  # NaN stays NaN
    with out:
        csv_text = target.to_csv(index=False, na_rep="NaN", lineterminator="\n")  # exact floats
        out.write_text(f"{name}.angles.csv", csv_text)
        if rrd:
            view = _drawing_view(markers_path, table, all_names)
            log_angles_rrd(out.path(f"{name}.angles.rrd"), name, view, the_spec, computed.angles, table.time_start,
                           table.frequency, raw_target, rate)
        report["outputs"] = {"csv": f"{name}.angles.csv", "report": f"{name}.angles.json",
                             "rrd": f"{name}.angles.rrd" if rrd else None}
        out.write_json(f"{name}.angles.json", report)
    return AnglesResult(markers_path, name, out_dir / f"{name}.angles.csv", out_dir / f"{name}.angles.json",
                        out_dir / f"{name}.angles.rrd" if rrd else None, report, target)


def _read_ingest_report(path: Path) -> dict | None:
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"not a readable ingest report ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise InputError(path, "not an ingest report (expected a JSON object)")
    return data


def _ingest_events(ingest: dict | None, ingest_path: Path) -> list[Event]:
    """The events of the ingest report (for markers files that carry none)."""
    if not ingest or not isinstance(ingest.get("events"), list):
        return []
    try:
        return [Event(str(e["name"]), int(e["frame"]), float(e["time"])) for e in ingest["events"]]
    except (KeyError, TypeError, ValueError):
        raise InputError(ingest_path, "events: each must have name, frame and time") from None


def _drawing_view(markers_path: Path, table: MarkerTable, all_names: list[str]) -> MarkerTable:
    """Every marker of the recording at the 3D drawing rate (``view_step``): the spec's
    from ``table``, the others read from the file (only their columns)."""
    step = view_step(table.frequency, table.n_frames)
    others = [m for m in all_names if m not in table.names]
    pos, status = table.positions[::step], table.status[::step]
    if others:
        extra = read_markers(markers_path, others, step=step)
        order = [*table.names, *others]
        idx = [order.index(m) for m in all_names]  # back to the file's marker order
        pos = np.concatenate([pos, extra.positions], axis=1)[:, idx]
        status = np.concatenate([status, extra.status], axis=1)[:, idx]
    return table.replace(positions=pos, status=status, names=list(all_names), frequency=table.frequency / step)


# ---------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------
def _report(name: str, markers_path: Path, ingest_path: Path | None, ingest: dict | None, table: MarkerTable,
            spec: AngleSpec, resampler: Resampler, computed: AngleSeries, target: pd.DataFrame,
            events: list[Event], clip: bool) -> dict:
    """``NAME.angles.json`` (but its ``outputs``)."""
    joints = spec.joint_names
    values = target[joints].to_numpy()
    jrep, warnings = _joint_reports(spec, values, computed, table.n_frames, clip)
    gaps = _marker_gaps(table, spec.markers)
    nan_total = int((~np.isfinite(values)).sum())
    if nan_total and not gaps:  # cannot happen unless frames degenerate (e.g. coincident markers)
        warnings.append(f"{nan_total} missing values although no marker is missing (degenerate geometry)")
    if gaps:
        warnings.append(f"{len(gaps)} unfilled marker gap(s) leave {nan_total} missing value(s) in the angles")
    contexts = []
    ctx = target["context"].to_numpy()
    for e in events:
        if not any(c["name"] == e.name for c in contexts):
            contexts.append({"name": e.name, "steps": int((ctx == e.name).sum())})
    ingest_unfilled = []
    if ingest and isinstance(ingest.get("gaps"), list):
        ingest_unfilled = [g for g in ingest["gaps"] if isinstance(g, dict) and g.get("method") == "unfilled"]
    return {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "name": name,
        "markers_file": str(markers_path),
        "ingest_report": str(ingest_path) if ingest_path else None,
        "source": table.source,
        "source_hz": table.frequency,
        "target_hz": resampler.target_hz,
        "n_source_frames": table.n_frames,
        "n_steps": int(len(target)),
        "time_start": table.time_start,
        "resampling": resampler.describe(),
        "spec": spec.to_dict(),
        "joint_order": joints,
        "joints": jrep,
        "nan_count": nan_total,
        "unfilled_gaps": gaps,
        "ingest_unfilled_gaps": ingest_unfilled,
        "nan_spans": _nan_spans(target["time"].to_numpy(), values, joints),
        "out_of_range_policy": ("clip: values outside the robot's joint range are set to the nearest limit "
                                "(min/max are as written; unclipped_* before clipping)" if clip else
                                "keep: values outside the robot's joint range are kept"),
        "events": [{"name": e.name, "frame": e.frame, "time": e.time} for e in events],
        "context_source": "events",
        "contexts": contexts,
        "steps_with_context": int((ctx != "").sum()),
        "warnings": warnings,
    }


def _segments_report(report: dict, path: Path, segments: list[MovementSegment], times: np.ndarray) -> None:
    """Put the contexts of a segments file in ``report`` (in place): their source, the
    segments, steps per movement, and a warning for each segment without a step."""
    ctx = segment_column(times, segments)
    names = list(dict.fromkeys(s.name for s in segments))
    report["context_source"] = "segments"
    report["segments_file"] = str(path)
    report["segments"] = [{"name": s.name, "start": s.start, "end": s.end, "line": s.line} for s in segments]
    report["contexts"] = [{"name": n, "steps": int((ctx == n).sum())} for n in names]
    report["steps_with_context"] = int((ctx != "").sum())
    span = f"{times[0]:g}-{times[-1]:g} s" if len(times) else "no steps"
    for s in segments:
        if not ((times >= s.start - 1e-6) & (times < s.end - 1e-6)).any():
            report["warnings"].append(f"{path}:{s.line}: segment {s.name!r} ({s.start:g}-{s.end:g} s) holds no "
                                      f"step of the recording ({span})")


def _joint_reports(spec: AngleSpec, values: np.ndarray, computed: AngleSeries, n_frames: int,
                   clip: bool) -> tuple[dict[str, dict], list[str]]:
    """Per joint: ranges (as written, unclipped, at the source rate), missing and outside
    steps, ill-conditioned frames; and the warnings they call for."""
    jrep, warnings = {}, []
    for k, j in enumerate(spec.joint_names):
        lo, hi = robot_joint(j).range
        v = values[:, k]
        ok = np.isfinite(v)
        below, above = int((v[ok] < lo).sum()), int((v[ok] > hi).sum())
        st = _stats(np.clip(v, lo, hi) if clip else v)
        raw = _stats(v)
        src = _stats(computed.angles[:, k])
        jrep[j] = {
            **st,
            "unclipped_min_deg": raw["min_deg"],
            "unclipped_max_deg": raw["max_deg"],
            "source_min_deg": src["min_deg"],
            "source_max_deg": src["max_deg"],
            "nan_count": int((~ok).sum()),
            "robot_range": [lo, hi],
            "outside_range": below + above,
            "below_range": below,
            "above_range": above,
            "clipped": bool(clip and below + above),
            "ill_conditioned_source_frames": computed.ill_conditioned[j],
        }
        if below + above:
            worst = max(lo - v[ok].min(), v[ok].max() - hi)
            warnings.append(f"{j}: {below + above} steps outside the robot's range "
                            f"[{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg (by up to "
                            f"{math.degrees(worst):.1f} deg); "
                            + ("clipped to the range" if clip else "kept as they are (--no-clip)"))
        share = computed.ill_conditioned[j] / max(1, n_frames)
        if share > 0.05:
            warnings.append(f"{j}: in {100 * share:.0f}% of frames the segment points nearly out of the "
                            f"{spec.joints[k].plane} plane, so its projected angle is poorly defined")
    return jrep, warnings


def _marker_gaps(table: MarkerTable, markers: list[str]) -> list[dict]:
    """Missing spans of the markers the spec needs (time spans in seconds)."""
    gaps = []
    missing = table.missing()
    t = table.time
    for m in markers:
        col = missing[:, table.index(m)]
        for a, b in finite_runs(col):
            gaps.append({"marker": m, "start_frame": int(table.first_frame + a), "n_frames": int(b - a),
                         "start_time": float(t[a]), "end_time": float(t[b - 1])})
    return gaps


def _nan_spans(times: np.ndarray, values: np.ndarray, joints: list[str]) -> list[dict]:
    spans = []
    bad = ~np.isfinite(values)
    for a, b in finite_runs(bad.any(axis=1)):
        spans.append({"start_time": float(times[a]), "end_time": float(times[b - 1]), "steps": int(b - a),
                      "joints": [j for k, j in enumerate(joints) if bad[a:b, k].any()]})
    return spans


def _stats(values: np.ndarray) -> dict:
    ok = values[np.isfinite(values)]
    if not len(ok):
        return {"min": None, "max": None, "min_deg": None, "max_deg": None}
    return {"min": float(ok.min()), "max": float(ok.max()),
            "min_deg": round(math.degrees(ok.min()), 3), "max_deg": round(math.degrees(ok.max()), 3)}


# ---------------------------------------------------------------------------------------
# Which recordings to convert
# ---------------------------------------------------------------------------------------
def pending_recordings(processed_dir: str | Path, out_dir: str | Path | None = None) -> tuple[list[Path], list[Path]]:
    """The markers files of a folder whose angles are missing or older than the markers.

    Parameters
    ----------
    processed_dir
        The folder of ``*.markers.parquet`` files.
    out_dir
        Where their angles are (default: ``processed_dir``).

    Returns
    -------
    tuple[list[Path], list[Path]]
        ``(to_convert, up_to_date)``; the report is the commit record, so its time is the
        one compared.

    Raises
    ------
    InputError
        ``processed_dir`` is not a folder.
    """
    processed_dir = Path(processed_dir)
    if not processed_dir.is_dir():
        raise InputError(processed_dir, "no such folder (run `dance ingest RAW` first)")
    todo, done = [], []
    for m in sorted(processed_dir.glob("*.markers.parquet")):
        report = Path(out_dir or processed_dir) / f"{recording_name(m)}.angles.json"
        csv = report.with_name(f"{recording_name(m)}.angles.csv")
        if report.exists() and csv.exists() and report.stat().st_mtime >= m.stat().st_mtime:
            done.append(m)
        else:
            todo.append(m)
    return todo, done


@dataclass
class Conversion:
    """What ``convert`` did: the recordings it converted and those it found up to date."""

    results: list[AnglesResult]
    up_to_date: list[Path]
    processed_dir: str | Path | None = None  # the folder looked through; None when one TARGET was given

    def summary_lines(self) -> list[str]:
        """What was done, as lines to print (``dance angles``)."""
        if self.processed_dir is None:
            return [line for r in self.results for line in r.summary_lines()]
        done = ", ".join(recording_name(m) for m in self.up_to_date)
        if not self.results:
            return [f"all {len(self.up_to_date)} recording(s) in {self.processed_dir} are up to date ({done}); "
                    "nothing to do"]
        lines = [f"converting {len(self.results)} recording(s) in {self.processed_dir}: "
                 + ", ".join(recording_name(r.markers_path) for r in self.results) + (f" (up to date: {done})" if done else "")]
        return lines + [line for r in self.results for line in r.summary_lines()]


def convert(
    target: str | None = None,
    *,
    processed_dir: str | Path = "data/processed",
    out_dir: str | Path | None = None,
    spec: str | Path | None = None,
    rate: float = 20.0,
    lowpass: float | None = None,
    decimate: str = "poly",
    rrd: bool = True,
    clip: bool = True,
    segments: str | Path | None = None,
) -> Conversion:
    """What ``dance angles`` does: convert one recording, or every one that needs it.

    Parameters
    ----------
    target
        A recording NAME or a markers file (``resolve_markers_arg``); None: every recording
        in ``processed_dir`` whose angles are missing or older than its markers.
    processed_dir
        The folder of the processed recordings.
    out_dir, spec, rate, lowpass, decimate, rrd, clip
        As for ``angles_stage``.
    segments
        A movement segments CSV for the one ``target`` (as for ``angles_stage``).

    Returns
    -------
    Conversion
        The results; ``summary_lines()`` is what the command prints.

    Raises
    ------
    InputError
        No such recording or folder, no recordings in it, ``segments`` without a ``target``,
        or any error of ``angles_stage`` (the recordings converted before it keep their outputs).
    """
    opts = dict(out_dir=out_dir, spec=spec, rate=rate, lowpass=lowpass, decimate=decimate, rrd=rrd, clip=clip)
    if target is not None:
        return Conversion([angles_stage(resolve_markers_arg(target, processed_dir), **opts, segments=segments)], [])
    if segments is not None:
        raise InputError("--segments", "needs a TARGET: a segments file holds one recording's movements")
    todo, done = pending_recordings(processed_dir, out_dir)
    if not todo and not done:
        raise InputError(processed_dir, "no processed recordings (*.markers.parquet) to convert; "
                         "run `dance ingest RAW` first")
    return Conversion([angles_stage(m, **opts) for m in todo], done, processed_dir)
