"""Elman networks (simple recurrent networks) and truncated backpropagation through time.

Thesis §5.1: every model of the architecture is an Elman network — a sigmoid hidden layer
whose activation at the previous step is fed back as *context* input, sigmoid outputs,
a bias on every node, weights drawn from N(0, 0.2). Sizes are written ``in-hidden-out``
(the thesis' "8-4-4").

Storage. The compiled trainer keeps every network's parameters in one flat float64 vector
``w``; a network is an offset into it plus its sizes (``NetShape``). Its block is laid out

    W_in  (hidden × in), W_ctx (hidden × hidden), b_h (hidden), W_out (out × hidden), b_out (out)

row-major, so weights can be saved, compared and checkpointed as one array.

Learning (thesis (5.6)): Δw = δ · f'(net) · λ · error, i.e. gradient descent on
½·λ·|target − y|² with f' = y(1 − y) for the sigmoid. The error is backpropagated
through the context connections for ``depth`` steps (truncated BPTT): depth 1 treats the
context as a fixed input (plain Elman/SRN training), depth k also propagates into the
k − 1 earlier steps of the epoch (never past its start, where the memory was cleared).
The activations of the earlier steps are the ones recorded when they were computed.

The kernels are numba-compiled (``cache=True``) and take plain arrays, so one compiled
signature serves every experiment.
"""

from __future__ import annotations

import math

import numba

from dance.core.compat_numba import ensure_disk_cache

from .netshape import NetShape, n_params, parse_shape  # re-exported

__all__ = [
    "NetShape",
    "add_direct",
    "add_directs",
    "direct_backward",
    "elman_backward",
    "elman_forward",
    "largest_layer",
    "n_params",
    "parse_shape",
    "sigmoid",
]

ensure_disk_cache(__file__)  # before the kernels below (and architecture's): a read-only install still caches


@numba.njit(cache=True, inline="always")
def sigmoid(z: float) -> float:
    """Thesis (5.1): 1 / (1 + e^(−z)), written to avoid overflow for large |z|.

    Parameters
    ----------
    z
        The net input.

    Returns
    -------
    float
        The activation in (0, 1).
    """
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


@numba.njit(cache=True)
def elman_forward(w, off, n_in, n_hid, n_out, x, h_prev, h, y):
    """One step: h = σ(W_in x + W_ctx h_prev + b_h), y = σ(W_out h + b_out).

    Parameters
    ----------
    w
        The flat weight vector.
    off, n_in, n_hid, n_out
        Where the network's block starts in ``w``, and its sizes.
    x
        (n_in,) the input.
    h_prev
        (n_hid,) the context: the hidden activation of the previous step, zeros after
        the memory is cleared.
    h, y
        Written: the hidden activation (n_hid) and the output (n_out).
    """
    wi = off
    wc = wi + n_hid * n_in
    bh = wc + n_hid * n_hid
    wo = bh + n_hid
    bo = wo + n_out * n_hid
    for j in range(n_hid):
        s = w[bh + j]
        row = wi + j * n_in
        for k in range(n_in):
            s += w[row + k] * x[k]
        row = wc + j * n_hid
        for k in range(n_hid):
            s += w[row + k] * h_prev[k]
        h[j] = sigmoid(s)
    for o in range(n_out):
        s = w[bo + o]
        row = wo + o * n_hid
        for j in range(n_hid):
            s += w[row + j] * h[j]
        y[o] = sigmoid(s)


@numba.njit(cache=True)
def elman_backward(w, g, off, n_in, n_hid, n_out, xs, hs, t, depth, y, err, scale, d_h, d_prev):
    """Accumulate ``scale`` · (the weight change of (5.6)) for the output of step ``t`` into ``g``.

    The error flows back through the context weights for ``depth`` steps, not past s = 0.
    ``g`` is only added to, so online learning applies it after each step and batch
    learning sums an epoch.

    Parameters
    ----------
    w
        The flat weight vector.
    g
        Its length; the change is added to the network's block.
    off, n_in, n_hid, n_out
        Where the network's block starts in ``w``, and its sizes.
    xs, hs
        ``xs[s]`` the input of step s, ``hs[s + 1]`` its hidden activation and ``hs[0]``
        the cleared memory (zeros), so ``hs[s]`` is step s's context.
    t
        The step whose output is corrected.
    depth
        Steps of truncated backpropagation through time (1 = plain Elman training).
    y
        (n_out,) the output made at step ``t``.
    err
        (n_out,) target − output, in the output's [0, 1] units.
    scale
        δ·λ.
    d_h, d_prev
        Scratch vectors of length ≥ n_hid.
    """
    wi = off
    wc = wi + n_hid * n_in
    bh = wc + n_hid * n_hid
    wo = bh + n_hid
    bo = wo + n_out * n_hid
    h_t = hs[t + 1]
    # output layer: δ_o = λ·error·f'(net_o)
    for j in range(n_hid):
        d_h[j] = 0.0
    for o in range(n_out):
        d_o = scale * err[o] * y[o] * (1.0 - y[o])
        g[bo + o] += d_o
        row = wo + o * n_hid
        for j in range(n_hid):
            g[row + j] += d_o * h_t[j]
            d_h[j] += w[row + j] * d_o
    for j in range(n_hid):
        d_h[j] *= h_t[j] * (1.0 - h_t[j])
    # hidden layer, back through time over the context connections
    s = t
    for k in range(depth):
        x = xs[s]
        h_ctx = hs[s]
        for j in range(n_hid):
            dj = d_h[j]
            g[bh + j] += dj
            row = wi + j * n_in
            for m in range(n_in):
                g[row + m] += dj * x[m]
            row = wc + j * n_hid
            for m in range(n_hid):
                g[row + m] += dj * h_ctx[m]
        if k + 1 == depth or s == 0:
            break
        # δ_h(s−1) = (W_ctxᵀ δ_h(s)) ⊙ f'(h(s−1)), where h(s−1) = hs[s]
        for m in range(n_hid):
            acc = 0.0
            for j in range(n_hid):
                acc += w[wc + j * n_hid + m] * d_h[j]
            d_prev[m] = acc * h_ctx[m] * (1.0 - h_ctx[m])
        for m in range(n_hid):
            d_h[m] = d_prev[m]
        s -= 1


@numba.njit(cache=True)
def add_direct(w, off, x, first, y, n):
    """Direct input → output weights (``inverse_skip``): y_o ← σ(net_o + w[off + o] (x[first + o] − 1/2)), o < n.

    ``net_o`` is recovered from y_o = σ(net_o) (clamped to 1e-15 of 0 and 1), so the network's
    forward pass stays as it is; x − 1/2 is 0 for the change input's zero speed.

    Parameters
    ----------
    w
        The flat weight vector; the n direct weights start at ``off``.
    off
        Where they start.
    x
        The network's input; input ``first + o`` feeds output o.
    first
        The first input that feeds an output (J: the change input after the posture).
    y
        The network's output, changed in place.
    n
        How many outputs have a direct weight.
    """
    for o in range(n):
        yo = min(max(y[o], 1e-15), 1.0 - 1e-15)
        z = math.log(yo / (1.0 - yo)) + w[off + o] * (x[first + o] - 0.5)
        y[o] = 1.0 / (1.0 + math.exp(-z))


@numba.njit(cache=True)
def largest_layer(nets):
    """The widest layer of any network of a net table: the size of the buffers one pass needs.

    A loop, not ``nets[:, 1:4].max()``: numba compiles numpy's max of a strided view in 0.8 s.

    Parameters
    ----------
    nets
        (K, 4) int64 rows (offset, inputs, hidden, outputs), ``ArchitectureSpec.net_table()``.

    Returns
    -------
    int
        The largest count of inputs, hidden or output units.
    """
    size = 0
    for k in range(nets.shape[0]):
        for c in range(1, 4):
            size = max(size, nets[k, c])
    return size


@numba.njit(cache=True)
def add_directs(w, own, module, shared, x, first, y, n):
    """``add_direct`` of a module's own direct weights, then of those every module shares (``skip_sharing``).

    Parameters
    ----------
    w
        The flat weight vector.
    own, module
        Where module 0's own n direct weights start (module i's at ``own + i·n``), −1 without
        them; the module.
    shared
        Where the n direct weights every module shares start, −1 without them.
    x, first, y, n
        As ``add_direct``: the input, the first input that feeds an output, the output (changed
        in place) and how many outputs have a direct weight.
    """
    if own >= 0:
        add_direct(w, own + module * n, x, first, y, n)
    if shared >= 0:
        add_direct(w, shared, x, first, y, n)


@numba.njit(cache=True)
def direct_backward(g, off, x, first, y, err, scale, n):
    """Add ``scale`` · (5.6)'s change of the direct weights of ``add_direct`` to ``g``.

    Δw[off + o] = scale · err_o · y_o (1 − y_o) · (x[first + o] − 1/2), o < n: the output layer's
    rule with the direct input in place of a hidden unit.

    Parameters
    ----------
    g
        Added to: a gradient vector, or the weight vector itself for an update in place.
    off
        Where the n direct weights start.
    x
        The network's input; input ``first + o`` feeds output o.
    first
        The first input that feeds an output.
    y
        (≥ n,) the output made with the direct weights.
    err
        (≥ n,) target − output, in the output's [0, 1] units.
    scale
        δ·λ.
    n
        How many outputs have a direct weight.
    """
    for o in range(n):
        g[off + o] += scale * err[o] * y[o] * (1.0 - y[o]) * (x[first + o] - 0.5)
