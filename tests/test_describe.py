"""The reference pages are what the code says: every config key and every table column explained."""

from __future__ import annotations

import csv
from pathlib import Path

from warp_pf import describe as D
from warp_pf.config import SCHEMA
from warp_pf.sweep import main

ROOT = Path(__file__).resolve().parents[1]


def _header(path: Path) -> list[str]:
    with open(path) as f:
        return next(csv.reader(f))


def test_every_schema_key_is_described_and_nothing_else():
    keys = {f"{sec}.{k}" for sec, ks in SCHEMA.items() for k in ks}
    assert keys == set(D.CONFIG_DOCS)
    assert all(v.strip() for v in D.CONFIG_DOCS.values())


def test_every_column_the_sweep_writes_is_described(tiny_results):
    res = tiny_results("full")
    for table, cols in D.COLUMN_DOCS.items():
        written = _header(res / table)
        # "shard" is a merge's column only
        assert set(written) == set(cols) - {"shard"}, (table, set(written) ^ (set(cols) - {"shard"}))


def test_the_docs_pages_carry_what_the_code_prints(capsys):
    for rel, make in D.GENERATED.items():
        page = (ROOT / rel).read_text()
        assert D.with_generated(page, make()) == page, f"{rel} is stale: run python -m warp_pf.describe"
    assert main(["--describe-config"]) == 0
    assert capsys.readouterr().out == D.config_markdown()
    assert main(["--describe-columns"]) == 0
    assert "| `batch_wall_time` | s |" in capsys.readouterr().out
