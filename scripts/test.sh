#!/usr/bin/env bash
# Fresh machine to passing tests: system packages, a venv (.venv unless one is active),
# the package with its test extras, then the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup-env.sh
python -m pip install -q -e '.[test]'
python -m pytest -q "$@"
