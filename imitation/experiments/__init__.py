"""The shipped experiments (one TOML file each) and how a name or a path finds its config's text.

Kept apart from ``imitation.config`` (which needs the architecture, hence NumPy and Numba)
so that the command line refuses an unknown experiment before it imports the trainer.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from dance.core.errors import InputError
from dance.core.tomlfile import read_text_file

__all__ = ["experiment_names", "read_experiment"]


def experiment_names() -> list[str]:
    """The experiments shipped in ``imitation/experiments``.

    Returns
    -------
    list[str]
        Their names, sorted.
    """
    folder = resources.files(__name__)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def read_experiment(name_or_path: str | Path) -> tuple[str, str, str]:
    """The text of an experiment's config, by a shipped name or a TOML file's path.

    Parameters
    ----------
    name_or_path
        A name of ``experiment_names`` or a path (one ending in ``.toml``, or one that exists).

    Returns
    -------
    tuple[str, str, str]
        A label for error messages (the file's path), the TOML text, and the experiment's
        default name (the shipped name or the file's stem).

    Raises
    ------
    InputError
        For an unknown name, or a file that is missing or is not UTF-8 text.

    Examples
    --------
    >>> read_experiment("ks")[0]
    'imitation/experiments/ks.toml'
    """
    text_path = Path(name_or_path)
    if str(name_or_path).endswith(".toml") or text_path.exists():
        return str(text_path), read_text_file(text_path, "config file"), text_path.stem
    names = experiment_names()
    if str(name_or_path) not in names:
        raise InputError(None, f"unknown experiment {str(name_or_path)!r}; experiments are: {', '.join(names)} "
                         "(or a CONFIG.toml)")
    resource = resources.files(__name__) / f"{name_or_path}.toml"
    return f"imitation/experiments/{name_or_path}.toml", resource.read_text(encoding="utf-8"), str(name_or_path)
