"""The runs of a comparison table (``dance compare``), every config checked before any work.

``--variants`` items (``thesis,anneal+modules=6``) and the runs they make, each config loaded
and validated. Plain Python over ``imitation.config``: a wrong item or value is named in a
fraction of a second, before Ray or the trainer load. ``imitation.compare`` re-exports it all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

from dance.core.errors import InputError
from dance.core.files import safe_name

from .choices import VARIANTS
from .config import _SECTIONS, load_config

__all__ = ["RunSpec", "parse_items", "plan"]


@dataclass(frozen=True)
class RunSpec:
    """One cell of the table: an item (variant + row settings) and a seed."""

    item: str
    variant: str
    settings: tuple[str, ...]  # KEY=VALUE for load_config, the variant's first
    seed: int

    @property
    def name(self) -> str:
        return f"{safe_name(self.item, 'variant item')}-s{self.seed}"



def _full_key(key: str) -> str:
    """A row setting's key with its table: ``modules`` → ``architecture.modules``."""
    if "." in key:
        return key
    owners = [name for name, cls in _SECTIONS.items() if key in {f.name for f in fields(cls)}]
    if len(owners) != 1:
        where = "no table has it" if not owners else f"it is in {', '.join(owners)}"
        raise InputError("--variants", f"cannot tell which table {key!r} belongs to ({where}); write TABLE.{key}")
    return f"{owners[0]}.{key}"


def parse_items(text: str) -> list[tuple[str, str, tuple[str, ...]]]:
    """The variant items of ``--variants``, validated.

    Parameters
    ----------
    text
        Comma-separated items, e.g. ``"thesis,anneal+modules=6"``.

    Returns
    -------
    list[tuple[str, str, tuple[str, ...]]]
        (item, variant, settings as ``KEY=VALUE`` with the variant's first) per item.

    Raises
    ------
    InputError
        For an unknown variant, a malformed setting, a key of no or several tables, no
        item or an item given twice.
    """
    items = []
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            continue
        variant, *extra = [p.strip() for p in item.split("+")]
        if variant not in VARIANTS:
            raise InputError("--variants", f"unknown variant {variant!r} in {item!r}; variants are: {', '.join(VARIANTS)}")
        pairs: list[list[str]] = []
        for piece in extra:
            if "=" in piece:
                pairs.append(piece.split("=", 1))
            elif pairs:  # a '+' inside a value: rp_input=context+state
                pairs[-1][1] += "+" + piece
            else:
                raise InputError("--variants", f"expected KEY=VALUE after '+' in {item!r}, got {piece!r}")
        settings = [f"architecture.variant={variant}"]
        settings += [f"{_full_key(key.strip())}={value.strip()}" for key, value in pairs]
        items.append((item, variant, tuple(settings)))
    if not items:
        raise InputError("--variants", "give at least one variant, e.g. --variants thesis,anneal")
    names = [safe_name(i[0], "variant item") for i in items]
    if len(set(names)) != len(names):
        raise InputError("--variants", f"lists the same variant item twice: {text!r}")
    return items


def plan(experiment: str, variants: str, seeds: int, epochs: int | None = None,
         sets: Sequence[str] = ()) -> list[RunSpec]:
    """Every run of the table, each config validated now, before any work.

    Parameters
    ----------
    experiment
        A shipped experiment's name or a CONFIG.toml.
    variants
        The variant items (``parse_items``).
    seeds
        Seeds 0 … seeds − 1 of every item.
    epochs
        Epochs of every run (None: the experiment's).
    sets
        ``KEY=VALUE`` overrides of every run.

    Returns
    -------
    list[RunSpec]
        One per item and seed, items first.

    Raises
    ------
    InputError
        For a bad item, seed count or config.
    """
    if not 1 <= seeds <= 1000:
        raise InputError("--seeds", f"must be from 1 to 1000, got {seeds}")
    runs = []
    for item, variant, settings in parse_items(variants):
        for seed in range(seeds):
            every = (*settings, *sets)
            load_config(experiment, every, epochs=epochs, seed=seed)
            runs.append(RunSpec(item, variant, tuple(every), seed))
    return runs
