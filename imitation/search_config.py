"""What a search looks for: ``evolve.toml``'s parameters and fitness, read and applied.

``load_search(path)`` reads a search definition (default the shipped
``imitation/searches/evolve.toml``, which says every key's meaning) into a
``SearchConfig``: the parameters with their bounds and scales, the fitness terms and
CMA-ES's settings. ``run_fitness`` scores one run's summary with the fitness terms;
``encode``/``decode`` map parameter values to CMA-ES's normalised [0, 1] space and back.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from dance.core.errors import InputError
from dance.core.tomlfile import parse_toml, read_text_file
from dance.core.typed_toml import FieldError, load, meta, toml_fields

from .config import _SECTIONS
from .rundir import Summary

__all__ = ["FitnessTerm", "RunScore", "SearchConfig", "SearchParameter", "decode", "encode", "load_search",
           "run_fitness", "settings_of"]

SHIPPED = "imitation/searches/evolve.toml"


def _dotted_number_key(key: str) -> None:
    table, _, name = key.partition(".")
    if table not in _SECTIONS or name not in toml_fields(_SECTIONS[table]):
        raise FieldError(f"= {key!r} is not a config key (TABLE.KEY, as --set takes it)")
    tp = toml_fields(_SECTIONS[table])[name].type
    if tp not in (int, float, int | None, float | None, float | str):  # float | str: a number or "auto"
        raise FieldError(f"= {key!r} is not a number in the config; only numbers can be searched")


def _summary_field(name: str) -> None:
    if name and not name.isidentifier():
        raise FieldError(f"= {name!r} is not a summary.json field name")


@dataclass(frozen=True)
class SearchParameter:
    """One searched config value: its key, bounds and scale."""

    key: str = dataclasses.field(default="", metadata=meta(check=_dotted_number_key))
    low: float = 0.0
    high: float = 1.0
    scale: Literal["linear", "log"] = "linear"
    integer: bool = False


@dataclass(frozen=True)
class FitnessTerm:
    """One term of the fitness: ``weight × value`` (or ``weight × (1 − value)``) of a summary field."""

    field: str = dataclasses.field(default="", metadata=meta(check=_summary_field))
    fallback: str = dataclasses.field(default="", metadata=meta(check=_summary_field))
    weight: float = 1.0
    transform: Literal["value", "one_minus"] = "value"


@dataclass(frozen=True)
class SearchConfig:
    """A search definition (``evolve.toml``)."""

    population: int = dataclasses.field(default=8, metadata=meta(ge=2, le=1000))
    seeds: int = dataclasses.field(default=2, metadata=meta(ge=1, le=1000))
    epochs: int = dataclasses.field(default=0, metadata=meta(ge=0))
    sigma0: float = dataclasses.field(default=0.25, metadata=meta(gt=0, le=1))
    seed: int = dataclasses.field(default=0, metadata=meta(ge=0, lt=2**32))
    parameters: tuple[SearchParameter, ...] = ()
    fitness: tuple[FitnessTerm, ...] = ()
    source: str = dataclasses.field(default=SHIPPED, compare=False, metadata=meta(toml=False))

    def definition(self) -> dict:
        """The search as plain data (what evolve.json keeps to refuse another search)."""
        return {f.name: asdict(self)[f.name] for f in fields(self) if f.name not in ("source", "population")}


def load_search(path: str | Path | None = None) -> SearchConfig:
    """Read a search definition.

    Parameters
    ----------
    path
        An ``evolve.toml``; None: the shipped one.

    Returns
    -------
    SearchConfig

    Raises
    ------
    InputError
        For a bad file: an unknown or non-numeric key, bounds out of order, a log scale
        over values ≤ 0, no parameter or no fitness term.
    """
    if path is None:
        label, text = SHIPPED, (resources.files("imitation.searches") / "evolve.toml").read_text(encoding="utf-8")
    else:
        label, text = str(path), read_text_file(path, "search definition")
    config = load(SearchConfig, parse_toml(text, label), source=label, text=text)
    if not config.parameters:
        raise InputError(label, "give at least one [[parameters]] table")
    if not config.fitness:
        raise InputError(label, "give at least one [[fitness]] table")
    for i, p in enumerate(config.parameters):
        if not p.low < p.high:
            raise InputError(label, f"parameters[{i}] ({p.key}): low must be below high, got {p.low:g} and {p.high:g}")
        if p.scale == "log" and p.low <= 0:
            raise InputError(label, f"parameters[{i}] ({p.key}): a log scale needs low > 0, got {p.low:g}")
    if len({p.key for p in config.parameters}) != len(config.parameters):
        raise InputError(label, "names a parameter twice")
    return SearchConfig(**{f.name: getattr(config, f.name) for f in fields(config) if f.name != "source"},
                        source=label)


# ------------------------------------------------------------------------------ space


def _bounds(p: SearchParameter) -> tuple[float, float]:
    return (math.log(p.low), math.log(p.high)) if p.scale == "log" else (p.low, p.high)


def encode(parameters: tuple[SearchParameter, ...], values: dict[str, float]) -> np.ndarray:
    """Parameter values as a point of the normalised [0, 1] space (clipped into the bounds).

    Parameters
    ----------
    parameters
        The searched parameters.
    values
        Their values by key.

    Returns
    -------
    numpy.ndarray
        One coordinate per parameter.
    """
    out = []
    for p in parameters:
        lo, hi = _bounds(p)
        v = min(max(float(values[p.key]), p.low), p.high)
        out.append(((math.log(v) if p.scale == "log" else v) - lo) / (hi - lo))
    return np.array(out)


def decode(parameters: tuple[SearchParameter, ...], x: np.ndarray) -> dict[str, float | int]:
    """The parameter values of a point of the normalised space (integers rounded).

    Parameters
    ----------
    parameters
        The searched parameters.
    x
        One coordinate per parameter, clipped to [0, 1].

    Returns
    -------
    dict[str, float | int]
        Values by key; floats to 6 significant digits, so they read back as written.
    """
    out: dict[str, float | int] = {}
    for p, xi in zip(parameters, np.clip(np.asarray(x, dtype=float), 0.0, 1.0)):
        lo, hi = _bounds(p)
        v = lo + float(xi) * (hi - lo)
        v = math.exp(v) if p.scale == "log" else v
        v = min(max(v, p.low), p.high)
        out[p.key] = int(round(v)) if p.integer else float(f"{v:.6g}")
    return out


def settings_of(values: dict[str, float | int]) -> tuple[str, ...]:
    """``KEY=VALUE`` overrides (``--set``) of parameter values.

    Parameters
    ----------
    values
        Values by dotted key.

    Returns
    -------
    tuple[str, ...]
    """
    return tuple(f"{k}={v!r}" for k, v in values.items())


# ---------------------------------------------------------------------------- fitness


@dataclass(frozen=True)
class RunScore:
    """The fitness of one run, its terms and the fallback fields it read."""

    fitness: float | None  # None when a term is undefined (null in summary.json)
    terms: dict[str, float | None]  # field -> weighted term
    fallbacks: tuple[str, ...]  # "field→fallback" for each term read from its fallback


def run_fitness(summary: Summary, terms: tuple[FitnessTerm, ...]) -> RunScore:
    """Score one run: Σ weight × term of its summary's fields.

    Parameters
    ----------
    summary
        The run's summary.json.
    terms
        The fitness terms.

    Returns
    -------
    RunScore
        A term whose field and fallback are both missing or undefined is None, and so is
        the fitness then.
    """
    data = asdict(summary)
    weighted: dict[str, float | None] = {}
    fallbacks = []
    for term in terms:
        name = term.field
        if name not in data and term.fallback:
            fallbacks.append(f"{term.field}→{term.fallback}")
            name = term.fallback
        value = data.get(name)
        if value is None or not math.isfinite(float(value)):
            weighted[term.field] = None
            continue
        value = 1.0 - float(value) if term.transform == "one_minus" else float(value)
        weighted[term.field] = term.weight * value
    values = list(weighted.values())
    fitness = None if any(v is None for v in values) else float(sum(values))
    return RunScore(fitness, weighted, tuple(fallbacks))
