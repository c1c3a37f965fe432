#!/bin/bash
# Session 24, after the first lane of assist-actions-2026-12-22-slack.sh: case (a) without assist
# models again, since its QD25 row now comes from the new mnv2-oid-qd (the whole backbone frozen,
# trained on stored features): the QD25 minutes and rows to hold the on lane against.
cd /work/main
while [ ! -f runs/assist/s24-fresh-c-on.jsonl ]; do sleep 10; done
.venv/bin/python docs/experiments/assist_actions.py --coco datasets/fresh/building_00 --assist off --threads 1 \
  --json runs/assist/s24-a-off.jsonl > runs/assist/s24-a-off.log 2>&1
