#!/bin/bash
# Session 19: pass nine from T8 (T5's rates, seed 7), beside its twin drawing two in five of the
# real door photos from those with an open door (mixed_open_share 0.4), one thread each; then both
# scored on the selection sets (real val, 08, 09).
cd /work/main
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
R='{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50}'
RO='{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50, "mixed_open_share": 0.4}'
( time .venv/bin/doorqual train-general --init runs/mnv2/T8.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R" --out runs/mnv2/T9.pt --seed 7 --threads 1 ) > runs/mnv2/T9.log 2>&1 &
( time .venv/bin/doorqual train-general --init runs/mnv2/T8.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$RO" --out runs/mnv2/T9-open.pt --seed 7 --threads 1 ) > runs/mnv2/T9-open.log 2>&1 &
wait
.venv/bin/python docs/experiments/score_general.py runs/mnv2/T9.pt runs/mnv2/T9-open.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 --threads 2 \
    --out runs/mnv2/scores-T9.jsonl > runs/mnv2/scores-T9.log 2>&1
