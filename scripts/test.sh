#!/usr/bin/env bash
# Run the default (fast) test suite; slow tests are excluded by pyproject.toml's addopts.
# pytest exits 5 when no test was collected, which must count as a failure: `set -e` keeps it.
set -euo pipefail
cd "$(dirname "$0")/.."
exec .venv/bin/python -m pytest -n 2 -q "$@"
