#!/bin/bash
# Session 18: pass eight from T7 (T5's rates, seed 6), run after T7's fresh-e scores were seen (it
# only adds a pass), beside its twin at the larger input 288 x 384 (the training scales x 1.2),
# one thread each; then both scored on the selection sets and fresh-e.
cd /work/main
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
R='{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50}'
R288='{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50, "scales": [256, 272, 288, 304, 320], "max_size": 448}'
( time .venv/bin/doorqual train-general --init runs/mnv2/T7.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R" --out runs/mnv2/T8.pt --seed 6 --threads 1 ) > runs/mnv2/T8.log 2>&1 &
( time .venv/bin/doorqual train-general --init runs/mnv2/T7.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R288" --input 288x384 --out runs/mnv2/T8-288.pt --seed 6 --threads 1 ) > runs/mnv2/T8-288.log 2>&1 &
wait
.venv/bin/python docs/experiments/score_general.py runs/mnv2/T8.pt runs/mnv2/T8-288.pt --set real=datasets/real/val \
    b08=datasets/sim-base/building_08 b09=datasets/sim-base/building_09 fresh-e00=datasets/fresh-e/building_00 \
    fresh-e01=datasets/fresh-e/building_01 fresh-e02=datasets/fresh-e/building_02 --threads 2 \
    --out runs/mnv2/scores-T8.jsonl > runs/mnv2/scores-T8.log 2>&1
