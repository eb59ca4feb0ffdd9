#!/usr/bin/env bash
# The long job of a GPU lease, started by `gpu_session.sh daemon:ENSEMBLE:K:FIRST:BUDGET` in a session
# of its own (setsid), so it outlives the call that started it while the machine is held: shards
# FIRST … K−1 of ensembles/ENSEMBLE.toml one after the other, each with --stop-after the time left
# before BUDGET seconds from now (less 45 s to pack), each packed on its end into
# $HOME/daemon/done/NAME.tgz.partNN (15 MB parts) and marked NAME.ready for `collect:` to bring back.
# A shard cut short is packed unfinished (checkpoints included) and lands in .travel/ to resume later.
set -uo pipefail
ens=$1 K=$2 first=$3 budget=$4
D=$HOME/daemon; mkdir -p "$D/done" /tmp/shards
deadline=$(( $(date +%s) + budget ))
for ((i = first; i < K; i++)); do
  left=$(( deadline - $(date +%s) ))
  # a shard needs its start (Warp's kernels are cached by then) and at least one checkpointed segment
  if [ "$left" -lt 150 ]; then echo "stop: ${left} s left before shard $i/$K"; break; fi
  secs=$(( left - 45 ))
  name="${ens}_shard${i}of${K}"; dir=/tmp/shards/$name
  [ -d "$dir" ] || { [ -d ".travel/$name" ] && cp -a ".travel/$name" "$dir"; }
  echo "== $name $(date +%T) --stop-after $secs"
  python3 -m warp_pf.sweep "ensembles/$ens.toml" --device "${GPU_DEVICE:-cuda}" --shard "$i/$K" --out "$dir" \
    --stop-after "$secs" 2>&1 | grep -v "^\[batch" > "$D/$name.log"
  echo "sweep exit ${PIPESTATUS[0]} $(date +%T)" | tee -a "$D/$name.log"
  tar czf - -C /tmp/shards "$name" | split -b 15000000 -d - "$D/done/$name.tgz.part"
  cp "$D/$name.log" "$D/done/$name.log"; touch "$D/done/$name.ready"
done
touch "$D/finished"
