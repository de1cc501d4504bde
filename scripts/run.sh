#!/usr/bin/env bash
# The main job, from a fresh clone: install the runtime (no torch, no Sionna) and launch the
# default graph (simulated crossroad LiDAR -> ScaR -> channel model, 18 links, high VTD,
# shipped model), printing a live per-link summary. Ctrl-C stops it. Extra arguments go to
# `somv2v launch` (e.g. scripts/run.sh vtd:=low).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! .venv/bin/python -c "import somv2v, zmq, onnxruntime, embreex" 2>/dev/null; then
    bash scripts/setup.sh
fi
exec .venv/bin/somv2v launch launch/crossroad.yaml "$@"
