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
    # the profile sees the update kernel(s) and they take time
    prof = r["kernel_ms_per_step"]
    names = " ".join(prof)
    assert ("update_cells" in names) == (integrator == "euler")
    if device.startswith("cuda"):
        assert all(ms > 0 for ms in prof.values())
    else:  # the CPU kernels: a cell kernel and the h gather, and what issuing them from Python costs
        assert ("area_step_cells" in names) == (integrator == "area_implicit") and "gather_h" in names
        assert all(ms > 0 for name, ms in prof.items() if name != "python overhead")
        assert "python overhead" in prof


def test_cli_writes_one_row_per_configuration(tmp_path, capsys):
    out = tmp_path / "rows.json"
    args = ["--device", "cpu", "--B", "1", "2", "--n", "3", "--steps", "3", "--relax", "2", "--h-sum", "float", "fixed"]
    rc = bench.main([*args, "--json", str(out)])
    assert rc == 0
    rows = json.loads(out.read_text())
    assert [(r["B"], r["h_sum"]) for r in rows] == [(1, "float"), (2, "float"), (1, "fixed"), (2, "fixed")]
    assert all(0 < r["bandwidth_fraction"] < 1 for r in rows)
    # per core and per copied byte: the CPU rows' machine-independent rate
    assert all(r["threads"] == 1 and r["updates_per_copied_byte"] == r["site_updates_per_s"] / r["copy_bytes_per_s"]
               for r in rows)  # fmt: skip
    out = capsys.readouterr().out
    assert "site-upd/s" in out and "upd/B/core" in out


def test_cli_times_a_batch_on_several_threads(tmp_path):
    out = tmp_path / "rows.json"
    assert bench.main(["--device", "cpu", "--B", "1", "--n", "3", "--steps", "3", "--relax", "2", "--threads", "1", "2",
                       "--json", str(out)]) == 0  # fmt: skip
    rows = json.loads(out.read_text())
    assert [r["threads"] for r in rows] == [1, 2] and all(r["status_ok"] for r in rows)
    for r in rows:
        assert r["site_updates_per_s_per_core"] == pytest.approx(r["site_updates_per_s"] / r["threads"], rel=1e-12)


def test_rounds_time_the_thread_counts_in_turns_and_give_the_median_speed_up(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert bench.main(["--device", "cpu", "--B", "1", "--n", "3", "--steps", "3", "--relax", "2", "--threads", "1", "2",
                       "--rounds", "3", "--json", str(out)]) == 0  # fmt: skip
    rows = json.loads(out.read_text())
    assert [r["threads"] for r in rows] == [1, 2] and all(r["rounds"] == 3 and r["status_ok"] for r in rows)
    assert rows[0]["speedup"] == 1.0 and rows[0]["speedup_quartiles"] == [1.0, 1.0]  # its own time over itself
    lo, hi = rows[1]["speedup_quartiles"]
    assert 0 < lo <= rows[1]["speedup"] <= hi
    # two one-thread copies side by side: what the machine gives two threads; the threads' share of it
    assert "capacity" not in rows[0] and 0 < rows[1]["capacity"] <= 2.5 and rows[1]["efficiency"] > 0
    for r in rows:  # the median round's time, for the steps of one round
        assert r["site_updates_per_s"] * r["seconds"] == pytest.approx(9 * 41**2 * 3, rel=1e-12)
    assert "speed-up" in capsys.readouterr().out
    for extra in (["--profile"], ["--concurrent", "2"], ["--rounds", "0"]):  # what --rounds does not time
        assert bench.main(["--device", "cpu", "--n", "3", "--rounds", "2", *extra]) == 2
        assert "--rounds" in capsys.readouterr().err
    assert bench.main(["--device", "cpu", "--n", "3", "--threads", "1", "0"]) == 2  # before any compute
    assert "--threads 0: allowed ≥ 1" in capsys.readouterr().err


def test_concurrent_batches_are_timed_together_and_counted_whole(device):
    B, n, steps, k = 2, 3, 6, 3
    r = bench.bench_one(B, n, device, "float32", steps, 64, relax=4, concurrent=k)
    assert r["concurrent"] == k and r["status_ok"]
    assert r["site_updates_per_s"] * r["seconds"] == pytest.approx(k * B * n * n * 41**2 * steps, rel=1e-12)
    assert r["steps_per_s"] * r["seconds"] == pytest.approx(steps, rel=1e-12)
