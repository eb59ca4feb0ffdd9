"""What a physicist reads of a sweep: the readers, figures and report command lines above the runner.

Modules: ``figures`` (the phase diagram and the SL methods), ``curves`` (|Ψ6|(t), MSD, the FSS
collapse), ``phase_diagram`` (``python -m warp_pf.reports.phase_diagram``: all of them), ``movie``
(rendered trajectories), ``structure`` (the structure table), ``msd`` (D̄_eff of every replica),
``fss`` (the fine FSS grid from a pilot), ``hexatic`` with ``hexatic_figures`` (the hexatic report,
docs/hexatic.md).  They read a RESULTS_DIR through :mod:`warp_pf.results` and its config as a typed
:class:`warp_pf.config.Sweep`, and compute with the observables of :mod:`warp_pf.analysis`; nothing
below imports them (the runner draws its one figure through :func:`warp_pf.reports.figures.draw_phase_diagram`,
imported where it draws).
"""
