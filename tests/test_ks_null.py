"""The structure table's KS null: the lattice's symmetries, a null that holds under spatial correlation.

The long study (three nulls, 1000 trials each, both methods) is ``python -m analysis.ks_null``; its rows
are docs/ks_null.csv and docs/model.md's table.  Here: the group is the lattice's, one null at a small
size in seconds, a planted effect found, and the docs' table is the committed study's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.ks_null import NULLS, Scene, draw, exact_size, lattice, markdown, pvalues
from warp_pf.analysis.neighbors import minimum_image
from warp_pf.analysis.stats import LatticeSymmetry
from warp_pf.analysis.structure import KS_PAIRS, defect_ks
from warp_pf.geometry import paper_box, triangular_lattice

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize("n", [4, 5, 6, 7])
def test_lattice_symmetries_are_the_isometries_of_the_simulators_lattice(n):
    """Every element maps the simulator's sites (triangular_lattice in a paper box, cell i at site i) onto
    themselves preserving every periodic distance; the elements are distinct, the identity is element 0,
    the set is closed under composition (a group, so the randomisation test is exact), and for even n the
    translations take cell 0 to every cell (for odd n the seam between two unshifted rows allows column
    shifts and reflections only: 2n images)."""
    sym = LatticeSymmetry(n)
    box = paper_box(n)
    pos = triangular_lattice(n, box)
    d = np.linalg.norm(minimum_image(pos[:, None] - pos[None], (box.Lx, box.Ly)), axis=-1)
    g = sym.element(np.arange(sym.order))
    assert sym.order == 4 * n * n if n % 2 == 0 else 4 * n
    assert np.array_equal(g[0], np.arange(n * n))
    assert all(np.array_equal(np.sort(e), np.arange(n * n)) for e in g)
    assert len({tuple(e) for e in g}) == sym.order
    assert all(np.allclose(d[np.ix_(e, e)], d, atol=1e-9) for e in g)
    elements = {tuple(e) for e in g}
    assert all(tuple(a[b]) in elements for a in g for b in g)
    assert len(set(g[:, 0])) == (n * n if n % 2 == 0 else 2 * n)
    with pytest.raises(ValueError, match="not the n × n lattice"):
        LatticeSymmetry.for_cells(n * n + 1)


def test_the_lattice_null_holds_for_compact_defect_clusters_where_permuting_tracks_does_not():
    """Values correlated between neighbours (0.78), defects in a 7-cell cluster placed independently of them:
    a true null.  Permuting whole class tracks among the cells scatters the cluster, so its null D is far
    less noisy than the observed one and it rejects at p < 0.05 in ≈ 27 % of trials (measured here: 49–59
    of 200 per comparison; 31–35 % at N = 100 in docs/model.md).  Moving the classes by the lattice's
    symmetries keeps the cluster whole and rejects at most at its exact size, 4/100 = 4 % for 99 draws at
    p < 0.05 (measured: 6–11 of 200).  200 trials at 4 % give 8 ± 2.8 rejections a comparison; 1 … 18 holds
    a correct test's count with probability 0.999 (binomial), all five comparisons' with at least 0.995.
    N = 36, two replicas of 20 frames: ≈ 5 s."""
    sc = Scene(n=6, replicas=2, frames=20, blobs=1)
    trials, M = 200, 99
    ps = pvalues("clusters", trials, M, sc)
    k = {m: {name: int(np.count_nonzero(p < 0.05)) for name, p in by.items()} for m, by in ps.items()}
    print(f"\nrejections of {trials} at p < 0.05: {k}")
    lo, hi = stats.binom.ppf([0.0005, 0.9995], trials, exact_size(M))
    assert (lo, hi) == (1, 18)
    assert all(lo <= x <= hi for x in k["lattice"].values()), k["lattice"]
    assert all(x > hi for x in k["tracks"].values()), k["tracks"]


def test_the_lattice_null_finds_a_planted_effect():
    """Negative defects' values raised and positive ones' lowered by 0.08 (1.1 of the values' spread) in the
    cluster null at the N = 100 table's size: every one of 10 trials has p < 0.05 in the comparison of the
    two defect classes (the study's power there: docs/model.md)."""
    sc = Scene()
    ps = pvalues("clusters", 10, 199, sc, effect=0.08, methods=("lattice",))
    assert np.all(ps["lattice"]["positive_vs_negative"] < 0.05), ps["lattice"]["positive_vs_negative"]


def test_the_synthetic_nulls_are_what_they_say():
    """Clusters are a cell and its six neighbours with one sign, pairs a 5-fold cell beside a 7-fold one, the
    independent null a cell's own telegraph; and defect_ks refuses a lattice null for a non-square N."""
    rng = np.random.default_rng(1)
    dist, nb = lattice(6)
    sc = Scene(n=6, replicas=1, frames=5, blobs=1)
    _, n_nn, _ = draw(rng, "clusters", sc)
    for frame in n_nn - 6:
        cells = np.flatnonzero(frame)
        assert len(cells) == 7 and len(set(frame[cells])) == 1
        assert any(set(cells) == {c, *nb[c]} for c in cells)
    _, n_nn, _ = draw(rng, "pairs", sc)
    for frame in n_nn - 6:
        (five,), (seven,) = np.flatnonzero(frame == -1), np.flatnonzero(frame == 1)
        assert dist[five, seven] == pytest.approx(1.0)
    v, n_nn, g = draw(rng, "independent", Scene(n=6, replicas=2, frames=5))
    assert v.shape == n_nn.shape == (10, 36) and list(g) == [0] * 5 + [1] * 5 and set(n_nn.ravel()) <= {5, 6, 7}
    with pytest.raises(ValueError, match="null='tracks'"):
        defect_ks(v[:, :35], n_nn[:, :35], g, permutations=9, boot=0)
    assert set(defect_ks(v[:, :35], n_nn[:, :35], g, permutations=9, boot=0, null="tracks")) > {"frames"}


def test_the_docs_table_is_the_committed_study():
    """docs/ks_null.csv holds the study's rows (``python -m analysis.ks_null --out``): at least 200 trials of
    each of the three true nulls, the lattice null's rejection rate in [3 %, 7 %] for every comparison, the
    permutation null's outside it where the cells are not exchangeable, and a planted effect found; docs/model.md
    shows exactly its table (``python -m analysis.ks_null --table docs/ks_null.csv``)."""
    df = pd.read_csv(DOCS / "ks_null.csv")
    true = df[df["effect"] == 0]
    assert set(true["null"]) == set(NULLS) and (true["trials"] >= 200).all()
    assert set(true["comparison"]) == {name for name, _, _ in KS_PAIRS}
    lat = true[true["method"] == "lattice"]
    assert lat["rate"].between(0.03, 0.07).all(), lat
    old = true[(true["method"] == "tracks") & (true["null"] == "clusters")]
    assert (old["rate"] > 0.2).all()
    planted = df[(df["effect"] > 0) & (df["method"] == "lattice")]
    assert len(planted) and (planted.groupby("effect")["rate"].max() > 0.5).all()
    text = (DOCS / "model.md").read_text()
    missing = [line for line in markdown(df) if line not in text]
    assert not missing, missing
