"""Numbers that cannot go stale: every block of the docs and of the ensembles' comments that the code can
regenerate is what the code prints now (docs/configuration.md and the column guide: tests/test_describe.py;
the kernels' machine-code table of docs/performance.md: tests/test_kernel_budget.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from warp_pf import describe as D

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("rel", D.GENERATED_ENSEMBLES)
def test_the_ensembles_dry_run_numbers_are_what_the_dry_run_gives(rel):
    page = (ROOT / rel).read_text()
    assert D.BEGIN in page and D.END in page, f"{rel} has no generated block"
    assert D.with_generated(page, D.ensemble_block(ROOT / rel)) == page, f"{rel} is stale: python -m warp_pf.describe"


def test_an_ensemble_that_quotes_a_gpu_time_carries_the_generated_block():
    """A GPU time written by hand in an ensemble's comments ("≈ 4.8 h of one GPU", while its dry run said
    5.5 h) is the stale number issue 37 found: such comments carry the generated block instead."""
    import re

    for path in sorted((ROOT / "ensembles").glob("*.toml")):
        comments = "\n".join(ln for ln in path.read_text().splitlines() if ln.lstrip().startswith("#"))
        hand = re.search(r"≈ [\d.]+ (?:h|min) of one (?:GPU|H100)", comments)
        if hand:
            assert f"ensembles/{path.name}" in D.GENERATED_ENSEMBLES, (path.name, hand.group(0))


def test_the_readme_s_own_grid_plans_what_the_readme_quotes(tmp_path, capsys):
    """README "Your own grid": its mine.toml, dry-run, prints every line the README quotes of its plan (the
    parts between the README's "…"), so the section cannot go stale when a preset or the plan changes.  The
    time line is this machine's and is left out."""
    import re

    from warp_pf.sweep import main as sweep_main

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Your own grid") :]
    toml = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    quoted = re.search(r"```\n(protocol: .*?)```", section, re.S).group(1).splitlines()
    mine = tmp_path / "mine.toml"
    mine.write_text(toml.replace('output = "results/mine"', f'output = "{tmp_path / "mine"}"'))
    capsys.readouterr()
    assert sweep_main([str(mine), "--dry-run"]) == 0
    said = capsys.readouterr()
    printed = said.out + said.err
    for line in quoted:
        if line.startswith("time:"):
            continue
        for part in filter(None, (p.strip(" ;,") for p in line.split("…"))):
            assert part in printed, part
