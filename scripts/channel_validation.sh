#!/usr/bin/env bash
# The channel validation (issue 11) from nothing: the small data it needs, the 15 sets validated
# with the shipped ScaR model, and the tables. Resumable: a dataset build resumes where it stopped,
# and a set whose error table exists is not validated again (delete it to redo it).
#
#   scripts/channel_validation.sh [DATA_ROOT]        # default: data; ~11 min of dataset build on
#                                                    # 2 cores, then ~8 min of validation (2026-12-25)
#
# What it builds (label = specular paths to depth 3, the default build; not committed):
# - the crossroad at Table I speeds, all three VTDs: the 12 test windows per VTD (2 warm-up + 7
#   frames, two in each test block of the default 50-snapshot block split);
# - the urban-speed crossroad (somv2v/data/crossroad_urban.yaml), all VTDs, snapshots 1-45 (its
#   one test block: 5 windows);
# - three held-out worlds (the reference dataset's test scenes), all VTDs, snapshots 101-154 in the
#   test split (--role test; 6 windows each).
# The fit (somv2v/data/channel_params.json) is not redone here: it needs 119 training snapshots per
# VTD (`somv2v channel fit --data D`), and the validation reads only the test split.
set -euo pipefail
cd "$(dirname "$0")/.."
D=${1:-data}
PY=${PY:-.venv/bin/python}
SOM=${SOM:-.venv/bin/somv2v}
OUT=${OUT:-docs/figures/channel}
WORKERS=${WORKERS:-2}

WINDOWS=""
for s in 256 656 806 1156 1256 1356; do        # the first snapshot of each test block after its guard
    WINDOWS="$WINDOWS,$s:$((s + 17))"
done

# --snapshots takes the comma list of A:B ranges as it is
$SOM dataset build --scenario somv2v/data/crossroad.yaml --snapshots "${WINDOWS#,}" --workers "$WORKERS" --out "$D/crossroad"
$SOM dataset build --scenario somv2v/data/crossroad_urban.yaml --snapshots 1:45 --workers "$WORKERS" --out "$D/urban"
for w in crossroad tjunction straight; do
    $SOM dataset build --scenario "scenarios/reference/test/${w}_s300.yaml" --role test --snapshots 101:154 \
        --workers "$WORKERS" --out "$D/heldout_$w"
done

# DENSITY=label (the ray-traced label: an oracle) or DENSITY=MODEL.onnx validates with other maps into
# V's folders and writes only V/summary.md; the docs keep the shipped model's run
DENSITY=${DENSITY:-}
FEED=$([ -z "$DENSITY" ] && echo "" || echo "_$(basename "$DENSITY" .onnx)")
V=${V:-out/channel_validation$FEED}   # one folder per set (and feed); what the docs keep is copied from there
validate() {   # SET then the validate arguments; skipped when the set's folder holds a table of the same maps
    local out="$V/$1"; shift
    if [ -f "$out/error_table.json" ]; then
        # a table of other maps (another DENSITY into the same V) is not this run's: stop rather than mix them
        $PY - "$out/error_table.json" "${DENSITY:-somv2v/data/scar_default.onnx}" <<'PYEOF' || exit 1
import json, sys
from pathlib import Path
have, want = json.loads(Path(sys.argv[1]).read_text())["density"], sys.argv[2]
if not (have == want or (want == "label" and have.startswith("label")) or Path(have).name == Path(want).name):
    sys.exit(f"channel_validation: {sys.argv[1]} holds maps of {have}, not {want}: delete it or give another V")
PYEOF
        echo "$out: done"
        return
    fi
    $SOM channel validate "$@" ${DENSITY:+--density "$DENSITY"} --out "$out"
}
summarise() {   # SUMMARY.md then the seven error tables: Table I, urban high / medium / low, the held-out worlds
    $PY benchmarks/channel_summary.py "Table I=$2" "urban=$3" "urban=$4" "urban=$5" "crossroad (held out)=$6" \
        "tjunction (held out)=$7" "straight (held out)=$8" > "$1"
}
validate tableI --data "$D/crossroad" --windows 12
for v in high medium low; do
    validate "urban_$v" --data "$D/urban" --vtd "$v" --windows 5 --no-fcf
done
for w in crossroad tjunction straight; do
    validate "heldout_$w" --data "$D/heldout_$w" --windows 6 --no-fcf
done
if [ -n "$DENSITY" ]; then
    summarise "$V/summary.md" "$V"/{tableI,urban_high,urban_medium,urban_low}/error_table.json \
        "$V"/heldout_{crossroad,tjunction,straight}/error_table.json
    echo "tables: $V/summary.md"
    exit 0
fi
# the file names of issue 11: Table I's tables and figures at the top, the urban sets as
# error_table_urban (high) / _medium / _low with high's figures, each held-out world in its folder
cp "$V"/tableI/error_table.{json,txt} "$V"/tableI/fig1[1-4]_*.png "$OUT/"
for v in high medium low; do
    sfx=$([ "$v" = high ] && echo "" || echo "_$v")
    for e in json txt; do cp "$V/urban_$v/error_table.$e" "$OUT/error_table_urban$sfx.$e"; done
done
for f in fig12_tacf_vtd fig13_dpsd_vs_rt fig14_tacf_baselines; do
    cp "$V/urban_high/$f.png" "$OUT/${f}_urban.png"
done
for w in crossroad tjunction straight; do
    mkdir -p "$OUT/heldout_$w"
    cp "$V/heldout_$w"/error_table.{json,txt} "$V/heldout_$w/fig14_tacf_baselines.png" "$OUT/heldout_$w/"
done
summarise "$OUT/summary.md" "$OUT"/error_table{,_urban,_urban_medium,_urban_low}.json \
    "$OUT"/heldout_{crossroad,tjunction,straight}/error_table.json
echo "tables: $OUT/summary.md"
