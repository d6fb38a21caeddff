#!/usr/bin/env bash
# Study 4c (issue 14): PPO and SAC (stable-baselines3, the zoo's Pendulum-v1 hyperparameters of
# rl_case{1,2}.toml), residual on the paper's TDC, residual on the best TDC of study 4a
# (best_tdc_case{1,2}.toml, read by this script), and direct; one training seed (0).
# COMMITTED (REDUCED) SIZE: the zoo's budgets (PPO 1e5 env steps on 4 ships, SAC 2e4 on 1), one
# seed, the runs of RUNS below (the mixed-case training of the issue is cut).
# Bigger machine / Ray: SEEDS="0 1 2 3 4", PPO_STEPS=1000000, SAC_STEPS=200000,
# RUNS with every algo x {residual-paper, residual-best, direct} x case {1, 2}; each run is one
# process on one core, so they spread over cores (xargs -P) or Ray tasks independently.
#   bash research/learning/c_train_rl.sh /tmp/learning/rl
set -euo pipefail
OUT=${1:-/tmp/learning/rl}
PY=${PY:-python}
SEEDS=${SEEDS:-0}
PPO_STEPS=${PPO_STEPS:-100000}
SAC_STEPS=${SAC_STEPS:-20000}
# The runs of the committed study (SAC is ~18 min a run here; CUT: sac:best:1 sac:paper:2 sac:paper:1
# ppo:direct:1 and the mixed-case training):
RUNS=${RUNS:-"ppo:best:2 ppo:best:1 sac:best:2 ppo:paper:2 ppo:direct:2 ppo:paper:1"}
STOP_AT=${STOP_AT:-}          # epoch seconds: launch no new run after this (time box)
cd "$(dirname "$0")/../.."
mkdir -p "$OUT"
gains() {  # the best TDC's kp, kd, mbar as --set flags
  $PY - "$1" <<'PYEOF'
import sys, tomllib
c = tomllib.load(open(f"research/learning/best_tdc_case{sys.argv[1]}.toml", "rb"))["controller"]
print(" ".join(f"--set controller.{k}=[{','.join(str(x) for x in c[k])}]" for k in ("kp", "kd", "mbar")))
PYEOF
}
for seed in $SEEDS; do for r in $RUNS; do
  IFS=: read -r algo tdc case <<< "$r"
  name="${algo}_${tdc}_case${case}_s${seed}"
  [ -f "$OUT/$name/model_final.zip" ] && continue
  if [ -n "$STOP_AT" ] && [ "$(date +%s)" -gt "$STOP_AT" ]; then echo "time box: $name not run" >> "$OUT/times.txt"; continue; fi
  mode=residual; extra=""
  [ "$tdc" = direct ] && mode=direct
  [ "$tdc" = best ] && extra=$(gains "$case")
  steps=$PPO_STEPS; [ "$algo" = sac ] && steps=$SAC_STEPS
  t0=$(date +%s)
  # shellcheck disable=SC2086
  $PY -m acship rl train research/learning/rl_case${case}.toml --out "$OUT/$name" --force --no-progress \
      --algo "$algo" --mode "$mode" --steps "$steps" --seed "$seed" $extra
  echo "$name $(( $(date +%s) - t0 )) s ($steps env steps)" >> "$OUT/times.txt"
done; done
