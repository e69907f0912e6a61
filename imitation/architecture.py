"""The multiple paired models architecture (thesis ch. 4–5, figure 4.1; SPEC §5).

Each of n modules holds three Elman networks (``imitation.networks``):

* inverse model   [x_t, x'_t] → u_t^i            (output y ∈ [0,1] mapped to u = M(2y − 1));
                  or [x_t, v'_t] with ``inverse_input = "change"`` (below)
* forward model   [x_t, c_t^i] → x̂_{t+1}^i       (c = the command scaled into [0,1], below)
* resp. predictor  y_t (one-hot context) → p_t^i ∈ [0,1]

States x are joint angles scaled to [0, 1] by each joint's range; commands u are joint
velocities in rad/s; θ are angles in radians. The forward model's command input is the
command mapped back into the sigmoid range, c = (u/M + 1)/2, i.e. exactly the paired
inverse model's output y^i in the *paired* coupling (u = u^i, the default), and the
total command u_t scaled the same way in MOSAIC's *efference* coupling (u_t may exceed
±M by the feedback, so c may leave [0, 1] slightly; it is not clipped).

One control step t (x_t measured, x'_t the target for t + 1, y_t the context), exactly
as ``run_epoch`` below executes it:

1. (5.2) l_t^i = exp(−|x_t − x̂_t^i|² / 2σ²) / √(2πσ²), from the prediction made at t − 1;
   at t = 0 there is none and λ comes from the priors alone;
2. (5.3) λ_t^i = p_t^i l_t^i / Σ_j p_t^j l_t^j, computed in the log domain with the maximum
   subtracted, so λ stays finite when every likelihood underflows;
3. (5.5) u_t = u_fb,t + Σ_i λ_t^i u_t^i goes to the robot for one control step (u_fb,0 = 0);
4. (5.4) once x_{t+1} is measured, u_fb,t+1 = K(θ'_t − θ_{t+1}) (rad → rad/s, K in 1/s):
   the error of the command u_t, which joins the next command;
5. (5.6) learning, online after every step: Δw = δ · f'(net) · λ̃ · error, with truncated
   BPTT (``networks.elman_backward``). Errors, all in the network's output units:
   forward x_{t+1} − x̂_{t+1}^i; inverse u_fb,t+1 / (2M) (the change of the sigmoid output
   y that would have added u_fb,t+1 to u^i, since u = M(2y − 1)); responsibility
   predictor λ̃^i − p^i (not gated by λ again). λ̃ is the *learning* responsibility of the
   thesis §6.4.4: the winner's λ_t multiplied by P and the vector renormalised; it never
   changes the command.

Everything learnt at step t is gated by the responsibilities λ_t that mixed the command
u_t whose consequences the errors measure.

Inverse target (``inverse_target``). The inverse error above is the thesis': every module
corrects the mixed command, so modules that share a step learn to complete each other, and
one of them alone no longer performs what they learnt together ("mixture", the default).
``"own"`` gives module i the whole command instead, the mixture plus its correction, as
MOSAIC's inverse models learn towards the motor command sent (Haruno, Wolpert & Kawato
2001) and as Jacobs et al.'s (1991) competing experts each learn the whole target:
error_i = (u_fb,t+1 + Σ_k λ_t^k u_t^k − u_t^i) / 2M (per joint with its group's λ). With
one module, or one module per step, the two are the same.

Speed. One epoch is one call of the numba-compiled ``run_epoch``, which also steps the
physics: it calls MuJoCo's C ``mj_step`` through its address (``Plant``), 13 times per
control step, on the same ``MjModel``/``MjData`` the Python bindings use — bit-identical
to ``sim.robot.Robot.step`` (tested), without a Python round trip per step. All numbers
live in preallocated float64 arrays (``EpochLog``); the kernels have one signature.

Variants (``ArchitectureSpec.variant``; ``VARIANT_SCHEMES`` says what each switches on):

    variant      RP target     conscience   annealed σ   temporal prior
    thesis       λ̃ − p          –            –            –            (2006, bit for bit)
    posterior    λ − p          –            –            –
    likelihood   l/Σl − p       –            –            –
    conscience   λ − p          yes          –            –
    anneal       λ − p          yes          yes          –            (the default)
    hmm          λ − p          yes          yes          yes

They keep every network, the command (5.5), the feedback error (5.4) and the λ̃ gating
of the forward and inverse models as they are and change only how λ is formed and what
the predictor learns:

* RP target (step 5). ``thesis``: λ̃^i − p^i, the error-proportioned responsibility. Its P
  boost makes the current winner's target ≈ 1 and every other module's ≈ 0 whatever the
  context, so p copies a collapse and a losing module's prior sinks towards 0, where
  log p locks it out of (5.3) for good. ``posterior``: λ_t^i − p^i — the predictor
  "is trained to approximate the final responsibility estimate" (Haruno et al. 2001), as
  the mixing proportions in the M-step of EM for a mixture: p^i(y) → E[λ^i | y].
  ``likelihood``: l_t^i / Σ_j l_t^j − p^i, the evidence of the forward models alone.
* Conscience (DeSieno 1988; the load balancing of mixtures of experts): each module's
  usage f^i, an exponential moving average of its λ over the learning steps (rate
  η = ``usage_rate`` per step, f^i = 1/n at the start), scales its prior,

      λ_t^i = p_t^i (n f^i)^(−β) l_t^i / Σ_j p_t^j (n f^j)^(−β) l_t^j ,      β = ``balance``.

  The factor is mild while the modules share (two modules used 1/3 and 2/3 of the time,
  β = 0.5: 1.22 against 0.87) and grows without bound for a starved module (f^i → 0), so
  no module can take every step of every movement. It mixes the command too (λ is λ).
  With the ``posterior`` target the predictor learns which module each context ended up
  with and keeps it: the split is made, and held, through the context.
* Annealed σ: σ_e = σ + (σ_0 − σ) e^(−e/τ) in epoch e (σ_0 = ``sigma_start``, τ =
  ``sigma_epochs``). While σ_e > σ the likelihoods discriminate less, so the priors and
  the conscience divide the modules by context before small early differences between
  the forward models decide it; σ_e → σ, the configured value.
* Temporal prior (hidden-Markov MOSAIC, Haruno et al. 2003): λ_{t−1} as a second prior
  with switching probability α = ``switch_prior``,

      λ_t^i ∝ p_t^i (n f^i)^(−β) π_t^i l_t^i ,   π_t^i = (1 − α) λ_{t−1}^i + α / n   (π_0 = 1/n),

  which damps switches between modules that predict equally well.

Ownership prior (any variant; ``ownership`` γ > 0, off by default): the mean
responsibility F[c, i] each module has taken over the learning steps of each context c
(N[c] steps), a running mean kept with the state, penalises a module in a context other
than the ones it owns,

    λ_t^i ∝ … · exp(−γ o_c^i) · l_t^i ,   o_c^i = max over the contexts c′ ≠ c seen so far of F[c′, i],

c the context of the one-hot y_t (no term for a constant input). A context never seen
before is so given to a module no learnt context owns (the thesis' future work: modules
learnt on single movements, then coordinated), and a learnt movement's module is kept
out of a new movement's learning, which the likelihoods alone do not do when movements
are learnt one after another (a trained forward model predicts a new movement better
than an untrained one). F and N change only while learning. With an onset τ_γ
(``ownership_onset`` > 0) the prior grows as γ_e = γ (1 − e^(−e/τ_γ)) over the epochs e learnt so
far, so the modules first learn every movement together and the prior then parts them (for
movements learnt together; docs/results.md, "Targets (issue 13)").
``ownership_exclusive`` keeps each context to its main module as well: in context c module i is
penalised by at least max_j F[c, j] − F[c, i], what it owns of c less than c's main module, so a
movement learnt alone keeps one module instead of leaning on a free one that a later movement
then takes (docs/results.md, "Each movement one module").

Normalising the priors across modules (p^i / Σ_j p^j) is no variant: the common factor
cancels in (5.3), so λ would not change.

State that outlives an epoch (the usages f^i, and the epoch count e of the annealing and
the feedback fade) is kept at the end of the weight vector (``ArchitectureSpec.n_state`` entries, 0 for the
variants without it), so whatever copies, checkpoints or resumes the weights carries it;
it changes only while learning (action generation uses it frozen). ``rp_input =
"context+state"`` gives the predictors [y_t, x_t] instead of y_t. ``learning = "batch"``
(thesis ch. 9) sums the weight changes g of an epoch and applies them after its last
step instead of after every step.

Feedback fade (``feedback_gain_end`` K_end, ``feedback_epochs`` τ_K; off when K_end is None):
the K applied to the robot in epoch e is K_e = K_end + (K − K_end) e^(−e/τ_K), so the
inverse models must carry more of the command as training goes on, and the robot visits
the states its own commands lead to; the inverse models' error keeps the full K,
K(θ'_t − θ_{t+1}) / 2M, so their learning does not slow as the applied feedback fades.
Action generation (learning off) applies the full K, so its feedback share measures how
much the controller still has to add, not how far K has faded.

Motor noise (``command_noise`` σ_u, off by default): in learning epochs the robot receives
u_t + ε_t, ε_t ~ N(0, σ_u²) per joint (the architecture's own u_t is what the forward
models see and the log keeps). The robot then leaves the demonstrated trajectory as its
own imperfect commands would make it, and the feedback error K(θ'_t − θ_t+1) teaches the
inverse models to bring it back — noise injection against the compounding errors of
imitation (DART, Laskey et al. 2017). Action generation has none. ``adaptive_noise``
takes σ_u,j from the learner itself, as DART does: the RMS over the last learning epoch of
the feedback command u_fb,j, the inverse models' error in command units (kept at the end
of the state, 0 before the first epoch), so the noise is as large as the commands are
wrong and shrinks as they are learnt.

Motor noise at the joins (``noise_window`` W steps, 0: every step; ``noise_sigma`` σ_u,j per
joint in place of one σ_u; ``noise_hold``): another order of the movements differs from
the trained one only where one movement follows another, so the noise can be kept there
and the movements' insides left as precise as without it. With W ≥ 1 the noise acts on the
first W steps of every movement that follows another in the epoch's sequence (not on the
first one, which starts where it was demonstrated) and is 0 elsewhere; the white ε_t of
those steps are the ones drawn without a window. ``noise_hold`` draws one ε per join and
holds it for the window, a push of ≈ σ_u,j · W · Δt rad, as a join in another order
displaces the robot from the movement's start. ``imitation.config`` derives σ_u,j from the
demonstration (``noise_scale``): "speed", c × the RMS target speed of joint j; "joins",
c × s_j / Δt, s_j the RMS jump of joint j from the end of one movement to the start of
another over every ordered pair (a join of another order; held over W steps, c = 1/W pushes
the robot that far) — about 0 for dances whose movements begin and end in one pose.

The change input (``inverse_input = "change"``; "target", the thesis' [x_t, x'_t], by
default): the inverse models get [x_t, v'_t], v'_t,j = ((θ'_t,j − θ_t,j)/Δt / M + 1)/2 — the
speed that would reach the target in one control step, in the units of their own output
(v' = y where u = (θ' − θ)/Δt). It carries what x'_t does (x'_t = x_t + Δt·M(2v' − 1)/span),
but as the one quantity the command mostly is on velocity servos, the same function of it
wherever the movement runs, instead of a difference the network must form from two
absolute postures it has seen only along the trained order. ``imitation.recognition``
gives the inverse models the same input for the demonstrator's d_t → d_t+1.

Headroom (``output_headroom`` H, 1 by default — the thesis): the inverse models' outputs span
±H·M, u^i = H·M(2y − 1), and each module's command is clipped to ±M, the range of the
commands; their error is u_fb/(2HM). With H > 1 a command at the limit M lies at
y = (1 + 1/H)/2 (0.9 for H = 1.25), inside the sigmoid's range, rather than at its
asymptote, which a small network never reaches: at a join that asks more than M the
modules then command M, as a servo at its limit does.

Direct weights (``inverse_skip``, off by default — the thesis): each inverse model gets one
weight s_j per joint from its change input v'_j straight to its output j,
y_j = σ(net_j + s_j (v'_j − 1/2)), stored after the networks' weights (0 at the start) and
learnt with them by the same rule (Δs_j = δ λ̃ e_j y_j (1 − y_j)(v'_j − 1/2)). A velocity
servo's inverse is mostly that diagonal — the command for joint j is about the speed asked
of joint j — and without it a module of a few hidden units must carry it through units that
every joint shares: at a join that asks 10 × M of one joint, that joint's input saturates them
and the other joints' commands collapse (docs/results.md, "Where the modules lose a join").
With ``skip_sharing = "shared"`` the modules share one set of direct weights s_j,
y^i_j = σ(net^i_j + s_j (v'_j − 1/2)), which every module's learning moves by its own λ̃^i (the sum
over i of the rule above): the servo they stand for is the plant's, the same whichever movement
is performed, so it is learnt from every step instead of each module learning its own from its
1/n share of them, and the hidden units keep what is particular to each movement. ``"both"``
adds each module's own set to the shared one, y^i_j = σ(net^i_j + (s_j + s^i_j)(v'_j − 1/2)), so
a module can still differ in its gain; ``"own"`` (the code's default, as ``inverse_skip`` is off) is each module's own set alone.
With a fade τ_s (``skip_shared_epochs`` > 0) the shared set learns at δ e^(−e/τ_s) over the epochs e
learnt, so the modules first learn one servo together and then each refines its own on top of it
(as the ownership prior's onset first lets them learn every movement together). Sharing closes the
modules' gap to one network in tracking; it costs recognition without the label — YMCA's own without
the fade, new performances of YMCA with τ_s = 1000, as the modules' servos differ less; τ_s = 100
keeps most of the tracking and hardly costs recognition, and is what the shipped experiments use
(``"both"``, 100; docs/results.md, "One servo for every module", "The fade's time constant").

Memory (``memory``, the ``NETWORK_KINDS`` that keep one; all three by default, as in the
thesis): a network kind not listed is a plain feedforward network, h_t = f(W_in x_t + b_h).
Its context input is the cleared memory (0) at every step, so W_ctx is neither used nor
learnt, and its error of step t never flows into earlier steps whatever ``bptt_depth``.
Without memory a predictor cannot count the steps of a constant input, and an inverse
model cannot learn which movement came before (docs/results.md, "Networks without memory").

Responsibilities per joint group (``joint_groups``; one group, the thesis, by default): the
thesis' future work — "responsibility signals … governing one specific output motor neuron",
so that a composite action ("moving your right arm and your left foot, with one module for
each") can be split between modules. The joints are partitioned into G groups (the config's
``responsibility_groups``: "limbs" — each arm, each leg — or "joints"), and each group g gets
its own responsibilities from its own joints' predictions,

    λ_t^{g,i} ∝ p_t^i (n f^i)^(−β) π_t^{g,i} exp(−γ o_c^i) exp(−|x_{g,t} − x̂_{g,t}^i|² / 2σ²),

with the variant's priors as for the body (the temporal prior π^g from the group's own
λ^g_{t−1}); joint j's command mixes the modules by its group's λ, u_t,j = u_fb,t,j +
Σ_i λ_t^{g(j),i} u_t,j^i, and each output j of every forward and inverse model learns with
its group's λ̃^{g(j)} in place of the module's one λ̃^i. Everything that asks for one
responsibility per module — the predictors' target, the usages, the ownership means, the
metrics — takes λ_t = Σ_g (J_g / J) λ_t^g, the joints' mean. Without the label the test
modes recognise the priors from the whole body, as with one group (a movement of the dances
is a movement of the whole body; a limb that holds still says nothing of which it is, and
per limb the Ks runs' no-label NMI fell from 0.94 to 0.89), and each group's own
likelihood then weighs them; for a composite, each group's priors are recognised from its own
joints' errors and motion (``Imitator.recognised_group_priors``, given to the epoch as
(T, G, n); ``dance compose``). The grouping
does not change the weights, so a run trained with one λ can act with one per group
(``dance compose``, ``imitation.composite``). With one group the kernel is the one-λ
epoch, bit for bit.

Test modes (``TEST_MODES``, ``Imitator.imitate``): action generation with learning off,
as trained (``feedback``), with K = 0 so the command is Σ_i λ_t^i u_t^i alone
(``feedforward``: what the inverse models have learnt), or without the label
(``no_context``: the predictors get the constant control input (1/C, …, 1/C) and their
priors p_t are replaced by the responsibilities the architecture recognises from the
demonstration with its own inverse and forward models, ``imitation.recognition``), or both
(``no_context_feedforward``: neither the label nor the feedback, the imitator's own skill
alone). K, the
context and the priors are arguments of the epoch (``Imitator.epoch(feedback_gain=...,
context=..., prior=...)`` passes them to ``run_epoch``), so training is untouched by them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from dance.core.compat_mujoco import data_address, mj_step_address, model_address
from sim.robot import Robot

from .choices import (  # the named choices, re-exported
    COUPLINGS,
    FWD,
    INV,
    INVERSE_INPUTS,
    INVERSE_TARGETS,
    LEARNING_MODES,
    NETWORK_KINDS,
    RP,
    RP_INPUTS,
    RPT_LIKELIHOOD,
    RPT_POSTERIOR,
    SKIP_SHARINGS,
    VARIANT_SCHEMES,
    VARIANTS,
    Scheme,
)
from .networks import NetShape, add_directs, direct_backward, elman_backward, elman_forward, largest_layer, n_params
from .recognition import (
    DEFAULT_SETTINGS,
    RecognitionSettings,
    demonstration_motion,
    filter_responsibilities,
    group_evidence,
    module_evidence,
)
from .targets import Targets

__all__ = [
    "COUPLINGS",
    "INVERSE_INPUTS",
    "LEARNING_MODES",
    "NETWORK_KINDS",
    "RP_INPUTS",
    "TEST_MODES",
    "VARIANTS",
    "VARIANT_SCHEMES",
    "ArchitectureSpec",
    "EpochLog",
    "Imitator",
    "Plant",
    "Scheme",
    "epoch_sigma",
    "join_window",
    "learning_responsibilities",
    "posterior",
    "responsibilities",
    "run_epoch",
]


# integer parameters of the kernel (ip[...])
IP_MODULES, IP_JOINTS, IP_DEPTH, IP_COUPLING = 0, 1, 2, 3
IP_RP_TARGET, IP_CONSCIENCE, IP_ANNEAL, IP_TEMPORAL, IP_RP_STATE, IP_BATCH, IP_STATE = 4, 5, 6, 7, 8, 9, 10
IP_FADE = 11
IP_MEMORY = 12  # ip[IP_MEMORY + kind] = 1 when networks of that kind keep their Elman memory
IP_OWNERSHIP = 15  # offset in w of the ownership means F (C × n) and step counts N (C), or −1 (off)
IP_INV_INPUT = 16
IP_SKIP = 17
IP_GROUPS = 18  # G: the joint groups with their own responsibilities (≤ 1: one λ for the body)
IP_SKIP_SHARED = 19  # where the direct weights every module shares start (``skip_sharing``), or −1
IP_INV_TARGET = 20  # INVERSE_TARGETS.index(inverse_target)
IP_OWN_EXCLUSIVE = 21  # 1: the ownership prior also keeps each context to its main module
N_IP = 22  # then ip[N_IP + j] = the group of joint j, one entry per joint
# float parameters of the kernel (fp[...])
FP_K, FP_M, FP_SIGMA, FP_P, FP_RATE_FWD, FP_RATE_INV, FP_RATE_RP = 0, 1, 2, 3, 4, 5, 6
FP_BALANCE, FP_USAGE_RATE, FP_SIGMA_START, FP_SIGMA_EPOCHS, FP_SWITCH = 7, 8, 9, 10, 11
FP_K_END, FP_K_EPOCHS = 12, 13
FP_OWNERSHIP = 14
FP_DT = 15
FP_HEADROOM = 16
FP_OWNERSHIP_ONSET = 17
FP_SKIP_SHARED_EPOCHS = 18
N_FP = 19

#: action-generation modes of the architecture itself (``Imitator.imitate``): name →
#: (feedback controller on, predictors given the context)
TEST_MODES: dict[str, tuple[bool, bool]] = {
    "feedback": (True, True),  # as trained: u = u_fb + Σ λ u^i
    "feedforward": (False, True),  # K = 0: the commands of the inverse models alone
    "no_context": (True, False),  # no label: the priors are the responsibilities recognised from the demonstration
    "no_context_feedforward": (False, False),  # neither: K = 0 on the recognised priors, the imitator's own skill
}

#: smallest prior used in log(p): keeps λ defined when a predictor outputs exactly 0
_TINY = 1e-300


@dataclass(frozen=True)
class ArchitectureSpec:
    """The numbers that define one architecture (built from the validated config).

    Parameters
    ----------
    n_modules, n_joints, n_contexts
        Modules n, controlled joints J and contexts C.
    forward, inverse, rp
        Sizes of each module's forward model, inverse model and responsibility predictor.
    coupling
        One of ``COUPLINGS``: the forward model's command input (module docstring).
    variant
        One of ``VARIANTS`` (``VARIANT_SCHEMES``).
    feedback_gain, output_gain, sigma, error_proportion
        K (1/s), M (rad/s), σ and P of the thesis.
    feedback_gain_end, feedback_epochs
        K_end and τ_K of the feedback fade (module docstring); None: K throughout.
    rate_forward, rate_inverse, rate_rp
        Learning rate δ of each network kind.
    bptt_depth
        Steps of truncated backpropagation through time.
    init_std
        Standard deviation of the initial weights.
    learning
        One of ``LEARNING_MODES``.
    rp_input
        One of ``RP_INPUTS``.
    balance, usage_rate, sigma_start, sigma_epochs, switch_prior
        β, η, σ_0, τ and α of the variants (module docstring).
    ownership, ownership_onset, ownership_exclusive
        γ of the ownership prior (module docstring); 0: off. τ_γ of its onset (epochs); 0: γ
        from the first epoch. Whether it also keeps each context to its main module.
    inverse_target
        One of ``INVERSE_TARGETS``: what each inverse model learns towards (module docstring).
    command_noise, noise_seed
        σ_u (rad/s) of the motor noise added to the robot's command in learning epochs
        (module docstring, "Motor noise"), and its seed; 0: off.
    adaptive_noise
        σ_u per joint from the learner's own error instead (module docstring).
    noise_sigma, noise_window, noise_hold
        σ_u,j per joint (rad/s) in place of ``command_noise`` (empty: not used), the
        steps after each join that get the noise (0: every step) and whether one draw
        per join is held for them (module docstring, "Motor noise at the joins").
    memory
        The ``NETWORK_KINDS`` that keep their Elman memory; the others are feedforward
        (module docstring, "Memory").
    joint_groups
        The group 0 … G − 1 of each joint: each group gets its own responsibilities from
        its own joints' predictions (module docstring, "Responsibilities per joint group");
        empty: one λ for every joint (the thesis).
    """

    n_modules: int
    n_joints: int
    n_contexts: int
    forward: NetShape
    inverse: NetShape
    rp: NetShape
    coupling: str = "paired"
    variant: str = "thesis"
    feedback_gain: float = 2.0  # K, 1/s
    output_gain: float = 2.0  # M, rad/s
    inverse_skip: bool = False  # the inverse models' direct weights v'_j → y_j (module docstring)
    skip_sharing: str = "own"  # the direct weights: each module its own, one set "shared", or "both" (docstring)
    skip_shared_epochs: float = 0.0  # τ_s: the shared set learns at δ e^(−e/τ_s) (0: throughout)
    inverse_target: str = "mixture"  # each inverse model corrects the mixed command, or learns the whole one ("own")
    output_headroom: float = 1.0  # H: the inverse outputs span ±H·M, each module's command clipped to ±M
    feedback_gain_end: float | None = None  # K_end of the feedback fade (None: no fade)
    feedback_epochs: float = 1000.0  # τ_K of the fade, in epochs
    sigma: float = 0.2
    error_proportion: float = 5.0  # P
    rate_forward: float = 0.01  # δ of each network kind
    rate_inverse: float = 0.01
    rate_rp: float = 0.01
    bptt_depth: int = 1
    init_std: float = 0.2
    learning: str = "online"  # "online" (after every step) | "batch" (after every epoch)
    rp_input: str = "context"  # "context" (y_t) | "context+state" ([y_t, x_t])
    inverse_input: str = "target"  # "target" ([x_t, x'_t]) | "change" ([x_t, v'_t]; module docstring)
    control_dt: float = 0.05  # Δt (s) of one control step (the change input's scale)
    balance: float = 0.5  # β of the conscience
    usage_rate: float = 0.01  # η: per-step rate of the usage average f
    sigma_start: float = 0.5  # σ_0 of the annealing
    sigma_epochs: float = 1000.0  # τ of the annealing, in epochs
    switch_prior: float = 0.1  # α of the temporal prior
    ownership: float = 0.0  # γ of the ownership prior (0: off)
    ownership_onset: float = 0.0  # τ_γ of its onset γ (1 − e^(−e/τ_γ)), in epochs (0: γ from the start)
    ownership_exclusive: bool = False  # also penalise in each context the modules that own less of it than its main one
    command_noise: float = 0.0  # σ_u (rad/s) of the motor noise while learning (0: off)
    adaptive_noise: bool = False  # σ_u,j = the RMS of u_fb,j in the last learning epoch (the learner's error)
    noise_seed: int = 0  # seed of the motor noise (the run's seed)
    noise_sigma: tuple[float, ...] = ()  # σ_u,j (rad/s) per joint in place of command_noise (empty: not used)
    noise_window: int = 0  # the noise acts on the first W steps after every join (0: on every step)
    noise_hold: bool = False  # one draw per join, held for the window (False: white noise)
    memory: tuple[str, ...] = NETWORK_KINDS  # the network kinds with an Elman memory
    joint_groups: tuple[int, ...] = ()  # the group 0 … G − 1 of each joint, λ per group (empty: one λ)

    @property
    def n_groups(self) -> int:
        """G: the joint groups with their own responsibilities (1: the body's one λ)."""
        return max(self.joint_groups, default=0) + 1

    @property
    def scheme(self) -> Scheme:
        """The mechanisms ``variant`` switches on."""
        return VARIANT_SCHEMES[self.variant]

    def shape(self, kind: int) -> NetShape:
        """The size of one network kind.

        Parameters
        ----------
        kind
            ``FWD``, ``INV`` or ``RP``.

        Returns
        -------
        NetShape
            ``forward``, ``inverse`` or ``rp``.
        """
        return (self.forward, self.inverse, self.rp)[kind]

    @property
    def n_net_params(self) -> int:
        """Weights and biases of all networks (the start of the weight vector)."""
        return self.n_modules * sum(n_params(self.shape(k)) for k in (FWD, INV, RP)) + self.n_skip

    @property
    def n_skip(self) -> int:
        """The inverse models' direct weights v'_j → y_j (``inverse_skip``), after the networks."""
        if not self.inverse_skip:
            return 0
        own = self.n_modules * self.n_joints if self.skip_sharing in ("own", "both") else 0
        return own + (self.n_joints if self.skip_sharing in ("shared", "both") else 0)

    @property
    def shared_skip_offset(self) -> int:
        """Where the direct weights every module shares start (the last J), −1 without them."""
        return self.n_net_params - self.n_joints if self.inverse_skip and self.skip_sharing != "own" else -1

    @property
    def skip_offset(self) -> int:
        """Where each module's own direct weights start (module i's J at + i·J); −1 without them."""
        if not self.inverse_skip or self.skip_sharing == "shared":
            return -1
        return self.n_net_params - self.n_skip

    @property
    def n_state(self) -> int:
        """Entries after the networks' weights: [epochs learnt, f^1 … f^n], then with the
        ownership prior its means F (C × n, context-major) and step counts N (C); or none."""
        s = self.scheme
        base = (s.conscience or s.anneal or self.feedback_gain_end is not None or self.ownership > 0
                or self.has_noise or self.skip_shared_epochs > 0)  # the noise and the fades need the epoch count
        return (1 + self.n_modules if base else 0) + self.n_ownership + (self.n_joints if self.adaptive_noise else 0)

    @property
    def has_noise(self) -> bool:
        """Whether learning epochs add motor noise (module docstring, "Motor noise")."""
        return self.command_noise > 0 or self.adaptive_noise or any(s > 0 for s in self.noise_sigma)

    @property
    def n_ownership(self) -> int:
        """Entries of the ownership prior's state (0 when it is off)."""
        return self.n_contexts * (self.n_modules + 1) if self.ownership > 0 else 0

    def net_table(self) -> np.ndarray:
        """Where every network lies in the weight vector, for the kernels.

        Returns
        -------
        np.ndarray
            int64 (3n, 4): offset in ``w``, n_in, n_hidden, n_out; row 3·i + kind is
            network ``kind`` of module i.
        """
        rows = []
        off = 0
        for _ in range(self.n_modules):
            for kind in (FWD, INV, RP):
                s = self.shape(kind)
                rows.append((off, s.n_in, s.n_hidden, s.n_out))
                off += n_params(s)
        return np.array(rows, dtype=np.int64)

    @property
    def n_params(self) -> int:
        """Length of the weight vector: the networks' weights, then ``n_state``."""
        return self.n_net_params + self.n_state

    def init_weights(self, seed: int) -> np.ndarray:
        """All weights and biases from N(0, init_std), module by module (fwd, inv, RP).

        The state entries start at epoch 0 with equal usages f^i = 1/n and, with the
        ownership prior, no context seen (F = 0, N = 0).

        Parameters
        ----------
        seed
            Seed of the NumPy generator the weights are drawn from.

        Returns
        -------
        np.ndarray
            float64 (``n_params``,).
        """
        rng = np.random.default_rng(seed)
        w = rng.normal(0.0, self.init_std, size=self.n_net_params)
        if self.n_skip:
            w[self.n_net_params - self.n_skip:] = 0.0  # the direct weights start at 0
        if self.n_state:
            w = np.concatenate([w, [0.0], np.full(self.n_modules, 1.0 / self.n_modules), np.zeros(self.n_ownership),
                                np.zeros(self.n_joints if self.adaptive_noise else 0)])
        return w

    def iparams(self) -> np.ndarray:
        """The kernels' integer parameters.

        Returns
        -------
        np.ndarray
            int64 (``N_IP`` + J,), indexed by the ``IP_*`` constants, then each joint's group.

        Raises
        ------
        ValueError
            When ``memory`` names a kind not in ``NETWORK_KINDS``.
        """
        unknown = set(self.memory) - set(NETWORK_KINDS)
        if unknown:
            raise ValueError(f"unknown network kinds {sorted(unknown)}; kinds are {', '.join(NETWORK_KINDS)}")
        if self.inverse_input not in INVERSE_INPUTS:
            raise ValueError(f"unknown inverse input {self.inverse_input!r}; one of {', '.join(INVERSE_INPUTS)}")
        if self.inverse_skip and self.inverse_input != "change":
            raise ValueError("inverse_skip needs the change input")
        if self.skip_sharing not in SKIP_SHARINGS:
            raise ValueError(f"unknown skip sharing {self.skip_sharing!r}; one of {', '.join(SKIP_SHARINGS)}")
        if self.inverse_target not in INVERSE_TARGETS:
            raise ValueError(f"unknown inverse target {self.inverse_target!r}; one of {', '.join(INVERSE_TARGETS)}")
        groups = self.joint_groups or (0,) * self.n_joints
        if len(groups) != self.n_joints or sorted(set(groups)) != list(range(self.n_groups)):
            raise ValueError(f"joint_groups must give each of the {self.n_joints} joints a group 0 … G − 1, "
                             f"every group used, got {self.joint_groups}")
        s = self.scheme
        ip = np.zeros(N_IP + self.n_joints, dtype=np.int64)
        ip[IP_GROUPS] = self.n_groups
        ip[N_IP:] = groups
        ip[IP_MODULES] = self.n_modules
        ip[IP_JOINTS] = self.n_joints
        ip[IP_DEPTH] = self.bptt_depth
        ip[IP_COUPLING] = COUPLINGS.index(self.coupling)
        ip[IP_RP_TARGET] = s.rp_target
        ip[IP_CONSCIENCE] = int(s.conscience)
        ip[IP_ANNEAL] = int(s.anneal)
        ip[IP_TEMPORAL] = int(s.temporal)
        ip[IP_RP_STATE] = RP_INPUTS.index(self.rp_input)
        ip[IP_BATCH] = LEARNING_MODES.index(self.learning)
        ip[IP_STATE] = self.n_net_params if self.n_state else -1
        ip[IP_FADE] = int(self.feedback_gain_end is not None)
        ip[IP_OWNERSHIP] = self.n_net_params + 1 + self.n_modules if self.ownership > 0 else -1
        for kind, name in enumerate(NETWORK_KINDS):
            ip[IP_MEMORY + kind] = int(name in self.memory)
        ip[IP_INV_INPUT] = INVERSE_INPUTS.index(self.inverse_input)
        ip[IP_SKIP] = self.skip_offset
        ip[IP_SKIP_SHARED] = self.shared_skip_offset
        ip[IP_INV_TARGET] = INVERSE_TARGETS.index(self.inverse_target)
        ip[IP_OWN_EXCLUSIVE] = int(self.ownership_exclusive)
        return ip

    def fparams(self) -> np.ndarray:
        """The kernels' float parameters.

        Returns
        -------
        np.ndarray
            float64 (``N_FP``,), indexed by the ``FP_*`` constants.
        """
        fp = np.zeros(N_FP, dtype=np.float64)
        fp[FP_BALANCE] = self.balance
        fp[FP_USAGE_RATE] = self.usage_rate
        fp[FP_SIGMA_START] = self.sigma_start
        fp[FP_SIGMA_EPOCHS] = self.sigma_epochs
        fp[FP_SWITCH] = self.switch_prior
        fp[FP_K] = self.feedback_gain
        fp[FP_M] = self.output_gain
        fp[FP_SIGMA] = self.sigma
        fp[FP_P] = self.error_proportion
        fp[FP_RATE_FWD] = self.rate_forward
        fp[FP_RATE_INV] = self.rate_inverse
        fp[FP_RATE_RP] = self.rate_rp
        fp[FP_K_END] = self.feedback_gain if self.feedback_gain_end is None else self.feedback_gain_end
        fp[FP_K_EPOCHS] = self.feedback_epochs
        fp[FP_OWNERSHIP] = self.ownership
        fp[FP_OWNERSHIP_ONSET] = self.ownership_onset
        fp[FP_SKIP_SHARED_EPOCHS] = self.skip_shared_epochs
        fp[FP_DT] = self.control_dt
        fp[FP_HEADROOM] = self.output_headroom
        return fp


# ------------------------------------------------------------------------------ plant


@intrinsic
def _call_mj_step(typingctx, fn, model, data):
    """Call ``void mj_step(const mjModel*, mjData*)`` at address ``fn`` (all intp).

    The address is a run-time argument (not baked into the machine code), so functions
    using it can be cached by numba.
    """
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        p8 = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [p8, p8])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], p8), builder.inttoptr(args[2], p8)])
        return context.get_dummy_value()

    return sig, codegen


class Plant(NamedTuple):
    """What ``run_epoch`` needs to step a ``sim.robot.Robot`` from compiled code.

    ``mj_step``, ``model`` and ``data`` are C addresses (``dance.core.compat_mujoco``);
    ``ctrl`` and ``qpos`` are the bindings' own views of ``data.ctrl``/``data.qpos``. The
    robot must outlive the plant. Build with ``Plant.of(robot)``.
    """

    mj_step: int
    model: int
    data: int
    ctrl: np.ndarray
    qpos: np.ndarray
    qpos_index: np.ndarray
    lower: np.ndarray
    span: np.ndarray
    substeps: int

    @classmethod
    def of(cls, robot: Robot) -> Plant:
        """The plant of ``robot``.

        Parameters
        ----------
        robot
            The compiled robot; it is stepped in place.

        Returns
        -------
        Plant
            Its addresses, views and joint ranges.
        """
        return cls(
            mj_step_address(),
            model_address(robot.model),
            data_address(robot.data),
            robot.data.ctrl,
            robot.data.qpos,
            np.asarray(robot.qpos_index, dtype=np.int64),
            np.asarray(robot.lower, dtype=np.float64),
            np.asarray(robot.upper - robot.lower, dtype=np.float64),
            int(robot.substeps),
        )


@numba.njit(cache=True)
def _plant_step(plant, u, theta, x):
    """One control step: command u (rad/s), ``substeps`` × mj_step; angles θ and scaled x after."""
    for j in range(u.shape[0]):
        plant.ctrl[j] = u[j]
    for _ in range(plant.substeps):
        _call_mj_step(plant.mj_step, plant.model, plant.data)
    for j in range(u.shape[0]):
        theta[j] = plant.qpos[plant.qpos_index[j]]
        x[j] = (theta[j] - plant.lower[j]) / plant.span[j]


# -------------------------------------------------------------------------------- log


class EpochLog(NamedTuple):
    """Everything one epoch computed, per control step (T steps, n modules, J joints).

    theta, x (T+1, J): angles (rad) and scaled states x_0 … x_T; u_fb (T+1, J): u_fb,0 …
    u_fb,T; u (T, J) the command sent; u_mod (T, n, J) the inverse commands u_t^i; p, lam,
    lam_learn (T, n) priors, responsibilities λ_t and learning responsibilities λ̃_t;
    xhat (T, n, J) predictions of x_{t+1}; pred_sq (T, n) |x_{t+1} − x̂_{t+1}^i|²;
    hidden (3n, T+1, H) hidden activations per network (hidden[k, 0] = the cleared
    memory, hidden[k, t+1] = step t); inputs (3n, T, I), outputs (3n, T, O) per network;
    lam_joint (T, J, n) the responsibilities that mix each joint's command, its group's λ
    (``joint_groups``; with one group, λ_t for every joint). With several groups λ_t is the
    joints' mean of their groups' λ.
    """

    theta: np.ndarray
    x: np.ndarray
    u_fb: np.ndarray
    u: np.ndarray
    u_mod: np.ndarray
    p: np.ndarray
    lam: np.ndarray
    lam_learn: np.ndarray
    xhat: np.ndarray
    pred_sq: np.ndarray
    hidden: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray
    lam_joint: np.ndarray

    @classmethod
    def empty(cls, spec: ArchitectureSpec, steps: int) -> EpochLog:
        """A log of zeros, sized for ``spec`` and ``steps`` control steps.

        Parameters
        ----------
        spec
            The architecture.
        steps
            Control steps T of an epoch.

        Returns
        -------
        EpochLog
            float64 arrays of the shapes in the class docstring.
        """
        n, j, nets = spec.n_modules, spec.n_joints, 3 * spec.n_modules
        shapes = (spec.forward, spec.inverse, spec.rp)
        h = max(s.n_hidden for s in shapes)
        i = max(s.n_in for s in shapes)
        o = max(s.n_out for s in shapes)
        z = np.zeros
        return cls(
            z((steps + 1, j)), z((steps + 1, j)), z((steps + 1, j)), z((steps, j)), z((steps, n, j)),
            z((steps, n)), z((steps, n)), z((steps, n)), z((steps, n, j)), z((steps, n)),
            z((nets, steps + 1, h)), z((nets, steps, i)), z((nets, steps, o)), z((steps, j, n)),
        )


# ------------------------------------------------------------------ the step equations


@numba.njit(cache=True)
def posterior(log_prior, pred_sq, have_prediction, sigma, lam):
    """(5.2)+(5.3) from log priors: λ^i ∝ exp(log_prior^i − |x − x̂^i|²/2σ²), max subtracted.

    Parameters
    ----------
    log_prior
        (n,) log of each module's prior; may be the same array as ``lam``.
    pred_sq
        (n,) |x_t − x̂_t^i|² of the predictions made at t − 1.
    have_prediction
        False at t = 0: λ from the priors alone.
    sigma
        σ of the likelihoods.
    lam
        (n,) written: the responsibilities, summing to 1.
    """
    n = log_prior.shape[0]
    top = -np.inf
    for i in range(n):
        a = log_prior[i]
        if have_prediction:
            a -= pred_sq[i] / (2.0 * sigma * sigma)
        lam[i] = a
        if a > top:
            top = a
    total = 0.0
    for i in range(n):
        lam[i] = math.exp(lam[i] - top)
        total += lam[i]
    for i in range(n):
        lam[i] /= total


@numba.njit(cache=True)
def responsibilities(p, pred_sq, have_prediction, sigma, lam):
    """(5.2)+(5.3): λ^i = p^i l^i / Σ_j p^j l^j with l^i = exp(−|x − x̂^i|²/2σ²)/√(2πσ²).

    Log domain with the maximum subtracted (the common factor 1/√(2πσ²) cancels), so λ
    is finite and sums to 1 even when every l underflows.

    Parameters
    ----------
    p
        (n,) the priors p^i (clipped to 1e-300 before the log).
    pred_sq
        (n,) |x_t − x̂_t^i|² of the predictions made at t − 1.
    have_prediction
        False at t = 0, where λ = p / Σ p.
    sigma
        σ of the likelihoods.
    lam
        (n,) written: the responsibilities.
    """
    for i in range(p.shape[0]):
        lam[i] = math.log(max(p[i], _TINY))
    posterior(lam, pred_sq, have_prediction, sigma, lam)  # reads log_prior[i] before writing lam[i]


@numba.njit(cache=True)
def learning_responsibilities(lam, proportion, out):
    """Thesis §6.4.4 error proportion: the winning λ × P, then renormalised (learning only).

    Parameters
    ----------
    lam
        (n,) the responsibilities λ_t.
    proportion
        P.
    out
        (n,) written: λ̃_t.
    """
    n = lam.shape[0]
    win = 0
    for i in range(1, n):
        if lam[i] > lam[win]:
            win = i
    total = 0.0
    for i in range(n):
        out[i] = lam[i] * proportion if i == win else lam[i]
        total += out[i]
    for i in range(n):
        out[i] /= total


@numba.njit(cache=True)
def _activate(w, nets, k, t, memory, log, h_out, y_out):
    """Run network k at step t on ``log.inputs[k, t]`` with context ``log.hidden[k, t]``
    (``memory`` 0: the cleared memory ``log.hidden[k, 0]`` = 0 at every step, a feedforward net)."""
    off, n_in, n_hid, n_out = nets[k, 0], nets[k, 1], nets[k, 2], nets[k, 3]
    elman_forward(w, off, n_in, n_hid, n_out, log.inputs[k, t], log.hidden[k, t if memory else 0], h_out, y_out)
    for j in range(n_hid):
        log.hidden[k, t + 1, j] = h_out[j]
    for o in range(n_out):
        log.outputs[k, t, o] = y_out[o]


@numba.njit(cache=True)
def _backprop(w, g, nets, k, t, depth, memory, log, err, scale, d_h, d_prev, pair):
    """(5.6) for network k's output of step t; ``memory`` 0 (a feedforward net): step t
    alone, seen as the first step of an epoch (context 0, so W_ctx gets no change and
    nothing flows into earlier steps), ``pair`` (2, ≥ H) scratch for its [0, h_t]."""
    off, n_in, n_hid, n_out = nets[k, 0], nets[k, 1], nets[k, 2], nets[k, 3]
    if memory:
        elman_backward(w, g, off, n_in, n_hid, n_out, log.inputs[k], log.hidden[k], t, depth,
                       log.outputs[k, t], err, scale, d_h, d_prev)
        return
    for j in range(n_hid):
        pair[0, j] = 0.0
        pair[1, j] = log.hidden[k, t + 1, j]
    elman_backward(w, g, off, n_in, n_hid, n_out, log.inputs[k, t:t + 1], pair, 0, 1,
                   log.outputs[k, t], err, scale, d_h, d_prev)


@numba.njit(cache=True)
def _learn(w, g, nets, ip, fp, t, targets_rad, log, err, d_h, d_prev, lik, pair, learn_joint):
    """(5.6) learning of every network from step t's errors (x_{t+1} is known).

    Online (the thesis) applies the change after the step; ``batch`` only sums it in ``g``
    (``run_epoch`` applies the sum after the epoch). ``lik`` = l_t / Σ l_t (``likelihood``).
    With several joint groups each output j's error is gated by its group's λ̃ (``learn_joint``
    (J, n)) instead of the network's by λ̃^i.
    """
    n, nj, depth = ip[IP_MODULES], ip[IP_JOINTS], ip[IP_DEPTH]
    M = fp[FP_M]
    lam_l = log.lam_learn[t]
    rp_target = ip[IP_RP_TARGET]
    grouped = ip[IP_GROUPS] > 1
    own_target = ip[IP_INV_TARGET] == 1
    # the shared direct weights' rate factor e^(−e/τ_s) (τ_s > 0), e = epochs learnt: once per step, not per module
    fade = math.exp(-w[ip[IP_STATE]] / fp[FP_SKIP_SHARED_EPOCHS]) if fp[FP_SKIP_SHARED_EPOCHS] > 0.0 else 1.0
    for i in range(n):
        gate = 1.0 if grouped else lam_l[i]  # grouped: per output, in err
        # forward model: error x_{t+1} − x̂_{t+1}^i, gated by λ̃^i
        for j in range(nj):
            err[j] = log.x[t + 1, j] - log.xhat[t, i, j]
            if grouped:
                err[j] *= learn_joint[j, i]
        _backprop(w, g, nets, 3 * i + FWD, t, depth, ip[IP_MEMORY + FWD], log, err, fp[FP_RATE_FWD] * gate,
                  d_h, d_prev, pair)
        # inverse model: error u_fb,t+1 in sigmoid-output units (u = M(2y − 1) ⇒ Δy = Δu/2M);
        # under the feedback fade the error keeps the full K: K(θ'_t − θ_{t+1})/2M
        for j in range(nj):
            if ip[IP_FADE]:
                err[j] = fp[FP_K] * (targets_rad[t, j] - log.theta[t + 1, j]) / (2.0 * M * fp[FP_HEADROOM])
            else:
                err[j] = log.u_fb[t + 1, j] / (2.0 * M * fp[FP_HEADROOM])
            if own_target:  # towards the whole command: + (Σ_k λ_t^k u_t^k − u_t^i)/2MH
                err[j] += (log.u[t, j] - log.u_fb[t, j] - log.u_mod[t, i, j]) / (2.0 * M * fp[FP_HEADROOM])
            if grouped:
                err[j] *= learn_joint[j, i]
        _backprop(w, g, nets, 3 * i + INV, t, depth, ip[IP_MEMORY + INV], log, err, fp[FP_RATE_INV] * gate,
                  d_h, d_prev, pair)
        if ip[IP_SKIP] >= 0:
            direct_backward(g, ip[IP_SKIP] + i * nj, log.inputs[3 * i + INV, t], nj, log.outputs[3 * i + INV, t],
                            err, fp[FP_RATE_INV] * gate, nj)
        if ip[IP_SKIP_SHARED] >= 0:  # the shared set, its rate faded (above)
            direct_backward(g, ip[IP_SKIP_SHARED], log.inputs[3 * i + INV, t], nj, log.outputs[3 * i + INV, t],
                            err, fp[FP_RATE_INV] * gate * fade, nj)
        # responsibility predictor, not multiplied by λ again: thesis λ̃^i − p^i;
        # posterior λ^i − p^i; likelihood l^i/Σl − p^i
        if rp_target == RPT_POSTERIOR:
            err[0] = log.lam[t, i] - log.p[t, i]
        elif rp_target == RPT_LIKELIHOOD:
            err[0] = lik[i] - log.p[t, i]
        else:
            err[0] = lam_l[i] - log.p[t, i]
        _backprop(w, g, nets, 3 * i + RP, t, depth, ip[IP_MEMORY + RP], log, err, fp[FP_RATE_RP], d_h, d_prev, pair)
    if ip[IP_BATCH] == 0:  # online: apply now
        _apply(w, g)


@numba.njit(cache=True)
def _apply(w, g):
    for q in range(g.shape[0]):
        w[q] += g[q]
        g[q] = 0.0


@numba.njit(cache=True)
def _context_of(y):
    """The context c of a one-hot predictor input y_t (its largest entry, if above 1/2), else −1."""
    c = 0
    for k in range(1, y.shape[0]):
        if y[k] > y[c]:
            c = k
    return c if y[c] > 0.5 else -1


@numba.njit(cache=True)
def _owned(w, own, n, nc, c, i, exclusive):
    """o_c^i = max over the other contexts seen (N > 0) of module i's mean λ F[c′, i]; ``exclusive``:
    and at least max_j F[c, j] − F[c, i], what module i owns of c less than c's main module."""
    o = 0.0
    for k in range(nc):
        if k != c and w[own + nc * n + k] > 0.0:
            o = max(o, w[own + k * n + i])
    if exclusive and w[own + nc * n + c] > 0.0:
        top = 0.0
        for j in range(n):
            top = max(top, w[own + c * n + j])
        o = max(o, top - w[own + c * n + i])
    return o


@numba.njit(cache=True)
def _priors(ip, fp, w, t, c, nc, gamma, log, a, temporal):
    """log of the priors of (5.3) for a variant: log p_t^i − β log(n f^i) + log π_t^i − γ o_c^i.

    The conscience term (usages f^i in ``w`` at ``ip[IP_STATE] + 1``) when on; the
    temporal prior π_t^i = (1 − α) λ_{t−1}^i + α/n from t = 1 when on and ``temporal``
    (the joint groups add their own); the ownership term (γ_e = ``gamma``) when on and
    y_t is one-hot (c its context of nc, else −1).
    """
    n = ip[IP_MODULES]
    beta, alpha = fp[FP_BALANCE], fp[FP_SWITCH]
    usage = ip[IP_STATE] + 1
    own = ip[IP_OWNERSHIP]
    for i in range(n):
        v = math.log(max(log.p[t, i], _TINY))
        if ip[IP_CONSCIENCE]:
            v -= beta * math.log(max(n * w[usage + i], _TINY))
        if temporal and ip[IP_TEMPORAL] and t > 0:
            v += math.log(max((1.0 - alpha) * log.lam[t - 1, i] + alpha / n, _TINY))
        if c >= 0:
            v -= gamma * _owned(w, own, n, nc, c, i, ip[IP_OWN_EXCLUSIVE] == 1)
        a[i] = v


@numba.njit(cache=True)
def _update_ownership(w, own, n, nc, c, lam):
    """F[c, i] ← F[c, i] + (λ_t^i − F[c, i]) / N[c] after N[c] += 1: the mean λ of each
    module over the learning steps of context c of nc."""
    w[own + nc * n + c] += 1.0
    count = w[own + nc * n + c]
    for i in range(n):
        w[own + c * n + i] += (lam[i] - w[own + c * n + i]) / count


def epoch_sigma(spec: ArchitectureSpec, epochs_learnt: float) -> float:
    """σ of an epoch: the configured σ, or annealed σ + (σ_0 − σ) e^(−e/τ) (``anneal``, ``hmm``).

    Parameters
    ----------
    spec
        The architecture.
    epochs_learnt
        e, the epochs learnt before this one.

    Returns
    -------
    float
        σ_e.
    """
    if not spec.scheme.anneal:
        return spec.sigma
    return spec.sigma + (spec.sigma_start - spec.sigma) * math.exp(-epochs_learnt / spec.sigma_epochs)


def join_window(context: np.ndarray, window: int) -> np.ndarray:
    """Which join each step's motor noise belongs to (module docstring, "Motor noise at the joins").

    Parameters
    ----------
    context
        (T,) the movement of every step.
    window
        W: the steps after each change of movement that get the noise.

    Returns
    -------
    np.ndarray
        int64 (T,): k for the first W steps of the movement after the k-th change (a shorter
        movement's window ends at the next change), −1 elsewhere.

    Examples
    --------
    >>> join_window(np.array([0, 0, 0, 1, 1, 1, 1, 2]), 2).tolist()
    [-1, -1, -1, 0, 0, -1, -1, 1]
    """
    context = np.asarray(context)
    join = np.full(context.shape[0], -1, dtype=np.int64)
    for k, start in enumerate(np.flatnonzero(context[1:] != context[:-1]) + 1):
        join[start : start + window] = k
    return join


@numba.njit(cache=True, inline="always")  # inlined: as fast as one long body
def _predict(w, nets, ip, fp, t, targets, targets_rad, context, prior, log, h_tmp, y_tmp):
    """The priors p_t^i = RP_i(y_t) (or RP_i([y_t, x_t]), or ``prior[t, 0]`` where given) and
    commands u_t^i = M(2·INV_i([x_t, x'_t]) − 1) (or [x_t, v'_t], ``inverse_input = "change"``)."""
    n, nj, nc = ip[IP_MODULES], ip[IP_JOINTS], context.shape[1]
    M = fp[FP_M]
    x_t = log.x[t]
    for i in range(n):
        k = 3 * i + RP
        for c in range(nc):  # element loops, not slices: no shape-mismatch error path to compile
            log.inputs[k, t, c] = context[t, c]
        if ip[IP_RP_STATE]:
            for j in range(nj):
                log.inputs[k, t, nc + j] = x_t[j]
        _activate(w, nets, k, t, ip[IP_MEMORY + RP], log, h_tmp, y_tmp)
        log.p[t, i] = prior[t, 0, i] if prior.shape[0] > 0 else y_tmp[0]
    for i in range(n):
        k = 3 * i + INV
        for j in range(nj):
            log.inputs[k, t, j] = x_t[j]
        if ip[IP_INV_INPUT]:  # "change": v'_t = (θ'_t − θ_t)/Δt in the output's units
            for j in range(nj):
                log.inputs[k, t, nj + j] = ((targets_rad[t, j] - log.theta[t, j]) / fp[FP_DT] / M + 1.0) / 2.0
        else:
            for j in range(nj):
                log.inputs[k, t, nj + j] = targets[t, j]
        _activate(w, nets, k, t, ip[IP_MEMORY + INV], log, h_tmp, y_tmp)
        if ip[IP_SKIP] >= 0 or ip[IP_SKIP_SHARED] >= 0:  # y_j = σ(net_j + s_j (v'_j − 1/2))
            add_directs(w, ip[IP_SKIP], i, ip[IP_SKIP_SHARED], log.inputs[k, t], nj, y_tmp, nj)
            for j in range(nj):
                log.outputs[k, t, j] = y_tmp[j]
        for j in range(nj):  # ±H·M, clipped to the command range ±M (H = 1: the thesis' M(2y − 1))
            log.u_mod[t, i, j] = min(max(M * fp[FP_HEADROOM] * (2.0 * y_tmp[j] - 1.0), -M), M)


@numba.njit(cache=True)
def _group_responsibilities(w, ip, fp, t, sigma, gamma, c, nc, log, log_prior, scratch, prior):
    """λ_t^{g,i} of every joint group g (module docstring, "Responsibilities per joint group").

    (5.2)+(5.3) with the variant's priors, each group's likelihood from its own joints'
    prediction errors and, with the temporal prior, its own λ_{t−1}; every joint of g gets
    λ^g (``log.lam_joint``), and λ_t is the joints' mean, Σ_g (J_g / J) λ^g. Given priors of
    every group (``prior`` (T, G, n)), group g's replace p_t. ``scratch``: (2, n).
    """
    n, nj, ng = ip[IP_MODULES], ip[IP_JOINTS], ip[IP_GROUPS]
    lam_g, sq = scratch[0], scratch[1]
    alpha = fp[FP_SWITCH]
    _priors(ip, fp, w, t, c, nc, gamma, log, log_prior, False)
    for i in range(n):
        log.lam[t, i] = 0.0
    for grp in range(ng):
        first, count = -1, 0
        for i in range(n):
            sq[i] = 0.0  # the group's |x_t − x̂_t^i|², from the predictions made at t − 1
        for j in range(nj):
            if ip[N_IP + j] != grp:
                continue
            if first < 0:
                first = j
            count += 1
            if t > 0:
                for i in range(n):
                    e = log.x[t, j] - log.xhat[t - 1, i, j]
                    sq[i] += e * e
        for i in range(n):
            a = log_prior[i]
            if prior.shape[0] > 0 and prior.shape[1] == ng and grp > 0:  # the group's own given prior
                a += math.log(max(prior[t, grp, i], _TINY)) - math.log(max(prior[t, 0, i], _TINY))
            if ip[IP_TEMPORAL] and t > 0:
                a += math.log(max((1.0 - alpha) * log.lam_joint[t - 1, first, i] + alpha / n, _TINY))
            lam_g[i] = a
        posterior(lam_g, sq, t > 0, sigma, lam_g)
        for j in range(nj):
            if ip[N_IP + j] == grp:
                for i in range(n):
                    log.lam_joint[t, j, i] = lam_g[i]
        for i in range(n):
            log.lam[t, i] += lam_g[i] * count / nj


@numba.njit(cache=True, inline="always")  # inlined: as fast as one long body
def _command(w, ip, fp, t, sigma, gamma, feedforward, c, nc, log, log_prior, ones, lik, scratch, prior):
    """(5.2) likelihoods of the predictions made at t − 1, (5.3) λ_t, (5.5) u_t = u_fb,t + Σ_i λ_t^i u_t^i.

    λ_t with the variant's priors (per joint group when there are several); ``lik`` = l_t / Σ l_t
    for the ``likelihood`` target; ``scratch`` (2, n) for the groups.
    """
    n, nj = ip[IP_MODULES], ip[IP_JOINTS]
    pred_prev = log.pred_sq[max(t - 1, 0)]
    if ip[IP_GROUPS] > 1:
        _group_responsibilities(w, ip, fp, t, sigma, gamma, c, nc, log, log_prior, scratch, prior)
    elif ip[IP_CONSCIENCE] == 0 and ip[IP_TEMPORAL] == 0 and ip[IP_OWNERSHIP] < 0:
        responsibilities(log.p[t], pred_prev, t > 0, sigma, log.lam[t])
    else:
        _priors(ip, fp, w, t, c, nc, gamma, log, log_prior, True)
        posterior(log_prior, pred_prev, t > 0, sigma, log.lam[t])
    if ip[IP_GROUPS] <= 1:
        for j in range(nj):
            for i in range(n):
                log.lam_joint[t, j, i] = log.lam[t, i]
    if ip[IP_RP_TARGET] == RPT_LIKELIHOOD:
        responsibilities(ones, pred_prev, t > 0, sigma, lik)
    for j in range(nj):
        u = log.u_fb[t, j]
        if feedforward:
            for i in range(n):
                u += log.lam_joint[t, j, i] * log.u_mod[t, i, j]
        log.u[t, j] = u


@numba.njit(cache=True, inline="always")  # inlined: as fast as one long body
def _forward_models(w, nets, ip, fp, t, log, h_tmp, y_tmp):
    """x̂_{t+1}^i = FWD_i([x_t, c]), c = own u_t^i (paired) or u_t (efference), scaled to [0, 1]."""
    n, nj = ip[IP_MODULES], ip[IP_JOINTS]
    M = fp[FP_M]
    for i in range(n):
        k = 3 * i + FWD
        for j in range(nj):
            log.inputs[k, t, j] = log.x[t, j]
        for j in range(nj):
            u = log.u_mod[t, i, j] if ip[IP_COUPLING] == 0 else log.u[t, j]
            log.inputs[k, t, nj + j] = (u / M + 1.0) / 2.0
        _activate(w, nets, k, t, ip[IP_MEMORY + FWD], log, h_tmp, y_tmp)
        for j in range(nj):
            log.xhat[t, i, j] = y_tmp[j]


@numba.njit(cache=True, inline="always")  # inlined: as fast as one long body
def _outcome(ip, gain, t, targets_rad, log):
    """Once x_{t+1} is measured: |x_{t+1} − x̂_{t+1}^i|², and (5.4) u_fb,t+1 = K(θ'_t − θ_{t+1}), K = ``gain``."""
    n, nj = ip[IP_MODULES], ip[IP_JOINTS]
    for i in range(n):
        s = 0.0
        for j in range(nj):
            e = log.x[t + 1, j] - log.xhat[t, i, j]
            s += e * e
        log.pred_sq[t, i] = s
    for j in range(nj):
        log.u_fb[t + 1, j] = gain * (targets_rad[t, j] - log.theta[t + 1, j])


@numba.njit(cache=True)
def run_epoch(w, g, nets, ip, fp, targets, targets_rad, context, prior, noise, plant, log, learn, feedforward):
    """One epoch from the robot's current (reset) state; fills ``log``; learns if ``learn``.

    The steps are those of the module docstring, in its order. The networks' memories
    start cleared (zeros). The variant's state (end of ``w``) changes only when learning:
    usages after every step, the epoch count after the epoch.

    Parameters
    ----------
    w, g
        The weight vector (changed in place when learning) and a scratch vector of its
        length for the weight changes.
    nets, ip, fp
        ``ArchitectureSpec.net_table()``, ``.iparams()`` and ``.fparams()``.
    targets, targets_rad
        (T, J) the targets x'_t scaled to [0, 1], and the same in radians (θ'_t, the
        target for t + 1).
    context
        (T, C) the predictors' input y_t.
    prior
        (T, 1, n) priors p_t in place of the predictors' outputs (recognition without the
        label, ``imitate("no_context")``), (T, G, n) one per joint group, or (0, 1, n): the
        predictors' own.
    noise
        (T, J) motor noise (rad/s) added to the command the robot receives at each step
        (``command_noise``; the logged u_t stays the command the architecture formed), or
        (0, J): none.
    plant
        ``Plant.of(robot)``; the robot is stepped from its current state.
    log
        ``EpochLog.empty(spec, T)``, overwritten.
    learn
        Apply (5.6) after every step (or, ``learning = "batch"``, after the epoch).
    feedforward
        False switches the modules off (u = u_fb: the feedback controller alone).
    """
    n, nj = ip[IP_MODULES], ip[IP_JOINTS]
    state = ip[IP_STATE]
    sigma = fp[FP_SIGMA]
    if ip[IP_ANNEAL]:  # σ_e = σ + (σ_0 − σ) e^(−e/τ), e = epochs learnt so far
        sigma = sigma + (fp[FP_SIGMA_START] - sigma) * math.exp(-w[state] / fp[FP_SIGMA_EPOCHS])
    gamma = fp[FP_OWNERSHIP]
    if ip[IP_OWNERSHIP] >= 0 and fp[FP_OWNERSHIP_ONSET] > 0.0:  # the ownership prior's onset γ_e = γ (1 − e^(−e/τ_γ)), e = epochs learnt so far
        gamma *= 1.0 - math.exp(-w[state] / fp[FP_OWNERSHIP_ONSET])
    gain = fp[FP_K]
    if ip[IP_FADE] and learn:  # K_e = K_end + (K − K_end) e^(−e/τ_K), e = epochs learnt so far
        gain = fp[FP_K_END] + (gain - fp[FP_K_END]) * math.exp(-w[state] / fp[FP_K_EPOCHS])
    eta = fp[FP_USAGE_RATE]
    size = largest_layer(nets)
    h_tmp = np.empty(size)
    y_tmp = np.empty(size)
    err = np.empty(size)
    d_h = np.empty(size)
    d_prev = np.empty(size)
    pair = np.empty((2, size))
    log_prior = np.empty(n)
    scratch = np.empty((2, n))
    learn_joint = np.empty((nj, n))  # λ̃ of each joint's group (several groups)
    lik = np.zeros(n)
    ones = np.ones(n)
    sent = np.empty(nj)
    log.hidden[:, 0, :] = 0.0  # memories cleared
    if ip[IP_BATCH]:
        g[:] = 0.0
    for j in range(nj):
        log.theta[0, j] = plant.qpos[plant.qpos_index[j]]
        log.x[0, j] = (log.theta[0, j] - plant.lower[j]) / plant.span[j]
        log.u_fb[0, j] = 0.0  # u_fb,0 = 0
    for t in range(targets.shape[0]):
        _predict(w, nets, ip, fp, t, targets, targets_rad, context, prior, log, h_tmp, y_tmp)
        c = _context_of(context[t]) if ip[IP_OWNERSHIP] >= 0 else -1  # y_t's context, for the ownership prior
        _command(w, ip, fp, t, sigma, gamma, feedforward, c, context.shape[1], log, log_prior, ones, lik, scratch,
                 prior)
        _forward_models(w, nets, ip, fp, t, log, h_tmp, y_tmp)
        # the plant: one control step (0.05 s, 13 substeps) with u_t; measure θ_{t+1}, x_{t+1}
        if noise.shape[0] > 0:  # motor noise: the robot receives u_t + ε_t
            for j in range(nj):
                sent[j] = log.u[t, j] + noise[t, j]
            _plant_step(plant, sent, log.theta[t + 1], log.x[t + 1])
        else:
            _plant_step(plant, log.u[t], log.theta[t + 1], log.x[t + 1])
        _outcome(ip, gain, t, targets_rad, log)
        # (5.6) learning, gated by λ̃_t = the error proportion of thesis §6.4.4 (learning only)
        learning_responsibilities(log.lam[t], fp[FP_P], log.lam_learn[t])
        if ip[IP_GROUPS] > 1:
            for j in range(nj):
                learning_responsibilities(log.lam_joint[t, j], fp[FP_P], learn_joint[j])
        if learn:
            if ip[IP_CONSCIENCE]:  # usage f^i ← f^i + η(λ_t^i − f^i)
                for i in range(n):
                    w[state + 1 + i] += eta * (log.lam[t, i] - w[state + 1 + i])
            if c >= 0:
                _update_ownership(w, ip[IP_OWNERSHIP], n, context.shape[1], c, log.lam[t])
            _learn(w, g, nets, ip, fp, t, targets_rad, log, err, d_h, d_prev, lik, pair, learn_joint)
    if learn:
        if ip[IP_BATCH]:  # batch: the summed changes of the epoch, applied once
            _apply(w, g)
        if state >= 0:
            w[state] += 1.0


# -------------------------------------------------------------------------------- API


class Imitator:
    """The architecture bound to its robot and targets: runs epochs, learning or not.

    ``weights`` (``spec.n_params`` float64) are changed in place when learning. Each
    epoch resets the robot to ``targets.initial`` (zero velocities, fresh MuJoCo state)
    and clears the networks' memories, so an epoch depends only on the weights.
    ``epoch(learn=False)`` is the action-generation mode (thesis §5.5). The variants'
    state (usages, epoch count) is the tail of ``weights``: copy the weights, copy it.

    Parameters
    ----------
    spec
        The architecture.
    robot
        The robot, compiled for ``targets.joints``; the imitator steps it.
    targets
        The movement to imitate.
    weights
        (``spec.n_params``,) the starting weights, copied to float64 if they are not.

    Raises
    ------
    ValueError
        When ``weights`` does not have ``spec.n_params`` entries.
    """

    def __init__(self, spec: ArchitectureSpec, robot: Robot, targets: Targets, weights: np.ndarray):
        if weights.shape != (spec.n_params,):
            raise ValueError(f"expected {spec.n_params} weights, got shape {weights.shape}")
        if spec.control_dt != robot.control_dt:
            raise ValueError(f"the spec's control_dt {spec.control_dt} s is not the robot's {robot.control_dt} s")
        self.spec, self.robot, self.targets = spec, robot, targets
        self.weights = np.ascontiguousarray(weights, dtype=np.float64)
        self._grad = np.zeros_like(self.weights)
        self._nets, self._ip, self._fp = spec.net_table(), spec.iparams(), spec.fparams()
        self._plant = Plant.of(robot)
        self._targets_rad = np.ascontiguousarray(targets.angles, dtype=np.float64)
        self._targets_scaled = np.ascontiguousarray(robot.scale(targets.angles))
        self._context = np.ascontiguousarray(targets.context_signal())
        self._no_noise = np.zeros((0, spec.n_joints))
        self.log = EpochLog.empty(spec, targets.steps)
        self._logs = {targets.steps: self.log}  # one log per sequence length imitated

    @property
    def targets_scaled(self) -> np.ndarray:
        """(T, J) the target angles scaled to [0, 1] by the robot's ranges."""
        return self._targets_scaled

    @property
    def usage(self) -> np.ndarray | None:
        """The conscience's usages f^i (a copy), or None for variants without one."""
        if not self.spec.scheme.conscience:
            return None
        start = self.spec.n_net_params + 1
        return self.weights[start : start + self.spec.n_modules].copy()

    @property
    def ownership(self) -> np.ndarray | None:
        """(C, n) each module's mean λ over the learning steps of each context (the
        ownership prior's F, a copy; a row of zeros for a context not seen), or None when off."""
        if self.spec.ownership <= 0:
            return None
        start = self.spec.n_net_params + 1 + self.spec.n_modules
        return self.weights[start : start + self.spec.n_contexts * self.spec.n_modules].reshape(
            self.spec.n_contexts, self.spec.n_modules).copy()

    @property
    def sigma(self) -> float:
        """σ of the next epoch (annealed for ``anneal``/``hmm``)."""
        learnt = self.weights[self.spec.n_net_params] if self.spec.n_state else 0.0
        return epoch_sigma(self.spec, float(learnt))

    def constant_context(self, targets: Targets | None = None) -> np.ndarray:
        """(T, C) the constant control input (1/C, …, 1/C) in place of the context.

        Parameters
        ----------
        targets
            The targets it is for (their T); None: this imitator's.

        Returns
        -------
        np.ndarray
            The input of ``targets.context = "constant"``.
        """
        targets = self.targets if targets is None else targets
        return np.full((targets.steps, len(targets.labels)), 1.0 / len(targets.labels))

    def _bound(self, targets: Targets | None) -> tuple[Targets, np.ndarray, np.ndarray, np.ndarray, EpochLog]:
        """(targets, scaled, radians, context signal, log) of the sequence an epoch imitates."""
        if targets is None or targets is self.targets:
            return self.targets, self._targets_scaled, self._targets_rad, self._context, self.log
        if targets.joints != self.targets.joints or len(targets.labels) != len(self.targets.labels):
            raise ValueError(f"targets over {targets.joints} with {len(targets.labels)} contexts do not fit an "
                             f"imitator of {self.targets.joints} with {len(self.targets.labels)}")
        log = self._logs.get(targets.steps)
        if log is None:
            log = self._logs[targets.steps] = EpochLog.empty(self.spec, targets.steps)
        rad = np.ascontiguousarray(targets.angles, dtype=np.float64)
        return (targets, np.ascontiguousarray(self.robot.scale(rad)), rad,
                np.ascontiguousarray(targets.context_signal()), log)

    def epoch(self, learn: bool = True, feedforward: bool = True, feedback_gain: float | None = None,
              context: np.ndarray | None = None, prior: np.ndarray | None = None,
              targets: Targets | None = None) -> EpochLog:
        """Run one epoch from ``targets.initial``.

        ``feedback_gain``, ``context``, ``prior`` and ``targets`` hold for this epoch only
        (they are arguments of ``run_epoch``, nothing is stored); left out, the epoch is the
        configured one. Other targets (a training curriculum's movement order, one movement
        alone) share the weights; only their arrays and a log of their T are made.

        Parameters
        ----------
        learn
            Change the weights (and the variant's state); False is action generation.
        feedforward
            False switches the modules off: the feedback controller alone.
        feedback_gain
            K (1/s) of this epoch in place of ``spec.feedback_gain``; 0 switches the
            feedback controller off (u = Σ λ u^i, the inverse models alone).
        context
            (T, C) the predictors' input y_t in place of the targets' context signal,
            e.g. ``constant_context()``.
        prior
            (T, n) priors p_t in place of the predictors' outputs, e.g. the recognised
            responsibilities of ``recognised_priors()``, or (T, G, n) one per joint group
            (``recognised_group_priors()``).
        targets
            The sequence to imitate in place of ``self.targets`` (same joints and
            contexts, any T), the robot starting at its ``initial``.

        Returns
        -------
        EpochLog
            The log of T steps (``self.log`` for this imitator's T), overwritten by the next
            epoch of that T.

        Raises
        ------
        ValueError
            When ``context``, ``prior`` or ``targets`` does not fit.
        """
        fp = self._fp
        if feedback_gain is not None:  # K and K_end both: a faded K gives it too
            fp = fp.copy()
            fp[FP_K] = fp[FP_K_END] = feedback_gain
        targets, scaled, rad, own_context, log = self._bound(targets)
        signal = own_context if context is None else np.ascontiguousarray(context, dtype=np.float64)
        if signal.shape != own_context.shape:
            raise ValueError(f"expected a context of shape {own_context.shape}, got {signal.shape}")
        n, steps = self.spec.n_modules, targets.steps
        given = np.zeros((0, 1, n)) if prior is None else np.asarray(prior, dtype=np.float64)
        if given.ndim == 2:
            given = given[:, None, :]
        if prior is not None and given.shape not in ((steps, 1, n), (steps, self.spec.n_groups, n)):
            raise ValueError(f"expected priors of shape {(steps, n)} or {(steps, self.spec.n_groups, n)} "
                             f"(one per joint group), got {np.shape(prior)}")
        given = np.ascontiguousarray(given)
        self.robot.reset(targets.initial)
        run_epoch(self.weights, self._grad, self._nets, self._ip, fp, scaled, rad, signal, given,
                  self._motor_noise(targets) if learn else self._no_noise, self._plant, log,
                  bool(learn), bool(feedforward))
        if learn and self.spec.adaptive_noise:  # the next epoch's σ_u,j: this one's RMS of u_fb,j
            self.weights[-self.spec.n_joints:] = np.sqrt(np.mean(log.u_fb[1:] ** 2, axis=0))
        return log

    def _motor_noise(self, targets: Targets) -> np.ndarray:
        """ε_t ~ N(0, σ_u²) per step and joint for a learning epoch of ``targets`` (``command_noise``
        σ_u, or ``noise_sigma`` per joint), on the steps of ``join_window`` when one is set,
        drawn from ``default_rng([noise_seed, epochs learnt])``: the same epoch gets the same
        noise, after a resume too; (0, J) when off."""
        spec = self.spec
        if not spec.has_noise:
            return self._no_noise
        epoch = int(self.weights[spec.n_net_params])
        rng = np.random.default_rng([spec.noise_seed, epoch])
        if spec.adaptive_noise:
            sigma = self.weights[-spec.n_joints:]
        else:
            sigma = np.asarray(spec.noise_sigma) if spec.noise_sigma else spec.command_noise
        if spec.noise_window <= 0:
            return rng.normal(0.0, 1.0, size=(targets.steps, spec.n_joints)) * sigma
        join = join_window(targets.context, spec.noise_window)
        if join.max(initial=-1) < 0:  # one movement alone (a sequential curriculum's block): no join
            return self._no_noise
        if spec.noise_hold:
            draws = rng.normal(0.0, 1.0, size=(int(join.max()) + 1, spec.n_joints))
            return np.where(join[:, None] >= 0, draws[join], 0.0) * sigma
        return rng.normal(0.0, 1.0, size=(targets.steps, spec.n_joints)) * sigma * (join >= 0)[:, None]

    def recognised_priors(self, settings: RecognitionSettings = DEFAULT_SETTINGS,
                          targets: Targets | None = None) -> np.ndarray:
        """The responsibilities recognised from the targets alone (``imitation.recognition``).

        Parameters
        ----------
        settings
            α and κ of the recognition filter.
        targets
            Another demonstration (``epoch``); None: this imitator's targets.

        Returns
        -------
        np.ndarray
            (T, n) λ_t of the demonstration, from the modules' own inverse and forward models.
        """
        demo = self._demonstration(targets)
        return filter_responsibilities(*self._evidence(demo), settings, demonstration_motion(demo))

    def recognised_group_priors(self, settings: RecognitionSettings = DEFAULT_SETTINGS,
                                targets: Targets | None = None) -> np.ndarray:
        """The responsibilities recognised per joint group, each from its own joints' errors and motion.

        Why: a demonstration that moves one limb as one movement and another as another (a
        composite the modules never saw whole) has no single module; recognised per group,
        each group gets its own (module docstring, "Responsibilities per joint group").

        Parameters
        ----------
        settings
            The recognition filter's numbers.
        targets
            Another demonstration (``epoch``); None: this imitator's targets.

        Returns
        -------
        np.ndarray
            (T, G, n) λ_t of every group (G = 1: ``recognised_priors()``'s).
        """
        demo = self._demonstration(targets)
        groups = np.asarray(self.spec.joint_groups or (0,) * self.spec.n_joints)
        evidence = group_evidence(self.weights, self._nets, self.spec.output_gain, demo, self._plant.span,
                                  self.robot.control_dt, groups, *self._evidence_options())
        return np.stack([filter_responsibilities(*evidence[g], settings, demonstration_motion(demo[:, groups == g]))
                         for g in range(self.spec.n_groups)], axis=1)

    def demonstration_evidence(self, targets: Targets | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every module's forward and inverse errors along the targets (``recognition.module_evidence``).

        Parameters
        ----------
        targets
            Another demonstration (``epoch``); None: this imitator's targets.

        Returns
        -------
        tuple of np.ndarray
            (T, n) e_f and (T, n) e_u; the demonstration is ``targets.initial``, then the targets.
        """
        return self._evidence(self._demonstration(targets))

    def _evidence(self, demo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``demonstration_evidence`` of the (T + 1, J) scaled postures ``demo``."""
        return module_evidence(self.weights, self._nets, self.spec.output_gain, demo, self._plant.span,
                               self.robot.control_dt, *self._evidence_options())

    def _evidence_options(self) -> tuple[tuple[bool, bool], bool, float, int, int]:
        """``module_evidence``'s memory, change, headroom and direct weights for this architecture."""
        memory = (NETWORK_KINDS[FWD] in self.spec.memory, NETWORK_KINDS[INV] in self.spec.memory)
        return (memory, self.spec.inverse_input == "change", self.spec.output_headroom, self.spec.skip_offset,
                self.spec.shared_skip_offset)

    def demonstration_motion(self, targets: Targets | None = None) -> np.ndarray:
        """(T,) the demonstrator's motion |d_t+1 − d_t| in the scaled postures (``recognition.demonstration_motion``)."""
        return demonstration_motion(self._demonstration(targets))

    def _demonstration(self, targets: Targets | None) -> np.ndarray:
        """(T + 1, J) the demonstration watched: ``targets.initial``, then the targets, scaled to [0, 1]."""
        targets, scaled, _, _, _ = self._bound(targets)
        return np.vstack([self.robot.scale(targets.initial)[None, :], scaled])

    def imitate(self, mode: str, targets: Targets | None = None) -> EpochLog:
        """One action-generation epoch (learning off) in one of ``TEST_MODES``.

        Parameters
        ----------
        mode
            ``feedback`` (as trained), ``feedforward`` (K = 0: the inverse models alone) or
            ``no_context`` (no label: the priors recognised from the targets,
            ``recognised_priors()``, from the whole body: the dances' movements are
            movements of the whole body; ``dance compose`` recognises per joint group),
            ``no_context_feedforward`` (neither).
        targets
            Another sequence to imitate (``epoch``); None: this imitator's.

        Returns
        -------
        EpochLog
            As ``epoch``, overwritten by the next epoch.

        Raises
        ------
        ValueError
            For another mode.
        """
        if mode not in TEST_MODES:
            raise ValueError(f"unknown mode {mode!r}; modes are {', '.join(TEST_MODES)}")
        feedback, given_context = TEST_MODES[mode]
        return self.epoch(learn=False, feedback_gain=None if feedback else 0.0,
                          context=None if given_context else self.constant_context(targets),
                          prior=None if given_context else self.recognised_priors(targets=targets), targets=targets)
