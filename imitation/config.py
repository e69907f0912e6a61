"""Experiment configuration: typed dataclasses, loaded from TOML, validated at the edge.

An experiment file (``imitation/experiments/NAME.toml`` or any ``CONFIG.toml``) has the
tables ``[robot]``, ``[targets]``, ``[architecture]`` and ``[run]`` (see ``ks.toml`` for
every key with its meaning). ``--set KEY=VALUE`` overrides one value by its dotted key
(``--set architecture.sigma=0.1``); values are parsed by the type of the field. Every
problem — a TOML syntax error, an unknown key, a wrong type, a value out of range, network
sizes that do not fit the joints — is an ``InputError`` naming the file (or ``--set``),
the key and what is allowed, raised before any work starts. ``dance.core.typed_toml``
reads the tables by the dataclasses' field types, with the ranges and checks of single
keys in the fields' metadata; the checks across keys are the ``_check_*`` functions here.

``load_config`` gives an ``ExperimentConfig``; ``resolve`` fills the derived defaults
(network sizes, per-network learning rates) once the number of contexts is known, and
``to_toml`` writes the resolved config back (the run directory's ``config.toml``).
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, get_args, get_origin

import numpy as np

from dance.core.errors import InputError
from dance.core.tomlfile import find_line, parse_toml
from dance.core.typed_toml import FieldError, Meta, Wording, describe, load, meta, toml_fields
from sim.joints import JOINT_NAMES, joint

from .choices import (
    COUPLINGS,
    INVERSE_INPUTS,
    INVERSE_TARGETS,
    LEARNING_MODES,
    NETWORK_KINDS,
    RP_INPUTS,
    SKIP_SHARINGS,
    VARIANTS,
)
from .experiments import experiment_names, read_experiment
from .metrics import HypothesisThresholds, change_points
from .netshape import parse_shape

if TYPE_CHECKING:  # the types only: targets are loaded by imitation.targets, the spec built on demand
    from .architecture import ArchitectureSpec
    from .targets import Targets

__all__ = [
    "CONTEXT_SIGNALS",
    "CURRICULA",
    "LEARNING_MODES",
    "NOISE_SCALES",
    "RESPONSIBILITY_GROUPS",
    "TARGET_SOURCES",
    "ArchitectureSection",
    "ExperimentConfig",
    "HypothesisThresholds",
    "RobotSection",
    "RunSection",
    "TargetsSection",
    "architecture_spec",
    "derived_noise_sigma",
    "experiment_names",
    "joint_groups",
    "limb_of",
    "load_config",
    "resolve",
    "resolve_curriculum",
    "to_toml",
]

TARGET_SOURCES = ("ks", "cheerleader", "angles")
CONTEXT_SIGNALS = ("movements", "constant")
#: how the joints are grouped for their responsibilities (imitation/architecture.py, "Responsibilities
#: per joint group"): one λ for the body (the thesis), one per limb, one per joint
RESPONSIBILITY_GROUPS = ("body", "limbs", "joints")
#: What ``command_noise`` is (``derived_noise_sigma``).
NOISE_SCALES = ("rad/s", "speed", "joins")
#: What each training epoch imitates (``imitation.curriculum``).
CURRICULA = ("fixed", "shuffled", "sequential")
MAX_MOVEMENT_STEPS = 100_000
MAX_MODULES = 64
MAX_HIDDEN = 1024
MAX_EPOCHS = 1_000_000

#: How config errors are worded: ``KEY must be ..., got VALUE``.
_WORDING = Wording(
    problem="{key} {problem}",
    got="value",
    unknown_key="unknown key {key!r}; allowed in [{table}]: {allowed}",
    unknown_top_key="unknown key {name!r}; allowed: {allowed}",
    not_a_table="must be a table [{key}]",
)


def _not_blank(text: str) -> None:
    if not text.strip():
        raise FieldError("must not be empty")


def _joint_names(names: tuple[str, ...]) -> None:
    if not names:
        raise FieldError("must list at least one joint; joints are: " + ", ".join(JOINT_NAMES))
    for name in names:
        if name not in JOINT_NAMES:
            raise FieldError(f"has unknown joint {name!r}; joints are: {', '.join(JOINT_NAMES)}")
    if len(set(names)) != len(names):
        raise FieldError("lists a joint twice")


def _step_counts(steps: tuple[int, ...]) -> None:
    for k in steps:
        if not 4 <= k <= MAX_MOVEMENT_STEPS:
            raise FieldError(f"must list step counts from 4 to {MAX_MOVEMENT_STEPS}, got {k}")


def _network_kinds(kinds: tuple[str, ...]) -> None:
    for kind in kinds:
        if kind not in NETWORK_KINDS:
            raise FieldError(f"has unknown network kind {kind!r}; kinds are: {', '.join(NETWORK_KINDS)}")
    if len(set(kinds)) != len(kinds):
        raise FieldError("lists a network kind twice")


def _net_shape(text: str) -> None:
    """A network's "IN-HIDDEN-OUT" on its own (whether it fits the joints is checked later)."""
    if not text:
        return
    try:
        shape = parse_shape(text)
    except ValueError as exc:
        raise FieldError(f"is invalid: {exc}") from None
    if shape.n_hidden > MAX_HIDDEN:
        raise FieldError(f"= {text!r}: at most {MAX_HIDDEN} hidden nodes")


def _number_or_auto(what: str, ok: Callable[[float], bool]) -> Callable[[Any], float | str]:
    """The ``parse`` hook of a key that takes a finite number for which ``ok`` holds (``what``
    says which, in the error) or "auto" (derived by ``resolve`` or at run time)."""
    def parse(value: Any) -> float | str:
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not ok(value):
            raise FieldError(f'must be {what} or "auto", got {value!r}')
        return float(value)
    return parse


#: M: "auto" from the targets' speeds (``derived_output_gain``)
_output_gain = _number_or_auto("a number of rad/s > 0", lambda v: v > 0)
#: γ: "auto" = J / 2σ² (``derived_ownership``)
_ownership = _number_or_auto("a number from 0 to 1000", lambda v: 0 <= v <= 1000)
#: σ_u: "auto" from the learner's own error (``architecture.Imitator``)
_command_noise = _number_or_auto("a number of rad/s from 0 to 100", lambda v: 0 <= v <= 100)


def derived_ownership(n_joints: int, sigma: float) -> float:
    """γ of ``ownership = "auto"``: J / 2σ², the largest log-likelihood ratio of two modules.

    States lie in [0, 1]^J, so |x − x̂|² ≤ J and ln(l^i / l^j) ≤ J / 2σ² at the configured σ
    (the annealed σ_e is larger): an owned module's prior is then outweighed by no
    likelihood (Ks and YMCA: J = 4, σ = 0.2, γ = 50).

    Parameters
    ----------
    n_joints
        J, the controlled joints.
    sigma
        σ of the likelihoods.

    Returns
    -------
    float
        γ.

    Examples
    --------
    >>> derived_ownership(4, 0.2)
    50.0
    """
    return round(n_joints / (2.0 * sigma * sigma), 6)


def derived_noise_sigma(targets: Targets, control_dt: float, a: ArchitectureSection) -> tuple[float, ...]:
    """σ_u,j per joint of ``noise_scale`` "speed" or "joins" (imitation/architecture.py, "Motor noise at the joins").

    "speed": c · RMS_t |θ'_t,j − θ'_t−1,j| / Δt (θ'_−1 = the initial pose). "joins": c · s_j / Δt,
    s_j the RMS over every ordered pair of distinct movements (a, b) of θ'_start(b),j −
    θ'_end(a),j, the jump a join of another order asks for: c is the share of it crossed in
    one control step (held for a window of W steps, c = 1/W pushes the robot by s_j).
    c = ``command_noise``.

    Parameters
    ----------
    targets
        The demonstration.
    control_dt
        The control step Δt (s).
    a
        The architecture section (``command_noise``, ``noise_scale``).

    Returns
    -------
    tuple[float, ...]
        σ_u,j (rad/s) for every joint; empty for "rad/s" (``command_noise`` is σ_u itself)
        and for "joins" with a single movement (no join).
    """
    if a.noise_scale == "rad/s" or a.command_noise == "auto":
        return ()
    if a.noise_scale == "speed":
        steps = _step_speeds(targets, control_dt)
        return tuple(float(a.command_noise * v) for v in np.sqrt(np.mean(steps ** 2, axis=0)))
    angles = np.asarray(targets.angles, dtype=np.float64)
    cuts = change_points(targets.context)
    if cuts.size == 0:
        return ()
    starts, ends = angles[np.concatenate([[0], cuts])], angles[np.concatenate([cuts, [angles.shape[0]]]) - 1]
    jumps = starts[None, :, :] - ends[:, None, :]  # (a, b, J): from the end of a to the start of b
    distinct = ~np.eye(starts.shape[0], dtype=bool)
    rms = np.sqrt(np.mean(jumps[distinct] ** 2, axis=0))
    return tuple(float(a.command_noise * s / control_dt) for s in rms)


#: the least M of "auto": the thesis' M = 2 rad/s
MIN_OUTPUT_GAIN = 2.0
#: M of "auto" holds this share of the target's step speeds (the rest is left to the feedback)
OUTPUT_GAIN_QUANTILE = 0.99
#: ... with this margin above it, so the sigmoid need not saturate there
OUTPUT_GAIN_MARGIN = 1.1


def derived_output_gain(targets: Targets, control_dt: float) -> float:
    """M of ``output_gain = "auto"``: the inverse models' range must hold the target's speeds.

    M = max(2, 1.1 · q99) rad/s, rounded up to 0.05, where q99 is the 99th percentile of the
    step speeds |θ'_t,j − θ'_t−1,j| / Δt over all steps and joints (θ'_−1 = the initial
    pose): the thesis' M = 2 where that holds the speeds (Ks 1.0, cheerleader 1.45 rad/s),
    more where a dance is faster (YMCA's letter changes: q99 = 5.1 rad/s, M = 5.65). A
    percentile, not the maximum, so that one fast step (a capture's spike, a tennis strike)
    does not spread the sigmoid's resolution over a range the rest never uses
    (docs/results.md, "Who carries the skill").

    Parameters
    ----------
    targets
        The targets to imitate.
    control_dt
        The control step Δt (s).

    Returns
    -------
    float
        M in rad/s.
    """
    speeds = np.abs(_step_speeds(targets, control_dt))
    q = float(np.quantile(speeds, OUTPUT_GAIN_QUANTILE)) if speeds.size else 0.0
    return max(MIN_OUTPUT_GAIN, round(math.ceil(OUTPUT_GAIN_MARGIN * q / 0.05 - 1e-9) * 0.05, 2))


def _step_speeds(targets: Targets, control_dt: float) -> np.ndarray:
    """(θ'_t − θ'_t−1) / Δt per step and joint, θ'_−1 the initial pose (rad/s)."""
    return np.diff(np.vstack([targets.initial[None, :], targets.angles]), axis=0) / control_dt


_NET = meta(check=_net_shape)
_RATE = meta(ge=0)


@dataclass(frozen=True)
class RobotSection:
    """Which joints the experiment moves; every other joint is welded at ``fixed`` (or 0)."""

    active: tuple[str, ...] = field(default=(), metadata=meta(expected="a list of joint names", check=_joint_names))
    fixed: dict[str, float] = field(default_factory=dict, metadata=meta(expected="a table of joint = angle (radians)"))


@dataclass(frozen=True)
class TargetsSection:
    """Where the target sequence comes from.

    ``source``: "ks" / "cheerleader" (scripted on the simulated robot, ``targets.py``) or
    "angles" (a joint-angle CSV of the capture pipeline at ``path``, produced from the raw
    capture ``raw``, with the movement segments ``segments`` where given, when missing).
    Relative paths are relative to the working directory (where the shipped experiments' paths
    start); one missing there but present beside a CONFIG.toml is named in the error.
    """

    source: str = field(default="ks", metadata=meta(choices=TARGET_SOURCES))
    path: str = ""
    raw: str = ""
    segments: str = ""  # the movement segments CSV `dance angles --segments` takes (named when the angles are missing)
    # scripted sources: steps of each movement (empty: the script's)
    movement_steps: tuple[int, ...] = field(default=(), metadata=meta(check=_step_counts))
    # the predictors' input: "movements" (one-hot) | "constant" (the control)
    context: str = field(default="movements", metadata=meta(choices=CONTEXT_SIGNALS))


@dataclass(frozen=True)
class ArchitectureSection:
    """The multiple paired models (SPEC §5); letters are the thesis' symbols."""

    modules: int = field(default=2, metadata=meta(ge=1, le=MAX_MODULES))
    # "paired" (own inverse command) | "efference" (total command)
    coupling: str = field(default="paired", metadata=meta(choices=COUPLINGS))
    # the responsibility scheme (architecture.VARIANT_SCHEMES); "thesis" = 2006
    variant: str = field(default="anneal", metadata=meta(choices=VARIANTS))
    learning: str = field(default="online", metadata=meta(choices=LEARNING_MODES))
    feedback_gain: float = field(default=2.0, metadata=meta(ge=0))  # K (1/s): u_fb = K(θ' − θ)
    # M (rad/s): inverse outputs span [−M, M]; "auto": from the targets' fastest speed (derived_output_gain)
    output_gain: float | str = field(default="auto", metadata=meta(parse=_output_gain, symbol="M"))
    # H: the inverse models' outputs span ±H·M and each module's command is clipped to ±M, so
    # the commands ±M lie inside the sigmoid's range, not at its asymptotes (1: the thesis)
    output_headroom: float = field(default=1.0, metadata=meta(ge=1, le=4, symbol="H"))
    # a direct weight from each joint's change input to its inverse output, beside the hidden
    # units (imitation/architecture.py, "Direct weights"); false: the thesis' networks
    inverse_skip: bool = False
    # whose direct weights: "own" (each module its own set), "shared" (one set every module uses
    # and learns from its own steps, as the servo they stand for is the plant's, the same in every
    # movement), or "both" (the shared set plus each module's own; the shipped experiments)
    skip_sharing: str = field(default="own", metadata=meta(choices=SKIP_SHARINGS))
    # τ_s (epochs): the shared direct weights learn at δ e^(−e/τ_s), so the modules learn one servo
    # together first and then each refines its own ("both"); 0: the shared set learns throughout
    # (the shipped experiments: 100)
    skip_shared_epochs: float = field(default=0.0, metadata=meta(ge=0))
    # what each inverse model learns towards: "mixture" (the thesis: the feedback error of the
    # mixed command, so the modules a step shares correct each other) or "own" (the whole
    # command, mixture plus feedback error, as in MOSAIC and Jacobs et al.'s competitive
    # experts: each module alone can perform what it learnt; imitation/architecture.py, "Inverse target")
    inverse_target: str = field(default="mixture", metadata=meta(choices=INVERSE_TARGETS))
    # K_end (1/s): K applied to the robot fades from feedback_gain to this (None: no fade); the
    # inverse models' error keeps feedback_gain (imitation/architecture.py, "Feedback fade")
    feedback_gain_end: float | None = field(default=None, metadata=meta(ge=0))
    feedback_epochs: float = field(default=1000.0, metadata=meta(gt=0, rule="must be > 0 epochs"))  # τ_K of the fade
    sigma: float = field(default=0.2, metadata=meta(gt=0, symbol="σ"))  # σ of the likelihood
    # P: winner's λ × P for learning
    error_proportion: float = field(default=5.0, metadata=meta(ge=1, symbol="P", rule="must be >= 1 (1 = off)"))
    learning_rate: float = field(default=0.01, metadata=_RATE)  # δ of every network unless overridden below
    learning_rate_forward: float | None = field(default=None, metadata=_RATE)
    learning_rate_inverse: float | None = field(default=None, metadata=_RATE)
    learning_rate_rp: float | None = field(default=None, metadata=_RATE)
    # truncation of backpropagation through time (1 = plain Elman)
    bptt_depth: int = field(default=1, metadata=meta(ge=1, le=1000, rule="must be an integer from 1 to 1000"))
    forward_net: str = field(default="", metadata=_NET)  # "IN-HIDDEN-OUT"; default 2J-J-J
    inverse_net: str = field(default="", metadata=_NET)  # default 2J-J-J
    rp_net: str = field(default="", metadata=_NET)  # default C-C-1 (C = number of contexts)
    # initial weights ~ N(0, init_std)
    init_std: float = field(default=0.2, metadata=meta(gt=0, symbol="the initial weights' s.d."))
    # variants (imitation/architecture.py): which scheme, and its parameters (used by the variants named)
    # "context" (thesis) | "context+state": the predictors also see x_t
    rp_input: str = field(default="context", metadata=meta(choices=RP_INPUTS))
    # what the inverse models see beside x_t: "target" (x'_t, the thesis) | "change" (the speed
    # (θ'_t − θ_t)/Δt that reaches it in one step, in the output's units; imitation/architecture.py)
    inverse_input: str = field(default="target", metadata=meta(choices=INVERSE_INPUTS))
    # β, strength of the usage-balancing conscience (conscience, anneal, hmm)
    balance: float = field(default=0.5, metadata=meta(ge=0, le=10, symbol="β"))
    # η, per-step rate of each module's usage average (conscience, anneal, hmm)
    usage_rate: float = field(default=0.01, metadata=meta(ge=0, le=1, symbol="η"))
    # σ_0, σ in the first epoch, annealed towards sigma (anneal, hmm)
    sigma_start: float = field(default=0.5, metadata=meta(gt=0, symbol="σ_0"))
    # τ (epochs), time constant of the annealing (anneal, hmm)
    sigma_epochs: float = field(default=1000.0, metadata=meta(gt=0, symbol="τ", rule="must be > 0 epochs"))
    # α, switching probability of the temporal prior (hmm)
    switch_prior: float = field(default=0.1, metadata=meta(ge=0, le=1, symbol="α"))
    # γ of the ownership prior (any variant; 0: off): a module that owns another context (its mean
    # λ there) has its prior scaled by exp(−γ·ownership), so a new movement goes to a free module;
    # "auto": J/2σ², more than any likelihood ratio (derived_ownership)
    ownership: float | str = field(default=0.0, metadata=meta(parse=_ownership, symbol="γ"))
    # τ_γ (epochs) of the ownership prior's onset, γ·(1 − e^(−epoch/τ_γ)): the modules first learn every
    # movement together, then the prior parts them (0: γ from the first epoch)
    ownership_onset: float = field(default=0.0, metadata=meta(ge=0, symbol="τ_γ"))
    # true: the ownership prior also keeps each context to its main module (the one with the largest
    # mean λ there): the others are penalised by how much less of it they own, so no module a
    # movement shares while learnt alone is taken from it when a later movement claims that module
    ownership_exclusive: bool = False
    # σ_u (rad/s) of the motor noise added to the robot's command while learning (0: off);
    # "auto": per joint the RMS of the feedback command in the last learning epoch (the learner's error)
    command_noise: float | str = field(default=0.0, metadata=meta(parse=_command_noise, symbol="σ_u"))
    # what command_noise is: "rad/s" (σ_u itself) | "speed" (c: σ_u,j = c × joint j's RMS target speed)
    # | "joins" (c: σ_u,j = c × s_j / Δt, s_j the RMS jump from one movement's end to another's start)
    noise_scale: str = field(default="rad/s", metadata=meta(choices=NOISE_SCALES))
    # W: the noise acts on the first W steps after every change of movement (0: on every step)
    noise_window: int = field(default=0, metadata=meta(ge=0, le=MAX_MOVEMENT_STEPS))
    # one draw per join, held for the window: a push of about σ_u,j · W · Δt rad (false: white noise)
    noise_hold: bool = False
    # motor babbling before imitation (imitation/babble.py): passes over the robot's random goal-directed
    # movements from which every inverse model learns the plant's inverse (0: none, the thesis)
    babble_epochs: int = field(default=0, metadata=meta(ge=0, le=1000))
    # how many babbling sequences, each as long as the demonstration
    babble_sequences: int = field(default=20, metadata=meta(ge=1, le=1000))
    # the network kinds that keep their Elman memory; the others are feedforward (imitation/architecture.py, "Memory")
    memory: tuple[str, ...] = field(default=NETWORK_KINDS,
                                    metadata=meta(expected="a list of network kinds", check=_network_kinds))
    # the joints that share one responsibility λ (imitation/architecture.py, "Responsibilities per joint
    # group"): "body" (one λ, the thesis), "limbs" (each arm and each leg its own, so one module can drive
    # an arm while another drives a leg), "joints" (each joint its own; the thesis' future work)
    responsibility_groups: str = field(default="body", metadata=meta(choices=RESPONSIBILITY_GROUPS))


@dataclass(frozen=True)
class RunSection:
    """How long and how a training run goes."""

    epochs: int = field(default=1000, metadata=meta(ge=1, le=MAX_EPOCHS))
    seed: int = field(default=0, metadata=meta(ge=0, lt=2**63, rule="must be an integer from 0 to 2**63 - 1"))
    # per-step parquet (and rrd) for epoch 0, every N, the last
    detail_every: int = field(default=1000, metadata=meta(ge=1, rule="must be at least 1"))
    # checkpoint.npz + metrics.csv every N epochs and at the end
    checkpoint_every: int = field(default=100, metadata=meta(ge=1, rule="must be at least 1"))
    rrd: bool = True  # write recording.rrd
    # what each epoch imitates (imitation/curriculum.py): "fixed" (the whole sequence in its
    # order) | "shuffled" (the movements in an order drawn per epoch from (seed, epoch)) |
    # "sequential" (one movement after another, curriculum_epochs epochs each)
    curriculum: str = field(default="fixed", metadata=meta(choices=CURRICULA))
    # E, epochs per movement of the "sequential" curriculum; None: epochs // movements
    # (resolve_curriculum writes it, and epochs = movements × E, into config.toml)
    curriculum_epochs: int | None = field(default=None, metadata=meta(ge=1, le=MAX_EPOCHS))


@dataclass(frozen=True)
class ExperimentConfig:
    experiment: str = field(default="experiment", metadata=meta(check=_not_blank))
    description: str = ""
    robot: RobotSection = RobotSection()
    targets: TargetsSection = TargetsSection()
    architecture: ArchitectureSection = ArchitectureSection()
    run: RunSection = RunSection()
    hypotheses: HypothesisThresholds = HypothesisThresholds()
    #: where the config came from (for error messages; not written to TOML)
    source: str = field(default="config", compare=False, metadata=meta(toml=False))


_SECTIONS = {"robot": RobotSection, "targets": TargetsSection, "architecture": ArchitectureSection, "run": RunSection,
             "hypotheses": HypothesisThresholds}


# ---------------------------------------------------------------------------- loading


def load_config(
    name_or_path: str | Path,
    overrides: Sequence[str] = (),
    **run_options: Any,
) -> ExperimentConfig:
    """The validated config of an experiment.

    Parameters
    ----------
    name_or_path
        A shipped experiment's name (``experiment_names``) or a TOML file.
    overrides
        ``KEY=VALUE`` strings (``--set``), applied in turn; a value is read by the type of
        its key (``architecture.sigma=0.1``, ``robot.active=r_elbow_x,l_elbow_x``).
    **run_options
        Values for the ``[run]`` table given as command-line options (``epochs=…``,
        ``seed=…``); None values are ignored.

    Returns
    -------
    ExperimentConfig
        ``experiment`` defaults to the file's stem; ``source`` names the file (and
        "with --set").

    Raises
    ------
    InputError
        Anything wrong: the file and line, or ``--set`` / ``options`` for a problem the
        overrides make.
    """
    label, text, stem = read_experiment(name_or_path)
    data = {"experiment": stem, **parse_toml(text, label)}
    config = _from_data(data, label, text)
    options = {key: value for key, value in run_options.items() if value is not None}
    if overrides or options:
        changed = copy.deepcopy(data)
        for item in overrides:
            _apply_override(changed, item)
        for key, value in options.items():
            _set(changed, f"run.{key}", value, f"--{key.replace('_', '-')}")
        config = _from_data(changed, "--set" if overrides else "options")
    return replace(config, source=label + (" with --set" if overrides else ""))


def _from_data(data: Mapping[str, Any], label: str, text: str | None = None) -> ExperimentConfig:
    """The config of a parsed TOML table: every key typed and in range, then the checks across keys."""
    config = load(ExperimentConfig, data, source=label, text=text, wording=_WORDING)

    def fail(key: str, message: str) -> NoReturn:
        raise InputError(label, f"{key} {message}", line=find_line(text, key) if text else None)

    _check_robot(config.robot, fail)
    _check_targets(config.targets, fail)
    _check_nets(config.architecture, len(config.robot.active), fail)
    _check_noise(config.architecture, fail)
    _check_run(config.run, fail)
    _check_hypotheses(config.hypotheses, fail)
    return config


# --------------------------------------------------------------------------- --set


def _apply_override(data: dict, item: str) -> None:
    """One ``--set KEY=VALUE`` put into the parsed TOML ``data``."""
    if "=" not in item:
        raise InputError("--set", f"expected KEY=VALUE, got {item!r}")
    key, text = (s.strip() for s in item.split("=", 1))
    _set(data, key, text, "--set")


def _set(data: dict, key: str, value: Any, label: str) -> None:
    """``data`` with dotted ``key`` set to ``value`` (text is read by the key's type)."""
    parts = key.split(".")
    top = toml_fields(ExperimentConfig)
    if len(parts) == 1 and parts[0] in top and parts[0] not in _SECTIONS:
        data[parts[0]] = _parse_text(value, str, key, label) if isinstance(value, str) else value
        return
    if parts[0] not in _SECTIONS:
        allowed = sorted([k for k in top if k not in _SECTIONS] + [f"{s}.KEY" for s in _SECTIONS])
        raise InputError(label, f"unknown key {key!r}; allowed: {', '.join(allowed)}")
    section = data.setdefault(parts[0], {})
    keys = toml_fields(_SECTIONS[parts[0]])
    if len(parts) == 3 and parts[0] == "robot" and parts[1] == "fixed":
        section.setdefault("fixed", {})[parts[2]] = _parse_text(value, float, key, label) if isinstance(value, str) else value
        return
    if len(parts) != 2 or parts[1] not in keys:
        raise InputError(label, f"unknown key {key!r}; allowed in {parts[0]}: {', '.join(sorted(keys))}")
    k = keys[parts[1]]
    section[parts[1]] = _parse_text(value, k.type, key, label, k.meta) if isinstance(value, str) else value


def _parse_text(text: str, tp, key: str, label: str, field_meta: Meta | None = None) -> Any:
    """A ``--set`` value (text) read by the key's type: a string as it is (quotes
    optional), a list comma-separated or as TOML, anything else as a TOML value."""
    origin = get_origin(tp)
    args = [a for a in get_args(tp) if a is not type(None)]
    if args and origin is not tuple and origin is not dict:
        tp = args[0]
        origin = get_origin(tp)
    text = text.strip()
    if tp is str:
        if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
            text = text[1:-1]
        return text
    if field_meta is not None and field_meta.parse is not None and text.isidentifier():
        return text  # a bare word for a key with a grammar of its own (output_gain = auto)
    what = describe(tp, field_meta)
    if origin is tuple:
        if text.startswith("["):
            return _toml_value(text, key, label, what)
        if get_args(tp)[0] is int:
            return _toml_value(f"[{text}]", key, label, what) if text else []
        return [t.strip() for t in text.split(",") if t.strip()]
    return _toml_value(text, key, label, what)


def _toml_value(text: str, key: str, label: str, what: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError):  # ValueError: more digits than Python reads
        raise InputError(label, f"{key} must be {what}, got {text!r}") from None


# ------------------------------------------------------------------------ validation
# What the types and ranges of single keys cannot say: ``fail(key, message)`` raises.


def _check_robot(r: RobotSection, fail) -> None:
    for name, angle in r.fixed.items():
        if name not in JOINT_NAMES:
            fail("robot.fixed", f"has unknown joint {name!r}; joints are: {', '.join(JOINT_NAMES)}")
        if name in r.active:
            fail("robot.fixed", f"has {name}, which is active")
        lo, hi = joint(name).range
        if not lo <= angle <= hi:
            fail(f"robot.fixed.{name}", f"= {angle:g} rad is outside the joint's range [{lo:g}, {hi:g}]")


def _check_targets(t: TargetsSection, fail) -> None:
    if t.source == "angles" and not t.path:
        fail("targets.path", "must name the joint-angle CSV when targets.source = \"angles\"")
    if t.movement_steps and t.source not in TARGET_SOURCES[:2]:
        fail("targets.movement_steps", f"only applies to the scripted sources ({', '.join(TARGET_SOURCES[:2])}); "
                                       "captured angles have their own lengths")


def _check_nets(a: ArchitectureSection, joints: int, fail) -> None:
    """The forward and inverse nets given must fit the active joints (the RP net: its one output)."""
    for key in ("forward_net", "inverse_net", "rp_net"):
        value = getattr(a, key)
        if value:
            shape = parse_shape(value)
            n_in, n_out = (None, 1) if key == "rp_net" else (2 * joints, joints)
            if shape.n_out != n_out or (n_in is not None and shape.n_in != n_in):
                fail(f"architecture.{key}", _size_message(value, key, joints, shape.n_in))
    if a.skip_shared_epochs > 0 and a.skip_sharing == "own":
        fail("architecture.skip_shared_epochs", 'needs skip_sharing = "shared" or "both": it fades the shared direct '
                                                "weights' learning (with skip_sharing = \"own\" set it to 0)")
    if a.skip_sharing != "own" and not a.inverse_skip:
        fail("architecture.skip_sharing", "needs inverse_skip = true: it shares the inverse models' direct weights "
                                          '(without them set skip_sharing = "own" and skip_shared_epochs = 0)')
    if a.inverse_skip and a.inverse_input == "target":
        fail("architecture.inverse_skip", 'needs inverse_input = "change": the direct weights carry the speed asked '
                                          "of each joint, which the target posture is not")


def _check_noise(a: ArchitectureSection, fail) -> None:
    if a.command_noise == "auto" and a.noise_scale != "rad/s":
        fail("architecture.noise_scale", f'must be "rad/s" with command_noise = "auto", got {a.noise_scale!r}')
    if a.noise_hold and a.noise_window < 1:
        fail("architecture.noise_hold", "needs architecture.noise_window >= 1 (the steps after each join)")


def _check_run(r: RunSection, fail) -> None:
    if r.curriculum_epochs is not None and r.curriculum != "sequential":
        fail("run.curriculum_epochs", f'only applies to run.curriculum = "sequential", not {r.curriculum!r}')


def _check_hypotheses(h: HypothesisThresholds, fail) -> None:
    for key in ("h1_nmi", "h2_boundary_f1", "h3_nmi", "h3_spread", "h3_corr"):
        if not 0 <= getattr(h, key) <= 1:
            fail(f"hypotheses.{key}", f"must be from 0 to 1, got {getattr(h, key)!r}")
    if not 0 <= h.boundary_tolerance <= 1000:
        fail("hypotheses.boundary_tolerance", f"must be an integer from 0 to 1000 (steps), got {h.boundary_tolerance}")


def _size_message(text: str, key: str, joints: int, contexts: int, with_state: bool = False) -> str:
    if key == "rp_net":
        if with_state:
            return (f"= {text!r} does not fit {contexts} contexts and {joints} joints (rp_input = \"context+state\"): "
                    f"it must be '{contexts + joints}-H-1' (H = hidden nodes, e.g. {contexts + joints}-{contexts}-1)")
        return (f"= {text!r} does not fit {contexts} contexts (one-hot movement labels): it must be "
                f"'{contexts}-H-1' (H = hidden nodes, e.g. {contexts}-{contexts}-1)")
    return (f"= {text!r} does not fit {joints} active joints: it must be '{2 * joints}-H-{joints}' "
            f"(inputs: state and {'target' if key == 'inverse_net' else 'command'}; H = hidden nodes, "
            f"e.g. {2 * joints}-{joints}-{joints})")


def resolve(config: ExperimentConfig, targets: Targets) -> ExperimentConfig:
    """Fill the derived defaults and check the network sizes against joints and contexts.

    Forward and inverse models take 2J inputs ([x, x'] and [x, u]) and have J outputs;
    the responsibility predictor takes C inputs (one-hot context) and has 1 output.
    Hidden sizes default to the output size (RP: C, as in the thesis' "2-2-1");
    ``output_gain = "auto"`` becomes ``derived_output_gain(targets)``, ``ownership =
    "auto"`` ``derived_ownership(J, σ)``.

    Parameters
    ----------
    config
        A loaded config.
    targets
        The targets it imitates (their C contexts and their speeds).

    Returns
    -------
    ExperimentConfig
        With every network size and learning rate filled in.

    Raises
    ------
    InputError
        A network size given that does not fit the joints or contexts.
    """
    a = config.architecture
    j = len(config.robot.active)
    n_contexts = len(targets.labels)
    rp_in = n_contexts + (j if a.rp_input == "context+state" else 0)
    expected = {"forward_net": (2 * j, j, j), "inverse_net": (2 * j, j, j), "rp_net": (rp_in, n_contexts, 1)}
    nets = {}
    for key, (n_in, hidden, n_out) in expected.items():
        text = getattr(a, key) or f"{n_in}-{hidden}-{n_out}"
        shape = parse_shape(text)
        if (shape.n_in, shape.n_out) != (n_in, n_out):
            raise InputError(config.source, f"architecture.{key} "
                                            f"{_size_message(text, key, j, n_contexts, a.rp_input != 'context')}")
        nets[key] = str(shape)
    from sim.robot import RobotConfig  # lazy import: MuJoCo only once a config is resolved for training

    rate = a.learning_rate
    resolved = replace(
        a,
        learning_rate_forward=rate if a.learning_rate_forward is None else a.learning_rate_forward,
        learning_rate_inverse=rate if a.learning_rate_inverse is None else a.learning_rate_inverse,
        learning_rate_rp=rate if a.learning_rate_rp is None else a.learning_rate_rp,
        output_gain=derived_output_gain(targets, RobotConfig().control_dt) if a.output_gain == "auto" else a.output_gain,
        ownership=derived_ownership(j, a.sigma) if a.ownership == "auto" else a.ownership,
        **nets,
    )
    return replace(config, architecture=resolved)


def resolve_curriculum(config: ExperimentConfig, n_movements: int) -> ExperimentConfig:
    """Fill the ``sequential`` curriculum's epochs per movement once the movements are known.

    E = ``run.curriculum_epochs``, or ``run.epochs // n_movements`` where it is not given;
    the run then has ``n_movements × E`` epochs (``run.epochs`` set to that: without E given,
    up to ``n_movements − 1`` epochs of ``run.epochs`` are dropped so every movement has as
    many). Other curricula are returned as they are.

    Parameters
    ----------
    config
        A loaded config.
    n_movements
        The movements (contiguous context segments) of the targets.

    Returns
    -------
    ExperimentConfig
        With ``run.curriculum_epochs`` and ``run.epochs`` filled in for ``sequential``.

    Raises
    ------
    InputError
        When ``run.epochs`` is fewer than the movements, or a given E × movements is not
        ``run.epochs``.
    """
    r = config.run
    if r.curriculum != "sequential":
        return config
    if r.curriculum_epochs is None:
        if r.epochs < n_movements:
            raise InputError(config.source, f"run.epochs = {r.epochs} is fewer than the {n_movements} movements of "
                                            "the sequential curriculum (each needs at least one epoch)")
        each = r.epochs // n_movements
    else:
        each = r.curriculum_epochs
        if each * n_movements != r.epochs:
            raise InputError(config.source, f"run.curriculum_epochs = {each} × {n_movements} movements is "
                                            f"{each * n_movements} epochs, but run.epochs = {r.epochs}: give "
                                            f"run.epochs = {each * n_movements}, or leave run.curriculum_epochs "
                                            "out (run.epochs // movements each)")
    return replace(config, run=replace(r, curriculum_epochs=each, epochs=each * n_movements))


def architecture_spec(config: ExperimentConfig, targets: Targets) -> ArchitectureSpec:
    """The numeric architecture of a config.

    Parameters
    ----------
    config
        A loaded config (resolved here).
    targets
        The targets it imitates.

    Returns
    -------
    ArchitectureSpec

    Raises
    ------
    InputError
        As ``resolve``.
    """
    # lazy import: MuJoCo and the compiled kernels only once a spec is built, not to check a config
    from sim.robot import RobotConfig

    from .architecture import ArchitectureSpec

    a = resolve(config, targets).architecture
    return ArchitectureSpec(
        n_modules=a.modules,
        n_joints=len(config.robot.active),
        n_contexts=len(targets.labels),
        forward=parse_shape(a.forward_net),
        inverse=parse_shape(a.inverse_net),
        rp=parse_shape(a.rp_net),
        coupling=a.coupling,
        variant=a.variant,
        feedback_gain=a.feedback_gain,
        feedback_gain_end=a.feedback_gain_end,
        feedback_epochs=a.feedback_epochs,
        output_gain=a.output_gain,
        output_headroom=a.output_headroom,
        inverse_skip=a.inverse_skip,
        skip_sharing=a.skip_sharing,
        skip_shared_epochs=a.skip_shared_epochs,
        inverse_target=a.inverse_target,
        sigma=a.sigma,
        error_proportion=a.error_proportion,
        rate_forward=a.learning_rate_forward,
        rate_inverse=a.learning_rate_inverse,
        rate_rp=a.learning_rate_rp,
        bptt_depth=a.bptt_depth,
        init_std=a.init_std,
        learning=a.learning,
        rp_input=a.rp_input,
        inverse_input=a.inverse_input,
        control_dt=RobotConfig().control_dt,
        balance=a.balance,
        usage_rate=a.usage_rate,
        sigma_start=a.sigma_start,
        sigma_epochs=a.sigma_epochs,
        switch_prior=a.switch_prior,
        ownership=a.ownership,
        ownership_onset=a.ownership_onset,
        ownership_exclusive=a.ownership_exclusive,
        command_noise=0.0 if a.command_noise == "auto" else a.command_noise,
        adaptive_noise=a.command_noise == "auto",
        noise_seed=config.run.seed,
        noise_sigma=derived_noise_sigma(targets, RobotConfig().control_dt, a),
        noise_window=a.noise_window,
        noise_hold=a.noise_hold,
        memory=a.memory,
        joint_groups=joint_groups(config.robot.active, a.responsibility_groups),
    )


def limb_of(joint_name: str) -> str:
    """The limb a robot joint belongs to: ``r_arm``, ``l_arm`` (shoulder, elbow), ``r_leg``, ``l_leg`` (hip, knee, ankle).

    Parameters
    ----------
    joint_name
        A joint of ``sim.joints.JOINT_NAMES`` (``r_`` or ``l_``, then the joint).

    Returns
    -------
    str
        The limb's name.

    Examples
    --------
    >>> limb_of("l_elbow_x"), limb_of("r_ankle_y")
    ('l_arm', 'r_leg')
    """
    return joint_name[:2] + ("arm" if joint_name[2:].startswith(("shoulder", "elbow")) else "leg")


def joint_groups(joints: Sequence[str], how: str) -> tuple[int, ...]:
    """The group 0 … G − 1 of each joint for its responsibilities (``responsibility_groups``).

    Parameters
    ----------
    joints
        The robot's controlled joints, in order.
    how
        One of ``RESPONSIBILITY_GROUPS``: ``body`` (one group: the empty tuple), ``limbs``
        (right arm, left arm, right leg, left leg: shoulder and elbow joints are the arm's,
        hip, knee and ankle the leg's, numbered in the order they first appear), ``joints``.

    Returns
    -------
    tuple of int
        One group per joint; empty for one group.

    Examples
    --------
    >>> joint_groups(["r_shoulder_x", "l_shoulder_x", "r_hip_y", "l_hip_y", "r_elbow_x"], "limbs")
    (0, 1, 2, 3, 0)
    """
    if how == "body" or len(joints) <= 1:
        return ()
    if how == "joints":
        return tuple(range(len(joints)))
    limbs = [limb_of(name) for name in joints]
    first = list(dict.fromkeys(limbs))
    groups = tuple(first.index(limb) for limb in limbs)
    return groups if len(first) > 1 else ()


# --------------------------------------------------------------------------- writing


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):  # a TOML basic string: JSON's escapes are a subset, plus DEL
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")  # pragma: no cover


def to_toml(config: ExperimentConfig) -> str:
    """The config as TOML text (the run directory's ``config.toml``).

    Parameters
    ----------
    config
        A config.

    Returns
    -------
    str
        TOML that ``load_config`` reads back to an equal config.
    """
    lines = [f"experiment = {_toml_scalar(config.experiment)}", f"description = {_toml_scalar(config.description)}"]
    for name in _SECTIONS:
        section = getattr(config, name)
        lines += ["", f"[{name}]"]
        for f in fields(section):
            value = getattr(section, f.name)
            if value is None:
                continue
            if isinstance(value, dict):
                inner = ", ".join(f"{k} = {_toml_scalar(float(v))}" for k, v in sorted(value.items()))
                lines.append(f"{f.name} = {{{inner}}}" if value else f"{f.name} = {{}}")
            else:
                lines.append(f"{f.name} = {_toml_scalar(value)}")
    return "\n".join(lines) + "\n"
