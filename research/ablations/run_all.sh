#!/usr/bin/env bash
# The whole ablation set (studies a-i, 74 cells of 32 ships, full 30 s episodes), as one
# command: every sweep file of this folder into OUT/<study>/, two sweeps side by side (one core
# each; the studies with cells the fused kernel cannot run, a and b, start first, since each of
# those cells takes minutes on the eager autograd path while a kernel cell takes about a second).
#   bash research/ablations/run_all.sh runs/ablations          # PY=.venv/bin/python by default
# Measured figures: README.md of this folder, "Rerunning"; PARALLEL=1 runs them one after another.
set -euo pipefail
OUT=${1:-runs/ablations}
PY=${PY:-.venv/bin/python}
PARALLEL=${PARALLEL:-2}
cd "$(dirname "$0")/../.."
mkdir -p "$OUT"
t0=$(date +%s)
ls research/ablations/*.toml | sort | \
  xargs -P "$PARALLEL" -I{} sh -c 'n=$(basename {} .toml); s=$(date +%s);
    '"$PY"' -m acship sweep {} --out '"$OUT"'/$n --jobs 1 --force --no-progress > '"$OUT"'/$n.log 2>&1 || { echo "$n failed: see '"$OUT"'/$n.log" >&2; exit 255; };
    echo "$n $(( $(date +%s) - s )) s" >> '"$OUT"'/times.txt'
echo "all $(ls research/ablations/*.toml | wc -l) sweeps: $(( $(date +%s) - t0 )) s (load average $(cut -d' ' -f1-3 /proc/loadavg))" | tee -a "$OUT/times.txt"
