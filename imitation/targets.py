"""Target sequences: the scripted Ks and cheerleader motions, and captured joint angles.

A ``Targets`` is what an epoch imitates: θ'_t for t = 0 … T−1 (``angles``, radians, the
target for step t + 1), the robot's pose at t = 0 (``initial``) and the context of every
step (an index into ``labels``; the networks get it one-hot).

Scripted targets (thesis §6.1–6.2: "the joint velocities of breve was set from MatLab
and the resulting joint angles were collected"). The simulated robot is driven with
scripted joint velocities and its angles after every control step are the targets, so
they are reachable by construction. Each movement gives every joint it moves a smooth
velocity profile v(s) = A·sin(2π·c·(s + ½)/n) over its n steps (c cycles: up and back
once for c = 1, so the joint returns where it started); joints not listed get 0. Because
a velocity servo under gravity sags when commanded 0 (``sim.robot``), the script adds a
holding correction k·(θ_ref − θ) with k = 10 1/s towards the integral θ_ref of the script,
as a demonstrator holds its posture. All start from the arms slightly down (shoulder X
−0.4 rad, about 23° below horizontal), everything else 0.

* ``ks`` (4 DOF, 2 × 60 steps, contexts "left K", "right K"): the left arm (l_shoulder_x,
  A = 1.0 rad/s → up to ≈ +0.55 rad) and left leg (l_hip_y, A = 0.5 rad/s → ≈ 0.48 rad
  sideways) rise together and come back — a "K" with the body as its stem — then the
  same on the right side.
* ``cheerleader`` (7 DOF, 53 + 53 + 54 steps, contexts "arms up", "punch and kick",
  "jump and wave"): (1) both arms raised in the frontal plane (shoulder X, A = 1.2);
  (2) both arms swung forward (shoulder Y, A = 1.0) while the right leg kicks forward
  (r_hip_x, A = 0.8); (3) the left arm waves twice (l_shoulder_x, A = 1.5, c = 2) while
  the right leg goes sideways (r_hip_y, A = 0.6) and the left leg forward (l_hip_x, 0.6).

Captured targets (``source = "angles"``): the capture pipeline's CSV (columns ``time``,
``step``, one column per robot joint in radians, ``context``); rows with an empty context
are the lead-in and are dropped; the robot starts at the first remaining pose.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dance.core.errors import InputError
from mocap.angles import read_angles
from sim.joints import joint
from sim.robot import Robot

__all__ = ["SCRIPTS", "Movement", "Targets", "load_targets", "read_angles_csv", "scripted_targets"]

HOLD_GAIN = 10.0  # 1/s, the scripted demonstrator's posture-holding correction
ARMS_SLIGHTLY_DOWN = {"r_shoulder_x": -0.4, "l_shoulder_x": -0.4}


@dataclass(frozen=True)
class Targets:
    """A target sequence of T steps over ``joints``."""

    name: str
    joints: tuple[str, ...]
    angles: np.ndarray  # (T, J) radians, θ'_t = the target for step t + 1
    initial: np.ndarray  # (J,) radians, the pose at t = 0
    context: np.ndarray  # (T,) int64 index into labels
    labels: tuple[str, ...]
    #: what the responsibility predictors are given: "movements" (one-hot y_t) or "constant"
    signal: str = "movements"

    @property
    def steps(self) -> int:
        return int(self.angles.shape[0])

    def one_hot(self) -> np.ndarray:
        """(T, C) float64 one-hot movement vectors (the true context of every step)."""
        out = np.zeros((self.steps, len(self.labels)))
        out[np.arange(self.steps), self.context] = 1.0
        return out

    def context_signal(self) -> np.ndarray:
        """(T, C) the context input y_t of the responsibility predictors.

        "movements": the one-hot movement (thesis §5.2.3). "constant": the same vector
        (1/C, …, 1/C) at every step — the control that carries no information about the
        movement, while the metrics still score against the true movements.
        """
        if self.signal == "constant":
            return np.full((self.steps, len(self.labels)), 1.0 / len(self.labels))
        return self.one_hot()


@dataclass(frozen=True)
class Movement:
    """One scripted movement: ``steps`` control steps; joint → (A rad/s, cycles)."""

    label: str
    steps: int
    profile: Mapping[str, tuple[float, float]]


SCRIPTS: dict[str, tuple[tuple[str, ...], tuple[Movement, ...]]] = {
    "ks": (
        ("r_shoulder_x", "l_shoulder_x", "r_hip_y", "l_hip_y"),
        (
            Movement("left K", 60, {"l_shoulder_x": (1.0, 1), "l_hip_y": (0.5, 1)}),
            Movement("right K", 60, {"r_shoulder_x": (1.0, 1), "r_hip_y": (0.5, 1)}),
        ),
    ),
    "cheerleader": (
        ("r_shoulder_x", "r_shoulder_y", "l_shoulder_x", "l_shoulder_y", "r_hip_x", "r_hip_y", "l_hip_x"),
        (
            Movement("arms up", 53, {"r_shoulder_x": (1.2, 1), "l_shoulder_x": (1.2, 1)}),
            Movement("punch and kick", 53, {"r_shoulder_y": (1.0, 1), "l_shoulder_y": (1.0, 1), "r_hip_x": (0.8, 1)}),
            Movement("jump and wave", 54, {"l_shoulder_x": (1.5, 2), "r_hip_y": (0.6, 1), "l_hip_x": (0.6, 1)}),
        ),
    ),
}


def scripted_velocities(joints: Sequence[str], movements: Sequence[Movement]) -> tuple[np.ndarray, np.ndarray]:
    """The scripted joint velocities of a sequence of movements.

    Parameters
    ----------
    joints
        The joints, in the order of the columns.
    movements
        The movements in order.

    Returns
    -------
    tuple[numpy.ndarray, numpy.ndarray]
        (T, J) velocities (rad/s) and the (T,) movement index of each step.
    """
    blocks, context = [], []
    for index, move in enumerate(movements):
        s = np.arange(move.steps) + 0.5
        v = np.zeros((move.steps, len(joints)))
        for name, (amplitude, cycles) in move.profile.items():
            v[:, joints.index(name)] = amplitude * np.sin(2 * np.pi * cycles * s / move.steps)
        blocks.append(v)
        context.append(np.full(move.steps, index, dtype=np.int64))
    return np.concatenate(blocks), np.concatenate(context)


def scripted_targets(name: str, robot, movement_steps: Sequence[int] = ()) -> Targets:
    """The targets of a script: its angles on the robot driven by its velocities.

    Parameters
    ----------
    name
        A script of ``SCRIPTS``.
    robot
        A ``sim.robot.Robot`` over exactly the script's joints, in its order.
    movement_steps
        One step count per movement: each movement's velocity profile stretched or
        shortened to that many steps, keeping its amplitude (e.g. Ks with 60 and 120
        steps for the unequal-length control); empty keeps the script's lengths.

    Returns
    -------
    Targets
        The robot's angles after every control step, one context per movement.

    Raises
    ------
    InputError
        When ``movement_steps`` or the robot's joints do not fit the script.
    """
    joints, movements = SCRIPTS[name]
    if movement_steps:
        if len(movement_steps) != len(movements):
            raise InputError(None, f"targets.movement_steps needs {len(movements)} numbers for the {name} script "
                                   f"({', '.join(m.label for m in movements)}), got {len(movement_steps)}")
        movements = tuple(Movement(m.label, int(k), m.profile) for m, k in zip(movements, movement_steps))
    if tuple(robot.joints) != joints:
        raise InputError(None, f"the {name} script moves {', '.join(joints)}; robot.active must list exactly these, "
                               f"in this order (got {', '.join(robot.joints)})")
    velocities, context = scripted_velocities(joints, movements)
    initial = np.array([ARMS_SLIGHTLY_DOWN.get(j, 0.0) for j in joints])
    dt = robot.control_dt
    theta = robot.reset(initial)
    reference = theta.copy()
    angles = np.empty_like(velocities)
    for t, v in enumerate(velocities):
        command = v + HOLD_GAIN * (reference - theta)
        reference = reference + v * dt
        theta = robot.step(command)
        angles[t] = theta
    return Targets(name, joints, angles, initial, context, tuple(m.label for m in movements))


def read_angles_csv(path: str | Path, joints: Sequence[str]) -> Targets:
    """Targets from a joint-angle CSV of ``dance angles``.

    Rows with an empty context (the lead-in) are dropped; the angles are clipped to the
    joints' ranges and the robot starts at the first remaining pose.

    Parameters
    ----------
    path
        The CSV (``time, step, <joint columns>, context``).
    joints
        The joints to imitate (the config's ``robot.active``).

    Returns
    -------
    Targets
        One context per movement label, in order of first appearance.

    Raises
    ------
    InputError
        When the file is missing or unreadable, lacks a joint, has no context, or holds
        a value that is not finite or far outside a joint's range (not radians).
    """
    path = Path(path)
    table = read_angles(path)  # InputError for a missing or unreadable file
    missing = [c for c in joints if c not in table.columns]
    if missing:
        raise InputError(path, f"missing joint column(s) {', '.join(missing)}; the file has {', '.join(map(str, table.columns))}", line=1)
    context = table["context"].astype(str).str.strip()
    keep = (context != "").to_numpy()
    if not keep.any():
        raise InputError(path, "no row has a context (a movement label); nothing to imitate — label the movements with "
                         "`dance angles NAME --segments FILE.csv` (start s, end s, name) or events in the capture")
    angles = table.loc[keep, list(joints)].to_numpy(dtype=np.float64)
    rows = np.flatnonzero(keep)
    bad = ~np.isfinite(angles)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(path, f"{joints[c]} is missing or not finite", line=int(rows[r]) + 2)
    for c, name in enumerate(joints):
        lo, hi = joint(name).range
        out = (angles[:, c] < lo - 0.5) | (angles[:, c] > hi + 0.5)
        if out.any():
            r = int(np.argmax(out))
            raise InputError(path, f"{name} = {angles[r, c]:g} rad is far outside the joint's range [{lo:g}, {hi:g}] "
                                   "(angles must be in radians)", line=int(rows[r]) + 2)
    labels: list[str] = []
    for label in context[keep]:
        if label not in labels:
            labels.append(label)
    index = np.array([labels.index(c) for c in context[keep]], dtype=np.int64)
    lower = np.array([joint(n).range[0] for n in joints])
    upper = np.array([joint(n).range[1] for n in joints])
    clipped = np.clip(angles, lower, upper)  # the robot cannot go beyond its limits anyway
    return Targets(path.name.split(".")[0], tuple(joints), clipped, clipped[0].copy(), index, tuple(labels))


def _missing_angles(path: Path, raw: str, segments: str = "") -> InputError:
    """The error for a missing angles CSV: the two commands that make it (training runs no other stage)."""
    name = path.name.split(".")[0]
    raw_text = raw or "RAW"
    ingest = f"dance ingest {raw_text}"
    if Path(raw_text).name.split(".")[0] != name:
        ingest += f" --name {name}"
    if path.parent == Path("data/processed"):
        angles = f"dance angles {name}"
    else:
        ingest += f" --out {path.parent}"
        angles = f"dance angles {path.parent / (name + '.markers.parquet')}"
    if segments:
        angles += f" --segments {segments}"
    return InputError(path, f"joint-angle file not found; make it with `{ingest}` then `{angles}`")


def _beside_config(path: Path, source: str) -> Path | None:
    """The file a relative ``path`` names beside the config file it came from, where that differs
    from the working directory and has it (a user who ran `dance train` from another folder)."""
    config_file = Path(source.removesuffix(" with --set"))
    if path.is_absolute() or not config_file.is_file():
        return None
    candidate = (config_file.parent / path).resolve()
    same_folder = candidate.parent == (Path.cwd() / path).resolve().parent
    return candidate if candidate.exists() and not same_folder else None


def load_targets(config, robot: Robot | None = None) -> Targets:
    """The targets of a config: a script run on the robot, or a captured angles CSV.

    Parameters
    ----------
    config
        An ``imitation.config.ExperimentConfig``.
    robot
        The robot of the config's joints, for the scripted sources (made when None).

    Returns
    -------
    Targets
        With the config's context signal (``targets.context``).

    Raises
    ------
    InputError
        When the script does not fit the robot, or the angles CSV is missing (naming the
        `dance ingest` and `dance angles` commands that make it) or unreadable.
    """
    t = config.targets
    if t.source in SCRIPTS:
        if robot is None:
            robot = Robot(config.robot.active, config.robot.fixed)
        targets = scripted_targets(t.source, robot, t.movement_steps)
    else:
        path = Path(t.path)
        if not path.exists():
            beside = _beside_config(path, config.source)
            if beside is not None:
                raise InputError(path, f"no such file in the working directory ({Path.cwd()}), which relative paths "
                                 f"are read from; the config's folder has it: run from {beside.parent}, or set "
                                 f"targets.path = \"{beside}\"")
            raise _missing_angles(path, t.raw, t.segments)
        targets = read_angles_csv(path, config.robot.active)
    return replace(targets, signal=t.context)
