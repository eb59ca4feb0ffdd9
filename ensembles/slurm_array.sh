#!/usr/bin/env bash
# A sweep as a SLURM job array: K independent shard jobs (one GPU each), then one merge job that
# runs once they have all ended.  Each shard is a complete RESULTS_DIR; a shard cut off by its
# --time limit checkpoints before it (--stop-after) and is resumed by submitting again.
#
#   ensembles/slurm_array.sh ensembles/repro_n36.toml 4 results/repro_n36 [extra sbatch options...]
#
# Pick K with `python -m warp_pf.sweep CONFIG --dry-run --for-device H100 --shard-seconds S`, S a bit
# under the partition's time limit.  Environment: WARP_PF_TIME (sbatch --time of a shard in SLURM's
# format — M, M:S, H:M:S, D-H, D-H:M, D-H:M:S — default 01:00:00), WARP_PF_PYTHON (default python3: the one with warp_pf installed), WARP_PF_SBATCH and
# WARP_PF_SRUN (default sbatch, srun; the tests replace them), WARP_PF_DEVICE (default cuda).  Prints
# the two job ids.  The merge job runs after the shards whatever their outcome (afterany): a shard that
# did not finish makes it refuse, naming that shard; resubmit the array (finished shards are kept) and
# the merge.
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: $0 CONFIG K RESULTS_ROOT [sbatch options...]" >&2; exit 2; }
config=$1 k=$2 root=$3; shift 3
[[ $k =~ ^[1-9][0-9]*$ ]] || { echo "K = '$k': expected a positive integer" >&2; exit 2; }
[ -f "$config" ] || { echo "$config: no such file" >&2; exit 2; }
py=${WARP_PF_PYTHON:-python3} sbatch=${WARP_PF_SBATCH:-sbatch} srun=${WARP_PF_SRUN:-srun}
limit=${WARP_PF_TIME:-01:00:00} device=${WARP_PF_DEVICE:-cuda}
# --stop-after: the time limit less 5 minutes for start-up and the checkpoint.  SLURM's formats:
# M, M:S, H:M:S, D-H, D-H:M, D-H:M:S
slurm_seconds() {
  local t=$1 d=0 a b c
  [[ $t =~ ^([0-9]+-)?[0-9]+(:[0-9]+){0,2}$ ]] || return 1
  if [[ $t == *-* ]]; then
    d=${t%%-*}; t=${t#*-}; IFS=: read -r a b c <<< "$t"
    echo $(( 10#$d * 86400 + 10#$a * 3600 + 10#${b:-0} * 60 + 10#${c:-0} ))
  else
    IFS=: read -r a b c <<< "$t"
    if [ -z "$b" ]; then echo $(( 10#$a * 60 ))
    elif [ -z "$c" ]; then echo $(( 10#$a * 60 + 10#$b ))
    else echo $(( 10#$a * 3600 + 10#$b * 60 + 10#$c )); fi
  fi
}
total=$(slurm_seconds "$limit") || { echo "WARP_PF_TIME = '$limit': expected SLURM's M, M:S, H:M:S, D-H, D-H:M or D-H:M:S" >&2; exit 2; }
secs=$(( total - 300 ))
[ "$secs" -gt 60 ] || { echo "WARP_PF_TIME = $limit leaves no time to compute (5 minutes go to start-up and the checkpoint)" >&2; exit 2; }
# refuse a bad config or shard count now, not in K failed jobs (against the directory shard 0 will use)
"$py" -m warp_pf.sweep "$config" --dry-run --shards "$k" --device cpu --out "$root/shard_0" >/dev/null
mkdir -p "$root"
shards=$("$sbatch" --parsable --array="0-$((k - 1))" --time="$limit" --gres=gpu:1 --job-name=warp_pf_shard \
  --output="$root/slurm-%A_%a.out" "$@" --wrap \
  "$srun $py -m warp_pf.sweep '$config' --shard \$SLURM_ARRAY_TASK_ID/$k --out '$root'/shard_\$SLURM_ARRAY_TASK_ID \
   --device $device --stop-after $secs")
shards=${shards%%;*}
dirs=$(for ((i = 0; i < k; i++)); do printf "'%s'/shard_%d " "$root" "$i"; done)
merge=$("$sbatch" --parsable --dependency="afterany:$shards" --time=00:30:00 --job-name=warp_pf_merge \
  --output="$root/slurm-merge-%j.out" "$@" --wrap "$py -m warp_pf.merge $dirs --out '$root'/merged")
echo "shards: job array $shards (0-$((k - 1))); merge: job ${merge%%;*} (runs when they have ended)"
