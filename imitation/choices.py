"""The architecture's named choices: the values its options take, and the responsibility schemes.

Plain data, apart from the compiled kernels (``imitation.architecture``), so that a config
can be checked, and a wrong value named, without compiling or loading anything heavy.
``imitation.architecture`` re-exports every name.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "COUPLINGS",
    "FWD",
    "INV",
    "INVERSE_INPUTS",
    "INVERSE_TARGETS",
    "LEARNING_MODES",
    "NETWORK_KINDS",
    "RP",
    "RPT_LEARNING",
    "RPT_LIKELIHOOD",
    "RPT_POSTERIOR",
    "RP_INPUTS",
    "SKIP_SHARINGS",
    "VARIANTS",
    "VARIANT_SCHEMES",
    "Scheme",
]

COUPLINGS = ("paired", "efference")
LEARNING_MODES = ("online", "batch")
RP_INPUTS = ("context", "context+state")
#: what the inverse models are given beside x_t: the target x'_t (the thesis) or the change to it
INVERSE_INPUTS = ("target", "change")
#: whose direct weights the inverse models use (``skip_sharing``)
SKIP_SHARINGS = ("own", "shared", "both")
#: what each inverse model learns towards (``inverse_target``, module docstring "Inverse target")
INVERSE_TARGETS = ("mixture", "own")

# what the responsibility predictor is trained towards (see the module docstring)
RPT_LEARNING, RPT_POSTERIOR, RPT_LIKELIHOOD = 0, 1, 2


class Scheme(NamedTuple):
    """The mechanisms a variant switches on (module docstring)."""

    rp_target: int  # RPT_*
    conscience: bool  # usage balancing (β, η)
    anneal: bool  # σ annealing (σ_0, τ)
    temporal: bool  # temporal prior (α)
    summary: str


#: every variant, in the order of the docs; "thesis" is the 2006 scheme
VARIANT_SCHEMES: dict[str, Scheme] = {
    "thesis": Scheme(RPT_LEARNING, False, False, False, "2006: RP target λ̃ (error proportion), fixed σ"),
    "posterior": Scheme(RPT_POSTERIOR, False, False, False, "RP trained towards the final responsibility λ"),
    "likelihood": Scheme(RPT_LIKELIHOOD, False, False, False, "RP trained towards the likelihoods l/Σl"),
    "conscience": Scheme(RPT_POSTERIOR, True, False, False, "posterior + usage balancing on λ"),
    "anneal": Scheme(RPT_POSTERIOR, True, True, False, "conscience + annealed σ"),
    "hmm": Scheme(RPT_POSTERIOR, True, True, True, "anneal + temporal prior from λ_{t-1} (HMM-MOSAIC)"),
}
VARIANTS = tuple(VARIANT_SCHEMES)

# network kinds within a module; network k of module i is row 3·i + kind of the net table
FWD, INV, RP = 0, 1, 2
#: the names of the network kinds FWD, INV, RP (``ArchitectureSpec.memory`` lists them)
NETWORK_KINDS = ("forward", "inverse", "rp")
