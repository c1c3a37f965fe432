#!/bin/bash
# Session 18: pass seven from T6, T5's rates, seed 5, one thread (beside the assist run's last minutes).
cd /work/main
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
R='{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50}'
( time .venv/bin/doorqual train-general --init runs/mnv2/T6.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe "$R" --out runs/mnv2/T7.pt --seed 5 --threads 1 ) > runs/mnv2/T7.log 2>&1
