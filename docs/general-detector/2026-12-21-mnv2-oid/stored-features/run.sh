#!/bin/bash
# Session 24 (2026-12-22): the qualified fine-tune of the shipped mnv2-oid with the whole backbone
# frozen, trained on its stored features (models/feature_cache.py), against today's recipe
# (frozen up to stride 8). The rule, written before any score: the quickest variant that takes
# at most 5 min per 150 images and whose mean of the two standard APs on fresh-l building 00 is
# at most 2 points under the default's becomes mnv2-oid-qd. fresh-l: `doorqual simulate --out
# datasets/fresh-l --buildings 2 --seed 20261231`. The 2-core machine with nothing else running.
#
# First run (fresh-l00-first.log): the default, then the frozen backbone at 40 epochs (5.9 min per
# 150: over 5), stopped there. The store then computed each view in the channels-last layout
# (1.5 times as fast on this CPU); this second run measures the frozen backbone again and the
# same at batch 8 and twice the rate (half the steps).
cd /work/main
out=docs/general-detector/2026-12-21-mnv2-oid/stored-features
.venv/bin/python -u -m bench.qd_recipe --dataset datasets/fresh-l/building_00 --model models/weights/general-mnv2-oid.pt \
  --threads 2 --json $out/fresh-l00.json --recipes 'mnv2-oid-qd:{"frozen_stride": 32}' \
  'mnv2-oid-qd:{"frozen_stride": 32, "batch_size": 8, "lr": 1e-4}' > $out/fresh-l00.log 2>&1
