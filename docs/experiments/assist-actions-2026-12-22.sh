#!/bin/bash
# Session 23: assist models checked on the newest fifth of the labels: kept only when their
# suggestions (as the tab shows them) would cost the technician no more actions there than their
# start's and the general detector's (app.worker.run.check_actions). On lanes only: the off
# lanes' suggestions come from the same general detectors as before (their records:
# assist-actions-2026-12-21.jsonl). Two lanes side by side, one thread each.
cd /work/main
run() { .venv/bin/python docs/experiments/assist_actions.py --coco $1 --assist on --threads 1 $3 \
      --json runs/assist/s23-$2-on.jsonl > runs/assist/s23-$2-on.log 2>&1; }
( run datasets/fresh/building_00 a; run datasets/real/val c ) &
( run datasets/fresh-b/building_00 fresh-b "--general runs/weak.pt"; run datasets/fresh-c/building_00 fresh-c "--general runs/weak.pt" ) &
wait
