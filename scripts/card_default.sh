#!/usr/bin/env bash
# Regenerate the default model's card (somv2v/data/scar_default.md) from what was measured:
# the ONNX model's metadata, its test evaluation, the previous default's evaluation on the same
# dataset, the training history and the inference bench (scripts/model_card.py writes every table
# from those files). The paragraph below is the choice, written when it was made; its figures cite
# their files. The commands listed in the card's "Reproduce" produce each input.
#   scripts/card_default.sh [DATA]    DATA: the dataset the evaluations ran on (its scenes.json; data-plus)
set -euo pipefail
DATA=${1:-data-plus}
[ -f "$DATA/scenes.json" ] || { echo "card_default.sh: $DATA/scenes.json not found (build the dataset first; see the card)" >&2; exit 1; }
PY=${PY:-python}
INTRO=$(cat <<'TXT'
The default since the thirteenth session (2026-12-22): the eighth session's network and recipe (`widefast-16-s1`, whose card is now `docs/scar/wide/widefast-16-s1_card.md`) trained on six more generated training scenes (`scenarios/extra/train/`, seeds 104-105 of each kind: 19 training scenes where there were 13). On the held-out validation scenes it scores 61.6 / 64.0 / 69.9 % recall of non-zero cells at 1 % false alarms (mean 65.2) and P_reg 51.6 / 52.8 / 57.6 % (mean 54.0), against the previous default's 60.9 / 63.1 / 68.6 % (64.2) and 51.1 / 52.3 / 57.4 % (53.6) (`docs/scar/layouts/plus-16-s1_roc_val.json`, `plus-16-s1_budget_val.json`; `docs/scar/wide/widefast-16-s1_roc_val.json`, `docs/scar/count/default_budget_val.json`). The criterion was fixed before it was scored: a mean recall above 64.9 (the previous recipe's three seeds' mean plus their spread) and a mean P_reg of at least 52.6. A second seed, run after the choice, scores 65.8 % and 54.2 % (`docs/scar/layouts/plus-16-s2_*`; the previous recipe's seed 2: 64.0 % recall); it is not the one shipped. The held-out test split was read once, for seed 1 after its choice: there the ranking did not carry over (recall at 1 % false alarms 66.4 / 69.1 / 73.3 % against 66.7 / 69.6 / 73.9 %, `docs/scar/layouts/plus-16-s1_roc_test.json`, `docs/scar/wide/widefast-16-s1_roc_test.json`), while P_reg at each model's cut rose by 0.6-0.9 points on all links and 1.7-1.8 on the moving ones (the held-out rows below; the previous default's rows come from its evaluation on this dataset, `docs/scar/layouts/widefast-16-s1_eval_plus_test.json`, and reproduce its own card's held-out figures exactly). The "seen" test blocks now include the six new scenes', which the previous default never trained on, so compare the models on the held-out rows. Same network and input layers as before, so the same CPU a frame.
TXT
)
"$PY" scripts/model_card.py --model somv2v/data/scar_default.onnx --eval somv2v/data/scar_default_eval.json --bench somv2v/data/scar_bench.json --history somv2v/data/scar_default_history.json --scenes "$DATA/scenes.json" \
 --intro "$INTRO" \
 --extra-eval "the previous default (widefast-16-s1, shipped until the thirteenth session)=docs/scar/layouts/widefast-16-s1_eval_plus_test.json" \
 --command "somv2v dataset build --scenarios somv2v/data/crossroad.yaml scenarios/reference/train scenarios/extra/train --val-scenarios scenarios/reference/val --test-scenarios scenarios/reference/test --every 50 --split-block 150 --split-guard 0 --out data-plus   # 37 min here (built as two runs: the held-out test scenes after training, 4.4 min)" \
 --command "scripts/scar_arm.sh runs/plus-16-s1 data-plus docs/scar/layouts -- --variant w8-d10-skip --layers specular,specular2,sbr_wide_fast,antennas,excess --target count --head occ-count --occ-loss bce --augment --epochs 16 --threads 2 --seed 1   # 29 min of training, then the held-out validation scores; the occupancy cut for every VTD's false alarms <= 1 %: 0.328047" \
 --command "somv2v export runs/plus-16-s1/best.pt --out somv2v/data/scar_default.onnx --data data-plus" \
 --command "somv2v export somv2v/data/scar_default.onnx --out somv2v/data/scar_default.onnx --occ-threshold 0.3280467092990875 --why \"held-out validation scenes of data-plus: the largest of the three VTDs' cuts at 1 % false alarms (benchmarks/scar_roc.py, docs/scar/layouts/plus-16-s1_roc_val.json)\"" \
 --command "somv2v evaluate --data data-plus --split test --json somv2v/data/scar_default_eval.json --figures docs/figures/scar" \
 --command "git show 7b3ad97:somv2v/data/scar_default.onnx > widefast-16-s1.onnx   # the previous default" \
 --command "somv2v evaluate --model widefast-16-s1.onnx --data data-plus --split test --json docs/scar/layouts/widefast-16-s1_eval_plus_test.json" \
 --command "python benchmarks/scar_roc.py --checkpoint runs/plus-16-s1/best.pt --data data-plus --splits test --json docs/scar/layouts/plus-16-s1_roc_test.json   # read once, after the choice" \
 --command "scripts/card_default.sh data-plus   # this card (scripts/model_card.py)" \
 > somv2v/data/scar_default.md
