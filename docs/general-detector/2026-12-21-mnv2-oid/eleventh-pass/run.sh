#!/bin/bash
# Session 19, later: pass eleven from T10 (seed 9) beside its twin on renders alone (no --real:
# the real photos' few open doors may pull the open class away from the renders'), one thread
# each; scored on the selection sets; the candidate chosen by T10.sh's rule (over T10, T11 and
# T11-renders) goes, with small, to three more fresh buildings (fresh-g, seed 20261226).
cd /work/main
P=.venv/bin/python
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
R='{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50}'
( time .venv/bin/doorqual train-general --init runs/mnv2/T10.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R" --out runs/mnv2/T11.pt --seed 9 --threads 1 ) > runs/mnv2/T11.log 2>&1 &
( time .venv/bin/doorqual train-general --init runs/mnv2/T10.pt --dataset $B --val $V --epochs 1 \
    --recipe "$R" --out runs/mnv2/T11-renders.pt --seed 9 --threads 1 ) > runs/mnv2/T11-renders.log 2>&1 &
.venv/bin/doorqual simulate --out datasets/fresh-g --buildings 3 --seed 20261226 --workers 1 > runs/mnv2/sim-fresh-g.log 2>&1
wait
$P docs/experiments/score_general.py runs/mnv2/T11.pt runs/mnv2/T11-renders.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/mnv2/scores-T11.jsonl > runs/mnv2/scores-T11.log 2>&1
# the rule as in tenth-pass/run.sh (docs/experiments/choose_general.py), T10-r25 left out
best=$($P docs/experiments/choose_general.py choose runs/mnv2/scores-T10.jsonl runs/mnv2/scores-T11.jsonl \
    --exclude runs/mnv2/T10-r25.pt)
echo "to fresh-g: $best" > runs/mnv2/chosen-s19b.txt
FRESH="fresh-g00=datasets/fresh-g/building_00 fresh-g01=datasets/fresh-g/building_01 fresh-g02=datasets/fresh-g/building_02"
$P docs/experiments/score_general.py $best models/weights/general-small.pt --set $FRESH --threads 2 \
    --out runs/mnv2/scores-fresh-g.jsonl > runs/mnv2/scores-fresh-g.log 2>&1
