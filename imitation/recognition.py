"""Recognition from observation: which module is responsible for what the demonstrator does.

The architecture watches a demonstration — the target angles, in any order, with no
context label — and says at every step which of its modules it is seeing, from its own
models, the way HAMMER does (Demiris & Khadhouri 2006): every module's inverse model
proposes the command that would take the demonstrator's posture d_t to its next posture
d_{t+1}, the paired forward model predicts where that command leads, and a module is
confident where both fit, in size and in direction:

    y^i_t = INV_i([d_t, d_{t+1}]),   u^i_t = M(2y^i_t − 1)
    x̂^i_{t+1} = FWD_i([d_t, y^i_t])                        (the paired coupling's input)
    e_f^i = |Δ_t − Δ̂^i_t|² (1 − cos∠(Δ_t, Δ̂^i_t))^(2ρ_f),   Δ_t = d_{t+1} − d_t,  Δ̂^i_t = x̂^i_{t+1} − d_t
    e_u^i = |u^i_t − v_t|² (1 − cos∠(u^i_t, v_t))^(2ρ_u),     v_t = (θ_{t+1} − θ_t)/Δt

(d are postures scaled to [0, 1] like the states x, θ the same in radians, v the
demonstrator's velocity). Each network runs along the demonstration with its Elman
memory, as it runs in an epoch.

Why the memories start settled: in training every epoch starts with the memories cleared
(zeros), and only the first movement's module learns from the steps that follow, so any
other module's models, started from zeros, fit the first steps badly whatever it sees —
a demonstration that begins with another movement (the trained ones reordered) began with
the first trained movement's module for 2–3 steps and then a switch no movement made. So
before the first step every module watches the demonstrator hold its first posture d_0
(the inverse model given [d_0, d_0], its change input 0; the forward model the command it
proposes) until its memories stop changing (at most ``SETTLE_STEPS`` steps; the shipped
runs settle within 26–89): each module starts from its own memory of standing at d_0, which
depends on the posture, not on the trained order. A demonstration that begins with a hold
is watched the same with or without it.

Why the direction: a module's models predict the typical motion of its movement, and a
movement starts slower than that — in the first step of a movement the incoming module
predicts 7–70 times the demonstrator's displacement (the trained order of Ks, cheerleader,
YMCA) — so by the squared error alone the module that was in charge, predicting a small
motion the wrong way, beats the one predicting the right way too fast, for 1–4 steps. The factor
(1 − cos) ∈ [0, 2] is scale-free: it judges the direction whatever the speed. It counts
as much as the direction has been worth on this demonstration so far: ρ_t (ρ_f for the
forward models, ρ_u for the inverse ones) is the running mean over the steps s ≤ t of
the cosine of the module whose squared errors |Δ_s − Δ̂^i_s|² |u^i_s − v_s|² are the
smallest, clipped at 0 — 0.4–0.9 at the end of the shipped runs' demonstrations, under
0.1 for modules that learnt a fixed posture rather than the motion (300 epochs of Ks),
whose evidence then falls back to the size alone. A displacement or command of zero has no direction (factor 1; the step
does not enter ρ).

The evidence of step t is the geometric mean e^i_t = √(e_f^i e_u^i) (forward and
inverse errors are on different scales; the geometric mean makes the comparison between
modules independent of both), and the responsibilities are filtered online, as a
hidden-Markov model over which module is in charge:

    λ^i_t ∝ π^i_t (e^i_t + f_t + ε)^(−κ),   π^i_t = (1 − α) λ^i_{t−1} + α/n,   π_0 = 1/n

with switching probability α (``switch_prob``) and sharpness κ (``sharpness``): a power
law of the error rather than a Gaussian, so no σ has to match the errors' scale, which
differs between dances and joints by orders of magnitude. The step t uses only
d_0 … d_{t+1}: d_{t+1} is the demonstrator's posture at t + 1, the very target x'_t the
imitator is given at step t, so recognition is causal, as the imitator needs it online.

Why the floor f_t = c · median_{s ≤ t} min_i e^i_s (c = ``error_floor``): the power law is
scale-free, so two errors far below anything the best module usually makes — every
module's, where the demonstrator holds a posture and sways by a degree — decide as much as
two large ones, and their ratio there is noise (YMCA's letters are 1 s holds after 0.8 s
moves: one-step flickers to another module in the holds cost its boundary F1). Errors
below the floor count as the floor: such steps say little and the module in charge stays,
while a movement's start, where errors are large, decides as before. The floor follows
the demonstration (the running median of the best module's error so far), so it is
causal and needs no scale.

Why the switching follows the motion, α_t = α |Δ_t|² / (|Δ_t|² + (c_m · median_{s ≤ t} |Δ_s|)²)
(c_m = ``motion_scale``): a demonstrator changes movement by moving. Where it holds a posture
or slows into one, every module's models predict a near-standstill and their errors differ by
little or by what each predicts of rest (YMCA's and the cheerleader's modules flickered in
holds). The gate lets the module in charge keep such steps while a movement's start, which
moves, switches as before. It cannot mend a wrong module that won while the demonstrator still
moved (the tennis serve's follow-through, taken by the long preparation's module from its second
step). Its scale is the running median of the motion, so it is causal and needs no unit.

The direction's form and the defaults of α, κ, c and c_m were chosen by the mean of NMI and
boundary F1 over the shipped runs of Ks, the cheerleader and YMCA, trained and reordered
sequences (docs/results.md, "Recognition without the label"); they are not fitted to one
dance. κ was chosen again (4 → 2, the same grid and groups) when the shipped settings changed
to the inverse models' change input and the joins-sized motor noise; c (0.5, of 0–2) with the
inverse models' direct weights; c_m (1, of 0–5) with the ownership prior's onset, α, κ and c kept.

The architecture uses it when it acts without the label (``Imitator.recognised_priors``,
``Imitator.imitate("no_context")``): the recognised λ replaces the predictors' priors p in
(5.3).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numba
import numpy as np

from .networks import add_directs, elman_forward, largest_layer

__all__ = ["DEFAULT_SETTINGS", "SETTLE_STEPS", "RecognitionSettings", "demonstration_motion", "filter_log_evidence", "filter_responsibilities",
           "group_evidence", "module_evidence", "running_median", "switching_probabilities"]

#: added to the errors before the power law, so a perfect prediction stays finite
_EPS = 1e-12

#: the most steps of the first posture held that settle the memories (module docstring)
SETTLE_STEPS = 1000

#: settled: no hidden unit moves by more than this in one step of the hold
_SETTLED = 1e-12


@dataclass(frozen=True)
class RecognitionSettings:
    """The numbers of the online filter (module docstring).

    Parameters
    ----------
    switch_prob
        α: the probability per step that another module takes over (0 < α ≤ 1; 1: every
        step is judged on its own evidence).
    sharpness
        κ: the power of the error in the likelihood (e + f + ε)^(−κ), > 0.
    error_floor
        c: the floor f_t is c times the running median of the best module's error (≥ 0;
        0: no floor, every ratio of errors counts).
    motion_scale
        c_m: the switching probability falls where the demonstrator hardly moves,
        α_t = α |Δ_t|² / (|Δ_t|² + (c_m · median_{s ≤ t} |Δ_s|)²) (≥ 0; 0: α at every step).
    """

    switch_prob: float = 0.3
    sharpness: float = 2.0
    error_floor: float = 0.5
    motion_scale: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.switch_prob <= 1.0:
            raise ValueError(f"switch_prob must be in (0, 1], got {self.switch_prob}")
        if not self.sharpness > 0.0:
            raise ValueError(f"sharpness must be > 0, got {self.sharpness}")
        if not self.error_floor >= 0.0:
            raise ValueError(f"error_floor must be >= 0, got {self.error_floor}")
        if not self.motion_scale >= 0.0:
            raise ValueError(f"motion_scale must be >= 0, got {self.motion_scale}")


#: the shipped α, κ, c and c_m (module docstring)
DEFAULT_SETTINGS = RecognitionSettings()


@numba.njit(cache=True)
def _cosine(dot, sq_a, sq_b):
    """cos∠(a, b) from a · b and the squared norms; NaN where one of them is zero."""
    norms = np.sqrt(sq_a * sq_b)
    return dot / norms if norms > 0.0 else np.nan


@numba.njit(cache=True)
def _evidence(w, nets, memory, output_gain, demo, span, dt, fwd_sq, inv_sq, fwd_cos, inv_cos, change, headroom, skip,
              group, shared):
    """Every module's squared errors and cosines at every step (module docstring), (T, n, G):
    summed over the joints of each group g (joint j in ``group[j]``; the networks see every
    joint, so one pass serves every group)."""
    steps, nj = demo.shape[0] - 1, demo.shape[1]
    n, ng = nets.shape[0] // 3, fwd_sq.shape[2]
    size = largest_layer(nets)
    x = np.empty(size)
    y = np.empty(size)
    s_u, uv, uu, vv = np.empty(ng), np.empty(ng), np.empty(ng), np.empty(ng)
    s_f, pa, pp, aa = np.empty(ng), np.empty(ng), np.empty(ng), np.empty(ng)
    for i in range(n):
        kf, ki = 3 * i, 3 * i + 1  # module i's forward and inverse model in the net table
        hf = np.zeros(nets[kf, 2])
        hi = np.zeros(nets[ki, 2])
        hf_new = np.empty(nets[kf, 2])
        hi_new = np.empty(nets[ki, 2])
        for _ in range(SETTLE_STEPS if memory[0] or memory[1] else 0):  # the memories settled on d_0 held
            for j in range(nj):
                x[j] = demo[0, j]
                x[nj + j] = 0.5 if change else demo[0, j]  # the change input of no change: 0 rad/s
            elman_forward(w, nets[ki, 0], nets[ki, 1], nets[ki, 2], nets[ki, 3], x, hi, hi_new, y)
            add_directs(w, skip, i, shared, x, nj, y, nj)
            for j in range(nj):
                x[nj + j] = y[j]
            elman_forward(w, nets[kf, 0], nets[kf, 1], nets[kf, 2], nets[kf, 3], x, hf, hf_new, y)
            moved = 0.0
            if memory[1]:
                for h in range(hi.shape[0]):
                    moved = max(moved, abs(hi_new[h] - hi[h]))
                    hi[h] = hi_new[h]
            if memory[0]:
                for h in range(hf.shape[0]):
                    moved = max(moved, abs(hf_new[h] - hf[h]))
                    hf[h] = hf_new[h]
            if moved <= _SETTLED:
                break
        for t in range(steps):
            for j in range(nj):
                x[j] = demo[t, j]
                if change:  # the inverse model's "change" input v' (imitation.architecture)
                    x[nj + j] = ((demo[t + 1, j] - demo[t, j]) * span[j] / dt / output_gain + 1.0) / 2.0
                else:
                    x[nj + j] = demo[t + 1, j]
            elman_forward(w, nets[ki, 0], nets[ki, 1], nets[ki, 2], nets[ki, 3], x, hi, hi_new, y)
            # the direct weights v'_j → y_j (architecture ``inverse_skip``), own and shared
            add_directs(w, skip, i, shared, x, nj, y, nj)
            s_u[:], uv[:], uu[:], vv[:] = 0.0, 0.0, 0.0, 0.0
            for j in range(nj):
                g = group[j]
                v = (demo[t + 1, j] - demo[t, j]) * span[j] / dt
                u = min(max(headroom * output_gain * (2.0 * y[j] - 1.0), -output_gain), output_gain)
                s_u[g] += (u - v) * (u - v)
                uv[g] += u * v
                uu[g] += u * u
                vv[g] += v * v
                x[nj + j] = y[j]  # the forward model's command input: the paired inverse output
            elman_forward(w, nets[kf, 0], nets[kf, 1], nets[kf, 2], nets[kf, 3], x, hf, hf_new, y)
            s_f[:], pa[:], pp[:], aa[:] = 0.0, 0.0, 0.0, 0.0
            for j in range(nj):
                g = group[j]
                a = demo[t + 1, j] - demo[t, j]  # the demonstrator's displacement Δ_t
                p = y[j] - demo[t, j]  # the predicted one Δ̂_t
                s_f[g] += (a - p) * (a - p)
                pa[g] += p * a
                pp[g] += p * p
                aa[g] += a * a
            for g in range(ng):
                fwd_sq[t, i, g] = s_f[g]
                inv_sq[t, i, g] = s_u[g]
                fwd_cos[t, i, g] = _cosine(pa[g], pp[g], aa[g])
                inv_cos[t, i, g] = _cosine(uv[g], uu[g], vv[g])
            for h in range(hi.shape[0]):
                hi[h] = hi_new[h] if memory[1] else 0.0
            for h in range(hf.shape[0]):
                hf[h] = hf_new[h] if memory[0] else 0.0


def _direction_weight(cos: np.ndarray, winner: np.ndarray) -> np.ndarray:
    """ρ_t: the running mean of the winner's cosine over the steps with a direction, ≥ 0."""
    c = cos[np.arange(len(winner)), winner]
    seen = np.isfinite(c)
    count = np.cumsum(seen)
    mean = np.cumsum(np.where(seen, c, 0.0)) / np.maximum(count, 1)
    return np.where(count > 0, np.maximum(mean, 0.0), 0.0)


def _weigh_by_direction(sq: np.ndarray, cos: np.ndarray, winner: np.ndarray) -> np.ndarray:
    """|·|² (1 − cos)^(2ρ_t) of the module docstring; factor 1 where there is no direction."""
    rho = _direction_weight(cos, winner)[:, None]
    return sq * np.maximum(1.0 - np.nan_to_num(cos, nan=0.0), 0.0) ** (2.0 * rho)  # (cos may round above 1)


def module_evidence(weights: np.ndarray, nets: np.ndarray, output_gain: float, demo: np.ndarray,
                    span: np.ndarray, dt: float, memory: tuple[bool, bool] = (True, True),
                    change: bool = False, headroom: float = 1.0, skip: int = -1,
                    shared_skip: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Every module's forward and inverse errors along a demonstration.

    Parameters
    ----------
    weights
        The architecture's weight vector.
    nets
        ``ArchitectureSpec.net_table()``: row 3i is module i's forward model, 3i + 1 its
        inverse model.
    output_gain
        M (rad/s).
    demo
        (T + 1, J) the demonstrator's postures d_0 … d_T scaled to [0, 1].
    span
        (J,) each joint's range (rad): θ = lower + span · d.
    dt
        The control step (s).
    memory
        Whether the forward and the inverse models keep their Elman memory.
    change
        Whether the inverse models take the change v' = (d_t+1 − d_t)·span/dt, scaled
        into the output's range, instead of d_t+1 (``inverse_input = "change"``).
    headroom
        H of ``output_headroom``: the commands are H·M(2y − 1) clipped to ±M.
    skip
        Where the inverse models' direct weights start in ``weights`` (``inverse_skip``;
        module i's J weights at ``skip + i·J``), −1 without them.
    shared_skip
        Where the direct weights every module shares start (``skip_sharing``), −1 without them.

    Returns
    -------
    tuple of numpy.ndarray
        (T, n) e_f and (T, n) e_u of the module docstring: the squared errors, each
        weighted by its direction.
    """
    return group_evidence(weights, nets, output_gain, demo, span, dt, np.zeros(demo.shape[1], dtype=np.int64),
                          memory, change, headroom, skip, shared_skip)[0]


def group_evidence(weights: np.ndarray, nets: np.ndarray, output_gain: float, demo: np.ndarray,
                   span: np.ndarray, dt: float, groups: np.ndarray, memory: tuple[bool, bool] = (True, True),
                   change: bool = False, headroom: float = 1.0,
                   skip: int = -1, shared_skip: int = -1) -> list[tuple[np.ndarray, np.ndarray]]:
    """``module_evidence`` of every joint group, each over its own joints, from one pass of the networks.

    Parameters
    ----------
    weights, nets, output_gain, demo, span, dt, memory, change, headroom, skip, shared_skip
        As ``module_evidence``.
    groups
        (J,) the group 0 … G − 1 of each joint (responsibilities per joint group).

    Returns
    -------
    list of tuple of numpy.ndarray
        Per group, (T, n) e_f and (T, n) e_u, each weighted by its direction — by size alone
        for a group of one joint among several, whose direction is only a sign ((1 − cos) ∈
        {0, 2} would erase the size).
    """
    groups = np.asarray(groups, dtype=np.int64)
    steps, n, ng = demo.shape[0] - 1, nets.shape[0] // 3, int(groups.max(initial=0)) + 1
    fwd_sq, inv_sq, fwd_cos, inv_cos = (np.zeros((steps, n, ng)) for _ in range(4))
    _evidence(np.ascontiguousarray(weights, dtype=np.float64), nets, np.array(memory, dtype=np.bool_),
              float(output_gain), np.ascontiguousarray(demo, dtype=np.float64),
              np.ascontiguousarray(span, dtype=np.float64), float(dt), fwd_sq, inv_sq, fwd_cos, inv_cos,
              change, float(headroom), int(skip), groups, int(shared_skip))
    out = []
    for g in range(ng):
        f, u = fwd_sq[:, :, g], inv_sq[:, :, g]
        if ng > 1 and np.count_nonzero(groups == g) == 1:
            out.append((f, u))
            continue
        winner = (f * u).argmin(axis=1)  # by size alone: whose direction ρ is judged on
        out.append((_weigh_by_direction(f, fwd_cos[:, :, g], winner), _weigh_by_direction(u, inv_cos[:, :, g], winner)))
    return out


def filter_responsibilities(fwd_sq: np.ndarray, inv_sq: np.ndarray,
                            settings: RecognitionSettings = DEFAULT_SETTINGS,
                            motion: np.ndarray | None = None) -> np.ndarray:
    """The online responsibilities λ_t from the errors (module docstring's filter).

    Parameters
    ----------
    fwd_sq, inv_sq
        (T, n) the forward and inverse errors of ``module_evidence``.
    settings
        α, κ, c and c_m.
    motion
        (T,) the demonstrator's motion |Δ_t| = |d_{t+1} − d_t| (``demonstration_motion``),
        which gates the switching (``switching_probabilities``); None: not known, α at
        every step.

    Returns
    -------
    numpy.ndarray
        (T, n) λ_t, each row summing to 1.

    Examples
    --------
    >>> e = np.array([[1e-4, 1e-2], [1e-4, 1e-2], [1e-2, 1e-4]])
    >>> filter_responsibilities(e, e).argmax(axis=1).tolist()
    [0, 0, 1]
    >>> filter_responsibilities(e, e, motion=np.array([1.0, 1.0, 0.0])).argmax(axis=1).tolist()  # no switch in a hold
    [0, 0, 0]
    """
    error = np.sqrt(fwd_sq * inv_sq)
    floor = settings.error_floor * running_median(error.min(axis=1))[:, None]
    alpha = (settings.switch_prob if motion is None
             else switching_probabilities(motion, settings.switch_prob, settings.motion_scale))
    return filter_log_evidence(-settings.sharpness * np.log(error + floor + _EPS), alpha)


def demonstration_motion(demo: np.ndarray) -> np.ndarray:
    """|Δ_t| = |d_{t+1} − d_t|: how far the demonstrator moves at each step.

    Parameters
    ----------
    demo
        (T + 1, J) the demonstration's postures, scaled to [0, 1] like the states.

    Returns
    -------
    numpy.ndarray
        (T,) the length of each step's move.
    """
    return np.linalg.norm(np.diff(np.asarray(demo, dtype=np.float64), axis=0), axis=1)


def switching_probabilities(motion: np.ndarray, switch_prob: float, motion_scale: float) -> np.ndarray:
    """α_t = α |Δ_t|² / (|Δ_t|² + (c_m · median_{s ≤ t} |Δ_s|)²) per step (module docstring).

    Why: another module may take over as the demonstrator moves; where it holds a
    posture or slows into one, the modules' errors differ by what each predicts of a
    standstill, not by the movement, and the gate keeps the module in charge there. The
    scale is the running median of the motion, so it is causal and needs no unit.

    Parameters
    ----------
    motion
        (T,) |Δ_t| (``demonstration_motion``).
    switch_prob
        α, the probability of a switch at the usual motion and above.
    motion_scale
        c_m (≥ 0); 0: α at every step.

    Returns
    -------
    numpy.ndarray
        (T,) α_t; 0 where nothing has moved yet (0/0).

    Examples
    --------
    >>> switching_probabilities(np.array([1.0, 1.0, 0.0, 2.0]), 0.3, 1.0).round(3).tolist()
    [0.15, 0.15, 0.0, 0.24]
    """
    motion = np.asarray(motion, dtype=np.float64)
    if motion_scale == 0.0:
        return np.full(motion.shape, float(switch_prob))
    m2, s2 = motion**2, (motion_scale * running_median(motion)) ** 2
    total = m2 + s2
    return switch_prob * np.divide(m2, total, out=np.zeros_like(m2), where=total > 0.0)


def running_median(values: np.ndarray) -> np.ndarray:
    """The median of values[0 … t] at every t, in O(T log T) (two heaps).

    Parameters
    ----------
    values
        (T,) numbers.

    Returns
    -------
    numpy.ndarray
        (T,) the running medians.

    Examples
    --------
    >>> running_median(np.array([3.0, 1.0, 2.0, 10.0])).tolist()
    [3.0, 2.0, 2.0, 2.5]
    """
    low: list[float] = []  # the smaller half, negated (a max-heap)
    high: list[float] = []  # the larger half
    out = np.empty(len(values))
    for t, v in enumerate(np.asarray(values, dtype=np.float64)):
        if low and v > -low[0]:
            heapq.heappush(high, v)
        else:
            heapq.heappush(low, -v)
        if len(low) > len(high) + 1:
            heapq.heappush(high, -heapq.heappop(low))
        elif len(high) > len(low):
            heapq.heappush(low, -heapq.heappop(high))
        out[t] = -low[0] if len(low) > len(high) else (-low[0] + high[0]) / 2.0
    return out


def filter_log_evidence(evidence: np.ndarray, switch_prob: float | np.ndarray) -> np.ndarray:
    """The online filter λ^i_t ∝ π^i_t exp(evidence^i_t) of the module docstring.

    Parameters
    ----------
    evidence
        (T, n) the log-likelihood of each of n hypotheses (modules, or movements) per step.
    switch_prob
        α: the probability per step that another hypothesis takes over; one number, or
        (T,) one per step (``switching_probabilities``).

    Returns
    -------
    numpy.ndarray
        (T, n) λ_t, each row summing to 1.
    """
    steps, n = evidence.shape
    alpha = np.broadcast_to(np.asarray(switch_prob, dtype=np.float64), (steps,))
    lam = np.empty((steps, n))
    prev = np.full(n, 1.0 / n)
    with np.errstate(divide="ignore"):  # log 0 = −inf where α_t = 0 and a λ has underflowed: it stays out
        for t in range(steps):
            a = np.log((1.0 - alpha[t]) * prev + alpha[t] / n) + evidence[t]
            a = np.exp(a - a.max())
            prev = lam[t] = a / a.sum()
    return lam
