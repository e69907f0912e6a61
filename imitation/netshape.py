"""Network sizes: ``NetShape`` (the thesis' ``in-hidden-out``), read from text, and its weight count.

Plain Python, so that a config's sizes are checked without compiling the kernels of
``imitation.networks``, which re-exports these names.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["NetShape", "n_params", "parse_shape"]


class NetShape(NamedTuple):
    """Sizes of one Elman network (thesis notation ``n_in-n_hidden-n_out``).

    Parameters
    ----------
    n_in, n_hidden, n_out
        Input, hidden (= context) and output nodes.
    """

    n_in: int
    n_hidden: int
    n_out: int

    def __str__(self) -> str:
        return f"{self.n_in}-{self.n_hidden}-{self.n_out}"


def parse_shape(text: str) -> NetShape:
    """Read a network size: ``"8-4-4"`` → ``NetShape(8, 4, 4)``.

    Parameters
    ----------
    text
        ``IN-HIDDEN-OUT``, spaces around it allowed.

    Returns
    -------
    NetShape
        The sizes.

    Raises
    ------
    ValueError
        When it is not three positive integers joined by ``-``.
    """
    parts = str(text).strip().split("-")
    if len(parts) != 3 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"{text!r} is not of the form IN-HIDDEN-OUT (e.g. '8-4-4')")
    shape = NetShape(*(int(p) for p in parts))
    if min(shape) < 1:
        raise ValueError(f"{text!r}: every layer needs at least one node")
    return shape


def n_params(shape: NetShape) -> int:
    """Number of weights and biases of one network.

    Parameters
    ----------
    shape
        Its sizes.

    Returns
    -------
    int
        The length of its block in the flat weight vector.
    """
    i, h, o = shape
    return h * i + h * h + h + o * h + o
