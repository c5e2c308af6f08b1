#!/usr/bin/env bash
# A committed study (docs/experiments.md): a named grid trained from a pinned checkout of one commit (named in
# benchmarks/results/<grid>_grid/PINNED_COMMIT) with its own venv, at low priority, into
# benchmarks/results/<grid>_grid of this checkout. Run it again to continue: finished runs are skipped,
# unfinished ones resume from their checkpoints.
#   bash scripts/study.sh                 # the influence grid, both cores
#   GRID=quick MAX_CONCURRENT=1 bash scripts/study.sh
#   STUDY_RUN=PredatorPrey3_maddpg_seed4 bash scripts/study.sh --seeds 5
#     one run of the grid, outside Ray (scripts/train_study_run.py), for a run no grid command now will start
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
grid="${GRID:-influence}"
out="$root/benchmarks/results/${grid}_grid"
commit=$(tr -d '[:space:]' < "$out/PINNED_COMMIT")
study="${STUDY_CHECKOUT:-$root/../sb3-scic-study-${commit:0:12}}"
if [ ! -d "$study" ]; then
    git worktree add --detach "$study" "$commit"
fi
if [ "$(git -C "$study" rev-parse HEAD)" != "$commit" ]; then
    echo "error: $study is not at the pinned commit $commit" >&2
    exit 2
fi
[ -x "$study/.venv/bin/python" ] || bash "$study/scripts/setup.sh"
cd "$study"
export OMP_NUM_THREADS=1
source "$root/scripts/lower_session_priority.sh"
if [ -n "${STUDY_RUN:-}" ]; then
    exec nice -n 10 .venv/bin/python "$root/scripts/train_study_run.py" "$STUDY_RUN" --grid "$grid" --out "$out" "$@"
fi
exec nice -n 10 .venv/bin/python -m sb3_scic.experiments run --grid "$grid" --out "$out" \
    --max-concurrent "${MAX_CONCURRENT:-2}" "$@"
