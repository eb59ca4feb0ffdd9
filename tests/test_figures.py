"""Figures a physicist can publish: tiles inside the sampled range, ticks at the grid, thresholds
drawn and noted, Fig. S8's two methods, no repeated series, and all of it from observables only."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from warp_pf.config import resolve
from warp_pf.reports import curves, figures, phase_diagram


def _sweep(**sections):
    """A sweep of one point with the given sections (the figures read its thresholds and protocol)."""
    return resolve({"grid": {"d": [0.1], "Pe": [1.0]}, **sections})


def _points(ds=(0.1, 2.0), pes=(1.0, 2.0, 3.0), N=16):
    """A points table whose SEM and D_eff cross the paper's thresholds inside the grid."""
    rows = []
    for d in ds:
        for pe in pes:
            liquid = pe * (1 + d) > 3.5
            rows.append(
                {
                    "N": N,
                    "d": d,
                    "Pe": pe,
                    "psi6_mean": 0.3 if liquid else 0.9,
                    "psi6_sem": 2e-3 if pe == 2.0 else 1e-4,
                    "D_eff": 1e-2 if liquid else 1e-5,
                    "label_A": "SL" if liquid and pe == 2.0 else ("liquid" if liquid else "solid"),
                    "label_B": "liquid" if liquid else "solid",
                    "label_structural": "liquid" if liquid else "solid",
                }
            )
    return pd.DataFrame(rows)


def test_tiles_stay_inside_the_sampled_range_and_ticks_sit_at_the_grid():
    # the coarse d grid where the old extrapolated edge reached d = 0.2 − 1.05 < 0
    e = figures.tile_edges(np.array([0.1, 2.0]))
    assert e.tolist() == [0.1, 1.05, 2.0]
    e = figures.tile_edges(np.array([0.1, 0.25, 0.3, 0.5]))
    assert e[0] == 0.1 and e[-1] == 0.5 and np.all(np.diff(e) > 0)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    mesh = figures._heat(ax, _points(), "psi6_mean", figures.PSI_CMAP, 0, 1)
    xs = mesh.get_coordinates()[0, :, 0]
    assert xs.min() == 0.1 and xs.max() == 2.0  # no tile below the smallest sampled d
    assert ax.get_xticks().tolist() == [0.1, 2.0] and ax.get_yticks().tolist() == [1.0, 2.0, 3.0]
    plt.close(fig)


def test_thresholds_are_drawn_on_the_standard_error_panel_and_noted_when_scaled(tmp_path):
    import matplotlib.pyplot as plt

    pts = _points()
    th = figures.label_thresholds(None)
    assert th == figures.PAPER_THRESHOLDS and figures.threshold_note(None) is None
    fig, ax = plt.subplots()
    drawn = figures._threshold_lines(ax, pts, th)
    # both cross the grid (SEM 1e-4 … 2e-3, D_eff 1e-5 … 1e-2 around 5e-4): two contour lines
    assert drawn == ["s.e. = 0.0005: contour, colour bar", "D̄_eff = 0.0005: contour, dots: white above"]
    plt.close(fig)
    scaled = _sweep(analysis={"d_eff_threshold": 2e-3, "psi6_sem_threshold": 1e-2})
    note = figures.threshold_note(scaled)
    assert "scaled for a short run" in note and "0.002" in note and "0.01" in note
    fig, ax = plt.subplots()
    # a SEM threshold above every point has no contour: the legend names it and where it is drawn, the colour bar
    assert figures._threshold_lines(ax, pts, figures.label_thresholds(scaled)) == [
        "s.e. = 0.01: no point above, colour bar",
        "D̄_eff = 0.002: contour, dots: white above",
    ]
    plt.close(fig)
    paths = figures.draw_phase_diagram(pts, tmp_path / "figures", sweep=scaled)
    assert {p.suffix for p in paths} == {".png", ".pdf"}
    assert (tmp_path / "figures" / "phase_diagram.pdf").read_bytes()[:5] == b"%PDF-"


def test_both_sl_methods_side_by_side(tmp_path):
    import matplotlib.pyplot as plt

    captured = {}
    real_save = figures.save_figure

    def keep(fig, figdir, name):
        captured[name] = [ax.get_title() for ax in fig.axes]
        return real_save(fig, figdir, name)

    figures.save_figure = keep
    try:
        figures.draw_sl_methods(pd.concat([_points(), _points(N=36)]), tmp_path)
    finally:
        figures.save_figure = real_save
    titles = [t for t in captured["phase_diagram_sl"] if t]
    assert sum("method A" in t for t in titles) == 2 and sum("method B" in t for t in titles) == 2
    assert {t.split(",")[0] for t in titles} == {"N = 16", "N = 36"}
    plt.close("all")


def test_default_series_points_are_the_most_solid_the_most_liquid_and_the_sl_points():
    pts = _points()  # SL (method A) only at (2.0, 2.0); liquid at (2.0, 2.0), (2.0, 3.0), (0.1, 3.0)
    pts.loc[(pts["d"] == 0.1) & (pts["Pe"] == 1.0), "psi6_mean"] = 0.95  # the most solid
    pts.loc[(pts["d"] == 2.0) & (pts["Pe"] == 3.0), "psi6_mean"] = 0.2  # the most liquid
    assert curves.default_series_points(pts) == [(0.1, 1.0), (2.0, 3.0), (2.0, 2.0)]
    two = _points(ds=(0.1,), pes=(1.0, 3.0))  # the most solid, the most liquid, no SL: two rows
    two.loc[1, "psi6_mean"] = 0.4
    assert curves.default_series_points(two) == [(0.1, 1.0), (0.1, 3.0)]
    assert curves._unique_points([(0.1, 1.0), (0.1, 1.0 + 1e-12), (2.0, 1.0)]) == [(0.1, 1.0), (2.0, 1.0)]


def test_the_label_legend_sits_inside_its_panel_above_every_point():
    import matplotlib.pyplot as plt

    pts = _points(ds=(0.1, 0.25, 0.5, 1.0, 2.0))
    fig, ax = plt.subplots(figsize=(4.6, 4.5))
    figures._heat(ax, pts, "psi6_mean", figures.PSI_CMAP, 0, 1)
    figures._label_markers(ax, figures.display_labels(pts))
    fig.canvas.draw()
    box = ax.get_legend().get_window_extent()
    frame = ax.get_window_extent()
    assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
    top = ax.transData.transform((1.0, pts["Pe"].max()))[1]
    assert box.y0 > top  # every marker below the legend: it covers none
    # the log d axis: labelled at the grid values, unlabelled minor ticks between them
    assert ax.get_xscale() == "log" and ax.get_xticks().tolist() == [0.1, 0.25, 0.5, 1.0, 2.0]
    assert len(ax.xaxis.get_minorticklocs()) > 5 and not any(t.get_text() for t in ax.xaxis.get_minorticklabels())
    plt.close(fig)


def test_figures_and_d_eff_from_a_results_dir_without_positions(tiny_results, capsys, monkeypatch):
    import h5py

    from warp_pf.reports.msd import main as msd_main
    from warp_pf.reports.structure import main as structure_main

    res = tiny_results("series")
    with h5py.File(res / "trajectories" / "batch_000.h5") as f:
        assert "position" not in f["particles/cells"] and "fields" not in f  # observables only
    assert phase_diagram.main([str(res)]) == 0
    for name in ("phase_diagram", "phase_diagram_sl", "psi6_series", "msd"):
        for suffix in (".png", ".pdf"):
            assert (res / "figures" / f"{name}{suffix}").stat().st_size > 5_000, name
    # the MSD figure shades the D_eff fit window and draws the t and t² guides
    import matplotlib.pyplot as plt

    drawn = []
    monkeypatch.setattr(curves, "save_figure", lambda fig, figdir, name: drawn.append(fig) or [])
    curves.draw_msd(res)
    ax = drawn[0].axes[0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert r"$D_{\rm eff}$ fit window" in texts and r"$\propto t^2$" in texts and r"$\propto t$" in texts
    plt.close("all")
    capsys.readouterr()
    # D_eff from the stored MSD curves is the sweep's own, to the digits printed
    assert msd_main([str(res)]) == 0
    lines = [ln.split() for ln in capsys.readouterr().out.splitlines()[1:]]
    reps = pd.read_csv(res / "replicas.csv")
    for _, d, pe, _replica, de in lines:
        want = reps[np.isclose(reps["d"], float(d)) & np.isclose(reps["Pe"], float(pe))]["D_eff"].iloc[0]
        assert float(de) == pytest.approx(want, rel=1e-4)
    # the structure table from the per-cell rows the series run kept at its snapshots (no fields needed)
    assert structure_main([str(res)]) == 0
    assert "shape_index" in capsys.readouterr().out


def test_undecided_points_are_ringed_per_method_and_a_too_short_run_says_method_b_cannot_give_sl(tmp_path):
    import matplotlib.pyplot as plt

    pts = _points(ds=(0.1,), pes=(1.0, 2.0, 3.0))
    # (0.1, 3.0): liquid by 20 errors but its SE(|Ψ6|) 1e-4 is 0.8 errors from 5e-4 … → A undecided only;
    # (0.1, 1.0): D_eff 1 error below its threshold → every method undecided; (0.1, 2.0): decided
    pts["D_eff"] = [4e-4, 1e-2, 1e-2]
    pts["D_eff_se"] = [1e-4, 1e-4, 5e-4]
    pts["psi6_sem_se"] = [1e-5, 1e-5, 5e-4]
    a, b = figures.display_labels(pts, "label_A"), figures.display_labels(pts, "label_B")
    assert a["undecided"].tolist() == [True, False, True] and b["undecided"].tolist() == [True, False, False]
    fig, ax = plt.subplots()
    figures._label_markers(ax, a)
    rings = [c for c in ax.collections if c.get_label() == figures.UNDECIDED_STYLE["label"]]
    assert len(rings) == 1 and len(rings[0].get_offsets()) == 2
    plt.close(fig)
    # the CPU short run: 2e5 steps of Δt 0.5 at D_r 1e-4, sampled every 1e3 → 200 samples, 5/D_r = 100
    short = {
        "protocol": {"production_steps": 200_000, "sample_every": 1000},
        "numerics": {"dt": 0.5},
        "model": {"Dr": 1e-4},
        "analysis": {"min_duration": 5.0, "min_jumps": 2, "rule_set": "ours"},
    }
    assert (
        figures.method_b_note(_sweep(**short))
        == "cannot return SL here: 200 samples hold at most 1 jump(s) of dwells of 5/D_r, 2 needed"
    )
    # the authors' hold lets a short first or last dwell stand: 200 samples can hold 2 jumps
    assert figures.method_b_note(_sweep(**{**short, "analysis": {**short["analysis"], "rule_set": "authors"}})) is None
    short["protocol"]["production_steps"] = 500_000  # the long CPU run: 5 dwells
    assert figures.method_b_note(_sweep(**short)) is None and figures.method_b_note(None) is None
    # a label the run cannot decide is drawn as such, and ringed whatever its errors
    pts["label_A"] = ["solid", "undecided", "SL"]
    pts["why_undecided"] = ["", "method A: |Ψ6|(t) spans 7.5 correlation times (80 samples): more", ""]
    a = figures.display_labels(pts, "label_A")
    assert a["undecided"].tolist() == [True, True, True]
    note = figures.undecided_note(pts)
    assert note.splitlines()[0].startswith("N = ") and "method A: |Ψ6|(t) spans 7.5" in note and "more" not in note


def test_the_legend_names_both_thresholds_and_both_are_drawn_ticks_readable_markers_off_the_frame(
    tmp_path, monkeypatch
):
    """The lower panel's legend says "SL (method A): above both": the SE threshold above every point is the
    colour bar's white line, inside the bar (not on its edge) and labelled; D̄_eff's is drawn by the dots;
    every tick label is ≥ 9 pt, the log colour bar has at least three, and no marker touches the frame
    (a one-Pe grid's included)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import PathCollection

    scaled = _sweep(analysis={"d_eff_threshold": 2e-3, "psi6_sem_threshold": 1e-2})
    for pts in (_points(ds=(0.1, 2.0), pes=(1.0, 3.0)), _points(ds=(0.1, 0.5, 2.0), pes=(2.0,))):
        drawn = []
        monkeypatch.setattr(figures, "save_figure", lambda fig, figdir, name, into=drawn: into.append(fig) or [])
        figures.draw_phase_diagram(pts, tmp_path / "figures", sweep=scaled)
        fig = drawn[0]
        fig.canvas.draw()
        panel = next(a for a in fig.axes if "fluctuations" in a.get_title())
        texts = [t.get_text() for t in panel.get_legend().get_texts()]
        assert panel.get_legend().get_title().get_text() == "SL (method A): above both"
        assert texts[0] == "s.e. = 0.01: no point above, colour bar" and texts[1].startswith("D̄_eff = 0.002")
        bar = next(a for a in fig.axes if a.get_ylabel() == r"standard error of $|\Psi_6|$")
        lo, hi = bar.get_ylim()
        lines = [ln.get_ydata()[0] for ln in bar.get_lines()]
        assert 1e-2 in lines and lo * 1.4 < 1e-2 < hi / 1.4  # inside the bar, clear of its edges
        labels = [t.get_text() for t in bar.get_yticklabels() if t.get_text()]
        assert "0.01 threshold" in labels and len(labels) >= 3
        # D̄_eff's side at every point: white dots above its threshold, black below
        dots = [c for c in panel.collections if isinstance(c, PathCollection)]
        colours = {tuple(c.get_facecolor()[0][:3]) for c in dots if len(c.get_offsets())}
        assert (1.0, 1.0, 1.0) in colours and (0.0, 0.0, 0.0) in colours
        for ax in fig.axes:
            for t in ax.get_xticklabels() + ax.get_yticklabels():
                if t.get_text():
                    assert t.get_fontsize() >= 9, (ax.get_title(), t.get_text(), t.get_fontsize())
        for ax in (a for a in fig.axes if a.get_title().startswith("N = ")):
            frame = ax.get_window_extent()
            for c in ax.collections:
                if not isinstance(c, PathCollection) or not len(c.get_offsets()):
                    continue
                r = np.sqrt(c.get_sizes().max()) / 2 * fig.dpi / 72  # marker radius [px]
                for x, y in ax.transData.transform(c.get_offsets()):
                    assert frame.x0 + r <= x <= frame.x1 - r and frame.y0 + r <= y <= frame.y1 - r, ax.get_title()
        plt.close(fig)
