#!/usr/bin/env bash
# Study 4b: the paper's AC-TDC trained over 20 episodes (acship train: each episode a
# fresh run of 32 ships with its own noise stream, weights and the D28 schedule carried over),
# training seed 0, under D16 own/applied x D17 inverse/mbar on both cases; evaluated by evaluate.py b.
# COMMITTED SIZE: all eight configs (case 1, 2 x D16 own, applied x D17 inverse, mbar), 20 full 30 s
# episodes of 32 ships each (times: research/learning/README.md, Commands).  Bigger machine / Ray:
# EPISODES=50 and training seeds 0-4 (SEED=...), one config per core (the runs are independent:
# `xargs -P` over CONFIGS, or one Ray task each).
#   bash research/learning/b_train_actdc.sh /tmp/learning/b
set -euo pipefail
OUT=${1:-/tmp/learning/b}
EPISODES=${EPISODES:-20}
DURATION=${DURATION:-30}
ALL=""
for c in 1 2; do for t in own applied; do for g in inverse mbar; do ALL="$ALL $c:$t:$g"; done; done; done
CONFIGS=${CONFIGS:-$ALL}
PY=${PY:-python}
cd "$(dirname "$0")/../.."
mkdir -p "$OUT"
for c in $CONFIGS; do
  IFS=: read -r case tde gain <<< "$c"
  name="case${case}_${tde}_${gain}"
  [ -f "$OUT/$name/checkpoints/final.pt" ] && continue
  t0=$(date +%s)
  $PY -m acship train research/configs/case${case}_actdc.toml --out "$OUT/$name" --force --no-progress \
      --episodes "$EPISODES" --batch 32 --seed 0 --set sim.duration="$DURATION" \
      --set controller.tde_recursion="$tde" --set controller.learner.gain="$gain" --set record.trajectories=false
  echo "$name $(( $(date +%s) - t0 )) s ($EPISODES x ${DURATION} s, 32 ships)" >> "$OUT/times.txt"
done
