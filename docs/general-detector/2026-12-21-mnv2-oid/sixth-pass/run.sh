#!/bin/bash
# The sixth pass (T6) and its every-layer twin (T6-all), side by side, one thread each (2026-12-21, session 18).
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
doorqual train-general --init runs/mnv2/T5.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe '{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50}' --out runs/mnv2/T6.pt --seed 4 --threads 1 &
doorqual train-general --init runs/mnv2/T5.pt --dataset $B --real datasets/real/train --val $V --epochs 1 \
    --recipe '{"lr": 1e-4, "lr_backbone": 1e-5, "warmup_steps": 50, "frozen_stride": 0}' --out runs/mnv2/T6-all.pt --seed 4 --threads 1 &
wait
