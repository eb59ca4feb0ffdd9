"""Nothing lost, reused or silently wrong: SIGKILL at several points, damaged and partial files.

Every resumed sweep must give the tables of an uninterrupted one cell for cell as written
(timing columns aside) and the same trajectories, on the CPU.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from warp_pf import batch as BATCH
from warp_pf import config as C
from warp_pf.plan import plan
from warp_pf.progress import Progress
from warp_pf.sweep import main

from .test_sweep import table_text

pytestmark = pytest.mark.slow  # end-to-end sweeps killed and resumed: the full suite, not the fast subset

ROOT = Path(__file__).resolve().parents[1]

BODY = """
[system]
n = 3
[grid]
d = [0.1, 2.0]
Pe = [1.0, 3.0]
replicas = 1
seed = 11
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = {prod}
sample_every = 50
checkpoint_every = {ck}
fields_every = {fields}
[numerics]
L = 41
[run]
device = "cpu"
max_batch = {max_batch}
output = "{out}"
"""
# one batch of 4 replicas: checkpoints at 200, 300 (relax, equilibrate), segments to 500 and 700
ONE = dict(prod=400, ck=200, fields=200, max_batch=16)
# two batches of 2 replicas, 8 production segments each (for the SIGKILL chain)
TWO = dict(prod=2000, ck=250, fields=0, max_batch=2)


def write(tmp_path: Path, name: str, **kw) -> tuple[Path, Path]:
    out = tmp_path / name
    p = tmp_path / f"{name}.toml"
    p.write_text(BODY.format(out=out, **kw))
    return p, out


def assert_same_results(a: Path, b: Path) -> None:
    for name in ("replicas.csv", "points.csv"):
        assert table_text(a / name) == table_text(b / name), name
    for f in sorted((b / "trajectories").glob("batch_*.h5")):
        with h5py.File(a / "trajectories" / f.name) as fa, h5py.File(f) as fb:
            for key in ("particles/cells/position/value", "particles/cells/theta/value", "observables/psi6/value"):
                assert np.array_equal(fa[key][()], fb[key][()]), (f.name, key)
            assert ("fields" in fa) == ("fields" in fb)
            if "fields" in fb:
                assert np.array_equal(fa["fields/value"][()], fb["fields/value"][()])
                assert np.array_equal(fa["fields/step"][()], fb["fields/step"][()])


@pytest.fixture(scope="module")
def ref_one(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("ref_one")
    cfg, out = write(tmp, "ref", **ONE)
    assert main([str(cfg)]) == 0
    return out


class Stop(Exception):
    pass


def partial_run(cfg_path: Path, stop_step: int, action=None) -> dict:
    """Run batch 0 in this process until its step reaches ``stop_step``, then raise (a crash)."""
    cfg = C.resolve(C.load_toml(cfg_path))
    spec = plan(cfg, "cpu")[0]

    def progress(step):
        if step >= stop_step:
            if action is None:
                raise Stop
            action()

    if action is None:
        with pytest.raises(Stop):
            BATCH.run_batch(cfg, spec, cfg.run.output, "cpu", progress=progress)
    else:
        BATCH.run_batch(cfg, spec, cfg.run.output, "cpu", progress=progress)
    return cfg


def bdir(out: Path) -> Path:
    return out / "batches" / "batch_000"


def test_crash_state_is_what_the_tests_expect(tmp_path):
    cfg, out = write(tmp_path, "res", **ONE)
    partial_run(cfg, 700)
    files = sorted(p.name for p in bdir(out).iterdir())
    assert files == ["ckpt_0.json", "ckpt_0.npz", "ckpt_1.json", "ckpt_1.npz", "manifest.json", "seg_00000.npz"]


@pytest.mark.parametrize(
    "damage,messages",
    [
        (
            "truncate_newest_checkpoint",
            [r"ckpt_0\.npz \(step 500\) is not usable \(contents differ .*checksum", r"older checkpoint ckpt_1\.npz"],
        ),
        ("flip_byte_newest_checkpoint", [r"ckpt_0\.npz \(step 500\) is not usable", r"ckpt_1\.npz \(step 300\)"]),
        ("truncate_segment", [r"the segment seg_00000\.npz it counts is damaged", r"older checkpoint ckpt_1"]),
        ("delete_segment", [r"the segment seg_00000\.npz it counts is missing"]),
        ("both_checkpoints", [r"ckpt_0\.npz .* not usable", r"ckpt_1\.npz .* not usable", r"batch starts over"]),
        ("bad_checkpoint_record", [r"checkpoint generation 0 has no valid record", r"ckpt_1\.npz \(step 300\)"]),
        ("partial_batch_dir", [r"batches/batch_000 is not this batch's \(no manifest \(partly written\)\)"]),
        ("foreign_batch_dir", [r"batches/batch_000 is not this batch's \(seed differs\)"]),
    ],
)
def test_damaged_or_partial_batch_is_reported_and_resumes_to_the_same_tables(
    tmp_path, capsys, ref_one, damage, messages
):
    cfg, out = write(tmp_path, "res", **ONE)
    partial_run(cfg, 700)
    b = bdir(out)
    if damage == "truncate_newest_checkpoint":
        data = (b / "ckpt_0.npz").read_bytes()
        (b / "ckpt_0.npz").write_bytes(data[: len(data) // 2])
    elif damage == "flip_byte_newest_checkpoint":
        data = bytearray((b / "ckpt_0.npz").read_bytes())
        data[len(data) // 2] ^= 0xFF
        (b / "ckpt_0.npz").write_bytes(bytes(data))
    elif damage == "truncate_segment":
        (b / "seg_00000.npz").write_bytes((b / "seg_00000.npz").read_bytes()[:1000])
    elif damage == "delete_segment":
        (b / "seg_00000.npz").unlink()
    elif damage == "both_checkpoints":
        for k in (0, 1):
            (b / f"ckpt_{k}.npz").write_bytes(b"PK\x03\x04 not a zip")
    elif damage == "bad_checkpoint_record":
        (b / "ckpt_0.json").write_text('{"step": 5')
    elif damage == "partial_batch_dir":
        (b / "manifest.json").unlink()
        (b / ".ckpt_0.npz.x1y2.tmp").write_bytes(b"half a checkpoint")
    elif damage == "foreign_batch_dir":
        man = json.loads((b / "manifest.json").read_text())
        man["seed"][0] += 1
        (b / "manifest.json").write_text(json.dumps(man))
    capsys.readouterr()
    assert main([str(cfg)]) == 0
    err = capsys.readouterr().err
    for m in messages:
        assert re.search(m, err), (m, err)
    assert_same_results(out, ref_one)
    assert not (out / "batches").exists()


def test_segment_damaged_while_the_batch_runs_restarts_it(tmp_path, capsys, ref_one):
    cfg, out = write(tmp_path, "res", **ONE)
    hit = []

    def damage():
        seg = bdir(out) / "seg_00000.npz"
        if not hit and seg.exists():
            seg.write_bytes(seg.read_bytes()[:-10])
            hit.append(1)

    partial_run(cfg, 700, damage)  # at the last report, before the batch gathers its segments
    err = capsys.readouterr().err
    assert "production segment seg_00000.npz: contents differ from what was written" in err, err
    assert "the batch starts over" in err
    assert main([str(cfg)]) == 0
    assert_same_results(out, ref_one)


@pytest.mark.parametrize("damage", ["garbage", "other_batch"])
def test_damaged_table_of_a_finished_batch_is_recomputed(tmp_path, capsys, ref_one, damage):
    cfg, out = write(tmp_path, "res", **ONE)
    assert main([str(cfg)]) == 0
    t = out / "tables" / "batch_000.json"
    if damage == "garbage":  # truncated, and random bytes where the rest was
        t.write_bytes(t.read_bytes()[:200] + os.urandom(300))
    else:
        t.write_text(t.read_text().replace('"batch": 0', '"batch": 7', 1))
    capsys.readouterr()
    assert main([str(cfg)]) == 0
    err = capsys.readouterr().err
    assert re.search(r"batch 0: batch_000\.json (is unreadable|belongs to another batch).*: recomputing", err), err
    assert_same_results(out, ref_one)


@pytest.mark.parametrize("damage", ["delete", "truncate", "msd"])
def test_missing_or_damaged_trajectory_is_reported_with_exit_3(tmp_path, capsys, ref_one, damage):
    cfg, out = write(tmp_path, "res", **ONE)
    assert main([str(cfg)]) == 0
    traj = out / "trajectories" / "batch_000.h5"
    if damage == "delete":
        traj.unlink()
    elif damage == "truncate":
        traj.write_bytes(traj.read_bytes()[:5000])
    else:
        with h5py.File(out / "trajectories" / "batch_000.h5", "a") as f:
            del f["observables/msd"]
    capsys.readouterr()
    assert main([str(cfg)]) == 3
    err = capsys.readouterr().err
    what = {
        "delete": "batch_000.h5 is missing",
        "truncate": "trajectory is damaged",
        "msd": "trajectory is damaged.*msd",
    }
    assert re.search(rf"incomplete: .*{what[damage]}.*delete tables/batch_000\.json and rerun", err), err
    assert "exit 3" in err
    assert table_text(out / "points.csv") == table_text(ref_one / "points.csv")  # the tables are still complete


def test_deleted_trajectory_is_rebuilt_from_the_batch_segments(tmp_path, capsys, ref_one, monkeypatch):
    """A kill after the table was written but before the batch directory went: the segments rebuild it."""
    cfg, out = write(tmp_path, "res", **ONE)
    monkeypatch.setattr(BATCH, "_remove_batch_dir", lambda p: None)
    assert main([str(cfg)]) == 0
    monkeypatch.undo()
    assert bdir(out).exists()
    (out / "trajectories" / "batch_000.h5").unlink()
    capsys.readouterr()
    assert main([str(cfg)]) == 0
    assert re.search(r"batch_000\.h5 is missing; .*; rebuilding it from the batch's segments", capsys.readouterr().err)
    assert_same_results(out, ref_one)
    assert not bdir(out).exists()


def _run_cli(cfg: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "warp_pf.sweep", str(cfg)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_sigkill_at_several_points_then_resume_gives_identical_tables(tmp_path, capsys):
    ref_cfg, ref = write(tmp_path, "ref", **TWO)
    cfg, out = write(tmp_path, "res", **TWO)
    stops = [
        "batches/batch_000/ckpt_0.json",  # end of relaxation, during equilibration
        "batches/batch_000/seg_00002.npz",  # production of batch 0
        "tables/batch_000.json",  # batch 0 finished, batch 1 starting
        "batches/batch_001/seg_00003.npz",  # production of batch 1
    ]
    logs = []
    for marker in stops:
        p = _run_cli(cfg)
        t0 = time.time()
        while not (out / marker).exists() and p.poll() is None and time.time() - t0 < 300:
            time.sleep(0.02)
        assert p.poll() is None, f"the run ended before {marker} could be killed: {p.stderr.read()}"
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        logs.append(p.stderr.read())
        assert not (out / "points.csv").exists()
    assert "resuming at step" in logs[1], logs[1]  # batch 0 resumed from its checkpoint
    capsys.readouterr()
    assert main([str(cfg)]) == 0  # resume to the end
    err = capsys.readouterr().err
    # the resumed batch's rate counts only the steps done after the resume
    m = re.search(r"\[batch 1 \(2 of 2[^\]]*\] resuming at step (\d+)/2300", err)
    assert m and int(m.group(1)) >= 300, err
    rate = re.search(r"\[batch 1 \(2 of 2[^\]]*\] step 2300/2300 \S+ steps/s (\S+) site-upd/s", err)
    assert rate and float(rate.group(1)) < 1e9, err
    assert main([str(ref_cfg)]) == 0  # uninterrupted
    assert_same_results(out, ref)
    # and a rerun of the finished sweep rewrites identical tables
    before = [table_text(out / n) for n in ("replicas.csv", "points.csv")]
    assert main([str(cfg)]) == 0
    assert [table_text(out / n) for n in ("replicas.csv", "points.csv")] == before


def test_progress_rate_and_eta_count_only_this_process():
    t = [100.0]
    buf = io.StringIO()
    # (the first line's load and corrected estimate: tests/test_estimates.py)
    bar = Progress(10_000, 1000, "b", stream=buf, tty=False, interval=0.0, clock=lambda: t[0], first_after=1e9)
    bar(6000)  # resumed at step 6000
    t[0] = 102.0
    bar(6500)
    t[0] = 104.0
    bar(7000)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "[b] resuming at step 6000/10000"
    assert lines[1] == "[b] step 6500/10000 250.0 steps/s 2.50e+05 site-upd/s ETA 14 s"
    assert lines[2] == "[b] step 7000/10000 250.0 steps/s 2.50e+05 site-upd/s ETA 12 s"


def test_a_second_sweep_while_one_runs_is_refused_and_the_first_finishes(tmp_path, capsys, ref_one):
    cfg, out = write(tmp_path, "res", **ONE)
    p = _run_cli(cfg)
    t0 = time.time()
    while not (out / "batches" / "batch_000" / "manifest.json").exists() and p.poll() is None:
        assert time.time() - t0 < 300
        time.sleep(0.02)
    assert main([str(cfg)]) == 2
    err = capsys.readouterr().err
    assert re.search(rf"in use by another sweep \(host .*, pid {p.pid}, started .*res\.toml\)", err), err
    assert p.wait(timeout=300) == 0, p.stderr.read()
    assert_same_results(out, ref_one)


def _finished_copy(ref: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the finished reference run under its own config (run.output is not part of what is simulated)."""
    cfg, out = write(tmp_path, "res", **ONE)
    shutil.copytree(ref, out)
    return cfg, out


def _edit_rows(table: Path, edit, reseal: bool) -> None:
    from warp_pf.identity import rows_digest

    doc = json.loads(table.read_text())
    edit(doc["rows"])
    if reseal:
        doc["checksums"]["rows"] = rows_digest(doc["rows"])
    elif "checksums" in doc and reseal is None:  # as a warp_pf without checksums wrote it: no format, no rules
        del doc["checksums"], doc["format"], doc["analysis"]["rules"]
    table.write_text(json.dumps(doc))


@pytest.mark.parametrize(
    "edit,reseal,message",
    [
        ("D_eff", False, r"batch_000\.json has rows that differ from what was written \(checksum mismatch"),
        ("Pe", True, r"batch_000\.json row 1 has Pe = 3\.5 where its plan has 3\.0"),
        # an older table's analysis columns are recomputed under today's rules (not compared); its parameters are
        ("alpha", None, r"batch_000\.json \(written before tables carried checksums\) row 1 .* has alpha = "),
    ],
    ids=["number edited", "Pe edited, checksum made again", "parameter edited in a table without checksums"],
)
def test_a_finished_table_that_is_not_what_its_batch_wrote_is_recomputed(
    tmp_path, capsys, ref_one, edit, reseal, message
):
    """An edited number fails the table's checksum; an edited Pe, checksum made again, the plan; an edited row
    of a table without checksums (an older warp_pf's), its trajectory: the batch is recomputed, the tables are
    an uninterrupted run's."""
    cfg, out = _finished_copy(ref_one, tmp_path)
    bump = {"D_eff": lambda v: v * 1.01, "Pe": lambda v: v + 0.5, "alpha": lambda v: v * 1.01}[edit]
    _edit_rows(out / "tables" / "batch_000.json", lambda rows: rows[1].update({edit: bump(rows[1][edit])}), reseal)
    capsys.readouterr()
    assert main([str(cfg)]) == 0
    err = capsys.readouterr().err
    assert re.search(message + r".*: recomputing the batch", err), err
    assert_same_results(out, ref_one)


def test_an_edited_plan_is_packed_again_and_a_table_without_checksums_is_reused(tmp_path, capsys, ref_one):
    """plan.json with a seed that is not its task's is not used (the batches are packed again, the finished
    tables that match are kept); a finished table of an older warp_pf that agrees with its trajectory is reused."""
    cfg, out = _finished_copy(ref_one, tmp_path)
    plan_doc = json.loads((out / "plan.json").read_text())
    plan_doc["batches"][0]["seed"][2] += 1
    (out / "plan.json").write_text(json.dumps(plan_doc))
    _edit_rows(out / "tables" / "batch_000.json", lambda rows: None, None)
    capsys.readouterr()
    assert main([str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "plan.json gives batch 0's replica (d = 2, Pe = 1, #0) a seed that is not its task's: packing" in err, err
    assert "batch 0: batch_000.json was written before tables carried checksums: its rows agree with its" in err
    assert "recomputing" not in err and "[batch" not in err  # nothing was simulated
    assert_same_results(out, ref_one)
    assert json.loads((out / "plan.json").read_text()) != plan_doc
