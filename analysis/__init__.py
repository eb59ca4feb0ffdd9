"""Experiment drivers of a warp_pf clone: they run the simulator or read committed results, and
analyse them with :mod:`warp_pf.analysis`.

``accuracy_speed`` (the accuracy–cost chart and stability map of docs/accuracy.md),
``reproduction`` (docs/reproduction.md and its figures from docs/data/) and ``ks_null`` (how often the
structure table's KS tests reject a true null, docs/model.md §5).  Run them from the
repository root (``python -m analysis.reproduction``); they are not installed with the package.
"""
