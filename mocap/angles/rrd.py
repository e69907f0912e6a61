"""The Rerun recording of the angles stage: the angle series and the stick figure with its
body frames and projection planes, with a default blueprint.

Entities: ``body/markers``, ``body/skeleton``, ``body/frames/<frame>`` (axes: red forward,
green left, blue up), ``body/planes/<n>`` (translucent quads), ``angles/<joint>/source``
and ``angles/<joint>/target`` (degrees), ``angles/<joint>/events/<k>`` (a named line per
event), ``events`` (text log), ``event`` (the event's name from it on, for a
StateTimelineView), ``readme``.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from dance.core.rrd import close_rrd, log_marks, log_states, open_rrd, segment_strips

from ..markers import Event, MarkerTable, skeleton_edges
from .compute import Geometry, body_frames, frame_direction
from .spec import AXIS_WORDS, DIRECTIONS, AngleSpec, FrameSpec

__all__ = ["APPLICATION_ID", "RRD_3D_MAX_FRAMES", "RRD_3D_MAX_HZ", "RRD_SOURCE_MAX_SAMPLES", "angles_blueprint", "log_angles_rrd",
           "view_step"]

#: The application id of the angles recording (each kind of recording has its own layout).
APPLICATION_ID = "dance_angles"

RRD_3D_MAX_HZ = 50.0  # the 3D view is drawn at most this often
RRD_3D_MAX_FRAMES = 36_000  # and with at most this many frames in all
#: The source-rate series are drawn at a stride beyond this many samples (a 1-hour 200 Hz
#: recording: every 8th); the target-rate series always keep every step.
RRD_SOURCE_MAX_SAMPLES = 100_000

_JOINT_COLOURS = [(230, 80, 60), (60, 140, 230), (80, 190, 90), (230, 170, 40), (170, 90, 210), (40, 190, 190)]


def view_step(frequency: float, n_frames: int) -> int:
    """The stride of the frames drawn in 3D (at most ``RRD_3D_MAX_HZ``, ``RRD_3D_MAX_FRAMES``).

    Parameters
    ----------
    frequency
        The capture rate (Hz).
    n_frames
        The frames of the recording.

    Returns
    -------
    int
        Draw every this-many-th frame.
    """
    return max(1, int(math.ceil(frequency / RRD_3D_MAX_HZ)), int(math.ceil(n_frames / RRD_3D_MAX_FRAMES)))


def angles_blueprint(joints: list[str]) -> rrb.Blueprint:
    """The default layout: the 3D view and the notes on the left, one plot per joint on the right.

    Parameters
    ----------
    joints
        The joints, in plot order.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="markers, body frames and projection planes", origin="/body"),
                rrb.Horizontal(
                    rrb.TextDocumentView(name="how to read", origin="/readme"),
                    rrb.TextLogView(name="events", origin="/events"),
                ),
                row_shares=[5, 1],
            ),
            rrb.Vertical(
                rrb.StateTimelineView(name="events", origin="/event"),
                rrb.Grid(*[rrb.TimeSeriesView(name=f"{j} (deg): grey source, colour target, lines events",
                                              origin=f"/angles/{j}", plot_legend=rrb.PlotLegend(visible=False))
                           for j in joints], grid_columns=3 if len(joints) > 4 else 2),
                row_shares=[1, 5],
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def log_angles_rrd(path, name: str, view: MarkerTable, spec: AngleSpec, source: np.ndarray, source_t0: float,
                   source_hz: float, target: pd.DataFrame, target_hz: float) -> None:
    """Write the angles stage's Rerun recording (see the module docstring for its entities).

    Parameters
    ----------
    path
        The ``.rrd`` file to write (a temp path of an ``OutputSet``).
    name
        The recording's name (the recording id is ``angles-NAME``).
    view
        The markers to draw in 3D: all of them, at the drawing rate
        (``read_markers(..., step=view_step(...))``).
    spec
        The angle spec (frames, planes and the segments to draw without a known skeleton).
    source
        The angles at ``source_hz`` from ``source_t0``, ``(n, joints)`` radians; drawn at a
        stride beyond ``RRD_SOURCE_MAX_SAMPLES``.
    source_t0, source_hz
        The time of the first source sample (s) and the source rate (Hz).
    target
        The angles at ``target_hz`` (``time`` and a column per joint, before clipping);
        every step is drawn.
    target_hz
        The target rate (Hz).
    """
    rec = open_rrd(path, angles_blueprint(spec.joint_names), application_id=APPLICATION_ID, recording_id=f"angles-{name}")
    stride = max(1, int(math.ceil(len(source) / RRD_SOURCE_MAX_SAMPLES)))
    shown = f" (every {stride}th sample)" if stride > 1 else ""
    rec.log("/readme", rr.TextDocument(
        f"**{name}**, spec `{spec.name}`. Plots: grey = angle at the {source_hz:g} Hz source rate{shown}, "
        f"colour (line and dots) = the {target_hz:g} Hz target the robot gets (before clipping), degrees. "
        "3D: body frames (red forward, green left, blue up) and, per joint, the plane its angle is "
        "measured in (projected) or from (elevation), anchored at the segment's start.",
        media_type="text/markdown"), static=True)
    _log_series(rec, spec.joint_names, source, source_t0, source_hz, stride, target, target_hz)
    rec.log("/body", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_markers(rec, view, spec)
    _log_skeleton(rec, view, spec)
    _log_frames_and_planes(rec, view, spec)
    _log_events(rec, view.events, spec.joint_names, target)
    close_rrd(rec)


def _timeline(times) -> list:
    return [rr.TimeColumn("time", duration=np.asarray(times, dtype=np.float64))]


def _log_series(rec, joints: list[str], source: np.ndarray, source_t0: float, source_hz: float, stride: int,
                target: pd.DataFrame, target_hz: float) -> None:
    """Per joint, the source-rate angles (grey, every ``stride``-th) and the target (colour, dots)."""
    rates = {"source": source_hz, "target": target_hz}
    rows = np.arange(0, len(source), stride)
    series = {"source": (source_t0 + rows / source_hz, lambda k: source[rows, k]),
              "target": (target["time"].to_numpy(), lambda k: target[joints[k]].to_numpy())}
    for k, j in enumerate(joints):
        colour = _JOINT_COLOURS[k % len(_JOINT_COLOURS)]
        for kind, width, col in (("source", 1.0, (170, 170, 170)), ("target", 2.5, colour)):
            entity = f"/angles/{j}/{kind}"
            label = f"{j} @ {rates[kind]:g} Hz ({kind})"
            rec.log(entity, rr.SeriesLines(names=label, colors=[col], widths=width), static=True)
            if kind == "target":  # the samples the robot gets, as dots on the line
                rec.log(entity, rr.SeriesPoints(names=label, colors=[col], markers="circle", marker_sizes=2.0),
                        static=True)
            times, values = series[kind]
            rec.send_columns(entity, indexes=_timeline(times), columns=rr.Scalars.columns(scalars=np.degrees(values(k))))


def _log_markers(rec, table: MarkerTable, spec: AngleSpec) -> None:
    """Every marker of every frame of ``table``: the spec's bright, the others grey."""
    pos = table.positions.astype(np.float32)
    finite = np.isfinite(pos).all(axis=2)
    spec_markers = set(spec.markers)
    base = np.array([(235, 235, 235, 255) if n in spec_markers else (120, 120, 120, 255) for n in table.names],
                    dtype=np.uint8)
    if finite.all():  # one static set of labels and colours serves every frame
        rec.log("/body/markers", rr.Points3D.from_fields(radii=12.0, labels=table.names, colors=base,
                                                         show_labels=len(table.names) <= 20), static=True)
        rec.send_columns("/body/markers", indexes=_timeline(table.time),
                         columns=rr.Points3D.columns(positions=pos.reshape(-1, 3)).partition(
                             np.full(table.n_frames, table.n_markers)))
    else:  # missing samples are left out, so labels and colours go with each frame
        rec.log("/body/markers", rr.Points3D.from_fields(radii=12.0, show_labels=False), static=True)
        rec.send_columns("/body/markers", indexes=_timeline(table.time), columns=rr.Points3D.columns(
            positions=pos[finite], colors=np.broadcast_to(base, finite.shape + (4,))[finite],
            labels=np.broadcast_to(np.array(table.names, dtype=object), finite.shape)[finite],
        ).partition(finite.sum(axis=1)))


def _log_skeleton(rec, table: MarkerTable, spec: AngleSpec) -> None:
    """The marker set's skeleton, or (an unknown marker set) the spec's one-marker segments."""
    edges = list(skeleton_edges(table.names)[1])
    if not edges:
        for r in spec.joints:
            for s in r.segments:
                if len(s.start) == 1 and len(s.end) == 1:
                    e = (table.index(s.start[0]), table.index(s.end[0]))
                    if e not in edges:
                        edges.append(e)
    if not edges:
        return
    seg = table.positions[:, np.asarray(edges), :].astype(np.float32)
    ok = np.isfinite(seg).all(axis=(2, 3))
    rec.log("/body/skeleton", rr.LineStrips3D.from_fields(radii=4.0, colors=[(120, 190, 120, 255)]), static=True)
    rec.send_columns("/body/skeleton", indexes=_timeline(table.time),
                     columns=rr.LineStrips3D.columns(strips=segment_strips(seg[ok])).partition(ok.sum(axis=1)))


def _log_frames_and_planes(rec, table: MarkerTable, spec: AngleSpec) -> None:
    """The body frames (moving axes) and, per plane of the joints, a moving translucent quad."""
    geo = Geometry(table)
    frames = body_frames(table, spec, geo)
    size = _body_scale(geo, spec)
    for fname, R in frames.items():
        f = spec.frames[fname]
        origin = geo.point(f.origin) if f.origin else _frame_centre(geo, f, table)
        frame_entity = f"/body/frames/{rr.escape_entity_path_part(fname)}"  # a spec's name: one path part
        first = _log_moving(rec, frame_entity, origin, R, table.time)
        if first is None:
            continue
        rec.set_time("time", duration=first)  # from the first frame on (not at the lab origin before it)
        rec.log(f"{frame_entity}/axes", rr.Arrows3D(
            vectors=np.eye(3) * size * 0.6, colors=[(230, 60, 60), (60, 200, 60), (60, 120, 240)],
            labels=["forward", "left", "up"], radii=5.0))
    for n_plane, (fname, a, b, anchor, pj) in enumerate(_plane_keys(spec)):
        R = frames[fname]
        ax_a, ax_b = frame_direction(R, a), frame_direction(R, b)
        M = np.stack([ax_a, ax_b, np.cross(ax_a, ax_b)], axis=1)  # rows: local x, y, z in lab
        entity = f"/body/planes/{n_plane}_{'_'.join(pj)}"
        first = _log_moving(rec, entity, geo.point(anchor), M, table.time)
        if first is None:
            continue
        rec.set_time("time", duration=first)
        s = size * 0.5
        quad = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], dtype=np.float32)
        colour = _JOINT_COLOURS[spec.joint_names.index(pj[0]) % len(_JOINT_COLOURS)]
        rec.log(f"{entity}/quad", rr.Mesh3D(vertex_positions=quad, triangle_indices=[[0, 1, 2], [0, 2, 3]],
                                            albedo_factor=(*colour, 70)))
        rec.log(f"{entity}/outline", rr.LineStrips3D([np.vstack([quad, quad[:1]])], colors=[(*colour, 200)],
                                                     radii=1.5))
        rec.log(f"{entity}/zero", rr.Arrows3D(vectors=[[s, 0, 0]], colors=[(*colour, 255)], radii=3.0,
                                              labels=[", ".join(pj)]))


def _log_events(rec, events: list[Event], joints: list[str], target: pd.DataFrame) -> None:
    """The events as a text log, as named bands (``/event``) and as a line in every joint's plot."""
    events = sorted(events, key=lambda e: e.time)
    for ev in events:
        rec.set_time("time", duration=ev.time)
        rec.log("/events", rr.TextLog(f"{ev.name} (frame {ev.frame})", level="INFO"))
    rec.reset_time()
    if not events:
        return
    times = np.array([e.time for e in events], dtype=np.float64)
    log_states(rec, "/event", "time", times, [e.name for e in events])
    for j in joints:
        values = np.degrees(target[j].to_numpy())
        finite = values[np.isfinite(values)]
        if finite.size:
            log_marks(rec, f"/angles/{j}/events", "time", times, [f"event {e.name}" for e in events],
                      float(finite.min()), float(finite.max()))


def _plane_keys(spec: AngleSpec) -> list[tuple[str, str, str, tuple[str, ...], list[str]]]:
    """Unique (frame, zero-ish axis, positive axis, anchor point) planes to draw, with their joints."""
    planes: dict[tuple, list[str]] = {}
    for r in spec.joints:
        if r.measure == "3d":
            continue
        if r.measure == "projected":
            a, b = r.zero, r.positive
        else:  # elevation: the reference plane is spanned by the other two axes
            others = [w for w in AXIS_WORDS if DIRECTIONS[w][0] != DIRECTIONS[r.positive][0]]
            a, b = others
        key = (r.frame, a, b, r.segments[0].start)
        # same plane already drawn at this point (any orientation of the same two axes)?
        same = next((k for k in planes if k[0] == r.frame and k[3] == key[3]
                     and {DIRECTIONS[k[1]][0], DIRECTIONS[k[2]][0]} == {DIRECTIONS[a][0], DIRECTIONS[b][0]}), None)
        planes.setdefault(same or key, []).append(r.joint)
    return [(k[0], k[1], k[2], k[3], v) for k, v in planes.items()]


def _log_moving(rec, entity: str, origin: np.ndarray, R: np.ndarray, times: np.ndarray) -> float | None:
    """A per-frame transform: local axes = rows of ``R`` (lab), at ``origin``; NaN frames
    skipped. Returns the first time logged (None when there is none)."""
    ok = np.isfinite(origin).all(axis=1) & np.isfinite(R).all(axis=(1, 2))
    if not ok.any():
        return None
    mats = np.transpose(R[ok], (0, 2, 1))  # columns = local axes in the parent frame
    # as quaternions (xyzw, as Rerun's): Rerun converts a column of 3x3 matrices one by one
    from scipy.spatial.transform import Rotation  # lazy import: 0.4 s, and reading angles never needs it

    quats = Rotation.from_matrix(mats).as_quat()
    rec.send_columns(entity, indexes=_timeline(times[ok]),
                     columns=rr.Transform3D.columns(translation=origin[ok], quaternion=quats))
    return float(times[ok][0])


def _frame_centre(geo: Geometry, f: FrameSpec, table: MarkerTable) -> np.ndarray:
    markers = tuple(dict.fromkeys(f.markers))
    if markers:
        return geo.point(markers)
    return np.nanmean(table.positions, axis=1)


def _body_scale(geo: Geometry, spec: AngleSpec) -> float:
    """A drawing size (mm) from the recording: the median length of the spec's first segment."""
    try:
        v = geo.vector(spec.joints[0].segments[0])
        s = float(np.nanmedian(np.linalg.norm(v, axis=1)))
        return s if math.isfinite(s) and s > 0 else 300.0
    except Exception:
        return 300.0
