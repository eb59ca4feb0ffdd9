"""Movies of a replica's field snapshots, like the SM's Movies 1–4.

``python -m warp_pf.reports.movie RESULTS_DIR --point d,Pe [--replica r] [--N N] [--out FILE] [--style contour|field]``

Each frame draws the monolayer on the periodic box at one field snapshot (``fields/`` of the
trajectory, every ``protocol.fields_every`` steps of production):

* ``--style contour`` (default): every cell as its φ = 1 contour (the SM's Fig. 1 and movies),
  filled by its number of Delaunay neighbours N_nn (5, 6, 7, … in a colour-blind-safe
  palette), wrapped across the periodic edges;
* ``--style field``: the field h(r) = Σ_i φ_i²(r) on the box (where cells overlap it exceeds
  φ0² = 4), the cell centres dotted in the same N_nn colours.

Defects (N_nn ≠ 6) are marked at their centres: ▼ for negative (N_nn < 6), ▲ for positive
(N_nn > 6).  The SM colours its movies by cell index instead; neighbour numbers show the
defects the analysis is about.  The movie starts at the first snapshot of production, after the
equilibration (the SM's starts when motility is switched on).

Output: MP4 through the ffmpeg of ``imageio-ffmpeg`` (the optional extra ``movie``:
``pip install warp_pf[movie]``), or an animated GIF through Pillow (always available with
matplotlib); the suffix of ``--out`` chooses, and without ``--out`` it is MP4 when ffmpeg is
found, else GIF.  A progress bar counts the frames.
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from .._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.reports.movie")

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from .._version import add_version  # noqa: E402
from ..analysis.neighbors import BondOrder  # noqa: E402
from ..analysis.structure import field_centres  # noqa: E402
from ..config import motile_drt  # noqa: E402
from ..results import ResultsDir, Trajectory  # noqa: E402
from .structure import NO_FIELDS  # noqa: E402

#: fill of a cell by its number of neighbours (Okabe–Ito; 6-fold cells stay pale so defects stand out)
NN_COLOURS = {4: "#004488", 5: "#56B4E9", 6: "#F0F0F0", 7: "#E69F00", 8: "#D55E00"}


def nn_colour(n: int) -> str:
    """Fill colour of a cell with ``n`` Delaunay neighbours (≤ 4 and ≥ 8 share the end colours)."""
    return NN_COLOURS[int(min(max(n, 4), 8))]


@dataclass
class Replica:
    """The field snapshots of one replica, read from its batch trajectory.

    step : (F,) steps of the snapshots; value : (F, N, L, L) fields φ_i; offsets : (F, N, 2)
    integer (x, y) of each subdomain's site (0, 0); centres : (F, N, 2) cell centres wrapped
    into the box [δx]; box : (Lx, Ly); config : the sweep's config; d, Pe, replica, N, status.
    """

    step: np.ndarray
    value: np.ndarray
    offsets: np.ndarray
    centres: np.ndarray
    box: tuple[int, int]
    config: dict
    d: float
    Pe: float
    replica: int
    N: int
    status: str


def find_replica(results: str | Path, d: float, Pe: float, replica: int = 0, N: int | None = None) -> Replica:
    """Read one replica's field snapshots; only its slice of the batch's fields is loaded.

    Raises ``FileNotFoundError`` when the RESULTS_DIR has no trajectories or no field
    snapshots (fields_every = 0, or run.keep = 'series'), and ``LookupError`` when no
    snapshot-carrying replica matches (d, Pe, replica[, N]), naming those that exist.
    """
    results = Path(results)
    files = ResultsDir(results).trajectory_files()
    if not files:
        raise FileNotFoundError(f"no trajectories in {results}/trajectories (run the sweep first)")
    hits, have, any_fields = [], set(), False
    for f in files:
        traj = Trajectory(f)
        if traj.snapshot_source() != "fields":
            continue
        any_fields = True
        par = traj.parameters(("d", "Pe", "replica", "status"))
        n_cells = traj.snapshot_cells()
        for b in range(len(par["d"])):
            have.add((n_cells, float(par["d"][b]), float(par["Pe"][b]), int(par["replica"][b])))
            if (
                np.isclose(par["d"][b], d)
                and np.isclose(par["Pe"][b], Pe)
                and int(par["replica"][b]) == replica
                and (N is None or n_cells == N)
            ):
                hits.append((f, b, n_cells))
    if not any_fields:
        raise FileNotFoundError(NO_FIELDS.format(results=results))
    if not hits:
        listed = ", ".join(f"N={n} ({dd:g}, {pp:g}) r{r}" for n, dd, pp, r in sorted(have)[:20])
        raise LookupError(
            f"no replica {replica} at (d, Pe) = ({d:g}, {Pe:g}) with field snapshots; there are: {listed}"
        )
    if len({n for _, _, n in hits}) > 1:
        raise LookupError(f"(d, Pe) = ({d:g}, {Pe:g}) exists for N = {sorted({n for _, _, n in hits})}: pass --N")
    f, b, n_cells = hits[0]
    snap = Trajectory(f).replica_fields(b)
    step, value, offsets, box = snap["step"], snap["value"], snap["offsets"], snap["box"]
    cfg, status, centres = snap["config"], snap["status"], snap["centres"]
    if centres is None:
        centres = field_centres(value, offsets, box)
    return Replica(step, value, offsets, centres, box, cfg, float(d), float(Pe), int(replica), n_cells, status)


def cell_polygons(phi: np.ndarray, offset: np.ndarray, box: tuple[int, int], level: float = 1.0) -> list[np.ndarray]:
    """The φ = ``level`` contour of one cell on the periodic box: (K, 2) polygons in box coordinates.

    The contour is taken in the cell's subdomain (where it is never cut), moved by the
    subdomain's offset wrapped into the box, and repeated at ±Lx, ±Ly wherever a copy
    reaches into the box, so a cell across an edge is drawn on both sides.
    """
    import contourpy

    lines = contourpy.contour_generator(z=np.asarray(phi, dtype=np.float64)).lines(level)
    if not lines:
        return []
    Lx, Ly = box
    o = np.mod(np.asarray(offset, dtype=np.float64), [Lx, Ly])
    out = []
    for line in lines:
        p = line + o
        lo, hi = p.min(axis=0), p.max(axis=0)
        for sx in (-Lx, 0, Lx):
            for sy in (-Ly, 0, Ly):
                if hi[0] + sx > 0 and lo[0] + sx < Lx and hi[1] + sy > 0 and lo[1] + sy < Ly:
                    out.append(p + [sx, sy])
    return out


def h_field(value: np.ndarray, offsets: np.ndarray, box: tuple[int, int]) -> np.ndarray:
    """h(r) = Σ_i φ_i²(r) on the periodic box, (Ly, Lx), from one frame's (N, L, L) subdomain fields."""
    Lx, Ly = box
    N, L, _ = value.shape
    h = np.zeros((Ly, Lx))
    ar = np.arange(L)
    for n in range(N):
        ys = (offsets[n, 1] + ar) % Ly
        xs = (offsets[n, 0] + ar) % Lx
        np.add.at(h, (ys[:, None], xs[None, :]), np.asarray(value[n], dtype=np.float64) ** 2)
    return h


def neighbour_numbers(rep: Replica) -> np.ndarray:
    """(F, N) Delaunay coordination numbers of every snapshot."""

    return BondOrder(rep.box, workers=1).compute(rep.centres).n_nn


def draw_frame(ax, rep: Replica, k: int, n_nn: np.ndarray, style: str = "contour") -> None:
    """Draw snapshot ``k`` of ``rep`` on ``ax`` (cleared first)."""
    ax.clear()
    Lx, Ly = rep.box
    phi0 = rep.config.get("model", {}).get("phi0", 2.0)
    if style == "field":
        ax.imshow(
            h_field(rep.value[k], rep.offsets[k], rep.box),
            origin="lower",
            extent=(0, Lx, 0, Ly),
            # 0 between cells, φ0² inside one, up to 2 φ0² where two overlap fully
            cmap="cividis",
            vmin=0.0,
            vmax=2.0 * phi0**2,
            interpolation="nearest",
        )
        ax.scatter(*rep.centres[k].T, s=30, c=[nn_colour(n) for n in n_nn[k]], edgecolor="black", linewidth=0.5)
    else:
        polys, colours = [], []
        for n in range(rep.N):
            ps = cell_polygons(rep.value[k, n], rep.offsets[k, n], rep.box)
            polys += ps
            colours += [nn_colour(n_nn[k, n])] * len(ps)
        # translucent fills, opaque outlines: where cells overlap (small d) the fills add up and
        # every φ = 1 line stays visible, as in the SM's contour snapshots
        fills = [matplotlib.colors.to_rgba(c, 0.55) for c in colours]
        ax.add_collection(PolyCollection(polys, facecolors=fills, edgecolors="black", linewidths=0.6))
    neg, pos = n_nn[k] < 6, n_nn[k] > 6
    ax.scatter(*rep.centres[k][neg].T, marker="v", s=28, color="black", zorder=4)
    ax.scatter(*rep.centres[k][pos].T, marker="^", s=28, color="white", edgecolor="black", linewidth=0.8, zorder=4)
    ax.set_xlim(0, Lx)
    ax.set_ylim(0, Ly)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    m = rep.config.get("model", {})
    scale_bar(ax, float(m.get("R", 12.0)), rep.box)
    # the one time axis of the figures and tables (config.TIME_AXIS): since motility on, as the SM's movies count
    drt = motile_drt(int(rep.step[k]), rep.config)
    defects = float(np.abs(n_nn[k] - 6).mean())
    ax.set_title(
        f"N = {rep.N}, d = {rep.d:g}, Pe = {rep.Pe:g}, replica {rep.replica}:  "
        f"$D_r t$ = {drt:.3g} since motility on,  ⟨|ΔN_nn|⟩ = {defects:.2f}",
        fontsize=9,
    )


def scale_bar(ax, R: float, box: tuple[int, int]) -> None:
    """A bar one cell radius R long (lattice units δx) in the lower left corner, outlined so it
    reads on the pale fills and on the dark field alike."""
    import matplotlib.patheffects as pe

    Lx, Ly = box
    x0, y0 = 0.03 * Lx, 0.05 * Ly
    halo = [pe.withStroke(linewidth=4.5, foreground="white")]
    ax.plot([x0, x0 + R], [y0, y0], color="black", lw=2.5, solid_capstyle="butt", zorder=5, path_effects=halo)
    ax.text(x0 + R / 2, y0 + 0.015 * Ly, f"R = {R:g} δx", ha="center", va="bottom", fontsize=8, zorder=5,
            path_effects=[pe.withStroke(linewidth=2.5, foreground="white")])  # fmt: skip


def h_colour_bar(fig, cax, phi0: float) -> None:
    """The colour bar of the ``field`` style's h(r), ticked at 0, φ0² (one cell's bulk) and 2φ0²."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    sm = ScalarMappable(norm=Normalize(0.0, 2.0 * phi0**2), cmap="cividis")
    cb = fig.colorbar(sm, cax=cax)
    cb.set_ticks([0.0, phi0**2, 2.0 * phi0**2], labels=["0", f"φ0² = {phi0**2:g}", f"{2 * phi0**2:g}"])
    cb.set_label("h(r) = Σᵢ φᵢ²(r)", fontsize=8)
    cb.ax.tick_params(labelsize=7)


def _legend(fig) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor=nn_colour(n), edgecolor="black", label=lab)
        for n, lab in ((4, "≤ 4"), (5, "5"), (6, "6"), (7, "7"), (8, "≥ 8"))
    ]
    handles += [
        Line2D([], [], marker="v", color="black", ls="none", label="ΔN_nn < 0"),
        Line2D([], [], marker="^", color="white", markeredgecolor="black", ls="none", label="ΔN_nn > 0"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=7, fontsize=7, title="neighbours N_nn", title_fontsize=7)


def ffmpeg_path() -> str | None:
    """The ffmpeg executable of imageio-ffmpeg (the optional extra), or None."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None


def render(
    rep: Replica,
    out: str | Path,
    style: str = "contour",
    fps: int = 10,
    dpi: int = 100,
    frames: slice | None = None,
    progress: bool = True,
) -> Path:
    """Write the movie of ``rep`` to ``out`` (.mp4 through ffmpeg, .gif through Pillow).

    frames : which snapshots (default all); progress : a tqdm bar over the frames (stderr).
    """
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from tqdm import tqdm

    out = Path(out)
    if out.suffix == ".mp4":
        exe = ffmpeg_path()
        if exe is None:
            raise RuntimeError("an .mp4 needs ffmpeg: pip install imageio-ffmpeg (warp_pf[movie]), or write a .gif")
        plt.rcParams["animation.ffmpeg_path"] = exe
        # yuv420p: the pixel format every player decodes
        writer = FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    elif out.suffix == ".gif":
        writer = PillowWriter(fps=fps)
    else:
        raise ValueError(f"{out.name}: the movie must be .mp4 or .gif")
    n_nn = neighbour_numbers(rep)
    idx = np.arange(len(rep.step))[frames if frames is not None else slice(None)]
    Lx, Ly = rep.box
    width = 7.0
    # an even pixel size: libx264 with yuv420p needs both dimensions even
    fig = plt.figure(figsize=(width, width * Ly / Lx * 0.96 / 0.82 + 0.2), dpi=dpi)
    w, h = fig.get_size_inches() * dpi
    fig.set_size_inches(2 * round(w / 2) / dpi, 2 * round(h / 2) / dpi)
    if style == "field":  # room on the right for h's colour bar
        ax = fig.add_axes((0.02, 0.1, 0.84, 0.82))
        h_colour_bar(fig, fig.add_axes((0.88, 0.14, 0.025, 0.74)), float(rep.config.get("model", {}).get("phi0", 2.0)))
    else:
        ax = fig.add_axes((0.02, 0.1, 0.96, 0.82))
    _legend(fig)
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(out), dpi):
        for k in tqdm(idx, desc=out.name, unit="frame", disable=not progress, file=sys.stderr):
            draw_frame(ax, rep, int(k), n_nn, style)
            writer.grab_frame()
    plt.close(fig)
    return out


def main(argv=None) -> int:
    """Render a replica's field snapshots as a movie (SM Movies 1–4)."""
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.reports.movie",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_version(p)
    p.add_argument("results", help="a sweep's output directory, run with protocol.fields_every > 0")
    p.add_argument("--point", required=True, metavar="d,Pe", help="the (d, Pe) point, e.g. 0.1,1.0 (Movie 1)")
    p.add_argument("--replica", type=int, default=0, help="replica index (default 0)")
    p.add_argument("--N", type=int, default=None, help="number of cells, when the sweep has several")
    p.add_argument("--out", default=None, help="output .mp4 or .gif (default RESULTS_DIR/movies/movie_d…_Pe…_r….mp4)")
    p.add_argument(
        "--style",
        choices=["contour", "field"],
        default="contour",
        help="contour: each cell's φ = 1 outline filled by its neighbour count (default); field: h(r) = Σφ² "
        "with a colour bar, cell centres dotted",
    )
    p.add_argument("--fps", type=int, default=10, help="frames (field snapshots) per second of movie (default 10)")
    p.add_argument("--dpi", type=int, default=100, help="pixels per inch of the 7-inch-wide frame (default 100)")
    a = p.parse_args(argv)
    try:
        d, pe = (float(v) for v in a.point.split(","))
    except ValueError:
        print(f"error: --point {a.point!r}: expected d,Pe (two numbers)", file=sys.stderr)
        return 2
    try:
        rep = find_replica(a.results, d, pe, a.replica, a.N)
    except (FileNotFoundError, LookupError) as e:
        print(f"error: {e.args[0] if e.args else e}", file=sys.stderr)
        return 2
    if rep.status != "ok":
        print(f"warning: replica {rep.replica} ended with status {rep.status!r}", file=sys.stderr)
    if a.out is None:
        suffix = ".mp4" if ffmpeg_path() else ".gif"
        a.out = Path(a.results) / "movies" / f"movie_N{rep.N}_d{d:g}_Pe{pe:g}_r{rep.replica}{suffix}"
    try:
        out = render(rep, a.out, a.style, a.fps, a.dpi)
    except (RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
