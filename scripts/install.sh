#!/usr/bin/env bash
# Create .venv and install acship with its test tools.  torch is pinned to a
# release first so that pip takes a wheel already on disk where there is one
# (and the CPU build on this project's machines) instead of resolving a
# multi-GB CUDA build; elsewhere it is an ordinary PyPI install.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH_SPEC=${ACSHIP_TORCH:-torch==2.13.0}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check "$TORCH_SPEC" 2>&1 | grep -v "^WARNING: Location" || true
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[dev,ray,rl]" 2>&1 | grep -v "^WARNING: Location" || true
.venv/bin/python -c "import acship, torch; print('acship', acship.__version__, 'torch', torch.__version__)"
