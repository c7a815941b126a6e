#!/usr/bin/env bash
# Fresh machine to passing tests: system packages, a venv (.venv unless one is active),
# the package with its test extras, the lint (ruff, [tool.ruff] in pyproject.toml), then
# the whole test suite; a lint finding stops it before the tests (exit 1).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup-env.sh
python -m pip install -q -e '.[test]'
python -m ruff check .
python -m pytest -q "$@"
