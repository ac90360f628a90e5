#!/usr/bin/env bash
# Install everything (idempotent) and run the whole pipeline on the embedded default
# (procedural scenes, no download, no API key).  Extra arguments go to `dvc repro`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
export MLFLOW_TRACKING_URI="${MLFLOW_TRACKING_URI:-sqlite:///$PWD/mlflow.db}"
dvc repro "$@"
