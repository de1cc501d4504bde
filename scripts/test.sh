#!/usr/bin/env bash
# Install everything the tests need (runtime + train + rt + baselines + dev extras, and Debian's
# libLLVM 19 for Sionna RT on CPU) into ./.venv, then run the test suite.
# Extra arguments go to pytest (e.g. scripts/test.sh -k lidar).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh all
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
