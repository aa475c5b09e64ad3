#!/usr/bin/env bash
# The training experiment of docs/results.md, from scratch:
#   3 seeds x {PPO under the certified filter, PPO unfiltered, PPO-Lagrangian unfiltered}
#   x 300k env steps (defaults of hyperparams/*.yml), then the evaluation table (each run
#   with and without the safety: "PPO unfiltered, filtered at deployment" is the
#   unfiltered run evaluated with the filter) and the training curves.
#
#   bash scripts/run_experiment.sh            # runs/ , two trainings at a time
#   RUNS=/tmp/exp JOBS=1 SEEDS="0" bash scripts/run_experiment.sh
#
# A run whose summary.json exists is kept (so an interrupted experiment resumes).
set -euo pipefail
RUNS=${RUNS:-runs}
JOBS=${JOBS:-2}
SEEDS=${SEEDS:-"0 1 2"}
STEPS=${STEPS:-300000}
PY=${PYTHON:-python}
mkdir -p "$RUNS"
jobs_file=$(mktemp)
for s in $SEEDS; do
  for cfg in "ppo --filter:ppo_filter" "ppo --no-filter:ppo_nofilter" "ppo_lag --no-filter:ppo_lag_nofilter"; do
    args=${cfg%%:*}; name=${cfg##*:}_s$s
    if [[ ! -f "$RUNS/$name/summary.json" ]]; then
      echo "$PY train.py --algo $args --seed $s --timesteps $STEPS --no-progress --out $RUNS/$name > $RUNS/$name.log 2>&1" >> "$jobs_file"
    fi
  done
done
echo "$(wc -l < "$jobs_file") training runs to do, $JOBS at a time"
xargs -P "$JOBS" -I{} bash -c '{}' < "$jobs_file"
rm -f "$jobs_file"
runs=()
for s in $SEEDS; do runs+=(--run "$RUNS/ppo_nofilter_s$s"); done
# the unfiltered runs with and without the safety ("filtered at deployment"), beside
# the reference controller, zero and random actions on the same 20 episodes
$PY -m baselines.evaluate --episodes 20 --action-mode task_rates --skip reference_n_task linear \
  "${runs[@]}" --out "$RUNS/deployment" > "$RUNS/deployment.md"
$PY scripts/plot_training.py "$RUNS"/ppo_filter_s* "$RUNS"/ppo_nofilter_s* "$RUNS"/ppo_lag_nofilter_s* \
  --out docs/figures/training_curves.png > "$RUNS/training.md"
$PY scripts/safety_tables.py --doc docs/results.md \
  --markdown training="$RUNS/training.md" --markdown deployment="$RUNS/deployment.md"
