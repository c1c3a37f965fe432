#!/bin/bash
# Session 24: an assist model turned down against the assist model it started from only when it
# costs more than a tenth more actions on the check captures (app.worker.run.ASSIST_START_SLACK);
# against the general detector as before, outright. On lanes only (the off lanes' suggestions come
# from the same general detectors as before: assist-actions-2026-12-21.jsonl). Two lanes side by
# side, one thread each; the weak GD is trained first in the second lane (it was lost with the
# checkout's runs/), with the command of bench/README.md.
cd /work/main
run() { .venv/bin/python docs/experiments/assist_actions.py --coco $1 --assist on --threads 1 $3 \
      --json runs/assist/s24-$2-on.jsonl > runs/assist/s24-$2-on.log 2>&1; }
mkdir -p runs/assist
.venv/bin/doorqual simulate --out datasets/fresh --buildings 1 --seed 20261220 --workers 2 > runs/fresh.log 2>&1
( run datasets/fresh/building_00 a; run datasets/fresh-c/building_00 fresh-c "--general runs/weak.pt" ) &
( .venv/bin/doorqual train-general --config small --dataset datasets/sim-base/building_0{0..7} --epochs 1 --seed 0 \
      --threads 1 --out runs/weak.pt > runs/weak.log 2>&1
  run datasets/fresh-b/building_00 fresh-b "--general runs/weak.pt"; run datasets/real/val c ) &
wait
