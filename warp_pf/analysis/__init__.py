"""Observables of the paper (docs/model.md §5) as small functions and freud-style objects on NumPy arrays.

Modules: ``msd`` (rest-frame MSD, D̄_eff), ``neighbors`` (periodic Delaunay, Ψ6, ΔN_nn),
``phases`` (|Ψ6| standard errors, intermittency, labels), ``rules`` (the two rule sets: the
authors' analysis scripts and ours), ``decide`` (whether a run can decide a label, and why not),
``structure`` (S(q), shape index, eccentricity, overlap χ, KS tests), ``shape`` (asphericity, the
authors' smoothed contour), ``stats`` (correlation times, half means, the
replica jackknife, KS tests with a permutation null), ``fss`` (finite-size scaling),
``hexatic`` (g6, C_G, χ6, U6, defect clusters and their percolation, docs/hexatic.md), ``local_order``
(coarse-grained ψ6: coexistence, grains), ``dislocations`` (Burgers vectors, bound and free) and
``hexatic_phase`` (bootstrap error bars and the structural phase rule).
Each takes arrays (positions [δx], fields, series) and returns plain results: no file I/O, no
figures, no command line, and no import of any other part of warp_pf.  What reads a RESULTS_DIR and
draws it is :mod:`warp_pf.reports`; the runner labels its rows with these functions.
"""
