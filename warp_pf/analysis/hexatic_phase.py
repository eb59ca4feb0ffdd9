"""The structural phase of one point from its frames (docs/hexatic.md §3): the decays of g6 and C_G with
bootstrap error bars, ξ of short-ranged decays from the fine bins, the local order (coexistence,
polycrystal) and the free dislocations, combined by :func:`structural_phase`.

``StructuralPhase(box).compute(frames, groups=replica_of_each_frame)`` with frames (T, N, 2) [δx] fills
``phase``, ``note`` and the estimates; ``row()`` gives them as the report's columns.  Pure: arrays in,
NumPy results out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dislocations import Dislocations
from .hexatic import ETA6_MAX, ETAG_MAX, Correlations, DecayFit, DefectClusters, fit_decay, kthny_phase
from .local_order import RADIUS, LocalOrder
from .neighbors import bond_order, periodic_delaunay_bonds_many

N_BOOT = 200
#: the central 68 % of the resamples: the ±1σ interval of a normal estimate
INTERVAL = (0.16, 0.84)
#: a label stands when at least this share of the resamples gives it (else the 68 % interval of its
#: deciding exponent holds the threshold: undecided)
AGREEMENT = INTERVAL[1]
#: free dislocations per frame, on average, for the "η_G > 1/3 with free dislocations" hexatic
MIN_FREE = 1.0
#: the local-order outcomes need room for domains: a box side of at least this many coarse-graining radii
LOCAL_MIN_SIDE = 4.0
#: and they are the point's label where they hold in at least this share of its frames
LOCAL_FRAMES = 0.5


@dataclass
class Estimate:
    """A fitted value with its bootstrap standard error ``err`` and 68 % interval [``lo``, ``hi``] (NaN where
    there is nothing to resample: one frame, or one block)."""

    value: float
    err: float
    lo: float
    hi: float


@dataclass
class DecayEstimate:
    """One correlation's decay: the fit of the pooled frames (``fit``), its exponent η and length ξ with
    bootstrap errors; ``xi_source``: ``"windows"`` (the fit of windows of one spacing), ``"fine bins"`` (a
    decay too fast for windows: fitted on the exact fine bins from the first shell to the noise floor),
    ``"bound"`` (even the fine bins fall to the floor in one step: ξ is an upper bound), ``""`` (no ξ: not
    exponential); ``kinds`` (B,) the kind of each resample, ``etas`` (B,) its η."""

    fit: DecayFit
    eta: Estimate
    xi: Estimate
    xi_source: str
    kinds: np.ndarray
    etas: np.ndarray


def integrated_time(x: np.ndarray) -> float:
    """Integrated autocorrelation time τ [frames] of a series (Sokal's window: sum ρ(t) up to the first
    W ≥ 5 τ(W)); 1/2 for independent frames, NaN for fewer than four."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n < 4 or np.var(x) == 0:
        return float("nan") if n < 4 else 0.5
    y = x - x.mean()
    f = np.fft.rfft(y, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    rho = acf / acf[0]
    tau = 0.5
    for w in range(1, n):
        tau += rho[w]
        if w >= 5 * tau:
            break
    return float(max(tau, 0.5))


def frame_blocks(groups: np.ndarray, block: int) -> list[np.ndarray]:
    """Frame indices cut into blocks of ``block`` consecutive frames of one group (replica), the bootstrap's
    units (a shorter last block of a group is kept)."""
    groups = np.asarray(groups)
    out = []
    for g in dict.fromkeys(groups.tolist()):
        idx = np.flatnonzero(groups == g)
        out += [idx[i : i + block] for i in range(0, len(idx), block)]
    return out


def short_range_xi(
    r: np.ndarray,
    c: np.ndarray,
    spacing: float,
    r_end: float | None = None,
    floor: float = 0.02,
    c0: float | None = None,
) -> tuple[float, str]:
    """ξ [δx] of a decay too fast for windows of one spacing, from the fine bins (exact pair sums).

    From the largest value between a/2 and 1.5 a (the first shell; closer pairs are overlapping cells, where
    the windows start too) to ``r_end`` (where the windows reached the
    floor; default 3.5 spacings), the bins above ``floor`` — a liquid's g6 dips between its shells, so the
    bins are not cut at the first dip: with three or more, ξ = −1/slope of log c against r
    (``"fine bins"``); with two, the two-point ξ; with none beyond the peak, the fall to the floor within
    one bin gives the bound ξ ≤ (r_floor − r_peak)/ln(c_peak/floor) (``"bound"``).  A first shell within
    twice the floor is noise: then, given ``c0`` = ⟨|ψ6|²⟩ (g6 at r = 0, the self term), the fall from it to
    the floor by the first bin past a/2 gives the bound ξ ≤ r/ln(c0/floor).  NaN and ``""`` where nothing
    decays."""
    r = np.asarray(r, float)
    c = np.asarray(c, float)
    ok = np.isfinite(c)
    near = ok & (r >= 0.5 * spacing) & (r <= 1.5 * spacing)
    if not near.any():
        return float("nan"), ""
    i0 = int(np.flatnonzero(near)[np.argmax(c[near])])
    hi = 3.5 * spacing if r_end is None else float(r_end)
    idx = np.flatnonzero(ok & (r >= r[i0]) & (r <= hi))
    below = idx[c[idx] <= floor]
    if below.size == 0:
        return float("nan"), ""
    if c[i0] <= 2 * floor:
        first = np.flatnonzero(ok & (r >= 0.5 * spacing) & (c <= floor))
        if c0 is not None and c0 > 2 * floor and first.size:
            return float(r[first[0]] / np.log(c0 / floor)), "bound"
        return float("nan"), ""
    keep = idx[c[idx] > floor]
    if len(keep) >= 3:
        slope = np.polyfit(r[keep], np.log(c[keep]), 1)[0]
        return (float(-1.0 / slope), "fine bins") if slope < 0 else (float("nan"), "")
    if len(keep) == 2:
        return float((r[keep[1]] - r[keep[0]]) / np.log(c[keep[0]] / c[keep[1]])), "fine bins"
    return float((r[below[0]] - r[i0]) / np.log(c[i0] / floor)), "bound"


def _quantiles(x: np.ndarray) -> tuple[float, float, float]:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return float("nan"), float("nan"), float("nan")
    lo, hi = np.quantile(x, INTERVAL)
    return float(np.std(x, ddof=1)), float(lo), float(hi)


def _xi_of(fit: DecayFit, fine_r, fine_c, spacing: float, r_end: float, fine: bool, c0=None) -> tuple[float, str]:
    """ξ of an exponential decay: the windows' fit where it has three windows or more (or is C_G's, whose
    fine bins swing with the shells as G·Δr does), else g6's fine bins."""
    if fit.kind != "exponential":
        return float("nan"), ""
    if (fit.n_points >= 3 or not fine) and np.isfinite(fit.xi):
        return fit.xi, "windows"
    return short_range_xi(fine_r, fine_c, spacing, r_end, c0=c0) if fine else (float("nan"), "")


def _floor_edge(co: dict, name: str, spacing: float, floor: float = 0.02) -> float:
    """The upper edge [δx] of the first window at or below ``floor`` (3.5 spacings if none)."""
    c = co[name]
    below = np.flatnonzero(np.isfinite(c) & (c <= floor))
    return float(co["r"][below[0]] + spacing / 2) if below.size else 3.5 * spacing


def decay_estimate(
    cor: Correlations,
    name: str,
    blocks: list[np.ndarray],
    n_boot: int = N_BOOT,
    seed: int = 0,
    self_term: np.ndarray | None = None,
    r_min: float | None = None,
) -> DecayEstimate:
    """The decay of ``name`` ("g6" or "C_G") of the pooled frames of ``cor``, refitted on ``n_boot`` bootstrap
    resamples of the ``blocks`` (each resample draws as many blocks as there are, with replacement, and pools
    their frames' pair sums); every resample is fitted over the pooled fit's range.  ``self_term`` (T,) is
    each frame's ⟨|ψ6|²⟩ (g6 at r = 0), for the bound on a ξ6 below the first shell (:func:`short_range_xi`);
    ``r_min`` [δx] starts the fit further out than the first window."""
    st = None if self_term is None else np.asarray(self_term, float)
    co = cor.coarse()
    fine = cor.fine()
    fit = fit_decay(co["r"], co[name], r_min=r_min)
    r_end = _floor_edge(co, name, cor.spacing)
    xi, src = _xi_of(fit, fine["r"], fine[name], cor.spacing, r_end, name == "g6", None if st is None else st.mean())
    kinds, etas, xis = [], [], []
    if len(blocks) >= 2 and fit.kind != "undetermined":
        rng = np.random.default_rng(seed)
        for _ in range(n_boot):
            w = np.zeros(cor.frames)
            for b in rng.integers(0, len(blocks), len(blocks)):
                w[blocks[b]] += 1.0
            cb = cor.coarse(frame_weights=w)
            fb = fit_decay(cb["r"], cb[name], r_min=fit.r_lo, r_max=fit.r_hi)
            kinds.append(fb.kind)
            etas.append(fb.eta)
            if src in ("fine bins", "bound"):
                fw = cor.fine(frame_weights=w)
                c0 = None if st is None else float(w @ st / w.sum())
                xis.append(short_range_xi(fw["r"], fw[name], cor.spacing, r_end, c0=c0)[0])
            else:
                xis.append(fb.xi if fb.kind == "exponential" else np.nan)
    nan3 = (np.nan, np.nan, np.nan)
    e_err, e_lo, e_hi = _quantiles(etas) if np.isfinite(fit.eta) else nan3
    x_err, x_lo, x_hi = _quantiles(xis) if src and np.isfinite(xi) else nan3
    return DecayEstimate(
        fit,
        Estimate(fit.eta, e_err, e_lo, e_hi),
        Estimate(xi, x_err, x_lo, x_hi),
        src,
        np.array(kinds, dtype=object),
        np.array(etas, float),
    )


def _orientational(kind: str, eta: float, eta6_max: float) -> bool:
    return kind == "constant" or (kind == "algebraic" and eta <= eta6_max)


def _decay_label(k6, e6, kG, eG, free: bool, eta6_max: float, etag_max: float) -> str:
    """The label from the two decays of one (re)sample and whether dislocations are free."""
    if k6 == "undetermined":
        return "undetermined"
    if not _orientational(k6, e6, eta6_max):
        return "liquid"  # short-ranged bond order: a liquid whatever C_G says (or cannot say)
    if kG == "undetermined":
        return "undetermined"
    if kG == "exponential":
        return "hexatic"
    if kG == "algebraic" and eG > etag_max and free:
        return "hexatic"
    return "solid"


def structural_phase(
    g6: DecayEstimate,
    cg: DecayEstimate,
    free_per_frame: float,
    bound_per_frame: float,
    defects_any: bool,
    coexistence_share: float = 0.0,
    polycrystal_share: float = 0.0,
    local_summary: str = "",
    eta6_max: float = ETA6_MAX,
    etag_max: float = ETAG_MAX,
) -> tuple[str, str, float]:
    """The structural phase rule (docs/hexatic.md §3): (label, note, share of resamples that agree).

    1. **coexistence** where the local order is two compact domains in at least half the frames, else
       **polycrystal** where it is grains separated by defect lines in at least half the frames
       (:class:`~warp_pf.analysis.local_order.LocalOrder`; the shares are passed in);
    2. otherwise the decays: **liquid** if g6 is exponential or algebraic with η6 > 1/4; **hexatic** if g6 is
       long-ranged and C_G exponential, or algebraic with η_G > 1/3 *and* free dislocations (at least
       ``MIN_FREE`` per frame on average, :class:`~warp_pf.analysis.dislocations.Dislocations`); **solid**
       otherwise — a C_G with η_G > 1/3 but bound dislocations only is a soft crystal, and the note says so;
    3. the same rule on every bootstrap resample of the decays: if fewer than 84 % of them give the pooled
       label (the 68 % interval of the deciding exponent holds its threshold, 1/4 or 1/3, or the kind of
       decay flips), the label is **undecided** and the note says between which.
    """
    free = free_per_frame >= MIN_FREE
    if coexistence_share >= LOCAL_FRAMES:
        return "coexistence", f"coexistence in {coexistence_share:.0%} of the frames: {local_summary}", 1.0
    if polycrystal_share >= LOCAL_FRAMES:
        return "polycrystal", f"polycrystal in {polycrystal_share:.0%} of the frames: {local_summary}", 1.0
    f6, fg = g6.fit, cg.fit
    label = _decay_label(f6.kind, f6.eta, fg.kind, fg.eta, free, eta6_max, etag_max)
    notes = []
    agree = 1.0
    if label != "undetermined" and len(g6.kinds) and len(cg.kinds):
        labs = [
            _decay_label(k6, e6, kG, eG, free, eta6_max, etag_max)
            for k6, e6, kG, eG in zip(g6.kinds, g6.etas, cg.kinds, cg.etas, strict=True)
        ]
        agree = float(np.mean([x == label for x in labs]))
        if agree < AGREEMENT:
            share = {x: labs.count(x) / len(labs) for x in sorted(set(labs), key=labs.count, reverse=True)}
            what = ", ".join(f"{k} {v:.0%}" for k, v in share.items())
            notes.append(f"undecided ({label} from the pooled frames; of {len(labs)} resamples {what})")
            label = "undecided"
    elif label != "undetermined":
        notes.append("no error bar (one frame or one block)")
    if label in ("solid", "undecided") and fg.kind == "algebraic" and fg.eta > etag_max and not free:
        if not defects_any:
            notes.append(
                f"η_G = {fg.eta:.2f} > 1/3 with no defect in any frame: the positional decay is elastic, "
                "a crystal whose long-wavelength displacements grew, not a hexatic"
            )
        elif bound_per_frame == 0 and free_per_frame == 0:
            notes.append(
                f"η_G = {fg.eta:.2f} > 1/3 but no dislocation: the defects are neutral clusters only (5–7–5–7 "
                "quartets, no net Burgers vector): a soft crystal, not a hexatic"
            )
        else:
            notes.append(
                f"η_G = {fg.eta:.2f} > 1/3 but dislocations bound in pairs only ({bound_per_frame:.2g} bound, "
                f"{free_per_frame:.2g} free per frame): a soft crystal, not a hexatic"
            )
    if label == "hexatic" and fg.kind == "exponential" and not free:
        notes.append(f"C_G exponential with {free_per_frame:.2g} free dislocations per frame")
    return label, "; ".join(notes), agree


@dataclass
class StructuralPhase:
    """Everything the structural phase of a point rests on, from its frames, freud-style.

    ``StructuralPhase(box).compute(frames, psi6_local, n_nn, bonds, groups)`` with frames (T, N, 2) [δx]
    (ψ6, coordination numbers and Delaunay bonds per frame computed when not given) and ``groups`` (T,) the
    replica of each frame (frames of one replica in time order; default: all independent) fills
    ``correlations`` (:class:`~warp_pf.analysis.hexatic.Correlations`), ``g6``, ``C_G``
    (:class:`DecayEstimate`), ``block`` (frames per bootstrap block: 2τ of the frames' own g6 and C_G
    series, at least 1), ``local`` and ``dislocations`` (one per frame), ``clusters`` (one
    :class:`~warp_pf.analysis.hexatic.DefectClusters` per frame), ``phase``, ``phase_kthny`` (the decays'
    label without local order, dislocations or error bars), ``note``, ``agreement``; :meth:`row` the columns.

    Parameters
    ----------
    box : (Lx, Ly) [δx]
    n_boot : bootstrap resamples; block : frames per block (default from the autocorrelation time)
    seed : the bootstrap's seed; correlations : keyword arguments of :class:`Correlations`
    """

    box: tuple
    n_boot: int = N_BOOT
    block: int | None = None
    seed: int = 0
    correlations: dict | None = None

    def compute(self, frames, psi6_local=None, n_nn=None, bonds=None, groups=None) -> StructuralPhase:
        L = tuple(float(v) for v in np.asarray(self.box, float).reshape(2))
        P = np.asarray(frames, dtype=np.float64)
        if P.ndim == 2:
            P = P[None]
        T, N = P.shape[:2]
        if bonds is None:
            bonds = periodic_delaunay_bonds_many(P, L)
        if psi6_local is None or n_nn is None:
            bos = [bond_order(p, L, b) for p, b in zip(P, bonds, strict=True)]
            psi6_local = np.stack([b.psi6_local for b in bos]) if psi6_local is None else psi6_local
            n_nn = np.stack([b.n_nn for b in bos]) if n_nn is None else n_nn
        psi = np.asarray(psi6_local).reshape(T, N)
        nnn = np.asarray(n_nn).reshape(T, N)
        groups = np.arange(T) if groups is None else np.asarray(groups)
        cor = Correlations(L, **(self.correlations or {})).compute(P, psi)
        if self.block is None:
            cnt, s6, sG = cor.frame_sums
            with np.errstate(invalid="ignore", divide="ignore"):
                series = [np.nansum(s6, axis=1) / cnt.sum(axis=1)]
                if sG is not None:
                    series.append(np.nansum(sG, axis=1) / cnt.sum(axis=1))
            taus = [integrated_time(s[groups == g]) for s in series for g in dict.fromkeys(groups.tolist())]
            taus = [t for t in taus if np.isfinite(t)]
            block = max(1, int(np.ceil(2 * max(taus)))) if taus else 1
            # at least two blocks per replica, or there is nothing to resample
            block = min(block, max(1, int(np.min(np.bincount(np.unique(groups, return_inverse=True)[1])) // 2)))
        else:
            block = int(self.block)
        blocks = frame_blocks(groups, block)
        self.g6 = decay_estimate(cor, "g6", blocks, self.n_boot, self.seed, np.mean(np.abs(psi) ** 2, axis=1))
        self.C_G = decay_estimate(cor, "C_G", blocks, self.n_boot, self.seed)
        self.clusters = [DefectClusters(L).compute(p, n, b) for p, n, b in zip(P, nnn, bonds, strict=True)]
        self.local = [
            LocalOrder(L, spacing=cor.spacing).compute(p, s, n, b)
            for p, s, n, b in zip(P, psi, nnn, bonds, strict=True)
        ]
        self.dislocations = [
            Dislocations(L, spacing=cor.spacing).compute(p, c, lo)
            for p, c, lo in zip(P, self.clusters, self.local, strict=True)
        ]
        roomy = min(L) >= LOCAL_MIN_SIDE * RADIUS * cor.spacing
        coex = float(np.mean([lo.coexistence for lo in self.local])) if roomy else 0.0
        poly = float(np.mean([lo.polycrystal for lo in self.local])) if roomy else 0.0
        fo = np.mean([lo.ordered_fraction for lo in self.local])
        if coex >= LOCAL_FRAMES:
            summary = (
                f"{fo:.0%} of the cells locally ordered (|ψ̄6| ≥ 0.5), in domains with "
                f"{np.mean([lo.interface_fraction for lo in self.local]):.0%} of the cells at their interfaces"
            )
        else:
            sel = [lo for lo in self.local if lo.polycrystal] or self.local
            summary = (
                f"{np.mean([len(lo.grain_fractions) for lo in sel]):.2g} grains, misoriented by up to "
                f"{np.mean([lo.misorientation for lo in sel]):.1f}°"
            )
        self.free_per_frame = float(np.mean([d.n_free for d in self.dislocations]))
        self.bound_per_frame = float(np.mean([d.n_bound for d in self.dislocations]))
        defects_any = any(c.defect.any() for c in self.clusters)
        self.phase, self.note, self.agreement = structural_phase(
            self.g6, self.C_G, self.free_per_frame, self.bound_per_frame, defects_any, coex, poly, summary
        )
        self.phase_kthny = kthny_phase(self.g6.fit, self.C_G.fit)
        self.coexistence_share, self.polycrystal_share = coex, poly
        self.ordered_fraction = float(fo)
        self.correlations_ = cor
        self.block_used = block
        self.frames = T
        return self

    def row(self) -> dict:
        """The report's columns (docs/hexatic.md §6)."""
        out = {}
        for tag, e in (("6", self.g6), ("G", self.C_G)):
            pre = "g6" if tag == "6" else "CG"
            out[f"{pre}_kind"] = e.fit.kind
            out[f"eta{tag}"] = e.eta.value
            out[f"eta{tag}_err"] = e.eta.err
            out[f"eta{tag}_lo"] = e.eta.lo
            out[f"eta{tag}_hi"] = e.eta.hi
            out[f"xi{tag}"] = e.xi.value
            out[f"xi{tag}_err"] = e.xi.err
            out[f"xi{tag}_source"] = e.xi_source
        out.update(
            {
                "phase": self.phase,
                "phase_agreement": self.agreement,
                "phase_kthny": self.phase_kthny,
                "phase_note": self.note,
                "bootstrap_block": self.block_used,
                "ordered_fraction": self.ordered_fraction,
                "coexistence_frames": self.coexistence_share,
                "polycrystal_frames": self.polycrystal_share,
                "misorientation": float(np.mean([lo.misorientation for lo in self.local])),
                "dislocations_per_frame": float(np.mean([d.n_dislocations for d in self.dislocations])),
                "free_dislocations_per_frame": self.free_per_frame,
                "bound_dislocations_per_frame": self.bound_per_frame,
                "disclinations_per_frame": float(np.mean([d.n_disclinations for d in self.dislocations])),
            }
        )
        return out
