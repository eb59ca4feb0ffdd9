#!/usr/bin/env bash
# A sweep as a SLURM job array: K independent shard jobs (one GPU each), then one merge job that
# runs once they have all ended.  Each shard is a complete RESULTS_DIR; a shard cut off by its
# --time limit checkpoints before it (--stop-after) and is resumed by submitting again.
#
#   ensembles/slurm_array.sh ensembles/repro_n36.toml 4 results/repro_n36 [extra sbatch options...]
#
# Pick K with `python -m warp_pf.sweep CONFIG --dry-run --for-device H100 --shard-seconds S`, S a bit
# under the partition's time limit.  Environment: WARP_PF_TIME (sbatch --time of a shard, default
# 01:00:00), WARP_PF_PYTHON (default python3: the one with warp_pf installed), WARP_PF_SBATCH and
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
# --stop-after: the time limit less 5 minutes for start-up and the checkpoint
IFS=: read -r h m s <<< "$limit"
secs=$(( 10#$h * 3600 + 10#$m * 60 + 10#${s:-0} - 300 ))
[ "$secs" -gt 60 ] || { echo "WARP_PF_TIME = $limit leaves no time to compute" >&2; exit 2; }
# refuse a bad config or shard count now, not in K failed jobs
"$py" -m warp_pf.sweep "$config" --dry-run --shards "$k" --device cpu >/dev/null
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
