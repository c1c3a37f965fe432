#!/bin/bash
# Session 23: does a larger input help real photos? From P6-ol (shipped), one polish epoch each
# (P6-ol's recipe, mnv2-oid-gd-real-open-polish), one thread each, side by side:
#   P7-i288  at 288 x 384 (the training scales moved up with it: 256..320, max 432);
#   P7-p     at 240 x 320, the control (the same pass at today's input).
# Rule fixed before: choose_general.py choose over both (beat P6-ol's four real APs), then ship
# on fresh-k (seed 20261230, rendered before this pass).
cd /work/main
P=.venv/bin/python
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
R='"lr": 5e-5, "lr_backbone": 5e-5, "mixed_share": 0.25, "mixed_open_share": 0.5'
( time .venv/bin/doorqual train-general --init models/weights/general-mnv2-oid.pt --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --input 288x384 --recipe "{$R, \"scales\": [256, 272, 288, 304, 320], \"max_size\": 432}" \
    --out runs/p7/P7-i288.pt --seed 5 --threads 1 ) >> runs/p7/P7-i288.log 2>&1 &
( time .venv/bin/doorqual train-general --init models/weights/general-mnv2-oid.pt --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe "{$R}" --out runs/p7/P7-p.pt --seed 5 --threads 1 ) >> runs/p7/P7-p.log 2>&1 &
wait
$P docs/experiments/score_general.py runs/p7/P7-i288.pt runs/p7/P7-p.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/p7/scores-selection.jsonl > runs/p7/scores-selection.log 2>&1
best=$($P docs/experiments/choose_general.py choose runs/p7/scores-selection.jsonl 2> runs/p7/chosen.log) || exit 0
echo "to fresh-k: $best" >> runs/p7/chosen.log
FRESH="fresh-k00=datasets/fresh-k/building_00 fresh-k01=datasets/fresh-k/building_01 fresh-k02=datasets/fresh-k/building_02"
$P docs/experiments/score_general.py $best models/weights/general-mnv2-oid.pt --set $FRESH --threads 2 \
    --out runs/p7/scores-fresh-k.jsonl > runs/p7/scores-fresh-k.log 2>&1
$P docs/experiments/choose_general.py ship runs/p7/scores-fresh-k.jsonl --model $best >> runs/p7/chosen.log
