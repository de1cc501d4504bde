#!/usr/bin/env bash
# Issue 10 ablation: each row changes ONE thing against run A's recipe, all at the same reduced
# budget, and is evaluated on the held-out validation split (where a choice may be made) and the
# test split (reported only). Resumable: a row whose two evaluations exist is skipped, a row whose
# training stopped resumes from its last.pt. Rows run one after another, one thread each.
#
#   scripts/scar_ablation.sh DATA [ROW ...]      # default: every row, in the order below
#   (rows run in the order of ROWS; ROW arguments only pick which)
#   .venv/bin/python benchmarks/scar_ablation_table.py   # the table + figure from the JSONs
#
# Env: EPOCHS (3), STRIDE (1), RUNS (runs/ablation), OUT (docs/scar/ablation), PY (python).
set -euo pipefail
DATA=${1:?usage: scripts/scar_ablation.sh DATA [ROW ...]}
shift || true
EPOCHS=${EPOCHS:-3}
STRIDE=${STRIDE:-1}
RUNS=${RUNS:-runs/ablation}
OUT=${OUT:-docs/scar/ablation}
PY=${PY:-python}
# run A's recipe (somv2v/data/scar_default.onnx) at the reduced budget
BASE="--variant w8-d10 --target count --augment --threads 1 --seed 0 --epochs $EPOCHS --stride $STRIDE"

# name | extra training options (replacing nothing: argparse takes the last --seed etc.)
# A row "name | @ROW:CHECKPOINT [EXPORT OPTIONS]" trains nothing: it exports another checkpoint of
# ROW's run (best_by/<criterion>.pt: the same training, picked by another validation figure), or
# the same one with other export options (--occ-threshold: the occ-count head's cut).
ROWS=(
  "r0-ref|"
  "r3-occ-count|--head occ-count"
  "r2-layers|--layers antennas,excess,occupancy,cell_size"
  "r1-data|--reverse max --frozen-stride 5"
  "r4-select-p_reg|@r0-ref:best_by/p_reg.pt"
  "r4-select-heldout_p_reg|@r0-ref:best_by/heldout_p_reg.pt"
  "r0-seed1|--seed 1"
  "r6-point-aug|--point-aug prob=0.5,yaw_deg=180,box_jitter=0.1,dropout=0.3,noise_m=0.02"
  # reverse max halves the samples and frozen-stride 5 drops 729 more: 7 epochs give r0's steps
  # (5589 x 7 / 32 = 1225 against 12636 x 3 / 32 = 1185)
  "r1-data-steps|--reverse max --frozen-stride 5 --epochs 7"
  "r2-antennas|--layers antennas"
  "r3-softplus-poisson|--head softplus --loss poisson"
  "r2-layers-seed1|--layers antennas,excess,occupancy,cell_size --seed 1"
  "r3-occ-count-t0.3|@r3-occ-count:best.pt --occ-threshold 0.3"
  "r3-occ-count-t0.2|@r3-occ-count:best.pt --occ-threshold 0.2"
  "r3-occ-count-t0.1|@r3-occ-count:best.pt --occ-threshold 0.1"
  "r2-excess|--layers excess"
  # the LiDAR's own surface normals against the Tx/Rx bisector (the clouds are regenerated)
  "r7-mirror|--layers mirror"
  "r7-mirror-seed1|--layers mirror --seed 1"
  # a classification loss ranks the cells (the regression rows all sit near AUC 0.86), with the geometry
  "r8-occ-mirror|--head occ-count --layers mirror,antennas,excess"
  # the specular geometry of the LiDAR surfaces, first and second order (somv2v/scar/specular.py)
  "r9-occ-specular|--head occ-count --layers specular,specular2,antennas,excess"
  "r9-specular|--layers specular,specular2,antennas,excess"
  # SegNet passes only pool indices to its decoder: the encoder's 10 x 10 features join the head
  "r10-skip|--variant w8-d10-skip"
  "r10-skip-seed1|--variant w8-d10-skip --seed 1"
  "r11-skip-occ-specular|--variant w8-d10-skip --head occ-count --layers specular,specular2,antennas,excess"
  "r12-skip-specular|--variant w8-d10-skip --layers specular,specular2,antennas,excess"
  "r11-skip-occ-specular-seed1|--variant w8-d10-skip --head occ-count --layers specular,specular2,antennas,excess --seed 1"
  "r3-l1|--loss l1"
  "r5-w4-d10|--variant w4-d10"
)

want=("$@")
mkdir -p "$RUNS" "$OUT"
echo "{\"epochs\": $EPOCHS, \"stride\": $STRIDE, \"base\": \"$BASE\", \"data\": \"$DATA\"}" > "$OUT/budget.json"

for row in "${ROWS[@]}"; do
  name=${row%%|*}
  extra=${row#*|}
  if [ ${#want[@]} -gt 0 ] && [[ ! " ${want[*]} " == *" $name "* ]]; then continue; fi
  if [ -f "$OUT/${name}_val.json" ] && [ -f "$OUT/${name}_test.json" ]; then
    echo "== $name: done"; continue
  fi
  run="$RUNS/$name"
  mkdir -p "$run"
  t0=$(date +%s)
  if [[ "$extra" == @* ]]; then
    read -r src xopts <<< "${extra#@}"
    ck="$RUNS/${src%%:*}/${src#*:}"
    echo "== $name: export $ck $xopts ($(date -u +%H:%M:%S))"
    # shellcheck disable=SC2086
    $PY -m runtime.cli export "$ck" --out "$run/model.onnx" --data "$DATA" $xopts > "$run/train.log" 2>&1
    echo "{\"name\": \"$name\", \"from\": \"$ck\", \"options\": \"$xopts\"}" > "$OUT/${name}_row.json"
  else
    echo "== $name: train $extra ($(date -u +%H:%M:%S))"
    # shellcheck disable=SC2086
    $PY -m runtime.cli train --data "$DATA" $BASE $extra --out "$run" --resume --quiet \
      --export "$run/model.onnx" > "$run/train.log" 2>&1
    cp "$run/history.json" "$OUT/${name}_history.json"
    echo "{\"name\": \"$name\", \"options\": \"$extra\", \"command\": \"somv2v train --data $DATA $BASE $extra\"}" \
      > "$OUT/${name}_row.json"
  fi
  t1=$(date +%s)
  for split in val test; do
    $PY -m runtime.cli evaluate --model "$run/model.onnx" --data "$DATA" --split $split --threads 1 \
      --json "$OUT/${name}_$split.json" > "$run/eval_$split.txt"
  done
  # recall at a fixed false-alarm rate (benchmarks/scar_roc.py): rows at different FA cannot be
  # ranked by P_reg. An export row with other export options scores like its source checkpoint.
  if [[ "$extra" == @* ]]; then src_ck=$ck; else src_ck="$run/best.pt"; fi
  if [[ "$extra" != @*--occ-threshold* ]] && [ ! -f "$OUT/${name}_roc.json" ]; then
    $PY benchmarks/scar_roc.py --checkpoint "$src_ck" --data "$DATA" --json "$OUT/${name}_roc.json" \
      > "$run/roc.txt" 2>&1
  fi
  t2=$(date +%s)
  $PY - "$OUT/${name}_row.json" $((t1 - t0)) $((t2 - t1)) "$(uptime | sed 's/.*load average: //')" <<'EOF'
import json, sys
p, train_s, eval_s, load = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
d = json.load(open(p))
d.update(train_seconds=train_s, eval_seconds=eval_s, load_average_after=load)
json.dump(d, open(p, "w"), indent=1)
EOF
  echo "== $name: train ${t1}-${t0}=$((t1 - t0)) s, evaluate $((t2 - t1)) s"
done
