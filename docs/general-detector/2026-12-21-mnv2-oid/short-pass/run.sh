#!/bin/bash
# Run from the repository root. One short pass each (building 00, real photos half of each batch, the transformer from small), one thread each, side by side.
COMMON="--transformer-from models/weights/general-small.pt --recipe {\"warmup_steps\":50} --dataset datasets/sim-base/building_00 --real datasets/real/train --val datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09 --epochs 1 --seed 0 --threads 1"
( time .venv/bin/doorqual train-general --config mnv2-oid $COMMON --out runs/mnv2/S-oid.pt ) > runs/mnv2/S-oid.log 2>&1 &
( time .venv/bin/doorqual train-general --config lite0 $COMMON --out runs/mnv2/S-lite0.pt ) > runs/mnv2/S-lite0.log 2>&1 &
wait
