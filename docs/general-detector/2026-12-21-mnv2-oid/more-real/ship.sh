#!/bin/bash
# P8-a shipped: scored beside P6-ol (the detector before it) on fresh buildings no choice of
# either looked at, then suggestions on the held-out real half (val-b) and the demo building,
# and the robot-side speed; one after the other on the otherwise idle machine.
cd /work/main
P=.venv/bin/python
O=runs/p8
GD=models/weights/general-mnv2-oid.pt   # = runs/p8/P8-a.pt
$P docs/experiments/score_general.py $GD $O/P6-ol.pt --set fresh00=datasets/fresh/building_00 \
    fresh-b00=datasets/fresh-b/building_00 fresh-c00=datasets/fresh-c/building_00 \
    fresh-l00=datasets/fresh-l/building_00 fresh-l01=datasets/fresh-l/building_01 \
    fresh-r00=datasets/fresh-r/building_00 real-all=datasets/real/val --threads 2 \
    --out $O/scores-after.jsonl > $O/scores-after.log 2>&1
for m in $GD $O/P6-ol.pt; do
  $P docs/experiments/suggestion_actions.py --coco datasets/real/val-b --model $m >> $O/suggestions.log 2>&1
  $P docs/experiments/suggestion_actions.py --model $m >> $O/suggestions.log 2>&1
done
$P -m bench.onnx_inference --model $GD --threads 1 --frame 640x480 --images 100 > $O/onnx.log 2>&1
touch $O/ship.done
