"""Signal analysis shared by the flight logs, the simulator and the checks: spectra, the
oscillation detector and total variation, on samples ``x`` at times ``t`` over a list of
time intervals (start, end), half-open.

* **Spectrum** (:func:`welch`): per column, the Welch PSD (Hann, 2 s windows, 50 % overlap,
  linear detrend per window) over each interval resampled uniformly at the median sample
  rate, averaged over the intervals weighted by their number of windows; at least 3 windows
  are needed (None otherwise).
* **Oscillation** (:func:`dominant_peak`): a peak is a local maximum between 1 Hz and 0.8
  Nyquist whose PSD is at least 10 times (10 dB) the broadband level, the median PSD of the
  bins 3 to 10 bins either side of it (its Hann main lobe excluded).  The dominant
  oscillation is the significant peak of largest amplitude, ``sqrt(2 sum P df)`` over its
  main lobe (+-2 bins): the amplitude of the equivalent sinusoid; its frequency by
  log-parabolic interpolation; None without a peak.  ``designer log`` applies it to a PX4
  log's hover, ``designer simulate`` and the deployed check to a simulated flight.
* **Total variation** (:func:`total_variation`): ``sum_k |x_k - x_(k-1)|`` over consecutive
  samples inside the same interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Interval = tuple[float, float]

WELCH_WINDOW = 2.0  # s
MIN_WINDOWS = 3
F_MIN, NYQ_FRACTION = 1.0, 0.8
PROMINENCE = 10.0  # peak PSD over broadband level
LOBE, NEIGHBOURS = 2, 10  # bins: main lobe half-width, broadband neighbourhood


def in_intervals(t: np.ndarray, intervals: list[Interval]) -> np.ndarray:
    """Boolean mask of the samples inside any interval (closed at the start, open at the end)."""
    m = np.zeros(np.shape(t), dtype=bool)
    for lo, hi in intervals:
        m |= (t >= lo) & (t < hi)
    return m


# ----------------------------------------------------------------------------- spectrum


@dataclass
class Oscillation:
    freq: float  # Hz
    amp: float  # amplitude of the equivalent sinusoid, units of the signal
    ratio: float  # peak PSD over the broadband level


@dataclass
class Spectrum:
    f: np.ndarray
    psd: np.ndarray  # (nf, n_signals), units^2 / Hz
    windows: int
    peaks: list[Oscillation | None]


def welch(t: np.ndarray, x: np.ndarray, segments: list[Interval], window: float = WELCH_WINDOW
          ) -> tuple[np.ndarray, np.ndarray, int] | None:
    """Welch PSD of the columns of x (samples at t) averaged over the segments, weighted by
    their number of windows; None when fewer than MIN_WINDOWS windows fit."""
    from scipy import signal

    x = np.asarray(x, dtype=float).reshape(len(t), -1)
    if len(t) < 8 or not np.median(np.diff(t)) > 0:
        return None
    fs = 1.0 / float(np.median(np.diff(t)))
    n = int(round(window * fs))
    step = n - n // 2
    acc, count, f = None, 0, None
    for a, b in segments:
        grid = np.arange(max(a, t[0]), min(b, t[-1]), 1.0 / fs)
        if grid.size < n:
            continue
        xi = np.stack([np.interp(grid, t, c) for c in x.T], axis=-1)
        f, p = signal.welch(xi, fs=fs, window="hann", nperseg=n, noverlap=n // 2,
                            detrend="linear", axis=0)
        k = 1 + (grid.size - n) // step
        acc = p * k if acc is None else acc + p * k
        count += k
    if count < MIN_WINDOWS or f is None:
        return None
    return f, acc / count, count


def dominant_peak(f: np.ndarray, p: np.ndarray, f_min: float = F_MIN,
                  f_max: float | None = None, prominence: float = PROMINENCE
                  ) -> Oscillation | None:
    """The significant spectral peak of largest amplitude (the rule of the module docstring)."""
    f, p = np.asarray(f, dtype=float), np.asarray(p, dtype=float)
    f_max = NYQ_FRACTION * f[-1] if f_max is None else f_max
    df = float(f[1] - f[0])
    best: Oscillation | None = None
    for k in range(1, f.size - 1):
        if not (f_min <= f[k] <= f_max and p[k] > p[k - 1] and p[k] >= p[k + 1]):
            continue
        j = np.arange(max(1, k - NEIGHBOURS), min(f.size, k + NEIGHBOURS + 1))
        j = j[np.abs(j - k) > LOBE]
        if j.size < 4:
            continue
        level = float(np.median(p[j]))
        ratio = p[k] / level if level > 0 else np.inf
        if ratio < prominence:
            continue
        amp = float(np.sqrt(2.0 * p[max(0, k - LOBE):k + LOBE + 1].sum() * df))
        a, b, c = np.log(np.maximum(p[k - 1:k + 2], 1e-300))
        den = a - 2 * b + c
        shift = 0.5 * (a - c) / den if den != 0 else 0.0
        osc = Oscillation(float(f[k] + np.clip(shift, -0.5, 0.5) * df), amp, float(ratio))
        if best is None or osc.amp > best.amp:
            best = osc
    return best


def spectrum(t: np.ndarray, x: np.ndarray, segments: list[Interval]) -> Spectrum | None:
    """Welch PSD over the segments and the dominant peak of each column."""
    w = welch(t, x, segments)
    if w is None:
        return None
    f, p, n = w
    return Spectrum(f, p, n, [dominant_peak(f, p[:, i]) for i in range(p.shape[1])])


# ----------------------------------------------------------------------------- variation


def hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, first_held: bool = False
         ) -> np.ndarray:
    """Zero-order hold of ``values`` (sampled at ``t_src``, along the first axis) at times
    ``t``; before the first sample NaN, or with ``first_held`` the first sample (a replayed
    log's set-point from its first publication)."""
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = np.asarray(values, dtype=float)[np.clip(idx, 0, None)]
    if not first_held:
        out[idx < 0] = np.nan
    return out


def total_variation(t: np.ndarray, x: np.ndarray, intervals: list[Interval]) -> np.ndarray:
    """Sum of |delta| of the columns of x over consecutive samples inside the same interval
    (a flight's airborne intervals: the IADU of a torque, the TV of motor commands)."""
    tv = np.zeros(x.shape[1:])
    for lo, hi in intervals:
        m = (t >= lo) & (t < hi)
        if m.sum() > 1:
            tv += np.nansum(np.abs(np.diff(x[m], axis=0)), axis=0)
    return tv
