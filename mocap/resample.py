"""Anti-aliased, zero-phase resampling of sampled series from the capture rate to the robot's.

The capture runs at 50–200 Hz, the robot is controlled at 20 Hz. Keeping every k-th
sample (the thesis' method) folds everything above the new Nyquist frequency back into
the motion (a 15 Hz tremor at 200 Hz becomes a 5 Hz wobble at 20 Hz). Here the series is
low-pass filtered by a linear-phase FIR in a polyphase resampler
(``scipy.signal.resample_poly``), whose delay is compensated, so nothing moves in time.

Edges: each run of finite samples is extended at both ends by linear prediction (a Burg
AR model of the run's last seconds, after removing a linear trend) far enough that the
filter never sees zero padding or a mirror image: the motion, and any fast component in
it, simply goes on, so the first and last samples neither ring nor sag and a fast
component is removed right up to the ends. (Odd reflection, the usual ``filtfilt``
padding, keeps the end sample's value, fast part included, and lets it fade over about a
second; it is kept as the fallback for runs too short to fit a model.) NaN spans
(unfilled capture gaps) stay NaN: every finite run is resampled on its own, on the same
global output grid.

Optionally a zero-lag Butterworth low-pass (the biomechanics default) is applied first,
forward and backward (``sosfiltfilt``): the stated order is the design order, the
effective order is twice that and the phase is zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from dance.core.errors import InputError

__all__ = ["METHODS", "Resampler", "finite_runs"]

#: ``poly``: anti-aliased polyphase FIR; ``naive``: pick samples, no filter (thesis, comparison only).
METHODS = ("poly", "naive")

_MAX_FACTOR = 1000  # largest up/down factor accepted (beyond it the filter gets huge)
_STOPBAND_DB = 60.0  # FIR attenuation at and above the output Nyquist frequency
_PASSBAND = 0.8  # passband edge as a fraction of the lower Nyquist frequency
EDGES = ("each finite run extended at both ends by linear prediction (Burg AR(12) on up to 2 s, "
         "linear trend removed); runs under 48 samples by point reflection")


def _signal():
    """``scipy.signal``, imported where a capture is resampled: it takes over a second to import,
    and the commands that only read angles (``dance train``, ``run``, ``recognize``) never need it."""
    from scipy import signal  # lazy import: see the docstring

    return signal


def finite_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in a 1-D bool array (e.g. the finite samples of a series).

    Parameters
    ----------
    valid
        1-D, anything ``bool`` takes.

    Returns
    -------
    list of (int, int)
        ``[start, stop)`` index pairs, in order.
    """
    v = np.concatenate([[False], np.asarray(valid, dtype=bool), [False]])
    edges = np.flatnonzero(v[1:] != v[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def _odd_pad(x: np.ndarray, before: int, after: int) -> np.ndarray:
    """Extend ``x`` by point reflection about its end samples (continuous value and slope)."""
    if len(x) == 1:
        return np.full(before + len(x) + after, x[0])
    return np.pad(x, (before, after), mode="reflect", reflect_type="odd")


AR_ORDER = 12  # linear-prediction order of the edge extension
_AR_FIT_S = 2.0  # the prediction is fitted on at most this much of each end


def _burg(x: np.ndarray, order: int) -> np.ndarray:
    """AR polynomial ``a`` (``a[0] = 1``; x[n] ≈ −Σ a[k] x[n−k]) by Burg's method, which is always stable."""
    f = x.astype(np.float64).copy()
    b = f.copy()
    a = np.array([1.0])
    for m in range(order):
        ff, bb = f[m + 1 :], b[m:-1]
        den = ff @ ff + bb @ bb
        if not den > 1e-300:
            break
        k = -2.0 * (ff @ bb) / den
        f[m + 1 :], b[m + 1 :] = ff + k * bb, bb + k * ff
        a = np.concatenate([a, [0.0]])
        a = a + k * a[::-1]
    return a


def _predict(x: np.ndarray, n: int, fit_len: int) -> np.ndarray:
    """``n`` samples continuing ``x``: linear trend + AR prediction of the rest."""
    seg = x[-fit_len:]
    k = np.arange(len(seg), dtype=np.float64)
    slope, icpt = np.polyfit(k, seg, 1)
    resid = seg - (slope * k + icpt)
    a = _burg(resid, AR_ORDER)
    out = np.concatenate([resid[-(len(a) - 1) :] if len(a) > 1 else resid[:0], np.zeros(n)])
    p = len(a) - 1
    coef = -a[1:][::-1]  # newest last
    for i in range(p, p + n):
        out[i] = coef @ out[i - p : i] if p else 0.0
    kk = np.arange(len(seg), len(seg) + n, dtype=np.float64)
    return out[p:] + slope * kk + icpt


def extend_run(x: np.ndarray, before: int, after: int, rate: float) -> np.ndarray:
    """``x`` extended at both ends by linear prediction, for a filter to run over.

    A Burg AR(``AR_ORDER``) model is fitted on the last ≤ 2 s of each end, after removing a
    linear trend, so that a filter sees the motion go on instead of a mirror image or
    zeros; runs under ``4 * AR_ORDER`` samples use point reflection instead.

    Parameters
    ----------
    x
        One finite run (1-D).
    before, after
        Samples to add at the start and at the end.
    rate
        Sampling rate, Hz (sets how many samples 2 s are).

    Returns
    -------
    np.ndarray
        ``before + len(x) + after`` samples, ``x`` in the middle.
    """
    if len(x) < 4 * AR_ORDER:
        return _odd_pad(x, before, after)
    fit_len = min(len(x), max(4 * AR_ORDER, int(_AR_FIT_S * rate)))
    head = _predict(x[::-1], before, fit_len)[::-1] if before else x[:0]
    tail = _predict(x, after, fit_len) if after else x[:0]
    return np.concatenate([head, x, tail])


@dataclass(frozen=True)
class Resampler:
    """Resample series from ``source_hz`` to ``target_hz`` (see the module docstring).

    Output sample ``j`` lies at ``j / target_hz`` seconds after the first input sample.

    Parameters
    ----------
    source_hz
        Rate of the input, Hz.
    target_hz
        Rate of the output, Hz.
    method
        ``poly`` (anti-aliased polyphase FIR) or ``naive`` (pick samples; the thesis'
        method, for comparison only, cannot raise the rate).
    lowpass_hz
        Cut-off of a zero-lag Butterworth filter applied at the source rate before
        resampling; None: none.
    lowpass_order
        Its design order, 1 to 10 (the effective order is twice that).

    Raises
    ------
    InputError
        If a rate is not a positive number, the method unknown, the cut-off not below the
        source's Nyquist frequency, the order out of range, or the ratio of the rates too
        fine for exact resampling (factors up to 1000).
    """

    source_hz: float
    target_hz: float
    method: str = "poly"
    lowpass_hz: float | None = None
    lowpass_order: int = 4

    def __post_init__(self) -> None:
        for opt, value in (("source rate", self.source_hz), ("--rate", self.target_hz)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(opt, f"must be a positive number of Hz, got {value!r}")
        if self.method not in METHODS:
            raise InputError("--decimate", f"unknown method {self.method!r} (choose {' or '.join(METHODS)})")
        if self.lowpass_hz is not None:
            nyq = self.source_hz / 2
            if not (math.isfinite(self.lowpass_hz) and 0 < self.lowpass_hz < nyq):
                raise InputError(
                    "--lowpass", f"cut-off must be between 0 and {nyq:g} Hz (half the {self.source_hz:g} Hz source rate), got {self.lowpass_hz:g}"
                )
        if not (isinstance(self.lowpass_order, int) and 1 <= self.lowpass_order <= 10):
            raise InputError("lowpass order", f"must be an integer from 1 to 10, got {self.lowpass_order!r}")
        source, target = (Fraction(v).limit_denominator(10**6) for v in (self.source_hz, self.target_hz))
        if source == 0 or target == 0:
            raise InputError("--rate", f"{self.source_hz:g} Hz to {self.target_hz:g} Hz: rates below 1e-6 Hz cannot "
                             "be resampled exactly")
        ratio = target / source
        if ratio.numerator > _MAX_FACTOR or ratio.denominator > _MAX_FACTOR:
            raise InputError(
                "--rate",
                f"{self.source_hz:g} Hz to {self.target_hz:g} Hz is the ratio {ratio.numerator}/{ratio.denominator}, "
                f"too fine for exact resampling (factors up to {_MAX_FACTOR}); choose a rate with a simpler ratio",
            )
        if self.method == "naive" and ratio > 1:
            raise InputError("--decimate", "naive decimation cannot raise the rate; use --decimate poly")

    # -- the grid -------------------------------------------------------------------------
    @property
    def up(self) -> int:
        """Upsampling factor: the numerator of target/source in lowest terms."""
        return self._ratio.numerator

    @property
    def down(self) -> int:
        """Downsampling factor: the denominator of target/source in lowest terms."""
        return self._ratio.denominator

    @property
    def _ratio(self) -> Fraction:
        return Fraction(self.target_hz).limit_denominator(10**6) / Fraction(self.source_hz).limit_denominator(10**6)

    def n_out(self, n_in: int) -> int:
        """Number of output samples: every grid time up to the last input sample's.

        Parameters
        ----------
        n_in
            Number of input samples.

        Returns
        -------
        int
            Number of output samples (0 for no input).
        """
        if n_in <= 0:
            return 0
        return (n_in - 1) * self.up // self.down + 1

    # -- filters --------------------------------------------------------------------------
    def fir(self) -> np.ndarray:
        """The anti-aliasing FIR at the upsampled rate (unit DC gain), linear phase.

        Passband to 80 % of the lower Nyquist frequency, ≥ 60 dB down from that Nyquist
        frequency on (so nothing that would alias survives), Kaiser window.

        Returns
        -------
        np.ndarray
            The taps, an odd number of them (a whole-sample delay).
        """
        up = self.up
        fs_up = self.source_hz * up
        nyq_low = min(self.source_hz, self.target_hz) / 2
        width = (1 - _PASSBAND) * nyq_low / (fs_up / 2)  # transition width, fraction of Nyquist
        numtaps, beta = _signal().kaiserord(_STOPBAND_DB, width)
        numtaps |= 1  # odd: a whole-sample delay, compensated exactly
        cutoff = (1 + _PASSBAND) / 2 * nyq_low
        return _signal().firwin(numtaps, cutoff, window=("kaiser", beta), fs=fs_up)

    def _butter(self):
        return _signal().butter(self.lowpass_order, self.lowpass_hz, btype="low", fs=self.source_hz, output="sos")

    def describe(self) -> dict:
        """What this resampler does, for the JSON report.

        Returns
        -------
        dict
            ``source_hz``, ``target_hz``, ``method``, ``decimation`` (the method and its
            filter) and ``lowpass`` (None, or the Butterworth filter).
        """
        out: dict = {"source_hz": self.source_hz, "target_hz": self.target_hz, "method": self.method}
        if self.method == "poly":
            taps = self.fir()
            out["decimation"] = {
                "method": "poly",
                "description": "polyphase FIR resampling (scipy.signal.resample_poly), delay compensated (zero phase)",
                "up": self.up,
                "down": self.down,
                "fir_taps": int(len(taps)),
                "fir_window": "kaiser",
                "passband_hz": _PASSBAND * min(self.source_hz, self.target_hz) / 2,
                "stopband_hz": min(self.source_hz, self.target_hz) / 2,
                "stopband_attenuation_db": _STOPBAND_DB,
                "edges": EDGES,
            }
        else:
            out["decimation"] = {
                "method": "naive",
                "description": "nearest input sample to each output time, no anti-alias filter "
                "(every k-th sample for an integer ratio; the thesis' method, for comparison only)",
                "every": (self.down // self.up) if self.up == 1 else self.down / self.up,
            }
        if self.lowpass_hz is None:
            out["lowpass"] = None
        else:
            out["lowpass"] = {
                "type": "butterworth",
                "order": self.lowpass_order,
                "cutoff_hz": self.lowpass_hz,
                "applied": "forward and backward (scipy.signal.sosfiltfilt): zero phase, effective order "
                f"{2 * self.lowpass_order}",
                "edges": EDGES,
            }
        return out

    # -- the work -------------------------------------------------------------------------
    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Resample ``x`` along axis 0; each finite run on its own, NaN spans stay NaN.

        Parameters
        ----------
        x
            ``(n,)`` or ``(n, k)`` samples at ``source_hz``, NaN where missing.

        Returns
        -------
        np.ndarray
            ``(n_out(n),)`` or ``(n_out(n), k)`` samples at ``target_hz``.

        Raises
        ------
        ValueError
            If ``x`` is neither 1-D nor 2-D.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            return self._column(x)
        if x.ndim != 2:
            raise ValueError(f"expected a 1-D or 2-D array, got shape {x.shape}")
        out = np.empty((self.n_out(x.shape[0]), x.shape[1]))
        for k in range(x.shape[1]):
            out[:, k] = self._column(x[:, k])
        return out

    def _column(self, x: np.ndarray) -> np.ndarray:
        n_out = self.n_out(len(x))
        y = np.full(n_out, np.nan)
        taps = self.fir() if self.method == "poly" else None
        for a, b in finite_runs(np.isfinite(x)):
            run = x[a:b]
            if self.lowpass_hz is not None:
                run = self._lowpass(run)
            if self.method == "naive":
                self._naive_run(run, a, y)
            else:
                self._poly_run(run, a, taps, y)
        return y

    def _lowpass(self, run: np.ndarray) -> np.ndarray:
        if len(run) < 2:
            return run
        sos = self._butter()
        # the filter's impulse response has decayed after a few periods of the cut-off
        pad = int(math.ceil(4 * self.source_hz / self.lowpass_hz)) + 3 * self.lowpass_order
        padded = extend_run(run, pad, pad, self.source_hz)
        return _signal().sosfiltfilt(sos, padded, padtype=None)[pad : pad + len(run)]

    def _out_span(self, a: int, b: int) -> tuple[int, int]:
        """Output indices ``[j0, j1)`` whose times fall within input samples ``a .. b-1``."""
        up, down = self.up, self.down
        j0 = -((-a * up) // down)  # ceil(a * up / down)
        j1 = (b - 1) * up // down + 1
        return j0, j1

    def _naive_run(self, run: np.ndarray, a: int, y: np.ndarray) -> None:
        j0, j1 = self._out_span(a, a + len(run))
        if j1 <= j0:
            return
        j = np.arange(j0, j1)
        src = np.floor(j * self.down / self.up + 0.5).astype(np.int64) - a
        y[j0:j1] = run[np.clip(src, 0, len(run) - 1)]

    def _poly_run(self, run: np.ndarray, a: int, taps: np.ndarray, y: np.ndarray) -> None:
        up, down = self.up, self.down
        j0, j1 = self._out_span(a, a + len(run))
        if j1 <= j0:
            return
        half = (len(taps) - 1) // 2  # filter half-length at the upsampled rate
        need = -(-half // up) + 1  # input samples of context each side
        # start the padded run on an input index whose time is an output time (a multiple
        # of `down`), so that the resampler's output k is global output j_start + k
        start = ((a - need) // down) * down
        before = a - start
        stop = a + len(run) + need
        after = stop - (a + len(run))
        padded = extend_run(run, before, after, self.source_hz)
        res = _signal().resample_poly(padded, up, down, window=taps, padtype="constant")
        j_start = start * up // down
        y[j0:j1] = res[j0 - j_start : j1 - j_start]
