#!/bin/bash
# The shipped P6-ol scored on the earlier fresh sets (they chose nothing for it), then its
# suggestions, robot-side speed and QD25 on building 09, one after the other on the idle machine.
cd /work/main
P=.venv/bin/python
GD=models/weights/general-mnv2-oid.pt
$P docs/experiments/score_general.py runs/p6/P6-ol.pt --set fresh-i00=datasets/fresh-i/building_00 \
    fresh-i01=datasets/fresh-i/building_01 fresh-i02=datasets/fresh-i/building_02 \
    fresh-h00=datasets/fresh-h/building_00 fresh-h01=datasets/fresh-h/building_01 fresh-h02=datasets/fresh-h/building_02 \
    fresh-c00=datasets/fresh-c/building_00 fresh01=datasets/fresh/building_01 --threads 2 \
    --out runs/p6/scores-after.jsonl > runs/p6/scores-after.log 2>&1
$P docs/experiments/suggestion_actions.py --coco datasets/real/val --model $GD > runs/p6/suggestions.log 2>&1
$P docs/experiments/suggestion_actions.py --model $GD >> runs/p6/suggestions.log 2>&1
$P -m bench.onnx_inference --model $GD --threads 1 --frame 640x480 --images 100 > runs/p6/onnx.log 2>&1
$P -m bench.qd_recipe --dataset datasets/sim-base/building_09 --model $GD --recipes mnv2-oid-qd \
    --threads 2 --json runs/p6/qd.json > runs/p6/qd.log 2>&1
