#!/usr/bin/env bash
# One command from a fresh clone: set everything up, then train a small SCIC-MADDPG run on
# Cooperative Navigation with 3 agents through the zoo, and say where the model and logs went.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER="${SDL_VIDEODRIVER:-dummy}"
# 30k steps with a shorter warm-up than the paper's 25,600 steps, so that a few hundred SCIC updates run.
.venv/bin/python -m sb3_scic.train --algo scic_maddpg --env sb3_scic/Navigation3-v0 -f logs --seed 0 \
    -n 30000 --hyperparams learning_starts:5000 -tb logs/tensorboard --eval-freq 10000 --eval-episodes 10
run_dir=$(ls -d logs/scic_maddpg/sb3_scic-Navigation3-v0_* | sort -t_ -k2 -n | tail -n 1)
echo
echo "Model:       ${run_dir}/sb3_scic-Navigation3-v0.zip"
echo "Best model:  ${run_dir}/best_model.zip (evaluations in ${run_dir}/evaluations.npz)"
echo "Config:      ${run_dir}/sb3_scic-Navigation3-v0/config.yml"
echo "TensorBoard: .venv/bin/tensorboard --logdir logs/tensorboard"
