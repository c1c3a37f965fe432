#!/bin/bash
# Session 22, second pair: P5-o (open doors half of the door photos) beat the shipped detector on
# three of the four real APs (standard 0.414 / 0.194, paper 0.338 / 0.155 against 0.373 / 0.219,
# 0.308 / 0.102) and raised 08 and 09; the rule wants all four. Two passes from P5-o, one thread
# each, side by side:
#   P6-o   one more epoch of P5-o's recipe;
#   P6-ol  the same at a quarter of the rates (lr and backbone 5e-5): a polish, not a new pass.
# Chosen by choose_general.py over every session-22 candidate (P5-c, P5-o, P6-o, P6-ol), shipped
# by it on fresh-j (seed 20261229, rendered before the first pass).
cd /work/main
P=.venv/bin/python
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
R='"mixed_share": 0.25, "mixed_open_share": 0.5'
( time .venv/bin/doorqual train-general --init runs/p5/P5-o.pt --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe "{\"lr_backbone\": 2e-4, $R}" --out runs/p6/P6-o.pt --seed 4 --threads 1 ) >> runs/p6/P6-o.log 2>&1 &
( time .venv/bin/doorqual train-general --init runs/p5/P5-o.pt --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe "{\"lr\": 5e-5, \"lr_backbone\": 5e-5, $R}" --out runs/p6/P6-ol.pt --seed 4 --threads 1 ) >> runs/p6/P6-ol.log 2>&1 &
wait
$P docs/experiments/score_general.py runs/p6/P6-o.pt runs/p6/P6-ol.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/p6/scores-selection.jsonl > runs/p6/scores-selection.log 2>&1
best=$($P docs/experiments/choose_general.py choose runs/p5/scores-selection.jsonl runs/p6/scores-selection.jsonl 2> runs/p6/chosen.log) || exit 0
echo "to fresh-j: $best" >> runs/p6/chosen.log
FRESH="fresh-j00=datasets/fresh-j/building_00 fresh-j01=datasets/fresh-j/building_01 fresh-j02=datasets/fresh-j/building_02"
$P docs/experiments/score_general.py $best models/weights/general-mnv2-oid.pt --set $FRESH --threads 2 \
    --out runs/p6/scores-fresh-j.jsonl > runs/p6/scores-fresh-j.log 2>&1
$P docs/experiments/choose_general.py ship runs/p6/scores-fresh-j.jsonl --model $best >> runs/p6/chosen.log
