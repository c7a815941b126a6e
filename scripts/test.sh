#!/usr/bin/env bash
# Install the package with its test dependencies and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q --upgrade pip
python -m pip install -q -e '.[test]'
python -m pytest -q
