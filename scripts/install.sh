#!/usr/bin/env bash
# Create .venv and install acship with its test tools.  torch is pinned to a
# release first so that pip takes a wheel already on disk where there is one
# (and the CPU build on this project's machines) instead of resolving a
# multi-GB CUDA build; elsewhere it is an ordinary PyPI install.
# Each step says what it does on stderr (the whole install takes about 100 s).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH_SPEC=${ACSHIP_TORCH:-torch==2.13.0}
step() { echo "install.sh: $*" >&2; }
if [ ! -x .venv/bin/python ]; then
  step "[1/5] creating the virtual environment .venv with $PY"
  "$PY" -m venv .venv
else
  step "[1/5] using the existing virtual environment .venv"
fi
step "[2/5] installing $TORCH_SPEC (the longest step: a large wheel, unless pip has it already)"
.venv/bin/python -m pip install -q --disable-pip-version-check "$TORCH_SPEC" 2>&1 | grep -v "^WARNING: Location" || true
step "[3/5] installing acship (editable) with its dev, ray, rl, qp, mpc and tune extras: numpy, matplotlib, tensorboard, pytest, ray, gymnasium, stable-baselines3, osqp, casadi, optuna ..."
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[dev,ray,rl,qp,mpc,tune]" 2>&1 | grep -v "^WARNING: Location" || true
step "[4/5] checking the install"
.venv/bin/python -c "import acship, torch; print('acship', acship.__version__, 'torch', torch.__version__)"
step "[5/5] building the fused C++ kernel into its cache (about 15 s; runs fall back to the eager engine where it cannot be built)"
.venv/bin/python -c "from acship.fused.build import build, build_summary; lib = build(); print(build_summary(lib) if lib else 'the fused kernel: not built (see the warning above)')"
step "done: run .venv/bin/acship --help (or source .venv/bin/activate, then acship --help)"
