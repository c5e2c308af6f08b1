#!/usr/bin/env bash
# PMIC release runs (benchmarks/results/pmic_release/README.md) to 2M env steps, one after another, resumable: each
# run checkpoints every 250k steps (the release's fifth change, PMIC_CHECKPOINT) and is stopped at its first
# progress line past 2M (the release itself runs to 4M). Run it again with the same items after an interruption:
# finished runs (a .done marker) are skipped, the others resume from their checkpoints.
#   RELEASE=/work/scratch/pmic_release_ckpt RELEASE_PYTHON=/work/scratch/pmic_venv/bin/python \
#   RUNS=/work/scratch/release_ckpt LOGS=/work/scratch/release_logs \
#     bash scripts/pmic_release_queue.sh release_pmic_seed2:0.01:0.1:2 release_maddpg_seed3:0.0:0.0:3
# Each item is NAME:MAX_ADV_C:MIN_ADV_C:SEED (plain MADDPG: both coefficients 0).
set -u
here="$(cd "$(dirname "$0")" && pwd)"
release="${RELEASE:-/work/scratch/pmic_release_ckpt}"
python="${RELEASE_PYTHON:-/work/scratch/pmic_venv/bin/python}"
runs="${RUNS:-/work/scratch/release_ckpt}"
logs="${LOGS:-/work/scratch/release_logs}"
mkdir -p "$runs" "$logs"
cd "$release"
export OMP_NUM_THREADS=1 PMIC_CHECKPOINT_EVERY=250000
source "$here/lower_session_priority.sh"
for item in "$@"; do
  IFS=: read -r name max_c min_c seed <<< "$item"
  [ -f "$runs/$name.done" ] && continue
  log="$logs/$name.log"
  echo "[$(date -Is)] start $name" >> "$log"
  PMIC_CHECKPOINT="$runs/$name.pkl" "$python" -u run_maxminMADDPG.py --MI_update_freq=1 --min_adv_c="$min_c" \
    --max_adv_c="$max_c" --env_name=simple_tag_coop_partial_obs_3_agents --policy_name=MA_MINE_DDPG --seed="$seed" \
    --gpu-no=-1 >> "$log" 2>&1 &
  pid=$!
  while kill -0 "$pid" 2>/dev/null; do
    sleep 30
    steps=$(grep -o 'Total T: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*$')
    if [ "${steps:-0}" -ge 2025000 ]; then
      kill "$pid"; wait "$pid" 2>/dev/null
      touch "$runs/$name.done"; rm -f "$runs/$name.pkl"
      echo "[$(date -Is)] stopped $name at Total T: $steps" >> "$log"
    fi
  done
done
