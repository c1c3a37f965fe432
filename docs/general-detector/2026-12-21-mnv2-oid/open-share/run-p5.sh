#!/bin/bash
# Session 22: two passes from the shipped P4-r (models/weights/general-mnv2-oid.pt), one thread
# each, side by side. The real training photos hold 44 open-door boxes among 235 closed and 828
# photos without a door, so open doors are rare in the mixed quarter of each batch:
#   P5-c  one more epoch of P4-r's recipe (the control);
#   P5-o  the same with half of the door photos drawn from those showing an open door.
# Fresh buildings for this decision are rendered first (fresh-j, seed 20261229). The card's rule
# (docs/experiments/choose_general.py): chosen on real / 08 / 09, shipped if on fresh-j it keeps the
# floor, or the shipped detector's level where that is under the floor.
cd /work/main
P=.venv/bin/python
GD=models/weights/general-mnv2-oid.pt
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
[ -f datasets/fresh-j/building_02/annotations.json ] || \
    .venv/bin/doorqual simulate --out datasets/fresh-j --buildings 3 --seed 20261229 --workers 2 > runs/p5/sim-fresh-j.log 2>&1
( time .venv/bin/doorqual train-general --init $GD --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe '{"lr_backbone": 2e-4, "mixed_share": 0.25}' --out runs/p5/P5-c.pt --seed 3 --threads 1 ) >> runs/p5/P5-c.log 2>&1 &
( time .venv/bin/doorqual train-general --init $GD --dataset $B --real datasets/real/train --val $V \
    --epochs 1 --recipe '{"lr_backbone": 2e-4, "mixed_share": 0.25, "mixed_open_share": 0.5}' --out runs/p5/P5-o.pt --seed 3 --threads 1 ) >> runs/p5/P5-o.log 2>&1 &
wait
$P docs/experiments/score_general.py runs/p5/P5-c.pt runs/p5/P5-o.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/p5/scores-selection.jsonl > runs/p5/scores-selection.log 2>&1
best=$($P docs/experiments/choose_general.py choose runs/p5/scores-selection.jsonl 2> runs/p5/chosen.log) || exit 0
echo "to fresh-j: $best" >> runs/p5/chosen.log
FRESH="fresh-j00=datasets/fresh-j/building_00 fresh-j01=datasets/fresh-j/building_01 fresh-j02=datasets/fresh-j/building_02"
$P docs/experiments/score_general.py $best $GD --set $FRESH --threads 2 \
    --out runs/p5/scores-fresh-j.jsonl > runs/p5/scores-fresh-j.log 2>&1
$P docs/experiments/choose_general.py ship runs/p5/scores-fresh-j.jsonl --model $best >> runs/p5/chosen.log
