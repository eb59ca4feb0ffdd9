"""Shards, results that travel, runs that stop on time — on the CPU, with exact (bitwise) answers.

A sweep cut into k shards and merged must give the unsharded tables cell for cell (only where a
replica ran — its batch and shard — and its timing differ); a RESULTS_DIR that keeps only the
series must relabel to what a fresh run with the new analysis settings writes; a run stopped by
--stop-after, copied elsewhere and resumed there must give the uninterrupted tables.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from warp_pf import config as C
from warp_pf import cost_model as CM
from warp_pf import plan as P
from warp_pf import resources as R
from warp_pf.merge import main as merge_main
from warp_pf.sweep import main

from .test_sweep import TIMING_COLUMNS

pytestmark = pytest.mark.slow  # end-to-end shard runs and merges: the full suite, not the fast subset

BODY = """
[system]
n = 3
[grid]
d = [0.1, 0.5, 2.0]
Pe = [1.0, 3.0]
replicas = 2
seed = 7
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = 400
sample_every = 50
checkpoint_every = 200
[numerics]
L = 41
[run]
device = "cpu"
output = "{out}"
keep = "{keep}"
chunk = 50
[analysis]
figure = false
"""
WHERE = {"batch", "shard", *TIMING_COLUMNS}  # where and how fast a replica ran, not what it gave


def write(tmp_path: Path, name: str, keep: str = "series") -> tuple[Path, Path]:
    out = tmp_path / name
    p = tmp_path / f"{name}.toml"
    p.write_text(BODY.format(out=out, keep=keep))
    return p, out


def cells(path: Path, drop=WHERE) -> list[list[str]]:
    """A CSV's cells as written, the columns in ``drop`` left out."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in drop]
    return [[r[i] for i in keep] for r in rows]


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("whole")
    cfg, out = write(tmp, "whole")
    assert main([str(cfg)]) == 0
    return out


@pytest.fixture(scope="module")
def shards3(tmp_path_factory) -> list[Path]:
    tmp = tmp_path_factory.mktemp("shards3")
    cfg, _ = write(tmp, "s")
    outs = []
    for i in range(3):
        out = tmp / f"s{i}"
        assert main([str(cfg), "--shard", f"{i}/3", "--out", str(out)]) == 0
        outs.append(out)
    return outs


def test_shards_are_whole_points_balanced_by_cost_and_cover_the_sweep():
    raw = {"system": {"n": 6}, "grid": {"d": [0.1, 0.5, 1.0, 2.0, 4.0], "Pe": [0.0, 1.0, 2.0, 3.0]}}
    cfg = C.resolve(raw)
    assert len({L for _, L, _, _ in P.point_order(cfg)}) == 3  # points of L = 41, 51 and 61 to balance
    pts = P.point_order(cfg)
    cost = {(d, pe): 36 * L * L for _, L, d, pe in pts}
    total = sum(cost.values())
    for k in (1, 2, 3, 4, 7):
        owner = P.shard_assignment(cfg, k)
        assert sorted(set(owner)) == list(range(k))
        shares = np.bincount(owner, weights=[cost[(d, pe)] for _, _, d, pe in pts], minlength=k)
        # contiguous cut at the cost midpoints: every shard within one point's cost of total / k
        assert np.abs(shares - total / k).max() <= max(cost.values())
        tasks = []
        for i in range(k):
            ci = C.resolve(raw | {"run": {"shard": f"{i}/{k}"}})
            tasks += P.shard_tasks(ci)
        assert sorted(tasks) == sorted(P.shard_tasks(cfg))  # every task in exactly one shard


def test_a_replicas_numbers_do_not_depend_on_its_shard_or_batch(whole, shards3, tmp_path):
    """Bitwise: the same (seed, N, d, Pe, replica) gives the same rows and series in any shard."""
    rows = cells(whole / "replicas.csv")
    got = [r for s in shards3 for r in cells(s / "replicas.csv")[1:]]
    assert sorted(got) == sorted(rows[1:])
    with h5py.File(whole / "trajectories" / "batch_000.h5") as f:
        ref = {
            (d, pe, r): (f["observables/psi6/value"][:, b], f["observables/msd/value"][:, b])
            for b, (d, pe, r) in enumerate(
                zip(f["parameters/d"], f["parameters/Pe"], f["parameters/replica"], strict=True)
            )
        }
    for s in shards3:
        for traj in (s / "trajectories").glob("batch_*.h5"):
            with h5py.File(traj) as f:
                par = zip(f["parameters/d"], f["parameters/Pe"], f["parameters/replica"], strict=True)
                for b, key in enumerate(par):
                    assert np.array_equal(f["observables/psi6/value"][:, b], ref[key][0])
                    assert np.array_equal(f["observables/msd/value"][:, b], ref[key][1])


@pytest.mark.parametrize("k", [1, 2, 3])
def test_merge_of_all_shards_equals_the_unsharded_tables(whole, shards3, tmp_path, k):
    if k == 3:
        dirs = shards3
    else:
        cfg, _ = write(tmp_path, "s")
        dirs = [tmp_path / f"s{i}" for i in range(k)]
        for i, d in enumerate(dirs):
            assert main([str(cfg), "--shard", f"{i}/{k}", "--out", str(d)]) == 0
    merged = tmp_path / "merged"
    assert merge_main([*map(str, dirs[::-1]), "--out", str(merged)]) == 0  # any order
    for name in ("points.csv", "replicas.csv"):
        assert cells(merged / name) == cells(whole / name), name
    doc = json.loads((merged / "merge.json").read_text())
    assert [s["shard"] for s in doc["sources"]] == [f"{i}/{k}" for i in range(k)][::-1]
    assert doc["missing_points"] == []
    shards = {r[-1] for r in cells(merged / "replicas.csv", drop=TIMING_COLUMNS)[1:]}
    assert shards == {f"{i}/{k}" for i in range(k)}  # the merged table says where each replica ran


def test_merge_refuses_what_is_not_one_sweep(whole, shards3, tmp_path, capsys):
    def refused(*args) -> str:
        capsys.readouterr()
        assert merge_main([*map(str, args), "--out", str(tmp_path / "m")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: "), err
        return err

    s0, s1, s2 = shards3
    assert "shard 1/3 is given twice" in refused(s0, s1, s1)
    assert f"{whole}: point" in refused(s0, whole) and "shards overlap" in refused(s0, whole)
    err = refused(s0, s2)
    assert "missing shard 1/3 of the sweep (2 of 6 points" in err and "--partial" in err
    # another config: same grid, other physics
    cfg, _ = write(tmp_path, "other")
    other = tmp_path / "other"
    assert main([str(cfg), "--shard", "1/3", "--out", str(other), "--set", "model.lam=5000"]) == 0
    err = refused(s0, other, s2)
    assert str(other) in err and "model.lam" in err
    # another code version (as an older warp_pf would have written it)
    older = tmp_path / "older"
    shutil.copytree(s1, older)
    for t in (older / "tables").glob("batch_*.json"):
        doc = json.loads(t.read_text())
        doc["manifest"]["code_version"] = "0.0.1"
        t.write_text(json.dumps(doc))
    err = refused(s0, older, s2)
    assert str(older) in err and "code_version '0.0.1'" in err
    # an unfinished shard
    unfinished = tmp_path / "unfinished"
    shutil.copytree(s1, unfinished)
    next((unfinished / "tables").glob("batch_*.json")).unlink()
    err = refused(s0, unfinished, s2)
    assert str(unfinished) in err and "unfinished: batch 0" in err
    assert "not a directory" in refused(s0, tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    assert "config.json is missing" in refused(tmp_path / "empty")


def test_partial_merge_writes_the_points_present_and_lists_the_missing(whole, shards3, tmp_path, capsys):
    s0, _, s2 = shards3
    out = tmp_path / "partial"
    assert merge_main([str(s0), str(s2), "--out", str(out), "--partial"]) == 3
    err = capsys.readouterr().err
    doc = json.loads((out / "merge.json").read_text())
    n_missing = len(cells(s1_points := shards3[1] / "points.csv")) - 1
    assert f"partial: {n_missing} of 6 points missing (shard 1/3)" in err
    assert doc["missing_shards"] == ["1/3"]
    missing = [[int(r[0]), float(r[1]), float(r[2])] for r in cells(s1_points)[1:]]
    assert doc["missing_points"] == missing
    have = cells(out / "points.csv")
    assert have[1:] == [r for r in cells(whole / "points.csv")[1:] if r not in cells(s1_points)[1:]]


def test_series_mode_keeps_the_series_and_relabels_without_a_rerun(whole, tmp_path, capsys):
    """Changing an analysis threshold recomputes the labels from the kept series: the tables equal a
    fresh run made with that threshold, and nothing is simulated again."""
    with h5py.File(whole / "trajectories" / "batch_000.h5") as f:
        assert "position" not in f["particles/cells"] and "fields" not in f
        assert f["observables/psi6/value"].shape == f["observables/msd/value"].shape == (8, 12)
    new = ["--set", "analysis.d_eff_threshold=2e-3", "--set", "analysis.psi6_sem_threshold=3.7e-3"]
    fresh_cfg, fresh = write(tmp_path, "fresh")
    assert main([str(fresh_cfg), *new]) == 0
    relabelled = tmp_path / "relabelled"
    shutil.copytree(whole, relabelled)
    before = (relabelled / "tables" / "batch_000.json").read_bytes()
    capsys.readouterr()
    cfg, _ = write(tmp_path, "relabelled")
    assert main([str(cfg), *new]) == 0
    assert "[batch" not in capsys.readouterr().err  # no step was run
    assert (relabelled / "tables" / "batch_000.json").read_bytes() == before  # the batch record is kept
    for name in ("points.csv", "replicas.csv"):
        assert cells(relabelled / name) == cells(fresh / name), name
    assert cells(relabelled / "points.csv") != cells(whole / "points.csv")  # the threshold did change labels
    # the merge relabels the same way
    merged = tmp_path / "merged"
    assert merge_main([str(whole), "--out", str(merged), *new]) == 0
    assert cells(merged / "points.csv") == cells(fresh / "points.csv")


def stop_after_checks(monkeypatch, n: int) -> None:
    """Make a --stop-after deadline fall due at its n-th check (one per chunk), whatever this CPU's speed."""
    from warp_pf import batch as BATCH

    calls = {"n": 0}
    real = BATCH.Deadline.due

    def due(self):
        if self.at is None:
            return real(self)
        calls["n"] += 1
        return calls["n"] >= n

    monkeypatch.setattr(BATCH.Deadline, "due", due)
    # chunks of run.chunk from the first: the CPU's short first chunks (FIRST_CHUNK, doubling) would shift the count
    monkeypatch.setattr(BATCH, "FIRST_CHUNK", 1 << 30)


def test_stopped_run_copied_elsewhere_resumes_to_the_uninterrupted_tables(whole, tmp_path, capsys, monkeypatch):
    cfg, out = write(tmp_path, "stopped")
    stop_after_checks(monkeypatch, 4)  # the third chunk of relaxation (the first check is before the start)
    assert main([str(cfg), "--stop-after", "1000"]) == 4
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert "stopped on time (--stop-after)" in err and "rerun the same command" in err
    ck = json.loads(next((out / "batches").glob("batch_*/ckpt_*.json")).read_text())
    assert ck["step"] == 150  # off the checkpoint grid (200): the stop saved its own
    moved = tmp_path / "elsewhere" / "stopped"
    shutil.copytree(out, moved)
    shutil.rmtree(out)
    assert main([str(cfg), "--out", str(moved)]) == 0
    for name in ("points.csv", "replicas.csv"):
        assert cells(moved / name) == cells(whole / name), name


def test_stop_in_production_cuts_a_short_segment_and_resumes_bitwise(whole, tmp_path, monkeypatch):
    cfg, out = write(tmp_path, "prod")
    # checks: 1 before the start, 6 chunks of relaxation and equilibration, then 50-step production chunks
    stop_after_checks(monkeypatch, 9)
    assert main([str(cfg), "--stop-after", "1000"]) == 4
    monkeypatch.undo()
    segs = sorted((out / "batches").glob("batch_*/seg_*.npz"))
    assert len(segs) == 1  # a segment of 100 steps, not the 200 of checkpoint_every
    with np.load(segs[0]) as z:
        assert list(z["step"]) == [350, 400]
    assert main([str(cfg)]) == 0
    for name in ("points.csv", "replicas.csv"):
        assert cells(out / name) == cells(whole / name), name


def test_dry_run_sizes_shards_by_time(tmp_path, capsys, monkeypatch):
    cfg, _ = write(tmp_path, "dry")
    monkeypatch.setitem(CM.MEASURED_RATES, "TESTCARD", 1e6)
    assert main([str(cfg), "--dry-run", "--for-device", "TESTCARD", "--shards", "2"]) == 0
    text = capsys.readouterr().out
    rows = [ln for ln in text.splitlines() if ln.startswith("  shard ")]
    assert len(rows) == 2 and all("cell-site updates, ≈" in r for r in rows)
    upd = [float(r.split(", ")[-2].split()[0]) for r in rows]
    assert sum(upd) == pytest.approx(6 * 2 * 9 * 41**2 * 700, rel=1e-3)  # the shards add up to the sweep
    # one point: 2 replicas · 9 cells · 41² sites · 700 steps at 1e6 /s ≈ 21 s, + 20 s start per batch
    assert main([str(cfg), "--dry-run", "--for-device", "TESTCARD", "--shard-seconds", "100"]) == 0
    text = capsys.readouterr().out
    # a shard of j points (one batch) takes 21.2 j + 20 s: three fit 100 s, four do not
    assert "2 shard(s) fit 100 s each" in text
    assert main([str(cfg), "--dry-run", "--for-device", "NOCARD", "--shard-seconds", "100"]) == 0
    assert "no measured rate for NOCARD" in capsys.readouterr().out
    assert main([str(cfg), "--shards", "2"]) == 2
    assert "add --dry-run" in capsys.readouterr().err


SBATCH_STUB = r"""#!/usr/bin/env bash
# sbatch as plain shell: runs --wrap now, once per --array index, and prints a job id
echo "$*" >> "$(dirname "$0")/calls"
array="" wrap=""
while [ $# -gt 0 ]; do
  case $1 in
    --array=*) array=${1#--array=} ;;
    --wrap) wrap=$2; shift ;;
  esac
  shift
done
if [ -n "$array" ]; then
  for ((i = ${array%-*}; i <= ${array#*-}; i++)); do
    SLURM_ARRAY_TASK_ID=$i bash -c "$wrap" >> "$(dirname "$0")/job.log" 2>&1 || exit 1
  done
else
  bash -c "$wrap" >> "$(dirname "$0")/job.log" 2>&1 || exit 1
fi
echo "4242;cluster"
"""


def test_slurm_array_script_runs_the_shards_then_the_merge(whole, tmp_path):
    import os
    import subprocess
    import sys

    stubs = tmp_path / "stubs"
    stubs.mkdir()
    (stubs / "sbatch").write_text(SBATCH_STUB)
    (stubs / "srun").write_text('#!/usr/bin/env bash\nexec "$@"\n')
    for f in stubs.iterdir():
        f.chmod(0o755)
    cfg, _ = write(tmp_path, "array")
    root = tmp_path / "array_results"
    env = dict(
        os.environ,
        WARP_PF_SBATCH=str(stubs / "sbatch"),
        WARP_PF_SRUN=str(stubs / "srun"),
        WARP_PF_PYTHON=sys.executable,
        WARP_PF_DEVICE="cpu",
        WARP_PF_TIME="20:00",  # SLURM's M:S: 20 minutes, less 5 for start-up and the checkpoint
    )
    script = Path(__file__).resolve().parents[1] / "ensembles" / "slurm_array.sh"
    r = subprocess.run(["bash", str(script), str(cfg), "2", str(root)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "shards: job array 4242 (0-1); merge: job 4242" in r.stdout
    for name in ("points.csv", "replicas.csv"):
        assert cells(root / "merged" / name) == cells(whole / name), name
    assert sorted(p.name for p in root.glob("shard_*")) == ["shard_0", "shard_1"]
    calls = (stubs / "calls").read_text()
    assert "--time=20:00" in calls and "--stop-after 900" in calls and "--dependency=afterany:4242" in calls
    env["WARP_PF_TIME"] = "1:30"  # M:S: 90 seconds cannot hold the 5-minute margin
    short = subprocess.run(["bash", str(script), str(cfg), "2", str(root)], env=env, capture_output=True, text=True)
    assert short.returncode == 2 and "leaves no time to compute" in short.stderr
    bad = subprocess.run(["bash", str(script), str(cfg), "0", str(root)], env=env, capture_output=True, text=True)
    assert bad.returncode == 2 and "K = '0'" in bad.stderr


def test_series_mode_keeps_the_structure_rows_a_full_run_gives_from_its_fields(tmp_path):
    """With field snapshots, run.keep = "series" stores per-cell structure rows (computed segment by
    segment, so no segment holds fields) equal to those computed from a full run's stored fields."""
    from warp_pf.analysis.structure import STRUCTURE_COLUMNS
    from warp_pf.h5md import read_h5md
    from warp_pf.segments import structure_rows

    extra = ["--set", "protocol.fields_every=100", "--set", "grid.d=[0.1]"]
    runs = {}
    for keep in ("full", "series"):
        cfg, out = write(tmp_path, keep, keep=keep)
        assert main([str(cfg), *extra]) == 0
        runs[keep] = read_h5md(out / "trajectories" / "batch_000.h5")
    full, series = runs["full"], runs["series"]
    assert "fields" in full and "fields" not in series and "position" not in series
    f = full["fields"]
    want = structure_rows(tuple(full["box"].astype(int)), full, [(f["step"], f["value"], f["offsets"])])
    got = series["structure"]
    assert list(got["step"]) == [400, 500, 600, 700]
    for k in ("step", *STRUCTURE_COLUMNS):
        assert np.array_equal(got[k], want[k], equal_nan=True), k
    q = got["q"][np.isfinite(got["q"])]
    assert q.size and (q > 3.5).all() and (q < 4.2).all()  # between a circle's 3.545 and a strongly bent cell
    # the structure table (SM Table S2's KS tests, shape, χ) reads the rows where there are no fields;
    # the rows are stored in float32, so the two tables agree to its rounding
    import pandas as pd

    from warp_pf.reports.structure import structure_table

    from_rows = structure_table(tmp_path / "series")
    assert len(from_rows) == 2 and np.isfinite(from_rows["shape_index"]).all()  # both points of the grid
    pd.testing.assert_frame_equal(from_rows, structure_table(tmp_path / "full"), check_exact=False, rtol=1e-5)


def test_msd_every_thins_only_the_msd_and_series_segments_hold_no_full_trajectory(tmp_path, monkeypatch):
    """protocol.msd_every = 100 (every second sample): the MSD is that of the positions on that grid of
    absolute steps, the other observables keep every sample; a series-mode segment holds the MSD's
    positions only."""
    from warp_pf.analysis.msd import msd_fft
    from warp_pf.h5md import read_h5md

    extra = ["--set", "protocol.production_steps=800", "--set", "protocol.msd_every=100", "--set", "grid.d=[0.1]"]
    got = {}
    for keep in ("full", "series"):
        cfg, out = write(tmp_path, keep, keep=keep)
        if keep == "series":  # stop once in production to look at a segment, then finish
            stop_after_checks(monkeypatch, 10)
            assert main([str(cfg), *extra, "--stop-after", "1000"]) == 4
            monkeypatch.undo()
            with np.load(next((out / "batches").glob("batch_*/seg_00000.npz"))) as z:
                assert "position" not in z.files and len(z["msd_position"]) == len(z["msd_step"]) > 0
                assert list(z["msd_step"]) == [s for s in z["step"] if (s - 300) % 100 == 0]
        assert main([str(cfg), *extra]) == 0
        got[keep] = read_h5md(out / "trajectories" / "batch_000.h5")
    full, series = got["full"], got["series"]
    assert full["observables"]["psi6"].shape == (16, 4) and full["observables"]["msd"].shape == (8, 4)
    dt = 0.5
    assert np.array_equal(series["lag_time"], np.arange(8) * 100 * dt)
    on_grid = (full["step"] - 300) % 100 == 0
    for b in range(4):
        assert np.array_equal(full["observables"]["msd"][:, b], msd_fft(full["position"][on_grid, b]))
    for k in ("psi6", "defects", "msd"):
        assert np.array_equal(series["observables"][k], full["observables"][k]), k
    with pytest.raises(C.ConfigError, match="msd_every = 150 must be a multiple of protocol.sample_every"):
        C.resolve(C.load_toml(write(tmp_path, "bad")[0]), [("protocol.msd_every", 150)])


def test_merge_checks_its_output_and_needs_one_analysis_setting(whole, shards3, tmp_path, capsys, monkeypatch):
    s0, s1, s2 = shards3

    def refused(args, what):
        capsys.readouterr()
        assert merge_main([*map(str, args)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and what in err, err

    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    refused([s0, s1, s2, "--out", ""], "--out is empty")
    refused([s0, s1, s2, "--out", junk], "holds notes.txt and no merge.json, so it is no earlier merge")
    refused([s0, s1, s2, "--out", junk / "notes.txt" / "x"], "is a file")
    refused([s0, s1, s2, "--out", s1 / "sub"], "is inside the shard")
    again = tmp_path / "again"
    assert merge_main([str(s0), str(s1), str(s2), "--out", str(again)]) == 0
    assert merge_main([str(s0), str(s1), str(s2), "--out", str(again)]) == 0  # an earlier merge is rebuilt
    # a shard relabelled with another threshold: the merge must be told which one to use
    other = tmp_path / "s1_relabelled"
    shutil.copytree(s1, other)
    cfg, _ = write(tmp_path, "s")
    assert main([str(cfg), "--shard", "1/3", "--out", str(other), "--set", "analysis.d_eff_threshold=1e-3"]) == 0
    refused([s0, other, s2, "--out", tmp_path / "m1"], "analysis.d_eff_threshold = 0.001 here, 0.0005 in")
    for order in ([s0, other, s2], [other, s2, s0]):
        out = tmp_path / f"m_{order[0].name}"
        assert merge_main([*map(str, order), "--out", str(out), "--set", "analysis.d_eff_threshold=1e-3"]) == 0
        assert json.loads((out / "merge.json").read_text())["analysis"]["d_eff_threshold"] == 1e-3
    assert cells(tmp_path / "m_s0" / "points.csv") == cells(tmp_path / "m_s1_relabelled" / "points.csv")


def test_partial_merge_counts_an_unfinished_shard_as_missing(shards3, tmp_path, capsys, monkeypatch):
    s0, _, s2 = shards3
    cfg, _ = write(tmp_path, "s")
    stopped = tmp_path / "stopped"
    stop_after_checks(monkeypatch, 3)
    assert main([str(cfg), "--shard", "1/3", "--out", str(stopped), "--stop-after", "1000"]) == 4
    monkeypatch.undo()
    capsys.readouterr()
    assert merge_main([str(s0), str(stopped), str(s2), "--out", str(tmp_path / "m")]) == 2
    assert "unfinished: batch 0" in capsys.readouterr().err
    assert merge_main([str(s0), str(stopped), str(s2), "--out", str(tmp_path / "m"), "--partial"]) == 3
    err = capsys.readouterr().err
    assert f"{stopped} (shard 1/3) is unfinished" in err and "(shard 1/3)" in err
    doc = json.loads((tmp_path / "m" / "merge.json").read_text())
    assert doc["unfinished"] == [str(stopped)] and doc["missing_shards"] == ["1/3"]


def test_concurrent_batches_in_turns_give_the_sequential_tables_and_stop_and_resume_alike(whole, tmp_path, monkeypatch):
    from warp_pf import executors as EX

    seen: list[tuple[str, int]] = []
    real = EX.Progress.__call__

    def spy(self, step):
        seen.append((self.label, int(step)))
        return real(self, step)

    monkeypatch.setattr(EX.Progress, "__call__", spy)
    cfg, out = write(tmp_path, "turns")
    # 12 replicas in batches of 4: three batches, two at a time, the third once a slot is free
    extra = ["--set", "run.concurrent=2", "--set", "run.max_batch=4"]
    assert main([str(cfg), *extra]) == 0
    for name in ("points.csv", "replicas.csv"):
        assert cells(out / name) == cells(whole / name), name
    labels = sorted({lab for lab, _ in seen})
    assert len(labels) == 3
    first, second = (next(i for i, (lab, _) in enumerate(seen) if lab == want) for want in labels[:2])
    done_first = max(i for i, (lab, _) in enumerate(seen) if lab == labels[0])
    assert second < done_first, "the second batch must run while the first is still running"
    third = next(i for i, (lab, _) in enumerate(seen) if lab == labels[2])
    assert third > min(max(i for i, (lab, _) in enumerate(seen) if lab == want) for want in labels[:2])

    monkeypatch.undo()
    cfg, out = write(tmp_path, "turns_stopped")
    stop_after_checks(monkeypatch, 6)  # both running batches stop in relaxation; the third never starts
    assert main([str(cfg), *extra, "--stop-after", "1000"]) == 4
    monkeypatch.undo()
    assert len(list((out / "batches").glob("batch_*/ckpt_*.json"))) == 2
    assert main([str(cfg), *extra]) == 0
    for name in ("points.csv", "replicas.csv"):
        assert cells(out / name) == cells(whole / name), name


def test_the_time_estimate_of_concurrent_batches_uses_the_rate_of_their_cells_together(tmp_path, capsys, monkeypatch):
    cfg, _ = write(tmp_path, "dry_turns")
    # a card whose rate grows with the cells in flight: 18 cells (0.18 replicas of N = 100) at 1e6, 72 at 4e6
    monkeypatch.setitem(CM.MEASURED_RATES, "TESTCARD", {0.18: 1e6, 0.72: 4e6})
    base = [str(cfg), "--dry-run", "--for-device", "TESTCARD", "--set", "run.max_batch=2"]

    def rate(*extra) -> float:
        assert main([*base, *extra]) == 0
        line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("time:"))
        return float(line.split(" at ")[1].split()[0])

    assert rate() == pytest.approx(1e6, rel=1e-3)  # six batches of 18 cells, one after the other
    one = 2 * 9 * 41**2 * 700  # updates of one batch
    # four at a time (72 cells, 4e6), then the last two (36 cells: log-interpolated, 2.5e6)
    expected = 6 * one / (4 * one / 4e6 + 2 * one / 2.5e6)
    assert rate("--set", "run.concurrent=4") == pytest.approx(expected, rel=5e-3)  # printed to 3 digits


@pytest.mark.parametrize(
    "extra,message",
    [
        (["run.concurrent=0"], "run.concurrent"),
        (["run.concurrent=17"], "run.concurrent"),
        (["run.concurrent='two'"], r"run.concurrent = 'two': expected an integer in [1, 16]"),
        (
            ["run.executor='dask'", "run.workers=1", "run.concurrent=2"],
            "run.concurrent = 2: allowed 1 with run.executor = 'dask'",
        ),
    ],
)
def test_bad_concurrency_is_refused_before_anything_runs(tmp_path, capsys, extra, message):
    cfg, out = write(tmp_path, "bad_turns")
    args = [a for kv in extra for a in ("--set", kv)]
    assert main([str(cfg), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_concurrent_batches_share_one_process_baseline_of_host_memory(tmp_path, capsys, monkeypatch):
    """k batches in turns run in one process: the planner counts its baseline once, and never more batches
    at once than there are (a one-batch sweep with run.concurrent = 8 needs what it needs with 1)."""
    cfg, _ = write(tmp_path, "host")
    sw = C.resolve(C.load_toml(cfg))
    (b,) = P.plan(sw, "cpu")
    one = R.batch_cost(sw, b.n, b.box, b.L, b.B, "cpu").host
    monkeypatch.setattr(R, "host_available", lambda: int(1.5 * one))
    for k in (1, 8):
        assert main([str(cfg), "--dry-run", "--set", f"run.concurrent={k}"]) == 0, capsys.readouterr().err
        assert "1 batch(es)" in capsys.readouterr().out


def test_a_long_run_read_as_a_short_one_labels_as_the_short_run(tmp_path):
    """protocol.msd_prefix keeps the MSD of the production's first steps, so a long run can be read as a
    short one (the reproduction's short-run check): cut there, its analysis columns are those of a run
    of that length with the same seeds, under the scaled |Ψ6| threshold (CPU: bitwise)."""
    import pandas as pd

    from warp_pf.rows import ANALYSIS_COLUMNS
    from warp_pf.tables import short_run

    long_cfg, long_out = write(tmp_path, "long")
    extra = ["--set", "protocol.production_steps=800", "--set", "protocol.msd_prefix=400"]
    assert main([str(long_cfg), *extra]) == 0
    sw = C.resolve(C.load_toml(long_cfg), [("protocol.production_steps", 800), ("protocol.msd_prefix", 400)])
    reps, points, short = short_run(sw, long_out, P.stored_plan(long_out / "plan.json", sw))
    assert short.protocol.production_steps == 400 and short.analysis.psi6_sem_threshold == pytest.approx(5e-4 * 2**0.5)

    short_cfg, short_out = write(tmp_path, "short")
    assert main([str(short_cfg), "--set", f"analysis.psi6_sem_threshold={5e-4 * 2**0.5!r}"]) == 0
    fresh = pd.read_csv(short_out / "replicas.csv")
    assert len(reps) == len(fresh) == 12
    for col in ANALYSIS_COLUMNS:
        a, b = reps[col].to_numpy(), fresh[col].to_numpy()
        same = (a == b).all() if a.dtype == object else np.array_equal(a.astype(float), b.astype(float), equal_nan=True)
        assert same, col
    fresh_pts = pd.read_csv(short_out / "points.csv")
    for col in ("label_dynamical", "label_A", "label_B", "D_eff", "psi6_sem"):
        assert list(points[col]) == list(fresh_pts[col]), col
    # the long run's own labels come from all 800 steps: the prefix MSD is a different curve
    long_reps = pd.read_csv(long_out / "replicas.csv")
    assert not np.array_equal(long_reps["D_eff"].to_numpy(float), reps["D_eff"].to_numpy(float))


# ---------------------------------------------------------------------- a merge as safe as a sweep (issue 27)
RELABEL = ["--set", "analysis.d_eff_threshold=2e-3", "--set", "analysis.psi6_sem_threshold=3.7e-3"]


def copy_of(shard: Path, tmp_path: Path) -> Path:
    dest = tmp_path / shard.name
    shutil.copytree(shard, dest)
    return dest


def edit_table(path: Path, edit, reseal: bool = False) -> None:
    """Edit a table's document in place; ``reseal``: recompute its rows' checksum, as a careful forger would."""
    from warp_pf.identity import rows_digest

    doc = json.loads(path.read_text())
    edit(doc)
    if reseal:
        doc["checksums"]["rows"] = rows_digest(doc["rows"])
    path.write_text(json.dumps(doc))


def _row0(**change):
    return lambda doc: doc["rows"][0].update({k: f(doc["rows"][0][k]) for k, f in change.items()})


TABLE_EDITS = {
    "number": (_row0(D_eff=lambda v: v * 1.01), False, r"batch_000\.json has rows that differ from what was written"),
    "label": (_row0(label_A=lambda v: "liquid" if v != "liquid" else "solid"), False, "differ from what was written"),
    "status": (_row0(status=lambda v: "non_finite"), False, "differ from what was written"),
    "Pe, resealed": (_row0(Pe=lambda v: v + 0.5), True, r"batch_000\.json row 0 has Pe = \d\.5 where its plan has \d"),
    "seed, resealed": (_row0(seed=lambda v: v + 1), True, r"row 0 has seed = \d+ where its plan has \d+"),
    "row dropped": (lambda doc: doc["rows"].pop(), False, r"batch_000\.json has 3 rows for 4 replicas"),
}


@pytest.mark.parametrize("edit", [*TABLE_EDITS, "seed in plan.json"])
def test_merge_refuses_rows_that_are_not_what_their_batch_wrote(shards3, tmp_path, capsys, edit):
    """An edited number, label or status fails the table's checksum; an edited Pe or seed with the checksum
    made again fails the plan; a dropped row, the replica count; an edited plan.json, the config's seeds.
    Each is refused with one line naming the file, no traceback, nothing written."""
    s0, s1, s2 = shards3
    s1 = copy_of(s1, tmp_path)
    if edit in TABLE_EDITS:
        change, reseal, want = TABLE_EDITS[edit]
        edit_table(s1 / "tables" / "batch_000.json", change, reseal)
    else:
        plan = json.loads((s1 / "plan.json").read_text())
        plan["batches"][0]["seed"][1] += 1
        (s1 / "plan.json").write_text(json.dumps(plan))
        want = r"plan\.json gives batch 0's replica \(d = .*\) a seed that is not its task's .*rerun its sweep command"
    out = tmp_path / "merged"
    capsys.readouterr()
    assert merge_main([str(s0), str(s1), str(s2), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {s1}: ") and "Traceback" not in err, err
    assert re.search(want, err), err
    assert not out.exists() and not list(tmp_path.glob(".merged.*"))  # nothing merged, not even a lock


@pytest.mark.parametrize("damage", ["truncated", "deleted", "series edited"])
def test_merge_reports_a_damaged_trajectory_as_the_sweep_does(whole, shards3, tmp_path, capsys, damage):
    """Exit 3 with the file named, with and without relabelling: the verified rows are merged; a batch that
    had to be relabelled from the damaged file keeps the labels it was computed with (as the sweep's tables
    do), so a series edited through h5py (checksums of HDF5 made again) is never used."""
    s0, s1, s2 = shards3
    s1 = copy_of(s1, tmp_path)
    traj = s1 / "trajectories" / "batch_000.h5"
    if damage == "truncated":
        traj.write_bytes(traj.read_bytes()[:4000])
    elif damage == "deleted":
        traj.unlink()
    else:
        with h5py.File(traj, "a") as f:
            f["observables/psi6/value"][...] = 0.5 * f["observables/psi6/value"][()]
    for relabel in ([], RELABEL):
        out = tmp_path / f"merged_{len(relabel)}"
        capsys.readouterr()
        assert merge_main([str(s0), str(s1), str(s2), "--out", str(out), *relabel]) == 3
        err = capsys.readouterr().err
        assert re.search(rf"incomplete: {s1}: .*batch_000\.h5", err) and "exit 3: merged, but 1 trajectory file" in err
        assert len(json.loads((out / "merge.json").read_text())["problems"]) == 1
        merged = pd.read_csv(out / "replicas.csv")
        if not relabel:  # the rows are the verified tables', as they were written
            for name in ("points.csv", "replicas.csv"):
                assert cells(out / name) == cells(whole / name), name
        else:
            own = pd.read_csv(s1 / "replicas.csv")
            mine = merged[merged["shard"] == "1/3"].reset_index(drop=True)
            assert mine["label_dynamical"].tolist() == own["label_dynamical"].tolist()
            assert mine["D_eff"].tolist() == own["D_eff"].tolist()
            assert "with other [analysis] settings" in err and "keep those labels" in err
    if damage == "series edited":  # and its own sweep says the same
        cfg, _ = write(tmp_path, "s")
        assert main([str(cfg), "--shard", "1/3", "--out", str(s1)]) == 3
        assert re.search(r"incomplete: trajectory batch_000\.h5: its kept series differ", capsys.readouterr().err)


def as_older_table(doc: dict) -> None:
    """A table as the warp_pf before checksums and analysis rules wrote it (no format, checksums or rules)."""
    doc.pop("checksums"), doc.pop("format"), doc["analysis"].pop("rules")


def test_tables_written_before_checksums_are_checked_against_their_trajectories(whole, shards3, tmp_path, capsys):
    """An older warp_pf's RESULTS_DIR (no checksums in its tables, no record of its analysis rules) still merges,
    its rows' parameters checked against its trajectories and its labels recomputed from their series under this
    code's rules; a parameter edited is refused, an analysis number edited is not used.  The committed
    reproduction data are such directories."""
    s0, s1, s2 = shards3
    s1 = copy_of(s1, tmp_path)
    for t in (s1 / "tables").glob("batch_*.json"):
        edit_table(t, as_older_table)
    out = tmp_path / "merged"
    assert merge_main([str(s0), str(s1), str(s2), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert re.search(r"checked: .*s1 \(1/3\): batches \[0\]: written before tables carried checksums: rows match", said)
    assert re.search(
        r"relabelled: .*s1 \(1/3\): batches \[0\] from their kept series \(analysis rules 1 → "
        + str(C.ANALYSIS_RULES)
        + r"\)",
        said,
    )
    for name in ("points.csv", "replicas.csv"):
        assert cells(out / name) == cells(whole / name), name
    sources = json.loads((out / "merge.json").read_text())["sources"]
    assert [s["tables_without_checksums"] for s in sources] == [[], [0], []]
    edit_table(s1 / "tables" / "batch_000.json", _row0(psi6_mean=lambda v: v * 1.01))
    assert merge_main([str(s0), str(s1), str(s2), "--out", str(tmp_path / "m2")]) == 0  # recomputed, not used
    assert cells(tmp_path / "m2" / "points.csv") == cells(whole / "points.csv")
    edit_table(s1 / "tables" / "batch_000.json", _row0(alpha=lambda v: v * 1.01))
    assert merge_main([str(s0), str(s1), str(s2), "--out", str(tmp_path / "m3")]) == 2
    err = capsys.readouterr().err
    assert re.search(
        r"\(written before tables carried checksums\) row 0 \(.*\) has alpha = .* where its trajectory", err
    )
    data = Path(__file__).resolve().parents[1] / "docs" / "data" / "cpu_short_n36"
    shards = [str(data / "shard_0of2"), str(data / "shard_1of2")]
    assert merge_main([*shards, "--out", str(tmp_path / "repro"), "--set", "analysis.figure=false"]) == 0


def snapshot(d: Path) -> dict[str, bytes] | None:
    """Every file under ``d`` with its bytes (None: no directory)."""
    return (
        {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}
        if d.exists()
        else None
    )


def killed_after(entry, args: list[str], n: int | None) -> tuple[int, bool]:
    """Run a command line's ``entry(args)`` in a forked child, SIGKILLed right after its n-th file operation — an
    atomic file write's rename, a directory's rename, swap or removal, a link made: what makes a write visible
    (None: to its end).  Returns the operations it made and whether it was killed."""
    import os
    import signal

    from warp_pf import merge_output as M

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: count what it makes visible, and die as a kill -9 would
        os.close(r)
        try:
            real = {k: getattr(os, k) for k in ("replace", "rename", "link", "symlink")}
            real.update(rmtree=shutil.rmtree, exchange=M._exchange)

            def counted(name):
                def op(*a, **k):
                    out = real[name](*a, **k)
                    os.write(w, b".")
                    counted.done += 1
                    if counted.done == n:
                        os.kill(os.getpid(), signal.SIGKILL)
                    return out

                return op

            counted.done = 0
            for name in ("replace", "rename", "link", "symlink"):
                setattr(os, name, counted(name))
            shutil.rmtree, M._exchange = counted("rmtree"), counted("exchange")
            os.dup2(os.open(os.devnull, os.O_WRONLY), 2)  # the child's messages are not the test's
            entry(args)
        finally:
            os._exit(0)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    done = b""
    while chunk := os.read(r, 1024):
        done += chunk
    os.close(r)
    return len(done), os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL


def merge_killed_after(args: list[str], n: int | None) -> tuple[int, bool]:
    return killed_after(merge_main, args, n)


def test_a_killed_merge_leaves_the_earlier_merge_or_none_and_a_rerun_finishes_it(shards3, tmp_path):
    """SIGKILL after each write of a merge, and of a re-merge over an earlier one: --out holds the earlier merge
    whole, or nothing (a first merge), or the new merge whole — never a mixture — and rerunning the merge gives the
    new merge and leaves nothing but the lock beside it.  A directory left by an older warp_pf's killed merge
    (config.json and replicas.csv, no merge.json) cannot be told from a user's files: refused, nothing deleted."""
    out = tmp_path / "merged"
    dirs = [*map(str, shards3), "--out", str(out)]
    assert merge_main(dirs) == 0
    old = snapshot(out)
    shutil.rmtree(out)
    assert merge_main([*dirs, *RELABEL]) == 0
    new = snapshot(out)
    assert old != new and {"config.json", "replicas.csv", "points.csv", "merge.json"} <= set(new)
    for earlier in (None, old):
        kills = 0
        while True:
            shutil.rmtree(out, ignore_errors=True)
            if earlier is not None:
                assert merge_main(dirs) == 0
            made, killed = merge_killed_after([*dirs, *RELABEL], kills + 1)
            if not killed:
                break
            kills += 1
            state = snapshot(out)
            assert state == new or (state is None if earlier is None else state == earlier), (kills, state)
            assert merge_main([*dirs, *RELABEL]) == 0
            assert snapshot(out) == new
            assert sorted(p.name for p in tmp_path.glob(".merged.*")) == [".merged.merge-lock"]
        # six files (config, the three tables, their seal, merge.json) and the rename into place; a re-merge swaps
        # it with the earlier one instead (one step) and removes that
        assert kills == (7 if earlier is None else 8), kills
    shutil.rmtree(out)
    out.mkdir()
    for name in ("config.json", "replicas.csv"):
        (out / name).write_bytes(old[name])
    assert merge_main([*dirs, *RELABEL]) == 2
    assert snapshot(out) == {name: old[name] for name in ("config.json", "replicas.csv")}


def test_one_merge_at_a_time_into_an_out_and_none_of_a_shard_a_sweep_holds(shards3, tmp_path, capsys):
    from warp_pf.cli import ResultsLock
    from warp_pf.merge_output import OutPaths

    out = tmp_path / "merged"
    dirs = [*map(str, shards3), "--out", str(out)]
    held = OutPaths(out.resolve()).lock
    with ResultsLock.take(out, held, str, ["python -m warp_pf.merge s0 s1 s2 --out merged"]):
        capsys.readouterr()
        assert merge_main(dirs) == 2
        err = capsys.readouterr().err
        assert re.search(
            rf"--out {out} is in use by another merge \(host .*, pid \d+, started .*: python -m warp_pf.merge s0 s1",
            err,
        )
        assert not out.exists()
    busy = copy_of(shards3[1], tmp_path)
    with ResultsLock.acquire(busy, ["python -m warp_pf.sweep s.toml --shard 1/3"]):
        assert merge_main([str(shards3[0]), str(busy), str(shards3[2]), "--out", str(out)]) == 2
        assert f"{busy}: is in use by a sweep (host" in capsys.readouterr().err
    assert merge_main(dirs) == 0


def test_a_re_merge_leaves_only_its_own_files(shards3, tmp_path, capsys):
    """The figures of an earlier merge go with it; files that are not a merge's are never replaced; a merge's
    output is not a shard."""
    s0, _, s2 = shards3
    out = tmp_path / "merged"
    assert merge_main([*map(str, shards3), "--out", str(out), "--set", "analysis.figure=true"]) == 0
    assert len(pd.read_csv(out / "figures" / "phase_diagram_labels.csv")) == 6
    assert merge_main([str(s0), str(s2), "--out", str(out), "--partial"]) == 3
    assert sorted(p.name for p in out.iterdir()) == [
        "batches.csv",
        "config.json",
        "merge.json",
        "points.csv",
        "replicas.csv",
        "seal.json",
    ]
    assert len(pd.read_csv(out / "points.csv")) == 4
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert merge_main([str(s0), str(s2), "--out", str(out), "--partial"]) == 2
    assert "holds notes.txt, which the earlier merge there did not write" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"
    assert merge_main([str(out), "--out", str(tmp_path / "again")]) == 2
    err = capsys.readouterr().err
    assert f"{out}: is a merge's output, not a shard: merge the shards listed in its merge.json" in err


# ---------------------------------------------------------------------- what a merge or a sweep may write over
def test_a_merge_writes_only_into_a_new_or_empty_out_or_an_earlier_merge_its_merge_json_proves(
    shards3, tmp_path, capsys, monkeypatch
):
    """Anything in --out that no earlier merge's merge.json lists is refused (exit 2, the first such file named)
    before any compute and before any write, the lock file included; nothing in --out is deleted."""
    from warp_pf import merge as M

    dirs = [*map(str, shards3), "--out"]
    computed = []
    monkeypatch.setattr(M, "prepare", lambda *a, **k: computed.append(a) or pytest.fail("computed"))

    def refused(out: Path, what: str) -> None:
        lock = out.parent / f".{out.name}.merge-lock"
        before, entries, locked = snapshot(out), sorted(out.rglob("*")), lock.exists()
        capsys.readouterr()
        assert merge_main([*dirs, str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and what in err, err
        assert snapshot(out) == before and sorted(out.rglob("*")) == entries
        assert not computed and lock.exists() == locked  # refused before the shards are read or the lock taken

    u = tmp_path / "u"  # issue 33's case: merge-named entries only, no merge.json
    (u / "figures").mkdir(parents=True)
    (u / "figures" / "thesis.png").write_bytes(b"my thesis")
    (u / "config.json").write_text("{}")
    refused(u, "--out " + str(u) + ": holds config.json and no merge.json, so it is no earlier merge")
    (u / "config.json").unlink()
    refused(u, "holds figures/thesis.png and no merge.json")
    monkeypatch.undo()
    merged = tmp_path / "merged"
    assert merge_main([*dirs, str(merged), "--set", "analysis.figure=true"]) == 0
    listed = json.loads((merged / "merge.json").read_text())["files"]
    assert listed == sorted(p.relative_to(merged).as_posix() for p in merged.rglob("*") if p.is_file())
    assert "figures/phase_diagram.png" in listed
    monkeypatch.setattr(M, "prepare", lambda *a, **k: computed.append(a) or pytest.fail("computed"))
    (merged / "figures" / "thesis.png").write_bytes(b"my thesis")
    refused(merged, "holds figures/thesis.png, which the earlier merge there did not write")
    (merged / "figures" / "thesis.png").unlink()
    doc = json.loads((merged / "merge.json").read_text())
    del doc["files"]  # a merge of a warp_pf before the list: which of its files are a merge's cannot be told
    (merged / "merge.json").write_text(json.dumps(doc))
    refused(merged, "holds a merge whose merge.json lists no files (written by an older warp_pf, or damaged)")
    (merged / "merge.json").unlink()
    refused(merged, "holds batches.csv and no merge.json")


def test_a_kill_between_the_two_renames_of_a_merge_is_undone_by_the_next_merge_even_a_refused_one(
    shards3, tmp_path, capsys, monkeypatch
):
    """Where the file system has no atomic swap, a re-merge moves the earlier merge aside and renames the new one
    in: killed between the two, the next merge puts the earlier one back before it refuses (or merges)."""
    from warp_pf import merge_output as M

    out = tmp_path / "merged"
    dirs = [*map(str, shards3), "--out", str(out)]
    assert merge_main(dirs) == 0
    old = snapshot(out)
    monkeypatch.setattr(M, "_exchange", lambda a, b: False)
    # six files, the swap tried (there is none here), the earlier merge aside: killed before the rename into place
    assert merge_killed_after([*dirs, *RELABEL], 8) == (8, True)
    assert not out.exists() and snapshot(tmp_path / ".merged.replaced") == old
    capsys.readouterr()
    assert merge_main([str(shards3[0]), str(shards3[2]), "--out", str(out)]) == 2  # refused: a shard missing
    err = capsys.readouterr().err
    assert "the earlier merge is back in place" in err and "missing shard 1/3" in err
    assert snapshot(out) == old and not (tmp_path / ".merged.replaced").exists()
    assert merge_main([*dirs, *RELABEL]) == 0 and snapshot(out) != old


def test_a_sweep_runs_only_in_its_own_results_dir_and_resumes_there_bitwise(whole, tmp_path, capsys, monkeypatch):
    """A directory that is no sweep's (no .lock, warp_pf config.json or batch manifest) or holds a file warp_pf
    does not write there is refused (exit 2, the first such file named) with nothing written or deleted; the
    sweep's own stopped run resumes to the uninterrupted tables, beside what warp_pf's analysis tools add."""
    cfg, out = write(tmp_path, "mine")

    def refused(what: str) -> None:
        before, entries = snapshot(out), sorted(out.rglob("*"))
        capsys.readouterr()
        assert main([str(cfg)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and what in err, err
        assert snapshot(out) == before and sorted(out.rglob("*")) == entries

    (out / "figures").mkdir(parents=True)
    (out / "figures" / "thesis.png").write_bytes(b"my thesis")
    (out / "config.json").write_text("{}")
    refused("holds config.json, and is not a warp_pf RESULTS_DIR (no .lock, config, batch)")
    shutil.rmtree(out)
    stop_after_checks(monkeypatch, 4)
    assert main([str(cfg), "--stop-after", "1000"]) == 4
    monkeypatch.undo()
    bdir = next((out / "batches").glob("batch_*"))
    for mine in (bdir / "notes.txt", out / "figures" / "thesis.png", out / "merge.json"):
        mine.parent.mkdir(exist_ok=True)
        mine.write_text("mine")
        refused(f"holds {mine.relative_to(out).as_posix()}, which a sweep does not write")
        mine.unlink()
    (out / "figures" / "msd.png").write_text("an analysis figure")  # warp_pf.analysis.phase_diagram's
    (out / "hexatic.csv").write_text("a table of warp_pf.analysis.hexatic")
    assert main([str(cfg)]) == 0
    for name in ("points.csv", "replicas.csv"):
        assert cells(out / name) == cells(whole / name), name
    assert (out / "figures" / "msd.png").read_text() == "an analysis figure" and (out / "hexatic.csv").exists()
