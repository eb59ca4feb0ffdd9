#!/usr/bin/env bash
# Land what a GPU call brought back: every ENSEMBLE_shardIofK.tgz.partNN under DIR (the call's files_at) is
# unpacked to docs/data/ENSEMBLE/shard_IofK when that shard finished (its points.csv exists and no
# batch is left running); an unfinished one goes to .travel/ENSEMBLE_shardIofK, from where the next
# call resumes it (scripts/gpu_session.sh carries it).  results.tgz (bench, tests, logs) goes to
# docs/data/gpu_<date>/.  Then: python -m analysis.reproduction, and commit.
set -euo pipefail
src=${1:?usage: scripts/land_results.sh FILES_AT}
root=$(git rev-parse --show-toplevel)
for t in "$src"/*_shard*of*.tgz.part00; do
  [ -e "$t" ] || continue
  name=$(basename "$t" .tgz.part00); ens=${name%_shard*}; sh=${name##*_shard}
  tmp=$(mktemp -d); cat "$src/$name".tgz.part* | tar xz -C "$tmp"
  if [ -f "$tmp/$name/points.csv" ] && [ ! -d "$tmp/$name/batches" ]; then
    dest="$root/docs/data/$ens/shard_$sh"; rm -rf "$dest"; mkdir -p "$(dirname "$dest")"
    mv "$tmp/$name" "$dest"; echo "landed $name → ${dest#$root/}"
  else
    dest="$root/.travel/$name"; rm -rf "$dest"; mkdir -p "$root/.travel"
    mv "$tmp/$name" "$dest"; echo "unfinished $name → .travel/$name (carry it to resume)"
  fi
  rm -rf "$tmp"
done
if [ -f "$src/results.tgz" ]; then
  dest="$root/docs/data/gpu_$(date -u +%Y%m%d_%H%M)"; mkdir -p "$dest"; tar xzf "$src/results.tgz" -C "$dest"
  echo "logs and benches → ${dest#$root/}"
fi
