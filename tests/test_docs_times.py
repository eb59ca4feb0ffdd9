"""Every time in 1/D_r that the docs quote for a committed run (docs/data/*) is one its config makes.

A time is typed into prose once and goes stale when the run is redone or was misread; the config the run
stored (config.json) is the truth.  tests/test_reproduction.py checks the ensembles' own comments the same
way (the same intervals, the same 1 % rounding); this checks docs/*.md against the committed runs.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from analysis.reproduction import PIECES
from warp_pf.config import Sweep, reload

ROOT = Path(__file__).resolve().parents[1]
DOCS, DATA = ROOT / "docs", ROOT / "docs" / "data"
TIME = re.compile(r"D_r t = ([0-9][0-9.]*[0-9]|[0-9])")
WINDOW = re.compile(r"D_r t ∈ \[([0-9.]+), ([0-9.]+)\]")


def committed_runs() -> dict[str, Sweep]:
    """{name: its config} of every run under docs/data: a RESULTS_DIR with config.json, or the shards of one
    (their configs agree but for the shard; the first stands for all)."""
    runs = {}
    for d in sorted(p for p in DATA.iterdir() if p.is_dir()):
        cfgs = sorted(d.glob("config.json")) or sorted(d.glob("shard_*/config.json"))
        if cfgs:
            runs[d.name] = reload(json.loads(cfgs[0].read_text()))
    return runs


def intervals(sw: Sweep) -> list[float]:
    """The times a run's config makes (steps · Δt · D_r): production, equilibration, relaxation, MSD prefix,
    and the spacings of snapshots, MSD positions, samples and checkpoints — as in the ensembles' test."""
    pr = sw.protocol
    steps = (pr.production_steps, pr.equilibrate_steps, pr.relax_steps, pr.msd_prefix, pr.fields_every)
    steps += (pr.msd_every, pr.sample_every, pr.checkpoint_every)
    return [sw.drt(s) for s in steps if s]


def _names(runs) -> list[tuple[re.Pattern, str]]:
    """How the docs name a run: its directory (``docs/data/NAME``, ``NAME``), its ensemble (``NAME.toml``),
    or, for a piece of the reproduction report, the title the report gives it ("CPU short run")."""
    out = [(re.compile(rf"(?<![\w]){re.escape(n)}(?![\w])"), n) for n in runs]
    for spec in PIECES.values():
        run = spec.data.split("/")[0]
        if run in runs:
            words = spec.title.rsplit(" (", 1)[0].split()
            out.append((re.compile(r"\s+".join(map(re.escape, words))), run))  # wrapped at any space
    return out


def _units(text: str):
    """(first line number, text) of the units a time is read in: paragraphs, split further at list
    items, table rows and headings (a heading is a unit of its own)."""
    unit, start = [], 0
    for i, line in enumerate(text.splitlines() + [""], 1):
        s = line.lstrip()
        new = not s or s.startswith(("- ", "* ", "|", "#"))
        if new and unit:
            yield start, "\n".join(unit)
            unit = []
        if s:
            if not unit:
                start = i
            unit.append(line)


def quoted_times(runs, docs: Path = DOCS) -> list[tuple[str, int, str, str, tuple[float, ...]]]:
    """Every "D_r t = X" and "D_r t ∈ [a, b]" of docs/*.md that names a committed run: (file, line, run,
    kind, numbers).  A time belongs to the last run named before it in its unit, or else to the run its
    section's heading names (until the next heading of that level or higher)."""
    names = _names(runs)
    found = []
    for md in sorted(docs.glob("*.md")):
        section: list[tuple[int, str | None]] = []  # (level, run) of the headings above
        for line, unit in _units(md.read_text()):
            if unit.startswith("#"):
                level = len(unit) - len(unit.lstrip("#"))
                section = [(lv, r) for lv, r in section if lv < level]
            mentions = sorted((m.start(), run) for pat, run in names for m in pat.finditer(unit))
            inherited = next((r for _, r in reversed(section) if r), None)
            for kind, pat in (("time", TIME), ("window", WINDOW)):
                for m in pat.finditer(unit):
                    before = [run for pos, run in mentions if pos < m.start()]
                    run = before[-1] if before else inherited
                    if run:
                        at = line + unit[: m.start()].count("\n")
                        found.append((md.name, at, run, kind, tuple(float(x) for x in m.groups())))
            if unit.startswith("#"):
                section.append((level, mentions[-1][1] if mentions else None))
    return found


def test_every_time_the_docs_quote_for_a_committed_run_is_its_configs():
    """Each "D_r t = X" that names a run of docs/data is one of the intervals its config makes, and each
    "D_r t ∈ [a, b]" its D̄_eff fit window, to 1 % (the docs round to 3 digits).  The reader: a time belongs
    to the run named last before it in its paragraph (or list item, table row), else to the run its
    section heading names — so the paper's D_r t = 1000 and the ensembles' times stand outside."""
    runs = committed_runs()
    assert {"cpu_short_n36", "cpu_long_n36_sl", "cpu_n36_positions", "cpu_n900_first_look"} <= set(runs)
    found = quoted_times(runs)
    wrong = []
    for md, line, run, kind, x in found:
        sw = runs[run]
        if kind == "time":
            ok = any(x[0] == pytest.approx(v, rel=0.01) for v in intervals(sw))
            want = ", ".join(f"{v:.3g}" for v in intervals(sw))
        else:
            ok = x == pytest.approx(sw.deff_window_drt, rel=0.01)
            want = "[{:.3g}, {:.3g}]".format(*sw.deff_window_drt)
        if not ok:
            wrong.append(f"docs/{md}:{line}: {run} at D_r t {x} (its config: {want})")
    # the reader finds the times it must: both CPU series in the reproduction report (a list item, a
    # heading, the window under it), the N = 36 positions rerun and the N = 900 run in docs/hexatic.md
    where = {(md, run) for md, _, run, _, _ in found}
    assert {("reproduction.md", "cpu_short_n36"), ("reproduction.md", "cpu_long_n36_sl")} <= where
    assert {("hexatic.md", "cpu_n36_positions"), ("hexatic.md", "cpu_n900_first_look")} <= where
    assert sum(k == "window" for *_, k, _ in found) >= 2 and len(found) >= 10
    assert not wrong, "\n".join(wrong)


def test_the_reader_attributes_a_time_to_the_run_named_before_it(tmp_path):
    """On a made-up page: a time after a run's name belongs to it, a time in a section whose heading names a
    run belongs to that run, a later heading of the same level ends it, and a time naming no run is left out."""
    runs = committed_runs()
    page = (
        "# Runs\n\nThe paper's D_r t = 1000 names no run.\n\n"
        "## The `cpu_long_n36_sl` run\n\nIts production, D_r t = 25.\n\n- `docs/data/cpu_short_n36`: D_r t = 10\n\n"
        "## Other\n\nD_r t = 7 here names none.\n"
    )
    (tmp_path / "page.md").write_text(page)
    got = [(line, run, x) for _, line, run, _, x in quoted_times(runs, tmp_path)]
    assert got == [(7, "cpu_long_n36_sl", (25.0,)), (9, "cpu_short_n36", (10.0,))]
