"""The initial condition (``protocol.start``, issue 35): the relaxed lattice, unchanged and the default, or a
liquid made from it (melted at ``protocol.melt_Pe`` for ``melt_steps``, then quenched), so a point can be
approached by melting and by freezing.

What is checked: the default is the old run bit for bit (the tiny sweep of tests/test_sweep.py, its tables
cell for cell and its config hash); the liquid start's identity, validation, plan and cost; that a liquid
start really starts disordered; that a run resumed mid-melt is the uninterrupted run bit for bit; and that the
committed N = 36 lattice run of docs/data is the earlier short run's beginning bit for bit.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from warp_pf import batch as BATCH
from warp_pf import config as C
from warp_pf.plan import plan
from warp_pf.sweep import main

from .test_sweep import table_text, write

ROOT = Path(__file__).resolve().parents[1]


def _tiny(tmp_path: Path, name: str, protocol: str = "", **kw) -> tuple[Path, Path]:
    """tests/test_sweep.py's tiny sweep (N = 9, relax 200, equilibrate 100, production 400) with extra
    ``[protocol]`` lines."""
    kw.setdefault("extra", "[analysis]\nfigure = false\n")  # the figure is not what these tests are about
    cfg, out = write(tmp_path, name=f"{name}.toml", out=str(tmp_path / name), **kw)
    text = cfg.read_text().replace("[protocol]\n", "[protocol]\n" + protocol, 1)
    cfg.write_text(text)
    return cfg, out


def _series(out: Path, key: str = "observables/psi6/value") -> dict[str, np.ndarray]:
    got = {}
    for f in sorted((out / "trajectories").glob("batch_*.h5")):
        with h5py.File(f) as h:
            got[f.name] = h[key][()]
    return got


# ---------------------------------------------------------------------- the default is the old run
def test_the_default_start_is_the_lattice_bit_for_bit(tmp_path):
    """The tiny sweep with no start key and with ``start = "lattice"`` written out: one config hash (the hash
    of every earlier RESULTS_DIR, whose config.json has no start key), the same tables cell for cell and the
    same series.  The lattice start runs the very loop it ran before (no speed is touched), so equal tables
    here mean unchanged tables of every earlier run."""
    a_cfg, a = _tiny(tmp_path, "default")
    b_cfg, b = _tiny(tmp_path, "lattice", 'start = "lattice"\n')
    assert main([str(a_cfg)]) == 0 and main([str(b_cfg)]) == 0
    ca, cb = (json.loads((o / "config.json").read_text()) for o in (a, b))
    assert ca["protocol"]["start"] == cb["protocol"]["start"] == "lattice"
    ha, hb = (C.reload(c).config_hash for c in (ca, cb))
    new_keys = ("start", "melt_Pe", "melt_steps")
    old = {sec: {k: v for k, v in keys.items() if k not in new_keys} for sec, keys in ca.items()}
    assert ha == hb == C.reload(old).config_hash  # a config.json written before the key existed
    for name in ("replicas.csv", "points.csv"):
        assert table_text(a / name) == table_text(b / name), name
    sa, sb = _series(a), _series(b)
    assert sa.keys() == sb.keys() and all(np.array_equal(sa[k], sb[k]) for k in sa)


# ---------------------------------------------------------------------- identity, validation, plan
BASE = {"grid": {"d": [0.1], "Pe": [2.4]}}


def _sweep(**protocol) -> C.Sweep:
    return C.resolve({**BASE, "protocol": protocol})


def test_the_liquid_start_is_its_own_sweep_and_names_its_melt():
    lattice, liquid = _sweep(), _sweep(start="liquid")
    assert lattice.config_hash == _sweep(start="lattice").config_hash
    assert liquid.config_hash != lattice.config_hash
    # the melt is part of a liquid start's identity even at its defaults, so changing a default later cannot
    # make an old liquid-start RESULTS_DIR look like the new sweep
    key = liquid.simulation_key
    assert key["protocol.start"] == "liquid"
    assert key["protocol.melt_Pe"] == C.SCHEMA["protocol"]["melt_Pe"][1]
    assert key["protocol.melt_steps"] == C.SCHEMA["protocol"]["melt_steps"][1]
    other = {_sweep(start="liquid", melt_Pe=4.0).config_hash, _sweep(start="liquid", melt_steps=1000).config_hash}
    assert len(other | {liquid.config_hash, lattice.config_hash}) == 4
    assert "protocol.start" not in lattice.simulation_key  # the default leaves earlier hashes as they were


def test_the_melt_is_counted_in_every_total():
    lattice, liquid = _sweep(), _sweep(start="liquid")
    M = liquid.protocol.melt_steps
    assert lattice.protocol.melt == 0 and liquid.protocol.melt == M
    assert liquid.protocol.total_steps == lattice.protocol.total_steps + M
    assert liquid.protocol.production_start == lattice.protocol.production_start + M
    R, E = lattice.protocol.relax_steps, lattice.protocol.equilibrate_steps
    assert lattice.protocol.phase_ends == (R, R + E)
    assert liquid.protocol.phase_ends == (R, R + M, R + M + E)
    # the step counter's bound counts the melt too
    long = dict(production_steps=2_146_000_000, sample_every=1000)  # R + E + this fits in 2³¹ − 2, + 1e6 not
    _sweep(**long)
    with pytest.raises(C.ConfigError, match=r"steps in all exceed the step counter"):
        _sweep(start="liquid", melt_steps=1_000_000, **long)


def test_a_liquid_start_sizes_the_subdomain_for_the_melt():
    """Under numerics.L = "auto" a replica's subdomain must hold its cells at the melt's speed too."""
    from warp_pf.params import ModelParams, subdomain_for

    m = ModelParams()
    lattice = C.resolve({"grid": {"d": [2.0], "Pe": [0.5]}})
    liquid = C.resolve({"grid": {"d": [2.0], "Pe": [0.5]}, "protocol": {"start": "liquid"}})
    melt_pe = liquid.protocol.melt_Pe
    assert lattice.L_at(2.0, 0.5) == subdomain_for(m, 2.0, 0.5)
    assert liquid.L_at(2.0, 0.5) == subdomain_for(m, 2.0, max(0.5, melt_pe)) > lattice.L_at(2.0, 0.5)
    assert {b.L for b in plan(liquid, "cpu")} == {liquid.L_at(2.0, 0.5)}
    # a faster point than the melt keeps its own
    fast = C.resolve({"grid": {"d": [0.1], "Pe": [2 * melt_pe]}, "protocol": {"start": "liquid"}})
    assert fast.L_at(0.1, 2 * melt_pe) == subdomain_for(m, 0.1, 2 * melt_pe)


@pytest.mark.parametrize(
    "protocol,message",
    [
        ({"start": "melted"}, r"^protocol\.start = 'melted': allowed values are \['lattice', 'liquid'\]$"),
        ({"start": 1}, r"^protocol\.start = 1: allowed values are \['lattice', 'liquid'\]$"),
        ({"start": "Liquid"}, r"^protocol\.start = 'Liquid': allowed values are \['lattice', 'liquid'\]$"),
        ({"start": "liquid", "melt_Pe": -1.0}, r"^protocol\.melt_Pe = -1\.0 is out of range; allowed \[0, 1000\]"),
        ({"start": "liquid", "melt_steps": 0}, r"^protocol\.melt_steps = 0 is out of range; allowed \[1, "),
        ({"start": "liquid", "melt_steps": 1.5}, r"^protocol\.melt_steps = 1\.5: expected an integer"),
        ({"melt_Pe": 4.0}, r"^protocol\.melt_Pe = 4\.0: the melt is the liquid start's; allowed only with "),
        ({"start": "lattice", "melt_steps": 10}, r"^protocol\.melt_steps = 10: the melt is the liquid start's"),
    ],
)
def test_invalid_start_settings_are_refused_in_one_line(protocol, message):
    with pytest.raises(C.ConfigError) as e:
        _sweep(**protocol)
    assert re.search(message, str(e.value)) and "\n" not in str(e.value), str(e.value)


def test_the_command_line_refuses_a_bad_start_with_one_line_and_exit_2(tmp_path, capsys):
    cfg, out = _tiny(tmp_path, "bad")
    assert main([str(cfg), "--set", "protocol.start=crystal"]) == 2
    err = capsys.readouterr().err
    assert err == "error: protocol.start = 'crystal': allowed values are ['lattice', 'liquid']\n", err
    assert not out.exists()


def test_the_dry_run_counts_the_melt(tmp_path, capsys):
    """The dry run's protocol line names the melt and its cost counts its steps: cell-site updates scale
    with the total steps, relax + melt + equilibrate + production."""
    cfg, _ = _tiny(tmp_path, "dry")
    assert main([str(cfg), "--dry-run"]) == 0
    lattice = capsys.readouterr().out
    assert main([str(cfg), "--dry-run", "--set", "protocol.start=liquid", "--set", "protocol.melt_steps=300"]) == 0
    liquid = capsys.readouterr().out
    assert "melt" not in lattice.split("protocol:")[1].split("\n")[0]
    assert "melt 300 at Pe = " in liquid and "(liquid start)" in liquid

    def updates(txt: str) -> float:
        return float(re.search(r"cost: ([0-9.e+]+) cell-site updates in all", txt).group(1))

    # the tiny sweep: relax 200, equilibrate 100, production 400 → 700 steps, 1000 with the melt
    assert updates(liquid) / updates(lattice) == pytest.approx(1000 / 700, rel=1e-3)


# ---------------------------------------------------------------------- the liquid start is a liquid
@pytest.mark.slow
def test_a_liquid_start_starts_disordered(tmp_path):
    """N = 16 at (d, Pe) = (0.1, 2.4), two replicas, the lattice start and a liquid start with the same seeds
    and no equilibration: the first production frame's |Ψ6|.  The melt is half the default, 2e4 steps (1/D_r)
    at Pe = 6, still past the 0.85/D_r the slower N = 36 replica needed to reach the liquid
    (scripts/melt_protocol.py, docs/choices.md): if it starts a liquid, the default does.

    The relaxed lattice starts at |Ψ6| ≈ 0.98 (16 cells only jittered).  A liquid of N cells has |Ψ6| ~ c/√N,
    c ≈ 1 for uncorrelated bond angles and up to ≈ 3 for the correlated liquid our N = 36 runs show at d = 0.1
    (docs/reproduction.md, the FSS toy's c), i.e. 0.25–0.75 at N = 16: the bound 0.75 is that liquid's
    ceiling, far below the lattice's 0.95."""
    body = (
        "[system]\nn = 4\n[grid]\npoints = [[0.1, 2.4]]\nreplicas = 2\nseed = 35\n"
        "[protocol]\nrelax_steps = 10_000\nequilibrate_steps = 0\nproduction_steps = 800\nsample_every = 100\n"
        "checkpoint_every = 800\n{start}[run]\ndevice = 'cpu'\nkeep = 'series'\noutput = '{out}'\n"
    )
    first = {}
    for start in ('start = "lattice"\n', 'start = "liquid"\nmelt_steps = 20_000\n'):
        name = "liquid" if "liquid" in start else "lattice"
        cfg, out = tmp_path / f"{name}.toml", tmp_path / name
        cfg.write_text(body.format(start=start, out=out))
        assert main([str(cfg)]) == 0
        # the batches of the replicas, in order (one per core under run.processes = "auto")
        first[name] = np.concatenate([v[0] for v in _series(out).values()])
    assert first["lattice"].shape == first["liquid"].shape == (2,)
    assert np.all(first["lattice"] > 0.95), first
    assert np.all(first["liquid"] < 0.75), first


# ---------------------------------------------------------------------- resumed mid-melt
class Stop(Exception):
    pass


# relax 200, melt 300 (checkpoints at 300, 400, 500), equilibrate 100, production 400: a crash at step ≥ 450
# resumes from the checkpoint at 400, in the middle of the melt
MID_MELT = 'start = "liquid"\nmelt_Pe = 6.0\nmelt_steps = 300\n'


@pytest.mark.slow
def test_a_run_resumed_mid_melt_is_the_uninterrupted_run_bit_for_bit(tmp_path, capsys):
    ref_cfg, ref = _tiny(tmp_path, "ref", MID_MELT, replicas=1, ck=100, fields=0)
    assert main([str(ref_cfg)]) == 0
    cfg_path, out = _tiny(tmp_path, "res", MID_MELT, replicas=1, ck=100, fields=0)
    cfg = C.resolve(C.load_toml(cfg_path))
    spec = plan(cfg, "cpu")[0]

    def crash(step):
        if step >= 450:
            raise Stop

    with pytest.raises(Stop):
        BATCH.run_batch(cfg, spec, cfg.run.output, "cpu", progress=crash)
    record = json.loads((out / "batches" / "batch_000" / "ckpt_0.json").read_text())
    record1 = json.loads((out / "batches" / "batch_000" / "ckpt_1.json").read_text())
    assert max(record["step"], record1["step"]) == 400  # the newest checkpoint is mid-melt
    capsys.readouterr()
    assert main([str(cfg_path)]) == 0
    assert "resuming from checkpoint ckpt_" in (err := capsys.readouterr().err) and "(step 400)" in err, err
    for name in ("replicas.csv", "points.csv"):
        assert table_text(ref / name) == table_text(out / name), name
    for key in ("observables/psi6/value", "particles/cells/position/value", "particles/cells/theta/value"):
        a, b = _series(ref, key), _series(out, key)
        assert all(np.array_equal(a[k], b[k]) for k in a), key
    # and the melt happened: the same sweep from the lattice differs (the speeds of the melt moved the cells)
    lat_cfg, lat = _tiny(tmp_path, "lat", "", replicas=1, ck=100, fields=0)
    assert main([str(lat_cfg)]) == 0
    a, b = _series(ref, "particles/cells/position/value"), _series(lat, "particles/cells/position/value")
    assert not all(np.array_equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------------- the report's two sides
def test_the_reproduction_report_sets_the_two_starts_side_by_side(tmp_path):
    """With a melting and a freezing run landed (tiny stand-ins: N = 9, one point, two replicas), the report
    has the section, one row per start with its labels, the difference in standard errors and a verdict."""
    from analysis.reproduction import report

    body = (
        "[system]\nn = 3\n[grid]\npoints = [[0.1, 2.4]]\nreplicas = 2\nseed = 2020\n[protocol]\n{start}"
        "relax_steps = 200\nequilibrate_steps = 100\nproduction_steps = 400\nsample_every = 50\n"
        "checkpoint_every = 200\n[numerics]\nL = 41\n[run]\ndevice = 'cpu'\nkeep = 'series'\noutput = 'unused'\n"
        "[analysis]\nfigure = false\n"
    )
    data = tmp_path / "data"
    for name, start in (("lattice", ""), ("liquid", 'start = "liquid"\nmelt_steps = 300\n')):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(body.format(start=start))
        assert main([str(cfg), "--out", str(data / f"cpu_n36_from_{name}")]) == 0
    text = report(data, tmp_path / "figures")
    part = text.split("## Both sides of the d = 0.1 transition at N = 36: melting and freezing (CPU)")[1]
    part = part.split("\n## ")[0]
    assert "melts at Pe = 6.0 for D_r t = 0.015" in part  # 300 steps × 0.5 × 1e-4
    assert "one sweep but for the start" in part
    rows = [ln for ln in part.splitlines() if ln.startswith("| (0.1, 2.4) | ")]
    assert any("| lattice (melting) |" in r for r in rows)
    assert any("| liquid (freezing): melted at Pe = 6.0 for D_r t = 0.015 |" in r for r in rows)
    assert re.search(r"liquid − lattice = [-+][0-9.e-]+ ± [0-9.e-]+ \([0-9.]+ s\.e\.\)", part), part
    assert "hysteresis" in part


# ---------------------------------------------------------------------- the committed N = 36 pair
DATA = ROOT / "docs" / "data"


def _committed(name: str) -> tuple[np.ndarray, np.ndarray, C.Sweep]:
    """(steps, |Ψ6| (S, B)) of a committed run of docs/data (one batch), and its config."""
    run = DATA / name
    with h5py.File(run / "trajectories" / "batch_000.h5") as h:
        steps, psi6 = h["observables/psi6/step"][()], h["observables/psi6/value"][()]
    return steps, psi6, C.reload(json.loads((run / "config.json").read_text()))


def test_the_committed_melting_run_is_the_short_runs_trajectory():
    """docs/data/cpu_n36_from_lattice has the CPU short run's seeds at (0.1, 2.4) and a shorter equilibration:
    the noise is keyed by the step, so at every step both sampled the two are one trajectory.  |Ψ6| agrees to
    the last bit of float64 (2.2e-16 at scattered samples, the host arithmetic of the observables having
    changed since the short run); a different trajectory would differ by the series' own fluctuations."""
    steps, psi6, cfg = _committed("cpu_n36_from_lattice")
    assert cfg.protocol.start == "lattice"
    short = DATA / "cpu_short_n36" / "shard_0of2"
    with h5py.File(short / "trajectories" / "batch_000.h5") as h:
        s0, v0 = h["observables/psi6/step"][()], h["observables/psi6/value"][()]
        par = {k: h[f"parameters/{k}"][()] for k in ("d", "Pe", "seed")}
    cols = np.flatnonzero(np.isclose(par["d"], 0.1) & np.isclose(par["Pe"], 2.4))
    assert len(cols) == psi6.shape[1] == 3
    common, ia, ib = np.intersect1d(s0, steps, return_indices=True)
    assert common.size == 90  # steps 6.1e4 … 1.5e5
    assert np.abs(v0[ia][:, cols] - psi6[ib]).max() <= 4.5e-16
    assert np.std(np.diff(psi6[:, 0])) > 1e-3  # the series' own fluctuations, far above that


def test_the_committed_freezing_run_started_a_liquid():
    """docs/data/cpu_n36_from_liquid: its first production frame comes after the melt and 1/D_r at Pe = 2.4,
    time enough for a replica to begin ordering again (one is at 0.61), so the bound is on the replicas'
    mean: a liquid's, below the structural threshold 0.5 (at N = 36 a liquid has |Ψ6| ≈ c/√N with c ≤ 3, the
    correlated liquid at d = 0.1 of docs/reproduction.md's FSS toy), while every replica of the melting run
    starts above 0.8; and no freezing replica starts as ordered as any melting one."""
    _, lattice, _ = _committed("cpu_n36_from_lattice")
    _, liquid, cfg = _committed("cpu_n36_from_liquid")
    assert cfg.protocol.start == "liquid" and cfg.protocol.melt == 40_000
    assert np.all(lattice[0] > 0.8), lattice[0]
    assert liquid[0].mean() < 0.5 and liquid[0].max() < lattice[0].min(), (liquid[0], lattice[0])
