"""A run too short to decide its labels says so (issue 35's acceptance case, ensembles/too_short_n16.toml)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from warp_pf.sweep import main

ENSEMBLE = Path(__file__).resolve().parents[1] / "ensembles" / "too_short_n16.toml"


def test_the_dry_run_warns_that_the_labels_will_likely_be_undecided(tmp_path, capsys):
    assert main([str(ENSEMBLE), "--dry-run", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "what this run can decide:" in out and "D̄_eff: fit window D_r t [0.099, 0.3] of D_r t 0.4" in out
    assert "warning: the D̄_eff fit window starts at D_r t = 0.099, before the persistence time 1/D_r" in out
    assert "warning: |Ψ6| series will span ≈ 0.4 correlation times (< 20)" in out
    assert "warning: method B cannot return SL in this run" in out
    assert not (tmp_path / "out").exists()


@pytest.mark.slow  # ≈ 35 s of simulation on one core
@pytest.mark.parametrize("rule_set", ["authors", "ours"])
def test_a_crystal_run_too_short_reads_undecided_with_its_reasons_not_liquid(tmp_path, capsys, rule_set):
    out = tmp_path / "out"
    assert main([str(ENSEMBLE), "--out", str(out), "--set", f"analysis.rule_set={rule_set}"]) == 0
    printed = capsys.readouterr().out
    p = pd.read_csv(out / "points.csv").iloc[0]
    assert p["psi6_mean"] > 0.8 and p["D_eff"] > 4 * 5e-4  # a crystal whose window D̄_eff says liquid
    assert (p["label_dynamical"], p["label_A"], p["label_B"]) == ("undecided",) * 3
    assert p["why_undecided"].startswith("all labels: MSD not asymptotic over D_r t [0.099, 0.3]")
    assert "undecided: N=16 d=0.1 Pe=2:" in printed and "  - all labels: MSD not asymptotic" in printed
    reps = pd.read_csv(out / "replicas.csv")
    assert (reps["label_dynamical"] == "undecided").all() and reps["why_undecided"].str.len().gt(0).all()
