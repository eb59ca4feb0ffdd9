"""Observables of the paper (SPEC §5) as small functions and freud-style objects on NumPy arrays.

Modules: ``msd`` (rest-frame MSD, D̄_eff), ``neighbors`` (periodic Delaunay, Ψ6, ΔN_nn),
``phases`` (|Ψ6| standard errors, intermittency, labels), ``structure`` (S(q), shape
index, eccentricity, overlap χ, KS tests), ``fss`` (finite-size scaling),
``phase_diagram`` (figures), ``accuracy_speed`` (numerics chart).
"""
