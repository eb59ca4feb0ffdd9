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
