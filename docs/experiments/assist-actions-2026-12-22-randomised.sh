#!/bin/bash
# Session 25: case (b) with the shipped general detector (mnv2-oid P8-a) on renders it was not
# trained for: one randomised building (textures, any colours, tinted lights, distractors, real
# photos as textures), a seed no choice has looked at. P8-a there: 0.528 / 0.482 standard
# (0.395 / 0.421 paper; P6-ol 0.507 / 0.463), against 0.783 / 0.691 on six plain fresh buildings.
# Two lanes side by side, one thread each, default worker settings.
cd /work/main
mkdir -p runs/assist
[ -d datasets/fresh-r ] || .venv/bin/doorqual simulate --out datasets/fresh-r --buildings 1 --seed 20261232 \
    --workers 1 --randomise --photos datasets/real/backgrounds > runs/fresh-r.log 2>&1
for lane in on off; do
  .venv/bin/python docs/experiments/assist_actions.py --coco datasets/fresh-r/building_00 --assist $lane \
      --threads 1 --json runs/assist/s25-fresh-r-$lane.jsonl > runs/assist/s25-fresh-r-$lane.log 2>&1 &
done
wait
