#!/usr/bin/env bash
# One arm of the issue-10 experiments: train a ScaR recipe, then score it on the held-out
# validation scenes only (the split a choice may be made on), as docs/scar/README.md's arms are:
#   1. recall at 0.5 / 1 / 2 % false alarms (benchmarks/scar_roc.py);
#   2. ONNX export, its occupancy cut set at 1 % false alarms on held-out validation;
#   3. P_reg and where it goes, per VTD (benchmarks/scar_preg_budget.py).
# The test split is not touched: it is scored once, for a model that is shipped.
#
#   scripts/scar_arm.sh RUN DATA OUT -- TRAIN OPTIONS...
#   e.g. scripts/scar_arm.sh runs/plus-16-s1 data-plus docs/scar/layouts -- --variant w8-d10-skip \
#        --layers specular,specular2,sbr_wide_fast,antennas,excess --target count --head occ-count \
#        --occ-loss bce --augment --epochs 16 --threads 2 --seed 1
#
# The arm's model is exported unrounded: its P_reg is the head's raw counts, "rounded counts" is what
# `somv2v export MODEL.onnx --out MODEL.onnx --round-counts` would score (the shipped models are rounded).
# Resumable: training resumes from RUN/last.pt (somv2v train --resume), and a step whose output
# exists is skipped. Writes OUT/NAME_{history,roc_val,budget_val}.json (NAME: RUN's basename).
# Env: PY (python), SOMV2V (somv2v), THREADS (evaluation threads, 2).
set -euo pipefail
RUN=${1:?usage: scripts/scar_arm.sh RUN DATA OUT -- TRAIN OPTIONS...}
DATA=${2:?usage: scripts/scar_arm.sh RUN DATA OUT -- TRAIN OPTIONS...}
OUT=${3:?usage: scripts/scar_arm.sh RUN DATA OUT -- TRAIN OPTIONS...}
shift 3
[ "${1:-}" = "--" ] && shift
PY=${PY:-python}
SOMV2V=${SOMV2V:-somv2v}
THREADS=${THREADS:-2}
NAME=$(basename "$RUN")
mkdir -p "$RUN" "$OUT"

if [ ! -f "$RUN/done" ]; then
  resume=()
  [ -f "$RUN/last.pt" ] && resume=(--resume)
  "$SOMV2V" train --data "$DATA" --out "$RUN" "$@" "${resume[@]}"
  touch "$RUN/done"
fi
cp "$RUN/history.json" "$OUT/${NAME}_history.json"

roc="$OUT/${NAME}_roc_val.json"
[ -f "$roc" ] || "$PY" benchmarks/scar_roc.py --checkpoint "$RUN/best.pt" --data "$DATA" --splits val \
  --threads "$THREADS" --json "$roc"
cut=$("$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['splits']['val_occ_cut']['0.01'])" "$roc")

if [ ! -f "$RUN/model.onnx" ]; then
  "$SOMV2V" export "$RUN/best.pt" --out "$RUN/model.tmp.onnx" --data "$DATA"
  "$SOMV2V" export "$RUN/model.tmp.onnx" --out "$RUN/model.onnx" --occ-threshold "$cut" \
    --why "held-out val, 1 % FA (scripts/scar_arm.sh)"
  rm -f "$RUN/model.tmp.onnx"
fi

budget="$OUT/${NAME}_budget_val.json"
[ -f "$budget" ] || "$PY" benchmarks/scar_preg_budget.py --model "$RUN/model.onnx" --data "$DATA" \
  --split val --threads "$THREADS" --json "$budget"

"$PY" - "$roc" "$budget" <<'EOF'
import json, sys
roc, budget = (json.load(open(p)) for p in sys.argv[1:3])
vtds = list(budget["vtd"])
rec = [roc["splits"]["val"][v]["at_fa"]["0.01"]["recall"] for v in vtds]
preg = [budget["vtd"][v]["p_reg"] for v in vtds]
# the counts rounded, as the channel places them: the figure to compare count losses on
rnd = [budget["vtd"][v]["p_reg_round"] for v in vtds]
print("held-out val (" + " / ".join(vtds) + "): recall at 1 % FA",
      " / ".join(f"{100 * r:.1f}" for r in rec), f"(mean {100 * sum(rec) / len(rec):.1f}), P_reg (the head's raw counts)",
      " / ".join(f"{100 * p:.1f}" for p in preg), f"(mean {100 * sum(preg) / len(preg):.1f}), rounded counts",
      " / ".join(f"{100 * p:.1f}" for p in rnd), f"(mean {100 * sum(rnd) / len(rnd):.1f})")
EOF
