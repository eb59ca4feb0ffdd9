"""The two GPU ensembles of issue 29 plan as their headers say (docs/hexatic.md §7): every shard fits a
10-minute GPU call (≤ 420 s at the H100's measured rates, docs/usage.md's margin for start-up and writing),
with the sizes and memory quoted there."""

from __future__ import annotations

from pathlib import Path

import pytest

from warp_pf import config as C
from warp_pf.cost_model import rate_model, shard_table, shards_for
from warp_pf.plan import plan
from warp_pf.resources import batch_cost

ENSEMBLES = Path(__file__).resolve().parents[1] / "ensembles"


@pytest.mark.parametrize(
    "name,shards,sizes,points",
    [("fss_d01.toml", 32, [36, 100, 256, 400, 900], 92), ("hexatic_large.toml", 4, [10_000], 4)],
)
def test_hexatic_ensembles_cut_into_shards_that_fit_a_ten_minute_call(name, shards, sizes, points):
    # planned here as the GPU packs it: no CPU worker processes (what --dry-run --for-device H100 does)
    cfg = C.resolve(C.load_toml(ENSEMBLES / name), [("run.device", "cpu"), ("run.processes", 1)])
    assert [n * n for n in cfg.sizes] == sizes
    assert sum(len(cfg.points(n)) for n in cfg.sizes) == points
    assert cfg.run.keep == "full"  # positions for g6, C_G and the defect clusters
    batches = plan(cfg, "cpu")
    model = rate_model(cfg, batches, "cpu", calibrate=False, for_device="H100")
    assert shards_for(cfg, "cpu", 420.0, model) == shards
    lines, worst = shard_table(cfg, "cpu", shards, model)
    assert worst <= 420.0 and len(lines) == shards
    if name == "hexatic_large.toml":
        one = batch_cost(cfg, 100, cfg.box(100), 41, 1, "cpu")
        assert cfg.box(100) == (1600, 1385) and one.device == 243_872_000  # 232.6 MiB a replica
        assert one.trajectory < 40 * 2**20  # ≈ 32 MiB of positions, angles and areas per point
