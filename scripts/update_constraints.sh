#!/usr/bin/env bash
# Re-resolve the environment deliberately (after a change to pyproject.toml) and rewrite
# constraints.txt from it. Review the diff before committing: every version change can change
# results (see README, "Reproducibility").
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
python3 -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install -q --upgrade pip setuptools wheel
"$tmp/venv/bin/python" -m pip install -q "torch==${TORCH_VERSION:-2.13.0}"
"$tmp/venv/bin/python" -m pip install -q -e ".[dev]"
{
  echo "# Resolved environment: every package scripts/setup.sh installs, pinned (pip constraints)."
  echo "# Regenerate deliberately after changing pyproject.toml: bash scripts/update_constraints.sh"
  echo "# torch is pinned without a local build tag so the CPU wheel (2.13.0+cpu) and the CUDA wheel both satisfy it."
  "$tmp/venv/bin/python" -m pip freeze --exclude-editable | grep -v "^obstacle-waypoints" | sed -E 's/^(torch==[^+]+)\+.*/\1/'
} > constraints.txt
rm -rf "$tmp"
echo "constraints.txt updated: review with git diff constraints.txt"
