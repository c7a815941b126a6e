#!/usr/bin/env bash
# Fresh machine to the paper's results: a venv (.venv unless one is active), the package,
# then `formation run paper` (builds the FMUs and the .ssp, runs 0-20 s, writes results/paper/).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup-env.sh
python -m pip install -q -e .
formation run paper "$@"
