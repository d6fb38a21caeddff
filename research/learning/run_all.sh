#!/usr/bin/env bash
# Study 4, end to end at the committed sizes: 4a grids -> best TDC -> 4c RL training (two
# streams side by side, PPO and SAC, one core each) -> 4b AC-TDC training (fused kernel: seconds a
# config) -> held-out evaluation (two processes) -> seeds 1, 2 of the closest 4c contenders and their
# evaluation -> tables, figures and the README's generated blocks.  Run folders under OUT; finished
# runs are kept (rerun-safe).  About 80 minutes on the shared 2-core CPU (README, Commands).
#   PY=.venv/bin/python bash research/learning/run_all.sh /tmp/learning
# Measured on the shared 2-core dev CPU (other jobs beside it): research/learning/README.md, Commands.
set -euo pipefail
OUT=${1:-/tmp/learning}
PY=${PY:-python}
export PY
cd "$(dirname "$0")/../.."
mkdir -p "$OUT"
for c in 1 2; do
  $PY -m acship sweep research/learning/a_tdc_grid_case$c.toml --out "$OUT/a_case$c" --resume ${SWEEP_FLAGS:-}
done
$PY research/learning/tune_tdc.py "$OUT"
runs() { for t in best paper direct; do for c in 1 2 mixed; do printf '%s ' "$1:$t:$c"; done; done; }
RUNS="$(runs ppo)" bash research/learning/c_train_rl.sh "$OUT/rl" > "$OUT/rl_ppo.log" 2>&1 &
RUNS="$(runs sac)" bash research/learning/c_train_rl.sh "$OUT/rl" > "$OUT/rl_sac.log" 2>&1
wait
bash research/learning/b_train_actdc.sh "$OUT/b" > "$OUT/b.log" 2>&1
EV=(--out "$OUT/eval" --b "$OUT/b" --rl "$OUT/rl")
$PY research/learning/evaluate.py rl "${EV[@]}" > "$OUT/eval_rl.log" 2>&1 &
$PY research/learning/evaluate.py tdc b d --d-cases 2 1 "${EV[@]}" > "$OUT/eval_tdc_b_d.log" 2>&1
wait
# training seeds 1, 2 for the closest contenders of seed 0: every residual on the best TDC (the only runs
# within 16% of it on both cases; the others are 86% or more behind), then their evaluation
SEEDS="1 2" RUNS="$(for c in 1 2 mixed; do printf 'sac:best:%s ' $c; done)" \
  bash research/learning/c_train_rl.sh "$OUT/rl" >> "$OUT/rl_sac.log" 2>&1 &
SEEDS="1 2" RUNS="$(for c in 1 2 mixed; do printf 'ppo:best:%s ' $c; done)" \
  bash research/learning/c_train_rl.sh "$OUT/rl" >> "$OUT/rl_ppo.log" 2>&1
wait
$PY research/learning/evaluate.py rl "${EV[@]}" >> "$OUT/eval_rl.log" 2>&1
$PY research/learning/analyse.py --eval "$OUT/eval" --b "$OUT/b" --rl "$OUT/rl"
