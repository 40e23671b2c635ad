#!/usr/bin/env bash
# Run the whole test suite (sets up the venv first if it is missing or stale).
# Extra arguments go to pytest, e.g. scripts/test.sh -k model -x
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --no-run
exec .venv/bin/python -m pytest "$@"
