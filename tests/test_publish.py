"""A results directory you can publish (issue 33): every row re-derived from its own series, current tables that
cannot pass for older ones, the tables sealed and replaced as one set, and hostile files refused in one line.

Every attack here is made on a copy of the session's tiny RESULTS_DIR (conftest.tiny_results, run once) or on
files alone; no test runs a new sweep but the disk-full one (one batch of 200 steps).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import signal
import sys
from pathlib import Path

import h5py
import pytest

from warp_pf import config as C
from warp_pf import plan as P
from warp_pf.identity import rows_digest, series_digest
from warp_pf.merge import main as merge_main
from warp_pf.published import POINTER, SEAL, SET
from warp_pf.sweep import main as sweep_main
from warp_pf.verify import main as verify_main

from .conftest import TINY_SWEEP
from .test_shards import killed_after

RELABEL = ["--set", "analysis.d_eff_threshold=2e-3"]
NAMES = (*SET, SEAL)


def copy_run(tiny_results, tmp_path: Path, name: str = "res") -> tuple[Path, Path]:
    """A copy of the tiny series RESULTS_DIR (its links kept) and a grid.toml that points the sweep at it."""
    out = tmp_path / name
    shutil.copytree(tiny_results("series"), out, symlinks=True)
    toml = tmp_path / f"{name}.toml"
    toml.write_text(TINY_SWEEP.format(out=out, keep="series"))
    return out, toml


def one_line_error(capsys, code: int, got: int, *want: str) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if not line.startswith("Warp CUDA warning")]
    assert got == code, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for w in want:
        assert re.search(w, lines[0]), (w, lines[0])
    return lines[0]


def edit_table(path: Path, edit, reseal: bool = False) -> None:
    doc = json.loads(path.read_text())
    edit(doc)
    if reseal:  # as a careful forger would
        doc["checksums"]["rows"] = rows_digest(doc["rows"])
    path.write_text(json.dumps(doc))


def set_state(out: Path) -> dict[str, bytes | None]:
    """What a reader sees of the published set: each name's bytes (through its link), None where absent."""
    return {n: (out / n).read_bytes() if (out / n).is_file() else None for n in NAMES}


# ---------------------------------------------------------------------- a table that cannot pass for an older one
def test_a_current_table_stripped_of_its_checksums_is_refused(tiny_results, tmp_path, capsys):
    """Stripping `checksums` (and `format`, and the rules' record) never makes a current table an older one; a
    truly older table (none of the three) is checked against its trajectory and merges; stdout and stderr say
    the same about what was checked."""
    out, _ = copy_run(tiny_results, tmp_path)
    table = out / "tables" / "batch_000.json"
    pristine = table.read_text()
    cases = [
        (lambda d: d.pop("checksums"), r"is of the current table format \(3\), which always records checksums"),
        (lambda d: (d.pop("checksums"), d.pop("format")), r"records its analysis rules, as only tables with checksums"),
        (lambda d: (d.pop("checksums"), d.update(format=4)), r"is of table format 4, which this warp_pf does not read"),
    ]
    for k, (strip, want) in enumerate(cases):
        table.write_text(pristine)
        edit_table(table, strip)
        capsys.readouterr()
        got = merge_main([str(out), "--out", str(tmp_path / f"m{k}")])
        one_line_error(capsys, 2, got, r"tables/batch_000\.json " + want)
    table.write_text(pristine)  # the truly older format: no format, no checksums, no rules
    edit_table(table, lambda d: (d.pop("checksums"), d.pop("format"), d["analysis"].pop("rules")))
    capsys.readouterr()
    assert merge_main([str(out), "--out", str(tmp_path / "legacy")]) == 0
    said = capsys.readouterr()
    assert "batches [0]: written before tables carried checksums: rows match their trajectory's parameters" in said.out
    os.unlink(out / "trajectories" / "batch_000.h5")  # now nothing can check it: stdout and stderr agree
    assert merge_main([str(out), "--out", str(tmp_path / "unchecked")]) == 3
    said = capsys.readouterr()
    assert "the trajectory cannot be read: rows unchecked" in said.out
    assert "so its rows are unchecked" in said.err and "rows were checked" not in said.out + said.err


# ---------------------------------------------------------------------- every row re-derived from its series
def _flip_label(doc: dict) -> None:
    row = doc["rows"][1]
    row["label_A"] = "SL" if row["label_A"] != "SL" else "liquid"


FORGERIES = {  # an edit of a table, its rows' checksum made again: what the refusal must name
    "D_eff, checksum made again": (
        lambda d: d["rows"][0].update(D_eff=0.5),
        r"row 0 \(d = 0\.1, Pe = 3, replica 0\) has D_eff = 0\.5 where its kept MSD gives [0-9.e-]+",
    ),
    "label, checksum made again": (_flip_label, r"row 1 \(d = 2, Pe = 3, replica 0\) has label_A = "),
    "D_eff dropped, checksum made again": (
        lambda d: d["rows"][0].pop("D_eff"),
        r"row 0 .* has D_eff = NaN \(missing\)",
    ),
    "fail_step dropped, checksum made again": (
        lambda d: d["rows"][0].pop("fail_step"),
        r"row 0 has no fail_step column",
    ),
}


@pytest.mark.parametrize("forgery", FORGERIES)
def test_a_row_forged_with_its_checksum_made_again_is_caught_by_re_derivation(tiny_results, tmp_path, capsys, forgery):
    """The merge, the sweep's resume and verify each refuse (exit 2) naming the file, the row and the column; the
    sweep writes nothing (a recompute would erase the evidence)."""
    out, toml = copy_run(tiny_results, tmp_path)
    edit, want = FORGERIES[forgery]
    edit_table(out / "tables" / "batch_000.json", edit, reseal=True)
    capsys.readouterr()
    got = merge_main([str(out), "--out", str(tmp_path / "m")])
    one_line_error(capsys, 2, got, rf"^error: {out}: tables/batch_000\.json " + want)
    assert not (tmp_path / "m").exists()
    if "dropped" in forgery and "fail_step" in forgery:
        return  # a table missing a column is damaged, not forged: the sweep recomputes it (test_resume)
    files = lambda: {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"}  # noqa: E731
    before = files()
    got = sweep_main([str(toml)])
    one_line_error(capsys, 2, got, r"tables/batch_000\.json " + want, "the sweep does not recompute over it")
    assert files() == before  # nothing but the lock's holder
    assert verify_main([str(out)]) == 2
    assert re.search(r"differs: .*tables/batch_000\.json " + want, capsys.readouterr().err)


def test_a_series_forged_with_its_checksum_made_again_no_longer_gives_the_table(tiny_results, tmp_path, capsys):
    """|Ψ6| set to 0.2 through h5py with the series checksum recomputed: the table's ⟨|Ψ6|⟩ is not what that
    series gives, so the merge refuses instead of publishing 0.2 (issue 33's attack)."""
    out, _ = copy_run(tiny_results, tmp_path)
    traj, table = out / "trajectories" / "batch_000.h5", out / "tables" / "batch_000.json"
    with h5py.File(traj, "a") as f:
        f["observables/psi6/value"][...] = 0.2
    from warp_pf.h5md import kept_series

    edit_table(table, lambda d: d["checksums"].update(series=series_digest(kept_series(traj))))
    capsys.readouterr()
    got = merge_main([str(out), "--out", str(tmp_path / "m")])
    one_line_error(capsys, 2, got, r"row 0 .* has psi6_mean = 0\.\d{3,} where its kept \|Ψ6\| gives 0\.2")


# ---------------------------------------------------------------------- the seal and verify
def test_the_published_tables_are_sealed_and_verify_checks_them(tiny_results, tmp_path, capsys):
    out, _ = copy_run(tiny_results, tmp_path)
    seal = json.loads((out / SEAL).read_text())
    assert sorted(seal["files"]) == sorted(SET) and seal["code_version"] and seal["analysis"]["rules"]
    for name in SET:
        data = (out / name).read_bytes()
        assert seal["files"][name] == {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    capsys.readouterr()
    assert verify_main([str(out)]) == 0
    said = capsys.readouterr().out
    assert "match seal.json" in said and "rows match their checksums and what their kept series give" in said
    assert "byte for byte" in said and f"verified: {out}" in said
    # an edited cell: the seal disagrees; with the seal made again, the tables made from the rows disagree
    points = out / "points.csv"
    text = points.read_text()
    label = "liquid" if ",solid," in text else "solid"
    points.write_text(re.sub(r",(solid|liquid),", f",{label},", text, count=1))
    assert verify_main([str(out)]) == 2
    err = capsys.readouterr().err
    assert "points.csv differs from what seal.json records" in err and "points.csv row 0 (N = 9, d = 0.1" in err
    data = points.read_bytes()
    seal["files"]["points.csv"] = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (out / SEAL).write_text(json.dumps(seal))
    assert verify_main([str(out)]) == 2
    err = capsys.readouterr().err
    assert "seal.json records" not in err and re.search(r"points\.csv row 0 .* has label_\w+ = '" + label, err)
    points.write_text(text)
    (out / SEAL).unlink()  # a RESULTS_DIR published before the seal: checked, but not all of it
    assert verify_main([str(out)]) == 3
    assert "unchecked: " in capsys.readouterr().err
    # a merge: sealed too, its rows checked against the shards merge.json names (or not, when they are gone)
    merged = tmp_path / "merged"
    assert merge_main([str(out), "--out", str(merged)]) == 0
    assert "seal.json" in json.loads((merged / "merge.json").read_text())["files"]
    capsys.readouterr()
    assert verify_main([str(merged)]) == 0
    assert "byte for byte" in capsys.readouterr().out
    elsewhere = tmp_path / "elsewhere"
    out.rename(elsewhere)
    assert verify_main([str(merged)]) == 3
    assert "the shards" in capsys.readouterr().err
    assert verify_main([str(merged), str(elsewhere)]) == 0


# ---------------------------------------------------------------------- the tables replaced as one set
def sweep_killed_after(args: list[str], n: int) -> bool:
    """The sweep SIGKILLed right after its n-th file operation (test_shards' helper); whether it was killed."""
    return killed_after(sweep_main, args, n)[1]


def as_older_warp_pf(out: Path) -> None:
    """The set as an older warp_pf left it: plain files, no seal, no generations."""
    for name in NAMES:
        data = (out / name).read_bytes() if (out / name).is_file() else None
        if os.path.lexists(out / name):
            os.unlink(out / name)
        if data is not None and name != SEAL:
            (out / name).write_bytes(data)
    for p in out.glob(".published*"):
        shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()


@pytest.mark.parametrize("older", [False, True], ids=["published", "older plain files"])
def test_a_killed_relabelling_leaves_the_old_set_or_the_new(tiny_results, tmp_path, older):
    """SIGKILL after every file operation of a relabelling rerun (`--set analysis.…`): config.json, the three
    tables and the seal are all the old set's or all the new one's — also for a RESULTS_DIR of plain files from an
    older warp_pf, whose files first get a generation of their own — and a rerun after a kill publishes the new
    set and leaves no other generation behind."""
    out, toml = copy_run(tiny_results, tmp_path)
    if older:
        as_older_warp_pf(out)
    start = tmp_path / "start"
    shutil.copytree(out, start, symlinks=True)
    old = set_state(out)
    args = [*RELABEL, "--set", "analysis.figure=false"]  # the figure is drawn after the switch, and is slow
    assert sweep_main([str(toml), *args]) == 0
    new = set_state(out)
    assert old != new and all(new.values()) and b'"d_eff_threshold": 0.002' in new["config.json"]
    assert old["config.json"] != new["config.json"] and old["points.csv"] != new["points.csv"]
    kills = 0
    while True:
        shutil.rmtree(out)
        shutil.copytree(start, out, symlinks=True)
        if not sweep_killed_after([str(toml), *args], kills + 1):
            break
        kills += 1
        assert set_state(out) in (old, new), kills
        if kills % 3 == 1:  # the next run finishes what the kill left (after every third kill: CI time)
            assert sweep_main([str(toml), *args]) == 0
            assert set_state(out) == new, kills
            assert sorted(p.name for p in out.glob(".published*")) == [POINTER, os.readlink(out / POINTER)]
    # versions.json, plan.json; five files of a generation and its switch (an older directory: first its own
    # generation of what it shows, the pointer and a link for each name)
    assert kills >= (20 if older else 9), kills


# ---------------------------------------------------------------------- hostile files
def _run_bounded(fn, args, seconds: int = 60) -> int:
    """``fn(args)``, failed (not hung) if it takes more than ``seconds``."""

    def hung(signum, frame):
        raise AssertionError(f"{args}: still running after {seconds} s (blocked on a FIFO?)")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(seconds)
    try:
        return fn(args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_nesting_fifos_devices_and_symbolic_link_loops_give_one_line_and_exit_2(tiny_results, tmp_path, capsys):
    """In grid.toml, --set, a table, plan.json and config.json, for the sweep and the merge: no traceback
    (RecursionError), no hang (a FIFO), no MemoryError (/dev/zero)."""
    out, toml = copy_run(tiny_results, tmp_path)
    deep = "[" * 5000 + "]" * 5000
    bad = tmp_path / "deep.toml"
    bad.write_text(TINY_SWEEP.format(out=tmp_path / "n", keep="series").replace("replicas = 1", f"replicas = {deep}"))
    capsys.readouterr()
    one_line_error(capsys, 2, sweep_main([str(bad)]), "nested deeper than 32 levels")
    one_line_error(capsys, 2, sweep_main([str(toml), "--set", f"grid.points={deep}"]), "--set .* nested deeper")
    loop = tmp_path / "loop"
    os.symlink(loop, loop)
    one_line_error(capsys, 2, sweep_main([str(toml), "--out", str(loop)]), "is a loop of symbolic links")
    one_line_error(capsys, 2, merge_main([str(loop), "--out", str(tmp_path / "m")]), "is a loop of symbolic links")
    one_line_error(capsys, 2, merge_main([str(out), "--out", str(loop)]), "is a loop of symbolic links")
    table, plan, config = out / "tables" / "batch_000.json", out / "plan.json", out / "config.json"
    saved = {p: p.read_bytes() for p in (table, plan, config)}

    def replaced(path: Path, how) -> None:
        for p, data in saved.items():
            if os.path.lexists(p):
                os.unlink(p)
            p.write_bytes(data)
        os.unlink(path)
        how(path)

    hostile = {
        "nested": lambda p: p.write_text(deep),
        "a FIFO": os.mkfifo,
        "/dev/zero": lambda p: os.symlink("/dev/zero", p),
        "a loop": lambda p: os.symlink(p.name, p),
    }
    said = {
        "nested": "nests arrays or tables deeper than 32 levels",
        "a FIFO": "is a FIFO, not a regular file",
        "/dev/zero": "is a character device, not a regular file",
        "a loop": "is a loop of symbolic links",
    }
    for path in (table, plan, config):
        for what, how in hostile.items():
            replaced(path, how)
            got = _run_bounded(merge_main, [str(out), "--out", str(tmp_path / "m")])
            one_line_error(capsys, 2, got, re.escape(path.name) + ".* " + said[what])
    replaced(config, hostile["nested"])  # and the sweep's own RESULTS_DIR: refused before anything is written
    got = _run_bounded(sweep_main, [str(toml)])
    one_line_error(capsys, 2, got, r"an unreadable config\.json \(nests arrays or tables deeper than 32 levels\)")
    replaced(config, lambda p: p.write_bytes(saved[config]))
    traj = out / "trajectories" / "batch_000.h5"  # a FIFO for a trajectory: reported, not waited for
    traj.unlink()
    os.mkfifo(traj)
    assert _run_bounded(merge_main, [str(out), "--out", str(tmp_path / "m")]) == 3
    assert "batch_000.h5 is a FIFO, not a regular file" in capsys.readouterr().err


def test_a_plan_re_packed_into_other_batches_is_refused(tmp_path):
    """Which replicas share a batch is the packing's, not the user's: a replica moved to another batch of its
    group is refused; a different number of batches (another device's packing) is not."""
    cfg = C.resolve({"system": {"n": 3}, "grid": {"d": [0.1, 2.0], "Pe": [1.0, 3.0], "replicas": 2},
                     "numerics": {"L": 41}, "run": {"device": "cpu", "max_batch": 3}})  # fmt: skip
    batches = P.plan(cfg, "cpu")
    assert len(batches) >= 2 and P.packing_problem(cfg, batches) == ""
    path = tmp_path / "plan.json"
    moved = [b.to_dict() for b in batches]
    moved[0]["d"][-1], moved[1]["d"][0] = moved[1]["d"][0], moved[0]["d"][-1]
    moved[0]["Pe"][-1], moved[1]["Pe"][0] = moved[1]["Pe"][0], moved[0]["Pe"][-1]
    moved[0]["replica"][-1], moved[1]["replica"][0] = moved[1]["replica"][0], moved[0]["replica"][-1]
    moved[0]["seed"][-1], moved[1]["seed"][0] = moved[1]["seed"][0], moved[0]["seed"][-1]
    path.write_text(json.dumps({**P.plan_document(cfg, batches), "batches": moved}))
    stored, why = P.read_plan(path, cfg)
    assert stored is None and "packs batch 0 with other replicas than a packing of this config does" in why
    whole = C.reload({**cfg.raw, "run": {**cfg.raw["run"], "max_batch": 64}})  # a larger device's packing
    one = P.plan(whole, "cpu")
    path.write_text(json.dumps(P.plan_document(cfg, one)))
    assert len(one) < len(batches) and P.read_plan(path, cfg)[0] is not None


def test_a_merge_compares_the_shards_code_version_with_its_own(tiny_results, tmp_path, capsys):
    out, _ = copy_run(tiny_results, tmp_path)
    edit_table(out / "tables" / "batch_000.json", lambda d: d["manifest"].update(code_version="0.0.9"))
    capsys.readouterr()
    got = merge_main([str(out), "--out", str(tmp_path / "m")])
    one_line_error(capsys, 2, got, r"computed by warp_pf '0\.0\.9', and this is warp_pf '\d")


def test_a_merge_says_which_rules_relabel_what(tiny_results, tmp_path, capsys):
    out, _ = copy_run(tiny_results, tmp_path)
    capsys.readouterr()
    assert merge_main([str(out), "--out", str(tmp_path / "m"), *RELABEL]) == 0
    said = capsys.readouterr().out
    want = r"relabelled: .* batches \[0\] from their kept series \(analysis\.d_eff_threshold 0\.0005 → 0\.002"
    assert re.search(want, said), said
    doc = json.loads((tmp_path / "m" / "merge.json").read_text())
    assert doc["sources"][0]["relabelled"] == [{"batches": [0], "changes": {"d_eff_threshold": [0.0005, 0.002]}}]


# ---------------------------------------------------------------------- a full disk
def test_a_full_disk_during_the_trajectory_write_exits_1_without_a_segfault(tmp_path):
    """HDF5 does not survive a failed write (after ENOSPC its close fails and the process segfaults at exit): the
    writer holds the error until HDF5 has closed the file, removes the partial file and raises it, naming the
    file and the free space; the sweep exits 1.  Run in a forked child, so a segfault would show as a signal."""
    toml = tmp_path / "full.toml"
    small = TINY_SWEEP.format(out=tmp_path / "res", keep="series")
    for a, b in (("points = [[0.1, 3.0], [2.0, 3.0]]", "points = [[0.1, 3.0]]"), ("production_steps = 400",
                 "production_steps = 100"), ("sample_every = 50", "sample_every = 10"), ("fields_every = 100",
                 "fields_every = 0"), ("checkpoint_every = 400", "checkpoint_every = 100")):  # fmt: skip
        small = small.replace(a, b)
    toml.write_text(small + "processes = 1\n[analysis]\nfigure = false\n")
    err = tmp_path / "stderr"
    pid = os.fork()
    if pid == 0:
        try:
            real = os.pwrite  # what the trajectory's writer writes with (h5md.ErrorHoldingFile)
            written = {"n": 0}

            def full(fd, data, offset):  # the disk fills 16 KiB into the trajectory
                written["n"] += len(data)
                if written["n"] > 16 << 10:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                return real(fd, data, offset)

            os.pwrite = full
            os.dup2(os.open(err, os.O_WRONLY | os.O_CREAT, 0o644), 2)
            sys.stderr = open(2, "w", buffering=1, closefd=False)  # pytest's capture replaced sys.stderr
            code = sweep_main([str(toml)])
        finally:
            sys.stderr.flush()
            os._exit(locals().get("code", 99))
    _, status = os.waitpid(pid, 0)
    text = err.read_text()
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 1, (status, text)
    traj = tmp_path / "res" / "trajectories" / "batch_000.h5"
    assert re.search(rf"error: no space left on the device writing {re.escape(str(traj))} \([0-9.]+ MiB free", text)
    assert not traj.exists() and not list(traj.parent.glob(".*.tmp")) and "Traceback" not in text
