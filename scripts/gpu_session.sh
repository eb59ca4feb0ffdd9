#!/usr/bin/env bash
# One device call: unpack Warp (staged by ../shared/device/stage-warp.sh, chunk a copied
# to $HOME/wstage by the previous call), then run the given steps, logging under $OUT.
#   bash scripts/gpu_session.sh bench tests corner ncu accuracy bench_extra sweep
#   bash scripts/gpu_session.sh bench_min tests corner ncu        # ≈ 5 min: what a short lease needs
#   bash scripts/gpu_session.sh shard:repro_n36:0/6:420           # one shard of an ensemble, ≤ 8 min
# Steps: `bench` / `bench_min` (python -m warp_pf.bench, float32/float64, Euler/area-implicit, with the
# per-kernel profile); `tests` (pytest -k cuda: CPU vs CUDA agreement); `corner` (issue 12: the soft,
# fast corner at N = 100 with L = 41 and with numerics.L = auto); `ncu` (Nsight Compute on one launch
# of each step kernel, B = 64); `accuracy` (the accuracy chart on CUDA); `bench_extra` (block sizes,
# B = 432); `baseline` (the bench of an older warp_pf carried in .baseline/, e.g. `git archive REV
# warp_pf analysis | tar x -C .baseline`, on the same card); `sweep` (the demo on CUDA); `margin` (the
# subdomain rule's room at 1e6 steps, scripts/subdomain_margin.py); `daemon:ENS:K:FIRST:BUDGET` and
# `collect:WAIT` (shards in the background across calls, scripts/gpu_daemon.sh).
#
# A lease, call by call (the machine waits only ~30 s between calls; write nothing new in between):
#   1. carry [".devwarp/a"]:  mkdir -p $HOME/wstage && cp .devwarp/a/* $HOME/wstage/
#   2. carry [".devwarp/b"]:  D=$(( $(date +%s) + LEFT )); timeout 330 bash scripts/gpu_session.sh bench_min;
#      bash scripts/gpu_session.sh daemon:repro_n36:6:FIRST:$(( D - $(date +%s) )); timeout 240 bash scripts/gpu_session.sh tests
#      (unpacks Warp first; the bench runs alone on the card, then the daemon starts and the CUDA tests run
#      beside it, so no device second is idle; LEFT = the lease's seconds left less ~150 for the last
#      collect; FIRST = the first shard not yet in docs/data/repro_n36/)
#   3. bash scripts/gpu_session.sh collect:540   … again until "daemon finished"; land each call's files
#   Without the daemon: bash scripts/gpu_session.sh shard:repro_n36:1/6:420 … one shard a call
#   N = 100 named points: shard:repro_n100_points:0/1:480; an unfinished run comes back in parts, lands
#   in .travel/ (scripts/land_results.sh) and resumes in a later call on a machine that already has Warp,
#   carry [".travel/repro_n100_points_shard0of1"] (chunk b and a travelling dir do not fit one call).
# After each call: scripts/land_results.sh FILES_AT, python -m analysis.reproduction, commit.
set -uo pipefail
# Every step writes under $RES; after each step $RES is packed into $OUT/results.tgz (one file
# back, however many a step writes; a call cut short still returns the steps it finished).
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
FINAL_OUT=$OUT; OUT=/tmp/gpu_results; RES=$OUT; mkdir -p "$RES"
if [ ! -d "$HOME/site/warp" ]; then
  mkdir -p "$HOME/site" && cat "$HOME"/wstage/part.* .devwarp/b/part.* | xz -d | tar x -C "$HOME/site" \
    && xz -dc .devwarp/b/clang.xz > "$HOME/site/warp/bin/warp-clang.so" || { echo "warp unpack failed"; exit 3; }
fi
export PYTHONPATH=$HOME/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/warpcache
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
for step in "$@"; do
  echo "== $step ($(date +%T))"
  case $step in
    bench)
      python3 -m warp_pf.bench --B 1 8 64 256 --n 10 --block-dim 128 --profile --json "$OUT/bench_f32.json" 2>&1 | tee "$OUT/bench.log"
      python3 -m warp_pf.bench --B 8 64 256 --n 10 --block-dim 256 --json "$OUT/bench_f32_b256.json" 2>&1 | tee -a "$OUT/bench.log"
      python3 -m warp_pf.bench --B 8 64 256 --n 10 --integrator area_implicit --profile --json "$OUT/bench_implicit.json" 2>&1 | tee -a "$OUT/bench.log"
      python3 -m warp_pf.bench --B 8 64 --n 10 --precision float64 --integrator euler area_implicit --json "$OUT/bench_f64.json" 2>&1 | tee -a "$OUT/bench.log" ;;
    bench_min)
      # the essential rows when device time is short: float32 Euler with the profile, and one row each
      # of area-implicit and float64 at B = 64
      python3 -m warp_pf.bench --B 1 8 64 256 --n 10 --profile --json "$OUT/bench_f32.json" 2>&1 | tee "$OUT/bench.log"
      python3 -m warp_pf.bench --B 64 --n 10 --integrator area_implicit --profile --json "$OUT/bench_implicit.json" 2>&1 | tee -a "$OUT/bench.log"
      python3 -m warp_pf.bench --B 64 --n 10 --precision float64 --json "$OUT/bench_f64.json" 2>&1 | tee -a "$OUT/bench.log"
      # the ensembles' own shapes, alone and as concurrent batches in turns (run.concurrent)
      python3 -m warp_pf.bench --n 6 --B 48 --concurrent 1 2 4 --json "$OUT/bench_conc_n36.json" 2>&1 | tee -a "$OUT/bench.log"
      python3 -m warp_pf.bench --n 10 --B 21 --concurrent 1 2 --json "$OUT/bench_conc_n100.json" 2>&1 | tee -a "$OUT/bench.log" ;;
    bench_extra)
      python3 -m warp_pf.bench --B 8 64 256 --n 10 --block-dim 64 --json "$OUT/bench_blockdim.json" 2>&1 | tee -a "$OUT/bench.log"
      python3 -m warp_pf.bench --B 432 --n 10 --json "$OUT/bench_b432.json" 2>&1 | tee -a "$OUT/bench.log" ;;
    baseline)
      [ -d .baseline/warp_pf ] || { echo "no .baseline/ carried"; continue; }
      (cd .baseline && PYTHONPATH=$HOME/site:$PWD python3 -m warp_pf.bench --B 1 8 64 256 --n 10 --profile \
        --json "$OUT/bench_baseline.json" 2>&1 | tee "$OUT/bench_baseline.log") ;;
    ncu)
      secs="--section SpeedOfLight --section Occupancy --section LaunchStats --section InstructionStats --section ComputeWorkloadAnalysis --section MemoryWorkloadAnalysis"
      bench="python3 -m warp_pf.bench --B 64 --n 10 --steps 4 --relax 0"
      { ncu --clock-control none -k regex:'update_cells' -c 2 $secs $bench --integrator euler
        ncu --clock-control none -k regex:'predict_cells|correct_cells' -c 2 $secs $bench --integrator area_implicit
      } > "$OUT/ncu.txt" 2>&1
      grep -E "^  [a-z_0-9]+.*\(|Registers Per|Achieved Occ|Theoretical Occ|Executed Ipc A|Issue Slots Busy|DRAM Through|Duration|Executed Instructions  |Block Limit Reg" "$OUT/ncu.txt" | head -80 ;;
    tests)
      python3 -m pytest -q tests -p no:cacheprovider -k "cuda or planned_device_memory" 2>&1 | tee "$OUT/pytest_cuda.log" | tail -15 ;;
    accuracy)
      python3 -m analysis.accuracy_speed --device cuda:0 --out /tmp/accuracy 2>&1 | tee "$OUT/accuracy.log" | tail -62
      cp -r /tmp/accuracy "$OUT/" ;;
    corner)
      # issue 12: the soft, fast corner at N = 100 with L = 41 (before) and numerics.L = "auto" (after)
      for L in 41 auto; do
        python3 -m warp_pf.sweep ensembles/corner_soft.toml --device cuda --out /tmp/corner_L$L --set numerics.L=$L 2>&1 \
          | tail -24 | tee -a "$OUT/corner.log"
        for f in replicas points; do [ -f /tmp/corner_L$L/$f.csv ] && cp /tmp/corner_L$L/$f.csv "$OUT/corner_L${L}_$f.csv"; done
      done ;;
    sweep)
      python3 -m warp_pf.sweep ensembles/demo.toml --device cuda --out /tmp/demo 2>&1 | tee "$OUT/sweep.log" | tail -8 ;;
    margin)
      # issue 30 item 4: the subdomain rule's room at 1e6 motile steps near both d·Pe thresholds (≈ 2 min)
      python3 scripts/subdomain_margin.py --steps 1000000 --device cuda:0 --json "$OUT/subdomain_margin.json" 2>&1 \
        | tee "$OUT/subdomain_margin.log" | tail -20 ;;
    shard:*)
      # shard:ENSEMBLE:I/K[:SECONDS] — one shard of ensembles/ENSEMBLE.toml, checkpointed and stopped by
      # --stop-after SECONDS (default 470) if unfinished; it resumes from .travel/NAME when that was carried.
      # The RESULTS_DIR comes back as $OUT/NAME.tgz.partNN (cat them: scripts/land_results.sh does).
      IFS=: read -r _ ens sh secs <<< "$step"; secs=${secs:-470}
      name="${ens}_shard${sh%/*}of${sh#*/}"; dir=/tmp/shards/$name
      mkdir -p /tmp/shards; [ -d "$dir" ] || { [ -d ".travel/$name" ] && cp -a ".travel/$name" "$dir"; }
      timeout -s INT $((secs + 60)) python3 -m warp_pf.sweep "ensembles/$ens.toml" --device cuda --shard "$sh" \
        --out "$dir" --stop-after "$secs" 2>&1 | grep -v "^\[batch" | tee "$OUT/$name.log" | tail -40
      echo "sweep exit ${PIPESTATUS[0]}" | tee -a "$OUT/$name.log"
      # whole, in parts of 15 MB (a file comes back if ≤ 16 MiB; 8 files a call), checkpoints included
      tar czf - -C /tmp/shards "$name" | split -b 15000000 -d - "$FINAL_OUT/$name.tgz.part"
      ls -la "$FINAL_OUT/$name".tgz.part* ;;
    daemon:*)
      # daemon:ENSEMBLE:K:FIRST:BUDGET — shards FIRST…K−1 one after another in the background, for at most
      # BUDGET seconds from now (scripts/gpu_daemon.sh); the call returns at once, `collect:` brings them back
      IFS=: read -r _ ens K first budget <<< "$step"
      rm -f "$HOME/daemon/finished"; mkdir -p "$HOME/daemon"
      setsid nohup bash scripts/gpu_daemon.sh "$ens" "$K" "$first" "$budget" > "$HOME/daemon/daemon.log" 2>&1 < /dev/null &
      sleep 2; cat "$HOME/daemon/daemon.log" ;;
    collect:*)
      # collect:WAIT — wait up to WAIT seconds for the daemon's next finished shard (or its end), then bring back
      # every shard packed and not yet brought (7 files a call at most: results.tgz is the 8th)
      wait_s=${step#collect:}; t_end=$(( $(date +%s) + wait_s )); D=$HOME/daemon
      while [ "$(date +%s)" -lt "$t_end" ] && [ ! -e "$D/finished" ] && ! ls "$D"/done/*.ready >/dev/null 2>&1; do sleep 5; done
      cp "$D/daemon.log" "$OUT/daemon.log" 2>/dev/null; n=0
      for r in "$D"/done/*.ready; do
        [ -e "$r" ] || continue; name=$(basename "$r" .ready)
        parts=("$D/done/$name".tgz.part*); [ $(( n + ${#parts[@]} )) -le 7 ] || break
        mv "${parts[@]}" "$FINAL_OUT/"; cp "$D/done/$name.log" "$OUT/"; rm "$r"; n=$(( n + ${#parts[@]} ))
        echo "collected $name (${#parts[@]} part(s))"
      done
      cat "$D/daemon.log"; [ -e "$D/finished" ] && echo "daemon finished" ;;
    *) echo "unknown step $step" ;;
  esac
  tar czf "$FINAL_OUT/results.tgz" -C "$RES" .
done
