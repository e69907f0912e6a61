"""Motor babbling: the inverse models learn the robot's own inverse before they imitate.

Before the first epoch of imitation (``[architecture] babble_epochs`` > 0) the robot makes
random goal-directed movements on the real MuJoCo plant — goal babbling (Rolf, Steil &
Gienger 2010; the developmental pathway from motor babbling to imitation of Demiris &
Dearden 2005): a goal posture drawn uniformly in the demonstration's range of each joint
(widened by a quarter of it and 0.05 rad, inside the joint's limits), held for 2–15 control
steps, approached at a random fraction g ~ U(0.1, 1) of the speed that reaches it in one
step, plus white noise of 0.1·M, the command clipped to ±M:

    u_t = clip(g (θ_goal − θ_t)/Δt + ε_t, −M, M),    θ_t+1 = robot(θ_t, u_t).

Each sequence starts at the demonstration's first posture and lasts as many steps as it.
Every module's inverse model then learns, with the thesis' online rule (its own rate η_inv,
one step of backpropagation, its Elman memory carried along the sequence when it keeps one),
to give the command that produced each step from what it will see when imitating: [x_t, v_t]
with v_t = ((θ_t+1 − θ_t)/Δt / M + 1)/2 the change the step made (``inverse_input =
"change"``), or [x_t, x_t+1] (``"target"``, where a difference of two absolute postures is
far slower to learn: 50 passes hardly lower its error); target output (u_t / M + 1)/2. So each starts
imitation as an inverse of the whole plant around the dance's postures — it answers an offset
from its movement with a command that removes it — instead of learning only the commands
along its own movement, which leaves the joints that movement hardly moves without any
(docs/results.md, "Motor babbling"). The forward models and the predictors are untouched,
and so is everything that specialises the modules; every module babbles the same movements
from its own initial weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .architecture import INV, NETWORK_KINDS, Imitator
from .networks import add_directs, direct_backward, elman_backward, elman_forward

__all__ = ["GOAL_STEPS", "BabbleReport", "babble", "babble_movements"]

#: a goal is held for this many control steps (inclusive range)
GOAL_STEPS = (2, 15)
#: the babbling command's white noise, as a fraction of M
NOISE_FRACTION = 0.1
#: the babbling range: the demonstration's, widened by this fraction of it on each side (plus PAD_RAD)
WIDEN, PAD_RAD = 0.25, 0.05


@dataclass(frozen=True)
class BabbleReport:
    """What babbling did: its size and each module's inverse error before and after (output units, RMS)."""

    sequences: int
    steps: int
    epochs: int
    error_before: tuple[float, ...]
    error_after: tuple[float, ...]


def babble_movements(robot, initial: np.ndarray, lower: np.ndarray, upper: np.ndarray, steps: int,
                     sequences: int, speed: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random goal-directed movements of the real robot (module docstring).

    Parameters
    ----------
    robot
        The ``sim.robot.Robot`` (reset and stepped; left at the last sequence's end).
    initial
        (J,) where every sequence starts (rad).
    lower, upper
        (J,) the goals' range (rad).
    steps, sequences
        Control steps per sequence, and how many.
    speed
        M (rad/s): the commands are clipped to ±M.
    rng
        The generator of the goals, gains and noise.

    Returns
    -------
    tuple of numpy.ndarray
        (S, T + 1, J) angles θ_0 … θ_T and (S, T, J) commands u_0 … u_T−1.
    """
    nj = len(initial)
    theta = np.empty((sequences, steps + 1, nj))
    command = np.empty((sequences, steps, nj))
    dt = robot.control_dt
    for s in range(sequences):
        th = robot.reset(initial).copy()
        theta[s, 0] = th
        left, goal, gain = 0, th, 0.0
        for t in range(steps):
            if left == 0:
                goal = rng.uniform(lower, upper)
                gain = rng.uniform(0.1, 1.0)
                left = int(rng.integers(GOAL_STEPS[0], GOAL_STEPS[1] + 1))
            left -= 1
            u = np.clip(gain * (goal - th) / dt + rng.normal(0.0, NOISE_FRACTION * speed, nj), -speed, speed)
            th = robot.step(u).copy()
            command[s, t] = u
            theta[s, t + 1] = th
    return theta, command


@numba.njit(cache=True)
def _learn(w, off, n_in, n_hid, n_out, inputs, targets, rate, epochs, memory, skip, module, shared):
    """Online steps of (5.6), one step back, for one Elman network on sequences (``networks``'
    forward and backward passes), with module ``module``'s direct weights (``add_directs``); the RMS
    output error before the first pass and after the last."""
    steps = inputs.shape[1]
    hs = np.zeros((steps + 1, n_hid))  # hs[0] the cleared memory, hs[t + 1] step t's activation
    pair = np.zeros((2, n_hid))  # a network without memory: step t alone, its context 0
    g = np.zeros(w.shape[0])
    y = np.zeros(n_out)
    err = np.zeros(n_out)
    d_h = np.zeros(n_hid)
    d_prev = np.zeros(n_hid)
    errors = np.zeros(epochs + 1)
    for e in range(epochs + 1):
        total = 0.0
        for s in range(inputs.shape[0]):
            for t in range(steps):
                elman_forward(w, off, n_in, n_hid, n_out, inputs[s, t], hs[t] if memory else hs[0], hs[t + 1], y)
                # the inverse models' direct weights (architecture ``inverse_skip``), own and shared
                add_directs(w, skip, module, shared, inputs[s, t], n_out, y, n_out)
                for o in range(n_out):
                    err[o] = targets[s, t, o] - y[o]
                    total += err[o] * err[o]
                if e == epochs:
                    continue
                if memory:
                    elman_backward(w, g, off, n_in, n_hid, n_out, inputs[s], hs, t, 1, y, err, rate, d_h, d_prev)
                else:
                    pair[1] = hs[t + 1]
                    elman_backward(w, g, off, n_in, n_hid, n_out, inputs[s, t:t + 1], pair, 0, 1, y, err, rate,
                                   d_h, d_prev)
                for i in range(off, off + n_hid * (n_in + n_hid + 1) + n_out * (n_hid + 1)):
                    w[i] += g[i]
                    g[i] = 0.0
                if skip >= 0:
                    direct_backward(w, skip + module * n_out, inputs[s, t], n_out, y, err, rate, n_out)
                if shared >= 0:
                    direct_backward(w, shared, inputs[s, t], n_out, y, err, rate, n_out)
        errors[e] = math.sqrt(total / max(inputs.shape[0] * steps * n_out, 1))
    return errors[0], errors[epochs]


def babble(imitator: Imitator, epochs: int, sequences: int, seed: int) -> BabbleReport:
    """Every module's inverse model learns from the robot's babbling (module docstring), in place.

    Parameters
    ----------
    imitator
        The architecture bound to its robot and targets; its inverse models' weights change.
    epochs
        Passes over the babbling sequences (0: nothing changes).
    sequences
        How many babbling sequences, each as long as the demonstration.
    seed
        Seed of the babbling (the run's seed).

    Returns
    -------
    BabbleReport
        Each module's RMS inverse error on the babbling data before and after.

    Raises
    ------
    ValueError
        For negative ``epochs`` or fewer than one sequence.

    Examples
    --------
    >>> from imitation.trainer import new_imitator
    >>> from imitation.config import load_config
    >>> r = babble(new_imitator(load_config("ks")), epochs=2, sequences=2, seed=0)
    >>> r.error_after[0] < r.error_before[0]
    True
    """
    if epochs < 0 or sequences < 1:
        raise ValueError(f"babbling needs epochs >= 0 and sequences >= 1, got {epochs} and {sequences}")
    spec, robot, targets = imitator.spec, imitator.robot, imitator.targets
    steps = targets.steps
    if epochs == 0:
        return BabbleReport(sequences, steps, 0, (), ())
    rng = np.random.default_rng([seed, 0xBABB1E])
    lo, hi = targets.angles.min(axis=0), targets.angles.max(axis=0)
    pad = WIDEN * (hi - lo) + PAD_RAD
    lower, upper = np.maximum(lo - pad, robot.lower), np.minimum(hi + pad, robot.upper)
    speed = spec.output_gain
    theta, command = babble_movements(robot, np.asarray(targets.initial, dtype=np.float64), lower, upper, steps,
                                      sequences, speed, rng)
    x = robot.scale(theta.reshape(-1, spec.n_joints)).reshape(theta.shape)
    if spec.inverse_input == "target":
        seen = x[:, 1:]
    else:
        seen = ((theta[:, 1:] - theta[:, :-1]) / robot.control_dt / speed + 1.0) / 2.0
    inputs = np.ascontiguousarray(np.concatenate([x[:, :-1], seen], axis=2))
    wanted = np.ascontiguousarray((command / (speed * spec.output_headroom) + 1.0) / 2.0)
    memory = NETWORK_KINDS[INV] in spec.memory
    nets = spec.net_table()
    before, after = [], []
    for i in range(spec.n_modules):
        off, n_in, n_hid, n_out = (int(v) for v in nets[3 * i + INV])
        b, a = _learn(imitator.weights, off, n_in, n_hid, n_out, inputs, wanted, spec.rate_inverse, epochs, memory,
                      spec.skip_offset, i, spec.shared_skip_offset)
        before.append(float(b))
        after.append(float(a))
    robot.reset(targets.initial)
    return BabbleReport(sequences, steps, epochs, tuple(before), tuple(after))
