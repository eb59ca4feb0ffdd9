"""The benchmark's bookkeeping: the rates it publishes are B·N·L²·steps over the timed wall time."""

from __future__ import annotations

import json

import pytest

from warp_pf import bench


@pytest.mark.parametrize("integrator", ["euler", "area_implicit"])
def test_rate_counts_every_cell_site_of_the_timed_steps(device, integrator):
    B, n, steps = 2, 3, 6
    r = bench.bench_one(B, n, device, "float32", steps, 64, relax=4, integrator=integrator, profile=True)
    assert r["N"] == n * n and r["L"] == 41 and r["integrator"] == integrator
    assert r["site_updates_per_s"] * r["seconds"] == pytest.approx(B * n * n * 41**2 * steps, rel=1e-12)
    assert r["steps_per_s"] * r["seconds"] == pytest.approx(steps, rel=1e-12)
    # euler moves φ twice per site, the two-pass integrator five times; the four passes over
    # h add less than one pass over φ (the box holds fewer sites than the N subdomains)
    per_step = r["implied_bytes_per_s"] / r["steps_per_s"]
    phi_pass = B * n * n * 41**2 * 4
    extra = per_step - (2 if integrator == "euler" else 5) * phi_pass
    assert 0 < extra < phi_pass
    assert r["status_ok"]
    if device.startswith("cuda"):
        # the profile sees the update kernel(s) and they take device time
        names = " ".join(r["kernel_ms_per_step"])
        assert ("update_cells" in names) == (integrator == "euler")
        assert all(ms > 0 for ms in r["kernel_ms_per_step"].values())
    else:
        assert r["kernel_ms_per_step"] == {}


def test_cli_writes_one_row_per_configuration(tmp_path, capsys):
    out = tmp_path / "rows.json"
    args = ["--device", "cpu", "--B", "1", "2", "--n", "3", "--steps", "3", "--relax", "2", "--h-sum", "float", "fixed"]
    rc = bench.main([*args, "--json", str(out)])
    assert rc == 0
    rows = json.loads(out.read_text())
    assert [(r["B"], r["h_sum"]) for r in rows] == [(1, "float"), (2, "float"), (1, "fixed"), (2, "fixed")]
    assert all(0 < r["bandwidth_fraction"] < 1 for r in rows)
    assert "site-upd/s" in capsys.readouterr().out


def test_concurrent_batches_are_timed_together_and_counted_whole(device):
    B, n, steps, k = 2, 3, 6, 3
    r = bench.bench_one(B, n, device, "float32", steps, 64, relax=4, concurrent=k)
    assert r["concurrent"] == k and r["status_ok"]
    assert r["site_updates_per_s"] * r["seconds"] == pytest.approx(k * B * n * n * 41**2 * steps, rel=1e-12)
    assert r["steps_per_s"] * r["seconds"] == pytest.approx(steps, rel=1e-12)
