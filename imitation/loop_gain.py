"""How far the inverse models close the loop: ∂u/∂v*, the command's answer to an offset.

v*_t,j = (θ'_t,j − θ_t,j)/Δt is the speed that would reach the target in one step. An ideal
inverse of a velocity servo answers a change of v* with the same change of command
(gain 1: an offset from the movement is removed in one step); gain 0 is an open-loop
inverse, whose commands follow the movement it learnt whatever the robot does, so any offset
stays (docs/results.md, "Motor babbling"). The gain of joint j at step t is that of the
responsible module (argmax λ_t), taken through its network at the inputs and memory it had
then: ∂u_j/∂v'_j · ∂v'_j/∂v*_j with the change input, ∂u_j/∂x'_j · ∂x'_j/∂θ'_j · Δt with the
target input (x' = (θ' − lower)/span).
"""

from __future__ import annotations

import numpy as np

from .architecture import INV, NETWORK_KINDS, EpochLog, Imitator
from .networks import add_directs, elman_forward

__all__ = ["loop_gains"]

#: the input step of the central difference (in the network's input units)
STEP = 1e-4


def loop_gains(imitator: Imitator, log: EpochLog) -> np.ndarray:
    """∂u_t,j/∂v*_t,j of the responsible module at every step of an epoch (module docstring).

    Parameters
    ----------
    imitator
        The architecture that ran the epoch (its weights, unchanged since).
    log
        The epoch (``Imitator.imitate`` or ``epoch(learn=False)``): its inputs, memories and λ.

    Returns
    -------
    numpy.ndarray
        (T, J) the gains (dimensionless: rad/s of command per rad/s of v*).
    """
    spec, nets, w = imitator.spec, imitator._nets, imitator.weights
    nj, steps = spec.n_joints, log.u.shape[0]
    change = spec.inverse_input == "change"
    # du/dy = 2M; dy/dinput from the network; dinput/dv*: 1/(2M) (change) or Δt/span (target)
    to_gain = np.full(nj, 1.0) if change else 2.0 * spec.output_gain * imitator.robot.control_dt / imitator._plant.span
    to_gain = to_gain * spec.output_headroom  # du/dy = 2HM; 0 where the command is clipped to ±M
    memory = NETWORK_KINDS[INV] in spec.memory
    gains = np.empty((steps, nj))
    for t in range(steps):
        k = 3 * int(np.argmax(log.lam[t])) + INV
        off, n_in, n_hid, n_out = (int(v) for v in nets[k])
        x = log.inputs[k, t, :n_in]
        h_prev = log.hidden[k, t, :n_hid] if memory else np.zeros(n_hid)
        h, up, down = np.empty(n_hid), np.empty(n_out), np.empty(n_out)
        for j in range(nj):
            xp, xm = x.copy(), x.copy()
            xp[nj + j] += STEP
            xm[nj + j] -= STEP
            elman_forward(w, off, n_in, n_hid, n_out, xp, h_prev, h, up)
            elman_forward(w, off, n_in, n_hid, n_out, xm, h_prev, h, down)
            # the module's direct weights v'_j → y_j (``inverse_skip``) and those every module shares
            add_directs(w, spec.skip_offset, k // 3, spec.shared_skip_offset, xp, nj, up, nj)
            add_directs(w, spec.skip_offset, k // 3, spec.shared_skip_offset, xm, nj, down, nj)
            clipped = spec.output_headroom > 1.0 and abs(log.u_mod[t, k // 3, j]) >= spec.output_gain
            gains[t, j] = 0.0 if clipped else (up[j] - down[j]) / (2 * STEP) * to_gain[j]
    return gains
