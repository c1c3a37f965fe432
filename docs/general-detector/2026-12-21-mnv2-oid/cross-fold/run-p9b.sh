#!/bin/bash
# the rest of run-p9.sh's first lane, for the lanes already running when it was reshaped
cd /work/main
O=runs/p9
until grep -q "^trained" $O/P8-b.log; do sleep 30; done
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
S="datasets/sim-base/building_08 datasets/sim-base/building_09"
H='"lr": 5e-5, "lr_backbone": 5e-5, "mixed_share": 0.5, "mixed_open_share": 0.5'
( time .venv/bin/doorqual train-general --init runs/p8/P6-ol.pt --dataset $B \
    --real datasets/real/train datasets/real/val-b --val datasets/real/val-a $S \
    --epochs 1 --recipe "{$H}" --out $O/P9-b.pt --seed 5 --threads 1 ) >> $O/P9-b.log 2>&1
touch $O/train.done
