#!/bin/bash
# Session 20: `small`'s schedule on the Open Images backbone. Every pass so far had real photos
# in half of each batch from the first step, so after eleven passes mnv2-oid had seen about as
# many renders as eleven epochs of them, while `small` had many epochs of renders alone before
# its real passes; a renders-only epoch costs half a mixed one. Stage one here: the transformer
# from the shipped small, the backbone from the package, renders alone (no --real), the
# recipe's rates (lr 2e-4, backbone 2e-5, constant after 200 warm-up steps), one thread beside
# the assist-model experiments. The same command resumes from R1.pt.work/last.pt.
cd /work/main
B=$(echo datasets/sim-base/building_0{0,1,2,3,4,5,6,7})
V="datasets/real/val datasets/sim-base/building_08 datasets/sim-base/building_09"
mkdir -p runs/mnv2r
( time .venv/bin/doorqual train-general --config mnv2-oid --transformer-from models/weights/general-small.pt \
    --dataset $B --val $V --epochs 5 --out runs/mnv2r/R1.pt --seed 0 --threads 1 ) >> runs/mnv2r/R1.log 2>&1
