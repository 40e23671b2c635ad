#!/usr/bin/env bash
# Run the whole test suite (sets up the venv first if it is missing or stale).
# Extra arguments go to pytest, e.g. scripts/test.sh -k model -x
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --no-run
# keep DDS discovery on this machine (tests also set it for every process they start)
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
exec .venv/bin/python -m pytest "$@"
