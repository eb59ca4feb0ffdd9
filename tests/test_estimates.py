"""What a run says about itself before and as it starts: its protocol preset and what it can decide, its
time in the units it names (wall time with its processes, CPU-core time apart), the load its own processes
add, the first progress line that corrects the estimate, and the bound past which it asks for --yes."""

from __future__ import annotations

import io
import re

import pytest

from warp_pf import config as C
from warp_pf import cost_model as CM
from warp_pf.config.presets import PRESETS, psi6_sem_threshold, thresholds_lines
from warp_pf.identity import BatchSpec
from warp_pf.params import ConfigError
from warp_pf.progress import Progress

GRID = {"system": {"n": 4}, "grid": {"d": [0.1, 2.0], "Pe": [1.0, 2.5], "replicas": 2}}


def _explore(**protocol) -> C.Sweep:
    raw = {**GRID, "protocol": {"preset": "explore", **protocol}}
    return C.resolve(raw)


def test_explore_fills_in_a_short_protocol_and_the_thresholds_it_needs():
    s = _explore()
    pr = s.protocol
    assert (pr.relax_steps, pr.equilibrate_steps, pr.production_steps, pr.sample_every) == (5000, 5000, 30000, 250)
    assert s.production_drt == pytest.approx(1.5)
    # SE = std/√samples: 2 × 120 pooled samples against the paper's 3 × 2e4 → × √250 = 7.9e-3, rounded up to 8.0e-3
    assert s.analysis.psi6_sem_threshold == pytest.approx(8.0e-3)
    assert psi6_sem_threshold(3, 20_000) == pytest.approx(5e-4)
    assert s.analysis.d_eff_threshold == 2e-3
    # what it can and cannot decide, said in the plan: its thresholds and where they come from, and
    # (Sweep.foresight) the fit window before 1/D_r, too few correlation times, no room for method B's SL
    assert thresholds_lines(s) == [
        "thresholds: D̄_eff > 0.002 (explore's, measured for a fit window D_r t ∈ [0.372, 1.12]); SE(|Ψ6|) > "
        "0.008 (0.0005 × √(60000 / 240 pooled samples), rounded up)"
    ]
    assert s.foresight.lines[0] == "D̄_eff: fit window D_r t [0.37, 1.1] of D_r t 1.5 of production"
    warn = s.foresight.warnings
    assert len(warn) == 3 and "starts at D_r t = 0.37, before the persistence time 1/D_r" in warn[0]
    assert "span ≈ 1.5 correlation times (< 20)" in warn[1] and "method B cannot return SL" in warn[2]


def test_a_key_given_explicitly_wins_over_the_preset_and_the_stored_config_reloads_the_same():
    s = _explore(production_steps=60_000)
    assert s.protocol.production_steps == 60_000 and s.protocol.sample_every == 250
    assert s.analysis.psi6_sem_threshold == psi6_sem_threshold(2, 240)  # scaled to the samples it has
    # the fit window moved off the one explore's D̄_eff threshold was measured for: the plan says so
    assert thresholds_lines(s)[1] == (
        "D̄_eff > 0.002 was measured for explore's fit window; this run's is [0.747, 2.24] (check the threshold "
        "against a known solid)"
    )
    given = C.resolve({**GRID, "protocol": {"preset": "explore"}, "analysis": {"psi6_sem_threshold": 1e-2}})
    assert given.analysis.psi6_sem_threshold == 1e-2
    assert C.reload(s.raw).raw == s.raw and C.reload(s.raw).config_hash == s.config_hash


def test_the_preset_name_is_not_hashed_only_what_it_resolves_to():
    """An explore run and the same protocol written out are one simulation (one config hash): the paper's
    ensembles, which name no preset, keep their hashes."""
    spelled = C.resolve({**GRID, "protocol": dict(PRESETS["explore"].protocol)})
    assert _explore().config_hash == spelled.config_hash
    assert C.resolve(GRID).protocol.preset == "paper"
    assert C.resolve(GRID).protocol.production_steps == 20_000_000
    with pytest.raises(ConfigError, match=r"protocol\.preset = 'quick': allowed values are \['paper', 'explore'\]"):
        C.resolve({**GRID, "protocol": {"preset": "quick"}})


def _batches(sizes: list[tuple[int, int]]) -> list[BatchSpec]:
    out = []
    for i, (B, L) in enumerate(sizes):
        b = BatchSpec(i, 4, (64, 55), L)
        b.d, b.Pe, b.replica, b.seed = [0.1] * B, [1.0] * B, list(range(B)), list(range(B))
        out.append(b)
    return out


def test_the_estimate_counts_wall_time_with_its_processes_and_cpu_core_time_apart(monkeypatch):
    """Two equal batches on two processes: the wall time is one batch's, the CPU-core time both batches'
    (the old dry run printed the wall time of repro_n36 as "days of CPU time", half the cores' time)."""
    s = _explore()
    batches = _batches([(4, 41), (4, 41)])
    one = 4 * 16 * 41**2 * s.protocol.total_steps / 1e7  # seconds of one batch's steps at 1e7 updates/s
    model = CM.RateModel("CPU", gpu=False, cpu=CM.CpuRate(idle=1e7, load=1.0), processes=2)
    monkeypatch.setattr(CM, "rate_model", lambda *a, **k: model)
    monkeypatch.setattr(CM.resources, "cpu_cores", lambda: 2)
    monkeypatch.setattr(CM.os, "getloadavg", lambda: (1.0, 1.0, 1.0))  # only the planning thread itself
    est = CM.estimate(s, batches, "cpu", calibrate=True)
    start = CM.STARTUP_SECONDS["cpu"]
    assert est.wall == pytest.approx(one + start) and est.core == pytest.approx(2 * (one + start))
    assert est.processes == 2 and est.load == 1.0
    line = est.line()
    assert re.match(r"time: ≈ \d+ min of wall time with 2 processes at once; ≈ \d+ min of CPU-core time", line), line
    assert set(est.per_batch) == {0, 1}
    # a day of it on the CPU says both times and points at the GPU
    slow = CM.RateModel("CPU", gpu=False, cpu=CM.CpuRate(idle=1e7 / 3000, load=1.0), processes=2)
    monkeypatch.setattr(CM, "rate_model", lambda *a, **k: slow)
    long = CM.estimate(s, batches, "cpu", calibrate=True).line()
    assert re.search(r"this is [\d.]+ days of wall time \([\d.]+ days of CPU-core time\): run it on a GPU", long)


def test_the_run_expects_the_load_its_own_processes_add():
    """One thread measured alone on a busy 2-core machine: 2 others running (load 1.5) → its 2 processes
    share the cores with them (× 2); an idle machine (load 1, load average of the planner alone) → × 1."""
    assert CM.expected_load(1.5, 2, 2) == pytest.approx((2.0, 2.0))
    assert CM.expected_load(1.0, 2, 2, loadavg=1.0) == pytest.approx((1.0, 0.0))
    # a core free but one other process on the other: the run's two processes make three on two cores
    assert CM.expected_load(1.0, 2, 2, loadavg=2.0) == pytest.approx((1.5, 1.0))


def test_a_run_past_the_bound_is_refused_with_its_estimate_and_how_to_shorten_it():
    s = C.resolve(GRID)  # the paper's protocol
    est = CM.Estimate(3 * 3600.0, 3 * 3600.0, 6 * 3600.0, 2, 1.0, 0.0, 2, 1e7, "test", "CPU")
    with pytest.raises(ConfigError) as e:
        CM.check_time_bound(est, s, confirmed=False)
    msg = str(e.value)
    assert "estimated at ≈ 3.0 h of wall time on CPU (6.0 h of CPU-core time), more than run.confirm_above_hours" in msg
    assert "--yes" in msg and "protocol.preset = 'explore'" in msg and "--stop-after" in msg
    CM.check_time_bound(est, s, confirmed=True)  # --yes
    CM.check_time_bound(est, s, confirmed=False, stop_after=600.0)  # bounded by itself
    CM.check_time_bound(est, s.with_overrides([("run.confirm_above_hours", 4.0)]), confirmed=False)


def test_the_first_progress_line_comes_after_seconds_and_corrects_the_estimate_by_the_load_measured():
    t, c = [0.0], [0.0]
    buf = io.StringIO()
    bar = Progress(10_000, 1000, "b", stream=buf, tty=False, clock=lambda: t[0], cpu_clock=lambda: c[0], planned=20.0)
    bar.start("building")
    bar(0)
    t[0], c[0] = 2.0, 1.0
    bar(100)  # 2 s in: nothing yet
    t[0], c[0] = 4.0, 2.0
    bar(200)  # 4 s in (past first_after = 3 s), half a core: the first line, well before the 10 s interval
    lines = buf.getvalue().splitlines()
    assert lines[0] == "[b] started: building"
    assert len(lines) == 2, lines
    assert lines[1] == (
        "[b] step 200/10000 50.0 steps/s 5.00e+04 site-upd/s ETA 3 min: ≈ 3 min of steps in all against the "
        "plan's ≈ 20 s, at the load × 2.00 this process measured over its first 4 s"
    )


def test_a_finished_directory_s_dry_run_says_only_that_nothing_is_left(tiny_results, capsys):
    """It used to print the whole plan, "≤ 0 B still to write", a time and "2 of 2 batch(es) already
    finished"."""
    from warp_pf.sweep import main

    res = tiny_results("series")
    capsys.readouterr()
    assert main([str(res.parent / "grid.toml"), "--dry-run"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("nothing left to run: all 1 batch(es) of this config are finished"), out


def test_a_run_estimated_past_the_bound_stops_before_its_first_step_with_exit_2(tmp_path, capsys, monkeypatch):
    """Its estimate and how to shorten it on stderr, exit 2, nothing written; ``--yes`` lets it start, and so
    does ``--stop-after`` (a run bounded by itself).  The CPU is timed here although the sweep is tiny."""
    from warp_pf import sweep

    from .conftest import TINY_SWEEP

    cfg = tmp_path / "grid.toml"
    out = tmp_path / "res"
    cfg.write_text(TINY_SWEEP.format(out=out, keep="series") + "confirm_above_hours = 1e-6\n")
    monkeypatch.setattr(CM, "TIMED_ABOVE", 0.0)
    assert sweep.main([str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: this run is estimated at ≈ "), err
    assert "of wall time on CPU" in err[0] and "--yes" in err[0] and "protocol.preset = 'explore'" in err[0]
    assert not out.exists()
    started = []
    monkeypatch.setattr(sweep, "run_sweep", lambda *a, **k: started.append(k) or 0)
    assert sweep.main([str(cfg), "--yes"]) == 0 and len(started) == 1
    assert sweep.main([str(cfg), "--stop-after", "600"]) == 0 and len(started) == 2


def test_a_run_prints_its_time_before_its_first_step(tmp_path, capsys):
    """Not only ``--dry-run``: the plan a run prints carries its ``time:`` line, above the first line a batch
    writes (the tiny sweep's 2e7 updates are not worth timing the CPU for, which the line says)."""
    from warp_pf import sweep

    from .conftest import TINY_SWEEP

    cfg = tmp_path / "grid.toml"
    cfg.write_text(TINY_SWEEP.format(out=tmp_path / "res", keep="series"))
    assert sweep.main([str(cfg)]) == 0
    err = capsys.readouterr().err.splitlines()
    times = [i for i, line in enumerate(err) if line.startswith("time: ")]
    first_batch = next(i for i, line in enumerate(err) if line.startswith("[batch "))
    assert len(times) == 1 and times[0] < first_batch, err
    assert err[times[0]].startswith("time: under a minute (2.") and "too few to be worth timing" in err[times[0]]


def test_a_batch_s_first_progress_line_sets_its_projection_beside_the_plan_s(tmp_path, capsys):
    """A run worth timing (≥ 3e8 cell-site updates): its estimate's seconds per batch reach the executor, so
    the batch's first progress line (after 3 s of steps) says what it projects against what the plan said."""
    from warp_pf import sweep

    from .conftest import TINY_SWEEP

    text = TINY_SWEEP.format(out=tmp_path / "res", keep="series").replace("[2.0, 3.0]", "[0.1, 1.0]")
    for key, was, now in (("production_steps", 400, 40000), ("sample_every", 50, 1000),
                          ("checkpoint_every", 400, 20000), ("fields_every", 100, 0)):  # fmt: skip
        text = text.replace(f"{key} = {was}", f"{key} = {now}")
    cfg = tmp_path / "grid.toml"
    cfg.write_text(text + "processes = 1\n[analysis]\nfigure = false\n")
    assert sweep.main([str(cfg)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert any(line.startswith("time: ≈ ") for line in err), err  # an estimate, not "under a minute"
    assert any(line.startswith("[batch 0") and "against the plan's ≈" in line for line in err), err
