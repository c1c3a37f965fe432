#!/bin/bash
# Session 26: case (c) again after Detector.predict_batch stopped padding photos to their
# batch-mates' size (the worker's pre-labels of the real photos, of many shapes, were padded
# before). The shipped general detector (P6-ol, the default --general), on and off side by side,
# one thread each.
cd /work/main
mkdir -p runs/assist
for mode in on off; do
  .venv/bin/python docs/experiments/assist_actions.py --coco datasets/real/val --assist $mode --threads 1 \
      --json runs/assist/s26-c-$mode.jsonl > runs/assist/s26-c-$mode.log 2>&1 &
done
wait
cat runs/assist/s26-c-on.jsonl runs/assist/s26-c-off.jsonl > docs/experiments/assist-actions-2026-12-22-unpadded.jsonl
