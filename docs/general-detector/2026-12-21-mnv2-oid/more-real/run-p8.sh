#!/bin/bash
# Session 25: are the real photos what holds the general detector back? Half of the real
# validation photos (val-a: 75 photos, 116 doors, 20 open) go into training, the other half
# (val-b: 93 photos, 118 doors, 15 open) stays held out:
# (written then by a script, now by `doorqual prepare-real`: the same photos in the same order,
# checked; the rule is labeling.realsets.half_of).
# From P6-ol (shipped), one polish epoch each (P6-ol's recipe, mnv2-oid-gd-real-open-polish),
# one thread each, side by side:
#   P8-a  real photos = train + val-a   (291 + 116 doors; 44 + 20 open)
#   P8-c  real photos = train           (the control: session 23's P7-p, the same command)
# Rule fixed before the scores:
#   evidence: P8-a against P8-c on val-b, the mean of its four APs (standard and paper, both statuses).
#   ship:     P8-a beats P6-ol on all four val-b APs, then choose_general.py ship on fresh-k
#             (seed 20261230, rendered this session before these passes; no choice has seen it).
cd /work/main
P=.venv/bin/python
O=runs/p8
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val-b datasets/sim-base/building_08 datasets/sim-base/building_09"
R='"lr": 5e-5, "lr_backbone": 5e-5, "mixed_share": 0.25, "mixed_open_share": 0.5'
( time .venv/bin/doorqual train-general --init models/weights/general-mnv2-oid.pt --dataset $B \
    --real datasets/real/train datasets/real/val-a --val $V \
    --epochs 1 --recipe "{$R}" --out $O/P8-a.pt --seed 5 --threads 1 ) >> $O/P8-a.log 2>&1 &
( time .venv/bin/doorqual train-general --init models/weights/general-mnv2-oid.pt --dataset $B \
    --real datasets/real/train --val $V \
    --epochs 1 --recipe "{$R}" --out $O/P8-c.pt --seed 5 --threads 1 ) >> $O/P8-c.log 2>&1 &
wait
$P docs/experiments/score_general.py $O/P8-a.pt $O/P8-c.pt models/weights/general-mnv2-oid.pt \
    --set real-b=datasets/real/val-b real-a=datasets/real/val-a b08=datasets/sim-base/building_08 \
    b09=datasets/sim-base/building_09 --threads 2 --out $O/scores-selection.jsonl > $O/scores-selection.log 2>&1
touch $O/selection.done
