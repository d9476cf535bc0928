#!/usr/bin/env bash
# Install everything the test suite needs on a fresh machine, then run it.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq chromium chromium-driver >/dev/null
  else
    echo "note: chromium/chromedriver missing and not root: browser tests will be skipped" >&2
  fi
fi
# the install (torch's CUDA build among it) takes about 9 GB: say so before pip runs out of room
free_kb=$(df -Pk . | awk 'NR==2 {print $4}')
if [ "${free_kb:-0}" -lt $((10 * 1024 * 1024)) ]; then
  echo "note: $((free_kb / 1024 / 1024)) GB free here; the install needs about 9 GB" >&2
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -e '.[test,ros2,train,ray]'
# the Blender validation set (uivnav dataset --blender): bpy declares numpy<2 but runs on
# numpy 2, so it goes in without its dependencies (docs/perception/README.md)
.venv/bin/pip install -q --no-deps bpy==5.0.1
.venv/bin/ruff check src tests
.venv/bin/ruff format --check src tests
.venv/bin/lint-imports  # the layer contracts in pyproject.toml
# the docs site builds cleanly (not --quiet: it would hide broken-anchor warnings from --strict)
.venv/bin/mkdocs build --strict -d "$(mktemp -d)"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
.venv/bin/pytest "$@"
