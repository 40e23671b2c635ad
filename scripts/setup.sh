#!/usr/bin/env bash
# Set up pendulum_ros from nothing and run the main job.
#   scripts/setup.sh            venv + pinned packages + package install, then the main job
#   scripts/setup.sh --no-run   the set-up only (scripts/test.sh uses this)
#   scripts/setup.sh --relock   re-resolve requirements.in and rewrite requirements.lock
# Needs python3.11 (or python3 >= 3.10) with venv; reaches only PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PY=${PYTHON:-python3}
RUN=1
RELOCK=0
for arg in "$@"; do
  case "$arg" in
    --no-run) RUN=0 ;;
    --relock) RELOCK=1 ;;
    *) echo "usage: scripts/setup.sh [--no-run] [--relock]" >&2; exit 2 ;;
  esac
done

stamp="$VENV/.pendulum_ros-installed"
want=$(cat requirements.in requirements.lock setup.py setup.cfg package.xml | sha256sum | cut -d' ' -f1)
if [ "$RELOCK" = 1 ] || [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  if [ ! -x "$VENV/bin/python" ]; then
    echo "[setup] creating $VENV"
    "$PY" -m venv "$VENV"
  fi
  if [ "$RELOCK" = 1 ]; then
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    "$VENV/bin/python" -m pip install --quiet -r requirements.in
    { echo "# Pinned versions of every package the set-up installs (pip constraints)."
      echo "# Regenerate: scripts/setup.sh --relock"
      "$VENV/bin/python" -m pip freeze --all | grep -iv '^pendulum' | grep -iE '^(pip|setuptools|wheel)==|==' ; } > requirements.lock.new
    mv requirements.lock.new requirements.lock
  fi
  echo "[setup] installing pinned packages (requirements.lock)"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "$(grep '^pip==' requirements.lock)"
  "$VENV/bin/python" -m pip install --quiet -r requirements.in -c requirements.lock
  echo "[setup] installing pendulum_ros (editable)"
  "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
  want=$(cat requirements.in requirements.lock setup.py setup.cfg package.xml | sha256sum | cut -d' ' -f1)
  echo "$want" > "$stamp"
fi

if [ "$RUN" = 1 ]; then
  export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
  exec "$VENV/bin/python" -m pendulum_ros demo
fi
