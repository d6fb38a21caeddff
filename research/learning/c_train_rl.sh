#!/usr/bin/env bash
# Study 4c: PPO and SAC (stable-baselines3, rl_case{1,2}.toml: the zoo's Pendulum-v1
# hyperparameters; SAC on 8 ships a step, a documented deviation), residual on the paper's TDC,
# residual on the best TDC of study 4a (rl_best_case{1,2}.toml, written by tune_tdc.py), and direct;
# trained on case 1, case 2, or both mixed (rl_mixed.toml, rl_mixed_best.toml: half the ships on
# each case, one policy).  Run names: <algo>_<paper|best|direct>_<case1|case2|mixed>_s<seed>.
# COMMITTED SIZE: the full matrix {ppo, sac} x {paper, best, direct} x {1, 2, mixed}, training seed 0;
# PPO 1e5 env steps on 4 ships (65-101 s of CPU a run here), SAC 4e4 on 8 ships (84-126 s of CPU;
# research/learning/README.md, "Per-ship results and versions", has the wall times on the shared CPU).
# Extra seeds for the closest contenders: SEEDS="1 2" RUNS="...".  Bigger machine / Ray:
# SEEDS="0 1 2 3 4", PPO_STEPS=1000000, SAC_STEPS=400000; each run is one process on one core, so
# they spread over cores (xargs -P over RUNS x SEEDS) or Ray tasks independently.
#   bash research/learning/c_train_rl.sh /tmp/learning/rl
set -euo pipefail
OUT=${1:-/tmp/learning/rl}
PY=${PY:-python}
SEEDS=${SEEDS:-0}
PPO_STEPS=${PPO_STEPS:-100000}
SAC_STEPS=${SAC_STEPS:-40000}
ALL=""
for a in ppo sac; do for t in best paper direct; do for c in 1 2 mixed; do ALL="$ALL $a:$t:$c"; done; done; done
RUNS=${RUNS:-$ALL}
STOP_AT=${STOP_AT:-}          # epoch seconds: launch no new run after this (time box)
cd "$(dirname "$0")/../.."
mkdir -p "$OUT"
learning_config() {  # tdc (paper | best | direct), case (1 | 2 | mixed) -> the learning config
  local stem=rl_case$2
  [ "$2" = mixed ] && stem=rl_mixed
  if [ "$1" = best ]; then
    if [ "$2" = mixed ]; then stem=rl_mixed_best; else stem=rl_best_case$2; fi
  fi
  echo "research/learning/$stem.toml"
}
for seed in $SEEDS; do for r in $RUNS; do
  IFS=: read -r algo tdc case <<< "$r"
  label=case$case; [ "$case" = mixed ] && label=mixed
  name="${algo}_${tdc}_${label}_s${seed}"
  [ -f "$OUT/$name/model_final.zip" ] && continue
  if [ -n "$STOP_AT" ] && [ "$(date +%s)" -gt "$STOP_AT" ]; then echo "time box: $name not run" >> "$OUT/times.txt"; continue; fi
  mode=residual
  [ "$tdc" = direct ] && mode=direct
  steps=$PPO_STEPS; [ "$algo" = sac ] && steps=$SAC_STEPS
  t0=$(date +%s)
  $PY -m acship rl train "$(learning_config "$tdc" "$case")" --out "$OUT/$name" --force --no-progress \
      --algo "$algo" --mode "$mode" --steps "$steps" --seed "$seed"
  echo "$name $(( $(date +%s) - t0 )) s ($steps env steps)" >> "$OUT/times.txt"
done; done
