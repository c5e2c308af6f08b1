#!/usr/bin/env bash
# One command from a fresh clone: set everything up, train a small SCIC-MADDPG run on Predator-Prey with
# 3 predators through the zoo (about 2 to 3 minutes on a 2-core machine), then summarise it: where the model
# and the logs went, the share of SCIC's bonus in the reward, and the greedy return of the final model.
# SKIP_SETUP=1 bash scripts/quickstart.sh skips the set-up (a second run).
set -euo pipefail
cd "$(dirname "$0")/.."
[ "${SKIP_SETUP:-0}" = 1 ] || bash scripts/setup.sh
export SDL_VIDEODRIVER="${SDL_VIDEODRIVER:-dummy}"

ENV=sb3_scic/PredatorPrey3-v0
# The paper's settings (zoo_configs/scic_maddpg.yml) on a quick-start schedule: 20,000 steps instead of 2M,
# a random warm-up of 1,000 steps instead of 25,600, and SCIC's bonus from the 250th update instead of the
# 1,000th, its amortised network training from the first update (lead = warm-up) so that it has learnt the
# scores by then. One update per 25-step episode: 760 updates, the bonus added in the last 510 of them.
QUICK_START=(learning_starts:1000 bonus_warmup_updates:250 amortized_lead_updates:250)

echo "Training SCIC-MADDPG on $ENV for 20,000 steps (progress bar below; one torch thread)"
time .venv/bin/python -m sb3_scic.train --algo scic_maddpg --env "$ENV" -f logs --seed 0 -n 20000 \
    --hyperparams "${QUICK_START[@]}" -tb logs/tensorboard --eval-freq 10000 --eval-episodes 10 --verbose 0 -P

echo
.venv/bin/python -m sb3_scic.quickstart --algo scic_maddpg --env "$ENV" -f logs --episodes 20
