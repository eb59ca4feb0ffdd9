"""Movies of field snapshots (warp_pf.reports.movie): a tiny sweep rendered, and the frame's contents checked."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf.reports.movie import (
    Replica,
    cell_polygons,
    draw_frame,
    find_replica,
    h_colour_bar,
    h_field,
    main,
    nn_colour,
)


def test_movie_of_a_tiny_sweep_as_gif_and_mp4(tiny_results, tmp_path, capsys):
    from PIL import Image

    res = tiny_results("full")
    gif = tmp_path / "m.gif"
    assert main([str(res), "--point", "0.1,3.0", "--out", str(gif)]) == 0
    with Image.open(gif) as im:
        # one movie frame per field snapshot: steps 400, 500, 600, 700 of the sweep
        assert im.n_frames == 4
        w, h = im.size
    assert w % 2 == 0 and h % 2 == 0  # what libx264 (yuv420p) needs for the MP4 of the same figure
    assert "4/4" in capsys.readouterr().err  # the progress bar reached the last frame
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    mp4 = tmp_path / "m.mp4"
    assert main([str(res), "--point", "2.0,3.0", "--style", "field", "--out", str(mp4)]) == 0
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(mp4))
    assert frames == 4


def test_the_replica_read_is_the_sweeps(tiny_results):
    import h5py

    res = tiny_results("full")
    rep = find_replica(res, 2.0, 3.0)
    with h5py.File(res / "trajectories" / "batch_000.h5") as f:
        b = int(np.flatnonzero(np.isclose(f["parameters/d"][()], 2.0))[0])
        assert np.array_equal(rep.value, f["fields/value"][:, b])
        assert np.array_equal(rep.step, f["fields/step"][()])
        pos = f["particles/cells/position/value"][()]
        steps = f["particles/cells/position/step"][()]
    # the simulator's centres at the snapshot steps, wrapped into the box
    assert np.allclose(rep.centres, np.mod(pos[np.searchsorted(steps, rep.step), b], rep.box))
    assert rep.N == 9 and rep.box == (48, 41) and rep.status == "ok"


def test_no_snapshots_and_unknown_points_are_said_clearly(tiny_results, capsys):
    assert main([str(tiny_results("series")), "--point", "0.1,3.0"]) == 2
    err = capsys.readouterr().err
    assert "no field snapshots" in err and "fields_every = 0" in err and "run.keep = 'series'" in err
    assert main([str(tiny_results("full")), "--point", "0.5,1.0"]) == 2
    err = capsys.readouterr().err
    assert "no replica 0 at (d, Pe) = (0.5, 1)" in err and "(0.1, 3)" in err


def _disk(L=41, r=9.0):
    yy, xx = np.mgrid[0:L, 0:L]
    c = L // 2
    return np.where((xx - c) ** 2 + (yy - c) ** 2 < r**2, 2.0, 0.0)


def test_a_cell_across_the_box_edge_is_drawn_on_both_sides():
    box = (64, 55)
    phi = _disk()
    inside = cell_polygons(phi, np.array([10, 5]), box)  # subdomain [10, 51) × [5, 46): inside the box
    assert len(inside) == 1
    across = cell_polygons(phi, np.array([50, -10]), box)  # centre at (70, 10) ≡ (6, 10): cut by x = 64
    assert len(across) == 2
    xs = sorted(p[:, 0].mean() for p in across)
    assert xs[0] == pytest.approx(6.0, abs=0.5) and xs[1] == pytest.approx(70.0, abs=0.5)
    # h(r) = Σ φ² on the periodic box: wrapping loses and doubles nothing
    value = np.stack([phi, phi])
    h = h_field(value, np.array([[50, -10], [10, 5]]), box)
    assert h.sum() == pytest.approx(2 * (phi**2).sum()) and h.max() == 4.0


def test_a_frame_marks_every_defect_and_colours_cells_by_neighbours():
    """Disks at random centres (a disordered frame): one filled contour per cell copy, a ▼ per
    negative and a ▲ per positive defect, fills in the colour of each cell's N_nn."""
    import matplotlib.colors as mc
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from warp_pf.analysis.neighbors import BondOrder

    rng = np.random.default_rng(5)
    box, N, L = (96, 83), 36, 41
    centres = rng.uniform(0, box, size=(1, N, 2))
    offsets = (np.rint(centres) - L // 2).astype(int)
    value = np.repeat(_disk(L)[None, None], N, axis=1)
    rep = Replica(np.array([10_000]), value, offsets, np.rint(centres), box, {}, 0.1, 2.4, 0, N, "ok")
    n_nn = BondOrder(box, workers=1).compute(rep.centres).n_nn
    assert (n_nn < 6).any() and (n_nn > 6).any()  # random points: both kinds of defect
    fig, ax = plt.subplots()
    draw_frame(ax, rep, 0, n_nn)
    polys = [c for c in ax.collections if type(c) is PolyCollection]
    assert len(polys) == 1
    copies = [len(cell_polygons(value[0, n], offsets[0, n], box)) for n in range(N)]
    assert len(polys[0].get_paths()) == sum(copies)
    want = np.repeat([nn_colour(n) for n in n_nn[0]], copies)
    assert np.allclose(polys[0].get_facecolors()[:, :3], [mc.to_rgb(c) for c in want])
    marks = [c for c in ax.collections if type(c).__name__ == "PathCollection"]
    assert [len(m.get_offsets()) for m in marks] == [int((n_nn < 6).sum()), int((n_nn > 6).sum())]
    # the scale bar: one horizontal line one cell radius long (R = 12 δx without a model section)
    bars = [ln for ln in ax.get_lines() if np.ptp(ln.get_xdata()) == pytest.approx(12.0)]
    assert len(bars) == 1 and np.ptp(bars[0].get_ydata()) == 0
    assert any(t.get_text() == "R = 12 δx" for t in ax.texts)
    plt.close(fig)


def test_the_field_colour_bar_spans_h_from_0_to_two_overlapping_bulks():
    import matplotlib.pyplot as plt

    fig = plt.figure()
    cax = fig.add_axes((0.9, 0.1, 0.03, 0.8))
    h_colour_bar(fig, cax, phi0=2.0)
    assert cax.get_ylim() == pytest.approx((0.0, 8.0))  # 0 … 2 φ0²: the imshow's vmin, vmax
    assert [t.get_text() for t in cax.get_yticklabels()] == ["0", "φ0² = 4", "8"]
    plt.close(fig)


def test_the_readme_demo_keeps_the_snapshots_its_movie_command_renders(tmp_path, capsys):
    """ensembles/demo.toml as the README runs it, cut to the movie's point and 25× shorter in time
    (every protocol length scaled alike): the README's movie command renders one frame per snapshot."""
    from pathlib import Path

    from PIL import Image

    from warp_pf.config import load_toml, resolve
    from warp_pf.sweep import main as sweep

    demo = Path(__file__).parents[1] / "ensembles" / "demo.toml"
    pr = resolve(load_toml(demo)).raw["protocol"]  # its preset's steps filled in
    assert pr["fields_every"] > 0 and pr["production_steps"] // pr["fields_every"] >= 10
    # (the melt is the liquid start's: the demo starts from the lattice, so its melt_steps stay as they are)
    short = {k: v // 25 for k, v in pr.items() if k.endswith(("_steps", "_every")) and not k.startswith("melt")}
    sets = [f"protocol.{k}={v}" for k, v in short.items()]
    sets += ["grid.d=[2.0]", "grid.Pe=[3.0]", "grid.replicas=1", "run.device='cpu'"]
    out = tmp_path / "demo"
    assert sweep([str(demo), "--out", str(out), *sum((["--set", x] for x in sets), [])]) == 0
    gif = tmp_path / "demo.gif"
    assert main([str(out), "--point", "2.0,3.0", "--out", str(gif)]) == 0  # the README's command, as a GIF
    with Image.open(gif) as im:
        assert im.n_frames == pr["production_steps"] // pr["fields_every"]
