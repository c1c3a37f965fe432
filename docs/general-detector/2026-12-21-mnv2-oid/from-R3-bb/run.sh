#!/bin/bash
# Session 21: one more pass from R3-bb (renders-first/R3-bb.pt), which missed the ship rule on
# fresh-h by 2 points on open doors alone (0.615 against small's 0.635; closed 4.5 over).
# Fresh buildings for this decision are rendered first, before any pass exists (fresh-i, seed
# 20261228). Two passes, one thread each, side by side, at R3-bb's rates (backbone 2e-4):
#   P4    one more epoch as R3-bb's (real photos in half of every batch);
#   P4-r  one epoch with real photos in a quarter of every batch: the renders' open doors are
#         what fell short, and each batch then holds six renders instead of four.
# Then the card's rule (docs/experiments/choose_general.py, fixed before any score): chosen on
# the real photos and buildings 08 / 09 among P4 and P4-r (R3-bb has had its fresh test), and
# shipped if on fresh-i it keeps the floor, or small's level where small is under it.
cd /work/main
P=.venv/bin/python
R3BB=docs/general-detector/2026-12-21-mnv2-oid/renders-first/R3-bb.pt
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
[ -f datasets/fresh-i/building_02/annotations.json ] || \
    .venv/bin/doorqual simulate --out datasets/fresh-i --buildings 3 --seed 20261228 --workers 2 > runs/p4/sim-fresh-i.log 2>&1
( time .venv/bin/doorqual train-general --init $R3BB --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe '{"lr_backbone": 2e-4}' --out runs/p4/P4.pt --seed 2 --threads 1 ) >> runs/p4/P4.log 2>&1 &
( time .venv/bin/doorqual train-general --init $R3BB --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe '{"lr_backbone": 2e-4, "mixed_share": 0.25}' --out runs/p4/P4-r.pt --seed 2 --threads 1 ) >> runs/p4/P4-r.log 2>&1 &
wait
$P docs/experiments/score_general.py runs/p4/P4.pt runs/p4/P4-r.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/p4/scores-selection.jsonl > runs/p4/scores-selection.log 2>&1
best=$($P docs/experiments/choose_general.py choose runs/p4/scores-selection.jsonl 2> runs/p4/chosen.log) || exit 0
echo "to fresh-i: $best" >> runs/p4/chosen.log
FRESH="fresh-i00=datasets/fresh-i/building_00 fresh-i01=datasets/fresh-i/building_01 fresh-i02=datasets/fresh-i/building_02"
$P docs/experiments/score_general.py $best models/weights/general-small.pt --set $FRESH --threads 2 \
    --out runs/p4/scores-fresh-i.jsonl > runs/p4/scores-fresh-i.log 2>&1
$P docs/experiments/choose_general.py ship runs/p4/scores-fresh-i.jsonl --model $best >> runs/p4/chosen.log
