"""Mean-square displacement in the monolayer's rest frame and the effective diffusivity.

``python -m warp_pf.reports.msd RESULTS_DIR`` prints D̄_eff per replica of a sweep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rest_frame(positions: np.ndarray) -> np.ndarray:
    """Subtract the mean displacement of all cells at each time: (T, N, d) → same."""
    x = np.asarray(positions, dtype=np.float64)
    return x - x.mean(axis=1, keepdims=True)


def msd_fft(positions: np.ndarray, rest: bool = True) -> np.ndarray:
    """MSD(τ) averaged over time origins and cells, for τ = 0 … T−1 samples.

    Uses MSD(τ) = ⟨x²(t+τ) + x²(t)⟩ − 2⟨x(t+τ)x(t)⟩ with the correlation by FFT
    (O(T log T)); coordinates are shifted to start at 0 first, so large unwrapped
    values cost no precision.

    Parameters
    ----------
    positions : (T, N, dim) unwrapped positions [δx]
    rest : subtract the centre-of-mass drift first (rest frame of the monolayer)
    """
    x = rest_frame(positions) if rest else np.asarray(positions, dtype=np.float64)
    x = x - x[:1]
    T = x.shape[0]
    sq = (x**2).sum(axis=2)  # (T, N)
    # S1(τ) = Σ_{t=0}^{T-1-τ} [x²(t) + x²(t+τ)]
    cs = np.concatenate([np.zeros((1, sq.shape[1])), np.cumsum(sq, axis=0)])
    tot = cs[-1]
    tau = np.arange(T)
    s1 = cs[T - tau] + (tot[None] - cs[tau])
    nfft = 1 << int(np.ceil(np.log2(2 * T)))
    f = np.fft.rfft(x, n=nfft, axis=0)
    corr = np.fft.irfft(f * np.conj(f), n=nfft, axis=0)[:T].sum(axis=2)  # Σ_t x(t)·x(t+τ)
    counts = (T - tau)[:, None]
    m = (s1 - 2.0 * corr) / counts
    return np.maximum(m.mean(axis=1), 0.0)


@dataclass
class DEff:
    """Result of :func:`d_eff`: normalised D̄_eff = slope/(4 D0) over the fit window."""

    value: float
    slope: float
    window: tuple[float, float]
    D0: float


def d_eff(msd: np.ndarray, lag_time: np.ndarray, v0: float, Dr: float, window=(0.25, 0.75)) -> DEff:
    """D̄_eff = slope of a linear fit of MSD(t) over the window ÷ 4 D0, D0 = v0²/(2 D_r).

    ``window`` is a fraction of the longest lag (the paper's D_r t ∈ [250, 750] of 1000
    is (0.25, 0.75)).  At v0 = 0 the value is NaN (D0 = 0: undefined; such points are
    labelled by structure, docs/model.md §5).
    """
    lag_time = np.asarray(lag_time, dtype=np.float64)
    tmax = lag_time[-1]
    sel = (lag_time >= window[0] * tmax) & (lag_time <= window[1] * tmax)
    if sel.sum() < 2:
        return DEff(np.nan, np.nan, window, np.nan)
    slope = np.polyfit(lag_time[sel], msd[sel], 1)[0]
    D0 = v0**2 / (2.0 * Dr) if Dr > 0 else np.inf
    value = slope / (4.0 * D0) if v0 > 0 and np.isfinite(D0) else np.nan
    return DEff(float(value), float(slope), tuple(window), float(D0))


class MSD:
    """freud-style: ``MSD().compute(positions, dt)`` then read ``.msd`` and ``.lag_time``."""

    def __init__(self, rest: bool = True):
        self.rest = rest
        self.msd: np.ndarray | None = None
        self.lag_time: np.ndarray | None = None

    def compute(self, positions: np.ndarray, sample_dt: float) -> MSD:
        self.msd = msd_fft(positions, self.rest)
        self.lag_time = np.arange(len(self.msd)) * float(sample_dt)
        return self
