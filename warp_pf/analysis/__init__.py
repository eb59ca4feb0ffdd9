"""Observables of the paper (docs/model.md §5) as small functions and freud-style objects on NumPy arrays.

Modules: ``msd`` (rest-frame MSD, D̄_eff), ``neighbors`` (periodic Delaunay, Ψ6, ΔN_nn),
``phases`` (|Ψ6| standard errors, intermittency, labels), ``structure`` (S(q), shape
index, eccentricity, overlap χ, KS tests), ``stats`` (correlation times, half means, the
replica jackknife, KS tests with a permutation null), ``fss`` (finite-size scaling),
``phase_diagram`` (figures), ``movie`` (rendered trajectories), ``hexatic`` (g6, C_G, χ6, U6,
defect clusters and their percolation; ``hexatic_report`` applies them to a sweep, docs/hexatic.md).
They read arrays and result files (:mod:`warp_pf.h5md`), never the simulator; the runner imports them, not the
other way round.  Experiments that need both (the accuracy chart, the reproduction report)
are the drivers in the repository's top-level ``analysis/`` folder.
"""
