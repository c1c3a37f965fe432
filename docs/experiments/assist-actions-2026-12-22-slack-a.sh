#!/bin/bash
# Session 24, after the first lane of assist-actions-2026-12-22-slack.sh: case (a) with assist
# models again, its QD25 row from mnv2-oid-qd as shipped (the backbone past stride 8 trains).
# The first (a) run of that script ran while mnv2-oid-qd froze the whole backbone (a day's
# default, then made the named mnv2-oid-qd-frozen after its QD25 row fell under the GD's):
# its actions stand, its QD25 row and minutes belong to that recipe.
cd /work/main
while [ ! -f runs/assist/s24-fresh-c-on.jsonl ]; do sleep 10; done
.venv/bin/python docs/experiments/assist_actions.py --coco datasets/fresh/building_00 --assist on --threads 1 \
  --json runs/assist/s24-a2-on.jsonl > runs/assist/s24-a2-on.log 2>&1
