#!/bin/bash
# Session 20, stage two: from R1 (five epochs of renders alone), two passes with real photos in
# half of every batch at the recipe's rates (as T's two passes), beside a twin whose backbone
# trains at the rate of the rest (2e-4, not 2e-5): after R1's third epoch the renders' open
# doors lag small's, and they are scored less surely (building 09: 84 of 131 open doors found
# as open at a score of 0.5 or more, small 112), which a backbone that hardly moves may keep.
# One thread each. Then the card's rule (docs/experiments/choose_general.py, fixed before these
# scores): the candidate chosen on the real photos and buildings 08 / 09 goes to three fresh
# buildings rendered this session before any score of it (fresh-h, seed 20261227), and ships if
# it keeps the floor there or small's level where small is under it.
cd /work/main
P=.venv/bin/python
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
( time .venv/bin/doorqual train-general --init runs/mnv2r/R1.pt --dataset $B --real datasets/real/train --val $V \
    --epochs 2 --out runs/mnv2r/R3.pt --seed 1 --threads 1 ) >> runs/mnv2r/R3.log 2>&1 &
( time .venv/bin/doorqual train-general --init runs/mnv2r/R1.pt --dataset $B --real datasets/real/train --val $V \
    --epochs 2 --recipe '{"lr_backbone": 2e-4}' --out runs/mnv2r/R3-bb.pt --seed 1 --threads 1 ) >> runs/mnv2r/R3-bb.log 2>&1 &
wait
$P docs/experiments/score_general.py runs/mnv2r/R3.pt runs/mnv2r/R3-bb.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/mnv2r/scores-selection.jsonl > runs/mnv2r/scores-selection.log 2>&1
best=$($P docs/experiments/choose_general.py choose runs/mnv2r/scores-selection.jsonl 2> runs/mnv2r/chosen.log) || exit 0
echo "to fresh-h: $best" >> runs/mnv2r/chosen.log
FRESH="fresh-h00=datasets/fresh-h/building_00 fresh-h01=datasets/fresh-h/building_01 fresh-h02=datasets/fresh-h/building_02"
$P docs/experiments/score_general.py $best models/weights/general-small.pt --set $FRESH --threads 2 \
    --out runs/mnv2r/scores-fresh-h.jsonl > runs/mnv2r/scores-fresh-h.log 2>&1
$P docs/experiments/choose_general.py ship runs/mnv2r/scores-fresh-h.jsonl --model $best >> runs/mnv2r/chosen.log
