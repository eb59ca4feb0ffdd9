"""Relabel committed RESULTS_DIRs in place: ``python -m analysis.relabel DIR … [--rule-set authors|ours]``.

Rewrites ``replicas.csv``, ``points.csv`` and ``batches.csv`` of each finished RESULTS_DIR from its kept
series under the current analysis rules (``warp_pf.tables``: the same relabel a rerun of the sweep does),
with the stored config's [analysis] settings but the rule set given and method B's state fraction left to
it (a config.json from before the rule sets stored the old default 0.1, which was our rule set's).  The
run's record is left as it is — ``config.json``, ``plan.json``, ``.lock`` (the command that ran it),
``versions.json``, the batch tables and the trajectories — which a rerun of the sweep would rewrite.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from warp_pf._version import add_version
from warp_pf.config import Sweep, reload
from warp_pf.labels import aggregate
from warp_pf.plan import stored_plan
from warp_pf.tables import collect, in_point_context, write_tables


def sweep_of(results: Path, rule_set: str) -> Sweep:
    """The stored sweep of ``results`` under ``rule_set``, the state fraction the rule set's, no figure."""
    stored = json.loads((Path(results) / "config.json").read_text())
    return reload(
        stored,
        [("analysis.rule_set", rule_set), ("analysis.min_state_fraction", None), ("analysis.figure", False)],
    )


def relabel(results: Path, rule_set: str) -> tuple[int, list[str]]:
    """Rewrite the three tables of ``results`` under ``rule_set``; (points written, problems)."""
    cfg = sweep_of(results, rule_set)
    batches = stored_plan(Path(results) / "plan.json", cfg)
    if batches is None:
        raise ValueError(f"{results}: no plan.json this sweep can read")
    problems: list[str] = []
    rows = in_point_context(collect(cfg, Path(results), batches, problems), cfg)
    points = aggregate(rows, cfg)
    write_tables(Path(results), rows, points)
    return len(points), problems


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.relabel", description=__doc__.split("\n\n")[0])
    add_version(p)
    p.add_argument("results", nargs="+", type=Path)
    p.add_argument("--rule-set", default="authors", choices=["authors", "ours"])
    a = p.parse_args(argv)
    status = 0
    for r in a.results:
        n, problems = relabel(r, a.rule_set)
        print(f"{r}: {n} point(s) relabelled under the {a.rule_set} rule set")
        for pr in problems:
            print(f"  problem: {pr}", file=sys.stderr)
            status = 3
    return status


if __name__ == "__main__":
    sys.exit(main())
