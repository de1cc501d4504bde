#!/usr/bin/env bash
# Regenerate the card of ScaR's most accurate shipped model (somv2v/data/scar_wide.md) from what was
# measured, as scripts/card_default.sh does for the default: the ONNX metadata, its test evaluation,
# the default's and the previous wide model's evaluations on the same dataset, the training history
# and the inference bench (scripts/model_card.py writes every table from those files). The paragraph
# below is the choice, written when it was made; its figures cite their files.
#   scripts/card_wide.sh [DATA]    DATA: the dataset the evaluations ran on (its scenes.json; data-bg2)
set -euo pipefail
DATA=${1:-data-bg2}
[ -f "$DATA/scenes.json" ] || { echo "card_wide.sh: $DATA/scenes.json not found (build the dataset first; see the card)" >&2; exit 1; }
PY=${PY:-python}
INTRO=$(cat <<'TXT'
Shipped beside the default since the sixteenth session (2026-12-24): the default's network and recipe with the ray launch over the link's two whole clouds (`sbr_wide`: 1440 rays over half the box past each side) in place of the default's `sbr_wide_fast` (720 rays over a quarter), trained on the background-ends data (`data-bg2`: the default's 19 training scenes, two background vehicles of each high- and medium-VTD training scene made extra link ends), seed 2 (`runs/bg2wide-16-s2`). Each criterion was written before its score (`docs/scar/README.md`, "The whole-cloud launch: a second seed and the test split (sixteenth session)"). On the held-out validation scenes its recall of non-zero cells at 1 % false alarms is 63.6 / 65.9 / 72.8 % (mean 67.4; seed 1 of the recipe 67.1, the same data with `sbr_wide_fast` 65.7 for two seeds) and P_reg 52.5 / 52.7 / 58.1 % (mean 54.4) (`docs/scar/layouts/bg2wide-16-s2_roc_val.json`, `_budget_val.json`). Read once, on the held-out test scenes: recall at 1 % false alarms 69.1 / 72.2 / 76.1 % against the default's 66.4 / 69.1 / 73.3 %, P_reg at each model's cut 53.9 / 55.4 / 59.0 % against 52.2 / 53.8 / 57.2 %, on the moving links 54.1 / 55.7 / 57.3 % against 51.8 / 53.4 / 55.1 % (`docs/scar/layouts/bg2wide-16-s2_roc_test.json`, `_budget_test.json`, `plus-16-s1_roc_test.json`, `plus-16-s1_budget_test.json`; the evaluation tables below give both models on this dataset). It is not the default because it costs 1.22x the default's scar frame in wall time and 1.36x in CPU (18 links: 14.3 against 11.8 ms, 27.0 against 19.9 ms of CPU; `docs/scar/layouts/bg2wide-16-s2_cost.txt`), which takes the graph past issue 13's real-time goals on the project's 2-core machine: `somv2v bench` 18 links p50 25.1, p99 31.4 ms against 19.4 and 25.2, 72 links p99 108.2 against 70.1 ms, every state delivered (`docs/streaming/bench_sixteenth_session_bg2wide.txt`, `bench_sixteenth_session.txt`); the default launch with the simulator keeps 10 Hz on every link with none lost, p50 23.6 and p99 29.3 ms against 18.8 and 23.8 (`benchmarks/bench_launch.py --runs 3 --seconds 30`, `docs/streaming/launch_sixteenth_session_wide.txt`, `launch_sixteenth_session.txt`). The previous `scar_wide.onnx` (seventh session, the reference data's 13 training scenes; its card is now `docs/scar/wide/wideonly-16_card.md`) is the third model in the tables below. Run this one with `somv2v launch launch/crossroad.yaml scar.model:=somv2v/data/scar_wide.onnx` where the CPU allows.
TXT
)
"$PY" scripts/model_card.py --model somv2v/data/scar_wide.onnx --eval somv2v/data/scar_wide_eval.json --bench somv2v/data/scar_bench.json --history somv2v/data/scar_wide_history.json --scenes "$DATA/scenes.json" \
 --title "ScaR's most accurate model, not the default: \`scar_wide.onnx\`" \
 --role "The SegNet scatterer-recognition network (paper Sec. III-B; \`somv2v/scar/segnet.py\`) with the whole-cloud ray launch; the live \`scar\` node runs it with \`scar.model:=somv2v/data/scar_wide.onnx\`." \
 --intro "$INTRO" \
 --extra-eval "the default (plus-16-s1, scar_default.onnx)=docs/scar/layouts/plus-16-s1_eval_bg2_test.json" \
 --extra-eval "the previous scar_wide.onnx (wideonly-16, seventh session)=docs/scar/layouts/wideonly-16_eval_bg2_test.json" \
 --command "somv2v dataset build --scenarios somv2v/data/crossroad.yaml scenarios/reference/train scenarios/extra/train --val-scenarios scenarios/reference/val --test-scenarios scenarios/reference/test --every 50 --split-block 150 --split-guard 0 --background-ends 2 --out data-bg2   # 22 min here" \
 --command "scripts/scar_arm.sh runs/bg2wide-16-s2 data-bg2 docs/scar/layouts -- --variant w8-d10-skip --layers specular,specular2,sbr_wide,antennas,excess --target count --head occ-count --occ-loss bce --augment --epochs 16 --threads 2 --seed 2   # 16 epochs of 70-82 s each when not shared (35 min of wall time here, ~15 of them paused for benchmarks), then the held-out validation scores; the occupancy cut for every VTD's false alarms <= 1 %: 0.380310" \
 --command "somv2v export runs/bg2wide-16-s2/best.pt --out bg2wide-16-s2.onnx --data data-bg2" \
 --command "somv2v export bg2wide-16-s2.onnx --out somv2v/data/scar_wide.onnx --occ-threshold 0.38031005859375 --why \"held-out validation scenes of data-bg2: the largest of the three VTDs' cuts at 1 % false alarms (benchmarks/scar_roc.py, docs/scar/layouts/bg2wide-16-s2_roc_val.json)\"" \
 --command "python benchmarks/scar_roc.py --checkpoint runs/bg2wide-16-s2/best.pt --data data-bg2 --splits test --threads 2 --json docs/scar/layouts/bg2wide-16-s2_roc_test.json   # read once, after the choice" \
 --command "python benchmarks/scar_preg_budget.py --model runs/bg2wide-16-s2/model.onnx --data data-bg2 --split test --threads 2 --json docs/scar/layouts/bg2wide-16-s2_budget_test.json" \
 --command "python benchmarks/scar_preg_budget.py --model somv2v/data/scar_default.onnx --data data-bg2 --split test --threads 2 --json docs/scar/layouts/plus-16-s1_budget_test.json" \
 --command "somv2v evaluate --model somv2v/data/scar_wide.onnx --data data-bg2 --split test --json somv2v/data/scar_wide_eval.json --figures docs/figures/scar_wide" \
 --command "somv2v evaluate --data data-bg2 --split test --json docs/scar/layouts/plus-16-s1_eval_bg2_test.json   # the default" \
 --command "git show 4419e1f:somv2v/data/scar_wide.onnx > wideonly-16.onnx   # the previous scar_wide.onnx" \
 --command "somv2v evaluate --model wideonly-16.onnx --data data-bg2 --split test --json docs/scar/layouts/wideonly-16_eval_bg2_test.json" \
 --command "python benchmarks/bench_scar_models.py somv2v/data/scar_default.onnx runs/bg2wide-16-s2/model.onnx --repeats 7" \
 --command "scripts/card_wide.sh data-bg2   # this card (scripts/model_card.py)" \
 > somv2v/data/scar_wide.md
