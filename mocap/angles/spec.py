"""Angle specs: the TOML language that maps markers to robot joints (README, "Angle specs").

Per robot joint a spec names one segment (marker A → marker B) or two, a body-fixed frame
built from markers (so the subject may face any way) or the lab frame, and how to measure
(``MEASURES``). ``load_spec`` reads and validates a file into an ``AngleSpec``;
``mocap/specs/*.toml`` are shipped (``shipped_specs``, ``find_spec``). A spec's
``[aliases]`` table names the other names a marker goes by in other marker sets (``LASI`` is
CMU's ``LFWT`` and Qualisys' ``L_IAS``); ``AngleSpec.bind`` puts a recording's own names into
the spec, so one spec serves every set with the same landmarks.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, NoReturn, get_args

import numpy as np

from dance.core.errors import InputError
from dance.core.tomlfile import find_line, parse_toml, read_text_file
from dance.core.typed_toml import FieldError, load, meta, type_name
from sim.joints import JOINT_NAMES

__all__ = [
    "AXIS_WORDS",
    "DIRECTIONS",
    "LAB",
    "MEASURES",
    "SPECS_DIR",
    "AngleSpec",
    "FrameAxis",
    "FrameSpec",
    "JointRule",
    "Segment",
    "find_spec",
    "load_spec",
    "resolve_spec",
    "shipped_specs",
]

#: Folder of the shipped specs.
SPECS_DIR = Path(__file__).resolve().parents[1] / "specs"

#: Direction words of a frame: (axis index in forward/left/up, sign). The robot's own
#: convention: x forward, y to the subject's left, z up.
DIRECTIONS: dict[str, tuple[int, int]] = {
    "forward": (0, 1),
    "backward": (0, -1),
    "left": (1, 1),
    "right": (1, -1),
    "up": (2, 1),
    "down": (2, -1),
}
#: The positive direction word of each axis (x, y, z).
AXIS_WORDS = ("forward", "left", "up")
#: How a joint's angle is measured (the package docstring says what each means).
Measure = Literal["projected", "elevation", "3d"]
MEASURES: tuple[str, ...] = get_args(Measure)
_PLANES = {frozenset((0, 2)): "sagittal", frozenset((1, 2)): "frontal", frozenset((0, 1)): "transverse"}
_LAB_AXIS = re.compile(r"^([+-]?)([XYZxyz])$")
LAB = "lab"  # the built-in frame: forward = +X, left = +Y, up = +Z of the capture


# ---------------------------------------------------------------------------------------
# The spec model
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """From point ``start`` to point ``end``; a point is one marker or the mean of several."""

    start: tuple[str, ...]
    end: tuple[str, ...]

    @property
    def markers(self) -> tuple[str, ...]:
        return self.start + self.end

    def to_toml_value(self) -> list:
        pt = lambda p: p[0] if len(p) == 1 else list(p)  # noqa: E731
        return [pt(self.start), pt(self.end)]


@dataclass(frozen=True)
class FrameAxis:
    """One defining axis of a frame: a direction word and either a segment or a lab axis."""

    direction: str  # a DIRECTIONS word
    segment: Segment | None = None
    lab: str | None = None  # "+X", "-Y", ...

    @property
    def markers(self) -> tuple[str, ...]:
        return self.segment.markers if self.segment else ()

    def lab_vector(self) -> np.ndarray:
        sign, letter = _LAB_AXIS.match(self.lab).groups()
        v = np.zeros(3)
        v["XYZ".index(letter.upper())] = -1.0 if sign == "-" else 1.0
        return v


@dataclass(frozen=True)
class FrameSpec:
    """A right-handed orthonormal frame (forward, left, up) following the body.

    ``axes[0]`` is kept exactly; ``axes[1]`` is made perpendicular to it; the third
    axis is their cross product.
    """

    name: str
    axes: tuple[FrameAxis, FrameAxis]
    origin: tuple[str, ...] = ()  # where it is drawn (mean of these markers)
    description: str = ""

    @property
    def markers(self) -> tuple[str, ...]:
        return self.axes[0].markers + self.axes[1].markers + self.origin


@dataclass(frozen=True)
class JointRule:
    """How one robot joint's angle is measured from markers."""

    joint: str
    segments: tuple[Segment, ...]  # one, or two (``projected`` difference / ``3d``)
    measure: str = "projected"
    frame: str | None = None
    zero: str | None = None
    positive: str | None = None
    sign: int = 1
    offset_deg: float = 0.0
    description: str = ""

    @property
    def markers(self) -> tuple[str, ...]:
        return tuple(m for s in self.segments for m in s.markers)

    @property
    def plane(self) -> str | None:
        """The anatomical plane the angle lives in (``projected``) or is measured from (``elevation``)."""
        if self.measure == "projected":
            return _PLANES[frozenset((DIRECTIONS[self.zero][0], DIRECTIONS[self.positive][0]))]
        if self.measure == "elevation":
            axis = DIRECTIONS[self.positive][0]
            return _PLANES[frozenset({0, 1, 2} - {axis})]
        return None


@dataclass(frozen=True)
class AngleSpec:
    """A validated angle spec: frames and one rule per robot joint (in the robot's joint order)."""

    name: str
    path: Path | None
    frames: dict[str, FrameSpec]
    joints: tuple[JointRule, ...]
    description: str = ""
    #: Per marker of the spec, the names it has in other marker sets (in order of preference).
    aliases: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: Set by ``bind``: per marker of the spec, the recording's name used for it.
    renamed: dict[str, str] = field(default_factory=dict)

    @property
    def joint_names(self) -> list[str]:
        return [r.joint for r in self.joints]

    @property
    def markers(self) -> list[str]:
        """Every marker the spec needs, in first-use order."""
        seen: dict[str, None] = {}
        for r in self.joints:
            for m in r.markers:
                seen.setdefault(m, None)
            if r.frame and r.frame in self.frames:
                for m in self.frames[r.frame].markers:
                    seen.setdefault(m, None)
        return list(seen)

    def used_frames(self) -> list[str]:
        out: list[str] = []
        for r in self.joints:
            if r.frame and r.frame not in out:
                out.append(r.frame)
        return out

    def check_markers(self, names, recording: str | Path | None = None) -> None:
        """``InputError`` naming the spec key whose marker the recording lacks."""
        have = set(names)
        for key, markers in self._marker_keys():
            missing = [m for m in markers if m not in have]
            if missing:
                where = f" {recording}" if recording else ""
                also = self.aliases.get(missing[0], ())
                nor = f" (nor its aliases {', '.join(also)})" if also else ""
                raise InputError(
                    self.path or self.name,
                    f"{key}: marker {missing[0]!r} is not in the recording{where}{nor} "
                    f"(it has: {_short_list(sorted(have))})",
                    line=_line_in(self.path, key),
                )

    def missing(self, names) -> list[str]:
        """The spec's markers that ``names`` has neither under their own name nor an alias.

        Parameters
        ----------
        names
            A recording's marker names.

        Returns
        -------
        list[str]
            In first-use order; empty when the spec fits.
        """
        have = set(names)
        return [m for m in self.markers
                if m not in have and not any(a in have for a in self.aliases.get(m, ()))]

    def bind(self, names, recording: str | Path | None = None) -> AngleSpec:
        """The spec in the recording's own marker names: each marker the recording lacks is
        replaced by its first alias the recording has (``renamed`` says which). Bind a spec
        as loaded: a bound spec keeps the names it was bound to.

        Parameters
        ----------
        names
            The recording's marker names.
        recording
            The recording, for errors.

        Returns
        -------
        AngleSpec
            ``self`` when no alias is needed.

        Raises
        ------
        InputError
            A marker the recording has under none of its names (as ``check_markers``).
        """
        have = set(names)
        use = {}
        for m in self.markers:
            if m not in have:
                alias = next((a for a in self.aliases.get(m, ()) if a in have), None)
                if alias is not None:
                    use[m] = alias
        spec = self._renamed(use) if use else self
        spec.check_markers(names, recording)
        return spec

    def _renamed(self, use: dict[str, str]) -> AngleSpec:
        def seg(s: Segment) -> Segment:
            return Segment(tuple(use.get(m, m) for m in s.start), tuple(use.get(m, m) for m in s.end))

        frames = {
            name: replace(f, axes=tuple(replace(a, segment=seg(a.segment)) if a.segment else a for a in f.axes),
                          origin=tuple(use.get(m, m) for m in f.origin))
            for name, f in self.frames.items()
        }
        joints = tuple(replace(r, segments=tuple(seg(s) for s in r.segments)) for r in self.joints)
        return replace(self, frames=frames, joints=joints, renamed={**self.renamed, **use})

    def _marker_keys(self):
        for f in self.frames.values():
            for ax in f.axes:
                if ax.segment:
                    yield f"frames.{f.name}.{ax.direction}", ax.markers
            if f.origin:
                yield f"frames.{f.name}.origin", f.origin
        for r in self.joints:
            yield f"joints.{r.joint}.{'segment' if len(r.segments) == 1 else 'segments'}", r.markers

    @property
    def file(self) -> str | None:
        """The spec's file as reports name it: a shipped spec by its name (``shipped:NAME.toml``,
        the same on every machine), a user's file as given."""
        if self.path is None:
            return None
        if self.path.resolve().parent == SPECS_DIR:
            return f"shipped:{self.path.name}"
        return str(self.path)

    def to_dict(self) -> dict:
        """The resolved spec (every default filled in), for the JSON report."""
        frames = {}
        for name in self.used_frames():
            f = self.frames[name]
            d: dict = {"exact": f.axes[0].direction}
            for ax in f.axes:
                d[ax.direction] = ax.lab if ax.lab else ax.segment.to_toml_value()
            if f.origin:
                d["origin"] = list(f.origin)
            frames[name] = d
        joints = {}
        for r in self.joints:
            d = {"measure": r.measure, "sign": r.sign, "offset_deg": r.offset_deg}
            if len(r.segments) == 1:
                d["segment"] = r.segments[0].to_toml_value()
            else:
                d["segments"] = [s.to_toml_value() for s in r.segments]
            for key in ("frame", "zero", "positive"):
                if getattr(r, key) is not None:
                    d[key] = getattr(r, key)
            if r.plane:
                d["plane"] = r.plane
            if r.description:
                d["description"] = r.description
            joints[r.joint] = d
        out = {"name": self.name, "file": self.file,
               "description": self.description, "frames": frames, "joints": joints}
        if self.renamed:
            out["aliases_used"] = dict(self.renamed)
        return out


# ---------------------------------------------------------------------------------------
# The file as written: tables read by dance.core.typed_toml, then checked as a whole
# ---------------------------------------------------------------------------------------
def _short_list(items, n: int = 12) -> str:
    items = list(items)
    text = ", ".join(items[:n])
    return text + (f", … ({len(items)} in all)" if len(items) > n else "")


def _point(value) -> tuple[str, ...]:
    """A point: one marker name, or a list of them (their mean)."""
    if isinstance(value, str):
        if not value.strip():
            raise FieldError("a marker name must not be empty")
        return (value,)
    if isinstance(value, list) and value and all(isinstance(v, str) and v.strip() for v in value):
        return tuple(value)
    raise FieldError(f"must be a marker name or a list of marker names (their mean), got {type_name(value)}")


def _item(i: int, parse, value):
    """``parse(value)`` of item ``i`` of an array (its errors point at the item)."""
    try:
        return parse(value)
    except FieldError as err:
        raise FieldError(err.problem, f"[{i}]{err.subkey}") from None


def _segment(value) -> Segment:
    """``[FROM, TO]``, two points."""
    if not (isinstance(value, list) and len(value) == 2):
        raise FieldError("must be [FROM, TO]: two points, each a marker name or a list of marker names")
    start, end = (_item(i, _point, v) for i, v in enumerate(value))
    if start == end:
        raise FieldError("starts and ends at the same point")
    return Segment(start, end)


def _two_segments(value) -> tuple[Segment, Segment]:
    if not (isinstance(value, list) and len(value) == 2):
        raise FieldError("must be a list of two segments [[FROM, TO], [FROM, TO]]")
    return _item(0, _segment, value[0]), _item(1, _segment, value[1])


def _frame_axis(value) -> Segment | str:
    """A frame's axis: a segment, or a lab axis (``+X`` … ``-Z``, kept as ``+X`` …)."""
    if not isinstance(value, str):
        return _segment(value)
    if not _LAB_AXIS.match(value):
        raise FieldError(f"a lab axis must be one of +X, -X, +Y, -Y, +Z, -Z, got {value!r}")
    return value.upper() if value[0] in "+-" else "+" + value.upper()


_AXIS = meta(parse=_frame_axis)
_DIRECTION = meta(choices=tuple(DIRECTIONS), one_of="unknown direction {value!r} (one of: {choices})")


@dataclass(frozen=True)
class _FrameTable:
    """A ``[frames.NAME]`` table as written: two of the six direction keys, each an axis."""

    forward: Segment | str | None = field(default=None, metadata=_AXIS)
    backward: Segment | str | None = field(default=None, metadata=_AXIS)
    left: Segment | str | None = field(default=None, metadata=_AXIS)
    right: Segment | str | None = field(default=None, metadata=_AXIS)
    up: Segment | str | None = field(default=None, metadata=_AXIS)
    down: Segment | str | None = field(default=None, metadata=_AXIS)
    exact: str | None = field(default=None, metadata=_DIRECTION)
    origin: tuple[str, ...] = field(default=(), metadata=meta(parse=_point))
    description: str = ""


@dataclass(frozen=True)
class _JointTable:
    """A ``[joints.NAME]`` table as written."""

    segment: Segment | None = field(default=None, metadata=meta(parse=_segment))
    segments: tuple[Segment, Segment] | None = field(default=None, metadata=meta(parse=_two_segments))
    frame: str | None = None
    zero: str | None = field(default=None, metadata=_DIRECTION)
    positive: str | None = field(default=None, metadata=_DIRECTION)
    measure: Measure = field(default="projected", metadata=meta(one_of="unknown measure {value!r} (one of: {choices})"))
    sign: Literal[1, -1] = field(default=1, metadata=meta(one_of="must be 1 or -1, got {value!r}"))
    offset_deg: float = field(default=0.0, metadata=meta(expected="a finite number"))
    description: str = ""


@dataclass(frozen=True)
class _SpecFile:
    """A spec file as written."""

    name: str | None = None
    description: str = ""
    frames: dict[str, _FrameTable] = field(default_factory=dict)
    joints: dict[str, _JointTable] | None = None
    aliases: dict[str, tuple[str, ...]] = field(default_factory=dict)


def _line_in(path: Path | None, key: str) -> int | None:
    """Best-effort line of a dotted ``key`` in a spec file (None when it cannot be read)."""
    try:
        return find_line(Path(path).read_text(encoding="utf-8"), key) if path is not None else None
    except (OSError, UnicodeDecodeError):
        return None


def load_spec(path: str | Path, markers=None, recording: str | Path | None = None) -> AngleSpec:
    """Read and validate a spec file.

    Parameters
    ----------
    path
        The spec file (TOML).
    markers
        The marker names of a recording: when given, the spec's markers (or their aliases)
        must be among them, and the spec is bound to them (``AngleSpec.bind``).
    recording
        The recording, for errors.

    Returns
    -------
    AngleSpec
        The joints in the robot's joint order.

    Raises
    ------
    InputError
        Any problem, naming the file, the key and (where it can be found) the line.
    """
    path = Path(path)
    text = read_text_file(path, "angle spec file")
    written = load(_SpecFile, parse_toml(text, path), source=path, text=text)

    def fail(key: str, problem: str) -> NoReturn:
        raise InputError(path, f"{key}: {problem}", line=find_line(text, key))

    frames = {LAB: FrameSpec(LAB, (FrameAxis("up", lab="+Z"), FrameAxis("forward", lab="+X")))}
    for name, table in written.frames.items():
        if name == LAB:
            fail(f"frames.{LAB}", f"'{LAB}' is the built-in lab frame (forward +X, left +Y, up +Z); choose another name")
        frames[name] = _frame(name, table, fail)
    if written.joints is None:
        fail("joints", "missing: a spec needs a [joints.NAME] table per robot joint")
    if not written.joints:
        fail("joints", "is empty: give a [joints.NAME] table per robot joint")
    rules = sorted((_joint(name, table, frames, fail) for name, table in written.joints.items()),
                   key=lambda r: JOINT_NAMES.index(r.joint))  # the robot's canonical order
    spec = AngleSpec(written.name if written.name is not None else path.name.removesuffix(".toml"), path, frames,
                     tuple(rules), written.description)
    spec = replace(spec, aliases=_aliases(written.aliases, spec.markers, fail))
    return spec.bind(markers, recording) if markers is not None else spec


def _aliases(table: dict[str, tuple[str, ...]], markers: list[str], fail) -> dict[str, tuple[str, ...]]:
    """The ``[aliases]`` table: per marker of the spec, other names, none of them a marker of
    the spec or an alias of another marker (so every recording name means one marker)."""
    owner: dict[str, str] = {}
    for marker, names in table.items():
        key = f"aliases.{marker}"
        if marker not in markers:
            fail(key, f"{marker!r} is not a marker of this spec (its markers: {_short_list(markers)})")
        for name in names:
            if not name.strip():
                fail(key, "an alias must not be empty")
            if name in markers:
                fail(key, f"alias {name!r} is itself a marker of this spec")
            if owner.setdefault(name, marker) != marker:
                fail(key, f"alias {name!r} is already an alias of {owner[name]!r}")
    return {m: tuple(dict.fromkeys(names)) for m, names in table.items()}


def _frame(name: str, table: _FrameTable, fail) -> FrameSpec:
    """A frame from its table: two axes on different directions, the exact one first."""
    key = f"frames.{name}"
    given = [w for w in DIRECTIONS if getattr(table, w) is not None]
    if len(given) != 2 or DIRECTIONS[given[0]][0] == DIRECTIONS[given[1]][0]:
        fail(key, "give exactly two axes on different directions, from forward|backward, "
             f"left|right, up|down (got: {', '.join(given) or 'none'})")
    axes = [FrameAxis(w, lab=v) if isinstance(v, str) else FrameAxis(w, segment=v)
            for w, v in ((w, getattr(table, w)) for w in given)]
    if table.exact is not None and table.exact not in given:
        fail(f"{key}.exact", f"must name one of this frame's axes ({' or '.join(given)})")
    exact = table.exact or next((w for w in given if w in ("up", "down")), given[0])
    if axes[1].direction == exact:
        axes.reverse()
    if all(a.lab for a in axes) and np.abs(axes[0].lab_vector() @ axes[1].lab_vector()) > 0:
        fail(key, "its two lab axes are parallel")
    return FrameSpec(name, (axes[0], axes[1]), table.origin, table.description)


def _joint(name: str, table: _JointTable, frames: dict[str, FrameSpec], fail) -> JointRule:
    """A joint's rule from its table: the keys its measure needs, and only those."""
    key = f"joints.{name}"
    if name not in JOINT_NAMES:
        fail(key, f"unknown robot joint {name!r} (joints are: {', '.join(JOINT_NAMES)})")
    if (table.segment is None) == (table.segments is None):
        fail(key, "give either segment = [FROM, TO] or segments = [[FROM, TO], [FROM, TO]]")
    segments = (table.segment,) if table.segment is not None else table.segments
    if table.measure == "3d":
        if len(segments) != 2:
            fail(f"{key}.measure", "'3d' is the angle between two segments: use segments = [[..], [..]]")
        for k in ("frame", "zero", "positive"):
            if getattr(table, k) is not None:
                fail(f"{key}.{k}", "not used with measure = '3d' (the unsigned angle between two segments)")
    else:
        _check_framed(key, table, len(segments), frames, fail)
    return JointRule(name, segments, table.measure, table.frame, table.zero, table.positive, table.sign,
                     table.offset_deg, table.description)


def _check_framed(key: str, table: _JointTable, n_segments: int, frames: dict[str, FrameSpec], fail) -> None:
    """A ``projected`` or ``elevation`` joint: a frame that exists, and its directions."""
    if table.frame is None:
        fail(key, f"missing key 'frame' (one of: {', '.join(frames)})")
    if table.frame not in frames:
        fail(f"{key}.frame", f"unknown frame {table.frame!r} (defined: {', '.join(frames)})")
    if table.positive is None:
        fail(key, "missing key 'positive' (the direction the angle grows towards)")
    if table.measure == "elevation":
        if n_segments != 1:
            fail(f"{key}.measure", "'elevation' measures one segment: use segment = [FROM, TO]")
        if table.zero is not None:
            fail(f"{key}.zero", "not used with measure = 'elevation' (the angle is 0 in the plane "
                 "perpendicular to 'positive')")
    else:
        if table.zero is None:
            fail(key, "missing key 'zero' (the direction where the angle is 0)")
        if DIRECTIONS[table.zero][0] == DIRECTIONS[table.positive][0]:
            fail(f"{key}.positive", f"must be perpendicular to zero = {table.zero!r}: they span the plane")


def shipped_specs() -> list[Path]:
    """The spec files shipped in ``mocap/specs``.

    Returns
    -------
    list[Path]
        Sorted by name.
    """
    return sorted(SPECS_DIR.glob("*.toml"))


def find_spec(marker_names, recording: str | Path | None = None) -> Path:
    """The shipped spec that fits the recording's markers best.

    A spec fits when the recording has each of its markers under its own name or an alias;
    of those that fit, the one with the most joints wins (then the fewest aliases, then the
    most markers, then the name), so a full-body set gets a full-body spec and an upper-body
    set the upper-body one, and a pelvis with both posterior spines and a sacral marker the
    spec that uses the two spines.

    Parameters
    ----------
    marker_names
        The recording's marker names.
    recording
        The recording, for errors.

    Returns
    -------
    Path
        The spec file.

    Raises
    ------
    InputError
        No shipped spec fits: the closest one (the one lacking fewest markers, then the one
        with most joints) and the markers it lacks, and also the one that finds most of the
        recording's markers where that is another (a full-body set lacking a pelvis and two
        wrist markers: the lower-body spec lacks the one, the full-body spec all three); for
        the labels of several subjects (``Name:label``), that one subject should be kept
        (``dance ingest --subject``).
    """
    names = list(marker_names)
    fits: list[tuple[int, int, int, str, Path]] = []
    near: list[tuple[int, int, str, list[str]]] = []  # each spec that does not fit: markers found, joints, name, missing
    for p in shipped_specs():
        spec = load_spec(p)
        missing = spec.missing(names)
        if not missing:
            fits.append((-len(spec.joints), len(spec.bind(names).renamed), -len(spec.markers), p.stem, p))
            continue
        near.append((len(spec.markers) - len(missing), len(spec.joints), p.stem, missing))
    if fits:
        return min(fits)[-1]
    subjects = sorted({n.split(":", 1)[0] for n in names if ":" in n})
    if len(subjects) > 1:  # a multi-subject file ingested whole: every label carries its subject's prefix
        raise InputError(
            recording,
            f"these markers belong to {len(subjects)} subjects ({_short_list(subjects, 8)}), each label with its "
            "subject's prefix, so no angle spec fits; ingest the file again with --subject NAME to keep one",
        )
    lacks = ""
    if near:
        fewest = min(near, key=lambda r: (len(r[3]), -r[1], r[2]))
        most = min(near, key=lambda r: (-r[0], len(r[3]), -r[1], r[2]))
        lacks = f"; closest: {fewest[2]} (lacks {_short_list(fewest[3], 8)})"
        if most is not fewest:
            lacks += f", or {most[2]} (lacks {_short_list(most[3], 8)})"
    raise InputError(
        recording,
        f"no shipped angle spec fits these markers{lacks}; write a spec for your marker set "
        "(docs/angle-specs.md) and pass --spec FILE.toml",
    )


def resolve_spec(spec: str | Path | AngleSpec | None, names, recording: str | Path | None = None) -> AngleSpec:
    """The spec a stage's ``spec`` argument means, checked against the recording's markers.

    Parameters
    ----------
    spec
        A spec file, a shipped spec's name (``proreflex14``), an ``AngleSpec``, or None: the
        shipped spec whose markers the recording has (``find_spec``).
    names
        The recording's marker names.
    recording
        The recording, for errors.

    Returns
    -------
    AngleSpec
        Bound to the recording's marker names (``AngleSpec.bind``).

    Raises
    ------
    InputError
        A bad spec file, no shipped spec that fits, or a marker the recording lacks.
    """
    if isinstance(spec, AngleSpec):
        return spec.bind(names, recording)
    if spec is None:
        path = find_spec(names, recording)
    else:
        path = Path(spec)
        if not path.exists() and (SPECS_DIR / f"{spec}.toml").exists() and "/" not in str(spec):
            path = SPECS_DIR / f"{spec}.toml"  # a shipped spec by name
    return load_spec(path, names, recording)

