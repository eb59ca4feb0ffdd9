"""How often the KS tests of the structure table reject a true null, and whether they find a planted effect.

``python -m analysis.ks_null [--trials 1000] [--permutations 199] [--only NULL] [--out FILE.csv]``
``python -m analysis.ks_null --table FILE.csv ...`` (the markdown table of rows written before)

The structure table compares χ (or any per-cell observable) between defect classes with a KS distance D
and a randomisation p-value (:func:`warp_pf.analysis.structure.defect_ks`).  A p-value is only as good as
its null: this draws synthetic monolayers in which the class tracks are independent of the values (so
every rejection is false) and counts the trials with p < 0.05, for both nulls of ``defect_ks``:

* ``tracks`` (the code's earlier default): whole class tracks permuted among the cells of a replica,
  exact only if the cells are exchangeable;
* ``lattice`` (the default): the class tracks moved by a translation or reflection of the n × n lattice
  the cells start on (:class:`warp_pf.analysis.stats.LatticeSymmetry`), which keeps their spatial
  arrangement.

Three nulls, each on the simulator's lattice order (cell ``r n + k`` at column k of row r, odd rows
shifted by half a spacing) of an ideal triangular torus, n × n cells, R replicas, F frames:

* ``independent``: every cell's value is a static offset plus AR(1) noise (a = 0.8: τ_int = 9 frames),
  independent between cells, and its class a telegraph process (a defect ``p_defect`` of the time,
  ``dwell`` frames on average, random sign) independent between cells: exchangeable cells;
* ``clusters``: the offsets and the noise are Gaussian random fields, correlated between neighbours
  (kernel width ``xi`` spacings: correlation exp(−1/4) = 0.78 between neighbours at xi = 1), and the
  defects are ``blobs`` compact 7-cell clusters (a cell and its six neighbours, one sign per blob),
  each alive ``dwell`` frames on average and reborn at a uniformly drawn cell;
* ``pairs``: the same values, and the defects ``blobs`` adjacent 5–7 pairs (a 5-fold cell and one of its
  six neighbours 7-fold), as a dislocation is.

A planted effect (negative defects' values + ``effect``, positive ones' − ``effect``, the SM's sign)
checks that the lattice null still finds one.  ``report()`` gives the rows of the table in
docs/model.md §5 (KS tests); the whole study takes ≈ 20 min on one core, 4–9 min a null (``--only``).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from warp_pf._version import add_version
from warp_pf.analysis.structure import KS_NULLS, KS_PAIRS, defect_ks

NULLS = ("independent", "clusters", "pairs")
ALPHA = 0.05


@dataclass(frozen=True)
class Scene:
    """Size and correlations of the synthetic monolayer (defaults: the N = 100 KS table, two runs)."""

    n: int = 10  # cells per row and rows: N = n²
    replicas: int = 2
    frames: int = 50
    a: float = 0.8  # AR(1) coefficient of the noise per frame (τ_int = (1 + a)/(1 − a) = 9 frames)
    offset: float = 0.05  # spread of every cell's static value offset
    noise: float = 0.05  # spread of the AR(1) noise
    xi: float = 1.0  # kernel width of the correlated fields [spacings]
    dwell: float = 15.0  # mean life of a defect (telegraph), blob or pair [frames]
    p_defect: float = 0.2  # fraction of time a cell is a defect (independent null)
    blobs: int = 2  # clusters or pairs alive at any frame

    def __post_init__(self):
        if self.n < 4 or self.n % 2:
            raise ValueError(f"Scene: n = {self.n} must be even and ≥ 4 (a triangular torus with 6 neighbours)")


def lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Torus distances (N, N) between the sites of an ideal n × n triangular lattice in the simulator's
    cell order [spacings], and the six neighbours (N, 6) of every site."""
    r, k = np.divmod(np.arange(n * n), n)
    pos = np.stack([k + 0.5 * (r % 2), r * np.sqrt(3) / 2], axis=1)
    side = np.array([n, n * np.sqrt(3) / 2])
    d = pos[:, None] - pos[None]
    d -= side * np.round(d / side)
    dist = np.hypot(d[..., 0], d[..., 1])
    nb = np.argsort(dist, axis=1, kind="stable")[:, 1:7]
    assert np.allclose(dist[np.arange(n * n)[:, None], nb], 1.0)
    return dist, nb


def _fields(rng: np.random.Generator, sc: Scene, kernel: np.ndarray | None) -> np.ndarray:
    """(R, F, N) values: a static offset plus AR(1) noise per cell, each smoothed by ``kernel`` (None: none)."""
    R, F, N = sc.replicas, sc.frames, sc.n * sc.n
    z0 = rng.normal(size=(R, N))
    x = np.empty((R, F, N))
    x[:, 0] = rng.normal(size=(R, N))
    for t in range(1, F):
        x[:, t] = sc.a * x[:, t - 1] + np.sqrt(1 - sc.a**2) * rng.normal(size=(R, N))
    if kernel is not None:
        z0, x = z0 @ kernel.T, x @ kernel.T
    return sc.offset * z0[:, None, :] + sc.noise * x


def _telegraph(rng: np.random.Generator, sc: Scene) -> np.ndarray:
    """(R, F, N) classes −1/0/+1: each cell a defect ``p_defect`` of the time, for ``dwell`` frames on average."""
    R, F, N = sc.replicas, sc.frames, sc.n * sc.n
    leave = 1.0 / sc.dwell
    enter = leave * sc.p_defect / (1.0 - sc.p_defect)
    c = np.empty((R, F, N), dtype=np.int64)
    cur = np.where(rng.random((R, N)) < sc.p_defect, rng.choice([-1, 1], (R, N)), 0)
    for t in range(F):
        if t:
            u = rng.random((R, N))
            sign = rng.choice([-1, 1], (R, N))
            cur = np.where((cur != 0) & (u < leave), 0, np.where((cur == 0) & (u < enter), sign, cur))
        c[:, t] = cur
    return c


def _blobs(rng: np.random.Generator, sc: Scene, nb: np.ndarray, kind: str) -> np.ndarray:
    """(R, F, N) classes of ``sc.blobs`` defect groups alive at every frame, each reborn with probability
    1/dwell per frame at a uniformly drawn cell: a 7-cell cluster of one random sign ("clusters") or a
    5-fold cell with a 7-fold neighbour ("pairs").  Where groups overlap the later one's classes win."""
    R, F, N, K = sc.replicas, sc.frames, sc.n * sc.n, sc.blobs
    centre = rng.integers(0, N, (R, K))
    other = rng.integers(0, 6, (R, K))
    sign = rng.choice([-1, 1], (R, K))
    c = np.zeros((R, F, N), dtype=np.int64)
    rows = np.arange(R)
    for t in range(F):
        if t:
            reborn = rng.random((R, K)) < 1.0 / sc.dwell
            centre = np.where(reborn, rng.integers(0, N, (R, K)), centre)
            other = np.where(reborn, rng.integers(0, 6, (R, K)), other)
            sign = np.where(reborn, rng.choice([-1, 1], (R, K)), sign)
        for j in range(K):
            if kind == "clusters":
                cells = np.concatenate([centre[:, j, None], nb[centre[:, j]]], axis=1)  # (R, 7)
                c[rows[:, None], t, cells] = sign[:, j, None]
            else:
                c[rows, t, centre[:, j]] = -1
                c[rows, t, nb[centre[:, j], other[:, j]]] = 1
    return c


def draw(rng: np.random.Generator, null: str, sc: Scene = Scene(), effect: float = 0.0):
    """One synthetic monolayer of null ``null`` (:data:`NULLS`): values (R·F, N), coordination numbers
    6 + class (R·F, N) and the replica of every frame (R·F,), as :func:`defect_ks` takes them; with
    ``effect`` ≠ 0 negative defects' values are raised by it and positive ones' lowered."""
    if null not in NULLS:
        raise ValueError(f"null = {null!r}, not one of {NULLS}")
    if null == "independent":
        v, c = _fields(rng, sc, None), _telegraph(rng, sc)
    else:
        dist, nb = lattice(sc.n)
        w = np.exp(-(dist**2) / (2 * sc.xi**2))
        w /= np.sqrt((w**2).sum(axis=1, keepdims=True))  # unit variance per cell: the spreads stay offset, noise
        v, c = _fields(rng, sc, w), _blobs(rng, sc, nb, null)
    v = v - effect * c
    R, F, N = v.shape
    return v.reshape(R * F, N), 6 + c.reshape(R * F, N), np.repeat(np.arange(R), F)


def pvalues(
    null: str,
    trials: int,
    permutations: int = 199,
    sc: Scene = Scene(),
    effect: float = 0.0,
    methods=KS_NULLS,
    seed: int = 0,
) -> dict[str, dict[str, np.ndarray]]:
    """{method: {comparison: (trials,) p-values}} of :func:`defect_ks` (each of ``methods``, on the same
    draws) over ``trials`` draws of ``null``; trial k's data are seeded by (seed, null, k, effect)."""
    out = {m: {name: np.empty(trials) for name, _, _ in KS_PAIRS} for m in methods}
    for k in range(trials):
        rng = np.random.default_rng([seed, NULLS.index(null), k, int(round(effect * 1e6))])
        v, n_nn, g = draw(rng, null, sc, effect)
        for m in methods:
            res = defect_ks(v, n_nn, g, permutations=permutations, boot=0, seed=k, null=m)
            for name, _, _ in KS_PAIRS:
                out[m][name][k] = res[name].pvalue
    return out


def exact_size(permutations: int, alpha: float = ALPHA) -> float:
    """The largest rejection rate a randomisation test of ``permutations`` draws can have at p < alpha
    under its null: p = (1 + #)/(1 + M) < α for # ≤ ⌈α(1 + M)⌉ − 2 (ties lower it further)."""
    return (int(np.ceil(alpha * (1 + permutations))) - 1) / (1 + permutations)


def report(
    trials: int = 1000,
    permutations: int = 199,
    sc: Scene = Scene(),
    effects: tuple[float, ...] = (0.04,),
    power_trials: int = 200,
    seed: int = 0,
    only: tuple[str, ...] = NULLS,
    log=print,
) -> pd.DataFrame:
    """Rejection rates at p < 0.05: one row per (null, effect, comparison, method) with the rejections,
    the trials, the rate and its 95 % Clopper–Pearson interval.  Effect 0 is the true null (every
    rejection false) over ``trials``; each effect of ``effects`` (planted in the ``clusters`` null, the
    hardest for the lattice null: a few clusters carry all of a class's samples) over ``power_trials``;
    ``only`` restricts both to some nulls."""
    rows = []
    jobs = [(null, 0.0, trials) for null in only] + [
        ("clusters", e, power_trials) for e in effects if "clusters" in only
    ]
    for null, effect, n in jobs:
        t0 = time.perf_counter()
        ps = pvalues(null, n, permutations, sc, effect, seed=seed)
        for m, by in ps.items():
            for name, p in by.items():
                k = int(np.count_nonzero(p < ALPHA))
                ci = stats.binomtest(k, n).proportion_ci(0.95)
                rows.append(dict(null=null, effect=effect, comparison=name, method=m, rejections=k, trials=n,
                                 rate=k / n, lo=ci.low, hi=ci.high, permutations=permutations))  # fmt: skip
        log(f"{null} (effect {effect:g}): {n} trials in {time.perf_counter() - t0:.0f} s")
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame) -> list[str]:
    """The table of docs/model.md: per data set (true null or planted effect) and method, the rejection rate
    at p < 0.05 of every comparison [%] with its 95 % interval."""
    names = [name for name, _, _ in KS_PAIRS]
    label = {"tracks": "any permutation (`tracks`, old)", "lattice": "lattice symmetries (`lattice`)"}
    lines = [
        "| data (trials) | null | " + " | ".join(n.replace("_", " ") for n in names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    df = df.assign(_order=df["null"].map(NULLS.index)).sort_values(["effect", "_order"], kind="stable")
    for (effect, _, null), part in df.groupby(["effect", "_order", "null"], sort=False):
        what = f"{null}, true null" if effect == 0 else f"{null}, effect {effect:g}"
        for m in ("tracks", "lattice"):
            rows = part[part["method"] == m].set_index("comparison")
            if rows.empty:
                continue
            cells = [
                f"{100 * rows.at[n, 'rate']:.1f} [{100 * rows.at[n, 'lo']:.1f}, {100 * rows.at[n, 'hi']:.1f}]"
                for n in names
            ]
            lines.append(f"| {what} ({int(rows['trials'].iloc[0])}) | {label[m]} | " + " | ".join(cells) + " |")
    return lines


def main(argv=None) -> int:
    """Null rejection rates and power of the structure table's KS tests on synthetic monolayers."""
    p = argparse.ArgumentParser(prog="python -m analysis.ks_null", description=main.__doc__)
    add_version(p)
    p.add_argument("--trials", type=int, default=1000, help="draws of each true null (default 1000)")
    p.add_argument("--power-trials", type=int, default=200, help="draws with a planted effect (default 200)")
    p.add_argument("--permutations", type=int, default=199, help="draws of each test's null (default 199)")
    p.add_argument("--effect", type=float, action="append", help="planted effect(s) (default 0.04)")
    p.add_argument("--only", choices=NULLS, action="append", help="run only these nulls (default all three)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="also write the rows as CSV")
    p.add_argument("--table", type=Path, nargs="+", help="print the table of CSV files written before; run nothing")
    a = p.parse_args(argv)
    if a.table:
        df = pd.concat([pd.read_csv(f) for f in a.table], ignore_index=True)
        print("\n".join(markdown(df)))
        return 0
    if a.trials < 1 or a.power_trials < 1 or a.permutations < 19:
        print("error: --trials and --power-trials ≥ 1, --permutations ≥ 19", file=sys.stderr)
        return 2
    sc = Scene()
    only = tuple(a.only or NULLS)
    df = report(a.trials, a.permutations, sc, tuple(a.effect or (0.04,)), a.power_trials, a.seed, only)
    print(f"\n{sc}; {a.permutations} draws per test: at most {100 * exact_size(a.permutations):.2f} % "
          "under a true null at p < 0.05\n")  # fmt: skip
    print("\n".join(markdown(df)))
    if a.out:
        df.to_csv(a.out, index=False)
        print(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
